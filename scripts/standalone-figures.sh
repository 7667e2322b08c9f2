#!/usr/bin/env bash
# Standalone runs on every seed (issue 23): learns `sma learn --seed S` for
# S in 1..10 (default options otherwise), exports each table
# (`sma export --format bin`), runs the QEMU mps2-an386 self-test on it (24
# chained goals on the on-chip wire, the learner's own model) and prints one
# markdown table: goals reached, actions, settling mean/p95/max, peak
# temperature per seed, and the totals over the 240 goals.
#
#   bash scripts/standalone-figures.sh [DIR]
#
# SMA_FIRMWARE=<dir of the mps2-an386 release ELFs> uses a firmware built
# already; otherwise the board is built here.
source "$(dirname "$0")/figures-common.sh"
build_sma -p sma-cli
root="$(pwd)"
if [ -z "${SMA_FIRMWARE:-}" ]; then
  (cd firmware/boards/mps2-an386 && env -u CARGO_TARGET_DIR cargo build --release -q)
  SMA_FIRMWARE="$root/firmware/target/thumbv7em-none-eabihf/release"
fi
scratch "${1:-}"
echo "# in $dir"

for s in 1 2 3 4 5 6 7 8 9 10; do
  "$sma" learn --quiet --seed "$s" --eval-cases 0 --out "seed$s.json"
  "$sma" export --policy "seed$s.json" --format bin --out "seed$s.bin" > /dev/null
  qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -display none -monitor none \
    -semihosting-config enable=on,target=native -serial none -icount shift=0 \
    -kernel "$SMA_FIRMWARE/selftest" \
    -device "loader,file=seed$s.bin,addr=0x00100000" < /dev/null > "seed$s.selftest.txt" || true
done

python3 - <<'EOF'
import re

def p95(xs):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, -(-95 * len(xs) // 100) - 1))]

print("| seed | goals reached of 24 | actions (a goal) | settle mean / p95 / max, s | peak °C |")
print("|---|---|---|---|---|")
all_settle, reached, actions, goals, peak = [], 0, 0, 0, 0.0
for s in range(1, 11):
    text = open(f"seed{s}.selftest.txt").read()
    runs = re.search(r"selftest: runs: (\d+)/(\d+) goals reached .* in (\d+) actions", text)
    if not runs:
        print(f"| {s} | self-test did not finish | | | |")
        continue
    r, g, a = (int(x) for x in runs.groups())
    settle = [float(x) for x in re.findall(r"selftest: goal [\d.]+ %: settle ([\d.]+) s", text)]
    unsettled = len(re.findall(r"selftest: goal [\d.]+ %: settle \(not settled\)", text))
    pk = max(float(x) for x in re.findall(r"peak ([\d.]+) °C", text))
    reached, actions, goals, peak = reached + r, actions + a, goals + g, max(peak, pk)
    all_settle += settle
    note = f" ({unsettled} never settled)" if unsettled else ""
    print(f"| {s} | {r} | {a} ({a / g:.2f}) | {sum(settle) / len(settle):.2f} / {p95(settle):.2f} / {max(settle):.2f}{note} | {pk:.1f} |")
if goals:
    print(f"| **all** | **{reached}/{goals}** | {actions} ({actions / goals:.2f}) | "
          f"{sum(all_settle) / len(all_settle):.2f} / {p95(all_settle):.2f} / {max(all_settle):.2f} | {peak:.1f} |")
EOF

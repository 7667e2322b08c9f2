#!/usr/bin/env bash
# Standalone runs on every seed and every realistic preset (issue 23), one
# table:
#
# 1. the QEMU mps2-an386 self-test (24 chained goals on the on-chip wire,
#    the learner's own model) on the table of `sma learn --seed S`, S in
#    1..10 (default options otherwise, exported with `sma export --format
#    bin`);
# 2. for each realistic preset (flexinol, dynalloy): a table from `sma adapt
#    --rig PRESET` (the wire `sma virtual-daq --preset PRESET` serves), run
#    by the firmware in QEMU against that virtual device on its second UART
#    (scripts/hil.sh: `sma flash`, then `sma run` of GOALS chained goals), and
#    the same table run by the host, `sma test --port` on the same virtual
#    device: its cases from states reached by measured holds, and the HIL's
#    goals chained as the device runs them (`sma test --chained`).
#
#   bash scripts/standalone-figures.sh [DIR]
#
# GOALS (default 50) sets the HIL goals (random in 0.1-3.2 %, seed 23);
# SEEDS (default "1 2 3 4 5 6 7 8 9 10") and PRESETS ("flexinol dynalloy")
# narrow the rows; REUSE=1 keeps the self-tests already in DIR. SMA_FIRMWARE=<dir of the mps2-an386 release ELFs> uses a
# firmware built already; otherwise the board is built here.
source "$(dirname "$0")/figures-common.sh"
build_sma -p sma-cli
root="$(pwd)"
if [ -z "${SMA_FIRMWARE:-}" ]; then
  (cd firmware/boards/mps2-an386 && env -u CARGO_TARGET_DIR cargo build --release -q)
  SMA_FIRMWARE="$root/firmware/target/thumbv7em-none-eabihf/release"
fi
export SMA_FIRMWARE
seeds=${SEEDS:-1 2 3 4 5 6 7 8 9 10}
presets=${PRESETS:-flexinol dynalloy}
n_goals=${GOALS:-50}
scratch "${1:-}"
echo "# in $dir"

for s in $seeds; do
  # REUSE=1: a seed whose self-test ran already (in DIR) is not run again.
  if [ -n "${REUSE:-}" ] && [ -s "seed$s.selftest.txt" ]; then continue; fi
  "$sma" learn --quiet --seed "$s" --eval-cases 0 --out "seed$s.json"
  "$sma" export --policy "seed$s.json" --format bin --out "seed$s.bin" > /dev/null
  qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -display none -monitor none \
    -semihosting-config enable=on,target=native -serial none -icount shift=0 \
    -kernel "$SMA_FIRMWARE/selftest" \
    -device "loader,file=seed$s.bin,addr=0x00100000" < /dev/null > "seed$s.selftest.txt" || true
done

goals=$(python3 -c "
import random; r = random.Random(23)
print(','.join(f'{r.uniform(0.1, 3.2):.3f}' for _ in range($n_goals)))")
for preset in $presets; do
  rm -rf "adapt-$preset.json.adapt"
  "$sma" adapt --rig "$preset" --quiet --out "adapt-$preset.json" > "adapt-$preset.txt"
  SMA="$sma" HIL_OUT="$dir" bash "$root/scripts/hil.sh" "$dir/adapt-$preset.json" "$goals" "$preset" \
    > "hil-$preset.txt"
  "$sma" virtual-daq --preset "$preset" --time-scale 100 > "vd-$preset.out" 2> "vd-$preset.err" &
  vd=$!
  for _ in $(seq 50); do grep -q device: "vd-$preset.out" 2>/dev/null && break; sleep 0.1; done
  port=$(sed -n 's/^device: //p' "vd-$preset.out")
  "$sma" test --port "$port" --policy "adapt-$preset.json" --cases "$n_goals" --seed 23 \
    --quiet --json "host-$preset.json" > "host-$preset.txt" 2>&1 || true
  # The HIL run's goals, chained as the device runs them.
  "$sma" test --port "$port" --policy "adapt-$preset.json" --goals "$goals" --chained --seed 23 \
    --quiet --json "host-chained-$preset.json" > "host-chained-$preset.txt" 2>&1 || true
  kill -INT $vd; wait $vd || true
done

SEEDS="$seeds" PRESETS="$presets" python3 - <<'PY'
import json, os, re

def p95(xs):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, -(-95 * len(xs) // 100) - 1))]

f = lambda x: "–" if x is None else f"{x:.2f}"
print("| run | table | goals within ±0.05 % | actions (a goal) | settle mean / p95 / max, s | peak °C |")
print("|---|---|---|---|---|---|")
all_settle, reached, actions, goals, peak = [], 0, 0, 0, 0.0
for s in os.environ["SEEDS"].split():
    text = open(f"seed{s}.selftest.txt").read()
    runs = re.search(r"selftest: runs: (\d+)/(\d+) goals reached .* in (\d+) actions", text)
    if not runs:
        print(f"| self-test | `sma learn --seed {s}` | did not finish | | | |")
        continue
    r, g, a = (int(x) for x in runs.groups())
    settle = [float(x) for x in re.findall(r"selftest: goal [\d.]+ %: settle ([\d.]+) s", text)]
    unsettled = len(re.findall(r"selftest: goal [\d.]+ %: settle \(not settled\)", text))
    pk = max(float(x) for x in re.findall(r"peak ([\d.]+) °C", text))
    reached, actions, goals, peak = reached + r, actions + a, goals + g, max(peak, pk)
    all_settle += settle
    note = f" ({unsettled} never settled)" if unsettled else ""
    print(f"| self-test, on-chip wire | `sma learn --seed {s}` | {r}/{g} | {a} ({a / g:.2f}) | "
          f"{sum(settle) / len(settle):.2f} / {p95(settle):.2f} / {max(settle):.2f}{note} | {pk:.1f} |")
if goals:
    print(f"| **self-test, all seeds** | | **{reached}/{goals}** | {actions} ({actions / goals:.2f}) | "
          f"{sum(all_settle) / len(all_settle):.2f} / {p95(all_settle):.2f} / {max(all_settle):.2f} | {peak:.1f} |")
for preset in os.environ["PRESETS"].split():
    try:
        r = json.load(open(f"hil-{preset}.json"))
        print(f"| HIL: firmware in QEMU, `virtual-daq --preset {preset}` | `sma adapt --rig {preset}` | "
              f"{r['reached_count']}/{r['goals_planned']} | {f(r['mean_actions'])} | "
              f"{f(r['mean_settle_s'])} / {f(r['p95_settle_s'])} / {f(r['max_settle_s'])} | {f(r['peak_temperature_c'])} |")
    except (OSError, ValueError, KeyError) as e:
        print(f"| HIL {preset} | | failed: {e} | | | |")
    for name, what in [("host", "`sma test --port`, same device, random starts"),
                       ("host-chained", "`sma test --port --chained`, same device, the HIL's goals")]:
        try:
            h = json.load(open(f"{name}-{preset}.json"))
            n = len(h["cases"])
            ok = sum(1 for c in h["cases"] if c["success"])
            print(f"| host: {what} | same table | {ok}/{n} | {h['mean_actions']:.2f} | "
                  f"{f(h['mean_settle_s'])} / {f(h['p95_settle_s'])} / {f(h['max_settle_s'])} | {h['max_peak_temperature_c']:.1f} |")
        except (OSError, ValueError, KeyError) as e:
            print(f"| {name} {preset} | | failed: {e} | | | |")
PY

#!/usr/bin/env bash
# The hidden check's flow on the project's own realistic rigs, over a
# pseudo-terminal: `sma virtual-daq --preset RIG`, then
# `sma adapt --port … --budget-s 30000` and
# `sma test --port … --policy … --cases 100 --tolerance 0.05 --json`.
#
#   bash scripts/realwire-port.sh [DIR] [TIME_SCALE]
#
# At 500 x (the default) a rig takes a few minutes; the link's latency runs
# on the device clock, so the rig time is a little above the in-process one.
source "$(dirname "$0")/figures-common.sh"
build_sma -p sma-cli
sma="${SMA:-$sma}"
scale="${2:-500}"
scratch "${1:-}"
echo "# in $dir, virtual-daq at $scale x"
echo "| rig | sma adapt: rig time, iterations, rig test | sma test --port, 100 cases: ±0.05 % (mean / max actions) |"
echo "|---|---|---|"
for rig in flexinol dynalloy; do
    rm -rf "p-$rig.json.adapt"
    "$sma" virtual-daq --preset "$rig" --time-scale "$scale" > "vd-$rig.txt" 2>&1 &
    vd=$!
    trap 'kill $vd 2>/dev/null || true' EXIT
    port=""
    for _ in $(seq 50); do
        port=$(grep -o '/dev/pts/[0-9]*' "vd-$rig.txt" | head -1 || true)
        [ -n "$port" ] && break
        sleep 0.1
    done
    "$sma" adapt --port "$port" --budget-s 30000 --out "p-$rig.json" --json "s-$rig.json" --quiet \
        > "a-$rig.txt" 2>&1 || { cat "a-$rig.txt" >&2; exit 1; }
    "$sma" test --port "$port" --policy "p-$rig.json" --cases 100 --tolerance 0.05 --json "t-$rig.json" \
        --quiet > "t-$rig.txt" 2>&1 || { cat "t-$rig.txt" >&2; exit 1; }
    kill $vd
    wait $vd 2>/dev/null || true
    python3 - "$rig" <<'PY'
import json, sys
rig = sys.argv[1]
s = json.load(open(f"s-{rig}.json"))
t = json.load(open(f"t-{rig}.json"))
print(f"| {rig} | {s['rig_time_s']:.0f} s, {s['iterations']}, {s['rig_success_rate']*100:.1f} % (mean {s['rig_mean_actions']:.2f}) "
      f"| {t['success_rate']*100:.1f} % ({t['mean_actions']:.2f} / {t['max_actions']}) |")
PY
done

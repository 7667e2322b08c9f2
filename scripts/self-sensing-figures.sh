#!/usr/bin/env bash
# The figures of docs/self-sensing.md: on each realistic preset, `sma adapt
# --sensor resistance+temperature` (calibrating the map with the position
# sensor), a map for `resistance` fitted to the same record, a two-point
# map (`sma calibrate`, no position sensor), then `sma test --port` of 100
# random cases at ±0.1 % and ±0.05 % with each sensor, scored by the
# position sensor. Prints one table. Needs the release `sma` and the
# project's Python venv (for reading the MCAP record).
#
#   bash scripts/self-sensing-figures.sh [OUT_DIR]
#
# SEED (default 2) seeds the virtual devices' noise and the test cases;
# PRESETS (default "flexinol dynalloy") picks the presets.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
sma=${SMA:-$here/target/release/sma}
py=${PYTHON:-$here/.venv/bin/python}
out=${1:-$(mktemp -d)}
mkdir -p "$out"
cases=${CASES:-100}
scale=${SCALE:-500}
seed=${SEED:-2}
presets=${PRESETS:-flexinol dynalloy}
cleanup() {
  [ -e "$out/.devices" ] || return 0
  while read -r p; do kill "$p" 2>/dev/null || true; done <"$out/.devices"
  rm -f "$out/.devices"
}
trap cleanup EXIT

one_preset() {
  local p=$1 d=$out/$1
  mkdir -p "$d"
  "$sma" virtual-daq --preset "$p" --time-scale "$scale" --seed "$seed" --link "$d/dev" >"$d/device.log" 2>&1 &
  # This runs in a background subshell, whose variables the script's EXIT
  # trap does not see: the device's pid goes into a file.
  echo $! >>"$out/.devices"
  for _ in $(seq 50); do [ -e "$d/dev" ] && break; sleep 0.1; done
  [ -e "$d/policy.json" ] || "$sma" adapt --port "$d/dev" --sensor resistance+temperature \
      --budget-s 30000 --out "$d/policy.json" --log "$d/adapt.mcap" --quiet >"$d/adapt.txt" 2>&1
  # The power's steady state needs the wire's thermal constants: the fit's.
  fitted=$(ls -v "$d"/policy.json.adapt/fitted-*.toml | tail -1)
  "$sma" fit --config "$fitted" --data "$d/adapt.mcap" --model tanh --sensor resistance \
      --sensing-out "$d/map-resistance.json" >"$d/fit.txt" 2>&1
  # The stroke as a caliper measures it once: the strain settled at the
  # supply limit (10 s into a hold of it), to 0.01 %.
  stroke=$("$py" - "$d/adapt.mcap" <<'PY'
import json, sys
from mcap.reader import make_reader
rows = []
with open(sys.argv[1], "rb") as f:
    for _, _, m in make_reader(f).iter_messages(topics=["/sma/samples"]):
        s = json.loads(m.data)
        rows.append((s["t_s"], s["voltage_v"], s.get("position_strain_pct", s["strain_pct"])))
top = max(v for _, v, _ in rows)
hot, since, held = [], None, None
for t, v, s in rows:
    if v != held:
        held, since = v, t
    if v == top and t - since >= 10.0:
        hot.append(s)
print(f"{sum(hot) / len(hot):.2f}")
PY
)
  "$sma" calibrate --port "$d/dev" --sensor resistance+temperature \
      --stroke-pct "$stroke" --out "$d/map-two-point.json" >"$d/calibrate.txt" 2>&1
  for tol in 0.1 0.05; do
    "$sma" test --port "$d/dev" --policy "$d/policy.json" --cases "$cases" --seed "$seed" --tolerance $tol \
        --quiet --json "$d/position-$tol.json" >/dev/null
    "$sma" test --port "$d/dev" --policy "$d/policy.json" --cases "$cases" --seed "$seed" --tolerance $tol \
        --sensor resistance+temperature --quiet --json "$d/rt-$tol.json" >/dev/null
    "$sma" test --port "$d/dev" --policy "$d/policy.json" --cases "$cases" --seed "$seed" --tolerance $tol \
        --sensor resistance+temperature --sensing "$d/map-two-point.json" --quiet \
        --json "$d/rt2-$tol.json" >/dev/null
    "$sma" test --port "$d/dev" --policy "$d/policy.json" --cases "$cases" --seed "$seed" --tolerance $tol \
        --sensor resistance --sensing "$d/map-resistance.json" --quiet \
        --json "$d/r-$tol.json" >/dev/null
  done
}

for p in $presets; do one_preset "$p" & done
wait
"$py" - "$out" $presets <<'PY'
import json, sys, os
out = sys.argv[1]
rows = [("position", "position", "—"), ("rt", "resistance+temperature", "position sensor once"),
        ("rt2", "resistance+temperature", "two points"), ("r", "resistance", "position sensor once")]
print("| preset | --sensor | calibrated from | --tolerance | within ±0.05 % | ±0.1 % | ±0.2 % | mean actions | settle mean / p95 s | peak °C |")
print("|---|---|---|---|---|---|---|---|---|---|")
for p in sys.argv[2:]:
    for key, sensor, cal in rows:
        for tol in ["0.1", "0.05"]:
            r = json.load(open(os.path.join(out, p, f"{key}-{tol}.json")))
            cs = r["cases"]
            err = [c.get("measured_error_pct", c["error_pct"]) for c in cs]
            n = len(err)
            w = lambda t: 100.0 * sum(e is not None and abs(e) <= t + 1e-12 for e in err) / n
            f = lambda x: "–" if x is None else f"{x:.2f}"
            print(f"| {p} | {sensor} | {cal} | {tol} | {w(0.05):.0f} % | {w(0.1):.0f} % | {w(0.2):.0f} % | "
                  f"{r['mean_actions']:.2f} | {f(r['mean_settle_s'])} / {f(r['p95_settle_s'])} | {r['max_peak_temperature_c']:.1f} |")
PY
echo "records, maps and reports in $out"

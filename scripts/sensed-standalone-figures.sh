#!/usr/bin/env bash
# The device's own run on the estimate (docs/self-sensing.md), the device
# and the host side by side, on each realistic preset (flexinol, dynalloy):
#
# 1. a policy with its map from `sma adapt --port DEV --sensor
#    resistance+temperature --budget-s 30000` on `sma virtual-daq --preset
#    P` (calibrated with the position sensor once), and a map for
#    `resistance` fitted to the same record (`sma fit --sensor resistance`)
#    in a copy of that policy (`policy-resistance.json`): what `sma flash`
#    puts on a device;
# 2. the device: `sma flash`, then `sma run --sensor S --goal G1,…,GN
#    --tolerance T --json` on `sma virtual-daq --preset P --time-scale 20`,
#    whose standalone run is the device's own loop (`sma_daq::device`, the
#    code the firmware runs above its `Board` seam; actions and settling
#    are the device's). HIL=1 also runs each on the firmware in QEMU
#    (`sma-firmware-hil`, its wire the same virtual device at time scale 1,
#    scripts/hil.sh; needs a quiet machine: the firmware times its holds
#    on the wall clock);
# 3. the host: `sma test --port DEV --policy … --sensor S --goals G1,…,GN
#    --chained --tolerance T --json` on the same preset, the same goals
#    chained as the device runs them.
#
# Each for S in resistance+temperature and resistance, T in 0.1 and 0.05,
# the N goals (GOALS, default 100) uniform in 0.1–3.2 % (seed 24). Every
# goal is scored by the virtual device's position sensor, read after it.
# Prints one table.
#
#   bash scripts/sensed-standalone-figures.sh [DIR]
#
# REUSE=1 keeps the policies already in DIR (the adapt takes most of the
# time); PRESETS narrows the presets.
source "$(dirname "$0")/figures-common.sh"
build_sma -p sma-cli
root="$(pwd)"
presets=${PRESETS:-flexinol dynalloy}
n_goals=${GOALS:-100}
scratch "${1:-}"
echo "# in $dir"
pids=""
trap 'kill $pids 2>/dev/null || true' EXIT

# A virtual device of PRESET at SCALE, linked at PATH; its pid in $vd.
serve() {
  "$sma" virtual-daq --preset "$1" --time-scale "$2" --link "$3" > "$3.log" 2>&1 &
  vd=$!
  pids="$pids $vd"
  for _ in $(seq 50); do [ -e "$3" ] && break; sleep 0.1; done
}

goals=$(python3 -c "
import random; r = random.Random(24)
print(','.join(f'{r.uniform(0.1, 3.2):.3f}' for _ in range($n_goals)))")
echo "$goals" > goals.txt

policies() {
  local p=$1
  mkdir -p "$p"
  if [ -z "${REUSE:-}" ] || [ ! -s "$p/policy.json" ]; then
    rm -rf "$p/policy.json.adapt"
    serve "$p" 500 "$p/adapt.dev"
    "$sma" adapt --port "$p/adapt.dev" --sensor resistance+temperature --budget-s 30000 \
      --out "$p/policy.json" --log "$p/adapt.mcap" --quiet > "$p/adapt.txt" 2>&1
    kill -INT $vd; wait $vd || true
  fi
  # The power's steady state needs the wire's thermal constants: the fit's.
  fitted=$(ls -v "$p"/policy.json.adapt/fitted-*.toml | tail -1)
  "$sma" fit --config "$fitted" --data "$p/adapt.mcap" --model tanh --sensor resistance \
    --sensing-out "$p/map-resistance.json" > "$p/fit.txt" 2>&1
  python3 - "$p" <<'PY'
import json, sys
p = sys.argv[1]
policy = json.load(open(f"{p}/policy.json"))
policy["metadata"]["sensing"] = json.load(open(f"{p}/map-resistance.json"))
json.dump(policy, open(f"{p}/policy-resistance.json", "w"))
PY
}

one_preset() {
  local p=$1
  policies "$p"
  for sensor in resistance+temperature resistance; do
    local policy="$p/policy.json"
    [ "$sensor" = resistance ] && policy="$p/policy-resistance.json"
    for tol in 0.1 0.05; do
      local name="$p/$sensor-$tol"
      serve "$p" 20 "$name.dev"
      "$sma" flash --quiet --policy "$policy" --port "$name.dev" > "$name.flash.txt" 2>&1
      "$sma" run --port "$name.dev" --sensor "$sensor" --goal "$goals" --tolerance "$tol" \
        --json "$name.device.json" > "$name.device.txt" 2>&1 || true
      kill -INT $vd; wait $vd || true
      serve "$p" 100 "$name.dev"
      "$sma" test --port "$name.dev" --policy "$policy" --sensor "$sensor" --goals "$goals" \
        --chained --tolerance "$tol" --quiet --json "$name.host.json" > "$name.host.txt" 2>&1 || true
      kill -INT $vd; wait $vd || true
      if [ -n "${HIL:-}" ]; then
        mkdir -p "$name.hil"
        SMA="$sma" RUN_ARGS="--sensor $sensor --tolerance $tol" HIL_OUT="$dir/$name.hil" \
          bash "$root/scripts/hil.sh" "$dir/$policy" "$goals" "$p" > "$name.hil.txt" 2>&1 || true
        cp "$name.hil/hil-$p.json" "$name.hil.json" 2>/dev/null || true
      fi
    done
  done
}

for p in $presets; do one_preset "$p" & done
wait

PRESETS="$presets" python3 - <<'PY'
import json, os

def p95(xs):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, -(-95 * len(xs) // 100) - 1))] if xs else None

f = lambda x: "–" if x is None else f"{x:.2f}"
pct = lambda k, n: f"{100.0 * k / n:.0f} %" if n else "–"
print("| preset | `--sensor` | ± % | run by | goals | reached by the estimate | within ± by the position sensor | mean actions | settle mean / p95 s | peak °C |")
print("|---|---|---|---|---|---|---|---|---|---|")
for p in os.environ["PRESETS"].split():
    for sensor in ["resistance+temperature", "resistance"]:
        for tol in ["0.1", "0.05"]:
            t = float(tol)
            for who, what in [("device", "device (`sma run`)"), ("hil", "firmware in QEMU (`sma run`)"),
                              ("host", "host (`sma test --chained`)")]:
                try:
                    r = json.load(open(f"{p}/{sensor}-{tol}.{who}.json"))
                except (OSError, ValueError):
                    if who != "hil":
                        print(f"| {p} | {sensor} | {tol} | {what} | failed | | | | | |")
                    continue
                if who == "host":
                    cs = r["cases"]
                    n = len(cs)
                    est = sum(1 for c in cs if c["success"])
                    meas = sum(1 for c in cs if c.get("measured_success"))
                    settle = [c["settle_s"] for c in cs if c.get("settle_s") is not None]
                    actions = r["mean_actions"]
                    peak = r["max_peak_temperature_c"]
                else:
                    gs = r["goals"]
                    n = len(gs)
                    est = r["reached_count"]
                    meas = sum(1 for g in gs if g.get("measured_reached"))
                    settle = [g["settle_s"] for g in gs if g.get("settle_s") is not None]
                    actions = r["mean_actions"]
                    peak = r["peak_temperature_c"]
                mean = sum(settle) / len(settle) if settle else None
                print(f"| {p} | {sensor} | {tol} | {what} | {n} | {pct(est, n)} | {pct(meas, n)} | "
                      f"{f(actions)} | {f(mean)} / {f(p95(settle))} | {f(peak)} |")
PY
echo "policies, maps and reports in $dir"

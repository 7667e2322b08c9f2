#!/usr/bin/env bash
# The sim-to-real workflow of the README, on a virtual rig whose wire differs
# from the default model (transformation temperatures +4 °C, resistance
# +5 %), with and without the fit step. Prints the plant actions each path
# needs and the success it reaches at ±0.05 %.
#
#   bash scripts/sim-to-real.sh [DIR]
source "$(dirname "$0")/figures-common.sh"
build_sma
scratch "${1:-}"
echo "# in $dir"

# The rig: a wire 4 °C hotter to transform and 5 % more resistive.
"$sma" config > nominal.toml
sed -e 's/^ct_l_c = .*/ct_l_c = 51.733/' -e 's/^ct_r_c = .*/ct_r_c = 63.854/' \
    -e 's/^resistance_ohm = .*/resistance_ohm = 2.688/' nominal.toml > rig-wire.toml
"$sma" --config rig-wire.toml virtual-daq --time-scale 1000 > rig.out 2> rig.err &
rig=$!
trap 'kill -INT $rig 2>/dev/null || true' EXIT
for _ in $(seq 50); do grep -q device: rig.out 2>/dev/null && break; sleep 0.1; done
port=$(sed -n 's/^device: //p' rig.out)
echo "rig on $port"

cases=200
test_rig() { "$sma" test --port "$port" --policy "$1" --cases $cases --seed 5 --quiet --json "$2" > /dev/null; python3 -c "import json,sys; r=json.load(open('$2')); print(f\"{r['success_rate']*100:.1f} % of {len(r['cases'])} cases, mean {r['mean_actions']:.2f} actions\")"; }

echo "## without the fit: learn on the default model, test on the rig"
"$sma" learn --quiet --out nominal-policy.json > /dev/null
echo "nominal policy on the rig: $(test_rig nominal-policy.json nominal-test.json)"

echo "## with the fit: record the rig, fit, learn in simulation, test on the rig"
# 19 action periods of 15 s, sampled every second (the thermal fit needs the transients).
"$sma" sim --port "$port" --voltages 0,1.6,1.8,1.9,2.0,2.1,2.2,2.8,2.0,1.8,1.7,1.6,1.5,1.3,0,1.95,1.75,2.05,0 \
    --hold 15 --sample 1 --csv rig.csv 2>/dev/null
records=$(($(wc -l < rig.csv) - 2))
"$sma" fit --data rig.csv --out fitted.toml --json fit.json --plot fit.svg
"$sma" --config fitted.toml learn --quiet --out fitted-policy.json > /dev/null
echo "record: 19 action periods ($records one-second holds)"
echo "fitted policy on the rig: $(test_rig fitted-policy.json fitted-test.json)"

echo "## fine-tuning on the rig, without the fit"
"$sma" learn --port "$port" --init nominal-policy.json --episodes 300 --quiet --out tuned.json --json tuned-learn.json > /dev/null
python3 -c "import json; s=json.load(open('tuned-learn.json')); print(f\"fine-tuning: {s['plant_actions']} plant actions (+{s['reset_actions']} holds to reach initial states)\")"
echo "fine-tuned policy on the rig: $(test_rig tuned.json tuned-test.json)"

echo "## flash the fitted policy to the rig's controller and let it reach goals by itself"
"$sma" flash --policy fitted-policy.json --port "$port" --quiet
for goal in 0.6 1.7 2.8; do "$sma" run --port "$port" --goal $goal; done

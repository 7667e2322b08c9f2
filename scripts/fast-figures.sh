#!/usr/bin/env bash
# Reproduces the speed figures of docs/learning.md ("Fast moves"): the
# default (fast) policy and the thesis' 15 s one (`--hold 15`) on the same
# 5,000 random cases, the baselines (PID at the action period and at 0.2 s,
# the inverse model with and without an overdrive), the table alone, and the
# realistic virtual rigs.
#
#   bash scripts/fast-figures.sh [DIR]
source "$(dirname "$0")/figures-common.sh"
build_sma -p sma-cli
scratch "${1:-}"
echo "# in $dir"
cases="--cases 5000 --seed 11 --quiet"

"$sma" learn --quiet --out fast.json --json learn-fast.json
"$sma" learn --quiet --hold 15 --out plain.json --json learn-plain.json
"$sma" test --policy fast.json $cases --json fast.report.json
"$sma" test --policy plain.json $cases --json plain.report.json
"$sma" test --policy fast.json --controller table $cases --json table.report.json
"$sma" test --controller pid $cases --json pid.report.json
"$sma" test --controller pid --period 0.2 --max-actions 300 $cases --json pid-0.2.report.json
"$sma" test --controller inverse $cases --json inverse.report.json
"$sma" test --controller inverse-overdrive $cases --json inverse-overdrive.report.json
"$sma" test --policy fast.json $cases --noise-strain 0.005 --json noise.report.json
for rig in flexinol dynalloy; do
  "$sma" test --rig $rig --policy fast.json --cases 200 --seed 5 --tolerance 0.05 --quiet --json $rig-fast.report.json
  "$sma" test --rig $rig --policy plain.json --cases 200 --seed 5 --tolerance 0.05 --quiet --json $rig-plain.report.json
  "$sma" test --rig $rig --controller pid --period 0.2 --max-actions 300 --cases 200 --seed 5 --tolerance 0.05 --quiet --json $rig-pid-0.2.report.json
  rm -rf adapt-$rig.json.adapt
  "$sma" adapt --rig $rig --budget-s 7200 --out adapt-$rig.json --quiet > adapt-$rig.txt
  "$sma" test --rig $rig --policy adapt-$rig.json --cases 200 --seed 5 --tolerance 0.05 --quiet --json $rig-adapt.report.json
done
python3 - <<'PY'
import json
def row(name):
    r = json.load(open(f"{name}.report.json"))
    s = lambda k: "–" if r.get(k) is None else f"{r[k]:.2f}"
    print(f"| {name} | {r['success_rate']*100:.1f} % | {s('mean_settle_s')} | {s('p95_settle_s')} | {s('max_settle_s')} | "
          f"{s('mean_settle_ratio')} | {r['mean_duration_s']:.2f} | {r['max_peak_temperature_c']:.1f} | {r['mean_energy_j']:.2f} | {r['mean_actions']:.2f} |")
print("| run | within ±0.05 % | mean settle s | p95 s | max s | settle ratio | mean case s | peak °C | energy J | actions |")
print("|---|---|---|---|---|---|---|---|---|---|")
for n in ["fast", "plain", "table", "pid", "pid-0.2", "inverse", "inverse-overdrive", "noise",
          "flexinol-fast", "flexinol-plain", "flexinol-pid-0.2", "flexinol-adapt",
          "dynalloy-fast", "dynalloy-plain", "dynalloy-pid-0.2", "dynalloy-adapt"]:
    row(n)
for n in ["fast", "plain"]:
    s = json.load(open(f"learn-{n}.json"))
    print(f"learn {n}: {s['wall_s']:.1f} s wall, eval {s['eval_success_rate']*100:.1f} %, settle {s['eval_mean_settle_s']:.2f} s")
PY

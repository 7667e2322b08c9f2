#!/usr/bin/env bash
# Reproduces the figures in docs/learning.md: builds the release binary, then
# runs the thesis reproduction, the default learn, the full-range test, the
# baselines and the sensor-noise case in a scratch directory.
#
#   bash scripts/learning-figures.sh [DIR]
source "$(dirname "$0")/figures-common.sh"
build_sma
scratch "${1:-}"
echo "# in $dir"

echo "## a. thesis reproduction"
"$sma" learn --goals 2.7,0.1 --tolerance 0.5 --episodes 100 --max-actions 30 --out thesis.json --quiet
"$sma" test --policy thesis.json --goals 2.7,0.1 --initial 0.1,3.2,1.2,2.7 --tolerance 0.5 --quiet

echo "## b. default learn, then 5000 arbitrary cases on both branches"
"$sma" learn --quiet --json learn.json
"$sma" test --cases 5000 --seed 11 --quiet --json policy-report.json

echo "## c. baselines on the same cases"
"$sma" test --controller pid --cases 5000 --seed 11 --quiet --json pid-report.json
"$sma" test --controller inverse --cases 5000 --seed 11 --quiet --json inverse-report.json

echo "## d. determinism"
"$sma" learn --quiet --out again.json > /dev/null
cmp policy.json again.json && echo "same seed, same policy file: identical"

echo "## e. sensor noise, sigma_strain = 0.005 % strain"
"$sma" test --cases 5000 --seed 11 --noise-strain 0.005 --quiet --json noise-report.json
python3 - <<'PY'
import json
for name in ["policy", "pid", "inverse", "noise"]:
    r = json.load(open(f"{name}-report.json"))
    cases = r["cases"]
    true_ok = sum(abs(c.get("true_error_pct", c["error_pct"])) <= 0.05 for c in cases) / len(cases)
    print(f"{name:8s} success {r['success_rate']*100:6.2f} %  true-within {true_ok*100:6.2f} %  "
          f"mean actions {r['mean_actions']:.2f}  max {r['max_actions']}  energy {r['mean_energy_j']:.1f} J")
s = json.load(open("learn.json"))
print(f"learn: {s['episodes']} episodes, {s['plant_actions']} plant actions, "
      f"{s['reset_actions']} reset holds, {s['wall_s']:.2f} s wall, eval {s['eval_success_rate']*100:.1f} %")
PY

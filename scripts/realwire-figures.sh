#!/usr/bin/env bash
# docs/sim-to-real.md's tables: on each preset wire that is not the
# learner's model (flexinol, dynalloy), the default policy, the README's
# record -> fit -> learn workflow, `sma adapt`, and the PID baseline, each
# tested on the same random cases at ±0.05, ±0.1 and ±0.5 %.
#
#   bash scripts/realwire-figures.sh [DIR] [BUDGET_S]
#
# The records, `sma adapt` and the tests drive the preset wire in this
# process (`--rig`, the wire `sma virtual-daq --preset` serves, with its
# sensor noise), so the figures do not wait for a time-scaled device.
source "$(dirname "$0")/figures-common.sh"
build_sma -p sma-cli
sma="${SMA:-$sma}"
budget="${2:-7200}"
scratch "${1:-}"
echo "# in $dir, adapt budget $budget s"
cases=200
VOLTAGES=0,1.6,1.8,1.9,2.0,2.1,2.2,2.8,2.0,1.8,1.7,1.6,1.5,1.3,0,1.95,1.75,2.05,0

row() { # name rig controller-args...
    local name=$1 rig=$2
    shift 2
    local line="| $name |"
    for tol in 0.05 0.1 0.5; do
        "$sma" test --rig "$rig" "$@" --cases $cases --seed 5 --tolerance $tol --quiet \
            --json "t-$rig-$name-$tol.json" > /dev/null
        line="$line $(python3 -c "import json; r=json.load(open('t-$rig-$name-$tol.json')); print(f\"{r['success_rate']*100:.1f} % ({r['mean_actions']:.2f} / {r['max_actions']})\")") |"
    done
    echo "$line"
}

[ -f default.json ] || "$sma" learn --out default.json --quiet > learn-default.txt
for rig in flexinol dynalloy; do
    echo
    echo "## $rig"
    # The README's workflow before adapt: 19 holds, fit, learn.
    "$sma" sim --rig "$rig" --voltages $VOLTAGES --hold 15 --sample 1 --csv "rec-$rig.csv" 2> /dev/null
    "$sma" fit --data "rec-$rig.csv" --out "fit-$rig.toml" > "fit-$rig.txt"
    "$sma" --config "fit-$rig.toml" learn --out "readme-$rig.json" --quiet > "learn-$rig.txt"
    rm -rf "adapt-$rig.json.adapt"
    "$sma" adapt --rig "$rig" --budget-s "$budget" --out "adapt-$rig.json" --json "adapt-$rig-summary.json" \
        --quiet > "adapt-$rig.txt"
    grep '^adapt: iteration' "adapt-$rig.txt"
    tail -1 "adapt-$rig.txt"
    echo "| path | ±0.05 % (mean / max actions) | ±0.1 % | ±0.5 % |"
    echo "|---|---|---|---|"
    row default "$rig" --policy default.json
    row readme "$rig" --policy "readme-$rig.json"
    row adapt "$rig" --policy "adapt-$rig.json"
    row adapt-table "$rig" --policy "adapt-$rig.json" --controller table
    row pid "$rig" --controller pid
done

#!/bin/sh
# How `sma fit` and `sma characterize` scale with a record's length: the
# table "Records: fit and characterize against length" of docs/benchmarks.md.
#
#   cargo build --release -p sma-cli
#   scripts/record-scaling.sh [SMA] [RUNS]
#
# SMA is the binary (default target/release/sma), RUNS the timed runs of each
# command (default 3; printed: the median wall time, the median CPU time and
# the largest peak resident memory). SIZES picks the rows (default "10k 100k 1M").
#
# Two kinds of record, both written by `sma sim` as CSV and as an MCAP log:
#   dense: the same 54 holds of 18.5 s (999 s of a rig's life), sampled every
#          0.1, 0.01 or 0.001 s (a rig at 1 kHz: 17 minutes, 1M rows);
#   long:  54, 540 or 5,400 such holds, sampled every 0.1 s.
# Times are whole processes (reading, every fit, writing nothing): compare
# the ratios down a column; absolute times depend on the machine's load.
set -eu

SMA=${1:-target/release/sma}
RUNS=${2:-3}
SIZES=${SIZES:-10k 100k 1M}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT

# Heats, holds part-way, cools part-way, reheats: minor and major loops.
cycle="0,1.2,2.8,1.8,0.8,2.2"
voltages() {
    i=0
    out=""
    while [ "$i" -lt "$1" ]; do
        out="$out${out:+,}$cycle"
        i=$((i + 1))
    done
    echo "$out"
}

# The median wall and CPU (user + system) times, s, and the largest peak
# resident memory, MB, of RUNS runs.
timed() {
    : >"$dir/times"
    r=0
    while [ "$r" -lt "$RUNS" ]; do
        /usr/bin/time -f '%e %U %S %M' -o "$dir/one" "$@" >/dev/null 2>&1
        cat "$dir/one" >>"$dir/times"
        r=$((r + 1))
    done
    mid=$(((RUNS + 1) / 2))
    wall=$(cut -d' ' -f1 "$dir/times" | sort -n | sed -n "${mid}p")
    cpu=$(awk '{printf "%.2f\n", $2 + $3}' "$dir/times" | sort -n | sed -n "${mid}p")
    mem=$(cut -d' ' -f4 "$dir/times" | sort -n | tail -1)
    echo "$wall s ($cpu s CPU), $((mem / 1024)) MB"
}

row() { # KIND SIZE CYCLES PERIOD
    "$SMA" sim --voltages "$(voltages "$3")" --hold 18.5 --sample "$4" \
        --csv "$dir/r.csv" --log "$dir/r.mcap" >/dev/null 2>&1
    rows=$(($(wc -l <"$dir/r.csv") - 1))
    echo "| $1 | $rows | $(timed "$SMA" fit --data "$dir/r.csv") \
| $(timed "$SMA" fit --data "$dir/r.mcap") \
| $(timed "$SMA" characterize "$dir/r.csv") \
| $(timed "$SMA" characterize "$dir/r.mcap") |"
}

echo "| record | rows | fit CSV | fit MCAP | characterize CSV | characterize MCAP |"
echo "|---|---|---|---|---|---|"
for size in $SIZES; do
    case $size in
    10k) row dense "$size" 9 0.1 ;;
    100k) row dense "$size" 9 0.01 ;;
    1M) row dense "$size" 9 0.001 ;;
    *) echo "unknown size $size (10k, 100k or 1M)" >&2 && exit 2 ;;
    esac
done
for size in $SIZES; do
    case $size in
    10k) ;; # the same record as dense 10k
    100k) row long "$size" 90 0.1 ;;
    1M) row long "$size" 900 0.1 ;;
    esac
done

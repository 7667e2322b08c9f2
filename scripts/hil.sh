#!/usr/bin/env bash
# Hardware in the loop: the mps2-an386 firmware (sma-firmware-hil) in QEMU,
# its wire `sma virtual-daq --preset P --time-scale 1` on its second UART;
# `sma flash` of POLICY, then `sma run` of GOALS through the first UART, for
# each preset. Prints one line a preset: goals reached within the table's
# tolerance, mean actions, settle mean / p95 / max, peak temperature, and
# the frames the virtual device got.
#
#   bash scripts/hil.sh POLICY.json [GOALS] [PRESETS]
# (SMA=path/to/sma to use a build of your own; the firmware must be built:
# cd firmware/boards/mps2-an386 && cargo build --release; HIL_OUT=DIR keeps
# each preset's `sma run` report as DIR/hil-PRESET.json; RUN_ARGS adds
# options to `sma run`, e.g. RUN_ARGS="--sensor resistance+temperature
# --tolerance 0.1" for the sensed run of a table with a map)
source "$(dirname "$0")/figures-common.sh"
if [ -n "${SMA:-}" ]; then sma="$SMA"; else build_sma; fi
policy=$(realpath "$1")
goals=${2:-2.2,0.8,1.6,2.9,0.5,1.3,2.6,1.0,1.9,0.6,2.4,1.1}
presets=${3:-flexinol dynalloy}
fw="${SMA_FIRMWARE:-$(pwd)/firmware/target/thumbv7em-none-eabihf/release}"
scratch ""
echo "# in $dir: $policy, goals $goals"
printf '[safety]\nwatchdog_ms = 3000\n' > qemu.toml
# Whatever fails, nothing is left running.
pids=""
trap 'kill $pids 2>/dev/null || true' EXIT
for preset in $presets; do
    mkdir -p "$preset"
    "$sma" virtual-daq --preset "$preset" --time-scale 1 > "$preset/vd.out" 2> "$preset/vd.err" &
    vd=$!
    for _ in $(seq 50); do grep -q device: "$preset/vd.out" 2>/dev/null && break; sleep 0.1; done
    wire=$(sed -n 's/^device: //p' "$preset/vd.out")
    qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -display none -monitor none \
        -semihosting-config enable=on,target=native \
        -serial "unix:$dir/$preset/host.sock,server=on,wait=off" \
        -serial "unix:$dir/$preset/wire.sock,server=on,wait=off" \
        -kernel "$fw/sma-firmware-hil" < /dev/null > "$preset/qemu.out" 2>&1 &
    qemu=$!
    for _ in $(seq 50); do [ -S "$preset/wire.sock" ] && break; sleep 0.1; done
    socat "unix-connect:$dir/$preset/wire.sock" "$wire,raw,echo=0" < /dev/null &
    wsocat=$!
    socat "pty,link=$dir/$preset/uart,raw,echo=0" "unix-connect:$dir/$preset/host.sock" < /dev/null &
    hsocat=$!
    pids="$vd $qemu $wsocat $hsocat"
    for _ in $(seq 50); do [ -e "$preset/uart" ] && break; sleep 0.1; done
    # The firmware serves its host once it has connected to the device.
    for _ in $(seq 300); do grep -q "hil: external device" "$preset/qemu.out" && break; sleep 0.1; done
    "$sma" --config qemu.toml flash --quiet --policy "$policy" --port "$dir/$preset/uart"
    # shellcheck disable=SC2086 # RUN_ARGS: words
    "$sma" --config qemu.toml run --port "$dir/$preset/uart" --goal "$goals" ${RUN_ARGS:-} \
        --json "$preset/run.json" > "$preset/run.out" 2>&1 || true
    kill -INT $vd; wait $vd
    kill $hsocat $wsocat $qemu 2>/dev/null; wait $hsocat $wsocat $qemu 2>/dev/null
    frames=$(sed -n 's/.*stopped after \([0-9]*\) frames.*/\1/p' "$preset/vd.err")
    python3 - "$preset" "$frames" <<'PY'
import json, sys
preset, frames = sys.argv[1], sys.argv[2]
r = json.load(open(f"{preset}/run.json"))
g = r["goals"]
f = lambda x: "—" if x is None else f"{x:.2f}"
print(f"{preset}: {r['reached_count']}/{r['goals_planned']} within ±{g[0]['tolerance_pct'] if g else '?'} %, "
      f"mean {f(r['mean_actions'])} actions, settle mean {f(r['mean_settle_s'])} / p95 {f(r['p95_settle_s'])} / "
      f"max {f(r['max_settle_s'])} s, peak {f(r['peak_temperature_c'])} °C; {frames} frames to the device")
PY
    grep "hil: external device:" "$preset/qemu.out" || true
    if [ -n "${HIL_OUT:-}" ]; then cp "$preset/run.json" "$HIL_OUT/hil-$preset.json"; fi
done

#!/usr/bin/env bash
# The serial firmware's stack high-water mark after a session, in QEMU.
#
#   firmware/tools/serve-stack.sh MACHINE ELF POLICY.json [WORKDIR]
#   MACHINE: mps2-an386 or netduinoplus2
#
# Starts the firmware with its UART on a pty (socat) and QEMU's monitor on
# a socket, runs `sma flash`, `sma test --port` and `sma run` against it,
# then saves the stack region with the monitor's `pmemsave` and counts the
# words no longer painted (cortex-m-rt's paint-stack: 0xCCCCCCCC). Needs
# qemu-system-arm, socat, llvm-nm, python3 and `sma` (or $SMA).
set -euo pipefail
machine=$1 elf=$(realpath "$2") policy=$(realpath "$3")
dir=${4:-$(mktemp -d)}
sma=${SMA:-sma}
case $machine in
    mps2-an386) margs=(-machine mps2-an386 -cpu cortex-m4) ;;
    netduinoplus2) margs=(-machine netduinoplus2) ;;
    *) echo "unknown machine $machine" >&2; exit 2 ;;
esac
mkdir -p "$dir"
rm -f "$dir/uart.sock" "$dir/mon.sock" "$dir/uart.pty" "$dir/stack.bin"
qemu-system-arm "${margs[@]}" -display none \
    -semihosting-config enable=on,target=native \
    -monitor "unix:$dir/mon.sock,server=on,wait=off" \
    -serial "unix:$dir/uart.sock,server=on,wait=off" \
    -kernel "$elf" </dev/null >/dev/null 2>&1 &
qemu=$!
socat_pid=
trap 'kill $socat_pid $qemu 2>/dev/null || true' EXIT
while [ ! -S "$dir/uart.sock" ]; do sleep 0.1; done
socat "pty,link=$dir/uart.pty,raw,echo=0" "unix-connect:$dir/uart.sock" &
socat_pid=$!
while [ ! -e "$dir/uart.pty" ]; do sleep 0.1; done
cd "$dir"
"$sma" flash --policy "$policy" --port "$dir/uart.pty" | tail -n 1
"$sma" test --port "$dir/uart.pty" --policy "$policy" --goals 0.5,1.6,2.9 \
    --initial 0.2,3.1 --quiet --json test.json
"$sma" run --port "$dir/uart.pty" --goal 2.2 | tail -n 1
start=$(llvm-nm "$elf" | awk '$3 == "_stack_start" { print $1 }')
end=$(llvm-nm "$elf" | awk '$3 == "_stack_end" { print $1 }')
size=$((0x$start - 0x$end))
(sleep 0.5; echo "pmemsave 0x$end $size \"$dir/stack.bin\""; sleep 2) |
    socat - "unix-connect:$dir/mon.sock" >/dev/null
python3 - "$dir/stack.bin" <<'PY'
import struct, sys
b = open(sys.argv[1], "rb").read()
words = struct.unpack("<%dI" % (len(b) // 4), b[: len(b) // 4 * 4])
painted = 0
while painted < len(words) and words[painted] == 0xCCCCCCCC:
    painted += 1
print("stack: %d bytes, high-water %d bytes" % (len(b), len(b) - 4 * painted))
PY

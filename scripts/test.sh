#!/usr/bin/env bash
# Installs what the tests need on a fresh machine, then runs every check and
# every test: formatting, clippy, docs, the no_std build for the Cortex-M4
# target, the Rust test suite and the Python test suite.
#
#   bash scripts/test.sh
#
# Safe to run again: each install step is skipped when its tool is present.
# Debian packages it may install: python3-venv (where Python lacks venv),
# pkg-config, libfontconfig1-dev and fonts-dejavu-core (PNG plots need a
# font and fontconfig to find it), qemu-system-arm and socat (the firmware
# runs in QEMU's mps2-an386 and netduinoplus2, its UART bridged to a pty
# by socat).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

# Each step says how far into the run it starts, so a slow step shows.
step() { printf '\n==> %s (at %d s)\n' "$*" "$SECONDS"; }

apt_updated=
apt_install() {
    local sudo=
    [ "$(id -u)" = 0 ] || sudo=sudo
    if [ -z "$apt_updated" ]; then
        $sudo apt-get update -q
        apt_updated=1
    fi
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q "$@"
}

# Disk: a full disk fails a build with ENOSPC far from its cause, so say
# what is free first. A cold run with the toolchains and the registry
# already there wrote 4.0 GB at its peak (target directories 2.9 GB and
# 0.7 GB, the venv, test scratch); on a bare machine the nightly and MSRV
# toolchains and the crates it downloads add about 3 GB (1.5, 0.55, 0.9).
step "disk"
GB_NEEDED=7
target_dir="${CARGO_TARGET_DIR:-$root/target}"
mkdir -p "$target_dir"
df -h "$target_dir" "${TMPDIR:-/tmp}" | awk '!seen[$0]++'
free_kb=$(df -Pk "$target_dir" | awk 'NR == 2 { print $4 }')
if [ "${free_kb:-0}" -lt $((GB_NEEDED * 1024 * 1024)) ]; then
    echo "warning: $((free_kb / 1024)) MB free beside $target_dir; a cold run needs about $GB_NEEDED GB" >&2
fi
# Incremental caches only pay back on the next edit; a CI run has none.
if [ -n "${CI:-}" ]; then
    export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"
fi

step "toolchain"
if ! command -v cargo >/dev/null || ! command -v rustup >/dev/null; then
    echo "error: cargo and rustup are required (https://rustup.rs)" >&2
    exit 1
fi
for component in rustfmt clippy; do
    if ! rustup component list --installed | grep -q "^$component"; then
        rustup component add "$component"
    fi
done
if ! rustup target list --installed | grep -qx thumbv7em-none-eabihf; then
    rustup target add thumbv7em-none-eabihf
fi

step "python venv (.venv) with maturin, pytest, numpy, gymnasium, the reference MCAP reader and a WebSocket client (live=)"
if ! command -v python3 >/dev/null; then
    echo "error: python3 is required" >&2
    exit 1
fi
if ! python3 -c 'import venv, ensurepip' 2>/dev/null; then
    # Debian's system Python keeps venv in a separate package.
    apt_install python3-venv
fi
[ -x .venv/bin/python ] || python3 -m venv .venv
if ! { [ -x .venv/bin/maturin ] && .venv/bin/python -c 'import pytest, mcap, numpy, gymnasium, websockets' 2>/dev/null; }; then
    .venv/bin/pip install -q 'maturin>=1.16,<2' 'pytest>=7' 'mcap>=1.1' 'numpy>=1.21' 'gymnasium>=1.0' 'websockets>=12'
fi

step "Debian packages for PNG plots and for the firmware in QEMU"
missing=()
command -v pkg-config >/dev/null || missing+=(pkg-config)
pkg-config --exists fontconfig 2>/dev/null || missing+=(libfontconfig1-dev)
command -v fc-list >/dev/null && [ -n "$(fc-list 2>/dev/null | head -n 1)" ] || missing+=(fonts-dejavu-core)
command -v qemu-system-arm >/dev/null || missing+=(qemu-system-arm)
command -v socat >/dev/null || missing+=(socat)
if [ ${#missing[@]} -gt 0 ]; then
    apt_install --no-install-recommends "${missing[@]}"
fi

step "the fuzz and firmware lock files use the workspace's versions of shared crates"
python3 scripts/check-locks.py

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy -D warnings"
cargo clippy --workspace --all-targets -- -D warnings

step "cargo doc (warnings are errors)"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps

# The MSRV the workspace declares (rust-version in Cargo.toml): checked, not
# just claimed. Its own target directory, so the main build stays warm.
msrv=$(sed -n 's/^rust-version = "\(.*\)"/\1/p' Cargo.toml)
step "MSRV: cargo +$msrv check --workspace (libraries and binaries: what a user builds)"
if ! rustup toolchain list | grep -q "^$msrv"; then
    rustup toolchain install "$msrv" --profile minimal
fi
CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}/msrv" cargo "+$msrv" check --workspace --locked

step "sma-model without std for thumbv7em-none-eabihf"
cargo build -p sma-model --no-default-features --target thumbv7em-none-eabihf
cargo build -p sma-model --no-default-features --features serde --target thumbv7em-none-eabihf

step "the no_std protocol and policy tables for thumbv7em-none-eabihf"
cargo build -p sma-daq --no-default-features --target thumbv7em-none-eabihf
cargo build -p sma-policy --no-default-features --target thumbv7em-none-eabihf
cargo build -p sma-rl --no-default-features --target thumbv7em-none-eabihf

step "firmware: fmt, clippy, release build of the core and every board (the QEMU boards' tests are among the ignored ones below; nucleo-f446re is built, not run)"
(
    cd firmware
    cargo fmt --all -- --check
    # clippy and the build from each board's folder, as a user runs them:
    # its .cargo/config.toml (runner) applies there.
    (cd core && cargo clippy --release -- -D warnings)
    for board in mps2-an386 netduinoplus2 nucleo-f446re; do
        (
            cd "boards/$board"
            cargo clippy --release -- -D warnings
            cargo build --release
        )
    done
    # The Nucleo's other clock source builds too.
    (cd boards/nucleo-f446re && cargo clippy --release --features hsi -- -D warnings)
)
# The firmware workspace builds every board into its one target directory
# (binaries named per board), unless CARGO_TARGET_DIR says otherwise.
export SMA_FIRMWARE="${CARGO_TARGET_DIR:-$root/firmware/target}/thumbv7em-none-eabihf/release"

step "cargo test --workspace"
cargo test --workspace

step "the tests that need what a developer may lack (the firmware in QEMU, root for a small tmpfs): cargo test -- --ignored"
cargo test --workspace -- --ignored

step "fuzz: the frame decoder, the table parser and the device, ${FUZZ_SECONDS:-20} s each (cargo fuzz, nightly)"
# libFuzzer needs a nightly compiler; the machine image has one, and a
# machine without it gets the minimal profile.
if ! rustup toolchain list | grep -q '^nightly'; then
    rustup toolchain install nightly --profile minimal
fi
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
(
    cd fuzz
    for target in decode image device; do
        log="${CARGO_TARGET_DIR:-$root/target}/fuzz-$target.log"
        if ! cargo +nightly fuzz run --target-dir "${CARGO_TARGET_DIR:-$root/target}/fuzz" "$target" -- \
            -max_total_time="${FUZZ_SECONDS:-20}" > "$log" 2>&1; then
            tail -n 40 "$log"
            echo "fuzz target $target failed (its input is in fuzz/artifacts/$target)" >&2
            exit 1
        fi
        echo "$target: $(grep -E '^Done' "$log")"
    done
)

step "python: build the module into .venv, run pytest"
(
    # maturin needs the venv active to install into it.
    export VIRTUAL_ENV="$root/.venv" PATH="$root/.venv/bin:$PATH"
    maturin develop -q -m crates/sma-py/Cargo.toml
)
SMA_BIN="${CARGO_TARGET_DIR:-$root/target}/debug/sma" .venv/bin/python -m pytest -q tests/python

step "done; disk used by the build directories"
du -sh "$target_dir" "${CARGO_TARGET_DIR:-$root/firmware/target}" 2>/dev/null | awk '!seen[$2]++' || true

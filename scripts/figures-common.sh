# Sourced (not run) by the scripts that reproduce the docs' figures. From
# the repository root, `build_sma FLAGS...` builds the release binary
# (`cargo build --release -q FLAGS...`) and sets $sma to it; `scratch DIR`
# then makes DIR (a new temporary directory where DIR is empty), enters it
# and sets $dir.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

build_sma() {
    cargo build --release -q "$@"
    sma="${CARGO_TARGET_DIR:-$(pwd)/target}/release/sma"
}

scratch() {
    dir="${1:-$(mktemp -d)}"
    mkdir -p "$dir" && cd "$dir"
}

#!/usr/bin/env python3
"""The fuzz and firmware lock files use the host workspace's versions.

The three packages (host workspace, fuzz/, firmware/) each have a lock
file. A crate that more than one of them uses must resolve to a version
the workspace also uses: the fuzzer and the device then run the codec
(postcard, cobs, crc, heapless, serde) that the host's tests ran.
Prints each disagreement and exits 1; `cargo update -p NAME --precise V`
in the package's directory fixes one.
"""
import sys
import tomllib
from pathlib import Path

# Crates that cannot agree, and why.
ALLOWED = {
    # cortex-m 0.7 -> bare-metal 0.2 -> rustc_version 0.2 -> semver 0.9, a
    # build script of the firmware's; the host has 0.4 / 1.x elsewhere.
    "rustc_version",
    "semver",
    "semver-parser",
    # The NUCLEO-F446RE's embassy: embassy-executor-macros 0.8 takes darling
    # 0.20 (the host has 0.21 through schemars); trait-set, a proc macro of
    # embassy-stm32 0.6, takes syn 1; embassy-stm32 0.6 implements
    # embedded-io 0.7 and rand_core 0.6 as well as 0.9. Build-time macro
    # crates and HAL traits, none of them the codec the host tests.
    "darling",
    "darling_core",
    "darling_macro",
    "syn",
    "embedded-io",
    "rand_core",
}


def versions(lock: Path) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for p in tomllib.loads(lock.read_text())["package"]:
        if "source" in p:  # registry crates only, not the packages' own
            out.setdefault(p["name"], set()).add(p["version"])
    return out


def main() -> int:
    root = Path(__file__).resolve().parent.parent
    host = versions(root / "Cargo.lock")
    bad = []
    for sub in ("fuzz", "firmware"):
        for name, vs in sorted(versions(root / sub / "Cargo.lock").items()):
            if name in host and name not in ALLOWED and not vs <= host[name]:
                bad.append(
                    f"{sub}/Cargo.lock: {name} {', '.join(sorted(vs))}; "
                    f"Cargo.lock: {', '.join(sorted(host[name]))}"
                )
    for line in bad:
        print(line, file=sys.stderr)
    if bad:
        print(f"{len(bad)} crate(s) differ between the lock files", file=sys.stderr)
        return 1
    print("lock files agree on every shared crate")
    return 0


if __name__ == "__main__":
    sys.exit(main())

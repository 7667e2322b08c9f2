"""Speed of the Python module against the Rust it wraps, in one run.

    .venv/bin/python scripts/python-bench.py [path/to/sma]

Times 1e6 tanh updates (`Hysteresis.sweep`) and 1e6 wire holds
(`Wire.trajectory` with one sample per hold) from Python on numpy arrays,
and `sma bench` for the same operations in Rust; prints the ratios.
"""

import json
import os
import subprocess
import sys
import time

import numpy as np

import sma

N = 1_000_000
rng = np.random.default_rng(1)
temps = 20.0 + 90.0 * rng.random(N)
volts = 2.8 * np.sqrt((temps - 20.0) / 90.0)


def best(f, repeat=5):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times)


h = sma.Hysteresis()
sweep_s = best(lambda: h.sweep(temps))
w = sma.Wire()
hold_s = best(lambda: w.trajectory(volts, 15.0, 15.0))

default_bin = os.path.join(os.environ.get("CARGO_TARGET_DIR", "target"), "release", "sma")
sma_bin = sys.argv[1] if len(sys.argv) > 1 else default_bin
out = subprocess.run([sma_bin, "bench", "--json", "-"], check=True, capture_output=True, text=True).stdout
rust = json.loads(out[out.index("{"):])
py_update_ns = sweep_s / N * 1e9
py_hold_ns = hold_s / N * 1e9
print(f"tanh update: Python {py_update_ns:.1f} ns, Rust {rust['tanh_update_ns']:.1f} ns, ratio {py_update_ns / rust['tanh_update_ns']:.2f}")
print(f"wire hold:   Python {py_hold_ns:.1f} ns, Rust {rust['wire_hold_ns']:.1f} ns, ratio {py_hold_ns / rust['wire_hold_ns']:.2f}")

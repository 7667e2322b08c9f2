"""sma.Daq and the Gymnasium environment with port=, against a real
`sma virtual-daq` process on a real pseudo-terminal.

Every test starts its own device at 1000 × real time (a 15 s hold takes
15 ms), so that limits, faults and tables never leak from one test into
another. Waits are on events (a line the device prints, a thread's event,
an exception), never on the clock; durations are compared in device time.
"""

import gc
import json
import math
import os
import queue
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import sma

ROOT = Path(__file__).resolve().parents[2]
TINY_POLICY = ROOT / "crates/sma-policy/tests/data/tiny-policy.json"


@pytest.fixture(scope="module")
def sma_bin():
    path = os.environ.get("SMA_BIN")
    if not path:
        pytest.skip("SMA_BIN is not set: these tests run `sma virtual-daq` (scripts/test.sh sets SMA_BIN)")
    if not os.access(path, os.X_OK):
        pytest.fail(f"SMA_BIN={path} is not an executable sma binary")
    return path


class VirtualDaq:
    """`sma virtual-daq` as a child process: its port from the `device: PATH`
    line it prints first, its standard error collected line by line."""

    def __init__(self, sma_bin, time_scale=1000, preset=None, extra=()):
        extra = (["--preset", preset] if preset else []) + list(extra)
        self.proc = subprocess.Popen(
            [sma_bin, "virtual-daq", "--time-scale", str(time_scale), *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        first = self.proc.stdout.readline()
        if not first.startswith("device: "):
            self.proc.kill()
            raise AssertionError(f"virtual-daq said {first!r}; stderr: {self.proc.stderr.read()}")
        self.port = first.strip().removeprefix("device: ")
        self.lines = queue.Queue()
        threading.Thread(target=self._collect, daemon=True).start()

    def _collect(self):
        for line in self.proc.stderr:
            self.lines.put(line.strip())

    def wait_for(self, text, timeout=30.0):
        """The next line of standard error containing `text` (generous timeout: a hang fails, a slow machine does not)."""
        while True:
            line = self.lines.get(timeout=timeout)
            if text in line:
                return line

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()


@pytest.fixture
def device(sma_bin):
    dev = VirtualDaq(sma_bin)
    yield dev
    dev.kill()


def test_hello_read_sample_and_hold_are_sane(device):
    with sma.Daq(device.port) as d:
        info = d.hello()
        assert info["protocol_version"] == 4
        assert info["board"] == "sma-virtual" and info["simulated"]
        assert {"hold", "stream", "policy_table"} <= set(info["capabilities"])
        assert info["time_scale"] == 1000.0
        assert info["limits"] == {"max_voltage_v": 2.8, "max_temperature_c": 120.0, "watchdog_ms": 1000}
        assert info["ceilings"]["max_temperature_c"] == 150.0
        assert info["port"] == d.port == device.port

        cold = d.read_sample()
        assert cold.voltage_v == 0.0 and not cold.faults and cold.index is None
        assert 15.0 < cold.temperature_c < 30.0
        assert abs(cold.strain_pct) < 0.05 and cold.strain_pct == pytest.approx(cold.strain * 100)
        assert cold.length_mm == pytest.approx(130.0, abs=0.1)

        hot = d.hold(2.8, 30.0)
        assert hot.voltage_v == 2.8 and not hot.holding and not hot.clamped
        assert hot.t_s - cold.t_s >= 30.0  # device time: the hold ran its whole duration
        assert hot.temperature_c > 70.0 and hot.strain_pct > 3.0
        assert hot.length_mm == pytest.approx(130.0 * (1 - hot.strain))
        assert hot.contraction_mm == pytest.approx(130.0 * hot.strain, rel=1e-3)
        # After a hold its voltage stays applied, until the next command.
        assert d.read_sample().voltage_v == 2.8

        cooled = d.hold(0.0, 120.0)
        assert cooled.voltage_v == 0.0
        assert cooled.temperature_c < hot.temperature_c - 20.0 and cooled.strain_pct < 0.5

        row = cooled.to_dict()
        # The fields of the MCAP logs' /sma/samples, and the flags by name.
        assert {"t_s", "voltage_v", "temperature_c", "strain_pct", "length_mm"} <= set(row)
        assert row["strain_pct"] == pytest.approx(cooled.strain_pct)
        assert {"watchdog", "over_temperature", "clamped", "streaming", "holding", "running"} <= set(row)
        assert "Sample(t_s=" in repr(cooled)
    assert d.closed and "closed" in repr(d)


def test_samples_carry_the_measured_current_and_resistance(sma_bin):
    # The Flexinol preset's wire: 2.70 Ω martensitic, 0.85 times that
    # austenitic, no temperature coefficient (sma_model::RigPreset), read
    # through a bench DAQ (12-bit ADCs over 3.3 V, a 20 mA probe at rest:
    # sma_model::ElectricalSensing::BENCH).
    dev = VirtualDaq(sma_bin, preset="flexinol")
    try:
        with sma.Daq(dev.port) as d:
            info = d.hello()
            assert {"measures_voltage", "measures_current"} <= set(info["capabilities"])
            rest = d.read_sample()
            # At rest the probe current flows: the resistance is still read.
            assert rest.voltage_v == 0.0
            assert rest.current_a == pytest.approx(0.02, rel=1e-6)
            assert rest.resistance_ohm == pytest.approx(2.70, rel=0.01)
            cold = d.hold(0.5, 1.0)
            hot = d.hold(2.8, 60.0)
            for s in (cold, hot):
                # The virtual supply is ideal; the current is V / R(ξ, T) of
                # the model, both read within a few counts.
                assert s.measured_voltage_v == pytest.approx(s.voltage_v, abs=5 * 3.3 / 4096)
                assert s.current_a > 0.1
                assert s.resistance_ohm == pytest.approx(s.measured_voltage_v / s.current_a, rel=1e-6)
                row = s.to_dict()
                assert row["current_a"] == s.current_a and row["resistance_ohm"] == s.resistance_ohm
            assert cold.strain_pct < 0.5 and hot.strain_pct > 3.0
            assert cold.resistance_ohm == pytest.approx(2.70, rel=0.01)
            assert hot.resistance_ohm == pytest.approx(0.85 * 2.70, rel=0.01)
            # Streamed samples carry them too.
            with d.stream(10.0) as st:
                x = next(st)
            assert x.current_a == pytest.approx(x.measured_voltage_v / x.resistance_ohm, rel=1e-6)
            d.hold(0.0, 0.0)
    finally:
        dev.kill()


def test_bad_arguments_are_config_errors_naming_the_value(device, tmp_path):
    with pytest.raises(sma.ConfigError, match="timeout_s = 0"):
        sma.Daq(device.port, timeout_s=0)
    with pytest.raises(sma.DeviceError, match="/nonexistent/tty"):
        sma.Daq("/nonexistent/tty")
    with sma.Daq(device.port) as d:
        with pytest.raises(sma.ConfigError, match=r"duration_s = -1"):
            d.hold(1.0, -1.0)
        with pytest.raises(sma.ConfigError, match="voltage_v = NaN"):
            d.hold(math.nan, 1.0)
        with pytest.raises(sma.ConfigError, match="rate_hz = 5000"):
            d.stream(5000.0)
        with pytest.raises(sma.ConfigError, match=r"goal_pct value 1 \(9 %\): outside the range"):
            d.run(9.0)
        with pytest.raises(sma.ConfigError, match=r"rate_hz 5000: must be above 0"):
            d.run(2.0, rate_hz=5000.0)
        with pytest.raises(sma.ConfigError, match=r"max_actions 0: must be in 1"):
            d.run(2.0, max_actions=0)
        with pytest.raises(FileNotFoundError):
            d.flash(tmp_path / "no-such-policy.json")
        assert d.read_sample().voltage_v == 0.0


def test_a_hold_above_the_device_limit_is_refused(device):
    with sma.Daq(device.port) as d:
        with pytest.raises(sma.ConfigError, match=r"voltage_v = 3\.5: outside 0 … 2\.8 V") as e:
            d.hold(3.5, 1.0)
        assert isinstance(e.value, ValueError) and device.port in str(e.value)
        with pytest.raises(sma.ConfigError, match="voltage_v = -0.5"):
            d.hold(-0.5, 1.0)
        # The limit in force is the device's: lowered, it refuses more.
        assert d.set_limits(max_voltage_v=1.5)["max_voltage_v"] == 1.5
        with pytest.raises(sma.ConfigError, match=r"voltage_v = 2: outside 0 … 1\.5 V"):
            d.hold(2.0, 1.0)
        # Nothing was sent: the wire is still at 0 V.
        assert d.read_sample().voltage_v == 0.0
        assert d.hold(1.5, 1.0).voltage_v == 1.5
        # A limit above the board's hard ceiling is refused by the device,
        # named, and leaves the limits as they were.
        with pytest.raises(sma.ConfigError, match="max_voltage_v = 5.*ceiling"):
            d.set_limits(max_voltage_v=5.0)
        assert d.hello()["limits"]["max_voltage_v"] == 1.5


def test_stream_yields_increasing_times_and_stops(device):
    with sma.Daq(device.port) as d:
        # 10 Hz of device time is 10,000 samples a second at 1000 × real time
        # (the virtual link carries 20,000): the host misses some, the
        # counter says which.
        s = d.stream(10.0)
        assert s.rate_hz == 10.0
        got = [next(s) for _ in range(30)]
        assert all(x.streaming for x in got)
        t = np.array([x.t_s for x in got])
        i = np.array([x.index for x in got])
        assert i[0] == 0 and np.all(np.diff(i) >= 1)
        assert np.all(np.diff(t) > 0)
        # One sample per 1/rate of device time; a gap in the counter is a gap in time.
        assert np.allclose(np.diff(t), 0.1 * np.diff(i), atol=2e-6)
        # A hold while streaming: the stream goes on, in device-time order.
        end = d.hold(1.0, 1.0)
        # Samples queued during the hold come first; wait for one after it
        # (bounded only against a stream that never gets there).
        after = []
        for x in s:
            after.append(x)
            if x.t_s > end.t_s or len(after) >= 200_000:
                break
        assert all(b.t_s > a.t_s for a, b in zip(got[-1:] + after, after))
        assert after[-1].t_s > end.t_s, "the stream goes on after the hold"
        s.close()
        assert list(s) == [] and not d.read_sample().streaming

        # Garbage collection stops it too.
        s = d.stream(10.0)
        next(s)
        del s
        gc.collect()
        assert not d.read_sample().streaming

        # A new stream ends the old iterator; closing the Daq ends the new one.
        old = d.stream(10.0)
        new = d.stream(10.0)
        assert list(old) == []
        assert next(new).index == 0
        with d.stream(20.0) as s:
            next(s)
        assert not d.read_sample().streaming
        last = d.stream(20.0)
    assert list(last) == []


def test_flash_and_run_reach_a_goal_on_the_device(device, tmp_path):
    with sma.Daq(device.port) as d:
        assert d.table() is None
        with pytest.raises(sma.DeviceError, match="no policy table"):
            d.run(2.0)
        table = d.flash(str(TINY_POLICY))
        assert table["slot"] == "A" and table["generation"] == 1
        assert table["tolerance_pct"] == pytest.approx(1.0) and table["hold_s"] == 15.0
        assert d.table() == table

        r = d.run(2.0, rate_hz=10.0)
        assert r["reached"], r
        assert r["tolerance_pct"] == pytest.approx(1.0)  # the table's, by default
        assert abs(r["error_pct"]) <= r["tolerance_pct"]
        assert r["final_pct"] == pytest.approx(r["sample"].strain_pct)
        assert 1 <= r["actions"] <= 50 and r["table"] == table
        samples = r["samples"]
        assert len(samples) >= 10 and all(b.t_s > a.t_s for a, b in zip(samples, samples[1:]))
        # As `sma run`: the device is left idle at 0 V.
        after = d.read_sample()
        assert after.voltage_v == 0.0 and not after.running and not after.streaming

        # A sma.Policy object goes the same way, into the other slot.
        policy = sma.Policy.load(str(TINY_POLICY))
        table = d.flash(policy)
        assert table["slot"] == "B" and table["generation"] == 2
        r = d.run(0.5, tolerance_pct=1.0, max_actions=20)
        # Streamed by default, as `sma run` does (the settling time needs it).
        assert r["reached"] and r["actions"] <= 20 and r["stream_rate_hz"] > 0
        assert all(b.t_s > a.t_s for a, b in zip(r["samples"], r["samples"][1:]))

        bad = tmp_path / "bad.json"
        bad.write_text("{not a policy")
        with pytest.raises(sma.PolicyError):
            d.flash(bad)
        assert d.table()["generation"] == 2


def test_the_gym_environment_runs_an_episode_on_the_device(device):
    gym = pytest.importorskip("gymnasium")
    # Limits last until the device resets: the environment must keep to them.
    with sma.Daq(device.port) as d:
        d.set_limits(max_voltage_v=2.0)
    env = gym.make("sma/Wire-v0", port=device.port, max_actions=6, tolerance=0.002)
    try:
        wire = env.unwrapped
        assert wire.daq is not None and wire.max_voltage_v == 2.0
        assert env.action_space.high[0] == np.float32(2.0)
        first, info = env.reset(seed=4)
        obs = first
        assert info["initial_branch"] in ("heating", "cooling")
        assert env.observation_space.contains(obs)
        # Placed by measured holds (Daq.reach) toward the drawn state; with
        # 2.0 V of 2.8 the hot end is not reached, so only the heating side
        # is held to it here (test_reach_places_the_wire_by_measured_holds).
        reached = obs["achieved_goal"][0]
        assert 0.001 <= info["initial_strain"] <= 0.032
        if info["initial_branch"] == "heating":
            assert reached >= info["initial_strain"] - 0.0005 or reached > 0.0, (info, reached)
        steps, done = 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(np.array([2.8], np.float32))
            steps += 1
            assert env.observation_space.contains(obs) and reward in (0.0, -1.0)
            assert info["voltage_v"] == 2.0  # clipped to the device's limit
            done = terminated or truncated
        assert steps <= 6
        assert obs["observation"][2] == np.float32(1.0)  # 2.0 V of 2.0 V
        assert obs["achieved_goal"][0] > first["achieved_goal"][0] or first["achieved_goal"][0] > 0.031  # the wire did contract
        hot = obs["observation"][1] * 100.0
        assert hot > 40.0
        obs, info = env.reset(seed=5)
        assert env.observation_space.contains(obs)
    finally:
        env.close()
    assert wire.daq.closed
    with sma.Daq(device.port) as d:
        assert d.read_sample().voltage_v == 0.0


def test_reach_places_the_wire_by_measured_holds(device):
    with sma.Daq(device.port) as d:
        for strain, branch in [(0.015, "heating"), (0.022, "cooling"), (0.008, "heating")]:
            s = d.reach(strain, branch, hold_s=15.0)
            # The holds step 0.2 °C at a time and stop once the measured
            # strain gets there: just past it, on the branch's side.
            if branch == "heating":
                assert strain <= s.strain < strain + 0.002, (strain, s.strain)
            else:
                assert strain - 0.002 < s.strain <= strain, (strain, s.strain)
        with pytest.raises(sma.ConfigError, match="strain = 0.5"):
            d.reach(0.5)
        with pytest.raises(sma.ConfigError, match="branch must be"):
            d.reach(0.01, "sideways")
        d.hold(0.0, 0.0)


def test_the_simulated_environment_is_unchanged():
    gym = pytest.importorskip("gymnasium")
    env = gym.make("sma/Wire-v0")
    assert env.unwrapped.daq is None
    obs, info = env.reset(seed=0)
    assert info["initial_branch"] in ("heating", "cooling") and 0.001 <= info["initial_strain"] <= 0.032
    env.close()


def test_a_device_killed_mid_hold_is_a_device_error_not_a_hang(device):
    started = threading.Event()

    def kill_during_the_hold():
        started.wait()
        device.proc.kill()

    killer = threading.Thread(target=kill_during_the_hold)
    killer.start()
    # The hold would take an hour of device time (3.6 s): the kill, which
    # can only happen while the hold has released the GIL, ends it. `with`
    # does not hide the hold's DeviceError behind its failing close.
    from_the_hold = []
    with pytest.raises(sma.DeviceError, match=device.port) as e:
        with sma.Daq(device.port) as d:
            d.hold(0.0, 1.0)
            started.set()
            try:
                d.hold(1.0, 3600.0)
            except sma.DeviceError as raised:
                from_the_hold.append(raised)
                raise
    killer.join()
    assert from_the_hold == [e.value] and isinstance(e.value, OSError)


def test_close_leaves_the_wire_at_zero_volts(device):
    d = sma.Daq(device.port)
    # A 5 s watchdog, so that the 0 V read back is close()'s, not the watchdog's
    # (which would latch its flag).
    d.set_limits(watchdog_ms=5000)
    d.hold(2.0, 15.0)
    assert d.read_sample().voltage_v == 2.0
    d.close()
    d.close()  # again: nothing to do
    with pytest.raises(sma.DeviceError, match="closed"):
        d.read_sample()
    with sma.Daq(device.port) as second:
        s = second.read_sample()
        assert s.voltage_v == 0.0 and not s.watchdog and not s.holding
        second.hold(2.0, 15.0)
        s2 = second.stream(10.0)
        next(s2)
    # The same after `with`, streaming, and after garbage collection.
    third = sma.Daq(device.port)
    s = third.read_sample()
    assert s.voltage_v == 0.0 and not s.streaming and not s.watchdog
    third.hold(2.0, 15.0)
    del third
    gc.collect()
    with sma.Daq(device.port) as fourth:
        s = fourth.read_sample()
        assert s.voltage_v == 0.0 and not s.watchdog


def test_a_latched_fault_is_named_and_cleared_only_when_asked(device):
    with sma.Daq(device.port) as d:
        d.set_limits(watchdog_ms=20)
        d.hold(1.0, 0.0)
        # Say nothing: the device trips its watchdog and says so.
        device.wait_for("watchdog")
        s = d.read_sample()
        assert s.watchdog and s.faults == ["watchdog"] and s.voltage_v == 0.0
        with pytest.raises(sma.DeviceError, match="latched.*clear_fault"):
            d.hold(1.0, 1.0)
        d.set_limits(watchdog_ms=1000)
        assert d.clear_fault() == ["watchdog"]
        assert d.hold(1.0, 1.0).voltage_v == 1.0
        assert d.clear_fault() == []


CTRL_C_CHILD = r"""
import json, os, signal, sys, threading
import sma

d = sma.Daq(sys.argv[1])
t0 = d.read_sample().t_s
started = threading.Event()
counted = []

def worker():
    # Python work that can only run while the hold has released the GIL,
    # then Ctrl-C.
    started.wait()
    for i in range(100_000):
        counted.append(i)
    os.kill(os.getpid(), signal.SIGINT)

threading.Thread(target=worker).start()
try:
    started.set()
    d.hold(1.5, 3600.0)
    outcome = "the hold ended by itself"
except KeyboardInterrupt:
    outcome = "KeyboardInterrupt"
s = d.read_sample()
print(json.dumps({"outcome": outcome, "counted": len(counted), "voltage_v": s.voltage_v,
                  "holding": s.holding, "device_s": s.t_s - t0}))
d.close()
"""


def test_ctrl_c_during_a_long_hold_stops_at_zero_volts_and_other_threads_run(device, tmp_path):
    # In a child interpreter, with a real SIGINT: a KeyboardInterrupt in
    # pytest's own process would end the whole session.
    script = tmp_path / "ctrl_c.py"
    script.write_text(CTRL_C_CHILD)
    out = subprocess.run(
        [sys.executable, str(script), device.port], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["outcome"] == "KeyboardInterrupt", r
    assert r["counted"] == 100_000
    assert r["voltage_v"] == 0.0 and not r["holding"]
    # The hour-long hold was cut short (device time).
    assert r["device_s"] < 3600.0, r


def test_learn_and_evaluate_run_on_a_device(device, tmp_path):
    # The session layer of `sma learn --port` and `sma test --port`, from Python.
    p = sma.learn(port=device.port, episodes=3, seed=4)
    p.save(tmp_path / "device.json")
    meta = json.loads((tmp_path / "device.json").read_text())["metadata"]
    assert meta["episodes"] == 3 and meta["plant_actions"] > 0
    r = sma.evaluate(p, port=device.port, cases=2, seed=5)
    assert len(r["cases"]) == 2
    assert all(c["actions"] >= 0 for c in r["cases"])
    # The device was left at 0 V by both.
    with sma.Daq(device.port) as d:
        assert d.read_sample().voltage_v == 0.0


def test_learn_and_evaluate_refuse_a_device_without_a_position_sensor(sma_bin):
    # Its samples' strain is NaN: both close their loop on it, so both
    # refuse by name before driving the wire.
    dev = VirtualDaq(sma_bin, time_scale=5000, extra=["--no-position"])
    try:
        with sma.Daq(dev.port) as d:
            assert math.isnan(d.read_sample().strain)
        with pytest.raises(sma.DeviceError, match="reports no position"):
            sma.learn(port=dev.port, episodes=2, seed=4)
        p = sma.learn(episodes=200, seed=4)
        with pytest.raises(sma.DeviceError, match="needs a position sensor"):
            sma.evaluate(p, port=dev.port, cases=2, seed=5)
        with sma.Daq(dev.port) as d:
            assert d.read_sample().voltage_v == 0.0
    finally:
        dev.kill()


def test_learn_on_a_port_that_is_not_there_is_a_device_error(tmp_path):
    missing = str(tmp_path / "no-such-port")
    with pytest.raises(sma.DeviceError, match="no-such-port"):
        sma.learn(port=missing, episodes=1)
    with pytest.raises(sma.ConfigError, match=r"^episodes 0: must be at least 1"):
        sma.learn(port=missing, episodes=0)


def run_keys(r):
    """The keys of a run report and of each goal in it (Python's extras aside)."""
    return set(r) - {"sample", "samples"}, [set(g) for g in r["goals"]]


def test_daq_run_reports_what_sma_run_reports(sma_bin, tmp_path):
    # Two fresh devices, the same table and goals: one through `sma run
    # --json`, one through Daq.run, from the one session function. The
    # device's timing is its own (it runs in real time), so the report's
    # shape and its deterministic fields must agree, and the measured ones
    # must be measured in both.
    reports = []
    for front_end in ("cli", "python"):
        dev = VirtualDaq(sma_bin)
        try:
            if front_end == "cli":
                subprocess.run(
                    [sma_bin, "flash", "--policy", str(TINY_POLICY), "--port", dev.port, "--quiet"],
                    check=True, capture_output=True,
                )
                out = tmp_path / "run.json"
                subprocess.run(
                    [sma_bin, "run", "--port", dev.port, "--goal", "2.0,0.5", "--json", str(out)],
                    check=True, capture_output=True,
                )
                reports.append(json.loads(out.read_text()))
            else:
                with sma.Daq(dev.port) as d:
                    d.flash(str(TINY_POLICY))
                    reports.append(d.run([2.0, 0.5]))
        finally:
            dev.kill()
    cli, py = reports
    assert run_keys(cli) == run_keys(py)
    for r in (cli, py):
        assert r["reached"] and r["reached_count"] == 2 and r["goals_planned"] == 2, r
        for g in r["goals"]:
            # Measured from the device's own start of the run, streamed by default.
            assert g["device_time_s"] > 0 and g["ended_s"] > g["started_s"], g
            assert g["settle_s"] is not None and 0 <= g["settle_s"] <= g["device_time_s"], g
            assert g["peak_temperature_c"] > 15, g
        assert r["mean_settle_s"] is not None and r["p95_settle_s"] >= r["mean_settle_s"] - 1e-12
        assert r["stream_rate_hz"] > 0
    for key in ("goal_pct", "tolerance_pct", "table", "max_temperature_c", "stream_rate_hz"):
        assert cli[key] == py[key], key
    assert [g["goal_pct"] for g in cli["goals"]] == [g["goal_pct"] for g in py["goals"]] == [2.0, 0.5]
    # The top level carries the last goal's fields.
    assert py["final_pct"] == py["goals"][-1]["final_pct"]
    assert py["sample"].strain_pct == pytest.approx(py["final_pct"])


def test_evaluate_on_a_device_reports_what_sma_test_port_reports(sma_bin, tmp_path):
    # The same session function over a pty: two fresh devices (each holds
    # in device time, so the wire's states are the same), the same policy,
    # cases and seed, through `sma test --port --json` and sma.evaluate(port=).
    reports = []
    for front_end in ("cli", "python"):
        dev = VirtualDaq(sma_bin)
        try:
            if front_end == "cli":
                out = tmp_path / "test.json"
                subprocess.run(
                    [sma_bin, "test", "--policy", str(TINY_POLICY), "--port", dev.port,
                     "--cases", "3", "--seed", "5", "--json", str(out), "--quiet"],
                    check=True, capture_output=True,
                )
                reports.append(json.loads(out.read_text()))
            else:
                reports.append(sma.evaluate(sma.Policy.load(str(TINY_POLICY)), port=dev.port, cases=3, seed=5))
        finally:
            dev.kill()
    cli, py = reports
    # Where each case lies on a device's clock depends on when the session
    # started on it: present and in order in both, not compared.
    for r in reports:
        times = [(c.pop("started_s"), c.pop("ended_s")) for c in r["cases"]]
        assert all(0 < s <= e for s, e in times), times
        assert all(a[1] < b[0] for a, b in zip(times, times[1:])), times
    # Settle times are differences of device times from that start: equal but for the last bits.
    assert json.loads(json.dumps(cli), parse_float=lambda x: round(float(x), 9)) == json.loads(
        json.dumps(py), parse_float=lambda x: round(float(x), 9))
    assert len(py["cases"]) == 3 and py["device"]["name"] and py["cases_planned"] == 3


def test_evaluate_closes_its_loop_on_the_wires_resistance(sma_bin, tmp_path):
    # A map fitted by `sma fit --sensor` to a record of a preset wire; then
    # sma.evaluate on the estimate, with the transducer off (nothing of it
    # in the report) and refusals by name.
    rec, m = tmp_path / "rec.mcap", tmp_path / "map.json"
    dev = VirtualDaq(sma_bin, time_scale=2000, extra=["--preset", "flexinol"])
    try:
        subprocess.run(
            [sma_bin, "sim", "--port", dev.port, "--plan", "forc", "--sample", "1",
             "--log", str(rec)], check=True, capture_output=True)
    finally:
        dev.kill()
    subprocess.run(
        [sma_bin, "fit", "--data", str(rec), "--model", "tanh", "--sensor",
         "resistance+temperature", "--sensing-out", str(m)], check=True, capture_output=True)
    sensing = json.loads(m.read_text())
    with pytest.raises(sma.ConfigError, match="resistance"):
        sma.evaluate(controller="inverse", sensor="resistance", sensing=sensing, cases=1)
    with pytest.raises(sma.ConfigError, match="sensor must be"):
        sma.evaluate(controller="inverse", sensor="laser", cases=1)
    dev = VirtualDaq(sma_bin, time_scale=2000, extra=["--preset", "flexinol", "--no-position"])
    try:
        with pytest.raises(sma.ConfigError, match="no resistance-to-strain map"):
            sma.evaluate(controller="inverse", port=dev.port, sensor="resistance+temperature",
                         cases=1)
        r = sma.evaluate(controller="inverse", port=dev.port, sensor="resistance+temperature",
                         sensing=m.read_text(), goals_pct=[1.0], initial_pct=[0.5],
                         branch="heating", tolerance_pct=0.1, seed=3)
        (case,) = r["cases"]
        assert math.isfinite(case["final_pct"]), case
        assert "measured_final_pct" not in case and "measured_success_rate" not in r, r
        with sma.Daq(dev.port) as d:
            assert d.read_sample().voltage_v == 0.0
    finally:
        dev.kill()

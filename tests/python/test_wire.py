"""The `sma` Python module, in a real interpreter, against the physics and
against the `sma` command line for the same inputs."""

import csv
import io
import os
import subprocess

import pytest

import sma


def test_full_actuation_and_relaxation():
    wire = sma.Wire()
    assert wire.model == "tanh"
    hot = wire.hold(2.8, 15.0)
    assert hot.strain_pct > 3.29
    assert 99.0 < hot.temperature_c < 100.5
    assert hot.length_m == pytest.approx(0.130 * (1 - hot.strain), abs=1e-15)
    cold = wire.hold(0.0, 15.0)
    assert cold.strain_pct < 0.05
    assert cold.time_s == 30.0


def test_sampled_hold_ends_where_a_single_hold_does():
    a, b = sma.Wire(), sma.Wire()
    samples = a.hold_sampled(1.9, 15.0, 0.1)
    assert len(samples) == 150
    end = b.hold(1.9, 15.0)
    assert samples[-1].temperature_c == pytest.approx(end.temperature_c, abs=1e-9)
    assert samples[-1].strain == pytest.approx(end.strain, abs=1e-12)
    temps = [s.temperature_c for s in samples]
    assert temps == sorted(temps), "temperature rises monotonically under a held voltage"


def test_preisach_and_parameters():
    w = sma.Wire(model="preisach", a_f_c=78.0)
    assert dict(w.config())["preisach.a_f_c"] == 78.0
    w.reset_martensite(21.0)
    assert w.hold(0.0, 15.0).strain_pct == 0.0
    s = w.hold(2.8, 15.0)
    assert s.strain_pct == pytest.approx(3.3, abs=1e-9)
    assert "preisach" in repr(w)
    assert "strain_pct" in repr(s)
    # Twice the length at the same resistance: the same power over twice the
    # surface, so the steady-state rise halves.
    long = sma.Wire(length_m=0.26)
    rise = long.steady_state_c(2.8) - 21.0
    assert rise == pytest.approx((sma.Wire().steady_state_c(2.8) - 21.0) / 2)
    assert long.state.length_m == pytest.approx(0.26, rel=1e-3)


def test_bad_input_raises_and_names_the_argument():
    with pytest.raises(TypeError, match="spring_constant"):
        sma.Wire(spring_constant=1.0)
    with pytest.raises(ValueError, match="wire.length_m"):
        sma.Wire(length_m=-1.0)
    with pytest.raises(ValueError, match="preisach.a_f_c"):
        sma.Wire(a_f_c=40.0)
    with pytest.raises(ValueError, match="model"):
        sma.Wire(model="spring")
    w = sma.Wire()
    with pytest.raises(ValueError, match="duration_s"):
        w.hold(1.0, -1.0)
    with pytest.raises(ValueError, match="voltage_v"):
        w.hold(float("nan"), 1.0)
    with pytest.raises(ValueError, match="temperature_c"):
        w.reset_austenite(float("inf"))


def test_defaults_match_the_cli_config():
    keys = dict(sma.default_config())
    assert keys["wire.length_m"] == 0.13
    assert keys["supply.max_voltage_v"] == 2.8
    assert keys["preisach.m_s_c"] == 60.0


def sma_binary():
    path = os.environ.get("SMA_BIN")
    if not path:
        pytest.fail("SMA_BIN must point at the sma binary (the README's test command sets it)")
    return path


@pytest.mark.parametrize("model", ["tanh", "preisach"])
def test_agrees_with_the_cli(model):
    out = subprocess.run(
        [sma_binary(), "sim", "--voltages", "0,2.8,1.2,1.9,0", "--hold", "15", "--sample", "0.5",
         "--model", model, "--csv", "-"],
        check=True, capture_output=True, text=True,
    ).stdout
    rows = list(csv.DictReader(io.StringIO(out)))
    wire = sma.Wire(model=model)
    states = [wire.state]
    for v in [0.0, 2.8, 1.2, 1.9, 0.0]:
        states += wire.hold_sampled(v, 15.0, 0.5)
    assert len(rows) == len(states)
    for row, s in zip(rows, states):
        assert float(row["t_s"]) == pytest.approx(s.time_s, abs=1e-6)
        assert float(row["temperature_c"]) == pytest.approx(s.temperature_c, abs=1e-6)
        assert float(row["strain_pct"]) == pytest.approx(s.strain_pct, abs=1e-6)
        assert float(row["length_mm"]) == pytest.approx(s.length_m * 1e3, abs=1e-6)

"""`sma.Assembly`: the wire assemblies of `sma_model::assembly`
(docs/assemblies.md) from Python, with numpy trajectories, faults as
fields and bad input refused by name with nothing moved."""

import numpy as np
import pytest

import sma


@pytest.mark.parametrize(
    "preset, wires, stress_mpa",
    # The table of docs/assemblies.md (`cargo run -p sma-model --release --example assemblies`).
    [("weight", 1, 120.0), ("spring", 1, 114.7), ("pair", 2, 60.0), ("platform", 3, 114.7)],
)
def test_each_preset_starts_at_its_documented_stress(preset, wires, stress_mpa):
    a = sma.Assembly(preset)
    s = a.state()
    assert a.preset == preset and a.wires == wires
    assert s["stress_mpa"].shape == (wires,)
    assert s["stress_mpa"] == pytest.approx(np.full(wires, stress_mpa), abs=0.05)
    assert not s["slack"].any() and not s["overload"].any() and not s["unsolved"]
    assert s["martensite_fraction"] == pytest.approx(np.ones(wires), abs=1e-3)
    assert "Assembly('" + preset in repr(a)


def test_heating_one_wire_of_the_pair_pulls_the_joint_and_loads_the_other():
    pair = sma.Assembly("pair")
    rest = pair.state()
    s = pair.step([2.8, 0.0], 5.0)
    assert s["time_s"] == pytest.approx(5.0)
    assert s["position_m"] > 2e-3  # toward wire 0 (A): 2.3 mm in docs/assemblies.md
    assert s["stress_mpa"][1] > 130.0 > rest["stress_mpa"][1]
    # One line: the same force in both wires.
    assert s["force_n"][0] == pytest.approx(s["force_n"][1]) == pytest.approx(s["load_force_n"])
    assert s["martensite_fraction"][0] < 0.01 < 0.99 < s["martensite_fraction"][1]
    assert s["energy_j"][0] > 0 and s["energy_j"][1] == 0
    # And back: heating B pulls the joint past the middle the other way.
    assert pair.step([0.0, 2.8], 10.0)["position_m"] < -2e-3


def test_simulate_is_the_steps_in_turn_as_numpy_trajectories():
    volts = np.zeros((40, 2))
    volts[:20, 0] = 2.8
    volts[20:, 1] = 2.0
    a, b = sma.Assembly("pair"), sma.Assembly("pair")
    t = a.simulate(volts, 0.1)
    assert t["time_s"] == pytest.approx(np.arange(1, 41) * 0.1)
    for key in ("strain", "temperature_c", "stress_mpa", "force_n", "martensite_fraction", "length_m",
                "energy_j", "slack", "overload"):
        assert t[key].shape == (40, 2), key
    for key in ("position_m", "tilt_x_rad", "tilt_y_rad", "load_force_n", "unsolved"):
        assert t[key].shape == (40,), key
    assert t["slack"].dtype == np.bool_
    stepped = [b.step(v, 0.1) for v in volts]
    assert t["position_m"] == pytest.approx([s["position_m"] for s in stepped], abs=0)
    assert t["stress_mpa"] == pytest.approx(np.array([s["stress_mpa"] for s in stepped]), abs=0)
    assert a.state()["position_m"] == t["position_m"][-1]
    # The joint rose while A was heated and came back while B was.
    assert t["position_m"][19] > 1e-3 and t["position_m"][-1] < t["position_m"][19] - 1e-3


def test_the_platform_tilts_toward_the_heated_wire_and_rises_with_all_three():
    # Wire 0 is at 90° (the +y side): heated, it lifts that side.
    p = sma.Assembly("platform")
    t = p.simulate(np.tile([2.8, 0.0, 0.0], (50, 1)), 0.1)
    assert t["tilt_x_rad"][-1] > 0.01 and abs(t["tilt_y_rad"][-1]) < 1e-9
    # Wires 1 and 2 (210°, 330°) alike: the +y side goes down, no y tilt.
    q = sma.Assembly("platform").step([0.0, 2.8, 2.8], 5.0)
    assert q["tilt_x_rad"] < -0.01 and abs(q["tilt_y_rad"]) < 1e-9
    # All three: it rises level.
    r = sma.Assembly("platform").step([2.8, 2.8, 2.8], 5.0)
    assert r["position_m"] > 2e-3 and abs(r["tilt_x_rad"]) < 1e-9 and abs(r["tilt_y_rad"]) < 1e-9


def test_one_wire_takes_a_flat_array_and_is_the_single_wire_under_its_weight():
    w = sma.Assembly("weight")
    t = w.simulate(np.full(300, 2.8), 0.05)
    assert t["strain"].shape == (300, 1)
    # Contracted by the thesis wire's stroke, less its elastic stretch.
    assert 0.029 < t["strain"][-1, 0] < sma.Wire().hold(2.8, 15.0).strain
    assert w.step(0.0, 30.0)["strain"][0] < 0.005


def test_overload_and_slack_are_fields_not_exceptions():
    a = sma.Assembly("pair", max_stress_mpa=100.0)
    s = a.step([2.8, 0.0], 5.0)
    assert s["overload"].all() and not s["slack"].any()
    f = a.faults
    assert f["overload"] == [True, True] and f["text"] == "wire 0 overloaded, wire 1 overloaded"
    # Cooled back to 61 MPa: a hold that starts overloaded flags it...
    assert a.step([0.0, 0.0], 30.0)["overload"].all()
    # ...one that stays below the limit does not, but the flags stay latched.
    rest = a.step([0.0, 0.0], 1.0)
    assert not rest["overload"].any() and rest["stress_mpa"] == pytest.approx([60.9, 60.9], abs=0.1)
    assert a.faults["overload"] == [True, True]
    a.clear_faults()
    assert a.faults == {"slack": [False, False], "overload": [False, False], "unsolved": False, "text": "none"}
    # A span shorter than the two wires at rest: both hang slack, no force.
    slack = sma.Assembly("pair", config={"pair.span_m": 0.25}).state()
    assert slack["slack"].all() and (slack["stress_mpa"] == 0).all()


def test_config_and_overrides_by_key():
    a = sma.Assembly("platform", radius_m=0.04, config={"mechanics.max_stress_mpa": 200.0})
    cfg = dict(a.config())
    assert cfg["platform.radius_m"] == 0.04 and cfg["mechanics.max_stress_mpa"] == 200.0
    assert set(cfg) == set(sma.Assembly.KEYS)
    # A bare name is the preset's own section's: weight_n is the spring's on a hanging wire.
    assert dict(sma.Assembly("spring", weight_n=2.0).config())["spring.weight_n"] == 2.0


def test_bad_input_is_refused_by_name_and_nothing_moves():
    with pytest.raises(sma.ConfigError, match="not 'triangle'"):
        sma.Assembly("triangle")
    with pytest.raises(sma.ConfigError, match="pair.span_m"):
        sma.Assembly("pair", span_m=-1.0)
    with pytest.raises(sma.ConfigError, match="mechanics.max_stress_mpa"):
        sma.Assembly("pair", config={"mechanics.max_stress_mpa": 5000.0})
    with pytest.raises(TypeError, match="unknown key 'bogus'"):
        sma.Assembly("pair", bogus=1.0)
    with pytest.raises(TypeError, match="must be a number"):
        sma.Assembly("pair", span_m="long")
    a = sma.Assembly("pair")
    before = a.state()
    for volts, match in [
        (np.zeros((3, 3)), r"shape \[3, 3\]: the pair assembly takes \(steps, 2\)"),
        (np.zeros(3), r"shape \[3\]"),
        ([[0.0, 1.0], [np.nan, 0.0]], r"voltages_v\[1, 0\] is NaN"),
        ([[0.0, 1.0], [0.0, -1.0]], r"voltages_v\[1, 1\] is -1"),
        ("volts", "voltages_v: not an array of numbers"),
    ]:
        with pytest.raises(sma.ConfigError, match=match):
            a.simulate(volts, 0.1)
    with pytest.raises(sma.ConfigError, match="dt_s 0"):
        a.simulate(np.ones((5, 2)), 0.0)
    with pytest.raises(sma.ConfigError, match="dt_s NaN"):
        a.step([1.0, 0.0], float("nan"))
    with pytest.raises(sma.ConfigError, match="takes 2 voltage"):
        a.step([1.0], 1.0)
    with pytest.raises(sma.ConfigError, match=r"voltages_v\[0\] is inf"):
        a.step([float("inf"), 0.0], 1.0)
    after = a.state()
    assert after["time_s"] == before["time_s"] == 0.0
    assert after["position_m"] == before["position_m"]

"""`sensor=` in the Gymnasium environment and in `sma.learn(port=…)`: the
loop closed on the wire's own resistance (docs/self-sensing.md), against
real `sma virtual-daq` processes serving the Flexinol preset (a wire that
is not the learner's model, read through a bench DAQ's ADCs, shunt and
noise). The maps are fitted by `sma fit --sensor` to a record of that
preset, as a user would make them."""

import json
import math
import subprocess

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sma
from test_daq import VirtualDaq, sma_bin  # noqa: F401 (fixture)

SENSORS = ("resistance", "resistance+temperature")


def fitted(sma_bin, d, extra):
    """A map of each resistive sensor, fitted by `sma fit --sensor` to one
    FORC record of the wire `sma virtual-daq *extra` serves."""
    rec = d / "rec.mcap"
    dev = VirtualDaq(sma_bin, time_scale=2000, extra=extra)
    try:
        subprocess.run(
            [sma_bin, "sim", "--port", dev.port, "--plan", "forc", "--sample", "1", "--log", str(rec)],
            check=True, capture_output=True)
    finally:
        dev.kill()
    out = {}
    for sensor in SENSORS:
        m = d / f"{sensor}.json"
        subprocess.run(
            [sma_bin, "fit", "--data", str(rec), "--model", "tanh", "--sensor", sensor,
             "--sensing-out", str(m)], check=True, capture_output=True)
        out[sensor] = json.loads(m.read_text())
    return out


@pytest.fixture(scope="module")
def maps(sma_bin, tmp_path_factory):
    """Maps of the Flexinol preset's wire."""
    return fitted(sma_bin, tmp_path_factory.mktemp("maps"), ["--preset", "flexinol"])


@pytest.fixture(scope="module")
def exact(sma_bin, tmp_path_factory):
    """A wire without noise, read exactly (`--electrical exact`), whose
    resistance drops by 15 % through the transformation: the same seed and
    actions give the same observations, as `check_env` asks. Its
    `virtual-daq` arguments and maps."""
    d = tmp_path_factory.mktemp("exact")
    cfg = d / "wire.toml"
    cfg.write_text("[physics]\naustenite_resistance_ratio = 0.85\n")
    extra = ["--config", str(cfg), "--electrical", "exact"]
    return extra, fitted(sma_bin, d, extra)


@pytest.fixture
def flexinol(sma_bin):
    dev = VirtualDaq(sma_bin, time_scale=2000, preset="flexinol")
    yield dev
    dev.kill()


@pytest.fixture
def no_position(sma_bin):
    """The preset wire on a self-sensing board: every sample's strain is NaN."""
    dev = VirtualDaq(sma_bin, time_scale=2000, preset="flexinol", extra=["--no-position"])
    yield dev
    dev.kill()


def test_a_resistive_sensor_is_refused_by_name_before_anything_starts(maps, tmp_path):
    missing = str(tmp_path / "no-such-port")
    with pytest.raises(ValueError, match=r"sensor='resistance'.*give port="):
        gym.make("sma/Wire-v0", sensor="resistance", sensing=maps["resistance"])
    # Refused before the port is opened: a port that is not there is not
    # what the error is about.
    with pytest.raises(ValueError, match=r"sensor='resistance\+temperature': sensing \(not given\) has no resistance-to-strain map"):
        sma.env.WireEnv(port=missing, sensor="resistance+temperature")
    with pytest.raises(ValueError, match="calibrated for sensor='resistance'"):
        sma.env.WireEnv(port=missing, sensor="resistance+temperature", sensing=maps["resistance"])
    with pytest.raises(ValueError, match="not 'laser'"):
        sma.env.WireEnv(port=missing, sensor="laser")
    with pytest.raises(ValueError, match="sensing: not a resistance-to-strain map"):
        sma.env.WireEnv(port=missing, sensor="resistance", sensing={"sensor": "resistance"})
    with pytest.raises(ValueError, match=r"sensor='resistance'.*give port="):
        sma.learn(episodes=1, sensor="resistance", sensing=maps["resistance"])
    with pytest.raises(ValueError, match="no resistance-to-strain map"):
        sma.learn(port=missing, episodes=1, sensor="resistance")


@pytest.mark.parametrize("sensor", ("position", *SENSORS))
def test_check_env_passes_in_each_mode(sma_bin, exact, sensor):
    extra, fits = exact
    # A resistive sensor on a board without the position sensor.
    extra = extra + ([] if sensor == "position" else ["--no-position"])
    dev = VirtualDaq(sma_bin, time_scale=2000, extra=extra)
    try:
        env = sma.env.WireEnv(port=dev.port, sensor=sensor, sensing=fits.get(sensor), max_actions=4,
                              austenite_resistance_ratio=0.85)
        try:
            assert env.sensor == sensor and (env.plant is None) == (sensor == "position")
            check_env(env, skip_render_check=True)
        finally:
            env.close()
    finally:
        dev.kill()


@pytest.mark.parametrize("sensor", SENSORS)
def test_an_episode_without_a_position_sensor_follows_the_estimate(maps, no_position, sensor):
    # Had any observation, reward or reset read the position channel, it
    # would be NaN here: every strain the agent sees is the map's.
    env = gym.make("sma/Wire-v0", port=no_position.port, sensor=sensor, sensing=maps[sensor],
                   max_actions=5, tolerance=0.001)
    try:
        obs, info = env.reset(seed=3)
        assert env.observation_space.contains(obs)
        assert obs["achieved_goal"][0] == np.float32(info["estimated_strain"])
        assert "measured_strain" not in info
        # The reset placed the wire where the draw says, as estimated.
        assert abs(info["estimated_strain"] - info["initial_strain"]) < 0.003, info
        assert info["estimated_strain"].shape == () and info["temperature_c"].dtype == np.float64
        strains = []
        for v in (2.8, 2.8, 0.0):
            obs, reward, terminated, truncated, info = env.step(np.array([v], np.float32))
            assert env.observation_space.contains(obs) and reward in (0.0, -1.0)
            assert obs["achieved_goal"][0] == np.float32(info["estimated_strain"])
            assert math.isfinite(info["temperature_c"]) and "measured_strain" not in info
            strains.append(info["estimated_strain"])
        # Heated at the supply limit the wire contracts past 3 %; cooled, it relaxes.
        assert strains[1] > 0.03 and strains[2] < strains[1] - 0.01, strains
    finally:
        env.close()
    with sma.Daq(no_position.port) as d:
        assert d.read_sample().voltage_v == 0.0


def test_the_position_sensor_only_scores_and_a_wrong_offset_moves_only_it(maps, flexinol):
    # The transducer's zero deliberately off by 100 counts (0.1 mm at the
    # default 1 µm a count: 0.077 % of the 130 mm wire): what the position
    # channel says moves, the observation must not.
    sensor = "resistance+temperature"
    env = sma.env.WireEnv(port=flexinol.port, sensor=sensor, sensing=maps[sensor], max_actions=4,
                          position_zero_counts=100.0)
    try:
        obs, info = env.reset(seed=1)
        gaps = []
        for v in (1.2, 2.8, 0.0):
            obs, reward, terminated, truncated, info = env.step(np.array([v], np.float32))
            assert obs["achieved_goal"][0] == np.float32(info["estimated_strain"])
            assert math.isfinite(info["measured_strain"])
            gaps.append(info["measured_strain"] - info["estimated_strain"])
        # The measured strain sits off the estimate by about the offset
        # (within the map's own error of a few hundredths of a percent).
        mm = dict(sma.default_config())["sensors.position_mm_per_count"]
        offset = 100.0 * mm / 130.0
        assert all(abs(abs(g) - offset) < 0.0004 for g in gaps), (gaps, offset)
    finally:
        env.close()


def test_learn_on_the_wires_resistance_says_its_sensor(maps, no_position, tmp_path):
    sensor = "resistance+temperature"
    p = sma.learn(port=no_position.port, episodes=3, seed=4, sensor=sensor, sensing=maps[sensor])
    assert p.sensor == sensor
    assert p.sensing == maps[sensor]
    p.save(tmp_path / "p.json")
    meta = json.loads((tmp_path / "p.json").read_text())["metadata"]
    assert meta["episodes"] == 3 and meta["plant_actions"] > 0
    assert meta["sensing"]["sensor"] == sensor
    # The policy carries its map: the environment reads it from there.
    env = sma.env.WireEnv(port=no_position.port, sensor=sensor, sensing=p, max_actions=2)
    try:
        obs, info = env.reset(seed=2)
        assert env.observation_space.contains(obs)
    finally:
        env.close()
    # Position-sensed policies say so too.
    assert sma.learn(episodes=2, seed=1).sensor == "position"
    assert sma.learn(episodes=2, seed=1).sensing is None

"""`sma/Pair-v0` (the antagonistic pair, `sma_rl::pair::PairPlant`: the
plant of `sma learn --assembly pair`) and `sma/Platform-v0` (the platform
on three wires of `sma.Assembly`) as goal-conditioned Gymnasium
environments, with a real interpreter."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sma


def test_registered_beside_the_wire():
    assert {"sma/Wire-v0", "sma/Pair-v0", "sma/Platform-v0"} <= set(gym.registry)
    assert isinstance(gym.make("sma/Pair-v0").unwrapped, sma.env.PairEnv)
    assert isinstance(gym.make("sma/Platform-v0").unwrapped, sma.env.PlatformEnv)


@pytest.mark.parametrize("kw", [{}, {"dwell_s": 0.3}])
def test_check_env_passes(kw):
    env = sma.env.PairEnv(max_actions=5, **kw)
    check_env(env, skip_render_check=True)


def test_the_signed_voltage_heats_one_wire_and_moves_the_joint_its_way():
    env = gym.make("sma/Pair-v0")
    obs, info = env.reset(seed=1, options={"initial": 0.0, "goal": 0.01, "branch": "heating"})
    assert obs["achieved_goal"][0] == pytest.approx(0.0, abs=1e-5)
    assert obs["desired_goal"][0] == np.float32(0.01)
    assert info["initial_branch"] == "heating" and info["energy_j"] > 0
    up = env.step(np.array([2.0], np.float32))
    obs, reward, terminated, truncated, info = up
    assert obs["achieved_goal"][0] > 0.005 and info["position_m"] > 0.6e-3
    # Wire A is the hot one, and the line's force is one: both stresses agree.
    assert info["temperature_c"][0] > 50 > info["temperature_c"][1]
    assert info["stress_mpa"][0] == pytest.approx(info["stress_mpa"][1])
    assert not any(info["slack"]) and not any(info["overload"]) and info["energy_j"] > 0
    assert obs["observation"][5] == pytest.approx(2.0 / 2.8)
    obs, *_ , info = env.step(np.array([-2.8], np.float32))
    assert obs["achieved_goal"][0] < -0.005 and info["temperature_c"][1] > 50
    # Out of the box: clipped to the supply.
    *_, info = env.step(np.array([100.0], np.float32))
    assert info["voltage_v"] == 2.8


def test_an_episode_ends_at_the_goal():
    env = sma.env.PairEnv()
    obs, info = env.reset(seed=0, options={"initial": 0.004, "goal": 0.004})
    assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"]) == 0.0
    # Holding the voltage that placed the joint keeps it there: at the goal.
    u = info["voltage_v"]
    assert 0 < u < 2.8
    obs, reward, terminated, truncated, _ = env.step(np.array([u], np.float32))
    assert reward == 0.0 and terminated and not truncated
    # And far from it: -1, cut after max_actions.
    env = sma.env.PairEnv(max_actions=2)
    env.reset(seed=0, options={"initial": -0.01, "goal": 0.01, "branch": "cooling"})
    results = [env.step(np.array([-2.8], np.float32)) for _ in range(2)]
    assert [r[1] for r in results] == [-1.0, -1.0]
    assert [r[3] for r in results] == [False, True] and not any(r[2] for r in results)
    # Vectorized, as hindsight relabelling needs.
    r = env.compute_reward(np.array([[0.0], [0.001], [0.0004]]), np.zeros((3, 1)))
    assert r.tolist() == [0.0, -1.0, 0.0]


def test_resets_draw_in_the_goal_range_and_repeat_with_the_seed():
    env = sma.env.PairEnv()
    lo, hi = env.goal_range
    assert -0.02 < lo < -0.01 and 0.01 < hi < 0.02  # about ±1.4 % of the 130 mm wire
    draws = [env.reset(seed=s)[1]["initial_position"] for s in range(6)]
    assert all(lo <= x <= hi for x in draws) and len(set(draws)) == 6
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    assert (a["observation"] == b["observation"]).all()


def test_bad_input_is_refused_by_name():
    env = sma.env.PairEnv()
    env.reset(seed=0)
    for bad, match in [
        (np.array([1.0, 0.0], np.float32), r"shape \(2,\)"),
        (np.zeros((0,), np.float32), r"shape \(0,\)"),
        (np.array([np.nan], np.float32), "action nan: the signed voltage must be a finite"),
        (np.array([np.inf], np.float32), "action inf"),
    ]:
        with pytest.raises(sma.ConfigError, match=match):
            env.step(bad)
    with pytest.raises(sma.ConfigError, match=r"options\['goal'\] 0.5: outside the goal range"):
        env.reset(options={"goal": 0.5})
    with pytest.raises(sma.ConfigError, match=r"unknown key\(s\) \['start'\]"):
        env.reset(options={"start": 0.0})
    with pytest.raises(sma.ConfigError, match="branch must be 'heating' or 'cooling', not 'up'"):
        env.reset(options={"initial": 0.0, "branch": "up"})
    with pytest.raises(sma.ConfigError, match="tolerance 0"):
        sma.env.PairEnv(tolerance=0)
    with pytest.raises(sma.ConfigError, match="dwell_s -1"):
        sma.env.PairEnv(dwell_s=-1)
    with pytest.raises(sma.ConfigError, match="supply.max_voltage_v"):
        sma.env.PairEnv(max_voltage_v=-2.8)
    with pytest.raises(sma.ConfigError, match="hold_s"):
        sma.env.PairEnv(hold_s=0.0)


def test_platform_check_env_passes():
    check_env(sma.env.PlatformEnv(max_actions=5), skip_render_check=True)


def test_the_platform_tilts_toward_its_heated_wires():
    env = gym.make("sma/Platform-v0")
    env.reset(seed=0, options={"initial_v": [0, 0, 0], "goal_deg": [0, 0]})
    # Wire 0 (90°, the +y side) lifts its side: +θx, no θy.
    obs, *_, info = env.step(np.array([2.8, 0, 0], np.float32))
    assert info["tilt_deg"][0] > 3.0 and abs(info["tilt_deg"][1]) < 1e-6
    assert obs["achieved_goal"] == pytest.approx(info["tilt_deg"], abs=1e-5)
    env.reset(seed=0, options={"initial_v": [0, 0, 0], "goal_deg": [0, 0]})
    # Wire 1 (210°) lifts the −x side: +θy, and the +y side drops.
    *_, info = env.step(np.array([0, 2.8, 0], np.float32))
    assert info["tilt_deg"][1] > 3.0 and info["tilt_deg"][0] < -1.0
    assert not info["slack"].any() and not info["overload"].any()


def test_the_platform_episode_ends_at_a_goal_the_supply_reaches():
    volts = [2.0, 1.0, 0.5]
    # Where a fresh platform settles under these voltages is the goal.
    s = sma.Assembly("platform").step(volts, 8.0)
    goal = np.degrees([s["tilt_x_rad"], s["tilt_y_rad"]])
    env = sma.env.PlatformEnv(hold_s=8.0, max_actions=3)
    obs, _ = env.reset(seed=0, options={"initial_v": [0.0, 0.0, 0.0], "goal_deg": goal})
    assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"]) == -1.0
    obs, reward, terminated, truncated, info = env.step(np.array(volts, np.float32))
    assert reward == 0.0 and terminated and not truncated, (info["tilt_deg"], goal)
    # Vectorized on the larger of the two errors.
    r = env.compute_reward(np.array([[0.0, 0.04], [0.06, 0.0]]), np.zeros((2, 2)))
    assert r.tolist() == [0.0, -1.0]
    # Goals drawn at reset are within the angles the platform reaches.
    goals = [env.reset(seed=k)[0]["desired_goal"] for k in range(5)]
    assert all(np.abs(g).max() < 7.0 for g in goals) and len({tuple(g) for g in goals}) == 5


def test_platform_bad_input_is_refused_by_name():
    env = sma.env.PlatformEnv()
    env.reset(seed=0)
    for bad, match in [
        (np.array([1.0, 0.0], np.float32), r"action has shape \(2,\)"),
        (np.array([np.nan, 0.0, 0.0], np.float32), r"action \[nan, 0.0, 0.0\]: each voltage must be a finite"),
    ]:
        with pytest.raises(sma.ConfigError, match=match):
            env.step(bad)
    with pytest.raises(sma.ConfigError, match=r"options\['goal_deg'\]"):
        env.reset(options={"goal_deg": [0.0, 45.0]})
    with pytest.raises(sma.ConfigError, match=r"options\['initial_v'\] has shape"):
        env.reset(options={"initial_v": [1.0]})
    with pytest.raises(sma.ConfigError, match=r"unknown key\(s\) \['goal'\]"):
        env.reset(options={"goal": [0, 0]})
    with pytest.raises(sma.ConfigError, match="tolerance_deg -1"):
        sma.env.PlatformEnv(tolerance_deg=-1)

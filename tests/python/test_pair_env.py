"""`sma/Pair-v0`: the antagonistic pair (`sma_rl::pair::PairPlant`, the
plant of `sma learn --assembly pair`) as a goal-conditioned Gymnasium
environment, with a real interpreter."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sma


def test_registered_beside_the_wire():
    assert {"sma/Wire-v0", "sma/Pair-v0"} <= set(gym.registry)
    assert isinstance(gym.make("sma/Pair-v0").unwrapped, sma.env.PairEnv)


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

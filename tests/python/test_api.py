"""numpy, policies, learning, evaluation and the Gymnasium environment."""

import json
import os
import subprocess

import numpy as np
import pytest

import sma


def test_sweep_takes_and_returns_numpy():
    h = sma.Hysteresis()
    temps = np.concatenate([np.linspace(21, 100, 80), np.linspace(100, 21, 80)])
    s = h.sweep(temps)
    assert isinstance(s, np.ndarray) and s.dtype == np.float64 and s.shape == temps.shape
    assert s[79] > 0.0329 and s[-1] < 0.001
    # the same path one update at a time
    g = sma.Hysteresis()
    assert np.array_equal(s, np.array([g.update(t) for t in temps]))
    p = sma.Hysteresis(model="preisach").sweep(temps)
    assert abs(p[79] - 0.033) < 1e-12
    assert "Hysteresis(model='tanh'" in repr(h)


def test_trajectory_matches_holds():
    a, b = sma.Wire(), sma.Wire()
    r = a.trajectory(np.array([2.8, 1.2, 0.0]), 15.0, 15.0)
    assert set(r) == {"t_s", "voltage_v", "temperature_c", "strain", "length_m"}
    ends = [b.hold(v, 15.0) for v in (2.8, 1.2, 0.0)]
    assert np.allclose(r["strain"], [e.strain for e in ends], atol=1e-15)
    assert np.allclose(r["t_s"], [15.0, 30.0, 45.0])


def test_bad_arrays_name_the_argument():
    h = sma.Hysteresis()
    with pytest.raises(TypeError, match="temperatures"):
        h.sweep(np.arange(10))  # int64, not float64
    with pytest.raises(TypeError, match="temperatures"):
        h.sweep(np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"temperatures\[2\]"):
        h.sweep(np.array([21.0, 30.0, np.nan]))
    with pytest.raises(ValueError, match="sample_s"):
        sma.Wire().trajectory(np.array([1.0]), 15.0, 0.0)
    with pytest.raises(ValueError, match="duration_s"):
        sma.Wire().trajectory(np.array([1.0]), -1.0, 0.1)
    with pytest.raises(ValueError, match="branch"):
        sma.Wire().reach(0.01, "sideways")
    with pytest.raises(ValueError, match="strain"):
        sma.Wire().reach(0.05)


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    p = sma.learn(episodes=20_000, seed=3)
    path = tmp_path_factory.mktemp("policy") / "policy.json"
    p.save(str(path))
    return p, path


def test_learn_gives_a_policy_that_reaches_goals(policy):
    p, _ = policy
    assert p.space == "voltage-strain" and p.tolerance_pct == 0.05
    t = p.table()
    assert t.shape == (len(p.strain_nodes), len(p.second_nodes), 4, len(p.goal_nodes))
    assert t.min() >= 0.0 and t.max() <= 2.8
    v = p.lookup(0.01, 0.02, 1.9)
    assert 0.0 <= v <= 2.8
    r = sma.evaluate(p, cases=100, seed=9)
    assert set(r) >= {"tolerance_pct", "success_rate", "mean_actions", "cases"}
    assert r["success_rate"] > 0.9
    assert set(r["cases"][0]) >= {"goal_pct", "initial_pct", "initial_branch", "final_pct", "error_pct", "actions", "success", "energy_j", "settle_s", "peak_temperature_c", "limit_s"}
    assert "Policy(space='voltage-strain'" in repr(p)
    # Fast moves by default: a move takes about a second, not a 15 s hold.
    assert r["mean_settle_s"] < 3.0 and r["mean_duration_s"] < 5.0, r


def test_hold_s_makes_the_thesis_plain_holds():
    p = sma.learn(episodes=3_000, seed=3, hold_s=15.0, goals_pct=[1.5], tolerance_pct=0.5)
    r = sma.evaluate(p, cases=10, seed=9)
    done = [c for c in r["cases"] if c["actions"] > 0]
    assert done and all(c["duration_s"] >= 15.0 * c["actions"] - 1e-9 for c in done), r
    with pytest.raises(ValueError, match="dwell_s"):
        sma.learn(episodes=10, hold_s=15.0, dwell_s=0.3)
    with pytest.raises(ValueError, match="dwell_s"):
        sma.learn(episodes=10, dwell_s=-1.0)


def sma_test_json(tmp, *args):
    """`sma test ... --json FILE` as a dict."""
    out = tmp / f"report-{len(list(tmp.glob('report-*')))}.json"
    subprocess.run(
        [os.environ["SMA_BIN"], *args, "--json", str(out), "--quiet"],
        check=True, capture_output=True,
    )
    return json.loads(out.read_text())


def test_evaluation_agrees_with_the_cli_field_by_field(policy):
    p, path = policy
    cli = sma_test_json(path.parent, "test", "--policy", str(path), "--cases", "40", "--seed", "4")
    py = sma.evaluate(sma.Policy.load(str(path)), cases=40, seed=4)
    # One session function, one serialisation: the same report, key for key.
    assert cli == py
    assert py["cases_planned"] == 40 and len(py["cases"]) == 40
    assert {"goal_range_pct", "narrowed", "interrupted", "mean_abs_error_pct", "p95_settle_s"} <= py.keys()


def test_listed_cases_a_table_and_the_baselines_agree_with_the_cli(policy):
    p, path = policy
    common = ["--goals", "0.8,2.1", "--initial", "1.5,3.0", "--initial-branch", "heating", "--seed", "7"]
    for cli_args, kwargs in [
        (["--controller", "table", "--policy", str(path)], dict(policy=p, controller="table")),
        (["--controller", "pid"], dict(controller="pid")),
        (["--controller", "pid", "--period", "5"], dict(controller="pid", period_s=5.0)),
        (["--controller", "inverse-overdrive", "--tolerance", "0.1"], dict(controller="inverse-overdrive", tolerance_pct=0.1)),
    ]:
        cli = sma_test_json(path.parent, "test", *cli_args, *common)
        py = sma.evaluate(
            goals_pct=[0.8, 2.1], initial_pct=[1.5, 3.0], branch="heating", seed=7, **kwargs
        )
        assert cli == py, cli_args
        assert py["cases_planned"] == 4 and py["controller"] == cli["controller"]


def test_chained_goals_run_as_a_device_runs_them_in_both_front_ends(policy):
    p, path = policy
    cli = sma_test_json(path.parent, "test", "--policy", str(path), "--cases", "8", "--seed", "6", "--chained")
    py = sma.evaluate(p, cases=8, seed=6, chained=True)
    assert cli == py and py["chained"] is True
    cases = py["cases"]
    # Each goal starts where the last one ended.
    assert all(a["final_pct"] == b["initial_pct"] for a, b in zip(cases, cases[1:])), cases
    with pytest.raises(ValueError, match="initial"):
        sma.evaluate(p, cases=2, initial_pct=[1.0], chained=True)


def test_a_config_with_a_safety_section_loads_in_both_front_ends(policy, tmp_path):
    p, path = policy
    cfg = tmp_path / "rig.toml"
    cfg.write_text("[safety]\nmax_temperature_c = 90\nwatchdog_ms = 500\n\n[supply]\nmax_voltage_v = 2.6\n")
    w = sma.Wire(config=str(cfg))
    assert dict(w.config())["supply.max_voltage_v"] == 2.6
    assert dict(sma.Wire(config=str(cfg), max_voltage_v=2.4).config())["supply.max_voltage_v"] == 2.4
    cli = sma_test_json(tmp_path, "--config", str(cfg), "test", "--policy", str(path), "--cases", "12", "--seed", "3")
    py = sma.evaluate(p, config=str(cfg), cases=12, seed=3)
    assert cli == py
    # A [safety] value out of range is refused by both, naming the key.
    cfg.write_text("[safety]\nwatchdog_ms = 20\n")
    with pytest.raises(sma.ConfigError, match=r"\[safety\] watchdog_ms = 20"):
        sma.Wire(config=str(cfg))
    o = subprocess.run([os.environ["SMA_BIN"], "--config", str(cfg), "config"], capture_output=True, text=True)
    assert o.returncode == 2 and "[safety] watchdog_ms = 20" in o.stderr


def test_a_huge_config_file_is_refused_without_reading_it_all(tmp_path):
    big = tmp_path / "big.toml"
    with open(big, "w") as f:
        f.write("# " + "x" * (2 << 20) + "\n")
    with pytest.raises(sma.ConfigError, match="larger than the 1 MiB"):
        sma.Wire(config=str(big))


def test_the_binary_table_is_what_sma_export_writes(policy):
    p, path = policy
    out = path.parent / "policy.bin"
    subprocess.run(
        [os.environ["SMA_BIN"], "export", "--policy", str(path), "--out", str(out)],
        check=True, capture_output=True,
    )
    data = sma.Policy.load(str(path)).to_table_bytes()
    assert data == out.read_bytes()
    assert data[:8] == b"SMAPOLY\x00"
    assert int.from_bytes(data[12:16], "little") == len(data)


def test_learn_refuses_bad_input():
    with pytest.raises(ValueError, match="tolerance_pct"):
        sma.learn(episodes=10, tolerance_pct=0.0)
    with pytest.raises(ValueError, match="goals_pct"):
        sma.learn(episodes=10, goals_pct=[5.0])
    with pytest.raises(TypeError, match="config"):
        sma.learn(episodes=10, config=3)
    with pytest.raises(ValueError, match="corrupt|not a policy"):
        sma.Policy.load(os.devnull)
    p = sma.learn(config={"length_m": 0.13}, episodes=50, goals_pct=[2.7, 0.1], tolerance_pct=0.5)
    assert np.allclose(p.goal_nodes, [0.001, 0.027])


def test_a_weak_supply_learns_the_goals_it_reaches():
    # 2.2 V does not finish the transformation: learning narrows its goals
    # to what the wire reaches on both branches, and evaluation stays there.
    weak = {"max_voltage_v": 2.2}
    p = sma.learn(config=weak, episodes=5_000, seed=2)
    lo, hi = p.goal_range_pct
    assert lo == pytest.approx(0.1) and 2.5 < hi < 3.1
    assert p.goal_nodes.max() * 100 <= hi + 1e-9
    r = sma.evaluate(p, config=weak, cases=50, seed=3)
    for c in r["cases"]:
        assert lo <= c["goal_pct"] <= hi and lo <= c["initial_pct"] <= hi, c
    with pytest.raises(ValueError, match=r"goals_pct: value 1 \(3.15 %\)"):
        sma.learn(config=weak, episodes=10, goals_pct=[3.15])
    with pytest.raises(ValueError, match=r"initial_pct: value 2 \(3.15 %\)"):
        sma.evaluate(p, config=weak, initial_pct=[1.0, 3.15], cases=5)
    # The thesis' supply reaches all of it.
    assert sma.learn(episodes=50, seed=2).goal_range_pct == pytest.approx((0.1, 3.2))


def test_the_gymnasium_environment():
    gym = pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    env = gym.make("sma/Wire-v0")
    check_env(env.unwrapped, skip_render_check=True)
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    obs, reward, terminated, truncated, info = env.step(np.array([1.9], dtype=np.float32))
    assert reward in (0.0, -1.0) and isinstance(terminated, bool)
    u = env.unwrapped
    goals = np.array([[0.01], [0.02]])
    assert list(u.compute_reward(goals, goals + 0.0001, {})) == [0.0, 0.0]
    assert list(u.compute_reward(goals, goals + 0.001, {})) == [-1.0, -1.0]


def test_pickle_and_copy_keep_the_state():
    import copy
    import pickle

    for model in ("tanh", "preisach"):
        h = sma.Hysteresis(model=model)
        h.sweep(np.array([21.0, 62.0, 50.0]))  # a minor loop in memory
        g = pickle.loads(pickle.dumps(h))
        c = copy.deepcopy(h)
        path = np.array([58.0, 62.0, 70.0, 40.0])
        assert np.array_equal(h.sweep(path.copy()), g.sweep(path.copy()))
        assert np.array_equal(g.sweep(np.array([55.0])), c.sweep(np.array([58.0, 62.0, 70.0, 40.0, 55.0]))[-1:])
    w = sma.Wire(length_m=0.2)
    w.hold(1.9, 15.0)
    v = pickle.loads(pickle.dumps(w))
    assert repr(v) == repr(w)
    assert v.hold(1.0, 15.0).strain == w.hold(1.0, 15.0).strain
    assert dict(v.config())["wire.length_m"] == 0.2


def test_thermal_model():
    t = sma.Thermal()
    assert abs(t.steady_state_c(2.8) - 99.7) < 0.1
    assert abs(t.voltage_for_steady_state(t.steady_state_c(1.5)) - 1.5) < 1e-12
    assert t.voltage_for_steady_state(10.0) is None
    assert t.step_c(21.0, 2.8, 100.0) == pytest.approx(t.steady_state_c(2.8))
    with pytest.raises(ValueError, match="duration_s"):
        t.step_c(21.0, 1.0, -1.0)
    assert "Thermal(" in repr(t)


def test_the_docstring_examples_run():
    import doctest

    import sma.env

    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    globs = {"sma": sma, "np": np, "Wire": sma.Wire, "Hysteresis": sma.Hysteresis, "Thermal": sma.Thermal}
    examples = 0
    for obj in [sma, sma.env, sma.Wire, sma.Wire.trajectory, sma.Hysteresis, sma.Thermal]:
        for test in finder.find(obj, globs=dict(globs)):
            examples += len(test.examples)
            runner.run(test)
    assert examples >= 10, examples
    assert runner.failures == 0

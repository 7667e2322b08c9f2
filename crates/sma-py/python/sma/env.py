"""Goal-conditioned Gymnasium environments: ``WireEnv`` (``sma/Wire-v0``)
around the simulated wire, or a real one on a DAQ device; ``PairEnv``
(``sma/Pair-v0``) around an antagonistic pair of wires; ``PlatformEnv``
(``sma/Platform-v0``) around a platform on three wires.

Each step holds the chosen voltage for one action period (15 s by default)
on ``sma.Wire``, or, with ``port=``, on the device's wire through
``sma.Daq``. Observations follow the goal-conditioned convention
(``observation``, ``achieved_goal``, ``desired_goal``) so that hindsight
relabelling works, and ``compute_reward`` is vectorized.

>>> import gymnasium as gym, sma
>>> env = gym.make("sma/Wire-v0")
>>> obs, info = env.reset(seed=0)
>>> sorted(obs)
['achieved_goal', 'desired_goal', 'observation']
"""

from __future__ import annotations

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover
    raise ImportError("sma.env needs gymnasium: pip install 'sma[gym]'") from e

from ._sma import GOAL_RANGE, Assembly, ConfigError, Daq, DeviceError, PairPlant, SensedPlant, Wire, _check_sensor


def _sparse_reward(achieved_goal, desired_goal, tolerance: float):
    """0 where |achieved - desired| <= tolerance, else -1, for one-number
    goals (vectorized: a trailing axis of 1 is the goal's)."""
    d = np.abs(np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64))
    d = d[..., 0] if d.ndim and d.shape[-1] == 1 else d
    return -(d > tolerance).astype(np.float64)


class WireEnv(gym.Env):
    """Bring an SMA wire to a goal strain by holding voltages.

    - **action**: the voltage, a ``Box(0, max_voltage_v, (1,))``.
    - **observation**: ``[strain, temperature_c / 100, voltage_v / max_voltage_v]``.
    - **achieved_goal** / **desired_goal**: strain, fraction.
    - **reward**: 0 within ``tolerance`` of the goal, -1 otherwise; an episode
      ends at the goal (terminated) or after ``max_actions`` (truncated).
    - **reset**: a random initial strain on a random branch (heated from
      martensite or cooled from austenite) and a random goal in
      ``sma.GOAL_RANGE`` (0.1-3.2 %).

    Keyword arguments beyond these are ``sma config`` keys for the wire.

    **On a device** (``port="/dev/ttyACM0"``, ``baud=115200``): the same
    spaces, rewards and episode ends, but each step holds the voltage on the
    device (``sma.Daq.hold``) and observes its sensors. The action space's
    high end is the device's ``max_voltage_v`` limit in force, if it is
    below the configuration's supply; the device enforces its own limits
    (over-temperature cutoff, watchdog) whatever the agent does, and a
    latched fault ends the run with ``sma.DeviceError``. ``reset`` draws the
    initial strain, branch and goal as on the simulated wire and brings the
    real wire there by measured holds (``sma.Daq.reach``, the same code
    that places every device session's initial state: saturate, then step
    along the branch until the measured strain gets there), so an episode
    starts where the drawn state says (``info["initial_strain"]``), within
    what the holds' steps reach. A latched fault found at ``reset`` is a
    ``sma.DeviceError``: check the rig, then ``env.unwrapped.daq.clear_fault()``.
    ``close()`` (and garbage collection) sets 0 V and frees the port. The
    keyword arguments (``sma config`` keys) give the sensor calibration and
    wire length sent to the device, as ``sma.Daq(config=...)`` does.

    **On the wire's own resistance** (``port=…, sensor="resistance"`` or
    ``"resistance+temperature"``, ``sensing=`` a resistance-to-strain map:
    a dict, its JSON text, or a ``sma.Policy`` that carries one, as from
    ``sma adapt --sensor`` or ``sma fit --sensor … --sensing-out``): the
    device is driven through the session layer of ``sma test --port
    --sensor`` (its limits and calibration sent, a latched fault refused),
    and every strain the agent sees (observation, ``achieved_goal``,
    reward, episode end, the reset's placement) is the map's estimate; no
    step or reset reads the position channel. With ``"resistance"`` the
    observation's temperature is also the map's, from the electrical power
    (no thermocouple read). Where the wire also has a position sensor, its
    strain is only in ``info["measured_strain"]``, beside
    ``info["estimated_strain"]``, for scoring (both, and ``temperature_c``,
    0-d float64 arrays: measurements, which a device repeats to its ADC's
    resolution rather than bit for bit). A resistive sensor without
    ``port=`` or ``sensing=``, or with another sensor's map, is a
    ``ValueError`` naming ``sensor`` before anything starts; a device that
    does not measure its current (or, with ``"resistance+temperature"``,
    reports no temperature) a ``sma.DeviceError`` naming the port.
    ``env.unwrapped.plant`` is then the session's plant and ``daq`` is
    ``None``.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        tolerance: float = 0.0005,
        hold_s: float = 15.0,
        max_actions: int = 30,
        port: str | None = None,
        baud: int = 115200,
        sensor: str = "position",
        sensing=None,
        **params: float,
    ):
        if not tolerance > 0:
            raise ValueError(f"tolerance must be positive, not {tolerance}")
        if not hold_s > 0:
            raise ValueError(f"hold_s must be positive, not {hold_s}")
        _check_sensor(sensor, sensing if sensor != "position" else None, on_device=port is not None)
        self._params = params
        self._wire = Wire(**params)
        #: What every strain the agent sees comes from.
        self.sensor = sensor
        self.tolerance = float(tolerance)
        self.hold_s = float(hold_s)
        self.max_actions = int(max_actions)
        self.max_voltage_v = dict(self._wire.config())["supply.max_voltage_v"]
        #: The device (``sma.Daq``) with ``port=``, else ``None``.
        self.daq = None
        #: With a resistive ``sensor``: the session's plant on the device.
        self.plant = None
        if port is not None and sensor != "position":
            self.plant = SensedPlant(port, sensor, sensing, config=params or None, baud=baud, hold_s=self.hold_s)
            self.max_voltage_v = self.plant.max_voltage_v
        elif port is not None:
            self.daq = Daq(port, baud=baud, config=params or None)
            limit = self.daq.hello()["limits"]["max_voltage_v"]
            self.max_voltage_v = min(self.max_voltage_v, limit)
        self.action_space = spaces.Box(0.0, self.max_voltage_v, shape=(1,), dtype=np.float32)
        goal = spaces.Box(-0.01, 0.05, shape=(1,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(np.array([-0.01, 0.0, 0.0], np.float32), np.array([0.05, 2.0, 1.0], np.float32)),
                "achieved_goal": goal,
                "desired_goal": goal,
            }
        )
        self._goal = 0.016
        self._steps = 0

    def _obs(self, strain: float, temperature_c: float, voltage_v: float) -> dict:
        space = self.observation_space["observation"]
        observation = np.array([strain, temperature_c / 100.0, voltage_v / self.max_voltage_v], dtype=np.float32)
        observation = np.clip(observation, space.low, space.high)
        return {
            "observation": observation,
            "achieved_goal": observation[:1].copy(),
            "desired_goal": np.array([self._goal], dtype=np.float32),
        }

    def _sensed(self, state: dict, info: dict) -> dict:
        """The observation of a sensed plant's state; its measurements into
        ``info`` as 0-d float64 arrays: a device repeats them to their
        resolution (an ADC count), not bit for bit, and numpy's comparisons
        (and Gymnasium's ``check_env``) take them so."""
        info["temperature_c"] = np.asarray(state["temperature_c"], dtype=np.float64)
        info["estimated_strain"] = np.asarray(state["strain"], dtype=np.float64)
        if state["measured_strain"] is not None:
            info["measured_strain"] = np.asarray(state["measured_strain"], dtype=np.float64)
        return self._obs(state["strain"], state["temperature_c"], state["voltage_v"])

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        """0 where |achieved - desired| <= tolerance, else -1 (vectorized)."""
        return _sparse_reward(achieved_goal, desired_goal, self.tolerance)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        initial = float(self.np_random.uniform(*GOAL_RANGE))
        branch = "heating" if self.np_random.integers(2) == 0 else "cooling"
        self._goal = float(self.np_random.uniform(*GOAL_RANGE))
        info = {"initial_branch": branch, "initial_strain": initial}
        self._steps = 0
        if self.plant is not None:
            return self._sensed(self.plant.reach(initial, branch), info), info
        if self.daq is not None:
            state = self.daq.read_sample()
            if state.faults:
                raise DeviceError(
                    f"{self.daq.port}: the device has a latched fault ({', '.join(state.faults)}); "
                    "check the rig, then env.unwrapped.daq.clear_fault()"
                )
            state = self.daq.reach(initial, branch, hold_s=self.hold_s)
        else:
            self._wire = Wire(**self._params)
            state = self._wire.reach(initial, branch)
        return self._obs(state.strain, state.temperature_c, state.voltage_v), info

    def step(self, action):
        v = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], 0.0, self.max_voltage_v))
        if self.plant is not None:
            state = self.plant.hold(v, self.hold_s)
            info = {"voltage_v": v}
            obs = self._sensed(state, info)
        else:
            state = (self.daq or self._wire).hold(v, self.hold_s)
            info = {"voltage_v": v, "temperature_c": state.temperature_c}
            obs = self._obs(state.strain, state.temperature_c, state.voltage_v)
        self._steps += 1
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"]))
        terminated = reward == 0.0
        truncated = not terminated and self._steps >= self.max_actions
        return obs, reward, terminated, truncated, info

    def close(self):
        """On a device: 0 V, and the port is freed."""
        if self.daq is not None:
            self.daq.close()
        if self.plant is not None:
            self.plant.close()
        super().close()


class PairEnv(gym.Env):
    """Bring an antagonistic pair's joint to a goal position with one signed
    voltage: the ``pair`` preset of ``sma.Assembly`` (two thesis wires across
    a fixed span, docs/assemblies.md) behind the plant of ``sma learn
    --assembly pair`` (``sma_rl::pair::PairPlant``).

    - **action**: the signed voltage ``u``, a ``Box(-max_voltage_v,
      max_voltage_v, (1,))``: ``u >= 0`` heats wire A (wire 0, pulling the
      joint toward +), ``u < 0`` heats wire B with ``|u|``; the other wire
      is off. Each step holds it for ``hold_s`` (3 s by default, 3.3 thermal
      time constants), or with ``dwell_s`` makes the fast move ``sma learn
      --assembly pair`` makes (the heated wire forced with the supply or
      0 V to ``|u|``'s steady state, then held ``dwell_s``). Out of the box:
      clipped; not one number, or not finite: ``sma.ConfigError``.
    - **observation**: ``[position, T_A / 100, T_B / 100, stress_A / 200,
      stress_B / 200, u / max_voltage_v]``, the position as a fraction of the
      wire length (130 mm), temperatures in °C, stresses in MPa; clipped to
      the space (the position to the reachable range and a quarter of the
      stroke beyond each end).
    - **achieved_goal** / **desired_goal**: the position, fraction.
    - **reward**: 0 within ``tolerance`` (±0.05 % of the wire length, 65 µm,
      by default), -1 otherwise (vectorized ``compute_reward``); an episode
      ends at the goal (terminated) or after ``max_actions`` (truncated).
    - **reset**: a fresh pair, a random initial position on a random branch
      (``"heating"``: from B saturated, moving up; ``"cooling"``: from A
      saturated) and a random goal, both in ``goal_range`` (what the supply
      reaches less 10 % at each end, as ``sma learn --assembly pair``).
      ``options={"initial": x, "goal": g, "branch": "heating"}`` sets them.
    - **info**: ``position_m``, ``voltage_v``, per wire ``temperature_c``,
      ``stress_mpa``, ``slack`` and ``overload`` (stress above Dynalloy's
      172 MPa) in the step's hold, and ``energy_j``, the electrical energy
      of the step (of the placement, at ``reset``). Faults are reported,
      never raised, and do not change the reward.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        tolerance: float = 0.0005,
        hold_s: float = 3.0,
        dwell_s: float | None = None,
        max_actions: int = 30,
        max_voltage_v: float = 2.8,
    ):
        if not tolerance > 0:
            raise ConfigError(f"tolerance {tolerance}: must be positive")
        if not max_actions >= 1:
            raise ConfigError(f"max_actions {max_actions}: must be at least 1")
        if dwell_s is not None and not (np.isfinite(dwell_s) and dwell_s >= 0):
            raise ConfigError(f"dwell_s {dwell_s}: must be a finite number of seconds, at least 0")
        self.tolerance = float(tolerance)
        self.hold_s = float(hold_s)
        self.dwell_s = None if dwell_s is None else float(dwell_s)
        self.max_actions = int(max_actions)
        self._plant = PairPlant(max_voltage_v, hold_s)
        self.max_voltage_v = self._plant.max_voltage_v
        self.length_m = self._plant.length_m
        #: Where initial positions and goals are drawn, fractions.
        self.goal_range = self._plant.goal_range
        lo, hi = self._plant.position_bounds
        v = self.max_voltage_v
        self.action_space = spaces.Box(-v, v, shape=(1,), dtype=np.float32)
        goal = spaces.Box(np.float32(lo), np.float32(hi), shape=(1,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(
                    np.array([lo, 0.0, 0.0, 0.0, 0.0, -1.0], np.float32),
                    np.array([hi, 2.0, 2.0, 5.0, 5.0, 1.0], np.float32),
                ),
                "achieved_goal": goal,
                "desired_goal": goal,
            }
        )
        self._goal = 0.5 * (self.goal_range[0] + self.goal_range[1])
        self._steps = 0
        self._energy_j = 0.0

    def _obs(self, s: dict) -> dict:
        space = self.observation_space["observation"]
        t, st = s["temperature_c"], s["stress_mpa"]
        o = np.array(
            [s["position"], t[0] / 100, t[1] / 100, st[0] / 200, st[1] / 200, s["voltage_v"] / self.max_voltage_v],
            dtype=np.float32,
        )
        o = np.clip(o, space.low, space.high)
        return {
            "observation": o,
            "achieved_goal": o[:1].copy(),
            "desired_goal": np.array([self._goal], dtype=np.float32),
        }

    def _info(self, s: dict) -> dict:
        keys = ("position_m", "voltage_v", "temperature_c", "stress_mpa", "slack", "overload")
        info = {k: s[k] for k in keys}
        info["energy_j"] = s["energy_j"] - self._energy_j
        self._energy_j = s["energy_j"]
        return info

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        """0 where |achieved - desired| <= tolerance, else -1 (vectorized)."""
        return _sparse_reward(achieved_goal, desired_goal, self.tolerance)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"initial", "goal", "branch"}
        if unknown:
            raise ConfigError(f"options: unknown key(s) {sorted(unknown)}; the keys are initial, goal, branch")
        lo, hi = self.goal_range
        initial = float(options.get("initial", self.np_random.uniform(lo, hi)))
        default_branch = "heating" if self.np_random.integers(2) == 0 else "cooling"
        branch = options.get("branch", default_branch)
        self._goal = float(options.get("goal", self.np_random.uniform(lo, hi)))
        for name, x in (("initial", initial), ("goal", self._goal)):
            if not lo <= x <= hi:
                raise ConfigError(f"options['{name}'] {x}: outside the goal range {lo:.6f} to {hi:.6f}")
        self._plant = PairPlant(self.max_voltage_v, self.hold_s)
        self._energy_j = self._plant.observe()["energy_j"]
        s = self._plant.reach(initial, branch)
        self._steps = 0
        info = self._info(s)
        info.update(initial_branch=branch, initial_position=initial)
        return self._obs(s), info

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.size != 1:
            raise ConfigError(f"action has shape {a.shape}: sma/Pair-v0 takes one signed voltage, shape (1,)")
        u = float(a.reshape(-1)[0])
        if not np.isfinite(u):
            raise ConfigError(f"action {u}: the signed voltage must be a finite number of volts")
        u = float(np.clip(u, -self.max_voltage_v, self.max_voltage_v))
        s = self._plant.act(u, self.dwell_s)
        self._steps += 1
        obs = self._obs(s)
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"]))
        terminated = reward == 0.0
        truncated = not terminated and self._steps >= self.max_actions
        return obs, reward, terminated, truncated, self._info(s)


class PlatformEnv(gym.Env):
    """Tilt a platform on three wires to a goal ``(θx, θy)``: the
    ``platform`` preset of ``sma.Assembly`` (three thesis wires at 90°,
    210° and 330° on a 30 mm circle, a central weight and spring;
    docs/assemblies.md).

    - **action**: the three wires' voltages, a ``Box(0, max_voltage_v, (3,))``
      held for ``hold_s`` (3 s by default); clipped to the box. Not three
      numbers, or not finite: ``sma.ConfigError``.
    - **observation**: ``[θx / 10°, θy / 10°, height / 5 mm, T_i / 100 (3),
      stress_i / 200 MPa (3), v_i / max_voltage_v (3)]``, clipped to the
      space. ``θx`` is the tilt about x (positive: the +y side, wire 0's, up),
      ``θy`` about y (positive: the −x side up); the height is the centre's
      rise above its nominal position.
    - **achieved_goal** / **desired_goal**: ``[θx, θy]`` in degrees.
    - **reward**: 0 where both angles are within ``tolerance_deg`` (±0.05° by
      default) of the goal, -1 otherwise (vectorized); the episode ends at
      the goal (terminated) or after ``max_actions`` (truncated).
    - **reset**: a fresh platform held for ``settle_s`` at three random
      voltages (a random initial state with its history), and a goal that is
      the tilt another fresh platform settles at under three other random
      voltages (so every goal is one the supply reaches).
      ``options={"initial_v": [...], "goal_deg": [θx, θy]}`` sets them.
    - **info**: ``tilt_deg``, ``height_m``, per wire ``voltage_v``,
      ``temperature_c``, ``stress_mpa``, ``slack`` and ``overload``
      (``sma.Assembly``'s fields: reported, never raised).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        tolerance_deg: float = 0.05,
        hold_s: float = 3.0,
        settle_s: float = 8.0,
        max_actions: int = 30,
        max_voltage_v: float = 2.8,
    ):
        for name, x in (("tolerance_deg", tolerance_deg), ("hold_s", hold_s), ("settle_s", settle_s),
                        ("max_voltage_v", max_voltage_v)):
            if not (np.isfinite(x) and x > 0):
                raise ConfigError(f"{name} {x}: must be a positive number")
        if not max_actions >= 1:
            raise ConfigError(f"max_actions {max_actions}: must be at least 1")
        self.tolerance_deg = float(tolerance_deg)
        self.hold_s = float(hold_s)
        self.settle_s = float(settle_s)
        self.max_actions = int(max_actions)
        self.max_voltage_v = float(max_voltage_v)
        self._platform = Assembly("platform")
        self.action_space = spaces.Box(0.0, self.max_voltage_v, shape=(3,), dtype=np.float32)
        goal = spaces.Box(-10.0, 10.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(
                    np.array([-1.0, -1.0, -1.0] + [0.0] * 9, np.float32),
                    np.array([1.0, 1.0, 1.0] + [2.0] * 3 + [5.0] * 3 + [1.0] * 3, np.float32),
                ),
                "achieved_goal": goal,
                "desired_goal": goal,
            }
        )
        self._goal = np.zeros(2)
        self._steps = 0

    def _obs(self, s: dict) -> dict:
        space = self.observation_space["observation"]
        tilt = np.degrees([s["tilt_x_rad"], s["tilt_y_rad"]])
        o = np.concatenate(
            [tilt / 10.0, [s["position_m"] / 5e-3], s["temperature_c"] / 100.0, s["stress_mpa"] / 200.0,
             self._volts / self.max_voltage_v]
        ).astype(np.float32)
        o = np.clip(o, space.low, space.high)
        return {
            "observation": o,
            "achieved_goal": np.clip(tilt, -10.0, 10.0).astype(np.float32),
            "desired_goal": self._goal.astype(np.float32),
        }

    def _info(self, s: dict) -> dict:
        return {
            "tilt_deg": np.degrees([s["tilt_x_rad"], s["tilt_y_rad"]]),
            "height_m": s["position_m"],
            "voltage_v": self._volts.copy(),
            "temperature_c": s["temperature_c"],
            "stress_mpa": s["stress_mpa"],
            "slack": s["slack"],
            "overload": s["overload"],
        }

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        """0 where both angles are within tolerance_deg of the goal, else -1 (vectorized)."""
        d = np.abs(np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64))
        return -(d.max(axis=-1) > self.tolerance_deg).astype(np.float64)

    def _voltages(self, v, name: str) -> np.ndarray:
        a = np.asarray(v, dtype=np.float64)
        if a.size != 3:
            raise ConfigError(f"{name} has shape {a.shape}: sma/Platform-v0 takes three voltages, shape (3,)")
        a = a.reshape(3)
        if not np.isfinite(a).all():
            raise ConfigError(f"{name} {a.tolist()}: each voltage must be a finite number of volts")
        return np.clip(a, 0.0, self.max_voltage_v)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"initial_v", "goal_deg"}
        if unknown:
            raise ConfigError(f"options: unknown key(s) {sorted(unknown)}; the keys are initial_v, goal_deg")
        draw = self.np_random.uniform(0.0, self.max_voltage_v, size=(2, 3))
        initial = self._voltages(options.get("initial_v", draw[0]), "options['initial_v']")
        if "goal_deg" in options:
            goal = np.asarray(options["goal_deg"], dtype=np.float64).reshape(-1)
            if goal.shape != (2,) or not np.isfinite(goal).all() or np.abs(goal).max() > 10.0:
                raise ConfigError(f"options['goal_deg'] {goal.tolist()}: two finite angles within ±10°")
        else:
            g = Assembly("platform").step(draw[1], self.settle_s)
            goal = np.degrees([g["tilt_x_rad"], g["tilt_y_rad"]])
        self._goal = goal
        self._platform = Assembly("platform")
        self._volts = initial
        s = self._platform.step(initial, self.settle_s)
        self._steps = 0
        return self._obs(s), self._info(s)

    def step(self, action):
        self._volts = self._voltages(action, "action")
        s = self._platform.step(self._volts, self.hold_s)
        self._steps += 1
        obs = self._obs(s)
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"]))
        terminated = reward == 0.0
        truncated = not terminated and self._steps >= self.max_actions
        return obs, reward, terminated, truncated, self._info(s)

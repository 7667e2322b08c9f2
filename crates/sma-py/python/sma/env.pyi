from typing import Any, Literal

import gymnasium as gym
import numpy as np

from . import Daq, Policy

class SensedPlant:
    """The session plant under `sensor="resistance…"` (private)."""

    max_voltage_v: float
    sensor: str
    port: str

class WireEnv(gym.Env):
    tolerance: float
    hold_s: float
    max_actions: int
    max_voltage_v: float
    daq: Daq | None
    #: "position", "resistance" or "resistance+temperature".
    sensor: str
    #: With a resistive sensor: the session's plant on the device; else None.
    plant: SensedPlant | None
    def __init__(
        self,
        tolerance: float = 0.0005,
        hold_s: float = 15.0,
        max_actions: int = 30,
        port: str | None = None,
        baud: int = 115200,
        sensor: Literal["position", "resistance", "resistance+temperature"] = "position",
        sensing: dict[str, Any] | str | Policy | None = None,
        **params: float,
    ) -> None: ...
    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray: ...

class PairEnv(gym.Env):
    """The antagonistic pair (`sma/Pair-v0`): one signed voltage (u >= 0
    heats wire A, u < 0 wire B), goal = the joint's position as a fraction of
    the wire length; see the class docstring for spaces, reward and info."""

    tolerance: float
    hold_s: float
    dwell_s: float | None
    max_actions: int
    max_voltage_v: float
    length_m: float
    goal_range: tuple[float, float]
    def __init__(
        self,
        tolerance: float = 0.0005,
        hold_s: float = 3.0,
        dwell_s: float | None = None,
        max_actions: int = 30,
        max_voltage_v: float = 2.8,
    ) -> None: ...
    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray: ...

class PlatformEnv(gym.Env):
    """The platform on three wires (`sma/Platform-v0`): three voltages in,
    goal = the two tilt angles in degrees; see the class docstring."""

    tolerance_deg: float
    hold_s: float
    settle_s: float
    max_actions: int
    max_voltage_v: float
    def __init__(
        self,
        tolerance_deg: float = 0.05,
        hold_s: float = 3.0,
        settle_s: float = 8.0,
        max_actions: int = 30,
        max_voltage_v: float = 2.8,
    ) -> None: ...
    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray: ...

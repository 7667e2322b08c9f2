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

from typing import Any

import gymnasium as gym
import numpy as np

from . import Daq

class WireEnv(gym.Env):
    tolerance: float
    hold_s: float
    max_actions: int
    max_voltage_v: float
    daq: Daq | None
    def __init__(
        self,
        tolerance: float = 0.0005,
        hold_s: float = 15.0,
        max_actions: int = 30,
        port: str | None = None,
        baud: int = 115200,
        **params: float,
    ) -> None: ...
    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray: ...

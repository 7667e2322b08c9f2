"""sma: shape-memory-alloy wire actuators, from Python.

The physics of Kirkpatrick (2009) in Rust: a lumped thermal model (Eq. 1)
and tanh (Eq. 11-12) or modified Preisach hysteresis with minor loops; the
goal-conditioned Sarsa learner of `sma learn`; policy tables; a DAQ device
(a rig, the firmware or ``sma virtual-daq``) through ``sma.Daq``; and a
Gymnasium environment (``sma.env.WireEnv``, with the ``gym`` extra) on the
simulated wire or, with ``port=``, on a device; wires sharing a load
(``sma.Assembly``) and the antagonistic pair's environment
(``sma.env.PairEnv``, ``sma/Pair-v0``) and platform's
(``sma.env.PlatformEnv``, ``sma/Platform-v0``).
Strain is a fraction; ``strain_pct`` gives it in percent. Keyword arguments
are the keys printed by ``sma config`` (``length_m=0.2``, ``a_f_c=78.0``).

Errors: ``sma.SmaError`` is the base of the errors sma raises itself;
``sma.ConfigError`` (also a ``ValueError``) a bad parameter, argument,
configuration or pickle state, its message naming the value and where it
came from; ``sma.PolicyError`` (also a ``ValueError``) a policy file or table
that is not a usable policy; ``sma.DeviceError`` (also an ``OSError``) a
DAQ device that cannot be opened, does not answer, refuses a request, went
away or has a latched fault, its message naming the port. A missing
file raises ``FileNotFoundError`` naming the path, other I/O errors
``OSError``; an unknown keyword a ``TypeError``.

>>> import numpy as np, sma
>>> wire = sma.Wire()               # the thesis' 130 mm NiTi wire
>>> hot = wire.hold(2.8, 15.0)      # full supply for one 15 s action
>>> round(hot.strain_pct, 2)
3.3
>>> h = sma.Hysteresis(model="preisach")
>>> strains = h.sweep(np.linspace(21.0, 100.0, 200))   # numpy in, numpy out
"""

from ._sma import (
    GOAL_RANGE,
    Assembly,
    ConfigError,
    Daq,
    DeviceError,
    Hysteresis,
    Policy,
    PolicyError,
    Sample,
    SampleStream,
    SmaError,
    Thermal,
    Wire,
    WireState,
    __version__,
    default_config,
    evaluate,
    learn,
)

__all__ = [
    "GOAL_RANGE",
    "Assembly",
    "ConfigError",
    "Daq",
    "DeviceError",
    "Hysteresis",
    "Policy",
    "PolicyError",
    "Sample",
    "SampleStream",
    "SmaError",
    "Thermal",
    "Wire",
    "WireState",
    "default_config",
    "evaluate",
    "learn",
    "__version__",
]

try:  # the environment needs the optional gymnasium dependency
    import gymnasium as _gym

    if "sma/Wire-v0" not in _gym.registry:
        _gym.register(id="sma/Wire-v0", entry_point="sma.env:WireEnv")
    if "sma/Pair-v0" not in _gym.registry:
        _gym.register(id="sma/Pair-v0", entry_point="sma.env:PairEnv")
    if "sma/Platform-v0" not in _gym.registry:
        _gym.register(id="sma/Platform-v0", entry_point="sma.env:PlatformEnv")
except ImportError:  # pragma: no cover - gymnasium not installed
    pass

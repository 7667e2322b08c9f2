"""sma: shape-memory-alloy wire actuators, from Python.

The physics of Kirkpatrick (2009) in Rust: a lumped thermal model (Eq. 1)
and tanh (Eq. 11-12) or modified Preisach hysteresis with minor loops.
Strain is a fraction; ``strain_pct`` gives it in percent.

>>> import sma
>>> wire = sma.Wire()               # the thesis' 130 mm NiTi wire
>>> hot = wire.hold(2.8, 15.0)      # full supply for one 15 s action
>>> round(hot.strain_pct, 2)
3.3
"""

from ._sma import Wire, WireState, __version__, default_config

__all__ = ["Wire", "WireState", "default_config", "__version__"]

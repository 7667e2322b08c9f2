"""The exceptions of sma: the hierarchy, files, bad values and pickle states.

Crafted pickle states must raise an ``sma.SmaError`` subclass, never a Rust
panic (which pyo3 raises as ``pyo3_runtime.PanicException``, a
``BaseException`` that ``except Exception`` does not catch).
"""

import json
import pickle
import re
import struct

import numpy as np
import pytest

import sma

NAN = struct.pack("<d", float("nan"))


def test_the_hierarchy():
    for cls in (sma.ConfigError, sma.PolicyError, sma.DeviceError):
        assert issubclass(cls, sma.SmaError)
    assert issubclass(sma.SmaError, Exception) and not issubclass(sma.SmaError, ValueError)
    assert issubclass(sma.ConfigError, ValueError)
    assert issubclass(sma.PolicyError, ValueError)
    assert issubclass(sma.DeviceError, OSError)
    assert not issubclass(sma.ConfigError, sma.PolicyError) and not issubclass(sma.PolicyError, sma.ConfigError)
    for cls in (sma.SmaError, sma.ConfigError, sma.PolicyError, sma.DeviceError):
        assert cls.__module__ == "sma" and cls.__doc__, cls
        assert cls.__name__ in sma.__all__
        # Exceptions pickle by reference to their class: it must be importable.
        e = pickle.loads(pickle.dumps(cls("a message")))
        assert type(e) is cls and str(e) == "a message"
    # DeviceError (a DAQ device: tests/python/test_daq.py) is an OSError with its fields.
    e = sma.DeviceError(5, "no reply", "/dev/ttyUSB0")
    assert e.errno == 5 and e.filename == "/dev/ttyUSB0"


def test_a_missing_policy_file_is_file_not_found(tmp_path):
    path = tmp_path / "nowhere" / "policy.json"
    with pytest.raises(FileNotFoundError, match=re.escape(str(path))) as e:
        sma.Policy.load(str(path))
    assert e.value.filename == str(path) and e.value.errno == 2
    assert not isinstance(e.value, sma.SmaError)
    with pytest.raises(FileNotFoundError, match=re.escape(str(path))):
        sma.Policy.load(path)  # a PathLike too
    with pytest.raises(IsADirectoryError, match=re.escape(str(tmp_path))):
        sma.Policy.load(tmp_path)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        sma.learn(episodes=10).save(str(path))


def test_a_corrupt_policy_file_is_a_policy_error(tmp_path):
    good = tmp_path / "policy.json"
    sma.learn(episodes=10).save(str(good))
    text = good.read_text()
    cases = {
        "empty.json": "",
        "garbage.json": "\x00\x01 not json",
        "cut.json": text[: len(text) // 2],
        "other.json": json.dumps({"format": "something-else", "version": 1}),
        "grid.json": text.replace('"strain_nodes":[', '"strain_nodes":[1e9,', 1),
    }
    assert cases["grid.json"] != text
    for name, content in cases.items():
        path = tmp_path / name
        path.write_text(content)
        with pytest.raises(sma.PolicyError, match=re.escape(str(path))):
            sma.Policy.load(str(path))
    # Still a ValueError, as before there were classes.
    with pytest.raises(ValueError):
        sma.Policy.load(str(tmp_path / "garbage.json"))
    assert sma.Policy.load(str(good)).goal_nodes.size > 0


def test_a_bad_parameter_is_a_config_error_naming_it(tmp_path):
    with pytest.raises(sma.ConfigError, match=r"wire\.length_m"):
        sma.Wire(length_m=-1.0)
    with pytest.raises(sma.ConfigError, match=r"tanh\.h"):
        sma.Hysteresis(h=float("nan"))
    with pytest.raises(sma.ConfigError, match="duration_s"):
        sma.Wire().hold(1.0, -1.0)
    with pytest.raises(sma.ConfigError, match="tolerance_pct"):
        sma.learn(episodes=10, tolerance_pct=0.0)
    with pytest.raises(sma.ConfigError, match="goals_pct"):
        sma.learn(episodes=10, goals_pct=[5.0])
    with pytest.raises(sma.ConfigError, match="branch"):
        sma.Wire().reach(0.01, branch="sideways")
    with pytest.raises(sma.ConfigError, match=r"temperatures\[1\]"):
        sma.Hysteresis().sweep(np.array([21.0, float("nan")]))
    with pytest.raises(sma.ConfigError, match="temperature_c"):
        sma.Hysteresis().reset_martensite(float("nan"))
    # An unknown keyword is a TypeError, as in any Python function.
    with pytest.raises(TypeError, match="spring_constant") as e:
        sma.Wire(spring_constant=1.0)
    assert not isinstance(e.value, sma.SmaError)


def test_config_files(tmp_path):
    missing = tmp_path / "missing.toml"
    with pytest.raises(FileNotFoundError, match=re.escape(str(missing))):
        sma.learn(episodes=10, config=str(missing))
    bad = tmp_path / "bad.toml"
    bad.write_text("[wire]\nlength_m = -0.1\n")
    with pytest.raises(sma.ConfigError, match=re.escape(str(bad)) + r".*wire\.length_m"):
        sma.learn(episodes=10, config=str(bad))
    broken = tmp_path / "broken.toml"
    broken.write_text("[wire\n")
    with pytest.raises(sma.ConfigError, match=re.escape(str(broken))):
        sma.evaluate(sma.learn(episodes=10), cases=2, config=str(broken))
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(sma.ConfigError, match=re.escape(str(binary))):
        sma.learn(episodes=10, config=str(binary))


# --- pickle states ---------------------------------------------------------
#
# A state is postcard bytes: (config, model name, model state). For a fresh
# tanh model the reversal memory ends the state with its length (a one-byte
# varint, 1), direction, stale flag, the current point (temperature,
# fraction, heating and cooling fractions: 4 f64) and the count of
# forgotten points (0): so the length is at -36, the current temperature at
# -33, its fraction at -25. A wire's state adds its temperature, phase
# slope, clock and voltage (4 f64) after the model's. The layout checks
# below make these tests fail loudly if the format changes.

MEMORY_TAIL = 36  # len, direction, stale, current point, forgotten
MEMORY_CAP = 16


def tanh_state():
    s = bytearray(sma.Hysteresis(temperature_c=21.0).__getstate__())
    assert s[-MEMORY_TAIL] == 1, "the memory length"
    assert struct.unpack("<d", s[-33:-25])[0] == 21.0, "the current temperature"
    anchor = -(MEMORY_TAIL + MEMORY_CAP * 32)
    assert struct.unpack("<d", s[anchor : anchor + 8])[0] == float("-inf"), "the anchor"
    return s


def wire_state():
    s = bytearray(sma.Wire().__getstate__())
    assert struct.unpack("<4d", s[-32:]) == (21.0, 0.0, 0.0, 0.0), "temperature, slope, clock, voltage"
    assert s[-32 - MEMORY_TAIL] == 1, "the memory length"
    return s


def with_length(state, at, varint):
    return bytes(state[:at] + varint + state[at + 1 :])


def refuses(cls, state, match=None):
    """Asserts that restoring `state` raises an sma error, not a panic, both
    through __setstate__ and through a real pickle.loads."""

    class Crafted:
        def __reduce__(self):
            return (cls, (), state)

    for restore in (lambda: cls().__setstate__(state), lambda: pickle.loads(pickle.dumps(Crafted()))):
        try:
            restore()
        except sma.ConfigError as e:
            if match is not None:
                assert re.search(match, str(e)), str(e)
        except BaseException as e:  # a PanicException is a BaseException
            pytest.fail(f"{type(e).__module__}.{type(e).__name__} instead of sma.ConfigError: {e}")
        else:
            pytest.fail(f"a crafted {cls.__name__} state was accepted")


def test_the_crafting_is_of_the_real_format():
    # The untouched states restore, so that each refusal below is due to its
    # one change.
    for cls, state in ((sma.Hysteresis, tanh_state()), (sma.Wire, wire_state())):
        obj = cls()
        obj.__setstate__(bytes(state))
        assert obj.__getstate__() == bytes(state)
        assert pickle.loads(pickle.dumps(obj)).__getstate__() == bytes(state)
    # A full memory (length 16) is a length like any other.
    full = with_length(tanh_state(), -MEMORY_TAIL, bytes([MEMORY_CAP]))
    h = sma.Hysteresis()
    h.__setstate__(full)
    h.update(50.0)


@pytest.mark.parametrize(
    "varint",
    [
        bytes([0]),  # empty
        bytes([MEMORY_CAP + 1]),  # one beyond the capacity
        bytes([0x80, 0x80, 0x80, 0x80, 0x80, 0x01]),  # 2**35
        b"\xff" * 9 + b"\x01",  # 2**64 - 1
    ],
    ids=["zero", "cap+1", "2^35", "2^64-1"],
)
def test_a_memory_length_beyond_its_capacity(varint):
    refuses(sma.Hysteresis, with_length(tanh_state(), -MEMORY_TAIL, varint), "refused")
    w = wire_state()
    refuses(sma.Wire, with_length(w, len(w) - 32 - MEMORY_TAIL, varint), "refused")


def test_nan_and_fractions_beyond_0_1():
    anchor = -(MEMORY_TAIL + MEMORY_CAP * 32)
    for at, value in [
        (-33, NAN),  # current temperature
        (-25, NAN),  # current fraction
        (-25, struct.pack("<d", 1.5)),
        (-17, struct.pack("<d", -0.5)),  # current heating fraction
        (anchor, NAN),  # the anchor's temperature
    ]:
        s = tanh_state()
        s[at : at + 8 if at + 8 else None] = value
        refuses(sma.Hysteresis, bytes(s), "refused")
    for at in (-32, -24, -16, -8):  # wire temperature, slope, clock, voltage
        s = wire_state()
        s[at : at + 8 if at + 8 else None] = NAN
        refuses(sma.Wire, bytes(s), "refused")


def test_wrong_types_and_lengths():
    h, w = bytes(tanh_state()), bytes(wire_state())
    for state in (5, "a state", [1, 2], bytearray(h)):
        refuses(sma.Hysteresis, state, "bytes of Hysteresis.__getstate__")
        refuses(sma.Wire, state, "bytes of Wire.__getstate__")
    refuses(sma.Hysteresis, b"", "cut short")
    refuses(sma.Hysteresis, h[:-1], "cut short")
    refuses(sma.Hysteresis, h + b"\x00", "1 bytes after its end")
    # One class's state is not the other's.
    refuses(sma.Hysteresis, w)
    refuses(sma.Wire, h)
    # A Preisach state named tanh, and the other way round.
    p = sma.Hysteresis(model="preisach").__getstate__()
    assert p.count(b"\x08preisach") == 1 and h.count(b"\x04tanh") == 1
    refuses(sma.Hysteresis, p.replace(b"\x08preisach", b"\x04tanh"), "names the model 'tanh' but holds the preisach")
    refuses(sma.Hysteresis, h.replace(b"\x04tanh", b"\x08preisach"), "names the model 'preisach' but holds the tanh")
    refuses(sma.Hysteresis, h.replace(b"\x04tanh", b"\x06spring"), "names the model 'spring'")


def test_a_configuration_that_does_not_validate_or_match():
    # The wire length is in the configuration (and in a wire's parameters).
    length = struct.pack("<d", 0.13)
    h = sma.Hysteresis().__getstate__()
    assert h.count(length) == 1
    refuses(sma.Hysteresis, h.replace(length, struct.pack("<d", -0.13)), r"configuration: `wire\.length_m` = -0\.13")
    w = sma.Wire().__getstate__()
    assert w.count(length) == 2
    refuses(sma.Wire, w.replace(length, struct.pack("<d", 0.2), 1), "wire parameters are not those of its configuration")
    # The configuration of one model with the state of another.
    other = sma.Hysteresis(ct_l_c=45.0).__getstate__()
    i = h.index(b"\x04tanh")
    assert other.index(b"\x04tanh") == i and other[:i] != h[:i]
    refuses(sma.Hysteresis, other[:i] + h[i:], "tanh model's parameters are not those of its configuration")


def test_a_restored_state_goes_on_as_the_original():
    # The checks refuse nothing that sma writes: minor loops, a full memory,
    # both models, after many holds.
    for model in ("tanh", "preisach"):
        h = sma.Hysteresis(model=model)
        h.sweep(np.concatenate([np.linspace(21, 100, 50), np.tile([60.0, 50.0, 58.0, 52.0], 40)]))
        g = pickle.loads(pickle.dumps(h))
        path = np.linspace(55.0, 20.0, 30)
        assert np.array_equal(h.sweep(path.copy()), g.sweep(path.copy()))
    w = sma.Wire(length_m=0.2)
    w.trajectory(np.tile([2.8, 1.0, 1.9, 1.4], 20), 3.0, 1.0)
    v = pickle.loads(pickle.dumps(w))
    assert v.hold(1.7, 5.0).strain == w.hold(1.7, 5.0).strain

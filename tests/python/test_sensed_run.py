"""`Daq.run(..., sensor=)`: the device's own run on the wire's resistance
with the map its flashed table carries (`sma run --sensor`,
docs/self-sensing.md)."""

import json

import pytest

import sma
from test_daq import TINY_POLICY, device, sma_bin  # noqa: F401 (fixtures)


def test_run_on_the_wires_resistance_reads_the_flashed_map(device, tmp_path):
    with sma.Daq(device.port) as d:
        with pytest.raises(sma.ConfigError, match="not 'laser'"):
            d.run(2.0, sensor="laser")
        d.flash(str(TINY_POLICY))
        # The table carries no map: the device says so, by name.
        with pytest.raises(sma.DeviceError, match="NoSensingMap"):
            d.run(2.0, sensor="resistance+temperature")
        policy = json.loads(TINY_POLICY.read_text())
        ohm = policy["metadata"]["model"]["wire"]["resistance_ohm"]
        c = [0.004, -0.2, 0.0, 0.0, 0.0, 0.0]
        policy["metadata"]["sensing"] = {
            "sensor": "resistance+temperature",
            "calibration": "two-point",
            "estimator": {
                "input": "thermocouple", "reference_ohm": ohm, "tc_per_c": 0.0,
                "ambient_c": 20.0, "conductance_w_per_k": 0.05,
                "heating": c, "cooling": c, "rest_strain": 0.004,
            },
            "rms_pct": None,
            "points": 2,
        }
        mapped = tmp_path / "mapped.json"
        mapped.write_text(json.dumps(policy))
        d.flash(mapped)
        # The thesis wire's resistance does not move: the estimate stays at
        # the map's 0.4 %, the goal, whatever the wire does; the position
        # sensor read after the run says where the wire really is.
        r = d.run(0.4, tolerance_pct=0.1, sensor="resistance+temperature")
        assert r["sensor"] == "resistance+temperature" and r["reached"], r
        assert r["final_pct"] == pytest.approx(0.4, abs=1e-4)
        assert isinstance(r["measured_final_pct"], float)
        assert r["measured_error_pct"] == pytest.approx(r["measured_final_pct"] - 0.4)

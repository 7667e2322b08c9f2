//! `sma.WireState`.

use pyo3::prelude::*;
use sma_model::WireState;

/// The state of a wire at one instant. Strain is a fraction; `strain_pct`
/// gives it in percent.
#[pyclass(name = "WireState", module = "sma", frozen, get_all)]
#[derive(Debug, Clone, Copy)]
pub struct PyWireState {
    /// Simulated time, s.
    time_s: f64,
    /// Voltage of the last hold, V.
    voltage_v: f64,
    /// Wire temperature, °C.
    temperature_c: f64,
    /// Austenite phase fraction, 0–1.
    phase_fraction: f64,
    /// Contraction strain, fraction.
    strain: f64,
    /// Current length, m.
    length_m: f64,
}

impl From<WireState> for PyWireState {
    fn from(s: WireState) -> Self {
        Self {
            time_s: s.time_s,
            voltage_v: s.voltage_v,
            temperature_c: s.temperature_c,
            phase_fraction: s.phase_fraction,
            strain: s.strain,
            length_m: s.length_m,
        }
    }
}

#[pymethods]
impl PyWireState {
    /// Strain in percent.
    #[getter]
    fn strain_pct(&self) -> f64 {
        self.strain * 100.0
    }

    fn __repr__(&self) -> String {
        format!(
            "WireState(time_s={}, voltage_v={}, temperature_c={:.4}, strain_pct={:.5}, length_m={:.7}, phase_fraction={:.5})",
            self.time_s,
            self.voltage_v,
            self.temperature_c,
            self.strain * 100.0,
            self.length_m,
            self.phase_fraction
        )
    }
}

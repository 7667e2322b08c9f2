//! `sma.Thermal`.

use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::config::config_from;
use crate::errors::{config_error, param_error};

/// The lumped thermal model of Eq. 1 for the wire of the keyword arguments
/// (`sma config` keys): exact steps for held voltages, steady states.
///
/// >>> t = Thermal()
/// >>> round(t.steady_state_c(2.8), 1), round(t.time_constant_s, 3)
/// (99.7, 0.914)
#[pyclass(name = "Thermal", module = "sma", frozen)]
pub struct PyThermal {
    inner: sma_model::ThermalModel,
}

#[pymethods]
impl PyThermal {
    #[new]
    #[pyo3(signature = (**params))]
    fn new(params: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Ok(Self {
            inner: config_from(params, "Thermal")?.wire.thermal(),
        })
    }

    /// Time constant, s.
    #[getter]
    fn time_constant_s(&self) -> f64 {
        self.inner.time_constant_s()
    }

    /// Steady-state temperature under `voltage_v` held, °C.
    fn steady_state_c(&self, voltage_v: f64) -> f64 {
        self.inner.steady_state_c(voltage_v)
    }

    /// The voltage whose steady state is `temperature_c` (None below ambient).
    fn voltage_for_steady_state(&self, temperature_c: f64) -> Option<f64> {
        self.inner.voltage_for_steady_state(temperature_c)
    }

    /// Temperature after holding `voltage_v` for `duration_s` from `temperature_c`.
    fn step_c(&self, temperature_c: f64, voltage_v: f64, duration_s: f64) -> PyResult<f64> {
        sma_model::ThermalModel::check_hold(voltage_v, duration_s).map_err(param_error)?;
        if !temperature_c.is_finite() {
            return Err(config_error(format!(
                "temperature_c must be finite, not {temperature_c}"
            )));
        }
        Ok(self.inner.step_c(temperature_c, voltage_v, duration_s))
    }

    fn __repr__(&self) -> String {
        format!(
            "Thermal(time_constant_s={:.4}, resistance_ohm={}, ambient_c={})",
            self.inner.time_constant_s(),
            self.inner.resistance_ohm,
            self.inner.ambient_c
        )
    }
}

//! Python bindings for the sma wire model: `import sma`.
//!
//! Thin wrappers: every call converts its arguments, calls `sma-model`, and
//! converts the result. Errors in the model become `ValueError` (bad value)
//! or `TypeError` (unknown keyword), never a panic.

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sma_model::{Hysteresis, ModelConfig, Preisach, TanhHysteresis, WireState};

/// Reversal memory of the tanh model (as in the CLI).
const TANH_MEMORY: usize = 16;
/// Reversal memory of the Preisach model (as in the CLI).
const PREISACH_MEMORY: usize = 64;

type DynHysteresis = Box<dyn Hysteresis + Send + Sync>;

fn value_error(e: sma_model::ParamError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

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

/// An SMA wire on its rig: the lumped thermal model (Eq. 1) with tanh
/// (Eq. 11–12) or modified Preisach hysteresis. Starts fully martensitic at
/// the coolant temperature.
///
/// Keyword arguments are the keys printed by `sma config`, by bare name
/// (`length_m=0.2`, `a_f_c=78.0`) and with the same defaults (the thesis'
/// wire); `model` is `"tanh"` (default) or `"preisach"`.
///
/// >>> w = Wire()
/// >>> w.hold(2.8, 15.0).strain_pct > 3.29
/// True
#[pyclass(name = "Wire", module = "sma")]
pub struct PyWire {
    inner: sma_model::Wire<DynHysteresis>,
    config: ModelConfig,
    model: &'static str,
}

#[pymethods]
impl PyWire {
    #[new]
    #[pyo3(signature = (model = "tanh", **params))]
    fn new(model: &str, params: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut config = ModelConfig::default();
        if let Some(params) = params {
            for (key, value) in params.iter() {
                let key: String = key.extract()?;
                let slot = config.field_mut(&key).ok_or_else(|| {
                    PyTypeError::new_err(format!("Wire() got an unknown parameter '{key}'"))
                })?;
                *slot = value.extract::<f64>().map_err(|_| {
                    PyTypeError::new_err(format!("parameter '{key}' must be a number"))
                })?;
            }
        }
        config.validate().map_err(value_error)?;
        let ambient = config.wire.ambient_c;
        let (hysteresis, model): (DynHysteresis, &'static str) = match model {
            "tanh" => (
                Box::new(TanhHysteresis::<TANH_MEMORY>::new(config.tanh, ambient)),
                "tanh",
            ),
            "preisach" => (
                Box::new(
                    Preisach::<PREISACH_MEMORY>::new(config.preisach, ambient)
                        .map_err(value_error)?,
                ),
                "preisach",
            ),
            other => {
                return Err(PyValueError::new_err(format!(
                    "model must be 'tanh' or 'preisach', not '{other}'"
                )));
            }
        };
        let inner = sma_model::Wire::new(config.wire, hysteresis).map_err(value_error)?;
        Ok(Self {
            inner,
            config,
            model,
        })
    }

    /// Holds `voltage_v` for `duration_s` seconds (one exact thermal step and
    /// one hysteresis update) and returns the new state.
    fn hold(&mut self, voltage_v: f64, duration_s: f64) -> PyResult<PyWireState> {
        self.inner
            .hold(voltage_v, duration_s)
            .map(Into::into)
            .map_err(value_error)
    }

    /// Holds `voltage_v` for `duration_s`, returning the state every
    /// `sample_s` seconds; the last sample is the end of the hold.
    fn hold_sampled(
        &mut self,
        voltage_v: f64,
        duration_s: f64,
        sample_s: f64,
    ) -> PyResult<Vec<PyWireState>> {
        Ok(self
            .inner
            .hold_sampled(voltage_v, duration_s, sample_s)
            .map_err(value_error)?
            .map(Into::into)
            .collect())
    }

    /// Full martensite at `temperature_c` (default: the coolant temperature).
    #[pyo3(signature = (temperature_c = None))]
    fn reset_martensite(&mut self, temperature_c: Option<f64>) -> PyResult<PyWireState> {
        let t = self.temperature_arg(temperature_c)?;
        Ok(self.inner.reset_martensite(t).into())
    }

    /// Full austenite at `temperature_c` (default: the coolant temperature).
    #[pyo3(signature = (temperature_c = None))]
    fn reset_austenite(&mut self, temperature_c: Option<f64>) -> PyResult<PyWireState> {
        let t = self.temperature_arg(temperature_c)?;
        Ok(self.inner.reset_austenite(t).into())
    }

    /// The current state.
    #[getter]
    fn state(&self) -> PyWireState {
        self.inner.state().into()
    }

    /// The hysteresis model, `"tanh"` or `"preisach"`.
    #[getter]
    fn model(&self) -> &'static str {
        self.model
    }

    /// Steady-state temperature under a held voltage, °C.
    fn steady_state_c(&self, voltage_v: f64) -> f64 {
        self.inner.thermal().steady_state_c(voltage_v)
    }

    /// Thermal time constant, s.
    #[getter]
    fn time_constant_s(&self) -> f64 {
        self.inner.thermal().time_constant_s()
    }

    /// The configuration, as `{"section.name": value}`.
    fn config(&self) -> Vec<(&'static str, f64)> {
        config_items(&self.config)
    }

    fn __repr__(&self) -> String {
        let s = self.inner.state();
        format!(
            "Wire(model='{}', length_m={}, temperature_c={:.4}, strain_pct={:.5})",
            self.model,
            self.config.wire.length_m,
            s.temperature_c,
            s.strain * 100.0
        )
    }
}

impl PyWire {
    fn temperature_arg(&self, temperature_c: Option<f64>) -> PyResult<f64> {
        let t = temperature_c.unwrap_or(self.config.wire.ambient_c);
        if t.is_finite() {
            Ok(t)
        } else {
            Err(PyValueError::new_err(format!(
                "temperature_c must be finite, not {t}"
            )))
        }
    }
}

fn config_items(cfg: &ModelConfig) -> Vec<(&'static str, f64)> {
    ModelConfig::KEYS
        .iter()
        .map(|&k| (k, cfg.get(k).expect("every listed key exists")))
        .collect()
}

/// The default configuration (the thesis' wire), as `[("section.name", value)]`.
#[pyfunction]
fn default_config() -> Vec<(&'static str, f64)> {
    config_items(&ModelConfig::default())
}

/// The native module; `sma/__init__.py` re-exports it.
#[pymodule]
fn _sma(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyWire>()?;
    m.add_class::<PyWireState>()?;
    m.add_function(wrap_pyfunction!(default_config, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

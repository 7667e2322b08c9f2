//! `sma.Hysteresis`.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use sma_model::{Hysteresis, ModelConfig};

use crate::config::{config_from, config_items};
use crate::errors::config_error;
use crate::finite_array;
use crate::model::{
    DynHysteresis, Model, finite_temperature, make_hysteresis, pickle_state, state_model,
    unpickle_state,
};

/// A temperature → strain hysteresis model (tanh, Eq. 11–12, or modified
/// Preisach) with minor loops. Starts fully martensitic at `temperature_c`
/// (`initial="martensite"`) or fully austenitic (`"austenite"`).
/// Keyword arguments are the `sma config` keys.
///
/// >>> import numpy as np
/// >>> h = Hysteresis()
/// >>> s = h.sweep(np.linspace(21.0, 100.0, 80))
/// >>> round(float(s[-1]) * 100, 2)
/// 3.3
#[pyclass(name = "Hysteresis", module = "sma")]
#[derive(Clone)]
pub struct PyHysteresis {
    inner: DynHysteresis,
    model: &'static str,
    config: ModelConfig,
}

#[pymethods]
impl PyHysteresis {
    #[new]
    #[pyo3(signature = (model = "tanh", temperature_c = 21.0, initial = "martensite", **params))]
    fn new(
        model: &str,
        temperature_c: f64,
        initial: &str,
        params: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        finite_temperature(temperature_c)?;
        let config = config_from(params, "Hysteresis")?;
        let (mut inner, model) = make_hysteresis(model, &config, temperature_c)?;
        match initial {
            "martensite" => inner.reset_martensite(temperature_c),
            "austenite" => inner.reset_austenite(temperature_c),
            other => {
                return Err(config_error(format!(
                    "initial must be 'martensite' or 'austenite', not '{other}'"
                )));
            }
        }
        Ok(Self {
            inner,
            model,
            config,
        })
    }

    /// Moves the temperature to `temperature_c`; returns the strain (fraction).
    fn update(&mut self, temperature_c: f64) -> PyResult<f64> {
        finite_temperature(temperature_c)?;
        Ok(self.inner.update(temperature_c))
    }

    /// Moves through every temperature of `temperatures` (float64 array, °C)
    /// in order; returns the strains (fractions) as an array. Runs without the GIL.
    fn sweep<'py>(
        &mut self,
        py: Python<'py>,
        temperatures: numpy::PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, numpy::PyArray1<f64>>> {
        let temps = finite_array("temperatures", &temperatures)?;
        let model = &mut self.inner;
        let out = py.detach(|| temps.iter().map(|&t| model.update(t)).collect::<Vec<f64>>());
        Ok(numpy::PyArray1::from_vec(py, out))
    }

    /// Forgets the history: full martensite at `temperature_c`.
    fn reset_martensite(&mut self, temperature_c: f64) -> PyResult<()> {
        self.inner
            .reset_martensite(finite_temperature(temperature_c)?);
        Ok(())
    }

    /// Forgets the history: full austenite at `temperature_c`.
    fn reset_austenite(&mut self, temperature_c: f64) -> PyResult<()> {
        self.inner
            .reset_austenite(finite_temperature(temperature_c)?);
        Ok(())
    }

    /// Strain, fraction.
    #[getter]
    fn strain(&self) -> f64 {
        self.inner.strain()
    }

    /// Austenite phase fraction, 0–1.
    #[getter]
    fn phase_fraction(&self) -> f64 {
        self.inner.phase_fraction()
    }

    /// Temperature, °C.
    #[getter]
    fn temperature_c(&self) -> f64 {
        self.inner.temperature_c()
    }

    /// Strain on the major heating and cooling branches at `temperature_c`.
    fn major_branches(&self, temperature_c: f64) -> (f64, f64) {
        (
            self.inner.major_heating_strain(temperature_c),
            self.inner.major_cooling_strain(temperature_c),
        )
    }

    /// The configuration, as `[("section.name", value)]`.
    fn config(&self) -> Vec<(&'static str, f64)> {
        config_items(&self.config)
    }

    fn __getstate__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyBytes>> {
        pickle_state(py, &self.config, self.model, &self.inner)
    }

    fn __setstate__(&mut self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let (config, model, inner) = unpickle_state::<Model>("Hysteresis", state)?;
        self.model = state_model("Hysteresis", &model, &inner, &config)?;
        self.config = config;
        self.inner = inner;
        Ok(())
    }

    fn __copy__(&self) -> Self {
        self.clone()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.__copy__()
    }

    fn __repr__(&self) -> String {
        format!(
            "Hysteresis(model='{}', temperature_c={:.4}, strain_pct={:.5})",
            self.model,
            self.inner.temperature_c(),
            self.inner.strain() * 100.0
        )
    }
}

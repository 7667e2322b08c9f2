//! `sma.Wire`.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use sma_model::ModelConfig;

use crate::config::config_items;
use crate::errors::{config_error, param_error};
use crate::finite_array;
use crate::model::{
    DynHysteresis, Model, finite_temperature, make_hysteresis, pickle_state, state_wire_model,
    unpickle_state,
};
use crate::wire_state::PyWireState;

/// An SMA wire on its rig: the lumped thermal model (Eq. 1) with tanh
/// (Eq. 11–12) or modified Preisach hysteresis. Starts fully martensitic at
/// the coolant temperature.
///
/// Keyword arguments are the keys printed by `sma config`, by bare name
/// (`length_m=0.2`, `a_f_c=78.0`) and with the same defaults (the thesis'
/// wire); `model` is `"tanh"` (default) or `"preisach"`. `config` starts
/// from a configuration instead of the defaults: a dict of `sma config`
/// keys or a TOML file as `sma --config` reads it (its `[safety]` section
/// is the device's and is checked, not used here); keywords override it.
///
/// >>> w = Wire()
/// >>> w.hold(2.8, 15.0).strain_pct > 3.29
/// True
#[pyclass(name = "Wire", module = "sma")]
#[derive(Clone)]
pub struct PyWire {
    inner: sma_model::Wire<DynHysteresis>,
    config: ModelConfig,
    model: &'static str,
}

#[pymethods]
impl PyWire {
    #[new]
    #[pyo3(signature = (model = "tanh", config = None, **params))]
    fn new(
        model: &str,
        config: Option<&Bound<'_, PyAny>>,
        params: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let base = crate::config::config_arg(config)?;
        let config = crate::config::config_over(base, params, "Wire")?;
        let ambient = config.wire.ambient_c;
        let (hysteresis, model) = make_hysteresis(model, &config, ambient)?;
        let inner = sma_model::Wire::with_physics(config.wire, config.physics, hysteresis)
            .map_err(param_error)?;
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
            .map_err(param_error)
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
            .map_err(param_error)?
            .map(Into::into)
            .collect())
    }

    /// Holds each voltage of `voltages` (a float64 array, V) for `duration_s`,
    /// sampled every `sample_s`; returns a dict of float64 arrays `t_s`,
    /// `voltage_v`, `temperature_c`, `strain`, `length_m`, one entry per
    /// sample. Runs without the GIL.
    ///
    /// >>> import numpy as np
    /// >>> w = Wire()
    /// >>> r = w.trajectory(np.array([2.8, 0.0]), 15.0, 0.5)
    /// >>> len(r["t_s"]), round(float(r["strain"][29]) * 100, 2)
    /// (60, 3.3)
    #[pyo3(signature = (voltages, duration_s, sample_s))]
    fn trajectory<'py>(
        &mut self,
        py: Python<'py>,
        voltages: numpy::PyReadonlyArray1<'py, f64>,
        duration_s: f64,
        sample_s: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let volts = finite_array("voltages", &voltages)?;
        sma_model::ThermalModel::check_hold(0.0, duration_s).map_err(param_error)?;
        if !(sample_s.is_finite() && sample_s > 0.0) {
            return Err(config_error(format!(
                "sample_s must be positive, not {sample_s}"
            )));
        }
        let wire = &mut self.inner;
        let columns = py.detach(|| -> Result<[Vec<f64>; 5], sma_model::ParamError> {
            let mut c: [Vec<f64>; 5] = Default::default();
            for &v in &volts {
                for s in wire.hold_sampled(v, duration_s, sample_s)? {
                    c[0].push(s.time_s);
                    c[1].push(s.voltage_v);
                    c[2].push(s.temperature_c);
                    c[3].push(s.strain);
                    c[4].push(s.length_m);
                }
            }
            Ok(c)
        });
        let columns = columns.map_err(param_error)?;
        let out = PyDict::new(py);
        for (name, col) in ["t_s", "voltage_v", "temperature_c", "strain", "length_m"]
            .iter()
            .zip(columns)
        {
            out.set_item(name, numpy::PyArray1::from_vec(py, col))?;
        }
        Ok(out)
    }

    /// Brings the wire to `strain` (a fraction) through a history: heated
    /// from full martensite (`branch="heating"`) or cooled from full
    /// austenite (`"cooling"`), as `sma test` does for initial states.
    #[pyo3(signature = (strain, branch = "heating"))]
    fn reach(&mut self, strain: f64, branch: &str) -> PyResult<PyWireState> {
        let heating = crate::errors::branch(branch)? == sma_rl::plant::Branch::Heating;
        // The one model-based way to a strain (sma_model::Wire::reach), with
        // a minute's hold so that the wire has settled.
        let v_max = self.config.supply.max_voltage_v;
        match self.inner.reach(heating, strain, v_max, 60.0) {
            Ok(state) => Ok(state.into()),
            Err(sma_model::ReachError::Param(e)) => Err(param_error(e)),
            Err(e) => Err(config_error(e.to_string())),
        }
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

    fn __getstate__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyBytes>> {
        pickle_state(py, &self.config, self.model, &self.inner)
    }

    fn __setstate__(&mut self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let (config, model, inner) = unpickle_state::<sma_model::Wire<Model>>("Wire", state)?;
        self.model = state_wire_model(&model, &inner, &config)?;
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
        finite_temperature(temperature_c.unwrap_or(self.config.wire.ambient_c))
    }
}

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

/// The hysteresis of a Python object: one of the two models, with a
/// serializable state (for pickle and copy).
// The tanh model stays inline (its update is the hot path); Preisach's 80 kB
// plane is boxed.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, serde::Serialize, serde::Deserialize)]
#[serde(into = "ModelState", try_from = "ModelState")]
enum Model {
    Tanh(TanhHysteresis<TANH_MEMORY>),
    Preisach(Box<Preisach<PREISACH_MEMORY>>),
}

// Short-lived, only while pickling.
#[allow(clippy::large_enum_variant)]
#[derive(serde::Serialize, serde::Deserialize)]
enum ModelState {
    Tanh(TanhHysteresis<TANH_MEMORY>),
    Preisach {
        params: sma_model::PreisachParams,
        memory: sma_model::ReversalMemory<sma_model::preisach::PreisachPoint, PREISACH_MEMORY>,
    },
}

impl From<Model> for ModelState {
    fn from(m: Model) -> Self {
        match m {
            Model::Tanh(t) => ModelState::Tanh(t),
            Model::Preisach(p) => ModelState::Preisach {
                params: *p.params(),
                memory: p.memory().clone(),
            },
        }
    }
}

impl TryFrom<ModelState> for Model {
    type Error = String;
    fn try_from(s: ModelState) -> Result<Self, String> {
        Ok(match s {
            ModelState::Tanh(t) => Model::Tanh(t),
            ModelState::Preisach { params, memory } => Model::Preisach(Box::new(
                Preisach::from_memory(params, memory).map_err(|e| e.to_string())?,
            )),
        })
    }
}

macro_rules! delegate {
    ($self:ident, $m:ident => $e:expr) => {
        match $self {
            Model::Tanh($m) => $e,
            Model::Preisach($m) => $e,
        }
    };
}

impl Hysteresis for Model {
    fn reset_martensite(&mut self, t: f64) {
        delegate!(self, m => m.reset_martensite(t))
    }
    fn reset_austenite(&mut self, t: f64) {
        delegate!(self, m => m.reset_austenite(t))
    }
    fn update(&mut self, t: f64) -> f64 {
        delegate!(self, m => m.update(t))
    }
    fn strain(&self) -> f64 {
        delegate!(self, m => m.strain())
    }
    fn phase_fraction(&self) -> f64 {
        delegate!(self, m => m.phase_fraction())
    }
    fn temperature_c(&self) -> f64 {
        delegate!(self, m => m.temperature_c())
    }
    fn major_heating_strain(&self, t: f64) -> f64 {
        delegate!(self, m => m.major_heating_strain(t))
    }
    fn major_cooling_strain(&self, t: f64) -> f64 {
        delegate!(self, m => m.major_cooling_strain(t))
    }
    fn direction(&self) -> sma_model::Direction {
        delegate!(self, m => m.direction())
    }
    fn forgotten_reversals(&self) -> u64 {
        delegate!(self, m => m.forgotten_reversals())
    }
}

type DynHysteresis = Model;

/// Pickle state: the configuration, the model name and the object's state,
/// in postcard (which keeps the infinite temperatures of saturated anchors).
fn pickle_state<T: serde::Serialize>(
    config: &ModelConfig,
    model: &str,
    inner: &T,
) -> PyResult<Vec<u8>> {
    postcard::to_allocvec(&(config, model, inner)).map_err(|e| PyValueError::new_err(e.to_string()))
}

fn unpickle_state<T: serde::de::DeserializeOwned>(
    state: &[u8],
) -> PyResult<(ModelConfig, String, T)> {
    postcard::from_bytes(state)
        .map_err(|e| PyValueError::new_err(format!("not an sma pickle state: {e}")))
}

fn model_name(name: &str) -> PyResult<&'static str> {
    match name {
        "tanh" => Ok("tanh"),
        "preisach" => Ok("preisach"),
        other => Err(PyValueError::new_err(format!(
            "model must be 'tanh' or 'preisach', not '{other}'"
        ))),
    }
}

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
        let config = config_from(params, "Wire")?;
        let ambient = config.wire.ambient_c;
        let (hysteresis, model) = make_hysteresis(model, &config, ambient)?;
        let inner = sma_model::Wire::with_physics(config.wire, config.physics, hysteresis)
            .map_err(value_error)?;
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
        sma_model::ThermalModel::check_hold(0.0, duration_s).map_err(value_error)?;
        if !(sample_s.is_finite() && sample_s > 0.0) {
            return Err(PyValueError::new_err(format!(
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
        let columns = columns.map_err(value_error)?;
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
        let heating = match branch {
            "heating" => true,
            "cooling" => false,
            other => {
                return Err(PyValueError::new_err(format!(
                    "branch must be 'heating' or 'cooling', not '{other}'"
                )));
            }
        };
        let th = *self.inner.thermal();
        let v_max = self.config.supply.max_voltage_v;
        let (cold, hot) = (th.ambient_c, th.steady_state_c(v_max));
        let lo = self
            .config
            .tanh
            .major_heating_strain(cold)
            .max(self.config.tanh.major_cooling_strain(cold));
        let hi = self
            .config
            .tanh
            .major_heating_strain(hot)
            .min(self.config.tanh.major_cooling_strain(hot));
        if !(strain.is_finite() && strain >= lo && strain <= hi) {
            return Err(PyValueError::new_err(format!(
                "strain {strain} is outside what the wire reaches ({lo:.5}–{hi:.5})"
            )));
        }
        let h = self.inner.hysteresis();
        let branch_at = |t: f64| {
            if heating {
                h.major_heating_strain(t)
            } else {
                h.major_cooling_strain(t)
            }
        };
        let t = sma_model::temperature_for_strain(branch_at, strain, cold, hot);
        if heating {
            self.inner.reset_martensite(cold);
        } else {
            self.inner.reset_austenite(hot);
        }
        let v = th.voltage_for_steady_state(t).unwrap_or(0.0).min(v_max);
        self.inner
            .hold(v, 60.0)
            .map(Into::into)
            .map_err(value_error)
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
        Ok(pyo3::types::PyBytes::new(
            py,
            &pickle_state(&self.config, self.model, &self.inner)?,
        ))
    }

    fn __setstate__(&mut self, state: &[u8]) -> PyResult<()> {
        let (config, model, inner) = unpickle_state::<sma_model::Wire<Model>>(state)?;
        self.model = model_name(&model)?;
        self.config = config;
        self.inner = inner;
        Ok(())
    }

    fn __copy__(&self) -> Self {
        Self {
            inner: self.inner.clone(),
            config: self.config,
            model: self.model,
        }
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

/// A configuration from keyword arguments named as in `sma config`.
fn config_from(params: Option<&Bound<'_, PyDict>>, who: &str) -> PyResult<ModelConfig> {
    let mut config = ModelConfig::default();
    if let Some(params) = params {
        for (key, value) in params.iter() {
            let key: String = key.extract()?;
            let slot = config.field_mut(&key).ok_or_else(|| {
                PyTypeError::new_err(format!("{who}() got an unknown parameter '{key}'"))
            })?;
            *slot = value
                .extract::<f64>()
                .map_err(|_| PyTypeError::new_err(format!("parameter '{key}' must be a number")))?;
        }
    }
    config.validate().map_err(value_error)?;
    Ok(config)
}

/// A 1-D float64 array argument, checked for NaN.
fn finite_array(name: &str, a: &numpy::PyReadonlyArray1<'_, f64>) -> PyResult<Vec<f64>> {
    let v = a.as_slice().map_err(|_| {
        PyValueError::new_err(format!("{name} must be a contiguous 1-D float64 array"))
    })?;
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}[{i}] is {}, not a finite number",
            v[i]
        )));
    }
    Ok(v.to_vec())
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

fn make_hysteresis(
    model: &str,
    config: &ModelConfig,
    temperature_c: f64,
) -> PyResult<(DynHysteresis, &'static str)> {
    match model {
        "tanh" => Ok((
            Model::Tanh(TanhHysteresis::<TANH_MEMORY>::new(
                config.tanh,
                temperature_c,
            )),
            "tanh",
        )),
        "preisach" => Ok((
            Model::Preisach(Box::new(
                Preisach::<PREISACH_MEMORY>::new(config.preisach, temperature_c)
                    .map_err(value_error)?,
            )),
            "preisach",
        )),
        other => Err(PyValueError::new_err(format!(
            "model must be 'tanh' or 'preisach', not '{other}'"
        ))),
    }
}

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
        if !temperature_c.is_finite() {
            return Err(PyValueError::new_err(format!(
                "temperature_c must be finite, not {temperature_c}"
            )));
        }
        let config = config_from(params, "Hysteresis")?;
        let (mut inner, model) = make_hysteresis(model, &config, temperature_c)?;
        match initial {
            "martensite" => inner.reset_martensite(temperature_c),
            "austenite" => inner.reset_austenite(temperature_c),
            other => {
                return Err(PyValueError::new_err(format!(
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
        if !temperature_c.is_finite() {
            return Err(PyValueError::new_err(format!(
                "temperature_c must be finite, not {temperature_c}"
            )));
        }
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
    fn reset_martensite(&mut self, temperature_c: f64) {
        self.inner.reset_martensite(temperature_c);
    }

    /// Forgets the history: full austenite at `temperature_c`.
    fn reset_austenite(&mut self, temperature_c: f64) {
        self.inner.reset_austenite(temperature_c);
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
        Ok(pyo3::types::PyBytes::new(
            py,
            &pickle_state(&self.config, self.model, &self.inner)?,
        ))
    }

    fn __setstate__(&mut self, state: &[u8]) -> PyResult<()> {
        let (config, model, inner) = unpickle_state::<Model>(state)?;
        self.model = model_name(&model)?;
        self.config = config;
        self.inner = inner;
        Ok(())
    }

    fn __copy__(&self) -> Self {
        Self {
            inner: self.inner.clone(),
            config: self.config,
            model: self.model,
        }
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
        sma_model::ThermalModel::check_hold(voltage_v, duration_s).map_err(value_error)?;
        if !temperature_c.is_finite() {
            return Err(PyValueError::new_err(format!(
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

/// A learned policy table.
///
/// `Policy.load(path)` reads a `policy.json` (from `sma learn` or
/// `sma.learn`); `lookup` gives the voltage for a state and goal;
/// `table()` gives the whole table as a numpy array of voltages.
#[pyclass(name = "Policy", module = "sma", frozen)]
pub struct PyPolicy {
    inner: sma_rl::policy::Policy,
}

#[pymethods]
impl PyPolicy {
    /// Reads a policy file.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        sma_rl::policy::Policy::load(&path)
            .map(|inner| Self { inner })
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Writes the policy file.
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        self.inner
            .save(&path)
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// The binary policy table (`docs/policy-format.md`): the bytes
    /// `sma export --format bin` writes and `sma flash` sends, for a
    /// microcontroller's flash.
    fn to_table_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, pyo3::types::PyBytes> {
        pyo3::types::PyBytes::new(py, &sma_rl::image::encode(&self.inner))
    }

    /// The voltage to hold for a wire at `strain` (fraction) with `second`
    /// (the last voltage, V, in voltage–strain space; the temperature, °C,
    /// in temperature–strain space), going for `goal` (fraction).
    #[pyo3(signature = (strain, goal, second, heating = true, major = true))]
    fn lookup(
        &self,
        strain: f64,
        goal: f64,
        second: f64,
        heating: bool,
        major: bool,
    ) -> PyResult<f64> {
        for (name, v) in [("strain", strain), ("goal", goal), ("second", second)] {
            if !v.is_finite() {
                return Err(PyValueError::new_err(format!(
                    "{name} must be finite, not {v}"
                )));
            }
        }
        Ok(self.inner.as_ref().lookup(&sma_rl::lookup::PolicyInput {
            strain,
            second,
            heating,
            major,
            goal,
        }))
    }

    /// The table as voltages, shape (strain nodes, second nodes, history
    /// cells, goal nodes); history cells are heating + 2 × major.
    fn table<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray4<f64>>> {
        let p = &self.inner;
        let d = if p.directional { 4 } else { 1 };
        let shape = [
            p.strain_nodes.len(),
            p.second_nodes.len(),
            d,
            p.goal_nodes.len(),
        ];
        let volts: Vec<f64> = p
            .table
            .iter()
            .map(|&a| p.action_voltages_v[usize::from(a)])
            .collect();
        let arr = numpy::ndarray::Array4::from_shape_vec(shape, volts)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(numpy::PyArray4::from_owned_array(py, arr))
    }

    /// Strain nodes (fractions).
    #[getter]
    fn strain_nodes<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        numpy::PyArray1::from_slice(py, &self.inner.strain_nodes)
    }

    /// Goal nodes (fractions).
    #[getter]
    fn goal_nodes<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        numpy::PyArray1::from_slice(py, &self.inner.goal_nodes)
    }

    /// Second-dimension nodes (V or °C).
    #[getter]
    fn second_nodes<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        numpy::PyArray1::from_slice(py, &self.inner.second_nodes)
    }

    /// The learning space, `"voltage-strain"` or `"temperature-strain"`.
    #[getter]
    fn space(&self) -> &'static str {
        self.inner.space.name()
    }

    /// Tolerance it was learned for, % strain.
    #[getter]
    fn tolerance_pct(&self) -> f64 {
        self.inner.metadata.tolerance_pct
    }

    /// The goal range it was learned for, `(low, high)`, % strain: 0.1–3.2 %
    /// narrowed to what the wire reaches on both branches (0.1–3.2 % for a
    /// file of an older `sma`). `evaluate` draws its random cases in it.
    #[getter]
    fn goal_range_pct(&self) -> (f64, f64) {
        let (lo, hi) = self.inner.metadata.learned_goal_range();
        (lo * 100.0, hi * 100.0)
    }

    fn __repr__(&self) -> String {
        let p = &self.inner;
        format!(
            "Policy(space='{}', strain_nodes={}, goal_nodes={}, actions={}, tolerance_pct={}, episodes={})",
            p.space.name(),
            p.strain_nodes.len(),
            p.goal_nodes.len(),
            p.action_voltages_v.len(),
            p.metadata.tolerance_pct,
            p.metadata.episodes
        )
    }
}

fn config_arg(config: Option<&Bound<'_, PyAny>>) -> PyResult<ModelConfig> {
    let Some(c) = config else {
        return Ok(ModelConfig::default());
    };
    if let Ok(d) = c.cast::<PyDict>() {
        return config_from(Some(d), "config");
    }
    let path: std::path::PathBuf = c.extract().map_err(|_| {
        PyTypeError::new_err("config must be a dict of `sma config` keys or a TOML path")
    })?;
    let text = std::fs::read_to_string(&path)
        .map_err(|e| PyValueError::new_err(format!("config {}: {e}", path.display())))?;
    let cfg: ModelConfig = toml_config(&text)
        .map_err(|e| PyValueError::new_err(format!("config {}: {e}", path.display())))?;
    cfg.validate().map_err(value_error)?;
    Ok(cfg)
}

fn toml_config(text: &str) -> Result<ModelConfig, String> {
    toml::from_str(text).map_err(|e| e.to_string())
}

/// A refused goal range or list, naming the argument (`goals_pct`,
/// `initial_pct`).
fn goal_error(e: sma_rl::goals::GoalError) -> PyErr {
    match &e {
        sma_rl::goals::GoalError::Unreachable { list, .. } => {
            PyValueError::new_err(format!("{list}_pct: {e}"))
        }
        _ => PyValueError::new_err(e.to_string()),
    }
}

fn sim_plant(
    cfg: &ModelConfig,
    seed: u64,
) -> PyResult<sma_rl::plant::SimulatedPlant<TanhHysteresis<TANH_MEMORY>>> {
    sma_rl::plant::SimulatedPlant::new(
        cfg,
        TanhHysteresis::new(cfg.tanh, cfg.wire.ambient_c),
        15.0,
        sma_rl::plant::SensorNoise::default(),
        seed,
    )
    .map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Learns a policy on the simulated wire, as `sma learn` does (without the
/// GIL), and returns it. `config` is a dict of `sma config` keys or a TOML
/// path; `goals_pct` a list of goals (default: any goal in 0.1–3.2 %,
/// narrowed to what the wire reaches on both branches, as the policy's
/// `goal_range_pct` says).
#[pyfunction]
#[pyo3(signature = (config = None, episodes = 1_000_000, tolerance_pct = 0.05, goals_pct = None, seed = 1, max_actions = 30))]
fn learn(
    py: Python<'_>,
    config: Option<&Bound<'_, PyAny>>,
    episodes: u64,
    tolerance_pct: f64,
    goals_pct: Option<Vec<f64>>,
    seed: u64,
    max_actions: u32,
) -> PyResult<PyPolicy> {
    use sma_rl::learn::{LearnConfig, QTable, Silent};
    use sma_rl::space::{GOAL_RANGE, Space};
    let cfg = config_arg(config)?;
    if !(tolerance_pct.is_finite() && tolerance_pct > 0.0 && tolerance_pct < 3.3) {
        return Err(PyValueError::new_err(format!(
            "tolerance_pct must be in (0, 3.3), not {tolerance_pct}"
        )));
    }
    if episodes == 0 || max_actions == 0 {
        return Err(PyValueError::new_err(
            "episodes and max_actions must be at least 1",
        ));
    }
    let goals = goals_pct
        .map(|g| {
            g.iter()
                .map(|&p| {
                    let s = p / 100.0;
                    if p.is_finite() && s >= GOAL_RANGE.0 && s <= GOAL_RANGE.1 {
                        Ok(s)
                    } else {
                        Err(PyValueError::new_err(format!(
                            "goals_pct value {p} is outside 0.1–3.2 %"
                        )))
                    }
                })
                .collect::<PyResult<Vec<f64>>>()
        })
        .transpose()?;
    let tol = tolerance_pct / 100.0;
    let run = LearnConfig {
        episodes,
        tolerance: tol,
        goals: goals.clone(),
        seed,
        max_actions,
        ..LearnConfig::default()
    };
    let mut plant = sim_plant(&cfg, seed)?;
    // The goals this wire reaches, as `sma learn` narrows them.
    let goal_range = sma_rl::goals::GoalRange::of_plant(&plant, GOAL_RANGE).map_err(goal_error)?;
    let disc = goal_range
        .grids(
            Space::VoltageStrain,
            cfg.supply.max_voltage_v,
            (cfg.preisach.strain_min, cfg.preisach.strain_max),
            tol,
            goals.as_deref(),
        )
        .map_err(goal_error)?;
    let policy = py.detach(|| {
        let mut table = QTable::new(disc, ((1.0 + run.gamma) / 2.0) as f32);
        let outcome = sma_rl::learn::learn(&mut plant, &mut table, &run, &mut Silent)
            .map_err(|e| e.to_string())?;
        let meta = sma_rl::policy::Metadata {
            crate_version: env!("CARGO_PKG_VERSION").into(),
            seed,
            tolerance_pct,
            algorithm: run.algorithm,
            episodes: outcome.episodes,
            plant_actions: outcome.plant_actions,
            hold_s: 15.0,
            model: cfg,
            goal_range: Some([goal_range.range.0, goal_range.range.1]),
        };
        Ok::<_, String>(sma_rl::policy::Policy::from_table(&table, 1, meta))
    });
    policy
        .map(|inner| PyPolicy { inner })
        .map_err(PyValueError::new_err)
}

/// Tests a policy on the simulated wire with the same cases and report as
/// `sma test` (a dict with `tolerance_pct`, `success_rate`, `mean_actions`
/// and `cases`). Random goals and initial strains unless given.
#[pyfunction]
#[pyo3(signature = (policy, goals_pct = None, initial_pct = None, branch = "both", tolerance_pct = None, cases = 500, seed = 2, config = None, max_actions = 30))]
#[allow(clippy::too_many_arguments)]
fn evaluate<'py>(
    py: Python<'py>,
    policy: &PyPolicy,
    goals_pct: Option<Vec<f64>>,
    initial_pct: Option<Vec<f64>>,
    branch: &str,
    tolerance_pct: Option<f64>,
    cases: usize,
    seed: u64,
    config: Option<&Bound<'py, PyAny>>,
    max_actions: u32,
) -> PyResult<Bound<'py, PyAny>> {
    use sma_rl::eval::{PolicyController, Quiet};
    use sma_rl::plant::Branch;
    let cfg = config_arg(config)?;
    let branches: &[Branch] = match branch {
        "heating" => &[Branch::Heating],
        "cooling" => &[Branch::Cooling],
        "both" => &[Branch::Heating, Branch::Cooling],
        other => {
            return Err(PyValueError::new_err(format!(
                "branch must be 'heating', 'cooling' or 'both', not '{other}'"
            )));
        }
    };
    let tol = tolerance_pct.unwrap_or(policy.inner.metadata.tolerance_pct);
    if !(tol.is_finite() && tol > 0.0) {
        return Err(PyValueError::new_err(format!(
            "tolerance_pct must be positive, not {tol}"
        )));
    }
    let frac = |name: &str, v: Option<Vec<f64>>| -> PyResult<Option<Vec<f64>>> {
        v.map(|v| {
            v.into_iter()
                .map(|p| {
                    if p.is_finite() && (0.01..=3.29).contains(&p) {
                        Ok(p / 100.0)
                    } else {
                        Err(PyValueError::new_err(format!(
                            "{name} value {p} is outside 0.01–3.29 %"
                        )))
                    }
                })
                .collect()
        })
        .transpose()
    };
    let (goals, initial) = (
        frac("goals_pct", goals_pct)?,
        frac("initial_pct", initial_pct)?,
    );
    let mut plant = sim_plant(&cfg, seed)?;
    // Random cases in the policy's goal range within what this wire
    // reaches, as `sma test` draws them; listed strains must be reached.
    let list =
        sma_rl::goals::GoalRange::of_plant(&plant, policy.inner.metadata.learned_goal_range())
            .and_then(|r| r.cases(cases, branches, seed, goals.as_deref(), initial.as_deref()))
            .map_err(goal_error)?;
    let inner = &policy.inner;
    let report = py.detach(|| {
        let mut controller = PolicyController::new(inner);
        sma_rl::eval::evaluate(
            &mut plant,
            &mut controller,
            &list,
            tol / 100.0,
            max_actions,
            &mut Quiet,
        )
        .map_err(|e| e.to_string())
    });
    let mut report = report.map_err(PyValueError::new_err)?;
    report.cases.iter_mut().for_each(|c| c.trace.clear());
    let text = serde_json::to_string(&report).map_err(|e| PyValueError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// The native module; `sma/__init__.py` re-exports it.
#[pymodule]
fn _sma(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyWire>()?;
    m.add_class::<PyHysteresis>()?;
    m.add_class::<PyPolicy>()?;
    m.add_class::<PyThermal>()?;
    m.add_function(wrap_pyfunction!(learn, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    m.add_class::<PyWireState>()?;
    m.add_function(wrap_pyfunction!(default_config, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

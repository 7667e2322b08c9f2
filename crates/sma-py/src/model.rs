//! The hysteresis behind `Wire` and `Hysteresis`: either model, with a
//! serializable state for pickle and copy.

use pyo3::prelude::*;
use sma_model::{Hysteresis, ModelConfig, Preisach, TanhHysteresis};

use crate::errors::{config_error, internal_error, param_error};

/// Reversal memory of the tanh model (as in the CLI).
pub(crate) const TANH_MEMORY: usize = 16;
/// Reversal memory of the Preisach model (as in the CLI).
pub(crate) const PREISACH_MEMORY: usize = 64;

/// The hysteresis of a Python object: one of the two models, with a
/// serializable state (for pickle and copy).
// The tanh model stays inline (its update is the hot path); Preisach's 80 kB
// plane is boxed.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, serde::Serialize, serde::Deserialize)]
#[serde(into = "ModelState", try_from = "ModelState")]
pub(crate) enum Model {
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

pub(crate) type DynHysteresis = Model;

/// Pickle state: the configuration, the model name and the object's state,
/// in postcard (which keeps the infinite temperatures of saturated anchors).
pub(crate) fn pickle_state<T: serde::Serialize>(
    config: &ModelConfig,
    model: &str,
    inner: &T,
) -> PyResult<Vec<u8>> {
    postcard::to_allocvec(&(config, model, inner)).map_err(|e| internal_error(e.to_string()))
}

pub(crate) fn unpickle_state<T: serde::de::DeserializeOwned>(
    state: &[u8],
) -> PyResult<(ModelConfig, String, T)> {
    postcard::from_bytes(state).map_err(|e| config_error(format!("not an sma pickle state: {e}")))
}

pub(crate) fn model_name(name: &str) -> PyResult<&'static str> {
    match name {
        "tanh" => Ok("tanh"),
        "preisach" => Ok("preisach"),
        other => Err(config_error(format!(
            "model must be 'tanh' or 'preisach', not '{other}'"
        ))),
    }
}

pub(crate) fn make_hysteresis(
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
                    .map_err(param_error)?,
            )),
            "preisach",
        )),
        other => Err(config_error(format!(
            "model must be 'tanh' or 'preisach', not '{other}'"
        ))),
    }
}

//! The hysteresis behind `Wire` and `Hysteresis`: either model, with a
//! serializable state for pickle and copy.

use pyo3::prelude::*;
use pyo3::types::PyBytes;
use sma_model::{ModelConfig, Preisach, TanhHysteresis};

use crate::errors::{config_error, internal_error, param_error};

pub(crate) use sma_model::{PREISACH_MEMORY, TANH_MEMORY};

/// The hysteresis of a Python object: either model, with a serializable
/// state (for pickle and copy) — sma-model's own enum of the families a
/// configuration describes, so the dispatch is written once there.
pub(crate) type Model = sma_model::LearnerHysteresis;

pub(crate) type DynHysteresis = Model;

/// Pickle state: the configuration, the model name and the object's state,
/// in postcard (which keeps the infinite temperatures of saturated anchors).
pub(crate) fn pickle_state<'py, T: serde::Serialize>(
    py: Python<'py>,
    config: &ModelConfig,
    model: &str,
    inner: &T,
) -> PyResult<Bound<'py, PyBytes>> {
    let bytes = postcard::to_allocvec(&(config, model, inner))
        .map_err(|e| internal_error(e.to_string()))?;
    Ok(PyBytes::new(py, &bytes))
}

/// `temperature_c`, if it is finite (as every temperature a model is moved
/// to must be).
pub(crate) fn finite_temperature(temperature_c: f64) -> PyResult<f64> {
    if temperature_c.is_finite() {
        Ok(temperature_c)
    } else {
        Err(config_error(format!(
            "temperature_c must be finite, not {temperature_c}"
        )))
    }
}

/// A refused pickle state of `sma.{who}` as `sma.ConfigError`.
fn refused(who: &str, why: impl std::fmt::Display) -> PyErr {
    config_error(format!("not an sma.{who} pickle state: {why}"))
}

/// The parts of a pickle state of `sma.{who}` (see [`pickle_state`]),
/// checked: bytes, nothing after the state, a configuration that
/// validates. The model's own checks (sma-model's `Deserialize`: memory
/// lengths within capacity, no NaN, phase fractions in 0–1, valid
/// parameters) run while decoding. Whatever is wrong is `sma.ConfigError`,
/// never a panic.
pub(crate) fn unpickle_state<T: serde::de::DeserializeOwned>(
    who: &str,
    state: &Bound<'_, PyAny>,
) -> PyResult<(ModelConfig, String, T)> {
    let bytes = state.cast::<PyBytes>().map_err(|_| {
        let given = state
            .get_type()
            .name()
            .map_or_else(|_| "another type".to_string(), |n| n.to_string());
        refused(
            who,
            format_args!("a state is the bytes of {who}.__getstate__(), not {given}"),
        )
    })?;
    let bytes = bytes.as_bytes();
    let (parts, rest) =
        postcard::take_from_bytes::<(ModelConfig, String, T)>(bytes).map_err(|e| match e {
            postcard::Error::DeserializeUnexpectedEnd => {
                refused(who, format_args!("cut short at {} bytes", bytes.len()))
            }
            // postcard keeps no message for the checks of the model.
            postcard::Error::SerdeDeCustom => refused(
                who,
                "a value in it is refused (a reversal memory empty or beyond its \
                 capacity, a NaN, a phase fraction outside 0–1, or model parameters \
                 that do not validate)",
            ),
            e => refused(who, e),
        })?;
    if !rest.is_empty() {
        return Err(refused(
            who,
            format_args!("{} bytes after its end", rest.len()),
        ));
    }
    parts
        .0
        .validate()
        .map_err(|e| refused(who, format_args!("its configuration: {e}")))?;
    Ok(parts)
}

/// The model name of a pickle state of `sma.{who}`, checked against the
/// model the state holds and against its configuration: the state of an
/// object that `sma.{who}(model=name, **config)` made.
pub(crate) fn state_model(
    who: &str,
    name: &str,
    model: &Model,
    config: &ModelConfig,
) -> PyResult<&'static str> {
    let (holds, same) = match model {
        Model::Tanh(t) => ("tanh", *t.params() == config.tanh),
        Model::Preisach(p) => ("preisach", *p.params() == config.preisach),
    };
    if name != holds {
        return Err(refused(
            who,
            format_args!("it names the model '{name}' but holds the {holds} model"),
        ));
    }
    if !same {
        return Err(refused(
            who,
            format_args!("its {holds} model's parameters are not those of its configuration"),
        ));
    }
    Ok(holds)
}

/// As [`state_model`], for a wire: its wire and physics parameters too.
pub(crate) fn state_wire_model(
    name: &str,
    wire: &sma_model::Wire<Model>,
    config: &ModelConfig,
) -> PyResult<&'static str> {
    if *wire.params() != config.wire || *wire.physics() != config.physics {
        return Err(refused(
            "Wire",
            "its wire parameters are not those of its configuration",
        ));
    }
    state_model("Wire", name, wire.hysteresis(), config)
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
            Model::Preisach(
                Preisach::<PREISACH_MEMORY>::new(config.preisach, temperature_c)
                    .map_err(param_error)?,
            ),
            "preisach",
        )),
        other => Err(config_error(format!(
            "model must be 'tanh' or 'preisach', not '{other}'"
        ))),
    }
}

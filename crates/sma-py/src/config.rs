//! Configurations from keyword arguments, dicts and TOML files.

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sma_model::ModelConfig;

use crate::errors::{config_error, io_error, param_error};

/// A configuration from keyword arguments named as in `sma config`.
pub(crate) fn config_from(params: Option<&Bound<'_, PyDict>>, who: &str) -> PyResult<ModelConfig> {
    config_over(ModelConfig::default(), params, who)
}

/// `base` with keyword arguments named as in `sma config` over it.
pub(crate) fn config_over(
    base: ModelConfig,
    params: Option<&Bound<'_, PyDict>>,
    who: &str,
) -> PyResult<ModelConfig> {
    let mut config = base;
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
    config.validate().map_err(param_error)?;
    Ok(config)
}

pub(crate) fn config_items(cfg: &ModelConfig) -> Vec<(&'static str, f64)> {
    ModelConfig::KEYS
        .iter()
        .map(|&k| (k, cfg.get(k).expect("every listed key exists")))
        .collect()
}

/// The default configuration (the thesis' wire), as `[("section.name", value)]`.
#[pyfunction]
pub(crate) fn default_config() -> Vec<(&'static str, f64)> {
    config_items(&ModelConfig::default())
}

/// A configuration from `config=`: a dict of `sma config` keys, or the
/// path of a TOML file as `sma --config` reads it (its `[safety]` section
/// included, with the same size bound and checks:
/// [`sma_session::config::load`]).
pub(crate) fn config_file_arg(
    config: Option<&Bound<'_, PyAny>>,
) -> PyResult<sma_session::config::Config> {
    let Some(c) = config else {
        return Ok(sma_session::config::Config::default());
    };
    if let Ok(d) = c.cast::<PyDict>() {
        return Ok(sma_session::config::Config {
            model: config_from(Some(d), "config")?,
            ..Default::default()
        });
    }
    let path: std::path::PathBuf = c.extract().map_err(|_| {
        PyTypeError::new_err("config must be a dict of `sma config` keys or a TOML path")
    })?;
    sma_session::config::load(Some(&path)).map_err(|e| match e {
        sma_session::config::ConfigError::Io { path, source }
            // Not UTF-8 or the like: the content is wrong, not the file.
            if source.kind() != std::io::ErrorKind::InvalidData =>
        {
            io_error("config", &path, &source)
        }
        e => config_error(e.to_string()),
    })
}

/// The model part of `config=` ([`config_file_arg`]).
pub(crate) fn config_arg(config: Option<&Bound<'_, PyAny>>) -> PyResult<ModelConfig> {
    Ok(config_file_arg(config)?.model)
}

//! Configurations from keyword arguments, dicts and TOML files.

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sma_model::ModelConfig;

use crate::errors::{config_error, io_error, param_error};

/// A configuration from keyword arguments named as in `sma config`.
pub(crate) fn config_from(params: Option<&Bound<'_, PyDict>>, who: &str) -> PyResult<ModelConfig> {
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

pub(crate) fn config_arg(config: Option<&Bound<'_, PyAny>>) -> PyResult<ModelConfig> {
    let Some(c) = config else {
        return Ok(ModelConfig::default());
    };
    if let Ok(d) = c.cast::<PyDict>() {
        return config_from(Some(d), "config");
    }
    let path: std::path::PathBuf = c.extract().map_err(|_| {
        PyTypeError::new_err("config must be a dict of `sma config` keys or a TOML path")
    })?;
    let in_file =
        |e: &dyn std::fmt::Display| config_error(format!("config {}: {e}", path.display()));
    let text = std::fs::read_to_string(&path).map_err(|e| match e.kind() {
        // Not UTF-8: the content is wrong, not the file.
        std::io::ErrorKind::InvalidData => in_file(&e),
        _ => io_error("config", &path, &e),
    })?;
    let cfg: ModelConfig = toml_config(&text).map_err(|e| in_file(&e))?;
    cfg.validate().map_err(|e| in_file(&e))?;
    Ok(cfg)
}

fn toml_config(text: &str) -> Result<ModelConfig, String> {
    toml::from_str(text).map_err(|e| e.to_string())
}

//! A configuration file, read once for every front-end: the model
//! (`ModelConfig`: `[wire]`, `[supply]`, `[tanh]`, …) and the device limits
//! of `[safety]`, with a size bound, each refusal naming the file and the
//! key. `sma --config FILE` and Python's `config=` both read files here.

use std::io::Read;
use std::path::{Path, PathBuf};

use sma_daq::protocol::Limits;
use sma_model::{ModelConfig, ParamError};

/// Largest config file read, bytes (1 MiB): a config is a few hundred
/// bytes; `--config /dev/zero` must fail at once, not fill the memory.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// The `[safety]` section: limits a device enforces on its own, sent with
/// `SetLimits` when a session connects (with `[supply] max_voltage_v`). A
/// section of the config file, not of the model (`ModelConfig` knows
/// nothing of it).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// Above this measured temperature the device sets 0 V and latches a
    /// fault, °C.
    pub max_temperature_c: f64,
    /// With no frame from the host for this long (real time) while a voltage
    /// is on, the device sets 0 V and latches a fault, ms.
    pub watchdog_ms: u32,
}

impl Default for Safety {
    /// The limits devices start with (docs/protocol.md).
    fn default() -> Self {
        let device = Limits::default();
        Self {
            max_temperature_c: f64::from(device.max_temperature_c),
            watchdog_ms: device.watchdog_ms,
        }
    }
}

/// One `[safety]` key: its unit, range and meaning (printed by `sma
/// config`, checked when a file is read).
pub struct SafetyKey {
    /// Name in the `[safety]` section.
    pub key: &'static str,
    /// Unit of the value and of `min` and `max`.
    pub unit: &'static str,
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
    /// What the key means.
    pub meaning: &'static str,
    /// Its value in a section.
    pub get: fn(&Safety) -> f64,
}

/// The `[safety]` keys, in the order `sma config` prints them: the one
/// table of their ranges and meanings.
pub const SAFETY_KEYS: &[SafetyKey] = &[
    SafetyKey {
        key: "max_temperature_c",
        unit: "°C",
        min: 30.0,
        max: 150.0,
        meaning: "over-temperature cutoff: above it the device sets 0 V and latches a fault",
        get: |s| s.max_temperature_c,
    },
    SafetyKey {
        key: "watchdog_ms",
        unit: "ms",
        min: 100.0,
        max: 10_000.0,
        meaning: "watchdog: a host silent this long with a voltage on gets 0 V and a latched fault",
        get: |s| f64::from(s.watchdog_ms),
    },
];

impl Safety {
    /// The limits to send: these with the supply limit of `model`.
    pub fn limits(&self, model: &ModelConfig) -> Limits {
        Limits {
            max_voltage_v: model.supply.max_voltage_v as f32,
            max_temperature_c: self.max_temperature_c as f32,
            watchdog_ms: self.watchdog_ms,
        }
    }

    /// Each key within its range ([`SAFETY_KEYS`]); `origin` names where
    /// the section came from.
    pub fn check(&self, origin: &str) -> Result<(), ConfigError> {
        for k in SAFETY_KEYS {
            let v = (k.get)(self);
            if !(v.is_finite() && (k.min..=k.max).contains(&v)) {
                return Err(ConfigError::Safety {
                    origin: origin.to_string(),
                    key: k.key,
                    value: v,
                    min: k.min,
                    max: k.max,
                    unit: k.unit,
                });
            }
        }
        Ok(())
    }
}

/// A whole configuration: the model and the device limits.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Config {
    /// The model (every section but `[safety]`).
    pub model: ModelConfig,
    /// The `[safety]` section (its defaults without one).
    pub safety: Safety,
    /// Whether the file had a `[safety]` section.
    pub has_safety: bool,
}

/// Why a configuration was refused; each names the file (or "default
/// configuration") and, for a value, its key.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be opened or read.
    #[error("config file {}: cannot read it: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The system's error.
        source: std::io::Error,
    },
    /// The file was too large, or is not TOML of the
    /// known sections and keys.
    #[error("config file {}: {message}", .path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// The reader's or the parser's message (with line, column and key).
        message: String,
    },
    /// A model value that is not physical.
    #[error("{origin}: {source}")]
    Param {
        /// Where the value came from: a file, or "default configuration".
        origin: String,
        /// The value and its key.
        source: ParamError,
    },
    /// A `[safety]` value out of its range.
    #[error("{origin}: [safety] {key} = {value}: must be in {min}–{max} {unit}")]
    Safety {
        /// Where the section came from.
        origin: String,
        /// The key.
        key: &'static str,
        /// Its value.
        value: f64,
        /// Smallest accepted value.
        min: f64,
        /// Largest accepted value.
        max: f64,
        /// Unit.
        unit: &'static str,
    },
}

/// `path`'s bytes, refused past `limit` without reading further: `Err(Ok(message))`
/// for a file too large, `Err(Err(io))` for one that cannot be read.
pub fn read_bounded_io(
    path: &Path,
    limit: u64,
    what: &str,
) -> Result<Vec<u8>, Result<String, std::io::Error>> {
    let file = std::fs::File::open(path).map_err(Err)?;
    let mut bytes = Vec::new();
    file.take(limit + 1).read_to_end(&mut bytes).map_err(Err)?;
    if bytes.len() as u64 > limit {
        return Err(Ok(format!(
            "larger than the {} a {what} may be; refused",
            human_bytes(limit)
        )));
    }
    Ok(bytes)
}

/// `path`'s bytes, refused past `limit` without reading further, every
/// failure as a message.
pub fn read_bounded(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>, String> {
    read_bounded_io(path, limit, what).map_err(|e| match e {
        Ok(message) => message,
        Err(io) => format!("cannot read it: {io}"),
    })
}

/// `n` bytes as `1 MiB`, `256 MiB`, or plain bytes.
pub fn human_bytes(n: u64) -> String {
    if n >= 1 << 30 && n.is_multiple_of(1 << 30) {
        format!("{} GiB", n >> 30)
    } else if n >= 1 << 20 && n.is_multiple_of(1 << 20) {
        format!("{} MiB", n >> 20)
    } else {
        format!("{n} bytes")
    }
}

/// The configuration: defaults, overridden by the file at `path` if given,
/// validated (the model and `[safety]`).
pub fn load(path: Option<&Path>) -> Result<Config, ConfigError> {
    let Some(path) = path else {
        let config = Config::default();
        config
            .model
            .validate()
            .map_err(|source| ConfigError::Param {
                origin: "default configuration".into(),
                source,
            })?;
        return Ok(config);
    };
    let syntax = |message: String| ConfigError::Syntax {
        path: path.to_path_buf(),
        message,
    };
    let bytes = read_bounded_io(path, MAX_CONFIG_BYTES, "config file").map_err(|e| match e {
        Ok(message) => syntax(message),
        Err(source) => ConfigError::Io {
            path: path.to_path_buf(),
            source,
        },
    })?;
    let text = String::from_utf8(bytes).map_err(|e| syntax(format!("not UTF-8 text: {e}")))?;
    parse(&text, path)
}

/// The configuration in `text`, read from `path` (for messages).
pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigError> {
    let syntax = |e: toml::de::Error, prefix: &str| ConfigError::Syntax {
        path: path.to_path_buf(),
        message: format!("{prefix}{}", e.to_string().trim_end()),
    };
    let mut table: toml::Table = toml::from_str(text).map_err(|e| syntax(e, ""))?;
    let (safety, has_safety) = match table.remove("safety") {
        Some(v) => (
            serde::Deserialize::deserialize(v).map_err(|e| syntax(e, "[safety]: "))?,
            true,
        ),
        None => (Safety::default(), false),
    };
    let model: ModelConfig = if has_safety {
        serde::Deserialize::deserialize(toml::Value::Table(table)).map_err(|e| syntax(e, ""))?
    } else {
        // Parse the text itself, for errors with line and column.
        toml::from_str(text).map_err(|e| syntax(e, ""))?
    };
    let origin = format!("config file {}", path.display());
    model.validate().map_err(|source| ConfigError::Param {
        origin: origin.clone(),
        source,
    })?;
    safety.check(&origin)?;
    Ok(Config {
        model,
        safety,
        has_safety,
    })
}

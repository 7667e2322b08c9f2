//! The CLI's errors; each message says what was wrong and where it came from.

use std::path::PathBuf;

/// Everything that can make `sma` fail.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A flag value that is out of range or inconsistent.
    #[error("{0}")]
    Usage(String),
    /// The configuration file is not valid TOML or has an unknown key or a
    /// wrong type.
    #[error("config file {path}: {message}")]
    ConfigSyntax {
        /// The file.
        path: PathBuf,
        /// The parser's message, with line, column and key.
        message: String,
    },
    /// A configuration value that is not physical.
    #[error("{origin}: `{}` = {}: {}", source.key, number(source.value), source.reason)]
    Param {
        /// Where the value came from: a file, or "default configuration".
        origin: String,
        /// The value and key.
        source: sma_model::ParamError,
    },
    /// The simulated plant failed while running.
    #[error(transparent)]
    Sim(sma_rl::plant::SimError),
    /// A session's parameters were refused before it ran (they name the
    /// flag and the value).
    #[error(transparent)]
    Setup(#[from] sma_session::learning::SetupError),
    /// A policy or checkpoint file could not be read, written or used.
    #[error(transparent)]
    Policy(#[from] sma_policy::PolicyError),
    /// Something else failed while running (the message says what).
    #[error("{0}")]
    Plant(String),
    /// A device session failed; the driver's error is kept as the cause.
    #[error("{source}{hint}")]
    Device {
        /// The driver's error (it names the port and the request).
        #[source]
        source: sma_daq::driver::DaqError,
        /// What to do about it, if there is something to say (starts with "; ").
        hint: String,
    },
    /// SIGINT or SIGTERM stopped the run after it saved its results.
    #[error("interrupted; results so far were saved")]
    Interrupted,
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file (or "-" for standard output).
        path: String,
        /// The cause.
        source: std::io::Error,
    },
}

/// A number for a message: plain when short, in scientific notation when
/// it would take dozens of digits (`1e308`, not 309 of them).
pub fn number(v: f64) -> String {
    let plain = v.to_string();
    if plain.len() > 12 && v.is_finite() && v != 0.0 {
        format!("{v:e}")
    } else {
        plain
    }
}

impl CliError {
    /// The process exit status for this error: 2 for usage and configuration
    /// errors, 1 for failures while running.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Usage(_)
            | CliError::ConfigSyntax { .. }
            | CliError::Param { .. }
            | CliError::Setup(_) => 2,
            CliError::Io { .. }
            | CliError::Sim(_)
            | CliError::Policy(_)
            | CliError::Plant(_)
            | CliError::Device { .. } => 1,
            CliError::Interrupted => 130,
        }
    }

    /// True if standard output was closed by its reader.
    pub fn is_broken_pipe(&self) -> bool {
        matches!(self, CliError::Io { source, .. } if source.kind() == std::io::ErrorKind::BrokenPipe)
    }

    /// An I/O error on `path`.
    pub fn io(path: impl Into<String>, source: std::io::Error) -> Self {
        CliError::Io {
            path: path.into(),
            source,
        }
    }
}

/// A log or live server error, naming the flag: `--live ADDR` for the
/// server's.
impl From<sma_log::Error> for CliError {
    fn from(e: sma_log::Error) -> Self {
        match e {
            sma_log::Error::Io { path, source } => CliError::Io { path, source },
            sma_log::Error::Listen { address, source } => {
                CliError::Usage(format!("--live {address}: cannot listen there: {source}"))
            }
            sma_log::Error::Thread { address, source } => {
                CliError::Plant(format!("--live {address}: no server thread: {source}"))
            }
            sma_log::Error::Interrupted => CliError::Interrupted,
        }
    }
}

//! The exceptions of `sma`, and the conversions of the core crates' errors
//! into them.
//!
//! ```text
//! SmaError(Exception)                   base of every error sma raises itself
//! ├── ConfigError(SmaError, ValueError) a bad parameter, argument, configuration or pickle state
//! ├── PolicyError(SmaError, ValueError) a bad or corrupt policy file or table
//! └── DeviceError(SmaError, OSError)    a DAQ device: no reply, refused, gone, a latched fault
//! ```
//!
//! `daq_error` sorts the driver's errors: a limit the device refused
//! (above its hard ceiling) is a `ConfigError`, everything else about the
//! device (it cannot be opened, does not answer, refuses a request, went
//! away, has a latched fault) a `DeviceError` whose message names the port
//! and the request; an OS error's `errno` is kept.
//!
//! A missing file (policy, config) raises the builtin `FileNotFoundError`,
//! other I/O errors `OSError` or its builtin subclass (`PermissionError`,
//! `IsADirectoryError`, …), with `errno`, `strerror` and `filename` set as
//! `open()` sets them. An unknown keyword or an argument of the wrong type
//! stays a `TypeError`, as in any Python function.
//!
//! Because `ConfigError` and `PolicyError` are `ValueError`s, code written
//! against the older `ValueError`s keeps working. That multiple
//! inheritance is beyond `pyo3::create_exception!`, which takes one base
//! (and expands to `unsafe` code, which this workspace forbids), so the
//! classes are made once by calling `type(name, bases, namespace)` and kept
//! in [`PyOnceLock`]s; raising one needs no module import.

use std::path::Path;

use pyo3::exceptions::{
    PyException, PyFileExistsError, PyFileNotFoundError, PyIsADirectoryError, PyNotADirectoryError,
    PyOSError, PyPermissionError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};

/// One of the exception classes of `sma`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Class {
    /// `sma.SmaError`.
    Sma,
    /// `sma.ConfigError`.
    Config,
    /// `sma.PolicyError`.
    Policy,
    /// `sma.DeviceError`.
    Device,
}

static SMA_ERROR: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static CONFIG_ERROR: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static POLICY_ERROR: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static DEVICE_ERROR: PyOnceLock<Py<PyType>> = PyOnceLock::new();

impl Class {
    /// Every class, base first.
    pub(crate) const ALL: [Class; 4] = [Class::Sma, Class::Config, Class::Policy, Class::Device];

    /// The class name, as exported from `sma`.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Class::Sma => "SmaError",
            Class::Config => "ConfigError",
            Class::Policy => "PolicyError",
            Class::Device => "DeviceError",
        }
    }

    fn doc(self) -> &'static str {
        match self {
            Class::Sma => "Base class of every error that sma raises itself.",
            Class::Config => {
                "A bad parameter, argument or configuration value, or a pickle state that is \
                 not one sma wrote; the message names the value and where it came from. \
                 Also a ValueError."
            }
            Class::Policy => {
                "A policy file or table that is not a usable policy (corrupt, truncated, of \
                 another format or version, or too large). Also a ValueError."
            }
            Class::Device => {
                "An error talking to a DAQ device (sma.Daq, or an environment with port=): \
                 the port cannot be opened, the device does not answer in time, refuses a \
                 request, went away, or has a latched fault. The message names the port and \
                 the request. Also an OSError."
            }
        }
    }

    fn cell(self) -> &'static PyOnceLock<Py<PyType>> {
        match self {
            Class::Sma => &SMA_ERROR,
            Class::Config => &CONFIG_ERROR,
            Class::Policy => &POLICY_ERROR,
            Class::Device => &DEVICE_ERROR,
        }
    }

    /// The class object, made on first use.
    pub(crate) fn type_object(self, py: Python<'_>) -> PyResult<Bound<'_, PyType>> {
        let t = self
            .cell()
            .get_or_try_init(py, || -> PyResult<Py<PyType>> {
                let bases = match self {
                    Class::Sma => PyTuple::new(py, [py.get_type::<PyException>()])?,
                    Class::Config | Class::Policy => PyTuple::new(
                        py,
                        [Class::Sma.type_object(py)?, py.get_type::<PyValueError>()],
                    )?,
                    Class::Device => PyTuple::new(
                        py,
                        [Class::Sma.type_object(py)?, py.get_type::<PyOSError>()],
                    )?,
                };
                let namespace = PyDict::new(py);
                namespace.set_item("__module__", "sma")?;
                namespace.set_item("__doc__", self.doc())?;
                let class = py
                    .get_type::<PyType>()
                    .call1((self.name(), bases, namespace))?;
                Ok(class.cast_into::<PyType>()?.unbind())
            })?;
        Ok(t.bind(py).clone())
    }

    /// An exception of this class with `message`.
    pub(crate) fn new_err(self, message: impl Into<String>) -> PyErr {
        let message = message.into();
        Python::attach(|py| match self.type_object(py) {
            Ok(t) => PyErr::from_type(t, message),
            Err(e) => e,
        })
    }
}

/// `sma.ConfigError` with `message`.
pub(crate) fn config_error(message: impl Into<String>) -> PyErr {
    Class::Config.new_err(message)
}

/// The initial-state branch named `name` (`"heating"` or `"cooling"`), or
/// `sma.ConfigError` naming it.
pub(crate) fn branch(name: &str) -> PyResult<sma_rl::plant::Branch> {
    match name {
        "heating" => Ok(sma_rl::plant::Branch::Heating),
        "cooling" => Ok(sma_rl::plant::Branch::Cooling),
        other => Err(config_error(format!(
            "branch must be 'heating' or 'cooling', not '{other}'"
        ))),
    }
}

/// `sma.PolicyError` with `message`.
pub(crate) fn policy_error(message: impl Into<String>) -> PyErr {
    Class::Policy.new_err(message)
}

/// `sma.DeviceError` with `message`.
pub(crate) fn device_error(message: impl Into<String>) -> PyErr {
    Class::Device.new_err(message)
}

/// An error of the DAQ driver as the exception it is (see the module docs).
pub(crate) fn daq_error(e: sma_daq::driver::DaqError) -> PyErr {
    use sma_daq::driver::DaqError as E;
    use sma_daq::protocol::ErrorCode;
    match &e {
        E::LimitRefused { .. } => config_error(e.to_string()),
        E::Io { port, source } => match source.raw_os_error() {
            // As OSError(errno, strerror, filename): `errno` is set and the
            // message reads `[Errno 5] ...: '/dev/pts/3'`.
            Some(errno) => {
                // Python prints the errno itself.
                let text = source.to_string();
                let reason = text
                    .strip_suffix(&format!(" (os error {errno})"))
                    .unwrap_or(&text)
                    .to_string();
                Python::attach(|py| match Class::Device.type_object(py) {
                    Ok(t) => PyErr::from_type(t, (errno, reason, port.clone())),
                    Err(err) => err,
                })
            }
            None => device_error(e.to_string()),
        },
        E::Refused {
            code: ErrorCode::Faulted,
            port,
            ..
        } => device_error(format!(
            "{e}: a fault is latched (a watchdog trip or the over-temperature cutoff; \
             read_sample() says which); check the rig, then clear_fault(), or \
             `sma clear-fault --port {port}`"
        )),
        E::Faulted { port, .. } => device_error(format!(
            "{e}; check the rig, then clear_fault(), or `sma clear-fault --port {port}`"
        )),
        _ => device_error(e.to_string()),
    }
}

/// `sma.SmaError` itself: for what should not happen (a state or report
/// that does not serialize), so that it is still an error of sma.
pub(crate) fn internal_error(message: impl Into<String>) -> PyErr {
    Class::Sma.new_err(message)
}

/// A parameter the model refused, naming its `section.name` key.
pub(crate) fn param_error(e: sma_model::ParamError) -> PyErr {
    config_error(e.to_string())
}

/// A policy file that could not be read, written or used: the file's own
/// I/O errors as the builtin `OSError` family, everything about its content
/// (including a file too large to be a policy) as `sma.PolicyError`.
pub(crate) fn policy_file_error(e: sma_rl::policy::PolicyError) -> PyErr {
    match &e {
        sma_rl::policy::PolicyError::Io { path, source }
            if source.kind() != std::io::ErrorKind::InvalidData =>
        {
            io_error("policy", Path::new(path), source)
        }
        _ => policy_error(e.to_string()),
    }
}

/// An I/O error on `path` (the `what` file: "policy", "config") as the
/// builtin exception `open()` would raise: `FileNotFoundError`,
/// `PermissionError`, … or `OSError`, with `errno`, `strerror` and
/// `filename`, so that `str(e)` reads
/// `[Errno 2] config: No such file or directory: 'cfg.toml'`.
pub(crate) fn io_error(what: &str, path: &Path, e: &std::io::Error) -> PyErr {
    use std::io::ErrorKind as K;
    let file = path.display().to_string();
    let Some(errno) = e.raw_os_error() else {
        // Not from the OS: no errno to give, the message says it all.
        let message = format!("{what} {file}: {e}");
        return match e.kind() {
            K::NotFound => PyFileNotFoundError::new_err(message),
            _ => PyOSError::new_err(message),
        };
    };
    // Rust's message ends with " (os error N)"; Python prints the errno itself.
    let text = e.to_string();
    let reason = text
        .strip_suffix(&format!(" (os error {errno})"))
        .unwrap_or(&text);
    let args = (errno, format!("{what}: {reason}"), file);
    match e.kind() {
        K::NotFound => PyFileNotFoundError::new_err(args),
        K::PermissionDenied => PyPermissionError::new_err(args),
        K::AlreadyExists => PyFileExistsError::new_err(args),
        K::IsADirectory => PyIsADirectoryError::new_err(args),
        K::NotADirectory => PyNotADirectoryError::new_err(args),
        _ => PyOSError::new_err(args),
    }
}

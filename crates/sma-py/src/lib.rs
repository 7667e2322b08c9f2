//! Python bindings for the sma wire model: `import sma`.
//!
//! Thin wrappers: every call converts its arguments, calls `sma-model`,
//! `sma-rl` or the DAQ driver of `sma-daq`, and converts the result. Errors
//! become the exceptions of [`errors`]: `sma.ConfigError` for a bad value,
//! `sma.PolicyError` for a bad policy file, `sma.DeviceError` for a device,
//! the builtin `FileNotFoundError` / `OSError` for a file that cannot be
//! read, `TypeError` for an unknown keyword; never a panic.
//!
//! One module per Python class (`wire`, `assembly`, `wire_state`, `hysteresis`,
//! `thermal`, `policy`; `daq` for `sma.Daq`, with `daq_stream` for its
//! `SampleStream`, `daq_types` for `Sample` and its dicts, and `daq_link`
//! for the connection and the Ctrl-C watcher under them), the functions
//! `learn` and `evaluate` in `learning`, `sensor=` and the environment's
//! session plant on the wire's resistance in `sensed`, the pair plant
//! under `sma/Pair-v0` in `pair`, the model enum behind `Wire` and
//! `Hysteresis` and its pickle state in `model`, keyword and TOML
//! configurations in `config`.

use pyo3::prelude::*;

use errors::config_error;

mod assembly;
mod config;
mod daq;
mod daq_link;
mod daq_stream;
mod daq_types;
pub mod errors;
mod hysteresis;
mod learning;
mod live;
mod model;
mod pair;
mod policy;
mod sensed;
mod thermal;
mod wire;
mod wire_state;

pub use daq::PyDaq;
pub use daq_stream::PyStream;
pub use daq_types::PySample;
pub use hysteresis::PyHysteresis;
pub use policy::PyPolicy;
pub use thermal::PyThermal;
pub use wire::PyWire;
pub use wire_state::PyWireState;

/// A 1-D float64 array argument, checked for NaN.
fn finite_array(name: &str, a: &numpy::PyReadonlyArray1<'_, f64>) -> PyResult<Vec<f64>> {
    let v = a
        .as_slice()
        .map_err(|_| config_error(format!("{name} must be a contiguous 1-D float64 array")))?;
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(config_error(format!(
            "{name}[{i}] is {}, not a finite number",
            v[i]
        )));
    }
    Ok(v.to_vec())
}

/// The native module; `sma/__init__.py` re-exports it.
#[pymodule]
fn _sma(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyWire>()?;
    m.add_class::<assembly::PyAssembly>()?;
    m.add_class::<pair::PyPairPlant>()?;
    m.add_class::<PyHysteresis>()?;
    m.add_class::<PyPolicy>()?;
    m.add_class::<PyThermal>()?;
    m.add_function(wrap_pyfunction!(learning::learn, m)?)?;
    m.add_function(wrap_pyfunction!(learning::evaluate, m)?)?;
    m.add_class::<PyWireState>()?;
    m.add_class::<PyDaq>()?;
    m.add_class::<PySample>()?;
    m.add_class::<PyStream>()?;
    m.add_class::<sensed::PySensedPlant>()?;
    m.add_function(wrap_pyfunction!(sensed::check_sensor, m)?)?;
    m.add_function(wrap_pyfunction!(config::default_config, m)?)?;
    for class in errors::Class::ALL {
        m.add(class.name(), class.type_object(m.py())?)?;
    }
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // The goals a policy is learned for unless told, fractions.
    m.add("GOAL_RANGE", sma_policy::GOAL_RANGE)?;
    Ok(())
}

//! `sensor=` from Python: the sensor and its resistance-to-strain map as
//! arguments, and `sma._sma.SensedPlant`, the session plant of
//! `sma_session` (a device whose loop closes on the wire's own
//! resistance) under the Gymnasium environment's `sensor="resistance…"`.
//!
//! The estimate is the session layer's ([`sma_session::sensing::sense`]
//! over [`sma_session::daq_plant::DaqPlant`]): no controller, state or
//! reset reads the position channel; a position measured beside it is
//! passed on only to score.

use std::sync::Mutex;
use std::sync::atomic::Ordering;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use sma_model::{EstimatorInput, Sensor};
use sma_policy::policy::SensingMap;
use sma_rl::plant::{Observation, Plant};
use sma_session::plant::{AnyPlant, StopFlags};
use sma_session::sensing::SenseError;

use crate::errors::{config_error, device_error};
use crate::learning::{open_error, plant_error, source, watched};
use crate::policy::PyPolicy;

/// The sensor named by `sensor=`.
pub(crate) fn sensor_arg(name: &str) -> PyResult<Sensor> {
    Sensor::from_name(name).ok_or_else(|| {
        config_error(format!(
            "sensor must be 'position', 'resistance' or 'resistance+temperature', not '{name}'"
        ))
    })
}

/// The map of `sensing=`: a dict, its JSON text, or a `sma.Policy` whose
/// metadata carries one (`None`: not given, or a policy without one).
pub(crate) fn sensing_arg(
    py: Python<'_>,
    sensing: Option<&Bound<'_, PyAny>>,
) -> PyResult<Option<SensingMap>> {
    let Some(v) = sensing else {
        return Ok(None);
    };
    if let Ok(p) = v.cast::<PyPolicy>() {
        return Ok(p.get().inner.metadata.sensing);
    }
    let text: String = if let Ok(s) = v.extract::<String>() {
        s
    } else {
        py.import("json")?.call_method1("dumps", (v,))?.extract()?
    };
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| config_error(format!("sensing: not a resistance-to-strain map: {e}")))
}

/// A session's refusal of its sensor, in the keywords of Python (`sensor=`,
/// `sensing=`, `port=`).
pub(crate) fn sense_error(e: SenseError) -> PyErr {
    match e {
        SenseError::NotADevice { sensor } => config_error(format!(
            "sensor='{sensor}': the resistance is read from a device's measured voltage and \
             current, and the simulated wire measures neither; give port= (`sma virtual-daq \
             --preset flexinol` serves a simulated rig that measures them)"
        )),
        SenseError::NoMap { sensor, origin } => config_error(format!(
            "sensor='{sensor}': {origin} has no resistance-to-strain map; give sensing= (a map \
             from `sma adapt --sensor {sensor}` or `sma fit --sensor {sensor} --sensing-out`, \
             or a policy that carries one)"
        )),
        SenseError::WrongMap {
            sensor,
            map,
            origin,
        } => config_error(format!(
            "sensor='{sensor}': {origin}'s map was calibrated for sensor='{map}'; calibrate one \
             for '{sensor}'"
        )),
        SenseError::Plant(e) => plant_error(e),
        e => config_error(e.to_string()),
    }
}

/// The wire on a device, its loop closed on the estimate of a map from
/// its resistance (see the module docs). Made by `sma.env.WireEnv(port=…,
/// sensor="resistance…")`; not part of the public API.
#[pyclass(name = "SensedPlant", module = "sma._sma", frozen)]
pub struct PySensedPlant {
    plant: Mutex<Option<AnyPlant>>,
    stop: StopFlags,
    map: SensingMap,
    max_voltage_v: f64,
    port: String,
}

impl PySensedPlant {
    /// Runs `f` on the open plant without the GIL, Ctrl-C stopping it at
    /// 0 V (the stop flags are cleared for the next call).
    fn call<T: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut AnyPlant) -> PyResult<T> + Send,
    ) -> PyResult<T> {
        let result = watched(py, &self.stop, || {
            let mut guard = self.plant.lock().unwrap_or_else(|e| e.into_inner());
            match guard.as_mut() {
                Some(p) => Ok(f(p)),
                None => Err(()),
            }
        });
        self.stop.stop.store(false, Ordering::Relaxed);
        self.stop.abort.store(false, Ordering::Relaxed);
        match result? {
            Ok(r) => r,
            Err(()) => Err(device_error(format!(
                "{}: this environment's device is closed",
                self.port
            ))),
        }
    }

    /// The temperature the loop may read: the thermocouple's with
    /// `resistance+temperature`; with `resistance` (no thermocouple) the
    /// one the map reads from the electrical power, `T∞ + V I / h A`.
    fn temperature_c(&self, o: &Observation) -> f64 {
        let e = &self.map.estimator;
        match e.input {
            EstimatorInput::Thermocouple => o.temperature_c,
            EstimatorInput::Power => {
                let r = sma_session::sensing::reading(o, true);
                match e.coordinates(&r) {
                    Some((_, y)) => y * 100.0 + sma_model::sensing::ESTIMATOR_REFERENCE_C,
                    None if !r.driven => e.ambient_c,
                    None => f64::NAN,
                }
            }
        }
    }

    fn dict<'py>(&self, py: Python<'py>, o: &Observation) -> PyResult<Bound<'py, PyDict>> {
        if !o.strain.is_finite() {
            return Err(device_error(format!(
                "{}: the map gives no strain for the sample at {} s (voltage {} V, current {:?} A)",
                self.port, o.time_s, o.voltage_v, o.current_a
            )));
        }
        let d = PyDict::new(py);
        d.set_item("time_s", o.time_s)?;
        d.set_item("voltage_v", o.voltage_v)?;
        d.set_item("temperature_c", self.temperature_c(o))?;
        d.set_item("strain", o.strain)?;
        d.set_item("measured_strain", o.position_strain)?;
        d.set_item("current_a", o.current_a)?;
        Ok(d)
    }
}

#[pymethods]
impl PySensedPlant {
    /// Connects to `port` and starts a session there as `sma test --port
    /// --sensor` does (the limits and `[sensors]` calibration of `config`
    /// sent, a latched fault refused), closing its loop on `sensing`'s
    /// estimate as `sensor`. Refused by name before anything is driven: a
    /// sensor that is not resistive, no map or another sensor's map, a
    /// device that does not measure its current (or reports no
    /// temperature where the map reads one).
    #[new]
    #[pyo3(signature = (port, sensor, sensing = None, config = None, baud = 115_200, hold_s = 15.0))]
    fn new(
        py: Python<'_>,
        port: String,
        sensor: &str,
        sensing: Option<&Bound<'_, PyAny>>,
        config: Option<&Bound<'_, PyAny>>,
        baud: u32,
        hold_s: f64,
    ) -> PyResult<Self> {
        let sensor = sensor_arg(sensor)?;
        if !sensor.is_resistive() {
            return Err(config_error(format!(
                "sensor='{}': SensedPlant closes its loop on the wire's resistance",
                sensor.name()
            )));
        }
        let map = sensing_arg(py, sensing)?;
        let origin = if sensing.is_some() {
            "sensing"
        } else {
            "sensing (not given)"
        };
        sma_session::sensing::check(sensor, map.as_ref(), origin, true).map_err(sense_error)?;
        let map = map.expect("check refuses a resistive sensor without a map");
        let file = crate::config::config_file_arg(config)?;
        let cfg = file.model;
        let src = source(&file, Some(port.clone()), baud);
        let stop = StopFlags::default();
        let opened = watched(py, &stop, || -> PyResult<AnyPlant> {
            let mut plant = AnyPlant::open(&cfg, &src, hold_s, 0, &stop).map_err(open_error)?;
            sma_session::sensing::sense(&mut plant, sensor, Some(&map), origin)
                .map_err(sense_error)?;
            Ok(plant)
        })??;
        let max_voltage_v = opened.max_voltage_v();
        Ok(Self {
            plant: Mutex::new(Some(opened)),
            stop,
            map,
            max_voltage_v,
            port,
        })
    }

    /// The supply limit in force, V: the lower of the configuration's and
    /// the device's.
    #[getter]
    fn max_voltage_v(&self) -> f64 {
        self.max_voltage_v
    }

    /// The sensor the loop closes on.
    #[getter]
    fn sensor(&self) -> &'static str {
        self.map.sensor.name()
    }

    /// The device's port.
    #[getter]
    fn port(&self) -> &str {
        &self.port
    }

    /// The wire now, without driving it: a dict of `time_s`, `voltage_v`,
    /// `temperature_c` (see the class docs), `strain` (the estimate),
    /// `measured_strain` (the position sensor's, `None` where there is
    /// none) and `current_a`.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let o = self.call(py, |p| p.observe().map_err(plant_error))?;
        self.dict(py, &o)
    }

    /// Holds `voltage_v` (clamped to the supply limit) for `duration_s`.
    fn hold<'py>(
        &self,
        py: Python<'py>,
        voltage_v: f64,
        duration_s: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        if !voltage_v.is_finite() {
            return Err(config_error(format!(
                "voltage_v {voltage_v}: not a finite number"
            )));
        }
        if !(duration_s.is_finite() && duration_s >= 0.0) {
            return Err(config_error(format!(
                "duration_s {duration_s}: must be a finite number of seconds, at least 0"
            )));
        }
        let o = self.call(py, |p| {
            p.hold_for(voltage_v, duration_s).map_err(plant_error)
        })?;
        self.dict(py, &o)
    }

    /// Brings the wire to `strain` (as estimated) on `branch` (`"heating"`
    /// or `"cooling"`) by measured holds, as every device session places
    /// its initial states.
    fn reach<'py>(
        &self,
        py: Python<'py>,
        strain: f64,
        branch: &str,
    ) -> PyResult<Bound<'py, PyDict>> {
        let branch = crate::errors::branch(branch)?;
        let o = self.call(py, |p| p.reach(branch, strain).map_err(plant_error))?;
        self.dict(py, &o)
    }

    /// 0 V, and the port is freed; closing twice is a no-op.
    fn close(&self, py: Python<'_>) {
        let taken = self.plant.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(mut p) = taken {
            py.detach(move || {
                p.rest();
                drop(p);
            });
        }
    }
}

/// Checks, before anything is opened, that a session can close its loop
/// on `sensor` with `sensing` (see [`sensing_arg`]), on a device
/// (`on_device`) or the simulated wire: a `ValueError` naming `sensor`
/// (or `sensing`) otherwise. What `sma.env.WireEnv` asks first.
#[pyfunction]
#[pyo3(name = "_check_sensor", signature = (sensor, sensing = None, on_device = false))]
pub(crate) fn check_sensor(
    py: Python<'_>,
    sensor: &str,
    sensing: Option<&Bound<'_, PyAny>>,
    on_device: bool,
) -> PyResult<()> {
    let sensor = sensor_arg(sensor)?;
    let map = sensing_arg(py, sensing)?;
    let origin = if sensing.is_some() {
        "sensing"
    } else {
        "sensing (not given)"
    };
    sma_session::sensing::check(sensor, map.as_ref(), origin, on_device).map_err(sense_error)
}

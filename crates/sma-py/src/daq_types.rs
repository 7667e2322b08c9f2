//! What `sma.Daq` hands back: `sma.Sample`, and the dicts of a device's
//! info, limits, policy table and run; and the policy image `flash` sends.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use sma_daq::protocol::{DeviceInfo, Limits, Sample, TableInfo, capability, status};

use crate::errors::{io_error, policy_error, policy_file_error};
use crate::policy::PyPolicy;

/// One measurement of a rig, as the DAQ device reported it. The fields
/// are named as in the MCAP logs of `sma` (`/sma/samples`); strain is a
/// fraction (`strain`) and a percentage (`strain_pct`), time is the
/// device's clock.
#[pyclass(name = "Sample", module = "sma", frozen, get_all)]
#[derive(Debug, Clone, PartialEq)]
pub struct PySample {
    /// Device time since the device started, s.
    t_s: f64,
    /// Voltage applied (commanded, after the device's clamp), V.
    voltage_v: f64,
    /// Voltage across the wire as measured, V; `None` where the device
    /// does not measure it (no `measures_voltage` capability).
    measured_voltage_v: Option<f64>,
    /// Current through the wire as measured, A; `None` where the device has
    /// no current sense (no `measures_current` capability).
    current_a: Option<f64>,
    /// Wire temperature (calibrated thermocouple), °C.
    temperature_c: f64,
    /// Contraction strain ΔL / L, fraction.
    strain: f64,
    /// Contraction ΔL (calibrated position transducer), mm.
    contraction_mm: f64,
    /// Wire length, mm: the configured length × (1 − strain), as in the logs.
    length_mm: f64,
    /// Thermocouple, raw counts.
    thermocouple_raw: i32,
    /// Position transducer, raw counts.
    position_raw: i32,
    /// The status word (bits: watchdog, over_temperature, clamped,
    /// streaming, holding, running).
    status: u16,
    /// The stream counter of a streamed sample (from 0 at `stream()`,
    /// counting samples the device produced, so a gap is samples lost);
    /// `None` for a sample that answered a request.
    index: Option<u16>,
}

/// A device's `f32` as the `f64` it was written as, and its µs as seconds:
/// the session's conversions, so Python and `sma` report the same numbers.
pub(crate) use sma_session::standalone::{seconds, wide};

/// The names of the status flags, bit 0 first (as in docs/protocol.md).
pub(crate) const FLAG_NAMES: [(&str, u16); 6] = [
    ("watchdog", status::WATCHDOG),
    ("over_temperature", status::OVER_TEMPERATURE),
    ("clamped", status::CLAMPED),
    ("streaming", status::STREAMING),
    ("holding", status::HOLDING),
    ("running", status::RUNNING),
];

/// The names of the latched faults in a status (the session's names).
pub(crate) use sma_session::device::fault_names;

impl PySample {
    /// `s` for a wire of `length_mm` from a device with `capabilities`;
    /// `index` for a streamed one.
    pub(crate) fn new(s: &Sample, length_mm: f64, capabilities: u32, index: Option<u16>) -> Self {
        let strain = wide(s.strain);
        let measured = capabilities & capability::MEASURES_VOLTAGE != 0 && s.voltage_v.is_finite();
        Self {
            t_s: seconds(s.time_us),
            voltage_v: wide(s.commanded_v),
            measured_voltage_v: measured.then(|| wide(s.voltage_v)),
            current_a: s.has_current().then(|| wide(s.current_a)),
            temperature_c: wide(s.temperature_c),
            strain,
            contraction_mm: wide(s.contraction_mm),
            length_mm: length_mm * (1.0 - strain),
            thermocouple_raw: s.thermocouple_raw,
            position_raw: s.position_raw,
            status: s.status,
            index,
        }
    }

    fn flag(&self, bit: u16) -> bool {
        self.status & bit != 0
    }
}

#[pymethods]
impl PySample {
    /// Strain in percent.
    #[getter]
    fn strain_pct(&self) -> f64 {
        self.strain * 100.0
    }

    /// The wire's resistance `V / I`, Ω (the measured voltage where there
    /// is one); `None` without a measured current, or below 10 mA (a wire
    /// at rest).
    #[getter]
    fn resistance_ohm(&self) -> Option<f64> {
        let across = self.measured_voltage_v.unwrap_or(self.voltage_v);
        sma_model::physics::measured_resistance_ohm(across, self.current_a?)
    }

    /// The watchdog tripped (latched until `clear_fault()`): no frame from
    /// the host in time; the device set 0 V.
    #[getter]
    fn watchdog(&self) -> bool {
        self.flag(status::WATCHDOG)
    }

    /// The over-temperature cutoff latched 0 V (until `clear_fault()`).
    #[getter]
    fn over_temperature(&self) -> bool {
        self.flag(status::OVER_TEMPERATURE)
    }

    /// The last voltage asked for was outside 0 … the limit, and was clamped.
    #[getter]
    fn clamped(&self) -> bool {
        self.flag(status::CLAMPED)
    }

    /// Samples are being streamed.
    #[getter]
    fn streaming(&self) -> bool {
        self.flag(status::STREAMING)
    }

    /// A hold is in progress.
    #[getter]
    fn holding(&self) -> bool {
        self.flag(status::HOLDING)
    }

    /// A standalone run (`Daq.run`) is in progress.
    #[getter]
    fn running(&self) -> bool {
        self.flag(status::RUNNING)
    }

    /// The latched faults, by name (`[]`, `["watchdog"]`, …).
    #[getter]
    fn faults(&self) -> Vec<&'static str> {
        fault_names(self.status)
    }

    /// The sample as a dict: the log's fields, the raw counts, the status
    /// word and each flag by name.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("t_s", self.t_s)?;
        d.set_item("voltage_v", self.voltage_v)?;
        d.set_item("temperature_c", self.temperature_c)?;
        d.set_item("strain_pct", self.strain * 100.0)?;
        d.set_item("length_mm", self.length_mm)?;
        d.set_item("measured_voltage_v", self.measured_voltage_v)?;
        d.set_item("current_a", self.current_a)?;
        d.set_item("resistance_ohm", self.resistance_ohm())?;
        d.set_item("strain", self.strain)?;
        d.set_item("contraction_mm", self.contraction_mm)?;
        d.set_item("thermocouple_raw", self.thermocouple_raw)?;
        d.set_item("position_raw", self.position_raw)?;
        d.set_item("status", self.status)?;
        for (name, bit) in FLAG_NAMES {
            d.set_item(name, self.flag(bit))?;
        }
        d.set_item("index", self.index)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let flags: Vec<&str> = FLAG_NAMES
            .iter()
            .filter(|&&(_, bit)| self.flag(bit))
            .map(|&(name, _)| name)
            .collect();
        format!(
            "Sample(t_s={}, voltage_v={}, temperature_c={:.3}, strain_pct={:.4}, length_mm={:.4}, flags=[{}])",
            self.t_s,
            self.voltage_v,
            self.temperature_c,
            self.strain * 100.0,
            self.length_mm,
            flags.join(", ")
        )
    }
}

/// Limits as a dict with the protocol's field names.
pub(crate) fn limits_dict<'py>(py: Python<'py>, l: &Limits) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("max_voltage_v", wide(l.max_voltage_v))?;
    d.set_item("max_temperature_c", wide(l.max_temperature_c))?;
    d.set_item("watchdog_ms", l.watchdog_ms)?;
    Ok(d)
}

/// What `Daq.hello()` returns.
pub(crate) fn info_dict<'py>(
    py: Python<'py>,
    port: &str,
    info: &DeviceInfo,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("port", port)?;
    d.set_item("protocol_version", info.protocol_version)?;
    d.set_item("board", info.name())?;
    let [a, b, c] = info.firmware_version;
    d.set_item("firmware_version", format!("{a}.{b}.{c}"))?;
    let caps: Vec<&str> = [
        ("hold", capability::HOLD),
        ("stream", capability::STREAM),
        ("policy_table", capability::POLICY_TABLE),
        ("simulated", capability::SIMULATED),
        ("measures_voltage", capability::MEASURES_VOLTAGE),
        ("measures_current", capability::MEASURES_CURRENT),
        ("moves", capability::MOVES),
    ]
    .into_iter()
    .filter(|&(_, bit)| info.capabilities & bit != 0)
    .map(|(name, _)| name)
    .collect();
    d.set_item("capabilities", caps)?;
    d.set_item("simulated", info.capabilities & capability::SIMULATED != 0)?;
    d.set_item("limits", limits_dict(py, &info.limits)?)?;
    d.set_item("ceilings", limits_dict(py, &info.ceilings)?)?;
    d.set_item("max_stream_wall_hz", wide(info.max_stream_wall_hz))?;
    d.set_item("time_scale", wide(info.time_scale))?;
    Ok(d)
}

/// A policy table on the device as a dict.
pub(crate) fn table_dict<'py>(py: Python<'py>, t: &TableInfo) -> PyResult<Bound<'py, PyDict>> {
    summary_dict(py, &sma_session::standalone::TableSummary::from(t))
}

/// A table summary as `Daq.table()` and `Daq.flash()` return it (the
/// session's serialisation, as `sma run --json` writes it).
pub(crate) fn summary_dict<'py>(
    py: Python<'py>,
    t: &sma_session::standalone::TableSummary,
) -> PyResult<Bound<'py, PyDict>> {
    let value = serde_json::to_value(t).expect("a table summary serialises");
    let d = PyDict::new(py);
    if let serde_json::Value::Object(map) = value {
        for (k, v) in map {
            match v {
                serde_json::Value::String(s) => d.set_item(k, s)?,
                serde_json::Value::Number(n) if n.is_u64() => d.set_item(k, n.as_u64())?,
                serde_json::Value::Number(n) => d.set_item(k, n.as_f64())?,
                _ => unreachable!("a table summary holds strings and numbers"),
            }
        }
    }
    Ok(d)
}

/// The binary image of `policy`: a `sma.Policy`, or the path of a policy
/// file (`policy.json`) or of a binary table (`sma export --format bin`).
/// A missing file is `FileNotFoundError`, one that is not a usable policy
/// `sma.PolicyError`.
pub(crate) fn policy_image(policy: &Bound<'_, PyAny>) -> PyResult<Vec<u8>> {
    use sma_policy::image::{self, Image};
    // The encoder checks the table as the device will (sma_policy::layout).
    let encode = |p: &sma_policy::Policy, what: &str| {
        image::encode(p).map_err(|e| policy_error(format!("{what}: no binary table: {e}")))
    };
    let bytes = if let Ok(p) = policy.cast::<PyPolicy>() {
        encode(&p.get().inner, "the policy")?
    } else {
        let path: std::path::PathBuf = policy.extract().map_err(|_| {
            pyo3::exceptions::PyTypeError::new_err(
                "policy must be a sma.Policy or the path of a policy file or binary table",
            )
        })?;
        let raw = read_policy_file(&path)?;
        if raw.starts_with(&image::MAGIC) {
            raw
        } else {
            let p = sma_policy::Policy::load(&path).map_err(policy_file_error)?;
            encode(&p, &format!("policy {}", path.display()))?
        }
    };
    Image::parse(&bytes)
        .map_err(|e| policy_error(format!("the policy is not a valid table: {e}")))?;
    Ok(bytes)
}

fn read_policy_file(path: &std::path::Path) -> PyResult<Vec<u8>> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(|e| io_error("policy", path, &e))?;
    let mut bytes = Vec::new();
    file.take(sma_rl::policy::MAX_POLICY_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| io_error("policy", path, &e))?;
    if bytes.len() as u64 > sma_rl::policy::MAX_POLICY_BYTES {
        return Err(policy_error(format!(
            "policy {}: larger than {} bytes, not a policy",
            path.display(),
            sma_rl::policy::MAX_POLICY_BYTES
        )));
    }
    Ok(bytes)
}

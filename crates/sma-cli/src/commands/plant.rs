//! The plant a session runs on: the built-in simulated wire, or a DAQ
//! device on a serial port (`--port`).

use sma_daq::driver::{DaqError, Started, fault_text};
use sma_daq::protocol::{DeviceInfo, capability};
use sma_model::{ModelConfig, SensorNoise};
use sma_session::DaqPlant;
pub use sma_session::plant::{
    AnyPlant, Connected, Link, OpenError, PlantError, PlantSource, StopFlags,
};

use crate::error::CliError;

/// The error of a device session, kept as the cause, with what to do about
/// it; a stop by the user is [`CliError::Interrupted`].
pub fn device_error(e: DaqError) -> CliError {
    let hint = match &e {
        DaqError::Interrupted { .. } | DaqError::Aborted { .. } => {
            eprintln!("{e}");
            return CliError::Interrupted;
        }
        DaqError::Faulted { port, .. } => format!(
            "; check the rig, then clear it with `sma clear-fault --port {port}` or run again with --clear-fault"
        ),
        DaqError::Refused {
            port,
            code: sma_daq::protocol::ErrorCode::Faulted,
            ..
        } => format!(
            "; the device cut the voltage and latched a fault (over-temperature above its \
             max_temperature_c, or a watchdog trip); check the rig, then clear it with \
             `sma clear-fault --port {port}`"
        ),
        DaqError::LimitRefused { field, .. } => {
            let key = match *field {
                "max_voltage_v" => "[supply] max_voltage_v",
                "max_temperature_c" => "[safety] max_temperature_c",
                "watchdog_ms" => "[safety] watchdog_ms",
                other => other,
            };
            let origin = if key.starts_with("[safety]") {
                crate::config::safety().1
            } else {
                "the configuration".into()
            };
            format!("; lower {key} in {origin} (`sma config` lists the keys)")
        }
        _ => String::new(),
    };
    CliError::Device { source: e, hint }
}

/// The stop flags of this process (Ctrl-C, SIGTERM) for a device session.
pub fn stop_flags() -> StopFlags {
    StopFlags {
        stop: crate::signals::stop_flag(),
        abort: crate::signals::abort_flag(),
    }
}

/// Reports on standard error what a session start found and did: a fault
/// cleared (as `--clear-fault` asked), and the device with the limits in
/// force.
fn report_started(port: &str, info: &DeviceInfo, started: &Started) {
    if started.cleared != 0 {
        eprintln!(
            "{port}: cleared a latched fault ({}), as --clear-fault asked",
            fault_text(started.cleared)
        );
    }
    let l = started.limits;
    eprintln!(
        "{port}: {} {}.{}.{}, protocol {}; limits in force: {} V, {} °C, watchdog {} ms; capabilities: {}",
        info.name(),
        info.firmware_version[0],
        info.firmware_version[1],
        info.firmware_version[2],
        info.protocol_version,
        l.max_voltage_v,
        l.max_temperature_c,
        l.watchdog_ms,
        capability_text(info.capabilities),
    );
}

/// The capability flags in words (`hold, stream, …, measures-current`).
pub fn capability_text(bits: u32) -> String {
    let names: Vec<&str> = capability::names(bits).collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

/// Connects to a device and prepares the session ([`sma_session::plant::connect`]):
/// a latched fault is reported (and cleared only with `--clear-fault`), the
/// configured limits are sent and what the device took is reported on
/// stderr, the calibration (`[sensors]`) is set, and the stop flags are
/// given to the driver.
pub fn connect_device(cfg: &ModelConfig, link: &Link) -> Result<Connected, CliError> {
    let c = sma_session::plant::connect(cfg, link, &stop_flags()).map_err(device_error)?;
    report_started(&link.port, c.daq.info(), &c.started);
    Ok(c)
}

/// A session error as the CLI reports it.
pub fn open_error(e: OpenError) -> CliError {
    match e {
        OpenError::Hold(v) => {
            CliError::Usage(format!("--hold {v}: must be a positive number of seconds"))
        }
        OpenError::Param { origin, source } => CliError::Param { origin, source },
        // Refused before anything ran: the configuration's fault.
        OpenError::Sim(e) => CliError::Usage(e.to_string()),
        OpenError::Device(e) => device_error(e),
        other => CliError::Usage(other.to_string()),
    }
}

/// A plant error as the CLI reports it.
pub fn plant_error(e: PlantError) -> CliError {
    match e {
        PlantError::Sim(e) => CliError::Sim(e),
        PlantError::Daq(e) => device_error(e),
        other => CliError::Usage(other.to_string()),
    }
}

impl From<PlantError> for CliError {
    fn from(e: PlantError) -> Self {
        plant_error(e)
    }
}

impl From<sma_session::evaluation::EvalError> for CliError {
    fn from(e: sma_session::evaluation::EvalError) -> Self {
        match e {
            sma_session::evaluation::EvalError::Setup(e) => CliError::Setup(e),
            sma_session::evaluation::EvalError::Open(e) => open_error(e),
            e => CliError::Usage(e.to_string()),
        }
    }
}

impl From<OpenError> for CliError {
    fn from(e: OpenError) -> Self {
        open_error(e)
    }
}

/// The plant of `--port`, `--rig` or the simulated wire of `cfg`.
pub fn open(
    cfg: &ModelConfig,
    port: &crate::args::PortArgs,
    hold_s: f64,
    noise: SensorNoise,
    seed: u64,
) -> Result<AnyPlant, CliError> {
    let source = port.source(cfg, noise)?;
    if let PlantSource::Device(link) = &source {
        sma_session::learning::hold(hold_s)?;
        let c = connect_device(cfg, link)?;
        return Ok(AnyPlant::new(DaqPlant::new(c.runtime, c.daq, hold_s, cfg)));
    }
    AnyPlant::open(cfg, &source, hold_s, seed, &stop_flags()).map_err(open_error)
}

/// [`open`] for a session that closes its loop on the measured strain
/// (learning, testing, adapting): a device that reports no position is
/// refused before anything is driven ([`AnyPlant::require_position`]).
pub fn open_measured(
    cfg: &ModelConfig,
    port: &crate::args::PortArgs,
    hold_s: f64,
    noise: SensorNoise,
    seed: u64,
) -> Result<AnyPlant, CliError> {
    let mut plant = open(cfg, port, hold_s, noise, seed)?;
    plant.require_position().map_err(plant_error)?;
    Ok(plant)
}

/// [`open`] for a session that closes its loop on `sensor`'s strain: the
/// position sensor's ([`open_measured`]), or with a resistive sensor the
/// estimate of `map` (`origin` names where it came from) on a device that
/// measures its current ([`sma_session::sensing::sense`]); refused by name
/// before anything is driven.
#[allow(clippy::too_many_arguments)]
pub fn open_sensed(
    cfg: &ModelConfig,
    port: &crate::args::PortArgs,
    hold_s: f64,
    noise: SensorNoise,
    seed: u64,
    sensor: sma_model::Sensor,
    map: Option<&sma_policy::policy::SensingMap>,
    origin: &str,
) -> Result<AnyPlant, CliError> {
    sma_session::sensing::check(sensor, map, origin, port.port.is_some())?;
    let mut plant = open(cfg, port, hold_s, noise, seed)?;
    sma_session::sensing::sense(&mut plant, sensor, map, origin)?;
    Ok(plant)
}

impl From<sma_session::sensing::SenseError> for CliError {
    fn from(e: sma_session::sensing::SenseError) -> Self {
        match e {
            sma_session::sensing::SenseError::Plant(e) => plant_error(e),
            e => CliError::Usage(e.to_string()),
        }
    }
}

/// What the plant of `--port`, `--rig` or the simulated wire is, for reports.
pub fn describe(cfg: &ModelConfig, port: &crate::args::PortArgs) -> String {
    match port.source(cfg, SensorNoise::default()) {
        Ok(source) => source.describe(cfg),
        Err(_) => PlantSource::MODEL.describe(cfg),
    }
}

/// On a device: what it is and the limits it enforces (read back after the
/// session sent them), for reports and logs.
pub fn device_json(plant: &AnyPlant) -> Option<serde_json::Value> {
    let info = plant.device_info()?;
    Some(serde_json::json!({
        "name": info.name(),
        "protocol_version": info.protocol_version,
        "capabilities": capability::names(info.capabilities).collect::<Vec<_>>(),
        "limits": {
            "max_voltage_v": info.limits.max_voltage_v,
            "max_temperature_c": info.limits.max_temperature_c,
            "watchdog_ms": info.limits.watchdog_ms,
        },
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_limit_names_its_config_key_and_keeps_the_cause() {
        let e = device_error(DaqError::LimitRefused {
            port: "/dev/x".into(),
            field: "max_temperature_c",
            wanted: 140.0,
            device: 120.0,
        });
        let text = e.to_string();
        assert!(
            text.contains("max_temperature_c = 140")
                && text.contains("lower [safety] max_temperature_c in default configuration"),
            "{text}"
        );
        assert!(
            std::error::Error::source(&e).is_some(),
            "the driver's error is kept"
        );
        let e = device_error(DaqError::LimitRefused {
            port: "/dev/x".into(),
            field: "max_voltage_v",
            wanted: 3.0,
            device: 2.8,
        });
        assert!(e.to_string().contains("[supply] max_voltage_v"), "{e}");
        assert!(matches!(
            device_error(DaqError::Interrupted {
                port: "/dev/x".into()
            }),
            CliError::Interrupted
        ));
    }
}

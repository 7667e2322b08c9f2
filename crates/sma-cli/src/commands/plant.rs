//! The plant a session runs on: the built-in simulated wire, or a DAQ
//! device on a serial port (`--port`).

use std::time::Duration;

use clap::Args;
use sma_daq::driver::{Daq, DaqError, DaqPlant, Session, calibration, fault_text};
use sma_model::{Hysteresis, ModelConfig, RigPreset, TanhHysteresis};
use sma_rl::plant::{Branch, Observation, Plant, SensorNoise, SimError, SimulatedPlant};

use super::TANH_MEMORY;
use crate::error::CliError;

/// Where the wire is.
#[derive(Debug, Args, Clone)]
pub struct PortArgs {
    /// Run on a DAQ device on this serial port instead of the built-in
    /// simulated wire (`sma ports` lists ports; `sma virtual-daq` makes one).
    #[arg(long, value_name = "DEV")]
    pub port: Option<String>,
    /// Baud rate of `--port`.
    #[arg(long, default_value_t = 115_200, value_name = "N")]
    pub baud: u32,
    /// How long to wait for a reply from the device, ms.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    pub timeout_ms: u64,
    /// Clear a latched fault of the device (watchdog trip, over-temperature
    /// cutoff) on connect; without it a faulted device is refused. Check
    /// the rig first.
    #[arg(long)]
    pub clear_fault: bool,
    /// Run on a preset virtual wire, in this process, instead of the
    /// learner's model: `flexinol` or `dynalloy`, wires that are not the
    /// model (the wires `sma virtual-daq --preset` serves, with their sensor
    /// noise), or `ideal`. For trying a policy or a workflow on a wire that
    /// differs from the model without a device.
    #[arg(long, value_name = "PRESET", value_parser = parse_rig, conflicts_with = "port")]
    pub rig: Option<RigPreset>,
}

/// Parses a [`RigPreset`] name, listing the presets when it is unknown.
pub fn parse_rig(name: &str) -> Result<RigPreset, String> {
    RigPreset::from_name(name).ok_or_else(|| {
        let names: Vec<String> = RigPreset::ALL
            .iter()
            .map(|p| format!("{} ({})", p.name(), p.about()))
            .collect();
        format!("unknown preset; the presets are: {}", names.join("; "))
    })
}

/// A device to connect to.
#[derive(Debug, Clone, Copy)]
pub struct Link<'a> {
    /// Its serial port.
    pub port: &'a str,
    /// Baud rate.
    pub baud: u32,
    /// Reply timeout, ms.
    pub timeout_ms: u64,
    /// `--clear-fault`.
    pub clear_fault: bool,
}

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

/// Connects to a device and prepares the session: a latched fault is
/// reported (and cleared only with `--clear-fault`), the configured limits
/// (`[supply] max_voltage_v`, `[safety]`) are sent and what the device took
/// is reported on stderr, the calibration (`[sensors]`) is set, and the
/// stop flags are given to the driver. Returns the runtime the connection
/// lives on, and the connection.
pub fn connect_device(
    cfg: &ModelConfig,
    link: Link<'_>,
) -> Result<(tokio::runtime::Runtime, Daq), CliError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::io(link.port, e))?;
    let (safety, _) = crate::config::safety();
    let session = Session {
        limits: safety.limits(cfg),
        calibration: Some(calibration(cfg)),
        clear_fault: link.clear_fault,
    };
    let daq = rt.block_on(async {
        let mut daq = Daq::connect(
            link.port,
            link.baud,
            Duration::from_millis(link.timeout_ms.max(1)),
        )
        .await?;
        daq.set_stop(crate::signals::stop_flag(), crate::signals::abort_flag());
        let started = daq.start_session(&session).await?;
        if started.cleared != 0 {
            eprintln!(
                "{}: cleared a latched fault ({}), as --clear-fault asked",
                link.port,
                fault_text(started.cleared)
            );
        }
        let info = daq.info();
        let l = started.limits;
        eprintln!(
            "{}: {} {}.{}.{}, protocol {}; limits in force: {} V, {} °C, watchdog {} ms",
            link.port,
            info.name(),
            info.firmware_version[0],
            info.firmware_version[1],
            info.firmware_version[2],
            info.protocol_version,
            l.max_voltage_v,
            l.max_temperature_c,
            l.watchdog_ms
        );
        Ok::<_, DaqError>(daq)
    });
    Ok((rt, daq.map_err(device_error)?))
}

/// Either plant, behind one type.
pub enum AnyPlant {
    /// The simulated wire.
    Sim(Box<SimulatedPlant<TanhHysteresis<TANH_MEMORY>>>),
    /// A device.
    Daq(Box<DaqPlant>),
    /// A simulated wire of any hysteresis: a preset virtual wire, in
    /// process (`--rig`), or the learner's density Preisach model (a
    /// configuration with `[density]`).
    Rig(Box<SimulatedPlant<Box<dyn Hysteresis + Send>>>),
}

/// A plant error, the plant's own.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// The simulated wire's.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The device's.
    #[error(transparent)]
    Daq(#[from] DaqError),
}

impl From<PlantError> for CliError {
    fn from(e: PlantError) -> Self {
        match e {
            PlantError::Sim(e) => CliError::Plant(e.to_string()),
            PlantError::Daq(e) => device_error(e),
        }
    }
}

impl AnyPlant {
    /// The simulated wire of `cfg`: the Preisach model of its `[density]`
    /// section when that is set, else its tanh model
    /// (`ModelConfig::learner_hysteresis`).
    pub fn sim(
        cfg: &ModelConfig,
        hold_s: f64,
        noise: SensorNoise,
        seed: u64,
    ) -> Result<Self, CliError> {
        if !(hold_s.is_finite() && hold_s > 0.0) {
            return Err(CliError::Usage(format!(
                "--hold {hold_s}: must be a positive number of seconds"
            )));
        }
        if cfg.density.is_set() {
            let hysteresis = cfg
                .learner_hysteresis(cfg.wire.ambient_c)
                .map_err(|source| CliError::Param {
                    origin: "[density]".into(),
                    source,
                })?;
            return SimulatedPlant::new(cfg, hysteresis, hold_s, noise, seed)
                .map(|p| AnyPlant::Rig(Box::new(p)))
                .map_err(|e| CliError::Usage(e.to_string()));
        }
        SimulatedPlant::new(
            cfg,
            TanhHysteresis::new(cfg.tanh, cfg.wire.ambient_c),
            hold_s,
            noise,
            seed,
        )
        .map(|p| AnyPlant::Sim(Box::new(p)))
        .map_err(|e| CliError::Usage(e.to_string()))
    }

    /// The wire of a preset (`--rig`), with its sensor noise.
    pub fn rig(preset: RigPreset, hold_s: f64, seed: u64) -> Result<Self, CliError> {
        if !(hold_s.is_finite() && hold_s > 0.0) {
            return Err(CliError::Usage(format!(
                "--hold {hold_s}: must be a positive number of seconds"
            )));
        }
        let config = preset.config();
        let hysteresis =
            preset
                .hysteresis(config.wire.ambient_c)
                .map_err(|source| CliError::Param {
                    origin: format!("--rig {}", preset.name()),
                    source,
                })?;
        let noise = if preset == RigPreset::Ideal {
            SensorNoise::default()
        } else {
            super::daq::NOISE
        };
        SimulatedPlant::new(&config, hysteresis, hold_s, noise, seed)
            .map(|p| AnyPlant::Rig(Box::new(p)))
            .map_err(|e| CliError::Usage(e.to_string()))
    }

    /// The device on `--port`, the preset wire of `--rig`, or the simulated
    /// wire.
    pub fn open(
        cfg: &ModelConfig,
        port: &PortArgs,
        hold_s: f64,
        noise: SensorNoise,
        seed: u64,
    ) -> Result<Self, CliError> {
        if let Some(preset) = port.rig {
            if noise != SensorNoise::default() {
                return Err(CliError::Usage(
                    "--noise-strain and --noise-temperature: a --rig preset has its own sensor noise"
                        .into(),
                ));
            }
            return Self::rig(preset, hold_s, seed);
        }
        match &port.port {
            None => Self::sim(cfg, hold_s, noise, seed),
            Some(dev) => {
                if noise != SensorNoise::default() {
                    return Err(CliError::Usage("--noise-strain and --noise-temperature are for the simulated wire, not --port".into()));
                }
                if !(hold_s.is_finite() && hold_s > 0.0) {
                    return Err(CliError::Usage(format!(
                        "--hold {hold_s}: must be a positive number of seconds"
                    )));
                }
                let (rt, daq) = connect_device(
                    cfg,
                    Link {
                        port: dev,
                        baud: port.baud,
                        timeout_ms: port.timeout_ms,
                        clear_fault: port.clear_fault,
                    },
                )?;
                Ok(AnyPlant::Daq(Box::new(DaqPlant::new(rt, daq, hold_s, cfg))))
            }
        }
    }

    /// What the plant is, for reports: the hysteresis model of the
    /// simulated wire of `cfg` (`"tanh"`, `"density Preisach"`), the preset
    /// of `--rig`, or the device on `--port`.
    pub fn describe(cfg: &ModelConfig, port: &PortArgs) -> String {
        match (&port.port, port.rig) {
            (Some(dev), _) => format!("the device on {dev}"),
            (None, Some(preset)) => format!("the {} preset wire (--rig)", preset.name()),
            (None, None) => format!("the simulated wire's {} model", cfg.learner_model()),
        }
    }

    /// Whether this is a device.
    pub fn is_device(&self) -> bool {
        matches!(self, AnyPlant::Daq(_))
    }

    /// On a device: what it is and the limits it enforces (read back after
    /// the session sent them), for reports and logs.
    pub fn device_json(&self) -> Option<serde_json::Value> {
        let AnyPlant::Daq(p) = self else {
            return None;
        };
        let info = p.info();
        Some(serde_json::json!({
            "name": info.name(),
            "protocol_version": info.protocol_version,
            "limits": {
                "max_voltage_v": info.limits.max_voltage_v,
                "max_temperature_c": info.limits.max_temperature_c,
                "watchdog_ms": info.limits.watchdog_ms,
            },
        }))
    }

    /// On a device: 0 V now (between learning and evaluation, on the way out).
    pub fn rest(&mut self) {
        if let AnyPlant::Daq(p) = self {
            p.zero();
        }
    }
}

macro_rules! each {
    ($self:ident, $p:ident => $e:expr) => {
        match $self {
            AnyPlant::Sim($p) => $e.map_err(PlantError::Sim),
            AnyPlant::Rig($p) => $e.map_err(PlantError::Sim),
            AnyPlant::Daq($p) => $e.map_err(PlantError::Daq),
        }
    };
}

macro_rules! both {
    ($self:ident, $p:ident => $e:expr) => {
        match $self {
            AnyPlant::Sim($p) => $e,
            AnyPlant::Rig($p) => $e,
            AnyPlant::Daq($p) => $e,
        }
    };
}

impl AnyPlant {
    /// Holds `voltage_v` for `duration_s`, not counted as a plant action.
    pub fn hold_for(&mut self, voltage_v: f64, duration_s: f64) -> Result<Observation, PlantError> {
        each!(self, p => p.hold_for(voltage_v, duration_s))
    }
}

impl Plant for AnyPlant {
    type Error = PlantError;

    fn observe(&mut self) -> Result<Observation, PlantError> {
        each!(self, p => p.observe())
    }

    fn apply(&mut self, voltage_v: f64) -> Result<Observation, PlantError> {
        each!(self, p => p.apply(voltage_v))
    }

    fn reach(&mut self, branch: Branch, strain: f64) -> Result<Observation, PlantError> {
        each!(self, p => p.reach(branch, strain))
    }

    fn hold_s(&self) -> f64 {
        both!(self, p => p.hold_s())
    }

    fn max_voltage_v(&self) -> f64 {
        both!(self, p => p.max_voltage_v())
    }

    fn strain_range(&self) -> (f64, f64) {
        both!(self, p => p.strain_range())
    }

    fn resistance_ohm(&self) -> f64 {
        both!(self, p => p.resistance_ohm())
    }

    fn actions(&self) -> u64 {
        both!(self, p => p.actions())
    }

    fn reset_actions(&self) -> u64 {
        both!(self, p => p.reset_actions())
    }

    fn true_strain(&self) -> Option<f64> {
        both!(self, p => p.true_strain())
    }

    fn reachable_range(&self) -> Option<(f64, f64)> {
        both!(self, p => p.reachable_range())
    }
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

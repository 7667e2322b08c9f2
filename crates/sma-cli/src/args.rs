//! Argument types that several commands share: where the wire is
//! (`--port`, `--rig`, the simulated wire), the simulated wire's sensor
//! noise, and the link to a device for the table commands; each with its
//! conversion to what the session layer takes.

use std::str::FromStr;
use std::time::Duration;

use clap::Args;
use sma_model::{ModelConfig, RigPreset, SensorNoise};
use sma_session::plant::{Link, PlantSource};

use crate::error::CliError;

/// Where the wire is.
#[derive(Debug, Args, Clone)]
pub struct PortArgs {
    /// Run on a DAQ device on this serial port instead of the built-in
    /// simulated wire (`sma ports` lists ports; `sma virtual-daq` makes one).
    #[arg(long, value_name = "DEV")]
    pub port: Option<String>,
    #[command(flatten)]
    pub options: LinkOptions,
    /// Run on a preset virtual wire, in this process, instead of the
    /// learner's model: `flexinol` or `dynalloy`, wires that are not the
    /// model (the wires `sma virtual-daq --preset` serves, with their sensor
    /// noise), or `ideal`. For trying a policy or a workflow on a wire that
    /// differs from the model without a device.
    #[arg(long, value_name = "PRESET", value_parser = parse_rig, conflicts_with = "port")]
    pub rig: Option<RigPreset>,
}

/// How to talk to a device, besides its port.
#[derive(Debug, Args, Clone)]
pub struct LinkOptions {
    /// Baud rate of the device's port.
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
}

impl LinkOptions {
    /// The link to `port`, with the `[safety]` limits and the supply limit
    /// of `cfg`.
    pub fn link(&self, port: &str, cfg: &ModelConfig) -> Link {
        let (safety, _) = crate::config::safety();
        Link {
            port: port.to_string(),
            baud: self.baud,
            timeout: Duration::from_millis(self.timeout_ms.max(1)),
            clear_fault: self.clear_fault,
            limits: safety.limits(cfg),
        }
    }
}

/// Parses a [`RigPreset`] name, listing the presets when it is unknown.
/// What a session's strain comes from (`--sensor`).
#[derive(Debug, Args, Clone)]
pub struct SensorArgs {
    /// What the controller's strain comes from: `position` (the device's
    /// position transducer), `resistance` (the wire's own resistance, `V /
    /// I`, and the electrical power: no thermocouple), or
    /// `resistance+temperature` (resistance and thermocouple). With a
    /// resistive sensor no controller, state or reset reads the position
    /// channel; a position measured beside it only scores
    /// (docs/self-sensing.md).
    #[arg(long, default_value = "position", value_name = "SENSOR", value_parser = parse_sensor)]
    pub sensor: sma_model::Sensor,
    /// The resistance-to-strain map to read with a resistive `--sensor`
    /// (a JSON file as `sma adapt` writes it beside its policy), instead of
    /// the policy's own.
    #[arg(long, value_name = "FILE")]
    pub sensing: Option<std::path::PathBuf>,
}

impl SensorArgs {
    /// The map of `--sensing`, if given.
    pub fn map(&self) -> Result<Option<sma_policy::policy::SensingMap>, CliError> {
        let Some(path) = &self.sensing else {
            return Ok(None);
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| CliError::io(format!("--sensing {}", path.display()), e))?;
        serde_json::from_str(&text).map(Some).map_err(|e| {
            CliError::Usage(format!(
                "--sensing {}: not a resistance-to-strain map: {e}",
                path.display()
            ))
        })
    }
}

/// Parses `--sensor`.
pub fn parse_sensor(name: &str) -> Result<sma_model::Sensor, String> {
    sma_model::Sensor::from_name(name).ok_or_else(|| {
        let names: Vec<&str> = sma_model::Sensor::ALL.iter().map(|s| s.name()).collect();
        format!("unknown sensor; the sensors are: {}", names.join(", "))
    })
}

pub fn parse_rig(name: &str) -> Result<RigPreset, String> {
    RigPreset::from_name(name).ok_or_else(|| {
        let names: Vec<String> = RigPreset::ALL
            .iter()
            .map(|p| format!("{} ({})", p.name(), p.about()))
            .collect();
        format!("unknown preset; the presets are: {}", names.join("; "))
    })
}

impl PortArgs {
    /// The device link of `--port` (with the `[safety]` limits and the
    /// supply limit of `cfg`), if there is one.
    pub fn link(&self, cfg: &ModelConfig) -> Option<Link> {
        Some(self.options.link(self.port.as_ref()?, cfg))
    }

    /// Where the wire is: `--port`, `--rig`, or the simulated wire with
    /// `noise` (refused with the other two: they have their own sensors).
    pub fn source(&self, cfg: &ModelConfig, noise: SensorNoise) -> Result<PlantSource, CliError> {
        let noisy = noise != SensorNoise::default();
        if let Some(preset) = self.rig {
            if noisy {
                return Err(CliError::Usage(
                    "--noise-strain and --noise-temperature: a --rig preset has its own sensor noise"
                        .into(),
                ));
            }
            return Ok(PlantSource::Rig(preset));
        }
        match self.link(cfg) {
            Some(_) if noisy => Err(CliError::Usage(
                "--noise-strain and --noise-temperature are for the simulated wire, not --port"
                    .into(),
            )),
            Some(link) => Ok(PlantSource::Device(link)),
            None => Ok(PlantSource::Model { noise }),
        }
    }
}

/// Sensor noise of the simulated plant.
#[derive(Debug, Args, Clone, Copy)]
pub struct NoiseArgs {
    /// Standard deviation of the strain sensor, % strain.
    #[arg(long, default_value_t = 0.0, value_name = "PCT")]
    pub noise_strain: f64,
    /// Standard deviation of the thermocouple, °C.
    #[arg(long, default_value_t = 0.0, value_name = "C")]
    pub noise_temperature: f64,
}

impl NoiseArgs {
    /// Checked noise.
    pub fn noise(&self) -> Result<SensorNoise, CliError> {
        for (flag, v) in [
            ("--noise-strain", self.noise_strain),
            ("--noise-temperature", self.noise_temperature),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(CliError::Usage(format!(
                    "{flag} {v}: must be a non-negative number"
                )));
            }
        }
        Ok(SensorNoise {
            strain_sigma: self.noise_strain / 100.0,
            temperature_sigma_c: self.noise_temperature,
        })
    }
}

/// The serial link (the device is required here).
#[derive(Debug, Args, Clone)]
pub struct LinkArgs {
    /// The device's serial port (`sma ports` lists ports).
    #[arg(long, value_name = "DEV")]
    pub port: String,
    #[command(flatten)]
    pub options: LinkOptions,
}

impl LinkArgs {
    /// The link, with the `[safety]` limits and the supply limit of `cfg`.
    pub fn link(&self, cfg: &ModelConfig) -> Link {
        self.options.link(&self.port, cfg)
    }
}

/// A comma-separated list of numbers, as a flag takes it (`2.7,0.1,-1`).
#[derive(Debug, Clone, PartialEq)]
pub struct List(pub Vec<f64>);

impl FromStr for List {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        text.split(',')
            .enumerate()
            .map(|(i, item)| {
                item.trim()
                    .parse::<f64>()
                    .map_err(|e| format!("item {} ({item:?}) is not a number: {e}", i + 1))
            })
            .collect::<Result<Vec<f64>, String>>()
            .map(List)
    }
}

impl std::ops::Deref for List {
    type Target = [f64];

    fn deref(&self) -> &[f64] {
        &self.0
    }
}

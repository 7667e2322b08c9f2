//! The plant a session runs on: the built-in simulated wire, or a DAQ
//! device on a serial port (`--port`).

use std::time::Duration;

use clap::Args;
use sma_daq::driver::DaqPlant;
use sma_model::{ModelConfig, TanhHysteresis};
use sma_rl::plant::{Branch, Observation, Plant, SensorNoise, SimulatedPlant};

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
}

/// Either plant, behind one type.
pub enum AnyPlant {
    /// The simulated wire.
    Sim(Box<SimulatedPlant<TanhHysteresis<TANH_MEMORY>>>),
    /// A device.
    Daq(Box<DaqPlant>),
}

/// A plant error, as text that names its source.
#[derive(Debug)]
pub struct PlantError(pub String);

impl std::fmt::Display for PlantError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for PlantError {}

impl From<PlantError> for CliError {
    fn from(e: PlantError) -> Self {
        CliError::Plant(e.0)
    }
}

impl AnyPlant {
    /// The simulated wire of `cfg`.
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

    /// The device on `--port`, or the simulated wire.
    pub fn open(
        cfg: &ModelConfig,
        port: &PortArgs,
        hold_s: f64,
        noise: SensorNoise,
        seed: u64,
    ) -> Result<Self, CliError> {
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
                DaqPlant::connect(
                    dev,
                    port.baud,
                    hold_s,
                    cfg,
                    Duration::from_millis(port.timeout_ms.max(1)),
                )
                .map(|p| AnyPlant::Daq(Box::new(p)))
                .map_err(|e| CliError::Plant(e.to_string()))
            }
        }
    }

    /// Whether this is a device.
    pub fn is_device(&self) -> bool {
        matches!(self, AnyPlant::Daq(_))
    }
}

macro_rules! each {
    ($self:ident, $p:ident => $e:expr) => {
        match $self {
            AnyPlant::Sim($p) => $e.map_err(|e| PlantError(e.to_string())),
            AnyPlant::Daq($p) => $e.map_err(|e| PlantError(e.to_string())),
        }
    };
}

macro_rules! both {
    ($self:ident, $p:ident => $e:expr) => {
        match $self {
            AnyPlant::Sim($p) => $e,
            AnyPlant::Daq($p) => $e,
        }
    };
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
}

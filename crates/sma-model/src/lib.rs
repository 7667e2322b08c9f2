#![cfg_attr(not(feature = "std"), no_std)]
#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

mod config;
pub mod density;
mod error;
#[cfg(feature = "fit")]
pub mod fit;
#[cfg(feature = "fit")]
pub mod fit_density;
mod hysteresis;
mod math;
pub mod memory;
pub mod noise;
pub mod physics;
pub mod preisach;
#[cfg(feature = "std")]
pub mod presets;
pub mod rng;
pub mod sensing;
pub mod tanh;
pub mod thermal;
pub mod wire;

pub use config::{
    KeyRange, LearnerHysteresis, ListKey, ModelConfig, PREISACH_MEMORY, RANGES, SensorParams,
    SupplyParams, TANH_MEMORY,
};
pub use density::{DENSITY_CELLS, DENSITY_VALUES, DensityParams};
pub use error::ParamError;
#[cfg(feature = "fit")]
pub use fit_density::fit_density;
#[cfg(feature = "std")]
pub use hysteresis::DynHysteresis;
pub use hysteresis::{Hysteresis, major_branch_temperature, temperature_for_strain};
pub use memory::{Direction, ReversalMemory};
pub use noise::SensorNoise;
pub use physics::PhysicsParams;
pub use preisach::{Preisach, PreisachParams, PreisachPlane, Thermoelastic};
#[cfg(feature = "std")]
pub use presets::RigPreset;
pub use rng::Rng;
pub use sensing::{ElectricalSensing, EstimatorInput, Reading, Sensor, StrainEstimator};
pub use tanh::{TanhHysteresis, TanhParams};
pub use thermal::ThermalModel;
pub use wire::{HoldSamples, ReachError, SETTLE_ITERATIONS, Wire, WireParams, WireState};

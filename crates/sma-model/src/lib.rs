#![cfg_attr(not(feature = "std"), no_std)]
#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

mod config;
mod error;
#[cfg(feature = "fit")]
pub mod fit;
mod hysteresis;
mod math;
pub mod memory;
pub mod physics;
pub mod preisach;
#[cfg(feature = "std")]
pub mod presets;
pub mod tanh;
pub mod thermal;
pub mod wire;

pub use config::{KeyRange, ModelConfig, RANGES, SensorParams, SupplyParams};
pub use error::ParamError;
pub use hysteresis::{Hysteresis, major_branch_temperature, temperature_for_strain};
pub use memory::{Direction, ReversalMemory};
pub use physics::PhysicsParams;
pub use preisach::{Preisach, PreisachParams, PreisachPlane, Thermoelastic};
#[cfg(feature = "std")]
pub use presets::RigPreset;
pub use tanh::{TanhHysteresis, TanhParams};
pub use thermal::ThermalModel;
pub use wire::{HoldSamples, Wire, WireParams, WireState};

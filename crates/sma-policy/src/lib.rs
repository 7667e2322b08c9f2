#![cfg_attr(not(feature = "std"), no_std)]
#![cfg_attr(feature = "std", doc = include_str!("../README.md"))]
#![cfg_attr(
    not(feature = "std"),
    doc = "SMA policy tables: the binary format, its one validator and the lookup (`no_std`, no allocator)."
)]
#![warn(missing_docs)]

pub mod closed;
pub mod image;
pub mod layout;
pub mod lookup;
pub mod pulse;
pub mod settle;
pub mod twin;

#[cfg(feature = "std")]
pub mod export;
#[cfg(feature = "std")]
pub mod policy;

pub use closed::ClosedLoop;
pub use image::Image;
pub use layout::Invalid;
pub use lookup::{Approach, CycleGuard, History, PolicyInput, PolicyRef, nearest};
#[cfg(feature = "std")]
pub use policy::{Metadata, Policy, PolicyError};
pub use pulse::{Fast, Move};
pub use twin::Twin;

/// Which measured quantity is the second state dimension.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "std", serde(rename_all = "kebab-case"))]
pub enum Space {
    /// Thesis Ch. VII: state = strain and last voltage; action = voltage.
    #[default]
    VoltageStrain,
    /// Thesis Ch. VI: state = strain and measured temperature; action = voltage.
    TemperatureStrain,
}

impl Space {
    /// `"voltage-strain"` or `"temperature-strain"`.
    pub fn name(self) -> &'static str {
        match self {
            Space::VoltageStrain => "voltage-strain",
            Space::TemperatureStrain => "temperature-strain",
        }
    }
}

/// Default goal range, fractions: 0.1–3.2 %.
pub const GOAL_RANGE: (f64, f64) = (0.001, 0.032);

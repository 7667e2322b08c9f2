#![cfg_attr(not(feature = "std"), no_std)]
#![cfg_attr(feature = "std", doc = include_str!("../README.md"))]
#![cfg_attr(
    not(feature = "std"),
    doc = "SMA wire control learning; without `std`, only the policy lookup of sma-policy re-exported."
)]
#![warn(missing_docs)]

pub use sma_model::rng;
pub use sma_policy::{closed, image, layout, lookup, pulse, settle, twin};

#[cfg(feature = "std")]
pub mod baselines;
#[cfg(feature = "std")]
pub mod eval;
#[cfg(feature = "std")]
pub mod goals;
#[cfg(feature = "std")]
pub mod hold;
#[cfg(feature = "std")]
pub mod learn;
#[cfg(feature = "std")]
pub mod pair;
#[cfg(feature = "std")]
pub mod plan;
#[cfg(feature = "std")]
pub mod plant;
#[cfg(feature = "std")]
pub mod platform;
#[cfg(feature = "std")]
pub mod policy;
#[cfg(feature = "std")]
pub mod space;

pub use lookup::{PolicyInput, PolicyRef, nearest};

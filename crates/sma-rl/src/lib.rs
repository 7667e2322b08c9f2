#![cfg_attr(not(feature = "std"), no_std)]
#![cfg_attr(feature = "std", doc = include_str!("../README.md"))]
#![cfg_attr(
    not(feature = "std"),
    doc = "Policy lookup for SMA wire control (`no_std` part of sma-rl)."
)]
#![warn(missing_docs)]

pub mod image;
pub mod lookup;
pub mod rng;

#[cfg(feature = "std")]
pub mod baselines;
#[cfg(feature = "std")]
pub mod eval;
#[cfg(feature = "std")]
pub mod goals;
#[cfg(feature = "std")]
pub mod learn;
#[cfg(feature = "std")]
pub mod plan;
#[cfg(feature = "std")]
pub mod plant;
#[cfg(feature = "std")]
pub mod policy;
#[cfg(feature = "std")]
pub mod space;
#[cfg(feature = "std")]
pub mod twin;

pub use lookup::{PolicyInput, PolicyRef, nearest};

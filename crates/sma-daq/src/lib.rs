#![cfg_attr(not(feature = "std"), no_std)]
#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod device;
pub mod outbox;
pub mod protocol;
pub mod rig;
pub mod store;

#[cfg(feature = "std")]
pub mod conformance;
#[cfg(feature = "std")]
pub mod driver;
#[cfg(feature = "std")]
pub mod virtual_device;

//! Firmware for an SMA wire rig on a Cortex-M4, as it runs on QEMU's
//! `mps2-an386`: the device side of the sma-daq protocol (the same
//! [`sma_daq::device::Device`] the virtual device runs), policy tables in
//! two flash slots ([`sma_daq::store::PolicyStore`]) and standalone runs
//! by the same table lookup the host uses.
//!
//! The hardware seam is [`sma_daq::device::Board`]: here [`QemuBoard`], an
//! on-chip simulated wire ([`sma_daq::rig::SimRig`]) on a virtual clock. A
//! real board implements the same trait over its ADC and DAC or PWM (see
//! `firmware/README.md`).

#![no_std]
#![warn(missing_docs)]

pub mod board;
pub mod clock;
pub mod flash;
pub mod uart;

pub use board::QemuBoard;

/// Firmware version, `major.minor.patch`.
pub const VERSION: [u8; 3] = [0, 1, 0];
/// Name in the protocol's `Hello`.
pub const NAME: &str = "sma-mps2-an386";

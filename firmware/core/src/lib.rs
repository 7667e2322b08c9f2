//! The board-independent part of the sma firmware (Cortex-M, `no_std`, no
//! heap): what every board runs, whatever its UART, timers and sensors.
//!
//! - [`serve`]: the main loop's pass: bytes from a [`Serial`] port into
//!   [`Device::feed`](sma_daq::device::Device::feed), then
//!   [`Device::poll`](sma_daq::device::Device::poll), replies through an
//!   [`Outbox`](sma_daq::outbox::Outbox) that never waits for the host, a
//!   bounded number of bytes per pass, and the board's hardware watchdog
//!   fed on each.
//! - [`serial`]: the [`Serial`] seam a board implements over its UART.
//! - [`clock`]: the [`Clock`] seam, and [`SysTickClock`], a polled SysTick
//!   any Cortex-M has.
//! - [`sim`]: the on-chip simulated wire ([`SimBoard`]) the QEMU boards
//!   run, on a virtual clock; [`sim::serve`] is their whole main loop.
//! - [`hil`]: hardware in the loop: [`hil::ExternalBoard`], the wire on a
//!   DAQ device on a second serial port, spoken to with the protocol.
//! - [`selftest`]: the policy on the on-chip wire with no link, measured
//!   (the lines CI and the docs parse).
//! - [`tables`]: policy-table slots over RAM that stands in for flash.
//! - [`memory`]: flash and RAM in use, and the stack's high-water mark.
//!
//! The protocol, the safety interlocks, the A/B store and the lookup are
//! sma-daq's and sma-policy's, the same code the host's virtual device runs.

#![no_std]
#![warn(missing_docs)]

pub mod clock;
pub mod hil;
pub mod memory;
pub mod selftest;
pub mod serial;
pub mod serve;
pub mod sim;
pub mod tables;

pub use clock::{Clock, SysTickClock};
pub use serial::Serial;
pub use serve::Server;
pub use sim::SimBoard;

/// Firmware version, `major.minor.patch`, in the protocol's `Hello`.
pub const VERSION: [u8; 3] = [0, 2, 0];

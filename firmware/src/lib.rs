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

use sma_daq::device::Device;
use sma_daq::protocol::capability;
use sma_daq::rig::SimRig;
use sma_daq::store::PolicyStore;
use sma_model::ModelConfig;

/// The device this firmware runs: the on-chip wire behind the protocol,
/// with the table slots.
pub type FirmwareDevice = Device<QemuBoard, PolicyStore<flash::TableFlash>>;

/// Firmware version, `major.minor.patch`.
pub const VERSION: [u8; 3] = [0, 1, 0];
/// Name in the protocol's `Hello`.
pub const NAME: &str = "sma-mps2-an386";

/// The device on the default wire: its sensors' calibration set, the
/// supply limit of the configuration, the tables found in flash.
///
/// # Safety
///
/// Call it once: it takes the table region ([`flash::table_store`]).
pub unsafe fn device(clock: clock::Clock) -> FirmwareDevice {
    let config = ModelConfig::default();
    let rig = SimRig::new(&config).expect("the default configuration is valid");
    let calibration = rig.calibration();
    // SAFETY: the caller calls this once.
    let store = unsafe { flash::table_store() };
    let mut device = Device::with_tables(
        QemuBoard::new(rig, clock),
        store,
        NAME,
        VERSION,
        capability::SIMULATED,
        board::TIME_SCALE as f32,
    );
    device
        .set_calibration(calibration)
        .expect("the default sensors are a valid calibration");
    device
}

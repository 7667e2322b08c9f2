//! The sma firmware on QEMU's `mps2-an386` (Cortex-M4F at 25 MHz): the
//! board-independent core ([`sma_firmware_core`]) with the on-chip
//! simulated wire, the CMSDK APB UART ([`uart`]), SysTick, and the policy
//! tables in the board's SSRAM1 "flash" (RAM, with NOR semantics).

#![no_std]
#![warn(missing_docs)]

pub mod uart;

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use sma_daq::store::layout;
use sma_firmware_core::SysTickClock;
use sma_firmware_core::sim::{self, SimDevice};
use sma_firmware_core::tables::{RamTableFlash, ram_store};
use uart::Uart;

/// Core clock of `mps2-an386`, Hz.
pub const CORE_HZ: u32 = 25_000_000;
/// Name in the protocol's `Hello`.
pub const NAME: &str = "sma-mps2-an386";
/// Name in the protocol's `Hello` of the hardware-in-the-loop firmware.
pub const HIL_NAME: &str = "sma-an386-hil";
/// How to put a table in slot A before the firmware starts.
pub const LOAD_HINT: &str = "-device loader,file=policy.bin,addr=0x00100000";

/// The device this firmware runs.
pub type FirmwareDevice = SimDevice<SysTickClock, RamTableFlash>;

/// The device on the default wire, SysTick as its wall clock, the tables
/// in slots A and B of the reference layout (`sma_daq::store::layout`:
/// 1.5 MiB each from 1 MiB into SSRAM1).
///
/// # Safety
///
/// Call it once: it takes the table region.
pub unsafe fn device(syst: SYST) -> FirmwareDevice {
    let clock = SysTickClock::new(syst, SystClkSource::Core, CORE_HZ);
    // SAFETY: memory.x keeps the linker below 1 MiB; the caller calls this once.
    let store = unsafe { ram_store(layout::SLOT_A_ADDR as usize, layout::SLOT_SIZE) };
    sim::device(clock, store, NAME)
}

/// The device ([`device`]), its clock on SysTick from the core
/// peripherals, which this takes.
///
/// # Panics
///
/// If the core peripherals were taken before.
pub fn take_device() -> FirmwareDevice {
    let Some(cp) = cortex_m::Peripherals::take() else {
        panic!("the core peripherals are taken once")
    };
    // SAFETY: the peripherals are taken once, so this runs once.
    unsafe { device(cp.SYST) }
}

/// The device of the hardware-in-the-loop firmware: the wire is the DAQ
/// device on `uart1` (see `sma_firmware_core::hil`).
pub type HilDevice = sma_firmware_core::hil::HilDevice<Uart, SysTickClock, RamTableFlash>;

/// The hardware-in-the-loop device ([`HilDevice`]): connects to the
/// external device on `uart1` (waiting for it, see
/// [`ExternalBoard::connect`](sma_firmware_core::hil::ExternalBoard::connect)),
/// SysTick as the board's clock, the tables as [`device`]'s.
///
/// # Panics
///
/// If the core peripherals were taken before.
pub fn take_hil_device(uart1: Uart) -> HilDevice {
    let Some(cp) = cortex_m::Peripherals::take() else {
        panic!("the core peripherals are taken once")
    };
    let clock = SysTickClock::new(cp.SYST, SystClkSource::Core, CORE_HZ);
    // SAFETY: memory.x keeps the linker below 1 MiB; the peripherals are
    // taken once, so this runs once.
    let store = unsafe { ram_store(layout::SLOT_A_ADDR as usize, layout::SLOT_SIZE) };
    let link = sma_firmware_core::hil::Link::new(uart1, clock);
    sma_firmware_core::hil::device(link, store, HIL_NAME)
}

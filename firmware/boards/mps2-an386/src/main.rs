//! The serial firmware: the DAQ protocol on UART0, the on-chip simulated
//! wire, policy tables in slots A and B, standalone runs.

#![no_std]
#![no_main]

use cortex_m_rt::entry;
use panic_semihosting as _;
use sma_board_mps2_an386::uart::{UART0_BASE, Uart};
use sma_board_mps2_an386::{CORE_HZ, take_device};

#[entry]
fn main() -> ! {
    // SAFETY: UART0 is the CMSDK UART of mps2-an386, driven only here.
    let mut uart = unsafe { Uart::new(UART0_BASE, CORE_HZ, 115_200) };
    let mut device = take_device();
    sma_firmware_core::sim::serve(&mut device, &mut uart)
}

//! The serial firmware on QEMU's STM32F405: the DAQ protocol on USART1,
//! the on-chip simulated wire, policy tables in slots A and B (SRAM),
//! standalone runs.

#![no_std]
#![no_main]

use cortex_m_rt::entry;
use panic_semihosting as _;
use sma_board_netduinoplus2::timer::Tim2Clock;
use sma_board_netduinoplus2::usart::Usart;
use sma_board_netduinoplus2::{PCLK2_HZ, TIM2_CLOCK_HZ, device};

#[entry]
fn main() -> ! {
    // SAFETY: USART1 and its pins, and TIM2, are driven only here.
    let mut usart = unsafe { Usart::usart1(PCLK2_HZ, 115_200) };
    // SAFETY: as above.
    let clock = unsafe { Tim2Clock::start(TIM2_CLOCK_HZ) };
    // SAFETY: called once.
    let mut device = unsafe { device(clock) };
    sma_firmware_core::sim::serve(&mut device, &mut usart)
}

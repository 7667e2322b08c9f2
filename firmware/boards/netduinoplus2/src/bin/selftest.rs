//! Self-test: the core's [`sma_firmware_core::selftest`] on the on-chip
//! wire, reporting over semihosting. The exit code is the result: 0 if
//! every goal was reached within the table's tolerance.

#![no_std]
#![no_main]

use core::fmt::Write;

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hio};
use panic_semihosting as _;
use sma_board_netduinoplus2::{LOAD_HINT, take_selftest_device};

#[entry]
fn main() -> ! {
    let mut device = take_selftest_device();
    let code = match hio::hstdout() {
        Ok(mut out) => match sma_firmware_core::selftest::run(&mut device, &mut out, LOAD_HINT) {
            Ok(()) => {
                let _ = writeln!(out, "selftest: PASS");
                debug::EXIT_SUCCESS
            }
            Err(why) => {
                let _ = writeln!(out, "selftest: FAIL: {why}");
                debug::EXIT_FAILURE
            }
        },
        Err(()) => debug::EXIT_FAILURE,
    };
    debug::exit(code);
    loop {
        cortex_m::asm::wfi();
    }
}

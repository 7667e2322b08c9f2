//! The hardware-in-the-loop firmware: the DAQ protocol to the host on
//! UART0 as the serial firmware has it, and the wire not on the chip but
//! an external DAQ device on UART1 (QEMU's second `-serial`), spoken to
//! with the same protocol (`sma_firmware_core::hil`). Each failed request
//! to the external device is reported on semihosting's standard output
//! (`hil: external device: …`), and each change of the faults latched
//! (`hil: faults latched …`).

#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use panic_semihosting as _;
use sma_board_mps2_an386::uart::{UART0_BASE, UART1_BASE, Uart};
use sma_board_mps2_an386::{CORE_HZ, take_hil_device};
use sma_daq::device::Board;
use sma_daq::protocol::status;
use sma_firmware_core::Server;

#[entry]
fn main() -> ! {
    // SAFETY: UART0 and UART1 are the CMSDK UARTs of mps2-an386, each
    // driven only here.
    let mut host = unsafe { Uart::new(UART0_BASE, CORE_HZ, 115_200) };
    // SAFETY: as above.
    let wire = unsafe { Uart::new(UART1_BASE, CORE_HZ, 115_200) };
    let mut device = take_hil_device(wire);
    match device.board.info() {
        Some(info) => hprintln!(
            "hil: external device {:?}, protocol {}, time scale {}",
            info.name(),
            info.protocol_version,
            info.time_scale
        ),
        None => hprintln!("hil: no external device of protocol 4 answered; the wire reads too hot"),
    }
    let mut server: Server = Server::new();
    // Failures while connecting are reported too.
    let mut seen = 0;
    let mut faults = 0;
    loop {
        server.pass(&mut device, &mut host);
        let latched = device.flags() & status::FAULTS;
        if latched != faults {
            faults = latched;
            hprintln!(
                "hil: faults latched {:#x} (watchdog {:#x}, over-temperature {:#x}) at {} us",
                latched,
                status::WATCHDOG,
                status::OVER_TEMPERATURE,
                device.board.wall_us()
            );
        }
        let errors = device.board.errors();
        if errors != seen {
            seen = errors;
            let (wait_us, bad) = device.board.link().stats();
            hprintln!(
                "hil: external device: {:?} ({} failed requests of {}; longest reply {} us, {} bad frames)",
                device.board.last_error(),
                errors,
                device.board.requests(),
                wait_us,
                bad
            );
        }
    }
}

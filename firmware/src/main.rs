//! The serial firmware: the DAQ protocol on UART0, the on-chip simulated
//! wire, policy tables in slots A and B, standalone runs.

#![no_std]
#![no_main]

use cortex_m_rt::entry;
use panic_semihosting as _;
use sma_daq::protocol::{Frame, MAX_WIRE_FRAME, Response, encode};
use sma_firmware::clock::{CORE_HZ, Clock};
use sma_firmware::uart::{UART0_BASE, Uart};

fn send(uart: &Uart, frame: &Frame<Response>) {
    let mut wire = [0u8; MAX_WIRE_FRAME];
    // Every response fits a frame; one that did not would be dropped, never sent torn.
    if let Ok(n) = encode(frame, &mut wire) {
        uart.write_all(&wire[..n]);
    }
}

#[entry]
fn main() -> ! {
    let cp = cortex_m::Peripherals::take().expect("first and only take");
    let clock = Clock::new(cp.SYST);
    // SAFETY: UART0 is the CMSDK UART of mps2-an386, driven only here.
    let uart = unsafe { Uart::new(UART0_BASE, CORE_HZ, 115_200) };
    // SAFETY: called once.
    let mut device = unsafe { sma_firmware::device(clock) };

    loop {
        device.board.tick();
        let mut received = false;
        while let Some(byte) = uart.try_read() {
            received = true;
            if let Some(reply) = device.feed(byte) {
                send(&uart, &reply);
            }
        }
        device.poll(&mut |frame| send(&uart, &frame));
        if !received {
            // Nothing from the host: let the virtual clock jump to the next
            // timed event (a hold's end, a run step, a stream sample).
            if let Some(t) = device.next_event_us() {
                device.board.skip_to(t);
            }
        }
    }
}

//! The serial firmware: the DAQ protocol on UART0, the on-chip simulated
//! wire, policy tables in slots A and B, standalone runs.

#![no_std]
#![no_main]

use cortex_m_rt::entry;
use panic_semihosting as _;
use sma_daq::outbox::Outbox;
use sma_firmware::clock::{CORE_HZ, Clock};
use sma_firmware::uart::{UART0_BASE, Uart};

/// Bytes read from the UART per pass of the loop: a flood of input cannot
/// keep the loop from its safety checks.
const READ_PER_PASS: usize = 256;

#[entry]
fn main() -> ! {
    let cp = cortex_m::Peripherals::take().expect("first and only take");
    let clock = Clock::new(cp.SYST);
    // SAFETY: UART0 is the CMSDK UART of mps2-an386, driven only here.
    let uart = unsafe { Uart::new(UART0_BASE, CORE_HZ, 115_200) };
    // SAFETY: called once.
    let mut device = unsafe { sma_firmware::device(clock) };

    // Replies and samples wait here; the UART takes what it can each pass,
    // so a host that stops reading costs samples, never the watchdog.
    let mut out: Outbox = Outbox::new();
    loop {
        device.board.tick();
        let mut received = false;
        for _ in 0..READ_PER_PASS {
            let Some(byte) = uart.try_read() else { break };
            received = true;
            if let Some(reply) = device.feed(byte) {
                out.push(&reply);
            }
        }
        device.poll(&mut |frame| {
            out.push(&frame);
        });
        let sent = out
            .pending()
            .iter()
            .take_while(|&&b| uart.try_write(b))
            .count();
        out.consume(sent);
        if !received {
            // Nothing from the host: let the virtual clock jump to the next
            // timed event (a hold's end, a run step, a stream sample).
            if let Some(t) = device.next_event_us() {
                device.board.skip_to(t);
            }
        }
    }
}

//! One pass of the firmware's main loop, the same on every board.

use sma_daq::device::{Board, Device, Tables};
use sma_daq::outbox::{DEFAULT_CAPACITY, Outbox};

use crate::serial::Serial;

/// Bytes read from the port per pass: a flood of input cannot keep the
/// loop from its safety checks ([`Device::poll`] runs every pass).
pub const READ_PER_PASS: usize = 256;

/// What one [`Server::pass`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pass {
    /// Bytes read from the host.
    pub received: usize,
    /// Bytes handed to the port.
    pub sent: usize,
    /// Bytes still waiting in the outbox.
    pub pending: usize,
}

/// The serve loop's state: the replies and samples waiting for the port.
#[derive(Debug)]
pub struct Server<const N: usize = DEFAULT_CAPACITY> {
    out: Outbox<N>,
}

impl<const N: usize> Default for Server<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Server<N> {
    /// A server with an empty outbox.
    pub const fn new() -> Self {
        Self { out: Outbox::new() }
    }

    /// The outbox (its drop counters say what a host that did not read
    /// missed).
    pub fn outbox(&self) -> &Outbox<N> {
        &self.out
    }

    /// One pass: feeds the board's hardware watchdog, takes at most
    /// [`READ_PER_PASS`] bytes from `port` into the device, polls it (the
    /// watchdog, the temperature check, holds, streams and runs), and hands
    /// the port what it accepts now of what waits to be sent. Never waits
    /// on the port.
    pub fn pass<B: Board, T: Tables, S: Serial>(
        &mut self,
        device: &mut Device<B, T>,
        port: &mut S,
    ) -> Pass {
        device.board.feed_hardware_watchdog();
        let mut received = 0;
        while received < READ_PER_PASS {
            let Some(byte) = port.try_read() else { break };
            received += 1;
            let out = &mut self.out;
            device.feed(byte, &mut |frame| {
                out.push(&frame);
            });
        }
        let out = &mut self.out;
        device.poll(&mut |frame| {
            out.push(&frame);
        });
        let sent = self
            .out
            .pending()
            .iter()
            .take_while(|&&b| port.try_write(b))
            .count();
        self.out.consume(sent);
        Pass {
            received,
            sent,
            pending: self.out.pending().len(),
        }
    }
}

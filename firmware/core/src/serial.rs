//! The serial seam: what the serve loop needs from a board's UART.

/// A byte-wide serial port, never blocking: the serve loop also runs the
/// watchdog and the temperature check, and a host that stops reading (or
/// a line that goes quiet) must not stall it.
pub trait Serial {
    /// A received byte, if one is waiting.
    fn try_read(&mut self) -> Option<u8>;
    /// Queues `byte` for sending if the transmitter (or its buffer) has
    /// room; returns whether it did.
    fn try_write(&mut self, byte: u8) -> bool;
}

impl<S: Serial + ?Sized> Serial for &mut S {
    fn try_read(&mut self) -> Option<u8> {
        (**self).try_read()
    }
    fn try_write(&mut self, byte: u8) -> bool {
        (**self).try_write(byte)
    }
}

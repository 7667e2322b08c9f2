//! The CMSDK APB UART of the MPS2 boards (UART0 at `0x4000_4000`, UART1 at `0x4000_5000`), polled.

use core::ptr::{read_volatile, write_volatile};

use sma_firmware_core::Serial;

/// UART0 of `mps2-an386`.
pub const UART0_BASE: usize = 0x4000_4000;
/// UART1 of `mps2-an386` (QEMU's second `-serial`): the external DAQ
/// device of the hardware-in-the-loop firmware.
pub const UART1_BASE: usize = 0x4000_5000;

const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const BAUDDIV: usize = 0x10;
const STATE_TX_FULL: u32 = 1 << 0;
const STATE_RX_FULL: u32 = 1 << 1;

/// A CMSDK APB UART.
pub struct Uart {
    base: usize,
}

impl Uart {
    /// The UART at `base`, enabled for transmit and receive at
    /// `clock_hz / baud`.
    ///
    /// # Safety
    ///
    /// `base` must be a CMSDK APB UART that nothing else drives.
    pub unsafe fn new(base: usize, clock_hz: u32, baud: u32) -> Self {
        let uart = Self { base };
        // BAUDDIV must be at least 16.
        let div = (clock_hz / baud.max(1)).max(16);
        uart.write_reg(BAUDDIV, div);
        uart.write_reg(CTRL, 0b11);
        uart
    }

    fn read_reg(&self, offset: usize) -> u32 {
        // SAFETY: `new` requires `base` to be the UART's registers.
        unsafe { read_volatile((self.base + offset) as *const u32) }
    }

    fn write_reg(&self, offset: usize, value: u32) {
        // SAFETY: as above.
        unsafe { write_volatile((self.base + offset) as *mut u32, value) }
    }

    /// A received byte, if one is waiting.
    pub fn try_read(&self) -> Option<u8> {
        if self.read_reg(STATE) & STATE_RX_FULL != 0 {
            Some(self.read_reg(DATA) as u8)
        } else {
            None
        }
    }

    /// Sends a byte if the transmitter has room; returns whether it did.
    /// Never waits: a host that stops reading must not stall the device.
    pub fn try_write(&self, byte: u8) -> bool {
        if self.read_reg(STATE) & STATE_TX_FULL != 0 {
            return false;
        }
        self.write_reg(DATA, u32::from(byte));
        true
    }

    /// Sends a byte, waiting while the transmitter is full.
    pub fn write(&self, byte: u8) {
        while self.read_reg(STATE) & STATE_TX_FULL != 0 {}
        self.write_reg(DATA, u32::from(byte));
    }

    /// Sends bytes.
    pub fn write_all(&self, bytes: &[u8]) {
        for &b in bytes {
            self.write(b);
        }
    }
}

impl Serial for Uart {
    fn try_read(&mut self) -> Option<u8> {
        Uart::try_read(self)
    }

    fn try_write(&mut self, byte: u8) -> bool {
        Uart::try_write(self, byte)
    }
}

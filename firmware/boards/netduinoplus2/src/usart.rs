//! An STM32F4 USART (the "v1" USART of the F1/F2/F4 families: SR, DR, BRR,
//! CR1), polled, at the register level. USART1 of the STM32F405 is at
//! `0x4001_1000`, on PA9 (TX) and PA10 (RX), alternate function 7.
//!
//! [`Usart::usart1`] does what a real chip needs (bus clocks, pins, baud
//! rate) and what QEMU's model reads (CR1's enable bits; it drops received
//! bytes while UE or RE is clear). QEMU holds bytes back while RXNE is set,
//! as a real USART does not: there, a byte that arrives before the last one
//! was read is lost (overrun) and a board that may be busy for longer than
//! a byte time (87 µs at 115,200 baud) needs an interrupt or DMA into a
//! ring buffer, as the Nucleo board has.

use sma_firmware_core::Serial;

use crate::mmio::{modify, read, write};

/// USART1 of the STM32F405.
pub const USART1_BASE: usize = 0x4001_1000;
const RCC_BASE: usize = 0x4002_3800;
const RCC_AHB1ENR: usize = 0x30;
const RCC_APB2ENR: usize = 0x44;
const RCC_AHB1ENR_GPIOAEN: u32 = 1 << 0;
const RCC_APB2ENR_USART1EN: u32 = 1 << 4;
const GPIOA_BASE: usize = 0x4002_0000;
const GPIO_MODER: usize = 0x00;
const GPIO_AFRH: usize = 0x24;

const SR: usize = 0x00;
const DR: usize = 0x04;
const BRR: usize = 0x08;
const CR1: usize = 0x0C;
const SR_ORE: u32 = 1 << 3;
const SR_RXNE: u32 = 1 << 5;
const SR_TXE: u32 = 1 << 7;
const CR1_RE: u32 = 1 << 2;
const CR1_TE: u32 = 1 << 3;
const CR1_UE: u32 = 1 << 13;

/// A USART of the STM32F4, 8N1, polled.
pub struct Usart {
    base: usize,
    overruns: u32,
}

impl Usart {
    /// USART1 on PA9/PA10 at `baud` from a bus clock of `pclk_hz`: the
    /// clocks of GPIOA and USART1 on, the pins in alternate function 7,
    /// the baud rate register, then transmitter, receiver and the USART on.
    ///
    /// # Safety
    ///
    /// Nothing else may drive USART1, GPIOA's pins 9 and 10, or change
    /// RCC's enable registers meanwhile (read-modify-write).
    pub unsafe fn usart1(pclk_hz: u32, baud: u32) -> Self {
        modify(RCC_BASE + RCC_AHB1ENR, |v| v | RCC_AHB1ENR_GPIOAEN);
        modify(RCC_BASE + RCC_APB2ENR, |v| v | RCC_APB2ENR_USART1EN);
        // PA9, PA10: MODER 0b10 (alternate function), AFRH nibbles 1 and 2 = 7.
        modify(GPIOA_BASE + GPIO_MODER, |v| {
            (v & !(0b1111 << 18)) | (0b10 << 18) | (0b10 << 20)
        });
        modify(GPIOA_BASE + GPIO_AFRH, |v| {
            (v & !(0xFF << 4)) | (7 << 4) | (7 << 8)
        });
        let usart = Self {
            base: USART1_BASE,
            overruns: 0,
        };
        // Oversampling by 16: BRR = f / baud, rounded (mantissa and the
        // 4-bit fraction in one).
        let baud = baud.max(1);
        write(usart.base + BRR, (pclk_hz + baud / 2) / baud);
        write(usart.base + CR1, CR1_UE | CR1_TE | CR1_RE);
        usart
    }

    /// Received bytes lost because the last was not read in time (the
    /// overrun flag seen set); always 0 under QEMU.
    pub fn overruns(&self) -> u32 {
        self.overruns
    }
}

impl Serial for Usart {
    fn try_read(&mut self) -> Option<u8> {
        let sr = read(self.base + SR);
        if sr & SR_ORE != 0 {
            // Cleared by this read of SR followed by the read of DR below.
            self.overruns = self.overruns.saturating_add(1);
        }
        if sr & (SR_RXNE | SR_ORE) != 0 {
            Some(read(self.base + DR) as u8)
        } else {
            None
        }
    }

    fn try_write(&mut self, byte: u8) -> bool {
        if read(self.base + SR) & SR_TXE == 0 {
            return false;
        }
        write(self.base + DR, u32::from(byte));
        true
    }
}

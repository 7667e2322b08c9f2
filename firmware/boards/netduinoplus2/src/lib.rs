//! The sma firmware on QEMU's `netduinoplus2`, an STM32F405: the
//! board-independent core ([`sma_firmware_core`]) with the on-chip
//! simulated wire, a register-level STM32 USART driver ([`usart`]) on
//! USART1, TIM2 as the serial firmware's clock (SysTick for the
//! self-test's), and the policy tables in SRAM that stands in for flash
//! (`memory.x`: 128 KiB of tables, 64 KiB for the firmware).
//!
//! What this shows and what it cannot: `firmware/README.md`, "QEMU's
//! STM32". In short, the core and an STM32 USART driver run on an STM32
//! memory map; QEMU does not model the clock tree (RCC), the flash
//! interface, DMA or the baud rate, so clocks, flash programming, the
//! watchdog and real serial timing are for hardware (the Nucleo board).

#![no_std]
#![warn(missing_docs)]

mod mmio;
pub mod timer;
pub mod usart;

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use sma_firmware_core::{Clock, SysTickClock};

use crate::timer::Tim2Clock;
use sma_firmware_core::sim::{self, SimDevice};
use sma_firmware_core::tables::{RamTableFlash, ram_store};

/// SYSCLK as QEMU models the board: 168 MHz, fixed (no RCC to change it).
pub const SYSCLK_HZ: u32 = 168_000_000;
/// APB2 (USART1's bus) at SYSCLK / 2, the STM32F405's clock tree at
/// 168 MHz; QEMU ignores the baud rate register, a real chip does not.
pub const PCLK2_HZ: u32 = SYSCLK_HZ / 2;
/// TIM2's clock as QEMU models it: 1 GHz, whatever the bus (a real F405
/// at 168 MHz clocks TIM2 from APB1 × 2, 84 MHz).
pub const TIM2_CLOCK_HZ: u32 = 1_000_000_000;
/// SysTick's external reference: SYSCLK / 8 on the STM32F4 (and in QEMU).
/// 21 MHz wraps the 24-bit counter every 0.8 s, where the core clock would
/// every 0.1 s.
pub const SYSTICK_REF_HZ: u32 = SYSCLK_HZ / 8;
/// Slot A of the table region (SRAM, see `memory.x`).
pub const SLOT_A_ADDR: usize = 0x2000_0000;
/// Bytes per slot: SRAM (128 KiB) holds two.
pub const SLOT_SIZE: u32 = 64 * 1024;
/// Name in the protocol's `Hello`.
pub const NAME: &str = "sma-qemu-stm32f4";
/// How to put a table in slot A before the firmware starts.
pub const LOAD_HINT: &str = "-device loader,file=policy.bin,addr=0x20000000 (at most 65520 bytes)";

/// The device of the serial firmware: its wall clock on TIM2, which keeps
/// the time through a stall of any length.
pub type FirmwareDevice = SimDevice<Tim2Clock, RamTableFlash>;

/// The device of the self-test: its clock on SysTick, fine enough to count
/// instructions (21 ticks a µs).
pub type SelfTestDevice = SimDevice<SysTickClock, RamTableFlash>;

/// The device on the default wire with `clock` as its wall clock, the
/// tables in SRAM.
///
/// # Safety
///
/// Call it once: it takes the table region.
pub unsafe fn device<C: Clock>(clock: C) -> SimDevice<C, RamTableFlash> {
    // SAFETY: memory.x gives the linker SRAM from 0x2002_0000 only; the
    // 128 KiB below are the table region, taken once here.
    let store = unsafe { ram_store(SLOT_A_ADDR, SLOT_SIZE) };
    sim::device(clock, store, NAME)
}

/// SysTick from its external reference ([`SYSTICK_REF_HZ`]).
pub fn systick(syst: SYST) -> SysTickClock {
    SysTickClock::new(syst, SystClkSource::External, SYSTICK_REF_HZ)
}

/// The device of the self-test ([`SelfTestDevice`]), on SysTick from the
/// core peripherals, which this takes.
///
/// # Panics
///
/// If the core peripherals were taken before.
pub fn take_selftest_device() -> SelfTestDevice {
    let Some(cp) = cortex_m::Peripherals::take() else {
        panic!("the core peripherals are taken once")
    };
    // SAFETY: the peripherals are taken once, so this runs once.
    unsafe { device(systick(cp.SYST)) }
}

//! A wall clock on TIM2, the STM32F4's 32-bit general-purpose timer,
//! counting microseconds: it wraps after 71 minutes, so a firmware that
//! stops for a while (QEMU freezes the whole machine while the host does
//! not read what its USART model sends) still sees the time that passed,
//! where SysTick's 24 bits wrap every 0.8 s and lose it.

use sma_firmware_core::Clock;

use crate::mmio::{read, write};

const TIM2_BASE: usize = 0x4000_0000;
const RCC_APB1ENR: usize = 0x4002_3800 + 0x40;
const RCC_APB1ENR_TIM2EN: u32 = 1 << 0;
const CR1: usize = 0x00;
const EGR: usize = 0x14;
const CNT: usize = 0x24;
const PSC: usize = 0x28;
const ARR: usize = 0x2C;
const CR1_CEN: u32 = 1 << 0;
const EGR_UG: u32 = 1 << 0;

/// TIM2 free-running at 1 MHz.
pub struct Tim2Clock {
    last: u32,
    ticks: u64,
}

impl Tim2Clock {
    /// Starts TIM2 counting microseconds from a timer clock of
    /// `timer_clock_hz` (a multiple of 1 MHz up to 65.536 GHz): its bus
    /// clock on, the prescaler loaded by an update event, the full 32-bit
    /// range, the counter on.
    ///
    /// # Safety
    ///
    /// Nothing else may use TIM2, or change RCC's APB1 enable register
    /// meanwhile (read-modify-write).
    pub unsafe fn start(timer_clock_hz: u32) -> Self {
        write(RCC_APB1ENR, read(RCC_APB1ENR) | RCC_APB1ENR_TIM2EN);
        write(TIM2_BASE + CR1, 0);
        write(
            TIM2_BASE + PSC,
            (timer_clock_hz / 1_000_000).clamp(1, 65_536) - 1,
        );
        write(TIM2_BASE + ARR, u32::MAX);
        write(TIM2_BASE + EGR, EGR_UG);
        write(TIM2_BASE + CR1, CR1_CEN);
        Self {
            last: read(TIM2_BASE + CNT),
            ticks: 0,
        }
    }
}

impl Clock for Tim2Clock {
    fn ticks(&mut self) -> u64 {
        let now = read(TIM2_BASE + CNT);
        self.ticks += u64::from(now.wrapping_sub(self.last));
        self.last = now;
        self.ticks
    }

    fn hz(&self) -> u32 {
        1_000_000
    }
}

//! Wall-clock time: the [`Clock`] seam, and [`SysTickClock`], the polled
//! SysTick every Cortex-M has.

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;

/// A monotonic clock of `hz` ticks per second.
pub trait Clock {
    /// Ticks since start.
    fn ticks(&mut self) -> u64;
    /// Ticks per second.
    fn hz(&self) -> u32;
    /// Microseconds since start.
    fn micros(&mut self) -> u64 {
        let hz = u64::from(self.hz().max(1));
        let t = self.ticks();
        if hz.is_multiple_of(1_000_000) {
            // One division (a software one on a Cortex-M, for u64).
            t / (hz / 1_000_000)
        } else {
            // Whole seconds first, so that the product cannot overflow.
            (t / hz) * 1_000_000 + (t % hz) * 1_000_000 / hz
        }
    }
}

impl<C: Clock + ?Sized> Clock for &mut C {
    fn ticks(&mut self) -> u64 {
        (**self).ticks()
    }
    fn hz(&self) -> u32 {
        (**self).hz()
    }
}

const RELOAD: u32 = 0x00FF_FFFF;

/// SysTick free-running, polled (no interrupt): the 24-bit down counter is
/// extended to 64 bits each time it is read. Reads must come at least once
/// per wrap (2^24 ticks: 0.67 s at 25 MHz, 0.8 s at 21 MHz); the serve
/// loop reads it on every pass.
pub struct SysTickClock {
    syst: SYST,
    hz: u32,
    last: u32,
    ticks: u64,
}

impl SysTickClock {
    /// Starts SysTick free-running from `source`, which ticks at `hz`
    /// (the core clock, or the chip's external reference clock).
    pub fn new(mut syst: SYST, source: SystClkSource, hz: u32) -> Self {
        syst.disable_interrupt();
        syst.set_clock_source(source);
        syst.set_reload(RELOAD);
        syst.clear_current();
        syst.enable_counter();
        Self {
            syst,
            hz,
            last: RELOAD,
            ticks: 0,
        }
    }

    /// The SysTick peripheral, back.
    pub fn free(self) -> SYST {
        self.syst
    }
}

impl Clock for SysTickClock {
    fn ticks(&mut self) -> u64 {
        let now = SYST::get_current() & RELOAD;
        // Counts down; the difference modulo 2^24 is the time elapsed.
        let elapsed = self.last.wrapping_sub(now) & RELOAD;
        self.last = now;
        self.ticks += u64::from(elapsed);
        self.ticks
    }

    fn hz(&self) -> u32 {
        self.hz
    }
}

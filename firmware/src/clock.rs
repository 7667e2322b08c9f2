//! Wall-clock time from SysTick, polled (no interrupt): the 24-bit down
//! counter runs at the core clock and is extended to 64 bits each time it
//! is read. Reads must come at least once per wrap (0.67 s at 25 MHz); the
//! main loop reads it on every pass.

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;

/// Core clock of `mps2-an386`, Hz.
pub const CORE_HZ: u32 = 25_000_000;
const RELOAD: u32 = 0x00FF_FFFF;

/// A monotonic clock.
pub struct Clock {
    syst: SYST,
    last: u32,
    ticks: u64,
}

impl Clock {
    /// Starts SysTick free-running at the core clock.
    pub fn new(mut syst: SYST) -> Self {
        syst.disable_interrupt();
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        syst.enable_counter();
        Self {
            syst,
            last: RELOAD,
            ticks: 0,
        }
    }

    /// Core-clock ticks since start.
    pub fn ticks(&mut self) -> u64 {
        let now = SYST::get_current() & RELOAD;
        // Counts down; the difference modulo 2^24 is the time elapsed.
        let elapsed = self.last.wrapping_sub(now) & RELOAD;
        self.last = now;
        self.ticks += u64::from(elapsed);
        self.ticks
    }

    /// Microseconds since start.
    pub fn micros(&mut self) -> u64 {
        self.ticks() / u64::from(CORE_HZ / 1_000_000)
    }

    /// The SysTick peripheral, back.
    pub fn free(self) -> SYST {
        self.syst
    }
}

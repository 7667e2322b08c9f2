//! Word access to memory-mapped registers, for the drivers of this board
//! ([`crate::timer`], [`crate::usart`]).

use core::ptr::{read_volatile, write_volatile};

/// The register at `addr`.
pub(crate) fn read(addr: usize) -> u32 {
    // SAFETY: callers pass the registers of a peripheral their module owns.
    unsafe { read_volatile(addr as *const u32) }
}

/// Writes `value` to the register at `addr`.
pub(crate) fn write(addr: usize, value: u32) {
    // SAFETY: as above.
    unsafe { write_volatile(addr as *mut u32, value) }
}

/// Writes `f` of the register at `addr` back to it.
pub(crate) fn modify(addr: usize, f: impl FnOnce(u32) -> u32) {
    write(addr, f(read(addr)));
}

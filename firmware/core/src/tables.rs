//! The policy-table region of the QEMU boards: RAM that stands in for
//! flash ([`RamFlash`], NOR semantics: erase to `0xFF`, program 1 → 0
//! only), left out of the linker's memory by the board's `memory.x`.
//! QEMU's `-device loader` can put a table there before the firmware
//! starts. A board with real flash wraps its HAL's driver in a
//! [`MappedFlash`](sma_daq::store::MappedFlash) instead.

use sma_daq::store::{PolicyStore, RamFlash};

/// Table flash over a RAM region.
pub type RamTableFlash = RamFlash<&'static mut [u8]>;

/// The store over two slots of `slot_size` bytes from `base` (slot A at
/// `base`, slot B at `base + slot_size`).
///
/// # Safety
///
/// `[base, base + 2 * slot_size)` must be RAM that nothing else uses (the
/// linker is kept out of it), and this is called once for it: the region
/// is handed out as `&'static mut`.
pub unsafe fn ram_store(base: usize, slot_size: u32) -> PolicyStore<RamTableFlash> {
    let len = 2 * slot_size as usize;
    // SAFETY: the caller promises RAM with a single owner.
    let region = unsafe { core::slice::from_raw_parts_mut(base as *mut u8, len) };
    match PolicyStore::open(RamFlash::new(region), slot_size) {
        Ok(store) => store,
        // A layout that does not fit the region is a build mistake: stop
        // at start-up rather than write outside it.
        Err(e) => panic!("policy-table layout: {e}"),
    }
}

//! The policy-table region. Under QEMU the MPS2 "flash" (SSRAM1) is RAM, so
//! the tables live in a [`RamFlash`] with NOR semantics over the region the
//! linker leaves free ([`layout`]); `-device loader` can put a table
//! there before the firmware starts. On a real chip this module is the
//! place for the flash driver (a [`sma_daq::store::MappedFlash`]).

use sma_daq::store::{PolicyStore, RamFlash, layout};

/// The table flash of this board.
pub type TableFlash = RamFlash<&'static mut [u8]>;

/// The store over slots A and B.
///
/// # Safety
///
/// Call it once: the region is handed out as `&'static mut`.
pub unsafe fn table_store() -> PolicyStore<TableFlash> {
    let len = (layout::SLOT_B_ADDR + layout::SLOT_SIZE - layout::SLOT_A_ADDR) as usize;
    // SAFETY: memory.x keeps the linker out of this region, and the caller
    // promises a single owner.
    let region =
        unsafe { core::slice::from_raw_parts_mut(layout::SLOT_A_ADDR as usize as *mut u8, len) };
    match PolicyStore::open(RamFlash::new(region), layout::SLOT_SIZE) {
        Ok(store) => store,
        // A layout that does not fit the flash is a build mistake: stop at
        // start-up rather than write outside the region.
        Err(e) => panic!("policy-table layout: {e}"),
    }
}

//! The policy-table slots in the STM32F446's flash: sectors 6 and 7
//! (128 KiB each at 0x0804_0000 and 0x0806_0000), through embassy's
//! blocking flash driver for the region that has them (`Bank1Region3`:
//! sectors 5 to 7 from 0x0802_0000; its offsets count from there), as a
//! [`MappedFlash`] that the store and the lookup use: offsets from slot A,
//! and the slots as a slice where the CPU reads them.

use embassy_stm32::flash::{Bank1Region3, Blocking, Error};
use embassy_stm32::pac;
use embedded_storage::nor_flash::{
    ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash,
};
use sma_daq::store::MappedFlash;

use crate::power;

/// Where `Bank1Region3` starts.
const REGION_BASE: u32 = 0x0802_0000;
/// Slot A (sector 6).
pub const SLOT_A_ADDR: u32 = 0x0804_0000;
/// Bytes per slot: one 128 KiB sector.
pub const SLOT_SIZE: u32 = 128 * 1024;
/// Both slots.
const LEN: u32 = 2 * SLOT_SIZE;

/// Why the table flash refused an operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub enum TableFlashError {
    /// Outside the two slots.
    OutOfBounds,
    /// Not on a write (4 bytes) or erase (128 KiB) boundary.
    NotAligned,
    /// The flash controller's error.
    Flash(Error),
}

impl NorFlashError for TableFlashError {
    fn kind(&self) -> NorFlashErrorKind {
        match self {
            Self::OutOfBounds => NorFlashErrorKind::OutOfBounds,
            Self::NotAligned => NorFlashErrorKind::NotAligned,
            Self::Flash(e) => e.kind(),
        }
    }
}

/// Sectors 6 and 7, slot A at offset 0.
pub struct TableFlash {
    region: Bank1Region3<'static, Blocking>,
}

impl TableFlash {
    /// The slots in `region` (from `Flash::new_blocking(p.FLASH)
    /// .into_blocking_regions().bank1_region3`).
    pub fn new(region: Bank1Region3<'static, Blocking>) -> Self {
        Self { region }
    }

    /// The region offset of `offset`, if `len` bytes from there lie in the
    /// slots on `align` boundaries.
    const fn check(offset: u32, len: usize, align: u32) -> Result<u32, TableFlashError> {
        // In u64: no overflow whatever the offset (`u64::from` is not const).
        let end = offset as u64 + len as u64;
        if end > LEN as u64 {
            return Err(TableFlashError::OutOfBounds);
        }
        if !offset.is_multiple_of(align) || !(len as u32).is_multiple_of(align) {
            return Err(TableFlashError::NotAligned);
        }
        Ok(SLOT_A_ADDR - REGION_BASE + offset)
    }
}

// The offset mapping, checked when this builds: slot A at sector 6, slot
// B at sector 7 (region offsets from 0x0802_0000), nothing past them.
const _: () = {
    assert!(matches!(
        TableFlash::check(0, SLOT_SIZE as usize, SLOT_SIZE),
        Ok(0x2_0000)
    ));
    assert!(matches!(
        TableFlash::check(SLOT_SIZE, SLOT_SIZE as usize, SLOT_SIZE),
        Ok(0x4_0000)
    ));
    assert!(REGION_BASE + 0x4_0000 == 0x0806_0000);
    assert!(matches!(TableFlash::check(LEN - 4, 4, 4), Ok(0x5_FFFC)));
    assert!(matches!(
        TableFlash::check(LEN, 4, 4),
        Err(TableFlashError::OutOfBounds)
    ));
    assert!(matches!(
        TableFlash::check(u32::MAX, 4, 4),
        Err(TableFlashError::OutOfBounds)
    ));
    assert!(matches!(
        TableFlash::check(2, 4, 4),
        Err(TableFlashError::NotAligned)
    ));
    assert!(matches!(
        TableFlash::check(0, 4096, SLOT_SIZE),
        Err(TableFlashError::NotAligned)
    ));
};

/// The flash accelerator's data cache may hold lines of what was there
/// before an erase or a write; reset it so the CPU reads the flash anew
/// (RM0390, 3.4.2: the cache must be disabled to be reset).
fn reset_data_cache() {
    let acr = pac::FLASH.acr();
    let enabled = acr.read().dcen();
    acr.modify(|w| w.set_dcen(false));
    acr.modify(|w| w.set_dcrst(true));
    acr.modify(|w| w.set_dcrst(false));
    if enabled {
        acr.modify(|w| w.set_dcen(true));
    }
}

/// FLASH_KEYR's unlock sequence (RM0390, 3.5.1).
const KEY1: u32 = 0x4567_0123;
/// See [`KEY1`].
const KEY2: u32 = 0xCDEF_89AB;

/// Sets the flash controller's program/erase parallelism to x32 for the
/// erase that follows.
///
/// embassy-stm32 0.6 sets PSIZE = x32 only for writes (`enable_write`
/// writes the whole CR); its sector erase `modify`s CR (SER, SNB, STRT) and
/// leaves PSIZE as it is, which after reset is x8: an erase at x8 takes up
/// to 4 s for 128 KiB, at x32 up to 2 s (STM32F446 datasheet, t_ERASE128KB;
/// x32 needs VDD 2.7–3.6 V, the Nucleo's 3.3 V). CR is writable only
/// unlocked, so this unlocks it first, but only if it is locked: a second
/// KEYR sequence while unlocked is a wrong sequence, a bus error, and CR
/// locked until reset. embassy's erase then finds CR unlocked, skips its
/// own unlock, keeps PSIZE through its `modify`s, and locks CR when done
/// (its lock is a `modify` too).
fn erase_parallelism_x32() {
    cortex_m::interrupt::free(|_| {
        let cr = pac::FLASH.cr();
        if cr.read().lock() {
            pac::FLASH.keyr().write_value(KEY1);
            pac::FLASH.keyr().write_value(KEY2);
        }
        cr.modify(|w| w.set_psize(pac::flash::vals::Psize::PSIZE32));
    });
}

/// CR locked again (if embassy's erase returned before its own unlock and
/// lock, for an argument it refused).
fn flash_lock() {
    pac::FLASH.cr().modify(|w| w.set_lock(true));
}

impl ErrorType for TableFlash {
    type Error = TableFlashError;
}

impl ReadNorFlash for TableFlash {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), Self::Error> {
        let at = Self::check(offset, bytes.len(), 1)?;
        self.region
            .blocking_read(at, bytes)
            .map_err(TableFlashError::Flash)
    }

    fn capacity(&self) -> usize {
        LEN as usize
    }
}

impl NorFlash for TableFlash {
    const WRITE_SIZE: usize = 4;
    const ERASE_SIZE: usize = SLOT_SIZE as usize;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), Self::Error> {
        if to < from {
            return Err(TableFlashError::OutOfBounds);
        }
        let at = Self::check(from, (to - from) as usize, SLOT_SIZE)?;
        defmt::info!(
            "flash: erasing {=u32:#x}..{=u32:#x}",
            REGION_BASE + at,
            REGION_BASE + at + (to - from)
        );
        // The device set 0 V before it asked for the erase (TableBegin);
        // the CPU stalls on the flash for up to 2 s a sector (at x32, set
        // here), so the IWDG gets longer for it. embassy erases inside a
        // critical section: no interrupt runs for those seconds, so the
        // USART overruns (the host waits for TableBegin's reply) and TIM2,
        // embassy-time's clock, misses its overflows: device time
        // (`now_us`) loses most of the erase's duration, once per erase.
        power::watchdog_stretch();
        erase_parallelism_x32();
        let result = self.region.blocking_erase(at, at + (to - from));
        flash_lock();
        reset_data_cache();
        power::watchdog_restore();
        result.map_err(TableFlashError::Flash)
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), Self::Error> {
        let at = Self::check(offset, bytes.len(), 4)?;
        let result = self.region.blocking_write(at, bytes);
        reset_data_cache();
        result.map_err(TableFlashError::Flash)
    }
}

impl MappedFlash for TableFlash {
    fn mapped(&self) -> &[u8] {
        // SAFETY: sectors 6 and 7 are memory-mapped flash, always readable;
        // memory.x keeps the linker out of them and this driver is their
        // only writer (through `&mut self`, which this borrow excludes).
        unsafe { core::slice::from_raw_parts(SLOT_A_ADDR as *const u8, LEN as usize) }
    }
}

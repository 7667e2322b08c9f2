//! The flash a [`PolicyStore`](super::PolicyStore) keeps its slots on:
//! [`MappedFlash`] (NOR flash the CPU reads in place) and [`RamFlash`], NOR
//! semantics over RAM.

use embedded_storage::nor_flash::{
    ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash,
};

/// NOR flash that the CPU can also read in place (memory-mapped), so the
/// lookup runs on the table where it lies.
pub trait MappedFlash: NorFlash {
    /// The whole region, as the CPU sees it.
    fn mapped(&self) -> &[u8];
}

/// NOR flash semantics over RAM (QEMU, the virtual device, tests): erase
/// sets `0xFF`, a write unit is programmed only while erased (all `0xFF`),
/// alignment is enforced.
#[derive(Debug)]
pub struct RamFlash<M> {
    mem: M,
}

/// Why [`RamFlash`] refused an operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RamFlashError(pub NorFlashErrorKind);

impl NorFlashError for RamFlashError {
    fn kind(&self) -> NorFlashErrorKind {
        self.0
    }
}

impl<M: AsRef<[u8]> + AsMut<[u8]>> RamFlash<M> {
    /// Erase granularity, bytes.
    pub const ERASE: usize = 4096;
    /// Write granularity, bytes.
    pub const WRITE: usize = 4;

    /// Flash over `mem` as it is (as left by a loader, or erased).
    pub fn new(mem: M) -> Self {
        Self { mem }
    }

    /// Flash over `mem`, erased.
    pub fn erased(mut mem: M) -> Self {
        mem.as_mut().fill(0xff);
        Self { mem }
    }

    fn check(&self, offset: u32, len: usize, align: usize) -> Result<usize, RamFlashError> {
        let start = offset as usize;
        if !start.is_multiple_of(align) || !len.is_multiple_of(align) {
            return Err(RamFlashError(NorFlashErrorKind::NotAligned));
        }
        match start.checked_add(len) {
            Some(end) if end <= self.mem.as_ref().len() => Ok(start),
            _ => Err(RamFlashError(NorFlashErrorKind::OutOfBounds)),
        }
    }
}

impl<M> ErrorType for RamFlash<M> {
    type Error = RamFlashError;
}

impl<M: AsRef<[u8]> + AsMut<[u8]>> ReadNorFlash for RamFlash<M> {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), Self::Error> {
        let start = self.check(offset, bytes.len(), 1)?;
        bytes.copy_from_slice(&self.mem.as_ref()[start..start + bytes.len()]);
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.mem.as_ref().len()
    }
}

impl<M: AsRef<[u8]> + AsMut<[u8]>> NorFlash for RamFlash<M> {
    const WRITE_SIZE: usize = Self::WRITE;
    const ERASE_SIZE: usize = Self::ERASE;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), Self::Error> {
        if to < from {
            return Err(RamFlashError(NorFlashErrorKind::OutOfBounds));
        }
        let start = self.check(from, (to - from) as usize, Self::ERASE)?;
        self.mem.as_mut()[start..to as usize].fill(0xff);
        Ok(())
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), Self::Error> {
        let start = self.check(offset, bytes.len(), Self::WRITE)?;
        let mem = &mut self.mem.as_mut()[start..start + bytes.len()];
        // A unit is programmed once between erases (ECC flash refuses a
        // second write even if it only clears bits): writing over a unit
        // that is not erased is a bug in the caller.
        if mem.iter().any(|&old| old != 0xff) {
            return Err(RamFlashError(NorFlashErrorKind::Other));
        }
        mem.copy_from_slice(bytes);
        Ok(())
    }
}

impl<M: AsRef<[u8]> + AsMut<[u8]>> MappedFlash for RamFlash<M> {
    fn mapped(&self) -> &[u8] {
        self.mem.as_ref()
    }
}

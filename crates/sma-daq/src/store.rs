//! Policy tables in flash: two slots (A/B), a transfer that writes only the
//! inactive slot, and activation only after the written bytes verify.
//! `no_std`, no allocator; storage through `embedded-storage`'s
//! [`NorFlash`] (erase to `0xFF`, program bits from 1 to 0 only).
//!
//! # Slot layout
//!
//! The flash region holds slot A at offset 0 and slot B at `slot_size`. A
//! slot holds a policy image ([`sma_policy::image`]) from its first byte, and
//! the last 16 bytes of the slot are its **markers**, each a little-endian
//! `u32`:
//!
//! | offset from the slot's end | marker |
//! |---|---|
//! | −16 | `BEGUN` ([`BEGUN`]) once a transfer into the slot started |
//! | −12 | reserved |
//! | −8 | generation `g` (≥ 1) once the transfer was verified |
//! | −4 | `!g`, so that a half-written generation is not taken for one |
//!
//! At start-up a slot is a candidate if its image parses (magic, version,
//! lengths, CRC, grids, every entry). A candidate with a committed
//! generation ranks by it; a candidate with neither marker (an image put
//! there by a debug probe or QEMU's `-device loader`) ranks 0; a slot whose
//! transfer began but never committed is never a candidate. The highest rank
//! is active, A on a tie.
//!
//! A transfer erases the inactive slot, programs `BEGUN`, writes the chunks
//! in order, and on commit checks the length, the announced CRC and the
//! whole image before it programs the next generation. Anything short of
//! that leaves the old table active.

use embedded_storage::nor_flash::{
    ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash,
};
use sma_policy::image::{HEADER_LEN, Image};

use crate::protocol::{ErrorCode, TableInfo};

/// The reference layout, used by the firmware for `mps2-an386` and by the
/// virtual device: the table region starts 1 MiB into flash (the first MiB
/// is for code) and holds two slots of 1.5 MiB.
pub mod layout {
    /// Address of slot A in the MCU's flash (where `sma export --format bin`
    /// output is programmed).
    pub const SLOT_A_ADDR: u32 = 0x0010_0000;
    /// Bytes per slot.
    pub const SLOT_SIZE: u32 = 0x0018_0000;
    /// Address of slot B.
    pub const SLOT_B_ADDR: u32 = SLOT_A_ADDR + SLOT_SIZE;
}

/// The `BEGUN` marker: a transfer into the slot started.
pub const BEGUN: u32 = 0x4E47_4542; // "BEGN"
/// Bytes of markers at the end of each slot.
pub const MARKERS: u32 = 16;

/// NOR flash that the CPU can also read in place (memory-mapped), so the
/// lookup runs on the table where it lies.
pub trait MappedFlash: NorFlash {
    /// The whole region, as the CPU sees it.
    fn mapped(&self) -> &[u8];
}

/// NOR flash semantics over RAM (QEMU, the virtual device, tests): erase
/// sets `0xFF`, a write may only clear bits, alignment is enforced.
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
        if start + len > self.mem.as_ref().len() {
            return Err(RamFlashError(NorFlashErrorKind::OutOfBounds));
        }
        Ok(start)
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
        // NOR programs bits from 1 to 0 only: writing over written bytes
        // without an erase is a bug in the caller.
        if mem.iter().zip(bytes).any(|(&old, &new)| old & new != new) {
            return Err(RamFlashError(NorFlashErrorKind::Other));
        }
        for (m, &b) in mem.iter_mut().zip(bytes) {
            *m &= b;
        }
        Ok(())
    }
}

impl<M: AsRef<[u8]> + AsMut<[u8]>> MappedFlash for RamFlash<M> {
    fn mapped(&self) -> &[u8] {
        self.mem.as_ref()
    }
}

#[derive(Debug, Clone, Copy)]
struct Transfer {
    slot: u8,
    length: u32,
    crc32: u32,
    next: u32,
    last: u32,
}

/// Two table slots in flash, and the transfer into the inactive one.
#[derive(Debug)]
pub struct PolicyStore<F> {
    flash: F,
    slot_size: u32,
    active: Option<(u8, u32)>,
    transfer: Option<Transfer>,
}

fn le(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

fn storage<E>(_: E) -> ErrorCode {
    ErrorCode::Storage
}

impl<F: MappedFlash> PolicyStore<F> {
    /// The store over `flash`, with slots of `slot_size` bytes (a multiple
    /// of the erase size; `flash` holds at least two): finds the active
    /// table.
    pub fn open(flash: F, slot_size: u32) -> Self {
        let mut store = Self {
            flash,
            slot_size,
            active: None,
            transfer: None,
        };
        store.active = store.scan();
        store
    }

    /// The flash, for whoever owns the store.
    pub fn flash(&self) -> &F {
        &self.flash
    }

    /// Largest image a slot holds, bytes.
    pub fn capacity(&self) -> u32 {
        self.slot_size - MARKERS
    }

    fn slot_bytes(&self, slot: u8) -> &[u8] {
        let start = slot as usize * self.slot_size as usize;
        &self.flash.mapped()[start..start + self.slot_size as usize]
    }

    /// Rank of a slot (see the module docs), `None` if it is no candidate.
    fn rank(&self, slot: u8) -> Option<u32> {
        let bytes = self.slot_bytes(slot);
        let m = bytes.len() - MARKERS as usize;
        Image::parse(&bytes[..m]).ok()?;
        let (begun, g, not_g) = (le(bytes, m), le(bytes, m + 8), le(bytes, m + 12));
        if g != u32::MAX && not_g == !g {
            Some(g)
        } else if begun == BEGUN {
            None
        } else {
            Some(0)
        }
    }

    fn scan(&self) -> Option<(u8, u32)> {
        match (self.rank(0), self.rank(1)) {
            (Some(a), Some(b)) if b > a => Some((1, b)),
            (Some(a), _) => Some((0, a)),
            (None, Some(b)) => Some((1, b)),
            (None, None) => None,
        }
    }

    /// The active image, if any.
    pub fn image(&self) -> Option<Image<'_>> {
        let (slot, _) = self.active?;
        let bytes = self.slot_bytes(slot);
        Image::parse_verified(&bytes[..bytes.len() - MARKERS as usize]).ok()
    }

    /// What the active table is.
    pub fn info(&self) -> Option<TableInfo> {
        let (slot, generation) = self.active?;
        let image = self.image()?;
        let c = image.counts();
        Some(TableInfo {
            slot,
            generation,
            length: image.len() as u32,
            crc32: image.crc32(),
            counts: [c[0] as u16, c[1] as u16, c[2] as u16, c[3] as u16],
            tolerance: image.tolerance(),
            hold_s: image.hold_s(),
        })
    }

    /// Whether a transfer is in progress.
    pub fn transferring(&self) -> bool {
        self.transfer.is_some()
    }

    /// Abandons a transfer in progress; its slot, begun and never
    /// committed, is no candidate.
    pub fn abort(&mut self) {
        self.transfer = None;
    }

    /// Starts a transfer of `length` bytes with CRC `crc32` into the
    /// inactive slot (erased here). A transfer in progress is abandoned.
    pub fn begin(&mut self, length: u32, crc32: u32) -> Result<(), ErrorCode> {
        self.transfer = None;
        if length < (HEADER_LEN + 4) as u32
            || length > self.capacity()
            || !length.is_multiple_of(F::WRITE_SIZE as u32)
        {
            return Err(ErrorCode::BadValue);
        }
        let slot = match self.active {
            Some((0, _)) => 1,
            _ => 0,
        };
        let start = u32::from(slot) * self.slot_size;
        self.flash
            .erase(start, start + self.slot_size)
            .map_err(storage)?;
        let marker = start + self.slot_size - MARKERS;
        self.write_word(marker, BEGUN)?;
        self.transfer = Some(Transfer {
            slot,
            length,
            crc32,
            next: 0,
            last: 0,
        });
        Ok(())
    }

    fn write_word(&mut self, offset: u32, word: u32) -> Result<(), ErrorCode> {
        let mut buf = [0xffu8; 8];
        let n = F::WRITE_SIZE.max(4);
        if n > buf.len() {
            return Err(ErrorCode::Storage);
        }
        buf[..4].copy_from_slice(&word.to_le_bytes());
        self.flash.write(offset, &buf[..n]).map_err(storage)
    }

    /// Writes the chunk at `offset`: chunks come in order, each a multiple
    /// of the write size; the last chunk sent again is acknowledged without
    /// a second write (a retry after a lost reply).
    pub fn chunk(&mut self, offset: u32, data: &[u8]) -> Result<(), ErrorCode> {
        let Some(mut t) = self.transfer else {
            return Err(ErrorCode::Sequence);
        };
        let len = data.len() as u32;
        let start = u32::from(t.slot) * self.slot_size;
        if offset == t.last && offset + len == t.next && len > 0 {
            let written = &self.slot_bytes(t.slot)[offset as usize..t.next as usize];
            return if written == data {
                Ok(())
            } else {
                Err(ErrorCode::Sequence)
            };
        }
        if offset != t.next {
            return Err(ErrorCode::Sequence);
        }
        if len == 0 || !len.is_multiple_of(F::WRITE_SIZE as u32) || offset + len > t.length {
            return Err(ErrorCode::BadValue);
        }
        self.flash.write(start + offset, data).map_err(storage)?;
        t.last = offset;
        t.next = offset + len;
        self.transfer = Some(t);
        Ok(())
    }

    /// Verifies the transferred image (every byte there, the announced
    /// CRC, the whole format) and makes it active.
    pub fn commit(&mut self) -> Result<TableInfo, ErrorCode> {
        let Some(t) = self.transfer.take() else {
            return Err(ErrorCode::Sequence);
        };
        if t.next != t.length {
            return Err(ErrorCode::BadTable);
        }
        let bytes = &self.slot_bytes(t.slot)[..t.length as usize];
        if crate::protocol::table_crc(bytes) != t.crc32 {
            // The announced CRC covers the image; `Image::parse` then checks
            // the image's own CRC against the same bytes.
            return Err(ErrorCode::BadTable);
        }
        match Image::parse(bytes) {
            Ok(image) if image.len() == bytes.len() => {}
            _ => return Err(ErrorCode::BadTable),
        }
        let generation = self
            .active
            .map_or(0, |(_, g)| g)
            .saturating_add(1)
            .min(u32::MAX - 1);
        let marker = u32::from(t.slot) * self.slot_size + self.slot_size - MARKERS;
        self.write_word(marker + 8, generation)?;
        self.write_word(marker + 12, !generation)?;
        self.active = self.scan();
        match self.info() {
            Some(info) if info.slot == t.slot => Ok(info),
            _ => Err(ErrorCode::Storage),
        }
    }
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;

    fn image(seed: u64) -> Vec<u8> {
        let text = include_str!("../../sma-policy/tests/data/tiny-policy.json");
        let mut p: sma_policy::Policy = serde_json::from_str(text).expect("policy");
        p.metadata.seed = seed;
        sma_policy::image::encode(&p).expect("encodes")
    }

    const SLOT: u32 = 16 * 1024;

    fn store() -> PolicyStore<RamFlash<Vec<u8>>> {
        PolicyStore::open(RamFlash::erased(vec![0; 2 * SLOT as usize]), SLOT)
    }

    fn send(s: &mut PolicyStore<RamFlash<Vec<u8>>>, img: &[u8]) -> Result<TableInfo, ErrorCode> {
        s.begin(img.len() as u32, crate::protocol::table_crc(img))?;
        for (i, c) in img.chunks(128).enumerate() {
            s.chunk((i * 128) as u32, c)?;
        }
        s.commit()
    }

    #[test]
    fn transfers_alternate_slots_and_count_generations() {
        let mut s = store();
        assert!(s.info().is_none());
        let a = image(1);
        let info = send(&mut s, &a).expect("first table");
        assert_eq!((info.slot, info.generation), (0, 1));
        let info = send(&mut s, &image(2)).expect("second table");
        assert_eq!((info.slot, info.generation), (1, 2));
        assert_eq!(s.image().expect("active").seed(), 2);
        // Reopening (a reset) finds the same table.
        let s = PolicyStore::open(s.flash, SLOT);
        assert_eq!(s.info().expect("active").generation, 2);
    }

    #[test]
    fn a_bad_transfer_leaves_the_old_table_active() {
        let mut s = store();
        let old = send(&mut s, &image(1)).expect("first table");
        let new = image(2);
        let crc = crate::protocol::table_crc(&new);
        // A corrupted byte: the announced CRC does not match.
        let mut bad = new.clone();
        bad[300] ^= 1;
        s.begin(bad.len() as u32, crc).expect("begin");
        for (i, c) in bad.chunks(128).enumerate() {
            s.chunk((i * 128) as u32, c).expect("chunk");
        }
        assert_eq!(s.commit(), Err(ErrorCode::BadTable));
        assert_eq!(s.info(), Some(old));
        // Interrupted: begun, half sent, never committed; then a reset.
        s.begin(new.len() as u32, crc).expect("begin");
        s.chunk(0, &new[..128]).expect("chunk");
        let mut s = PolicyStore::open(s.flash, SLOT);
        assert_eq!(s.info(), Some(old));
        // Every byte sent but no commit, then a reset: still the old one.
        s.begin(new.len() as u32, crc).expect("begin");
        for (i, c) in new.chunks(128).enumerate() {
            s.chunk((i * 128) as u32, c).expect("chunk");
        }
        let mut s = PolicyStore::open(s.flash, SLOT);
        assert_eq!(s.info(), Some(old));
        // Out of order, and a commit without a transfer.
        s.begin(new.len() as u32, crc).expect("begin");
        assert_eq!(s.chunk(128, &new[128..256]), Err(ErrorCode::Sequence));
        s.chunk(0, &new[..128]).expect("chunk");
        s.chunk(0, &new[..128])
            .expect("a retried chunk is acknowledged");
        assert_eq!(s.chunk(0, &new[4..132]), Err(ErrorCode::Sequence));
        assert_eq!(s.commit(), Err(ErrorCode::BadTable), "incomplete");
        assert_eq!(s.commit(), Err(ErrorCode::Sequence));
        assert_eq!(s.info(), Some(old));
        // Too long for a slot.
        assert_eq!(s.begin(SLOT, 0), Err(ErrorCode::BadValue));
        assert_eq!(s.info(), Some(old));
    }

    #[test]
    fn a_probe_programmed_image_is_found() {
        let img = image(7);
        let mut mem = vec![0u8; 2 * SLOT as usize]; // QEMU RAM starts zeroed
        mem[SLOT as usize..SLOT as usize + img.len()].copy_from_slice(&img);
        let mut s = PolicyStore::open(RamFlash::new(mem), SLOT);
        let info = s.info().expect("image in slot B");
        assert_eq!((info.slot, info.generation), (1, 0));
        // The next transfer goes to A and wins.
        let info = send(&mut s, &image(8)).expect("transfer");
        assert_eq!((info.slot, info.generation), (0, 1));
    }

    #[test]
    fn ram_flash_is_nor_flash() {
        let mut f = RamFlash::erased(vec![0u8; 8192]);
        f.write(0, &[0x0f, 0xff, 0xff, 0xff]).expect("write");
        assert!(
            f.write(0, &[0xf0, 0xff, 0xff, 0xff]).is_err(),
            "0 → 1 needs an erase"
        );
        assert!(f.write(2, &[0; 4]).is_err(), "unaligned");
        assert!(f.erase(0, 100).is_err(), "unaligned erase");
        f.erase(0, 4096).expect("erase");
        f.write(0, &[0xf0, 0xff, 0xff, 0xff]).expect("after erase");
    }
}

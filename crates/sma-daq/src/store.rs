//! Policy tables in flash: two slots (A/B), a transfer that writes only the
//! inactive slot, and activation only after the written bytes verify.
//! `no_std`, no allocator; storage through `embedded-storage`'s
//! [`NorFlash`] (erase to `0xFF`, program bits from 1 to 0 only), with
//! write units of 1 to [`MAX_WRITE`] bytes and erase units from small pages
//! to large sectors.
//!
//! # Write units
//!
//! NOR flash is programmed a *write unit* at a time (`F::WRITE_SIZE` bytes,
//! aligned): 4 bytes on many parts, a double word (8) on STM32L4/G4/WB, a
//! 16- or 32-byte flash word on STM32U5/H7. Parts with ECC refuse or corrupt
//! a unit programmed twice between erases, even when the second write only
//! clears bits. So the store programs each unit **at most once** between
//! erases:
//!
//! - the image goes to flash unit by unit, in order; a chunk that ends inside
//!   a unit leaves those bytes in RAM until the next chunk completes the unit,
//!   and at commit the last unit is padded with `0xFF` (the length in the
//!   image's header tells the parser where the image ends, and
//!   [`Image::parse`] ignores what follows);
//! - each marker has a unit of its own, written once.
//!
//! A flash whose `WRITE_SIZE` is larger than [`MAX_WRITE`] (or 0) is refused
//! when the code is compiled (a `const` assertion in [`PolicyStore::open`]).
//!
//! # Slot layout
//!
//! The flash region holds slot A at offset 0 and slot B at `slot_size`,
//! which must be a multiple of the erase size (a 2 KiB page or a 128 KiB
//! sector alike): a transfer erases its slot, and only its slot. A slot holds
//! a policy image ([`sma_policy::image`]) from its first byte, and ends with
//! the **marker area**: [`MARKER_UNITS`] units of `u` =
//! [`marker_unit`]`(F::WRITE_SIZE)` bytes, the smallest multiple of the write
//! size that holds a `u32` (4 bytes for write sizes 1, 2 and 4, else the
//! write size). A marker is a little-endian `u32` in its unit's first 4
//! bytes; the unit's other bytes stay `0xFF`.
//!
//! | unit, from the slot's end | marker |
//! |---|---|
//! | −4u | `BEGUN` ([`BEGUN`]) once a transfer into the slot started |
//! | −3u | reserved, never written |
//! | −2u | generation `g` (≥ 1) once the transfer was verified |
//! | −u | `!g`, so that a half-written generation is not taken for one |
//!
//! With write units of at most 4 bytes this is the layout of earlier versions
//! (markers at −16, −8 and −4, [`MARKERS`] bytes in all), so their slots
//! read as before. An image may take the slot up to the marker area
//! ([`PolicyStore::capacity`]).
//!
//! At start-up a slot is a candidate if its image parses (magic, version,
//! lengths, CRC, grids, every entry). A candidate with a committed
//! generation ranks by it; a candidate with neither marker (an image put
//! there by a debug probe or QEMU's `-device loader`) ranks 0; a slot whose
//! transfer began but never committed is never a candidate. The highest rank
//! is active, A on a tie.
//!
//! # Transfer, and power cuts
//!
//! A transfer erases the inactive slot, programs `BEGUN` and writes the
//! chunks in order (any lengths, each continuing the last), all but the
//! image's **first write unit**, which it keeps in RAM. On commit it writes
//! the padded last unit, checks the length and the CRC (the announced one
//! and the image's own) over the held unit and the bytes in flash, programs
//! `g` and `!g`, and only then writes the first unit, which holds the magic.
//! It then parses the slot in full (grids, entries): a table that fails is
//! refused, and as no scan takes it, the slot stays inactive. Anything short
//! of that leaves the old table active.
//!
//! The first unit goes last because a power cut may leave a unit half
//! programmed and an erase half done, some bytes `0xFF` and some old, in no
//! particular order. If the image were whole before its generation, a cut
//! between the two would leave a valid image with `BEGUN` only (no
//! candidate), and a cut in the next transfer's erase that wiped `BEGUN`
//! but not the image would make it look probe-programmed (rank 0) and win
//! over an empty or probe-programmed other slot. With the magic last, a
//! slot holds a valid image only once its generation is there: cut before
//! the first unit lands, no image; while it lands, the CRC (which covers
//! it) fails; after, the new table is committed. A partial erase only turns
//! bytes to `0xFF`, which cannot make a generation and its complement agree
//! (nor, short of a CRC collision, another valid image).

use embedded_storage::nor_flash::{
    ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash,
};
use sma_policy::image::{HEADER_LEN, Image};

use crate::protocol::{ErrorCode, MAX_CHUNK, TableInfo};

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
/// Largest write unit (`NorFlash::WRITE_SIZE`) the store supports, bytes:
/// the 32-byte flash word of STM32H7. It sizes the RAM the store keeps for
/// a unit in progress.
///
/// A flash with larger units does not compile:
///
/// ```compile_fail,E0080
/// use embedded_storage::nor_flash::{ErrorType, NorFlash, NorFlashErrorKind, ReadNorFlash};
/// use sma_daq::store::{MappedFlash, PolicyStore};
///
/// struct Wide([u8; 1024]);
/// impl ErrorType for Wide {
///     type Error = NorFlashErrorKind;
/// }
/// impl ReadNorFlash for Wide {
///     const READ_SIZE: usize = 1;
///     fn read(&mut self, _: u32, _: &mut [u8]) -> Result<(), Self::Error> {
///         Ok(())
///     }
///     fn capacity(&self) -> usize {
///         self.0.len()
///     }
/// }
/// impl NorFlash for Wide {
///     const WRITE_SIZE: usize = 64; // more than MAX_WRITE
///     const ERASE_SIZE: usize = 512;
///     fn erase(&mut self, _: u32, _: u32) -> Result<(), Self::Error> {
///         Ok(())
///     }
///     fn write(&mut self, _: u32, _: &[u8]) -> Result<(), Self::Error> {
///         Ok(())
///     }
/// }
/// impl MappedFlash for Wide {
///     fn mapped(&self) -> &[u8] {
///         &self.0
///     }
/// }
/// let _ = PolicyStore::open(Wide([0xff; 1024]), 512);
/// ```
pub const MAX_WRITE: usize = 32;
/// Marker units at the end of each slot: `BEGUN`, reserved, `g`, `!g`.
pub const MARKER_UNITS: usize = 4;
/// Bytes of one marker unit on flash with write units of `write_size`
/// bytes: the smallest multiple of `write_size` that holds a `u32`.
pub const fn marker_unit(write_size: usize) -> usize {
    4usize.div_ceil(write_size) * write_size
}
/// Bytes of the marker area at the end of each slot.
pub const fn marker_area(write_size: usize) -> usize {
    MARKER_UNITS * marker_unit(write_size)
}
/// Bytes of the marker area on flash with write units of at most 4 bytes
/// (the reference layout, [`RamFlash`]); in general [`marker_area`].
pub const MARKERS: u32 = marker_area(4) as u32;

const _: () = assert!(MAX_WRITE <= HEADER_LEN, "the first unit is in the header");
const _: () = assert!(marker_unit(3) <= MAX_WRITE);

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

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

/// Why [`PolicyStore::open`] refused a flash and slot size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum GeometryError {
    /// The slot size is not a positive multiple of the erase size (and of
    /// the write size).
    SlotSize {
        /// Bytes per slot asked for.
        slot_size: u32,
        /// `NorFlash::ERASE_SIZE`.
        erase_size: usize,
        /// `NorFlash::WRITE_SIZE`.
        write_size: usize,
    },
    /// A slot cannot hold the marker area and the smallest image.
    SlotTooSmall {
        /// Bytes per slot asked for.
        slot_size: u32,
        /// Bytes a slot needs at least.
        need: usize,
    },
    /// Two slots do not fit the flash (or a 32-bit flash offset).
    Capacity {
        /// Bytes two slots take (`None`: more than a `u32` addresses).
        need: Option<u32>,
        /// Bytes the flash has (the smaller of its capacity and its mapped
        /// view).
        capacity: usize,
    },
}

impl core::fmt::Display for GeometryError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            GeometryError::SlotSize {
                slot_size,
                erase_size,
                write_size,
            } => write!(
                f,
                "a slot of {slot_size} bytes is not a multiple of the {erase_size}-byte erase \
                 unit and the {write_size}-byte write unit"
            ),
            GeometryError::SlotTooSmall { slot_size, need } => write!(
                f,
                "a slot of {slot_size} bytes is too small: markers and the smallest image \
                 need {need}"
            ),
            GeometryError::Capacity {
                need: Some(need),
                capacity,
            } => write!(f, "two slots need {need} bytes; the flash has {capacity}"),
            GeometryError::Capacity {
                need: None,
                capacity,
            } => write!(
                f,
                "two slots need more than 4 GiB; the flash has {capacity} bytes"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for GeometryError {}

#[derive(Debug, Clone, Copy)]
struct Transfer {
    slot: u8,
    length: u32,
    crc32: u32,
    /// Bytes received (the offset the next chunk starts at).
    next: u32,
    /// Offset of the last chunk received (a retry sends it again).
    last: u32,
    /// The image's first write unit, written at commit after the markers.
    head: [u8; MAX_WRITE],
    /// Received bytes of the unit in progress, which starts at
    /// `next - tail_len` (a multiple of the write size).
    tail: [u8; MAX_WRITE],
    tail_len: usize,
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
    /// Bytes per marker unit; evaluating it refuses, at compile time, a
    /// flash whose write unit the store cannot buffer.
    const UNIT: usize = {
        assert!(
            F::WRITE_SIZE >= 1 && F::WRITE_SIZE <= MAX_WRITE,
            "PolicyStore: NorFlash::WRITE_SIZE must be 1 ..= MAX_WRITE"
        );
        marker_unit(F::WRITE_SIZE)
    };
    /// Bytes of the marker area.
    const MARKER_AREA: usize = MARKER_UNITS * Self::UNIT;

    /// The store over `flash`, with slots of `slot_size` bytes: finds the
    /// active table. `slot_size` must be a multiple of the erase size (and
    /// of the write size), hold the marker area and the smallest image, and
    /// two slots must fit `flash` ([`GeometryError`] says which fails). A
    /// flash whose `WRITE_SIZE` is 0 or above [`MAX_WRITE`] does not compile.
    pub fn open(flash: F, slot_size: u32) -> Result<Self, GeometryError> {
        let (erase, write) = (F::ERASE_SIZE, F::WRITE_SIZE);
        let size = slot_size as usize;
        if erase == 0 || size == 0 || !size.is_multiple_of(erase) || !size.is_multiple_of(write) {
            return Err(GeometryError::SlotSize {
                slot_size,
                erase_size: erase,
                write_size: write,
            });
        }
        // The marker area, and an image of a header and a CRC padded to a
        // write unit.
        let need = Self::MARKER_AREA + (HEADER_LEN + 4).next_multiple_of(write);
        if size < need {
            return Err(GeometryError::SlotTooSmall { slot_size, need });
        }
        let capacity = flash.capacity().min(flash.mapped().len());
        let region = slot_size.checked_mul(2);
        match region {
            Some(n) if n as usize <= capacity => {}
            need => return Err(GeometryError::Capacity { need, capacity }),
        }
        let mut store = Self {
            flash,
            slot_size,
            active: None,
            transfer: None,
        };
        store.active = store.scan();
        Ok(store)
    }

    /// The flash, for whoever owns the store.
    pub fn flash(&self) -> &F {
        &self.flash
    }

    /// The flash, giving up the store (a transfer in progress is lost, as
    /// in a reset).
    pub fn into_flash(self) -> F {
        self.flash
    }

    /// Bytes per slot.
    pub fn slot_size(&self) -> u32 {
        self.slot_size
    }

    /// Largest image a slot holds, bytes: the slot up to its marker area.
    pub fn capacity(&self) -> u32 {
        // `open` checked that the marker area fits the slot.
        self.slot_size - Self::MARKER_AREA as u32
    }

    /// Offset of a slot in the flash (`open` checked that two fit a `u32`).
    fn slot_start(&self, slot: u8) -> u32 {
        u32::from(slot) * self.slot_size
    }

    /// Offset in the flash of a slot's marker unit `index`.
    fn marker(&self, slot: u8, index: usize) -> u32 {
        self.slot_start(slot) + self.capacity() + (index * Self::UNIT) as u32
    }

    fn slot_bytes(&self, slot: u8) -> &[u8] {
        let start = self.slot_start(slot) as usize;
        &self.flash.mapped()[start..start + self.slot_size as usize]
    }

    /// Rank of a slot (see the module docs), `None` if it is no candidate.
    fn rank(&self, slot: u8) -> Option<u32> {
        let bytes = self.slot_bytes(slot);
        let m = self.capacity() as usize;
        Image::parse(&bytes[..m]).ok()?;
        let marker = |i: usize| le(bytes, m + i * Self::UNIT);
        let (begun, g, not_g) = (marker(0), marker(2), marker(3));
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
        Image::parse_verified(&self.slot_bytes(slot)[..self.capacity() as usize]).ok()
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

    /// Starts a transfer of `length` bytes (any length from a header and a
    /// CRC up to [`capacity`](Self::capacity)) with CRC `crc32` into the
    /// inactive slot, which is erased here. A transfer in progress is
    /// abandoned.
    pub fn begin(&mut self, length: u32, crc32: u32) -> Result<(), ErrorCode> {
        self.transfer = None;
        if length < (HEADER_LEN + 4) as u32 || length > self.capacity() {
            return Err(ErrorCode::BadValue);
        }
        let slot = match self.active {
            Some((0, _)) => 1,
            _ => 0,
        };
        let start = self.slot_start(slot);
        self.flash
            .erase(start, start + self.slot_size)
            .map_err(storage)?;
        self.write_marker(self.marker(slot, 0), BEGUN)?;
        self.transfer = Some(Transfer {
            slot,
            length,
            crc32,
            next: 0,
            last: 0,
            head: [0xff; MAX_WRITE],
            tail: [0xff; MAX_WRITE],
            tail_len: 0,
        });
        Ok(())
    }

    /// Programs a marker unit: `word` in its first 4 bytes, `0xFF` after.
    fn write_marker(&mut self, offset: u32, word: u32) -> Result<(), ErrorCode> {
        let mut unit = [0xffu8; MAX_WRITE];
        unit[..4].copy_from_slice(&word.to_le_bytes());
        self.flash
            .write(offset, &unit[..Self::UNIT])
            .map_err(storage)
    }

    /// Whether `data` at `offset` is what the transfer received there
    /// (bytes in RAM or in flash).
    fn received(&self, t: &Transfer, offset: u32, data: &[u8]) -> bool {
        let w = F::WRITE_SIZE;
        let slot = self.slot_bytes(t.slot);
        let tail_start = t.next as usize - t.tail_len;
        data.iter().enumerate().all(|(i, &b)| {
            let p = offset as usize + i;
            let have = if p < w {
                t.head[p]
            } else if p >= tail_start {
                t.tail[p - tail_start]
            } else {
                slot[p]
            };
            have == b
        })
    }

    /// Writes the chunk at `offset`: chunks come in order, each continuing
    /// the last, of any length; the last chunk sent again is acknowledged
    /// without a second write (a retry after a lost reply). A chunk out of
    /// order or overlapping is [`ErrorCode::Sequence`]; an empty one, one
    /// longer than [`MAX_CHUNK`] or one past the announced length,
    /// [`ErrorCode::BadValue`]. A flash
    /// error abandons the transfer.
    pub fn chunk(&mut self, offset: u32, data: &[u8]) -> Result<(), ErrorCode> {
        let Some(t) = self.transfer.as_ref() else {
            return Err(ErrorCode::Sequence);
        };
        if data.len() > MAX_CHUNK {
            return Err(ErrorCode::BadValue);
        }
        let end = u32::try_from(data.len())
            .ok()
            .and_then(|len| offset.checked_add(len));
        if !data.is_empty() && offset == t.last && end == Some(t.next) {
            return if self.received(t, offset, data) {
                Ok(())
            } else {
                Err(ErrorCode::Sequence)
            };
        }
        if offset != t.next {
            return Err(ErrorCode::Sequence);
        }
        if data.is_empty() || end.is_none_or(|end| end > t.length) {
            return Err(ErrorCode::BadValue);
        }
        let mut t = *t;
        self.transfer = None;
        self.feed(&mut t, data)?;
        t.last = offset;
        self.transfer = Some(t);
        Ok(())
    }

    /// Takes `data` at `t.next`: the first unit into `t.head`, whole units
    /// into flash, the rest into `t.tail`. `t.next + data.len()` is within
    /// the image, so within the slot before its marker area.
    fn feed(&mut self, t: &mut Transfer, mut data: &[u8]) -> Result<(), ErrorCode> {
        let w = F::WRITE_SIZE;
        let base = self.slot_start(t.slot);
        let mut next = t.next as usize;
        if next < w {
            let n = (w - next).min(data.len());
            t.head[next..next + n].copy_from_slice(&data[..n]);
            next += n;
            data = &data[n..];
        }
        if t.tail_len > 0 && !data.is_empty() {
            let n = (w - t.tail_len).min(data.len());
            t.tail[t.tail_len..t.tail_len + n].copy_from_slice(&data[..n]);
            t.tail_len += n;
            next += n;
            data = &data[n..];
            if t.tail_len == w {
                let at = base + (next - w) as u32;
                self.flash.write(at, &t.tail[..w]).map_err(storage)?;
                t.tail_len = 0;
            }
        }
        let whole = data.len() - data.len() % w;
        if whole > 0 {
            // `next` is unit-aligned here: the head and the tail are full.
            self.flash
                .write(base + next as u32, &data[..whole])
                .map_err(storage)?;
            next += whole;
            data = &data[whole..];
        }
        if !data.is_empty() {
            t.tail[..data.len()].copy_from_slice(data);
            t.tail_len = data.len();
            next += data.len();
        }
        t.next = next as u32;
        Ok(())
    }

    /// Verifies the transferred image (every byte there, the announced
    /// CRC, the whole format) and makes it active.
    pub fn commit(&mut self) -> Result<TableInfo, ErrorCode> {
        let Some(mut t) = self.transfer.take() else {
            return Err(ErrorCode::Sequence);
        };
        if t.next != t.length {
            return Err(ErrorCode::BadTable);
        }
        let w = F::WRITE_SIZE;
        let base = self.slot_start(t.slot);
        if t.tail_len > 0 {
            // The last unit, padded; it ends at or before the marker area,
            // which is unit-aligned.
            t.tail[t.tail_len..w].fill(0xff);
            let at = base + t.next - t.tail_len as u32;
            self.flash.write(at, &t.tail[..w]).map_err(storage)?;
        }
        let n = t.length as usize;
        let bytes = self.slot_bytes(t.slot);
        // The CRC of the image without its last four bytes: the held first
        // unit, then flash (`n` ≥ a header and a CRC > `w`).
        let mut crc = CRC.digest();
        crc.update(&t.head[..w]);
        crc.update(&bytes[w..n - 4]);
        let crc = crc.finalize();
        if crc != t.crc32 || le(bytes, n - 4) != crc {
            return Err(ErrorCode::BadTable);
        }
        let generation = self
            .active
            .map_or(0, |(_, g)| g)
            .saturating_add(1)
            .min(u32::MAX - 1);
        self.write_marker(self.marker(t.slot, 2), generation)?;
        self.write_marker(self.marker(t.slot, 3), !generation)?;
        // The magic lands last (see the module docs).
        self.flash.write(base, &t.head[..w]).map_err(storage)?;
        match Image::parse(&self.slot_bytes(t.slot)[..n]) {
            Ok(image) if image.len() == n => {}
            _ => return Err(ErrorCode::BadTable),
        }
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
        PolicyStore::open(RamFlash::erased(vec![0; 2 * SLOT as usize]), SLOT).expect("geometry")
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
        let s = PolicyStore::open(s.flash, SLOT).expect("geometry");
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
        let mut s = PolicyStore::open(s.flash, SLOT).expect("geometry");
        assert_eq!(s.info(), Some(old));
        // Every byte sent but no commit, then a reset: still the old one.
        s.begin(new.len() as u32, crc).expect("begin");
        for (i, c) in new.chunks(128).enumerate() {
            s.chunk((i * 128) as u32, c).expect("chunk");
        }
        let mut s = PolicyStore::open(s.flash, SLOT).expect("geometry");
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
        let mut s = PolicyStore::open(RamFlash::new(mem), SLOT).expect("geometry");
        let info = s.info().expect("image in slot B");
        assert_eq!((info.slot, info.generation), (1, 0));
        // The next transfer goes to A and wins.
        let info = send(&mut s, &image(8)).expect("transfer");
        assert_eq!((info.slot, info.generation), (0, 1));
    }

    #[test]
    fn open_refuses_a_geometry_that_does_not_fit() {
        let open = |len: usize, slot: u32| {
            PolicyStore::open(RamFlash::erased(vec![0u8; len]), slot).map(|_| ())
        };
        assert_eq!(open(2 * SLOT as usize, SLOT), Ok(()));
        assert_eq!(open(3 * SLOT as usize, SLOT), Ok(()), "room to spare");
        // Not a multiple of the 4 KiB erase unit, or none at all.
        for slot in [0, 100, SLOT + 4, SLOT - 2048] {
            assert!(
                matches!(
                    open(2 * SLOT as usize, slot),
                    Err(GeometryError::SlotSize { .. })
                ),
                "{slot}"
            );
        }
        // Two slots past the flash, or past a 32-bit offset.
        assert_eq!(
            open(2 * SLOT as usize - 1, SLOT),
            Err(GeometryError::Capacity {
                need: Some(2 * SLOT),
                capacity: 2 * SLOT as usize - 1
            })
        );
        assert_eq!(
            open(8192, 0x8000_0000),
            Err(GeometryError::Capacity {
                need: None,
                capacity: 8192
            })
        );
        let e = open(8192, 0x8000_0000).expect_err("too big");
        assert!(e.to_string().contains("4 GiB"), "{e}");
    }

    #[test]
    fn chunks_of_any_length_and_any_image_length() {
        let img = image(3);
        for size in [1, 3, 5, 7, 64, 127, 128] {
            let mut s = store();
            s.begin(img.len() as u32, crate::protocol::table_crc(&img))
                .expect("begin");
            for (i, c) in img.chunks(size).enumerate() {
                s.chunk((i * size) as u32, c).expect("chunk");
                // A retry of a chunk that ended mid-unit.
                s.chunk((i * size) as u32, c).expect("retry");
            }
            let info = s.commit().expect("commit");
            assert_eq!(info.length as usize, img.len());
            assert_eq!(s.image().expect("active").bytes(), &img[..]);
        }
        // A length that is no multiple of the write size is taken; its
        // image (no valid one has it) is refused at commit, not before.
        let mut s = store();
        let odd = &img[..101];
        s.begin(101, crate::protocol::table_crc(odd))
            .expect("begin");
        s.chunk(0, &odd[..50]).expect("chunk");
        assert_eq!(s.chunk(50, &odd[50..]), Ok(()));
        assert_eq!(s.chunk(101, &[0]), Err(ErrorCode::BadValue), "past the end");
        assert_eq!(
            s.chunk(40, &odd[40..60]),
            Err(ErrorCode::Sequence),
            "overlap"
        );
        assert_eq!(s.chunk(u32::MAX, &[0; 4]), Err(ErrorCode::Sequence));
        assert_eq!(s.commit(), Err(ErrorCode::BadTable));
        assert!(s.info().is_none());
    }

    #[test]
    fn ram_flash_is_nor_flash() {
        let mut f = RamFlash::erased(vec![0u8; 8192]);
        f.write(0, &[0x0f, 0xff, 0xff, 0xff]).expect("write");
        assert!(
            f.write(0, &[0xf0, 0xff, 0xff, 0xff]).is_err(),
            "0 → 1 needs an erase"
        );
        assert!(
            f.write(0, &[0x0f, 0x00, 0xff, 0xff]).is_err(),
            "a unit is programmed once, even if only bits 1 → 0 change"
        );
        assert!(f.write(2, &[0; 4]).is_err(), "unaligned");
        assert!(f.erase(0, 100).is_err(), "unaligned erase");
        f.erase(0, 4096).expect("erase");
        f.write(0, &[0xf0, 0xff, 0xff, 0xff]).expect("after erase");
    }
}

//! Policy tables in flash: two slots (A/B), a transfer that writes only the
//! inactive slot, and activation only after the written bytes verify.
//! `no_std`, no allocator; storage through `embedded-storage`'s
//! [`NorFlash`](embedded_storage::nor_flash::NorFlash) (erase to `0xFF`, program bits from 1 to 0 only), with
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

mod flash;
mod transfer;

pub use flash::{MappedFlash, RamFlash, RamFlashError};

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
}

#[cfg(all(test, feature = "std"))]
mod tests;

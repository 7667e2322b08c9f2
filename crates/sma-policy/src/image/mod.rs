//! The binary policy table: the form a policy takes in a microcontroller's
//! flash. `no_std`, no allocator, no copy: [`Image::parse`] checks the bytes
//! where they lie and the lookup ([`PolicyRef`]) reads them in place.
//!
//! The byte layout is specified in `docs/policy-format.md`; in short, all
//! little-endian:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `SMAPOLY\0` |
//! | 8 | 2 | format version, [`VERSION`] |
//! | 10 | 2 | flags: bit 0 directional, bit 1 temperature–strain space, bit 2 fast moves, bit 3 model, bit 4 sensing |
//! | 12 | 4 | total length `N` in bytes, CRC included |
//! | 16 | 2 × 4 | node counts: strain, second, goal, action |
//! | 24 | 4 | tolerance, fraction (`f32`) |
//! | 28 | 4 | duration of one action, s (`f32`) |
//! | 32 | 4 | supply limit, V (`f32`) |
//! | 36 | 8 | seed of the learning run (`u64`) |
//! | 44 | 4 | episodes learned (`u32`, saturating) |
//! | 48 | 2 | distinct rows `R` (`u16`) |
//! | 50 | 1 | bits per entry `B`, 1–16 |
//! | 51 | 1 | reserved, zero |
//! | 52 | 4 | fast moves: the wire's time constant τ, s (`f32`; zero without flag bit 2) |
//! | 56 | 4 | fast moves: the dwell after the forcing, s (`f32`; zero without flag bit 2) |
//! | 60 | 4 | reserved, zero |
//! | 64 | 176 | the model block ([`model`], flag bit 3) |
//! | … | 152 | the sensing block ([`sensing`], flag bit 4) |
//! | … | … | strain, second, goal nodes and action voltages (`f32` each) |
//! | … | 2 per state cell | the row of each state cell (`u16`) |
//! | … | ⌈R · goals · B / 8⌉ | the rows: one action index per goal node, `B` bits each, packed LSB first; zero padding to 4 bytes |
//! | N − 4 | 4 | CRC-32 (ISO-HDLC, as zlib) of bytes `0 … N − 4` |
//!
//! A state cell's row is its greedy action for every goal node. Many state
//! cells share a row (cells the learner never visited take a visited
//! neighbour's), so each distinct row is stored once: the default policy's
//! 190,548 entries take 47 kB instead of 383 kB in format 1.

use crate::layout::{self, Header, Invalid};
use crate::lookup::{History, Nodes, PolicyRef};

/// The first eight bytes of an image.
pub const MAGIC: [u8; 8] = *b"SMAPOLY\0";
/// The format version this crate writes (it reads [`OLDEST_VERSION`] on).
pub const VERSION: u16 = 3;
/// The oldest format version this crate reads: version 2, the same layout
/// without a model block (its devices run the table alone).
pub const OLDEST_VERSION: u16 = 2;
/// Bytes of the fixed header.
pub const HEADER_LEN: usize = 64;
/// Flag: the history is a state dimension.
pub const FLAG_DIRECTIONAL: u16 = 1 << 0;
/// Flag: the second state dimension is temperature (°C), not the last voltage.
pub const FLAG_TEMPERATURE: u16 = 1 << 1;
/// Flag: the policy makes fast moves ([`crate::pulse`]); τ and the dwell
/// are at [`FAST_TAU_OFFSET`] and [`FAST_DWELL_OFFSET`].
pub const FLAG_FAST: u16 = 1 << 2;
/// Flag (format 3): the policy's model follows the header
/// ([`model`], [`MODEL_LEN`] bytes at [`MODEL_OFFSET`]); the grids
/// come after it.
pub const FLAG_MODEL: u16 = 1 << 3;
/// Flag (format 3): the policy's resistance-to-strain map follows the
/// header and the model block ([`sensing`], [`SENSING_LEN`] bytes); a
/// device can then run on the wire's own resistance.
pub const FLAG_SENSING: u16 = 1 << 4;
/// Flag (format 3, with [`FLAG_SENSING`]): the map's part piecewise linear
/// in the temperature follows the sensing block ([`sensing`],
/// [`KNOTS_LEN`] bytes).
pub const FLAG_KNOTS: u16 = 1 << 5;
/// The flags a reader knows; any other bit set is refused.
pub const KNOWN_FLAGS: u16 =
    FLAG_DIRECTIONAL | FLAG_TEMPERATURE | FLAG_FAST | FLAG_MODEL | FLAG_SENSING | FLAG_KNOTS;
/// The flags a version-2 image may not have (its layout has no blocks).
const VERSION_3_FLAGS: u16 = FLAG_MODEL | FLAG_SENSING | FLAG_KNOTS;
/// Offset of the fast moves' time constant τ, s (`f32`).
pub const FAST_TAU_OFFSET: usize = 52;
/// Offset of the fast moves' dwell, s (`f32`).
pub const FAST_DWELL_OFFSET: usize = 56;
/// Most bits an entry takes (an action index is a `u16`).
pub const MAX_BITS: u8 = 16;

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// CRC-32 (ISO-HDLC) of `bytes`, the checksum of images and transfers.
pub fn crc32(bytes: &[u8]) -> u32 {
    CRC.checksum(bytes)
}

/// Bits an entry needs to name any of `actions` actions (at least 1).
pub fn bits_for(actions: usize) -> u8 {
    let mut bits = 1u8;
    while bits < MAX_BITS && (1usize << bits) < actions {
        bits += 1;
    }
    bits
}

#[cfg(feature = "std")]
mod encode;
pub mod model;
pub mod sensing;
mod views;

#[cfg(feature = "std")]
pub use encode::{EncodeError, as_version_2, encode};
pub use model::{MODEL_KEYS, MODEL_LEN, MODEL_OFFSET, ModelBlock};
pub use sensing::{
    KNOTS_FIELDS, KNOTS_LEN, SENSING_FIELDS, SENSING_LEN, SensingBlock, SensingError,
};
pub use views::{LeF32, Packed};

/// Why bytes are not a valid image.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum ImageError {
    /// Fewer bytes than the header or the length it gives.
    Short {
        /// Bytes there are.
        len: usize,
        /// Bytes needed.
        need: usize,
    },
    /// The first eight bytes are not [`MAGIC`] (erased or foreign data).
    Magic,
    /// Another format version.
    Version(u16),
    /// Bits per entry outside 1–[`MAX_BITS`].
    Bits(u8),
    /// The total length in the header does not match the node counts.
    Length {
        /// Length in the header.
        header: u32,
        /// Length the counts call for (`u32::MAX` if longer).
        computed: u32,
    },
    /// The CRC does not match.
    Crc {
        /// CRC stored in the image.
        found: u32,
        /// CRC of its bytes.
        computed: u32,
    },
    /// The fast flag is set but a fast-move parameter is not finite and
    /// positive.
    Fast {
        /// Which: `"time constant"` or `"dwell"`.
        field: &'static str,
        /// Its value, s.
        value: f32,
    },
    /// Fast-move parameters (bytes 52–59) without the fast flag: a header
    /// that contradicts itself.
    Unflagged {
        /// The time constant stored, s.
        tau_s: f32,
        /// The dwell stored, s.
        dwell_s: f32,
    },
    /// Flag bits this reader does not know, or the model flag in a
    /// version-2 image.
    Flags {
        /// The flags.
        flags: u16,
        /// The format version.
        version: u16,
    },
    /// A value of the model block is refused (its configuration key, its
    /// value and why).
    Model(sma_model::ParamError),
    /// A value of the sensing block is refused (its field, its value and
    /// what it must be).
    Sensing(SensingError),
    /// The table breaks the rules every table obeys ([`layout::check`]).
    Layout(Invalid),
}

impl core::fmt::Display for ImageError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ImageError::Short { len, need } => {
                write!(f, "{len} bytes, the image needs {need}")
            }
            ImageError::Magic => write!(f, "no policy image here (bad magic)"),
            ImageError::Version(1) => write!(
                f,
                "image format version 1 (sma 0.1's uncompressed table); this reader knows \
                 {VERSION}: export the policy again (`sma export --policy FILE --format bin`)"
            ),
            ImageError::Version(v) => write!(
                f,
                "image format version {v}, this reader knows {OLDEST_VERSION}–{VERSION}"
            ),
            ImageError::Bits(b) => {
                write!(f, "{b} bits per table entry; an image has 1–{MAX_BITS}")
            }
            ImageError::Length { header, computed } => write!(
                f,
                "header says {header} bytes, its node counts give {computed}"
            ),
            ImageError::Crc { found, computed } => write!(
                f,
                "CRC mismatch: image says {found:#010x}, bytes give {computed:#010x}"
            ),
            ImageError::Fast { field, value } => write!(
                f,
                "fast-move {field} (header byte {}) is {value:?} s; it must be finite, positive \
                 and at most {} s",
                if *field == "dwell" {
                    FAST_DWELL_OFFSET
                } else {
                    FAST_TAU_OFFSET
                },
                layout::MAX_PERIOD_S
            ),
            ImageError::Unflagged { tau_s, dwell_s } => write!(
                f,
                "fast-move time constant {tau_s} s and dwell {dwell_s} s (header bytes 52–59) \
                 without the fast flag (flags bit 2); they must be zero"
            ),
            ImageError::Flags { flags, version } => write!(
                f,
                "flags {flags:#06x} (header bytes 10–11) in a version {version} image; a version \
                 {VERSION} reader knows bits 0–4 (the model flag, bit 3, and the sensing flag, \
                 bit 4, from version 3 on)"
            ),
            ImageError::Model(e) => write!(f, "model block (from byte {MODEL_OFFSET}): {e}"),
            ImageError::Sensing(e) => write!(f, "sensing block: {e}"),
            ImageError::Layout(e) => e.fmt(f),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ImageError {}

fn u16_at(b: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([b[o], b[o + 1]])
}
fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}
fn f32_at(b: &[u8], o: usize) -> f32 {
    f32::from_bits(u32_at(b, o))
}

/// The shape of an image: what its length follows from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// Node counts: strain, second, goal, action.
    pub counts: [usize; 4],
    /// Whether the four history cells are a state dimension.
    pub directional: bool,
    /// Distinct rows stored.
    pub rows: usize,
    /// Bits per entry.
    pub bits: u8,
    /// Whether the model block follows the header.
    pub model: bool,
    /// Whether the sensing block follows (the header and the model block).
    pub sensing: bool,
    /// Whether the knots block follows the sensing block.
    pub knots: bool,
}

impl Shape {
    /// State cells: strain × second × history nodes (`None` on overflow).
    pub fn state_cells(&self) -> Option<usize> {
        let [s, t, _, _] = self.counts;
        s.checked_mul(t)?
            .checked_mul(if self.directional { History::CELLS } else { 1 })
    }

    /// Offset of the sensing block: after the header and the model block.
    pub fn sensing_offset(&self) -> usize {
        HEADER_LEN + if self.model { MODEL_LEN } else { 0 }
    }

    /// Offset of the knots block: after the sensing block.
    pub fn knots_offset(&self) -> usize {
        self.sensing_offset() + if self.sensing { SENSING_LEN } else { 0 }
    }

    /// Offset of the first grid: after the header and the blocks.
    pub fn grids_offset(&self) -> usize {
        self.knots_offset() + if self.knots { KNOTS_LEN } else { 0 }
    }

    /// Bytes of the packed rows (`None` on overflow).
    pub fn row_bytes(&self) -> Option<usize> {
        let bits = self
            .rows
            .checked_mul(self.counts[2])?
            .checked_mul(usize::from(self.bits))?;
        Some(bits.div_ceil(8))
    }

    /// The image's length: header, grids, row index, rows, padding to 4
    /// bytes, CRC. `None` when it overflows a `usize` (a hostile header on
    /// a 32-bit device), so such a header never matches.
    pub fn image_len(&self) -> Option<usize> {
        let nodes = self
            .counts
            .iter()
            .try_fold(0usize, |acc, &n| acc.checked_add(n))?
            .checked_mul(4)?;
        let body = self
            .grids_offset()
            .checked_add(nodes)?
            .checked_add(self.state_cells()?.checked_mul(2)?)?
            .checked_add(self.row_bytes()?)?;
        body.div_ceil(4).checked_mul(4)?.checked_add(4)
    }
}

/// A checked policy image, borrowed from its bytes.
#[derive(Debug, Clone, Copy)]
pub struct Image<'a> {
    bytes: &'a [u8],
    shape: Shape,
    flags: u16,
}

impl<'a> Image<'a> {
    /// Checks `bytes` (an image, possibly followed by other bytes, as in a
    /// flash slot) and returns the image: magic, version, lengths, CRC,
    /// grids, every row index and every stored entry.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, ImageError> {
        let image = Self::parse_verified(bytes)?;
        let bytes = image.bytes;
        let computed = bytes.len();
        let found = u32_at(bytes, computed - 4);
        let crc = crc32(&bytes[..computed - 4]);
        if found != crc {
            return Err(ImageError::Crc {
                found,
                computed: crc,
            });
        }
        if let Some(Err(e)) = image.model() {
            return Err(ImageError::Model(e));
        }
        if let Some(Err(e)) = image.sensing() {
            return Err(ImageError::Sensing(e));
        }
        layout::check(&image.policy(), &image.header()).map_err(ImageError::Layout)?;
        Ok(image)
    }

    /// Checks only the header and the lengths: for bytes that already passed
    /// [`parse`](Self::parse) (a table the firmware verified when it was
    /// written), so that finding the active table costs no pass over it.
    /// A damaged table still cannot make the lookup panic; it gives wrong
    /// voltages, within the device's clamp.
    pub fn parse_verified(bytes: &'a [u8]) -> Result<Self, ImageError> {
        if bytes.len() < HEADER_LEN + 4 {
            return Err(ImageError::Short {
                len: bytes.len(),
                need: HEADER_LEN + 4,
            });
        }
        if bytes[..8] != MAGIC {
            return Err(ImageError::Magic);
        }
        let version = u16_at(bytes, 8);
        if !(OLDEST_VERSION..=VERSION).contains(&version) {
            return Err(ImageError::Version(version));
        }
        let flags = u16_at(bytes, 10);
        let knots_alone = flags & FLAG_KNOTS != 0 && flags & FLAG_SENSING == 0;
        if flags & !KNOWN_FLAGS != 0 || (version < 3 && flags & VERSION_3_FLAGS != 0) || knots_alone
        {
            return Err(ImageError::Flags { flags, version });
        }
        let total = u32_at(bytes, 12);
        let bits = bytes[50];
        if !(1..=MAX_BITS).contains(&bits) {
            return Err(ImageError::Bits(bits));
        }
        let shape = Shape {
            counts: [16, 18, 20, 22].map(|o| usize::from(u16_at(bytes, o))),
            directional: flags & FLAG_DIRECTIONAL != 0,
            rows: usize::from(u16_at(bytes, 48)),
            bits,
            model: flags & FLAG_MODEL != 0,
            sensing: flags & FLAG_SENSING != 0,
            knots: flags & FLAG_KNOTS != 0,
        };
        let computed = shape.image_len();
        if computed != usize::try_from(total).ok() {
            return Err(ImageError::Length {
                header: total,
                computed: computed
                    .and_then(|n| u32::try_from(n).ok())
                    .unwrap_or(u32::MAX),
            });
        }
        let (tau_s, dwell_s) = (
            f32_at(bytes, FAST_TAU_OFFSET),
            f32_at(bytes, FAST_DWELL_OFFSET),
        );
        if flags & FLAG_FAST != 0 {
            for (field, value) in [("time constant", tau_s), ("dwell", dwell_s)] {
                if !(value.is_finite() && value > 0.0 && f64::from(value) <= layout::MAX_PERIOD_S) {
                    return Err(ImageError::Fast { field, value });
                }
            }
        } else if tau_s.to_bits() != 0 || dwell_s.to_bits() != 0 {
            return Err(ImageError::Unflagged { tau_s, dwell_s });
        }
        let computed = total as usize;
        if bytes.len() < computed {
            return Err(ImageError::Short {
                len: bytes.len(),
                need: computed,
            });
        }
        Ok(Self {
            bytes: &bytes[..computed],
            shape,
            flags,
        })
    }

    /// Offset of the row index (after the grids).
    fn index_start(&self) -> usize {
        self.shape.grids_offset() + 4 * self.shape.counts.iter().sum::<usize>()
    }

    fn grid(&self, g: usize) -> LeF32<'a> {
        let counts = self.shape.counts;
        let start = self.shape.grids_offset() + 4 * counts[..g].iter().sum::<usize>();
        LeF32(&self.bytes[start..start + 4 * counts[g]])
    }

    fn table(&self) -> Packed<'a> {
        // The lengths were checked against the header (`image_len`), so
        // these ranges lie inside the image and do not overflow.
        let index = self.index_start();
        let cells = self.shape.state_cells().unwrap_or(0);
        let rows = index + 2 * cells;
        Packed {
            index: &self.bytes[index..rows],
            rows: &self.bytes[rows..rows + self.shape.row_bytes().unwrap_or(0)],
            row_count: self.shape.rows,
            goals: self.shape.counts[2],
            bits: u32::from(self.shape.bits),
        }
    }

    /// The image's shape: counts, distinct rows, bits per entry.
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// Byte offset of the row index in the image: the `u16` row of state
    /// cell `c` is at `row_index_offset() + 2 c`.
    pub fn row_index_offset(&self) -> usize {
        self.index_start()
    }

    /// The image's bytes (exactly its length).
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The image's length in bytes.
    pub fn len(&self) -> usize {
        self.bytes.len()
    }

    /// Never true: an image has at least a header.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The CRC-32 stored at its end (of all bytes before it).
    pub fn crc32(&self) -> u32 {
        u32_at(self.bytes, self.bytes.len() - 4)
    }

    /// Whether the history is a state dimension.
    pub fn directional(&self) -> bool {
        self.flags & FLAG_DIRECTIONAL != 0
    }

    /// Whether the second state dimension is temperature (otherwise the
    /// last applied voltage).
    pub fn temperature_space(&self) -> bool {
        self.flags & FLAG_TEMPERATURE != 0
    }

    /// Goal tolerance it was learned for, fraction.
    pub fn tolerance(&self) -> f32 {
        f32_at(self.bytes, 24)
    }

    /// Duration of one action, s.
    pub fn hold_s(&self) -> f32 {
        f32_at(self.bytes, 28)
    }

    /// Supply limit, V (the saturating hold of the cycle guard).
    pub fn max_voltage_v(&self) -> f32 {
        f32_at(self.bytes, 32)
    }

    /// The fast-move parameters (flag bit 2), or `None` for a policy of
    /// plain holds of [`hold_s`](Self::hold_s).
    pub fn fast(&self) -> Option<crate::pulse::Fast> {
        (self.flags & FLAG_FAST != 0).then(|| crate::pulse::Fast {
            tau_s: f64::from(f32_at(self.bytes, FAST_TAU_OFFSET)),
            dwell_s: f64::from(f32_at(self.bytes, FAST_DWELL_OFFSET)),
        })
    }

    /// The format version.
    pub fn version(&self) -> u16 {
        u16_at(self.bytes, 8)
    }

    /// The policy's model (flag bit 3, format 3), checked; `None` without
    /// one (the device then runs the table alone).
    pub fn model(&self) -> Option<Result<ModelBlock, sma_model::ParamError>> {
        (self.flags & FLAG_MODEL != 0)
            .then(|| ModelBlock::read(&self.bytes[MODEL_OFFSET..MODEL_OFFSET + MODEL_LEN]))
    }

    /// The policy's resistance-to-strain map (flag bit 4), checked; `None`
    /// without one (the device then runs on its position sensor only).
    pub fn sensing(&self) -> Option<Result<SensingBlock, SensingError>> {
        let at = self.shape.sensing_offset();
        let knots = self.shape.knots_offset();
        self.shape.sensing.then(|| {
            let mut block = SensingBlock::read(&self.bytes[at..at + SENSING_LEN])?;
            if self.shape.knots {
                block.estimator.knots =
                    Some(sensing::read_knots(&self.bytes[knots..knots + KNOTS_LEN])?);
            }
            Ok(block)
        })
    }

    /// Seed of the learning run.
    pub fn seed(&self) -> u64 {
        let b = self.bytes;
        u64::from_le_bytes([b[36], b[37], b[38], b[39], b[40], b[41], b[42], b[43]])
    }

    /// Episodes learned (saturating at `u32::MAX`).
    pub fn episodes(&self) -> u32 {
        u32_at(self.bytes, 44)
    }

    /// The values beside the grids, as [`layout::check`] sees them.
    pub fn header(&self) -> Header {
        Header {
            tolerance: f64::from(self.tolerance()),
            hold_s: f64::from(self.hold_s()),
            max_voltage_v: f64::from(self.max_voltage_v()),
        }
    }

    /// Node counts: strain, second, goal, action.
    pub fn counts(&self) -> [usize; 4] {
        self.shape.counts
    }

    /// Lowest and highest goal node, fractions.
    pub fn goal_range(&self) -> (f64, f64) {
        let g = self.grid(2);
        (g.node(0), g.node(g.count() - 1))
    }

    /// The table, for the lookup every controller runs.
    pub fn policy(&self) -> PolicyRef<'a, LeF32<'a>, Packed<'a>> {
        PolicyRef::new(
            self.grid(0),
            self.grid(1),
            self.directional(),
            self.grid(2),
            self.grid(3),
            self.table(),
        )
    }
}

#[cfg(all(test, feature = "std"))]
mod tests;

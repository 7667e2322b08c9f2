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
//! | 10 | 2 | flags: bit 0 directional, bit 1 temperature–strain space, bit 2 fast moves |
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
//! | 64 | … | strain, second, goal nodes and action voltages (`f32` each) |
//! | … | 2 per state cell | the row of each state cell (`u16`) |
//! | … | ⌈R · goals · B / 8⌉ | the rows: one action index per goal node, `B` bits each, packed LSB first; zero padding to 4 bytes |
//! | N − 4 | 4 | CRC-32 (ISO-HDLC, as zlib) of bytes `0 … N − 4` |
//!
//! A state cell's row is its greedy action for every goal node. Many state
//! cells share a row (cells the learner never visited take a visited
//! neighbour's), so each distinct row is stored once: the default policy's
//! 190,548 entries take 47 kB instead of 383 kB in format 1.

use crate::layout::{self, Header, Invalid};
use crate::lookup::{Actions, History, Nodes, PolicyRef};

/// The first eight bytes of an image.
pub const MAGIC: [u8; 8] = *b"SMAPOLY\0";
/// The format version this crate reads and writes.
pub const VERSION: u16 = 2;
/// Bytes of the fixed header.
pub const HEADER_LEN: usize = 64;
/// Flag: the history is a state dimension.
pub const FLAG_DIRECTIONAL: u16 = 1 << 0;
/// Flag: the second state dimension is temperature (°C), not the last voltage.
pub const FLAG_TEMPERATURE: u16 = 1 << 1;
/// Flag: the policy makes fast moves ([`crate::pulse`]); τ and the dwell
/// are at [`FAST_TAU_OFFSET`] and [`FAST_DWELL_OFFSET`].
pub const FLAG_FAST: u16 = 1 << 2;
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

/// Little-endian `f32` values in place, as [`Nodes`].
#[derive(Debug, Clone, Copy)]
pub struct LeF32<'a>(&'a [u8]);

impl Nodes for LeF32<'_> {
    fn count(&self) -> usize {
        self.0.len() / 4
    }
    fn node(&self, i: usize) -> f64 {
        // Saturates rather than panics: the firmware looks up in place.
        let i = i.min(self.count().saturating_sub(1));
        let Some(b) = self.0.get(4 * i..4 * i + 4) else {
            return f64::NAN;
        };
        f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn nearest(&self, x: f64) -> usize {
        // The rule of `lookup::nearest`, in `f32`: the nodes are `f32`, and
        // a Cortex-M4F compares and subtracts `f32` in hardware.
        let n = self.count();
        let x = x as f32;
        if n == 0 || x.is_nan() {
            return 0;
        }
        let at = |i: usize| self.f32(i);
        let (mut lo, mut hi) = (0, n);
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if at(mid) < x {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        if lo == 0 {
            0
        } else if lo == n {
            n - 1
        } else if x - at(lo - 1) <= at(lo) - x {
            lo - 1
        } else {
            lo
        }
    }
}

impl LeF32<'_> {
    fn f32(&self, i: usize) -> f32 {
        match self.0.get(4 * i..4 * i + 4) {
            Some(b) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            None => f32::NAN,
        }
    }
}

/// The table of an image in place, as [`Actions`]: a row index per state
/// cell and the distinct rows, `bits` per entry.
#[derive(Debug, Clone, Copy)]
pub struct Packed<'a> {
    index: &'a [u8],
    rows: &'a [u8],
    row_count: usize,
    goals: usize,
    bits: u32,
}

impl Packed<'_> {
    fn cells(&self) -> usize {
        self.index.len() / 2
    }

    fn row_of(&self, cell: usize) -> usize {
        match self.index.get(2 * cell..2 * cell + 2) {
            Some(b) => usize::from(u16::from_le_bytes([b[0], b[1]])),
            None => 0,
        }
    }

    /// Entry `i` of the packed rows (`row · goals + goal`).
    fn packed(&self, i: usize) -> u16 {
        let bit = i * self.bits as usize;
        let byte = bit / 8;
        // An entry spans at most three bytes (16 bits from any bit offset
        // 0–7); bytes past the end read as 0, so a damaged image cannot read
        // out of bounds.
        let get = |k: usize| u32::from(self.rows.get(byte + k).copied().unwrap_or(0));
        let word = get(0) | get(1) << 8 | get(2) << 16;
        let mask = (1u32 << self.bits) - 1;
        ((word >> (bit % 8)) & mask) as u16
    }
}

impl Actions for Packed<'_> {
    fn count(&self) -> usize {
        self.cells() * self.goals
    }

    fn action(&self, i: usize) -> u16 {
        if self.goals == 0 {
            return 0;
        }
        let (cell, goal) = (i / self.goals, i % self.goals);
        let row = self.row_of(cell).min(self.row_count.saturating_sub(1));
        self.packed(row * self.goals + goal)
    }

    fn check(&self, actions: usize) -> Result<(), Invalid> {
        for cell in 0..self.cells() {
            let row = self.row_of(cell);
            if row >= self.row_count {
                return Err(Invalid::Row {
                    cell,
                    row,
                    rows: self.row_count,
                });
            }
        }
        for i in 0..self.row_count * self.goals {
            let value = self.packed(i);
            if usize::from(value) >= actions {
                // The first state cell that shows this entry.
                let (row, goal) = (i / self.goals, i % self.goals);
                let cell = (0..self.cells())
                    .find(|&c| self.row_of(c) == row)
                    .unwrap_or(0);
                return Err(Invalid::Action {
                    index: cell * self.goals + goal,
                    value,
                    actions,
                });
            }
        }
        Ok(())
    }
}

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
            ImageError::Version(v) => {
                write!(f, "image format version {v}, this reader knows {VERSION}")
            }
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
                "fast-move {field} (header byte {}) is {value} s; it must be finite, positive \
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
}

impl Shape {
    /// State cells: strain × second × history nodes (`None` on overflow).
    pub fn state_cells(&self) -> Option<usize> {
        let [s, t, _, _] = self.counts;
        s.checked_mul(t)?
            .checked_mul(if self.directional { History::CELLS } else { 1 })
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
        let body = HEADER_LEN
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
        if version != VERSION {
            return Err(ImageError::Version(version));
        }
        let flags = u16_at(bytes, 10);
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
        HEADER_LEN + 4 * self.shape.counts.iter().sum::<usize>()
    }

    fn grid(&self, g: usize) -> LeF32<'a> {
        let counts = self.shape.counts;
        let start = HEADER_LEN + 4 * counts[..g].iter().sum::<usize>();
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

/// Why a policy has no image.
#[cfg(feature = "std")]
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EncodeError {
    /// A grid has more nodes than the image's 16-bit count holds.
    #[error("{} has {count} nodes; an image holds at most {}", .grid.field(), u16::MAX)]
    Count {
        /// Which grid.
        grid: layout::Grid,
        /// Its nodes.
        count: usize,
    },
    /// More distinct rows than the image's 16-bit row index names.
    #[error("the table has {0} distinct rows; an image holds at most {max}", max = u16::MAX)]
    Rows(usize),
    /// The image would be longer than its 32-bit length holds
    /// (`usize::MAX`: longer than a `usize`).
    #[error("the image would be {0} bytes; at most {max} fit", max = u32::MAX)]
    Length(usize),
    /// The table, as the image's `f32` values hold it, breaks the rules (for
    /// instance two nodes that differ in `f64` but not in `f32`).
    #[error("as an image: {0}")]
    Layout(Invalid),
    /// `metadata.fast` does not hold as the image's `f32` values (not
    /// finite and positive, or 0 when rounded to `f32`).
    #[error("as an image: {0}")]
    Fast(ImageError),
}

/// The image of a policy (`std`), checked as a device would check it: a
/// policy whose counts do not fit the header, or whose grids in `f32` break
/// the rules, is refused rather than written wrong. Each distinct row (a
/// state cell's actions over the goal nodes) is stored once, with the
/// fewest bits per entry that name every action.
#[cfg(feature = "std")]
pub fn encode(policy: &crate::policy::Policy) -> Result<Vec<u8>, EncodeError> {
    let grids = [
        &policy.strain_nodes,
        &policy.second_nodes,
        &policy.goal_nodes,
        &policy.action_voltages_v,
    ];
    let mut counts = [0u16; 4];
    for ((grid, nodes), count) in layout::Grid::ALL.into_iter().zip(grids).zip(&mut counts) {
        *count = u16::try_from(nodes.len()).map_err(|_| EncodeError::Count {
            grid,
            count: nodes.len(),
        })?;
    }
    let goals = policy.goal_nodes.len();
    let cells = policy.as_ref().state_cells();
    let need = cells * goals;
    if policy.table.len() != need || goals == 0 {
        return Err(EncodeError::Layout(Invalid::Entries {
            found: policy.table.len(),
            need,
        }));
    }
    // Distinct rows, in order of first use.
    let mut seen: std::collections::HashMap<&[u16], u16> = std::collections::HashMap::new();
    let mut rows: Vec<&[u16]> = Vec::new();
    let mut index = Vec::with_capacity(cells);
    for row in policy.table.chunks_exact(goals) {
        let next = rows.len();
        let id = match seen.get(row) {
            Some(&id) => id,
            None => {
                // The header counts rows in a `u16`.
                let id = u16::try_from(next)
                    .ok()
                    .filter(|&id| id < u16::MAX)
                    .ok_or(EncodeError::Rows(next + 1))?;
                seen.insert(row, id);
                rows.push(row);
                id
            }
        };
        index.push(id);
    }
    let actions = policy.action_voltages_v.len();
    if let Some((index, &value)) = policy
        .table
        .iter()
        .enumerate()
        .find(|&(_, &a)| usize::from(a) >= actions)
    {
        return Err(EncodeError::Layout(Invalid::Action {
            index,
            value,
            actions,
        }));
    }
    let bits = bits_for(actions);
    let shape = Shape {
        counts: counts.map(usize::from),
        directional: policy.directional,
        rows: rows.len(),
        bits,
    };
    let total = shape.image_len().ok_or(EncodeError::Length(usize::MAX))?;
    let total_u32 = u32::try_from(total).map_err(|_| EncodeError::Length(total))?;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    let mut flags = 0;
    if policy.directional {
        flags |= FLAG_DIRECTIONAL;
    }
    if policy.space == crate::Space::TemperatureStrain {
        flags |= FLAG_TEMPERATURE;
    }
    if policy.metadata.fast.is_some() {
        flags |= FLAG_FAST;
    }
    out.extend_from_slice(&flags.to_le_bytes());
    out.extend_from_slice(&total_u32.to_le_bytes());
    for c in counts {
        out.extend_from_slice(&c.to_le_bytes());
    }
    let m = &policy.metadata;
    out.extend_from_slice(&((m.tolerance_pct / 100.0) as f32).to_le_bytes());
    out.extend_from_slice(&(m.hold_s as f32).to_le_bytes());
    out.extend_from_slice(&(m.model.supply.max_voltage_v as f32).to_le_bytes());
    out.extend_from_slice(&m.seed.to_le_bytes());
    let episodes = u32::try_from(m.episodes).unwrap_or(u32::MAX);
    out.extend_from_slice(&episodes.to_le_bytes());
    out.extend_from_slice(&(rows.len() as u16).to_le_bytes());
    out.push(bits);
    out.resize(FAST_TAU_OFFSET, 0);
    if let Some(fast) = &m.fast {
        out.extend_from_slice(&(fast.tau_s as f32).to_le_bytes());
        out.extend_from_slice(&(fast.dwell_s as f32).to_le_bytes());
    }
    out.resize(HEADER_LEN, 0);
    for grid in grids {
        for &x in grid.iter() {
            out.extend_from_slice(&(x as f32).to_le_bytes());
        }
    }
    for id in index {
        out.extend_from_slice(&id.to_le_bytes());
    }
    // The rows as one LSB-first bit stream.
    let mut packed = vec![0u8; shape.row_bytes().unwrap_or(0)];
    let mut bit = 0usize;
    for &a in rows.iter().flat_map(|r| r.iter()) {
        for k in 0..usize::from(bits) {
            if a >> k & 1 == 1 {
                packed[(bit + k) / 8] |= 1 << ((bit + k) % 8);
            }
        }
        bit += usize::from(bits);
    }
    out.extend_from_slice(&packed);
    out.resize(total - 4, 0);
    let crc = crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    // The device's own check, on the bytes as written.
    match Image::parse(&out) {
        Ok(_) => Ok(out),
        Err(ImageError::Layout(e)) => Err(EncodeError::Layout(e)),
        Err(e @ ImageError::Fast { .. }) => Err(EncodeError::Fast(e)),
        Err(e) => unreachable!("encode wrote an image its parser refuses: {e}"),
    }
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;
    use crate::lookup::PolicyInput;

    fn tiny() -> crate::policy::Policy {
        let text = include_str!("../tests/data/tiny-policy.json");
        serde_json::from_str(text).expect("test policy parses")
    }

    #[test]
    fn an_image_gives_the_same_actions_as_its_policy() {
        let p = tiny();
        let bytes = encode(&p).expect("encodes");
        let image = Image::parse(&bytes).expect("valid image");
        assert_eq!(image.len(), bytes.len());
        let (a, b) = (p.as_ref(), image.policy());
        let mut rng = sma_model::Rng::new(5);
        for _ in 0..2000 {
            let input = PolicyInput {
                strain: rng.range(-0.005, 0.045),
                second: rng.range(-0.5, 3.5),
                heating: rng.below(2) == 1,
                major: rng.below(2) == 1,
                goal: rng.range(0.0, 0.04),
            };
            assert_eq!(a.action(&input), b.action(&input), "{input:?}");
        }
    }

    /// The example of `docs/policy-format.md`, byte for byte.
    #[test]
    fn the_documented_header() {
        let bytes = encode(&tiny()).expect("encodes");
        let mut header = Vec::new();
        for line in [
            "534d 4150 4f4c 5900 0200 0100 6804 0000",
            "0800 0900 0500 2600 0ad7 233c 0000 7041",
            "3333 3340 0100 0000 0000 0000 204e 0000",
            "4100 0600 0000 0000 0000 0000 0000 0000",
        ] {
            for word in line.split(' ') {
                header.push(u8::from_str_radix(&word[..2], 16).expect("hex"));
                header.push(u8::from_str_radix(&word[2..], 16).expect("hex"));
            }
        }
        assert_eq!(&bytes[..64], &header[..]);
        assert_eq!(bytes.len(), 1128);
        assert_eq!(&bytes[bytes.len() - 4..], &[0x89, 0x82, 0x99, 0xdb]);
    }

    #[test]
    fn image_len_is_checked() {
        let len = |s, t, g, a, directional, rows, bits| {
            Shape {
                counts: [s, t, g, a],
                directional,
                rows,
                bits,
            }
            .image_len()
        };
        // The tiny policy's counts, as in the documented header.
        assert_eq!(len(8, 9, 5, 38, true, 65, 6), Some(1128));
        // Header, four nodes, one row index, one byte of row, padding, CRC.
        assert_eq!(len(1, 1, 1, 1, false, 1, 1), Some(HEADER_LEN + 16 + 4 + 4));
        // A product or a sum past `usize::MAX` is `None`, never a wrapped
        // length a forged header could match.
        assert_eq!(len(usize::MAX, 2, 1, 1, false, 1, 1), None);
        assert_eq!(len(1 << 40, 1 << 40, 1, 1, false, 1, 1), None);
        assert_eq!(len(usize::MAX / 4, 1, 1, 1, false, 1, 1), None);
        assert_eq!(len(usize::MAX / 2, 1, 1, 1, true, 1, 1), None);
        assert_eq!(len(1, 1, usize::MAX / 8, 1, false, 16, 16), None);
        // The largest header counts: `Some` on 64 bits, `None` on 32;
        // either way `parse` refuses the header without reading past the
        // bytes.
        let big = len(65_535, 65_535, 65_535, 65_535, true, 65_535, 16);
        assert_eq!(big.is_some(), usize::BITS >= 64);
        let mut forged = encode(&tiny()).expect("encodes");
        for o in [16, 18, 20, 22, 48] {
            forged[o..o + 2].copy_from_slice(&u16::MAX.to_le_bytes());
        }
        forged[50] = 16;
        let header = u32::from_le_bytes([forged[12], forged[13], forged[14], forged[15]]);
        assert!(matches!(
            Image::parse(&forged),
            Err(ImageError::Length { header: h, computed: u32::MAX }) if h == header
        ));
    }

    #[test]
    fn every_damage_is_refused() {
        let bytes = encode(&tiny()).expect("encodes");
        // A flipped bit anywhere is caught.
        for i in (0..bytes.len()).step_by(7) {
            let mut b = bytes.clone();
            b[i] ^= 0x04;
            assert!(Image::parse(&b).is_err(), "flip at byte {i}");
        }
        // Truncation, erased flash, trailing bytes.
        assert!(matches!(
            Image::parse(&bytes[..bytes.len() - 1]),
            Err(ImageError::Short { .. })
        ));
        assert_eq!(Image::parse(&[0xff; 256]).unwrap_err(), ImageError::Magic);
        let mut slot = bytes.clone();
        slot.resize(bytes.len() + 100, 0xff);
        assert_eq!(Image::parse(&slot).expect("prefix").len(), bytes.len());
        // Padding to a flash write unit, with either fill.
        slot.truncate(bytes.len());
        slot.resize(bytes.len() + 28, 0);
        assert_eq!(Image::parse(&slot).expect("prefix").len(), bytes.len());
        // An out-of-range action with a fixed-up CRC is still refused.
        let mut b = bytes.clone();
        let n = b.len();
        let counts = Image::parse(&bytes).expect("valid").counts();
        let first = HEADER_LEN + 4 * counts.iter().sum::<usize>();
        b[first] = 0xff;
        b[first + 1] = 0xff;
        let crc = crc32(&b[..n - 4]);
        b[n - 4..].copy_from_slice(&crc.to_le_bytes());
        assert!(Image::parse(&b).is_err());
    }

    proptest::proptest! {
        /// The `f32` search of a flashed grid picks the node the `f64`
        /// search picks over the same `f32` nodes, up to a tie that `f32`
        /// rounding decides the other way.
        #[test]
        fn the_f32_search_is_the_f64_search(
            mut nodes in proptest::collection::vec(-1.0e3f32..1.0e3, 1..80),
            x in proptest::prop_oneof![-2.0e3f64..2.0e3, proptest::strategy::Just(f64::NAN)],
        ) {
            nodes.sort_by(f32::total_cmp);
            nodes.dedup();
            let bytes: Vec<u8> = nodes.iter().flat_map(|v| v.to_le_bytes()).collect();
            let wide: Vec<f64> = nodes.iter().map(|&v| f64::from(v)).collect();
            let fast = LeF32(&bytes).nearest(x);
            let exact = crate::lookup::nearest(&wide, f64::from(x as f32));
            if fast != exact {
                let x = f64::from(x as f32);
                let (a, b) = ((wide[fast] - x).abs(), (wide[exact] - x).abs());
                proptest::prop_assert!((a - b).abs() <= 1e-6 * x.abs().max(1.0), "{fast} vs {exact} at {x}");
            }
        }
    }
}

//! The grids and the table of an image, read in place: [`LeF32`] (its
//! `f32` nodes, as [`Nodes`]) and [`Packed`] (its rows, as [`Actions`]).

use crate::layout::Invalid;
use crate::lookup::{Actions, Nodes};

/// Little-endian `f32` values in place, as [`Nodes`].
#[derive(Debug, Clone, Copy)]
pub struct LeF32<'a>(pub(super) &'a [u8]);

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
    pub(super) index: &'a [u8],
    pub(super) rows: &'a [u8],
    pub(super) row_count: usize,
    pub(super) goals: usize,
    pub(super) bits: u32,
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

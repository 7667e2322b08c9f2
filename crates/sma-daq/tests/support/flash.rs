//! A NOR flash for tests, generic over its geometry, that holds the store to
//! what real parts demand and can lose power after any byte.
//!
//! - Writes must be aligned to `WRITE` bytes, erases to `ERASE` bytes.
//! - A write unit is programmed **at most once** between erases, as on
//!   parts with ECC (and as sequential-storage's mock flash checks): a second
//!   write is refused even if it would only clear bits.
//! - A **power cut** after a budget of bytes (erased or programmed, in the
//!   order the store asks for them): the bytes before the cut landed, none
//!   after. [`WriteCut::Indeterminate`] also leaves the unit being programmed
//!   at the cut with random bits of the new value cleared;
//!   [`EraseCut::Scattered`] leaves the sector being erased at the cut with
//!   a random subset of its bytes erased, [`EraseCut::Descending`] with its
//!   top erased (otherwise, [`EraseCut::Ordered`], the bytes below the cut
//!   are). Sectors of a multi-sector erase go in ascending order. A sector whose erase was cut counts as programmed throughout: it
//!   must be erased again before any write.
//!
//! Misuse (a second write, misalignment, out of bounds) is refused and
//! recorded in [`TestFlash::violations`], so a test tells a store bug from a
//! power cut.

use embedded_storage::nor_flash::{
    ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash,
};
use sma_daq::store::MappedFlash;

/// What a cut write leaves in the unit being programmed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteCut {
    /// The bytes before the cut landed, the later ones did not.
    Clean,
    /// The whole unit being programmed holds random bits between its old
    /// and its new value.
    Indeterminate,
}

/// What a cut erase leaves in the sector being erased.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EraseCut {
    /// The bytes below the cut are erased, those above are old.
    Ordered,
    /// A random subset of the sector's bytes is erased, the others are old.
    Scattered,
    /// The bytes above the cut are erased, those below old: the end of the
    /// sector (where a slot's markers are) goes before its start (where the
    /// image is), the pattern that most tempts a store to take an
    /// uncommitted image for a probe-programmed one.
    Descending,
}

/// One operation the store asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op {
    /// `erase(from, to)`.
    Erase {
        /// Start offset.
        from: u32,
        /// End offset.
        to: u32,
    },
    /// `write(offset, len bytes)`.
    Write {
        /// Start offset.
        offset: u32,
        /// Bytes.
        len: usize,
    },
}

impl Op {
    /// Bytes of the budget the operation takes when it completes.
    pub fn cost(&self) -> u64 {
        match *self {
            Op::Erase { from, to } => u64::from(to - from),
            Op::Write { len, .. } => len as u64,
        }
    }
}

/// Why [`TestFlash`] refused an operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Not aligned to the write or erase unit.
    NotAligned,
    /// Outside the flash.
    OutOfBounds,
    /// A write unit programmed a second time since its erase.
    Twice {
        /// Offset of the unit.
        unit: u32,
    },
    /// The power went during the operation, or had already gone.
    PowerCut,
}

impl NorFlashError for Refusal {
    fn kind(&self) -> NorFlashErrorKind {
        match self {
            Refusal::NotAligned => NorFlashErrorKind::NotAligned,
            Refusal::OutOfBounds => NorFlashErrorKind::OutOfBounds,
            Refusal::Twice { .. } | Refusal::PowerCut => NorFlashErrorKind::Other,
        }
    }
}

/// NOR flash over RAM with `WRITE`-byte write units and `ERASE`-byte erase
/// units.
#[derive(Debug, Clone)]
pub struct TestFlash<const WRITE: usize, const ERASE: usize> {
    mem: Vec<u8>,
    /// Per write unit: programmed since its last erase.
    programmed: Vec<bool>,
    /// Per write unit: programs since [`reset_counts`](Self::reset_counts).
    writes: Vec<u32>,
    /// Bytes left before the power goes; `None`: no cut planned.
    budget: Option<u64>,
    off: bool,
    write_cut: WriteCut,
    erase_cut: EraseCut,
    rng: u64,
    log: Vec<Op>,
    violations: Vec<Refusal>,
}

impl<const WRITE: usize, const ERASE: usize> TestFlash<WRITE, ERASE> {
    /// `len` bytes (a multiple of `ERASE`), erased.
    pub fn new(len: usize) -> Self {
        assert!(len.is_multiple_of(ERASE) && ERASE.is_multiple_of(WRITE) && WRITE <= 64);
        Self {
            mem: vec![0xff; len],
            programmed: vec![false; len / WRITE],
            writes: vec![0; len / WRITE],
            budget: None,
            off: false,
            write_cut: WriteCut::Clean,
            erase_cut: EraseCut::Ordered,
            rng: 0x9e37_79b9_7f4a_7c15,
            log: Vec::new(),
            violations: Vec::new(),
        }
    }

    /// Puts `bytes` at `offset` as a debug probe would (the units they
    /// touch count as programmed).
    pub fn load(&mut self, offset: usize, bytes: &[u8]) {
        self.mem[offset..offset + bytes.len()].copy_from_slice(bytes);
        for u in offset / WRITE..(offset + bytes.len()).div_ceil(WRITE) {
            self.programmed[u] = true;
        }
    }

    /// The power goes after `budget` more bytes of erase or programming;
    /// what the cut leaves follows `write` and `erase`, random parts from
    /// `seed`.
    pub fn cut_after(&mut self, budget: u64, write: WriteCut, erase: EraseCut, seed: u64) {
        self.budget = Some(budget);
        self.write_cut = write;
        self.erase_cut = erase;
        self.rng = seed | 1;
    }

    /// Power back on, no cut planned (the contents stay as the cut left
    /// them).
    pub fn power_on(&mut self) {
        self.off = false;
        self.budget = None;
    }

    /// Whether the power went.
    pub fn is_off(&self) -> bool {
        self.off
    }

    /// Operations since the last call, in order.
    pub fn take_log(&mut self) -> Vec<Op> {
        core::mem::take(&mut self.log)
    }

    /// Refused misuse so far (not power cuts).
    pub fn violations(&self) -> &[Refusal] {
        &self.violations
    }

    /// Programs of the write unit at `offset` since the last
    /// [`reset_counts`](Self::reset_counts).
    pub fn writes_at(&self, offset: usize) -> u32 {
        self.writes[offset / WRITE]
    }

    /// Largest program count of any write unit.
    pub fn max_writes(&self) -> u32 {
        self.writes.iter().copied().max().unwrap_or(0)
    }

    /// Starts counting programs afresh.
    pub fn reset_counts(&mut self) {
        self.writes.fill(0);
    }

    fn random(&mut self) -> u64 {
        // xorshift64*
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        self.rng.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// Takes up to `cost` bytes of the budget: how many it gets.
    fn spend(&mut self, cost: usize) -> usize {
        match &mut self.budget {
            None => cost,
            Some(left) => {
                let n = (*left).min(cost as u64);
                *left -= n;
                n as usize
            }
        }
    }

    fn refuse(&mut self, why: Refusal) -> Result<(), Refusal> {
        self.violations.push(why);
        Err(why)
    }

    fn range(&self, offset: u32, len: usize, align: usize) -> Result<usize, Refusal> {
        let start = offset as usize;
        if !start.is_multiple_of(align) || !len.is_multiple_of(align) {
            return Err(Refusal::NotAligned);
        }
        match start.checked_add(len) {
            Some(end) if end <= self.mem.len() => Ok(start),
            _ => Err(Refusal::OutOfBounds),
        }
    }
}

impl<const WRITE: usize, const ERASE: usize> ErrorType for TestFlash<WRITE, ERASE> {
    type Error = Refusal;
}

impl<const WRITE: usize, const ERASE: usize> ReadNorFlash for TestFlash<WRITE, ERASE> {
    const READ_SIZE: usize = 1;

    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), Refusal> {
        let start = self.range(offset, bytes.len(), 1)?;
        bytes.copy_from_slice(&self.mem[start..start + bytes.len()]);
        Ok(())
    }

    fn capacity(&self) -> usize {
        self.mem.len()
    }
}

impl<const WRITE: usize, const ERASE: usize> NorFlash for TestFlash<WRITE, ERASE> {
    const WRITE_SIZE: usize = WRITE;
    const ERASE_SIZE: usize = ERASE;

    fn erase(&mut self, from: u32, to: u32) -> Result<(), Refusal> {
        if self.off {
            return Err(Refusal::PowerCut);
        }
        self.log.push(Op::Erase { from, to });
        if to < from {
            return self.refuse(Refusal::OutOfBounds);
        }
        let start = match self.range(from, (to - from) as usize, ERASE) {
            Ok(start) => start,
            Err(why) => return self.refuse(why),
        };
        let len = (to - from) as usize;
        let done = self.spend(len);
        // Whole sectors before the cut.
        let whole = done - done % ERASE;
        self.mem[start..start + whole].fill(0xff);
        self.programmed[start / WRITE..(start + whole) / WRITE].fill(false);
        if done == len {
            return Ok(());
        }
        // The sector being erased at the cut: partly erased, and to be
        // erased again before any write.
        let sector = start + whole;
        let part = done % ERASE;
        match self.erase_cut {
            EraseCut::Ordered => self.mem[sector..sector + part].fill(0xff),
            EraseCut::Descending => self.mem[sector + ERASE - part..sector + ERASE].fill(0xff),
            EraseCut::Scattered => {
                for i in sector..sector + ERASE {
                    if self.random() % (ERASE as u64) < part as u64 {
                        self.mem[i] = 0xff;
                    }
                }
            }
        }
        self.programmed[sector / WRITE..(sector + ERASE) / WRITE].fill(true);
        self.off = true;
        Err(Refusal::PowerCut)
    }

    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), Refusal> {
        if self.off {
            return Err(Refusal::PowerCut);
        }
        self.log.push(Op::Write {
            offset,
            len: bytes.len(),
        });
        let start = match self.range(offset, bytes.len(), WRITE) {
            Ok(start) => start,
            Err(why) => return self.refuse(why),
        };
        let units = start / WRITE..(start + bytes.len()) / WRITE;
        if let Some(u) = units.clone().find(|&u| self.programmed[u]) {
            return self.refuse(Refusal::Twice {
                unit: (u * WRITE) as u32,
            });
        }
        let done = self.spend(bytes.len());
        let cut_unit = (start + done) / WRITE * WRITE;
        let mut before = [0xffu8; 64];
        if done < bytes.len() {
            before[..WRITE].copy_from_slice(&self.mem[cut_unit..cut_unit + WRITE]);
        }
        // NOR programming only clears bits.
        for (m, &b) in self.mem[start..start + done].iter_mut().zip(bytes) {
            *m &= b;
        }
        // Every unit begun is programmed (once), the cut one too.
        let begun = if done == bytes.len() {
            units.end
        } else {
            (start + done) / WRITE + 1
        };
        for u in units.start..begun {
            self.programmed[u] = true;
            self.writes[u] += 1;
        }
        if done == bytes.len() {
            return Ok(());
        }
        if self.write_cut == WriteCut::Indeterminate {
            for i in 0..WRITE {
                let new = bytes[cut_unit - start + i];
                let keep = self.random() as u8;
                // Each bit to be cleared was, or was not.
                self.mem[cut_unit + i] = before[i] & (new | keep);
            }
        }
        self.off = true;
        Err(Refusal::PowerCut)
    }
}

impl<const WRITE: usize, const ERASE: usize> MappedFlash for TestFlash<WRITE, ERASE> {
    fn mapped(&self) -> &[u8] {
        &self.mem
    }
}

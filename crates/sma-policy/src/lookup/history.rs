//! What a controller remembers between actions: the wire's recent
//! [`History`] and the [`CycleGuard`] that breaks a cycle with a
//! saturating hold.

use super::{Actions, Nodes, PolicyInput, PolicyRef};

/// What a controller remembers of the wire's recent history, from the
/// voltages it applied: the state dimensions that make the hysteretic wire
/// close to Markovian.
///
/// - **heating**: whether the last change of voltage was upward (for a held
///   voltage the temperature settles monotonically, so this is the direction
///   of the last temperature move);
/// - **major**: whether there was no reversal since the last saturating hold
///   (0 V, or the supply limit). Saturation wipes out the hysteresis memory, so
///   such a wire is on a major branch and its response is known exactly from
///   strain alone; after a reversal inside the loop it is on a minor branch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct History {
    /// The last move heated the wire.
    pub heating: bool,
    /// The wire is on a major branch.
    pub major: bool,
    saturated: bool,
    last_v: f64,
}

impl History {
    /// Number of history cells.
    pub const CELLS: usize = 4;

    /// Cell index of a (heating, major) pair: `heating + 2 major`.
    pub const fn cell_of(heating: bool, major: bool) -> usize {
        heating as usize + 2 * major as usize
    }

    /// After an initial state reached by heating from full martensite
    /// (`heating`) or cooling from full austenite, held at `voltage_v`.
    pub fn after_reach(heating: bool, voltage_v: f64) -> Self {
        Self {
            heating,
            major: true,
            saturated: false,
            last_v: voltage_v,
        }
    }

    /// Notes a hold of `voltage_v` (`v_max`: the supply limit).
    pub fn after_hold(&mut self, voltage_v: f64, v_max: f64) {
        let last = self.last_v;
        let heating = if voltage_v > last {
            true
        } else if voltage_v < last {
            false
        } else {
            self.heating
        };
        let saturating = voltage_v <= 0.0 || voltage_v >= v_max;
        if saturating {
            self.major = true;
        } else if heating != self.heating && !self.saturated {
            self.major = false;
        }
        self.heating = heating;
        self.saturated = saturating;
        self.last_v = voltage_v;
    }

    /// This history's cell.
    pub fn cell(&self) -> usize {
        Self::cell_of(self.heating, self.major)
    }

    /// The last voltage held, V.
    pub fn last_voltage_v(&self) -> f64 {
        self.last_v
    }
}

/// Breaks cycles of a table policy.
///
/// A rate-independent wire under a deterministic table can cycle: holding
/// the same voltage again does not move it, and going back to an earlier
/// voltage closes a minor loop onto the same state (return-point memory).
/// Any cycle comes back to a state cell it has already visited while
/// approaching the goal. When that happens the guard answers with a
/// saturating hold (the supply limit, or 0 V right after it), which wipes the
/// hysteresis memory and puts the wire on a major branch, where the table is
/// exact; then the approach starts afresh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleGuard {
    seen: [usize; Self::CAPACITY],
    len: usize,
}

impl Default for CycleGuard {
    fn default() -> Self {
        Self::new()
    }
}

impl CycleGuard {
    /// State cells remembered per approach (the oldest are dropped beyond).
    pub const CAPACITY: usize = 32;

    /// An empty guard.
    pub const fn new() -> Self {
        Self {
            seen: [0; Self::CAPACITY],
            len: 0,
        }
    }

    /// Starts a new approach (a new goal, or after a saturating hold).
    pub fn reset(&mut self) {
        self.len = 0;
    }

    /// Records `cell`; returns whether it was already visited in this approach.
    pub fn revisit(&mut self, cell: usize) -> bool {
        if self.seen[..self.len].contains(&cell) {
            return true;
        }
        if self.len == Self::CAPACITY {
            self.seen.copy_within(1.., 0);
            self.len -= 1;
        }
        self.seen[self.len] = cell;
        self.len += 1;
        false
    }

    /// The next voltage: the table's answer for `input`, or a saturating hold
    /// if the approach came back to a state cell it visited before.
    pub fn voltage<G: Nodes, T: Actions>(
        &mut self,
        policy: &PolicyRef<'_, G, T>,
        input: &PolicyInput,
        history: &History,
        v_max: f64,
    ) -> f64 {
        if self.revisit(policy.state_cell(input)) {
            self.reset();
            if history.last_voltage_v() >= v_max {
                0.0
            } else {
                v_max
            }
        } else {
            policy.lookup(input)
        }
    }
}

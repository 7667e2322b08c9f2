//! Policy lookup by 1-nearest-neighbour over the table's grids. `no_std`,
//! no allocator: this is the code the firmware runs.

/// Index of the node nearest to `x` in `nodes` (sorted ascending, not
/// empty); ties go to the lower node, NaN to node 0.
pub fn nearest(nodes: &[f64], x: f64) -> usize {
    let n = nodes.len();
    debug_assert!(n > 0);
    if x.is_nan() {
        return 0;
    }
    let i = nodes.partition_point(|&v| v < x);
    if i == 0 {
        0
    } else if i == n {
        n - 1
    } else if x - nodes[i - 1] <= nodes[i] - x {
        i - 1
    } else {
        i
    }
}

/// The `k` nodes nearest to `x` (at most `nodes.len()`), written to `out`,
/// nearest first; returns how many were written.
pub fn k_nearest(nodes: &[f64], x: f64, out: &mut [usize]) -> usize {
    let k = out.len().min(nodes.len());
    if k == 0 {
        return 0;
    }
    let first = nearest(nodes, x);
    out[0] = first;
    let (mut lo, mut hi) = (first, first);
    for slot in out.iter_mut().take(k).skip(1) {
        let left = lo.checked_sub(1);
        let right = (hi + 1 < nodes.len()).then_some(hi + 1);
        let take_left = match (left, right) {
            (Some(l), Some(r)) => x - nodes[l] <= nodes[r] - x,
            (Some(_), None) => true,
            _ => false,
        };
        if take_left {
            lo -= 1;
            *slot = lo;
        } else {
            hi += 1;
            *slot = hi;
        }
    }
    k
}

/// What the controller knows when it picks an action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyInput {
    /// Measured strain, fraction.
    pub strain: f64,
    /// The second state dimension: measured temperature, °C
    /// (temperature–strain space), or the last applied voltage, V
    /// (voltage–strain space).
    pub second: f64,
    /// Whether the last move heated the wire ([`History::heating`]).
    pub heating: bool,
    /// Whether the wire is on a major branch ([`History::major`]).
    pub major: bool,
    /// Goal strain, fraction.
    pub goal: f64,
}

/// A borrowed policy table: for each state cell and goal cell, the index of
/// the greedy action.
///
/// State cells are the product of the strain grid, the second grid and (if
/// `directional`) the four history cells of [`History::cell`]; the table is
/// row-major in `(strain, second, history, goal)`.
#[derive(Debug, Clone, Copy)]
pub struct PolicyRef<'a> {
    /// Strain grid, fractions, ascending.
    pub strain_nodes: &'a [f64],
    /// Second grid (°C or V), ascending.
    pub second_nodes: &'a [f64],
    /// Whether the history ([`History`]) is a state dimension.
    pub directional: bool,
    /// Goal grid, fractions, ascending.
    pub goal_nodes: &'a [f64],
    /// Voltage of each action, V.
    pub action_voltages_v: &'a [f64],
    /// Greedy action index per (state cell, goal cell).
    pub table: &'a [u16],
}

impl PolicyRef<'_> {
    /// Number of history cells (1 or 4).
    pub fn direction_cells(&self) -> usize {
        if self.directional { History::CELLS } else { 1 }
    }

    /// Number of state cells.
    pub fn state_cells(&self) -> usize {
        self.strain_nodes.len() * self.second_nodes.len() * self.direction_cells()
    }

    /// Whether the table has the size its grids call for and every action
    /// index is in range.
    pub fn is_consistent(&self) -> bool {
        !self.strain_nodes.is_empty()
            && !self.second_nodes.is_empty()
            && !self.goal_nodes.is_empty()
            && !self.action_voltages_v.is_empty()
            && self.table.len() == self.state_cells() * self.goal_nodes.len()
            && self
                .table
                .iter()
                .all(|&a| usize::from(a) < self.action_voltages_v.len())
    }

    /// State cell of an input.
    pub fn state_cell(&self, input: &PolicyInput) -> usize {
        let s = nearest(self.strain_nodes, input.strain);
        let t = nearest(self.second_nodes, input.second);
        let d = if self.directional {
            History::cell_of(input.heating, input.major)
        } else {
            0
        };
        (s * self.second_nodes.len() + t) * self.direction_cells() + d
    }

    /// Goal cell of a goal strain.
    pub fn goal_cell(&self, goal: f64) -> usize {
        nearest(self.goal_nodes, goal)
    }

    /// The greedy action index for `input`.
    pub fn action(&self, input: &PolicyInput) -> usize {
        let cell = self.state_cell(input) * self.goal_nodes.len() + self.goal_cell(input.goal);
        usize::from(self.table[cell])
    }

    /// The voltage to apply for `input`.
    pub fn lookup(&self, input: &PolicyInput) -> f64 {
        self.action_voltages_v[self.action(input)]
    }
}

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
    pub fn voltage(
        &mut self,
        policy: &PolicyRef<'_>,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_picks_the_closest_node() {
        let g = [0.0, 1.0, 2.0, 4.0];
        assert_eq!(nearest(&g, -3.0), 0);
        assert_eq!(nearest(&g, 0.49), 0);
        assert_eq!(nearest(&g, 0.5), 0);
        assert_eq!(nearest(&g, 0.51), 1);
        assert_eq!(nearest(&g, 2.9), 2);
        assert_eq!(nearest(&g, 3.1), 3);
        assert_eq!(nearest(&g, 99.0), 3);
        assert_eq!(nearest(&g, f64::NAN), 0);
        let mut out = [0; 3];
        assert_eq!(k_nearest(&g, 1.9, &mut out), 3);
        assert_eq!(out, [2, 1, 0]);
        assert_eq!(k_nearest(&g, 3.9, &mut out), 3);
        assert_eq!(out, [3, 2, 1]);
    }

    #[test]
    fn lookup_walks_the_table() {
        let strain = [0.0, 0.01, 0.02];
        let second = [20.0, 100.0];
        let goals = [0.005, 0.015];
        let volts = [0.0, 1.0, 2.0];
        // 3 strain × 2 second × 4 history × 2 goals = 48 entries;
        // action = goal cell + heating
        let table: Vec<u16> = (0..48).map(|i| ((i % 2) + (i / 2) % 2) as u16).collect();
        let p = PolicyRef {
            strain_nodes: &strain,
            second_nodes: &second,
            directional: true,
            goal_nodes: &goals,
            action_voltages_v: &volts,
            table: &table,
        };
        assert!(p.is_consistent());
        assert_eq!(p.state_cells(), 24);
        let input = PolicyInput {
            strain: 0.011,
            second: 90.0,
            heating: true,
            major: false,
            goal: 0.014,
        };
        assert_eq!(p.action(&input), 2);
        assert_eq!(
            p.lookup(&PolicyInput {
                heating: false,
                goal: 0.0,
                ..input
            }),
            0.0
        );
    }

    #[test]
    fn history_tracks_reversals_and_saturation() {
        let v_max = 2.8;
        let mut h = History::after_reach(true, 1.9);
        assert!(h.major && h.heating);
        h.after_hold(2.0, v_max); // continues heating: still on the major branch
        assert!(h.major && h.heating);
        h.after_hold(1.5, v_max); // reversal inside the loop
        assert!(!h.major && !h.heating);
        h.after_hold(v_max, v_max); // saturate
        assert!(h.major && h.heating);
        h.after_hold(1.0, v_max); // reversal from saturation: the major cooling branch
        assert!(h.major && !h.heating);
        assert_eq!(h.last_voltage_v(), 1.0);
    }

    #[test]
    fn the_guard_saturates_on_a_revisit() {
        let mut g = CycleGuard::new();
        assert!(!g.revisit(3));
        assert!(!g.revisit(5));
        assert!(g.revisit(3));
        g.reset();
        assert!(!g.revisit(3));
        for c in 10..10 + CycleGuard::CAPACITY {
            g.revisit(c);
        }
        assert!(!g.revisit(3), "the oldest cells are forgotten");
    }
}

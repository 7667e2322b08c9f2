//! Policy lookup by 1-nearest-neighbour over the table's grids. `no_std`,
//! no allocator: this is the code the firmware runs.

/// A sorted grid of nodes, however it is stored: a slice of `f64` on the
/// host, little-endian `f32` bytes in a flashed table
/// ([`image`](crate::image)). The lookup below is written once against it.
pub trait Nodes {
    /// Number of nodes.
    fn count(&self) -> usize;
    /// Node `i` (`i < count()`).
    fn node(&self, i: usize) -> f64;
}

impl Nodes for &[f64] {
    fn count(&self) -> usize {
        self.len()
    }
    fn node(&self, i: usize) -> f64 {
        self[i]
    }
}

/// The greedy-action table, however it is stored.
pub trait Actions {
    /// Number of entries.
    fn count(&self) -> usize;
    /// Entry `i` (`i < count()`).
    fn action(&self, i: usize) -> u16;
}

impl Actions for &[u16] {
    fn count(&self) -> usize {
        self.len()
    }
    fn action(&self, i: usize) -> u16 {
        self[i]
    }
}

/// Index of the node nearest to `x` in `nodes` (sorted ascending, not
/// empty); ties go to the lower node, NaN to node 0.
pub fn nearest(nodes: &[f64], x: f64) -> usize {
    nearest_in(&nodes, x)
}

/// [`nearest`] over any [`Nodes`].
pub fn nearest_in<G: Nodes + ?Sized>(nodes: &G, x: f64) -> usize {
    let n = nodes.count();
    debug_assert!(n > 0);
    if x.is_nan() || n == 0 {
        return 0;
    }
    // First index whose node is >= x.
    let (mut lo, mut hi) = (0, n);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if nodes.node(mid) < x {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    let i = lo;
    if i == 0 {
        0
    } else if i == n {
        n - 1
    } else if x - nodes.node(i - 1) <= nodes.node(i) - x {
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
///
/// The grids and the table are generic over their storage ([`Nodes`],
/// [`Actions`]): slices by default, or the bytes of a binary table image in
/// flash ([`image::Image`](crate::image::Image)), so that host and firmware
/// run this same lookup.
#[derive(Debug, Clone, Copy)]
pub struct PolicyRef<'a, G = &'a [f64], T = &'a [u16]> {
    /// Strain grid, fractions, ascending.
    pub strain_nodes: G,
    /// Second grid (°C or V), ascending.
    pub second_nodes: G,
    /// Whether the history ([`History`]) is a state dimension.
    pub directional: bool,
    /// Goal grid, fractions, ascending.
    pub goal_nodes: G,
    /// Voltage of each action, V.
    pub action_voltages_v: G,
    /// Greedy action index per (state cell, goal cell).
    pub table: T,
    lifetime: core::marker::PhantomData<&'a ()>,
}

impl<G: Nodes, T: Actions> PolicyRef<'_, G, T> {
    /// A table over its grids (see the fields for what each one is).
    pub fn new(
        strain_nodes: G,
        second_nodes: G,
        directional: bool,
        goal_nodes: G,
        action_voltages_v: G,
        table: T,
    ) -> Self {
        Self {
            strain_nodes,
            second_nodes,
            directional,
            goal_nodes,
            action_voltages_v,
            table,
            lifetime: core::marker::PhantomData,
        }
    }
}

impl<G: Nodes, T: Actions> PolicyRef<'_, G, T> {
    /// Number of history cells (1 or 4).
    pub fn direction_cells(&self) -> usize {
        if self.directional { History::CELLS } else { 1 }
    }

    /// Number of state cells.
    pub fn state_cells(&self) -> usize {
        self.strain_nodes.count() * self.second_nodes.count() * self.direction_cells()
    }

    /// Whether the table has the size its grids call for and every action
    /// index is in range.
    pub fn is_consistent(&self) -> bool {
        let actions = self.action_voltages_v.count();
        self.strain_nodes.count() > 0
            && self.second_nodes.count() > 0
            && self.goal_nodes.count() > 0
            && actions > 0
            && self.table.count() == self.state_cells() * self.goal_nodes.count()
            && (0..self.table.count()).all(|i| usize::from(self.table.action(i)) < actions)
    }

    /// State cell of an input.
    pub fn state_cell(&self, input: &PolicyInput) -> usize {
        let s = nearest_in(&self.strain_nodes, input.strain);
        let t = nearest_in(&self.second_nodes, input.second);
        let d = if self.directional {
            History::cell_of(input.heating, input.major)
        } else {
            0
        };
        (s * self.second_nodes.count() + t) * self.direction_cells() + d
    }

    /// Goal cell of a goal strain.
    pub fn goal_cell(&self, goal: f64) -> usize {
        nearest_in(&self.goal_nodes, goal)
    }

    /// The greedy action index for `input`.
    pub fn action(&self, input: &PolicyInput) -> usize {
        let cell = self.state_cell(input) * self.goal_nodes.count() + self.goal_cell(input.goal);
        usize::from(self.table.action(cell))
    }

    /// The voltage to apply for `input`.
    pub fn lookup(&self, input: &PolicyInput) -> f64 {
        self.action_voltages_v.node(self.action(input))
    }

    /// The voltage for `input` with the goal interpolated between the two
    /// goal nodes around it, in electrical power (`V²`, proportional to the
    /// steady-state temperature rise), instead of the nearest node's: a
    /// continuous voltage for a continuous goal. Beyond the goal grid the
    /// last two nodes are extrapolated, by at most two node spacings. Where
    /// the two nodes' actions are far apart (the table changes strategy
    /// between them, or one saturates) it is the nearest node's action, as
    /// [`lookup`](Self::lookup).
    pub fn lookup_interpolated(&self, input: &PolicyInput) -> f64 {
        let n = self.goal_nodes.count();
        let na = self.action_voltages_v.count();
        if n < 2 || na < 2 || !input.goal.is_finite() {
            return self.lookup(input);
        }
        let hi = {
            let (mut lo, mut hi) = (0, n);
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if self.goal_nodes.node(mid) < input.goal {
                    lo = mid + 1;
                } else {
                    hi = mid;
                }
            }
            lo.clamp(1, n - 1)
        };
        let lo = hi - 1;
        let (g0, g1) = (self.goal_nodes.node(lo), self.goal_nodes.node(hi));
        if g1 <= g0 {
            return self.lookup(input);
        }
        let f = ((input.goal - g0) / (g1 - g0)).clamp(-2.0, 3.0);
        let state = self.state_cell(input) * n;
        let a0 = usize::from(self.table.action(state + lo));
        let a1 = usize::from(self.table.action(state + hi));
        let v_top = self.action_voltages_v.node(na - 1);
        let (v0, v1) = (
            self.action_voltages_v.node(a0),
            self.action_voltages_v.node(a1),
        );
        let step = v_top * v_top / (na - 1) as f64;
        let interior = |a: usize| a > 0 && a < na - 1;
        if !(interior(a0) && interior(a1)) || (v1 * v1 - v0 * v0).abs() > 8.0 * step {
            return self.lookup(input);
        }
        let p = v0 * v0 + f * (v1 * v1 - v0 * v0);
        libm::sqrt(p.clamp(0.0, v_top * v_top))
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

/// A closed-loop approach to a goal with a policy table: the table's
/// answer, corrected online by what each action actually did.
///
/// A table learned on a model is an inverse of that model: from the
/// measured state it picks the voltage that, on the model, lands on the
/// goal. On a wire the model does not describe exactly it lands beside it,
/// and a table alone then repeats the same miss (or cycles between two
/// misses) until the action limit. `Approach` adds integral action in the
/// goal the table is asked for:
///
/// - each move is either **heating** (the measured strain is below the
///   goal) or **cooling**; each direction keeps its own correction, since
///   a wire's heating and cooling branches are wrong in different ways;
/// - the table is asked for `aim + correction`, where `aim` is the goal
///   moved [`AIM`](Self::AIM) of the tolerance towards the side the wire
///   comes from (a small undershoot is corrected by continuing the same
///   way, an overshoot costs a reversal through the hysteresis);
/// - after the move, the correction of its direction is lowered by
///   [`GAIN`](Self::GAIN) times the miss (`strain − aim`), so a wire that
///   is off the model by a constant lands on the goal at the next move of
///   that direction, and by a slowly varying offset within a few moves;
/// - the goal is interpolated between the table's goal nodes
///   ([`PolicyRef::lookup_interpolated`]), so a correction smaller than the
///   goal spacing still changes the voltage;
/// - corrections carry over to the next goal, halved: what was learned of
///   this wire stays useful, and a wrong carry-over fades;
/// - the [`CycleGuard`] still breaks a genuine cycle, one that comes back
///   to a state cell *and* asks for the same voltage (on a settled,
///   rate-independent wire that move cannot do anything new).
///
/// `no_std`, a few words of state: the firmware runs this same loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    correction: [f64; 2],
    last: Option<(usize, f64)>,
    tolerance: f64,
    guard: CycleGuard,
}

impl Default for Approach {
    fn default() -> Self {
        Self::new()
    }
}

impl Approach {
    /// Fraction of the miss by which a correction moves.
    pub const GAIN: f64 = 0.8;
    /// Largest correction, strain fraction (1 %).
    pub const MAX_CORRECTION: f64 = 0.01;
    /// How far short of the goal a move aims, as a fraction of the tolerance.
    pub const AIM: f64 = 0.3;
    /// How much of a correction carries over to the next goal.
    pub const CARRY: f64 = 0.5;

    /// No corrections yet.
    pub const fn new() -> Self {
        Self {
            correction: [0.0; 2],
            last: None,
            tolerance: 0.0,
            guard: CycleGuard::new(),
        }
    }

    /// Starts the approach to a new goal within `tolerance` (fraction).
    pub fn begin(&mut self, tolerance: f64) {
        for c in &mut self.correction {
            *c *= Self::CARRY;
        }
        self.last = None;
        self.tolerance = if tolerance.is_finite() {
            tolerance.max(0.0)
        } else {
            0.0
        };
        self.guard.reset();
    }

    /// The corrections now, (heating, cooling), strain fractions.
    pub fn corrections(&self) -> (f64, f64) {
        (self.correction[0], self.correction[1])
    }

    /// The next voltage for the measured `input` (its `goal` is the goal),
    /// after `history`, under a supply of `v_max`.
    pub fn voltage<G: Nodes, T: Actions>(
        &mut self,
        policy: &PolicyRef<'_, G, T>,
        input: &PolicyInput,
        history: &History,
        v_max: f64,
    ) -> f64 {
        if !(input.strain.is_finite() && input.goal.is_finite()) {
            self.last = None;
            return 0.0;
        }
        if let Some((d, aim)) = self.last.take() {
            let miss = input.strain - aim;
            self.correction[d] = (self.correction[d] - Self::GAIN * miss)
                .clamp(-Self::MAX_CORRECTION, Self::MAX_CORRECTION);
        }
        let heating = input.strain < input.goal;
        let d = usize::from(!heating);
        let short = Self::AIM * self.tolerance;
        let aim = if heating {
            input.goal - short
        } else {
            input.goal + short
        };
        let asked = PolicyInput {
            goal: aim + self.correction[d],
            ..*input
        };
        let v = policy.lookup_interpolated(&asked).clamp(0.0, v_max);
        let cell = policy.state_cell(input);
        // A cycle: the same state cell asking for the same voltage (to 1 mV).
        let key = cell
            .wrapping_mul(8191)
            .wrapping_add(libm::round(v * 1000.0) as usize);
        if self.guard.revisit(key) {
            self.guard.reset();
            self.last = None;
            return if history.last_voltage_v() >= v_max {
                0.0
            } else {
                v_max
            };
        }
        // Learn only from moves that go the way the goal needs: a heating
        // move raises the voltage above the last one, a cooling move lowers it.
        let last_v = history.last_voltage_v();
        let goes_right_way = if heating { v > last_v } else { v < last_v };
        self.last = (goes_right_way && v > 0.0 && v < v_max).then_some((d, aim));
        v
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
        let p = PolicyRef::new(
            &strain[..],
            &second[..],
            true,
            &goals[..],
            &volts[..],
            &table[..],
        );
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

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
        self.strain_nodes
            .count()
            .saturating_mul(self.second_nodes.count())
            .saturating_mul(self.direction_cells())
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
        // Both nodes must ask for a move the same way as the goal does, or
        // their actions belong to different moves (heating, cooling).
        if (g0 - input.strain) * (input.goal - input.strain) <= 0.0
            || (g1 - input.strain) * (input.goal - input.strain) <= 0.0
        {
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

/// A closed-loop approach to a goal with a policy table: the learned
/// table proposes, the measured response of the wire decides.
///
/// A table learned on a model is an inverse of that model. On a wire the
/// model does not describe exactly, its move lands beside the goal, and a
/// table alone then repeats the miss or cycles between two misses until the
/// action limit. `Approach` closes the loop with what every SMA wire has,
/// whatever its model: under a settled hold its strain is a monotone
/// function of the electrical power `P = V²` along a branch, and the
/// hysteresis has **return-point memory** (a branch that reverses at a point
/// comes back to the previous reversal point, and a loop closes there).
///
/// - It keeps the wire's reversal points in `(P, strain)` as it moves them
///   (a small stack, as the hysteresis model does in temperature), so every
///   move has a **bracket**: heating from the current point, the strain rises
///   monotonically to the previous maximum (or to saturation at the supply
///   limit); reversing, it falls monotonically back to the point where this
///   branch began. The goal lies in one such bracket, found by walking out
///   through closed loops.
/// - Inside the bracket the next power is, in this order: the interpolation
///   between measured points of this branch around the goal (regula falsi);
///   the **table's answer** (the learned policy, asked for the goal plus an
///   integral correction per direction, interpolated between goal nodes
///   with [`PolicyRef::lookup_interpolated`]) when it lies inside; else the
///   shape of a branch leaving a reversal point, flat at first (`ΔP ∝
///   √Δstrain`). Every guess stays [`MARGIN`](Self::MARGIN) inside the
///   bracket, so each move shrinks it: no cycle, no run to the action limit.
/// - Moves aim [`AIM`](Self::AIM) of the tolerance short of the goal on the
///   side the wire comes from: a small undershoot is continued cheaply, an
///   overshoot costs a reversal.
/// - A measurement that contradicts the memory (a drifting coolant, a wire
///   that is not quite rate-independent) resets it to the saturation bounds,
///   which always hold.
///
/// The memory of reversal points carries over from goal to goal (the wire
/// keeps its history); the corrections start afresh with each goal. `no_std`,
/// a few hundred bytes of state: the firmware runs this same loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    correction: [f64; 2],
    /// Reversal points `(P, strain)`, oldest first; the current branch
    /// starts at the last one (or at a saturation when there is none).
    rev: [(f64, f64); Approach::DEPTH],
    n_rev: usize,
    /// Measured points of the current branch after its start.
    pts: [(f64, f64); Approach::POINTS],
    n_pts: usize,
    /// Direction of the current branch (true: heating), if known.
    dir: Option<bool>,
    /// The current point.
    cur: (f64, f64),
    last: Option<Move>,
    /// Moves since [`begin`](Self::begin).
    moves: u32,
    tolerance: f64,
    guard: CycleGuard,
}

/// The last move, to learn from when its result is measured.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Move {
    heating: bool,
    aim: f64,
    table: bool,
}

impl Default for Approach {
    fn default() -> Self {
        Self::new()
    }
}

impl Approach {
    /// Fraction of a table move's miss by which its direction's correction moves.
    pub const GAIN: f64 = 0.8;
    /// Largest correction, strain fraction (1 %).
    pub const MAX_CORRECTION: f64 = 0.01;
    /// How far short of the goal a move aims, as a fraction of the tolerance.
    pub const AIM: f64 = 0.3;
    /// How far inside its bracket every guess stays, as a fraction of it.
    pub const MARGIN: f64 = 0.05;
    /// Reversal points remembered (the outermost are dropped beyond).
    pub const DEPTH: usize = 8;
    /// Measured points kept per branch.
    pub const POINTS: usize = 6;
    /// How far a measurement may fall outside what the memory allows
    /// before the memory is reset (strain fraction, 0.03 %: sensor noise
    /// and a slowly drifting coolant stay inside).
    pub const SLACK: f64 = 0.0003;

    /// No memory, no corrections.
    pub const fn new() -> Self {
        Self {
            correction: [0.0; 2],
            rev: [(0.0, 0.0); Approach::DEPTH],
            n_rev: 0,
            pts: [(0.0, 0.0); Approach::POINTS],
            n_pts: 0,
            dir: None,
            cur: (0.0, 0.0),
            last: None,
            moves: 0,
            tolerance: 0.0,
            guard: CycleGuard::new(),
        }
    }

    /// Starts the approach to a new goal within `tolerance` (fraction). The
    /// memory of the wire is kept: call [`forget`](Self::forget) when the
    /// wire was moved by something else (a reset to an initial state).
    pub fn begin(&mut self, tolerance: f64) {
        // A correction belongs to the part of the loop where it was learned.
        self.correction = [0.0; 2];
        self.last = None;
        self.moves = 0;
        self.tolerance = if tolerance.is_finite() {
            tolerance.max(0.0)
        } else {
            0.0
        };
        self.guard.reset();
    }

    /// Forgets the wire's reversal points (its state changed behind our back).
    pub fn forget(&mut self) {
        self.n_rev = 0;
        self.n_pts = 0;
        self.dir = None;
        self.last = None;
    }

    /// The saturation a branch of direction `heating` ends at.
    fn saturation(heating: bool, p_max: f64, range: (f64, f64)) -> (f64, f64) {
        if heating {
            (p_max, range.1)
        } else {
            (0.0, range.0)
        }
    }

    /// Notes the measured result `(p, strain)` of the last move.
    fn note(&mut self, p: f64, strain: f64, p_max: f64, range: (f64, f64)) {
        let Some(m) = self.last.take() else {
            // A first measurement: the current point, direction from history.
            self.cur = (p, strain);
            return;
        };
        if m.table {
            let miss = strain - m.aim;
            let d = usize::from(!m.heating);
            self.correction[d] = (self.correction[d] - Self::GAIN * miss)
                .clamp(-Self::MAX_CORRECTION, Self::MAX_CORRECTION);
        }
        match self.dir {
            Some(d) if d == m.heating => {
                // Continuing: close the loops the move went past (wiping out).
                while self.n_rev >= 2 {
                    let end = self.rev[self.n_rev - 2];
                    let past = if m.heating { p >= end.0 } else { p <= end.0 };
                    if !past {
                        break;
                    }
                    self.n_rev -= 2;
                    self.n_pts = 0;
                }
                if self.n_pts == Self::POINTS {
                    self.pts.copy_within(1.., 0);
                    self.n_pts -= 1;
                }
                self.pts[self.n_pts] = self.cur;
                self.n_pts += 1;
            }
            Some(_) => {
                // A reversal at the current point.
                if self.n_rev == Self::DEPTH {
                    self.rev.copy_within(2.., 0);
                    self.n_rev -= 2;
                }
                self.rev[self.n_rev] = self.cur;
                self.n_rev += 1;
                self.n_pts = 0;
            }
            None => {}
        }
        self.dir = Some(m.heating);
        self.cur = (p, strain);
        // Check the measurement against the bracket it had to fall in.
        let start = if self.n_rev >= 1 {
            self.rev[self.n_rev - 1]
        } else {
            Self::saturation(!m.heating, p_max, range)
        };
        let end = if self.n_rev >= 2 {
            self.rev[self.n_rev - 2]
        } else {
            Self::saturation(m.heating, p_max, range)
        };
        let (lo, hi) = if m.heating {
            (start.1, end.1)
        } else {
            (end.1, start.1)
        };
        if strain < lo - Self::SLACK || strain > hi + Self::SLACK {
            self.n_rev = 0;
            self.n_pts = 0;
        }
    }

    /// The bracket a move of direction `heating` towards `goal` lies in:
    /// the near end, the far end, whether the near end is a reversal the
    /// move leaves (a flat start), and whether the branch's measured points
    /// apply.
    fn bracket(
        &self,
        heating: bool,
        goal: f64,
        p_max: f64,
        range: (f64, f64),
    ) -> ((f64, f64), (f64, f64), bool, bool) {
        let reversing = self.dir.is_some_and(|d| d != heating);
        // The chain of points the move's branch runs through: for a
        // reversal, the start of the current branch, then every second
        // reversal point outwards; for a continuation, the current branch's
        // end, then outwards.
        let mut near = self.cur;
        let mut k = if reversing {
            self.n_rev as isize - 1
        } else {
            self.n_rev as isize - 2
        };
        let mut first = true;
        loop {
            let far = if k >= 0 {
                self.rev[k as usize]
            } else {
                Self::saturation(heating, p_max, range)
            };
            let inside = if heating {
                goal <= far.1
            } else {
                goal >= far.1
            };
            if inside || k < 0 {
                return (near, far, reversing && first, !reversing && first);
            }
            near = far;
            k -= 2;
            first = false;
        }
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
        self.voltage_with_hint(policy, input, history, v_max, None)
    }

    /// [`voltage`](Self::voltage), with `hint_v`: a model's answer for the
    /// move (on the host, the policy's model run beside the wire, see
    /// `sma_rl::twin`). When given it is the move, in place of the table's,
    /// the measured points' and the bracket's answers; the memory of
    /// reversal points and the cycle guard go on as without it, so a
    /// later move without a hint (the model lost track) starts from all
    /// that was measured.
    pub fn voltage_with_hint<G: Nodes, T: Actions>(
        &mut self,
        policy: &PolicyRef<'_, G, T>,
        input: &PolicyInput,
        history: &History,
        v_max: f64,
        hint_v: Option<f64>,
    ) -> f64 {
        if !(input.strain.is_finite() && input.goal.is_finite() && v_max > 0.0) {
            self.last = None;
            return 0.0;
        }
        let p_max = v_max * v_max;
        let ns = policy.strain_nodes.count();
        let range = if ns > 0 {
            (
                policy.strain_nodes.node(0),
                policy.strain_nodes.node(ns - 1),
            )
        } else {
            (0.0, 0.05)
        };
        let last_v = history.last_voltage_v().clamp(0.0, v_max);
        self.note(last_v * last_v, input.strain, p_max, range);
        if self.dir.is_none() {
            self.dir = Some(history.heating);
        }
        let heating = input.strain < input.goal;
        let short = Self::AIM * self.tolerance;
        let aim = if heating {
            input.goal - short
        } else {
            input.goal + short
        };
        let (near, far, flat_start, own_points) = self.bracket(heating, aim, p_max, range);
        let (lo_p, hi_p) = if near.0 <= far.0 {
            (near.0, far.0)
        } else {
            (far.0, near.0)
        };
        let margin = Self::MARGIN * (hi_p - lo_p);
        let inside = |p: f64| p > lo_p + margin && p < hi_p - margin;
        // The branch the move runs along leaves a reversal point (flat at
        // first) when the move reverses, or when it continues a branch that
        // began at a remembered reversal; a branch from a saturation is a
        // major branch.
        let start = if flat_start {
            Some(self.cur)
        } else if own_points && self.n_rev >= 1 {
            Some(self.rev[self.n_rev - 1])
        } else {
            None
        };
        let measured = if own_points {
            &self.pts[..self.n_pts]
        } else {
            &self.pts[..0]
        };
        let interior = |q: &(f64, f64)| (q.0 - near.0) * (far.0 - q.0) > 0.0 || *q == near;
        let mut guess = None;
        let mut from_table = false;
        let hint_p = hint_v.filter(|v| v.is_finite()).map(|v| {
            let v = v.clamp(0.0, v_max);
            v * v
        });
        if hint_p.is_some() {
            guess = hint_p;
        } else if let Some(r) = start.filter(|_| own_points || flat_start) {
            // s = s_R + (s_E − s_R) u^κ, u = (P − P_R)/(P_E − P_R): κ from
            // the measured point of this branch nearest the aim (κ = 2, a
            // smooth density's reversal, before any).
            let span_s = far.1 - r.1;
            let span_p = far.0 - r.0;
            if span_s.abs() > 1e-12 && span_p.abs() > 1e-12 {
                let mut kappa: Option<f64> = None;
                let mut best = f64::INFINITY;
                for q in measured.iter().chain(core::iter::once(&self.cur)) {
                    if *q == r || !interior(q) {
                        continue;
                    }
                    let u = (q.0 - r.0) / span_p;
                    let f = ((q.1 - r.1) / span_s).max(0.01);
                    if u > 0.0 && u < 1.0 && f < 1.0 {
                        let k = (libm::log(f) / libm::log(u)).clamp(1.0, 8.0);
                        let dist = (q.1 - aim).abs();
                        if dist < best {
                            best = dist;
                            kappa = Some(k);
                        }
                    }
                }
                let f_aim = ((aim - r.1) / span_s).clamp(0.0, 1.0);
                match kappa {
                    Some(k) => guess = Some(r.0 + span_p * libm::pow(f_aim, 1.0 / k)),
                    None if !flat_start => {
                        guess = Some(r.0 + span_p * libm::pow(f_aim, 0.5));
                    }
                    None => {}
                }
            }
        } else if own_points {
            // A major branch: interpolate between the measured points that
            // bracket the aim.
            let mut below = near;
            let mut above = far;
            for &q in measured.iter().chain(core::iter::once(&self.cur)) {
                if !interior(&q) {
                    continue;
                }
                let near_side = if heating { q.1 <= aim } else { q.1 >= aim };
                if near_side {
                    if (q.0 - near.0).abs() >= (below.0 - near.0).abs() {
                        below = q;
                    }
                } else if (q.0 - near.0).abs() <= (above.0 - near.0).abs() {
                    above = q;
                }
            }
            if above != far && (above.1 - below.1).abs() > 1e-9 {
                guess = Some(below.0 + (aim - below.1) / (above.1 - below.1) * (above.0 - below.0));
            }
        }
        // The table, asked for the corrected aim, where the wire's own
        // measurements do not decide.
        if guess.is_none() {
            // The first move of an approach asks the table exactly as it was
            // learned (the goal, its nearest node); later ones ask for the
            // corrected aim, interpolated between goal nodes.
            let first_move = self.moves == 0;
            let v = if first_move {
                policy.lookup(input)
            } else {
                let asked = PolicyInput {
                    goal: aim + self.correction[usize::from(!heating)],
                    ..*input
                };
                policy.lookup_interpolated(&asked)
            }
            .clamp(0.0, v_max);
            if inside(v * v) {
                guess = Some(v * v);
                from_table = true;
            }
        }
        // Else the bracket's shape: flat leaving a reversal, else linear.
        let p = guess.unwrap_or_else(|| {
            let span = far.1 - near.1;
            let f = if span.abs() > 1e-12 {
                ((aim - near.1) / span).clamp(0.0, 1.0)
            } else {
                0.5
            };
            let f = if flat_start { libm::sqrt(f) } else { f };
            near.0 + f * (far.0 - near.0)
        });
        // A model's answer is taken as it is: it knows the branch's shape
        // better than the bracket's margin does.
        let p = if hint_p.is_some() {
            p
        } else {
            p.clamp(lo_p + margin, hi_p - margin)
        };
        let v = libm::sqrt(p.clamp(0.0, p_max));
        let cell = policy.state_cell(input);
        // A cycle: the same state cell asking for the same voltage (to 1 mV).
        let key = cell
            .wrapping_mul(8191)
            .wrapping_add(libm::round(v * 1000.0) as usize);
        if self.guard.revisit(key) {
            self.guard.reset();
            self.forget();
            return if last_v >= v_max { 0.0 } else { v_max };
        }
        self.last = Some(Move {
            heating,
            aim,
            table: from_table,
        });
        self.moves = self.moves.saturating_add(1);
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
        let header = crate::layout::Header {
            tolerance: 0.0005,
            hold_s: 15.0,
            max_voltage_v: 2.0,
        };
        assert_eq!(crate::layout::check(&p, &header), Ok(()));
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

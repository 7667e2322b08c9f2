//! Policy lookup by 1-nearest-neighbour over the table's grids. `no_std`,
//! no allocator: this is the code the firmware runs.

mod approach;
mod history;
#[cfg(test)]
mod tests;

pub use approach::Approach;
pub use history::{CycleGuard, History};

/// A sorted grid of nodes, however it is stored: a slice of `f64` on the
/// host, little-endian `f32` bytes in a flashed table
/// ([`image`](crate::image)). The lookup below is written once against it.
pub trait Nodes {
    /// Number of nodes.
    fn count(&self) -> usize;
    /// Node `i` (`i < count()`).
    fn node(&self, i: usize) -> f64;
    /// Index of the node nearest to `x` ([`nearest`]'s rule). Storage in
    /// `f32` overrides it to search in `f32`, on a Cortex-M4F's FPU rather
    /// than in software `f64`.
    fn nearest(&self, x: f64) -> usize {
        nearest_f64(self, x)
    }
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
    /// Checks that every entry names one of `actions` actions (and that the
    /// storage is consistent); compact storage checks each stored value
    /// once instead of every entry.
    fn check(&self, actions: usize) -> Result<(), crate::layout::Invalid> {
        for index in 0..self.count() {
            let value = self.action(index);
            if usize::from(value) >= actions {
                return Err(crate::layout::Invalid::Action {
                    index,
                    value,
                    actions,
                });
            }
        }
        Ok(())
    }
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

/// [`nearest`] over any [`Nodes`] (by its own [`Nodes::nearest`]).
pub fn nearest_in<G: Nodes + ?Sized>(nodes: &G, x: f64) -> usize {
    nodes.nearest(x)
}

/// [`nearest`]'s rule in `f64` over any [`Nodes`].
fn nearest_f64<G: Nodes + ?Sized>(nodes: &G, x: f64) -> usize {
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

//! The Q table `Q(s, a, g)`: its values, visit counts and the value table
//! of `max_a Q`, the updates, and the policy table it exports.

use crate::lookup::{PolicyInput, PolicyRef, k_nearest};
use crate::rng::Rng;
use crate::space::Discretisation;

/// Weight of the lower confidence bound by which the exported policy ranks
/// actions (see [`QTable::policy_table`]).
pub const LCB_WEIGHT: f32 = 0.2;

/// The Q table with its grids. Two tables are equal when their grids, Q
/// values and try counts are (the value cache follows from those).
///
/// In memory the values of one `(state, goal)` are contiguous,
/// `Q[(s * goals + g) * actions + a]`: the greedy choice, made at every
/// step, reads all actions of one goal in one sequential read (1.5 kB at
/// the default resolution; goal-major it was 384 scattered cache lines and
/// half of a default run's time). Tiling actions in cache-line blocks, so
/// that the update's read of all goals of one action is sequential too,
/// measured slower. Each `(state, action)` row is changed together with
/// its try count (an action's values change when it is tried), so an
/// untried one keeps the initial value for every goal: what makes
/// checkpoints sparse.
#[derive(Debug, Clone)]
pub struct QTable {
    /// The grids.
    pub disc: Discretisation,
    /// `Q[(s * goals + g) * actions + a]`.
    q: Vec<f32>,
    /// `max_a Q` per `(s, g)`.
    v: Vec<f32>,
    /// An action attaining `v`.
    best: Vec<u16>,
    /// How often each `(s, a)` was tried, `tries[s * actions + a]`.
    pub(super) tries: Vec<u16>,
}

impl PartialEq for QTable {
    fn eq(&self, other: &Self) -> bool {
        self.disc == other.disc && self.q == other.q && self.tries == other.tries
    }
}

impl QTable {
    /// A table for `disc` with every value at `initial`. An optimistic
    /// initial value (above γ, the value of a sure two-action route) makes the
    /// greedy policy try every action of a state before it settles, which is
    /// how a short run explores systematically even at the small ε of Table 1.
    pub fn new(disc: Discretisation, initial: f32) -> Self {
        let (s, a, g) = (
            disc.state_cells(),
            disc.action_voltages_v.len(),
            disc.goal_nodes.len(),
        );
        Self {
            q: vec![initial; s * a * g],
            v: vec![initial; s * g],
            best: vec![0; s * g],
            tries: vec![0; s * a],
            disc,
        }
    }

    /// A table from stored values (for checkpoints): `q` in
    /// `(state, action, goal)` row-major order, as [`row`](Self::row) gives
    /// them; `None` if the sizes do not match the grids or a value is not
    /// finite.
    pub fn from_parts(disc: Discretisation, q: &[f32], tries: Vec<u16>) -> Option<Self> {
        let (na, ng) = (disc.action_voltages_v.len(), disc.goal_nodes.len());
        let mut t = Self::new(disc, 0.0);
        if q.len() != t.tries.len() * ng
            || tries.len() != t.tries.len()
            || q.iter().any(|x| !x.is_finite())
        {
            return None;
        }
        for (row, values) in q.chunks_exact(ng.max(1)).enumerate() {
            t.put_row(row / na.max(1), row % na.max(1), values);
        }
        t.tries = tries;
        t.rebuild_values();
        Some(t)
    }

    /// A table whose `(state, action)` rows are `initial` but for those
    /// `rows` gives (`(row index, values over the goals)`, the row index
    /// being `state * actions + action`), with try counts `tries`; `None` if
    /// a size or index does not match the grids or a value is not finite.
    /// Rows left out keep `initial`, as a sparse checkpoint stores them.
    pub fn from_rows<'a>(
        disc: Discretisation,
        initial: f32,
        tries: Vec<u16>,
        rows: impl IntoIterator<Item = (usize, &'a [f32])>,
    ) -> Option<Self> {
        let (na, ng) = (disc.action_voltages_v.len(), disc.goal_nodes.len());
        let mut t = Self::new(disc, initial);
        if tries.len() != t.tries.len() || !initial.is_finite() {
            return None;
        }
        for (row, values) in rows {
            if row >= t.tries.len() || values.len() != ng || values.iter().any(|x| !x.is_finite()) {
                return None;
            }
            t.put_row(row / na, row % na, values);
        }
        t.tries = tries;
        t.rebuild_values();
        Some(t)
    }

    /// Index of `Q(s, a, g)` in `q`.
    #[inline]
    fn at(&self, s: usize, a: usize, g: usize) -> usize {
        let (na, ng) = self.dims();
        (s * ng + g) * na + a
    }

    /// `Q(s, a, g)` for every action, in order.
    #[inline]
    fn actions_of(&self, s: usize, g: usize) -> &[f32] {
        let na = self.disc.action_voltages_v.len();
        let base = self.at(s, 0, g);
        &self.q[base..base + na]
    }

    fn put_row(&mut self, s: usize, a: usize, values: &[f32]) {
        for (g, &x) in values.iter().enumerate() {
            let i = self.at(s, a, g);
            self.q[i] = x;
        }
    }

    /// The values of `(state s, action a)` over the goals.
    pub fn row(&self, s: usize, a: usize) -> impl Iterator<Item = f32> + '_ {
        (0..self.disc.goal_nodes.len()).map(move |g| self.q[self.at(s, a, g)])
    }

    /// How often each `(s, a)` was tried, `tries[s * actions + a]`.
    pub fn tries(&self) -> &[u16] {
        &self.tries
    }

    /// What a sparse checkpoint stores: the value of the rows it leaves out
    /// (that of the first untried row: the initial value), and for each
    /// `(state, action)` row whether it is stored, that is, was tried or
    /// holds another value for some goal.
    pub fn rows_to_store(&self) -> (f32, Vec<bool>) {
        let (na, ng) = self.dims();
        let initial = self
            .tries
            .iter()
            .position(|&n| n == 0)
            .map_or(0.0, |r| self.get(r / na, r % na, 0));
        let mut keep: Vec<bool> = self.tries.iter().map(|&n| n > 0).collect();
        // In memory order: one pass over the values.
        for (i, values) in self.q.chunks_exact(na).enumerate() {
            let s = i / ng;
            for (a, &x) in values.iter().enumerate() {
                if x.to_bits() != initial.to_bits() {
                    keep[s * na + a] = true;
                }
            }
        }
        (initial, keep)
    }

    /// Whether any action was tried from state cell `s`.
    pub fn visited(&self, s: usize) -> bool {
        let na = self.disc.action_voltages_v.len();
        self.tries[s * na..(s + 1) * na].iter().any(|&n| n > 0)
    }

    fn dims(&self) -> (usize, usize) {
        (
            self.disc.action_voltages_v.len(),
            self.disc.goal_nodes.len(),
        )
    }

    fn rebuild_values(&mut self) {
        let (na, ng) = self.dims();
        for s in 0..self.disc.state_cells() {
            for g in 0..ng {
                self.refresh(s, g, na, ng);
            }
        }
    }

    fn refresh(&mut self, s: usize, g: usize, _na: usize, ng: usize) {
        let mut best = 0;
        let mut v = f32::NEG_INFINITY;
        for (a, &q) in self.actions_of(s, g).iter().enumerate() {
            if a == 0 || q > v {
                v = q;
                best = a;
            }
        }
        self.v[s * ng + g] = v;
        self.best[s * ng + g] = best as u16;
    }

    /// `Q(s, a, g)`.
    pub fn get(&self, s: usize, a: usize, g: usize) -> f32 {
        self.q[self.at(s, a, g)]
    }

    /// `max_a Q(s, a, g)`.
    pub fn value(&self, s: usize, g: usize) -> f32 {
        self.v[s * self.disc.goal_nodes.len() + g]
    }

    pub(super) fn set(&mut self, s: usize, a: usize, g: usize, q: f32) {
        let (na, ng) = self.dims();
        let i = self.at(s, a, g);
        let old = self.q[i];
        self.q[i] = q;
        let vi = s * ng + g;
        if q >= self.v[vi] {
            self.v[vi] = q;
            self.best[vi] = a as u16;
        } else if usize::from(self.best[vi]) == a && q < old {
            self.refresh(s, g, na, ng);
        }
    }

    /// Greedy action at `(s, g)`; ties go to a random one of them.
    pub(super) fn greedy(&self, s: usize, g: usize, rng: &mut Rng) -> usize {
        let v = self.value(s, g);
        let mut chosen = 0;
        let mut ties = 0;
        for (a, &q) in self.actions_of(s, g).iter().enumerate() {
            if q == v {
                ties += 1;
                if rng.below(ties) == 0 {
                    chosen = a;
                }
            }
        }
        chosen
    }

    /// The greedy policy as a table of action indices per (state cell, goal
    /// cell), over the actions actually tried (an untried action's value is
    /// only the optimistic initial value). Cells never visited take the
    /// action of the nearest visited cell along strain (same second dimension
    /// and history), then of any visited cell; with `knn > 1`, each cell's Q
    /// values are averaged over its `knn` nearest visited strain nodes first.
    /// Ties go to the lowest action.
    ///
    /// Actions are ranked by a lower confidence bound,
    /// `Q − LCB_WEIGHT / √tries`: an action that succeeded once by luck
    /// from a cell that aliases many true states should not beat a route
    /// that succeeded a thousand times.
    pub fn policy_table(&self, knn: usize) -> Vec<u16> {
        let d = &self.disc;
        let (na, ng) = self.dims();
        let ns = d.state_cells();
        let mut table = vec![0u16; ns * ng];
        let mut known = vec![false; ns];
        let mut neighbours = vec![0usize; knn.max(1)];
        let mut acc = vec![0f32; na];
        for s in 0..ns {
            if !self.visited(s) {
                continue;
            }
            known[s] = true;
            let (si, ti, di) = d.cell_parts(s);
            let k = k_nearest(&d.strain_nodes, d.strain_nodes[si], &mut neighbours);
            let cells: Vec<usize> = neighbours[..k]
                .iter()
                .map(|&n| d.cell_of(n, ti, di))
                .filter(|&c| self.visited(c))
                .collect();
            let tried: Vec<usize> = (0..na).filter(|&a| self.tries[s * na + a] > 0).collect();
            let penalty: Vec<f32> = (0..na)
                .map(|a| LCB_WEIGHT / f32::from(self.tries[s * na + a].max(1)).sqrt())
                .collect();
            for g in 0..ng {
                acc.iter_mut().for_each(|x| *x = 0.0);
                for &c in &cells {
                    for &a in &tried {
                        acc[a] += if self.tries[c * na + a] > 0 {
                            self.get(c, a, g)
                        } else {
                            0.0
                        };
                    }
                }
                let k = cells.len().max(1) as f32;
                for &a in &tried {
                    acc[a] = acc[a] / k - penalty[a];
                }
                let mut best = tried[0];
                for &a in &tried[1..] {
                    if acc[a] > acc[best] {
                        best = a;
                    }
                }
                table[s * ng + g] = best as u16;
            }
        }
        // 1-NN fill of unvisited cells.
        for s in 0..ns {
            if known[s] {
                continue;
            }
            let (si, ti, di) = d.cell_parts(s);
            let along = (0..d.strain_nodes.len())
                .map(|n| d.cell_of(n, ti, di))
                .filter(|&c| known[c])
                .min_by_key(|&c| d.cell_parts(c).0.abs_diff(si));
            let source = along.or_else(|| {
                (0..ns).filter(|&c| known[c]).min_by_key(|&c| {
                    let (a, b, e) = d.cell_parts(c);
                    a.abs_diff(si) + b.abs_diff(ti) + e.abs_diff(di)
                })
            });
            if let Some(src) = source {
                let (from, to) = (src * ng, s * ng);
                table.copy_within(from..from + ng, to);
            }
        }
        table
    }

    /// Seeds the table from a policy: `Q(s, π(s, g), g) = prior` for every
    /// cell, the policy consulted at this table's nodes (so the grids may
    /// differ), and those actions count as tried once. With a prior above
    /// the optimistic initial value, the greedy policy starts as the given
    /// policy and the first real outcome of each action halves the prior's
    /// weight.
    pub fn warm_start(&mut self, policy: &PolicyRef<'_>, prior: f32) {
        let d = self.disc.clone();
        let (_, ng) = self.dims();
        for s in 0..d.state_cells() {
            let (si, ti, di) = d.cell_parts(s);
            for g in 0..ng {
                let input = PolicyInput {
                    strain: d.strain_nodes[si],
                    second: d.second_nodes[ti],
                    heating: di % 2 == 1,
                    major: di >= 2,
                    goal: d.goal_nodes[g],
                };
                let v = policy.lookup(&input);
                let a = crate::lookup::nearest(&d.action_voltages_v, v);
                if self.get(s, a, g) < prior {
                    self.set(s, a, g, prior);
                }
                let na = d.action_voltages_v.len();
                self.tries[s * na + a] = self.tries[s * na + a].max(1);
            }
        }
    }
}

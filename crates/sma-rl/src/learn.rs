//! Goal-conditioned Sarsa and Q-learning over a Q table `Q(s, a, g)`, with
//! all-goals relabelling.
//!
//! # The update
//!
//! For the goal being pursued, Sarsa (thesis Eq. 6):
//! `Q(s,a,g) ← Q(s,a,g) + η [r + γ Q(s',a',g) − Q(s,a,g)]`, with `a'` the
//! action actually taken next (ε-greedy); or Q-learning (Eq. 4) with
//! `max_a' Q(s',a',g)`.
//!
//! **All goals.** A transition's dynamics do not depend on the goal; only the
//! reward does. So every transition also updates every other goal cell `g`,
//! with its own reward and an off-policy (Q-learning) target, since the
//! behaviour policy was not pursuing `g`. One plant action thus teaches all
//! goals at once, which is what makes a rig's ~240 actions an hour enough.
//! `max_a' Q(s', a', g)` is kept in a value table updated with `Q`, so an
//! update costs O(goals), not O(goals × actions).
//!
//! # Hyperparameters and why
//!
//! | parameter | default | reason |
//! |---|---|---|
//! | η (step size) | 0.5 | the plant is deterministic up to sensor noise, but a state cell aliases many true states; 0.5 averages their outcomes without forgetting quickly |
//! | γ (discount) | 0.9 | a success in k actions is worth 0.9^(k−1): the greedy policy prefers fewer actions; an action that succeeds less than γ/(1+γ) ≈ 47 % of the time loses to a sure two-action route |
//! | ε schedule | thesis Table 1 | 0.7 for episodes 1–29 down to 0.05 from episode 140 |
//! | max actions | 30 | the thesis' episode length (30 × 15 s) |
//! | episodes | 1,000,000 | about 5 s of simulation; enough for every state cell an evaluation starts from to have tried its actions many times (see `docs/learning.md`) |

use crate::lookup::{History, PolicyInput, PolicyRef, k_nearest};
use crate::plant::{Branch, Observation, Plant};
use crate::rng::Rng;
use crate::space::Discretisation;

pub use sma_policy::policy::Algorithm;

/// An episodic ε schedule: `ε` is the value of the last step whose first
/// episode is at or before the current one.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Schedule {
    /// `(first_episode, epsilon)`, episodes counted from 1, ascending.
    pub steps: Vec<(u64, f64)>,
}

impl Schedule {
    /// The thesis' Table 1.
    pub fn table_1() -> Self {
        Self {
            steps: vec![
                (1, 0.7),
                (30, 0.6),
                (60, 0.5),
                (80, 0.3),
                (100, 0.2),
                (140, 0.05),
            ],
        }
    }

    /// Parses `"1:0.7,30:0.6,140:0.05"`, or `"table1"`.
    pub fn parse(text: &str) -> Result<Self, String> {
        if text.trim().eq_ignore_ascii_case("table1") {
            return Ok(Self::table_1());
        }
        let mut steps = Vec::new();
        for part in text.split(',') {
            let (e, v) = part
                .split_once(':')
                .ok_or_else(|| format!("schedule entry {part:?} is not EPISODE:EPSILON"))?;
            let e: u64 = e
                .trim()
                .parse()
                .map_err(|_| format!("schedule episode {e:?} is not a whole number"))?;
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|_| format!("schedule epsilon {v:?} is not a number"))?;
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("schedule epsilon {v} is outside 0–1"));
            }
            if let Some(&(last, _)) = steps.last() {
                if e <= last {
                    return Err(format!("schedule episodes must ascend: {e} after {last}"));
                }
            } else if e != 1 {
                return Err(format!("schedule must start at episode 1, not {e}"));
            }
            steps.push((e, v));
        }
        if steps.is_empty() {
            return Err("schedule is empty".into());
        }
        Ok(Self { steps })
    }

    /// ε for `episode` (from 1).
    pub fn epsilon(&self, episode: u64) -> f64 {
        self.steps
            .iter()
            .take_while(|(e, _)| *e <= episode)
            .last()
            .map_or(self.steps[0].1, |&(_, v)| v)
    }
}

/// How each episode starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Start {
    /// A random initial strain on a random branch, reached through its
    /// history (costs reset holds on a rig, counted separately).
    #[default]
    Random,
    /// Where the previous episode ended (the thesis' rig practice).
    Continue,
}

/// Everything that shapes a learning run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearnConfig {
    /// Update rule for the pursued goal.
    pub algorithm: Algorithm,
    /// Episodes to run (after [`done`](Self::done)).
    pub episodes: u64,
    /// Actions after which an episode gives up.
    pub max_actions: u32,
    /// Goal tolerance, strain fraction (0.0005 = ±0.05 %).
    pub tolerance: f64,
    /// Step size η.
    pub eta: f64,
    /// Discount γ.
    pub gamma: f64,
    /// ε schedule.
    pub schedule: Schedule,
    /// Seed of every random choice.
    pub seed: u64,
    /// Goals pursued in turn (alternating); `None` draws each episode's goal
    /// uniformly from the goal range.
    pub goals: Option<Vec<f64>>,
    /// How episodes start.
    pub start: Start,
    /// Neighbours averaged along strain when the policy table is exported
    /// (1 = plain 1-NN).
    pub knn: usize,
    /// Episodes already learned (when resuming a checkpoint): numbering, and
    /// so the ε schedule, continue after them.
    pub done: u64,
}

impl Default for LearnConfig {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::Sarsa,
            episodes: 1_000_000,
            max_actions: 30,
            tolerance: 0.0005,
            eta: 0.5,
            gamma: 0.9,
            schedule: Schedule::table_1(),
            seed: 1,
            goals: None,
            start: Start::Random,
            knn: 1,
            done: 0,
        }
    }
}

/// One episode, for learning curves.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeRecord {
    /// Episode number, from 1.
    pub episode: u64,
    /// Goal strain, fraction.
    pub goal: f64,
    /// Actions taken.
    pub actions: u32,
    /// Whether the goal was reached.
    pub success: bool,
    /// ε used.
    pub epsilon: f64,
}

/// One action of a learning run, for logs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionRecord {
    /// Episode number, from 1.
    pub episode: u64,
    /// Step within the episode, from 1.
    pub step: u32,
    /// State cell before the action.
    pub state: usize,
    /// Goal strain, fraction.
    pub goal: f64,
    /// Action index.
    pub action: usize,
    /// Voltage applied, V.
    pub voltage_v: f64,
    /// Reward for the pursued goal.
    pub reward: f64,
    /// ε in force.
    pub epsilon: f64,
    /// Measurement after the action.
    pub observation: Observation,
}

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
    tries: Vec<u16>,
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

    fn set(&mut self, s: usize, a: usize, g: usize, q: f32) {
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
    fn greedy(&self, s: usize, g: usize, rng: &mut Rng) -> usize {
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

/// What a learning run did.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnOutcome {
    /// Episodes run.
    pub episodes: u64,
    /// Episodes that reached their goal.
    pub successes: u64,
    /// Plant actions taken while learning.
    pub plant_actions: u64,
    /// Holds spent reaching initial states.
    pub reset_actions: u64,
    /// Q updates made (transitions × goal cells).
    pub updates: u64,
    /// Every episode.
    pub history: Vec<EpisodeRecord>,
    /// Whether the run stopped early because the observer asked.
    pub interrupted: bool,
}

/// Receives progress and may stop the run.
pub trait Observer {
    /// When an episode starts, after its initial state is reached.
    fn episode_start(&mut self, _episode: u64, _goal: f64, _observation: &Observation) {}
    /// After each action; return `false` to stop after this episode's
    /// current step.
    fn action(&mut self, _record: &ActionRecord) -> bool {
        true
    }
    /// After each episode; return `false` to stop.
    fn episode(&mut self, _record: &EpisodeRecord) -> bool {
        true
    }
}

/// An observer that does nothing.
pub struct Silent;
impl Observer for Silent {}

/// The second state dimension of an observation.
pub fn second_of(disc: &Discretisation, obs: &Observation) -> f64 {
    match disc.space {
        crate::space::Space::VoltageStrain => obs.voltage_v,
        crate::space::Space::TemperatureStrain => obs.temperature_c,
    }
}

/// Runs `cfg.episodes` episodes on `plant`, updating `table`.
pub fn learn<P: Plant>(
    plant: &mut P,
    table: &mut QTable,
    cfg: &LearnConfig,
    observer: &mut dyn Observer,
) -> Result<LearnOutcome, P::Error> {
    match learn_until(plant, table, cfg, observer) {
        (outcome, None) => Ok(outcome),
        (_, Some(e)) => Err(e),
    }
}

/// [`learn`], keeping the outcome of what was done before a plant error
/// (a device that failed, or a session stopped mid-episode): the outcome
/// (`interrupted` set if an error ended it; an episode cut short by the
/// error is not counted, its updates stay in the table) and that error. `table` holds what was learned either way.
pub fn learn_until<P: Plant>(
    plant: &mut P,
    table: &mut QTable,
    cfg: &LearnConfig,
    observer: &mut dyn Observer,
) -> (LearnOutcome, Option<P::Error>) {
    let mut out = LearnOutcome {
        episodes: 0,
        successes: 0,
        plant_actions: 0,
        reset_actions: 0,
        updates: 0,
        history: Vec::new(),
        interrupted: false,
    };
    let actions_before = plant.actions();
    let resets_before = plant.reset_actions();
    let error = learn_into(plant, table, cfg, observer, &mut out).err();
    if error.is_some() {
        out.interrupted = true;
    }
    out.plant_actions = plant.actions() - actions_before;
    out.reset_actions = plant.reset_actions() - resets_before;
    (out, error)
}

fn learn_into<P: Plant>(
    plant: &mut P,
    table: &mut QTable,
    cfg: &LearnConfig,
    observer: &mut dyn Observer,
    out: &mut LearnOutcome,
) -> Result<(), P::Error> {
    // A resumed run draws from its own stream, so it is reproducible too.
    let mut rng = Rng::new(cfg.seed ^ cfg.done.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let disc = table.disc.clone();
    let (na, ng) = (disc.action_voltages_v.len(), disc.goal_nodes.len());
    let tol_learn = disc.learning_tolerance(cfg.tolerance);
    let (lo_bound, hi_bound) = plant.strain_range();
    let (gamma, eta) = (cfg.gamma as f32, cfg.eta as f32);
    let goal_range = (disc.goal_nodes[0], disc.goal_nodes[ng - 1]);
    let mut obs = plant.observe()?;
    let v_max = plant.max_voltage_v();
    let mut history = History::after_reach(true, obs.voltage_v);
    let mut rewards = vec![0f32; ng];
    let mut row = vec![0f32; ng];
    'episodes: for episode in cfg.done + 1..=cfg.done + cfg.episodes {
        let epsilon = cfg.schedule.epsilon(episode);
        let goal = match &cfg.goals {
            Some(g) => g[((episode - 1) % g.len() as u64) as usize],
            None => rng.range(goal_range.0, goal_range.1),
        };
        let gc = crate::lookup::nearest(&disc.goal_nodes, goal);
        if cfg.start == Start::Random {
            let branch = if rng.below(2) == 0 {
                Branch::Heating
            } else {
                Branch::Cooling
            };
            let strain = rng.range(goal_range.0, goal_range.1);
            obs = plant.reach(branch, strain)?;
            history = History::after_reach(branch == Branch::Heating, obs.voltage_v);
        }
        let choose = |table: &QTable, s: usize, rng: &mut Rng| {
            if rng.uniform() < epsilon {
                rng.below(na)
            } else {
                table.greedy(s, gc, rng)
            }
        };
        observer.episode_start(episode, goal, &obs);
        let mut s = disc.state_cell(obs.strain, second_of(&disc, &obs), &history);
        let mut record = EpisodeRecord {
            episode,
            goal,
            actions: 0,
            success: (obs.strain - goal).abs() <= cfg.tolerance,
            epsilon,
        };
        let mut a = choose(table, s, &mut rng);
        while !record.success && record.actions < cfg.max_actions {
            let voltage_v = disc.action_voltages_v[a];
            obs = plant.apply(voltage_v)?;
            record.actions += 1;
            history.after_hold(voltage_v, v_max);
            let s2 = disc.state_cell(obs.strain, second_of(&disc, &obs), &history);
            let tries = &mut table.tries[s * na + a];
            *tries = tries.saturating_add(1);
            // Sample average for the first visits, then the constant η: the
            // first update replaces the optimistic initial value outright.
            let step = eta.max(1.0 / f32::from(*tries));
            record.success = (obs.strain - goal).abs() <= cfg.tolerance;
            let next = (!record.success).then(|| choose(table, s2, &mut rng));
            // Rewards for every goal cell.
            let out_of_bounds =
                obs.strain < lo_bound - tol_learn || obs.strain > hi_bound + tol_learn;
            rewards
                .iter_mut()
                .for_each(|r| *r = if out_of_bounds { -1.0 } else { 0.0 });
            let first = disc
                .goal_nodes
                .partition_point(|&g| g < obs.strain - tol_learn);
            let last = disc
                .goal_nodes
                .partition_point(|&g| g <= obs.strain + tol_learn);
            rewards[first..last].iter_mut().for_each(|r| *r = 1.0);
            // The row's values first, in one pass of independent loads (they
            // are a stride apart in memory), then the updates.
            row.iter_mut()
                .enumerate()
                .for_each(|(g, q)| *q = table.get(s, a, g));
            for (g, (&r, &q)) in rewards.iter().zip(&row).enumerate() {
                let terminal = r > 0.0;
                let bootstrap = if terminal {
                    0.0
                } else if g == gc && cfg.algorithm == Algorithm::Sarsa {
                    next.map_or(table.value(s2, g), |a2| table.get(s2, a2, g))
                } else {
                    table.value(s2, g)
                };
                table.set(s, a, g, q + step * (r + gamma * bootstrap - q));
            }
            out.updates += ng as u64;
            let keep_going = observer.action(&ActionRecord {
                episode,
                step: record.actions,
                state: s,
                goal,
                action: a,
                voltage_v,
                reward: f64::from(rewards[gc]),
                epsilon,
                observation: obs,
            });
            s = s2;
            if let Some(a2) = next {
                a = a2;
            }
            if !keep_going {
                out.interrupted = true;
                out.history.push(record);
                out.episodes += 1;
                out.successes += u64::from(record.success);
                break 'episodes;
            }
        }
        out.history.push(record);
        out.episodes += 1;
        out.successes += u64::from(record.success);
        if !observer.episode(&record) {
            out.interrupted = true;
            break;
        }
    }
    Ok(())
}

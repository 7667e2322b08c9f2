//! Controllers of the pair: the learned hold table with fast moves, and
//! the PID baseline.
//!
//! # The learned table
//!
//! What a fast move needs is the signed hold `u` whose settled position is
//! the goal. On the pair that depends on the goal, on which way the joint
//! moves, on whether the move reverses the last one (a wire reheated from
//! its cooling branch runs a minor loop) and on where the move starts (how
//! deep that minor loop is). [`PairTable`] holds `u` over (direction,
//! reversal, start cell, goal node): 2 × 2 × [`START_CELLS`] × the goal
//! nodes, `f32` each (`2 × 2 × 8 × 76 × 4 B` = 9.7 KiB at ±0.05 %, inside
//! a 64 KiB slot). It is learned from the plant by **hindsight**: every
//! move, whatever goal it pursued, teaches the cell it started in that its
//! `u` lands where it landed (the bracketing goal nodes move toward `u`
//! by `η`), as the Sarsa learner's all-goals relabelling teaches every goal
//! from one transition. A Sarsa table over the same cells and 384 signed
//! actions would need `384 ×` as many values (3.7 MB), and the pair's
//! state has two temperatures where the single wire's has one.
//!
//! # The controller
//!
//! [`Learned`]: one fast move (the heated wire forced with the supply or
//! 0 V toward `|u|`'s steady state, at most [`MAX_FORCING_S`]; the other
//! wire off) to the table's `u`, then a trim every `period_s`: a
//! velocity-form PI on the signed hold, acting only while the joint is
//! outside the aim. A case ends once the joint has stayed within the aim
//! [`STAY_S`] after `window_s` (or at twice `window_s`); learning then
//! teaches the case's cell the hold that ended there. Only the first move
//! and the trims that changed the hold count as actions.

use sma_model::Hysteresis;
use sma_model::Rng;
use sma_policy::pulse::{Fast, Move};

use super::PairPlant;
use crate::hold::HoldTable;
use crate::plant::{Branch, Observation, Plant, SimError};

/// Longest forcing of the first move, s.
pub const MAX_FORCING_S: f64 = 0.6;

/// How long the joint must have stayed within the aim before a case
/// ends, s.
pub const STAY_S: f64 = 0.5;

/// Start cells of the table across the reachable range.
pub const START_CELLS: usize = 8;

/// The learned hold table (see the [module docs](self)): a
/// [`HoldTable`] of `4 × START_CELLS` rows, row
/// `((dir × 2 + rev) × START_CELLS + start)`, of signed holds.
pub type PairTable = HoldTable;

/// A move's class: which way (0 up, 1 down), whether it reverses the last
/// one, and the start cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cell {
    /// 0: toward A (up), 1: toward B (down).
    pub dir: usize,
    /// The last motion went the other way.
    pub reversal: bool,
    /// The start cell.
    pub start: usize,
}

/// The pair's rows of a [`HoldTable`].
impl HoldTable {
    /// A pair's table over goals `goals`, every row the straight line from
    /// `−max_voltage_v` at the bottom of `range` to `+max_voltage_v` at
    /// its top (a first guess the learning replaces).
    pub fn new(goals: Vec<f64>, range: (f64, f64), max_voltage_v: f64) -> Self {
        let line = ((range.0, -max_voltage_v), (range.1, max_voltage_v));
        Self::lines(goals, range, max_voltage_v, 4 * START_CELLS, line)
    }

    /// The start cell of a position.
    pub fn start_cell(&self, at: f64) -> usize {
        self.cell(at, START_CELLS)
    }

    fn pair_row(c: Cell) -> usize {
        (c.dir * 2 + usize::from(c.reversal)) * START_CELLS + c.start
    }

    /// The hold for goal `g` from cell `c`, interpolated, V.
    pub fn hold(&self, c: Cell, g: f64) -> f64 {
        self.at(Self::pair_row(c), g)
    }

    /// Hindsight: a move from cell `c` with hold `u` settled at `landed`;
    /// the nodes bracketing it move toward `u` by `eta`.
    pub fn teach(&mut self, c: Cell, landed: f64, u: f64, eta: f64) {
        self.teach_row(Self::pair_row(c), landed, u, eta);
    }
}

/// What a pair controller does next.
pub trait PairController {
    /// A short name for reports.
    fn name(&self) -> &'static str;
    /// A case starts at `obs`, the last motion having gone `last_up`.
    fn begin(&mut self, goal: f64, obs: &Observation, last_up: bool);
    /// The next move from `obs` toward `goal`, or `None` when done.
    fn next<H: Hysteresis + Clone>(
        &mut self,
        plant: &PairPlant<H>,
        obs: &Observation,
        goal: f64,
    ) -> Option<Move>;
    /// The signed voltage to keep holding once done, V.
    fn resting_v(&self) -> f64;
    /// Whether the move just given was a decision (counted as an action);
    /// a hold that only continues is not.
    fn counted(&self) -> bool {
        true
    }
}

/// The learned table driven by a fast move and a trim (see the
/// [module docs](self)).
#[derive(Debug, Clone)]
pub struct Learned {
    /// The table.
    pub table: PairTable,
    /// Fast-move parameters (the dwell is not used: the trim follows).
    pub fast: Fast,
    /// Within this distance of the goal the trim leaves the hold alone,
    /// fraction.
    pub aim: f64,
    /// The trim's proportional gain, V per % of the wire length.
    pub kp: f64,
    /// The trim's integral gain, V per %·s.
    pub ki: f64,
    /// The trim's period, s.
    pub period_s: f64,
    /// How long a case is controlled from its start, s.
    pub window_s: f64,
    /// Teach the table at the end of every case with this step (0:
    /// evaluation).
    pub eta: f64,
    last_up: bool,
    u: f64,
    e1: f64,
    elapsed: f64,
    cell: Option<Cell>,
    counted: bool,
    inside_s: f64,
}

impl Learned {
    /// A controller over `table`, with the trim of the measured table in
    /// `docs/assemblies.md`.
    pub fn new(table: PairTable, fast: Fast, aim: f64) -> Self {
        Self {
            table,
            fast,
            aim,
            kp: 10.0,
            ki: 40.0,
            period_s: 0.02,
            window_s: 2.5,
            eta: 0.0,
            last_up: true,
            u: 0.0,
            e1: 0.0,
            elapsed: 0.0,
            cell: None,
            counted: false,
            inside_s: 0.0,
        }
    }
}

impl PairController for Learned {
    fn name(&self) -> &'static str {
        "learned"
    }

    fn begin(&mut self, goal: f64, obs: &Observation, last_up: bool) {
        self.last_up = last_up;
        self.u = obs.voltage_v;
        self.e1 = (goal - obs.strain) * 100.0;
        self.elapsed = 0.0;
        self.inside_s = 0.0;
        self.cell = None;
    }

    fn next<H: Hysteresis + Clone>(
        &mut self,
        plant: &PairPlant<H>,
        obs: &Observation,
        goal: f64,
    ) -> Option<Move> {
        let v = plant.max_voltage_v();
        let e = (goal - obs.strain) * 100.0;
        let Some(cell) = self.cell else {
            // The first decision: the table's hold, reached by a fast move.
            if (goal - obs.strain).abs() <= self.aim {
                return None;
            }
            let up = goal > obs.strain;
            let c = Cell {
                dir: usize::from(!up),
                reversal: up != self.last_up,
                start: self.table.start_cell(obs.strain),
            };
            self.cell = Some(c);
            self.u = self.table.hold(c, goal);
            self.e1 = e;
            self.counted = true;
            let mv = plant.fast_move(self.u, &self.fast);
            // The trim takes over after at most `MAX_FORCING_S` (a cooling
            // forcing toward a hold near 0 V has no quick end).
            let drive_s = mv.drive_s.min(MAX_FORCING_S);
            self.elapsed += drive_s;
            return Some(Move {
                drive_s,
                hold_s: 0.0,
                ..mv
            });
        };
        if (goal - obs.strain).abs() <= self.aim {
            self.inside_s += self.period_s;
        } else {
            self.inside_s = 0.0;
        }
        let stayed = self.inside_s >= STAY_S;
        if self.elapsed >= 2.0 * self.window_s || (stayed && self.elapsed >= self.window_s) {
            if self.eta > 0.0 {
                let up = cell.dir == 0;
                if (obs.strain - goal).abs() <= 4.0 * self.aim || (obs.strain > goal) == up {
                    self.table.teach(cell, obs.strain, self.u, self.eta);
                }
            }
            self.last_up = if (obs.strain - goal).abs() > self.aim {
                obs.strain < goal
            } else {
                cell.dir == 0
            };
            return None;
        }
        // The trim: velocity-form PI on the hold, only outside the aim.
        self.counted = (goal - obs.strain).abs() > self.aim;
        if self.counted {
            let du = self.kp * (e - self.e1) + self.ki * e * self.period_s;
            self.u = (self.u + du).clamp(-v, v);
        }
        self.e1 = e;
        self.elapsed += self.period_s;
        Some(Move::hold(self.u, self.period_s))
    }

    fn resting_v(&self) -> f64 {
        self.u
    }

    fn counted(&self) -> bool {
        self.counted
    }
}

/// Learns `ctrl.table` on `plant` for `episodes` goals: each episode
/// starts where the last ended or, one in five, at a random reach (a
/// random branch and position), pursues a goal drawn uniformly over the
/// table's goals and teaches the table from every move.
pub fn learn<H: Hysteresis + Clone>(
    plant: &mut PairPlant<H>,
    ctrl: &mut Learned,
    episodes: u64,
    eta: f64,
    seed: u64,
) -> Result<(), SimError> {
    learn_observed(plant, ctrl, episodes, eta, seed, &mut |_| {})
}

/// [`learn`], telling `done` the number of episodes learned after each.
pub fn learn_observed<H: Hysteresis + Clone>(
    plant: &mut PairPlant<H>,
    ctrl: &mut Learned,
    episodes: u64,
    eta: f64,
    seed: u64,
    done: &mut dyn FnMut(u64),
) -> Result<(), SimError> {
    let mut rng = Rng::new(seed ^ 0x9a1e_5eed);
    let (g0, g1) = (
        ctrl.table.goals[0],
        *ctrl.table.goals.last().expect("goals"),
    );
    let saved = ctrl.eta;
    ctrl.eta = eta;
    let mut last_up = true;
    for ep in 0..episodes {
        let mut obs = plant.observe()?;
        if ep % 5 == 0 {
            let branch = if rng.uniform() < 0.5 {
                Branch::Heating
            } else {
                Branch::Cooling
            };
            obs = plant.reach(branch, rng.range(g0, g1))?;
            last_up = branch == Branch::Heating;
        }
        let goal = rng.range(g0, g1);
        ctrl.begin(goal, &obs, last_up);
        while let Some(mv) = ctrl.next(plant, &obs, goal) {
            obs = plant.apply_move(&mv, None)?;
        }
        last_up = ctrl.last_up;
        let _ = &obs;
        done(ep + 1);
    }
    ctrl.eta = saved;
    Ok(())
}

/// PID per channel: the signed error (fraction of the wire length, in
/// percent) drives a signed voltage, the wire that pulls that way heated by
/// it and the other off. Velocity form, clamped to the supply (its own
/// anti-windup), every `period_s`.
#[derive(Debug, Clone)]
pub struct PairPid {
    /// Proportional gain, V per % of the wire length.
    pub kp: f64,
    /// Integral gain, V per %·s.
    pub ki: f64,
    /// Derivative gain, V·s per %.
    pub kd: f64,
    /// Control period, s.
    pub period_s: f64,
    /// How long a case runs, s.
    pub run_s: f64,
    u: f64,
    e1: f64,
    e2: f64,
    elapsed: f64,
}

impl PairPid {
    /// The gains the pair's table in `docs/assemblies.md` was measured with.
    pub fn new() -> Self {
        Self {
            kp: 10.0,
            ki: 40.0,
            kd: 0.0,
            period_s: 0.02,
            run_s: 5.0,
            u: 0.0,
            e1: 0.0,
            e2: 0.0,
            elapsed: 0.0,
        }
    }
}

impl Default for PairPid {
    fn default() -> Self {
        Self::new()
    }
}

impl PairController for PairPid {
    fn name(&self) -> &'static str {
        "pid"
    }

    fn begin(&mut self, goal: f64, obs: &Observation, _last_up: bool) {
        self.u = obs.voltage_v;
        self.e1 = (goal - obs.strain) * 100.0;
        self.e2 = self.e1;
        self.elapsed = 0.0;
    }

    fn next<H: Hysteresis + Clone>(
        &mut self,
        plant: &PairPlant<H>,
        obs: &Observation,
        goal: f64,
    ) -> Option<Move> {
        if self.elapsed >= self.run_s {
            return None;
        }
        let e = (goal - obs.strain) * 100.0;
        let dt = self.period_s;
        let du = self.kp * (e - self.e1)
            + self.ki * e * dt
            + self.kd * (e - 2.0 * self.e1 + self.e2) / dt;
        let v = plant.max_voltage_v();
        self.u = (self.u + du).clamp(-v, v);
        self.e2 = self.e1;
        self.e1 = e;
        self.elapsed += dt;
        Some(Move::hold(self.u, dt))
    }

    fn resting_v(&self) -> f64 {
        self.u
    }
}

//! Controllers of the platform: the learned wire table with fast moves
//! and heating-only corrections, and the PID baseline.
//!
//! # The learned table: an inverse map and one wire-level table
//!
//! The goal tilt becomes three rises by the inverse kinematics
//! ([`targets`]: the lowest point at the window's floor). What is left is
//! per wire: the hold voltage whose settled rise is the target. One
//! [`HoldTable`] holds it for all three wires (they are of one spool; a
//! wire's outcome teaches the others'), over rows of (direction of the
//! wire's move, whether it reverses the wire's last motion, start cell of
//! [`START_CELLS`] across the wire's range, stress cell of
//! [`STRESS_CELLS`] by the goal's centre height: the coupling, since the
//! spring's load on every wire grows with it) and goal nodes every
//! 0.04 % of the wire length. A joint table over the three voltages would
//! need the three wires' states (and a grid of goals in two angles) in one
//! index: with 8 start cells a wire and 0.1° goal nodes over ±4.4°, 8³ ×
//! 89² × 3 `f32`, 49 MB, against this one's 19 KB.
//!
//! # The controller
//!
//! [`PlatformLearned`]: a first decision takes each wire's hold from the
//! table and moves there fast (each wire forced with the supply or 0 V
//! toward its hold's steady state, at most
//! [`MAX_FORCING_S`](crate::pair::control::MAX_FORCING_S)), then holds until the rises
//! settle. While the tilt is outside the aim, a correction follows: the
//! height being free, the targets are raised until no wire must fall
//! (only heating, on the branch the table's contracting rows know), and
//! each wire's hold moves by the table's difference between its target
//! and where it stands (a secant: the table's own bias cancels). Every
//! settled decision teaches each wire's row where its hold landed
//! (hindsight). Decisions are the actions; the holds while settling are
//! not.

use sma_model::{Hysteresis, Rng};
use sma_policy::pulse::Fast;

use super::{JointMove, PlatformPlant, targets};
use crate::hold::HoldTable;

/// Start cells of a wire across its range.
pub const START_CELLS: usize = 4;
/// Stress cells, by the goal's centre height across the window.
pub const STRESS_CELLS: usize = 3;
/// Rows of the table: direction × reversal × start × stress.
pub const ROWS: usize = 4 * START_CELLS * STRESS_CELLS;
/// Goal nodes of a wire every this far, fraction of its length.
pub const GOAL_STEP: f64 = 0.0004;
/// The settling hold is checked every this long, s.
pub const PIECE_S: f64 = 0.1;
/// Settled: no rise moved more than this in a piece, fraction (0.65 µm).
pub const SETTLED: f64 = 5e-6;
/// Settled also needs every wire's temperature within this of its hold's
/// steady state, in the voltage whose steady state it is (V).
pub const THERMAL_V: f64 = 0.01;
/// The first decision's raise keeps the centre this share of the window
/// below the stress limit's height (7 MPa on a 3,000 N/m spring): what
/// an overshoot may add.
pub const RAISE_MARGIN: f64 = 0.1;
/// A correction's gain is measured only on a move asked at least this
/// far, fraction (6.5 µm).
pub const ASKED_MIN: f64 = 5e-5;
/// Longest settling hold of a decision, s.
pub const MAX_SETTLE_S: f64 = 5.0;

/// What a platform controller does next.
pub trait PlatformController {
    /// A short name for reports.
    fn name(&self) -> &'static str;
    /// A case toward `goal` (rad) starts.
    fn begin<H: Hysteresis + Clone>(&mut self, plant: &PlatformPlant<H>, goal: (f64, f64));
    /// The next move, or `None` when done (the last voltages stay held).
    fn next<H: Hysteresis + Clone>(
        &mut self,
        plant: &PlatformPlant<H>,
        goal: (f64, f64),
    ) -> Option<JointMove>;
    /// Whether the move just given was a decision (an action).
    fn counted(&self) -> bool {
        true
    }
}

/// A table for the plant's range, every row the line from 0 V at a wire's
/// lowest rise to the supply at its highest.
pub fn new_table<H: Hysteresis + Clone>(plant: &PlatformPlant<H>) -> HoldTable {
    let w = plant.window();
    let v = plant.max_voltage_v();
    HoldTable::lines(
        HoldTable::grid(w.lo, w.hi, GOAL_STEP),
        (w.lo, w.hi),
        v,
        ROWS,
        ((w.lo, 0.0), (w.hi, v)),
    )
}

/// The row of a wire's move.
pub fn row(table: &HoldTable, rise: bool, reversal: bool, start: f64, stress: usize) -> usize {
    let d = usize::from(!rise) * 2 + usize::from(reversal);
    (d * START_CELLS + table.cell(start, START_CELLS)) * STRESS_CELLS + stress
}

#[derive(Debug, Clone, Copy)]
struct Settling {
    elapsed_s: f64,
    last: [f64; 3],
}

/// The learned wire table with fast moves and corrections (see the
/// [module docs](self)).
#[derive(Debug, Clone)]
pub struct PlatformLearned {
    /// The table.
    pub table: HoldTable,
    /// Fast-move parameters (the dwell is not used: the settling hold
    /// follows).
    pub fast: Fast,
    /// Within this of the goal on both tilts no correction is made, rad.
    pub aim_rad: f64,
    /// Teach the table after every decision with this step (0: evaluation).
    pub eta: f64,
    /// Decisions a case may take.
    pub max_decisions: u32,
    targets: [f64; 3],
    volts: [f64; 3],
    rows: [usize; 3],
    from: [f64; 3],
    asked: [f64; 3],
    gain: [f64; 3],
    decisions: u32,
    settling: Option<Settling>,
    counted: bool,
}

impl PlatformLearned {
    /// A controller over `table`.
    pub fn new(table: HoldTable, fast: Fast, aim_rad: f64) -> Self {
        Self {
            table,
            fast,
            aim_rad,
            eta: 0.0,
            max_decisions: 6,
            targets: [0.0; 3],
            volts: [0.0; 3],
            rows: [0; 3],
            from: [0.0; 3],
            asked: [0.0; 3],
            gain: [1.0; 3],
            decisions: 0,
            settling: None,
            counted: false,
        }
    }

    fn stress_cell<H: Hysteresis + Clone>(&self, plant: &PlatformPlant<H>) -> usize {
        let w = plant.window();
        let centre = self.targets.iter().sum::<f64>() / 3.0;
        let top = w.floor + 2.0 / 3.0 * (w.ceil - w.floor);
        let x = (centre - w.floor) / (top - w.floor);
        ((x * STRESS_CELLS as f64).floor().max(0.0) as usize).min(STRESS_CELLS - 1)
    }

    /// Teaches each wire's row where its hold landed, when it moved the
    /// way its row says (or stayed within the table's step).
    fn teach(&mut self, z: [f64; 3]) {
        for (i, &zi) in z.iter().enumerate() {
            let rise = (self.rows[i] / (STRESS_CELLS * START_CELLS)) < 2;
            let d = zi - self.from[i];
            if (rise && d > -GOAL_STEP) || (!rise && d < GOAL_STEP) {
                self.table
                    .teach_row(self.rows[i], zi, self.volts[i], self.eta);
            }
        }
    }

    fn decide<H: Hysteresis + Clone>(&mut self, plant: &PlatformPlant<H>, z: [f64; 3]) {
        let v = plant.max_voltage_v();
        let rose = plant.rose();
        if self.decisions == 0 {
            // Heating only where it can: raise the targets until no wire
            // must fall, not above the ceiling (a wire there cools),
            // nor the centre within a margin of the stress limit's.
            let w = plant.window();
            let s = (0..3).map(|i| z[i] - self.targets[i]).fold(0.0, f64::max);
            let top = self.targets.iter().copied().fold(f64::MIN, f64::max);
            let centre = self.targets.iter().sum::<f64>() / 3.0;
            let margin = RAISE_MARGIN * (w.ceil - w.floor);
            let s = s
                .min(w.ceil - top)
                .min(w.max_centre - margin - centre)
                .max(0.0);
            self.targets = self.targets.map(|t| t + s);
        } else {
            // The inverse model: the holds whose settled rises on the twin
            // move each wire by what the measured error asks.
            // Each wire's move is asked in proportion to what its last
            // correction gave of what was asked (1 where the twin is right).
            for (i, zi) in z.iter().enumerate() {
                let ratio = (zi - self.from[i]) / self.asked[i];
                if self.asked[i].abs() > ASKED_MIN && (0.2..=5.0).contains(&ratio) {
                    self.gain[i] = ratio;
                }
            }
            let want: [f64; 3] = core::array::from_fn(|i| (self.targets[i] - z[i]) / self.gain[i]);
            self.asked = want;
            self.volts = twin_inverse(plant, self.volts, want);
        }
        let stress = self.stress_cell(plant);
        for i in 0..3 {
            let rise = self.targets[i] > z[i];
            let r = row(&self.table, rise, rise != rose[i], z[i], stress);
            self.rows[i] = r;
            if self.decisions == 0 {
                self.volts[i] = self.table.at(r, self.targets[i]).clamp(0.0, v);
            }
        }
        self.from = z;
        self.decisions += 1;
    }
}

impl PlatformController for PlatformLearned {
    fn name(&self) -> &'static str {
        "learned"
    }

    fn begin<H: Hysteresis + Clone>(&mut self, plant: &PlatformPlant<H>, goal: (f64, f64)) {
        let w = plant.window();
        self.targets = targets(plant.load(), plant.length_m(), goal, w.floor);
        self.volts = plant.volts();
        self.decisions = 0;
        self.settling = None;
        self.asked = [0.0; 3];
        self.gain = [1.0; 3];
    }

    fn next<H: Hysteresis + Clone>(
        &mut self,
        plant: &PlatformPlant<H>,
        goal: (f64, f64),
    ) -> Option<JointMove> {
        let z = plant.rises();
        if let Some(st) = self.settling.as_mut() {
            let moved = (0..3)
                .map(|i| (z[i] - st.last[i]).abs())
                .fold(0.0, f64::max);
            let warm = plant.thermal_state_v();
            let heating = (0..3).any(|i| (warm[i] - self.volts[i]).abs() > THERMAL_V);
            st.elapsed_s += PIECE_S;
            if (moved > SETTLED || heating) && st.elapsed_s < MAX_SETTLE_S {
                st.last = z;
                self.counted = false;
                return Some(JointMove::hold(self.volts, PIECE_S));
            }
            self.settling = None;
            if self.eta > 0.0 {
                self.teach(z);
            }
        }
        let t = plant.tilt();
        let err = (t.0 - goal.0).abs().max((t.1 - goal.1).abs());
        if err <= self.aim_rad || self.decisions >= self.max_decisions {
            return None;
        }
        self.decide(plant, z);
        self.counted = true;
        self.settling = Some(Settling {
            elapsed_s: 0.0,
            last: z,
        });
        Some(plant.fast_move(self.volts, &self.fast, PIECE_S))
    }

    fn counted(&self) -> bool {
        self.counted
    }
}

/// How long the twin is held to settle a trial, s (5.5 τ).
pub const TWIN_SETTLE_S: f64 = 5.0;
/// Bisection steps per wire (2.8 V / 2¹⁴: 0.17 mV).
pub const TWIN_STEPS: usize = 14;

/// The holds near `volts` whose settled rises on the plant's twin differ
/// from the twin's present rises by `want` (fractions): each wire's hold
/// bisected over the supply with the others at their latest, twice round
/// (Gauss–Seidel; a wire's settled rise grows with its own hold).
pub fn twin_inverse<H: Hysteresis + Clone>(
    plant: &PlatformPlant<H>,
    volts: [f64; 3],
    want: [f64; 3],
) -> [f64; 3] {
    let twin = plant.twin();
    let l = plant.length_m();
    let now = super::rises_of(&twin.state(), l);
    let goal: [f64; 3] = core::array::from_fn(|i| now[i] + want[i]);
    let mut v = volts;
    let vmax = plant.max_voltage_v();
    for _ in 0..2 {
        for i in 0..3 {
            let (mut a, mut b) = (0.0, vmax);
            for _ in 0..TWIN_STEPS {
                let mid = 0.5 * (a + b);
                let mut trial = twin.clone();
                let mut u = v;
                u[i] = mid;
                let Ok(s) = trial.hold(u, TWIN_SETTLE_S) else {
                    return volts;
                };
                if super::rises_of(&s, l)[i] < goal[i] {
                    a = mid;
                } else {
                    b = mid;
                }
            }
            v[i] = 0.5 * (a + b);
        }
    }
    v
}

/// A goal drawn uniformly over the reachable tilts.
pub fn random_goal<H: Hysteresis + Clone>(plant: &PlatformPlant<H>, rng: &mut Rng) -> (f64, f64) {
    let (load, l, w) = (plant.load(), plant.length_m(), plant.window());
    let m = w.max_tilt_rad(load, l);
    loop {
        let g = (rng.range(-m, m), rng.range(-m, m));
        if w.reachable(load, l, g) {
            return g;
        }
    }
}

/// Learns `ctrl.table` on `plant` for `episodes` goals: each episode
/// starts where the last ended or, one in three, at a random initial state,
/// and pursues a random reachable goal, teaching after every decision.
pub fn learn<H: Hysteresis + Clone>(
    plant: &mut PlatformPlant<H>,
    ctrl: &mut PlatformLearned,
    episodes: u64,
    eta: f64,
    seed: u64,
) -> Result<(), crate::plant::SimError> {
    learn_observed(plant, ctrl, episodes, eta, seed, &mut |_| {})
}

/// [`learn`], telling `done` the number of episodes learned after each.
pub fn learn_observed<H: Hysteresis + Clone>(
    plant: &mut PlatformPlant<H>,
    ctrl: &mut PlatformLearned,
    episodes: u64,
    eta: f64,
    seed: u64,
    done: &mut dyn FnMut(u64),
) -> Result<(), crate::plant::SimError> {
    let mut rng = Rng::new(seed ^ 0x91a7_f0e5);
    let saved = ctrl.eta;
    ctrl.eta = eta;
    for ep in 0..episodes {
        if ep % 3 == 0 {
            plant.reach_random(&mut rng)?;
        }
        let goal = random_goal(plant, &mut rng);
        ctrl.begin(plant, goal);
        while let Some(mv) = ctrl.next(plant, goal) {
            plant.apply(&mv, None)?;
        }
        done(ep + 1);
    }
    ctrl.eta = saved;
    Ok(())
}

/// PID per wire with the decoupling: the goal tilt becomes three rises by
/// the inverse kinematics ([`targets`], as the learned controller's), and
/// each wire's rise error (in % of its length) drives its voltage.
/// Velocity form, clamped to `0..=` the supply (its own anti-windup),
/// every `period_s`; every tick is an action.
#[derive(Debug, Clone)]
pub struct PlatformPid {
    /// Proportional gain, V per % of the wire length.
    pub kp: f64,
    /// Integral gain, V per %·s.
    pub ki: f64,
    /// Control period, s.
    pub period_s: f64,
    /// How long a case runs, s.
    pub run_s: f64,
    targets: [f64; 3],
    u: [f64; 3],
    e1: [f64; 3],
    elapsed: f64,
}

impl PlatformPid {
    /// The gains the platform's table in `docs/assemblies.md` was measured
    /// with.
    pub fn new() -> Self {
        Self {
            kp: 2.0,
            ki: 8.0,
            period_s: 0.02,
            run_s: 8.0,
            targets: [0.0; 3],
            u: [0.0; 3],
            e1: [0.0; 3],
            elapsed: 0.0,
        }
    }
}

impl Default for PlatformPid {
    fn default() -> Self {
        Self::new()
    }
}

impl PlatformController for PlatformPid {
    fn name(&self) -> &'static str {
        "pid"
    }

    fn begin<H: Hysteresis + Clone>(&mut self, plant: &PlatformPlant<H>, goal: (f64, f64)) {
        let w = plant.window();
        self.targets = targets(plant.load(), plant.length_m(), goal, w.floor);
        self.u = plant.volts();
        let z = plant.rises();
        self.e1 = core::array::from_fn(|i| (self.targets[i] - z[i]) * 100.0);
        self.elapsed = 0.0;
    }

    fn next<H: Hysteresis + Clone>(
        &mut self,
        plant: &PlatformPlant<H>,
        _goal: (f64, f64),
    ) -> Option<JointMove> {
        if self.elapsed >= self.run_s {
            return None;
        }
        let z = plant.rises();
        let v = plant.max_voltage_v();
        let dt = self.period_s;
        for (i, zi) in z.iter().enumerate() {
            let e = (self.targets[i] - zi) * 100.0;
            let du = self.kp * (e - self.e1[i]) + self.ki * e * dt;
            self.u[i] = (self.u[i] + du).clamp(0.0, v);
            self.e1[i] = e;
        }
        self.elapsed += dt;
        Some(JointMove::hold(self.u, dt))
    }
}

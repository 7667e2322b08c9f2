//! The closed loop a policy runs on a wire, host and device alike: the
//! table looked up by [`Approach`] (reversal memory, brackets, corrections,
//! the cycle guard), each of the first [`TWIN_MOVES`](ClosedLoop::TWIN_MOVES)
//! moves of a goal given by the policy's model run beside the wire
//! ([`Twin`]) where that model can follow the wire. `no_std`, no allocator:
//! `sma_rl`'s `PolicyController` and a device's standalone `RunToGoal`
//! (`sma_daq::device`) are this code.

use crate::lookup::{Actions, Approach, History, Nodes, PolicyInput, PolicyRef};
use crate::pulse::{Fast, Move};
use crate::twin::Twin;

/// The last move the twin gave: the strain it left, its aim, its direction.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Aimed {
    from: f64,
    aim: f64,
    heating: bool,
}

/// The closed loop of a policy on a wire ([module docs](self)).
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    approach: Approach,
    twin: Option<Twin>,
    tolerance: f64,
    /// Moves since the goal began.
    moves: u32,
    /// The voltage of the last move, V.
    last_v: Option<f64>,
    last_aim: Option<Aimed>,
    /// Consecutive twin moves that went less than [`CREEP`](Self::CREEP)
    /// of the way.
    creeps: u32,
    /// A twin move overshot this goal: the table's approach makes the
    /// rest of its moves, with the sensible heat alone, but for those after
    /// one that left the strain where it was (see `stalled`).
    overshot: bool,
    /// The strain measured at the goal's last decision.
    last_strain: Option<f64>,
    /// Whether the last move's forcing was lengthened by latent heat.
    latent_pending: bool,
    /// The decision's first part is done ([`observe`](Self::observe)).
    observed: bool,
    /// The share of the model's latent heat the wire shows, learned from
    /// the twin's lengthened moves (kept from goal to goal).
    latent_scale: f64,
}

impl ClosedLoop {
    /// Moves per goal given by the [`Twin`]; the table's [`Approach`] makes
    /// the rest (measured with policies on rigs they were not adapted to,
    /// docs/sim-to-real.md: 6 handed over to an approach that then crawled
    /// on flat branch tops; the rigs' own policies do the same with 6, 12
    /// or 30).
    pub const TWIN_MOVES: u32 = 12;
    /// A twin move that goes less than this fraction of the way it aimed
    /// creeps.
    pub const CREEP: f64 = 0.5;
    /// Largest stretch of a creeping step.
    pub const STRETCH: f64 = 2.0;
    /// A twin move whose forcing the latent heat lengthened and that went
    /// past its aim by more than the tolerance scales the latent heat the
    /// loop plans with by this (the wire shows less than its model); one
    /// that stopped short of the aim by as much, by [`LATENT_UP`](Self::LATENT_UP),
    /// up to the model's own. Measured on the rigs and the mismatched sim
    /// wire (docs/learning.md): 0.5 lets one bad move lose a wire's latent
    /// heat for many goals, 0.9 learns too slowly that a wire has none.
    pub const LATENT_DOWN: f64 = 0.7;
    /// See [`LATENT_DOWN`](Self::LATENT_DOWN).
    pub const LATENT_UP: f64 = 1.3;
    /// A device takes the wire to stand at the steady state of the voltage
    /// it holds (a start `settled` in [`begin`](Self::begin)) once its
    /// thermal state's square is within this fraction of the supply's
    /// `V²` from the voltage's square: after about 7 time constants of a
    /// step over the whole supply, a temperature within about 0.1 °C.
    pub const SETTLED: f64 = 1e-3;

    /// The loop with `twin` (`None`: the table's [`Approach`] alone).
    pub fn new(twin: Option<Twin>) -> Self {
        Self {
            approach: Approach::new(),
            twin,
            tolerance: 0.0005,
            moves: 0,
            last_v: None,
            last_aim: None,
            creeps: 0,
            overshot: false,
            last_strain: None,
            latent_pending: false,
            observed: false,
            latent_scale: 1.0,
        }
    }

    /// Whether the policy's model runs beside the wire.
    pub fn has_twin(&self) -> bool {
        self.twin.is_some()
    }

    /// The twin, if any.
    pub fn twin(&self) -> Option<&Twin> {
        self.twin.as_ref()
    }

    /// A goal begins, within `tolerance` (fraction), the wire measured at
    /// `strain` after `history`. `chained`: the wire was moved by nobody
    /// but this loop since its last move, so what it knows of the wire's
    /// state (reversal points, the twin's model) stays valid; otherwise the
    /// reversal memory restarts and the twin is placed on the major branch
    /// of the history's direction at `strain`. The offset of the twin
    /// carries over, but for a start placed on its major branch that is
    /// `settled`: the wire measured at the steady state of the history's
    /// last voltage ([`Twin::reach_held`]: that hold, where it ends, is
    /// the offset at the start).
    pub fn begin(
        &mut self,
        chained: bool,
        settled: bool,
        tolerance: f64,
        strain: f64,
        history: &History,
    ) {
        if !chained {
            self.approach.forget();
        }
        self.approach.begin(tolerance);
        self.tolerance = tolerance;
        if let Some(twin) = self.twin.as_mut() {
            if chained && twin.is_anchored() {
                // The last goal's last move, measured now.
                twin.observe(strain);
            } else if settled && history.major {
                twin.reach_held(history.heating, strain, history.last_voltage_v());
            } else {
                twin.reach(history.heating, strain);
            }
        }
        self.last_v = None;
        self.moves = 0;
        self.last_aim = None;
        self.creeps = 0;
        self.overshot = false;
        self.last_strain = None;
        self.observed = false;
    }

    /// The first half of a decision on the wire measured at `strain`
    /// towards `goal`: the twin is moved to where the last move left the
    /// wire (the offset that explains it) and that move is judged.
    /// [`act`](Self::act) does it first where it has not been done: a
    /// device splits its costliest work so (a decision in three polls, one
    /// of them this), the host calls `act` alone; the voltages are the same.
    pub fn observe(&mut self, strain: f64, goal: f64) {
        let Some(twin) = self.twin.as_mut() else {
            return;
        };
        twin.observe(strain);
        if let Some(last) = self.last_aim {
            self.judge(&last, strain, goal);
        }
        self.observed = true;
    }

    /// The voltage of the next move for the measured `input` (its `goal`
    /// is the goal), after `history`, under a supply of `v_max`.
    pub fn act<G: Nodes, T: Actions>(
        &mut self,
        table: &PolicyRef<'_, G, T>,
        input: &PolicyInput,
        history: &History,
        v_max: f64,
    ) -> f64 {
        self.moves += 1;
        let hint = self.twin_hint(input.strain, input.goal, v_max);
        let v = self
            .approach
            .voltage_with_hint(table, input, history, v_max, hint);
        if let Some(twin) = self.twin.as_mut() {
            twin.applied(v);
        }
        self.last_v = Some(v);
        v
    }

    /// The fast move that applies `hold_v`, the voltage [`act`](Self::act)
    /// just gave, from thermal state `thermal_v` (V), forcing with `max_v`
    /// at most: with the twin, its forcing lasts as long as the model's
    /// latent heat makes it ([`Twin::forcing_latent_s`],
    /// [`Fast::plan_latent`]).
    pub fn plan(&mut self, fast: &Fast, thermal_v: f64, hold_v: f64, max_v: f64) -> Move {
        let sensible = fast.plan(thermal_v, hold_v, max_v);
        self.latent_pending = false;
        match self.twin.as_mut() {
            Some(twin) if sensible.drive_s > 0.0 && !self.overshot => {
                let latent_s = self.latent_scale * twin.forcing_latent_s(sensible.drive_v);
                self.latent_pending = latent_s > 0.0;
                Fast::with_latent(sensible, latent_s)
            }
            _ => sensible,
        }
    }

    /// What the twin's last move, `last`, did: the wire measured at `strain`
    /// after it. Past the goal by more than the tolerance: the twin is done
    /// for this goal. A forcing lengthened by latent heat that went past its
    /// aim by more than the tolerance, or stopped short of it by as much,
    /// scales the latent heat planned with down or up
    /// ([`LATENT_DOWN`](Self::LATENT_DOWN)).
    fn judge(&mut self, last: &Aimed, strain: f64, goal: f64) {
        let tol = self.tolerance;
        let (past_goal, past_aim) = if last.heating {
            (strain - goal, strain - last.aim)
        } else {
            (goal - strain, last.aim - strain)
        };
        if past_goal > tol {
            self.overshot = true;
        }
        if self.latent_pending {
            if past_aim > tol {
                self.latent_scale *= Self::LATENT_DOWN;
            } else if past_aim < -tol {
                self.latent_scale = (self.latent_scale * Self::LATENT_UP).min(1.0);
            }
        }
    }

    /// The twin's move from `strain` towards `goal`, if it gives one.
    fn twin_hint(&mut self, strain: f64, goal: f64, v_max: f64) -> Option<f64> {
        if !self.observed {
            self.observe(strain, goal);
        }
        self.observed = false;
        self.twin.as_ref()?;
        // A model that has not brought the wire to the goal in this many
        // moves, or that took it past the goal, does not describe it here:
        // the table's approach, on all that was measured, takes over. Not
        // to crawl, though: a move that left the strain where it was (within
        // the tolerance) is the approach bracketing a flat reversal, where
        // its steps shrink to millivolts; the model's next move crosses it
        // (measured on the rigs, chained: firmware/README.md).
        let stalled = self
            .last_strain
            .is_some_and(|last| (strain - last).abs() < self.tolerance);
        self.last_strain = Some(strain);
        if (self.overshot && !stalled) || self.moves > Self::TWIN_MOVES {
            self.last_aim = None;
            return None;
        }
        // Aim a little short, as the table's moves do: an undershoot is
        // continued cheaply, an overshoot costs a reversal.
        let short = Approach::AIM * self.tolerance;
        let heating = strain < goal;
        let aim = if heating { goal - short } else { goal + short };
        let mut v = self.twin.as_mut()?.voltage_for(aim)?;
        // Creeping: a second move in a row of this direction that went less
        // than CREEP of the way the model said (the wire is less steep here
        // than its model, and each move creeps a hundredth of a per cent):
        // stretch the step by what it went, at most STRETCH times.
        if let Some(last) = self.last_aim {
            let went = (strain - last.from) / (last.aim - last.from);
            let creeping = last.heating == heating && went > 0.0 && went < Self::CREEP;
            if creeping && self.creeps >= 1 {
                let last_v = self.last_v.unwrap_or(0.0);
                let step = v * v - last_v * last_v;
                v = libm::sqrt(
                    (last_v * last_v + step / went.max(1.0 / Self::STRETCH))
                        .clamp(0.0, v_max * v_max),
                );
            }
            self.creeps = if creeping { self.creeps + 1 } else { 0 };
        }
        self.last_aim = Some(Aimed {
            from: strain,
            aim,
            heating,
        });
        Some(v)
    }
}

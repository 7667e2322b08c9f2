//! What is evaluated: the [`Controller`] trait and the learned policy as
//! one ([`PolicyController`]).

use crate::learn::second_of;
use crate::lookup::{Approach, History, PolicyInput};
use crate::plant::{Branch, Observation};
use crate::policy::Policy;
use crate::space::Discretisation;
use crate::twin::Twin;
use sma_policy::pulse::{self, Fast, Move};

/// How a controller's voltage becomes an action on the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Actuation {
    /// A plain hold of the plant's action period (the thesis' 15 s).
    Plain,
    /// A plain hold of this long, s (a controller with its own period).
    Every(f64),
    /// A fast move ([`sma_policy::pulse`]): forcing to the voltage's steady
    /// state, then the dwell.
    Fast(Fast),
}

impl Actuation {
    /// The move that applies `voltage_v` from thermal state `thermal_v`
    /// (V), with forcing up to `max_v`, on a plant whose action period is
    /// `plant_hold_s`.
    pub fn plan(&self, thermal_v: f64, voltage_v: f64, max_v: f64, plant_hold_s: f64) -> Move {
        match *self {
            Actuation::Plain => Move::hold(voltage_v, plant_hold_s),
            Actuation::Every(d) => Move::hold(voltage_v, d),
            Actuation::Fast(f) => f.plan(thermal_v, voltage_v, max_v),
        }
    }

    /// The thermal state after `mv` from `thermal_v`, V: followed through
    /// the move with the fast moves' time constant; for plain holds, the
    /// voltage held (their steady state, which a plain hold is taken to
    /// reach).
    pub fn relax(&self, thermal_v: f64, mv: &Move) -> f64 {
        match *self {
            Actuation::Fast(f) => mv
                .segments()
                .fold(thermal_v, |p, (v, d)| pulse::relax(p, v, d, f.tau_s)),
            _ => mv.hold_v,
        }
    }
}

/// Something that picks the voltage of the next action.
pub trait Controller {
    /// A short name for reports.
    fn name(&self) -> &'static str;
    /// How its voltages are applied (default: plain holds of the plant's
    /// action period).
    fn actuation(&self) -> Actuation {
        Actuation::Plain
    }
    /// Called once at the start of each case, with its goal tolerance
    /// (fraction), before [`begin`](Self::begin).
    fn set_tolerance(&mut self, _tolerance: f64) {}
    /// Called once at the start of each case.
    fn begin(&mut self, _goal: f64, _obs: &Observation, _history: &History) {}
    /// Cases are chained (each starts where the last ended, the wire moved
    /// by nobody else), so what the controller learned of the wire's state
    /// stays valid from case to case.
    fn set_chained(&mut self, _chained: bool) {}
    /// The voltage of the next action, given the last measurement, the
    /// history of the wire and the goal.
    fn act(&mut self, obs: &Observation, history: &History, goal: f64) -> f64;
}

/// The learned policy in closed loop: its table looked up by [`Approach`]
/// (reversal memory, correction of each move by the last one's measured
/// result, the cycle guard), each move given by the policy's model run
/// beside the wire ([`Twin`]) where that model can follow the wire.
pub struct PolicyController<'p> {
    policy: &'p Policy,
    disc: Discretisation,
    approach: Approach,
    tolerance: f64,
    chained: bool,
    twin: Option<Twin>,
    /// The voltage of the last move, V, for the twin to replay.
    last_v: Option<f64>,
    /// Moves since the case began.
    moves: u32,
    /// The last twin move: the strain it left, its aim, its direction.
    last_aim: Option<(f64, f64, bool)>,
    /// Consecutive twin moves that went less than [`CREEP`](Self::CREEP)
    /// of the way.
    creeps: u32,
}

impl<'p> PolicyController<'p> {
    /// Wraps a policy.
    pub fn new(policy: &'p Policy) -> Self {
        let disc = Discretisation {
            space: policy.space,
            strain_nodes: Vec::new(),
            second_nodes: Vec::new(),
            directional: policy.directional,
            goal_nodes: Vec::new(),
            exact_goals: true,
            action_voltages_v: Vec::new(),
        };
        Self {
            policy,
            disc,
            approach: Approach::new(),
            tolerance: policy.metadata.tolerance(),
            chained: false,
            twin: Twin::new(&policy.metadata.model, policy.metadata.hold_s),
            last_v: None,
            moves: 0,
            last_aim: None,
            creeps: 0,
        }
    }

    /// Moves per case given by the [`Twin`]; the table's [`Approach`] makes
    /// the rest (measured on the flexinol and dynalloy rigs: fewer cut off
    /// good approaches, more let a model that is wrong there run on).
    pub const TWIN_MOVES: u32 = 6;
    /// A twin move that goes less than this fraction of the way it aimed creeps.
    pub const CREEP: f64 = 0.5;
    /// Largest stretch of a creeping step.
    pub const STRETCH: f64 = 2.0;

    /// The table alone in closed loop ([`Approach`] without the [`Twin`]):
    /// what a device runs standalone, for comparison.
    pub fn table_only(mut self) -> Self {
        self.twin = None;
        self
    }
}

impl Controller for PolicyController<'_> {
    fn actuation(&self) -> Actuation {
        self.policy
            .metadata
            .fast
            .map_or(Actuation::Plain, Actuation::Fast)
    }

    fn name(&self) -> &'static str {
        if self.twin.is_some() {
            "policy"
        } else {
            "table"
        }
    }

    fn set_tolerance(&mut self, tolerance: f64) {
        self.tolerance = tolerance;
    }

    fn set_chained(&mut self, chained: bool) {
        self.chained = chained;
    }

    fn begin(&mut self, _goal: f64, obs: &Observation, history: &History) {
        // An unchained case starts from a state reached behind the
        // controller's back: what it knew of the wire's branches is void.
        if !self.chained {
            self.approach.forget();
        }
        self.approach.begin(self.tolerance);
        if let Some(twin) = self.twin.as_mut() {
            if self.chained && twin.is_anchored() {
                // The last case's last move, measured now.
                if let Some(v) = self.last_v {
                    twin.observe(v, obs.strain);
                }
                twin.chain();
            } else {
                let branch = if history.heating {
                    Branch::Heating
                } else {
                    Branch::Cooling
                };
                twin.reach(branch, obs.strain);
            }
        }
        self.last_v = None;
        self.moves = 0;
        self.last_aim = None;
        self.creeps = 0;
    }

    fn act(&mut self, obs: &Observation, history: &History, goal: f64) -> f64 {
        let input = PolicyInput {
            strain: obs.strain,
            second: second_of(&self.disc, obs),
            heating: history.heating,
            major: history.major,
            goal,
        };
        let v_max = self.policy.metadata.model.supply.max_voltage_v;
        self.moves += 1;
        let moves = self.moves;
        let hint = self.twin.as_mut().and_then(|twin| {
            if let Some(v) = self.last_v {
                twin.observe(v, obs.strain);
            }
            // A model that has not brought the wire to the goal in this
            // many moves does not describe it here: the table's approach,
            // on all that was measured, takes over.
            if moves > Self::TWIN_MOVES {
                return None;
            }
            // Aim a little short, as the table's moves do: an undershoot is
            // continued cheaply, an overshoot costs a reversal.
            let short = Approach::AIM * self.tolerance;
            let heating = obs.strain < goal;
            let aim = if heating { goal - short } else { goal + short };
            let mut v = twin.voltage_for(aim)?;
            // Creeping: a second move in a row of this direction that went
            // less than CREEP of the way the model said (the wire is less
            // steep here than its model, and each move creeps a hundredth
            // of a per cent): stretch the step by what it went, at most
            // STRETCH times.
            if let Some((from, to, was_heating)) = self.last_aim {
                let went = (obs.strain - from) / (to - from);
                let creeping = was_heating == heating && went > 0.0 && went < Self::CREEP;
                if creeping && self.creeps >= 1 {
                    let last = self.last_v.unwrap_or(0.0);
                    let step = v * v - last * last;
                    v = (last * last + step / went.max(1.0 / Self::STRETCH))
                        .clamp(0.0, v_max * v_max)
                        .sqrt();
                }
                self.creeps = if creeping { self.creeps + 1 } else { 0 };
            }
            self.last_aim = Some((obs.strain, aim, heating));
            Some(v)
        });
        let v =
            self.approach
                .voltage_with_hint(&self.policy.as_ref(), &input, history, v_max, hint);
        self.last_v = Some(v);
        v
    }
}

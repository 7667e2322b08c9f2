//! What is evaluated: the [`Controller`] trait and the learned policy as
//! one ([`PolicyController`]).

use crate::learn::second_of;
use crate::lookup::{History, PolicyInput};
use crate::plant::Observation;
use crate::policy::Policy;
use crate::space::Discretisation;
use sma_model::ModelConfig;
use sma_policy::image::ModelBlock;
use sma_policy::pulse::{self, Fast, Move};
use sma_policy::{ClosedLoop, Twin};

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
            Actuation::Fast(f) => pulse::relax_move(thermal_v, mv, f.tau_s),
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
    /// The move that applies `voltage_v`, the voltage [`act`](Self::act)
    /// just gave, from thermal state `thermal_v` (V) with forcing up to
    /// `max_v`, on a plant whose action period is `plant_hold_s`
    /// (default: [`Actuation::plan`] of its [`actuation`](Self::actuation)).
    fn plan(&mut self, thermal_v: f64, voltage_v: f64, max_v: f64, plant_hold_s: f64) -> Move {
        self.actuation()
            .plan(thermal_v, voltage_v, max_v, plant_hold_s)
    }
}

/// The learned policy in closed loop: [`sma_policy::ClosedLoop`], the code
/// a device's standalone run is too: its table looked up by [`Approach`](sma_policy::Approach)
/// (reversal memory, correction of each move by the last one's measured
/// result, the cycle guard), each of a goal's first moves given by the
/// policy's model run beside the wire ([`Twin`]) where that model can
/// follow the wire.
pub struct PolicyController<'p> {
    policy: &'p Policy,
    disc: Discretisation,
    closed: ClosedLoop,
    tolerance: f64,
    chained: bool,
}

/// The twin of the model `config`, as its policy's image carries it to a
/// device ([`ModelBlock`]): the tanh model on its wire (for a policy
/// learned on a measured density, the tanh constants fitted beside it);
/// `None` if the model cannot be built.
pub fn twin_of(config: &ModelConfig) -> Option<Twin> {
    ModelBlock::of_config(config).twin()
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
            closed: ClosedLoop::new(twin_of(&policy.metadata.model)),
            tolerance: policy.metadata.tolerance(),
            chained: false,
        }
    }

    /// The table alone in closed loop ([`Approach`](sma_policy::Approach) without the [`Twin`]),
    /// for comparison.
    pub fn table_only(mut self) -> Self {
        self.closed = ClosedLoop::new(None);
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
        if self.closed.has_twin() {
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
        // controller's back: what it knew of the wire's state is void, but
        // for where it stands, reached by a hold that ended settled (the
        // first case of a chain starts from a wire as it is).
        let settled = !self.chained;
        self.closed
            .begin(self.chained, settled, self.tolerance, obs.strain, history);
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
        self.closed
            .act(&self.policy.as_ref(), &input, history, v_max)
    }

    fn plan(&mut self, thermal_v: f64, voltage_v: f64, max_v: f64, plant_hold_s: f64) -> Move {
        match self.actuation() {
            Actuation::Fast(f) => self.closed.plan(&f, thermal_v, voltage_v, max_v),
            a => a.plan(thermal_v, voltage_v, max_v, plant_hold_s),
        }
    }
}

//! [`Budgeted`]: the rig of an adapt session, with its rig-time budget.

use sma_rl::plant::{Branch, Move, Observation, Plant};

use super::State;
use crate::plant::{AnyPlant, PlantError};

/// Why the rig refused or failed an action.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The hold would run past the budget.
    #[error("the rig-time budget is spent")]
    Budget,
    /// The plant failed.
    #[error(transparent)]
    Plant(#[from] PlantError),
}

/// What sees each sample of the rig, with the rig time used (a log, a
/// progress bar).
pub type Sink<'a> = Box<dyn FnMut(&Observation, f64) + 'a>;

/// A plant with a rig-time budget: it counts the rig time (device time) of
/// each phase, records every sample into the session's [`State`], and
/// refuses a hold that could end past the budget. The one place the budget
/// is held.
pub struct Budgeted<'a> {
    /// The rig.
    pub plant: AnyPlant,
    /// What the session did so far: rig time, actions, samples, iterations.
    pub state: State,
    budget_s: f64,
    /// A hold that would have run past the budget was refused.
    spent: bool,
    /// Device time and rig time used at this phase's first sample.
    anchor: Option<(f64, f64)>,
    /// Each sample, with the rig time used (a log, a progress bar).
    sink: Sink<'a>,
}

impl<'a> Budgeted<'a> {
    /// `plant` with a budget of `budget_s` device seconds, of which `state`
    /// (a fresh or a resumed session's) says how much is used; `sink` sees
    /// each sample.
    pub fn new(plant: AnyPlant, state: State, budget_s: f64, sink: Sink<'a>) -> Self {
        Self {
            plant,
            state,
            budget_s,
            spent: false,
            anchor: None,
            sink,
        }
    }

    /// The budget, device seconds.
    pub fn budget_s(&self) -> f64 {
        self.budget_s
    }

    /// Rig time left, s.
    pub fn left_s(&self) -> f64 {
        self.budget_s - self.state.rig_time_s
    }

    /// Whether a hold was refused for the budget.
    pub fn spent(&self) -> bool {
        self.spent
    }

    /// A new phase on the rig: its rig time counts from its first sample.
    pub fn new_phase(&mut self) {
        self.anchor = None;
    }

    fn note(&mut self, o: &Observation) {
        // Rig time counts the device time of each phase on the rig (the
        // record, each test: holds and the link's latency between them),
        // from the phase's first sample on, added to what earlier phases
        // and sessions used. The host's fitting and learning in between,
        // with the wire resting at 0 V, is not rig time (on a time-scaled
        // virtual device it would be thousands of device seconds).
        let state = &mut self.state;
        state.start_s.get_or_insert(o.time_s);
        let (t0, used0) = *self.anchor.get_or_insert((o.time_s, state.rig_time_s));
        state.rig_time_s = state.rig_time_s.max(used0 + (o.time_s - t0).max(0.0));
        // The position sensor's strain where the loop closes on an
        // estimate: the record refits on what was measured.
        let strain = o.position_strain.unwrap_or(o.strain);
        state
            .rows
            .push([o.time_s, o.voltage_v, o.temperature_c, strain]);
        state.electrical.push([
            o.measured_voltage_v.filter(|v| v.is_finite()),
            o.current_a.filter(|i| i.is_finite()),
        ]);
        (self.sink)(o, state.rig_time_s);
    }

    /// Whether a hold of `duration_s` fits in what is left of the budget
    /// (with a margin for the host's latency, which runs on the device
    /// clock too).
    pub fn fits(&self, duration_s: f64) -> bool {
        self.state.rig_time_s + duration_s * 1.02 + 0.5 <= self.budget_s
    }

    fn check(&mut self, duration_s: f64) -> Result<(), RigError> {
        if self.fits(duration_s) {
            Ok(())
        } else {
            self.spent = true;
            Err(RigError::Budget)
        }
    }

    /// Holds `voltage_v` for `duration_s` (a record's hold, not an action).
    pub fn hold_for(&mut self, voltage_v: f64, duration_s: f64) -> Result<Observation, RigError> {
        self.check(duration_s)?;
        let o = self.plant.hold_for(voltage_v, duration_s)?;
        self.note(&o);
        Ok(o)
    }
}

impl Plant for Budgeted<'_> {
    type Error = RigError;

    fn observe(&mut self) -> Result<Observation, RigError> {
        let o = self.plant.observe()?;
        self.note(&o);
        Ok(o)
    }

    fn apply(&mut self, voltage_v: f64) -> Result<Observation, RigError> {
        self.check(self.plant.hold_s())?;
        let o = self.plant.apply(voltage_v)?;
        self.state.rig_actions += 1;
        self.note(&o);
        Ok(o)
    }

    fn apply_move(
        &mut self,
        mv: &Move,
        samples: Option<&mut dyn FnMut(&Observation)>,
    ) -> Result<Observation, RigError> {
        self.check(mv.duration_s())?;
        let o = self.plant.apply_move(mv, samples)?;
        self.state.rig_actions += 1;
        self.note(&o);
        Ok(o)
    }

    fn reach(&mut self, _branch: Branch, _strain: f64) -> Result<Observation, RigError> {
        // The session chains its cases: it never resets the wire.
        self.observe()
    }

    fn hold_s(&self) -> f64 {
        self.plant.hold_s()
    }

    fn max_voltage_v(&self) -> f64 {
        self.plant.max_voltage_v()
    }

    fn strain_range(&self) -> (f64, f64) {
        self.plant.strain_range()
    }

    fn resistance_ohm(&self) -> f64 {
        self.plant.resistance_ohm()
    }

    fn actions(&self) -> u64 {
        self.plant.actions()
    }

    fn reset_actions(&self) -> u64 {
        self.plant.reset_actions()
    }

    fn guard(&self) -> f64 {
        self.plant.guard()
    }

    fn true_strain(&self) -> Option<f64> {
        self.plant.true_strain()
    }
}

//! The session's adapters to the learner's traits: [`Rig`], the plant with
//! the session's rig-time accounting and recording, and [`Cases`], the
//! observer that logs each test case.

use std::sync::atomic::Ordering;

use sma_rl::eval::{Case, CaseObserver, CaseResult};
use sma_rl::plant::{Branch, Move, Observation, Plant};

use super::State;
use crate::commands::plant::{AnyPlant, PlantError};
use crate::error::CliError;
use crate::log::Log;

/// The plant with the session's rig-time accounting and recording.
pub(super) struct Rig<'a> {
    pub(super) plant: AnyPlant,
    pub(super) state: &'a mut State,
    pub(super) budget_s: f64,
    pub(super) log: Option<Log>,
    pub(super) length_mm: f64,
    pub(super) bar: Option<indicatif::ProgressBar>,
    /// A hold that would have run past the budget was refused.
    pub(super) spent: bool,
    /// Device time and rig time used at this process's first sample.
    pub(super) anchor: Option<(f64, f64)>,
}

/// Why a rig session ended early.
#[derive(Debug, thiserror::Error)]
pub(super) enum RigError {
    #[error("the rig-time budget is spent")]
    Budget,
    #[error(transparent)]
    Plant(#[from] PlantError),
    #[error(transparent)]
    Cli(#[from] CliError),
}

impl Rig<'_> {
    fn note(&mut self, o: &Observation) -> Result<(), CliError> {
        // Rig time counts the device time of each phase on the rig (the
        // record, each test: holds and the link's latency between them),
        // from the phase's first sample on, added to what earlier phases
        // and sessions used. The host's fitting and learning in between,
        // with the wire resting at 0 V, is not rig time (on a time-scaled
        // virtual device it would be thousands of device seconds).
        self.state.start_s.get_or_insert(o.time_s);
        let (t0, used0) = *self.anchor.get_or_insert((o.time_s, self.state.rig_time_s));
        self.state.rig_time_s = self.state.rig_time_s.max(used0 + (o.time_s - t0).max(0.0));
        self.state
            .rows
            .push([o.time_s, o.voltage_v, o.temperature_c, o.strain]);
        if let Some(log) = &mut self.log {
            crate::observer::log_sample(log, o, self.length_mm)?;
        }
        if let Some(bar) = &self.bar {
            bar.set_position(self.state.rig_time_s as u64);
        }
        Ok(())
    }

    /// Whether a hold of `duration_s` fits in what is left of the budget
    /// (with a margin for the host's latency, which runs on the device
    /// clock too).
    pub(super) fn fits(&self, duration_s: f64) -> bool {
        self.state.rig_time_s + duration_s * 1.02 + 0.5 <= self.budget_s
    }

    pub(super) fn hold_for(
        &mut self,
        voltage_v: f64,
        duration_s: f64,
    ) -> Result<Observation, RigError> {
        if !self.fits(duration_s) {
            self.spent = true;
            return Err(RigError::Budget);
        }
        let o = self.plant.hold_for(voltage_v, duration_s)?;
        self.note(&o)?;
        Ok(o)
    }
}

impl Plant for Rig<'_> {
    type Error = RigError;

    fn observe(&mut self) -> Result<Observation, RigError> {
        let o = self.plant.observe()?;
        self.note(&o)?;
        Ok(o)
    }

    fn apply(&mut self, voltage_v: f64) -> Result<Observation, RigError> {
        let hold = self.plant.hold_s();
        if !self.fits(hold) {
            self.spent = true;
            return Err(RigError::Budget);
        }
        let o = self.plant.apply(voltage_v)?;
        self.state.rig_actions += 1;
        self.note(&o)?;
        Ok(o)
    }

    fn apply_move(
        &mut self,
        mv: &Move,
        samples: Option<&mut dyn FnMut(&Observation)>,
    ) -> Result<Observation, RigError> {
        if !self.fits(mv.duration_s()) {
            self.spent = true;
            return Err(RigError::Budget);
        }
        let o = self.plant.apply_move(mv, samples)?;
        self.state.rig_actions += 1;
        self.note(&o)?;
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

    fn true_strain(&self) -> Option<f64> {
        self.plant.true_strain()
    }
}

/// Logs each test case and stops on Ctrl-C or a spent budget.
pub(super) struct Cases<'a> {
    pub(super) log: &'a mut Option<Log>,
    pub(super) tolerance: f64,
    pub(super) iteration: usize,
}

impl CaseObserver for Cases<'_> {
    fn start(&mut self, _index: usize, case: &Case, obs: &Observation) {
        if let Some(log) = self.log.as_mut() {
            let _ = log.goal(obs.time_s, case.goal, self.tolerance);
        }
    }

    fn end(&mut self, index: usize, result: &CaseResult) -> bool {
        if let Some(log) = self.log.as_mut() {
            let _ = log.message(
                0.0,
                &crate::log::Episode {
                    episode: (self.iteration * 100_000 + index + 1) as u64,
                    goal_pct: result.goal_pct,
                    tolerance_pct: self.tolerance * 100.0,
                    actions: u64::from(result.actions),
                    success: result.success,
                    epsilon: 0.0,
                    settle_s: result.settle_s.filter(|s| s.is_finite()),
                    peak_temperature_c: Some(result.peak_temperature_c).filter(|t| t.is_finite()),
                },
            );
        }
        !crate::signals::stop_flag().load(Ordering::Relaxed)
    }
}

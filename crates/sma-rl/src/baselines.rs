//! The controllers an engineer would use instead of learning, run on the
//! same plant with the same evaluation.

use sma_model::{ModelConfig, TanhParams, ThermalModel};

use crate::eval::Controller;
use crate::lookup::History;
use crate::plant::Observation;

/// A PI(D) controller on strain error, in velocity form.
///
/// Each action: `V_k = V_{k−1} + K_p (e_k − e_{k−1}) + K_i e_k + K_d (e_k − 2e_{k−1} + e_{k−2})`,
/// with `e` the strain error in percent, clamped to the supply range. The
/// velocity form is its own anti-windup: the integrator *is* the clamped
/// output, so it never winds up beyond the supply limits.
///
/// Gains: the steepest part of a branch moves about 7.5 % strain per volt,
/// so `K_i = 0.1 V/%` corrects about three quarters of an error there in one
/// action without overshooting on the flatter minor loops; `K_p = 0.05 V/%`
/// damps; `K_d = 0`, since the plant settles within each action.
#[derive(Debug, Clone)]
pub struct Pid {
    /// Proportional gain, V per % strain.
    pub kp: f64,
    /// Integral gain, V per % strain per action.
    pub ki: f64,
    /// Derivative gain, V per % strain.
    pub kd: f64,
    /// Supply limit, V.
    pub max_voltage_v: f64,
    v: f64,
    e1: f64,
    e2: f64,
}

impl Pid {
    /// The default gains for a supply of `max_voltage_v`.
    pub fn new(max_voltage_v: f64) -> Self {
        Self {
            kp: 0.05,
            ki: 0.1,
            kd: 0.0,
            max_voltage_v,
            v: 0.0,
            e1: 0.0,
            e2: 0.0,
        }
    }
}

impl Controller for Pid {
    fn name(&self) -> &'static str {
        "pid"
    }

    fn begin(&mut self, goal: f64, obs: &Observation) {
        // Bumpless start from the voltage that holds the wire where it is.
        self.v = obs.voltage_v;
        self.e1 = (goal - obs.strain) * 100.0;
        self.e2 = self.e1;
    }

    fn act(&mut self, obs: &Observation, _history: &History, goal: f64) -> f64 {
        let e = (goal - obs.strain) * 100.0;
        let dv = self.kp * (e - self.e1) + self.ki * e + self.kd * (e - 2.0 * self.e1 + self.e2);
        self.v = (self.v + dv).clamp(0.0, self.max_voltage_v);
        self.e2 = self.e1;
        self.e1 = e;
        self.v
    }
}

/// Inverse-model feed-forward with a feedback trim.
///
/// The feed-forward inverts the model: for a goal above the measured strain,
/// the temperature at which the major heating branch (Eq. 12) reaches it,
/// else the major cooling branch (Eq. 11); then the voltage whose steady state
/// (Eq. 1) is that temperature. Minor loops are flatter than the major
/// branches, so after a reversal the wire falls short; the trim integrates
/// the remaining error (`gain` × error per action, limited to ±0.5 % strain)
/// into the goal given to the inverse.
#[derive(Debug, Clone)]
pub struct Inverse {
    tanh: TanhParams,
    thermal: ThermalModel,
    max_voltage_v: f64,
    /// Trim gain per action.
    pub gain: f64,
    trim: f64,
}

impl Inverse {
    /// The inverse of the model in `config` (the learner's model, which may
    /// differ from the plant's wire).
    pub fn new(config: &ModelConfig) -> Self {
        Self {
            tanh: config.tanh,
            thermal: config.wire.thermal(),
            max_voltage_v: config.supply.max_voltage_v,
            gain: 0.8,
            trim: 0.0,
        }
    }

    fn voltage_for(&self, strain: f64, heating: bool) -> f64 {
        let branch = |t: f64| {
            if heating {
                self.tanh.major_heating_strain(t)
            } else {
                self.tanh.major_cooling_strain(t)
            }
        };
        let (mut a, mut b) = (
            self.thermal.ambient_c,
            self.thermal.steady_state_c(self.max_voltage_v),
        );
        for _ in 0..60 {
            let m = 0.5 * (a + b);
            if branch(m) < strain { a = m } else { b = m }
        }
        self.thermal
            .voltage_for_steady_state(0.5 * (a + b))
            .unwrap_or(0.0)
            .min(self.max_voltage_v)
    }
}

impl Controller for Inverse {
    fn name(&self) -> &'static str {
        "inverse"
    }

    fn begin(&mut self, _goal: f64, _obs: &Observation) {
        self.trim = 0.0;
    }

    fn act(&mut self, obs: &Observation, _history: &History, goal: f64) -> f64 {
        let error = goal - obs.strain;
        if obs.voltage_v > 0.0 || self.trim != 0.0 {
            self.trim = (self.trim + self.gain * error).clamp(-0.005, 0.005);
        }
        let target = goal + self.trim;
        self.voltage_for(target, target > obs.strain)
    }
}

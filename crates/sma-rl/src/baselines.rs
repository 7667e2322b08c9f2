//! The controllers an engineer would use instead of learning, run on the
//! same plant with the same evaluation.

use sma_model::{Hysteresis, ModelConfig, TanhHysteresis, ThermalModel};

use crate::eval::{Actuation, Controller};
use crate::lookup::History;
use crate::plant::Observation;
use sma_policy::pulse::Fast;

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
    /// The control period, s; `None`: the plant's action period.
    pub period_s: Option<f64>,
    v: f64,
    e1: f64,
    e2: f64,
}

impl Pid {
    /// The default gains, rescaled for a control period of `period_s` on a
    /// wire of thermal time constant `tau_s`: the integral gain by
    /// [`FAST_KI_BOOST`](Self::FAST_KI_BOOST) `× period_s / tau_s` (at most
    /// 1: a period that long is a settled action), the proportional gain
    /// kept.
    pub fn with_period(max_voltage_v: f64, period_s: f64, tau_s: f64) -> Self {
        let mut pid = Self::new(max_voltage_v);
        pid.ki *= (Self::FAST_KI_BOOST * period_s / tau_s).min(1.0);
        pid.period_s = Some(period_s);
        pid
    }

    /// How much more integral gain a fast PID gets than the plain
    /// rescaling gives (tuned on the default wire, docs/learning.md).
    pub const FAST_KI_BOOST: f64 = 2.0;

    /// The default gains for a supply of `max_voltage_v`.
    pub fn new(max_voltage_v: f64) -> Self {
        Self {
            kp: 0.05,
            ki: 0.1,
            kd: 0.0,
            max_voltage_v,
            period_s: None,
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

    fn actuation(&self) -> Actuation {
        self.period_s.map_or(Actuation::Plain, Actuation::Every)
    }

    fn begin(&mut self, goal: f64, obs: &Observation, _history: &History) {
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
/// The controller carries its own copy of the model (tanh hysteresis with
/// its reversal memory, and the thermal model), fed with the temperatures it
/// commands, so it knows which branch the wire is on. For each action it
/// inverts that model: the temperature at which the model, moved from its
/// current state, reaches the (trimmed) goal, by bisection along the branch;
/// then the voltage whose steady state is that temperature. The trim
/// integrates the measured error (`gain` × error per action, limited to
/// ±0.5 % strain) into the goal given to the inverse, which absorbs a
/// mismatch between the model and the plant.
#[derive(Debug, Clone)]
pub struct Inverse {
    model: TanhHysteresis<16>,
    thermal: ThermalModel,
    max_voltage_v: f64,
    /// Trim gain per action.
    pub gain: f64,
    trim: f64,
    started: bool,
    overdrive: Option<Fast>,
}

impl Inverse {
    /// The same controller with an overdrive: each voltage applied as a
    /// fast move ([`sma_policy::pulse`]) with the model's time constant,
    /// the forcing at the supply limit or 0 V, then the dwell.
    pub fn with_overdrive(mut self) -> Self {
        self.overdrive = Some(Fast::for_tau(self.thermal.time_constant_s()));
        self
    }

    /// The inverse of the model in `config` (the controller's model, which
    /// may differ from the plant's wire).
    pub fn new(config: &ModelConfig) -> Self {
        Self {
            model: TanhHysteresis::new(config.tanh, config.wire.ambient_c),
            thermal: config.wire.thermal(),
            max_voltage_v: config.supply.max_voltage_v,
            gain: 0.5,
            trim: 0.0,
            started: false,
            overdrive: None,
        }
    }

    /// The steady-state temperature that moves the model to `strain`.
    fn temperature_for(&self, strain: f64) -> f64 {
        let here = self.model.temperature_c();
        let (lo, hi) = (
            self.thermal.ambient_c,
            self.thermal.steady_state_c(self.max_voltage_v),
        );
        let heating = strain > self.model.strain();
        let (a, b) = if heating {
            (here.max(lo), hi)
        } else {
            (lo, here.min(hi))
        };
        // Along the branch the model would follow from its current state.
        let probe = |t: f64| self.model.clone().update(t);
        sma_model::temperature_for_strain(probe, strain, a, b)
    }
}

impl Controller for Inverse {
    fn name(&self) -> &'static str {
        if self.overdrive.is_some() {
            "inverse-overdrive"
        } else {
            "inverse"
        }
    }

    fn actuation(&self) -> Actuation {
        self.overdrive.map_or(Actuation::Plain, Actuation::Fast)
    }

    fn begin(&mut self, _goal: f64, obs: &Observation, history: &History) {
        // The model's memory from the known history of the initial state.
        let hot = self.thermal.steady_state_c(self.max_voltage_v);
        if history.heating {
            self.model.reset_martensite(self.thermal.ambient_c);
        } else {
            self.model.reset_austenite(hot);
        }
        let t = self.thermal.steady_state_c(obs.voltage_v);
        self.model.update(t);
        self.trim = 0.0;
        self.started = false;
    }

    fn act(&mut self, obs: &Observation, _history: &History, goal: f64) -> f64 {
        if self.started {
            self.trim = (self.trim + self.gain * (goal - obs.strain)).clamp(-0.005, 0.005);
        }
        self.started = true;
        let t = self.temperature_for(goal + self.trim);
        let v = self
            .thermal
            .voltage_for_steady_state(t)
            .unwrap_or(0.0)
            .min(self.max_voltage_v);
        self.model.update(self.thermal.steady_state_c(v));
        v
    }
}

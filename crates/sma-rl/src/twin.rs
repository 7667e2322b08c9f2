//! The policy's model run beside the wire: an online correction of the
//! learned table on a wire the model does not describe exactly.
//!
//! A policy carries the model it was learned on (its `metadata.model`, for
//! a policy from `sma adapt` or `sma fit` the wire's fitted model). The
//! [`Twin`] replays on that model every voltage the controller applied
//! since the case began, from the state the wire was in, with one unknown:
//! a **power offset** `δ` (V², added to every applied `V²`) between model
//! and wire. Over one approach the model's error is mostly such an offset
//! (a transformation a degree or two away from where the fit put it, a
//! drifted coolant, a resistance a few per cent off) that changes little
//! from one move to the next.
//!
//! - After each move, `δ` is set so that the replay ends on the strain the
//!   wire measured (a bisection: the Preisach and tanh models are
//!   order-preserving, so more power throughout never gives less strain).
//! - The next move is the power whose replay with that `δ` ends on the aim
//!   (again a bisection): the model's own branch from the wire's own
//!   history, moved by what the wire just showed.
//!
//! The offset carries over from case to case (it belongs to the wire, not
//! to the state); a reset or a failed replay falls back on the table.

use sma_model::{LearnerHysteresis, ModelConfig};

use crate::plant::{Branch, Plant, SensorNoise, SimulatedPlant};

/// Bisection steps of each solve (the power range over 2^40).
const STEPS: u32 = 40;

/// The policy's model, replayed beside the wire.
#[derive(Debug, Clone)]
pub struct Twin {
    /// The model at the start of the current case.
    start: SimulatedPlant<LearnerHysteresis>,
    /// Voltages applied since the start, V.
    applied_v: Vec<f64>,
    /// Power offset between model and wire, V².
    offset_p: f64,
    /// Whether `start` describes the wire (reached, or chained from a case
    /// that did).
    anchored: bool,
    hold_s: f64,
    /// The wire's supply limit, V.
    v_max: f64,
}

impl Twin {
    /// Largest power offset, as a fraction of the supply's `V²` (a model
    /// further off than this is not corrected, it is wrong).
    pub const MAX_OFFSET: f64 = 0.5;

    /// The twin of the model `config` for actions of `hold_s`; `None` if
    /// the model cannot be built.
    pub fn new(config: &ModelConfig, hold_s: f64) -> Option<Self> {
        let v_max = config.supply.max_voltage_v;
        // The model is driven with the offset added: give it headroom.
        let mut model = *config;
        model.supply.max_voltage_v = v_max * (1.0 + Self::MAX_OFFSET).sqrt();
        let h = model.learner_hysteresis_value(model.wire.ambient_c).ok()?;
        let start = SimulatedPlant::new(&model, h, hold_s, SensorNoise::default(), 0).ok()?;
        Some(Self {
            start,
            applied_v: Vec::new(),
            offset_p: 0.0,
            anchored: false,
            hold_s,
            v_max,
        })
    }

    /// The case starts from `strain`, reached along `branch` by someone
    /// else (the model is placed there the same way).
    pub fn reach(&mut self, branch: Branch, strain: f64) {
        self.applied_v.clear();
        self.anchored = self.start.reach(branch, strain).is_ok();
    }

    /// The case starts where the last one ended.
    pub fn chain(&mut self) {
        if self.anchored {
            if let Some(end) = self.replay(None, self.offset_p) {
                self.start = end;
            } else {
                self.anchored = false;
            }
        }
        self.applied_v.clear();
    }

    /// The model after the moves so far (and `next_v`), under `offset_p`.
    fn replay(
        &self,
        next_v: Option<f64>,
        offset_p: f64,
    ) -> Option<SimulatedPlant<LearnerHysteresis>> {
        let mut m = self.start.clone();
        for &v in self.applied_v.iter().chain(next_v.iter()) {
            let p = (v * v + offset_p).max(0.0);
            m.hold_for(p.sqrt(), self.hold_s).ok()?;
        }
        Some(m)
    }

    fn strain_after(&self, next_v: Option<f64>, offset_p: f64) -> Option<f64> {
        self.replay(next_v, offset_p).map(|m| m.true_state().strain)
    }

    /// Notes that `voltage_v` was held and the wire then measured `strain`:
    /// the offset that explains it.
    pub fn observe(&mut self, voltage_v: f64, strain: f64) {
        if !self.anchored {
            return;
        }
        self.applied_v.push(voltage_v.clamp(0.0, self.v_max));
        let span = Self::MAX_OFFSET * self.v_max * self.v_max;
        let (mut lo, mut hi) = (-span, span);
        let (Some(s_lo), Some(s_hi)) = (self.strain_after(None, lo), self.strain_after(None, hi))
        else {
            self.anchored = false;
            return;
        };
        if strain <= s_lo {
            self.offset_p = lo;
            return;
        }
        if strain >= s_hi {
            self.offset_p = hi;
            return;
        }
        for _ in 0..STEPS {
            let mid = 0.5 * (lo + hi);
            match self.strain_after(None, mid) {
                Some(s) if s < strain => lo = mid,
                Some(_) => hi = mid,
                None => {
                    self.anchored = false;
                    return;
                }
            }
        }
        self.offset_p = 0.5 * (lo + hi);
    }

    /// The voltage whose hold, after the moves so far, brings the model
    /// (moved by the offset) to `aim`; `None` when the twin does not know
    /// the wire's state or `aim` is beyond what the supply reaches.
    pub fn voltage_for(&self, aim: f64) -> Option<f64> {
        if !self.anchored {
            return None;
        }
        let (mut lo, mut hi) = (0.0, self.v_max * self.v_max);
        let s_lo = self.strain_after(Some(0.0), self.offset_p)?;
        let s_hi = self.strain_after(Some(self.v_max), self.offset_p)?;
        if aim <= s_lo {
            return Some(0.0);
        }
        if aim >= s_hi {
            return Some(self.v_max);
        }
        for _ in 0..STEPS {
            let mid = 0.5 * (lo + hi);
            if self.strain_after(Some(mid.sqrt()), self.offset_p)? < aim {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some((0.5 * (lo + hi)).sqrt())
    }

    /// The current power offset, V².
    pub fn offset_p(&self) -> f64 {
        self.offset_p
    }

    /// Whether the twin knows the wire's state.
    pub fn is_anchored(&self) -> bool {
        self.anchored
    }
}

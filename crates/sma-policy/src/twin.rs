//! The policy's model run beside the wire: an online correction of the
//! learned table on a wire the model does not describe exactly. `no_std`,
//! no allocator: the host's `PolicyController` and a device's standalone
//! run use this same code ([`crate::closed::ClosedLoop`]).
//!
//! A policy carries the model it was learned on (its `metadata.model`, for
//! a policy from `sma adapt` or `sma fit` the wire's fitted model; in a
//! format-3 image, its model block: docs/policy-format.md). The [`Twin`]
//! follows the wire on that model through every voltage the controller
//! applies, with one unknown: a **power offset** `δ` (V², added to every
//! applied `V²`) between model and wire. Over an approach the model's error
//! is mostly such an offset (a transformation a degree or two away from
//! where the fit put it, a drifted coolant, a resistance a few per cent
//! off) that changes little from one move to the next.
//!
//! Each move is replayed as the settled hold it ends in
//! ([`Wire::settle`]): the hysteresis is rate-independent, so the end of a
//! hold needs no integration of the way there (one hysteresis update on
//! the thesis' model), which is what makes this affordable on a
//! microcontroller.
//!
//! - When the wire's strain after a move is measured ([`Twin::observe`]),
//!   `δ` is set so that the move, replayed from the model's state before
//!   it, ends on that strain (a bisection from the current `δ` towards the
//!   measurement: the models are order-preserving, so more power never
//!   gives less strain), and the model's state becomes the end of that
//!   replay: the model stands where the wire was measured, with the wire's
//!   own history of reversals.
//! - The next move is the power whose replay with that `δ` ends on the aim
//!   ([`Twin::voltage_for`], again a bisection).
//!
//! The offset carries over from move to move and from goal to goal (it
//! belongs to the wire, not to the state); a start from a state reached
//! behind the twin's back places the model on a major branch at the
//! measured strain ([`Twin::reach`]).

use sma_model::{Hysteresis, Wire};

/// Bisection steps of each solve (the range over 2^30: 4·10⁻⁹ V² of
/// offset and 7·10⁻⁹ V² of power on the thesis' 2.8 V supply).
pub const STEPS: u32 = 30;

/// A change of strain below this, fraction, is no change: a measurement
/// this close to what the current offset predicts keeps the offset (a
/// move along a flat part of a branch says nothing about it).
pub const SAME_STRAIN: f64 = 1e-7;

/// The hold with which [`Twin::reach`] places the model, s: long enough
/// to settle on any wire (e^-3600/τ).
const REACH_HOLD_S: f64 = 3600.0;

/// The policy's model, replayed beside the wire.
#[derive(Debug, Clone)]
pub struct Twin<H> {
    /// The model where the wire was last measured (or placed).
    wire: Wire<H>,
    /// The voltage applied since, V (not yet measured).
    pending_v: Option<f64>,
    /// Power offset between model and wire, V².
    offset_p: f64,
    /// Whether `wire` describes the wire.
    anchored: bool,
    /// The supply limit, V.
    v_max: f64,
}

impl<H: Hysteresis + Clone> Twin<H> {
    /// Largest power offset, as a fraction of the supply's `V²` (a model
    /// further off than this is not corrected, it is wrong).
    pub const MAX_OFFSET: f64 = 0.5;

    /// The twin of the model `wire` under a supply of `v_max`, not yet
    /// anchored (the first [`reach`](Self::reach) places it), offset 0.
    pub fn new(wire: Wire<H>, v_max: f64) -> Self {
        Self {
            wire,
            pending_v: None,
            offset_p: 0.0,
            anchored: false,
            v_max,
        }
    }

    /// The wire is at `strain`, reached along the major heating (`heating`)
    /// or cooling branch by someone else: the model is placed there the same
    /// way ([`Wire::reach`]); the offset is kept.
    pub fn reach(&mut self, heating: bool, strain: f64) {
        self.pending_v = None;
        self.anchored = self
            .wire
            .reach(heating, strain, self.v_max, REACH_HOLD_S)
            .is_ok();
    }

    /// Forgets the wire's state (the next [`reach`](Self::reach) places it
    /// again); the offset is kept.
    pub fn lose(&mut self) {
        self.pending_v = None;
        self.anchored = false;
    }

    /// Notes that `voltage_v` is being held (its result is measured by the
    /// next [`observe`](Self::observe)).
    pub fn applied(&mut self, voltage_v: f64) {
        if self.anchored {
            self.pending_v = Some(voltage_v.clamp(0.0, self.v_max));
        }
    }

    /// The model after a settled hold of `voltage_v` from where it stands,
    /// under `offset_p`.
    fn replay(&self, voltage_v: f64, offset_p: f64) -> Option<Wire<H>> {
        let mut m = self.wire.clone();
        let p = (voltage_v * voltage_v + offset_p).max(0.0);
        m.settle(libm::sqrt(p)).ok()?;
        Some(m)
    }

    fn strain_after(&self, voltage_v: f64, offset_p: f64) -> Option<f64> {
        self.replay(voltage_v, offset_p)
            .map(|m| m.hysteresis().strain())
    }

    /// The wire measured `strain` after the voltage last
    /// [`applied`](Self::applied): the offset that explains it, and the
    /// model moved there.
    pub fn observe(&mut self, strain: f64) {
        let Some(v) = self.pending_v.take() else {
            return;
        };
        if !(self.anchored && strain.is_finite()) {
            self.anchored = false;
            return;
        }
        match self.solve_offset(v, strain) {
            Some(offset_p) => self.offset_p = offset_p,
            None => {
                self.anchored = false;
                return;
            }
        }
        match self.replay(v, self.offset_p) {
            Some(end) => self.wire = end,
            None => self.anchored = false,
        }
    }

    /// The offset under which a hold of `voltage_v` ends on `strain`:
    /// searched from the current offset towards the measurement, clamped to
    /// [`MAX_OFFSET`](Self::MAX_OFFSET) of the supply's `V²`.
    fn solve_offset(&self, voltage_v: f64, strain: f64) -> Option<f64> {
        let span = Self::MAX_OFFSET * self.v_max * self.v_max;
        let now = self.offset_p.clamp(-span, span);
        let s_now = self.strain_after(voltage_v, now)?;
        if (strain - s_now).abs() <= SAME_STRAIN {
            return Some(now);
        }
        let up = strain > s_now;
        let bound = if up { span } else { -span };
        let s_bound = self.strain_after(voltage_v, bound)?;
        // Beyond what the bound reaches: the bound, if it goes any way
        // towards the measurement at all (else the branch is flat here).
        if (up && strain >= s_bound) || (!up && strain <= s_bound) {
            return Some(if (s_bound - s_now).abs() > SAME_STRAIN {
                bound
            } else {
                now
            });
        }
        let (mut lo, mut hi) = if up { (now, bound) } else { (bound, now) };
        for _ in 0..STEPS {
            let mid = 0.5 * (lo + hi);
            if self.strain_after(voltage_v, mid)? < strain {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some(0.5 * (lo + hi))
    }

    /// The voltage whose settled hold, from where the model stands, brings
    /// it (moved by the offset) to `aim`; `None` when the twin does not
    /// know the wire's state.
    pub fn voltage_for(&self, aim: f64) -> Option<f64> {
        if !self.anchored || self.pending_v.is_some() || !aim.is_finite() {
            return None;
        }
        let p_max = self.v_max * self.v_max;
        if aim <= self.strain_after(0.0, self.offset_p)? {
            return Some(0.0);
        }
        if aim >= self.strain_after(self.v_max, self.offset_p)? {
            return Some(self.v_max);
        }
        let (mut lo, mut hi) = (0.0, p_max);
        for _ in 0..STEPS {
            let mid = 0.5 * (lo + hi);
            if self.strain_after(libm::sqrt(mid), self.offset_p)? < aim {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some(libm::sqrt(0.5 * (lo + hi)))
    }

    /// The current power offset, V².
    pub fn offset_p(&self) -> f64 {
        self.offset_p
    }

    /// Whether the twin knows the wire's state.
    pub fn is_anchored(&self) -> bool {
        self.anchored
    }

    /// The model where it stands.
    pub fn model(&self) -> &Wire<H> {
        &self.wire
    }
}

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
//!   it, ends on that strain, and the model's state becomes the end of that
//!   replay: the model stands where the wire was measured, with the wire's
//!   own history of reversals.
//! - The next move is the power whose replay with that `δ` ends on the aim
//!   ([`Twin::voltage_for`]).
//!
//! Both follow, in closed form, from the temperature the move ends at
//! ([`TanhHysteresis::temperature_for_move`]: the tanh branch inverted,
//! loops closing on the way) and the power whose steady state that
//! temperature is, `(T − T∞) R(ξ, T) h A`. A strain no move of the model
//! reaches (beyond its saturation) moves the offset to its bound towards
//! it. A move of the twin costs about 50,000 instructions on the M4F (the
//! firmware's self-test, random aims), some 85,000 on the fits of `sma
//! adapt` (a phase-dependent resistance and a reversible slope against the
//! transformation).
//!
//! The offset carries over from move to move and from goal to goal (it
//! belongs to the wire, not to the state); a start from a state reached
//! behind the twin's back places the model on a major branch at the
//! measured strain ([`Twin::reach`]).

use sma_model::{Hysteresis, TANH_MEMORY, TanhHysteresis, Wire};

/// The hysteresis the twin runs: the tanh model of Eq. 11–12, whose moves
/// it inverts in closed form ([`TanhHysteresis::temperature_for_move`]).
/// A policy learned on a measured density carries its fitted tanh
/// constants too: host and device run this same model beside the wire.
pub type TwinHysteresis = TanhHysteresis<TANH_MEMORY>;

/// Steps of the sum over a move's transformation in
/// [`Twin::forcing_latent_s`].
pub const LATENT_STEPS: u32 = 8;

/// A change of strain below this, fraction, is no change (a move of the
/// model that changes its strain by less says nothing of the offset).
pub const SAME_STRAIN: f64 = 1e-7;

/// The policy's model, replayed beside the wire.
#[derive(Debug, Clone)]
pub struct Twin {
    /// The model where the wire was last measured (or placed).
    wire: Wire<TwinHysteresis>,
    /// The voltage applied since, V (not yet measured).
    pending_v: Option<f64>,
    /// Its settled hold under the current offset, once known (from
    /// [`voltage_for`](Self::voltage_for) when its answer was applied, or
    /// replayed for [`forcing_latent_s`](Self::forcing_latent_s)): the next
    /// [`observe`](Self::observe) starts from it.
    pending_end: Option<Wire<TwinHysteresis>>,
    /// The last answer of [`voltage_for`](Self::voltage_for) and where its
    /// settled hold ends.
    answer: Option<(f64, Wire<TwinHysteresis>)>,
    /// Power offset between model and wire, V².
    offset_p: f64,
    /// Whether `wire` describes the wire.
    anchored: bool,
    /// The supply limit, V.
    v_max: f64,
    /// The temperatures the supply holds the model between,
    /// [`Wire::temperature_span_c`] (fixed by the model and the supply:
    /// computed once, it is a bisection with a temperature-dependent
    /// resistance).
    span_c: (f64, f64),
}

impl Twin {
    /// Largest power offset, as a fraction of the supply's `V²` (a model
    /// further off than this is not corrected, it is wrong).
    pub const MAX_OFFSET: f64 = 0.5;

    /// The twin of the model `wire` under a supply of `v_max`, not yet
    /// anchored (the first [`reach`](Self::reach) places it), offset 0.
    pub fn new(wire: Wire<TwinHysteresis>, v_max: f64) -> Self {
        Self {
            span_c: wire.temperature_span_c(v_max),
            wire,
            pending_v: None,
            pending_end: None,
            answer: None,
            offset_p: 0.0,
            anchored: false,
            v_max,
        }
    }

    /// The wire is at `strain`, reached along the major heating (`heating`)
    /// or cooling branch by someone else: the model is placed there the
    /// same way as [`Wire::reach`] does (from full martensite at the
    /// coolant, or full austenite at the steady state of the supply limit,
    /// moved to where the branch reaches `strain`), the temperature in
    /// closed form ([`TanhHysteresis::temperature_for_move`]); a strain the
    /// branch does not reach within the supply places it at the nearer end
    /// (the coolant, or the supply's steady state). The offset is kept.
    pub fn reach(&mut self, heating: bool, strain: f64) {
        self.place(heating, strain);
    }

    /// [`reach`](Self::reach); whether the strain lies on the branch
    /// within what the supply holds (not at an end it lies beyond).
    fn place(&mut self, heating: bool, strain: f64) -> bool {
        self.lose();
        if !strain.is_finite() {
            return false;
        }
        let (cold, hot) = self.span_c;
        let shift = self.wire.physics().transformation_shift_c();
        let mut start = self.wire.clone();
        if heating {
            start.reset_martensite(cold);
        } else {
            start.reset_austenite(hot);
        }
        // Where the branch reaches the strain, within what the supply
        // holds; a strain past either end of that (a sensor's offset or
        // noise at a cold or fully hot wire) is placed at the end.
        let h = start.hysteresis();
        let mut on_branch = false;
        let t = match h.temperature_for_move(strain) {
            Some((t, _)) => {
                on_branch = true;
                t + shift
            }
            None if (strain > h.strain()) == heating => {
                if heating {
                    hot
                } else {
                    cold
                }
            }
            None => {
                if heating {
                    cold
                } else {
                    hot
                }
            }
        };
        start.settle_at(t.clamp(cold, hot), self.v_max, 0.0).ok();
        self.wire = start;
        self.anchored = true;
        on_branch && (cold..=hot).contains(&t)
    }

    /// [`reach`](Self::reach), the wire measured settled under a hold of
    /// `held_v`: where the strain lies on the branch, the offset becomes
    /// the one under which that hold ends there.
    pub fn reach_held(&mut self, heating: bool, strain: f64, held_v: f64) {
        let on_branch = self.place(heating, strain);
        if !(on_branch && held_v > 0.0 && held_v < self.v_max) {
            return;
        }
        let span = Self::MAX_OFFSET * self.v_max * self.v_max;
        let offset_p = Self::power_at(&self.wire) - held_v * held_v;
        if offset_p.abs() <= span {
            self.offset_p = offset_p;
        }
    }

    /// Forgets the wire's state (the next [`reach`](Self::reach) places it
    /// again); the offset is kept.
    pub fn lose(&mut self) {
        self.pending_v = None;
        self.pending_end = None;
        self.answer = None;
        self.anchored = false;
    }

    /// Notes that `voltage_v` is being held (its result is measured by the
    /// next [`observe`](Self::observe)).
    pub fn applied(&mut self, voltage_v: f64) {
        let answer = self.answer.take();
        self.pending_end = None;
        if self.anchored {
            let v = voltage_v.clamp(0.0, self.v_max);
            self.pending_v = Some(v);
            // The answer applied as it was: its end is known.
            self.pending_end = answer.filter(|(a, _)| *a == v).map(|(_, end)| end);
        }
    }

    /// The current offset within its bounds ([`MAX_OFFSET`](Self::MAX_OFFSET)
    /// of the supply's `V²`), V².
    fn offset_now(&self) -> f64 {
        let span = Self::MAX_OFFSET * self.v_max * self.v_max;
        self.offset_p.clamp(-span, span)
    }

    /// The end of the pending move's settled hold under the current
    /// offset, its temperature, °C (computed once: see `pending_end`).
    fn pending_end_c(&mut self) -> Option<f64> {
        if self.pending_end.is_none() {
            let v = self.pending_v?;
            self.pending_end = Some(self.replay(v, self.offset_now())?);
        }
        self.pending_end.as_ref().map(|m| m.state().temperature_c)
    }

    /// The model after a settled hold of `voltage_v` from where it stands,
    /// under `offset_p`.
    fn replay(&self, voltage_v: f64, offset_p: f64) -> Option<Wire<TwinHysteresis>> {
        let mut m = self.wire.clone();
        let p = (voltage_v * voltage_v + offset_p).max(0.0);
        m.settle(libm::sqrt(p)).ok()?;
        Some(m)
    }

    /// The power (`V²` plus the offset) whose steady state is where `m`
    /// stands: `(T − T∞) R(ξ, T) h A`, V² (the inverse of
    /// [`Wire::settle`]).
    fn power_at(m: &Wire<TwinHysteresis>) -> f64 {
        let st = m.state();
        let r = m.physics().resistance_ohm(
            m.params().resistance_ohm,
            st.phase_fraction,
            st.temperature_c,
        );
        (st.temperature_c - m.params().ambient_c) * r * m.thermal().conductance_w_per_k
    }

    /// The wire measured `strain` after the voltage last
    /// [`applied`](Self::applied): the offset that explains it, and the
    /// model moved there.
    pub fn observe(&mut self, strain: f64) {
        let cached = self.pending_end.take();
        self.answer = None;
        let Some(v) = self.pending_v.take() else {
            return;
        };
        if !(self.anchored && strain.is_finite()) {
            self.anchored = false;
            return;
        }
        match self.explain(v, strain, cached) {
            Some((end, offset_p)) => {
                self.wire = end;
                self.offset_p = offset_p;
            }
            None => self.anchored = false,
        }
    }

    /// Where a hold of `voltage_v` that the wire ended at `strain` leaves
    /// the model, and the offset under which it does, clamped to
    /// [`MAX_OFFSET`](Self::MAX_OFFSET) of the supply's `V²` (the model then
    /// settled under the bound). `cached`: the hold replayed under the
    /// current offset, if that is known already.
    fn explain(
        &self,
        voltage_v: f64,
        strain: f64,
        cached: Option<Wire<TwinHysteresis>>,
    ) -> Option<(Wire<TwinHysteresis>, f64)> {
        let span = Self::MAX_OFFSET * self.v_max * self.v_max;
        let now = self.offset_now();
        // The temperature the move must have ended at, in closed form, and
        // the power whose steady state that is.
        if let Some((t, h)) = self.wire.hysteresis().temperature_for_move(strain) {
            let mut end = self.wire.clone();
            end.place(h, t + self.wire.physics().transformation_shift_c());
            let offset_p = Self::power_at(&end) - voltage_v * voltage_v;
            if offset_p.abs() <= span {
                return Some((end, offset_p));
            }
            let bound = span.copysign(offset_p);
            return Some((self.replay(voltage_v, bound)?, bound));
        }
        // No move of the model reaches the strain (beyond its saturation):
        // the offset's bound towards it, if that moves the model at all
        // (else the branch is flat there and the offset is kept).
        let at_now = match cached {
            Some(m) => m,
            None => self.replay(voltage_v, now)?,
        };
        let s_now = at_now.hysteresis().strain();
        let bound = if strain > s_now { span } else { -span };
        let at_bound = self.replay(voltage_v, bound)?;
        // Only a bound that moves the model towards the strain measured
        // explains more of it (past saturation the reversible term may
        // move it away).
        let towards = (at_bound.hysteresis().strain() - s_now) * (strain - s_now).signum();
        Some(if towards > SAME_STRAIN {
            (at_bound, bound)
        } else {
            (at_now, now)
        })
    }

    /// The voltage whose settled hold, from where the model stands, brings
    /// it (moved by the offset) to `aim`; `None` when the twin does not
    /// know the wire's state.
    pub fn voltage_for(&mut self, aim: f64) -> Option<f64> {
        if !self.anchored || self.pending_v.is_some() || !aim.is_finite() {
            return None;
        }
        let p_max = self.v_max * self.v_max;
        // The temperature the move must end at, in closed form, and the
        // power whose steady state that is.
        let at = match self.wire.hysteresis().temperature_for_move(aim) {
            Some((t, h)) => {
                let mut at = self.wire.clone();
                at.place(h, t + self.wire.physics().transformation_shift_c());
                at
            }
            // No move of the model reaches the aim: the supply's end
            // towards it.
            None if aim > self.wire.hysteresis().strain() => return Some(self.v_max),
            None => return Some(0.0),
        };
        let p = Self::power_at(&at) - self.offset_p;
        let v = libm::sqrt(p.clamp(0.0, p_max));
        // Within the supply, the move's settled hold ends there.
        if (0.0..=p_max).contains(&p) {
            self.answer = Some((v, at));
        }
        Some(v)
    }

    /// The time the transformation of the move just
    /// [`applied`](Self::applied) adds to its forcing with `drive_v`, s
    /// (see [`pulse::Fast::plan_latent`](crate::pulse::Fast::plan_latent)):
    /// on the model, from where it stands to where the move's settled hold
    /// ends, the phase change `Δξ` absorbs `L m Δξ` (J), supplied at the
    /// forcing's margin over the wire's losses, `G (T_u − T)` with `T_u`
    /// the drive's steady temperature; summed over
    /// [`LATENT_STEPS`] steps of the way. 0 without latent heat, without a
    /// pending move, or for a drive that does not lead the way the move
    /// goes.
    pub fn forcing_latent_s(&mut self, drive_v: f64) -> f64 {
        if self.pending_v.is_none() {
            return 0.0;
        }
        let w = &self.wire;
        let (params, physics) = (w.params(), w.physics());
        let latent_j = params.density_kg_per_m3 * params.volume_m3() * physics.latent_heat_j_per_kg;
        let g = w.thermal().conductance_w_per_k;
        if !(latent_j > 0.0 && g > 0.0) {
            return 0.0;
        }
        let t0 = w.state().temperature_c;
        let Some(t1) = self.pending_end_c() else {
            return 0.0;
        };
        let w = &self.wire;
        let (params, physics) = (w.params(), w.physics());
        let shift = physics.transformation_shift_c();
        let drive_p = (drive_v * drive_v + self.offset_p).max(0.0);
        let step = (t1 - t0) / f64::from(LATENT_STEPS);
        let mut h = w.hysteresis().clone();
        let mut x = h.phase_fraction();
        let mut sum = 0.0;
        // The model moved along the way in equal steps (two exponentials
        // in all: `TanhHysteresis::sweep`).
        h.sweep(step, LATENT_STEPS, |_, h| {
            let x_new = h.phase_fraction();
            let mid = h.temperature_c() + shift - 0.5 * step;
            let r = physics.resistance_ohm(params.resistance_ohm, 0.5 * (x + x_new), mid);
            // The drive's margin over the losses, in its direction, °C; a
            // step without any makes the whole sum void.
            let margin = (params.ambient_c + drive_p / (r * g) - mid) * step.signum();
            sum += if margin > 0.0 {
                (x_new - x).abs() / margin
            } else {
                f64::NAN
            };
            x = x_new;
        });
        if sum.is_nan() {
            return 0.0;
        }
        let s = latent_j / g * sum;
        if s.is_finite() { s } else { 0.0 }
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
    pub fn model(&self) -> &Wire<TwinHysteresis> {
        &self.wire
    }
}

//! The closed-loop [`Approach`] to a goal: the table proposes, the
//! measured response of the wire (bracketed between reversal points)
//! decides.

use super::{Actions, CycleGuard, History, Nodes, PolicyInput, PolicyRef};

/// A closed-loop approach to a goal with a policy table: the learned
/// table proposes, the measured response of the wire decides.
///
/// A table learned on a model is an inverse of that model. On a wire the
/// model does not describe exactly, its move lands beside the goal, and a
/// table alone then repeats the miss or cycles between two misses until the
/// action limit. `Approach` closes the loop with what every SMA wire has,
/// whatever its model: under a settled hold its strain is a monotone
/// function of the electrical power `P = V²` along a branch, and the
/// hysteresis has **return-point memory** (a branch that reverses at a point
/// comes back to the previous reversal point, and a loop closes there).
///
/// - It keeps the wire's reversal points in `(P, strain)` as it moves them
///   (a small stack, as the hysteresis model does in temperature), so every
///   move has a **bracket**: heating from the current point, the strain rises
///   monotonically to the previous maximum (or to saturation at the supply
///   limit); reversing, it falls monotonically back to the point where this
///   branch began. The goal lies in one such bracket, found by walking out
///   through closed loops.
/// - Inside the bracket the next power is, in this order: the interpolation
///   between measured points of this branch around the goal (regula falsi);
///   the **table's answer** (the learned policy, asked for the goal plus an
///   integral correction per direction, interpolated between goal nodes
///   with [`PolicyRef::lookup_interpolated`]) when it lies inside; else the
///   shape of a branch leaving a reversal point, flat at first (`ΔP ∝
///   √Δstrain`). Every guess stays [`MARGIN`](Self::MARGIN) inside the
///   bracket, so each move shrinks it: no cycle, no run to the action limit.
/// - Moves aim [`AIM`](Self::AIM) of the tolerance short of the goal on the
///   side the wire comes from: a small undershoot is continued cheaply, an
///   overshoot costs a reversal.
/// - A measurement that contradicts the memory (a drifting coolant, a wire
///   that is not quite rate-independent) resets it to the saturation bounds,
///   which always hold.
///
/// The memory of reversal points carries over from goal to goal (the wire
/// keeps its history); the corrections start afresh with each goal. `no_std`,
/// a few hundred bytes of state: the firmware runs this same loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    correction: [f64; 2],
    /// Reversal points `(P, strain)`, oldest first; the current branch
    /// starts at the last one (or at a saturation when there is none).
    rev: [(f64, f64); Approach::DEPTH],
    n_rev: usize,
    /// Measured points of the current branch after its start.
    pts: [(f64, f64); Approach::POINTS],
    n_pts: usize,
    /// Direction of the current branch (true: heating), if known.
    dir: Option<bool>,
    /// The current point.
    cur: (f64, f64),
    last: Option<Move>,
    /// Moves since [`begin`](Self::begin).
    moves: u32,
    tolerance: f64,
    guard: CycleGuard,
}

/// The last move, to learn from when its result is measured.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Move {
    heating: bool,
    aim: f64,
    table: bool,
}

impl Default for Approach {
    fn default() -> Self {
        Self::new()
    }
}

impl Approach {
    /// Fraction of a table move's miss by which its direction's correction moves.
    pub const GAIN: f64 = 0.8;
    /// Largest correction, strain fraction (1 %).
    pub const MAX_CORRECTION: f64 = 0.01;
    /// How far short of the goal a move aims, as a fraction of the tolerance.
    pub const AIM: f64 = 0.3;
    /// How far inside its bracket every guess stays, as a fraction of it.
    pub const MARGIN: f64 = 0.05;
    /// Reversal points remembered (the outermost are dropped beyond).
    pub const DEPTH: usize = 8;
    /// Measured points kept per branch.
    pub const POINTS: usize = 6;
    /// How far a measurement may fall outside what the memory allows
    /// before the memory is reset (strain fraction, 0.03 %: sensor noise
    /// and a slowly drifting coolant stay inside).
    pub const SLACK: f64 = 0.0003;

    /// No memory, no corrections.
    pub const fn new() -> Self {
        Self {
            correction: [0.0; 2],
            rev: [(0.0, 0.0); Approach::DEPTH],
            n_rev: 0,
            pts: [(0.0, 0.0); Approach::POINTS],
            n_pts: 0,
            dir: None,
            cur: (0.0, 0.0),
            last: None,
            moves: 0,
            tolerance: 0.0,
            guard: CycleGuard::new(),
        }
    }

    /// Starts the approach to a new goal within `tolerance` (fraction). The
    /// memory of the wire is kept: call [`forget`](Self::forget) when the
    /// wire was moved by something else (a reset to an initial state).
    pub fn begin(&mut self, tolerance: f64) {
        // A correction belongs to the part of the loop where it was learned.
        self.correction = [0.0; 2];
        self.last = None;
        self.moves = 0;
        self.tolerance = if tolerance.is_finite() {
            tolerance.max(0.0)
        } else {
            0.0
        };
        self.guard.reset();
    }

    /// Forgets the wire's reversal points (its state changed behind our back).
    pub fn forget(&mut self) {
        self.n_rev = 0;
        self.n_pts = 0;
        self.dir = None;
        self.last = None;
    }

    /// The saturation a branch of direction `heating` ends at.
    fn saturation(heating: bool, p_max: f64, range: (f64, f64)) -> (f64, f64) {
        if heating {
            (p_max, range.1)
        } else {
            (0.0, range.0)
        }
    }

    /// Notes the measured result `(p, strain)` of the last move.
    fn note(&mut self, p: f64, strain: f64, p_max: f64, range: (f64, f64)) {
        let Some(m) = self.last.take() else {
            // A first measurement: the current point, direction from history.
            self.cur = (p, strain);
            return;
        };
        if m.table {
            let miss = strain - m.aim;
            let d = usize::from(!m.heating);
            self.correction[d] = (self.correction[d] - Self::GAIN * miss)
                .clamp(-Self::MAX_CORRECTION, Self::MAX_CORRECTION);
        }
        match self.dir {
            Some(d) if d == m.heating => {
                // Continuing: close the loops the move went past (wiping out).
                while self.n_rev >= 2 {
                    let end = self.rev[self.n_rev - 2];
                    let past = if m.heating { p >= end.0 } else { p <= end.0 };
                    if !past {
                        break;
                    }
                    self.n_rev -= 2;
                    self.n_pts = 0;
                }
                if self.n_pts == Self::POINTS {
                    self.pts.copy_within(1.., 0);
                    self.n_pts -= 1;
                }
                self.pts[self.n_pts] = self.cur;
                self.n_pts += 1;
            }
            Some(_) => {
                // A reversal at the current point.
                if self.n_rev == Self::DEPTH {
                    self.rev.copy_within(2.., 0);
                    self.n_rev -= 2;
                }
                self.rev[self.n_rev] = self.cur;
                self.n_rev += 1;
                self.n_pts = 0;
            }
            None => {}
        }
        self.dir = Some(m.heating);
        self.cur = (p, strain);
        // Check the measurement against the bracket it had to fall in.
        let start = if self.n_rev >= 1 {
            self.rev[self.n_rev - 1]
        } else {
            Self::saturation(!m.heating, p_max, range)
        };
        let end = if self.n_rev >= 2 {
            self.rev[self.n_rev - 2]
        } else {
            Self::saturation(m.heating, p_max, range)
        };
        let (lo, hi) = if m.heating {
            (start.1, end.1)
        } else {
            (end.1, start.1)
        };
        if strain < lo - Self::SLACK || strain > hi + Self::SLACK {
            self.n_rev = 0;
            self.n_pts = 0;
        }
    }

    /// The bracket a move of direction `heating` towards `goal` lies in:
    /// the near end, the far end, whether the near end is a reversal the
    /// move leaves (a flat start), and whether the branch's measured points
    /// apply.
    fn bracket(
        &self,
        heating: bool,
        goal: f64,
        p_max: f64,
        range: (f64, f64),
    ) -> ((f64, f64), (f64, f64), bool, bool) {
        let reversing = self.dir.is_some_and(|d| d != heating);
        // The chain of points the move's branch runs through: for a
        // reversal, the start of the current branch, then every second
        // reversal point outwards; for a continuation, the current branch's
        // end, then outwards.
        let mut near = self.cur;
        let mut k = if reversing {
            self.n_rev as isize - 1
        } else {
            self.n_rev as isize - 2
        };
        let mut first = true;
        loop {
            let far = if k >= 0 {
                self.rev[k as usize]
            } else {
                Self::saturation(heating, p_max, range)
            };
            let inside = if heating {
                goal <= far.1
            } else {
                goal >= far.1
            };
            if inside || k < 0 {
                return (near, far, reversing && first, !reversing && first);
            }
            near = far;
            k -= 2;
            first = false;
        }
    }

    /// Whether `q` lies strictly between the bracket's ends (or is its
    /// near end), by power.
    fn interior(q: &(f64, f64), near: (f64, f64), far: (f64, f64)) -> bool {
        (q.0 - near.0) * (far.0 - q.0) > 0.0 || *q == near
    }

    /// The power at `aim` along a branch that leaves the reversal `r` for
    /// `far`: s = s_R + (s_E − s_R) u^κ, u = (P − P_R)/(P_E − P_R), κ from
    /// the measured point of this branch nearest the aim (κ = 2, a smooth
    /// density's reversal, before any; none for a flat start without one).
    fn along_reversal_branch(
        &self,
        r: (f64, f64),
        near: (f64, f64),
        far: (f64, f64),
        measured: &[(f64, f64)],
        aim: f64,
        flat_start: bool,
    ) -> Option<f64> {
        let span_s = far.1 - r.1;
        let span_p = far.0 - r.0;
        if span_s.abs() <= 1e-12 || span_p.abs() <= 1e-12 {
            return None;
        }
        let mut kappa: Option<f64> = None;
        let mut best = f64::INFINITY;
        for q in measured.iter().chain(core::iter::once(&self.cur)) {
            if *q == r || !Self::interior(q, near, far) {
                continue;
            }
            let u = (q.0 - r.0) / span_p;
            let f = ((q.1 - r.1) / span_s).max(0.01);
            if u > 0.0 && u < 1.0 && f < 1.0 {
                let k = (libm::log(f) / libm::log(u)).clamp(1.0, 8.0);
                let dist = (q.1 - aim).abs();
                if dist < best {
                    best = dist;
                    kappa = Some(k);
                }
            }
        }
        let f_aim = ((aim - r.1) / span_s).clamp(0.0, 1.0);
        match kappa {
            Some(k) => Some(r.0 + span_p * libm::pow(f_aim, 1.0 / k)),
            None if !flat_start => Some(r.0 + span_p * libm::pow(f_aim, 0.5)),
            None => None,
        }
    }

    /// The power at `aim` on a major branch: interpolated between the
    /// measured points that bracket it.
    fn between_points(
        &self,
        heating: bool,
        near: (f64, f64),
        far: (f64, f64),
        measured: &[(f64, f64)],
        aim: f64,
    ) -> Option<f64> {
        let mut below = near;
        let mut above = far;
        for &q in measured.iter().chain(core::iter::once(&self.cur)) {
            if !Self::interior(&q, near, far) {
                continue;
            }
            let near_side = if heating { q.1 <= aim } else { q.1 >= aim };
            if near_side {
                if (q.0 - near.0).abs() >= (below.0 - near.0).abs() {
                    below = q;
                }
            } else if (q.0 - near.0).abs() <= (above.0 - near.0).abs() {
                above = q;
            }
        }
        (above != far && (above.1 - below.1).abs() > 1e-9)
            .then(|| below.0 + (aim - below.1) / (above.1 - below.1) * (above.0 - below.0))
    }

    /// The next voltage for the measured `input` (its `goal` is the goal),
    /// after `history`, under a supply of `v_max`.
    pub fn voltage<G: Nodes, T: Actions>(
        &mut self,
        policy: &PolicyRef<'_, G, T>,
        input: &PolicyInput,
        history: &History,
        v_max: f64,
    ) -> f64 {
        self.voltage_with_hint(policy, input, history, v_max, None)
    }

    /// [`voltage`](Self::voltage), with `hint_v`: a model's answer for the
    /// move (on the host, the policy's model run beside the wire, see
    /// `crate::twin`). When given it is the move, in place of the table's,
    /// the measured points' and the bracket's answers; the memory of
    /// reversal points and the cycle guard go on as without it, so a
    /// later move without a hint (the model lost track) starts from all
    /// that was measured.
    pub fn voltage_with_hint<G: Nodes, T: Actions>(
        &mut self,
        policy: &PolicyRef<'_, G, T>,
        input: &PolicyInput,
        history: &History,
        v_max: f64,
        hint_v: Option<f64>,
    ) -> f64 {
        if !(input.strain.is_finite() && input.goal.is_finite() && v_max > 0.0) {
            self.last = None;
            return 0.0;
        }
        let p_max = v_max * v_max;
        let ns = policy.strain_nodes.count();
        let range = if ns > 0 {
            (
                policy.strain_nodes.node(0),
                policy.strain_nodes.node(ns - 1),
            )
        } else {
            (0.0, 0.05)
        };
        let last_v = history.last_voltage_v().clamp(0.0, v_max);
        self.note(last_v * last_v, input.strain, p_max, range);
        if self.dir.is_none() {
            self.dir = Some(history.heating);
        }
        let heating = input.strain < input.goal;
        let short = Self::AIM * self.tolerance;
        let aim = if heating {
            input.goal - short
        } else {
            input.goal + short
        };
        let (near, far, flat_start, own_points) = self.bracket(heating, aim, p_max, range);
        let (lo_p, hi_p) = if near.0 <= far.0 {
            (near.0, far.0)
        } else {
            (far.0, near.0)
        };
        let margin = Self::MARGIN * (hi_p - lo_p);
        let inside = |p: f64| p > lo_p + margin && p < hi_p - margin;
        // The branch the move runs along leaves a reversal point (flat at
        // first) when the move reverses, or when it continues a branch that
        // began at a remembered reversal; a branch from a saturation is a
        // major branch.
        let start = if flat_start {
            Some(self.cur)
        } else if own_points && self.n_rev >= 1 {
            Some(self.rev[self.n_rev - 1])
        } else {
            None
        };
        let measured = if own_points {
            &self.pts[..self.n_pts]
        } else {
            &self.pts[..0]
        };
        let hint_p = hint_v.filter(|v| v.is_finite()).map(|v| {
            let v = v.clamp(0.0, v_max);
            v * v
        });
        let mut from_table = false;
        let mut guess = if hint_p.is_some() {
            hint_p
        } else if let Some(r) = start.filter(|_| own_points || flat_start) {
            self.along_reversal_branch(r, near, far, measured, aim, flat_start)
        } else if own_points {
            self.between_points(heating, near, far, measured, aim)
        } else {
            None
        };
        // The table, asked for the corrected aim, where the wire's own
        // measurements do not decide.
        if guess.is_none() {
            // The first move of an approach asks the table exactly as it was
            // learned (the goal, its nearest node); later ones ask for the
            // corrected aim, interpolated between goal nodes.
            let first_move = self.moves == 0;
            let v = if first_move {
                policy.lookup(input)
            } else {
                let asked = PolicyInput {
                    goal: aim + self.correction[usize::from(!heating)],
                    ..*input
                };
                policy.lookup_interpolated(&asked)
            }
            .clamp(0.0, v_max);
            if inside(v * v) {
                guess = Some(v * v);
                from_table = true;
            }
        }
        // Else the bracket's shape: flat leaving a reversal, else linear.
        let p = guess.unwrap_or_else(|| {
            let span = far.1 - near.1;
            let f = if span.abs() > 1e-12 {
                ((aim - near.1) / span).clamp(0.0, 1.0)
            } else {
                0.5
            };
            let f = if flat_start { libm::sqrt(f) } else { f };
            near.0 + f * (far.0 - near.0)
        });
        // A model's answer is taken as it is: it knows the branch's shape
        // better than the bracket's margin does.
        let p = if hint_p.is_some() {
            p
        } else {
            p.clamp(lo_p + margin, hi_p - margin)
        };
        let v = libm::sqrt(p.clamp(0.0, p_max));
        let mv = Move {
            heating,
            aim,
            table: from_table,
        };
        self.guarded(policy.state_cell(input), v, last_v, v_max, mv)
    }

    /// `v`, unless the cycle guard sees a cycle (the same state `cell`
    /// asking for the same voltage, to 1 mV): then its memory and the
    /// approach's restart and the move saturates away from `last_v` (0 V
    /// after the supply limit, else the limit). The move is remembered for
    /// the next measurement's check.
    fn guarded(&mut self, cell: usize, v: f64, last_v: f64, v_max: f64, mv: Move) -> f64 {
        let key = cell
            .wrapping_mul(8191)
            .wrapping_add(libm::round(v * 1000.0) as usize);
        if self.guard.revisit(key) {
            self.guard.reset();
            self.forget();
            return if last_v >= v_max { 0.0 } else { v_max };
        }
        self.last = Some(mv);
        self.moves = self.moves.saturating_add(1);
        v
    }
}

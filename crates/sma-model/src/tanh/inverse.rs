//! The inverse of a move: the temperature a monotone move from the current
//! state must end at to reach a strain, in closed form on each branch.

use super::{TanhHysteresis, TanhPoint};
use crate::hysteresis::Hysteresis;

/// Most Newton steps for the reversible strain term `s_h (T − T_mid)` (it
/// depends on the temperature sought); they stop after a step below
/// 10⁻⁵ °C (the error then far below 10⁻⁹ °C), in one or two steps for a
/// fitted wire.
const PASSES: usize = 8;

/// Most Newton steps from the branch's centre (see `solve`): they approach
/// the crossing from one side, a few degrees a step in the logistic's
/// tail (11 for a crossing 21 °C below the centre on `sma adapt --rig
/// flexinol`'s fit).
const CENTRE_PASSES: usize = 16;

/// The search of a move where the closed form does not hold: its steps
/// and how far it looks, °C.
const SEARCH_STEP_C: f64 = 10.0;
const SEARCH_SPAN_C: f64 = 200.0;
const SEARCH_ITERATIONS: usize = 30;

impl<const CAP: usize> TanhHysteresis<CAP> {
    /// The temperature, °C, at which one monotone move from the current
    /// state (heating if `strain` is above the current strain, else
    /// cooling) ends on `strain`, and the model there; `None` if the move
    /// never reaches it (beyond saturation, or along a flat branch).
    ///
    /// On a branch from `a` towards its closing point `b` the phase
    /// fraction is `x = x_a + (x_b − x_a) (f(T) − f_a) / (f_b − f_a)` with
    /// `f` the major branch's logistic of the move's direction (Eq. 11–12),
    /// so `f(T)`, and from it `T = ct + logit(f) / (2 a_h)`, follow from the
    /// fraction the strain asks for. A move that passes `b` closes the loop
    /// (return-point memory) and continues on the branch beyond, which is
    /// solved the same way. The answer is checked by the move itself (one
    /// [`update`](Hysteresis::update)): the model returned is that move's.
    ///
    /// ```
    /// use sma_model::{Hysteresis, TanhHysteresis, TanhParams};
    ///
    /// let mut h = TanhHysteresis::<16>::new(TanhParams::default(), 21.0);
    /// h.update(70.0);
    /// h.update(52.0); // inside the loop, on a minor cooling branch
    /// let here = h.strain();
    /// // Heating back up the minor branch, and on past the closed loop.
    /// for strain in [here + 0.001, 0.032] {
    ///     let (t, moved) = h.temperature_for_move(strain).expect("reached by heating");
    ///     assert!((moved.strain() - strain).abs() < 1e-12 && t > 52.0);
    /// }
    /// // Cooling on down the branch.
    /// let (t, moved) = h.temperature_for_move(0.005).expect("reached by cooling");
    /// assert!((moved.strain() - 0.005).abs() < 1e-12 && t < 52.0);
    /// // Beyond full austenite: no move reaches it.
    /// assert!(h.temperature_for_move(0.04).is_none());
    /// ```
    pub fn temperature_for_move(&self, strain: f64) -> Option<(f64, Self)> {
        if !strain.is_finite() {
            return None;
        }
        let here = self.strain();
        if strain == here {
            return Some((self.temperature_c(), self.clone()));
        }
        let heating = strain > here;
        self.closed_form(strain, heating)
            .unwrap_or_else(|| self.searched(strain, heating))
    }

    /// [`temperature_for_move`](Self::temperature_for_move) by the branch
    /// formula (on the branch, or on the major branch it is clamped to):
    /// `Some(None)` where it shows that no move reaches the strain (past
    /// saturation, or beyond where the reversible term turns the strain
    /// back), `None` where it does not hold (a move that does not run
    /// monotone along one branch: the search decides).
    fn closed_form(&self, strain: f64, heating: bool) -> Option<Option<(f64, Self)>> {
        let step = if heating { 1e-9 } else { -1e-9 };
        let mut h = self.clone();
        // A move as short as can be: the branch it runs on is set up (its
        // logistics those where it starts, to 10⁻⁹ °C: no exponential; only
        // the branch's points are read from it, and the answer is the move
        // itself).
        let here = *self.memory.current();
        h.update_with(here.temperature_c + step, (here.heating, here.cooling));
        for _ in 0..=CAP {
            let (a, b) = h.branch(heating);
            let beyond = |end: f64| if heating { strain > end } else { strain < end };
            // Where the branch's strain turns back before `b` (a
            // reversible term against the move), and the strain there:
            // looked for only where the branch's end does not settle it.
            let turn = || {
                self.saturation_bounds()
                    .then(|| h.turn(heating, b.temperature_c))
                    .flatten()
            };
            // Short of where the branch turns but past its end, or where
            // the closed form below does not answer: the move reaches the
            // strain on the way to where the branch turns.
            let on_the_way = |(t, s): (f64, f64)| {
                let dir = if heating { 1.0 } else { -1.0 };
                let th = h.temperature_c();
                let sh = self.clone().update(th);
                self.bracketed(
                    strain,
                    heating,
                    (th, dir * (sh - strain)),
                    (t, dir * (s - strain)),
                )
            };
            if beyond(h.strain_of(&b)) {
                let turn = turn();
                if let Some(turn) = turn.filter(|(_, s)| !beyond(*s)) {
                    return Some(
                        self.before_turn(strain, heating, &h, turn)
                            .or_else(|| on_the_way(turn)),
                    );
                }
                if !b.temperature_c.is_finite() && self.saturation_bounds() {
                    // Past saturation and past where the strain turns
                    // back: no move reaches it.
                    return Some(None);
                }
                if !b.temperature_c.is_finite() || a == b {
                    return None;
                }
                // Past the branch's closing point: the loop closes at `b`
                // (return-point memory) and the move goes on from there
                // (with `b`'s own logistics, as above).
                let fractions = (b.heating, b.cooling);
                h.update_with(b.temperature_c, fractions);
                h.update_with(b.temperature_c + step, fractions);
                continue;
            }
            // On the branch, or where the branch is clamped to a major
            // one, on that major branch: the first that the move itself
            // confirms.
            let p = &self.params;
            let on = self.logistics(heating, &a, &b);
            let (major, other) = if heating {
                (p.ct_r_c, p.ct_l_c)
            } else {
                (p.ct_l_c, p.ct_r_c)
            };
            let branches = [
                ((a.fraction, b.fraction), on),
                ((0.0, 1.0), (0.0, 1.0, major)),
                ((0.0, 1.0), (0.0, 1.0, other)),
            ];
            let t0 = self.temperature_c();
            let mut turned = None;
            for (i, (x, f)) in branches.into_iter().enumerate() {
                if i == 1 && !b.temperature_c.is_finite() {
                    // Towards saturation, where the strain turns back: past
                    // the furthest the move reaches (by more than the
                    // confirmation allows), no major branch answers either.
                    let turn = *turned.get_or_insert_with(turn);
                    if turn.is_some_and(|(_, s)| beyond(s + step)) {
                        return Some(None);
                    }
                }
                let Some(t) = h.solve(strain, x, f) else {
                    continue;
                };
                if (t > t0) != heating {
                    continue;
                }
                // A root past where the strain turns back is the branch's
                // second crossing (the reversible slope bringing a saturated
                // branch back, hundreds of degrees on): the move reaches the
                // strain before it, on the way to the turn (below).
                // So is one past the branch's end, where its loop closes
                // (the strain lies before it: not `beyond` it).
                let past = |end: f64| end.is_finite() && t != end && (t > end) == heating;
                if past(b.temperature_c)
                    || turned
                        .get_or_insert_with(turn)
                        .is_some_and(|(tt, _)| past(tt))
                {
                    continue;
                }
                let mut moved = self.clone();
                let s = moved.update(t);
                if (s - strain).abs() <= 1e-9 {
                    return Some(Some((t, moved)));
                }
            }
            return match turned.unwrap_or_else(turn) {
                // Towards saturation, past where the strain turns back: no
                // move reaches it.
                Some((_, s)) if beyond(s) && !b.temperature_c.is_finite() => Some(None),
                Some(turn) if !beyond(turn.1) => Some(on_the_way(turn)),
                _ => None,
            };
        }
        None
    }

    /// The move's end on `strain` by the branch formula of `h` (the move's
    /// copy, set up on its branch), where the strain reaches it before the
    /// branch turns back at `turn` (its temperature and strain): a root
    /// between `h`'s temperature and the turn's that the move confirms
    /// within 10⁻⁹. It is the first crossing: along a branch the slope `H k
    /// 2 a_h f (1 − f) + s_h` changes sign at most twice (against the move,
    /// with it, against it past the turn), and the move starts short of
    /// `strain`, so the strain crosses it once before the turn. `None`
    /// where the formula does not answer so (the bracket then decides).
    fn before_turn(
        &self,
        strain: f64,
        heating: bool,
        h: &Self,
        (turn_c, _): (f64, f64),
    ) -> Option<(f64, Self)> {
        let (a, b) = h.branch(heating);
        let th = h.temperature_c();
        let t = h.solve(
            strain,
            (a.fraction, b.fraction),
            self.logistics(heating, &a, &b),
        )?;
        let ahead = |from: f64, to: f64| to != from && (to > from) == heating;
        if !(ahead(th, t) && ahead(t, turn_c)) {
            return None;
        }
        let mut moved = self.clone();
        let s = moved.update(t);
        ((s - strain).abs() <= 1e-9).then_some((t, moved))
    }

    /// Where the strain along the current branch (direction `heating`),
    /// or along the major branch it may be clamped to, turns back (see
    /// [`turning_c`](Self::turning_c)), and the strain the move reaches
    /// there, the further of those that lie before `end_c` (the branch's
    /// closing temperature, not finite for saturation); `None` if none
    /// does. Where neither lies before it, no move is made to find out
    /// which is further.
    fn turn(&self, heating: bool, end_c: f64) -> Option<(f64, f64)> {
        let (a, b) = self.branch(heating);
        // The branch and the major branch of the move's direction share
        // its logistic (`ct`); they differ in their scale `k`.
        let (fa, fb, ct) = self.logistics(heating, &a, &b);
        let t0 = self.temperature_c();
        let k = (b.fraction - a.fraction) / (fb - fa);
        // Where each turns, first as the logistic there (the logistic rises
        // with the temperature, so it tells ahead and before as the
        // temperature does, without a logarithm): ahead of where the model
        // stands (its cached logistic), and before `b`.
        let here = self.memory.current();
        let f_here = if heating { here.heating } else { here.cooling };
        let ahead = |f: f64| if heating { f > f_here } else { f < f_here };
        let before = |f: f64| !end_c.is_finite() || (f < fb) == heating;
        let turns = [k, 1.0].map(|k| self.turning_f(k, heating).filter(|&f| ahead(f)));
        if !turns.iter().flatten().any(|&f| before(f)) {
            return None;
        }
        let mut best: Option<(f64, f64)> = None;
        for f in turns.into_iter().flatten() {
            let t = self.turning_c(f, ct, heating);
            // Only a turn before the branch's end is on it (the major
            // branch's may lie past where the loop closes).
            if t == t0 || !t.is_finite() || (end_c.is_finite() && (t < end_c) != heating) {
                continue;
            }
            let mut m = self.clone();
            let s = m.update(t);
            let further = best.is_none_or(|(_, b)| if heating { s > b } else { s < b });
            if further {
                best = Some((t, s));
            }
        }
        best
    }

    /// Where the strain along a branch `x = x_a + k (f − f_a)` (`f` the
    /// logistic of `2 a_h (T − ct)`) turns back in the direction `heating`:
    /// its slope `H k 2 a_h f (1 − f) + s_h` is nil at `f (1 − f) = −s_h /
    /// (2 a_h H k)`, the upper root heating and the lower one cooling; the
    /// logistic `f` there, `None` if the slope never turns the move's way.
    fn turning_f(&self, k: f64, heating: bool) -> Option<f64> {
        let p = &self.params;
        let c = -p.s_h_per_c / (2.0 * p.a_h_per_c * p.h * k);
        if !(c > 0.0 && c < 0.25) {
            return None;
        }
        let r = libm::sqrt(1.0 - 4.0 * c);
        Some(if heating {
            0.5 * (1.0 + r)
        } else {
            0.5 * (1.0 - r)
        })
    }

    /// The temperature where the branch's logistic `2 a_h (T − ct)` is `f`
    /// ([`turning_f`](Self::turning_f)); the current temperature if that
    /// lies behind, °C.
    fn turning_c(&self, f: f64, ct: f64, heating: bool) -> f64 {
        let p = &self.params;
        let t0 = self.temperature_c();
        let t = ct + libm::log(f / (1.0 - f)) / (2.0 * p.a_h_per_c);
        match (t.is_finite(), heating) {
            (false, _) => t0,
            (true, true) => t.max(t0),
            (true, false) => t.min(t0),
        }
    }

    /// [`temperature_for_move`](Self::temperature_for_move) by search,
    /// where the closed form does not hold: the first end of the move, in
    /// steps of [`SEARCH_STEP_C`] out to [`SEARCH_SPAN_C`], past which the
    /// strain passes the one sought, then the root in that step
    /// ([`bracketed`](Self::bracketed)).
    fn searched(&self, strain: f64, heating: bool) -> Option<(f64, Self)> {
        let dir = if heating { 1.0 } else { -1.0 };
        let t0 = self.temperature_c();
        // The strain a move to `t` gives, less the one sought, signed so
        // that it rises along the move.
        let gap = |t: f64| {
            let mut m = self.clone();
            dir * (m.update(t) - strain)
        };
        let (mut a, mut fa) = (t0, dir * (self.strain() - strain));
        let mut k = 1.0;
        let (b, fb) = loop {
            let t = t0 + dir * k * SEARCH_STEP_C;
            let g = gap(t);
            if g >= 0.0 {
                break (t, g);
            }
            if k * SEARCH_STEP_C >= SEARCH_SPAN_C {
                return None;
            }
            (a, fa) = (t, g);
            k += 1.0;
        };
        self.bracketed(strain, heating, (a, fa), (b, fb))
    }

    /// The move's end on `strain` between temperatures `a` (short of it)
    /// and `b` (at or past it), with their gaps (the strain less the one
    /// sought, signed to rise along the move), to 10⁻¹⁰ of strain: Newton's
    /// step from the last try (its slope along the branch it ended on,
    /// [`slope_per_c`](Self::slope_per_c): no exponential) where that lands
    /// strictly inside the bracket, else regula falsi (Illinois); the
    /// bracket's middle after a try whose gap is not half that of the try
    /// two before it; the answer is the try nearest the strain. Each try
    /// is one move, an exponential or two, some 6,500 instructions in
    /// software `f64` on the M4F: on the costliest
    /// decisions of the `sma adapt` fits' self-tests the regula falsi alone
    /// took 20 and 14 tries, this 11 and 9 (and the branch formula now
    /// answers those moves without a bracket: [`solve`](Self::solve)).
    fn bracketed(
        &self,
        strain: f64,
        heating: bool,
        (mut a, mut fa): (f64, f64),
        (mut b, mut fb): (f64, f64),
    ) -> Option<(f64, Self)> {
        let dir = if heating { 1.0 } else { -1.0 };
        let mut side = 0i8;
        let mut newton = None;
        let mut best: Option<(f64, f64, Self)> = None;
        // The gaps of the try before last and of the last, and whether the
        // last did not halve the one two tries before it (neither Newton's
        // nor the regula falsi's steps are converging: the bracket's
        // middle next).
        let mut gaps = [f64::INFINITY; 2];
        let mut stalled = false;
        for _ in 0..SEARCH_ITERATIONS {
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            let x = match newton {
                _ if stalled => 0.5 * (a + b),
                Some(t) if t > lo && t < hi => t,
                _ if fb - fa > 0.0 => a - fa * (b - a) / (fb - fa),
                _ => 0.5 * (a + b),
            };
            let mut m = self.clone();
            let g = dir * (m.update(x) - strain);
            let slope = dir * m.slope_per_c();
            newton = (slope != 0.0).then(|| x - g / slope);
            stalled = g.abs() > 0.5 * gaps[0];
            gaps = [gaps[1], g.abs()];
            let done = g.abs() <= 1e-10;
            if best.as_ref().is_none_or(|(_, b, _)| g.abs() < b.abs()) {
                best = Some((x, g, m));
            }
            if done {
                break;
            }
            if g < 0.0 {
                (a, fa) = (x, g);
                if side == -1 {
                    fb *= 0.5;
                }
                side = -1;
            } else {
                (b, fb) = (x, g);
                if side == 1 {
                    fa *= 0.5;
                }
                side = 1;
            }
        }
        // The try nearest the strain sought.
        let (x, g, moved) = best?;
        (g.abs() <= 1e-8).then_some((x, moved))
    }

    /// The logistics of the branch from `a` to `b` in the direction
    /// `heating` and its centre: the points' heating values and `ct_r`
    /// heating, their cooling values and `ct_l` cooling.
    fn logistics(&self, heating: bool, a: &TanhPoint, b: &TanhPoint) -> (f64, f64, f64) {
        if heating {
            (a.heating, b.heating, self.params.ct_r_c)
        } else {
            (a.cooling, b.cooling, self.params.ct_l_c)
        }
    }

    /// The strain at point `p` (its fraction at its temperature; a
    /// saturated point's reversible term is taken at the current one).
    fn strain_of(&self, p: &TanhPoint) -> f64 {
        let t = if p.temperature_c.is_finite() {
            p.temperature_c
        } else {
            self.temperature_c()
        };
        self.params.strain(t, p.fraction)
    }

    /// How fast the strain changes with temperature along the branch the
    /// last move ran on, at the current state, strain per °C: `H (x_b −
    /// x_a)/(f_b − f_a) · 2 a_h f (1 − f) + s_h` (no exponential: `f` is
    /// cached in the state).
    pub fn slope_per_c(&self) -> f64 {
        let heating = self.memory.direction() == crate::memory::Direction::Heating;
        let (a, b) = self.branch(heating);
        let c = self.memory.current();
        let (fa, fb, f) = if heating {
            (a.heating, b.heating, c.heating)
        } else {
            (a.cooling, b.cooling, c.cooling)
        };
        let p = &self.params;
        let dx = if fb != fa {
            (b.fraction - a.fraction) / (fb - fa) * 2.0 * p.a_h_per_c * f * (1.0 - f)
        } else {
            0.0
        };
        p.h * dx + p.s_h_per_c
    }

    /// The branch a move in the direction `heating` runs on now: its start
    /// and closing point (saturation when there is none).
    fn branch(&self, heating: bool) -> (TanhPoint, TanhPoint) {
        let a = *self.memory.start();
        let b = self.memory.target().copied().unwrap_or(if heating {
            TanhPoint::AUSTENITE
        } else {
            TanhPoint::MARTENSITE
        });
        (a, b)
    }

    /// Whether, past saturation, the strain's bound `H x_sat + s_h (T −
    /// T_mid) + c_s` moves against the move or stands: the strain moves
    /// along `H`'s sign times the temperature's direction, the bound along
    /// `s_h`'s, so with `s_h H ≤ 0` (either direction) no move reaches a
    /// strain beyond the bound where the move stands.
    fn saturation_bounds(&self) -> bool {
        self.params.s_h_per_c * self.params.h <= 0.0
    }

    /// The temperature at which the branch `x = x_a + (x_b − x_a) (f − f_a)
    /// / (f_b − f_a)`, `f` the logistic of `2 a_h (T − ct)`, reaches
    /// `strain`, ignoring where it ends; `None` if it never does.
    fn solve(
        &self,
        strain: f64,
        (xa, xb): (f64, f64),
        (fa, fb, ct): (f64, f64, f64),
    ) -> Option<f64> {
        let p = &self.params;
        if xa == xb || fa == fb {
            return None;
        }
        // The fraction the strain asks with the reversible term where the
        // wire stands, and its temperature; then Newton's steps on
        // `H x(T) + s_h (T − T_mid) + c_s − strain` (the reversible term
        // depends on the temperature sought).
        let k = (xb - xa) / (fb - fa);
        let t0 = self.temperature_c();
        let x = (strain - p.s_h_per_c * (t0 - p.mid_c()) - p.c_s) / p.h;
        let f = fa + (x - xa) / k;
        if !(f > 0.0 && f < 1.0) {
            // Beyond the branch: the search decides.
            return None;
        }
        let two_a = 2.0 * p.a_h_per_c;
        let slope_at = |f: f64| p.h * k * two_a * f * (1.0 - f) + p.s_h_per_c;
        if p.s_h_per_c == 0.0 {
            return Some(ct + libm::log(f / (1.0 - f)) / two_a).filter(|t| t.is_finite());
        }
        // Newton's steps approach the crossing from one side, and stay
        // there, from where the strain rises with the temperature and lies
        // past the crossing below the branch's centre (where it is convex)
        // or short of it above (where it is concave). From anywhere else
        // they may run away: from a first guess in the dip the reversible
        // term makes before the branch rises (a move that asks little of
        // the transformation), or past its turn; a guess on the wrong side
        // of the crossing has one step to reach the side that converges
        // (near the dip it overshoots by hundreds of degrees). Else they
        // start again at the branch's centre (`f = ½`, where either side
        // converges), in more steps (those in the logistic's tail go a few
        // degrees each).
        // (The sides hold for `H k > 0`, as for every branch the model
        // builds; another is left to the steps from the first guess.)
        let sided = p.h * k > 0.0;
        let centre = (ct, Some(0.5), CENTRE_PASSES, true);
        let (mut t, mut at, mut passes, mut from_centre) = if slope_at(f) > 0.0 || !sided {
            let guess = ct + libm::log(f / (1.0 - f)) / two_a;
            (guess, Some(f), PASSES, false)
        } else {
            centre
        };
        let mut pass = 0;
        while pass < passes {
            // The first step starts where the logistic is known (to
            // rounding: no exponential for it).
            let f = at
                .take()
                .unwrap_or_else(|| crate::math::logistic(two_a * (t - ct)));
            let gap = p.strain(t, xa + k * (f - fa)) - strain;
            let slope = slope_at(f);
            if gap == 0.0 {
                break;
            }
            let converging = slope > 0.0 && (f == 0.5 || (f < 0.5) == (gap > 0.0));
            if !(converging || from_centre || pass == 0 || !sided) {
                (t, at, passes, from_centre) = centre;
                pass = 0;
                continue;
            }
            let step = gap / slope;
            if !step.is_finite() {
                return None;
            }
            t -= step;
            // Newton's error squares with each step: after one of 10⁻⁵ °C
            // it is far below 10⁻⁹ °C.
            if step.abs() < 1e-5 {
                break;
            }
            pass += 1;
        }
        t.is_finite().then_some(t)
    }
}

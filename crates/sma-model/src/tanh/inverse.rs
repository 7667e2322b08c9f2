//! The inverse of a move: the temperature a monotone move from the current
//! state must end at to reach a strain, in closed form on each branch.

use super::{TanhHysteresis, TanhPoint};
use crate::hysteresis::Hysteresis;

/// Most corrections of the reversible strain term `s_h (T − T_mid)` (it
/// depends on the temperature sought; each pass shrinks the error by about
/// `s_h / (H · dx/dT)`, 10⁻³ for a fitted wire, and they stop below
/// 10⁻⁹ °C).
const PASSES: usize = 8;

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
            .or_else(|| self.searched(strain, heating))
    }

    /// [`temperature_for_move`](Self::temperature_for_move) by the branch
    /// formula; `None` where it does not hold (the clamp to the major
    /// branches, a reversible slope that turns the strain back).
    fn closed_form(&self, strain: f64, heating: bool) -> Option<(f64, Self)> {
        let step = if heating { 1e-9 } else { -1e-9 };
        let mut h = self.clone();
        // A move as short as can be: the branch it runs on is set up.
        h.update(self.temperature_c() + step);
        for _ in 0..=CAP {
            let (a, b) = h.branch(heating);
            // Past the branch's closing point: the loop closes at `b`
            // (return-point memory) and the move goes on from there.
            let past = if heating {
                strain > h.strain_of(&b)
            } else {
                strain < h.strain_of(&b)
            };
            if past {
                if !b.temperature_c.is_finite() || a == b {
                    return None;
                }
                h.update(b.temperature_c);
                h.update(b.temperature_c + step);
                continue;
            }
            let t = h.on_branch(strain, heating)?;
            let mut moved = self.clone();
            let s = moved.update(t);
            return ((s - strain).abs() <= 1e-9).then_some((t, moved));
        }
        None
    }

    /// [`temperature_for_move`](Self::temperature_for_move) by search,
    /// where the closed form does not hold: the first end of the move, in
    /// steps of [`SEARCH_STEP_C`] out to [`SEARCH_SPAN_C`], past which the
    /// strain passes the one sought, then regula falsi (Illinois) in that
    /// step to 10⁻¹⁰ of strain.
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
        let (mut b, mut fb) = loop {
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
        let mut side = 0i8;
        let mut x = b;
        for _ in 0..SEARCH_ITERATIONS {
            x = if fb - fa > 0.0 {
                a - fa * (b - a) / (fb - fa)
            } else {
                0.5 * (a + b)
            };
            let g = gap(x);
            if g.abs() <= 1e-10 {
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
        let mut moved = self.clone();
        let s = moved.update(x);
        ((s - strain).abs() <= 1e-8).then_some((x, moved))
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

    /// The temperature at which the current branch (direction `heating`)
    /// reaches `strain`, ignoring where it ends; `None` if it never does.
    fn on_branch(&self, strain: f64, heating: bool) -> Option<f64> {
        let p = &self.params;
        let (a, b) = self.branch(heating);
        let (fa, fb, ct) = if heating {
            (a.heating, b.heating, p.ct_r_c)
        } else {
            (a.cooling, b.cooling, p.ct_l_c)
        };
        if a.fraction == b.fraction || fa == fb {
            return None;
        }
        let mut t = self.temperature_c();
        for _ in 0..PASSES {
            let x = (strain - p.s_h_per_c * (t - p.mid_c()) - p.c_s) / p.h;
            let f = fa + (x - a.fraction) * (fb - fa) / (b.fraction - a.fraction);
            if !(f > 0.0 && f < 1.0) {
                // Beyond the branch (or a pass that overshot): the search
                // decides.
                return None;
            }
            let next = ct + libm::log(f / (1.0 - f)) / (2.0 * p.a_h_per_c);
            let done = p.s_h_per_c == 0.0 || (next - t).abs() < 1e-9;
            t = next;
            if done {
                break;
            }
        }
        t.is_finite().then_some(t)
    }
}

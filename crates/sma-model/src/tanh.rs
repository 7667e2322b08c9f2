//! Hyperbolic-tangent hysteresis (thesis Eq. 11–12) with minor loops.
//!
//! # Major loop
//!
//! ```text
//! M_l(T) = H/2 tanh((T − ct_l) a_h) + s_h (T − (ct_l + ct_r)/2) + H/2 + c_s   (11, cooling)
//! M_r(T) = H/2 tanh((T − ct_r) a_h) + s_h (T − (ct_l + ct_r)/2) + H/2 + c_s   (12, heating)
//! ```
//!
//! We write this as `ε = H·x + s_h (T − T_mid) + c_s`, where `x` is the
//! austenite phase fraction: on the major heating branch
//! `x = x_r(T) = (1 + tanh((T − ct_r) a_h)) / 2`, on the major cooling branch
//! `x = x_l(T)` with `ct_l`. The linear `s_h` term is reversible (the same on
//! both branches); all hysteresis lives in `x`.
//!
//! # Minor loops
//!
//! A branch starts at a reversal point `A = (T_a, x_a)` and runs toward its
//! closing point `B = (T_b, x_b)`, the previous reversal (or saturation, at
//! `T = ±∞` with `x = 1` or `0`). It is the major branch of its direction,
//! scaled in `x` so that it passes through both points:
//!
//! ```text
//! x(T) = x_a + (x_b − x_a) · (f(T) − f(T_a)) / (f(T_b) − f(T_a)),   f = x_r heating, x_l cooling
//! ```
//!
//! The [`ReversalMemory`] supplies `A` and `B` and
//! closes loops (return-point memory, wiping out). Why strain stays inside the
//! major loop: the scaled branch is an increasing affine function of `f`, so
//! its distance to the major branch of the same direction has one sign on
//! `[T_a, T_b]` given by the end points; and because the logistic odds of
//! `x_r` are those of `x_l` times a constant, `x_r` is a convex function of
//! `x_l`, which keeps a heating branch below the cooling branch it left (and
//! vice versa). The result is additionally clamped between `x_r(T)` and
//! `x_l(T)` to absorb rounding.

mod inverse;

use crate::error::{ParamError, finite, fraction, positive};
use crate::hysteresis::Hysteresis;
use crate::math::{clamp, logistic};
use crate::memory::{Direction, HistoryPoint, ReversalMemory};

/// Constants of Eq. 11–12. Strains are fractions.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct TanhParams {
    /// `H`: height of the hysteretic part of the loop, strain (fraction).
    pub h: f64,
    /// `ct_l`: centre of the cooling (left) branch, °C.
    pub ct_l_c: f64,
    /// `ct_r`: centre of the heating (right) branch, °C.
    pub ct_r_c: f64,
    /// `a_h`: steepness of both branches, 1/°C.
    pub a_h_per_c: f64,
    /// `s_h`: reversible strain slope common to both branches, strain per °C.
    pub s_h_per_c: f64,
    /// `c_s`: strain offset (fraction).
    pub c_s: f64,
}

impl TanhParams {
    /// Constants fitted by least squares to the major loop of the default
    /// modified Preisach model (Table 2 wire) over a 21–100–21 °C sweep;
    /// reproduce with `cargo run -p sma-model --release --example fit_tanh`.
    ///
    /// `H` is held at Table 2's 3.3 % and `s_h = c_s = 0`, so the wire spans
    /// exactly 0–3.3 % as on the rig; `ct_l`, `ct_r` and `a_h` are fitted. The
    /// fit leaves a max normalized error of 0.052 and an RMS of 0.016 against
    /// the Preisach major loop (`sma validate` reports the same comparison).
    pub const THESIS_FIT: TanhParams = TanhParams {
        h: 0.033,
        ct_l_c: 47.733,
        ct_r_c: 59.854,
        a_h_per_c: 0.11734,
        s_h_per_c: 0.0,
        c_s: 0.0,
    };

    /// Checks every constant; the error names the `tanh.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("tanh.h", self.h)?;
        finite("tanh.ct_l_c", self.ct_l_c)?;
        finite("tanh.ct_r_c", self.ct_r_c)?;
        if self.ct_r_c <= self.ct_l_c {
            return Err(ParamError::new(
                "tanh.ct_r_c",
                self.ct_r_c,
                "must be above tanh.ct_l_c (heating branch right of the cooling branch)",
            ));
        }
        positive("tanh.a_h_per_c", self.a_h_per_c)?;
        finite("tanh.s_h_per_c", self.s_h_per_c)?;
        finite("tanh.c_s", self.c_s)?;
        Ok(())
    }

    /// Midpoint `(ct_l + ct_r) / 2`, °C.
    pub fn mid_c(&self) -> f64 {
        0.5 * (self.ct_l_c + self.ct_r_c)
    }

    /// Phase fraction on the major heating branch, `x_r(T)`.
    #[inline]
    pub fn heating_fraction(&self, temperature_c: f64) -> f64 {
        logistic(2.0 * self.a_h_per_c * (temperature_c - self.ct_r_c))
    }

    /// Phase fraction on the major cooling branch, `x_l(T)`.
    #[inline]
    pub fn cooling_fraction(&self, temperature_c: f64) -> f64 {
        logistic(2.0 * self.a_h_per_c * (temperature_c - self.ct_l_c))
    }

    /// Strain for a phase fraction at a temperature: `H x + s_h (T − T_mid) + c_s`.
    #[inline]
    pub fn strain(&self, temperature_c: f64, fraction: f64) -> f64 {
        self.h * fraction + self.s_h_per_c * (temperature_c - self.mid_c()) + self.c_s
    }

    /// Eq. 12, the major heating branch `M_r(T)`.
    pub fn major_heating_strain(&self, temperature_c: f64) -> f64 {
        self.strain(temperature_c, self.heating_fraction(temperature_c))
    }

    /// Eq. 11, the major cooling branch `M_l(T)`.
    pub fn major_cooling_strain(&self, temperature_c: f64) -> f64 {
        self.strain(temperature_c, self.cooling_fraction(temperature_c))
    }
}

impl Default for TanhParams {
    fn default() -> Self {
        Self::THESIS_FIT
    }
}

/// A history point with both major-branch fractions cached, so that an update
/// costs two exponentials.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TanhPoint {
    /// Temperature, °C (±∞ for a saturated anchor).
    pub temperature_c: f64,
    /// Phase fraction.
    pub fraction: f64,
    /// `x_r(T)`.
    pub heating: f64,
    /// `x_l(T)`.
    pub cooling: f64,
}

impl HistoryPoint for TanhPoint {
    fn temperature_c(&self) -> f64 {
        self.temperature_c
    }

    fn validate(&self) -> Result<(), ParamError> {
        crate::memory::temperature(self.temperature_c)?;
        fraction("fraction", self.fraction)?;
        fraction("heating", self.heating)?;
        fraction("cooling", self.cooling)?;
        Ok(())
    }
}

impl TanhPoint {
    const MARTENSITE: TanhPoint = TanhPoint {
        temperature_c: f64::NEG_INFINITY,
        fraction: 0.0,
        heating: 0.0,
        cooling: 0.0,
    };
    const AUSTENITE: TanhPoint = TanhPoint {
        temperature_c: f64::INFINITY,
        fraction: 1.0,
        heating: 1.0,
        cooling: 1.0,
    };
}

/// The tanh hysteresis model with minor loops and a reversal memory of
/// `CAP` points (see [`ReversalMemory`] for what happens when it is full).
///
/// ```
/// use sma_model::{Hysteresis, TanhHysteresis, TanhParams};
///
/// let mut h = TanhHysteresis::<16>::new(TanhParams::default(), 21.0);
/// let up = h.update(60.0);
/// assert!((up - TanhParams::default().major_heating_strain(60.0)).abs() < 1e-15);
/// h.update(50.0); // reversal: a minor cooling branch
/// let back = h.update(60.0); // return-point memory: back to the same point
/// assert!((back - up).abs() < 1e-15);
/// ```
///
/// Deserializing checks the parameters ([`TanhParams::validate`]) and the
/// memory, and recomputes the cached odds ratio from the parameters.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct TanhHysteresis<const CAP: usize = 16> {
    params: TanhParams,
    /// `e^(2 a_h (ct_r − ct_l))`: the odds of `x_l` over those of `x_r`, so
    /// that both fractions cost one exponential.
    odds_ratio: f64,
    memory: ReversalMemory<TanhPoint, CAP>,
}

#[cfg(feature = "serde")]
impl<'de, const CAP: usize> serde::Deserialize<'de> for TanhHysteresis<CAP> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        /// The serialized form: the fields of [`TanhHysteresis`], in order.
        #[derive(serde::Deserialize)]
        #[serde(rename = "TanhHysteresis")]
        struct Repr<const CAP: usize> {
            params: TanhParams,
            #[allow(dead_code, reason = "a cache, recomputed from params")]
            odds_ratio: f64,
            memory: ReversalMemory<TanhPoint, CAP>,
        }
        let r = Repr::<CAP>::deserialize(d)?;
        r.params.validate().map_err(serde::de::Error::custom)?;
        Ok(Self {
            odds_ratio: Self::odds_ratio(&r.params),
            params: r.params,
            memory: r.memory,
        })
    }
}

impl<const CAP: usize> TanhHysteresis<CAP> {
    fn odds_ratio(params: &TanhParams) -> f64 {
        libm::exp(2.0 * params.a_h_per_c * (params.ct_r_c - params.ct_l_c))
    }

    /// A fully martensitic wire at `temperature_c`. The parameters should have
    /// passed [`TanhParams::validate`].
    pub fn new(params: TanhParams, temperature_c: f64) -> Self {
        let here = Self::point_on(
            &params,
            temperature_c,
            params.heating_fraction(temperature_c),
        );
        Self {
            params,
            odds_ratio: Self::odds_ratio(&params),
            memory: ReversalMemory::new(TanhPoint::MARTENSITE, Direction::Heating, here),
        }
    }

    /// `(x_r(T), x_l(T))` with one exponential: `x = odds / (1 + odds)`, the
    /// cooling branch's odds being the heating branch's times `odds_ratio`.
    /// Far out on the heating branch (odds beyond `e^±600`), or where the
    /// product overflows (a loop hundreds of transition widths wide, which a
    /// parameter set may hold), each branch is evaluated on its own.
    #[inline]
    fn fractions(&self, temperature_c: f64) -> (f64, f64) {
        let z = 2.0 * self.params.a_h_per_c * (temperature_c - self.params.ct_r_c);
        self.fractions_of_odds(temperature_c, z, || libm::exp(z))
    }

    /// [`fractions`](Self::fractions) with the heating branch's odds
    /// `e^z` given (`odds`, called only where `|z| < 600`).
    #[inline]
    fn fractions_of_odds(
        &self,
        temperature_c: f64,
        z: f64,
        odds: impl FnOnce() -> f64,
    ) -> (f64, f64) {
        if z.abs() < 600.0 {
            let odds = odds();
            let odds_l = odds * self.odds_ratio;
            if odds_l.is_finite() {
                return (odds / (1.0 + odds), odds_l / (1.0 + odds_l));
            }
        }
        (
            self.params.heating_fraction(temperature_c),
            self.params.cooling_fraction(temperature_c),
        )
    }

    /// Moves the model from where it stands in `steps` equal steps of
    /// `step_c` (°C, either sign), calling `each(k, model)` after step `k`
    /// (1 to `steps`): the same as `steps` calls of
    /// [`update`](Hysteresis::update), with two exponentials in all instead
    /// of one a step (the odds of each step are the last one's times
    /// `e^{2 a_h step}`). A sum along a move (the latent heat a
    /// transformation absorbs on the way) costs little this way on a
    /// microcontroller without a double-precision FPU.
    pub fn sweep(&mut self, step_c: f64, steps: u32, mut each: impl FnMut(u32, &Self)) {
        let p = self.params;
        let t0 = self.temperature_c();
        let ratio = libm::exp(2.0 * p.a_h_per_c * step_c);
        let mut odds = f64::NAN;
        for k in 1..=steps {
            let t = t0 + step_c * f64::from(k);
            let z = 2.0 * p.a_h_per_c * (t - p.ct_r_c);
            odds = if odds.is_finite() && odds > 0.0 {
                odds * ratio
            } else {
                libm::exp(z)
            };
            let known = odds;
            let fractions = self.fractions_of_odds(t, z, || known);
            self.update_with(t, fractions);
            each(k, self);
        }
    }

    /// The parameters.
    pub fn params(&self) -> &TanhParams {
        &self.params
    }

    /// The reversal memory.
    pub fn memory(&self) -> &ReversalMemory<TanhPoint, CAP> {
        &self.memory
    }

    fn point_on(params: &TanhParams, temperature_c: f64, fraction: f64) -> TanhPoint {
        TanhPoint {
            temperature_c,
            fraction,
            heating: params.heating_fraction(temperature_c),
            cooling: params.cooling_fraction(temperature_c),
        }
    }

    /// Phase fraction on the branch from `a` toward `b` (template values
    /// `fa`, `fb`, `f` at the start, the closing point and `T`).
    #[inline]
    fn scaled(xa: f64, xb: f64, fa: f64, fb: f64, f: f64) -> f64 {
        let den = fb - fa;
        if den == 0.0 {
            return xa;
        }
        xa + (xb - xa) * clamp((f - fa) / den, 0.0, 1.0)
    }
}

impl<const CAP: usize> TanhHysteresis<CAP> {
    /// [`update`](Hysteresis::update) with the major branches' fractions
    /// `(x_r(T), x_l(T))` at `temperature_c` (finite) given, without the
    /// strain (a sum along a move, and the inverse's set-up moves, read the
    /// state, not the strain).
    fn update_with(&mut self, temperature_c: f64, (xr, xl): (f64, f64)) {
        let Some(direction) = self.memory.prepare_move(temperature_c) else {
            return;
        };
        let a = *self.memory.start();
        let b = self.memory.target().copied().unwrap_or(match direction {
            Direction::Heating => TanhPoint::AUSTENITE,
            Direction::Cooling => TanhPoint::MARTENSITE,
        });
        let x = match direction {
            Direction::Heating => Self::scaled(a.fraction, b.fraction, a.heating, b.heating, xr),
            Direction::Cooling => Self::scaled(a.fraction, b.fraction, a.cooling, b.cooling, xl),
        };
        let x = clamp(x, xr, xl);
        self.memory.set_current(TanhPoint {
            temperature_c,
            fraction: x,
            heating: xr,
            cooling: xl,
        });
    }
}

impl<const CAP: usize> Hysteresis for TanhHysteresis<CAP> {
    fn reset_martensite(&mut self, temperature_c: f64) {
        let here = Self::point_on(
            &self.params,
            temperature_c,
            self.params.heating_fraction(temperature_c),
        );
        self.memory
            .reset(TanhPoint::MARTENSITE, Direction::Heating, here);
    }

    fn reset_austenite(&mut self, temperature_c: f64) {
        let here = Self::point_on(
            &self.params,
            temperature_c,
            self.params.cooling_fraction(temperature_c),
        );
        self.memory
            .reset(TanhPoint::AUSTENITE, Direction::Cooling, here);
    }

    fn update(&mut self, temperature_c: f64) -> f64 {
        if !temperature_c.is_finite() {
            return self.strain();
        }
        let fractions = self.fractions(temperature_c);
        // The strain of the point it arrives at (as it was computed
        // there, to the bit).
        self.update_with(temperature_c, fractions);
        self.strain()
    }

    fn strain(&self) -> f64 {
        let c = self.memory.current();
        self.params.strain(c.temperature_c, c.fraction)
    }

    fn phase_fraction(&self) -> f64 {
        self.memory.current().fraction
    }

    fn temperature_c(&self) -> f64 {
        self.memory.current().temperature_c
    }

    fn major_heating_strain(&self, temperature_c: f64) -> f64 {
        self.params.major_heating_strain(temperature_c)
    }

    fn major_cooling_strain(&self, temperature_c: f64) -> f64 {
        self.params.major_cooling_strain(temperature_c)
    }

    fn direction(&self) -> Direction {
        self.memory.direction()
    }

    fn forgotten_reversals(&self) -> u64 {
        self.memory.forgotten()
    }
}

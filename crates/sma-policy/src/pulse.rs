//! Fast moves: how a policy gets to the voltage it chose, in the least time
//! the wire's heating and cooling allow.
//!
//! A table policy chooses the voltage to **hold** (the wire's steady state
//! under it is where the goal is). Holding it from the start reaches that
//! steady state exponentially, with the wire's thermal time constant `τ`
//! (0.91 s for the thesis' wire): within ±0.05 % strain after 3–4 s, and the
//! thesis waited 15 s. A fast move gets there by **forcing**: the supply
//! limit to heat, 0 V to cool, until the wire's temperature is the hold's
//! steady state, and then the hold.
//!
//! The switching time follows from the lumped thermal model (thesis Eq. 1)
//! alone. Written in the **thermal state** `p = V_eq²`, the square of the
//! voltage whose steady state is the wire's temperature now (`T − T∞ =
//! V_eq² / (R h A)`), a held voltage `u` moves it as
//!
//! ```text
//! p(t) = u² + (p(0) − u²) e^(−t/τ)
//! ```
//!
//! whatever `R`, `h A` and `T∞` are. To go from `p₀` to the hold's `q = V_h²`
//! under the drive `u` (the supply limit if `q > p₀`, else 0 V) takes
//!
//! ```text
//! t = τ ln((u² − p₀) / (u² − q))
//! ```
//!
//! and the hold then keeps `p = q`. On a rate-independent hysteresis the
//! wire passes through the same temperatures in the same order as under
//! the hold alone, so it ends in the same state, only sooner: the learned
//! table stays valid. The forcing never takes the wire past the hold's
//! steady state, so it is never hotter than the hold alone would make it.
//! A hold of 0 V or of the supply limit itself (a saturating hold) has no
//! forcing and lasts [`Fast::saturating_s`] (3 τ).
//!
//! Everything here is `no_std` and allocation-free: the device computes
//! its moves with it ([`plan`], [`relax`]) as the host does.

/// The parameters of fast moves, carried by a policy (and its image).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
pub struct Fast {
    /// The wire's thermal time constant the forcing is computed with, s.
    pub tau_s: f64,
    /// How long each move holds its voltage after the forcing before the
    /// strain is measured for the next decision, s.
    pub dwell_s: f64,
}

impl Fast {
    /// Default dwell after the forcing, in time constants: 0.55 τ, 0.5 s
    /// for the thesis' wire (on the model the strain is settled when the
    /// forcing ends; a real wire lags behind its temperature a little).
    pub const DWELL_TAUS: f64 = 0.55;
    /// A saturating hold lasts this many time constants: 3 τ, within 5 %
    /// of its steady state (the default wire at 96.7 °C under the supply
    /// limit, 25 °C at 0 V: past its transformation either way). The cycle
    /// guard's saturating hold is the slowest move a chained approach
    /// makes; at 5 τ it set the p95 of the firmware's chained self-test.
    pub const SATURATING_TAUS: f64 = 3.0;
    /// Longest forcing, in time constants: a move whose forcing would be
    /// longer (a hold within a hair of the supply limit) stops forcing
    /// after this long and holds.
    pub const MAX_FORCING_TAUS: f64 = 5.0;

    /// The default parameters for a wire of time constant `tau_s`.
    pub fn for_tau(tau_s: f64) -> Self {
        Self {
            tau_s,
            dwell_s: Self::DWELL_TAUS * tau_s,
        }
    }

    /// Whether both durations are positive, finite and at most
    /// [`MAX_PERIOD_S`](crate::layout::MAX_PERIOD_S).
    pub fn is_valid(&self) -> bool {
        let ok = |x: f64| x.is_finite() && x > 0.0 && x <= crate::layout::MAX_PERIOD_S;
        ok(self.tau_s) && ok(self.dwell_s)
    }

    /// How long a saturating hold (0 V or the supply limit) lasts, s.
    pub fn saturating_s(&self) -> f64 {
        Self::SATURATING_TAUS * self.tau_s
    }

    /// The move from thermal state `from_v` (V, see the module docs) to a
    /// hold of `hold_v`, forcing with `max_v` at most.
    pub fn plan(&self, from_v: f64, hold_v: f64, max_v: f64) -> Move {
        plan(
            from_v,
            hold_v,
            max_v,
            self.tau_s,
            Self::MAX_FORCING_TAUS * self.tau_s,
        )
        .with_hold(if is_saturating(hold_v, max_v) {
            self.saturating_s()
        } else {
            self.dwell_s
        })
    }
}

impl Fast {
    /// [`plan`](Self::plan) for a wire that absorbs (heating) or gives up
    /// (cooling) `latent_s` seconds' worth of the forcing's heat in its
    /// transformation on the way: the forcing lasts that much longer, and
    /// still ends at the hold's steady state (the thermal state stands
    /// still for `latent_s`: [`relax_move`]). A move without forcing is
    /// unchanged.
    pub fn plan_latent(&self, from_v: f64, hold_v: f64, max_v: f64, latent_s: f64) -> Move {
        Self::with_latent(self.plan(from_v, hold_v, max_v), latent_s)
    }

    /// [`plan_latent`](Self::plan_latent) for the move `mv` that
    /// [`plan`](Self::plan) gave (not planned again).
    pub fn with_latent(mv: Move, latent_s: f64) -> Move {
        if mv.drive_s <= 0.0 || !latent_s.is_finite() || latent_s <= 0.0 {
            return mv;
        }
        Move {
            drive_s: mv.drive_s + latent_s,
            latent_s,
            ..mv
        }
    }
}

/// The thermal state (V) after the move `mv` from thermal state `from_v`,
/// time constant `tau_s`: each segment relaxed in turn ([`relax`]), the
/// forcing less the part its latent heat takes ([`Move::latent_s`]).
pub fn relax_move(from_v: f64, mv: &Move, tau_s: f64) -> f64 {
    let forced = if mv.drive_s > 0.0 {
        relax(
            from_v,
            mv.drive_v,
            (mv.drive_s - mv.latent_s).max(0.0),
            tau_s,
        )
    } else {
        from_v
    };
    relax(forced, mv.hold_v, mv.hold_s, tau_s)
}

/// Whether a hold of `hold_v` saturates the wire (0 V or the supply limit
/// `max_v`), as [`History`](crate::History) counts it.
pub fn is_saturating(hold_v: f64, max_v: f64) -> bool {
    hold_v <= 0.0 || hold_v >= max_v
}

/// One fast move: `drive_v` for `drive_s` (possibly 0 s), then `hold_v`
/// for `hold_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
pub struct Move {
    /// Forcing voltage, V: the supply limit (heating) or 0 V (cooling).
    pub drive_v: f64,
    /// Forcing time, s (0 for no forcing).
    pub drive_s: f64,
    /// The voltage held after the forcing, V.
    pub hold_v: f64,
    /// How long it is held, s.
    pub hold_s: f64,
    /// The part of the forcing that the wire's latent heat takes, s: while
    /// it transforms, the heat it absorbs (or gives up) does not move its
    /// temperature ([`Fast::plan_latent`]); 0 for a forcing of the sensible
    /// heat alone.
    #[cfg_attr(feature = "std", serde(default))]
    pub latent_s: f64,
}

impl Move {
    /// A plain hold of `hold_v` for `hold_s`, without forcing.
    pub fn hold(hold_v: f64, hold_s: f64) -> Self {
        Self {
            drive_v: hold_v,
            drive_s: 0.0,
            hold_v,
            hold_s,
            latent_s: 0.0,
        }
    }

    /// This move with its hold lasting `hold_s`.
    pub fn with_hold(self, hold_s: f64) -> Self {
        Self { hold_s, ..self }
    }

    /// Total duration, s.
    pub fn duration_s(&self) -> f64 {
        self.drive_s + self.hold_s
    }

    /// The segments `(voltage, duration)` in order: the forcing (if any)
    /// and the hold.
    pub fn segments(&self) -> impl Iterator<Item = (f64, f64)> {
        let drive = (self.drive_s > 0.0).then_some((self.drive_v, self.drive_s));
        drive.into_iter().chain([(self.hold_v, self.hold_s)])
    }
}

/// The time-optimal forcing from thermal state `from_v` to the steady
/// state of `hold_v` (volts; see the module docs), with drive `max_v` (V)
/// for heating and 0 V for cooling, time constant `tau_s`, forcing at most
/// `max_drive_s`. The move's hold lasts 0 s; see [`Move::with_hold`].
///
/// No forcing when the hold is already the steady state, when it is 0 V
/// (cooling to ambient has no end: the hold is the forcing) or when it is
/// at or above `max_v`. Non-finite inputs give a plain hold of `hold_v`
/// (which the device's own checks then refuse).
pub fn plan(from_v: f64, hold_v: f64, max_v: f64, tau_s: f64, max_drive_s: f64) -> Move {
    let plain = Move::hold(hold_v, 0.0);
    let finite = from_v.is_finite() && hold_v.is_finite() && max_v.is_finite();
    if !(finite && tau_s.is_finite() && tau_s > 0.0 && max_drive_s >= 0.0) {
        return plain;
    }
    let (p0, q, u2) = (from_v * from_v, hold_v * hold_v, max_v * max_v);
    let (drive_v, ratio) = if q > p0 && q < u2 {
        (max_v, (u2 - p0) / (u2 - q))
    } else if q < p0 && q > 0.0 {
        (0.0, p0 / q)
    } else {
        return plain;
    };
    let drive_s = (tau_s * libm::log(ratio)).min(max_drive_s);
    if drive_s.is_nan() || drive_s <= 0.0 {
        return plain;
    }
    Move {
        drive_v,
        drive_s,
        hold_v,
        hold_s: 0.0,
        latent_s: 0.0,
    }
}

/// The thermal state (V, see the module docs) after holding `voltage_v`
/// for `duration_s` from thermal state `from_v`, time constant `tau_s`.
pub fn relax(from_v: f64, voltage_v: f64, duration_s: f64, tau_s: f64) -> f64 {
    let (p0, u2) = (from_v * from_v, voltage_v * voltage_v);
    let p = u2 + (p0 - u2) * libm::exp(-duration_s.max(0.0) / tau_s);
    libm::sqrt(p.max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TAU: f64 = 0.914;

    /// The forcing ends exactly at the hold's steady state: relaxing under
    /// the drive for the planned time gives the hold's voltage.
    #[test]
    fn the_forcing_ends_at_the_holds_steady_state() {
        for (from, to) in [(0.0, 1.7), (1.0, 2.5), (2.7, 0.4), (1.9, 1.2), (0.3, 2.79)] {
            let m = plan(from, to, 2.8, TAU, f64::INFINITY);
            assert!(m.drive_s > 0.0, "{from} → {to}: {m:?}");
            let at = relax(from, m.drive_v, m.drive_s, TAU);
            assert!((at - to).abs() < 1e-9, "{from} → {to}: ended at {at}");
            assert_eq!(m.drive_v, if to > from { 2.8 } else { 0.0 });
            // Holding then keeps it there.
            assert!((relax(at, to, 10.0, TAU) - to).abs() < 1e-9);
        }
    }

    /// Nothing to force: the same state, 0 V, the supply limit, bad input.
    #[test]
    fn some_moves_have_no_forcing() {
        for (from, to) in [(1.0, 1.0), (2.0, 0.0), (1.0, 2.8), (1.0, 3.0)] {
            let m = plan(from, to, 2.8, TAU, 10.0);
            assert_eq!(m, Move::hold(to, 0.0), "{from} → {to}");
        }
        assert_eq!(plan(f64::NAN, 1.0, 2.8, TAU, 10.0).drive_s, 0.0);
        assert_eq!(plan(1.0, 2.0, 2.8, 0.0, 10.0).drive_s, 0.0);
        // The longest forcing is capped.
        let m = plan(0.0, 2.799_999, 2.8, TAU, 3.0);
        assert_eq!(m.drive_s, 3.0);
    }

    #[test]
    fn fast_moves_dwell_and_saturating_ones_settle() {
        let f = Fast::for_tau(TAU);
        assert!(f.is_valid());
        let m = f.plan(0.5, 2.0, 2.8);
        assert_eq!(m.hold_s, f.dwell_s);
        assert_eq!(m.segments().count(), 2);
        let m = f.plan(2.0, 0.0, 2.8);
        assert_eq!((m.drive_s, m.hold_s), (0.0, f.saturating_s()));
        assert_eq!(m.segments().collect::<Vec<_>>(), [(0.0, f.saturating_s())]);
        // The latent heat lengthens the forcing; the thermal state still
        // ends at the hold's steady state.
        let l = f.plan_latent(0.5, 2.0, 2.8, 0.7);
        let sensible = f.plan(0.5, 2.0, 2.8);
        assert_eq!(l.drive_s, sensible.drive_s + 0.7);
        assert!((relax_move(0.5, &l, TAU) - 2.0).abs() < 1e-9);
        assert!((relax_move(0.5, &sensible, TAU) - 2.0).abs() < 1e-9);
        assert_eq!(f.plan_latent(2.0, 0.0, 2.8, 0.7), f.plan(2.0, 0.0, 2.8));
        assert!(
            !Fast {
                tau_s: 1.0,
                dwell_s: f64::NAN
            }
            .is_valid()
        );
    }
}

//! Where a wire can go on the model alone: the steady voltage of a
//! temperature, the span of temperatures and strains the supply reaches, and
//! [`Wire::settle_at`] / [`Wire::reach`], which bring it to a temperature or
//! a strain.

use super::{Wire, WireState};
use crate::error::{ParamError, finite};
use crate::hysteresis::Hysteresis;
use crate::thermal::ThermalModel;

/// Most fixed-point iterations of [`Wire::settle`] with a resistance that
/// depends on the phase or the temperature (secant steps; three or four
/// reach 10⁻⁶ °C).
pub const SETTLE_ITERATIONS: usize = 12;

/// Why [`Wire::reach`] did not bring the wire to a strain.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ReachError {
    /// The branch does not reach the strain between the coldest coolant
    /// and the steady state at the supply limit.
    Unreachable {
        /// The strain asked for, fraction.
        strain: f64,
        /// The branch: heating (true) or cooling.
        heating: bool,
        /// Lowest strain the branch reaches, fraction.
        low: f64,
        /// Highest, fraction.
        high: f64,
    },
    /// A voltage or duration was refused.
    Param(ParamError),
}

impl core::fmt::Display for ReachError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ReachError::Unreachable {
                strain,
                heating,
                low,
                high,
            } => write!(
                f,
                "strain {strain} is outside what the {} branch reaches ({low:.5}–{high:.5})",
                if *heating { "heating" } else { "cooling" }
            ),
            ReachError::Param(e) => e.fmt(f),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ReachError {}

impl<H: Hysteresis> Wire<H> {
    /// The voltage (≥ 0) whose steady state is `temperature_c` for a wire at
    /// austenite fraction `phase_fraction`, with the coolant as it is now;
    /// `None` below the coolant temperature.
    pub fn steady_voltage_v(&self, temperature_c: f64, phase_fraction: f64) -> Option<f64> {
        let rise = temperature_c - self.physics.ambient_c(self.params.ambient_c, self.time_s);
        let r =
            self.physics
                .resistance_ohm(self.params.resistance_ohm, phase_fraction, temperature_c);
        (rise.is_finite() && rise >= 0.0)
            .then(|| libm::sqrt(rise * r * self.thermal.conductance_w_per_k))
    }

    /// The temperatures a supply of `max_voltage_v` can hold the wire
    /// between whatever its phase and whenever, °C: the coolant at its
    /// warmest (the mean plus the drift amplitude), and the steady state at
    /// the supply limit with the wire's highest resistance (martensitic or
    /// austenitic, whichever is higher) and the coolant at its coldest. The
    /// upper end is never below the lower one.
    ///
    /// Without `[physics]` effects this is the coolant temperature and
    /// [`ThermalModel::steady_state_c`] at the supply limit, to the bit.
    pub fn temperature_span_c(&self, max_voltage_v: f64) -> (f64, f64) {
        let drift = self.physics.ambient_drift_c.abs();
        let (warmest, coldest) = (self.params.ambient_c + drift, self.params.ambient_c - drift);
        let phase = if self.physics.austenite_resistance_ratio >= 1.0 {
            1.0
        } else {
            0.0
        };
        let r = |t: f64| {
            self.physics
                .resistance_ohm(self.params.resistance_ohm, phase, t)
        };
        let g = self.thermal.conductance_w_per_k;
        let v2 = max_voltage_v * max_voltage_v;
        let hot = if self.physics.resistance_tc_per_c == 0.0
            && self.physics.r_phase_resistance_rise == 0.0
        {
            coldest + v2 / r(coldest) / g
        } else {
            // T − T∞ = V² / (R(T) h A); the resistance never falls below 1 %
            // of its value, which bounds the root from above.
            let excess = |t: f64| (t - coldest) * r(t) * g - v2;
            let (mut a, mut b) = (
                coldest,
                coldest + v2 / (0.01 * self.params.resistance_ohm * g),
            );
            for _ in 0..60 {
                let m = 0.5 * (a + b);
                if excess(m) < 0.0 {
                    a = m;
                } else {
                    b = m;
                }
            }
            0.5 * (a + b)
        };
        (warmest, hot.max(warmest))
    }

    /// The strains `(low, high)` the major heating (`heating`) or cooling
    /// branch passes through over [`temperature_span_c`](Self::temperature_span_c):
    /// what heating from full martensite, or cooling from full austenite,
    /// reaches with a supply of `max_voltage_v`.
    pub fn branch_strain_range(&self, heating: bool, max_voltage_v: f64) -> (f64, f64) {
        let (cold, hot) = self.temperature_span_c(max_voltage_v);
        let (a, b) = (
            self.major_strain(heating, cold),
            self.major_strain(heating, hot),
        );
        (a.min(b), a.max(b))
    }

    /// The strains `(low, high)` reached on *both* major branches with a
    /// supply of `max_voltage_v`: the intersection of the two
    /// [`branch_strain_range`](Self::branch_strain_range)s. `low > high`
    /// when the branches share no strain (a supply too weak to transform
    /// the wire).
    ///
    /// ```
    /// use sma_model::{TanhHysteresis, TanhParams, Wire, WireParams};
    ///
    /// let p = WireParams::default();
    /// let wire = Wire::new(p, TanhHysteresis::<16>::new(TanhParams::default(), p.ambient_c))?;
    /// let (lo, hi) = wire.reachable_strain(2.8);
    /// assert!(lo < 0.001 && hi > 0.0325); // the thesis' 0.1–3.2 % goals and more
    /// let (_, weak) = wire.reachable_strain(2.0);
    /// assert!(weak < 0.03); // a weaker supply does not finish the transformation
    /// # Ok::<(), sma_model::ParamError>(())
    /// ```
    pub fn reachable_strain(&self, max_voltage_v: f64) -> (f64, f64) {
        let (hl, hh) = self.branch_strain_range(true, max_voltage_v);
        let (cl, ch) = self.branch_strain_range(false, max_voltage_v);
        (hl.max(cl), hh.min(ch))
    }

    /// Places the wire at `temperature_c` as a hold that settled there
    /// leaves it: the temperature moves there in one monotone step (one
    /// hysteresis update, so the wire follows its branch as it would along
    /// the way), the voltage is the one whose steady state that is at the
    /// phase it arrives in ([`steady_voltage_v`](Self::steady_voltage_v),
    /// at most `max_voltage_v`), and the clock advances by `duration_s`.
    ///
    /// For initial states: the end of a long hold without integrating the
    /// way there (which with `[physics]` effects takes many sub-steps).
    pub fn settle_at(
        &mut self,
        temperature_c: f64,
        max_voltage_v: f64,
        duration_s: f64,
    ) -> Result<WireState, ParamError> {
        finite("temperature_c", temperature_c)?;
        ThermalModel::check_hold(max_voltage_v, duration_s)?;
        self.set_temperature(temperature_c);
        // Settled: the next hold starts as from rest (a reset does the same).
        self.phase_slope_per_c = 0.0;
        self.time_s += duration_s;
        self.voltage_v = self
            .steady_voltage_v(temperature_c, self.hysteresis.phase_fraction())
            .unwrap_or(0.0)
            .min(max_voltage_v);
        Ok(self.state())
    }

    /// Where a hold of `voltage_v` long enough to settle leaves the wire:
    /// the temperature moves in one monotone step (one hysteresis update)
    /// to the steady state of that voltage, the coolant at its mean. With a
    /// phase- or temperature-dependent resistance the steady state depends
    /// on where the wire arrives, so it is found as the root of
    /// `T∞ + V² / (R(ξ(T), T) h A) − T` (ξ from the hysteresis moved to
    /// `T` on a copy) by secant steps, at most [`SETTLE_ITERATIONS`], to
    /// 10⁻⁶ °C; without
    /// `[physics]` effects it is [`ThermalModel::steady_state_c`] exactly.
    /// The clock does not move.
    ///
    /// This is how the policy's model replays a move beside the wire
    /// (`sma_policy::twin`): the hysteresis is rate-independent and a held
    /// voltage moves the temperature monotonically, so the end of a settled
    /// hold needs no integration of the way there.
    pub fn settle(&mut self, voltage_v: f64) -> Result<WireState, ParamError>
    where
        H: Clone,
    {
        finite("voltage_v", voltage_v)?;
        let v2 = voltage_v * voltage_v;
        let g = self.thermal.conductance_w_per_k;
        let ambient = self.params.ambient_c;
        let shift = self.physics.transformation_shift_c();
        let r0 = self.params.resistance_ohm;
        let t = ambient + v2 / (r0 * g);
        if !self.physics.is_ideal() {
            // The steady state where the wire arrives: a root of
            // `F(T) − T`, `F(T) = T∞ + V² / (R(ξ(T), T) h A)`, by secant
            // steps from the fixed-point step (each try one update, whose
            // model the last try leaves for the wire: the move is not made
            // twice).
            let gap = |t: f64| {
                let mut h = self.hysteresis.clone();
                h.update(t - shift);
                let r = self.physics.resistance_ohm(r0, h.phase_fraction(), t);
                (ambient + v2 / (r * g) - t, h)
            };
            let r_here = self.physics.resistance_ohm(
                r0,
                self.hysteresis.phase_fraction(),
                self.temperature_c,
            );
            let mut t0 = ambient + v2 / (r_here * g);
            let (mut g0, at_t0) = gap(t0);
            let mut t1 = if g0.abs() < 1e-6 { t0 } else { t0 + g0 };
            let (mut g1, mut at_t1) = if t1 == t0 { (0.0, at_t0) } else { gap(t1) };
            for _ in 0..SETTLE_ITERATIONS {
                if g1.abs() < 1e-6 {
                    break;
                }
                let d = g1 - g0;
                let t2 = if d != 0.0 {
                    t1 - g1 * (t1 - t0) / d
                } else {
                    t1 + g1
                };
                (t0, g0) = (t1, g1);
                t1 = t2;
                (g1, at_t1) = gap(t1);
            }
            if t1.is_finite() {
                // What `set_temperature(t1)` would make of it, made already.
                self.temperature_c = t1;
                self.hysteresis = at_t1;
            }
            self.phase_slope_per_c = 0.0;
            self.voltage_v = voltage_v;
            return Ok(self.state());
        }
        self.set_temperature(t);
        self.phase_slope_per_c = 0.0;
        self.voltage_v = voltage_v;
        Ok(self.state())
    }

    /// Places the wire at `temperature_c` with `hysteresis`, a state
    /// computed on the hysteresis alone (moved to `temperature_c` less the
    /// stress shift, as [`settle_at`](Self::settle_at) would move it); the
    /// clock and the voltage do not change.
    pub fn place(&mut self, hysteresis: H, temperature_c: f64) {
        self.hysteresis = hysteresis;
        self.temperature_c = temperature_c;
        self.phase_slope_per_c = 0.0;
    }

    /// Brings the wire to `strain` along a major branch, the way a rig
    /// prepares an initial state: fully martensitic at the coldest coolant
    /// and heated (`heating`), or fully austenitic at the steady state of
    /// `max_voltage_v` and cooled, then held for `hold_s` where the branch
    /// reaches `strain`. On the thesis' model that is one exact hold of the
    /// voltage whose steady state it is; with `[physics]` effects the wire is
    /// placed at the end of that hold ([`settle_at`](Self::settle_at)),
    /// which would otherwise take many integration sub-steps.
    ///
    /// This is the one model-based way to a strain: the simulated plant's
    /// initial states and Python's `Wire.reach` both use it. (A device,
    /// which the model only approximates, searches by measurement instead.)
    pub fn reach(
        &mut self,
        heating: bool,
        strain: f64,
        max_voltage_v: f64,
        hold_s: f64,
    ) -> Result<WireState, ReachError> {
        ThermalModel::check_hold(max_voltage_v, hold_s).map_err(ReachError::Param)?;
        let (cold, hot) = self.temperature_span_c(max_voltage_v);
        let (low, high) = self.branch_strain_range(heating, max_voltage_v);
        if !(strain.is_finite() && strain >= low && strain <= high) {
            return Err(ReachError::Unreachable {
                strain,
                heating,
                low,
                high,
            });
        }
        let target_c =
            crate::temperature_for_strain(|t| self.major_strain(heating, t), strain, cold, hot);
        if heating {
            self.reset_martensite(cold);
        } else {
            self.reset_austenite(hot);
        }
        if self.physics.is_ideal() {
            let v = self
                .thermal
                .voltage_for_steady_state(target_c)
                .unwrap_or(0.0)
                .min(max_voltage_v);
            self.hold(v, hold_s).map_err(ReachError::Param)
        } else {
            self.settle_at(target_c, max_voltage_v, hold_s)
                .map_err(ReachError::Param)
        }
    }
}

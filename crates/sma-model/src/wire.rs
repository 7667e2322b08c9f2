//! A wire: geometry (Eq. 7), the thermal model and a hysteresis model.

use crate::error::{ParamError, finite, positive};
use crate::hysteresis::Hysteresis;
use crate::physics::{MAX_STEP_C, PhysicsParams};
use crate::thermal::ThermalModel;

/// Geometry, material and environment of one wire on its rig.
///
/// The defaults are the thesis' NiTi wire (see the crate docs for the source
/// of each value): a 130 mm, 0.254 mm (0.010 in) wire in 21 °C antifreeze that
/// the 2.80 V supply limit holds at about 100 °C, 25 °C above A_f.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct WireParams {
    /// Martensitic (un-actuated) length `L`, m.
    pub length_m: f64,
    /// Diameter, m.
    pub diameter_m: f64,
    /// Density `ρ`, kg/m³.
    pub density_kg_per_m3: f64,
    /// Specific heat `c`, J/(kg·K).
    pub specific_heat_j_per_kg_k: f64,
    /// Electrical resistance `R` of the whole length, Ω.
    pub resistance_ohm: f64,
    /// Convective heat-transfer coefficient `h`, W/(m²·K).
    pub convection_w_per_m2_k: f64,
    /// Coolant temperature `T∞`, °C.
    pub ambient_c: f64,
}

impl WireParams {
    /// The thesis' rig.
    pub const THESIS: WireParams = WireParams {
        length_m: 0.130,
        diameter_m: 0.254e-3,
        density_kg_per_m3: 6450.0,
        specific_heat_j_per_kg_k: 837.0,
        resistance_ohm: 2.56,
        convection_w_per_m2_k: 375.0,
        ambient_c: 21.0,
    };

    /// Checks every value; the error names the `wire.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("wire.length_m", self.length_m)?;
        positive("wire.diameter_m", self.diameter_m)?;
        positive("wire.density_kg_per_m3", self.density_kg_per_m3)?;
        positive(
            "wire.specific_heat_j_per_kg_k",
            self.specific_heat_j_per_kg_k,
        )?;
        positive("wire.resistance_ohm", self.resistance_ohm)?;
        positive("wire.convection_w_per_m2_k", self.convection_w_per_m2_k)?;
        finite("wire.ambient_c", self.ambient_c)?;
        if self.ambient_c < -273.15 {
            return Err(ParamError::new(
                "wire.ambient_c",
                self.ambient_c,
                "is below absolute zero",
            ));
        }
        Ok(())
    }

    /// Wire volume `V_w = π d² L / 4`, m³.
    pub fn volume_m3(&self) -> f64 {
        core::f64::consts::PI * self.diameter_m * self.diameter_m * self.length_m / 4.0
    }

    /// Lateral surface `A = π d L`, m².
    pub fn surface_m2(&self) -> f64 {
        core::f64::consts::PI * self.diameter_m * self.length_m
    }

    /// The lumped thermal model of Eq. 1 for this wire.
    pub fn thermal(&self) -> ThermalModel {
        ThermalModel {
            heat_capacity_j_per_k: self.density_kg_per_m3
                * self.specific_heat_j_per_kg_k
                * self.volume_m3(),
            conductance_w_per_k: self.convection_w_per_m2_k * self.surface_m2(),
            resistance_ohm: self.resistance_ohm,
            ambient_c: self.ambient_c,
        }
    }
}

impl Default for WireParams {
    fn default() -> Self {
        Self::THESIS
    }
}

/// Everything observable about a wire at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct WireState {
    /// Simulated time since the wire was made, s.
    pub time_s: f64,
    /// Voltage applied during the last hold, V.
    pub voltage_v: f64,
    /// Wire temperature, °C.
    pub temperature_c: f64,
    /// Austenite phase fraction, 0–1.
    pub phase_fraction: f64,
    /// Contraction strain `ε = ΔL / L`, fraction.
    pub strain: f64,
    /// Current length `L − ΔL = L (1 − ε)` (Eq. 7), m.
    pub length_m: f64,
}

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

/// A wire on its rig: thermal model plus hysteresis, and optionally the
/// non-idealities of a real wire ([`PhysicsParams`], see
/// [`physics`](crate::physics)).
///
/// Without them a hold of any length is one exact thermal step and one
/// hysteresis update: the temperature moves monotonically during a hold and
/// the hysteresis is rate-independent, so no sub-steps are needed. With them
/// a hold is integrated in sub-steps of at most
/// [`MAX_STEP_C`]. [`hold_sampled`](Self::hold_sampled)
/// gives the same end state (up to that integration) with intermediate
/// samples for logging.
///
/// ```
/// use sma_model::{TanhHysteresis, TanhParams, Wire, WireParams};
///
/// let params = WireParams::default();
/// let mut wire = Wire::new(params, TanhHysteresis::<16>::new(TanhParams::default(), params.ambient_c))?;
/// let hot = wire.hold(2.8, 15.0)?; // full supply for one 15 s action
/// assert!(hot.temperature_c > 99.0 && hot.strain > 0.0329);
/// let cold = wire.hold(0.0, 15.0)?;
/// assert!(cold.strain < 0.001);
/// # Ok::<(), sma_model::ParamError>(())
/// ```
///
/// Deserializing checks the parameters, the hysteresis state (as its own
/// `Deserialize` does) and that the temperature, clock and voltage are
/// finite, and recomputes the thermal constants from the parameters.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Wire<H> {
    params: WireParams,
    physics: PhysicsParams,
    thermal: ThermalModel,
    hysteresis: H,
    temperature_c: f64,
    /// dξ/dT of the last integration step, signed by its direction
    /// (negative: cooling), carried from hold to hold so that a hold cut
    /// into many short ones integrates as one.
    #[cfg_attr(feature = "serde", serde(default))]
    phase_slope_per_c: f64,
    time_s: f64,
    voltage_v: f64,
}

#[cfg(feature = "serde")]
impl<'de, H: serde::Deserialize<'de>> serde::Deserialize<'de> for Wire<H> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        /// The serialized form: the fields of [`Wire`], in order.
        #[derive(serde::Deserialize)]
        #[serde(rename = "Wire")]
        struct Repr<H> {
            params: WireParams,
            physics: PhysicsParams,
            #[allow(dead_code, reason = "derived, recomputed from params")]
            thermal: ThermalModel,
            hysteresis: H,
            temperature_c: f64,
            #[serde(default)]
            phase_slope_per_c: f64,
            time_s: f64,
            voltage_v: f64,
        }
        let r = Repr::<H>::deserialize(d)?;
        let check = || -> Result<(), ParamError> {
            r.params.validate()?;
            r.physics.validate()?;
            finite("temperature_c", r.temperature_c)?;
            finite("phase_slope_per_c", r.phase_slope_per_c)?;
            finite("time_s", r.time_s)?;
            finite("voltage_v", r.voltage_v)?;
            Ok(())
        };
        check().map_err(serde::de::Error::custom)?;
        Ok(Self {
            thermal: r.params.thermal(),
            params: r.params,
            physics: r.physics,
            hysteresis: r.hysteresis,
            temperature_c: r.temperature_c,
            phase_slope_per_c: r.phase_slope_per_c,
            time_s: r.time_s,
            voltage_v: r.voltage_v,
        })
    }
}

impl<H: Hysteresis> Wire<H> {
    /// A wire at the hysteresis model's current temperature. Use
    /// [`reset_martensite`](Self::reset_martensite) to start from the
    /// un-actuated state at ambient.
    pub fn new(params: WireParams, hysteresis: H) -> Result<Self, ParamError> {
        Self::with_physics(params, PhysicsParams::IDEAL, hysteresis)
    }

    /// A wire with the non-idealities of `physics`, at the hysteresis
    /// model's current temperature (shifted by the bias stress).
    pub fn with_physics(
        params: WireParams,
        physics: PhysicsParams,
        hysteresis: H,
    ) -> Result<Self, ParamError> {
        params.validate()?;
        physics.validate()?;
        Ok(Self {
            thermal: params.thermal(),
            temperature_c: hysteresis.temperature_c() + physics.transformation_shift_c(),
            phase_slope_per_c: 0.0,
            params,
            physics,
            hysteresis,
            time_s: 0.0,
            voltage_v: 0.0,
        })
    }

    /// The wire parameters.
    pub fn params(&self) -> &WireParams {
        &self.params
    }

    /// The non-idealities in force.
    pub fn physics(&self) -> &PhysicsParams {
        &self.physics
    }

    /// The electrical resistance now, Ω: `wire.resistance_ohm`, or with
    /// phase- and temperature-dependent resistance, `R(ξ, T)`.
    pub fn resistance_ohm(&self) -> f64 {
        self.physics.resistance_ohm(
            self.params.resistance_ohm,
            self.hysteresis.phase_fraction(),
            self.temperature_c,
        )
    }

    /// Strain on the major heating (`heating`) or cooling branch at the wire
    /// temperature `temperature_c` (the bias stress shift applied).
    pub fn major_strain(&self, heating: bool, temperature_c: f64) -> f64 {
        let t = temperature_c - self.physics.transformation_shift_c();
        if heating {
            self.hysteresis.major_heating_strain(t)
        } else {
            self.hysteresis.major_cooling_strain(t)
        }
    }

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
        let hot = if self.physics.resistance_tc_per_c == 0.0 {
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

    fn set_temperature(&mut self, temperature_c: f64) {
        if temperature_c.is_finite() {
            self.temperature_c = temperature_c;
            self.hysteresis
                .update(temperature_c - self.physics.transformation_shift_c());
        }
    }

    /// Integrates a hold of `voltage_v` from `start_s` for `duration_s` with
    /// the non-idealities (see [`physics`](crate::physics)).
    ///
    /// The steps are taken in temperature, towards the steady state of the
    /// power and coolant at the step's start: at most [`MAX_STEP_C`] (ten
    /// times that where neither major branch moves, so nothing can
    /// transform), at most half the way there, so the temperature never
    /// passes the steady state and the hysteresis sees a monotone move. The
    /// hysteresis is updated exactly at each step's end; the time a step
    /// takes is that of the exponential approach with the heat capacity
    /// raised by the latent heat the step actually absorbed.
    fn integrate(&mut self, voltage_v: f64, start_s: f64, duration_s: f64) {
        let c = self.thermal.heat_capacity_j_per_k;
        let g = self.thermal.conductance_w_per_k;
        let latent_j = self.params.density_kg_per_m3
            * self.params.volume_m3()
            * self.physics.latent_heat_j_per_kg;
        let drift = self.physics.ambient_drift_c != 0.0;
        let drift_step_s = self.physics.ambient_drift_period_s / 200.0;
        let shift = self.physics.transformation_shift_c();
        let mut t = self.temperature_c;
        let mut x = self.hysteresis.phase_fraction();
        // dξ/dT along the move (≥ 0 both ways), from the last step; a move
        // that reverses starts flat (a branch leaves a reversal flat).
        let first_gap = self.physics.ambient_c(self.params.ambient_c, start_s)
            + voltage_v * voltage_v
                / self
                    .physics
                    .resistance_ohm(self.params.resistance_ohm, x, t)
                / g
            - t;
        // The carried slope is signed by the direction of its move.
        let carried = self.phase_slope_per_c;
        let mut slope = if (first_gap >= 0.0) == (carried >= 0.0) {
            carried.abs()
        } else {
            0.0
        };
        let mut heating = first_gap >= 0.0;
        let mut elapsed = 0.0;
        // Each pass either ends the hold, settles, or moves at least 1e-3 °C
        // or one drift step towards a steady state: bounded, but guarded.
        for _ in 0..1_000_000 {
            if elapsed >= duration_s {
                break;
            }
            let remaining = duration_s - elapsed;
            let ambient = self
                .physics
                .ambient_c(self.params.ambient_c, start_s + elapsed);
            let r = self
                .physics
                .resistance_ohm(self.params.resistance_ohm, x, t);
            let power_w = voltage_v * voltage_v / r;
            let gap = ambient + power_w / g - t;
            if gap.abs() < 1e-3 {
                // Settled; with a drifting coolant the wire follows it.
                if !drift {
                    self.set_temperature(t + gap);
                    t += gap;
                    break;
                }
                elapsed += remaining.min(drift_step_s);
                let next = self
                    .physics
                    .ambient_c(self.params.ambient_c, start_s + elapsed)
                    + power_w / g;
                self.set_temperature(next);
                t = next;
                x = self.hysteresis.phase_fraction();
                continue;
            }
            let mut max_step = MAX_STEP_C;
            let far = t + gap.signum() * 10.0 * MAX_STEP_C;
            let flat = |h: &H, a: f64, b: f64| {
                (h.major_heating_strain(a - shift) - h.major_heating_strain(b - shift)).abs()
                    + (h.major_cooling_strain(a - shift) - h.major_cooling_strain(b - shift)).abs()
                    < 1e-7
            };
            if slope == 0.0
                && self.physics.resistance_tc_per_c == 0.0
                && flat(&self.hysteresis, t, far)
            {
                max_step = 10.0 * MAX_STEP_C;
            }
            let step = gap.signum() * max_step.min(0.5 * gap.abs());
            let tau = (c + latent_j * slope) / g;
            let ln_step = libm::log(gap / (gap - step));
            let need_s = tau * ln_step;
            let last = need_s >= remaining;
            let t_new = if last {
                t + gap * (1.0 - libm::exp(-remaining / tau))
            } else {
                t + step
            };
            self.set_temperature(t_new);
            let x_new = self.hysteresis.phase_fraction();
            let moved = t_new - t;
            if moved.abs() > 1e-12 {
                slope = ((x_new - x) / moved).max(0.0);
                heating = moved > 0.0;
            }
            // The hold's last step ends it; no Zeno chase of the remainder.
            if last {
                elapsed += remaining;
            } else {
                // The time the step took, with the latent heat it absorbed
                // (the logarithm is the one above when the step moved as
                // planned, which it does but for rounding).
                let tau_true = (c + latent_j * slope) / g;
                let ln_moved = if moved == step {
                    ln_step
                } else {
                    libm::log(gap / (gap - moved))
                };
                let took = tau_true * ln_moved;
                elapsed += if took.is_finite() {
                    took.min(remaining)
                } else {
                    remaining
                };
            }
            t = t_new;
            x = x_new;
        }
        self.temperature_c = t;
        self.phase_slope_per_c = if heating { slope } else { -slope };
    }

    /// The thermal model.
    pub fn thermal(&self) -> &ThermalModel {
        &self.thermal
    }

    /// The hysteresis model.
    pub fn hysteresis(&self) -> &H {
        &self.hysteresis
    }

    /// Full martensite at `temperature_c` (history forgotten: reached by
    /// heating from a cold wire). The clock keeps running.
    pub fn reset_martensite(&mut self, temperature_c: f64) -> WireState {
        self.hysteresis
            .reset_martensite(temperature_c - self.physics.transformation_shift_c());
        self.temperature_c = temperature_c;
        self.phase_slope_per_c = 0.0;
        self.voltage_v = 0.0;
        self.state()
    }

    /// Full austenite at `temperature_c` (history forgotten: reached by
    /// cooling from a fully transformed wire).
    pub fn reset_austenite(&mut self, temperature_c: f64) -> WireState {
        self.hysteresis
            .reset_austenite(temperature_c - self.physics.transformation_shift_c());
        self.temperature_c = temperature_c;
        self.phase_slope_per_c = 0.0;
        self.voltage_v = 0.0;
        self.state()
    }

    /// The current state.
    pub fn state(&self) -> WireState {
        let strain = self.hysteresis.strain();
        WireState {
            time_s: self.time_s,
            voltage_v: self.voltage_v,
            temperature_c: self.temperature_c,
            phase_fraction: self.hysteresis.phase_fraction(),
            strain,
            length_m: self.params.length_m * (1.0 - strain),
        }
    }

    /// Holds `voltage_v` for `duration_s`: one exact thermal step, one
    /// hysteresis update.
    pub fn hold(&mut self, voltage_v: f64, duration_s: f64) -> Result<WireState, ParamError> {
        ThermalModel::check_hold(voltage_v, duration_s)?;
        if self.physics.is_ideal() {
            let t = self
                .thermal
                .step_c(self.temperature_c, voltage_v, duration_s);
            self.set_temperature(t);
        } else {
            self.integrate(voltage_v, self.time_s, duration_s);
        }
        self.time_s += duration_s;
        self.voltage_v = voltage_v;
        Ok(self.state())
    }

    /// Holds `voltage_v` for `duration_s`, yielding the state every
    /// `sample_s` (the last sample lands exactly at the end of the hold). Each
    /// sample's temperature is computed from the start of the hold, so the end
    /// state equals that of [`hold`](Self::hold).
    pub fn hold_sampled(
        &mut self,
        voltage_v: f64,
        duration_s: f64,
        sample_s: f64,
    ) -> Result<HoldSamples<'_, H>, ParamError> {
        ThermalModel::check_hold(voltage_v, duration_s)?;
        positive("sample_s", sample_s)?;
        let n = libm::ceil(duration_s / sample_s - 1e-9).max(0.0) as u64;
        Ok(HoldSamples {
            start_c: self.temperature_c,
            start_s: self.time_s,
            voltage_v,
            duration_s,
            sample_s,
            k: 0,
            n,
            wire: self,
        })
    }
}

/// Iterator over the samples of one hold; see [`Wire::hold_sampled`].
#[derive(Debug)]
pub struct HoldSamples<'w, H> {
    wire: &'w mut Wire<H>,
    start_c: f64,
    start_s: f64,
    voltage_v: f64,
    duration_s: f64,
    sample_s: f64,
    k: u64,
    n: u64,
}

impl<H: Hysteresis> Iterator for HoldSamples<'_, H> {
    type Item = WireState;

    fn next(&mut self) -> Option<WireState> {
        if self.k >= self.n {
            return None;
        }
        self.k += 1;
        let elapsed = if self.k == self.n {
            self.duration_s
        } else {
            (self.k as f64 * self.sample_s).min(self.duration_s)
        };
        let w = &mut *self.wire;
        if w.physics.is_ideal() {
            let t = w.thermal.step_c(self.start_c, self.voltage_v, elapsed);
            w.set_temperature(t);
        } else {
            let done = w.time_s - self.start_s;
            w.integrate(self.voltage_v, w.time_s, elapsed - done);
        }
        w.time_s = self.start_s + elapsed;
        w.voltage_v = self.voltage_v;
        Some(w.state())
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = (self.n - self.k) as usize;
        (left, Some(left))
    }
}

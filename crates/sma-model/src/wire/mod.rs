//! A wire: geometry (Eq. 7), the thermal model and a hysteresis model.

use crate::error::{ParamError, finite, positive};
use crate::hysteresis::Hysteresis;
use crate::physics::PhysicsParams;
use crate::thermal::ThermalModel;

mod reach;
mod step;
mod stress;

pub use reach::{ReachError, SETTLE_ITERATIONS};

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
#[derive(Debug, Clone, Copy, PartialEq, Default)]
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

/// A wire on its rig: thermal model plus hysteresis, and optionally the
/// non-idealities of a real wire ([`PhysicsParams`], see
/// [`physics`](crate::physics)).
///
/// Without them a hold of any length is one exact thermal step and one
/// hysteresis update: the temperature moves monotonically during a hold and
/// the hysteresis is rate-independent, so no sub-steps are needed. With them
/// a hold is integrated in sub-steps of at most
/// [`MAX_STEP_C`](crate::physics::MAX_STEP_C). [`hold_sampled`](Self::hold_sampled)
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

//! What a real NiTi wire has beyond the thesis' model, each effect off by
//! default and switched on by its own `[physics]` key.
//!
//! | effect | key | value for Flexinol | source |
//! |---|---|---|---|
//! | latent heat of transformation | `latent_heat_j_per_kg` | 24,200 J/kg | Dynalloy, *Technical characteristics of Flexinol actuator wires*: 5.78 cal/g |
//! | phase-dependent resistance | `austenite_resistance_ratio` | 1.25 resistivity (100 / 80 µΩ·cm); about 1.17 for the whole wire with its 3.3 % shortening | Dynalloy; many rigs measure a wire that is 10–20 % *less* resistive when actuated (ratio 0.8–0.9), so both signs are allowed |
//! | temperature coefficient of resistance | `resistance_tc_per_c` | about 5e-4 /°C | typical for NiTi alloys |
//! | R-phase: the resistance's rise on cooling before martensite forms (the resistance–strain map's hysteresis) | `r_phase_resistance_rise`, `r_phase_start_c`, `r_phase_width_c` | a rise of a few per cent of the martensitic resistance, starting some 10 °C above M_s | Antonucci et al., *Thermochimica Acta* 462 (2007) 64–69; Gurley, Seelecke et al., *JIMSS* 2013, doi 10.1177/1045389X13486715 |
//! | coolant drift | `ambient_drift_c`, `ambient_drift_period_s` | rig-specific | a bath or room that warms and cools over the hour |
//! | bias stress | `stress_mpa`, `reference_stress_mpa`, `clausius_clapeyron_mpa_per_c` | 6–8 MPa/°C | Clausius–Clapeyron slope of NiTi (Dynalloy; Otsuka & Wayman, *Shape Memory Materials*, 1998) |
//!
//! # The heat balance
//!
//! With these effects the lumped balance of Eq. 1 becomes
//!
//! ```text
//! ρ c V_w dT/dt = V² / R(ξ, T) − h A (T − T∞(t)) − ρ V_w L dξ/dt
//! R(ξ, T) = R (1 + (r_A − 1) ξ + k_R ξ w(T)) (1 + α (T − 20 °C))
//! w(T)    = 1 / (1 + e^((T − T_R − Δσ / C_CC) / s_R))
//! T∞(t)   = T∞ + ΔT∞ sin(2π t / P)
//! ```
//!
//! where `ξ` is the austenite fraction the hysteresis gives at the
//! temperature `T − (σ − σ_ref) / C_CC` (a higher bias stress raises every
//! transformation temperature by `Δσ / C_CC`). Along a branch `ξ` is a
//! function of `T`, so the latent term acts as an extra heat capacity
//! `ρ V_w L dξ/dT` while the wire transforms: it slows heating and cooling
//! through the transformation and leaves steady states unchanged. Phase
//! dependence of `R` makes the voltage → temperature map itself hysteretic.
//!
//! The **R-phase** term `k_R ξ w(T)` is the part of the austenite that has
//! turned to the rhombohedral R-phase: austenite (`ξ`) below its start
//! temperature `T_R` (the logistic `w`, of width `s_R`), more resistive by
//! `k_R` of the martensitic resistance. The R-phase transformation's own
//! hysteresis is a few degrees, so it is a function of the temperature; it
//! makes the resistance–strain map hysteretic because, at one strain (one
//! `ξ`), the cooling branch runs 20–30 °C colder than the heating one: on
//! cooling the wire reads more resistive at the same strain (in R–T
//! records, the peak before the drop; Antonucci et al. 2007), on heating
//! it hardly does. No state is added: `R` stays a function of `(ξ, T)`.
//!
//! Unlike the thesis' model, the equation is no longer linear in `T`, so a
//! hold is integrated in steps ([`Wire::hold`](crate::Wire::hold)) taken in
//! temperature: each moves the temperature at most [`MAX_STEP_C`] and at
//! most half way to the steady state of the moment, so it never passes it
//! and the hysteresis sees the monotone move it would see on a real wire;
//! the phase is exact at every step's end, and the time a step takes is that
//! of the exponential approach with the latent heat it absorbed.

use crate::error::{ParamError, finite};

/// Largest temperature change of one integration sub-step, °C.
pub const MAX_STEP_C: f64 = 1.0;

/// Reference temperature of [`PhysicsParams::resistance_tc_per_c`], °C.
pub const RESISTANCE_REFERENCE_C: f64 = 20.0;

/// Current below which a measured resistance is not given
/// ([`measured_resistance_ohm`]), A: at 0 V a shunt reads its offset and
/// noise, and V / I would be noise over noise.
pub const MIN_RESISTANCE_CURRENT_A: f64 = 0.01;

/// The resistance of a wire from its measured voltage and current, `V / I`,
/// Ω; `None` when the current is not finite or below
/// [`MIN_RESISTANCE_CURRENT_A`] (a wire at rest), or the voltage is not
/// finite.
pub fn measured_resistance_ohm(voltage_v: f64, current_a: f64) -> Option<f64> {
    (voltage_v.is_finite() && current_a.is_finite() && current_a.abs() >= MIN_RESISTANCE_CURRENT_A)
        .then(|| voltage_v / current_a)
}

/// The non-idealities of a real wire (see the module docs). The default
/// switches every one off, which is the thesis' model exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct PhysicsParams {
    /// Latent heat of the martensite ⇄ austenite transformation, J/kg
    /// (0: off; Flexinol 24,200).
    pub latent_heat_j_per_kg: f64,
    /// Resistance of the fully austenitic wire over that of the martensitic
    /// one (`wire.resistance_ohm`), at the same temperature, length change
    /// included (1: off).
    pub austenite_resistance_ratio: f64,
    /// Temperature coefficient of the resistance around 20 °C, 1/°C (0: off).
    pub resistance_tc_per_c: f64,
    /// Resistance rise of the R-phase over the martensitic resistance, as
    /// a fraction of it (`k_R`, 0: off; see the module docs).
    pub r_phase_resistance_rise: f64,
    /// Temperature below which austenite turns to R-phase (the midpoint of
    /// its onset, `T_R`, at the reference stress), °C.
    pub r_phase_start_c: f64,
    /// Width of the R-phase's onset (`s_R`, the logistic's scale), °C.
    pub r_phase_width_c: f64,
    /// Amplitude of a sinusoidal drift of the coolant temperature, °C (0: off).
    pub ambient_drift_c: f64,
    /// Period of the coolant drift, s.
    pub ambient_drift_period_s: f64,
    /// Bias stress on the wire, MPa.
    pub stress_mpa: f64,
    /// The stress at which the hysteresis constants hold, MPa (equal to
    /// `stress_mpa`: no shift).
    pub reference_stress_mpa: f64,
    /// Clausius–Clapeyron slope: stress per degree of transformation
    /// temperature shift, MPa/°C.
    pub clausius_clapeyron_mpa_per_c: f64,
}

impl PhysicsParams {
    /// Every effect off: the thesis' model.
    pub const IDEAL: PhysicsParams = PhysicsParams {
        latent_heat_j_per_kg: 0.0,
        austenite_resistance_ratio: 1.0,
        resistance_tc_per_c: 0.0,
        r_phase_resistance_rise: 0.0,
        r_phase_start_c: 60.0,
        r_phase_width_c: 3.0,
        ambient_drift_c: 0.0,
        ambient_drift_period_s: 3600.0,
        stress_mpa: 0.0,
        reference_stress_mpa: 0.0,
        clausius_clapeyron_mpa_per_c: 7.0,
    };

    /// Whether every effect is off (then a hold is one exact step).
    pub fn is_ideal(&self) -> bool {
        self.latent_heat_j_per_kg == 0.0
            && self.austenite_resistance_ratio == 1.0
            && self.resistance_tc_per_c == 0.0
            && self.r_phase_resistance_rise == 0.0
            && self.ambient_drift_c == 0.0
            && self.stress_mpa == self.reference_stress_mpa
    }

    /// Checks signs and finiteness; the error names the `physics.*` key
    /// (ranges are in [`RANGES`](crate::RANGES)).
    pub fn validate(&self) -> Result<(), ParamError> {
        for (key, v) in [
            ("physics.latent_heat_j_per_kg", self.latent_heat_j_per_kg),
            (
                "physics.austenite_resistance_ratio",
                self.austenite_resistance_ratio,
            ),
            ("physics.resistance_tc_per_c", self.resistance_tc_per_c),
            (
                "physics.r_phase_resistance_rise",
                self.r_phase_resistance_rise,
            ),
            ("physics.r_phase_start_c", self.r_phase_start_c),
            ("physics.r_phase_width_c", self.r_phase_width_c),
            ("physics.ambient_drift_c", self.ambient_drift_c),
            (
                "physics.ambient_drift_period_s",
                self.ambient_drift_period_s,
            ),
            ("physics.stress_mpa", self.stress_mpa),
            ("physics.reference_stress_mpa", self.reference_stress_mpa),
            (
                "physics.clausius_clapeyron_mpa_per_c",
                self.clausius_clapeyron_mpa_per_c,
            ),
        ] {
            finite(key, v)?;
        }
        crate::error::non_negative("physics.latent_heat_j_per_kg", self.latent_heat_j_per_kg)?;
        crate::error::positive(
            "physics.austenite_resistance_ratio",
            self.austenite_resistance_ratio,
        )?;
        crate::error::non_negative(
            "physics.r_phase_resistance_rise",
            self.r_phase_resistance_rise,
        )?;
        crate::error::positive("physics.r_phase_width_c", self.r_phase_width_c)?;
        crate::error::positive(
            "physics.ambient_drift_period_s",
            self.ambient_drift_period_s,
        )?;
        crate::error::positive(
            "physics.clausius_clapeyron_mpa_per_c",
            self.clausius_clapeyron_mpa_per_c,
        )?;
        Ok(())
    }

    /// Resistance of a wire whose martensitic resistance is
    /// `resistance_ohm`, at austenite fraction `phase_fraction` and
    /// temperature `temperature_c`, Ω (never below 1 % of it).
    pub fn resistance_ohm(
        &self,
        resistance_ohm: f64,
        phase_fraction: f64,
        temperature_c: f64,
    ) -> f64 {
        let xi = phase_fraction.clamp(0.0, 1.0);
        let mut phase = 1.0 + (self.austenite_resistance_ratio - 1.0) * xi;
        if self.r_phase_resistance_rise != 0.0 {
            phase += self.r_phase_resistance_rise * xi * self.r_phase_share(temperature_c);
        }
        let thermal = 1.0 + self.resistance_tc_per_c * (temperature_c - RESISTANCE_REFERENCE_C);
        resistance_ohm * (phase * thermal).max(0.01)
    }

    /// The share of the austenite that is R-phase at wire temperature
    /// `temperature_c`, `w(T)` of the module docs: 1/2 at the start
    /// temperature (shifted by the stress as the transformation is).
    pub fn r_phase_share(&self, temperature_c: f64) -> f64 {
        let z = (temperature_c - self.r_phase_start_c - self.transformation_shift_c())
            / self.r_phase_width_c;
        // Past 40 widths the share is 0 or 1 to the last bit.
        if z > 40.0 {
            0.0
        } else if z < -40.0 {
            1.0
        } else {
            1.0 / (1.0 + libm::exp(z))
        }
    }

    /// Coolant temperature at time `time_s` for a mean of `ambient_c`, °C.
    pub fn ambient_c(&self, ambient_c: f64, time_s: f64) -> f64 {
        if self.ambient_drift_c == 0.0 {
            return ambient_c;
        }
        let phase = 2.0 * core::f64::consts::PI * time_s / self.ambient_drift_period_s;
        ambient_c + self.ambient_drift_c * libm::sin(phase)
    }

    /// How much the bias stress raises every transformation temperature, °C.
    pub fn transformation_shift_c(&self) -> f64 {
        (self.stress_mpa - self.reference_stress_mpa) / self.clausius_clapeyron_mpa_per_c
    }
}

impl Default for PhysicsParams {
    fn default() -> Self {
        Self::IDEAL
    }
}

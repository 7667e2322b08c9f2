//! Wires for virtual rigs that are **not** the learner's model.
//!
//! A figure measured on the learner's own model shows that the code is
//! right, not that it works on a wire: the learner, the fit and an ideal
//! virtual rig would share one model family, and "100 %" would be true by
//! construction. These presets are wires of another family: a Preisach
//! density chosen here, with skewed and asymmetric transformation
//! distributions that no tanh branch pair describes, and every non-ideality
//! of [`physics`](crate::physics) switched on. `sma virtual-daq --preset
//! NAME` serves them; `docs/sim-to-real.md` measures the workflow on them.
//!
//! | preset | hysteresis | heating / cooling width | R austenite / martensite | latent heat | coolant drift | stress shift |
//! |---|---|---|---|---|---|---|
//! | `ideal` | the default tanh model (the learner's own) | 30 / 30 °C | 1 | off | off | off |
//! | `flexinol` | Preisach: heating hysterons skewed low, cooling skewed high, coupled widths | 32 / 26 °C | 0.85 | 24.2 J/g | ±1.5 °C over 30 min | +2.9 °C (170 vs 150 MPa) |
//! | `dynalloy` | Preisach: heating skewed high, cooling skewed low, wider coupling | 34 / 25 °C | 1.17 (+5e-4/°C) | 24.2 J/g | ±2 °C over 40 min | −2.9 °C (130 vs 150 MPa) |
//!
//! Both non-ideal presets also differ from the thesis wire in resistance,
//! convection and strain range, and their virtual rigs add sensor noise.

use crate::config::ModelConfig;
use crate::error::ParamError;
use crate::noise::SensorNoise;
use crate::physics::PhysicsParams;
use crate::preisach::{Preisach, PreisachPlane};
use crate::tanh::TanhHysteresis;

/// Sensor noise of a bench: a strain gauge of 0.005 % strain and a
/// thermocouple of 0.5 °C (standard deviations); what `sma virtual-daq
/// --noise` adds and what the real-wire presets have.
pub const BENCH_NOISE: SensorNoise = SensorNoise {
    strain_sigma: 5e-5,
    temperature_sigma_c: 0.5,
};

/// A named virtual wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RigPreset {
    /// The learner's default model: for testing the code, never for a claim
    /// about real wires.
    Ideal,
    /// A wire 15 % less resistive when actuated, as many measured Flexinol
    /// rigs are, with skewed Preisach hysteresis.
    Flexinol,
    /// A wire more resistive when actuated, as Dynalloy's resistivities
    /// (80 → 100 µΩ·cm) say, with a differently skewed hysteresis.
    Dynalloy,
}

/// The shape of a preset's hysteron density.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Density {
    /// Switching-up temperatures α: start, finish, Beta shape (a, b).
    alpha: (f64, f64, f64, f64),
    /// Switching-down temperatures β: start, finish, Beta shape (a, b).
    beta: (f64, f64, f64, f64),
    /// Coupling of a hysteron's width α − β: mean and spread, °C.
    width: (f64, f64),
}

fn beta_shape(t: f64, (lo, hi, a, b): (f64, f64, f64, f64)) -> f64 {
    let u = (t - lo) / (hi - lo);
    if u <= 0.0 || u >= 1.0 {
        0.0
    } else {
        libm::pow(u, a - 1.0) * libm::pow(1.0 - u, b - 1.0)
    }
}

impl Density {
    fn mass(&self, alpha_c: f64, beta_c: f64) -> f64 {
        if alpha_c < beta_c {
            return 0.0;
        }
        let z = (alpha_c - beta_c - self.width.0) / self.width.1;
        beta_shape(alpha_c, self.alpha) * beta_shape(beta_c, self.beta) * libm::exp(-0.5 * z * z)
    }

    fn bounds(&self) -> (f64, f64) {
        (
            self.alpha.0.min(self.beta.0) - 1.0,
            self.alpha.1.max(self.beta.1) + 1.0,
        )
    }
}

impl RigPreset {
    /// Every preset.
    pub const ALL: [RigPreset; 3] = [RigPreset::Ideal, RigPreset::Flexinol, RigPreset::Dynalloy];

    /// The name `sma virtual-daq --preset` takes.
    pub fn name(self) -> &'static str {
        match self {
            RigPreset::Ideal => "ideal",
            RigPreset::Flexinol => "flexinol",
            RigPreset::Dynalloy => "dynalloy",
        }
    }

    /// The preset called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// One line on what the preset is.
    pub fn about(self) -> &'static str {
        match self {
            RigPreset::Ideal => {
                "the learner's default tanh model (tests of the code, not of a wire)"
            }
            RigPreset::Flexinol => {
                "skewed Preisach wire, 15 % less resistive actuated, latent heat, drifting coolant, stress shift"
            }
            RigPreset::Dynalloy => {
                "skewed Preisach wire, 17 % more resistive actuated, latent heat, drifting coolant, stress shift"
            }
        }
    }

    fn density(self) -> Option<Density> {
        match self {
            RigPreset::Ideal => None,
            RigPreset::Flexinol => Some(Density {
                alpha: (47.0, 79.0, 2.0, 3.2),
                beta: (30.0, 56.0, 3.0, 1.8),
                width: (19.0, 7.0),
            }),
            RigPreset::Dynalloy => Some(Density {
                alpha: (50.0, 84.0, 3.0, 2.0),
                beta: (33.0, 58.0, 1.8, 2.6),
                width: (23.0, 9.0),
            }),
        }
    }

    /// The sensor noise of the preset's rig: that of a bench's strain gauge
    /// and thermocouple (0.005 % strain, 0.5 °C) for the real-wire presets,
    /// none for `ideal`.
    pub fn noise(self) -> SensorNoise {
        match self {
            RigPreset::Ideal => SensorNoise::default(),
            RigPreset::Flexinol | RigPreset::Dynalloy => BENCH_NOISE,
        }
    }

    /// The preset's configuration: wire, supply, physics and sensors (its
    /// `[tanh]` section is the default one, which this wire does not follow
    /// unless the preset is `ideal`; `[preisach]` gives its strain range).
    pub fn config(self) -> ModelConfig {
        let mut c = ModelConfig::default();
        match self {
            RigPreset::Ideal => {}
            RigPreset::Flexinol => {
                c.wire.resistance_ohm = 2.70;
                c.wire.convection_w_per_m2_k = 390.0;
                c.preisach.strain_max = 0.0338;
                c.physics = PhysicsParams {
                    latent_heat_j_per_kg: 24_200.0,
                    austenite_resistance_ratio: 0.85,
                    resistance_tc_per_c: 0.0,
                    r_phase_resistance_rise: 0.0,
                    r_phase_start_c: 54.0,
                    r_phase_width_c: 3.0,
                    ambient_drift_c: 1.5,
                    ambient_drift_period_s: 1800.0,
                    stress_mpa: 170.0,
                    reference_stress_mpa: 150.0,
                    clausius_clapeyron_mpa_per_c: 7.0,
                };
            }
            RigPreset::Dynalloy => {
                c.wire.resistance_ohm = 2.45;
                c.wire.convection_w_per_m2_k = 360.0;
                c.preisach.strain_max = 0.0326;
                c.physics = PhysicsParams {
                    latent_heat_j_per_kg: 24_200.0,
                    austenite_resistance_ratio: 1.17,
                    resistance_tc_per_c: 5e-4,
                    r_phase_resistance_rise: 0.0,
                    r_phase_start_c: 58.0,
                    r_phase_width_c: 3.0,
                    ambient_drift_c: 2.0,
                    ambient_drift_period_s: 2400.0,
                    stress_mpa: 130.0,
                    reference_stress_mpa: 150.0,
                    clausius_clapeyron_mpa_per_c: 7.0,
                };
            }
        }
        c
    }

    /// The preset's hysteresis, fully martensitic at `temperature_c` (the
    /// hysteresis' own temperature; see [`Wire::with_physics`](crate::Wire::with_physics)).
    pub fn hysteresis(
        self,
        temperature_c: f64,
    ) -> Result<std::boxed::Box<dyn crate::DynHysteresis>, ParamError> {
        let c = self.config();
        match self.density() {
            None => Ok(std::boxed::Box::new(TanhHysteresis::<16>::new(
                c.tanh,
                temperature_c,
            ))),
            Some(d) => {
                let (lo, hi) = d.bounds();
                let plane = PreisachPlane::from_density(lo, hi, |a, b| d.mass(a, b))?;
                Ok(std::boxed::Box::new(Preisach::<64>::with_plane(
                    c.preisach,
                    plane,
                    temperature_c,
                )?))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_non_ideal_presets_transform_over_their_widths_and_are_valid() {
        for p in [RigPreset::Flexinol, RigPreset::Dynalloy] {
            let c = p.config();
            c.validate().expect("valid config");
            assert!(!c.physics.is_ideal());
            let h = p.hysteresis(21.0).expect("plane");
            let max = c.preisach.strain_max;
            let d = p.density().expect("density");
            // Nothing transforms below the first α, all of it by the last.
            assert!(h.major_heating_strain(d.alpha.0 - 1.5) < 1e-9);
            assert!((h.major_heating_strain(d.alpha.1 + 1.5) - max).abs() < 1e-9);
            assert!((h.major_cooling_strain(d.beta.1 + 1.5) - max).abs() < 1e-9);
            assert!(h.major_cooling_strain(d.beta.0 - 1.5) < 1e-9);
            assert_eq!(RigPreset::from_name(p.name()), Some(p));
        }
    }
}

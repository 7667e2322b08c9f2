//! Identifying a wire from its data.
//!
//! - [`fit_tanh`]: the constants of Eq. 11–12 from a temperature–strain
//!   record, by Levenberg–Marquardt least squares (the `levenberg-marquardt`
//!   crate on nalgebra). The residuals come from running the full hysteresis
//!   model (minor loops and all) along the recorded temperatures, so data
//!   with minor loops fits as well as clean major loops.
//! - [`fit_preisach`]: the transformation temperatures and strain range of
//!   the modified Preisach model, the same way, each constant held to its
//!   physical range (a noisy record's lowest strain is slightly negative;
//!   that is noise, not a reason to refuse).
//! - [`fit_thermal`]: the heat balance of a real wire (see
//!   [`physics`](crate::physics)) from a record of held voltages
//!   ([`RigSample`]s, as `sma sim --voltages` writes):
//!   1. **steady state**: from the settled end of every hold, the coolant
//!      temperature `T∞` (0 V holds), `K0 = R_M·hA` and the resistance ratio
//!      `r = R_A / R_M` in `V² / (T − T∞) = K0 (1 + (r − 1) ξ)` (optionally
//!      `(1 + α (T − 20 °C))` when the record determines `α`), with `ξ` the
//!      austenite fraction read from the strain;
//!   2. **time constant** `τ` from the transients of holds that do not
//!      change phase (`|Δξ| ≤` [`STABLE_PHASE_CHANGE`]), so that latent heat
//!      does not lengthen it; then `hA = ρ c V_w / τ`, hence `h` and
//!      `R_M = K0 / hA`.
//! - [`fit_latent_heat`]: replays the record's holds on the fitted wire
//!   ([`replay`], [`Wire::with_physics`](crate::Wire::with_physics) with the
//!   fitted hysteresis) for candidate latent heats and keeps the best, if it
//!   clearly improves the transients of the holds that transform.
//!
//! Each refuses data that cannot determine a constant (no transformation in
//! one direction, no transient) instead of returning a confident wrong
//! number, and refuses a constant outside its physical range
//! ([`RANGES`]) by key.
//!
//! Heating and cooling are decided from the commanded voltages
//! ([`directions_from_voltages`]: a hold whose voltage is above the previous
//! one heats), which sensor noise cannot flip; a record without voltages (a
//! temperature sweep) uses its consecutive temperatures
//! ([`directions_from_temperatures`]).

mod hysteresis;
mod latent;
mod lm;
mod records;
mod samples;
mod steady;
mod thermal;
mod transient;

#[cfg(test)]
mod tests;

pub use hysteresis::{
    PreisachFit, TanhFit, fit_preisach, fit_tanh, simulate_preisach, simulate_tanh,
};
pub use latent::{LatentHeatFit, MAX_LATENT_HEAT_J_PER_KG, Replay, fit_latent_heat, replay};
pub use records::{
    Hold, directions_from_temperatures, directions_from_voltages, holds, start_state,
};
pub use samples::{Coolant, HoldSummary, RigSample, SETTLED_SHARE, STABLE_PHASE_CHANGE};
pub use steady::SteadyStateFit;
pub use thermal::{ThermalFit, fit_thermal};
pub use transient::TimeConstantFit;

use crate::config::{ModelConfig, RANGES};
use crate::error::ParamError;

/// Why a fit could not be made.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum FitError {
    /// Too few points.
    TooFewPoints(usize),
    /// The data cannot determine this constant, and why.
    NotIdentifiable {
        /// The constant.
        parameter: &'static str,
        /// What is missing from the data.
        reason: &'static str,
    },
    /// The optimizer did not converge.
    NoConvergence(String),
    /// A fitted constant is outside its physical range: the key, the value
    /// and the range.
    OutOfRange(ParamError),
    /// Two inputs that must have one entry per point do not.
    LengthMismatch {
        /// What was short or long.
        what: &'static str,
        /// Entries expected (the points).
        expected: usize,
        /// Entries given.
        got: usize,
    },
}

impl core::fmt::Display for FitError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FitError::TooFewPoints(n) => write!(f, "{n} points are too few to fit"),
            FitError::NotIdentifiable { parameter, reason } => {
                write!(f, "cannot determine {parameter}: {reason}")
            }
            FitError::NoConvergence(why) => write!(f, "the fit did not converge: {why}"),
            FitError::OutOfRange(e) => write!(
                f,
                "the fitted {e}: the record does not describe a physical wire (check its columns and units)"
            ),
            FitError::LengthMismatch {
                what,
                expected,
                got,
            } => write!(f, "{what}: {got} entries for {expected} points"),
        }
    }
}

impl std::error::Error for FitError {}

/// Refuses a value of `cfg` outside its physical range, for every key of
/// the sections `sections` (`"tanh."`, `"wire."`, …).
fn check_ranges(cfg: &ModelConfig, sections: &[&str]) -> Result<(), FitError> {
    for r in RANGES
        .iter()
        .filter(|r| sections.iter().any(|s| r.key.starts_with(s)))
    {
        let v = cfg.get(r.key).unwrap_or(f64::NAN);
        if !(v >= r.min && v <= r.max) {
            return Err(FitError::OutOfRange(ParamError::new(r.key, v, r.reason)));
        }
    }
    Ok(())
}

/// How far off a strain may be and still count as fitted: 0.05 % strain,
/// the tolerance the learner's goals are judged by.
pub const STRAIN_TOLERANCE: f64 = 0.0005;

/// Strain residuals of a model against a record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrainResiduals {
    /// Largest |model − data|, strain (fraction).
    pub max: f64,
    /// RMS of the same.
    pub rms: f64,
    /// Points more than [`STRAIN_TOLERANCE`] off.
    pub over_tolerance: usize,
    /// Points compared (those with a finite model and data).
    pub points: usize,
}

impl StrainResiduals {
    /// The residuals of `model` against `data`, point by point.
    pub fn new(model: &[f64], data: &[f64]) -> Self {
        let (mut max, mut sum, mut over, mut n) = (0.0f64, 0.0, 0, 0);
        for (m, d) in model.iter().zip(data) {
            let e = (m - d).abs();
            if e.is_finite() {
                max = max.max(e);
                sum += e * e;
                over += usize::from(e > STRAIN_TOLERANCE);
                n += 1;
            }
        }
        Self {
            max,
            rms: (sum / n.max(1) as f64).sqrt(),
            over_tolerance: over,
            points: n,
        }
    }
}

/// Temperature residuals of a model against a record, °C.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemperatureResiduals {
    /// Largest |model − data|, °C.
    pub max_c: f64,
    /// RMS of the same, °C.
    pub rms_c: f64,
    /// Points compared.
    pub points: usize,
}

impl TemperatureResiduals {
    fn new(pairs: impl Iterator<Item = (f64, f64)>) -> Self {
        let (mut max, mut sum, mut n) = (0.0f64, 0.0, 0);
        for (m, d) in pairs {
            let e = (m - d).abs();
            if e.is_finite() {
                max = max.max(e);
                sum += e * e;
                n += 1;
            }
        }
        Self {
            max_c: max,
            rms_c: (sum / n.max(1) as f64).sqrt(),
            points: n,
        }
    }
}

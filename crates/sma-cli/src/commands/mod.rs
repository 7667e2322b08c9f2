//! One module per subcommand.

pub mod adapt;
pub mod assembly;
pub mod bench;
pub mod calibrate;
pub mod characterize;
pub mod conformance;
pub mod daq;
pub mod fit;
pub mod learn;
pub mod plant;
pub mod plot;
pub mod run;
pub mod sim;
pub mod table;
pub mod test;
pub mod validate;

use sma_model::{Hysteresis, ModelConfig, Preisach, TanhHysteresis};

/// Reversal memories of the tanh and Preisach models used by the CLI: the
/// learner's (`ModelConfig::learner_hysteresis`).
pub use sma_model::{PREISACH_MEMORY, TANH_MEMORY};

/// Which hysteresis model to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelKind {
    /// Hyperbolic-tangent model (Eq. 11–12): fast, used for learning.
    Tanh,
    /// Modified Preisach model (Ch. V): parameterized by Table 2.
    Preisach,
    /// Preisach model of the measured hysteron density in `[density]`
    /// (`sma fit --model density` writes it); the default when it is set.
    Density,
}

impl ModelKind {
    /// `"tanh"`, `"Preisach"` or `"density Preisach"`.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Tanh => "tanh",
            ModelKind::Preisach => "Preisach",
            ModelKind::Density => "density Preisach",
        }
    }

    /// `--model`, or the learner's model of `cfg` without it: the density
    /// Preisach model when `[density]` is set, else tanh. `--model density`
    /// without a `[density]` section is refused.
    pub fn choose(cfg: &ModelConfig, flag: Option<ModelKind>) -> Result<ModelKind, CliError> {
        match flag {
            Some(ModelKind::Density) if !cfg.density.is_set() => Err(CliError::Usage(
                "--model density: the configuration has no [density] section (all its cells are \
                 0); fit one with `sma fit --model density --out FILE` and pass --config FILE"
                    .into(),
            )),
            Some(kind) => Ok(kind),
            None if cfg.density.is_set() => Ok(ModelKind::Density),
            None => Ok(ModelKind::Tanh),
        }
    }
}

/// A fully martensitic model of the chosen kind at `temperature_c`.
pub fn hysteresis(cfg: &ModelConfig, kind: ModelKind, temperature_c: f64) -> Box<dyn Hysteresis> {
    match kind {
        ModelKind::Tanh => Box::new(TanhHysteresis::<TANH_MEMORY>::new(cfg.tanh, temperature_c)),
        ModelKind::Preisach => Box::new(
            Preisach::<PREISACH_MEMORY>::new(cfg.preisach, temperature_c)
                .expect("the configuration was validated when loaded"),
        ),
        ModelKind::Density => Box::new(
            Preisach::<PREISACH_MEMORY>::from_density(cfg.preisach, &cfg.density, temperature_c)
                .expect("the configuration was validated when loaded, [density] checked set"),
        ),
    }
}

use crate::error::CliError;

/// Strain fraction → percent, for output.
pub fn pct(strain: f64) -> f64 {
    strain * 100.0
}

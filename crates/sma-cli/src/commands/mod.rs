//! One module per subcommand.

pub mod adapt;
pub mod bench;
pub mod characterize;
pub mod daq;
pub mod fit;
pub mod learn;
pub mod plant;
pub mod plot;
pub mod sim;
pub mod table;
pub mod test;
pub mod validate;

use sma_model::{Hysteresis, ModelConfig, Preisach, TanhHysteresis};

/// Reversal memory of the tanh model used by the CLI.
pub const TANH_MEMORY: usize = 16;
/// Reversal memory of the Preisach model used by the CLI.
pub const PREISACH_MEMORY: usize = 64;

/// Which hysteresis model to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelKind {
    /// Hyperbolic-tangent model (Eq. 11–12): fast, used for learning.
    Tanh,
    /// Modified Preisach model (Ch. V): parameterized by Table 2.
    Preisach,
}

impl ModelKind {
    /// `"tanh"` or `"Preisach"`.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Tanh => "tanh",
            ModelKind::Preisach => "Preisach",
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
    }
}

/// Strain fraction → percent, for output.
pub fn pct(strain: f64) -> f64 {
    strain * 100.0
}

//! The whole model configuration: every constant a user may change.

use crate::error::{ParamError, positive};
use crate::preisach::PreisachParams;
use crate::tanh::TanhParams;
use crate::wire::WireParams;

/// The power supply of the rig.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct SupplyParams {
    /// Highest voltage the supply delivers, V (thesis: 0.00–2.80 V).
    pub max_voltage_v: f64,
}

impl SupplyParams {
    /// The thesis' supply.
    pub const THESIS: SupplyParams = SupplyParams { max_voltage_v: 2.8 };

    /// Checks the values; the error names the `supply.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("supply.max_voltage_v", self.max_voltage_v)?;
        Ok(())
    }
}

impl Default for SupplyParams {
    fn default() -> Self {
        Self::THESIS
    }
}

/// Every model constant, as read from a `--config` TOML file. Missing keys
/// take the thesis defaults; unknown keys are an error.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct ModelConfig {
    /// Wire geometry, material and coolant.
    pub wire: WireParams,
    /// Power supply.
    pub supply: SupplyParams,
    /// Tanh hysteresis constants (Eq. 11–12).
    pub tanh: TanhParams,
    /// Modified Preisach material parameters (Table 2).
    pub preisach: PreisachParams,
}

impl ModelConfig {
    /// Checks every section; the error names the offending key.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.wire.validate()?;
        self.supply.validate()?;
        self.tanh.validate()?;
        self.preisach.validate()?;
        Ok(())
    }
}

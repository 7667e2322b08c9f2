//! The model block of a format-3 image (flag bit 3): the policy's model,
//! which a device replays beside the wire ([`crate::twin`]). 22 `f64`,
//! little-endian, at offset [`MODEL_OFFSET`], in the order of
//! [`MODEL_KEYS`] (the configuration keys of `sma config`): the supply
//! limit, the wire's geometry, material and coolant, the tanh constants
//! (Eq. 11–12) and the `[physics]` non-idealities. `f64` so that the device
//! replays exactly the model the host does.

use sma_model::{ModelConfig, ParamError, TanhHysteresis, Wire};

use crate::twin::Twin;

/// Offset of the model block in an image with [`FLAG_MODEL`](super::FLAG_MODEL).
pub const MODEL_OFFSET: usize = super::HEADER_LEN;
/// The configuration keys of the model block, in its order (one `f64` each).
pub const MODEL_KEYS: [&str; 22] = [
    "supply.max_voltage_v",
    "wire.length_m",
    "wire.diameter_m",
    "wire.density_kg_per_m3",
    "wire.specific_heat_j_per_kg_k",
    "wire.resistance_ohm",
    "wire.convection_w_per_m2_k",
    "wire.ambient_c",
    "tanh.h",
    "tanh.ct_l_c",
    "tanh.ct_r_c",
    "tanh.a_h_per_c",
    "tanh.s_h_per_c",
    "tanh.c_s",
    "physics.latent_heat_j_per_kg",
    "physics.austenite_resistance_ratio",
    "physics.resistance_tc_per_c",
    "physics.ambient_drift_c",
    "physics.ambient_drift_period_s",
    "physics.stress_mpa",
    "physics.reference_stress_mpa",
    "physics.clausius_clapeyron_mpa_per_c",
];
/// Bytes of the model block.
pub const MODEL_LEN: usize = 8 * MODEL_KEYS.len();

/// The model of a policy as its image carries it: the tanh constants, the
/// wire, its `[physics]` and the supply. A policy learned on a measured
/// density (`[density]`, the Preisach model `sma fit` and `sma adapt`
/// write) carries the tanh constants fitted beside it: the twin runs the
/// tanh model on host and device alike ([`crate::twin::TwinHysteresis`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelBlock {
    config: ModelConfig,
}

impl ModelBlock {
    /// The block of `config` (its `[density]` and the other sections the
    /// twin does not run are left out).
    pub fn of_config(config: &ModelConfig) -> Self {
        let mut c = ModelConfig::default();
        for key in MODEL_KEYS {
            if let (Some(field), Some(v)) = (c.field_mut(key), config.get(key)) {
                *field = v;
            }
        }
        Self { config: c }
    }

    /// The block's 22 values, in the order of [`MODEL_KEYS`].
    pub fn values(&self) -> [f64; 22] {
        MODEL_KEYS.map(|k| self.config.get(k).unwrap_or(f64::NAN))
    }

    /// Reads the block from its bytes ([`MODEL_LEN`] of them), checked as
    /// a configuration file is (the error names the key and its value).
    pub fn read(bytes: &[u8]) -> Result<Self, ParamError> {
        let mut config = ModelConfig::default();
        for (i, key) in MODEL_KEYS.iter().enumerate() {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[8 * i..8 * i + 8]);
            if let Some(field) = config.field_mut(key) {
                *field = f64::from_le_bytes(b);
            }
        }
        config.validate()?;
        Ok(Self { config })
    }

    /// The model as a configuration (the other sections at their defaults).
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The twin a device runs beside the wire: the tanh model on the wire
    /// with its `[physics]`, under the block's supply limit.
    pub fn twin(&self) -> Option<Twin> {
        let c = &self.config;
        let h = TanhHysteresis::new(c.tanh, c.wire.ambient_c);
        let wire = Wire::with_physics(c.wire, c.physics, h).ok()?;
        Some(Twin::new(wire, c.supply.max_voltage_v))
    }
}

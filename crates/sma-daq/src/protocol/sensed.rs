//! What a sensed run reads ([`SensedBy`], `RunToGoalSensed`).

use serde::{Deserialize, Serialize};

/// What a sensed run's estimate reads (`--sensor`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SensedBy {
    /// The resistance and the electrical power (`--sensor resistance`).
    Resistance,
    /// The resistance and the thermocouple (`--sensor
    /// resistance+temperature`).
    ResistanceTemperature,
}

impl SensedBy {
    /// The sensor of a `--sensor` choice (`None` for the position).
    pub fn of(sensor: sma_model::Sensor) -> Option<Self> {
        match sensor {
            sma_model::Sensor::Position => None,
            sma_model::Sensor::Resistance => Some(SensedBy::Resistance),
            sma_model::Sensor::ResistanceTemperature => Some(SensedBy::ResistanceTemperature),
        }
    }

    /// The `--sensor` it is.
    pub fn sensor(self) -> sma_model::Sensor {
        match self {
            SensedBy::Resistance => sma_model::Sensor::Resistance,
            SensedBy::ResistanceTemperature => sma_model::Sensor::ResistanceTemperature,
        }
    }
}

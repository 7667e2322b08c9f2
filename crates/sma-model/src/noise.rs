//! Sensor noise of a simulated rig: what the learner's simulated plant and
//! the virtual DAQ device add to their measurements.

use crate::rng::Rng;

/// Sensor noise of a simulated rig: zero-mean Gaussian, added to each
/// measurement independently.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SensorNoise {
    /// Standard deviation of the strain measurement, fraction
    /// (5e-5 = 0.005 % strain).
    pub strain_sigma: f64,
    /// Standard deviation of the thermocouple, °C.
    pub temperature_sigma_c: f64,
}

impl SensorNoise {
    /// A draw of the strain noise, fraction (none is drawn for a zero
    /// sigma, so that a noise-free rig leaves the generator where it was).
    pub fn strain(&self, rng: &mut Rng) -> f64 {
        if self.strain_sigma > 0.0 {
            self.strain_sigma * rng.normal()
        } else {
            0.0
        }
    }

    /// A draw of the thermocouple noise, °C (none drawn for a zero sigma).
    pub fn temperature_c(&self, rng: &mut Rng) -> f64 {
        if self.temperature_sigma_c > 0.0 {
            self.temperature_sigma_c * rng.normal()
        } else {
            0.0
        }
    }
}

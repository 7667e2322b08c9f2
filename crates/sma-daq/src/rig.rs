//! A simulated rig: the model wire behind ADC-like sensors, stepped to the
//! device clock. `no_std`: the virtual device wraps it with a real-time
//! clock and sensor noise, the firmware's on-chip wire with a virtual clock.

use sma_model::{Hysteresis, ModelConfig, ParamError, TanhHysteresis, Wire};

use crate::protocol::Calibration;

/// The wire of a configuration with its sensors' calibration: the tanh
/// model by default, or any hysteresis ([`SimRig::with_hysteresis`], for a
/// rig that is not the learner's model, such as a
/// [`RigPreset`](sma_model::RigPreset)).
#[derive(Debug, Clone)]
pub struct SimRig<H = TanhHysteresis<16>> {
    wire: Wire<H>,
    calibration: Calibration,
    physics_us: u64,
    voltage_v: f64,
}

impl SimRig {
    /// The wire of `config` (its tanh model), fully martensitic at ambient,
    /// at device time 0.
    pub fn new(config: &ModelConfig) -> Result<Self, ParamError> {
        Self::with_hysteresis(
            config,
            TanhHysteresis::new(config.tanh, config.wire.ambient_c),
        )
    }
}

impl<H: Hysteresis> SimRig<H> {
    /// The wire, physics and sensors of `config` around `hysteresis`, fully
    /// martensitic at ambient, at device time 0.
    pub fn with_hysteresis(config: &ModelConfig, hysteresis: H) -> Result<Self, ParamError> {
        config.validate()?;
        let mut wire = Wire::with_physics(config.wire, config.physics, hysteresis)?;
        wire.reset_martensite(config.wire.ambient_c);
        Ok(Self {
            wire,
            calibration: calibration(config),
            physics_us: 0,
            voltage_v: 0.0,
        })
    }

    /// The calibration the sensors follow (the device must be set to it).
    pub fn calibration(&self) -> Calibration {
        self.calibration
    }

    /// The true strain now, fraction.
    pub fn strain(&self) -> f64 {
        self.wire.state().strain
    }

    /// The true temperature now, °C.
    pub fn temperature_c(&self) -> f64 {
        self.wire.state().temperature_c
    }

    /// The supply voltage applied now, V.
    pub fn voltage_v(&self) -> f64 {
        self.voltage_v
    }

    /// The wire's resistance now, Ω: `R(ξ, T)` of the model (phase- and
    /// temperature-dependent on the realistic rig presets, the constant
    /// `wire.resistance_ohm` on the thesis wire).
    pub fn resistance_ohm(&self) -> f64 {
        self.wire.resistance_ohm()
    }

    /// The current through the wire now, A: `V / R(ξ, T)`.
    pub fn current_a(&self) -> f64 {
        self.voltage_v / self.wire.resistance_ohm()
    }

    /// Thermocouple counts, with `noise_c` °C added to the true temperature.
    pub fn thermocouple_raw(&self, noise_c: f64) -> i32 {
        self.calibration
            .thermocouple_counts(self.wire.state().temperature_c + noise_c)
    }

    /// Position counts, with `noise` strain added to the true strain.
    pub fn position_raw(&self, noise: f64) -> i32 {
        let strain = self.wire.state().strain + noise;
        self.calibration
            .position_counts(strain * f64::from(self.calibration.length_mm))
    }

    /// Sets the supply voltage from now on.
    pub fn set_voltage(&mut self, voltage_v: f32) {
        self.voltage_v = f64::from(voltage_v);
    }

    /// Puts the wire on a board whose clock reads `time_us`: its physics
    /// runs from there (a wire swapped in on a running board), not from 0.
    pub fn start_at(&mut self, time_us: u64) {
        self.physics_us = time_us;
    }

    /// Steps the physics to device time `time_us` (earlier times are ignored).
    pub fn advance_to(&mut self, time_us: u64) {
        if time_us > self.physics_us {
            let dt = (time_us - self.physics_us) as f64 * 1e-6;
            // A hold of a finite, non-negative duration at a checked voltage cannot fail.
            let _ = self.wire.hold(self.voltage_v, dt);
            self.physics_us = time_us;
        }
    }
}

/// The device calibration of a configuration (its `[sensors]` section and
/// the wire length).
pub fn calibration(config: &ModelConfig) -> Calibration {
    let s = &config.sensors;
    Calibration {
        thermocouple_c_per_count: s.thermocouple_c_per_count as f32,
        thermocouple_offset_c: s.thermocouple_offset_c as f32,
        position_mm_per_count: s.position_mm_per_count as f32,
        position_zero_counts: s.position_zero_counts as i32,
        length_mm: (config.wire.length_m * 1e3) as f32,
    }
}

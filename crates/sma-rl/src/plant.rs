//! The plant seam: what the learner and the controllers drive. A simulated
//! wire implements it here; a DAQ connection to a real rig implements it in
//! `sma-daq`. Learning code sees only this trait, never the model.

use sma_model::{Hysteresis, ModelConfig, ParamError, Wire};

use crate::rng::Rng;

/// One measurement of the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
pub struct Observation {
    /// Plant clock (simulated or device), s.
    pub time_s: f64,
    /// Voltage applied during the last hold, V.
    pub voltage_v: f64,
    /// Measured temperature, °C.
    pub temperature_c: f64,
    /// Measured strain, fraction.
    pub strain: f64,
}

/// The history by which an initial state is reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "std", serde(rename_all = "lowercase"))]
pub enum Branch {
    /// Heated from full martensite to the initial strain.
    Heating,
    /// Cooled from full austenite to the initial strain.
    Cooling,
}

impl Branch {
    /// `"heating"` or `"cooling"`.
    pub fn name(self) -> &'static str {
        match self {
            Branch::Heating => "heating",
            Branch::Cooling => "cooling",
        }
    }
}

/// A plant: something that holds a voltage on a wire and measures it.
pub trait Plant {
    /// What can go wrong talking to the plant.
    type Error: std::error::Error + Send + Sync + 'static;

    /// The current measurement, without acting.
    fn observe(&mut self) -> Result<Observation, Self::Error>;

    /// Holds `voltage_v` for one action period and returns the measurement at
    /// its end. Counts as one plant action.
    fn apply(&mut self, voltage_v: f64) -> Result<Observation, Self::Error>;

    /// Brings the wire to `strain` through `branch`'s history: heating from
    /// full martensite, or cooling from full austenite. Not counted as
    /// learning actions; see [`reset_actions`](Self::reset_actions).
    fn reach(&mut self, branch: Branch, strain: f64) -> Result<Observation, Self::Error>;

    /// Duration of one action, s.
    fn hold_s(&self) -> f64;

    /// Highest voltage the supply delivers, V.
    fn max_voltage_v(&self) -> f64;

    /// Physical strain range `(min, max)`, fractions; a measurement outside it
    /// is out of bounds.
    fn strain_range(&self) -> (f64, f64);

    /// Electrical resistance of the wire, Ω, for the energy `∫V²/R dt`.
    fn resistance_ohm(&self) -> f64;

    /// Plant actions taken through [`apply`](Self::apply) so far.
    fn actions(&self) -> u64;

    /// Holds spent reaching initial states so far.
    fn reset_actions(&self) -> u64;

    /// The true strain, where the plant knows it (a simulation); a real rig
    /// only has its measurement.
    fn true_strain(&self) -> Option<f64> {
        None
    }
}

/// Sensor noise of the simulated plant: zero-mean Gaussian, added to each
/// measurement independently.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
pub struct SensorNoise {
    /// Standard deviation of the strain measurement, fraction
    /// (5e-5 = 0.005 % strain).
    pub strain_sigma: f64,
    /// Standard deviation of the thermocouple, °C.
    pub temperature_sigma_c: f64,
}

/// The built-in simulated rig: a [`Wire`] under a supply, with optional
/// sensor noise.
#[derive(Debug, Clone)]
pub struct SimulatedPlant<H> {
    wire: Wire<H>,
    config: ModelConfig,
    hold_s: f64,
    noise: SensorNoise,
    rng: Rng,
    actions: u64,
    reset_actions: u64,
}

/// Errors of the simulated plant.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum SimError {
    /// A voltage outside the supply range, or a non-finite one.
    Voltage(f64),
    /// An initial strain the branch cannot reach.
    Unreachable {
        /// The requested strain, fraction.
        strain: f64,
        /// The branch.
        branch: Branch,
    },
    /// A model parameter was refused.
    Param(ParamError),
}

impl core::fmt::Display for SimError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SimError::Voltage(v) => write!(f, "voltage {v} V is outside the supply range"),
            SimError::Unreachable { strain, branch } => write!(
                f,
                "strain {:.4} % cannot be reached by {} between the coolant temperature \
                 (config key wire.ambient_c) and the steady state at the supply limit \
                 (config key supply.max_voltage_v)",
                strain * 100.0,
                branch.name()
            ),
            SimError::Param(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for SimError {}

impl<H: Hysteresis> SimulatedPlant<H> {
    /// A plant around `hysteresis`, with the wire, supply and thermal
    /// constants of `config` and an action period of `hold_s`; starts fully
    /// martensitic at ambient.
    pub fn new(
        config: &ModelConfig,
        hysteresis: H,
        hold_s: f64,
        noise: SensorNoise,
        seed: u64,
    ) -> Result<Self, SimError> {
        config.validate().map_err(SimError::Param)?;
        if !(hold_s.is_finite() && hold_s > 0.0) {
            return Err(SimError::Param(ParamError::new(
                "hold_s",
                hold_s,
                "must be positive",
            )));
        }
        let mut wire =
            Wire::with_physics(config.wire, config.physics, hysteresis).map_err(SimError::Param)?;
        wire.reset_martensite(config.wire.ambient_c);
        Ok(Self {
            wire,
            config: *config,
            hold_s,
            noise,
            rng: Rng::new(seed ^ 0x5e75_0a15),
            actions: 0,
            reset_actions: 0,
        })
    }

    /// Holds `voltage_v` for `duration_s` (not counted as a plant action)
    /// and measures: for sampled records and rig-time budgets.
    pub fn hold_for(&mut self, voltage_v: f64, duration_s: f64) -> Result<Observation, SimError> {
        if !(voltage_v.is_finite() && (0.0..=self.config.supply.max_voltage_v).contains(&voltage_v))
        {
            return Err(SimError::Voltage(voltage_v));
        }
        self.wire
            .hold(voltage_v, duration_s)
            .map_err(SimError::Param)?;
        Ok(self.measure())
    }

    /// The true (noise-free) state of the wire.
    pub fn true_state(&self) -> sma_model::WireState {
        self.wire.state()
    }

    fn measure(&mut self) -> Observation {
        let s = self.wire.state();
        let mut obs = Observation {
            time_s: s.time_s,
            voltage_v: s.voltage_v,
            temperature_c: s.temperature_c,
            strain: s.strain,
        };
        if self.noise.strain_sigma > 0.0 {
            obs.strain += self.noise.strain_sigma * self.rng.normal();
        }
        if self.noise.temperature_sigma_c > 0.0 {
            obs.temperature_c += self.noise.temperature_sigma_c * self.rng.normal();
        }
        obs
    }

    fn hold(&mut self, voltage_v: f64) -> Result<(), SimError> {
        if !(voltage_v.is_finite() && (0.0..=self.config.supply.max_voltage_v).contains(&voltage_v))
        {
            return Err(SimError::Voltage(voltage_v));
        }
        self.wire
            .hold(voltage_v, self.hold_s)
            .map_err(SimError::Param)?;
        Ok(())
    }
}

impl<H: Hysteresis> Plant for SimulatedPlant<H> {
    type Error = SimError;

    fn observe(&mut self) -> Result<Observation, SimError> {
        Ok(self.measure())
    }

    fn apply(&mut self, voltage_v: f64) -> Result<Observation, SimError> {
        self.hold(voltage_v)?;
        self.actions += 1;
        Ok(self.measure())
    }

    fn reach(&mut self, branch: Branch, strain: f64) -> Result<Observation, SimError> {
        let thermal = *self.wire.thermal();
        let v_max = self.config.supply.max_voltage_v;
        let heating = branch == Branch::Heating;
        let cold = self
            .config
            .physics
            .ambient_c(self.config.wire.ambient_c, self.wire.state().time_s);
        // The hottest steady state: the supply limit on the austenitic wire
        // (with phase-dependent resistance, the resistance there).
        let hot = self
            .wire
            .steady_voltage_v(cold, 1.0)
            .map(|_| {
                let r = self.config.physics.resistance_ohm(
                    self.config.wire.resistance_ohm,
                    1.0,
                    thermal.steady_state_c(v_max),
                );
                cold + v_max * v_max / r / thermal.conductance_w_per_k
            })
            .unwrap_or_else(|| thermal.steady_state_c(v_max));
        let wire = &self.wire;
        let on_branch = |t: f64| wire.major_strain(heating, t);
        let (lo, hi) = (on_branch(cold), on_branch(hot));
        if !(strain.is_finite() && strain >= lo.min(hi) && strain <= lo.max(hi)) {
            return Err(SimError::Unreachable { strain, branch });
        }
        let target_c = sma_model::temperature_for_strain(on_branch, strain, cold, hot);
        // The history: a long hold at the saturating voltage, then the hold
        // that settles at the target temperature (its resistance is that of
        // the phase the branch has there).
        match branch {
            Branch::Heating => self.wire.reset_martensite(cold),
            Branch::Cooling => self.wire.reset_austenite(hot),
        };
        let span = self.config.preisach.strain_max - self.config.preisach.strain_min;
        let phase = if span > 0.0 {
            ((strain - self.config.preisach.strain_min) / span).clamp(0.0, 1.0)
        } else {
            0.5
        };
        let v = self
            .wire
            .steady_voltage_v(target_c, phase)
            .unwrap_or(0.0)
            .min(v_max);
        self.hold(v)?;
        self.reset_actions += 2;
        Ok(self.measure())
    }

    fn hold_s(&self) -> f64 {
        self.hold_s
    }

    fn max_voltage_v(&self) -> f64 {
        self.config.supply.max_voltage_v
    }

    fn strain_range(&self) -> (f64, f64) {
        (
            self.config.preisach.strain_min,
            self.config.preisach.strain_max,
        )
    }

    fn resistance_ohm(&self) -> f64 {
        self.config.wire.resistance_ohm
    }

    fn actions(&self) -> u64 {
        self.actions
    }

    fn reset_actions(&self) -> u64 {
        self.reset_actions
    }

    fn true_strain(&self) -> Option<f64> {
        Some(self.wire.state().strain)
    }
}

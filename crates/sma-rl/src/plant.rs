//! The plant seam: what the learner and the controllers drive. A simulated
//! wire implements it here; a DAQ connection to a real rig implements it in
//! `sma-daq`. Learning code sees only this trait, never the model.

use sma_model::wire::ReachError;
use sma_model::{Hysteresis, ModelConfig, ParamError, Wire};

use sma_model::Rng;

/// One measurement of the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
pub struct Observation {
    /// Plant clock (simulated or device), s.
    pub time_s: f64,
    /// Voltage applied during the last hold, V: the commanded one, which
    /// is what controllers and histories reason in (a measured voltage is
    /// [`measured_voltage_v`](Self::measured_voltage_v)).
    pub voltage_v: f64,
    /// Measured temperature, °C.
    pub temperature_c: f64,
    /// Measured strain, fraction.
    pub strain: f64,
    /// Voltage across the wire as measured, V, where the plant measures it
    /// (a DAQ board with a divider); `None` otherwise.
    #[cfg_attr(
        feature = "std",
        serde(default, skip_serializing_if = "Option::is_none")
    )]
    pub measured_voltage_v: Option<f64>,
    /// Current through the wire as measured, A, where the plant measures it
    /// (a DAQ board with a shunt); `None` otherwise.
    #[cfg_attr(
        feature = "std",
        serde(default, skip_serializing_if = "Option::is_none")
    )]
    pub current_a: Option<f64>,
    /// The strain a position sensor measured beside an estimated
    /// [`strain`](Self::strain) (a controller closing its loop on the
    /// wire's resistance, `--sensor resistance`): for scoring only, never
    /// for control; `None` when `strain` is the position sensor's own or
    /// there is none.
    #[cfg_attr(
        feature = "std",
        serde(default, skip_serializing_if = "Option::is_none")
    )]
    pub position_strain: Option<f64>,
}

impl Observation {
    /// The voltage across the wire: measured where it is, else the
    /// commanded one, V.
    pub fn wire_voltage_v(&self) -> f64 {
        self.measured_voltage_v.unwrap_or(self.voltage_v)
    }

    /// The electrical power at the observation, `V × I`, W, where the
    /// current is measured.
    pub fn power_w(&self) -> Option<f64> {
        self.current_a.map(|i| self.wire_voltage_v() * i)
    }

    /// The wire's resistance `V / I`, Ω, where the current is measured and
    /// large enough (see [`sma_model::physics::measured_resistance_ohm`]).
    pub fn resistance_ohm(&self) -> Option<f64> {
        sma_model::physics::measured_resistance_ohm(self.wire_voltage_v(), self.current_a?)
    }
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

    /// Applies `mv` as one plant action (counted as [`apply`](Self::apply)
    /// counts): its forcing, then its hold ([`sma_policy::pulse`]). With
    /// `samples`, each measurement along the way is passed to it, as often
    /// as the plant measures (every [`SAMPLE_S`] on the simulated wire, at
    /// the stream rate over a DAQ link), the last one at the move's end;
    /// what it returns is that last one.
    fn apply_move(
        &mut self,
        mv: &Move,
        samples: Option<&mut dyn FnMut(&Observation)>,
    ) -> Result<Observation, Self::Error>;

    /// The least time from the plant's present state to `goal ± tolerance`
    /// (fractions) under the supply limit, s, where the plant knows its
    /// wire exactly (a simulation): see [`SimulatedPlant::least_time_s`].
    /// `None` for a rig, or where the goal cannot be reached.
    fn least_time_s(&self, _goal: f64, _tolerance: f64) -> Option<f64> {
        None
    }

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

    /// Electrical resistance of the wire, Ω, for the energy `∫V²/R dt` of
    /// a plant that does not measure the current
    /// ([`Observation::current_a`]).
    fn resistance_ohm(&self) -> f64;

    /// Plant actions taken through [`apply`](Self::apply) so far.
    fn actions(&self) -> u64;

    /// Holds spent reaching initial states so far.
    fn reset_actions(&self) -> u64;

    /// The strains `(low, high)` that [`reach`](Self::reach) reaches on both
    /// branches, between the coolant temperature and the steady state at the
    /// supply limit, where the plant knows them (a simulation); `None` for a
    /// plant that does not (a rig finds out as it goes). `low > high` when no
    /// strain is reached on both. See [`crate::goals`] for what sessions do
    /// with it.
    fn reachable_range(&self) -> Option<(f64, f64)> {
        None
    }

    /// The true strain, where the plant knows it (a simulation); a real rig
    /// only has its measurement.
    fn true_strain(&self) -> Option<f64> {
        None
    }

    /// The estimate's guard where the controller's strain is an estimate
    /// (the wire's resistance read as strain: about three times the
    /// estimate's calibrated error), fraction; 0 for a measured strain.
    /// Above 0, a controller stops within half the tolerance
    /// ([`sma_model::sensing::aim`]).
    fn guard(&self) -> f64 {
        0.0
    }
}

pub use sma_model::SensorNoise;
pub use sma_policy::pulse::Move;

/// How often the simulated wire is measured along a sampled move, s.
pub const SAMPLE_S: f64 = 0.01;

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

impl std::error::Error for SimError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            SimError::Param(e) => Some(e),
            _ => None,
        }
    }
}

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
        self.measure_state(&s)
    }

    fn measure_state(&mut self, s: &sma_model::WireState) -> Observation {
        let strain = s.strain + self.noise.strain(&mut self.rng);
        let temperature_c = s.temperature_c + self.noise.temperature_c(&mut self.rng);
        Observation {
            time_s: s.time_s,
            voltage_v: s.voltage_v,
            temperature_c,
            strain,
            // The simulated rig measures neither: its energy figure stays
            // `∫V²/R dt` with the configured resistance.
            measured_voltage_v: None,
            current_a: None,
            position_strain: None,
        }
    }

    fn check_voltage(&self, voltage_v: f64) -> Result<(), SimError> {
        if voltage_v.is_finite() && (0.0..=self.config.supply.max_voltage_v).contains(&voltage_v) {
            Ok(())
        } else {
            Err(SimError::Voltage(voltage_v))
        }
    }

    /// The least time from the wire's present (true) state to `goal ±
    /// tolerance` (fractions), s: the time-optimal bang-bang with perfect
    /// knowledge of the wire. Strain rises with temperature on every
    /// branch, so the fastest way into the band is the supply limit
    /// (below it) or 0 V (above it) until the strain first enters the
    /// band; the wire is then held there by the voltage whose steady state
    /// is its temperature. Integrated in steps of 1 ms, the entry located
    /// to 10 µs by bisection. `None` if the band is not entered within
    /// 60 s (a goal the supply cannot reach from here).
    pub fn least_time_s(&self, goal: f64, tolerance: f64) -> Option<f64>
    where
        H: Clone,
    {
        let start = self.wire.state();
        let inside = |strain: f64| (strain - goal).abs() <= tolerance;
        if inside(start.strain) {
            return Some(0.0);
        }
        let v = if start.strain < goal {
            self.config.supply.max_voltage_v
        } else {
            0.0
        };
        const STEP_S: f64 = 1e-3;
        let mut wire = self.wire.clone();
        let mut t = 0.0;
        while t < 60.0 {
            let before = wire.clone();
            let st = wire.hold(v, STEP_S).ok()?;
            if inside(st.strain) {
                // Bisect the entry inside this step, from the state before it.
                let (mut lo, mut hi) = (0.0, STEP_S);
                while hi - lo > 1e-5 {
                    let mid = 0.5 * (lo + hi);
                    let mut w = before.clone();
                    let s = w.hold(v, mid).ok()?;
                    if inside(s.strain) {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                return Some(t + hi);
            }
            t += STEP_S;
        }
        None
    }

    fn hold(&mut self, voltage_v: f64) -> Result<(), SimError> {
        self.check_voltage(voltage_v)?;
        self.wire
            .hold(voltage_v, self.hold_s)
            .map_err(SimError::Param)?;
        Ok(())
    }
}

impl<H: Hysteresis + Clone> Plant for SimulatedPlant<H> {
    type Error = SimError;

    fn observe(&mut self) -> Result<Observation, SimError> {
        Ok(self.measure())
    }

    fn apply(&mut self, voltage_v: f64) -> Result<Observation, SimError> {
        self.hold(voltage_v)?;
        self.actions += 1;
        Ok(self.measure())
    }

    fn apply_move(
        &mut self,
        mv: &Move,
        mut samples: Option<&mut dyn FnMut(&Observation)>,
    ) -> Result<Observation, SimError> {
        for (v, d) in mv.segments() {
            self.check_voltage(v)?;
            if !(d.is_finite() && d >= 0.0) {
                return Err(SimError::Param(ParamError::new(
                    "duration_s",
                    d,
                    "must be finite and non-negative",
                )));
            }
            if d == 0.0 {
                continue;
            }
            match samples.as_mut() {
                None => {
                    self.wire.hold(v, d).map_err(SimError::Param)?;
                }
                Some(f) => {
                    let states: Vec<_> = self
                        .wire
                        .hold_sampled(v, d, SAMPLE_S)
                        .map_err(SimError::Param)?
                        .collect();
                    for st in states {
                        let o = self.measure_state(&st);
                        f(&o);
                    }
                }
            }
        }
        self.actions += 1;
        Ok(self.measure())
    }

    fn least_time_s(&self, goal: f64, tolerance: f64) -> Option<f64> {
        SimulatedPlant::least_time_s(self, goal, tolerance)
    }

    fn reach(&mut self, branch: Branch, strain: f64) -> Result<Observation, SimError> {
        let heating = branch == Branch::Heating;
        let v_max = self.config.supply.max_voltage_v;
        self.wire
            .reach(heating, strain, v_max, self.hold_s)
            .map_err(|e| match e {
                ReachError::Unreachable { .. } => SimError::Unreachable { strain, branch },
                ReachError::Param(p) => SimError::Param(p),
                _ => SimError::Unreachable { strain, branch },
            })?;
        // The saturating hold and the settling one, as on a rig.
        self.reset_actions += 2;
        Ok(self.measure())
    }

    fn reachable_range(&self) -> Option<(f64, f64)> {
        Some(self.wire.reachable_strain(self.config.supply.max_voltage_v))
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

#[cfg(test)]
mod tests {
    use super::*;
    use sma_model::TanhHysteresis;

    fn plant(config: &ModelConfig) -> SimulatedPlant<TanhHysteresis<16>> {
        SimulatedPlant::new(
            config,
            TanhHysteresis::new(config.tanh, config.wire.ambient_c),
            15.0,
            SensorNoise::default(),
            1,
        )
        .expect("valid")
    }

    fn physical() -> ModelConfig {
        let mut c = ModelConfig::default();
        c.physics.latent_heat_j_per_kg = 24_200.0;
        c.physics.austenite_resistance_ratio = 0.85;
        c
    }

    /// With [physics] the wire is placed at the end of the reach instead of
    /// integrating a hold there: it must land on the strain asked for, and
    /// at a steady state of the voltage it reports (a hold of that voltage
    /// leaves it where it is).
    #[test]
    fn a_reach_with_physics_lands_on_its_strain_at_a_steady_state() {
        let mut p = plant(&physical());
        let (lo, hi) = p.reachable_range().expect("a simulation knows");
        for branch in [Branch::Heating, Branch::Cooling] {
            for k in 0..=10 {
                let strain = lo + (hi - lo) * f64::from(k) / 10.0;
                let at = p.reach(branch, strain).expect("reachable");
                assert!(
                    (at.strain - strain).abs() < 1e-9,
                    "{branch:?} {strain}: reached {}",
                    at.strain
                );
                assert!(at.voltage_v <= 2.8);
                let held = p.apply(at.voltage_v).expect("hold");
                assert!(
                    (held.strain - at.strain).abs() < 1e-6
                        && (held.temperature_c - at.temperature_c).abs() < 2e-3,
                    "{branch:?} {strain}: a hold of {} V moved it from {at:?} to {held:?}",
                    at.voltage_v
                );
            }
        }
    }

    /// What `reachable_range` says is what `reach` does: its ends are
    /// reached on both branches, and a little beyond is refused on one.
    #[test]
    fn the_reachable_range_is_what_reach_reaches() {
        for volts in [2.8, 2.2, 1.9] {
            for config in [ModelConfig::default(), physical()] {
                let mut config = config;
                config.supply.max_voltage_v = volts;
                let mut p = plant(&config);
                let (lo, hi) = p.reachable_range().expect("known");
                assert!(lo < hi, "{volts} V: {lo}–{hi}");
                for branch in [Branch::Heating, Branch::Cooling] {
                    p.reach(branch, lo).expect("low end");
                    p.reach(branch, hi).expect("high end");
                }
                let beyond = |p: &mut SimulatedPlant<_>, s: f64| {
                    [Branch::Heating, Branch::Cooling]
                        .iter()
                        .any(|&b| p.reach(b, s).is_err())
                };
                assert!(beyond(&mut p, hi + 1e-6), "{volts} V above {hi}");
                assert!(beyond(&mut p, lo - 1e-6), "{volts} V below {lo}");
            }
        }
        // The thesis' wire and supply reach all of the default goal range.
        let (lo, hi) = plant(&ModelConfig::default())
            .reachable_range()
            .expect("known");
        let (g0, g1) = crate::space::GOAL_RANGE;
        assert!(lo + crate::goals::MARGIN <= g0 && hi - crate::goals::MARGIN >= g1);
    }
}

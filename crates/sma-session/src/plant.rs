//! Which plant a session drives: the simulated wire of the learner's model,
//! a preset wire that is not the model (in this process), or a DAQ device
//! on a serial port. One implementation for the `sma` command and Python.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use sma_daq::driver::{Daq, DaqError, Session, Started, calibration};
use sma_daq::protocol::{DeviceInfo, Limits};
use sma_model::{Hysteresis, ModelConfig, ParamError, RigPreset, SensorNoise, TanhHysteresis};
use sma_rl::plant::{Branch, Move, Observation, Plant, SimError, SimulatedPlant};

use crate::DaqPlant;

/// Reversal memory of the simulated tanh wire: as many points as the
/// model's own default ([`sma_model::TANH_MEMORY`]).
pub type SimTanh = TanhHysteresis<{ sma_model::TANH_MEMORY }>;

/// A device to connect to, and what to set up on it.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    /// Its serial port.
    pub port: String,
    /// Baud rate.
    pub baud: u32,
    /// How long to wait for a reply.
    pub timeout: Duration,
    /// Clear a latched fault (watchdog trip, over-temperature) on connect;
    /// without it a faulted device is refused.
    pub clear_fault: bool,
    /// The limits to send; the device keeps the lower of these and its own
    /// ceilings.
    pub limits: Limits,
}

impl Link {
    /// A link to `port` at 115,200 baud with a 1 s reply timeout, the
    /// default limits of `model` ([`default_limits`]), not clearing faults.
    pub fn new(port: impl Into<String>, model: &ModelConfig) -> Self {
        Self {
            port: port.into(),
            baud: 115_200,
            timeout: Duration::from_secs(1),
            clear_fault: false,
            limits: default_limits(model),
        }
    }
}

/// The limits a session sends by default: the model's supply limit, a
/// 120 °C over-temperature cutoff and a 1 s watchdog (the values devices
/// start with, docs/protocol.md).
pub fn default_limits(model: &ModelConfig) -> Limits {
    Limits {
        max_voltage_v: model.supply.max_voltage_v as f32,
        ..Limits::default()
    }
}

/// Where the wire is.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantSource {
    /// The simulated wire of the configuration (its `[density]` Preisach
    /// model when that is set, else its tanh model), with sensor noise.
    Model {
        /// Sensor noise added to each measurement.
        noise: SensorNoise,
    },
    /// A preset wire, simulated in this process, with the preset's noise.
    Rig(RigPreset),
    /// A device on a serial port.
    Device(Link),
}

impl PlantSource {
    /// The noise-free simulated wire of the configuration.
    pub const MODEL: PlantSource = PlantSource::Model {
        noise: SensorNoise {
            strain_sigma: 0.0,
            temperature_sigma_c: 0.0,
        },
    };

    /// Whether this is a device.
    pub fn is_device(&self) -> bool {
        matches!(self, PlantSource::Device(_))
    }

    /// What the plant is, for reports: the hysteresis model of the
    /// simulated wire of `cfg` (`"tanh"`, `"density Preisach"`), the
    /// preset, or the device's port.
    pub fn describe(&self, cfg: &ModelConfig) -> String {
        match self {
            PlantSource::Device(link) => format!("the device on {}", link.port),
            PlantSource::Rig(preset) => format!("the {} preset wire (--rig)", preset.name()),
            PlantSource::Model { .. } => {
                format!("the simulated wire's {} model", cfg.learner_model())
            }
        }
    }
}

/// Why a session could not open its plant.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OpenError {
    /// The duration of one action is not a positive number of seconds.
    #[error("hold {0} s: must be a positive number of seconds")]
    Hold(f64),
    /// A model parameter of the plant was refused; `origin` says which
    /// model (`[density]`, a preset).
    #[error("{origin}: {source}")]
    Param {
        /// Where the parameters came from.
        origin: String,
        /// The refused value.
        source: ParamError,
    },
    /// The simulated plant refused its configuration.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The device could not be connected or set up.
    #[error(transparent)]
    Device(#[from] DaqError),
}

/// A plant error, the plant's own.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlantError {
    /// The simulated wire's.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The device's.
    #[error(transparent)]
    Daq(#[from] DaqError),
}

/// Stop flags for a device session: `stop` (the first Ctrl-C) ends it at
/// the next action, `abort` (a second) at once ([`Daq::set_stop`]).
#[derive(Debug, Clone, Default)]
pub struct StopFlags {
    /// End at the next action.
    pub stop: Arc<AtomicBool>,
    /// End now.
    pub abort: Arc<AtomicBool>,
}

/// A device connected and set up for a session ([`Daq::start_session`]):
/// a latched fault refused unless the link clears it, the limits sent
/// and read back, the calibration of `cfg`'s `[sensors]` set, the stop
/// flags given to the driver.
pub struct Connected {
    /// The runtime the connection lives on.
    pub runtime: tokio::runtime::Runtime,
    /// The connection.
    pub daq: Daq,
    /// What the session start found and did (faults cleared, limits in force).
    pub started: Started,
}

/// Connects to `link` and starts a session on it (see [`Connected`]).
pub fn connect(cfg: &ModelConfig, link: &Link, stop: &StopFlags) -> Result<Connected, DaqError> {
    let runtime = sma_daq::driver::runtime(&link.port)?;
    let session = Session {
        limits: link.limits,
        calibration: Some(calibration(cfg)),
        clear_fault: link.clear_fault,
    };
    let (daq, started) = runtime.block_on(async {
        let mut daq = Daq::connect(
            &link.port,
            link.baud,
            link.timeout.max(Duration::from_millis(1)),
        )
        .await?;
        daq.set_stop(stop.stop.clone(), stop.abort.clone());
        let started = daq.start_session(&session).await?;
        Ok::<_, DaqError>((daq, started))
    })?;
    Ok(Connected {
        runtime,
        daq,
        started,
    })
}

/// The plant of a session, whichever it is.
pub struct AnyPlant {
    inner: Box<dyn ErasedPlant>,
}

/// What a session asks of a plant beyond [`Plant`]; a plant with this and
/// an error [`PlantError`] takes in can be an [`AnyPlant`].
pub trait SessionPlant: Plant + Send {
    /// Holds `voltage_v` for `duration_s`, not counted as a plant action.
    fn hold_for(&mut self, voltage_v: f64, duration_s: f64) -> Result<Observation, Self::Error>;
    /// On a device: what it said about itself.
    fn device(&self) -> Option<&DeviceInfo> {
        None
    }
    /// On a device: 0 V now.
    fn rest(&mut self) {}
    /// On a device: refuses one that reports no position, and from now on
    /// every sample without one ([`DaqPlant::require_position`]). A
    /// simulated wire always has its strain.
    fn require_position(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
    /// On a device: closes every loop on `estimator`'s strain from the
    /// wire's resistance ([`DaqPlant::sense_resistance`]); `false` on a
    /// plant that measures no resistance (a simulated wire).
    fn sense_resistance(
        &mut self,
        _sensor: sma_model::Sensor,
        _estimator: sma_model::StrainEstimator,
        _guard: f64,
    ) -> Result<bool, Self::Error> {
        Ok(false)
    }
}

impl<H: Hysteresis + Clone + Send> SessionPlant for SimulatedPlant<H> {
    fn hold_for(&mut self, voltage_v: f64, duration_s: f64) -> Result<Observation, SimError> {
        SimulatedPlant::hold_for(self, voltage_v, duration_s)
    }
}

impl SessionPlant for DaqPlant {
    fn hold_for(&mut self, voltage_v: f64, duration_s: f64) -> Result<Observation, DaqError> {
        DaqPlant::hold_for(self, voltage_v, duration_s)
    }
    fn device(&self) -> Option<&DeviceInfo> {
        Some(self.info())
    }
    fn rest(&mut self) {
        self.zero();
    }
    fn require_position(&mut self) -> Result<(), DaqError> {
        DaqPlant::require_position(self)
    }
    fn sense_resistance(
        &mut self,
        sensor: sma_model::Sensor,
        estimator: sma_model::StrainEstimator,
        guard: f64,
    ) -> Result<bool, DaqError> {
        DaqPlant::sense_resistance(self, sensor, estimator, guard).map(|()| true)
    }
}

/// A [`SessionPlant`] with its error as [`PlantError`], object-safe.
trait ErasedPlant: Send {
    fn observe(&mut self) -> Result<Observation, PlantError>;
    fn apply(&mut self, voltage_v: f64) -> Result<Observation, PlantError>;
    fn apply_move(
        &mut self,
        mv: &Move,
        samples: Option<&mut dyn FnMut(&Observation)>,
    ) -> Result<Observation, PlantError>;
    fn least_time_s(&self, goal: f64, tolerance: f64) -> Option<f64>;
    fn reach(&mut self, branch: Branch, strain: f64) -> Result<Observation, PlantError>;
    fn hold_for(&mut self, voltage_v: f64, duration_s: f64) -> Result<Observation, PlantError>;
    fn constants(&self) -> Constants;
    fn counts(&self) -> (u64, u64);
    fn true_strain(&self) -> Option<f64>;
    fn guard(&self) -> f64;
    fn reachable_range(&self) -> Option<(f64, f64)>;
    fn device(&self) -> Option<&DeviceInfo>;
    fn rest(&mut self);
    fn require_position(&mut self) -> Result<(), PlantError>;
    fn sense_resistance(
        &mut self,
        sensor: sma_model::Sensor,
        estimator: sma_model::StrainEstimator,
        guard: f64,
    ) -> Result<bool, PlantError>;
}

/// A plant's constants: hold, supply limit, strain range, resistance.
#[derive(Debug, Clone, Copy)]
struct Constants {
    hold_s: f64,
    max_voltage_v: f64,
    strain_range: (f64, f64),
    resistance_ohm: f64,
}

impl<P: SessionPlant> ErasedPlant for P
where
    PlantError: From<P::Error>,
{
    fn observe(&mut self) -> Result<Observation, PlantError> {
        Ok(Plant::observe(self)?)
    }
    fn apply(&mut self, voltage_v: f64) -> Result<Observation, PlantError> {
        Ok(Plant::apply(self, voltage_v)?)
    }
    fn apply_move(
        &mut self,
        mv: &Move,
        samples: Option<&mut dyn FnMut(&Observation)>,
    ) -> Result<Observation, PlantError> {
        Ok(Plant::apply_move(self, mv, samples)?)
    }
    fn least_time_s(&self, goal: f64, tolerance: f64) -> Option<f64> {
        Plant::least_time_s(self, goal, tolerance)
    }
    fn reach(&mut self, branch: Branch, strain: f64) -> Result<Observation, PlantError> {
        Ok(Plant::reach(self, branch, strain)?)
    }
    fn hold_for(&mut self, voltage_v: f64, duration_s: f64) -> Result<Observation, PlantError> {
        Ok(SessionPlant::hold_for(self, voltage_v, duration_s)?)
    }
    fn constants(&self) -> Constants {
        Constants {
            hold_s: Plant::hold_s(self),
            max_voltage_v: Plant::max_voltage_v(self),
            strain_range: Plant::strain_range(self),
            resistance_ohm: Plant::resistance_ohm(self),
        }
    }
    fn counts(&self) -> (u64, u64) {
        (Plant::actions(self), Plant::reset_actions(self))
    }
    fn true_strain(&self) -> Option<f64> {
        Plant::true_strain(self)
    }
    fn guard(&self) -> f64 {
        Plant::guard(self)
    }
    fn reachable_range(&self) -> Option<(f64, f64)> {
        Plant::reachable_range(self)
    }
    fn device(&self) -> Option<&DeviceInfo> {
        SessionPlant::device(self)
    }
    fn rest(&mut self) {
        SessionPlant::rest(self);
    }
    fn require_position(&mut self) -> Result<(), PlantError> {
        Ok(SessionPlant::require_position(self)?)
    }
    fn sense_resistance(
        &mut self,
        sensor: sma_model::Sensor,
        estimator: sma_model::StrainEstimator,
        guard: f64,
    ) -> Result<bool, PlantError> {
        Ok(SessionPlant::sense_resistance(
            self, sensor, estimator, guard,
        )?)
    }
}

fn check_hold(hold_s: f64) -> Result<(), OpenError> {
    if hold_s.is_finite() && hold_s > 0.0 {
        Ok(())
    } else {
        Err(OpenError::Hold(hold_s))
    }
}

impl AnyPlant {
    /// The simulated wire of `cfg`: the Preisach model of its `[density]`
    /// section when that is set, else its tanh model
    /// (`ModelConfig::learner_hysteresis`).
    pub fn model(
        cfg: &ModelConfig,
        hold_s: f64,
        noise: SensorNoise,
        seed: u64,
    ) -> Result<Self, OpenError> {
        check_hold(hold_s)?;
        if cfg.density.is_set() {
            let hysteresis = cfg
                .learner_hysteresis(cfg.wire.ambient_c)
                .map_err(|source| OpenError::Param {
                    origin: "[density]".into(),
                    source,
                })?;
            return Ok(Self::new(SimulatedPlant::new(
                cfg, hysteresis, hold_s, noise, seed,
            )?));
        }
        let tanh = SimTanh::new(cfg.tanh, cfg.wire.ambient_c);
        Ok(Self::new(SimulatedPlant::new(
            cfg, tanh, hold_s, noise, seed,
        )?))
    }

    /// The wire of a preset, with its sensor noise.
    pub fn rig(preset: RigPreset, hold_s: f64, seed: u64) -> Result<Self, OpenError> {
        check_hold(hold_s)?;
        let config = preset.config();
        let hysteresis =
            preset
                .hysteresis(config.wire.ambient_c)
                .map_err(|source| OpenError::Param {
                    origin: format!("--rig {}", preset.name()),
                    source,
                })?;
        Ok(Self::new(SimulatedPlant::new(
            &config,
            hysteresis,
            hold_s,
            preset.noise(),
            seed,
        )?))
    }

    /// The device on `link`, connected and set up ([`connect`]).
    pub fn device(
        cfg: &ModelConfig,
        link: &Link,
        hold_s: f64,
        stop: &StopFlags,
    ) -> Result<Self, OpenError> {
        check_hold(hold_s)?;
        let c = connect(cfg, link, stop)?;
        Ok(Self::new(DaqPlant::new(c.runtime, c.daq, hold_s, cfg)))
    }

    /// The plant of `source`.
    pub fn open(
        cfg: &ModelConfig,
        source: &PlantSource,
        hold_s: f64,
        seed: u64,
        stop: &StopFlags,
    ) -> Result<Self, OpenError> {
        match source {
            PlantSource::Model { noise } => Self::model(cfg, hold_s, *noise, seed),
            PlantSource::Rig(preset) => Self::rig(*preset, hold_s, seed),
            PlantSource::Device(link) => Self::device(cfg, link, hold_s, stop),
        }
    }

    /// Any plant a session can drive.
    pub fn new<P: SessionPlant + 'static>(plant: P) -> Self
    where
        PlantError: From<P::Error>,
    {
        Self {
            inner: Box::new(plant),
        }
    }

    /// Whether this is a device.
    pub fn is_device(&self) -> bool {
        self.inner.device().is_some()
    }

    /// On a device: what it said about itself, with the limits it enforces
    /// (read back after the session sent them).
    pub fn device_info(&self) -> Option<&DeviceInfo> {
        self.inner.device()
    }

    /// On a device: 0 V now (between learning and evaluation, on the way
    /// out). Nothing on a simulated wire.
    pub fn rest(&mut self) {
        self.inner.rest();
    }

    /// The session closes its loop on the measured strain: a device that
    /// reports no position is refused now, before anything is driven, and
    /// a sample without one later ends the session with the wire at 0 V
    /// ([`DaqPlant::require_position`]).
    pub fn require_position(&mut self) -> Result<(), PlantError> {
        self.inner.require_position()
    }

    /// The session closes its loop on `estimator`'s strain from the wire's
    /// resistance instead, with the estimate's `guard` ([`DaqPlant::sense_resistance`]); `false` on a
    /// plant that measures no resistance. See [`crate::sensing::sense`].
    pub fn sense_resistance(
        &mut self,
        sensor: sma_model::Sensor,
        estimator: sma_model::StrainEstimator,
        guard: f64,
    ) -> Result<bool, PlantError> {
        self.inner.sense_resistance(sensor, estimator, guard)
    }

    /// Holds `voltage_v` for `duration_s`, not counted as a plant action.
    pub fn hold_for(&mut self, voltage_v: f64, duration_s: f64) -> Result<Observation, PlantError> {
        self.inner.hold_for(voltage_v, duration_s)
    }
}

impl Plant for AnyPlant {
    type Error = PlantError;

    fn observe(&mut self) -> Result<Observation, PlantError> {
        self.inner.observe()
    }
    fn apply(&mut self, voltage_v: f64) -> Result<Observation, PlantError> {
        self.inner.apply(voltage_v)
    }
    fn apply_move(
        &mut self,
        mv: &Move,
        samples: Option<&mut dyn FnMut(&Observation)>,
    ) -> Result<Observation, PlantError> {
        self.inner.apply_move(mv, samples)
    }
    fn least_time_s(&self, goal: f64, tolerance: f64) -> Option<f64> {
        self.inner.least_time_s(goal, tolerance)
    }
    fn reach(&mut self, branch: Branch, strain: f64) -> Result<Observation, PlantError> {
        self.inner.reach(branch, strain)
    }
    fn hold_s(&self) -> f64 {
        self.inner.constants().hold_s
    }
    fn max_voltage_v(&self) -> f64 {
        self.inner.constants().max_voltage_v
    }
    fn strain_range(&self) -> (f64, f64) {
        self.inner.constants().strain_range
    }
    fn resistance_ohm(&self) -> f64 {
        self.inner.constants().resistance_ohm
    }
    fn actions(&self) -> u64 {
        self.inner.counts().0
    }
    fn reset_actions(&self) -> u64 {
        self.inner.counts().1
    }
    fn guard(&self) -> f64 {
        self.inner.guard()
    }

    fn true_strain(&self) -> Option<f64> {
        self.inner.true_strain()
    }
    fn reachable_range(&self) -> Option<(f64, f64)> {
        self.inner.reachable_range()
    }
}

/// What the plant of `source` reaches on both branches, asked before the
/// session starts (of a plant made only to ask); `None` for a device, which
/// does not say.
pub fn reachable(
    cfg: &ModelConfig,
    source: &PlantSource,
    hold_s: f64,
    seed: u64,
) -> Result<Option<(f64, f64)>, OpenError> {
    if source.is_device() {
        return Ok(None);
    }
    Ok(AnyPlant::open(cfg, source, hold_s, seed, &StopFlags::default())?.reachable_range())
}

//! The learner's plant over a DAQ connection: what `sma learn --port`,
//! `sma test --port` and Python's `sma.learn(port=…)` drive.

use std::time::Duration;

use sma_daq::driver::{self, Daq, DaqError, calibration};
use sma_daq::protocol::{DeviceInfo, Request, Sample, capability, wide};
use sma_model::sensing::{Direction, EstimatorInput, Sensor, StrainEstimator};
use sma_model::{ModelConfig, TanhParams, ThermalModel};
use sma_rl::plant::{Branch, Move, Observation, Plant};

/// Stream rate during a sampled fast move, samples per device second.
pub const MOVE_STREAM_HZ: f64 = 50.0;

/// The plant over a DAQ connection: what `sma learn --port` drives.
pub struct DaqPlant {
    runtime: tokio::runtime::Runtime,
    daq: Daq,
    hold_s: f64,
    model: ModelConfig,
    max_voltage_v: f64,
    actions: u64,
    resets: u64,
    last: Option<Observation>,
    needs_position: bool,
    /// The strain estimated from the wire's resistance in place of the
    /// position sensor's (`--sensor resistance…`).
    sensing: Option<(Sensor, StrainEstimator)>,
    /// How far inside the tolerance to aim with the estimate, fraction.
    guard: f64,
    /// The direction of the last change of the voltage held (what a
    /// hysteretic resistance map is read in; a device's sensed run follows
    /// the same rule).
    direction: Direction,
}

impl DaqPlant {
    /// Connects to `port` and sets the device's sensor calibration from
    /// `model` (its `[sensors]` section and wire length). `model` is also the
    /// host's model of the wire (the learner's): it gives the strain range,
    /// the resistance for energy figures (where the device measures no
    /// current: with one, they are the measured `V × I`), and a first guess when reaching
    /// initial states. No limits are sent and a latched fault is not
    /// cleared: [`DaqPlant::new`] over [`Daq::start_session`] does that.
    pub fn connect(
        port: &str,
        baud: u32,
        hold_s: f64,
        model: &ModelConfig,
        timeout: Duration,
    ) -> Result<Self, DaqError> {
        let runtime = driver::runtime(port)?;
        let mut daq = runtime.block_on(Daq::connect(port, baud, timeout))?;
        // The calibration is configuration: the host's `[sensors]` section.
        runtime.block_on(daq.request(&Request::SetCalibration(calibration(model))))?;
        Ok(Self::new(runtime, daq, hold_s, model))
    }

    /// The plant over a connection already set up (see
    /// [`Daq::start_session`]); `runtime` is the one `daq` was made on.
    pub fn new(
        runtime: tokio::runtime::Runtime,
        daq: Daq,
        hold_s: f64,
        model: &ModelConfig,
    ) -> Self {
        let max_voltage_v = wide(daq.info().limits.max_voltage_v).min(model.supply.max_voltage_v);
        Self {
            runtime,
            daq,
            hold_s,
            model: *model,
            max_voltage_v,
            actions: 0,
            resets: 0,
            last: None,
            needs_position: false,
            sensing: None,
            guard: 0.0,
            direction: Direction::default(),
        }
    }

    /// Closes every loop on `estimator`'s strain from the wire's measured
    /// resistance (and thermocouple, for `resistance+temperature`) instead
    /// of the position sensor's: no controller, state or reset reads the
    /// position channel from now on (a position measured beside it is
    /// passed on as [`Observation::position_strain`], for scoring). A
    /// device that does not measure its current, or reports no
    /// temperature where the estimator reads one, is refused by name
    /// before anything is driven. `guard`: the estimate's guard
    /// ([`Plant::guard`]), fraction.
    pub fn sense_resistance(
        &mut self,
        sensor: Sensor,
        estimator: StrainEstimator,
        guard: f64,
    ) -> Result<(), DaqError> {
        let port = self.daq.port_name().to_string();
        let refuse = |what: String| DaqError::NoSense {
            port: port.clone(),
            sensor: sensor.name(),
            what,
        };
        if self.info().capabilities & capability::MEASURES_CURRENT == 0 {
            return Err(refuse(
                "the device does not measure the wire's current (capability measures-current unset)"
                    .into(),
            ));
        }
        let s = self.runtime.block_on(self.daq.read_sample())?;
        if estimator.input == EstimatorInput::Thermocouple && !s.temperature_c.is_finite() {
            return Err(refuse(format!(
                "its sample at {} s has no temperature (no thermocouple)",
                s.time_us as f64 * 1e-6
            )));
        }
        self.needs_position = false;
        self.sensing = Some((sensor, estimator));
        self.guard = if guard.is_finite() {
            guard.max(0.0)
        } else {
            0.0
        };
        Ok(())
    }

    /// Notes the voltage about to be held (the direction of the change).
    fn command(&mut self, voltage_v: f64) {
        self.direction.command(voltage_v);
    }

    /// Refuses a device that reports no position, before anything is
    /// driven, and from now on every sample without one (a transducer lost
    /// mid-session: the wire is then set to 0 V): for sessions that close
    /// their loop on the measured strain (learning, evaluation,
    /// adaptation). A session that only drives and records does not call
    /// it.
    pub fn require_position(&mut self) -> Result<(), DaqError> {
        self.needs_position = true;
        let s = self.runtime.block_on(self.daq.read_sample())?;
        self.check_position(&s)
    }

    fn check_position(&mut self, s: &Sample) -> Result<(), DaqError> {
        if !self.needs_position || s.strain.is_finite() {
            return Ok(());
        }
        self.zero();
        Err(DaqError::NoPosition {
            port: self.daq.port_name().to_string(),
            time_s: s.time_us as f64 * 1e-6,
        })
    }

    /// What the device said about itself.
    pub fn info(&self) -> &DeviceInfo {
        self.daq.info()
    }

    /// The observation of a sample: the commanded voltage as the voltage
    /// held (what the learner's state and history are in: a divider's
    /// offset at 0 V or a sagging supply must not move them), the measured
    /// voltage and current beside it where the board measures them.
    fn observation(&self, s: &Sample) -> Observation {
        let measures_voltage = self.info().capabilities & capability::MEASURES_VOLTAGE != 0;
        let measured_voltage_v =
            (measures_voltage && s.voltage_v.is_finite()).then(|| wide(s.voltage_v));
        let current_a = s.has_current().then(|| wide(s.current_a));
        let mut obs = Observation {
            time_s: s.time_us as f64 * 1e-6,
            // Each f32 by its decimal (2.8, not 2.799999952316284): what
            // reports and the `sim --port` CSV print.
            voltage_v: wide(s.commanded_v),
            temperature_c: wide(s.temperature_c),
            strain: wide(s.strain),
            measured_voltage_v,
            current_a,
            position_strain: None,
        };
        if let Some((_, est)) = &self.sensing {
            // The device's sensed run reads the same sample the same way.
            let reading = s.reading(self.direction.heating());
            obs.position_strain = obs.strain.is_finite().then_some(obs.strain);
            obs.strain = est.estimate(&reading).unwrap_or(f64::NAN);
        }
        obs
    }

    /// The connection.
    pub fn daq(&mut self) -> &mut Daq {
        &mut self.daq
    }

    /// Holds, unless the session was asked to stop: then 0 V and
    /// [`DaqError::Interrupted`]. Every loop over the plant (reaching an
    /// initial strain, learning, evaluating, held voltages) goes through
    /// here, so a stop ends each of them within one action.
    fn hold(&mut self, voltage_v: f64, duration_s: f64) -> Result<Observation, DaqError> {
        if self.daq.stopping() {
            self.zero();
            return Err(DaqError::Interrupted {
                port: self.daq.port_name().to_string(),
            });
        }
        self.command(voltage_v);
        let s = self
            .runtime
            .block_on(self.daq.hold(voltage_v, duration_s))?;
        self.check_position(&s)?;
        let obs = self.observation(&s);
        self.last = Some(obs);
        Ok(obs)
    }

    /// Holds `voltage_v` for `duration_s` (not counted as a plant action):
    /// for records whose holds are sampled, and for workflows that budget
    /// their rig time. Stops like every hold (see [`DaqPlant::zero`]).
    pub fn hold_for(&mut self, voltage_v: f64, duration_s: f64) -> Result<Observation, DaqError> {
        self.hold(voltage_v.clamp(0.0, self.max_voltage_v), duration_s)
    }

    /// Sets 0 V (on the way out; errors are ignored, the watchdog covers
    /// them). `Stop` also cancels a hold the device may still be running.
    pub fn zero(&mut self) {
        let _ = self.runtime.block_on(self.daq.request(&Request::Stop));
    }
}

impl Plant for DaqPlant {
    type Error = DaqError;

    fn observe(&mut self) -> Result<Observation, DaqError> {
        let s = self.runtime.block_on(self.daq.read_sample())?;
        self.check_position(&s)?;
        Ok(self.observation(&s))
    }

    fn apply(&mut self, voltage_v: f64) -> Result<Observation, DaqError> {
        let obs = self.hold(voltage_v.clamp(0.0, self.max_voltage_v), self.hold_s)?;
        self.actions += 1;
        Ok(obs)
    }

    /// The move in one `Move` request, switched on the device's clock (a
    /// round trip between two holds would keep the forcing on for the
    /// link's latency, which on a time-scaled device is seconds). With
    /// `samples`, a stream runs during the move at up to
    /// [`MOVE_STREAM_HZ`] (as fast as 90 % of the device's wall-clock
    /// stream limit and [`driver::DEFAULT_STREAM_WALL_HZ`] allow at its time
    /// scale) and each streamed sample is passed on. A
    /// device without the `moves` capability gets a plain hold of the
    /// move's voltage for the move's duration: no forcing, so slower, but
    /// never an overshoot.
    fn apply_move(
        &mut self,
        mv: &Move,
        mut samples: Option<&mut dyn FnMut(&Observation)>,
    ) -> Result<Observation, DaqError> {
        let max_v = self.max_voltage_v;
        let clamp = |v: f64| v.clamp(0.0, max_v);
        if self.info().capabilities & capability::MOVES == 0 || mv.drive_s <= 0.0 {
            let obs = self.hold(clamp(mv.hold_v), mv.duration_s())?;
            if let Some(f) = samples.as_mut() {
                f(&obs);
            }
            self.actions += 1;
            return Ok(obs);
        }
        if self.daq.stopping() {
            self.zero();
            return Err(DaqError::Interrupted {
                port: self.daq.port_name().to_string(),
            });
        }
        self.command(mv.hold_v.clamp(0.0, self.max_voltage_v));
        let rate_hz = self.daq.stream_hz(MOVE_STREAM_HZ, 0.9);
        let stream = samples.is_some() && rate_hz >= f64::from(sma_daq::protocol::MIN_STREAM_HZ);
        if stream {
            self.runtime.block_on(self.daq.start_stream(rate_hz))?;
        }
        let mut streamed: Vec<Sample> = Vec::new();
        let result = {
            let mut keep = |s: &Sample| {
                streamed.push(*s);
                true
            };
            let on_stream: Option<&mut dyn FnMut(&Sample) -> bool> =
                if stream { Some(&mut keep) } else { None };
            self.runtime.block_on(self.daq.apply_move(
                clamp(mv.drive_v),
                mv.drive_s,
                clamp(mv.hold_v),
                mv.hold_s,
                on_stream,
            ))
        };
        if stream {
            // Samples still in flight stay queued and are dropped with the
            // next stream's start.
            self.runtime.block_on(self.daq.stop_stream())?;
        }
        let end = result?;
        self.check_position(&end)?;
        let obs = self.observation(&end);
        if let Some(f) = samples.as_mut() {
            for s in &streamed {
                let o = self.observation(s);
                if o.time_s < obs.time_s {
                    f(&o);
                }
            }
            f(&obs);
        }
        self.last = Some(obs);
        self.actions += 1;
        Ok(obs)
    }

    /// [`reach_by_holds`] on the device, each hold counted as a reset.
    fn reach(&mut self, branch: Branch, strain: f64) -> Result<Observation, DaqError> {
        let (model, max_v, hold_s) = (self.model, self.max_voltage_v, self.hold_s);
        let mut last = None;
        let holds = reach_by_holds(&model, max_v, hold_s, branch, strain, &mut |v, d| {
            let obs = self.hold(v, d)?;
            last = Some(obs);
            Ok(obs.strain)
        })?;
        self.resets += holds;
        Ok(last.expect("reaching holds at least once"))
    }

    fn hold_s(&self) -> f64 {
        self.hold_s
    }

    fn guard(&self) -> f64 {
        self.guard
    }

    fn max_voltage_v(&self) -> f64 {
        self.max_voltage_v
    }

    fn strain_range(&self) -> (f64, f64) {
        (
            self.model.preisach.strain_min,
            self.model.preisach.strain_max,
        )
    }

    fn resistance_ohm(&self) -> f64 {
        self.model.wire.resistance_ohm
    }

    fn actions(&self) -> u64 {
        self.actions
    }

    fn reset_actions(&self) -> u64 {
        self.resets
    }
}

impl Drop for DaqPlant {
    fn drop(&mut self) {
        // Leave the wire at 0 V.
        self.zero();
    }
}

/// Brings a wire to `strain` on `branch` by holds alone, each measured:
/// saturates (0 V, or `max_voltage_v`, for two periods of `hold_s`), then
/// approaches the strain along the branch in steps of 0.2 °C of
/// steady-state temperature, starting 2 °C short of where `model` puts it,
/// until the measured strain reaches it (or the supply's range ends).
/// `hold(voltage_v, duration_s)` applies a hold and returns the measured
/// strain. Returns the number of holds. One implementation for every
/// device session ([`DaqPlant`]) and Python's `Daq.reach` (the Gymnasium
/// environment's reset on a device).
pub fn reach_by_holds<E>(
    model: &ModelConfig,
    max_voltage_v: f64,
    hold_s: f64,
    branch: Branch,
    strain: f64,
    hold: &mut dyn FnMut(f64, f64) -> Result<f64, E>,
) -> Result<u64, E> {
    let thermal: ThermalModel = model.wire.thermal();
    let tanh: TanhParams = model.tanh;
    let (cold, hot) = (thermal.ambient_c, thermal.steady_state_c(max_voltage_v));
    let guess =
        sma_model::major_branch_temperature(&tanh, branch == Branch::Heating, strain, cold, hot);
    let volts = |t: f64| {
        thermal
            .voltage_for_steady_state(t.clamp(cold, hot))
            .unwrap_or(0.0)
    };
    let (start_v, step) = match branch {
        Branch::Heating => (0.0, 0.2),
        Branch::Cooling => (max_voltage_v, -0.2),
    };
    hold(start_v, 2.0 * hold_s)?;
    let mut holds = 1;
    let mut t = guess - 10.0 * step;
    for _ in 0..400 {
        let measured = hold(volts(t), hold_s)?;
        holds += 1;
        let reached = match branch {
            Branch::Heating => measured >= strain,
            Branch::Cooling => measured <= strain,
        };
        if reached || t <= cold || t >= hot {
            break;
        }
        t += step;
    }
    Ok(holds)
}

//! The device side of the protocol, shared by the virtual device and the
//! firmware: request handling, timed holds, streaming, policy-table
//! transfers ([`Tables`]), standalone runs by the table lookup, and the
//! safety interlocks. `no_std`, no allocator.
//!
//! # Safety
//!
//! What the device guarantees whatever a host sends, or does not send:
//!
//! - **Hard ceilings**: each board states its [`Ceilings`] (voltage,
//!   temperature, watchdog). `SetLimits` may lower the limits in force but
//!   never raise one above its ceiling (refused with
//!   [`ErrorCode::BadValue`]); during a hold or a run it may only tighten
//!   them ([`ErrorCode::Busy`] otherwise).
//! - **Voltage clamp**: every command is limited to `0 … max_voltage_v`
//!   (the [`status::CLAMPED`] flag says it happened).
//! - **Over-temperature cutoff**: a temperature above `max_temperature_c`,
//!   or a raw thermocouple reading above the board's
//!   [`Ceilings::max_thermocouple_raw`] (which no calibration changes), sets
//!   0 V and latches [`status::OVER_TEMPERATURE`]. `SetCalibration` refuses
//!   non-finite values and gains that are not positive.
//! - **Watchdog**: no frame from the host for `watchdog_ms` of *real* time
//!   ([`Board::wall_us`]) while a voltage, a hold, a run or a stream is
//!   active sets 0 V, cancels them and latches [`status::WATCHDOG`]. It
//!   runs on real time so that it protects the wire the same way whatever
//!   the speed of a simulated clock.
//! - **Latched faults**: after either trip, voltage commands (above 0 V) and
//!   runs are refused with [`ErrorCode::Faulted`] until `ClearFault`, which
//!   re-arms both. A 0 V `SetVoltage`, `Hold` or `Move` is taken and ends
//!   as usual: only a trip during a hold ends it with `Faulted`.
//! - **Order**: a request is applied after the events already due (stream
//!   samples, a hold's end, run steps) are sent, at the time they were run
//!   to ([`feed`](Device::feed)); the events come out in device-time order.
//! - **Never starved**: [`poll`](Device::poll) does bounded work (at most
//!   [`MAX_EVENTS_PER_POLL`] stream samples and run steps; a stream that
//!   fell further behind skips the samples it missed) and runs the
//!   watchdog and the temperature check every time. A serve loop sends
//!   through an [`Outbox`](crate::outbox::Outbox), never waiting for the
//!   host to read.

mod board;
mod handle;
mod run;
mod tables;
mod timed;

pub use board::{Board, Ceilings};
pub use tables::{NoTables, Tables};

use sma_model::sensing::{Direction, StrainEstimator};
use sma_policy::ClosedLoop;
use sma_policy::lookup::History;

use crate::protocol::{
    Accumulator, Calibration, DeviceInfo, ErrorCode, Fed, Frame, Limits, PROTOCOL_VERSION, Request,
    Response, Sample, capability, decode, status,
};

/// Most stream samples and run steps one [`Device::poll`] handles.
pub const MAX_EVENTS_PER_POLL: usize = 64;

#[derive(Debug, Clone, Copy)]
struct Stream {
    period_us: u64,
    next_us: u64,
    seq: u16,
}

#[derive(Debug, Clone, Copy)]
struct Hold {
    seq: u16,
    end_us: u64,
    /// [`Device::trips`] when it started: a trip since ends it with
    /// `Faulted` (a 0 V hold under a fault latched before it is taken).
    trips: u32,
    /// A move's hold after its forcing: the voltage and how long, µs.
    then: Option<(f32, u64)>,
}

/// A standalone run: the device's own control loop.
#[derive(Debug, Clone, Copy)]
struct Run {
    seq: u16,
    goal: f64,
    tolerance: f64,
    max_actions: u16,
    actions: u16,
    /// Device time of the next step (a decision, or the end of a forcing).
    next_us: u64,
    phase: Phase,
    /// Device time the run started.
    started_us: u64,
    /// The closed loop has not seen this run's first sample yet.
    fresh: bool,
    /// A sensed run's map (`RunToGoalSensed`): its strain is estimated
    /// from the wire's resistance, and the position channel is not read.
    sensing: Option<StrainEstimator>,
}

/// Where a run is within its action.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// At `next_us` the strain is measured and the next action chosen.
    Decide,
    /// A fast move is forcing the wire; at `next_us` it switches to the
    /// hold of `voltage_v` for `hold_us`, and then decides.
    Forcing { voltage_v: f32, hold_us: u64 },
    /// The decision at `next_us` chose `voltage_v`; its fast move, whose
    /// forcing the policy's model lengthens by its latent heat, is planned
    /// and applied at the next poll, at that same device time (a decision
    /// with the model beside the wire is the costliest work of a run: in
    /// three polls, none keeps the serve loop from its UART for long).
    Planned { voltage_v: f32 },
    /// The decision at `next_us` measured the wire at `strain` (and the
    /// table's second input at `second`) after `history`, and the policy's
    /// model beside the wire has observed it; the voltage is chosen at the
    /// next poll, at that same device time, on those inputs (a request
    /// handled between the polls, a `SetLimits` that counts as a hold,
    /// does not change them).
    Observed {
        strain: f64,
        second: f64,
        history: History,
    },
}

/// The device: a [`Board`] behind the protocol, with its policy [`Tables`].
#[derive(Debug)]
pub struct Device<B, T = NoTables> {
    /// The board.
    pub board: B,
    /// The policy tables.
    pub tables: T,
    acc: Accumulator,
    history: History,
    run: Option<Run>,
    /// The closed loop of standalone runs ([`ClosedLoop`]: the table's
    /// approach and the policy's model beside the wire), built for the
    /// active table whose CRC is `loop_crc`; what it knows of the wire
    /// carries over from run to run while nothing else moves the wire.
    closed: ClosedLoop,
    loop_crc: Option<u32>,
    /// Voltages applied since reset (wrapping): a run is chained to the
    /// last one when this is still what it was when that one ended
    /// (`chain_mark`).
    applied: u32,
    chain_mark: Option<u32>,
    info: DeviceInfo,
    calibration: Calibration,
    voltage_v: f32,
    /// The direction of the last change of the voltage held, as a sensed
    /// run reads its map (the host's rule, [`Direction`]).
    direction: Direction,
    /// The wire's thermal state ([`sma_policy::pulse`]), V: the voltage
    /// whose steady state its temperature is, as of device time
    /// `thermal_us`, followed over every voltage applied with the fast
    /// table's time constant (without one, a voltage is taken to have
    /// reached its steady state by the next change, as plain holds do).
    thermal_v: f64,
    thermal_us: u64,
    flags: u16,
    /// How many times a fault has latched (wrapping): a hold ends with
    /// `Faulted` only if one latched during it.
    trips: u32,
    last_host_us: u64,
    stream: Option<Stream>,
    hold: Option<Hold>,
    ceilings: Ceilings,
}

fn name_bytes(name: &str) -> [u8; 16] {
    let mut out = [0u8; 16];
    for (o, b) in out.iter_mut().zip(name.bytes()) {
        *o = b;
    }
    out
}

impl<B: Board> Device<B, NoTables> {
    /// A device called `name` with `capabilities` (the protocol and hold and
    /// stream capabilities are always there, and
    /// [`MEASURES_VOLTAGE`](capability::MEASURES_VOLTAGE) and
    /// [`MEASURES_CURRENT`](capability::MEASURES_CURRENT) when the board
    /// gives a measurement as the device is built), whose clock runs
    /// `time_scale` device seconds per real second; without policy tables.
    pub fn new(
        board: B,
        name: &str,
        firmware_version: [u8; 3],
        capabilities: u32,
        time_scale: f32,
    ) -> Self {
        Self::with_tables(
            board,
            NoTables,
            name,
            firmware_version,
            capabilities,
            time_scale,
        )
    }
}

impl<B: Board, T: Tables> Device<B, T> {
    /// A device as [`new`](Device::new), with policy tables in `tables`.
    pub fn with_tables(
        mut board: B,
        tables: T,
        name: &str,
        firmware_version: [u8; 3],
        capabilities: u32,
        time_scale: f32,
    ) -> Self {
        board.set_voltage(0.0);
        let last_host_us = board.wall_us();
        let thermal_us = board.now_us();
        let ceilings = board.ceilings();
        let tables_cap = if T::SUPPORTED {
            capability::POLICY_TABLE
        } else {
            0
        };
        // What the board measures, asked once: a board either has the
        // divider and the shunt or it does not.
        let mut measures = 0;
        if board.measured_voltage_v().is_some() {
            measures |= capability::MEASURES_VOLTAGE;
        }
        if board.current_a().is_some() {
            measures |= capability::MEASURES_CURRENT;
        }
        Self {
            board,
            tables,
            acc: Accumulator::new(),
            // The device starts at 0 V: a cool wire at the foot of its
            // major heating branch (where the host's chained evaluation
            // starts it too).
            history: History::after_reach(true, 0.0),
            run: None,
            closed: ClosedLoop::new(None),
            loop_crc: None,
            applied: 0,
            chain_mark: None,
            info: DeviceInfo {
                protocol_version: PROTOCOL_VERSION,
                name: name_bytes(name),
                firmware_version,
                capabilities: capabilities
                    | capability::HOLD
                    | capability::STREAM
                    | capability::MOVES
                    | tables_cap
                    | measures,
                limits: Limits::default().min(&ceilings.limits),
                ceilings: ceilings.limits,
                max_stream_wall_hz: ceilings.max_stream_wall_hz,
                time_scale,
            },
            calibration: Calibration::default(),
            voltage_v: 0.0,
            direction: Direction::default(),
            thermal_v: 0.0,
            thermal_us,
            flags: 0,
            trips: 0,
            last_host_us,
            stream: None,
            hold: None,
            ceilings,
        }
    }

    /// The limits in force.
    pub fn limits(&self) -> Limits {
        self.info.limits
    }

    /// Device seconds per wall-clock second, as `DeviceInfo` says.
    pub fn time_scale(&self) -> f32 {
        self.info.time_scale
    }

    /// The board's hard ceilings.
    pub fn ceilings(&self) -> Ceilings {
        self.ceilings
    }

    /// The voltage applied now, V.
    pub fn voltage_v(&self) -> f32 {
        self.voltage_v
    }

    /// Latched and current status flags.
    pub fn flags(&self) -> u16 {
        let mut f = self.flags;
        if self.stream.is_some() {
            f |= status::STREAMING;
        }
        if self.hold.is_some() {
            f |= status::HOLDING;
        }
        if self.run.is_some() {
            f |= status::RUNNING;
        }
        f
    }

    /// The history of applied voltages, as the policy lookup sees it.
    pub fn history(&self) -> &History {
        &self.history
    }

    /// Feeds one byte from the host; when it completes a frame, passes
    /// `emit` what is to be sent, in device-time order: first the timed
    /// events already due ([`poll`](Self::poll): stream samples, a hold's
    /// end, run steps, stamped before the request arrived and so sampled
    /// before it is applied), then the request's reply. A frame that does
    /// not decode is answered with [`ErrorCode::BadFrame`] (sequence 0) and
    /// changes nothing.
    pub fn feed(&mut self, byte: u8, emit: &mut dyn FnMut(Frame<Response>)) {
        let bad = Frame {
            seq: 0,
            body: Response::Error(ErrorCode::BadFrame),
        };
        match self.acc.feed(byte) {
            Fed::Pending => {}
            Fed::Oversized => emit(bad),
            Fed::Frame(bytes) => {
                // Copy out so the accumulator is free while the request is handled.
                let mut buf = [0u8; crate::protocol::MAX_WIRE_FRAME];
                let n = bytes.len();
                buf[..n].copy_from_slice(bytes);
                match decode::<Request<'_>>(&mut buf[..n]) {
                    Ok(frame) => {
                        // The frame feeds the watchdog before the events
                        // due are run, as it would have had the loop come
                        // round between its last byte and now; the request
                        // then takes effect at the time they were run to.
                        self.last_host_us = self.board.wall_us();
                        let now = self.poll_to_now(emit);
                        if let Some(reply) = self.handle_at(&frame, now) {
                            emit(reply);
                        }
                    }
                    Err(_) => emit(bad),
                }
            }
        }
    }

    fn faulted(&self) -> bool {
        self.flags & status::FAULTS != 0
    }

    /// Applies `voltage_v` from device time `t_us` (≤ now): a run step
    /// handled late still changes the voltage at its own time, so a
    /// simulated wire does not hold the old voltage for however long the
    /// loop was behind. Real hardware lives in real time and applies it now.
    fn apply_at(&mut self, voltage_v: f32, t_us: u64) -> Result<(), ErrorCode> {
        self.set_at(voltage_v, t_us)?;
        self.direction.command(f64::from(self.voltage_v));
        self.history.after_hold(
            f64::from(self.voltage_v),
            f64::from(self.info.limits.max_voltage_v),
        );
        Ok(())
    }

    /// Applies `voltage_v` from device time `t_us` as [`apply_at`] does
    /// (every check and the clamp), without noting it in the history: the
    /// forcing of a fast move, which the table never sees as a hold.
    ///
    /// [`apply_at`]: Self::apply_at
    fn set_at(&mut self, voltage_v: f32, t_us: u64) -> Result<(), ErrorCode> {
        if !voltage_v.is_finite() {
            return Err(ErrorCode::BadValue);
        }
        if voltage_v > 0.0 {
            // A wire already too hot gets no current, even for one poll.
            self.check_temperature(t_us, true);
        }
        if self.faulted() && voltage_v > 0.0 {
            return Err(ErrorCode::Faulted);
        }
        // The limit in force never exceeds the ceiling; the ceiling again
        // here, so that no path can get past it.
        let max = self
            .info
            .limits
            .max_voltage_v
            .min(self.ceilings.limits.max_voltage_v);
        let v = voltage_v.clamp(0.0, max);
        if v != voltage_v {
            self.flags |= status::CLAMPED;
        } else {
            self.flags &= !status::CLAMPED;
        }
        self.board.advance_to(t_us);
        self.follow_thermal(t_us);
        self.board.set_voltage(v);
        self.voltage_v = v;
        self.applied = self.applied.wrapping_add(1);
        Ok(())
    }

    /// The time constant of the active table's fast moves, s.
    fn fast_tau_s(&self) -> Option<f64> {
        self.tables.image()?.fast().map(|f| f.tau_s)
    }

    /// The thermal state at device time `t_us` under the voltage applied
    /// now, V (see the `thermal_v` field).
    fn thermal_at(&self, t_us: u64) -> f64 {
        let held = f64::from(self.voltage_v);
        match self.fast_tau_s() {
            Some(tau_s) => {
                let dt_s = t_us.saturating_sub(self.thermal_us) as f64 * 1e-6;
                sma_policy::pulse::relax(self.thermal_v, held, dt_s, tau_s)
            }
            None => held,
        }
    }

    /// Whether the wire stands at the steady state of the voltage held at
    /// device time `t_us`, as the device follows its thermal state: the
    /// square of the thermal state within
    /// [`ClosedLoop::SETTLED`] of
    /// the active table's supply squared from the square of the voltage
    /// (without a fast table every voltage has reached its steady state).
    fn settled_at(&self, t_us: u64) -> bool {
        let Some(supply_v) = self.tables.image().map(|i| f64::from(i.max_voltage_v())) else {
            return false;
        };
        let held = f64::from(self.voltage_v);
        let theta = self.thermal_at(t_us);
        (theta * theta - held * held).abs() <= ClosedLoop::SETTLED * supply_v * supply_v
    }

    /// Brings the thermal state to `t_us`, before the voltage changes there.
    fn follow_thermal(&mut self, t_us: u64) {
        self.thermal_v = self.thermal_at(t_us);
        self.thermal_us = self.thermal_us.max(t_us);
    }

    /// Holds the thermal state where it is for `latent_us` from the
    /// voltage just applied: the part of a fast move's forcing that the
    /// wire's latent heat takes ([`sma_policy::pulse::Move::latent_s`]),
    /// during which its temperature, as the device follows it, does not
    /// move.
    pub(super) fn hold_thermal(&mut self, latent_us: u64) {
        self.thermal_us = self.thermal_us.saturating_add(latent_us);
    }

    /// The wire's thermal state now as the device follows it, V: the
    /// voltage whose steady state its temperature is
    /// ([`sma_policy::pulse`]).
    pub fn thermal_v(&mut self) -> f64 {
        let now = self.board.now_us();
        self.thermal_at(now)
    }

    /// 0 V from device time `t_us` (≤ now), and `flag` latched.
    fn cut(&mut self, flag: u16, t_us: u64) {
        self.board.advance_to(t_us);
        self.follow_thermal(t_us);
        self.board.set_voltage(0.0);
        self.voltage_v = 0.0;
        self.applied = self.applied.wrapping_add(1);
        self.direction.command(0.0);
        self.history
            .after_hold(0.0, f64::from(self.info.limits.max_voltage_v));
        self.flags |= flag;
        self.trips = self.trips.wrapping_add(1);
    }

    /// Whether a fault has latched since [`trips`](Self::trips) was `trips`.
    fn tripped_since(&self, trips: u32) -> bool {
        self.trips != trips
    }

    /// The current sample.
    pub fn sample(&mut self) -> Sample {
        let time_us = self.board.now_us();
        self.sample_at(time_us)
    }

    fn sample_at(&mut self, time_us: u64) -> Sample {
        self.board.advance_to(time_us);
        let thermocouple_raw = self.board.thermocouple_raw();
        let sensing = self.run.and_then(|r| r.sensing);
        // No transducer, or a sensed run: nothing is read, and the
        // measured strain is unknown.
        let (position_raw, contraction_mm) = if sensing.is_none() && self.board.measures_position()
        {
            let raw = self.board.position_raw();
            (raw, self.calibration.contraction_mm(raw))
        } else {
            (0, f32::NAN)
        };
        let voltage_v = self.board.measured_voltage_v().unwrap_or(self.voltage_v);
        let current_a = self.board.current_a().unwrap_or(f32::NAN);
        let sample = Sample {
            time_us,
            voltage_v,
            commanded_v: self.voltage_v,
            current_a,
            thermocouple_raw,
            temperature_c: self.calibration.temperature_c(thermocouple_raw),
            position_raw,
            contraction_mm,
            strain: contraction_mm / self.calibration.length_mm,
            status: self.flags(),
        };
        match sensing {
            Some(estimator) => self.sensed(sample, &estimator),
            None => sample,
        }
    }

    /// A sensed run's sample: its strain the map's estimate from the
    /// sample's resistance (NaN where it has none), flagged
    /// [`status::SENSED`].
    fn sensed(&self, sample: Sample, estimator: &StrainEstimator) -> Sample {
        let reading = sample.reading(self.direction.heating());
        Sample {
            strain: estimator
                .estimate(&reading)
                .map_or(f32::NAN, |strain| strain as f32),
            status: sample.status | status::SENSED,
            ..sample
        }
    }
}

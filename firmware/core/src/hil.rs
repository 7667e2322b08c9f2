//! Hardware in the loop: the wire is not on the chip but a DAQ device on a
//! second serial port, spoken to with this project's protocol (version
//! [`PROTOCOL_VERSION`]). [`ExternalBoard`] implements the [`Board`] seam
//! over it, so the firmware above the seam (the device logic, its
//! interlocks, the standalone runs) is the one every board runs.
//!
//! - Every voltage the device applies is a `SetVoltage` to the external
//!   device; a hold or a fast move is timed by the firmware, on its clock,
//!   so each of its switches is one `SetVoltage`.
//! - Every sensor reading is the external device's `ReadSample` (or the
//!   sample of the `SetVoltage` just sent), taken again once the last one
//!   is [`FRESH_US`] old: the thermocouple and the position of one sample
//!   come from one request. Raw counts pass through unchanged, so the
//!   firmware's calibration (the one its host sets) reads them, as it would
//!   a real board's ADCs. An external device whose samples carry no
//!   position (NaN) is a board without a position transducer.
//! - The clock: the device time of the firmware is the external device's.
//!   Each reply's `time_us` anchors it; in between it runs on the board's
//!   own clock at the external device's `time_scale` (from its `Hello`),
//!   never backwards. The firmware's host watchdog stays on the board's
//!   own (wall) clock.
//! - A `Heartbeat` every [`HEARTBEAT_US`] of wall time while nothing else
//!   was sent, so the external device's watchdog never trips while the
//!   firmware holds a voltage.
//! - Any error (no reply within [`REPLY_TIMEOUT_US`], a refusal, a reply of
//!   the wrong kind, a latched fault in the external device's status) makes
//!   the board read too hot (the thermocouple one count above the
//!   board's ceiling) until the external device answers a request cleanly
//!   again (a probe every [`PROBE_EVERY_US`] while failed), and say its
//!   sensors are lost ([`Board::sensors_lost`]): the device's own
//!   over-temperature interlock then cuts to 0 V and latches its fault at
//!   once, whatever the voltage, which the host clears with `ClearFault`.

use sma_daq::device::{Board, Ceilings, Device};
use sma_daq::protocol::{
    self, Accumulator, DeviceInfo, Fed, Frame, Limits, MAX_WIRE_FRAME, PROTOCOL_VERSION, Request,
    Response, Sample, capability, status,
};
use sma_daq::store::{MappedFlash, PolicyStore};
use sma_model::ModelConfig;

use crate::clock::Clock;
use crate::serial::Serial;

/// A sensor reading older than this (device µs) is taken again.
pub const FRESH_US: u64 = 2_000;
/// Wall time without a request after which a `Heartbeat` goes out, µs.
pub const HEARTBEAT_US: u64 = 100_000;
/// Wall time a reply may take, µs; later, the request is sent once more
/// (every request this board sends does no harm twice), and if that one
/// is not answered either, it failed. A QEMU guest and a host device on a
/// loaded machine were seen to take 0.23 s for a round trip.
pub const REPLY_TIMEOUT_US: u64 = 1_000_000;
/// While the board is failed, a `Heartbeat` probes the external device
/// every this many wall µs, waiting [`PROBE_TIMEOUT_US`] for its reply (the
/// readings meanwhile are not asked for: a dead link must not stall the
/// host's link for a reply timeout at every reading).
pub const PROBE_EVERY_US: u64 = 1_000_000;
/// How long a probe waits for its reply, wall µs.
pub const PROBE_TIMEOUT_US: u64 = 20_000;
/// `Hello`s sent at start before the board gives up on the external device
/// (and reads too hot): one every [`REPLY_TIMEOUT_US`], 20 s in all.
pub const CONNECT_TRIES: u32 = 20;
/// The external device's watchdog, ms (at most its ceiling), set at
/// connect: its guard against a firmware that stops, longer than its
/// default 1 s for the same loaded machines.
pub const EXTERNAL_WATCHDOG_MS: u32 = 3000;

/// The highest limits the firmware takes whatever the external device says:
/// those of the on-chip wire's board ([`crate::sim::CEILINGS`]).
pub const CEILINGS: Limits = crate::sim::CEILINGS;

/// Stream samples per wall-clock second on the host's link (QEMU's UART is
/// not paced at its baud rate; see [`crate::sim::MAX_STREAM_WALL_HZ`]).
pub const MAX_STREAM_WALL_HZ: f32 = crate::sim::MAX_STREAM_WALL_HZ;

/// Why a request to the external device failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkError {
    /// No reply within [`REPLY_TIMEOUT_US`] (or the port took no byte).
    Timeout,
    /// The device refused it.
    Refused(protocol::ErrorCode),
    /// A reply of another kind than the request's.
    Unexpected,
    /// The device's sample has these [`status::FAULTS`] latched.
    Faulted(u16),
}

/// A blocking client of the DAQ protocol over a [`Serial`] port, timed by
/// a [`Clock`]: one request, its reply (stream frames and replies to other
/// sequence numbers are skipped).
pub struct Link<S, C> {
    port: S,
    clock: C,
    seq: u16,
    acc: Accumulator,
    /// Wall µs of the last request sent.
    last_sent_us: u64,
    /// Longest wait for a reply so far, wall µs.
    max_wait_us: u64,
    /// Frames received that failed to decode.
    bad_frames: u32,
}

impl<S: Serial, C: Clock> Link<S, C> {
    /// A client on `port`, timed by `clock`.
    pub fn new(port: S, clock: C) -> Self {
        Self {
            port,
            clock,
            seq: 0,
            acc: Accumulator::new(),
            last_sent_us: 0,
            max_wait_us: 0,
            bad_frames: 0,
        }
    }

    /// The wall clock.
    pub fn clock(&mut self) -> &mut C {
        &mut self.clock
    }

    /// Sends `request` and waits for its reply; sends it once more if none
    /// came in time.
    pub fn call(&mut self, request: &Request<'_>) -> Result<Response, LinkError> {
        match self.call_once(request, REPLY_TIMEOUT_US) {
            Err(LinkError::Timeout) => self.call_once(request, REPLY_TIMEOUT_US),
            done => done,
        }
    }

    /// Sends `request` once and waits `timeout_us` for its reply.
    pub fn call_once(
        &mut self,
        request: &Request<'_>,
        timeout_us: u64,
    ) -> Result<Response, LinkError> {
        self.seq = self.seq.wrapping_add(1);
        let mut wire = [0u8; MAX_WIRE_FRAME];
        let frame = Frame {
            seq: self.seq,
            body: request.clone(),
        };
        // Every request this board sends fits a frame.
        let n = protocol::encode(&frame, &mut wire).map_err(|_| LinkError::Unexpected)?;
        let start = self.clock.micros();
        self.last_sent_us = start;
        let late = |clock: &mut C| clock.micros().saturating_sub(start) > timeout_us;
        for &b in &wire[..n] {
            while !self.port.try_write(b) {
                if late(&mut self.clock) {
                    return Err(LinkError::Timeout);
                }
            }
        }
        loop {
            let Some(byte) = self.port.try_read() else {
                if late(&mut self.clock) {
                    return Err(LinkError::Timeout);
                }
                continue;
            };
            let Fed::Frame(bytes) = self.acc.feed(byte) else {
                continue;
            };
            let Ok(reply) = protocol::decode::<Response>(bytes) else {
                self.bad_frames = self.bad_frames.wrapping_add(1);
                continue;
            };
            match reply.body {
                Response::Stream(_) => {}
                _ if reply.seq != self.seq => {}
                Response::Error(code) => return Err(LinkError::Refused(code)),
                body => {
                    let waited = self.clock.micros().saturating_sub(start);
                    self.max_wait_us = self.max_wait_us.max(waited);
                    return Ok(body);
                }
            }
        }
    }

    /// Sends `request`, whose reply is a sample.
    pub fn sample(&mut self, request: &Request<'_>) -> Result<Sample, LinkError> {
        match self.call(request)? {
            Response::Sample(s) => Ok(s),
            _ => Err(LinkError::Unexpected),
        }
    }

    /// The longest wait for a reply so far, wall µs, and the frames
    /// received that failed to decode.
    pub fn stats(&self) -> (u64, u32) {
        (self.max_wait_us, self.bad_frames)
    }

    /// Wall µs since the last request.
    pub fn quiet_us(&mut self) -> u64 {
        self.clock.micros().saturating_sub(self.last_sent_us)
    }
}

/// The [`Board`] of a wire on an external DAQ device (see the module docs).
pub struct ExternalBoard<S, C> {
    link: Link<S, C>,
    info: Option<DeviceInfo>,
    last: Sample,
    failed: bool,
    errors: u32,
    last_error: Option<LinkError>,
    voltage_v: f32,
    /// Device µs and wall µs of the last reply: the clock's anchor.
    anchor: (u64, u64),
    now_us: u64,
    requests: u32,
}

fn zero_sample() -> Sample {
    Sample {
        time_us: 0,
        voltage_v: 0.0,
        commanded_v: 0.0,
        current_a: f32::NAN,
        thermocouple_raw: 0,
        temperature_c: 0.0,
        position_raw: 0,
        contraction_mm: 0.0,
        strain: 0.0,
        status: 0,
    }
}

impl<S: Serial, C: Clock> ExternalBoard<S, C> {
    /// Connects to the external device on `link`: `Hello` until it answers
    /// (at most [`CONNECT_TRIES`]), its protocol version checked, its
    /// watchdog set to [`EXTERNAL_WATCHDOG_MS`], a latched
    /// fault of an earlier session cleared (this board has just started,
    /// the wire off), then 0 V. A device that never answers, or answers
    /// with another version, leaves the board failed: it reads too hot.
    pub fn connect(link: Link<S, C>) -> Self {
        let mut board = Self {
            link,
            info: None,
            last: zero_sample(),
            failed: true,
            errors: 0,
            last_error: None,
            voltage_v: 0.0,
            anchor: (0, 0),
            now_us: 0,
            requests: 0,
        };
        for _ in 0..CONNECT_TRIES {
            if let Ok(Response::Hello(info)) = board.link.call(&Request::Hello) {
                if info.protocol_version == PROTOCOL_VERSION {
                    board.info = Some(info);
                }
                break;
            }
        }
        if let Some(info) = board.info {
            let limits = Limits {
                watchdog_ms: EXTERNAL_WATCHDOG_MS.min(info.ceilings.watchdog_ms),
                ..info.limits
            };
            let _ = board.link.call(&Request::SetLimits(limits));
            let _ = board.link.call(&Request::ClearFault);
            for _ in 0..CONNECT_TRIES {
                board.exchange(&Request::SetVoltage { voltage_v: 0.0 });
                if !board.failed {
                    break;
                }
            }
        }
        board
    }

    /// The external device's `Hello`, if it answered one of this version.
    pub fn info(&self) -> Option<&DeviceInfo> {
        self.info.as_ref()
    }

    /// Whether the last request failed.
    pub fn failed(&self) -> bool {
        self.failed
    }

    /// Failed requests since start.
    pub fn errors(&self) -> u32 {
        self.errors
    }

    /// Why the last failed request failed.
    pub fn last_error(&self) -> Option<LinkError> {
        self.last_error
    }

    fn fail(&mut self, why: LinkError) {
        self.failed = true;
        self.errors = self.errors.wrapping_add(1);
        self.last_error = Some(why);
    }

    /// The link to the external device.
    pub fn link(&self) -> &Link<S, C> {
        &self.link
    }

    /// Requests sent to the external device since start.
    pub fn requests(&self) -> u32 {
        self.requests
    }

    /// The external device's time scale (1 where it did not answer).
    pub fn time_scale(&self) -> f32 {
        self.info.map_or(1.0, |i| i.time_scale)
    }

    /// One request whose reply is a sample: the sample, the clock anchored
    /// on it, and the board failed or healthy by its outcome.
    fn exchange(&mut self, request: &Request<'_>) {
        self.requests = self.requests.wrapping_add(1);
        match self.link.sample(request) {
            Ok(s) => {
                let wall = self.link.clock().micros();
                self.anchor = (s.time_us, wall);
                self.last = s;
                match s.status & status::FAULTS {
                    0 => self.failed = false,
                    faults => self.fail(LinkError::Faulted(faults)),
                }
            }
            Err(why) => self.fail(why),
        }
    }

    /// The last sample, taken again if it is [`FRESH_US`] old.
    fn reading(&mut self) -> Sample {
        let now = self.now_us();
        if self.info.is_some() && !self.failed && now.saturating_sub(self.last.time_us) >= FRESH_US
        {
            self.exchange(&Request::ReadSample);
        }
        self.last
    }
}

impl<S: Serial, C: Clock> Board for ExternalBoard<S, C> {
    fn ceilings(&self) -> Ceilings {
        let limits = match self.info {
            Some(i) => CEILINGS.min(&i.ceilings),
            None => CEILINGS,
        };
        let calibration = sma_daq::rig::calibration(&ModelConfig::default());
        Ceilings::for_sensor(limits, &calibration, MAX_STREAM_WALL_HZ)
    }

    fn thermocouple_raw(&mut self) -> i32 {
        let s = self.reading();
        if self.failed {
            // Just above the board's ceiling: too hot whatever the
            // calibration, and reported as that (not as a wild number).
            self.ceilings().max_thermocouple_raw.saturating_add(1)
        } else {
            s.thermocouple_raw
        }
    }

    fn position_raw(&mut self) -> i32 {
        self.reading().position_raw
    }

    /// As the external device's last sample says: one without a position
    /// transducer (`sma virtual-daq --no-position`) reports NaN there, and
    /// its raw count (0) must not pass for a measured strain; a standalone
    /// run on the position is then refused, a sensed one goes on.
    fn measures_position(&self) -> bool {
        !self.last.contraction_mm.is_nan()
    }

    fn set_voltage(&mut self, voltage_v: f32) {
        self.voltage_v = voltage_v;
        let request = Request::SetVoltage { voltage_v };
        if self.failed {
            // The interlock's 0 V: tried, without stalling on a dead link
            // (a probe's wait); the board stays failed until a probe.
            self.requests = self.requests.wrapping_add(1);
            let _ = self.link.call_once(&request, PROBE_TIMEOUT_US);
        } else if self.info.is_some() {
            self.exchange(&request);
        }
    }

    fn measured_voltage_v(&mut self) -> Option<f32> {
        let measures = self
            .info
            .is_some_and(|i| i.capabilities & capability::MEASURES_VOLTAGE != 0);
        measures.then(|| self.reading().voltage_v)
    }

    fn current_a(&mut self) -> Option<f32> {
        let measures = self
            .info
            .is_some_and(|i| i.capabilities & capability::MEASURES_CURRENT != 0);
        measures.then(|| self.reading().current_a)
    }

    /// Called once per pass of the main loop: the external device's
    /// watchdog is fed here.
    fn sensors_lost(&mut self) -> bool {
        self.failed
    }

    fn feed_hardware_watchdog(&mut self) {
        if self.info.is_none() {
            return;
        }
        let quiet = self.link.quiet_us();
        if self.failed && quiet >= PROBE_EVERY_US {
            // A probe: healthy again once the device answers a reading.
            self.requests = self.requests.wrapping_add(1);
            if let Ok(Response::Ack) = self.link.call_once(&Request::Heartbeat, PROBE_TIMEOUT_US) {
                self.exchange(&Request::ReadSample);
            }
        } else if !self.failed && quiet >= HEARTBEAT_US {
            self.requests = self.requests.wrapping_add(1);
            match self.link.call(&Request::Heartbeat) {
                Ok(Response::Ack) => {}
                Ok(_) => self.fail(LinkError::Unexpected),
                Err(why) => self.fail(why),
            }
        }
    }

    fn now_us(&mut self) -> u64 {
        let wall = self.link.clock().micros();
        let (device_us, at_wall) = self.anchor;
        let since = wall.saturating_sub(at_wall) as f64 * f64::from(self.time_scale());
        self.now_us = self.now_us.max(device_us + since as u64);
        self.now_us
    }

    fn wall_us(&mut self) -> u64 {
        self.link.clock().micros()
    }
}

/// The device of the hardware-in-the-loop firmware: the wire on the
/// external device, the tables in `F`.
pub type HilDevice<S, C, F> = Device<ExternalBoard<S, C>, PolicyStore<F>>;

/// The device called `name`, its wire the external device on `link`
/// (connected first: [`ExternalBoard::connect`]), the tables found in
/// `store`. Its time scale is the external device's; it is simulated if
/// that one is.
pub fn device<S: Serial, C: Clock, F: MappedFlash>(
    link: Link<S, C>,
    store: PolicyStore<F>,
    name: &str,
) -> HilDevice<S, C, F> {
    let board = ExternalBoard::connect(link);
    let simulated = board
        .info()
        .map_or(0, |i| i.capabilities & capability::SIMULATED);
    let time_scale = board.time_scale();
    let mut device = Device::with_tables(board, store, name, crate::VERSION, simulated, time_scale);
    let _ = device.set_calibration(sma_daq::rig::calibration(&ModelConfig::default()));
    device
}

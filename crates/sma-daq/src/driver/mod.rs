//! The host driver on tokio-serial.
//!
//! [`Daq`] connects (with retries: a freshly started device, or QEMU's
//! serial port, may drop the first bytes), checks the protocol version, and
//! exchanges requests and replies matched by sequence number, with timeouts
//! and retries of idempotent requests. `sma_session::DaqPlant` puts the
//! learner's plant over it, so `sma learn`, `sma test` and `sma sim` run
//! unchanged on a device.
//!
//! # A session
//!
//! [`Daq::connect`] only shakes hands (`Hello`); it changes nothing on the
//! device. [`Daq::start_session`] then does what a host must before it
//! drives a wire: it reads a sample and refuses to go on if a fault is
//! latched (`WATCHDOG` or `OVER_TEMPERATURE`) unless the caller asked to
//! clear it; it sends the configured limits with `SetLimits` and reads back
//! (`Hello`) what the device now enforces; and it sets the calibration.
//! A latched fault is never cleared silently.
//!
//! # Lost and late replies
//!
//! - Requests that are safe to repeat ([`Request::is_idempotent`]) are sent
//!   again, each time with a new sequence number, every [`Daq::timeout`], up
//!   to [`Daq::attempts`] times; a reply to an earlier attempt that comes in
//!   late is dropped.
//! - `Hold` is not repeated blindly. When its reply does not come within the
//!   hold's duration plus the timeout, the host asks for a sample
//!   (`ReadSample`, itself retried) until the device answers, for up to
//!   [`Daq::patience`], feeding the watchdog meanwhile:
//!   - the sample says `HOLDING`: the device is still on it (it was slow);
//!     the host keeps waiting for the late reply, which is matched by its
//!     sequence number;
//!   - the sample shows a latched fault: the hold was cut; an error;
//!   - not holding, at the commanded voltage (after the clamp): the hold
//!     ran and its reply was lost (or the request was lost while the wire
//!     already was at that voltage); either way the wire has been at the
//!     commanded voltage for at least the hold's duration, so this sample
//!     is the hold's outcome;
//!   - not holding, at another voltage: the request never arrived; the hold
//!     is sent once more.
//! - `RunToGoal` is not repeated either. Its report is awaited for the
//!   run's device time (`max_actions` × the action period) at the device's
//!   time scale plus the timeout; a device can be slower than its time
//!   scale (a QEMU board computing its wire's physics runs its clock slower
//!   while it works), so then the host asks for samples and waits while
//!   they say `RUNNING`, up to [`Daq::patience`] of silence and a whole
//!   run's device time; streamed samples are passed on meanwhile. A device
//!   no longer running without a report (it was lost) is a timeout.
//! - `TableCommit` is not repeated: when its reply is lost, `TableVerify`
//!   says whether the new table became active (same length and CRC, a newer
//!   generation than before the transfer).
//!
//! # Stopping
//!
//! [`Daq::set_stop`] gives the driver two flags: `stop` (the first Ctrl-C)
//! ends the session at the next action — the plant over it refuses to start
//! another hold, sets 0 V and returns [`DaqError::Interrupted`], and the
//! recovery of a lost reply gives up; `abort` (a second Ctrl-C) ends it at
//! once — any wait in progress, even mid-hold, is cut short, `Stop` is sent
//! (0 V) and [`DaqError::Aborted`] returned.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPortBuilderExt, SerialStream};

mod error;
mod hold;
mod table;
pub use error::{DaqError, FAULT_FLAGS, capability_text, fault_text};

/// The most samples per wall-clock second `sma` streams unless asked for
/// more (`sma run --rate`). A time-scaled emulator trusts its link with far
/// more (a QEMU board: 20,000), but on a loaded machine the host falls
/// behind, QEMU's USART then blocks the guest on every byte it sends, the
/// guest reads the host's heartbeats late, and a 1 s watchdog trips (a
/// netduinoplus2 `sma test --port` then `sma run` beside two busy
/// processes, 5 runs each: a trip in 5 at 18,000 samples a second, 4 at
/// 5,000, 1 at 2,000, 0 and then 2 at 1,000; a 3 s watchdog, none). Fewer
/// samples make fewer trips, not none. A real board at 115,200 baud
/// carries 200 a second and `sma virtual-daq` at 20× is asked for 1,000
/// (50 per device second): neither is cut.
pub const DEFAULT_STREAM_WALL_HZ: f64 = 1000.0;

use crate::protocol::{
    Accumulator, Calibration, DeviceInfo, ErrorCode, Fed, Frame, Limits, MAX_WIRE_FRAME,
    PROTOCOL_VERSION, Request, Response, Sample, decode, encode, wide,
};

/// What a host sets up on a device before it drives a wire
/// ([`Daq::start_session`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Session {
    /// The limits to send with `SetLimits`.
    pub limits: Limits,
    /// The sensor calibration to send with `SetCalibration`.
    pub calibration: Option<Calibration>,
    /// Clear a latched fault (`ClearFault`) instead of refusing to go on.
    pub clear_fault: bool,
}

/// What [`Daq::start_session`] found and did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Started {
    /// The limits the device enforces now (read back with `Hello`).
    pub limits: Limits,
    /// The fault flags that were latched and cleared because the caller asked.
    pub cleared: u16,
}

fn name_of(req: &Request<'_>) -> &'static str {
    match req {
        Request::Hello => "Hello",
        Request::SetVoltage { .. } => "SetVoltage",
        Request::Hold { .. } => "Hold",
        Request::ReadSample => "ReadSample",
        Request::StartStream { .. } => "StartStream",
        Request::StopStream => "StopStream",
        Request::SetLimits(_) => "SetLimits",
        Request::SetCalibration(_) => "SetCalibration",
        Request::ClearFault => "ClearFault",
        Request::Heartbeat => "Heartbeat",
        Request::TableBegin { .. } => "TableBegin",
        Request::TableChunk { .. } => "TableChunk",
        Request::TableCommit => "TableCommit",
        Request::TableVerify => "TableVerify",
        Request::RunToGoal { .. } => "RunToGoal",
        Request::Stop => "Stop",
        Request::Move { .. } => "Move",
    }
}

/// A connection to a DAQ device.
pub struct Daq {
    port_name: String,
    port: SerialStream,
    acc: Accumulator,
    seq: u16,
    /// Reply timeout for ordinary requests.
    pub timeout: Duration,
    /// Attempts for idempotent requests.
    pub attempts: u32,
    /// How long the host keeps asking a silent device about a hold whose
    /// reply is late before it gives up.
    pub patience: Duration,
    info: Option<DeviceInfo>,
    stream: VecDeque<Frame<Sample>>,
    input: VecDeque<u8>,
    stop: Option<Arc<AtomicBool>>,
    abort: Option<Arc<AtomicBool>>,
    /// A reply to this sequence number is kept even while another is awaited.
    late_seq: Option<u16>,
    late: Option<Response>,
    traffic: Traffic,
}

/// Bytes that crossed the link since [`Daq::connect`], frame delimiters and
/// COBS overhead included: what a UART's baud rate has to carry.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Traffic {
    /// Bytes the host wrote.
    pub sent: u64,
    /// Bytes the host read.
    pub received: u64,
}

impl Traffic {
    /// The least time these bytes take on a UART at `baud` with 8N1
    /// framing (10 bits a byte) when each request waits for its reply, as
    /// the driver's do: both directions in turn.
    pub fn wire_s(&self, baud: u32) -> f64 {
        (self.sent + self.received) as f64 * 10.0 / f64::from(baud.max(1))
    }

    /// The bytes since `earlier`.
    pub fn since(&self, earlier: Traffic) -> Traffic {
        Traffic {
            sent: self.sent - earlier.sent,
            received: self.received - earlier.received,
        }
    }
}

impl Daq {
    /// Opens `port` at `baud` and shakes hands.
    pub async fn connect(port: &str, baud: u32, timeout: Duration) -> Result<Self, DaqError> {
        let stream = tokio_serial::new(port, baud)
            .timeout(timeout)
            .open_native_async()
            .map_err(|source| DaqError::Open {
                port: port.into(),
                source,
            })?;
        let mut daq = Self {
            port_name: port.into(),
            port: stream,
            acc: Accumulator::new(),
            seq: 0,
            timeout,
            attempts: 5,
            patience: Duration::from_secs(30),
            info: None,
            stream: VecDeque::new(),
            input: VecDeque::new(),
            stop: None,
            abort: None,
            late_seq: None,
            late: None,
            traffic: Traffic::default(),
        };
        let info = match daq.request(&Request::Hello).await? {
            Response::Hello(info) => info,
            other => return Err(daq.unexpected("Hello", &other)),
        };
        if info.protocol_version != PROTOCOL_VERSION {
            return Err(DaqError::Version {
                port: port.into(),
                name: info.name().to_string(),
                found: info.protocol_version,
            });
        }
        daq.info = Some(info);
        Ok(daq)
    }

    /// Gives the driver the session's stop flags: `stop` ends it at the next
    /// action, `abort` at once (see the module docs).
    pub fn set_stop(&mut self, stop: Arc<AtomicBool>, abort: Arc<AtomicBool>) {
        self.stop = Some(stop);
        self.abort = Some(abort);
    }

    /// Whether the session was asked to stop (at the next action).
    pub fn stopping(&self) -> bool {
        self.stop
            .as_ref()
            .is_some_and(|f| f.load(Ordering::Relaxed))
            || self.aborting()
    }

    fn aborting(&self) -> bool {
        self.abort
            .as_ref()
            .is_some_and(|f| f.load(Ordering::Relaxed))
    }

    /// The current sample (`ReadSample`).
    pub async fn read_sample(&mut self) -> Result<Sample, DaqError> {
        match self.request(&Request::ReadSample).await? {
            Response::Sample(s) => Ok(s),
            other => Err(self.unexpected("ReadSample", &other)),
        }
    }

    /// Clears a latched fault (`ClearFault`); returns the flags that were
    /// latched before.
    pub async fn clear_fault(&mut self) -> Result<u16, DaqError> {
        let before = self.read_sample().await?.status & FAULT_FLAGS;
        self.request(&Request::ClearFault).await?;
        Ok(before)
    }

    /// Sends `wanted` with `SetLimits` and reads back (`Hello`) the limits
    /// the device enforces now. A refusal names the field above the
    /// device's hard ceiling (`DeviceInfo.ceilings`) and that ceiling; the
    /// device's limits are then unchanged.
    pub async fn apply_limits(&mut self, wanted: Limits) -> Result<Limits, DaqError> {
        match self.request(&Request::SetLimits(wanted)).await {
            Ok(_) => {}
            Err(DaqError::Refused {
                code: ErrorCode::BadValue,
                ..
            }) => return Err(self.refused_limit(wanted)),
            Err(e) => return Err(e),
        }
        self.refresh_info().await?;
        Ok(self.info().limits)
    }

    async fn refresh_info(&mut self) -> Result<(), DaqError> {
        match self.request(&Request::Hello).await? {
            Response::Hello(info) => {
                self.info = Some(info);
                Ok(())
            }
            other => Err(self.unexpected("Hello", &other)),
        }
    }

    fn refused_limit(&self, wanted: Limits) -> DaqError {
        // The device reports its hard ceilings: the first value above one is
        // the one it refused.
        let c = self.info().ceilings;
        // Widened by their decimals: the message says 2.9, not 2.9000000953674316.
        let fields = [
            (
                "max_voltage_v",
                wide(wanted.max_voltage_v),
                wide(c.max_voltage_v),
            ),
            (
                "max_temperature_c",
                wide(wanted.max_temperature_c),
                wide(c.max_temperature_c),
            ),
            (
                "watchdog_ms",
                f64::from(wanted.watchdog_ms),
                f64::from(c.watchdog_ms),
            ),
        ];
        let (field, wanted, device) = fields
            .into_iter()
            .find(|&(_, w, ceiling)| w.is_nan() || w > ceiling || w < 0.0)
            .unwrap_or(("limits", f64::NAN, f64::NAN));
        DaqError::LimitRefused {
            port: self.port_name.clone(),
            field,
            wanted,
            device,
        }
    }

    /// Prepares the device for a session (see the module docs): refuses a
    /// latched fault unless `session.clear_fault`, sends the limits and reads
    /// back what the device took, sets the calibration.
    pub async fn start_session(&mut self, session: &Session) -> Result<Started, DaqError> {
        let latched = self.read_sample().await?.status & FAULT_FLAGS;
        let mut cleared = 0;
        if latched != 0 {
            if !session.clear_fault {
                return Err(DaqError::Faulted {
                    port: self.port_name.clone(),
                    status: latched,
                });
            }
            self.request(&Request::ClearFault).await?;
            cleared = latched;
        }
        let limits = self.apply_limits(session.limits).await?;
        if let Some(c) = session.calibration {
            self.request(&Request::SetCalibration(c)).await?;
        }
        Ok(Started { limits, cleared })
    }

    /// The CRC-32 that `TableBegin` announces for `image`
    /// ([`table_crc`](crate::protocol::table_crc): the CRC of the image
    /// without its own trailing 4-byte CRC, computed from the bytes).
    pub fn announced_crc(&self, image: &[u8]) -> u32 {
        crate::protocol::table_crc(image)
    }

    /// What the device said about itself.
    pub fn info(&self) -> &DeviceInfo {
        self.info.as_ref().expect("connected")
    }

    /// The stream rate, samples per device second, to ask for when
    /// `wanted_hz` would do: at most `share` of what the device's link
    /// carries ([`DeviceInfo::max_stream_wall_hz`]) and at most
    /// [`DEFAULT_STREAM_WALL_HZ`] samples per wall second, at its time scale.
    pub fn stream_hz(&self, wanted_hz: f64, share: f64) -> f64 {
        let info = self.info();
        let wall_hz = (f64::from(info.max_stream_wall_hz) * share).min(DEFAULT_STREAM_WALL_HZ);
        (wall_hz / f64::from(info.time_scale).max(1e-9))
            .min(wanted_hz)
            .min(f64::from(crate::protocol::MAX_STREAM_HZ))
    }

    /// The port.
    pub fn port_name(&self) -> &str {
        &self.port_name
    }

    /// Checks that the device has `capability` (a
    /// [`capability`](crate::protocol::capability) bit) before `operation`
    /// is tried; the error names the capability and what the device has.
    pub fn require(&self, capability: u32, operation: &'static str) -> Result<(), DaqError> {
        let bits = self.info().capabilities;
        if bits & capability == capability {
            return Ok(());
        }
        let missing = crate::protocol::capability::names(capability & !bits)
            .next()
            .unwrap_or("unknown");
        Err(DaqError::Missing {
            port: self.port_name.clone(),
            operation,
            capability: missing,
            has: bits,
        })
    }

    fn unexpected(&self, request: &'static str, reply: &Response) -> DaqError {
        DaqError::Unexpected {
            port: self.port_name.clone(),
            request,
            reply: format!("{reply:?}"),
        }
    }

    fn io(&self, source: std::io::Error) -> DaqError {
        DaqError::Io {
            port: self.port_name.clone(),
            source,
        }
    }

    async fn send(&mut self, seq: u16, req: &Request<'_>) -> Result<(), DaqError> {
        let mut wire = [0u8; MAX_WIRE_FRAME];
        let n = encode(
            &Frame {
                seq,
                body: req.clone(),
            },
            &mut wire,
        )
        .map_err(|e| self.io(std::io::Error::other(e.to_string())))?;
        // A leading delimiter flushes whatever partial frame the device holds.
        let mut bytes = Vec::with_capacity(n + 1);
        bytes.push(0);
        bytes.extend_from_slice(&wire[..n]);
        self.port.write_all(&bytes).await.map_err(|e| self.io(e))?;
        self.traffic.sent += bytes.len() as u64;
        self.port.flush().await.map_err(|e| self.io(e))
    }

    /// Bytes written and read so far.
    pub fn traffic(&self) -> Traffic {
        self.traffic
    }

    /// Reads frames until one with sequence number `seq` arrives or `deadline`
    /// passes; stream samples met on the way are queued. The abort flag is
    /// looked at every 50 ms: when it is set, `Stop` is sent (0 V) and this
    /// returns [`DaqError::Aborted`].
    async fn receive(&mut self, seq: u16, deadline: Instant) -> Result<Option<Response>, DaqError> {
        loop {
            if self.aborting() {
                self.halt().await;
                return Err(DaqError::Aborted {
                    port: self.port_name.clone(),
                });
            }
            let slice = (Instant::now() + Duration::from_millis(50)).min(deadline);
            if let Some(r) = self.receive_raw(seq, slice).await? {
                return Ok(Some(r));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    /// Sends `Stop` (0 V, a hold or run cancelled) and waits up to the
    /// timeout for its reply, ignoring the abort flag.
    async fn halt(&mut self) {
        let seq = self.next_seq();
        if self.send(seq, &Request::Stop).await.is_ok() {
            let _ = self.receive_raw(seq, Instant::now() + self.timeout).await;
        }
    }

    async fn receive_raw(
        &mut self,
        seq: u16,
        deadline: Instant,
    ) -> Result<Option<Response>, DaqError> {
        loop {
            // Decode what is buffered first.
            while let Some(b) = self.input.pop_front() {
                if let Fed::Frame(bytes) = self.acc.feed(b) {
                    if let Ok(frame) = decode::<Response>(bytes) {
                        match frame.body {
                            Response::Stream(s) => self.stream.push_back(Frame {
                                seq: frame.seq,
                                body: s,
                            }),
                            body if frame.seq == seq => return Ok(Some(body)),
                            body if Some(frame.seq) == self.late_seq => {
                                self.late = Some(body);
                            }
                            // Replies to heartbeats and to timed-out requests.
                            _ => {}
                        }
                    }
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let mut buf = [0u8; 1024];
            match tokio::time::timeout(deadline - now, self.port.read(&mut buf)).await {
                Ok(Ok(0)) => {
                    return Err(self.io(std::io::Error::new(
                        std::io::ErrorKind::UnexpectedEof,
                        "device closed the port",
                    )));
                }
                Ok(Ok(n)) => {
                    self.traffic.received += n as u64;
                    self.input.extend(&buf[..n]);
                }
                Ok(Err(e)) => return Err(self.io(e)),
                Err(_) => return Ok(None),
            }
        }
    }

    fn next_seq(&mut self) -> u16 {
        // Sequence 0 is the device's for unsolicited frames.
        self.seq = self.seq.wrapping_add(1).max(1);
        self.seq
    }

    /// Sends `req` and returns its reply; an idempotent request is retried on
    /// timeout. A refusal is an error.
    pub async fn request(&mut self, req: &Request<'_>) -> Result<Response, DaqError> {
        let name = name_of(req);
        let attempts = if req.is_idempotent() {
            self.attempts
        } else {
            1
        };
        let begin = Instant::now();
        for _ in 0..attempts {
            let seq = self.next_seq();
            self.send(seq, req).await?;
            if let Some(reply) = self.receive(seq, Instant::now() + self.timeout).await? {
                if let Response::Error(code) = reply {
                    return Err(DaqError::Refused {
                        port: self.port_name.clone(),
                        request: name,
                        code,
                    });
                }
                return Ok(reply);
            }
        }
        Err(DaqError::Timeout {
            port: self.port_name.clone(),
            request: name,
            waited_ms: begin.elapsed().as_millis() as u64,
            attempts,
        })
    }

    /// Starts streaming at `rate_hz` samples per device second.
    pub async fn start_stream(&mut self, rate_hz: f64) -> Result<(), DaqError> {
        self.stream.clear();
        self.request(&Request::StartStream {
            rate_hz: rate_hz as f32,
        })
        .await
        .map(|_| ())
    }

    /// Stops streaming (samples already received stay queued).
    pub async fn stop_stream(&mut self) -> Result<(), DaqError> {
        self.request(&Request::StopStream).await.map(|_| ())
    }

    /// The next streamed sample (with its stream counter), waiting up to the timeout.
    pub async fn next_sample(&mut self) -> Result<Option<Frame<Sample>>, DaqError> {
        if let Some(s) = self.stream.pop_front() {
            return Ok(Some(s));
        }
        // Sequence 0 is never a request's, so this only collects the stream.
        let deadline = Instant::now() + self.timeout;
        while self.stream.is_empty() && Instant::now() < deadline {
            let _ = self
                .receive(0, deadline.min(Instant::now() + Duration::from_millis(5)))
                .await?;
        }
        Ok(self.stream.pop_front())
    }

    /// Sets the limits.
    pub async fn set_limits(&mut self, limits: Limits) -> Result<(), DaqError> {
        self.request(&Request::SetLimits(limits)).await.map(|_| ())
    }

    fn refused(&self, request: &'static str, code: ErrorCode) -> DaqError {
        DaqError::Refused {
            port: self.port_name.clone(),
            request,
            code,
        }
    }
}

/// The CRC an image holds in its last four bytes (little-endian): the CRC-32
/// of the bytes before them.
pub fn image_crc(image: &[u8]) -> u32 {
    let n = image.len();
    if n < 4 {
        return sma_policy::image::crc32(image);
    }
    u32::from_le_bytes([image[n - 4], image[n - 3], image[n - 2], image[n - 1]])
}

pub use crate::rig::calibration;

/// A current-thread tokio runtime for one connection (its I/O errors name
/// `port`): what blocking front-ends drive a [`Daq`] on.
pub fn runtime(port: &str) -> Result<tokio::runtime::Runtime, DaqError> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|source| DaqError::Io {
            port: port.into(),
            source,
        })
}

/// Serial ports the system knows of.
pub fn list_ports() -> Vec<String> {
    tokio_serial::available_ports()
        .map(|v| v.into_iter().map(|p| p.port_name).collect())
        .unwrap_or_default()
}

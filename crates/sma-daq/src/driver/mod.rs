//! The host driver on tokio-serial.
//!
//! [`Daq`] connects (with retries: a freshly started device, or QEMU's
//! serial port, may drop the first bytes), checks the protocol version, and
//! exchanges requests and replies matched by sequence number, with timeouts
//! and retries of idempotent requests. `sma_session::DaqPlant` puts the
//! learner's plant over it, so `sma learn`, `sma test` and `sma sim` run
//! unchanged on a device.
//!
//! # Typed calls
//!
//! [`Daq::call`] sends an [`Endpoint`](crate::protocol::Endpoint) (one type
//! per request, in [`protocol::endpoint`](crate::protocol::endpoint)) and
//! returns its reply's payload, typed: `daq.call(&endpoint::ReadSample)` is
//! a [`Sample`], `daq.call(&endpoint::TableCommit)` a
//! [`TableInfo`](crate::protocol::TableInfo). The driver checks a reply's
//! kind in one place; [`Daq::request`] is the untyped form.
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
//! - Requests that are safe to repeat ([`Request::is_idempotent`](crate::protocol::Request::is_idempotent)) are sent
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

use tokio_serial::{SerialPortBuilderExt, SerialStream};

mod error;
mod hold;
mod link;
mod session;
mod table;
pub use error::{DaqError, FAULT_FLAGS, capability_text, fault_text};
pub use link::Traffic;
pub use session::{Session, Started};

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
    Accumulator, DeviceInfo, Frame, Limits, PROTOCOL_VERSION, Response, Sample, endpoint,
};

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
        let info = daq.call(&endpoint::Hello).await?;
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
        self.call(&endpoint::ReadSample).await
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

    /// Starts streaming at `rate_hz` samples per device second.
    pub async fn start_stream(&mut self, rate_hz: f64) -> Result<(), DaqError> {
        self.stream.clear();
        self.call(&endpoint::StartStream {
            rate_hz: rate_hz as f32,
        })
        .await
    }

    /// Stops streaming (samples already received stay queued).
    pub async fn stop_stream(&mut self) -> Result<(), DaqError> {
        self.call(&endpoint::StopStream).await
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
        self.call(&endpoint::SetLimits(limits)).await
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

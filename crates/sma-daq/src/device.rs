//! The device side of the protocol, shared by the virtual device and the
//! firmware: request handling, timed holds, streaming, and the safety
//! interlocks. `no_std`, no allocator.
//!
//! # Safety
//!
//! - **Voltage clamp**: every command is limited to `0 … max_voltage_v`
//!   (the [`status::CLAMPED`] flag says it happened).
//! - **Over-temperature cutoff**: a temperature above `max_temperature_c`
//!   sets 0 V and latches [`status::OVER_TEMPERATURE`]; voltage commands are
//!   refused with [`ErrorCode::Faulted`] until `ClearFault`.
//! - **Watchdog**: no frame from the host for `watchdog_ms` of *real* time
//!   ([`Board::wall_us`]) while a voltage, a hold or a stream is active sets
//!   0 V, cancels the hold and the stream, and sets [`status::WATCHDOG`]. It runs on real time so that it protects the wire
//!   the same way whatever the speed of a simulated clock.

use crate::protocol::{
    Calibration, DeviceInfo, ErrorCode, Frame, Limits, PROTOCOL_VERSION, Request, Response, Sample,
    capability, status,
};

/// What the device logic needs from the hardware (or a simulation of it).
pub trait Board {
    /// Thermocouple reading, raw ADC counts.
    fn thermocouple_raw(&mut self) -> i32;
    /// Position transducer reading, raw ADC counts.
    fn position_raw(&mut self) -> i32;
    /// Sets the supply voltage, V (already clamped and checked).
    fn set_voltage(&mut self, voltage_v: f32);
    /// Device time, µs: the clock of the physics and of holds and streams.
    fn now_us(&mut self) -> u64;
    /// Real time, µs, for the watchdog; the same clock as
    /// [`now_us`](Self::now_us) on real hardware.
    fn wall_us(&mut self) -> u64 {
        self.now_us()
    }
    /// Brings the measurements to device time `time_us` (≤ now). Real
    /// hardware lives in real time and ignores it; a simulation steps its
    /// wire there, so streamed samples land exactly on their period.
    fn advance_to(&mut self, _time_us: u64) {}
}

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
}

/// The device: a [`Board`] behind the protocol.
#[derive(Debug)]
pub struct Device<B> {
    /// The board.
    pub board: B,
    info: DeviceInfo,
    calibration: Calibration,
    voltage_v: f32,
    flags: u16,
    last_host_us: u64,
    stream: Option<Stream>,
    hold: Option<Hold>,
}

fn name_bytes(name: &str) -> [u8; 16] {
    let mut out = [0u8; 16];
    for (o, b) in out.iter_mut().zip(name.bytes()) {
        *o = b;
    }
    out
}

impl<B: Board> Device<B> {
    /// A device called `name` with `capabilities` (the protocol and hold and
    /// stream capabilities are always there), whose clock runs `time_scale`
    /// device seconds per real second.
    pub fn new(
        mut board: B,
        name: &str,
        firmware_version: [u8; 3],
        capabilities: u32,
        time_scale: f32,
    ) -> Self {
        board.set_voltage(0.0);
        let last_host_us = board.wall_us();
        Self {
            board,
            info: DeviceInfo {
                protocol_version: PROTOCOL_VERSION,
                name: name_bytes(name),
                firmware_version,
                capabilities: capabilities | capability::HOLD | capability::STREAM,
                limits: Limits::default(),
                time_scale,
            },
            calibration: Calibration::default(),
            voltage_v: 0.0,
            flags: 0,
            last_host_us,
            stream: None,
            hold: None,
        }
    }

    /// The limits in force.
    pub fn limits(&self) -> Limits {
        self.info.limits
    }

    /// Sets the limits (as `SetLimits` would).
    pub fn set_limits(&mut self, limits: Limits) {
        self.info.limits = limits;
    }

    /// Sets the calibration (as `SetCalibration` would).
    pub fn set_calibration(&mut self, calibration: Calibration) {
        self.calibration = calibration;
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
        f
    }

    fn faulted(&self) -> bool {
        self.flags & status::OVER_TEMPERATURE != 0
    }

    fn apply(&mut self, voltage_v: f32) -> Result<(), ErrorCode> {
        if !voltage_v.is_finite() {
            return Err(ErrorCode::BadValue);
        }
        if self.faulted() && voltage_v > 0.0 {
            return Err(ErrorCode::Faulted);
        }
        let max = self.info.limits.max_voltage_v;
        let v = voltage_v.clamp(0.0, max);
        if v != voltage_v {
            self.flags |= status::CLAMPED;
        } else {
            self.flags &= !status::CLAMPED;
        }
        let now = self.board.now_us();
        self.board.advance_to(now);
        self.board.set_voltage(v);
        self.voltage_v = v;
        Ok(())
    }

    fn cut(&mut self, flag: u16) {
        let now = self.board.now_us();
        self.board.advance_to(now);
        self.board.set_voltage(0.0);
        self.voltage_v = 0.0;
        self.flags |= flag;
    }

    /// The current sample.
    pub fn sample(&mut self) -> Sample {
        let time_us = self.board.now_us();
        self.sample_at(time_us)
    }

    fn sample_at(&mut self, time_us: u64) -> Sample {
        self.board.advance_to(time_us);
        let thermocouple_raw = self.board.thermocouple_raw();
        let position_raw = self.board.position_raw();
        let contraction_mm = self.calibration.contraction_mm(position_raw);
        Sample {
            time_us,
            voltage_v: self.voltage_v,
            thermocouple_raw,
            temperature_c: self.calibration.temperature_c(thermocouple_raw),
            position_raw,
            contraction_mm,
            strain: contraction_mm / self.calibration.length_mm,
            status: self.flags(),
        }
    }

    /// Handles one request; returns the immediate reply (a hold replies
    /// later, from [`poll`](Self::poll)).
    pub fn handle(&mut self, frame: &Frame<Request<'_>>) -> Option<Frame<Response>> {
        self.last_host_us = self.board.wall_us();
        let reply = |body| {
            Some(Frame {
                seq: frame.seq,
                body,
            })
        };
        let error = |code| {
            Some(Frame {
                seq: frame.seq,
                body: Response::Error(code),
            })
        };
        match &frame.body {
            Request::Hello => reply(Response::Hello(self.info)),
            Request::SetVoltage { voltage_v } => {
                if self.hold.is_some() {
                    return error(ErrorCode::Busy);
                }
                match self.apply(*voltage_v) {
                    Ok(()) => reply(Response::Sample(self.sample())),
                    Err(e) => error(e),
                }
            }
            Request::Hold {
                voltage_v,
                duration_s,
            } => {
                if self.hold.is_some() {
                    return error(ErrorCode::Busy);
                }
                if !(duration_s.is_finite() && *duration_s >= 0.0 && *duration_s < 1.0e6) {
                    return error(ErrorCode::BadValue);
                }
                if let Err(e) = self.apply(*voltage_v) {
                    return error(e);
                }
                let end_us = self.board.now_us() + libm::round(f64::from(*duration_s) * 1e6) as u64;
                self.hold = Some(Hold {
                    seq: frame.seq,
                    end_us,
                });
                None
            }
            Request::ReadSample => reply(Response::Sample(self.sample())),
            Request::StartStream { rate_hz } => {
                if !(rate_hz.is_finite() && *rate_hz > 0.0 && *rate_hz <= 100_000.0) {
                    return error(ErrorCode::BadValue);
                }
                let period_us = (1e6 / f64::from(*rate_hz)).max(1.0) as u64;
                let next_us = self.board.now_us() + period_us;
                self.stream = Some(Stream {
                    period_us,
                    next_us,
                    seq: 0,
                });
                reply(Response::Ack)
            }
            Request::StopStream => {
                self.stream = None;
                reply(Response::Ack)
            }
            Request::SetLimits(limits) => {
                let ok = limits.max_voltage_v.is_finite()
                    && limits.max_voltage_v >= 0.0
                    && limits.max_temperature_c.is_finite()
                    && limits.watchdog_ms > 0;
                if !ok {
                    return error(ErrorCode::BadValue);
                }
                self.info.limits = *limits;
                if self.voltage_v > limits.max_voltage_v {
                    let v = limits.max_voltage_v;
                    let _ = self.apply(v);
                }
                reply(Response::Ack)
            }
            Request::SetCalibration(c) => {
                if !(c.length_mm.is_finite()
                    && c.length_mm > 0.0
                    && c.thermocouple_c_per_count.is_finite()
                    && c.position_mm_per_count.is_finite())
                {
                    return error(ErrorCode::BadValue);
                }
                self.calibration = *c;
                reply(Response::Ack)
            }
            Request::ClearFault => {
                self.flags &= !(status::OVER_TEMPERATURE | status::WATCHDOG);
                reply(Response::Ack)
            }
            Request::Heartbeat => reply(Response::Ack),
            Request::Stop => {
                self.hold = None;
                let _ = self.apply(0.0);
                reply(Response::Ack)
            }
            Request::TableBegin { .. }
            | Request::TableChunk { .. }
            | Request::TableCommit
            | Request::TableVerify
            | Request::RunToGoal { .. } => {
                // Policy tables live in the firmware (a device with
                // `capability::POLICY_TABLE` answers these itself); here they
                // are refused honestly.
                error(ErrorCode::Unsupported)
            }
        }
    }

    /// Real time since the last frame from the host, µs.
    pub fn host_silence_us(&mut self) -> u64 {
        self.board.wall_us().saturating_sub(self.last_host_us)
    }

    /// Runs the timed parts: safety checks, stream samples and hold
    /// completions, each passed to `emit`. Call it often.
    pub fn poll(&mut self, emit: &mut dyn FnMut(Frame<Response>)) {
        // Watchdog on real time.
        let wall = self.board.wall_us();
        let limit = u64::from(self.info.limits.watchdog_ms) * 1000;
        let active = self.voltage_v > 0.0 || self.hold.is_some() || self.stream.is_some();
        if active
            && wall.saturating_sub(self.last_host_us) > limit
            && self.flags & status::WATCHDOG == 0
        {
            self.stream = None;
            if let Some(h) = self.hold.take() {
                emit(Frame {
                    seq: h.seq,
                    body: Response::Error(ErrorCode::Faulted),
                });
            }
            self.cut(status::WATCHDOG);
        }
        let now = self.board.now_us();
        // Stream samples due up to now, each at its own time.
        while let Some(mut s) = self.stream {
            if s.next_us > now {
                break;
            }
            let t = s.next_us;
            self.check_temperature(t);
            let sample = self.sample_at(t);
            emit(Frame {
                seq: s.seq,
                body: Response::Stream(sample),
            });
            s.seq = s.seq.wrapping_add(1);
            s.next_us += s.period_us;
            if let Some(st) = &mut self.stream {
                *st = s;
            }
        }
        self.check_temperature(now);
        if let Some(h) = self.hold {
            if self.faulted() {
                self.hold = None;
                emit(Frame {
                    seq: h.seq,
                    body: Response::Error(ErrorCode::Faulted),
                });
            } else if now >= h.end_us {
                self.hold = None;
                let sample = self.sample_at(h.end_us);
                emit(Frame {
                    seq: h.seq,
                    body: Response::Sample(sample),
                });
            }
        }
    }

    fn check_temperature(&mut self, t: u64) {
        if self.voltage_v <= 0.0 {
            return;
        }
        self.board.advance_to(t);
        let raw = self.board.thermocouple_raw();
        if self.calibration.temperature_c(raw) > self.info.limits.max_temperature_c {
            self.cut(status::OVER_TEMPERATURE);
        }
    }

    /// Device time of the next timed event (a stream sample or a hold's
    /// end), so a scheduler knows how long it may sleep.
    pub fn next_event_us(&self) -> Option<u64> {
        let s = self.stream.map(|s| s.next_us);
        let h = self.hold.map(|h| h.end_us);
        match (s, h) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}

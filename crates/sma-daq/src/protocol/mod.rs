//! The wire protocol: message types, framing, CRC. `no_std`, no allocator.
//!
//! A frame on the wire is `COBS(postcard(Frame) ‖ CRC-32 LE) 0x00`:
//! the [`Frame`] (sequence number and message) encoded with postcard, the
//! CRC-32 (ISO-HDLC, the zlib one) of those bytes appended little-endian,
//! the whole COBS-encoded so it holds no zero byte, then one `0x00`
//! delimiter. At most [`MAX_FRAME`] bytes before COBS, [`MAX_WIRE_FRAME`]
//! on the wire. See
//! `docs/protocol.md` for the byte layout and an example in hex.

use serde::{Deserialize, Serialize};

/// Protocol version, sent in [`DeviceInfo`]; a host refuses other versions.
///
/// Version 3: a [`Sample`] carries the wire's measured voltage
/// (`voltage_v`, the commanded one where the board does not measure it),
/// the commanded voltage (`commanded_v`) and the measured current
/// (`current_a`, NaN without current sense); [`capability::MEASURES_VOLTAGE`]
/// and [`capability::MEASURES_CURRENT`] say which the board measures.
/// [`DeviceInfo`]'s layout is that of version 2, so a host can read an older
/// device's version and refuse it by number.
///
/// Version 2: `TableBegin.crc32` covers the image without its own trailing
/// CRC, `DeviceInfo` carries the device's hard `ceilings`, trailing bytes
/// after a body are refused.
pub const PROTOCOL_VERSION: u16 = 4;
/// Largest frame before COBS encoding (postcard bytes + 4 CRC bytes): the
/// one frame-size limit. Anything longer is refused on decode.
pub const MAX_FRAME: usize = 192;
/// Largest COBS encoding of a frame (one overhead byte per 254, at least
/// one), without the delimiter: 193 bytes.
pub const MAX_COBS_FRAME: usize = MAX_FRAME + MAX_FRAME / 254 + 1;
/// Largest frame on the wire, the delimiter included: 194 bytes.
pub const MAX_WIRE_FRAME: usize = MAX_COBS_FRAME + 1;
/// Largest policy-table chunk.
pub const MAX_CHUNK: usize = 128;
/// Lowest stream rate a device accepts, samples per device second.
pub const MIN_STREAM_HZ: f32 = 0.01;
/// Highest stream rate a device accepts, samples per device second. A
/// device also refuses a rate whose wall-clock equivalent (`rate_hz ×
/// time_scale`) is above what its link carries
/// ([`DeviceInfo::max_stream_wall_hz`]).
pub const MAX_STREAM_HZ: f32 = 1000.0;

pub mod endpoint;
mod framing;
mod sensed;
mod wide;

pub use endpoint::Endpoint;
pub use framing::{Accumulator, Fed, FrameError, decode, encode, table_crc};
pub use sensed::SensedBy;
pub use wide::wide;

/// A message with its sequence number. A reply carries the sequence number
/// of its request; streamed samples carry their own counter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frame<T> {
    /// Sequence number.
    pub seq: u16,
    /// The message.
    pub body: T,
}

/// Safety limits the device enforces.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Highest voltage the device will apply, V; commands above are clamped.
    pub max_voltage_v: f32,
    /// Temperature above which the device latches 0 V until cleared, °C.
    pub max_temperature_c: f32,
    /// Time without a frame from the host after which the device sets 0 V, ms.
    pub watchdog_ms: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_voltage_v: 2.8,
            max_temperature_c: 120.0,
            watchdog_ms: 1000,
        }
    }
}

impl Limits {
    /// Whether these are limits a device may take under `ceilings`: every
    /// value finite, the voltage in `0 … ceiling`, the temperature at most
    /// the ceiling, the watchdog in `1 … ceiling` ms.
    pub fn fits_under(&self, ceilings: &Limits) -> bool {
        self.max_voltage_v.is_finite()
            && (0.0..=ceilings.max_voltage_v).contains(&self.max_voltage_v)
            && self.max_temperature_c.is_finite()
            && self.max_temperature_c <= ceilings.max_temperature_c
            && (1..=ceilings.watchdog_ms).contains(&self.watchdog_ms)
    }

    /// Whether no value is above the one in `other` (a pure tightening).
    pub fn no_looser_than(&self, other: &Limits) -> bool {
        self.max_voltage_v <= other.max_voltage_v
            && self.max_temperature_c <= other.max_temperature_c
            && self.watchdog_ms <= other.watchdog_ms
    }

    /// Each value the lower of the two.
    pub fn min(&self, other: &Limits) -> Limits {
        Limits {
            max_voltage_v: self.max_voltage_v.min(other.max_voltage_v),
            max_temperature_c: self.max_temperature_c.min(other.max_temperature_c),
            watchdog_ms: self.watchdog_ms.min(other.watchdog_ms),
        }
    }
}

/// Calibration of the two sensors: raw ADC counts to physical units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Thermocouple: °C per count.
    pub thermocouple_c_per_count: f32,
    /// Thermocouple: °C at 0 counts.
    pub thermocouple_offset_c: f32,
    /// Position transducer: mm per count.
    pub position_mm_per_count: f32,
    /// Position transducer: counts at the un-actuated (martensitic) length.
    pub position_zero_counts: i32,
    /// Martensitic wire length `L`, mm (strain = ΔL / L, Eq. 7).
    pub length_mm: f32,
}

impl Default for Calibration {
    fn default() -> Self {
        Self {
            thermocouple_c_per_count: 0.01,
            thermocouple_offset_c: 0.0,
            position_mm_per_count: 0.0001,
            position_zero_counts: 0,
            length_mm: 130.0,
        }
    }
}

impl Calibration {
    /// Whether a device may take this calibration: every value finite, both
    /// gains and the length above zero (a zero or negative thermocouple gain
    /// would hide a hot wire from the over-temperature check).
    pub fn is_valid(&self) -> bool {
        self.thermocouple_c_per_count.is_finite()
            && self.thermocouple_c_per_count > 0.0
            && self.thermocouple_offset_c.is_finite()
            && self.position_mm_per_count.is_finite()
            && self.position_mm_per_count > 0.0
            && self.length_mm.is_finite()
            && self.length_mm > 0.0
    }

    /// Temperature of a thermocouple reading, °C.
    pub fn temperature_c(&self, raw: i32) -> f32 {
        self.thermocouple_offset_c + self.thermocouple_c_per_count * raw as f32
    }

    /// Contraction ΔL of a position reading, mm.
    pub fn contraction_mm(&self, raw: i32) -> f32 {
        self.position_mm_per_count * (raw - self.position_zero_counts) as f32
    }

    /// Thermocouple counts of a temperature (the inverse, for simulated boards).
    pub fn thermocouple_counts(&self, temperature_c: f64) -> i32 {
        libm::round(
            (temperature_c - f64::from(self.thermocouple_offset_c))
                / f64::from(self.thermocouple_c_per_count),
        ) as i32
    }

    /// Position counts of a contraction (the inverse, for simulated boards).
    pub fn position_counts(&self, contraction_mm: f64) -> i32 {
        self.position_zero_counts
            + libm::round(contraction_mm / f64::from(self.position_mm_per_count)) as i32
    }
}

/// Status flags of a [`Sample`].
pub mod status {
    /// The watchdog tripped: no frame from the host in time; 0 V applied.
    pub const WATCHDOG: u16 = 1 << 0;
    /// The over-temperature cutoff latched 0 V (until `ClearFault`).
    pub const OVER_TEMPERATURE: u16 = 1 << 1;
    /// The last voltage command was above the limit and was clamped.
    pub const CLAMPED: u16 = 1 << 2;
    /// Samples are being streamed.
    pub const STREAMING: u16 = 1 << 3;
    /// A hold is in progress.
    pub const HOLDING: u16 = 1 << 4;
    /// A standalone run (`RunToGoal`) is in progress.
    pub const RUNNING: u16 = 1 << 5;
    /// The sample's `strain` is a sensed run's estimate from the wire's
    /// resistance (`RunToGoalSensed`), not the position sensor's: the
    /// position channel is not read during such a run (`position_raw` 0,
    /// `contraction_mm` NaN).
    pub const SENSED: u16 = 1 << 6;
    /// Any latched fault: voltage commands are refused until `ClearFault`.
    pub const FAULTS: u16 = WATCHDOG | OVER_TEMPERATURE;
}

/// One measurement of the rig.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Device time, µs.
    pub time_us: u64,
    /// Voltage across the wire, V: as measured where the board measures it
    /// ([`capability::MEASURES_VOLTAGE`]), else the commanded one
    /// (`commanded_v`).
    pub voltage_v: f32,
    /// Voltage commanded (after the clamp), V. Below a measured `voltage_v`
    /// when the supply sags.
    pub commanded_v: f32,
    /// Current through the wire as measured, A; NaN where the board has no
    /// current sense ([`capability::MEASURES_CURRENT`] unset).
    pub current_a: f32,
    /// Thermocouple, raw counts.
    pub thermocouple_raw: i32,
    /// Thermocouple, calibrated, °C.
    pub temperature_c: f32,
    /// Position transducer, raw counts.
    pub position_raw: i32,
    /// Contraction ΔL, calibrated, mm.
    pub contraction_mm: f32,
    /// Strain ΔL / L, fraction.
    pub strain: f32,
    /// [`status`] flags.
    pub status: u16,
}

impl Sample {
    /// Whether the sample carries a measured current.
    pub fn has_current(&self) -> bool {
        self.current_a.is_finite()
    }

    /// The wire's resistance `voltage_v / current_a`, Ω; NaN without a
    /// measured current or below
    /// [`MIN_RESISTANCE_CURRENT_A`](sma_model::physics::MIN_RESISTANCE_CURRENT_A)
    /// (see [`measured_resistance_ohm`](sma_model::physics::measured_resistance_ohm)).
    pub fn resistance_ohm(&self) -> f32 {
        sma_model::physics::measured_resistance_ohm(
            f64::from(self.voltage_v),
            f64::from(self.current_a),
        )
        .map_or(f32::NAN, |r| r as f32)
    }

    /// What a resistance-to-strain map reads of the sample: the voltage
    /// across the wire (the commanded one where the measured is not a
    /// number), the current, the thermocouple, `heating` (the direction of
    /// the last change of the voltage held,
    /// [`Direction`](sma_model::sensing::Direction)) and whether a heating
    /// voltage is applied. The host's sessions and a device's sensed run
    /// read a sample through this one function.
    pub fn reading(&self, heating: bool) -> sma_model::sensing::Reading {
        let across = if self.voltage_v.is_finite() {
            self.voltage_v
        } else {
            self.commanded_v
        };
        sma_model::sensing::Reading {
            voltage_v: f64::from(across),
            current_a: f64::from(self.current_a),
            temperature_c: f64::from(self.temperature_c),
            heating,
            driven: self.commanded_v > 0.0,
        }
    }

    /// The electrical power `voltage_v × current_a`, W; NaN without a
    /// measured current.
    pub fn power_w(&self) -> f32 {
        self.voltage_v * self.current_a
    }
}

/// What a device tells about itself.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DeviceInfo {
    /// [`PROTOCOL_VERSION`] of the device.
    pub protocol_version: u16,
    /// Device name, NUL-padded ASCII.
    pub name: [u8; 16],
    /// Firmware version, `major.minor.patch`.
    pub firmware_version: [u8; 3],
    /// [`capability`] flags.
    pub capabilities: u32,
    /// The limits in force.
    pub limits: Limits,
    /// The board's hard ceilings: `SetLimits` may lower the limits, never
    /// raise one above these.
    pub ceilings: Limits,
    /// Most stream samples per wall-clock second the link carries.
    pub max_stream_wall_hz: f32,
    /// Device seconds per wall-clock second (1 on real hardware).
    pub time_scale: f32,
}

impl DeviceInfo {
    /// The name as text.
    pub fn name(&self) -> &str {
        let end = self
            .name
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(self.name.len());
        core::str::from_utf8(&self.name[..end]).unwrap_or("?")
    }
}

/// Capability flags of [`DeviceInfo`].
pub mod capability {
    /// Timed holds (`Hold`).
    pub const HOLD: u32 = 1 << 0;
    /// Sample streaming.
    pub const STREAM: u32 = 1 << 1;
    /// Policy tables in flash and standalone runs.
    pub const POLICY_TABLE: u32 = 1 << 2;
    /// A simulated wire rather than a real one.
    pub const SIMULATED: u32 = 1 << 3;
    /// The board measures the voltage across the wire: [`Sample`]'s
    /// `voltage_v` is measured, not the commanded `commanded_v`.
    ///
    /// [`Sample`]: super::Sample
    pub const MEASURES_VOLTAGE: u32 = 1 << 4;
    /// The board measures the current through the wire: [`Sample`]'s
    /// `current_a` is a number (NaN otherwise).
    ///
    /// [`Sample`]: super::Sample
    pub const MEASURES_CURRENT: u32 = 1 << 5;
    /// Fast moves in one request (`Move`): a forcing then a hold, switched
    /// on the device's clock.
    pub const MOVES: u32 = 1 << 6;

    /// The name of each flag, lowest bit first.
    pub const NAMES: [(u32, &str); 7] = [
        (HOLD, "hold"),
        (STREAM, "stream"),
        (POLICY_TABLE, "policy-table"),
        (SIMULATED, "simulated"),
        (MEASURES_VOLTAGE, "measures-voltage"),
        (MEASURES_CURRENT, "measures-current"),
        (MOVES, "moves"),
    ];

    /// The names of the flags set in `bits`, lowest bit first (bits this
    /// version does not know are left out).
    pub fn names(bits: u32) -> impl Iterator<Item = &'static str> {
        NAMES
            .iter()
            .filter(move |(bit, _)| bits & bit != 0)
            .map(|(_, name)| *name)
    }
}

/// Host → device.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Request<'a> {
    /// Handshake: answered with [`Response::Hello`].
    Hello,
    /// Apply a voltage until told otherwise: answered with a sample.
    SetVoltage {
        /// Volts.
        voltage_v: f32,
    },
    /// Apply a voltage for a duration of device time, then answer with the
    /// sample at its end.
    Hold {
        /// Volts.
        voltage_v: f32,
        /// Device seconds.
        duration_s: f32,
    },
    /// Answered with the current sample.
    ReadSample,
    /// Stream samples at a rate of device time; answered with [`Response::Ack`].
    StartStream {
        /// Samples per device second.
        rate_hz: f32,
    },
    /// Stop streaming.
    StopStream,
    /// Set the safety limits.
    SetLimits(Limits),
    /// Set the sensor calibration.
    SetCalibration(Calibration),
    /// Clear a latched over-temperature or watchdog fault.
    ClearFault,
    /// Keeps the watchdog fed; answered with [`Response::Ack`].
    Heartbeat,
    /// Start a policy-table transfer.
    TableBegin {
        /// Table bytes to come.
        length: u32,
        /// CRC-32 (ISO-HDLC) of the table without its own last four bytes
        /// (so, for an intact image, the CRC those bytes hold).
        crc32: u32,
    },
    /// Part of a policy table.
    TableChunk {
        /// Offset of `data` in the table.
        offset: u32,
        /// At most [`MAX_CHUNK`] bytes.
        #[serde(borrow)]
        data: &'a [u8],
    },
    /// Verify the transferred table and make it active.
    TableCommit,
    /// Report the active table.
    TableVerify,
    /// Reach a goal by the device's own table lookup; answered when the
    /// run ends with [`Response::Run`] (samples stream meanwhile if a stream
    /// was started).
    RunToGoal {
        /// Goal strain, fraction.
        goal_strain: f32,
        /// Tolerance, fraction.
        tolerance: f32,
        /// Most actions before giving up.
        max_actions: u16,
    },
    /// Stop a standalone run, 0 V.
    Stop,
    /// A fast move: `drive_v` for `drive_s`, then `hold_v` for `hold_s`, the
    /// switch made on the device's own clock (a host's round trip between
    /// two `Hold`s would keep the forcing on for its latency); answered
    /// like [`Hold`](Request::Hold), with the sample at the end. Both
    /// voltages are checked and limited as a `Hold`'s.
    Move {
        /// Forcing voltage, V.
        drive_v: f32,
        /// Forcing time, device seconds.
        drive_s: f32,
        /// The voltage held after it, V.
        hold_v: f32,
        /// Device seconds it is held.
        hold_s: f32,
    },
    /// Reach a goal by the device's own table lookup, as
    /// [`RunToGoal`](Request::RunToGoal), closing the loop on the strain
    /// the active table's sensing map estimates from the wire's own
    /// resistance (and thermocouple, for
    /// [`SensedBy::ResistanceTemperature`]) instead of the position
    /// sensor's, which is not read during the run. Answered with
    /// [`Response::Run`]; its sample, and those streamed meanwhile, carry
    /// the estimate as `strain` and [`status::SENSED`].
    RunToGoalSensed {
        /// Goal strain, fraction.
        goal_strain: f32,
        /// Tolerance, fraction (the device aims inside it by the map's
        /// guard).
        tolerance: f32,
        /// Most actions before giving up.
        max_actions: u16,
        /// What the estimate reads.
        sensor: SensedBy,
    },
}

impl Request<'_> {
    /// The request's name, as in `docs/protocol.md` (and its
    /// [`Endpoint::NAME`]).
    pub fn name(&self) -> &'static str {
        match self {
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
            Request::RunToGoalSensed { .. } => "RunToGoalSensed",
        }
    }

    /// Whether sending it twice does no harm, so a lost reply may be retried.
    /// (A `TableChunk` sent again is acknowledged without a second write.)
    pub fn is_idempotent(&self) -> bool {
        !matches!(
            self,
            Request::Hold { .. }
                | Request::Move { .. }
                | Request::TableBegin { .. }
                | Request::TableCommit
                | Request::RunToGoal { .. }
                | Request::RunToGoalSensed { .. }
        )
    }
}

/// Typed error codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum ErrorCode {
    /// The frame could not be decoded.
    BadFrame,
    /// A value was out of range (a negative duration, NaN, …).
    BadValue,
    /// The device does not implement this request.
    Unsupported,
    /// A fault is latched (over-temperature or watchdog); clear it first.
    Faulted,
    /// The device is busy (a hold, a run or a table transfer in progress).
    Busy,
    /// No valid policy table is active.
    NoTable,
    /// The transferred table failed verification (length, CRC or format);
    /// the old table stays active.
    BadTable,
    /// A table chunk out of order, or a chunk or commit without a transfer.
    Sequence,
    /// The flash refused an erase or a write.
    Storage,
    /// A sensed run asked for a sensor whose map the active table does not
    /// carry (no sensing block, or one read from the other input).
    NoSensingMap,
    /// A sensed run on a board that does not measure the wire's current.
    NoCurrentSense,
    /// A sensed run on the thermocouple (`ResistanceTemperature`) on a
    /// board without one.
    NoThermocouple,
}

/// Device → host.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Response {
    /// Handshake reply.
    Hello(DeviceInfo),
    /// A sample, in reply to a request (its sequence number).
    Sample(Sample),
    /// A streamed sample; its sequence number is the stream's own counter.
    Stream(Sample),
    /// Done.
    Ack,
    /// Refused.
    Error(ErrorCode),
    /// The active policy table (reply to `TableVerify` and `TableCommit`).
    Table(TableInfo),
    /// The end of a standalone run (reply to `RunToGoal`).
    Run(RunReport),
}

/// A policy table in the device's flash.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TableInfo {
    /// Slot it is in: 0 (A) or 1 (B).
    pub slot: u8,
    /// Generation: 0 for a table programmed by a probe, then one more per
    /// transfer.
    pub generation: u32,
    /// Image length, bytes.
    pub length: u32,
    /// CRC-32 of the image (its last four bytes).
    pub crc32: u32,
    /// Node counts: strain, second, goal, action.
    pub counts: [u16; 4],
    /// Tolerance it was learned for, fraction.
    pub tolerance: f32,
    /// Duration of one action, s.
    pub hold_s: f32,
}

/// How a standalone run ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// Whether the measured strain ended within tolerance of the goal.
    pub reached: bool,
    /// Actions taken.
    pub actions: u16,
    /// The last sample.
    pub sample: Sample,
    /// Device time the run started (the device took the request), µs: the
    /// start of its settling time (version 4).
    pub started_us: u64,
}

#[cfg(test)]
mod tests;

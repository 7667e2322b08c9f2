//! Every check of the suite: its name, the promise it checks and the
//! section of `docs/protocol.md` that makes it, in the order they run.

/// A check of the suite.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Def {
    /// Short name, as printed.
    pub name: &'static str,
    /// The section of `docs/protocol.md` that makes the promise.
    pub section: &'static str,
    /// Whether it may drive current (runs only with `--allow-power`).
    pub power: bool,
    /// The promise.
    pub promise: &'static str,
}

/// `hello`.
pub const HELLO: Def = Def {
    name: "hello",
    section: "Messages",
    power: false,
    promise: "Hello is answered with Hello(DeviceInfo) under the request's sequence number",
};
/// `protocol-version`.
pub const PROTOCOL: Def = Def {
    name: "protocol-version",
    section: "Messages",
    power: false,
    promise: "DeviceInfo.protocol_version is 4, and the limits in force are at or below the ceilings",
};
/// `bad-crc`.
pub const BAD_CRC: Def = Def {
    name: "bad-crc",
    section: "Framing",
    power: false,
    promise: "a frame whose CRC does not match is answered with Error(BadFrame), sequence 0",
};
/// `bad-cobs`.
pub const BAD_COBS: Def = Def {
    name: "bad-cobs",
    section: "Framing",
    power: false,
    promise: "a frame that is not valid COBS is answered with Error(BadFrame), sequence 0",
};
/// `short-frame`.
pub const SHORT_FRAME: Def = Def {
    name: "short-frame",
    section: "Framing",
    power: false,
    promise: "a frame shorter than its CRC is answered with Error(BadFrame), sequence 0",
};
/// `trailing-bytes`.
pub const TRAILING_BYTES: Def = Def {
    name: "trailing-bytes",
    section: "Framing",
    power: false,
    promise: "a frame with bytes left after its message is answered with Error(BadFrame), sequence 0",
};
/// `unknown-request`.
pub const UNKNOWN_REQUEST: Def = Def {
    name: "unknown-request",
    section: "Framing",
    power: false,
    promise: "an unknown request variant is answered with Error(BadFrame), sequence 0",
};
/// `oversized`.
pub const OVERSIZED: Def = Def {
    name: "oversized",
    section: "Framing",
    power: false,
    promise: "a frame over 194 bytes is dropped and answered with Error(BadFrame), sequence 0",
};
/// `empty-frames`.
pub const EMPTY_FRAMES: Def = Def {
    name: "empty-frames",
    section: "Framing",
    power: false,
    promise: "two delimiters in a row are an empty frame and are ignored: the next request's reply comes first",
};
/// `garbage-between-frames`.
pub const GARBAGE: Def = Def {
    name: "garbage-between-frames",
    section: "Framing",
    power: false,
    promise: "garbage before a delimiter costs only itself: the frame after it is answered",
};
/// `split-frame`.
pub const SPLIT_FRAME: Def = Def {
    name: "split-frame",
    section: "Framing",
    power: false,
    promise: "a frame written in pieces, with pauses between them, is answered once it is whole",
};
/// `read-sample`.
pub const READ_SAMPLE: Def = Def {
    name: "read-sample",
    section: "Messages",
    power: false,
    promise: "ReadSample is answered with a Sample under its sequence number; device time does not go back",
};
/// `heartbeat`.
pub const HEARTBEAT: Def = Def {
    name: "heartbeat",
    section: "Messages",
    power: false,
    promise: "Heartbeat is answered with Ack",
};
/// `set-voltage-zero`.
pub const SET_VOLTAGE_ZERO: Def = Def {
    name: "set-voltage-zero",
    section: "Messages",
    power: false,
    promise: "SetVoltage 0 is answered with the Sample after the change: commanded_v 0, not CLAMPED",
};
/// `set-voltage-not-finite`.
pub const SET_VOLTAGE_NOT_FINITE: Def = Def {
    name: "set-voltage-not-finite",
    section: "Safety on the device",
    power: false,
    promise: "a non-finite voltage is BadValue",
};
/// `set-voltage-clamped`.
pub const SET_VOLTAGE_CLAMPED: Def = Def {
    name: "set-voltage-clamped",
    section: "Safety on the device",
    power: true,
    promise: "a voltage above max_voltage_v is clamped to it, one below 0 to 0 V, with CLAMPED set; the next voltage in range clears it",
};
/// `calibration-invalid`.
pub const CALIBRATION_INVALID: Def = Def {
    name: "calibration-invalid",
    section: "Calibration",
    power: false,
    promise: "SetCalibration is BadValue unless every value is finite and both gains and the length are above zero",
};
/// `move-bad-value`.
pub const MOVE_BAD_VALUE: Def = Def {
    name: "move-bad-value",
    section: "Timing: holds, streams and `time_scale`",
    power: false,
    promise: "a Move with a duration outside 0 … 10⁶ s or a non-finite voltage is BadValue",
};
/// `clear-fault`.
pub const CLEAR_FAULT: Def = Def {
    name: "clear-fault",
    section: "Messages",
    power: false,
    promise: "ClearFault is answered with Ack and leaves no fault latched",
};
/// `limits-above-ceilings`.
pub const LIMITS_ABOVE_CEILINGS: Def = Def {
    name: "limits-above-ceilings",
    section: "Limits, ceilings and defaults",
    power: false,
    promise: "SetLimits with any value above its ceiling (voltage, temperature, watchdog) is BadValue and changes nothing",
};
/// `limits-out-of-range`.
pub const LIMITS_OUT_OF_RANGE: Def = Def {
    name: "limits-out-of-range",
    section: "Limits, ceilings and defaults",
    power: false,
    promise: "SetLimits with a value not finite, a negative max_voltage_v or a watchdog_ms of 0 is BadValue and changes nothing",
};
/// `limits-at-ceilings`.
pub const LIMITS_AT_CEILINGS: Def = Def {
    name: "limits-at-ceilings",
    section: "Limits, ceilings and defaults",
    power: false,
    promise: "SetLimits at the ceilings is taken, and Hello then reports them (limits survive a Hello)",
};
/// `stream-rate-range`.
pub const STREAM_RATE_RANGE: Def = Def {
    name: "stream-rate-range",
    section: "Timing: holds, streams and `time_scale`",
    power: false,
    promise: "StartStream outside 0.01 … 1000 Hz, not finite, or above max_stream_wall_hz / time_scale is BadValue",
};
/// `stream-samples`.
pub const STREAM_SAMPLES: Def = Def {
    name: "stream-samples",
    section: "Timing: holds, streams and `time_scale`",
    power: false,
    promise: "StartStream is acknowledged, then samples every 1 / rate_hz device seconds, counted from 0 one period after the request, every counter matching its sample's time (a gap only for samples skipped or dropped), STREAMING set",
};
/// `stream-restart`.
pub const STREAM_RESTART: Def = Def {
    name: "stream-restart",
    section: "Timing: holds, streams and `time_scale`",
    power: false,
    promise: "a new StartStream replaces the stream and restarts its counter at 0 one period after it (the old stream does not go on)",
};
/// `stream-stop`.
pub const STREAM_STOP: Def = Def {
    name: "stream-stop",
    section: "Messages",
    power: false,
    promise: "StopStream is answered with Ack and no stream sample follows it; STREAMING is clear",
};
/// `hold-bad-value`.
pub const HOLD_BAD_VALUE: Def = Def {
    name: "hold-bad-value",
    section: "Timing: holds, streams and `time_scale`",
    power: false,
    promise: "a Hold whose duration is not finite, negative or 10⁶ s or more, or whose voltage is not finite, is BadValue",
};
/// `hold-busy`.
pub const HOLD_BUSY: Def = Def {
    name: "hold-busy",
    section: "Timing: holds, streams and `time_scale`",
    power: false,
    promise: "while a hold runs: HOLDING is set, SetVoltage, Hold, TableBegin and loosened limits are Busy, ReadSample, Heartbeat and tightened limits are fine",
};
/// `stop-ends-hold`.
pub const STOP_ENDS_HOLD: Def = Def {
    name: "stop-ends-hold",
    section: "Timing: holds, streams and `time_scale`",
    power: false,
    promise: "Stop ends a hold at 0 V with Ack; HOLDING is clear after it",
};
/// `hold-end`.
pub const HOLD_END: Def = Def {
    name: "hold-end",
    section: "Timing: holds, streams and `time_scale`",
    power: false,
    promise: "a Hold is answered with the sample at its end: time_us = start + duration_s, HOLDING clear",
};
/// `table-verify`.
pub const TABLE_VERIFY: Def = Def {
    name: "table-verify",
    section: "Policy tables and standalone runs",
    power: false,
    promise: "TableVerify is answered with Table(TableInfo) or NoTable on a device with POLICY_TABLE, Unsupported without it",
};
/// `table-begin-range`.
pub const TABLE_BEGIN_RANGE: Def = Def {
    name: "table-begin-range",
    section: "Policy tables and standalone runs",
    power: false,
    promise: "TableBegin with a length below the image header or above a slot is BadValue",
};
/// `table-no-transfer`.
pub const TABLE_NO_TRANSFER: Def = Def {
    name: "table-no-transfer",
    section: "Policy tables and standalone runs",
    power: false,
    promise: "a TableChunk or TableCommit with no transfer is Sequence",
};
/// `table-transfer`.
pub const TABLE_TRANSFER: Def = Def {
    name: "table-transfer",
    section: "Policy tables and standalone runs",
    power: false,
    promise: "TableBegin, 128-byte chunks in order and TableCommit make the image active: Table(TableInfo) with its length, CRC and a newer generation, and TableVerify says the same",
};
/// `table-chunk-rules`.
pub const TABLE_CHUNK_RULES: Def = Def {
    name: "table-chunk-rules",
    section: "Policy tables and standalone runs",
    power: false,
    promise: "a chunk sent again is acknowledged; one out of order or overlapping is Sequence; an empty one, one past the length or one over 128 bytes is BadValue",
};
/// `table-bad-crc`.
pub const TABLE_BAD_CRC: Def = Def {
    name: "table-bad-crc",
    section: "Policy tables and standalone runs",
    power: false,
    promise: "a commit whose bytes do not match the CRC TableBegin announced is BadTable, and the old table stays active",
};
/// `table-cut`.
pub const TABLE_CUT: Def = Def {
    name: "table-cut",
    section: "Policy tables and standalone runs",
    power: false,
    promise: "a transfer cut half way (a new host's Hello) is abandoned: its further chunks and its commit are Sequence and the old table stays active",
};
/// `watchdog-fed`.
pub const WATCHDOG_FED: Def = Def {
    name: "watchdog-fed",
    section: "Safety on the device",
    power: false,
    promise: "frames from the host at least every watchdog_ms keep the watchdog from tripping",
};
/// `watchdog-trip`.
pub const WATCHDOG_TRIP: Def = Def {
    name: "watchdog-trip",
    section: "Safety on the device",
    power: false,
    promise: "no frame for watchdog_ms of real time while a stream (and, with --allow-power, a voltage) is active sets 0 V, stops the stream and latches WATCHDOG",
};
/// `watchdog-latch`.
pub const WATCHDOG_LATCH: Def = Def {
    name: "watchdog-latch",
    section: "Safety on the device",
    power: false,
    promise: "after a watchdog trip the fault stays latched (a voltage above 0 V is Faulted, with --allow-power; 0 V is taken) until ClearFault clears it",
};
/// `over-temperature-trip`.
pub const OVER_TEMPERATURE_TRIP: Def = Def {
    name: "over-temperature-trip",
    section: "Safety on the device",
    power: true,
    promise: "a wire reading above max_temperature_c gets no current: the voltage is Faulted, 0 V applied, OVER_TEMPERATURE latched",
};
/// `over-temperature-latch`.
pub const OVER_TEMPERATURE_LATCH: Def = Def {
    name: "over-temperature-latch",
    section: "Safety on the device",
    power: true,
    promise: "OVER_TEMPERATURE stays latched when the wire is within the limits again: voltages above 0 V are Faulted, 0 V holds are taken, until ClearFault",
};
/// `run-bad-value`.
pub const RUN_BAD_VALUE: Def = Def {
    name: "run-bad-value",
    section: "Policy tables and standalone runs",
    power: true,
    promise: "RunToGoal with a goal not finite or a tolerance not above 0 is BadValue",
};
/// `standalone-plain`.
pub const STANDALONE_PLAIN: Def = Def {
    name: "standalone-plain",
    section: "Policy tables and standalone runs",
    power: true,
    promise: "a run of docs/standalone.md's plain-v2 table from rest applies the vector plain-run's first voltage for the table's action period",
};
/// `standalone-fast`.
pub const STANDALONE_FAST: Def = Def {
    name: "standalone-fast",
    section: "Policy tables and standalone runs",
    power: true,
    promise: "a run of docs/standalone.md's fast-v2 table from rest forces and holds as the vector fast-run's first move: its hold voltage, at the vector's time",
};

/// Every check, in the order they run.
pub const ALL: &[Def] = &[
    HELLO,
    PROTOCOL,
    BAD_CRC,
    BAD_COBS,
    SHORT_FRAME,
    TRAILING_BYTES,
    UNKNOWN_REQUEST,
    OVERSIZED,
    EMPTY_FRAMES,
    GARBAGE,
    SPLIT_FRAME,
    READ_SAMPLE,
    HEARTBEAT,
    SET_VOLTAGE_ZERO,
    SET_VOLTAGE_NOT_FINITE,
    CLEAR_FAULT,
    SET_VOLTAGE_CLAMPED,
    CALIBRATION_INVALID,
    MOVE_BAD_VALUE,
    LIMITS_ABOVE_CEILINGS,
    LIMITS_OUT_OF_RANGE,
    LIMITS_AT_CEILINGS,
    STREAM_RATE_RANGE,
    STREAM_SAMPLES,
    STREAM_RESTART,
    STREAM_STOP,
    HOLD_BAD_VALUE,
    HOLD_BUSY,
    STOP_ENDS_HOLD,
    HOLD_END,
    TABLE_VERIFY,
    TABLE_BEGIN_RANGE,
    TABLE_NO_TRANSFER,
    TABLE_TRANSFER,
    TABLE_CHUNK_RULES,
    TABLE_BAD_CRC,
    TABLE_CUT,
    WATCHDOG_FED,
    WATCHDOG_TRIP,
    WATCHDOG_LATCH,
    OVER_TEMPERATURE_TRIP,
    OVER_TEMPERATURE_LATCH,
    RUN_BAD_VALUE,
    STANDALONE_PLAIN,
    STANDALONE_FAST,
];

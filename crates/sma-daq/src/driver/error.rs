//! What can go wrong talking to a device.

use crate::protocol::{ErrorCode, PROTOCOL_VERSION, status};

/// What can go wrong talking to a device; every variant names the port.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DaqError {
    /// The port could not be opened.
    #[error("{port}: cannot open: {source}")]
    Open {
        /// The port.
        port: String,
        /// The cause.
        source: tokio_serial::Error,
    },
    /// Reading or writing failed (the device went away).
    #[error("{port}: {source}")]
    Io {
        /// The port.
        port: String,
        /// The cause.
        source: std::io::Error,
    },
    /// No reply in time.
    #[error(
        "{port}: no reply to {request} within {waited_ms} ms (after {attempts} attempts); is the device running?"
    )]
    Timeout {
        /// The port.
        port: String,
        /// The request.
        request: &'static str,
        /// How long, ms.
        waited_ms: u64,
        /// How many times it was sent.
        attempts: u32,
    },
    /// The device refused the request.
    #[error("{port}: device refused {request}: {code:?}")]
    Refused {
        /// The port.
        port: String,
        /// The request.
        request: &'static str,
        /// Its error code.
        code: ErrorCode,
    },
    /// The device speaks another protocol version (a version-2 device's
    /// samples carry no current and no commanded voltage: this host refuses
    /// it rather than guess).
    #[error(
        "{port}: device {name:?} speaks protocol version {found}, this host speaks {PROTOCOL_VERSION}{hint}",
        hint = version_hint(*found)
    )]
    Version {
        /// The port.
        port: String,
        /// The device's name.
        name: String,
        /// Its version.
        found: u16,
    },
    /// The host stopped a table transfer (the device keeps its old table).
    #[error(
        "{port}: table transfer stopped after {sent} of {total} bytes; the old table stays active"
    )]
    Stopped {
        /// The port.
        port: String,
        /// Bytes sent.
        sent: usize,
        /// Bytes in the image.
        total: usize,
    },
    /// The host cancelled a standalone run (the device was told to stop: 0 V).
    #[error("{port}: run cancelled by the host; 0 V applied")]
    Cancelled {
        /// The port.
        port: String,
    },
    /// The session was stopped (Ctrl-C) between two actions; 0 V applied.
    #[error("{port}: stopped by the user; 0 V applied")]
    Interrupted {
        /// The port.
        port: String,
    },
    /// The session was stopped at once (a second Ctrl-C), cutting short
    /// what was in progress; `Stop` was sent (0 V).
    #[error("{port}: stopped at once by the user; 0 V applied")]
    Aborted {
        /// The port.
        port: String,
    },
    /// The device reports no position (its samples' strain is NaN: a board
    /// without a position transducer), and the session closes its loop on
    /// the measured strain.
    #[error(
        "{port}: the device reports no position (its sample at {time_s} s has no strain): this session needs a position sensor"
    )]
    NoPosition {
        /// The port.
        port: String,
        /// Device time of the sample, s.
        time_s: f64,
    },
    /// The device lacks a measurement that `--sensor` closes the loop on
    /// (its current, its thermocouple), or a sample lacks it mid-session.
    #[error("{port}: {what}: `--sensor {sensor}` needs it")]
    NoSense {
        /// The port.
        port: String,
        /// The sensor asked for.
        sensor: &'static str,
        /// What is missing, and where it was found missing.
        what: String,
    },
    /// The device has a latched fault; voltage commands are refused until
    /// it is cleared with `ClearFault`.
    #[error("{port}: the device has a latched fault: {}", fault_text(*.status))]
    Faulted {
        /// The port.
        port: String,
        /// The status flags of the device's sample.
        status: u16,
    },
    /// The device refused a limit (above its hard ceiling, or not a value it
    /// takes).
    #[error(
        "{port}: the device refused {field} = {wanted}: its hard ceiling is {device} (a device's limits can be lowered, never raised above its ceiling)"
    )]
    LimitRefused {
        /// The port.
        port: String,
        /// The field of `Limits`: `max_voltage_v`, `max_temperature_c` or `watchdog_ms`.
        field: &'static str,
        /// The value asked for.
        wanted: f64,
        /// The device's hard ceiling for it.
        device: f64,
    },
    /// The commit reply was lost and the active table is not the new one.
    #[error("{port}: no reply to TableCommit, and the device's active table is not the new one")]
    CommitLost {
        /// The port.
        port: String,
    },
    /// The device does not have a capability the operation needs (its
    /// `DeviceInfo.capabilities` lack the bit); nothing was sent.
    #[error(
        "{port}: the device cannot {operation}: it lacks the {capability} capability (it has: {})",
        capability_text(*.has)
    )]
    Missing {
        /// The port.
        port: String,
        /// What needed it ("flash a policy table", "run to a goal").
        operation: &'static str,
        /// The capability's name (`capability::NAMES`).
        capability: &'static str,
        /// The capability bits the device has.
        has: u32,
    },
    /// An unexpected reply.
    #[error("{port}: unexpected reply to {request}: {reply}")]
    Unexpected {
        /// The port.
        port: String,
        /// The request.
        request: &'static str,
        /// What came back.
        reply: String,
    },
}

/// The latched faults in `status`, in words ("none" if there are none).
pub fn fault_text(status: u16) -> String {
    let mut v = Vec::new();
    if status & status::WATCHDOG != 0 {
        v.push("watchdog trip (a host went silent with a voltage on)");
    }
    if status & status::OVER_TEMPERATURE != 0 {
        v.push("over-temperature cutoff");
    }
    if v.is_empty() {
        "none".into()
    } else {
        v.join(" and ")
    }
}

/// The names of the capability bits in `bits`, comma-separated ("none").
pub fn capability_text(bits: u32) -> String {
    let names: Vec<_> = crate::protocol::capability::names(bits).collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

/// The latched fault flags of a status word.
pub const FAULT_FLAGS: u16 = status::WATCHDOG | status::OVER_TEMPERATURE;

/// What to do about a device of protocol version `found`.
fn version_hint(found: u16) -> &'static str {
    if found < PROTOCOL_VERSION {
        "; its firmware predates this host (version 4 run reports carry their start \
         time, version 3 samples the measured voltage and current): update the \
         firmware, or use the sma release that matches the device"
    } else {
        "; the device is newer than this host: use the sma release that matches it"
    }
}

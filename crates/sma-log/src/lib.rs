//! A session's messages, its MCAP log and its live Foxglove clients, for
//! every front-end (`sma`, `import sma`): one set of topics, schemas and
//! messages, one writer, one server, so that the log and the live view
//! cannot drift apart.
//!
//! Every message is JSON with a `jsonschema` schema whose root is an object,
//! so Foxglove's panels can plot the fields directly. Each topic's message
//! is a type ([`Sample`], [`Action`], [`Episode`], [`Goal`]); its schema is
//! derived from it (schemars), so fields and schema cannot drift apart. Log time is the plant's
//! clock (simulated or device time); publish time is the host's wall clock.
//! The topics, stable across versions:
//!
//! | topic | one message per | fields |
//! |---|---|---|
//! | `/sma/samples` | measurement | `t_s`, `voltage_v`, `temperature_c`, `strain_pct`, `length_mm`; on a device that measures them (protocol 3) also `measured_voltage_v`, `current_a`, `resistance_ohm` |
//! | `/sma/actions` | learning or test action | `episode`, `step`, `state`, `goal_pct`, `action`, `voltage_v`, `reward`, `epsilon`, `strain_pct`, `temperature_c` |
//! | `/sma/episodes` | episode or test case | `episode`, `goal_pct`, `tolerance_pct`, `actions`, `success`, `epsilon`; for a test case also `settle_s` (where it ended within tolerance) and `peak_temperature_c` |
//! | `/sma/goal` | episode or case start | `t_s`, `goal_pct`, `lower_pct`, `upper_pct` |
//!
//! Metadata records: `session` (command, version, seed), `safety` (the
//! `[safety] max_temperature_c` a device enforces) and `config` (the model
//! configuration as TOML). `sma learn` attaches the final policy as
//! `policy.json`.
//!
//! A log is written as it goes, in zstd-compressed chunks of at most
//! [`CHUNK_SIZE`] bytes, and the open chunk is closed and handed to the
//! operating system at least every [`FLUSH_EVERY`] of wall-clock time. A
//! session that is killed (SIGKILL, power cut of the host) leaves a file
//! without its summary and footer, but every chunk closed before the kill is
//! whole: `sma plot`, `characterize` and `fit` read such a file up to its
//! last whole record and say how much they recovered (`sma-cli`'s `readlog.rs`).
//!
//! With `--live`, every message written is also offered to the session's
//! Foxglove clients ([`live`]), same topic, schema, bytes and time; a
//! [`Log`] then may have no file. The end of the session writes what the
//! clients got in a `live` metadata record.

//! Errors are [`Error`]: they name the file or the address; the front-end
//! says which flag or keyword it came from. The stop flag a wait for live
//! clients looks at is the caller's ([`Live::wait`]).

use std::net::SocketAddr;

pub mod live;
mod messages;
mod writer;

pub use live::{ClientReport, DEFAULT_ADDR, Live, LiveOptions, LiveReport, parse_addr};
pub use messages::{
    ACTIONS, Action, AssemblyPose, EPISODES, Electrical, Episode, GOAL, Goal, Message, POSE,
    SAMPLES, Sample, TOPICS, Topic, WIRES, WireSample, plant_ns, schema,
};
pub use writer::{CHUNK_SIZE, FLUSH_EVERY, Header, Log};

/// What can go wrong with a log or a live server.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Writing the log file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The live server cannot listen on its address (in use, not this
    /// host's, no permission).
    #[error("{address}: cannot listen there: {source}")]
    Listen {
        /// The address asked for.
        address: SocketAddr,
        /// The cause.
        source: std::io::Error,
    },
    /// The live server's thread could not be started.
    #[error("{address}: no server thread: {source}")]
    Thread {
        /// The address served.
        address: SocketAddr,
        /// The cause.
        source: std::io::Error,
    },
    /// The stop flag was set while waiting for live clients.
    #[error("interrupted while waiting for live clients")]
    Interrupted,
}

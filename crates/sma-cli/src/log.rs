//! MCAP session logs.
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
//! last whole record and say how much they recovered (see `readlog.rs`).
//!
//! With `--live`, every message written is also offered to the session's
//! Foxglove clients (`live.rs`), same topic, schema, bytes and time; a
//! [`Log`] then may have no file. The end of the session writes what the
//! clients got in a `live` metadata record.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::error::CliError;
use crate::live::{Live, LiveArgs, LiveReport};

/// Topic of measurements.
pub const SAMPLES: &str = "/sma/samples";
/// Topic of actions.
pub const ACTIONS: &str = "/sma/actions";
/// Topic of episodes (and test cases).
pub const EPISODES: &str = "/sma/episodes";
/// Topic of goals with their tolerance band.
pub const GOAL: &str = "/sma/goal";

/// A message of one topic: its fields are the message, its derived JSON
/// Schema (doc comments become descriptions) is the channel's schema.
pub trait Message: serde::Serialize + serde::de::DeserializeOwned + schemars::JsonSchema {
    /// The topic it is logged on.
    const TOPIC: &'static str;
    /// The MCAP schema name (`sma.Sample`, …).
    const SCHEMA_NAME: &'static str;
}

/// A measurement: the message of `/sma/samples`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "sma.Sample")]
pub struct Sample {
    /// plant time, s
    pub t_s: f64,
    /// voltage held, V
    pub voltage_v: f64,
    /// measured temperature, °C
    pub temperature_c: f64,
    /// strain, %: measured, or the estimate a `--sensor resistance…` session closes its loop on
    pub strain_pct: f64,
    /// wire length, mm
    pub length_mm: f64,
    /// the position sensor's strain beside an estimated `strain_pct`, % (absent otherwise)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_strain_pct: Option<f64>,
    /// voltage across the wire as measured, V (absent where the device does not measure it)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measured_voltage_v: Option<f64>,
    /// current through the wire as measured, A (absent without current sense)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub current_a: Option<f64>,
    /// wire resistance V / I, Ω (absent without a measured current, or below 10 mA)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resistance_ohm: Option<f64>,
}

/// What a measurement's electrical channels carry (one type for the session
/// and its logs).
pub use sma_session::standalone::Electrical;

/// A learning or test action: the message of `/sma/actions`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "sma.Action")]
pub struct Action {
    /// episode (or test case) from 1
    pub episode: u64,
    /// action within the episode, from 1
    pub step: u64,
    /// state cell before the action (-1 for baselines)
    pub state: i64,
    /// goal strain, %
    pub goal_pct: f64,
    /// action index (-1 for baselines)
    pub action: i64,
    /// voltage held, V
    pub voltage_v: f64,
    /// reward for the pursued goal
    pub reward: f64,
    /// exploration rate in force
    pub epsilon: f64,
    /// strain after the action, %
    pub strain_pct: f64,
    /// temperature after the action, °C
    pub temperature_c: f64,
}

/// An episode or test case: the message of `/sma/episodes`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "sma.Episode")]
pub struct Episode {
    /// episode (or test case) from 1
    pub episode: u64,
    /// goal strain, %
    pub goal_pct: f64,
    /// goal tolerance, ± %
    pub tolerance_pct: f64,
    /// actions taken
    pub actions: u64,
    /// goal reached
    pub success: bool,
    /// exploration rate
    pub epsilon: f64,
    /// test case: settling time, s (absent for a learning episode, and
    /// for a case that did not end within tolerance)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settle_s: Option<f64>,
    /// test case: highest measured temperature, °C
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_temperature_c: Option<f64>,
}

impl Episode {
    /// The record of a test case numbered `episode`, at `tolerance` (a
    /// fraction).
    pub fn of_case(episode: u64, result: &sma_rl::eval::CaseResult, tolerance: f64) -> Self {
        Self {
            episode,
            goal_pct: result.goal_pct,
            tolerance_pct: tolerance * 100.0,
            actions: u64::from(result.actions),
            success: result.success,
            epsilon: 0.0,
            settle_s: result.settle_s.filter(|s| s.is_finite()),
            peak_temperature_c: Some(result.peak_temperature_c).filter(|t| t.is_finite()),
        }
    }
}

/// A goal with its tolerance band: the message of `/sma/goal`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "sma.Goal")]
pub struct Goal {
    /// plant time the goal was set, s
    pub t_s: f64,
    /// goal strain, %
    pub goal_pct: f64,
    /// lower edge of the tolerance band, %
    pub lower_pct: f64,
    /// upper edge of the tolerance band, %
    pub upper_pct: f64,
}

impl Message for Sample {
    const TOPIC: &'static str = SAMPLES;
    const SCHEMA_NAME: &'static str = "sma.Sample";
}
impl Message for Action {
    const TOPIC: &'static str = ACTIONS;
    const SCHEMA_NAME: &'static str = "sma.Action";
}
impl Message for Episode {
    const TOPIC: &'static str = EPISODES;
    const SCHEMA_NAME: &'static str = "sma.Episode";
}
impl Message for Goal {
    const TOPIC: &'static str = GOAL;
    const SCHEMA_NAME: &'static str = "sma.Goal";
}

/// The JSON Schema of `M`, as stored in a log: derived from the type
/// (draft 2020-12, root `"type": "object"`, every field required).
pub fn schema<M: Message>() -> serde_json::Value {
    schemars::schema_for!(M).to_value()
}

/// One topic's channel: its topic, schema name and schema.
pub struct Topic {
    /// The topic.
    pub topic: &'static str,
    /// The MCAP schema name.
    pub schema_name: &'static str,
    /// Its JSON Schema.
    pub schema: fn() -> serde_json::Value,
}

const fn topic<M: Message>() -> Topic {
    Topic {
        topic: M::TOPIC,
        schema_name: M::SCHEMA_NAME,
        schema: schema::<M>,
    }
}

/// Every topic, in the order the channels are written.
pub const TOPICS: &[Topic] = &[
    topic::<Sample>(),
    topic::<Action>(),
    topic::<Episode>(),
    topic::<Goal>(),
];

/// Largest chunk, bytes of uncompressed records: what a kill can lose at
/// most, besides the last [`FLUSH_EVERY`].
pub const CHUNK_SIZE: u64 = 256 * 1024;
/// Longest time records wait in memory before they reach the file.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// An open MCAP log, its live clients, or both.
pub struct Log {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: BTreeMap<&'static str, u16>,
    sequence: u32,
    flushed: Instant,
    live: Option<Live>,
}

fn mcap_err(path: &Path, e: mcap::McapError) -> CliError {
    CliError::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e.to_string()),
    }
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Plant seconds as log-time nanoseconds.
pub fn plant_ns(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 {
        (t_s * 1e9).round() as u64
    } else {
        0
    }
}

impl Log {
    /// The log of a session: the file `path` ([`Log::create`]), the live
    /// server of `live` (`--live`, started first: a busy port refuses the
    /// session before any file is begun), both, or none of them.
    pub fn open(
        path: Option<&Path>,
        live: &LiveArgs,
        command: &str,
        seed: Option<u64>,
        config: &sma_model::ModelConfig,
    ) -> Result<Option<Self>, CliError> {
        let live = Live::start(live, command)?;
        let mut log = match (path, live.is_some()) {
            (Some(path), _) => Self::create(path, command, seed, config)?,
            (None, true) => Self {
                path: PathBuf::new(),
                writer: None,
                channels: BTreeMap::new(),
                sequence: 0,
                flushed: Instant::now(),
                live: None,
            },
            (None, false) => return Ok(None),
        };
        log.live = live;
        Ok(Some(log))
    }

    /// Creates `path` with every topic, the session and config metadata.
    pub fn create(
        path: &Path,
        command: &str,
        seed: Option<u64>,
        config: &sma_model::ModelConfig,
    ) -> Result<Self, CliError> {
        crate::atomic::check_target(path)?;
        let file = File::create(path).map_err(|e| CliError::io(path.display().to_string(), e))?;
        let mut writer = mcap::WriteOptions::new()
            .chunk_size(Some(CHUNK_SIZE))
            .create(BufWriter::new(file))
            .map_err(|e| mcap_err(path, e))?;
        let mut channels = BTreeMap::new();
        for t in TOPICS {
            let schema = serde_json::to_vec(&(t.schema)()).expect("schemas serialize");
            let schema_id = writer
                .add_schema(t.schema_name, "jsonschema", &schema)
                .map_err(|e| mcap_err(path, e))?;
            let channel = writer
                .add_channel(schema_id, t.topic, "json", &BTreeMap::new())
                .map_err(|e| mcap_err(path, e))?;
            channels.insert(t.topic, channel);
        }
        let mut session = BTreeMap::new();
        session.insert("command".to_string(), command.to_string());
        session.insert("version".to_string(), env!("CARGO_PKG_VERSION").to_string());
        if let Some(seed) = seed {
            session.insert("seed".to_string(), seed.to_string());
        }
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "session".into(),
                metadata: session,
            })
            .map_err(|e| mcap_err(path, e))?;
        // The over-temperature ceiling a device enforces ([safety]), for
        // plots that draw it.
        let mut safety = BTreeMap::new();
        safety.insert(
            "max_temperature_c".to_string(),
            crate::config::safety().0.max_temperature_c.to_string(),
        );
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "safety".into(),
                metadata: safety,
            })
            .map_err(|e| mcap_err(path, e))?;
        let mut cfg = BTreeMap::new();
        cfg.insert("toml".to_string(), crate::config::render(config));
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "config".into(),
                metadata: cfg,
            })
            .map_err(|e| mcap_err(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer: Some(writer),
            channels,
            sequence: 0,
            flushed: Instant::now(),
            live: None,
        })
    }

    /// Writes one typed message on its topic at plant time `t_s`.
    pub fn message<M: Message>(&mut self, t_s: f64, message: &M) -> Result<(), CliError> {
        let data = serde_json::to_vec(message).expect("messages serialize");
        self.write_bytes(M::TOPIC, t_s, &data)
    }

    fn write_bytes(&mut self, topic: &'static str, t_s: f64, data: &[u8]) -> Result<(), CliError> {
        if let Some(live) = &self.live {
            live.publish(topic, plant_ns(t_s), data);
        }
        let Some(writer) = self.writer.as_mut() else {
            return Ok(());
        };
        let channel = self.channels[topic];
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: plant_ns(t_s),
            publish_time: wall_ns(),
        };
        let path = &self.path;
        writer
            .write_to_known_channel(&header, data)
            .map_err(|e| mcap_err(path, e))?;
        if self.flushed.elapsed() >= FLUSH_EVERY {
            // Closes the chunk and hands it to the OS: it survives a kill.
            writer.flush().map_err(|e| mcap_err(path, e))?;
            self.flushed = Instant::now();
        }
        Ok(())
    }

    /// A measurement of a wire whose electrics nothing measures.
    pub fn sample(
        &mut self,
        t_s: f64,
        voltage_v: f64,
        temperature_c: f64,
        strain: f64,
        length_mm: f64,
    ) -> Result<(), CliError> {
        self.sample_measured(
            t_s,
            voltage_v,
            temperature_c,
            strain,
            length_mm,
            Electrical::NONE,
            None,
        )
    }

    /// A measurement with what the device measured of the wire's electrics
    /// (`voltage_v` is the voltage commanded); the resistance is `V / I`,
    /// with the measured voltage where there is one. `position_strain`: the
    /// position sensor's strain beside an estimated `strain`, fraction.
    #[allow(clippy::too_many_arguments)]
    pub fn sample_measured(
        &mut self,
        t_s: f64,
        voltage_v: f64,
        temperature_c: f64,
        strain: f64,
        length_mm: f64,
        e: Electrical,
        position_strain: Option<f64>,
    ) -> Result<(), CliError> {
        let resistance_ohm = e.resistance_ohm(voltage_v);
        self.message(
            t_s,
            &Sample {
                t_s,
                voltage_v,
                temperature_c,
                strain_pct: strain * 100.0,
                length_mm,
                position_strain_pct: position_strain.map(|s| s * 100.0),
                measured_voltage_v: e.measured_voltage_v,
                current_a: e.current_a,
                resistance_ohm,
            },
        )
    }

    /// A goal and its tolerance band.
    pub fn goal(&mut self, t_s: f64, goal: f64, tolerance: f64) -> Result<(), CliError> {
        self.message(
            t_s,
            &Goal {
                t_s,
                goal_pct: goal * 100.0,
                lower_pct: (goal - tolerance) * 100.0,
                upper_pct: (goal + tolerance) * 100.0,
            },
        )
    }

    /// Attaches a file (to the file, not the live clients).
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        t_s: f64,
        data: Vec<u8>,
    ) -> Result<(), CliError> {
        let Some(writer) = self.writer.as_mut() else {
            return Ok(());
        };
        let path = self.path.clone();
        writer
            .attach(&mcap::Attachment {
                log_time: plant_ns(t_s),
                create_time: wall_ns(),
                name: name.into(),
                media_type: media_type.into(),
                data: std::borrow::Cow::Owned(data),
            })
            .map_err(|e| mcap_err(&path, e))
    }

    /// Ends the live session (its report on standard error and in the
    /// `live` metadata), writes the summary and closes the file.
    pub fn finish(mut self) -> Result<(), CliError> {
        let path = self.path.clone();
        let report = self.end_live();
        if let Some(mut w) = self.writer.take() {
            if let Some(report) = report {
                w.write_metadata(&live_metadata(&report))
                    .map_err(|e| mcap_err(&path, e))?;
            }
            w.finish().map_err(|e| mcap_err(&path, e))?;
        }
        Ok(())
    }

    fn end_live(&mut self) -> Option<LiveReport> {
        let report = self.live.take()?.finish();
        eprintln!("{}", report.line());
        Some(report)
    }
}

/// The `live` metadata record: the address, the clients, what each got.
fn live_metadata(report: &LiveReport) -> mcap::records::Metadata {
    let mut live = BTreeMap::new();
    live.insert("address".to_string(), report.address.clone());
    live.insert("clients".to_string(), report.clients.len().to_string());
    live.insert("dropped".to_string(), report.dropped().to_string());
    for (i, c) in report.clients.iter().enumerate() {
        live.insert(
            format!("client.{}", i + 1),
            format!("{} sent {} dropped {}", c.peer, c.sent, c.dropped),
        );
    }
    mcap::records::Metadata {
        name: "live".into(),
        metadata: live,
    }
}

impl Drop for Log {
    fn drop(&mut self) {
        // An early return (an error) still reports the live clients and
        // leaves a readable file with a summary.
        let report = self.end_live();
        if let Some(mut w) = self.writer.take() {
            if let Some(report) = report {
                let _ = w.write_metadata(&live_metadata(&report));
            }
            let _ = w.finish();
        }
    }
}

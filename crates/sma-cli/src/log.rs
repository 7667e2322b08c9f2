//! MCAP session logs.
//!
//! Every message is JSON with a `jsonschema` schema whose root is an object,
//! so Foxglove's panels can plot the fields directly. Log time is the plant's
//! clock (simulated or device time); publish time is the host's wall clock.
//! The topics, stable across versions:
//!
//! | topic | one message per | fields |
//! |---|---|---|
//! | `/sma/samples` | measurement | `t_s`, `voltage_v`, `temperature_c`, `strain_pct`, `length_mm` |
//! | `/sma/actions` | learning or test action | `episode`, `step`, `state`, `goal_pct`, `action`, `voltage_v`, `reward`, `epsilon`, `strain_pct`, `temperature_c` |
//! | `/sma/episodes` | episode or test case | `episode`, `goal_pct`, `tolerance_pct`, `actions`, `success`, `epsilon` |
//! | `/sma/goal` | episode or case start | `t_s`, `goal_pct`, `lower_pct`, `upper_pct` |
//!
//! Metadata records: `session` (command, version, seed) and `config` (the
//! model configuration as TOML). `sma learn` attaches the final policy as
//! `policy.json`.
//!
//! A log is written as it goes, in zstd-compressed chunks of at most
//! [`CHUNK_SIZE`] bytes, and the open chunk is closed and handed to the
//! operating system at least every [`FLUSH_EVERY`] of wall-clock time. A
//! session that is killed (SIGKILL, power cut of the host) leaves a file
//! without its summary and footer, but every chunk closed before the kill is
//! whole: `sma plot`, `characterize` and `fit` read such a file up to its
//! last whole record and say how much they recovered (see `readlog.rs`).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde_json::json;

use crate::error::CliError;

/// Topic of measurements.
pub const SAMPLES: &str = "/sma/samples";
/// Topic of actions.
pub const ACTIONS: &str = "/sma/actions";
/// Topic of episodes (and test cases).
pub const EPISODES: &str = "/sma/episodes";
/// Topic of goals with their tolerance band.
pub const GOAL: &str = "/sma/goal";

fn schema(title: &str, fields: &[Field]) -> Vec<u8> {
    let properties: serde_json::Map<String, serde_json::Value> = fields
        .iter()
        .map(|(name, ty, about)| (name.to_string(), json!({"type": ty, "description": about})))
        .collect();
    serde_json::to_vec(&json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
        "required": fields.iter().map(|f| f.0).collect::<Vec<_>>(),
    }))
    .expect("schemas serialize")
}

/// A message field: `(name, JSON type, description with unit)`.
pub type Field = (&'static str, &'static str, &'static str);

/// The schemas of every topic, as `(topic, schema name, fields)`.
pub const TOPICS: &[(&str, &str, &[Field])] = &[
    (
        SAMPLES,
        "sma.Sample",
        &[
            ("t_s", "number", "plant time, s"),
            ("voltage_v", "number", "voltage held, V"),
            ("temperature_c", "number", "measured temperature, °C"),
            ("strain_pct", "number", "measured strain, %"),
            ("length_mm", "number", "wire length, mm"),
        ],
    ),
    (
        ACTIONS,
        "sma.Action",
        &[
            ("episode", "integer", "episode (or test case) from 1"),
            ("step", "integer", "action within the episode, from 1"),
            (
                "state",
                "integer",
                "state cell before the action (-1 for baselines)",
            ),
            ("goal_pct", "number", "goal strain, %"),
            ("action", "integer", "action index (-1 for baselines)"),
            ("voltage_v", "number", "voltage held, V"),
            ("reward", "number", "reward for the pursued goal"),
            ("epsilon", "number", "exploration rate in force"),
            ("strain_pct", "number", "strain after the action, %"),
            (
                "temperature_c",
                "number",
                "temperature after the action, °C",
            ),
        ],
    ),
    (
        EPISODES,
        "sma.Episode",
        &[
            ("episode", "integer", "episode (or test case) from 1"),
            ("goal_pct", "number", "goal strain, %"),
            ("tolerance_pct", "number", "goal tolerance, ± %"),
            ("actions", "integer", "actions taken"),
            ("success", "boolean", "goal reached"),
            ("epsilon", "number", "exploration rate"),
        ],
    ),
    (
        GOAL,
        "sma.Goal",
        &[
            ("t_s", "number", "plant time the goal was set, s"),
            ("goal_pct", "number", "goal strain, %"),
            ("lower_pct", "number", "lower edge of the tolerance band, %"),
            ("upper_pct", "number", "upper edge of the tolerance band, %"),
        ],
    ),
];

/// Largest chunk, bytes of uncompressed records: what a kill can lose at
/// most, besides the last [`FLUSH_EVERY`].
pub const CHUNK_SIZE: u64 = 256 * 1024;
/// Longest time records wait in memory before they reach the file.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// An open MCAP log.
pub struct Log {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: BTreeMap<&'static str, u16>,
    sequence: u32,
    flushed: Instant,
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
        for (topic, name, fields) in TOPICS {
            let schema_id = writer
                .add_schema(name, "jsonschema", &schema(name, fields))
                .map_err(|e| mcap_err(path, e))?;
            let channel = writer
                .add_channel(schema_id, topic, "json", &BTreeMap::new())
                .map_err(|e| mcap_err(path, e))?;
            channels.insert(*topic, channel);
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
        })
    }

    /// Writes one message on `topic` at plant time `t_s`.
    pub fn write(
        &mut self,
        topic: &'static str,
        t_s: f64,
        message: &serde_json::Value,
    ) -> Result<(), CliError> {
        let channel = self.channels[topic];
        let data = serde_json::to_vec(message).expect("messages serialize");
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: plant_ns(t_s),
            publish_time: wall_ns(),
        };
        let path = self.path.clone();
        let writer = self.writer.as_mut().expect("log is open");
        writer
            .write_to_known_channel(&header, &data)
            .map_err(|e| mcap_err(&path, e))?;
        if self.flushed.elapsed() >= FLUSH_EVERY {
            // Closes the chunk and hands it to the OS: it survives a kill.
            writer.flush().map_err(|e| mcap_err(&path, e))?;
            self.flushed = Instant::now();
        }
        Ok(())
    }

    /// A measurement.
    pub fn sample(
        &mut self,
        t_s: f64,
        voltage_v: f64,
        temperature_c: f64,
        strain: f64,
        length_mm: f64,
    ) -> Result<(), CliError> {
        self.write(
            SAMPLES,
            t_s,
            &json!({"t_s": t_s, "voltage_v": voltage_v, "temperature_c": temperature_c,
                    "strain_pct": strain * 100.0, "length_mm": length_mm}),
        )
    }

    /// A goal and its tolerance band.
    pub fn goal(&mut self, t_s: f64, goal: f64, tolerance: f64) -> Result<(), CliError> {
        self.write(
            GOAL,
            t_s,
            &json!({"t_s": t_s, "goal_pct": goal * 100.0, "lower_pct": (goal - tolerance) * 100.0,
                    "upper_pct": (goal + tolerance) * 100.0}),
        )
    }

    /// Attaches a file.
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        t_s: f64,
        data: Vec<u8>,
    ) -> Result<(), CliError> {
        let path = self.path.clone();
        self.writer
            .as_mut()
            .expect("log is open")
            .attach(&mcap::Attachment {
                log_time: plant_ns(t_s),
                create_time: wall_ns(),
                name: name.into(),
                media_type: media_type.into(),
                data: std::borrow::Cow::Owned(data),
            })
            .map_err(|e| mcap_err(&path, e))
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<(), CliError> {
        let path = self.path.clone();
        if let Some(mut w) = self.writer.take() {
            w.finish().map_err(|e| mcap_err(&path, e))?;
        }
        Ok(())
    }
}

impl Drop for Log {
    fn drop(&mut self) {
        // An early return (an error) still leaves a readable file with a summary.
        if let Some(mut w) = self.writer.take() {
            let _ = w.finish();
        }
    }
}

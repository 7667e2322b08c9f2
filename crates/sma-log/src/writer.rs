//! The MCAP file of a session and its live clients: one [`Log`] that
//! encodes each message once for both.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::Error;
use crate::live::{Live, LiveReport};
use crate::messages::{
    AssemblyPose, Electrical, Goal, Message, POSE, Sample, TOPICS, WIRES, WireSample, plant_ns,
    schema,
};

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

fn mcap_err(path: &Path, e: mcap::McapError) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e.to_string()),
    }
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// What a log file says of its session in its metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Header<'a> {
    /// The command (`learn`, `test`, …).
    pub command: &'a str,
    /// The seed, where the session has one.
    pub seed: Option<u64>,
    /// The model configuration as TOML.
    pub config_toml: String,
    /// The `[safety] max_temperature_c` a device enforces, °C.
    pub max_temperature_c: f64,
}

impl Log {
    /// The log of a session: the file `path` ([`Log::create`]), the live
    /// server `live`, both, or neither (`None`). The caller starts the
    /// server first, so that a busy port refuses the session before any
    /// file is begun.
    pub fn open(
        path: Option<&Path>,
        live: Option<Live>,
        header: &Header<'_>,
    ) -> Result<Option<Self>, Error> {
        let mut log = match (path, live.is_some()) {
            (Some(path), _) => Self::create(path, header)?,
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

    /// Creates `path` with every topic, the session, safety and config
    /// metadata.
    pub fn create(path: &Path, header: &Header<'_>) -> Result<Self, Error> {
        let file = File::create(path).map_err(|source| Error::Io {
            path: path.display().to_string(),
            source,
        })?;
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
        session.insert("command".to_string(), header.command.to_string());
        session.insert("version".to_string(), env!("CARGO_PKG_VERSION").to_string());
        if let Some(seed) = header.seed {
            session.insert("seed".to_string(), seed.to_string());
        }
        // The over-temperature ceiling a device enforces ([safety]), for
        // plots that draw it.
        let mut safety = BTreeMap::new();
        safety.insert(
            "max_temperature_c".to_string(),
            header.max_temperature_c.to_string(),
        );
        let mut cfg = BTreeMap::new();
        cfg.insert("toml".to_string(), header.config_toml.clone());
        for (name, metadata) in [("session", session), ("safety", safety), ("config", cfg)] {
            writer
                .write_metadata(&mcap::records::Metadata {
                    name: name.into(),
                    metadata,
                })
                .map_err(|e| mcap_err(path, e))?;
        }
        Ok(Self {
            path: path.to_path_buf(),
            writer: Some(writer),
            channels,
            sequence: 0,
            flushed: Instant::now(),
            live: None,
        })
    }

    /// Adds the channels of an assembly of `wires` wires (at most
    /// [`WIRES`]`.len()`): one `sma.WireSample` topic per wire and the
    /// pose's, to the file (live clients see a single wire's topics only).
    pub fn add_assembly_channels(&mut self, wires: usize) -> Result<(), Error> {
        if wires > WIRES.len() {
            return Err(Error::Io {
                path: self.path.display().to_string(),
                source: std::io::Error::other(format!(
                    "an assembly of {wires} wires: a log has topics for {} at most",
                    WIRES.len()
                )),
            });
        }
        let Some(writer) = self.writer.as_mut() else {
            return Ok(());
        };
        let path = &self.path;
        let add = |writer: &mut mcap::Writer<BufWriter<File>>, name: &str, s: serde_json::Value| {
            let bytes = serde_json::to_vec(&s).expect("schemas serialize");
            writer
                .add_schema(name, "jsonschema", &bytes)
                .map_err(|e| mcap_err(path, e))
        };
        let wire_schema = add(writer, "sma.WireSample", schema::<WireSample>())?;
        for topic in &WIRES[..wires] {
            let channel = writer
                .add_channel(wire_schema, topic, "json", &BTreeMap::new())
                .map_err(|e| mcap_err(path, e))?;
            self.channels.insert(topic, channel);
        }
        let pose_schema = add(writer, "sma.AssemblyPose", schema::<AssemblyPose>())?;
        let channel = writer
            .add_channel(pose_schema, POSE, "json", &BTreeMap::new())
            .map_err(|e| mcap_err(path, e))?;
        self.channels.insert(POSE, channel);
        Ok(())
    }

    /// Writes wire `wire`'s sample on its topic ([`WIRES`]); the channels
    /// must have been added ([`add_assembly_channels`](Self::add_assembly_channels)).
    pub fn wire_sample(&mut self, sample: &WireSample) -> Result<(), Error> {
        let topic = usize::try_from(sample.wire)
            .ok()
            .and_then(|i| WIRES.get(i))
            .filter(|t| self.writer.is_none() || self.channels.contains_key(*t));
        let Some(topic) = topic else {
            return Err(Error::Io {
                path: self.path.display().to_string(),
                source: std::io::Error::other(format!(
                    "wire {}: the log has no channel for it",
                    sample.wire
                )),
            });
        };
        let data = serde_json::to_vec(sample).expect("messages serialize");
        self.write_file(topic, sample.t_s, &data, Instant::now())
    }

    /// Writes one typed message on its topic at plant time `t_s`: to the
    /// file, and to the live clients if one subscribed to the topic and it
    /// is under its rate. Encoded once for both, and not at all when
    /// neither takes it.
    pub fn message<M: Message>(&mut self, t_s: f64, message: &M) -> Result<(), Error> {
        // One clock read for the rate and the flush alike.
        let now = Instant::now();
        let live = self.live.as_mut().and_then(|l| l.admit(M::TOPIC, now));
        if self.writer.is_none() && live.is_none() {
            return Ok(());
        }
        let data = serde_json::to_vec(message).expect("messages serialize");
        self.write_file(M::TOPIC, t_s, &data, now)?;
        if let (Some(channel), Some(l)) = (live, &self.live) {
            l.publish(channel, plant_ns(t_s), data);
        }
        Ok(())
    }

    fn write_file(
        &mut self,
        topic: &'static str,
        t_s: f64,
        data: &[u8],
        now: Instant,
    ) -> Result<(), Error> {
        let Some(writer) = self.writer.as_mut() else {
            return Ok(());
        };
        let Some(&channel) = self.channels.get(topic) else {
            return Err(Error::Io {
                path: self.path.display().to_string(),
                source: std::io::Error::other(format!("{topic}: the log has no such channel")),
            });
        };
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
        if now.saturating_duration_since(self.flushed) >= FLUSH_EVERY {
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
    ) -> Result<(), Error> {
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
    ) -> Result<(), Error> {
        let sample = Sample::measured(
            t_s,
            voltage_v,
            temperature_c,
            (strain, position_strain),
            length_mm,
            e,
        );
        self.message(t_s, &sample)
    }

    /// The sample of an observation of a wire `length_mm` long
    /// ([`Sample::of_observation`]).
    pub fn observation(
        &mut self,
        obs: &sma_rl::plant::Observation,
        length_mm: f64,
    ) -> Result<(), Error> {
        self.message(obs.time_s, &Sample::of_observation(obs, length_mm))
    }

    /// A goal and its tolerance band.
    pub fn goal(&mut self, t_s: f64, goal: f64, tolerance: f64) -> Result<(), Error> {
        self.message(t_s, &Goal::new(t_s, goal, tolerance))
    }

    /// Attaches a file (to the file, not the live clients).
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        t_s: f64,
        data: Vec<u8>,
    ) -> Result<(), Error> {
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

    /// Ends the live session (its report on standard error, in the `live`
    /// metadata, and returned), writes the summary and closes the file.
    pub fn finish(mut self) -> Result<Option<LiveReport>, Error> {
        let path = self.path.clone();
        let report = self.end_live();
        if let Some(mut w) = self.writer.take() {
            if let Some(report) = &report {
                w.write_metadata(&live_metadata(report))
                    .map_err(|e| mcap_err(&path, e))?;
            }
            w.finish().map_err(|e| mcap_err(&path, e))?;
        }
        Ok(report)
    }

    /// The live server, if the session has one.
    pub fn live(&self) -> Option<&Live> {
        self.live.as_ref()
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
    live.insert("thinned".to_string(), report.thinned().to_string());
    live.insert("rate".to_string(), report.rate.to_string());
    for (i, c) in report.clients.iter().enumerate() {
        live.insert(
            format!("client.{}", i + 1),
            format!(
                "{} sent {} dropped {} thinned {}",
                c.peer, c.sent, c.dropped, c.thinned
            ),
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

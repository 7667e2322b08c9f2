//! Reading session logs back: MCAP from `--log`, or a CSV.

use std::collections::HashMap;
use std::path::Path;

use crate::error::CliError;

/// One decoded JSON message.
pub struct Msg {
    value: serde_json::Value,
}

impl Msg {
    /// A numeric field (NaN if missing).
    pub fn f64(&self, key: &str) -> f64 {
        self.value
            .get(key)
            .and_then(|v| v.as_f64())
            .unwrap_or(f64::NAN)
    }
}

/// A whole log in memory.
pub struct SessionLog {
    by_topic: HashMap<String, Vec<Msg>>,
    bytes: Vec<u8>,
}

fn bad(path: &Path, e: impl std::fmt::Display) -> CliError {
    CliError::Usage(format!("{}: not a readable MCAP log: {e}", path.display()))
}

impl SessionLog {
    /// Reads every message of `path`.
    pub fn read(path: &Path) -> Result<Self, CliError> {
        let bytes =
            std::fs::read(path).map_err(|e| CliError::Usage(format!("{}: {e}", path.display())))?;
        let mut by_topic: HashMap<String, Vec<Msg>> = HashMap::new();
        for m in mcap::MessageStream::new(&bytes).map_err(|e| bad(path, e))? {
            let m = m.map_err(|e| bad(path, e))?;
            let value = serde_json::from_slice(&m.data)
                .map_err(|e| bad(path, format!("{}: {e}", m.channel.topic)))?;
            by_topic
                .entry(m.channel.topic.clone())
                .or_default()
                .push(Msg { value });
        }
        Ok(Self { by_topic, bytes })
    }

    /// The messages of `topic`, in log order.
    pub fn messages(&self, topic: &str) -> impl Iterator<Item = &Msg> {
        self.by_topic.get(topic).into_iter().flatten()
    }

    /// The data of attachment `name`.
    pub fn attachment(&self, name: &str) -> Option<Vec<u8>> {
        let summary = mcap::Summary::read(&self.bytes).ok()??;
        let index = summary.attachment_indexes.iter().find(|a| a.name == name)?;
        mcap::read::attachment(&self.bytes, index)
            .ok()
            .map(|a| a.data.into_owned())
    }
}

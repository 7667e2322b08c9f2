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

/// The numeric columns of a CSV with a header line: each of `required`
/// (missing: an error naming it), and each of `optional` that is present.
/// A cell that is not a number is an error naming the line and the column.
pub fn read_csv(
    path: &Path,
    required: &[&str],
    optional: &[&str],
) -> Result<HashMap<String, Vec<f64>>, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::Usage(format!("{}: {e}", path.display())))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::trim)
        .collect();
    let mut wanted = Vec::new();
    for (name, needed) in required
        .iter()
        .map(|n| (n, true))
        .chain(optional.iter().map(|n| (n, false)))
    {
        match header.iter().position(|h| h == name) {
            Some(i) => wanted.push((*name, i)),
            None if needed => {
                return Err(CliError::Usage(format!(
                    "{}: no `{name}` column in the header {header:?}",
                    path.display()
                )));
            }
            None => {}
        }
    }
    let mut out: HashMap<String, Vec<f64>> = wanted
        .iter()
        .map(|(n, _)| (n.to_string(), Vec::new()))
        .collect();
    for (n, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let cells: Vec<&str> = line.split(',').collect();
        for &(name, i) in &wanted {
            let v = cells
                .get(i)
                .and_then(|c| c.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    CliError::Usage(format!(
                        "{}: line {}: `{name}` is not a number",
                        path.display(),
                        n + 2
                    ))
                })?;
            out.get_mut(name)
                .expect("every wanted column has a vector")
                .push(v);
        }
    }
    Ok(out)
}

//! Where results go: a file, or standard output for `-`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::error::CliError;

/// A buffered writer to a file or to standard output, which remembers its
/// name for error messages.
pub struct Output {
    name: String,
    inner: BufWriter<Box<dyn Write>>,
}

impl Output {
    /// Opens `path` for writing (`-` is standard output).
    pub fn create(path: &Path) -> Result<Self, CliError> {
        let name = path.display().to_string();
        let sink: Box<dyn Write> = if name == "-" {
            Box::new(std::io::stdout().lock())
        } else {
            Box::new(File::create(path).map_err(|e| CliError::io(&name, e))?)
        };
        Ok(Self {
            name,
            inner: BufWriter::new(sink),
        })
    }

    /// Writes one line.
    pub fn line(&mut self, line: &str) -> Result<(), CliError> {
        writeln!(self.inner, "{line}").map_err(|e| CliError::io(&self.name, e))
    }

    /// Flushes everything written.
    pub fn finish(mut self) -> Result<(), CliError> {
        self.inner.flush().map_err(|e| CliError::io(&self.name, e))
    }
}

/// Writes `value` as pretty JSON to `path` (`-` is standard output).
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), CliError> {
    let mut out = Output::create(path)?;
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| CliError::io(path.display().to_string(), e.into()))?;
    out.line(&text)?;
    out.finish()
}

//! Where results go: a file (written atomically, see [`crate::atomic`]), or
//! standard output for `-`.
//!
//! Nothing in `sma` prints with `print!`/`println!`: they panic when standard
//! output is full or closed. [`outln!`](crate::outln) returns the error
//! instead; `main` turns a closed pipe into a quiet exit (as ripgrep does)
//! and anything else into `error: standard output: …` with exit status 1.

use std::io::{BufWriter, Write};
use std::path::Path;

use crate::atomic::{AtomicFile, is_stdout};
use crate::error::CliError;

/// How standard output is named in error messages.
pub const STDOUT: &str = "standard output";

/// Writes formatted text and a newline to standard output, flushed; the
/// value is a `Result<(), CliError>`.
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::output::stdout_fmt(format_args!("{}\n", format_args!($($arg)*)))
    };
}

static SUMMARIES_TO_STDERR: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);

/// From now on [`outln!`](crate::outln) writes to standard error: a JSON
/// report goes to standard output (`--json` alone, or `--json -`).
pub fn summaries_to_stderr() {
    SUMMARIES_TO_STDERR.store(true, std::sync::atomic::Ordering::Relaxed);
}

/// Writes `args` to standard output (standard error after
/// [`summaries_to_stderr`]) and flushes it.
pub fn stdout_fmt(args: std::fmt::Arguments<'_>) -> Result<(), CliError> {
    if SUMMARIES_TO_STDERR.load(std::sync::atomic::Ordering::Relaxed) {
        let mut err = std::io::stderr().lock();
        return err
            .write_fmt(args)
            .and_then(|()| err.flush())
            .map_err(|e| CliError::io("standard error", e));
    }
    let mut out = std::io::stdout().lock();
    out.write_fmt(args)
        .and_then(|()| out.flush())
        .map_err(|e| CliError::io(STDOUT, e))
}

enum Sink {
    Stdout(BufWriter<std::io::StdoutLock<'static>>),
    File(AtomicFile),
}

/// A buffered writer to a file or to standard output, which remembers its
/// name for error messages. A file replaces its target only at
/// [`finish`](Self::finish).
pub struct Output {
    name: String,
    sink: Sink,
}

impl Output {
    /// Opens `path` for writing (`-` is standard output).
    pub fn create(path: &Path) -> Result<Self, CliError> {
        if is_stdout(path) {
            return Ok(Self {
                name: STDOUT.into(),
                sink: Sink::Stdout(BufWriter::new(std::io::stdout().lock())),
            });
        }
        let file = AtomicFile::create(path)?;
        Ok(Self {
            name: file.name().to_string(),
            sink: Sink::File(file),
        })
    }

    fn writer(&mut self) -> &mut dyn Write {
        match &mut self.sink {
            Sink::Stdout(w) => w,
            Sink::File(f) => f,
        }
    }

    /// Writes one line.
    pub fn line(&mut self, line: &str) -> Result<(), CliError> {
        let r = writeln!(self.writer(), "{line}");
        r.map_err(|e| CliError::io(&self.name, e))
    }

    /// Flushes everything written (for a file: syncs and renames it over
    /// its target).
    pub fn finish(self) -> Result<(), CliError> {
        match self.sink {
            Sink::Stdout(mut w) => w.flush().map_err(|e| CliError::io(&self.name, e)),
            Sink::File(f) => f.commit(),
        }
    }
}

/// Writes `value` as pretty JSON to `path` (`-` is standard output).
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), CliError> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| CliError::io(path.display().to_string(), e.into()))?;
    crate::atomic::write(path, format!("{text}\n").as_bytes())
}

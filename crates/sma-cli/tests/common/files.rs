//! Helpers of the file tests (`tests/files.rs`, `tests/files_read.rs`).

use std::path::Path;
use std::process::{Command, Output};

/// The binary under test; `SMA_TEST_BIN` runs these tests against another
/// build (how they were checked to fail on the code before the fixes).
pub fn bin() -> String {
    std::env::var("SMA_TEST_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_sma").to_string())
}

pub fn sma(dir: &Path, args: &[&str]) -> Output {
    Command::new(bin())
        .current_dir(dir)
        .args(args)
        .output()
        .expect("sma runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit status 2 (usage), no panic, and `needles` in the message.
pub fn refused(o: &Output, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "exit {:?}: {e}", o.status);
    assert!(!e.contains("panicked"), "{e}");
    for n in needles {
        assert!(e.contains(n), "{n:?} not in: {e}");
    }
}

pub fn scratch() -> tempfile::TempDir {
    tempfile::tempdir().expect("scratch dir")
}

/// A short learning run with a log and a checkpoint; the log is big enough
/// for several chunks.
pub fn learn(dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["learn", "--quiet", "--eval-cases", "5"];
    args.extend_from_slice(extra);
    sma(dir, &args)
}

//! Helpers of the file tests (`tests/files.rs`, `tests/files_read.rs`).

use std::path::Path;
use std::process::{Command, Output, Stdio};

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

/// `sma` with `args` in `dir`, its standard output on `stdout`: it exits
/// with `code` and does not panic; its standard error.
pub fn sma_writing_to(dir: &Path, args: &[&str], stdout: impl Into<Stdio>, code: i32) -> String {
    let o = Command::new(bin())
        .current_dir(dir)
        .args(args)
        .stdout(stdout)
        .stderr(Stdio::piped())
        .output()
        .expect("runs");
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(code), "{args:?}: {:?} {e}", o.status);
    assert!(!e.contains("panicked"), "{args:?}: {e}");
    e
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

/// [`learn`] with the words of `extra`, which must succeed.
pub fn learned(dir: &Path, extra: &str) {
    let o = learn(dir, &crate::common::words(extra));
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A record of `sma sim` (four held voltages of 15 s, sampled every 0.1 s)
/// written to `r.csv` in `dir`; its text.
pub fn sim_record(dir: &Path) -> String {
    let o = sma(
        dir,
        &crate::common::words("sim --voltages 0,2.8,1.4,0 --hold 15 --sample 0.1 --csv r.csv"),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::read_to_string(dir.join("r.csv")).expect("csv")
}

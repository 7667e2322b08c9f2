//! Helpers shared by the process-level tests.
#![allow(dead_code)]

pub mod hostile;
pub mod virtual_daq;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `sma` in `dir`.
pub fn sma(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sma"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("sma runs")
}

/// Its standard output, after checking it succeeded.
pub fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout.clone()).expect("utf-8")
}

/// A fresh scratch directory for one test.
pub fn workdir(suite: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sma-{suite}-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// A JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("written")).expect("valid json")
}

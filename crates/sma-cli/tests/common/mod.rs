//! Helpers shared by the process-level tests.
#![allow(dead_code)]

pub mod files;
pub mod foxglove;
pub mod hostile;
pub mod qemu;
pub mod virtual_daq;

use std::path::Path;
use std::process::{Command, Output};

/// Runs `sma` in `dir`.
pub fn sma(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sma"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("sma runs")
}

/// `sma` with a 3 s watchdog, for every session with a QEMU board: on a
/// loaded machine QEMU can keep its guest from reading the host's
/// heartbeats for over a second (a netduinoplus2 `sma test --port` beside
/// two busy processes tripped the default 1 s watchdog in 2 of 5 runs, in
/// none of 5 with 3 s). The watchdog itself is tested against these boards
/// by the hostile-host tests.
pub fn sma_qemu(dir: &Path, args: &[&str]) -> Output {
    let config = dir.join("qemu.toml");
    if !config.exists() {
        std::fs::write(&config, "[safety]\nwatchdog_ms = 3000\n").expect("qemu.toml");
    }
    let mut all = vec!["--config", "qemu.toml"];
    all.extend_from_slice(args);
    sma(dir, &all)
}

/// Runs `sma` with the words of `line` in `dir`, which must succeed; its
/// standard output.
pub fn sma_ok(dir: &Path, line: &str) -> String {
    ok(&sma(dir, &words(line)))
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

/// A fresh scratch directory for one test, removed when dropped (set
/// `SMA_KEEP_TEST_DIRS=1` to keep them for a look after a failure). Derefs
/// to its [`Path`].
pub struct Scratch(Option<tempfile::TempDir>);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.0.as_ref().expect("kept until dropped").path()
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        self
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::env::var_os("SMA_KEEP_TEST_DIRS").is_some() {
            if let Some(dir) = self.0.take() {
                eprintln!("kept {}", dir.keep().display());
            }
        }
    }
}

/// The small policy of `sma-policy`'s test data (a path).
pub fn tiny_policy() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../sma-policy/tests/data/tiny-policy.json")
        .to_str()
        .expect("utf-8 path")
        .to_string()
}

/// A fresh scratch directory for test `name` of `suite`, named after both.
pub fn workdir(suite: &str, name: &str) -> Scratch {
    Scratch(Some(
        tempfile::Builder::new()
            .prefix(&format!("sma-{suite}-{name}-"))
            .tempdir()
            .expect("temp dir"),
    ))
}

/// A JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("written")).expect("valid json")
}

/// Waits until `event` holds, polling; panics naming `what` after
/// `deadline`, which only bounds a hang (set it generously: nothing is
/// measured by it).
pub fn wait_for(what: &str, deadline: std::time::Duration, mut event: impl FnMut() -> bool) {
    let end = std::time::Instant::now() + deadline;
    while !event() {
        assert!(
            std::time::Instant::now() < end,
            "{what}: not seen within {deadline:?}"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// The log times (the plant's clock, ns) of the whole messages in an MCAP
/// file that may still be being written: reading stops at the first
/// record that is not yet whole.
pub fn log_times(path: &Path) -> Vec<u64> {
    let Ok(bytes) = std::fs::read(path) else {
        return Vec::new();
    };
    let Ok(stream) = mcap::MessageStream::new(&bytes) else {
        return Vec::new();
    };
    stream.map_while(Result::ok).map(|m| m.log_time).collect()
}

/// The device's voltage as a fresh session finds it on connect (`sma sim`
/// holding 0 V for 10 ms; `extra` flags such as `--clear-fault` go first).
/// The session fails, and so this, if a fault is latched and not cleared.
#[allow(dead_code, reason = "not every test file reads a device")]
pub fn voltage_at_connect(dev: &virtual_daq::VirtualDaq, dir: &Path, extra: &[&str]) -> f64 {
    let mut args = vec!["sim"];
    args.extend_from_slice(extra);
    args.extend_from_slice(&[
        "--port",
        &dev.port,
        "--voltages",
        "0",
        "--hold",
        "0.01",
        "--sample",
        "0.01",
        "--csv",
        "-",
    ]);
    let out = ok(&sma(dir, &args));
    let first: Vec<&str> = out.lines().nth(1).expect("row").split(',').collect();
    first[1].parse().expect("voltage")
}

/// `sma` with `args` in `dir`, running, its output piped.
#[allow(dead_code, reason = "not every test file runs sma in the background")]
pub fn spawn(dir: &Path, args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_sma"))
        .current_dir(dir)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("sma starts")
}

/// The words of a command line, for `sma` and `spawn` (arguments without
/// spaces).
#[allow(dead_code, reason = "not every test file runs sma")]
pub fn words(line: &str) -> Vec<&str> {
    line.split_whitespace().collect()
}

/// The CSV `text` with every row's cell in column `name` replaced by `f`
/// of its value; the header as it was.
pub fn map_column(text: &str, name: &str, mut f: impl FnMut(f64) -> f64) -> String {
    let mut lines = text.lines();
    let header = lines.next().expect("header");
    let col = header
        .split(',')
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no {name} column"));
    let mut out = format!("{header}\n");
    for line in lines {
        let mut cells: Vec<String> = line.split(',').map(str::to_string).collect();
        let value: f64 = cells[col].parse().expect("number");
        cells[col] = f(value).to_string();
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    out
}

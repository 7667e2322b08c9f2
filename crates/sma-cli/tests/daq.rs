//! `sma` against `sma virtual-daq`, both as real processes over a real
//! pseudo-terminal: a whole session, a host killed mid-hold, a device killed
//! mid-learn.

mod common;
use common::{ok, sma};

fn workdir(name: &str) -> std::path::PathBuf {
    common::workdir("daq", name)
}

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct VirtualDaq {
    child: Child,
    port: String,
    stderr: std::sync::mpsc::Receiver<String>,
}

impl VirtualDaq {
    fn start(time_scale: &str) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_sma"))
            .args(["virtual-daq", "--time-scale", time_scale])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("virtual-daq starts");
        let mut first = String::new();
        BufReader::new(child.stdout.take().expect("stdout"))
            .read_line(&mut first)
            .expect("first line");
        let port = first
            .trim()
            .strip_prefix("device: ")
            .unwrap_or_else(|| panic!("first line {first:?}"))
            .to_string();
        let (tx, rx) = std::sync::mpsc::channel();
        let err = child.stderr.take().expect("stderr");
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        Self {
            child,
            port,
            stderr: rx,
        }
    }

    fn stop(mut self) -> std::process::ExitStatus {
        let _ = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status();
        self.child.wait().expect("exits")
    }
}

#[test]
fn a_whole_session_on_the_virtual_device() {
    let dir = workdir("session");
    let dev = VirtualDaq::start("5000");
    let out = ok(&sma(
        &dir,
        &[
            "learn",
            "--port",
            &dev.port,
            "--goals",
            "2.7,0.1",
            "--tolerance",
            "0.5",
            "--log",
            "dev.mcap",
            "--quiet",
        ],
    ));
    assert!(out.contains("learned 100 episodes"), "{out}");
    ok(&sma(
        &dir,
        &[
            "test",
            "--port",
            &dev.port,
            "--goals",
            "2.7,0.1",
            "--initial",
            "0.1,3.2,1.2,2.7",
            "--tolerance",
            "0.5",
            "--json",
            "r.json",
            "--quiet",
        ],
    ));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("r.json")).expect("report"))
            .expect("json");
    assert_eq!(r["success_rate"], 1.0, "{r}");
    // The log holds the device's samples: device time, calibrated readings.
    let bytes = std::fs::read(dir.join("dev.mcap")).expect("log");
    let mut samples = 0;
    for m in mcap::MessageStream::new(&bytes).expect("readable") {
        let m = m.expect("message");
        if m.channel.topic == "/sma/samples" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).expect("json");
            assert!(v["temperature_c"].as_f64().expect("t") > 15.0);
            samples += 1;
        }
    }
    assert!(samples > 100, "{samples} samples");
    let out = ok(&sma(
        &dir,
        &[
            "sim",
            "--port",
            &dev.port,
            "--voltages",
            "2.8,0",
            "--hold",
            "15",
            "--sample",
            "1",
            "--csv",
            "-",
        ],
    ));
    let last: Vec<&str> = out.lines().nth(15).expect("row 15").split(',').collect();
    assert!(
        last[3].parse::<f64>().expect("strain") > 3.2,
        "hot row {last:?}"
    );
    assert!(dev.stop().success(), "virtual-daq exits 0 on SIGINT");
}

#[test]
fn a_host_killed_mid_hold_leaves_the_wire_at_zero_volts() {
    let dir = workdir("watchdog");
    let dev = VirtualDaq::start("1");
    // A long hold at full voltage, then the host dies without a word.
    let mut host = Command::new(env!("CARGO_BIN_EXE_sma"))
        .current_dir(&dir)
        .args([
            "sim",
            "--port",
            &dev.port,
            "--voltages",
            "2.8",
            "--hold",
            "600",
            "--sample",
            "600",
            "--csv",
            "/dev/null",
        ])
        .spawn()
        .expect("host starts");
    std::thread::sleep(Duration::from_millis(800));
    host.kill().expect("killed");
    host.wait().expect("reaped");
    let killed = Instant::now();
    let line = dev
        .stderr
        .recv_timeout(Duration::from_secs(5))
        .expect("the device reports the watchdog");
    let delay = killed.elapsed();
    assert!(line.starts_with("serving"), "{line}");
    let line = dev
        .stderr
        .recv_timeout(Duration::from_secs(5))
        .expect("the device reports the watchdog");
    let delay = delay.max(killed.elapsed());
    assert!(line.contains("watchdog") && line.contains("0 V"), "{line}");
    assert!(
        delay < Duration::from_millis(1500),
        "watchdog took {delay:?}"
    );
    // A new host sees 0 V.
    let out = ok(&sma(
        &dir,
        &[
            "sim",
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
        ],
    ));
    let first: Vec<&str> = out.lines().nth(1).expect("row").split(',').collect();
    assert_eq!(first[1], "0", "voltage at connect: {first:?}");
    dev.stop();
}

#[test]
fn a_device_killed_mid_learn_stops_learn_cleanly() {
    let dir = workdir("devkill");
    let mut dev = VirtualDaq::start("1000");
    let learn = Command::new(env!("CARGO_BIN_EXE_sma"))
        .current_dir(&dir)
        .args([
            "learn",
            "--port",
            &dev.port,
            "--episodes",
            "100000",
            "--log",
            "l.mcap",
            "--quiet",
            "--timeout-ms",
            "500",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("learn starts");
    // Let it learn for a while (the log buffers its chunks, so its size says
    // little), then pull the plug.
    std::thread::sleep(Duration::from_secs(3));
    dev.child.kill().expect("device killed");
    dev.child.wait().expect("reaped");
    let killed = Instant::now();
    let out = learn.wait_with_output().expect("learn exits");
    assert!(
        killed.elapsed() < Duration::from_secs(10),
        "learn took {:?} to notice",
        killed.elapsed()
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&dev.port), "the error names the port: {err}");
    assert!(
        dir.join("policy.ckpt").exists() && dir.join("policy.json").exists(),
        "{err}"
    );
    let bytes = std::fs::read(dir.join("l.mcap")).expect("log");
    assert!(
        mcap::Summary::read(&bytes).expect("valid").is_some(),
        "the log was finished"
    );
}

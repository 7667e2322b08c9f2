//! `sma` against `sma virtual-daq`, both as real processes over a real
//! pseudo-terminal: a whole session, a host killed mid-hold, a device killed
//! mid-learn.

mod common;
use common::virtual_daq::VirtualDaq;
use common::{ok, sma};

fn workdir(name: &str) -> common::Scratch {
    common::workdir("daq", name)
}

use std::process::{Command, Stdio};
use std::time::Duration;

#[test]
fn a_whole_session_on_the_virtual_device() {
    let dir = workdir("session");
    let dev = VirtualDaq::start("5000");
    let out = common::sma_ok(
        &dir,
        &format!(
            "learn --port {} --goals 2.7,0.1 --tolerance 0.5 --log dev.mcap --quiet",
            dev.port
        ),
    );
    assert!(out.contains("learned 100 episodes"), "{out}");
    common::sma_ok(
        &dir,
        &format!(
            "test --port {} --goals 2.7,0.1 --initial 0.1,3.2,1.2,2.7 --tolerance 0.5 --json r.json --quiet",
            dev.port
        ),
    );
    let r: serde_json::Value = common::json(&dir.join("r.json"));
    assert_eq!(r["success_rate"], 1.0, "{r}");
    // Each case on the device's clock, in order: what a rig's own record
    // of its wire is matched by.
    let cases = r["cases"].as_array().expect("cases");
    let t = |c: &serde_json::Value, k: &str| c[k].as_f64().unwrap_or_else(|| panic!("{k}: {c}"));
    for pair in cases.windows(2) {
        assert!(
            t(&pair[0], "ended_s") < t(&pair[1], "started_s"),
            "{pair:?}"
        );
    }
    for c in cases {
        assert!(
            t(c, "started_s") > 0.0 && t(c, "ended_s") >= t(c, "started_s"),
            "{c}"
        );
    }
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
    let out = common::sma_ok(
        &dir,
        &format!(
            "sim --port {} --voltages 2.8,0 --hold 15 --sample 1 --csv -",
            dev.port
        ),
    );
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
            "-",
        ])
        // `--csv /dev/null` is refused (not a regular file); stdout is the sink.
        .stdout(Stdio::null())
        .spawn()
        .expect("host starts");
    std::thread::sleep(Duration::from_millis(800));
    host.kill().expect("killed");
    host.wait().expect("reaped");
    let line = dev
        .next_said(Duration::from_secs(5))
        .expect("the device reports that it serves");
    assert!(line.starts_with("serving"), "{line}");
    let line = dev
        .next_said(Duration::from_secs(5))
        .expect("the device reports the watchdog");
    assert!(line.contains("watchdog") && line.contains("0 V"), "{line}");
    // It tripped on the host's silence, not before the watchdog time (the
    // device measures the silence; no wall-clock bound in the test).
    let silent_ms: u64 = line
        .split_whitespace()
        .find_map(|w| w.parse().ok())
        .expect("the silence in ms");
    assert!(silent_ms >= 1000, "{line}");
    // A new host is told of the latched fault and refused, until it asks
    // to clear it; then it sees 0 V.
    let o = sma(
        &dir,
        &common::words(&format!(
            "sim --port {} --voltages 0 --hold 0.01 --sample 0.01",
            dev.port
        )),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("latched fault: watchdog trip") && err.contains("clear-fault"),
        "{err}"
    );
    assert_eq!(
        common::voltage_at_connect(&dev, &dir, &["--clear-fault"]),
        0.0,
        "voltage at connect"
    );
    dev.stop();
}

/// Kills the device once `host` has messages in its `log`, then waits for
/// the host to notice (a reply timeout, then the port's error) and exit by
/// itself; the deadlines only bound a hang.
fn pull_the_plug(
    dev: &mut VirtualDaq,
    mut host: std::process::Child,
    log: &std::path::Path,
    what: &str,
) -> std::process::Output {
    common::wait_for(
        &format!("{what} messages in {}", log.display()),
        Duration::from_secs(120),
        || !common::log_times(log).is_empty(),
    );
    dev.child.kill().expect("device killed");
    dev.child.wait().expect("reaped");
    common::wait_for(
        &format!("{what} exiting after the device died"),
        Duration::from_secs(120),
        || host.try_wait().expect("wait").is_some(),
    );
    host.wait_with_output().expect("host exits")
}

#[test]
fn a_device_killed_mid_learn_stops_learn_cleanly() {
    let dir = workdir("devkill");
    let mut dev = VirtualDaq::start("1000");
    let learn = common::spawn(
        &dir,
        &common::words(&format!(
            "learn --port {} --episodes 100000 --log l.mcap --quiet --timeout-ms 500",
            dev.port
        )),
    );
    // Pull the plug once it is learning: its first chunk of messages is on
    // file (the log closes a chunk each second of learning).
    let out = pull_the_plug(&mut dev, learn, &dir.join("l.mcap"), "learn");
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

#[test]
fn a_device_killed_mid_test_is_a_device_error_with_its_report() {
    // The error keeps its cause: a device that dies during `sma test
    // --port` is a device failure (exit 1, naming the port), not a bad
    // flag (exit 2), and the report of the cases run is written.
    let dir = workdir("devkill-test");
    let mut dev = VirtualDaq::start("1000");
    let policy = tiny_policy();
    let test = common::spawn(
        &dir,
        &[
            "test",
            "--port",
            &dev.port,
            "--policy",
            policy.to_str().expect("utf-8"),
            "--cases",
            "100000",
            "--log",
            "t.mcap",
            "--json",
            "t.json",
            "--quiet",
            "--timeout-ms",
            "500",
        ],
    );
    let out = pull_the_plug(&mut dev, test, &dir.join("t.mcap"), "test");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "a device failure: {err}");
    assert!(err.contains(&dev.port), "the error names the port: {err}");
    let report: serde_json::Value = common::json(&dir.join("t.json"));
    assert_eq!(report["interrupted"], true, "{report}");
    assert!(
        report["error"]
            .as_str()
            .is_some_and(|e| e.contains(&dev.port)),
        "{report}"
    );
}

/// `sma flash` of `policy` to the device at `port` with the flags `damage`
/// (a transfer damaged or stopped on its way): it fails with exit status 1;
/// its standard error.
fn flash_fails(dir: &std::path::Path, policy: &str, port: &str, damage: &[&str]) -> String {
    let mut args = vec!["flash", "--policy", policy, "--port", port];
    args.extend_from_slice(damage);
    let o = sma(dir, &args);
    assert_eq!(o.status.code(), Some(1));
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn tiny_policy() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../sma-policy/tests/data/tiny-policy.json")
}

#[test]
fn a_policy_table_flashed_to_the_virtual_device_runs_there() {
    let dir = workdir("flash");
    let dev = VirtualDaq::start("1000");
    let policy = tiny_policy();
    let policy = policy.to_str().expect("utf-8 path");
    // No table yet: a clear refusal.
    let o = sma(&dir, &["run", "--port", &dev.port, "--goal", "2"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no policy table") && err.contains("sma flash"),
        "{err}"
    );

    let out = ok(&sma(
        &dir,
        &["flash", "--policy", policy, "--port", &dev.port],
    ));
    assert!(
        out.contains("verified, active: slot A generation 1"),
        "{out}"
    );
    let out = ok(&sma(
        &dir,
        &[
            "run", "--port", &dev.port, "--goal", "2", "--json", "run.json", "--log", "run.mcap",
        ],
    ));
    assert!(out.contains("reached on the device"), "{out}");
    let r = common::json(&dir.join("run.json"));
    assert_eq!(r["reached"], true, "{r}");
    let tol = r["tolerance_pct"].as_f64().expect("tolerance");
    assert!(
        (tol - 1.0).abs() < 1e-6,
        "the table's tolerance by default: {r}"
    );
    assert!(r["error_pct"].as_f64().expect("error").abs() <= tol, "{r}");
    // The streamed samples give the settling time and the peak temperature.
    let settle = r["settle_s"].as_f64().expect("settle_s");
    assert!(
        settle > 0.0 && settle <= r["device_time_s"].as_f64().expect("time"),
        "{r}"
    );
    assert!(
        r["peak_temperature_c"].as_f64().expect("peak") > 21.0,
        "{r}"
    );
    assert_eq!(r["mean_settle_s"], r["settle_s"], "{r}");
    assert!(out.contains("reached on the device: settle "), "{out}");
    // The log holds the streamed samples and the goal.
    let bytes = std::fs::read(dir.join("run.mcap")).expect("log");
    let (mut samples, mut goals) = (0, 0);
    for m in mcap::MessageStream::new(&bytes).expect("readable") {
        match m.expect("message").channel.topic.as_str() {
            "/sma/samples" => samples += 1,
            "/sma/goal" => goals += 1,
            _ => {}
        }
    }
    assert!(
        samples >= 10 && goals == 1,
        "{samples} samples, {goals} goals"
    );

    // A transfer damaged on the way is refused at commit; one stopped half
    // way never becomes active; the old table keeps working.
    let err = flash_fails(&dir, policy, &dev.port, &["--corrupt-byte", "300"]);
    assert!(
        err.contains("BadTable") && err.contains("active: slot A generation 1"),
        "{err}"
    );
    flash_fails(&dir, policy, &dev.port, &["--stop-after", "1024"]);
    let out = ok(&sma(
        &dir,
        &[
            "run",
            "--port",
            &dev.port,
            "--goal",
            "0.5,2.5",
            "--json",
            "runs.json",
        ],
    ));
    assert!(
        out.contains("reached") && out.contains("slot A generation 1"),
        "{out}"
    );
    assert!(out.contains("settle over 2 goals reached: mean "), "{out}");
    let r = common::json(&dir.join("runs.json"));
    let goals = r["goals"].as_array().expect("goals");
    assert_eq!(goals.len(), 2, "{r}");
    let settles: Vec<f64> = goals
        .iter()
        .map(|g| g["settle_s"].as_f64().expect("settle"))
        .collect();
    let max = settles.iter().copied().fold(0.0, f64::max);
    assert_eq!(r["max_settle_s"].as_f64(), Some(max), "{r}");
    assert_eq!(r["p95_settle_s"].as_f64(), Some(max), "{r}");
    let mean = r["mean_settle_s"].as_f64().expect("mean");
    assert!((mean - (settles[0] + settles[1]) / 2.0).abs() < 1e-9, "{r}");

    // The exported binary table is what the device takes; the next one goes to slot B.
    let out = ok(&sma(
        &dir,
        &["export", "--policy", policy, "--out", "p.bin"],
    ));
    assert!(out.contains("0x00100000"), "{out}");
    let out = ok(&sma(
        &dir,
        &["flash", "--policy", "p.bin", "--port", &dev.port],
    ));
    assert!(out.contains("active: slot B generation 2"), "{out}");
    assert!(dev.stop().success());
}

#[test]
fn export_writes_every_format() {
    let dir = workdir("export");
    let policy = tiny_policy();
    let policy = policy.to_str().expect("utf-8 path");
    ok(&sma(
        &dir,
        &["export", "--policy", policy, "--out", "p.bin"],
    ));
    let bin = std::fs::read(dir.join("p.bin")).expect("bin");
    assert_eq!(&bin[..8], b"SMAPOLY\0");
    let crc = u32::from_le_bytes(bin[bin.len() - 4..].try_into().expect("4 bytes"));
    ok(&sma(
        &dir,
        &[
            "export", "--policy", policy, "--format", "c", "--out", "p.c",
        ],
    ));
    let c = std::fs::read_to_string(dir.join("p.c")).expect("c");
    assert!(
        c.contains(&format!("#define SMA_POLICY_LEN {}u", bin.len())),
        "{c:.300}"
    );
    assert!(c.contains(&format!("#define SMA_POLICY_CRC32 {crc:#010x}u")));
    let array = &c[c.find("= {").expect("array")..];
    assert_eq!(
        array.matches("0x").count(),
        bin.len(),
        "one literal per byte"
    );
    ok(&sma(
        &dir,
        &[
            "export", "--policy", policy, "--format", "csv", "--out", "p.csv",
        ],
    ));
    let p = common::json(std::path::Path::new(policy));
    let entries = p["table"].as_array().expect("table").len();
    let csv = std::fs::read_to_string(dir.join("p.csv")).expect("csv");
    assert_eq!(csv.lines().count(), entries + 1);
    // JSON from the binary is refused (the metadata is not in it), naming the file.
    let o = sma(
        &dir,
        &[
            "export", "--policy", "p.bin", "--format", "json", "--out", "x.json",
        ],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("p.bin"));
    // A damaged binary is refused before anything is sent.
    let mut bad = bin.clone();
    bad[100] ^= 1;
    std::fs::write(dir.join("bad.bin"), &bad).expect("write");
    let o = sma(&dir, &["export", "--policy", "bad.bin", "--out", "y.bin"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("CRC mismatch"));
}

#[test]
fn a_goal_not_reached_does_not_stop_the_run_and_the_summary_counts_what_ran() {
    let dir = workdir("run-all");
    let dev = VirtualDaq::start("1000");
    // The tiny table with a model 8 °C off the wire's: its twin (format 3)
    // misses the first move as the table alone does.
    let mut p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tiny_policy()).expect("read")).expect("json");
    let ct = &mut p["metadata"]["model"]["tanh"]["ct_r_c"];
    *ct = serde_json::json!(ct.as_f64().unwrap_or(59.854) + 8.0);
    let policy = dir.join("off.json");
    std::fs::write(&policy, p.to_string()).expect("write");
    ok(&sma(
        &dir,
        &[
            "flash",
            "--policy",
            policy.to_str().expect("utf-8"),
            "--port",
            &dev.port,
        ],
    ));
    // ±0.01 % in one action: the tiny table (learned for ±1 %), its model
    // off the wire, misses the middle goal; the run goes on to the last.
    let o = sma(
        &dir,
        &[
            "run",
            "--port",
            &dev.port,
            "--goal",
            "0,2,0",
            "--tolerance",
            "0.01",
            "--max-actions",
            "1",
            "--json",
            "r.json",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("goals not reached within 1 actions"), "{err}");
    let r = common::json(&dir.join("r.json"));
    let goals = r["goals"].as_array().expect("goals");
    assert_eq!(goals.len(), 3, "every goal ran: {r}");
    assert_eq!(r["goals_planned"], 3);
    assert_eq!(goals[1]["reached"], false, "{r}");
    assert_eq!(goals[1]["settle_s"], serde_json::Value::Null, "{r}");
    let reached = goals.iter().filter(|g| g["reached"] == true).count();
    assert_eq!(r["reached_count"].as_u64(), Some(reached as u64));
    assert_eq!(r["reached"], false);
    // The settling summary is over the goals reached only.
    let settles: Vec<f64> = goals
        .iter()
        .filter_map(|g| g["settle_s"].as_f64())
        .collect();
    assert_eq!(settles.len(), reached);
    if let Some(max) = settles.iter().copied().reduce(f64::max) {
        assert_eq!(r["max_settle_s"].as_f64(), Some(max), "{r}");
    }
    // The last goal's fields at the top level; each goal's device times.
    assert_eq!(r["goal_pct"].as_f64(), Some(0.0));
    for g in goals {
        let (s, e) = (g["started_s"].as_f64(), g["ended_s"].as_f64());
        assert!(s.zip(e).is_some_and(|(s, e)| e >= s), "{g}");
    }
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("NOT reached"), "{out}");
    assert!(out.contains(&format!("{reached}/3 reached")), "{out}");
}

#[test]
fn a_preset_variant_is_served_and_a_bad_key_or_value_is_refused_by_name() {
    let dir = workdir("preset-set");
    // The variant with an R-phase starts and serves (its physics: the
    // model's tests, crates/sma-model/tests/realwire.rs).
    let dev = VirtualDaq::start_with(&[
        "--preset",
        "flexinol",
        "--preset-set",
        "physics.r_phase_resistance_rise=0.03",
        "--time-scale",
        "1000",
    ]);
    let o = sma(
        &dir,
        &[
            "sim",
            "--port",
            &dev.port,
            "--voltages",
            "1.2",
            "--hold",
            "2",
        ],
    );
    let said = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && said.contains("held 1 voltages"),
        "{said}"
    );
    assert!(dev.stop().success(), "virtual-daq exits 0 on SIGINT");
    for (set, named) in [
        (
            "physics.r_phase_rise=0.03",
            "\"physics.r_phase_rise\" is not a configuration key",
        ),
        (
            "physics.r_phase_resistance_rise=-1",
            "physics.r_phase_resistance_rise",
        ),
        ("physics.r_phase_width_c=0", "physics.r_phase_width_c"),
        (
            "physics.r_phase_width_c=wide",
            "\"wide\" is not a finite number",
        ),
        ("r_phase", "KEY=VALUE"),
    ] {
        let o = sma(
            &dir,
            &["virtual-daq", "--preset", "dynalloy", "--preset-set", set],
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{set}: refused");
        assert!(
            err.contains(named) && err.contains("--preset-set"),
            "{set}: {err}"
        );
    }
    let o = sma(
        &dir,
        &[
            "virtual-daq",
            "--preset-set",
            "physics.r_phase_resistance_rise=0.03",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("only with --preset"),
        "{err}"
    );
}

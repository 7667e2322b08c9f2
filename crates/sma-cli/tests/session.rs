//! Device sessions as real processes against `sma virtual-daq` at real
//! time: Ctrl-C ends `sma test --port` and `sma learn --port` within one
//! action with 0 V left and the files written, a second Ctrl-C stops at
//! once mid-hold; the `[safety]` limits are sent on connect; a latched fault
//! is reported, never cleared silently, and cleared by `sma clear-fault`.

mod common;
use common::virtual_daq::VirtualDaq;
use common::{ok, sma, spawn};

use std::path::Path;
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

fn workdir(name: &str) -> common::Scratch {
    common::workdir("session", name)
}

fn voltage_now(dev: &VirtualDaq, dir: &Path) -> f64 {
    common::voltage_at_connect(dev, dir, &[])
}

fn sigint(child: &Child) {
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(status.success());
}

/// Waits for `child` to exit, at most `bound` (then it is killed and the
/// test fails): the bound is generous, a hang is what it catches.
fn exits_within(child: &mut Child, bound: Duration, what: &str) -> (ExitStatus, Duration) {
    let t = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            return (status, t.elapsed());
        }
        if t.elapsed() > bound {
            let _ = child.kill();
            panic!("{what} still running {bound:?} after SIGINT");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Bounds a hang of a process told to stop; what is claimed about how
/// soon it stops is checked on the device's clock.
const HANG: Duration = Duration::from_secs(120);

/// Waits until a session's log at `path` has messages on file, and returns
/// the latest one's device time, s.
fn running(path: &Path) -> f64 {
    common::wait_for("messages in the session's log", HANG, || {
        !common::log_times(path).is_empty()
    });
    common::log_times(path).into_iter().max().unwrap_or(0) as f64 / 1e9
}

/// The session at `path` logged nothing later, on the device's clock, than
/// two `hold_s` holds after `t_sigint_s` (the action in progress, and one
/// that may have ended between reading the log and the signal).
fn within_one_action(path: &Path, t_sigint_s: f64, hold_s: f64) {
    let last_s = last_logged_s(path);
    assert!(
        last_s <= t_sigint_s + 2.0 * hold_s + 0.5,
        "went on to {last_s} s of device time after a stop at about {t_sigint_s} s"
    );
}

/// The device time of the last message on file at `path`, s (0 for none).
fn last_logged_s(path: &Path) -> f64 {
    common::log_times(path).into_iter().max().unwrap_or(0) as f64 / 1e9
}

fn stderr_of(child: Child) -> String {
    let out = child.wait_with_output().expect("output");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A scratch directory for test `name` with a config (`w.toml`) whose
/// watchdog (5 s) tolerates a loaded test machine, so that a host that left
/// a voltage on is seen by the next session's first sample; and a device
/// in real time.
fn patient_device(name: &str) -> (common::Scratch, VirtualDaq) {
    let dir = workdir(name);
    std::fs::write(dir.join("w.toml"), "[safety]\nwatchdog_ms = 5000\n").expect("config");
    (dir, VirtualDaq::start("1"))
}

fn log_finished(path: &Path) -> bool {
    let bytes = std::fs::read(path).expect("log");
    mcap::Summary::read(&bytes).expect("valid").is_some()
}

/// `sma test` of the PID controller on `dev` with `flags` (and the patient
/// config), running.
fn pid_test(dir: &Path, dev: &VirtualDaq, flags: &str) -> Child {
    let line = format!(
        "--config w.toml test --port {} --controller pid {flags} --quiet",
        dev.port
    );
    spawn(dir, &common::words(&line))
}

/// Interrupts `host` once `log` has messages on file and waits for it to
/// exit with 130 (stopped by the user); its standard error and the plant
/// time of the last message on file at the signal.
fn interrupt(host: Child, log: &Path, what: &str, dev: &VirtualDaq) -> (String, f64) {
    let t_sigint = running(log);
    sigint(&host);
    (stopped_by_the_user(host, what, dev), t_sigint)
}

/// Waits for `host` (`what`), signalled, to exit with 130 (stopped by the
/// user); its standard error.
fn stopped_by_the_user(mut host: Child, what: &str, dev: &VirtualDaq) -> String {
    let (status, _) = exits_within(&mut host, HANG, what);
    let err = stderr_of(host);
    assert_eq!(status.code(), Some(130), "{err}; device: {:?}", dev.said());
    err
}

/// 0 V on the device, set by the host, not by the device's watchdog (its
/// trip would also latch a fault that the next session refuses).
fn zero_volts_from_the_host(dev: &VirtualDaq, dir: &Path) {
    assert_eq!(voltage_now(dev, dir), 0.0, "the host left a voltage on");
    let said = dev.said();
    assert!(!said.iter().any(|l| l.contains("watchdog")), "{said:?}");
}

/// What every stopped device session must leave: its log finished, nothing
/// run past the action in progress at the signal (on the device's clock),
/// and 0 V set by the host, not by the device's watchdog (its trip would
/// also latch a fault that the next session refuses).
fn stopped_cleanly(dev: &VirtualDaq, dir: &Path, log: &Path, t_sigint: f64, hold_s: f64) {
    assert!(log_finished(log));
    within_one_action(log, t_sigint, hold_s);
    zero_volts_from_the_host(dev, dir);
}

#[test]
fn ctrl_c_ends_a_test_on_a_device_within_one_action() {
    let (dir, dev) = patient_device("test-ctrl-c");
    // 2 s holds; reaching each initial strain alone takes dozens of them.
    let host = pid_test(&dir, &dev, "--hold 2 --cases 20 --json r.json --log t.mcap");
    // Mid-run: messages on the file (a 2 s hold flushes the log each time).
    let (err, t_sigint) = interrupt(host, &dir.join("t.mcap"), "sma test --port", &dev);
    assert!(err.contains("stopped by the user; 0 V applied"), "{err}");
    let r = common::json(&dir.join("r.json"));
    assert_eq!(r["interrupted"], true, "{r}");
    assert_eq!(r["cases_planned"], 20, "{r}");
    // Within one action, on the device's clock: one 2 s hold after the
    // last one on file at the signal (plus one that may have ended
    // between reading and signalling). Before the stop flag was looked at
    // in `reach` this took 26 s.
    stopped_cleanly(&dev, &dir, &dir.join("t.mcap"), t_sigint, 2.0);
}

#[test]
fn ctrl_c_ends_learning_on_a_device_within_one_action_and_keeps_what_was_learned() {
    let (dir, dev) = patient_device("learn-ctrl-c");
    let host = spawn(
        &dir,
        &[
            "learn", "--port", &dev.port, "--hold", "2", "--json", "l.json", "--log", "l.mcap",
            "--quiet",
        ],
    );
    let (err, t_sigint) = interrupt(host, &dir.join("l.mcap"), "sma learn --port", &dev);
    assert!(
        dir.join("policy.json").exists() && dir.join("policy.ckpt").exists(),
        "{err}"
    );
    let l = common::json(&dir.join("l.json"));
    assert_eq!(l["interrupted"], true, "{l}");
    stopped_cleanly(&dev, &dir, &dir.join("l.mcap"), t_sigint, 2.0);
}

#[test]
fn a_second_ctrl_c_stops_at_once_mid_hold_with_zero_volts() {
    let (dir, dev) = patient_device("second-ctrl-c");
    // Reaching a cooling-branch strain starts with 2 × 30 s at full voltage.
    let host = pid_test(
        &dir,
        &dev,
        "--hold 30 --initial-branch cooling --cases 2 --json r.json --log h.mcap",
    );
    // Into the first hold (nothing reaches the log before it ends: this
    // delay is not measured, only a start).
    std::thread::sleep(Duration::from_secs(3));
    sigint(&host);
    // Apart, so that the two signals are not merged into one.
    std::thread::sleep(Duration::from_millis(500));
    sigint(&host);
    let err = stopped_by_the_user(host, "sma test --port", &dev);
    assert!(err.contains("stopped at once"), "{err}");
    assert!(dir.join("r.json").exists());
    // Cut short, on the device's clock: nothing was logged at or after the
    // end of the first 30 s hold.
    let last_s = last_logged_s(&dir.join("h.mcap"));
    assert!(
        last_s < 30.0,
        "the hold ran to its end: last message at {last_s} s"
    );
    zero_volts_from_the_host(&dev, &dir);
}

#[test]
fn the_safety_limits_are_sent_and_a_latched_fault_is_reported_until_cleared() {
    let dir = workdir("limits");
    let dev = VirtualDaq::start("100");
    std::fs::write(
        dir.join("c.toml"),
        "[safety]\nmax_temperature_c = 60\nwatchdog_ms = 500\n",
    )
    .expect("config");
    let hot = [
        "--config",
        "c.toml",
        "sim",
        "--port",
        &dev.port,
        "--voltages",
        "2.8",
        "--hold",
        "30",
        "--sample",
        "1",
        "--csv",
        "-",
    ];
    // The device reports (Hello, after SetLimits) the limits it took, and
    // enforces them: 2.8 V heats the wire past 60 °C, which cuts it.
    let o = sma(&dir, &hot);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("limits in force: 2.8 V, 60 °C, watchdog 500 ms"),
        "{err}"
    );
    // And what it measures: the virtual device has a divider and a shunt.
    assert!(
        err.contains("capabilities: hold, stream, policy-table, simulated, measures-voltage, measures-current, moves"),
        "{err}"
    );
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("Faulted"), "{err}");
    // The fault is latched: a new session is refused, saying how to clear it,
    // and asking does not clear it.
    for _ in 0..2 {
        let o = sma(&dir, &hot);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            err.contains("latched fault: over-temperature cutoff")
                && err.contains(&format!("sma clear-fault --port {}", dev.port))
                && err.contains("--clear-fault"),
            "{err}"
        );
    }
    let out = ok(&sma(&dir, &["clear-fault", "--port", &dev.port]));
    assert!(
        out.contains("cleared a latched fault (over-temperature cutoff)"),
        "{out}"
    );
    let out = ok(&sma(&dir, &["clear-fault", "--port", &dev.port]));
    assert!(out.contains("no fault was latched"), "{out}");
    // Default limits again without the config file; the session runs.
    assert_eq!(voltage_now(&dev, &dir), 0.0);
    // --clear-fault on a device command clears it, and says so.
    let o = sma(&dir, &hot);
    assert_eq!(o.status.code(), Some(1));
    let mut again = hot.to_vec();
    again.insert(3, "--clear-fault");
    let o = sma(&dir, &again);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("cleared a latched fault (over-temperature cutoff), as --clear-fault asked"),
        "{err}"
    );
}

#[test]
fn a_safety_value_out_of_range_is_refused_naming_the_key() {
    let dir = workdir("range");
    std::fs::write(dir.join("c.toml"), "[safety]\nmax_temperature_c = 500\n").expect("config");
    let o = sma(&dir, &["--config", "c.toml", "config"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("[safety] max_temperature_c = 500") && err.contains("c.toml"),
        "{err}"
    );
    let out = ok(&sma(&dir, &["config"]));
    assert!(
        out.contains("[safety]") && out.contains("max_temperature_c = 120"),
        "{out}"
    );
}

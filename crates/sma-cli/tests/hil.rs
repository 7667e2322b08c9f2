//! Hardware in the loop in QEMU: the mps2-an386 firmware built with its
//! wire not on the chip but on its second UART, there `sma virtual-daq
//! --preset flexinol` (a wire of another family than the learner's model),
//! spoken to with the DAQ protocol. The host drives the firmware on the
//! first UART as on every board: `sma flash`, then `sma run` of several
//! goals by the firmware's own lookup. Then the external device goes away
//! and the firmware's interlocks must act. And the sensed run (issue 24):
//! a table with a resistance-to-strain map, `sma run --sensor
//! resistance+temperature`, scored by the external wire's position sensor,
//! then on the same wire served without one (`--no-position`).
//!
//! Needs the firmware build (`SMA_FIRMWARE`, as `tests/firmware.rs`),
//! `qemu-system-arm` and `socat`, so the test is `#[ignore]`d;
//! `scripts/test.sh` runs it.

mod common;
use common::qemu::{firmware, hil_firmware, socat, socat_device, wait_for_path};
use common::sma_qemu;
use common::virtual_daq::VirtualDaq;
use common::{ok, sma};

use std::path::Path;
use std::process::Child;
use std::time::{Duration, Instant};

/// QEMU and the two socats, killed when dropped.
struct Processes(Vec<Child>);

impl Drop for Processes {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The hardware-in-the-loop firmware against `device` (a terminal): its
/// host's pty, and the processes.
fn start(dir: &Path, device: &str) -> (String, Processes) {
    let (host_sock, wire_sock) = (dir.join("host.sock"), dir.join("wire.sock"));
    let port = dir.join("uart.pty");
    let mut p = Processes(Vec::new());
    let qemu = hil_firmware(&firmware(), &host_sock, &wire_sock, &dir.join("qemu.out"));
    p.0.push(spawn(qemu, "qemu-system-arm"));
    let deadline = Instant::now() + Duration::from_secs(10);
    wait_for_path(&wire_sock, deadline, "QEMU");
    p.0.push(spawn(socat_device(device, &wire_sock), "socat"));
    wait_for_path(&host_sock, deadline, "QEMU");
    p.0.push(spawn(socat(&port, &host_sock), "socat"));
    wait_for_path(&port, deadline, "socat");
    // The firmware serves its host once it has connected to the device (a
    // host's `Hello` before that waits, and on a loaded machine times out).
    common::wait_for("the firmware to connect", Duration::from_secs(30), || {
        std::fs::read_to_string(dir.join("qemu.out"))
            .is_ok_and(|o| o.contains("hil: external device \""))
    });
    (port.display().to_string(), p)
}

/// One HIL rig at a time, and a 5 s watchdog (the board's ceiling) for
/// its host sessions: QEMU's guest clock runs on while the process waits
/// for a core, so on a loaded machine two rigs at once (or one beside a
/// build) tripped the 3 s one of `sma_qemu` mid-run. The watchdog itself
/// is tested by the hostile-host tests. The returned guard holds the rig.
fn rig(name: &str) -> (common::Scratch, std::sync::MutexGuard<'static, ()>) {
    static ONE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let guard = ONE
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let dir = common::workdir("hil", name);
    std::fs::write(dir.join("qemu.toml"), "[safety]\nwatchdog_ms = 5000\n").expect("qemu.toml");
    (dir, guard)
}

fn spawn(mut c: std::process::Command, what: &str) -> Child {
    c.spawn().unwrap_or_else(|e| panic!("{what} starts: {e}"))
}

#[test]
#[ignore = "needs the firmware build, qemu-system-arm and socat (scripts/test.sh runs it)"]
fn the_firmware_runs_goals_on_a_virtual_device_on_its_second_uart() {
    let (dir, _one) = rig("flexinol");
    ok(&sma(
        &dir,
        &common::words("learn --quiet --out small.json --eval-cases 0 --goals 0.8,1.6,2.2"),
    ));
    // Real time: the firmware times each hold on its own clock, kept in
    // step with the device's by every reply.
    let mut vd = VirtualDaq::start_with(&["--preset", "flexinol", "--time-scale", "1"]);
    let (port, processes) = start(&dir, &vd.port);
    let port = port.as_str();

    let out = ok(&sma_qemu(
        &dir,
        &["flash", "--policy", "small.json", "--port", port],
    ));
    println!("{out}");
    assert!(out.contains("verified, active: slot A"), "{out}");

    // Every goal is reported, reached or not, and the run's summary counts
    // only what it measured. How many the table alone reaches on this wire
    // is what issue 23's first item improves (scripts and the docs measure
    // it); here at least one, each reached one within the tolerance.
    let o = sma_qemu(
        &dir,
        &[
            "run",
            "--port",
            port,
            "--goal",
            "2.2,0.8,1.6",
            "--json",
            "run.json",
        ],
    );
    println!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let r = common::json(&dir.join("run.json"));
    let goals = r["goals"].as_array().expect("goals");
    assert_eq!(goals.len(), 3, "{r}");
    let cutoff_c = r["max_temperature_c"].as_f64().expect("cutoff");
    let mut actions = 0;
    let mut reached = 0;
    for g in goals {
        let n = g["actions"].as_u64().expect("actions");
        assert!((1..=50).contains(&n), "{g}");
        actions += n;
        let error = g["error_pct"].as_f64().expect("error").abs();
        if g["reached"] == true {
            reached += 1;
            assert!(error <= 0.05 + 1e-6, "{g}");
            assert!(g["settle_s"].as_f64().is_some_and(|s| s > 0.0), "{g}");
        } else {
            assert!(error > 0.05, "{g}");
        }
        let peak = g["peak_temperature_c"].as_f64().expect("peak");
        assert!(peak < cutoff_c, "peak {peak} °C, cutoff {cutoff_c} °C: {g}");
        // The external device measures the current; the on-chip wire does not.
        assert!(g["current_a"].as_f64().is_some_and(|a| a > 0.0), "{g}");
    }
    assert_eq!(r["reached_count"].as_u64(), Some(reached), "{r}");
    assert!(reached >= 1, "{r}");
    assert_eq!(o.status.success(), reached == 3, "{r}");
    let qemu_out = || std::fs::read_to_string(dir.join("qemu.out")).expect("qemu.out");
    assert!(
        qemu_out().contains("external device \"sma-virtual\", protocol 4"),
        "{}",
        qemu_out()
    );
    assert!(
        !qemu_out().contains("hil: external device:"),
        "{}",
        qemu_out()
    );

    // The device saw the firmware's requests: at least a `SetVoltage` an
    // action, and its readings.
    vd.interrupt();
    let stopped = std::iter::from_fn(|| vd.next_said(Duration::from_secs(5)))
        .find(|l| l.starts_with("virtual DAQ stopped"))
        .expect("the device says how many frames it got");
    println!("{stopped}");
    let frames: u64 = stopped
        .split_whitespace()
        .nth(4)
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{stopped}"));
    assert!(
        frames > 2 * actions,
        "{frames} frames for {actions} actions"
    );

    // The external device gone: no reply, so the firmware's interlock
    // latches a fault (its sensors lost count as a wire too hot, even at
    // 0 V) and the host refuses to run; the firmware says why on
    // semihosting. A stale reading must not pass for the goal reached.
    let o = sma_qemu(&dir, &["run", "--port", port, "--goal", "1.6"]);
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}");
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("over-temperature cutoff"), "{err}");
    assert!(
        qemu_out().contains("hil: external device: Some(Timeout)"),
        "{}",
        qemu_out()
    );
    drop(processes);
}

/// Reads `run.json`'s goals, each checked: reached by the device's
/// estimate within `tolerance` (%), every action within the cap, the peak
/// temperature below the cutoff in force, closed on `sensor`.
fn sensed_goals(dir: &Path, n: usize, tolerance: f64, sensor: &str) -> Vec<serde_json::Value> {
    let r = common::json(&dir.join("run.json"));
    let goals = r["goals"].as_array().expect("goals").clone();
    assert_eq!(goals.len(), n, "{r}");
    assert_eq!(r["reached_count"].as_u64(), Some(n as u64), "{r}");
    let cutoff_c = r["max_temperature_c"].as_f64().expect("cutoff");
    for g in &goals {
        assert_eq!(g["sensor"], sensor, "{g}");
        assert_eq!(g["reached"], true, "{g}");
        let error = g["error_pct"].as_f64().expect("error");
        assert!(error.abs() <= tolerance + 1e-6, "{g}");
        let goal = g["goal_pct"].as_f64().expect("goal");
        let estimate = g["final_pct"].as_f64().expect("estimate");
        assert!((estimate - goal - error).abs() < 1e-4, "{g}");
        assert!(
            (1..=50).contains(&g["actions"].as_u64().expect("actions")),
            "{g}"
        );
        let peak = g["peak_temperature_c"].as_f64().expect("peak");
        assert!(peak < cutoff_c, "peak {peak} °C, cutoff {cutoff_c} °C: {g}");
        // The resistance the estimate read: the external device's current.
        assert!(g["resistance_ohm"].as_f64().is_some_and(|o| o > 0.0), "{g}");
    }
    goals
}

#[test]
#[ignore = "needs the firmware build, qemu-system-arm and socat (scripts/test.sh runs it)"]
fn the_firmware_runs_sensed_goals_on_the_estimate_without_reading_its_position() {
    let (dir, _one) = rig("sensed");
    ok(&sma(
        &dir,
        &common::words("learn --quiet --out small.json --eval-cases 0 --goals 0.8,1.6,2.2"),
    ));
    // The map, calibrated from two points on the preset's wire (no
    // position sensor: cold and relaxed at 0 %, hot at its stroke), into
    // the policy: `sma flash` puts it on the device.
    {
        let cal = VirtualDaq::start_with(&["--preset", "flexinol", "--time-scale", "500"]);
        ok(&sma(
            &dir,
            &[
                "calibrate",
                "--port",
                &cal.port,
                "--sensor",
                "resistance+temperature",
                "--stroke-pct",
                "3.3",
                "--out",
                "map.json",
                "--policy",
                "small.json",
            ],
        ));
    }
    let goals = "2.2,0.8,1.6";
    let (tolerance, tol) = ("0.1", 0.1);
    let sensed = [
        "run",
        "--sensor",
        "resistance+temperature",
        "--goal",
        goals,
        "--tolerance",
        tolerance,
        "--json",
        "run.json",
        // A loaded machine's QEMU answers late, not never.
        "--timeout-ms",
        "3000",
        "--port",
    ];
    let flash = |port: &str| {
        let out = ok(&sma_qemu(
            &dir,
            &[
                "flash",
                "--timeout-ms",
                "3000",
                "--policy",
                "small.json",
                "--port",
                port,
            ],
        ));
        assert!(out.contains("verified, active: slot A"), "{out}");
    };
    let run = |port: &str, args: &[&str]| {
        let mut all = args.to_vec();
        all.push(port);
        let o = sma_qemu(&dir, &all);
        println!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        o
    };

    // With a position channel on the external wire: the device closes its
    // loop on the estimate, and `sma run` reads the position sensor after
    // each goal and reports its error beside the estimate's.
    {
        let vd = VirtualDaq::start_with(&["--preset", "flexinol", "--time-scale", "1"]);
        let (port, _processes) = start(&dir, &vd.port);
        flash(&port);
        assert!(run(&port, &sensed).status.success());
        for g in sensed_goals(&dir, 3, tol, "resistance+temperature") {
            let goal = g["goal_pct"].as_f64().expect("goal");
            let measured = g["measured_final_pct"].as_f64().expect("measured");
            let off = g["measured_error_pct"].as_f64().expect("measured error");
            assert!((measured - goal - off).abs() < 1e-4, "{g}");
            // A two-point map on a wire of another family: the estimate is
            // off by tenths (0.32 % seen after a cooling move), not lost
            // (a third of the stroke).
            assert!(off.abs() < 1.0, "{g}");
            assert_eq!(g["measured_reached"], off.abs() <= tol, "{g}");
        }
    }

    // The same wire without its position transducer (its samples' strain
    // NaN): a run on the position is refused before anything moves, and the
    // sensed run still reaches every goal by the estimate. A device that
    // read its position channel would see no strain, or 0 % from the raw
    // count, and reach none of them.
    let vd =
        VirtualDaq::start_with(&["--preset", "flexinol", "--time-scale", "1", "--no-position"]);
    // A rig of its own: QEMU's sockets and output in a folder of their own.
    let second = dir.join("no-position");
    std::fs::create_dir(&second).expect("a folder for the second rig");
    let (port, processes) = start(&second, &vd.port);
    flash(&port);
    let o = run(
        &port,
        &["run", "--goal", "1.6", "--timeout-ms", "3000", "--port"],
    );
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("refused RunToGoal: Unsupported"), "{err}");
    assert!(run(&port, &sensed).status.success());
    for g in sensed_goals(&dir, 3, tol, "resistance+temperature") {
        assert!(g["measured_final_pct"].is_null(), "{g}");
        assert!(g["measured_reached"].is_null(), "{g}");
    }
    drop(processes);
}

//! Hardware in the loop in QEMU: the mps2-an386 firmware built with its
//! wire not on the chip but on its second UART, there `sma virtual-daq
//! --preset flexinol` (a wire of another family than the learner's model),
//! spoken to with the DAQ protocol. The host drives the firmware on the
//! first UART as on every board: `sma flash`, then `sma run` of several
//! goals by the firmware's own lookup. Then the external device goes away
//! and the firmware's interlocks must act.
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
    (port.display().to_string(), p)
}

fn spawn(mut c: std::process::Command, what: &str) -> Child {
    c.spawn().unwrap_or_else(|e| panic!("{what} starts: {e}"))
}

#[test]
#[ignore = "needs the firmware build, qemu-system-arm and socat (scripts/test.sh runs it)"]
fn the_firmware_runs_goals_on_a_virtual_device_on_its_second_uart() {
    let dir = common::workdir("hil", "flexinol");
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

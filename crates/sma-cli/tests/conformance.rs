//! `sma conformance` as a process on a real pty: every check passes
//! against `sma virtual-daq` (with and without `--allow-power`) and
//! against the QEMU firmware; each deliberately broken device
//! (`conformance/broken.rs`) fails exactly the check of the promise it
//! breaks, and passes the others. The JSON report's shape is checked, and
//! its names, in order, are those of the table in `docs/protocol.md`
//! ("Building your own device").

#[path = "conformance/broken.rs"]
mod broken;
mod common;

use broken::{Broken, Fault};
use common::virtual_daq::VirtualDaq;

use std::collections::BTreeMap;
use std::path::Path;

/// The checks of a run: name → (result, evidence), in order, from the
/// JSON report (checked for its shape on the way), and the exit code.
fn run(dir: &Path, port: &str, power: bool) -> (Vec<(String, String, String)>, Option<i32>) {
    run_with(dir, port, power, &[])
}

/// [`run`] with more arguments.
fn run_with(
    dir: &Path,
    port: &str,
    power: bool,
    extra: &[&str],
) -> (Vec<(String, String, String)>, Option<i32>) {
    let mut args = vec!["conformance", "--port", port, "--json", "c.json"];
    args.extend_from_slice(extra);
    if power {
        args.push("--allow-power");
    }
    let out = common::sma(dir, &args);
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let json = common::json(&dir.join("c.json"));
    let checks = json["checks"].as_array().expect("checks");
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(
        lines.len(),
        checks.len() + 1,
        "one line a check and a summary: {stdout}"
    );
    let mut got = Vec::new();
    for (c, line) in checks.iter().zip(&lines) {
        for key in ["name", "promise", "section", "result", "evidence"] {
            assert!(
                c[key].as_str().is_some_and(|s| !s.is_empty()),
                "{key} of {c}"
            );
        }
        let (name, result) = (c["name"].as_str().unwrap(), c["result"].as_str().unwrap());
        assert!(["pass", "fail", "skip"].contains(&result), "{c}");
        assert!(
            line.starts_with(&format!("{} {name}: ", result.to_uppercase())),
            "{line}"
        );
        got.push((
            name.to_string(),
            result.to_string(),
            c["evidence"].as_str().unwrap().to_string(),
        ));
    }
    let count = |r: &str| got.iter().filter(|(_, x, _)| x == r).count();
    let summary = &json["summary"];
    assert_eq!(summary["passed"], count("pass"));
    assert_eq!(summary["failed"], count("fail"));
    assert_eq!(summary["skipped"], count("skip"));
    assert_eq!(json["allow_power"], power);
    assert!(
        lines[lines.len() - 1].contains(&format!(
            "{} passed, {} failed, {} skipped of {} checks",
            count("pass"),
            count("fail"),
            count("skip"),
            got.len()
        )),
        "{stdout}"
    );
    assert_eq!(
        got.iter().map(|(n, _, _)| n.as_str()).collect::<Vec<_>>(),
        doc_names(),
        "the report's checks are the table's, in its order"
    );
    (got, out.status.code())
}

/// The checks named in `docs/protocol.md`'s table, in order.
fn doc_names() -> Vec<String> {
    let doc = include_str!("../../../docs/protocol.md");
    let section = doc
        .split("## Building your own device")
        .nth(1)
        .expect("the section");
    section
        .lines()
        .filter_map(|l| l.strip_prefix("| `"))
        .filter_map(|l| l.split_once('`').map(|(n, _)| n.to_string()))
        .collect()
}

/// Those of `checks` that did not pass: name → (result, evidence).
fn not_passed(checks: &[(String, String, String)]) -> BTreeMap<&str, (&str, &str)> {
    checks
        .iter()
        .filter(|(_, r, _)| r != "pass")
        .map(|(n, r, e)| (n.as_str(), (r.as_str(), e.as_str())))
        .collect()
}

#[test]
fn the_virtual_device_passes_every_check_without_power_skipping_those_that_drive_current() {
    let dir = common::workdir("conformance", "virtual");
    let dev = VirtualDaq::start("1000");
    let (checks, code) = run(&dir, &dev.port, false);
    assert_eq!(code, Some(0));
    let skipped = not_passed(&checks);
    for (name, (result, evidence)) in &skipped {
        assert_eq!(*result, "skip", "{name}: {evidence}");
        assert!(evidence.contains("--allow-power"), "{name}: {evidence}");
    }
    assert_eq!(
        skipped.keys().copied().collect::<Vec<_>>(),
        [
            "over-temperature-latch",
            "over-temperature-trip",
            "run-bad-value",
            "set-voltage-clamped",
            "standalone-fast",
            "standalone-plain"
        ]
    );
}

#[test]
fn the_virtual_device_passes_every_check_with_power() {
    let dir = common::workdir("conformance", "virtual-power");
    let dev = VirtualDaq::start("1000");
    let (checks, code) = run(&dir, &dev.port, true);
    assert!(not_passed(&checks).is_empty(), "{:?}", not_passed(&checks));
    assert_eq!(code, Some(0));
    // Left at 0 V: a host connecting now reads no voltage.
    assert_eq!(common::voltage_at_connect(&dev, &dir, &[]), 0.0);
}

/// `fault`'s device fails exactly `failing` (each named with its
/// evidence) and `skipped` are skipped; every other check passes; the
/// exit code says so.
fn broken(fault: Fault, failing: &[&str], skipped: &[&str]) {
    let dir = common::workdir("conformance", &format!("{fault:?}"));
    let dev = Broken::start(fault);
    let (checks, code) = run(&dir, &dev.path, true);
    let bad = not_passed(&checks);
    let fails: Vec<&str> = bad
        .iter()
        .filter(|(_, (r, _))| *r == "fail")
        .map(|(n, _)| *n)
        .collect();
    let skips: Vec<&str> = bad
        .iter()
        .filter(|(_, (r, _))| *r == "skip")
        .map(|(n, _)| *n)
        .collect();
    assert_eq!(fails, failing, "{fault:?}: {bad:#?}");
    assert_eq!(skips, skipped, "{fault:?}: {bad:#?}");
    let expected = if failing.is_empty() { 0 } else { 1 };
    assert_eq!(
        code,
        Some(expected),
        "{fault:?}: a failed check fails the command"
    );
}

#[test]
fn the_reference_device_in_the_fixture_passes_every_check() {
    broken(Fault::None, &[], &[]);
}

#[test]
fn a_device_without_a_watchdog_is_named() {
    // Its latch cannot be checked: it never trips.
    broken(Fault::WatchdogOff, &["watchdog-trip"], &["watchdog-latch"]);
}

#[test]
fn a_device_that_accepts_limits_above_its_ceilings_or_out_of_range_is_named() {
    broken(
        Fault::AcceptsBadLimits,
        &["limits-above-ceilings", "limits-out-of-range"],
        &[],
    );
}

#[test]
fn a_device_whose_stream_runs_at_half_the_rate_is_named() {
    broken(Fault::HalfRateStream, &["stream-samples"], &[]);
}

#[test]
fn a_device_whose_old_stream_goes_on_after_a_new_start_is_named() {
    broken(Fault::StreamGoesOn, &["stream-restart"], &[]);
}

#[test]
fn a_device_that_drops_stream_samples_but_counts_them_passes() {
    // What failed CI once: the QEMU firmware on a loaded machine drops
    // samples from its full queue, and a restarted stream's first sample
    // to arrive is not counter 0.
    broken(Fault::DropsStreamSamples, &[], &[]);
}

#[test]
fn a_device_whose_over_temperature_latch_clears_itself_is_named() {
    broken(Fault::LatchClearsOnLimits, &["over-temperature-latch"], &[]);
}

#[test]
fn a_device_that_keeps_a_transfer_a_new_host_cut_is_named() {
    broken(Fault::KeepsCutTransfer, &["table-cut"], &[]);
}

#[test]
fn a_device_with_big_endian_crcs_fails_the_handshake_and_nothing_else_runs() {
    let dir = common::workdir("conformance", "crc");
    let dev = Broken::start(Fault::BigEndianCrc);
    let (checks, code) = run(&dir, &dev.path, true);
    assert_eq!(code, Some(1));
    assert_eq!(
        (checks[0].0.as_str(), checks[0].1.as_str()),
        ("hello", "fail")
    );
    assert!(
        checks[0].2.contains("CRC"),
        "the evidence names the CRC: {}",
        checks[0].2
    );
    assert!(
        checks[1..]
            .iter()
            .all(|(_, r, e)| r == "skip" && e.contains("no handshake")),
        "{checks:?}"
    );
}

#[test]
#[ignore = "needs the firmware build, qemu-system-arm and socat (scripts/test.sh runs it)"]
fn the_qemu_firmware_passes_every_check() {
    let dir = common::workdir("conformance", "qemu");
    let board = common::qemu::Board::start(common::qemu::MPS2, &dir);
    // A 3 s watchdog, as every session with a QEMU board has
    // (`common::sma_qemu`): a loaded machine can stall the guest for over
    // a second while the suite feeds it.
    let (checks, code) = run_with(&dir, &board.port, true, &["--watchdog-ms", "3000"]);
    assert!(not_passed(&checks).is_empty(), "{:?}", not_passed(&checks));
    assert_eq!(code, Some(0));
}

#[test]
fn ctrl_c_leaves_the_device_at_0_v_with_nothing_latched() {
    let dir = common::workdir("conformance", "interrupt");
    let dev = VirtualDaq::start("1000");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_sma"))
        .current_dir(&dir)
        .args(["conformance", "--port", &dev.port, "--allow-power"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("sma runs");
    // The suite takes over 5 s; after 2.5 s it is in the watchdog checks
    // (a voltage applied, or a watchdog it starves on purpose).
    std::thread::sleep(std::time::Duration::from_millis(2500));
    std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill");
    let out = child.wait_with_output().expect("exits");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(130), "{stdout}");
    assert!(stdout.contains("stopped early: interrupted"), "{stdout}");
    // A session refuses a device with a fault latched: this one starts,
    // and reads 0 V.
    assert_eq!(common::voltage_at_connect(&dev, &dir, &[]), 0.0);
}

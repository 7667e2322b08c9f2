//! The firmware in QEMU, on two machines: `mps2-an386` (a Cortex-M4 with a
//! CMSDK UART) and `netduinoplus2` (an STM32F405, the firmware's STM32
//! USART driver). On each, the semihosting self-test, and the serial
//! firmware end to end: its UART on a host pseudo-terminal (QEMU's Unix
//! socket bridged by socat), then `sma flash`, `sma test --port`,
//! `sma run`, and a transfer that must be refused.
//!
//! Needs the firmware built (`cargo build --release` in each QEMU board's
//! folder, `firmware/boards/*`), `qemu-system-arm` and `socat`, so every
//! test is `#[ignore]`d: reported as ignored, never as passed, where they
//! are missing. `scripts/test.sh` provides all three, sets `SMA_FIRMWARE`
//! to the directory of the ELF files (the firmware workspace's one target
//! directory, where every board's binaries have names of their own) and
//! runs the ignored tests.

mod common;
use common::qemu::{Board, MPS2, Machine, NETDUINO, firmware, qemu};
use common::sma_qemu;
use common::{ok, sma};

use std::path::{Path, PathBuf};

fn workdir(name: &str) -> common::Scratch {
    common::workdir("firmware", name)
}

/// A learned default policy (±0.05 %, fast moves: `sma learn`'s default),
/// exported as a binary table (47,664 bytes: it fits a 64 KiB slot).
fn default_policy(dir: &Path) -> (PathBuf, PathBuf) {
    // Learned once per test process (a debug-build `sma learn` of a
    // million episodes is the slowest step of these tests), then copied.
    static LEARNED: std::sync::OnceLock<(Vec<u8>, Vec<u8>)> = std::sync::OnceLock::new();
    let (json, bin) = LEARNED.get_or_init(|| {
        common::sma_ok(dir, "learn --quiet --out policy.json --eval-cases 0");
        ok(&sma(
            dir,
            &["export", "--policy", "policy.json", "--out", "policy.bin"],
        ));
        let read = |f: &str| std::fs::read(dir.join(f)).expect(f);
        (read("policy.json"), read("policy.bin"))
    });
    std::fs::write(dir.join("policy.json"), json).expect("policy.json");
    std::fs::write(dir.join("policy.bin"), bin).expect("policy.bin");
    let bin = std::fs::read(dir.join("policy.bin")).expect("policy.bin");
    assert_eq!(bin[10] & 4, 4, "the default policy's table is a fast one");
    assert!(bin.len() <= 64 * 1024 - 16, "{} bytes", bin.len());
    (dir.join("policy.json"), dir.join("policy.bin"))
}

/// A learned policy of six goals (about 31 kB as a table, for the 64 KiB
/// slots of the STM32 board), exported as a binary table.
fn small_policy(dir: &Path) -> (PathBuf, PathBuf) {
    ok(&sma(
        dir,
        &common::words(
            "learn --quiet --out small.json --eval-cases 0 --goals 0.5,0.8,1.3,1.6,2.2,2.9",
        ),
    ));
    ok(&sma(
        dir,
        &["export", "--policy", "small.json", "--out", "small.bin"],
    ));
    (dir.join("small.json"), dir.join("small.bin"))
}

/// Runs the self-test of `machine` with `table` loaded at slot A, or
/// none; its output and whether it passed.
fn selftest(machine: Machine, table: Option<&Path>) -> (String, bool) {
    let mut c = qemu(machine, &firmware().join(machine.selftest));
    c.args(["-serial", "none", "-icount", "shift=0"]);
    if let Some(table) = table {
        c.arg("-device").arg(format!(
            "loader,file={},addr={}",
            table.display(),
            machine.slot_a
        ));
    }
    let o = c.output().expect("qemu runs");
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    println!("{out}{}", String::from_utf8_lossy(&o.stderr));
    (out, o.status.success())
}

/// The figures of the self-test's `settle:` line: mean, p95 and max
/// settling time (s), the peak temperature and the cutoff (°C), and the
/// goals within the tolerance of all goals.
fn settle_line(out: &str) -> ([f64; 5], (u32, u32)) {
    let line = out
        .lines()
        .find(|l| l.starts_with("selftest: settle: "))
        .unwrap_or_else(|| panic!("no settle line: {out}"));
    let numbers: Vec<f64> = line
        .split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .filter_map(|w| w.trim_matches('.').parse().ok())
        .collect();
    // mean, p95 (95 is a number too), max, peak, cutoff, within, goals, tolerance
    assert_eq!(numbers.len(), 9, "{line}: {numbers:?}");
    let n = &numbers;
    ([n[0], n[2], n[3], n[4], n[5]], (n[6] as u32, n[7] as u32))
}

/// The fast default table on the device: every goal within ±0.05 %, and
/// the settling times and the peak temperature the on-chip wire showed.
fn assert_fast_targets(out: &str) {
    let ([mean_s, p95_s, max_s, peak_c, cutoff_c], (within, goals)) = settle_line(out);
    println!("settle mean {mean_s} s, p95 {p95_s} s, max {max_s} s; peak {peak_c} °C");
    assert_eq!((within, goals), (24, 24), "{out}");
    assert!(out.contains("within ±0.050 %"), "{out}");
    assert!(mean_s <= 3.0, "mean settle {mean_s} s: {out}");
    assert!(p95_s <= 6.0, "p95 settle {p95_s} s: {out}");
    assert!(max_s >= p95_s, "{out}");
    assert!(
        peak_c < cutoff_c,
        "peak {peak_c} °C, cutoff {cutoff_c} °C: {out}"
    );
    // Each goal's line, with its settling time.
    assert_eq!(out.matches(" %: settle ").count(), 24, "{out}");
}

/// The self-test of `machine` with the default policy's table in slot A:
/// it passes, every goal within ±0.05 % and the fast targets. Then without
/// a table: it fails; its output.
fn selftest_passes_with_the_default_table(machine: Machine, name: &str) -> String {
    let dir = workdir(name);
    // The default policy: its image fits a 64 KiB slot.
    let (_, bin) = default_policy(&dir);
    let (out, passed) = selftest(machine, Some(&bin));
    assert!(passed, "self-test failed: {out}");
    assert!(out.contains("selftest: PASS"), "{out}");
    assert!(
        out.contains("24/24 goals reached within +-0.050 %"),
        "{out}"
    );
    assert!(out.contains("selftest: cost: lookup "), "{out}");
    assert_fast_targets(&out);

    // Without a table it fails.
    let (out, passed) = selftest(machine, None);
    assert!(!passed, "{out}");
    out
}

#[test]
#[ignore = "needs the firmware build and qemu-system-arm (scripts/test.sh runs it)"]
fn the_self_test_reaches_every_goal_from_a_loaded_table() {
    let out = selftest_passes_with_the_default_table(MPS2, "selftest");
    // Without a table, it says why.
    assert!(out.contains("no valid policy table"), "{out}");
}

/// A table that carries a sensing map (flag bit 4): the self-test gives
/// one estimate's cost and runs the goals again on the estimate (its
/// model, here with a resistance 15 % lower austenitic, as the wire),
/// within the control step's budget of 180,000 instructions.
#[test]
#[ignore = "needs the firmware build and qemu-system-arm (scripts/test.sh runs it)"]
fn the_self_test_runs_sensed_goals_from_a_table_with_a_map() {
    let dir = workdir("sensed-selftest");
    let (json, _) = default_policy(&dir);
    let mut p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("policy")).expect("json");
    let model = &mut p["metadata"]["model"];
    model["physics"]["austenite_resistance_ratio"] = 0.85.into();
    model["physics"]["resistance_tc_per_c"] = 0.0.into();
    let ohm = model["wire"]["resistance_ohm"].as_f64().expect("ohm");
    let h = model["tanh"]["h"].as_f64().expect("h");
    // ε = h ξ and x = R / R_M − 1 = −0.15 ξ: ε = −(h / 0.15) x.
    let c = serde_json::json!([0.0, -h / 0.15, 0.0, 0.0, 0.0, 0.0]);
    p["metadata"]["sensing"] = serde_json::json!({
        "sensor": "resistance+temperature",
        "calibration": "two-point",
        "estimator": {
            "input": "thermocouple", "reference_ohm": ohm, "tc_per_c": 0.0,
            "ambient_c": 20.0, "conductance_w_per_k": 0.05,
            "heating": c, "cooling": c, "rest_strain": 0.0
        },
        "rms_pct": null,
        "points": 2
    });
    std::fs::write(dir.join("sensed.json"), p.to_string()).expect("write");
    ok(&sma(
        &dir,
        &["export", "--policy", "sensed.json", "--out", "sensed.bin"],
    ));
    let (out, passed) = selftest(MPS2, Some(&dir.join("sensed.bin")));
    assert!(passed, "self-test failed: {out}");
    let estimate = out
        .lines()
        .find(|l| l.starts_with("selftest: estimate: the strain"))
        .unwrap_or_else(|| panic!("no estimate line: {out}"));
    let insns = number_after(estimate, "resistance+temperature), ");
    assert!(insns > 0.0 && insns < 10_000.0, "{estimate}");
    let sensed = out
        .lines()
        .find(|l| l.starts_with("selftest: sensed runs"))
        .unwrap_or_else(|| panic!("no sensed runs line: {out}"));
    // The budget of a control step, 180,000 instructions (1 ms at the
    // NUCLEO's 180 MHz): on average and for the costliest poll. The
    // costliest decision (its polls at one device time together: the delay
    // from the sample to the drive) is printed, not held to the budget.
    assert!(
        number_after(sensed, "control step ") <= 180_000.0,
        "{sensed}"
    );
    assert!(
        number_after(sensed, "costliest step ") <= 180_000.0,
        "{sensed}"
    );
    assert!(
        number_after(sensed, "costliest decision ") > 0.0,
        "{sensed}"
    );
}

/// The number after `key` in `line` (digits and a point).
fn number_after(line: &str, key: &str) -> f64 {
    let at = line.find(key).unwrap_or_else(|| panic!("{key}: {line}")) + key.len();
    line[at..]
        .split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .find(|w| !w.is_empty())
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("{key}: {line}"))
}

/// A table from `sma adapt` on each realistic preset carries that wire's
/// fitted model (a reversible slope against the transformation, a
/// phase-dependent resistance, latent heat): on the on-chip wire, which is
/// not that model, the twin's inverses are at their costliest. Each
/// control step (one poll) stays within the budget of 180,000 instructions
/// (1 ms at the NUCLEO's 180 MHz), on average and at the costliest; the
/// decision's polls together are printed (firmware/README.md gives them).
#[test]
#[ignore = "needs the firmware build and qemu-system-arm (scripts/test.sh runs it)"]
fn an_adapted_tables_control_steps_keep_the_budget_on_the_self_test() {
    for preset in ["flexinol", "dynalloy"] {
        let dir = workdir(&format!("adapt-budget-{preset}"));
        ok(&sma(
            &dir,
            &[
                "adapt",
                "--rig",
                preset,
                "--episodes",
                "100000",
                "--test-cases",
                "6",
                "--max-iterations",
                "1",
                "--quiet",
                "--out",
                "adapt.json",
            ],
        ));
        ok(&sma(
            &dir,
            &["export", "--policy", "adapt.json", "--out", "adapt.bin"],
        ));
        let (out, passed) = selftest(MPS2, Some(&dir.join("adapt.bin")));
        assert!(passed, "{preset}: self-test failed: {out}");
        let cost = out
            .lines()
            .find(|l| l.starts_with("selftest: cost: lookup "))
            .unwrap_or_else(|| panic!("{preset}: no cost line: {out}"));
        let decision = out
            .lines()
            .find(|l| l.starts_with("selftest: decision: "))
            .unwrap_or_else(|| panic!("{preset}: no decision line: {out}"));
        println!("{preset}: {cost}\n{preset}: {decision}");
        let average = number_after(cost, "control step of a run ");
        let without = number_after(cost, "), ");
        let costliest = number_after(cost, "costliest step ");
        assert!(average > without && without > 0.0, "{preset}: {cost}");
        assert!(without <= 180_000.0, "{preset}: {cost}");
        assert!(costliest <= 180_000.0, "{preset}: {cost}");
        // A decision's polls together cost at least its costliest poll.
        assert!(
            number_after(decision, "device time) ") >= costliest,
            "{preset}: {decision}"
        );
    }
}

/// The same self-test on QEMU's STM32F405, its table in SRAM slot A.
#[test]
#[ignore = "needs the firmware build and qemu-system-arm (scripts/test.sh runs it)"]
fn the_stm32_self_test_reaches_every_goal_from_a_loaded_table() {
    let out = selftest_passes_with_the_default_table(NETDUINO, "selftest-stm32");
    assert!(
        out.contains("no valid policy table") && out.contains("addr=0x20000000"),
        "{out}"
    );
}

/// The attacks of the safety issue against the firmware over its UART:
/// the same guarantees as `sma virtual-daq` (`tests/hostile.rs`).
#[test]
#[ignore = "needs the firmware build and qemu-system-arm (scripts/test.sh runs it)"]
fn the_firmware_keeps_its_safety_against_a_hostile_host() {
    let dir = workdir("hostile");
    let board = Board::start(MPS2, &dir);
    common::hostile::attack(&board.port);
}

/// The same attacks against the STM32 board, through its USART driver.
#[test]
#[ignore = "needs the firmware build and qemu-system-arm (scripts/test.sh runs it)"]
fn the_stm32_firmware_keeps_its_safety_against_a_hostile_host() {
    let dir = workdir("hostile-stm32");
    let board = Board::start(NETDUINO, &dir);
    common::hostile::attack(&board.port);
}

/// The session both boards' end-to-end tests start with: `json` flashed
/// into slot A as generation 1, `sma test --port` with the host in the loop
/// (every case within the table's ±0.05 %, its fast moves as `Move`s), then
/// `sma run` of six goals in a row by the firmware's own lookup, each
/// within ±0.05 %, settling within the fast targets.
fn flash_test_and_run(dir: &Path, port: &str, json: &str) {
    let out = ok(&sma_qemu(dir, &["flash", "--policy", json, "--port", port]));
    println!("{out}");
    assert!(
        out.contains("verified, active: slot A generation 1"),
        "{out}"
    );

    // The host in the loop: sma test drives the firmware's wire.
    ok(&sma_qemu(
        dir,
        &[
            "test",
            "--port",
            port,
            "--policy",
            json,
            "--goals",
            "0.5,1.6,2.9",
            "--initial",
            "0.2,3.1",
            "--json",
            "test.json",
            "--quiet",
        ],
    ));
    let r = common::json(&dir.join("test.json"));
    println!(
        "sma test --port: success {} mean actions {}",
        r["success_rate"], r["mean_actions"]
    );
    assert_eq!(r["success_rate"], 1.0, "{r}");
    assert_eq!(r["tolerance_pct"], 0.05, "{r}");
    for c in r["cases"].as_array().expect("cases") {
        assert!(c["settle_s"].as_f64().is_some(), "{c}");
    }
    // From each case's first move on the device's clock: the host's round
    // trips (device seconds at QEMU's time scale) are not the wire's.
    let mean = r["mean_settle_s"].as_f64().expect("mean settle");
    println!(
        "sma test --port: settle mean {mean} s, p95 {}",
        r["p95_settle_s"]
    );
    assert!(mean > 0.0 && mean <= 3.0, "{r}");

    // No host in the loop: the firmware's own lookup, goal after goal,
    // each from where the last left the wire; the samples it streams give
    // each goal's settling time and the peak temperature.
    let out = ok(&sma_qemu(
        dir,
        &[
            "run",
            "--port",
            port,
            "--goal",
            "2.2,0.8,1.6,2.9,0.5,1.3",
            "--json",
            "run.json",
        ],
    ));
    println!("{out}");
    let r = common::json(&dir.join("run.json"));
    assert_eq!(r["reached"], true, "{r}");
    let goals = r["goals"].as_array().expect("goals");
    assert_eq!(goals.len(), 6, "{r}");
    let cutoff_c = r["max_temperature_c"].as_f64().expect("cutoff");
    for g in goals {
        assert_eq!(g["reached"], true, "{g}");
        assert!(
            g["error_pct"].as_f64().expect("error").abs() <= 0.05 + 1e-6,
            "{g}"
        );
        assert!(g["settle_s"].as_f64().is_some(), "{g}");
        let peak = g["peak_temperature_c"].as_f64().expect("peak");
        assert!(peak < cutoff_c, "peak {peak} °C, cutoff {cutoff_c} °C: {g}");
    }
    let mean = r["mean_settle_s"].as_f64().expect("mean");
    println!(
        "sma run: settle mean {mean} s, p95 {} s, max {} s",
        r["p95_settle_s"], r["max_settle_s"]
    );
    // The run's start is the device's (`started_us`); a QEMU board's stream
    // can lose samples (its clock jumps to each one faster than the pty
    // carries them), which only makes a settling time late: these are upper
    // bounds, and the targets hold for them.
    assert!(mean > 0.0 && mean <= 3.0, "{r}");
    let p95 = r["p95_settle_s"].as_f64().expect("p95");
    assert!(p95 <= 6.0, "{r}");
}

/// `sma flash` with the words of `flash` (in `dir`, on the board at
/// `port`) refused (exit 1, every one of `why` in its message); then the
/// table in force (`slot`) still reaches a goal.
fn refused_and_still_runs(dir: &Path, port: &str, flash: &str, why: &[&str], slot: &str) {
    let o = sma_qemu(dir, &common::words(flash));
    let err = String::from_utf8_lossy(&o.stderr);
    println!("{err}");
    assert_eq!(o.status.code(), Some(1), "{err}");
    for w in why {
        assert!(err.contains(w), "{w:?} not in: {err}");
    }
    let out = ok(&sma_qemu(dir, &["run", "--port", port, "--goal", "1.3"]));
    assert!(out.contains("reached") && out.contains(slot), "{out}");
}

#[test]
#[ignore = "needs the firmware build and qemu-system-arm (scripts/test.sh runs it)"]
fn flash_test_and_run_on_the_firmware_over_its_uart() {
    let dir = workdir("e2e");
    let (json, _) = default_policy(&dir);
    let json = json.to_str().expect("utf-8 path");
    let board = Board::start(MPS2, &dir);
    let port = board.port.as_str();

    flash_test_and_run(&dir, port, json);

    // A corrupted transfer is refused and the old table still works.
    let flash = format!("flash --policy {json} --port {port} --corrupt-byte 5000 --quiet");
    refused_and_still_runs(
        &dir,
        port,
        &flash,
        &["BadTable", "active: slot A generation 1"],
        "slot A generation 1",
    );
}

#[test]
#[ignore = "needs the firmware build and qemu-system-arm (scripts/test.sh runs it)"]
fn adapt_runs_through_the_firmware_and_its_result_flashes_and_runs() {
    let dir = workdir("adapt");
    let board = Board::start(MPS2, &dir);
    let port = board.port.as_str();
    // The record, a short learn and a rig test, all on the firmware's wire.
    // The device clock runs at 1000× wall time while it waits for the host,
    // so each millisecond of host latency costs a device second: on a
    // loaded machine the 885 s record takes several times that, and the
    // budget leaves room for it (what is checked is that it is kept).
    ok(&sma_qemu(
        &dir,
        &[
            "adapt",
            "--port",
            port,
            "--budget-s",
            "30000",
            "--episodes",
            "20000",
            "--test-cases",
            "6",
            "--max-iterations",
            "1",
            "--out",
            "policy.json",
            "--json",
            "adapt.json",
            "--quiet",
        ],
    ));
    let s = common::json(&dir.join("adapt.json"));
    let rig_time = s["rig_time_s"].as_f64().expect("rig_time_s");
    assert!(rig_time > 885.0 && rig_time <= 30000.0, "{s}");
    assert_eq!(s["iterations"].as_u64(), Some(1), "{s}");
    // The adapted policy, flashed and run by the firmware alone.
    let out = ok(&sma_qemu(
        &dir,
        &["flash", "--policy", "policy.json", "--port", port],
    ));
    assert!(out.contains("verified, active"), "{out}");
    let out = ok(&sma_qemu(
        &dir,
        &["run", "--port", port, "--goal", "1.8", "--json", "run.json"],
    ));
    println!("{out}");
    let r = common::json(&dir.join("run.json"));
    assert_eq!(r["reached"], true, "{r}");
}

/// The serial firmware on QEMU's STM32F405 through the firmware's STM32
/// USART driver: a small table flashed into SRAM slot A, the host in the
/// loop, the firmware's own runs, a second table into slot B, and a table
/// too large for a 64 KiB slot refused with the old one still active.
#[test]
#[ignore = "needs the firmware build and qemu-system-arm (scripts/test.sh runs it)"]
fn flash_test_and_run_on_the_stm32_firmware_over_its_usart() {
    let dir = workdir("e2e-stm32");
    let (json, _) = small_policy(&dir);
    let json = json.to_str().expect("utf-8 path");
    let board = Board::start(NETDUINO, &dir);
    let port = board.port.as_str();

    flash_test_and_run(&dir, port, json);

    // The next table goes to the other slot and wins.
    let out = ok(&sma_qemu(
        &dir,
        &["flash", "--policy", json, "--port", port],
    ));
    assert!(
        out.contains("verified, active: slot B generation 2"),
        "{out}"
    );

    // A table of the default grid whose rows all differ (a short learn with
    // its entries scrambled: only its size matters, about 210 kB) does not
    // fit a 64 KiB slot: refused, and the table in force still runs.
    common::sma_ok(
        &dir,
        "learn --quiet --out short.json --eval-cases 0 --episodes 1000",
    );
    let mut big = common::json(&dir.join("short.json"));
    let actions = big["action_voltages_v"].as_array().expect("actions").len();
    for (i, a) in big["table"]
        .as_array_mut()
        .expect("table")
        .iter_mut()
        .enumerate()
    {
        // A multiplicative hash: no two rows alike (an arithmetic
        // progression would repeat rows and compress).
        let h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
        *a = serde_json::json!(h % actions as u64);
    }
    std::fs::write(dir.join("big.json"), big.to_string()).expect("write big.json");
    refused_and_still_runs(
        &dir,
        port,
        &format!("flash --policy big.json --port {port} --quiet"),
        &["does not fit the device's slots"],
        "slot B generation 2",
    );
}

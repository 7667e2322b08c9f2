//! `sma adapt` as a process, on wires that are not the learner's model:
//! the in-process Flexinol preset (`--rig`) and `sma virtual-daq --preset
//! dynalloy` over a pseudo-terminal (`--port`).

mod common;

use common::virtual_daq::VirtualDaq;
use common::{json, ok, sma, workdir};

/// Short learning and few test cases: the workflow, not its figures
/// (docs/sim-to-real.md has those, from full runs).
const QUICK: &[&str] = &["--episodes", "20000", "--test-cases", "6", "--quiet"];

fn adapt(dir: &std::path::Path, rig: &[&str], extra: &[&str]) -> std::process::Output {
    let mut args = vec!["adapt"];
    args.extend_from_slice(rig);
    args.extend_from_slice(QUICK);
    args.extend_from_slice(extra);
    sma(dir, &args)
}

/// [`adapt`] with the words of `flags`, which must succeed, its summary
/// written to `summary`: that summary.
fn adapted(dir: &std::path::Path, rig: &[&str], flags: &str, summary: &str) -> serde_json::Value {
    let flags = format!("{flags} --json {summary}");
    ok(&adapt(dir, rig, &common::words(&flags)));
    json(&dir.join(summary))
}

#[test]
fn adapt_stays_within_its_budget_and_writes_a_policy_that_tests() {
    let dir = workdir("adapt", "rig");
    let out = adapt(
        &dir,
        &["--rig", "flexinol"],
        &common::words(
            "--budget-s 2400 --out p.json --json s.json --log a.mcap --max-iterations 2",
        ),
    );
    let text = ok(&out);
    assert!(text.contains("adapt: iteration 1:"), "{text}");
    let s = json(&dir.join("s.json"));
    let rig_time = s["rig_time_s"].as_f64().expect("rig_time_s");
    assert!(
        rig_time > 885.0 && rig_time <= 2400.0,
        "rig time {rig_time}"
    );
    assert!(s["rig_actions"].as_u64().expect("rig_actions") > 0);
    assert!(s["iterations"].as_u64().expect("iterations") >= 1);
    let rate = s["rig_success_rate"].as_f64().expect("rig_success_rate");
    assert!((0.0..=1.0).contains(&rate));
    assert_eq!(s["tolerance_pct"].as_f64(), Some(0.05));
    // The policy is a policy: sma test runs it on the same wire.
    let t = ok(&sma(
        &dir,
        &[
            "test", "--rig", "flexinol", "--policy", "p.json", "--cases", "20", "--quiet",
        ],
    ));
    assert!(t.contains("of 20 cases within ±0.05 %"), "{t}");
    // One log with the record and the test cases: its samples cover the rig time.
    let log = std::fs::metadata(dir.join("a.mcap")).expect("log written");
    assert!(log.len() > 10_000, "{} bytes", log.len());
    let plot = sma(
        &dir,
        &["plot", "a.mcap", "--kind", "time-history", "--out", "h.svg"],
    );
    ok(&plot);
}

#[test]
fn a_budget_below_the_record_is_refused_before_any_rig_time() {
    let dir = workdir("adapt", "budget");
    let out = adapt(&dir, &["--rig", "flexinol"], &["--budget-s", "300"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--budget-s 300"), "{err}");
    assert!(!dir.join("policy.json").exists());
}

#[test]
fn an_interrupted_session_resumes_where_it_stopped() {
    let dir = workdir("adapt", "resume");
    let dynalloy = ["--rig", "dynalloy"];
    let one = adapted(
        &dir,
        &dynalloy,
        "--budget-s 3000 --max-iterations 1",
        "1.json",
    );
    // The iteration's learning is `sma learn` on the fitted wire, with the
    // session's tolerance, seed and episodes: the same policy, byte for byte.
    ok(&sma(
        &dir,
        &common::words(
            "--config policy.json.adapt/fitted-1.toml learn --seed 1 --tolerance 0.05 \
             --episodes 20000 --eval-cases 0 --quiet --out learned.json",
        ),
    ));
    assert!(
        std::fs::read(dir.join("learned.json")).expect("learned")
            == std::fs::read(dir.join("policy.json.adapt/policy-1.json")).expect("adapted"),
        "the adapt iteration's policy differs from sma learn's"
    );
    // Without --resume the kept session is not overwritten.
    let again = adapt(&dir, &dynalloy, &["--budget-s", "3000"]);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    let flags = "--budget-s 3000 --max-iterations 2 --resume";
    let two = adapted(&dir, &dynalloy, flags, "2.json");
    assert_eq!(one["iterations"].as_u64(), Some(1));
    assert_eq!(two["iterations"].as_u64(), Some(2));
    // The record was not made again: the rig time continues from the first run.
    assert_eq!(one["record_holds"], two["record_holds"]);
    let (t1, t2) = (
        one["rig_time_s"].as_f64().expect("t"),
        two["rig_time_s"].as_f64().expect("t"),
    );
    assert!(t2 > t1 && t2 <= 3000.0, "{t1} then {t2}");
}

#[test]
fn adapt_runs_over_a_port_on_a_virtual_rig_within_its_budget() {
    let dir = workdir("adapt", "port");
    // At 200 × a millisecond of host latency (or of a loaded machine's
    // scheduling) is 0.2 s of device time: the record's holds still settle
    // and sample as planned when the other tests of this file run beside it.
    let rig = VirtualDaq::start_with(&["--preset", "dynalloy", "--time-scale", "200"]);
    let flags = "--budget-s 8000 --max-iterations 2 --target 100 --target-actions 0.5";
    let s = adapted(&dir, &["--port", &rig.port], flags, "s.json");
    let rig_time = s["rig_time_s"].as_f64().expect("rig_time_s");
    // Device time, host latency included, never past the budget.
    assert!(
        rig_time > 885.0 && rig_time <= 8000.0,
        "rig time {rig_time}"
    );
    // Two iterations: the device did not fault while the host learned.
    assert_eq!(s["iterations"].as_u64(), Some(2), "{s}");
    assert!(dir.join("policy.json").exists());
}

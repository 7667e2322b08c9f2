//! `sma learn` and `sma test`, run as real processes.

mod common;
use common::{json, ok, sma};

fn workdir(name: &str) -> common::Scratch {
    common::workdir("learn", name)
}

use std::path::Path;

#[test]
fn thesis_reproduction() {
    // The thesis' run: two goals, ±0.5 %, 100 episodes of at most 30 actions;
    // then its test from four initial strains on both branches.
    let dir = workdir("thesis");
    let out = ok(&sma(
        &dir,
        &common::words(
            "learn --goals 2.7,0.1 --tolerance 0.5 --episodes 100 --max-actions 30 --json learn.json",
        ),
    ));
    assert!(out.contains("learned 100 episodes"), "{out}");
    let summary = json(&dir.join("learn.json"));
    for key in ["episodes", "plant_actions", "wall_s", "eval_success_rate"] {
        assert!(summary.get(key).is_some(), "summary lacks {key}: {summary}");
    }
    assert_eq!(summary["episodes"], 100);
    assert!(
        dir.join("policy.json").exists(),
        "default --out is policy.json"
    );
    ok(&sma(
        &dir,
        &common::words(
            "test --goals 2.7,0.1 --initial 0.1,3.2,1.2,2.7 --tolerance 0.5 --json test.json",
        ),
    ));
    let report = json(&dir.join("test.json"));
    assert_eq!(report["tolerance_pct"], 0.5);
    assert_eq!(report["success_rate"], 1.0, "{report}");
    // `--json` alone, last: the report on standard output, parseable, and
    // the summary line on standard error.
    let o = sma(
        &dir,
        &common::words("test --goals 2.7,0.1 --initial 0.1,3.2 --tolerance 0.5 --json"),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let on_stdout: serde_json::Value =
        serde_json::from_slice(&o.stdout).expect("standard output is the JSON report alone");
    assert_eq!(on_stdout["success_rate"], 1.0, "{on_stdout}");
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("cases within ±0.5 %"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let cases = report["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 2 * 4 * 2);
    for key in [
        "goal_pct",
        "initial_pct",
        "initial_branch",
        "final_pct",
        "error_pct",
        "actions",
        "success",
        "energy_j",
    ] {
        assert!(cases[0].get(key).is_some(), "case lacks {key}");
    }
    assert!(report["mean_actions"].as_f64().expect("number") <= 30.0);
}

#[test]
fn same_seed_same_file_byte_for_byte() {
    let dir = workdir("seed");
    let args = |out: &'static str, seed: &'static str| {
        vec![
            "learn",
            "--episodes",
            "3000",
            "--eval-cases",
            "20",
            "--seed",
            seed,
            "--out",
            out,
        ]
    };
    ok(&sma(&dir, &args("a.json", "5")));
    ok(&sma(&dir, &args("b.json", "5")));
    ok(&sma(&dir, &args("c.json", "6")));
    let a = std::fs::read(dir.join("a.json")).expect("a");
    assert_eq!(a, std::fs::read(dir.join("b.json")).expect("b"));
    assert_ne!(a, std::fs::read(dir.join("c.json")).expect("c"));
}

#[test]
fn any_goal_after_a_short_learn_and_the_baselines() {
    let dir = workdir("range");
    common::sma_ok(
        &dir,
        "learn --episodes 60000 --eval-cases 50 --checkpoint q.ckpt",
    );
    common::sma_ok(&dir, "test --cases 300 --seed 77 --json policy.report.json");
    let policy = json(&dir.join("policy.report.json"));
    assert!(
        policy["success_rate"].as_f64().expect("rate") >= 0.97,
        "{}",
        policy["success_rate"]
    );
    assert!(policy["mean_actions"].as_f64().expect("mean") <= 2.0);
    // The default policy makes fast moves: the targets on the same
    // cases, and the thesis' plain 15 s holds (`--hold 15`) beside it.
    let f = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k}: {r}"));
    assert!(f(&policy, "mean_settle_s") <= 3.0, "{policy}");
    assert!(f(&policy, "p95_settle_s") <= 6.0, "{policy}");
    assert!(f(&policy, "mean_settle_ratio") <= 1.5, "{policy}");
    assert!(f(&policy, "max_peak_temperature_c") <= 120.0, "{policy}");
    let mut last_end = f64::NEG_INFINITY;
    for c in policy["cases"].as_array().expect("cases") {
        for key in ["settle_s", "limit_s", "peak_temperature_c", "duration_s"] {
            assert!(c.get(key).is_some(), "case lacks {key}: {c}");
        }
        // Each case's place on the plant's clock: after the last case (its
        // initial state reached in between), as long as it took.
        let (start, end) = (f(c, "started_s"), f(c, "ended_s"));
        assert!(start > last_end && end >= start, "{c}");
        assert!((end - start - f(c, "duration_s")).abs() < 1e-9, "{c}");
        last_end = end;
        if c["success"] == true {
            let (settle, limit) = (f(c, "settle_s"), f(c, "limit_s"));
            // Measured strain has no noise here: no policy beats the
            // bang-bang limit by more than the 10 ms sampling.
            assert!(settle >= limit - 0.011, "{c}");
            assert!(settle <= f(c, "duration_s") + 1e-9, "{c}");
        }
    }
    common::sma_ok(
        &dir,
        "learn --hold 15 --episodes 60000 --eval-cases 0 --out plain.json",
    );
    common::sma_ok(
        &dir,
        "test --policy plain.json --cases 300 --seed 77 --json plain.report.json",
    );
    let plain = json(&dir.join("plain.report.json"));
    assert!(f(&plain, "success_rate") >= 0.97, "{plain}");
    // A plain case lasts whole 15 s actions, and settles inside the first.
    assert!(f(&plain, "mean_duration_s") >= 15.0 * f(&plain, "mean_actions") - 1e-6);
    assert!(f(&plain, "mean_settle_ratio") > 3.0 * f(&policy, "mean_settle_ratio"));
    assert!(f(&plain, "mean_energy_j") > 3.0 * f(&policy, "mean_energy_j"));
    for (controller, extra) in [
        ("pid", &[][..]),
        ("pid", &["--period", "0.2", "--max-actions", "300"][..]),
        ("inverse", &[][..]),
        ("inverse-overdrive", &[][..]),
    ] {
        let file = format!("{controller}{}.report.json", extra.len());
        let mut a = vec![
            "test",
            "--controller",
            controller,
            "--cases",
            "100",
            "--json",
            &file,
        ];
        a.extend_from_slice(extra);
        ok(&sma(&dir, &a));
        let r = json(&dir.join(&file));
        assert_eq!(r["controller"], controller);
        assert!(
            r["success_rate"].as_f64().expect("rate") > 0.5,
            "{controller}: {}",
            r["success_rate"]
        );
        assert!(f(&r, "mean_settle_s") > 0.0, "{r}");
    }
    refused(
        &dir,
        &common::words("test --controller inverse --period 0.2"),
        &["--period 0.2", "pid"],
    );
    refused(
        &dir,
        &common::words("learn --hold 15 --dwell 0.3 --episodes 10"),
        &["--dwell"],
    );
    // Warm starts from the checkpoint and from the policy.
    common::sma_ok(
        &dir,
        "learn --episodes 500 --eval-cases 20 --init q.ckpt --out warm1.json",
    );
    common::sma_ok(
        &dir,
        "learn --episodes 500 --eval-cases 20 --init policy.json --out warm2.json",
    );
    // A sensor-noise run.
    let noisy = common::sma_ok(
        &dir,
        "test --cases 50 --noise-strain 0.005 --noise-temperature 0.5",
    );
    assert!(noisy.starts_with("policy:"), "{noisy}");
}

fn refused(dir: &Path, args: &[&str], expect: &[&str]) {
    let o = sma(dir, args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?} should exit 2: {err}");
    for e in expect {
        assert!(
            err.contains(e),
            "{args:?}: stderr does not name {e:?}: {err}"
        );
    }
}

#[test]
fn bad_input_is_refused_with_the_value() {
    let dir = workdir("bad");
    refused(
        &dir,
        &["learn", "--goals", "2.7,3.5"],
        &["--goals", "value 2", "3.5"],
    );
    refused(&dir, &["learn", "--tolerance", "0"], &["--tolerance", "0"]);
    refused(
        &dir,
        &["learn", "--tolerance", "-0.1"],
        &["--tolerance", "-0.1"],
    );
    refused(&dir, &["learn", "--schedule", "1:2"], &["--schedule", "2"]);
    refused(
        &dir,
        &["learn", "--init", "missing.json"],
        &["--init", "missing.json"],
    );
    refused(
        &dir,
        &["test", "--controller", "pid", "--goals", "-1"],
        &["--goals", "-1"],
    );
    refused(
        &dir,
        &["test", "--controller", "pid", "--initial", "4"],
        &["--initial", "4"],
    );
    refused(
        &dir,
        &["test", "--controller", "pid", "--tolerance", "0"],
        &["--tolerance"],
    );
    std::fs::write(
        dir.join("corrupt.json"),
        "{\"format\": \"sma-policy\", \"version\": 1, \"table\": [",
    )
    .expect("write");
    refused(
        &dir,
        &["test", "--policy", "corrupt.json"],
        &["corrupt.json", "not a policy file"],
    );
    std::fs::write(
        dir.join("future.json"),
        "{\"format\": \"sma-policy\", \"version\": 9}",
    )
    .expect("write");
    refused(
        &dir,
        &["test", "--policy", "future.json"],
        &["future.json", "version 9"],
    );
    refused(&dir, &["test", "--policy", "none.json"], &["none.json"]);
}

/// A wire whose supply cannot finish the transformation (2.2 V instead of
/// the thesis' 2.8 V) learns anyway, in the range it reaches, says so, and
/// its policy is tested inside it; a goal beyond it is a usage error that
/// names it.
#[test]
fn a_wire_that_reaches_less_learns_the_goals_it_reaches() {
    let dir = workdir("weak");
    let config = ok(&sma(&dir, &["config"]));
    assert!(config.contains("max_voltage_v = 2.8"), "{config}");
    std::fs::write(
        dir.join("weak.toml"),
        config.replace("max_voltage_v = 2.8", "max_voltage_v = 2.2"),
    )
    .expect("write");
    let weak = |args: &[&str]| {
        let mut all = vec!["--config", "weak.toml"];
        all.extend_from_slice(args);
        sma(&dir, &all)
    };
    let out = ok(&weak(&common::words(
        "learn --episodes 20000 --eval-cases 100 --json learn.json",
    )));
    assert!(out.contains("goals narrowed to 0.10–"), "{out}");
    assert!(out.contains("the wire does not reach 3.20 %"), "{out}");
    let summary = json(&dir.join("learn.json"));
    assert_eq!(summary["narrowed"], true, "{summary}");
    let range = summary["goal_range_pct"].as_array().expect("range").clone();
    let (lo, hi) = (range[0].as_f64().unwrap(), range[1].as_f64().unwrap());
    assert!(lo == 0.1 && hi > 2.5 && hi < 3.1, "{lo}–{hi}");
    assert!(
        summary["eval_success_rate"].as_f64().unwrap() >= 0.95,
        "{summary}"
    );
    let policy = json(&dir.join("policy.json"));
    let stored = policy["metadata"]["goal_range"].as_array().expect("stored");
    assert!(
        (stored[1].as_f64().unwrap() * 100.0 - hi).abs() < 1e-3,
        "{stored:?}"
    );
    let goals = policy["goal_nodes"].as_array().expect("goal nodes");
    assert!(goals.last().unwrap().as_f64().unwrap() * 100.0 <= hi + 1e-9);
    // `sma test` draws its cases in the policy's range by default.
    ok(&weak(&["test", "--cases", "100", "--json", "test.json"]));
    let report = json(&dir.join("test.json"));
    assert!(report["success_rate"].as_f64().unwrap() >= 0.95, "{report}");
    for case in report["cases"].as_array().expect("cases") {
        for key in ["goal_pct", "initial_pct"] {
            let v = case[key].as_f64().unwrap();
            assert!(v >= lo && v <= hi, "{key} {v} outside {lo}–{hi}");
        }
    }
    // Beyond what the wire reaches: exit 2, naming the value.
    refused(
        &dir,
        &common::words("--config weak.toml learn --goals 1,3.15 --episodes 10"),
        &["--goals", "value 2", "3.15 %", "supply.max_voltage_v"],
    );
    refused(
        &dir,
        &common::words("--config weak.toml test --goals 3.15 --initial 1"),
        &["--goals", "value 1", "3.15 %"],
    );
    refused(
        &dir,
        &["--config", "weak.toml", "test", "--initial", "0.5,3.15"],
        &["--initial", "value 2", "3.15 %"],
    );
    // The thesis' wire reaches all of the default range: nothing narrowed.
    let out = common::sma_ok(
        &dir,
        "learn --episodes 200 --eval-cases 0 --out full.json --json full.sum.json",
    );
    assert!(!out.contains("narrowed"), "{out}");
    assert_eq!(json(&dir.join("full.sum.json"))["goal_range_pct"][1], 3.2);
}

/// The checkpoint is as large as what was learned: bounded by the rows a
/// short run tried (far below the dense table of every state, action and
/// goal), and it resumes; a damaged one is refused by name.
#[test]
fn a_short_run_checkpoints_what_it_tried_and_resumes() {
    let dir = workdir("sparse");
    common::sma_ok(
        &dir,
        "learn --episodes 2000 --eval-cases 0 --checkpoint c.ckpt",
    );
    let bytes = std::fs::read(dir.join("c.ckpt")).expect("checkpoint");
    let ck = sma_rl::policy::decode_checkpoint(&bytes, &dir.join("c.ckpt")).expect("reads");
    let d = &ck.table.disc;
    let (rows, goals) = (
        d.state_cells() * d.action_voltages_v.len(),
        d.goal_nodes.len(),
    );
    let tried = ck.table.tries().iter().filter(|&&n| n > 0).count();
    let header = 12 + u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes")) as usize;
    // At most: the header, the try counts and row bitmap, and the tried
    // rows' values uncompressed (DEFLATE adds at most 5 bytes a 64 KiB block).
    let raw = 4 + 2 * rows + rows.div_ceil(8) + 4 * goals * tried;
    let bound = header + raw + 5 * (raw / 65_535 + 1) + 4;
    let dense = header + 4 * rows * goals + 2 * rows + 4;
    assert!(
        bytes.len() <= bound,
        "{} bytes for {tried} tried rows: above {bound}",
        bytes.len()
    );
    assert!(
        bound * 20 < dense,
        "{tried} of {rows} rows tried: the bound {bound} is not well below {dense}"
    );
    let out = ok(&sma(
        &dir,
        &common::words(
            "learn --episodes 3000 --eval-cases 0 --resume c.ckpt --checkpoint c.ckpt --json r.json",
        ),
    ));
    assert!(out.contains("learned 1000 episodes"), "{out}");
    assert_eq!(json(&dir.join("policy.json"))["metadata"]["episodes"], 3000);
    let mut bad = std::fs::read(dir.join("c.ckpt")).expect("checkpoint");
    let at = header + (bad.len() - header) / 2;
    bad[at] ^= 0x04;
    std::fs::write(dir.join("bad.ckpt"), &bad).expect("write");
    refused(
        &dir,
        &["learn", "--episodes", "5000", "--resume", "bad.ckpt"],
        &["bad.ckpt", "CRC"],
    );
}

/// `sma learn --resume CK` alone continues an interrupted run with every
/// parameter of the run that wrote the checkpoint, `--config` included:
/// the flags' defaults are not choices.
#[test]
fn a_resume_alone_continues_an_interrupted_run_with_its_parameters() {
    let dir = workdir("resume-alone");
    std::fs::write(dir.join("wire.toml"), "[wire]\nambient_c = 25.0\n").expect("config");
    let first = common::words(
        "learn --config wire.toml --seed 2 --episodes 400000 --tolerance 0.07 --goals 0.5,1.5,2.5 \
         --max-actions 20 --hold 10 --eta 0.4 --knn 2 --checkpoint ck.bin --log cut.mcap --quiet",
    );
    let child = common::spawn(&dir, &first);
    // Interrupted once it is learning (its log has grown).
    common::wait_for("learning", std::time::Duration::from_secs(120), || {
        std::fs::metadata(dir.join("cut.mcap")).map_or(0, |m| m.len()) > 200_000
    });
    let status = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(status.success());
    let out = child.wait_with_output().expect("exits");
    assert_eq!(
        out.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let saved = json(&dir.join("policy.json"))["metadata"]["episodes"]
        .as_u64()
        .expect("episodes");
    assert!(saved < 400_000, "interrupted after {saved} episodes");
    common::sma_ok(
        &dir,
        "learn --resume ck.bin --eval-cases 20 --json more.json --quiet",
    );
    let report = json(&dir.join("more.json"));
    assert_eq!(report["episodes"], 400_000 - saved, "{report}");
    assert_eq!(report["episodes_total"], 400_000, "{report}");
    assert_eq!(report["seed"], 2, "{report}");
    assert_eq!(report["tolerance_pct"], 0.07, "{report}");
    assert_eq!(report["moves"], "plain", "{report}");
    assert_eq!(report["hold_s"], 10.0, "{report}");
    let meta = &json(&dir.join("policy.json"))["metadata"];
    assert_eq!(meta["episodes"], 400_000);
    assert_eq!(meta["seed"], 2);
    assert_eq!(meta["model"]["wire"]["ambient_c"], 25.0, "{meta}");
}

/// A flag given on a resume that differs from the checkpoint's is refused
/// by name, even when it is the flag's default; one that agrees is not.
#[test]
fn a_resume_refuses_each_flag_given_that_differs() {
    let dir = workdir("resume-given");
    ok(&sma(
        &dir,
        &common::words(
            "learn --seed 2 --episodes 2000 --tolerance 0.07 --max-actions 20 --eval-cases 0 \
             --checkpoint c.ckpt",
        ),
    ));
    std::fs::write(dir.join("other.toml"), "[wire]\nambient_c = 25.0\n").expect("config");
    for (flags, named) in [
        (
            "--seed 1",
            "--seed 1 differs from the checkpoint's --seed 2",
        ),
        ("--tolerance 0.05", "--tolerance 0.05 differs"),
        ("--max-actions 30", "--max-actions 30 differs"),
        (
            "--hold 15",
            "--hold 15 differs from the checkpoint's --hold fast",
        ),
        (
            "--goals 1",
            "--goals 1 differs from the checkpoint's --goals any",
        ),
        ("--eta 0.5 --gamma 0.8", "--gamma 0.8 differs"),
        (
            "--rig flexinol",
            "--rig flexinol differs from the checkpoint's --rig none",
        ),
        ("--config other.toml", "--config"),
    ] {
        let mut args = common::words("learn --resume c.ckpt --episodes 3000");
        args.extend(common::words(flags));
        refused(&dir, &args, &["--resume c.ckpt", named]);
    }
    // The checkpoint's own values, given, are accepted.
    let out = ok(&sma(
        &dir,
        &common::words(
            "learn --resume c.ckpt --episodes 3000 --seed 2 --tolerance 0.07 --eta 0.5 \
             --eval-cases 0",
        ),
    ));
    assert!(out.contains("learned 1000 episodes"), "{out}");
    // A run that is complete has nothing left to resume without more episodes.
    refused(
        &dir,
        &["learn", "--resume", "c.ckpt"],
        &["already holds 2000 episodes", "--episodes 2000"],
    );
}

//! `sma learn --assembly platform` and `sma test --assembly platform`, run
//! as real processes.

mod common;
use common::{json, ok, sma, words};

#[test]
fn a_learned_platform_reaches_its_tilts_and_reports_them() {
    let dir = common::workdir("assembly", "platform");
    let out = ok(&sma(
        &dir,
        &words("learn --assembly platform --episodes 20 --out plat.json --json learn.json"),
    ));
    assert!(
        out.contains("learned the platform for 20 episodes"),
        "{out}"
    );
    let policy = json(&dir.join("plat.json"));
    assert_eq!(policy["assembly"], "platform");
    assert_eq!(policy["tolerance"], 0.05, "degrees");
    let learn = json(&dir.join("learn.json"));
    assert_eq!(learn["tolerance_deg"], 0.05);
    let bytes = learn["table_bytes"].as_u64().expect("bytes");
    assert!(bytes > 0 && bytes < 64 * 1024, "table {bytes} B");

    let line = "test --assembly platform --policy plat.json --cases 6 --json lp.json";
    let out = ok(&sma(&dir, &words(line)));
    assert!(out.contains("within ±0.05° on both tilts"), "{out}");
    let r = json(&dir.join("lp.json"));
    assert_eq!(r["assembly"], "platform");
    assert_eq!(r["tolerance_deg"], 0.05);
    let max_tilt = r["max_tilt_deg"].as_f64().expect("max tilt");
    assert!(max_tilt > 1.0 && max_tilt < 10.0, "{max_tilt}");
    let every = r["every_direction_tilt_deg"]
        .as_f64()
        .expect("every direction");
    assert!(
        every > 0.8 * max_tilt && every < max_tilt,
        "{every} {max_tilt}"
    );
    let s = &r["summary"];
    assert_eq!(s["cases"], 6);
    assert_eq!(s["successes"], 6, "every goal reached: {s}");
    assert!(s["mean_actions"].as_f64().expect("actions") <= 3.0, "{s}");
    assert_eq!(s["overload_cases"], 0, "{s}");
    assert_eq!(s["slack_at_goal_cases"], 0, "{s}");
    let peak = s["peak_stress_mpa"].as_f64().expect("peak");
    assert!(peak > 100.0 && peak < 172.0, "{peak}");
    for key in [
        "mean_settle_s",
        "p95_settle_s",
        "mean_energy_j",
        "max_error_deg",
    ] {
        assert!(s[key].as_f64().expect(key) > 0.0, "{key}: {s}");
    }
    let cases = r["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 6);
    for c in cases {
        let g = &c["case"]["goal_deg"];
        let e = &c["end_deg"];
        for k in 0..2 {
            let err = (g[k].as_f64().expect("goal") - e[k].as_f64().expect("end")).abs();
            assert!(err <= 0.05, "{c}");
        }
        assert_eq!(c["branches"].as_array().expect("branches").len(), 3);
    }

    // A listed tilt is the goal; the PID reports the same fields.
    let line = "test --assembly platform --controller pid --tilt 1.5,-1 --cases 2 --json pid.json";
    ok(&sma(&dir, &words(line)));
    let r = json(&dir.join("pid.json"));
    assert_eq!(r["summary"]["controller"], "pid");
    for c in r["cases"].as_array().expect("cases") {
        assert_eq!(c["case"]["goal_deg"], serde_json::json!([1.5, -1.0]));
    }
}

#[test]
fn bad_platform_input_is_refused_by_name_and_writes_nothing() {
    let dir = common::workdir("assembly", "platform-refused");
    for (line, says) in [
        (
            "test --assembly platform --controller pid --tilt 9,0 --json r.json",
            "--tilt 9,0",
        ),
        (
            "test --assembly platform --controller pid --tolerance 0 --json r.json",
            "--tolerance 0",
        ),
        (
            "test --assembly platform --controller pid --tolerance -0.1 --json r.json",
            "--tolerance -0.1",
        ),
        (
            "test --assembly platform --controller pid --tilt 1 --json r.json",
            "--tilt",
        ),
        (
            "test --assembly platform --controller pid --assembly-set platform.radius_m=5 --json r.json",
            "platform.radius_m",
        ),
        (
            "test --assembly platform --controller pid --assembly-set platform.colour=1 --json r.json",
            "\"platform.colour\"",
        ),
        (
            "test --assembly pair --controller pid --tilt 1,1 --json r.json",
            "--assembly platform",
        ),
        (
            "learn --assembly platform --episodes 1 --tolerance 0 --out p.json",
            "--tolerance 0",
        ),
    ] {
        let o = sma(&dir, &words(line));
        assert_eq!(o.status.code(), Some(2), "{line}");
        let err = common::files::stderr(&o);
        assert!(err.contains(says), "{line}: {err}");
    }
    let o = sma(
        &dir,
        &words("test --assembly platform --controller pid --tilt 9,0"),
    );
    let err = common::files::stderr(&o);
    assert!(err.contains("reachable"), "{err}");
    let o = sma(
        &dir,
        &words("test --assembly platform --controller pid --tolerance 0"),
    );
    assert!(common::files::stderr(&o).contains("degrees"));
    assert!(!dir.join("r.json").exists(), "no report on a refusal");
    assert!(!dir.join("p.json").exists(), "no policy on a refusal");
}

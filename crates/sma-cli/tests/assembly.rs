//! `sma learn --assembly pair` and `sma test --assembly pair`, run as real
//! processes.

mod common;
use common::{json, ok, sma, words};

#[test]
fn a_pair_is_learned_and_tested_with_its_report_per_direction() {
    let dir = common::workdir("assembly", "pair");
    let out = ok(&sma(
        &dir,
        &words("learn --assembly pair --episodes 30 --out pair.json --json learn.json"),
    ));
    assert!(out.contains("learned the pair for 30 episodes"), "{out}");
    let policy = json(&dir.join("pair.json"));
    assert_eq!(
        policy["assembly"], "pair",
        "the policy records its assembly"
    );
    assert_eq!(json(&dir.join("learn.json"))["episodes"], 30);
    let bytes = policy["table"]["holds"].as_array().expect("holds").len() * 4;
    assert!(bytes < 64 * 1024, "table {bytes} B");

    for controller in ["policy", "pid"] {
        let line = format!(
            "test --assembly pair --policy pair.json --controller {controller} --cases 6 --json {controller}.json"
        );
        let out = ok(&sma(&dir, &words(&line)));
        assert!(out.contains("settle up") && out.contains("down"), "{out}");
        let r = json(&dir.join(format!("{controller}.json")));
        assert_eq!(r["assembly"], "pair");
        assert_eq!(r["tolerance"], 0.0005);
        let s = &r["summary"];
        assert_eq!(s["cases"], 6);
        let up = s["up"]["cases"].as_u64().expect("up cases");
        let down = s["down"]["cases"].as_u64().expect("down cases");
        assert_eq!(up + down, 6, "{s}");
        for dir_key in ["up", "down"] {
            for key in [
                "successes",
                "mean_settle_s",
                "mean_actions",
                "mean_energy_j",
            ] {
                assert!(s[dir_key].get(key).is_some(), "{dir_key} lacks {key}: {s}");
            }
        }
        // The fault counts are reported, and the preset stays within them.
        assert_eq!(s["overload_cases"], 0, "{s}");
        assert_eq!(s["slack_at_goal_cases"], 0, "{s}");
        let peak = s["peak_stress_mpa"].as_f64().expect("peak");
        assert!(peak > 60.0 && peak < 172.0, "{peak}");
        assert_eq!(r["cases"].as_array().expect("cases").len(), 6);
    }
}

#[test]
fn an_unknown_assembly_and_a_single_wire_policy_are_refused_by_name() {
    let dir = common::workdir("assembly", "refused");
    for cmd in [
        "learn --assembly tripod --episodes 1",
        "test --assembly tripod",
    ] {
        let o = sma(&dir, &words(cmd));
        assert_eq!(o.status.code(), Some(2), "{cmd}");
        let err = common::files::stderr(&o);
        assert!(
            err.contains("\"tripod\"") && err.contains("pair"),
            "{cmd}: {err}"
        );
    }
    let line = format!("test --assembly pair --policy {}", common::tiny_policy());
    let o = sma(&dir, &words(&line));
    assert_eq!(o.status.code(), Some(2));
    let err = common::files::stderr(&o);
    assert!(
        err.contains("single-wire policy") && err.contains("tiny-policy.json"),
        "{err}"
    );
    let o = sma(
        &dir,
        &words("learn --assembly pair --episodes 1 --port /nowhere"),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(common::files::stderr(&o).contains("simulation only"));
    assert!(
        !dir.join("policy.json").exists(),
        "nothing written on a refusal"
    );
}

#[test]
fn a_single_wire_option_is_refused_with_an_assembly_not_ignored() {
    let dir = common::workdir("assembly", "single-wire-options");
    for (extra, flag) in [
        ("--live 127.0.0.1:0", "--live"),
        ("--goals 1.0", "--goals"),
        ("--chained", "--chained"),
        ("--sensor resistance", "--sensor"),
        ("--max-actions 5", "--max-actions"),
        ("--noise-strain 0.01", "--noise-strain"),
    ] {
        let line = format!("test --assembly pair --cases 2 {extra}");
        let o = sma(&dir, &words(&line));
        assert_eq!(o.status.code(), Some(2), "{line}");
        let err = common::files::stderr(&o);
        assert!(
            err.contains(flag) && err.contains("--assembly pair") && err.contains("--json"),
            "{line}: {err}"
        );
    }
    for (extra, flag) in [
        ("--log learn.mcap", "--log"),
        ("--checkpoint c.ckpt", "--checkpoint"),
        ("--goals 1.0", "--goals"),
    ] {
        let line = format!("learn --assembly pair --episodes 1 {extra}");
        let o = sma(&dir, &words(&line));
        assert_eq!(o.status.code(), Some(2), "{line}");
        let err = common::files::stderr(&o);
        assert!(
            err.contains(flag) && err.contains("--assembly pair"),
            "{line}: {err}"
        );
    }
    assert!(
        !dir.join("policy.json").exists() && !dir.join("learn.mcap").exists(),
        "nothing written on a refusal"
    );
    let o = sma(
        &dir,
        &words("test --assembly platform --cases 2 --live 127.0.0.1:0 --log platform.mcap"),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(common::files::stderr(&o).contains("--log, --tilt, --assembly-set"));
    assert!(
        !dir.join("pair.mcap").exists() && !dir.join("platform.mcap").exists(),
        "no log begun for a refused session"
    );
}

/// The messages of `topic` in the MCAP file `path`, as JSON.
fn topic(path: &std::path::Path, topic: &str) -> Vec<serde_json::Value> {
    let bytes = std::fs::read(path).expect("log");
    mcap::MessageStream::new(&bytes)
        .expect("an MCAP file")
        .map(|m| m.expect("a whole message"))
        .filter(|m| m.channel.topic == topic)
        .map(|m| serde_json::from_slice(&m.data).expect("JSON"))
        .collect()
}

#[test]
fn an_assembly_test_logs_a_channel_per_wire_and_plots_them() {
    let dir = common::workdir("assembly", "log");
    let out = ok(&sma(
        &dir,
        &words("test --assembly pair --controller pid --cases 3 --log pair.mcap --json pair.json"),
    ));
    assert!(out.contains("pid on the pair"), "{out}");
    let log = dir.join("pair.mcap");
    let (a, b, pose) = (
        topic(&log, "/sma/wire/0"),
        topic(&log, "/sma/wire/1"),
        topic(&log, "/sma/assembly"),
    );
    assert!(
        topic(&log, "/sma/wire/2").is_empty(),
        "a pair has two wires"
    );
    // 10 ms samples over three cases of a few seconds each.
    assert!(
        a.len() > 300 && a.len() == b.len() && a.len() == pose.len(),
        "{} {} {}",
        a.len(),
        b.len(),
        pose.len()
    );
    let report = json(&dir.join("pair.json"));
    let peak = report["summary"]["peak_stress_mpa"].as_f64().expect("peak");
    let mut logged_peak: f64 = 0.0;
    for ((wa, wb), p) in a.iter().zip(&b).zip(&pose) {
        assert_eq!(wa["wire"], 0);
        assert_eq!(wb["wire"], 1);
        assert_eq!(wa["t_s"], p["t_s"]);
        // One force through both wires of a pair, the load's.
        let (fa, fb) = (
            wa["force_n"].as_f64().unwrap(),
            wb["force_n"].as_f64().unwrap(),
        );
        assert!((fa - fb).abs() < 1e-9 && (fa - p["force_n"].as_f64().unwrap()).abs() < 1e-9);
        // One wire heated at a time (the signed voltage).
        let (va, vb) = (
            wa["voltage_v"].as_f64().unwrap(),
            wb["voltage_v"].as_f64().unwrap(),
        );
        assert!(va == 0.0 || vb == 0.0, "{va} V and {vb} V");
        for w in [wa, wb] {
            let t = w["temperature_c"].as_f64().unwrap();
            assert!((20.0..120.0).contains(&t), "{t} °C");
            logged_peak = logged_peak.max(w["stress_mpa"].as_f64().unwrap());
        }
        assert!(p["goal_pct"].as_f64().is_some(), "{p}");
    }
    // The log's samples are the ones the report's peak was taken over.
    assert!(
        (logged_peak - peak).abs() < 1e-6,
        "logged {logged_peak} against reported {peak}"
    );
    let eps = topic(&log, "/sma/episodes");
    let cases = report["cases"].as_array().expect("cases");
    assert_eq!(eps.len(), 3);
    assert_eq!(topic(&log, "/sma/goal").len(), 3);
    for (e, c) in eps.iter().zip(cases) {
        let goal = c["case"]["goal"].as_f64().unwrap() * 100.0;
        assert!((e["goal_pct"].as_f64().unwrap() - goal).abs() < 1e-12);
        assert_eq!(e["success"], c["success"]);
    }
    ok(&sma(
        &dir,
        &words("plot pair.mcap --kind assembly --out pair.png"),
    ));
    assert!(std::fs::metadata(dir.join("pair.png")).expect("png").len() > 10_000);

    // The platform: three wires, its tilts and their goals.
    ok(&sma(
        &dir,
        &words("test --assembly platform --controller pid --cases 1 --log platform.mcap"),
    ));
    let log = dir.join("platform.mcap");
    let wires: Vec<usize> = (0..3)
        .map(|i| topic(&log, &format!("/sma/wire/{i}")).len())
        .collect();
    assert!(
        wires[0] > 100 && wires.iter().all(|&n| n == wires[0]),
        "{wires:?}"
    );
    let pose = topic(&log, "/sma/assembly");
    assert!(
        pose.iter()
            .all(|p| p["goal_tilt_x_deg"].as_f64().is_some() && p.get("goal_pct").is_none())
    );
    ok(&sma(
        &dir,
        &words("plot platform.mcap --kind assembly --out platform.svg"),
    ));
    assert!(
        std::fs::read_to_string(dir.join("platform.svg"))
            .expect("svg")
            .contains("tilt about y")
    );

    // A session refused before its first case begins no log.
    let o = sma(
        &dir,
        &words("test --assembly pair --controller pid --cases 0 --log none.mcap"),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(
        !dir.join("none.mcap").exists(),
        "a refused session writes no log"
    );

    // A single wire's log has no wires to plot: refused by name.
    ok(&sma(
        &dir,
        &words("sim --voltages 2.0 --hold 1 --log wire.mcap"),
    ));
    let o = sma(
        &dir,
        &words("plot wire.mcap --kind assembly --out wire.png"),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(
        common::files::stderr(&o).contains("/sma/wire/0"),
        "{}",
        common::files::stderr(&o)
    );
    assert!(!dir.join("wire.png").exists());
}

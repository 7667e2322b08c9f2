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
        ("--log pair.mcap", "--log"),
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
        &words("test --assembly platform --cases 2 --log platform.mcap"),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(common::files::stderr(&o).contains("--tilt, --assembly-set"));
    assert!(
        !dir.join("pair.mcap").exists() && !dir.join("platform.mcap").exists(),
        "no log begun for a refused session"
    );
}

//! Session logs read back with the mcap crate, plots and characterization,
//! all through the real binary; and a session stopped by a signal.
//!
//! Characterization and the fits of `sma fit` on simulated records are in
//! `characterize.rs`.

mod common;
use common::{ok, sma};

fn workdir(name: &str) -> common::Scratch {
    common::workdir("logs", name)
}

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Messages per topic, checking every channel has a jsonschema schema whose
/// root is an object and every message is valid against its channel's
/// schema as stored in the file.
fn read(path: &Path) -> (BTreeMap<String, usize>, mcap::Summary, Vec<u8>) {
    let bytes = std::fs::read(path).expect("log written");
    let summary = mcap::Summary::read(&bytes)
        .expect("valid mcap")
        .expect("the log has a summary");
    let mut validators = BTreeMap::new();
    for channel in summary.channels.values() {
        let schema = channel.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(channel.message_encoding, "json");
        let s: serde_json::Value = serde_json::from_slice(&schema.data).expect("schema is JSON");
        assert_eq!(s["type"], "object", "{}", channel.topic);
        assert!(
            s["required"].as_array().is_some_and(|r| !r.is_empty()),
            "{}: a schema that requires nothing checks nothing: {s}",
            channel.topic
        );
        let v = jsonschema::validator_for(&s)
            .unwrap_or_else(|e| panic!("{}: not a JSON Schema: {e}: {s}", channel.topic));
        validators.insert(channel.topic.clone(), v);
    }
    let mut counts = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).expect("readable") {
        let m = m.expect("message");
        let v: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON message");
        if let Err(e) = validators[&m.channel.topic].validate(&v) {
            panic!(
                "{}: a {} message not valid against its schema: {e}: {v}",
                path.display(),
                m.channel.topic
            );
        }
        *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
    }
    (counts, summary, bytes)
}

/// The schema a log stores for `topic`.
fn stored_schema(summary: &mcap::Summary, topic: &str) -> serde_json::Value {
    let channel = summary
        .channels
        .values()
        .find(|c| c.topic == topic)
        .unwrap_or_else(|| panic!("no channel {topic}"));
    serde_json::from_slice(&channel.schema.as_ref().expect("schema").data).expect("JSON")
}

#[test]
fn every_message_kind_of_learn_test_and_sim_is_valid_against_its_stored_schema() {
    let dir = workdir("schemas");
    common::sma_ok(
        &dir,
        "learn --episodes 30 --eval-cases 2 --log l.mcap --quiet",
    );
    ok(&sma(
        &dir,
        &[
            "test", "--cases", "3", "--log", "t.mcap", "--quiet", "--json", "t.json",
        ],
    ));
    common::sma_ok(
        &dir,
        "test --controller pid --cases 2 --log p.mcap --quiet --json p.json",
    );
    common::sma_ok(
        &dir,
        "sim --voltages 2.8,0 --hold 5 --sample 1 --log s.mcap --csv -",
    );
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut summaries = Vec::new();
    for log in ["l.mcap", "t.mcap", "p.mcap", "s.mcap"] {
        // `read` validates each message against its channel's stored schema.
        let (counts, summary, _) = read(&dir.join(log));
        for (topic, n) in counts {
            *seen.entry(topic).or_insert(0) += n;
        }
        summaries.push(summary);
    }
    let topics: Vec<&str> = seen.keys().map(String::as_str).collect();
    assert_eq!(
        topics,
        ["/sma/actions", "/sma/episodes", "/sma/goal", "/sma/samples"],
        "every topic was logged and checked: {seen:?}"
    );
    // The schemas keep the field names that the docs, plots and
    // tests/python/test_logs.py read, each with a unit in its description.
    let s = &summaries[0];
    for (topic, fields) in [
        (
            "/sma/samples",
            &common::words("t_s voltage_v temperature_c strain_pct length_mm")[..],
        ),
        (
            "/sma/actions",
            &common::words(
                "episode step state goal_pct action voltage_v reward epsilon strain_pct temperature_c",
            )[..],
        ),
        (
            "/sma/episodes",
            &common::words("episode goal_pct tolerance_pct actions success epsilon")[..],
        ),
        (
            "/sma/goal",
            &["t_s", "goal_pct", "lower_pct", "upper_pct"][..],
        ),
    ] {
        let schema = stored_schema(s, topic);
        let required: Vec<&str> = schema["required"]
            .as_array()
            .expect("required")
            .iter()
            .map(|v| v.as_str().expect("name"))
            .collect();
        assert_eq!(required, fields, "{topic}");
        for f in fields {
            let about = schema["properties"][f]["description"].as_str();
            assert!(
                about.is_some_and(|d| !d.is_empty()),
                "{topic}.{f}: {schema}"
            );
        }
    }
    // The validator can fail: a message with a field of the wrong type, or
    // one missing, is refused by the stored schema.
    let v = jsonschema::validator_for(&stored_schema(s, "/sma/episodes")).expect("schema");
    let good = serde_json::json!({"episode": 1, "goal_pct": 2.0, "tolerance_pct": 0.1,
                                  "actions": 3, "success": true, "epsilon": 0.1});
    assert!(v.is_valid(&good));
    let mut wrong = good.clone();
    wrong["success"] = serde_json::json!("yes");
    assert!(!v.is_valid(&wrong));
    let mut missing = good;
    missing.as_object_mut().expect("object").remove("actions");
    assert!(!v.is_valid(&missing));
}

#[test]
fn a_learning_session_logs_every_episode_action_and_sample() {
    let dir = workdir("learn");
    common::sma_ok(
        &dir,
        "learn --episodes 300 --eval-cases 10 --log learn.mcap --json s.json",
    );
    let s: serde_json::Value = common::json(&dir.join("s.json"));
    let actions = s["plant_actions"].as_u64().expect("count") as usize;
    let (counts, summary, bytes) = read(&dir.join("learn.mcap"));
    assert_eq!(summary.channels.len(), 4);
    assert_eq!(counts["/sma/episodes"], 300);
    assert_eq!(counts["/sma/goal"], 300);
    assert_eq!(counts["/sma/actions"], actions);
    assert_eq!(
        counts["/sma/samples"],
        actions + 300,
        "one sample per action and per episode start"
    );
    let stats = summary.stats.as_ref().expect("statistics");
    assert_eq!(stats.message_count as usize, counts.values().sum::<usize>());
    let names: Vec<&str> = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.as_str())
        .collect();
    assert!(
        names.contains(&"session") && names.contains(&"config"),
        "{names:?}"
    );
    let policy = summary
        .attachment_indexes
        .iter()
        .find(|a| a.name == "policy.json")
        .expect("policy attached");
    let data = mcap::read::attachment(&bytes, policy)
        .expect("attachment")
        .data;
    let attached: serde_json::Value = serde_json::from_slice(&data).expect("json");
    let written: serde_json::Value = common::json(&dir.join("policy.json"));
    assert_eq!(attached, written);

    for kind in ["learning-curve", "hysteresis", "time-history", "policy"] {
        for ext in ["svg", "png"] {
            let out = format!("{kind}.{ext}");
            ok(&sma(
                &dir,
                &["plot", "learn.mcap", "--kind", kind, "--out", &out],
            ));
            let len = std::fs::metadata(dir.join(&out))
                .expect("plot written")
                .len();
            assert!(len > 5_000, "{out} is only {len} bytes");
        }
    }
    let svg = std::fs::read_to_string(dir.join("hysteresis.svg")).expect("svg");
    for label in [
        "temperature (°C)",
        "strain (%)",
        "Hysteresis",
        "measured strain",
    ] {
        assert!(svg.contains(label), "hysteresis.svg lacks {label:?}");
    }
    let svg = std::fs::read_to_string(dir.join("time-history.svg")).expect("svg");
    assert!(svg.contains("goal ± tolerance") && svg.contains("time (s)"));
}

#[test]
fn test_and_sim_sessions_log_too() {
    let dir = workdir("test");
    let o = sma(
        &dir,
        &common::words("test --controller pid --cases 12 --log t.mcap --json r.json"),
    );
    ok(&o);
    let r: serde_json::Value = common::json(&dir.join("r.json"));
    let actions: u64 = r["cases"]
        .as_array()
        .expect("cases")
        .iter()
        .map(|c| c["actions"].as_u64().expect("n"))
        .sum();
    let (counts, _, _) = read(&dir.join("t.mcap"));
    assert_eq!(counts["/sma/episodes"], 12);
    assert_eq!(counts["/sma/actions"] as u64, actions);

    ok(&sma(
        &dir,
        &common::words(
            "sim --temperatures 21,100,21 --step 1 --csv sweep.csv --log s.mcap --plot s.svg",
        ),
    ));
    let (counts, _, _) = read(&dir.join("s.mcap"));
    assert_eq!(counts["/sma/samples"], 1 + 79 + 79);
    assert!(std::fs::metadata(dir.join("s.svg")).expect("plot").len() > 5_000);
    let o = sma(
        &dir,
        &["plot", "s.mcap", "--kind", "policy", "--out", "p.svg"],
    );
    assert_eq!(o.status.code(), Some(2), "a sim log has no policy to plot");
    let o = sma(
        &dir,
        &["plot", "s.mcap", "--kind", "hysteresis", "--out", "p.pdf"],
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains(".svg or .png"));
}

#[test]
fn an_interrupted_session_keeps_its_log_policy_and_checkpoint_and_resumes() {
    let dir = workdir("signal");
    let child = Command::new(env!("CARGO_BIN_EXE_sma"))
        .current_dir(&dir)
        .args([
            "learn",
            "--episodes",
            "100000000",
            "--log",
            "cut.mcap",
            "--quiet",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawns");
    // Wait until it is learning (the log has grown), then interrupt it.
    let begin = Instant::now();
    while std::fs::metadata(dir.join("cut.mcap")).map_or(0, |m| m.len()) < 200_000 {
        assert!(
            begin.elapsed() < Duration::from_secs(60),
            "learning never started"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(status.success());
    let out = child.wait_with_output().expect("exits");
    assert!(!out.status.success(), "an interrupted run exits non-zero");
    assert!(String::from_utf8_lossy(&out.stderr).contains("interrupted"));
    let (counts, summary, _) = read(&dir.join("cut.mcap"));
    assert!(counts["/sma/episodes"] > 0);
    assert!(
        summary
            .attachment_indexes
            .iter()
            .any(|a| a.name == "policy.json")
    );
    assert!(dir.join("policy.json").exists());
    assert!(
        dir.join("policy.ckpt").exists(),
        "the Q checkpoint is saved"
    );
    let episodes = counts["/sma/episodes"];
    // A resume runs what is left of --episodes: 200 more than were saved.
    let policy: serde_json::Value = common::json(&dir.join("policy.json"));
    let saved = policy["metadata"]["episodes"].as_u64().expect("episodes");
    let total = (saved + 200).to_string();
    ok(&sma(
        &dir,
        &[
            "learn",
            "--resume",
            "policy.ckpt",
            "--episodes",
            &total,
            "--eval-cases",
            "10",
            "--log",
            "more.mcap",
            "--json",
            "more.json",
        ],
    ));
    let report: serde_json::Value = common::json(&dir.join("more.json"));
    assert_eq!(report["episodes"], 200, "{report}");
    let bytes = std::fs::read(dir.join("more.mcap")).expect("log");
    let first = mcap::MessageStream::new(&bytes)
        .expect("readable")
        .map(|m| m.expect("message"))
        .find(|m| m.channel.topic == "/sma/episodes")
        .expect("episodes");
    let v: serde_json::Value = serde_json::from_slice(&first.data).expect("json");
    assert!(
        v["episode"].as_u64().expect("n") as usize > episodes,
        "numbering continues after {episodes}: {v}"
    );
}

/// A session on a device that measures the wire's voltage and current (the
/// virtual device, protocol 3) logs them with the resistance `V / I`, valid
/// against the stored schema; at rest there is a current of 0 and no
/// resistance.
#[test]
fn a_device_session_logs_the_measured_current_and_resistance() {
    let dir = workdir("current");
    // The Flexinol rig's wire is 15 % less resistive actuated.
    let dev = common::virtual_daq::VirtualDaq::start_with(&[
        "--preset",
        "flexinol",
        "--time-scale",
        "1000",
    ]);
    common::sma_ok(
        &dir,
        &format!(
            "sim --port {} --voltages 2.8,0 --hold 15 --sample 1 --log d.mcap --csv -",
            dev.port
        ),
    );
    // `read` validates every message against its channel's stored schema.
    let (_, summary, bytes) = read(&dir.join("d.mcap"));
    let schema = stored_schema(&summary, "/sma/samples");
    for f in ["measured_voltage_v", "current_a", "resistance_ohm"] {
        let about = schema["properties"][f]["description"].as_str();
        assert!(about.is_some_and(|d| !d.is_empty()), "{f}: {schema}");
    }
    let v = jsonschema::validator_for(&schema).expect("schema");
    let good = serde_json::json!({"t_s": 1.0, "voltage_v": 2.8, "temperature_c": 50.0,
        "strain_pct": 1.0, "length_mm": 129.0, "current_a": 1.1, "resistance_ohm": 2.5});
    assert!(v.is_valid(&good));
    let mut wrong = good;
    wrong["current_a"] = serde_json::json!("1.1 A");
    assert!(!v.is_valid(&wrong), "the schema checks the new fields too");
    let samples: Vec<serde_json::Value> = mcap::MessageStream::new(&bytes)
        .expect("readable")
        .map(|m| m.expect("message"))
        .filter(|m| m.channel.topic == "/sma/samples")
        .map(|m| serde_json::from_slice(&m.data).expect("JSON"))
        .collect();
    let hot: Vec<&serde_json::Value> = samples
        .iter()
        .filter(|s| s["voltage_v"].as_f64().is_some_and(|v| v > 2.7))
        .collect();
    assert!(hot.len() >= 5, "{samples:?}");
    for s in &hot {
        let (v, i, r) = (
            s["measured_voltage_v"].as_f64().expect("measured voltage"),
            s["current_a"].as_f64().expect("current"),
            s["resistance_ohm"].as_f64().expect("resistance"),
        );
        assert!((r - v / i).abs() < 1e-9 * r, "{s}");
        assert!((2.0..3.0).contains(&r), "{s}");
    }
    // Fully actuated at the end of the hold: the austenitic resistance
    // (the preset has no temperature coefficient), not the martensitic one.
    let cfg = sma_model::RigPreset::Flexinol.config();
    let austenitic = cfg.wire.resistance_ohm * cfg.physics.austenite_resistance_ratio;
    let last = hot[hot.len() - 1]["resistance_ohm"].as_f64().expect("last");
    assert!(
        (last / austenitic - 1.0).abs() < 0.01,
        "{last} Ω actuated, the model's austenite {austenitic} Ω (martensite {} Ω)",
        cfg.wire.resistance_ohm
    );
    let rest = samples.last().expect("samples");
    // At rest the preset's bench DAQ drives its 20 mA probe current
    // (docs/self-sensing.md): the resistance is still read.
    assert_eq!(rest["voltage_v"], 0.0, "{rest}");
    assert_eq!(rest["current_a"], 0.02, "{rest}");
    let r = rest["resistance_ohm"].as_f64().expect("resistance at rest");
    assert!((2.0..3.0).contains(&r), "{rest}");
    dev.stop();
}

//! `sma plot` through the real binary: the hysteresis of a multi-episode
//! learning log, the stacked time history, and marks read from a log's
//! optional records (a case's `settle_s`, a `max_temperature_c` metadata
//! entry). The drawn series themselves are unit-tested in `src/plot/tests.rs`.

mod common;
use common::{ok, sma};

use std::collections::BTreeMap;
use std::path::Path;

fn workdir(name: &str) -> common::Scratch {
    common::workdir("plots", name)
}

fn svg(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).expect("svg written")
}

fn err(o: &std::process::Output) -> String {
    assert_eq!(o.status.code(), Some(2), "a usage error expected");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_long_learning_log_draws_named_episodes_over_the_visited_states() {
    let dir = workdir("learn");
    common::sma_ok(
        &dir,
        "learn --episodes 400 --eval-cases 0 --log learn.mcap --out p.json",
    );
    for out in ["h.svg", "h.png"] {
        let o = sma(
            &dir,
            &["plot", "learn.mcap", "--kind", "hysteresis", "--out", out],
        );
        ok(&o);
        let note = String::from_utf8_lossy(&o.stderr);
        assert!(
            note.contains("drew episodes 1, ") && note.contains(" of 400"),
            "{note}"
        );
        assert!(std::fs::metadata(dir.join(out)).expect("written").len() > 5_000);
    }
    let text = svg(&dir, "h.svg");
    for label in [
        "temperature (°C)",
        "strain (%)",
        "\nepisode 1\n",
        "\nepisode 400\n",
        " of 400",
        "measured strain, all 400 episodes",
    ] {
        assert!(text.contains(label), "h.svg lacks {label:?}");
    }
    // Plotters writes each text on a line of its own.
    let episodes = text.matches("\nepisode ").count();
    assert!(
        (2..=6).contains(&episodes),
        "{episodes} episodes named in the legend"
    );

    // A short log is drawn whole, as before.
    common::sma_ok(
        &dir,
        "learn --episodes 30 --eval-cases 0 --log short.mcap --out q.json",
    );
    let o = sma(
        &dir,
        &[
            "plot",
            "short.mcap",
            "--kind",
            "hysteresis",
            "--out",
            "s.svg",
        ],
    );
    ok(&o);
    assert!(
        o.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let text = svg(&dir, "s.svg");
    assert!(text.contains("measured strain") && !text.contains("\nepisode "));
}

#[test]
fn the_time_history_stacks_strain_temperature_and_voltage() {
    let dir = workdir("history");
    common::sma_ok(
        &dir,
        "learn --episodes 40 --eval-cases 0 --log l.mcap --out p.json",
    );
    for out in ["t.svg", "t.png"] {
        ok(&sma(
            &dir,
            &["plot", "l.mcap", "--kind", "time-history", "--out", out],
        ));
    }
    let text = svg(&dir, "t.svg");
    for label in [
        "strain (%)",
        "temperature (°C)",
        "voltage (V)",
        "time (s)",
        "goal ± tolerance",
    ] {
        assert_eq!(text.matches(label).count(), 1, "t.svg: {label:?}");
    }
    // A learning log records no settle times, and every log the cutoff of
    // [safety] (120 °C by default).
    assert!(!text.contains("settled"), "t.svg");
    assert!(text.contains("over-temperature cutoff 120 °C"), "t.svg");

    for (args, needles) in [
        ("--from 100 --to 50", &["--to 50", "--from 100"][..]),
        ("--from 1e9", &["--from 1000000000", "last sample"][..]),
        (
            "--from 1e9 --to 2e9",
            &["--from 1000000000", "no samples"][..],
        ),
        ("--from nan", &["--from NaN", "finite"][..]),
    ] {
        let mut a = vec!["plot", "l.mcap", "--kind", "time-history", "--out", "x.svg"];
        a.extend(args.split(' '));
        let e = err(&sma(&dir, &a));
        for n in needles {
            assert!(e.contains(n), "{args}: {n:?} not in {e:?}");
        }
        assert!(!dir.join("x.svg").exists());
    }
}

/// A test log as a newer `sma test` writes it: cases with `settle_s` and a
/// metadata record with the over-temperature cutoff.
fn write_case_log(path: &Path, settle: &[Option<f64>], ceiling_c: Option<f64>) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).expect("create"));
    let mut w = mcap::WriteOptions::new().create(file).expect("writer");
    let schema = br#"{"type":"object"}"#;
    let mut channel = |topic: &str| {
        let s = w.add_schema(topic, "jsonschema", schema).expect("schema");
        w.add_channel(s, topic, "json", &BTreeMap::new())
            .expect("channel")
    };
    let (samples, goals, episodes) = (
        channel("/sma/samples"),
        channel("/sma/goal"),
        channel("/sma/episodes"),
    );
    let mut seq = 0;
    let mut put = |w: &mut mcap::Writer<_>, ch: u16, t: f64, v: serde_json::Value| {
        seq += 1;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: seq,
                log_time: (t * 1e9) as u64,
                publish_time: 0,
            },
            &serde_json::to_vec(&v).expect("json"),
        )
        .expect("message");
    };
    let mut t = 0.0;
    for (i, s) in settle.iter().enumerate() {
        let mut goal = serde_json::json!({
            "t_s": t, "goal_pct": 1.0 + i as f64, "lower_pct": 0.95 + i as f64,
            "upper_pct": 1.05 + i as f64,
        });
        let mut episode = serde_json::json!({
            "episode": i + 1, "goal_pct": 1.0 + i as f64, "tolerance_pct": 0.05,
            "actions": 10, "success": true, "epsilon": 0.0,
        });
        // The first case carries it on its goal, the others on the case.
        match (i, s) {
            (0, Some(s)) => goal["settle_s"] = serde_json::json!(s),
            (_, Some(s)) => episode["settle_s"] = serde_json::json!(s),
            _ => {}
        }
        put(&mut w, goals, t, goal);
        for k in 0..10 {
            put(
                &mut w,
                samples,
                t,
                serde_json::json!({
                    "t_s": t, "voltage_v": 1.0 + (k % 3) as f64, "temperature_c": 30.0 + k as f64,
                    "strain_pct": 1.0 + i as f64 - 0.05 * k as f64, "length_mm": 100.0,
                }),
            );
            t += 1.0;
        }
        put(&mut w, episodes, t, episode);
    }
    if let Some(c) = ceiling_c {
        w.write_metadata(&mcap::records::Metadata {
            name: "safety".into(),
            metadata: BTreeMap::from([("max_temperature_c".to_string(), c.to_string())]),
        })
        .expect("metadata");
    }
    w.finish().expect("finish");
}

#[test]
fn settle_times_and_the_temperature_cutoff_are_marked_where_a_log_has_them() {
    let dir = workdir("marks");
    write_case_log(
        &dir.join("new.mcap"),
        &[Some(3.0), Some(4.5), None],
        Some(70.0),
    );
    write_case_log(&dir.join("old.mcap"), &[None, None, None], None);
    for (log, out) in [("new.mcap", "new.svg"), ("old.mcap", "old.svg")] {
        ok(&sma(
            &dir,
            &["plot", log, "--kind", "time-history", "--out", out],
        ));
    }
    let new = svg(&dir, "new.svg");
    assert!(new.contains("settled"), "new.svg has no settle marks");
    assert!(new.contains("over-temperature cutoff 70 °C"));
    let old = svg(&dir, "old.svg");
    assert!(!old.contains("settled") && !old.contains("cutoff"));
    // Every panel is there in both.
    for text in [&new, &old] {
        for label in ["strain (%)", "temperature (°C)", "voltage (V)"] {
            assert!(text.contains(label), "{label:?}");
        }
    }
    // The marks and the cutoff are drawn as dashes (many short lines),
    // which the old log has none of.
    let dashes_new = new.matches("<polyline").count();
    let dashes_old = old.matches("<polyline").count();
    assert!(dashes_new > dashes_old, "{dashes_new} vs {dashes_old}");
}

/// `--kind live-layout`: the Foxglove layout's five panels in one picture,
/// each titled as the plotter titles it, over the whole session.
#[test]
fn the_live_layout_draws_the_layouts_panels() {
    let dir = workdir("layout");
    common::sma_ok(
        &dir,
        "learn --episodes 40 --eval-cases 0 --log l.mcap --out p.json",
    );
    for out in ["l.svg", "l.png"] {
        ok(&sma(
            &dir,
            &["plot", "l.mcap", "--kind", "live-layout", "--out", out],
        ));
    }
    let text = svg(&dir, "l.svg");
    for label in [
        "Time history: l.mcap",
        "voltage (V)",
        "goal ± tolerance",
        "over-temperature cutoff 120 °C",
        "Hysteresis",
        "Learning curve: l.mcap, 40 episodes or cases",
    ] {
        assert!(text.contains(label), "l.svg lacks {label:?}");
    }
    // The whole session, not the time history's first 120 samples: its
    // title's range ends later.
    ok(&sma(
        &dir,
        &common::words("plot l.mcap --kind time-history --out t.svg"),
    ));
    let end = |text: &str| -> f64 {
        let rest = &text[text.find("Time history: l.mcap, ").expect("title")..];
        let rest = &rest[rest.find('–').expect("a range") + '–'.len_utf8()..];
        rest[..rest.find(" s").expect("s")].parse().expect("a time")
    };
    let (layout_end, history_end) = (end(&text), end(&svg(&dir, "t.svg")));
    assert!(layout_end > history_end, "{layout_end} {history_end}");
    // A log without episodes still draws, and says so.
    common::sma_ok(&dir, "sim --voltages 0,2 --log s.mcap");
    ok(&sma(
        &dir,
        &["plot", "s.mcap", "--kind", "live-layout", "--out", "s.svg"],
    ));
    assert!(svg(&dir, "s.svg").contains("the log has no episodes"));
}

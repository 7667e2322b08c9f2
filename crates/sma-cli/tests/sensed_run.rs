//! `sma run --sensor resistance…` (issue 24 item 3): the device's own
//! standalone run closed on the wire's resistance with the map its flashed
//! table carries, as real processes over real pseudo-terminals on `sma
//! virtual-daq`: with no position channel at all, and with one beside the
//! estimate, where it scores; every refusal by name.

mod common;
use common::virtual_daq::VirtualDaq;
use common::{json, ok, sma, tiny_policy};

fn workdir(name: &str) -> common::Scratch {
    common::workdir("sensed-run", name)
}

/// `sma run` on `port` with `extra`; its status and standard error.
fn run(dir: &std::path::Path, port: &str, extra: &[&str]) -> (Option<i32>, String) {
    let mut args = vec!["run", "--port", port];
    args.extend_from_slice(extra);
    let o = sma(dir, &args);
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

#[test]
fn a_device_runs_goals_on_its_own_resistance_with_the_flashed_map() {
    let dir = workdir("flexinol");
    let seeing = VirtualDaq::start_with(&["--preset", "flexinol", "--time-scale", "2000"]);
    let blind = VirtualDaq::start_with(&[
        "--preset",
        "flexinol",
        "--time-scale",
        "2000",
        "--no-position",
    ]);
    // A table without a map: the device says it has none, by name.
    ok(&sma(
        &dir,
        &["flash", "--policy", &tiny_policy(), "--port", &blind.port],
    ));
    let (code, err) = run(
        &dir,
        &blind.port,
        &["--sensor", "resistance+temperature", "--goal", "1.5"],
    );
    assert_ne!(code, Some(0), "{err}");
    assert!(
        err.contains("--sensor resistance+temperature")
            && err.contains("no resistance-to-strain map")
            && err.contains("NoSensingMap"),
        "{err}"
    );

    // The map calibrated once with the position sensor, carried by the
    // policy (as `sma adapt --sensor` writes it) into its image.
    ok(&sma(
        &dir,
        &[
            "sim",
            "--port",
            &seeing.port,
            "--plan",
            "forc",
            "--sample",
            "1",
            "--log",
            "rec.mcap",
        ],
    ));
    ok(&sma(
        &dir,
        &[
            "fit",
            "--data",
            "rec.mcap",
            "--model",
            "tanh",
            "--sensor",
            "resistance+temperature",
            "--sensing-out",
            "map.json",
            "--out",
            "fitted.toml",
        ],
    ));
    let mut policy = json(std::path::Path::new(&tiny_policy()));
    policy["metadata"]["sensing"] = json(&dir.join("map.json"));
    std::fs::write(dir.join("p.json"), policy.to_string()).expect("write");
    let goals = "0.8,2.4,1.5";
    let sensed = |dev: &VirtualDaq, out: &str| {
        ok(&sma(
            &dir,
            &["flash", "--policy", "p.json", "--port", &dev.port],
        ));
        let extra = [
            "--sensor",
            "resistance+temperature",
            "--goal",
            goals,
            "--tolerance",
            "0.1",
            "--json",
            out,
        ];
        let (_, err) = run(&dir, &dev.port, &extra);
        assert!(dir.join(out).exists(), "{err}");
        json(&dir.join(out))
    };

    // No position channel at all: the device runs on the estimate alone.
    let r = sensed(&blind, "blind.json");
    let runs = r["goals"].as_array().expect("goals");
    assert_eq!(runs.len(), 3, "{r}");
    for g in runs {
        assert_eq!(g["sensor"], "resistance+temperature", "{g}");
        assert!(g["final_pct"].as_f64().is_some_and(f64::is_finite), "{g}");
        assert!(g["measured_final_pct"].is_null(), "{g}");
    }
    assert!(r["measured_reached_count"].is_null(), "{r}");
    // The same device refuses a run on the position it does not have, and
    // the other sensor, whose map the table does not carry.
    let (code, err) = run(&dir, &blind.port, &["--goal", "1.5"]);
    assert_ne!(code, Some(0), "{err}");
    assert!(err.contains("Unsupported"), "{err}");
    let (code, err) = run(
        &dir,
        &blind.port,
        &["--sensor", "resistance", "--goal", "1.5"],
    );
    assert_ne!(code, Some(0), "{err}");
    assert!(
        err.contains("--sensor resistance:") || err.contains("NoSensingMap"),
        "{err}"
    );

    // With the position sensor beside it: read after each goal, it scores
    // the estimate, and agrees with it.
    let r = sensed(&seeing, "seeing.json");
    for g in r["goals"].as_array().expect("goals") {
        let est = g["final_pct"].as_f64().expect("estimate");
        let measured = g["measured_final_pct"].as_f64().expect("measured");
        assert!((est - measured).abs() < 0.05, "{g}");
        assert_eq!(
            g["measured_reached"],
            (measured - g["goal_pct"].as_f64().expect("goal")).abs() <= 0.1,
            "{g}"
        );
    }
    assert!(r["measured_reached_count"].as_u64().is_some(), "{r}");
    assert_eq!(common::voltage_at_connect(&seeing, &dir, &[]), 0.0);
}

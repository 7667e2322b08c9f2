//! Closing the loop on the wire's own resistance (`--sensor`,
//! docs/self-sensing.md), as real processes over real pseudo-terminals:
//! calibrating the map on a record of a preset wire that is not the
//! learner's model, then testing on it with the position transducer taken
//! off, and every refusal by name.

mod common;
use common::virtual_daq::VirtualDaq;
use common::{ok, sma, tiny_policy};

fn workdir(name: &str) -> common::Scratch {
    common::workdir("selfsense", name)
}

/// Runs `sma ARGS` in `dir`, which must refuse them as a usage error
/// (exit 2); its standard error.
fn refused(dir: &std::path::Path, args: &[&str]) -> String {
    let o = sma(dir, args);
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    err
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json")
}

/// A resistive sensor without a map, without a device, or with a map of
/// the other sensor is refused by name before anything is driven.
#[test]
fn a_resistive_sensor_without_what_it_reads_is_refused_by_name() {
    let dir = workdir("refusals");
    let policy = tiny_policy();
    let err = refused(
        &dir,
        &[
            "test",
            "--policy",
            &policy,
            "--sensor",
            "resistance",
            "--goals",
            "1",
        ],
    );
    assert!(
        err.contains("--sensor resistance") && err.contains("--port"),
        "{err}"
    );

    let o = sma(&dir, &["test", "--policy", &policy, "--sensor", "laser"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_ne!(o.status.code(), Some(0));
    assert!(
        err.contains("laser") && err.contains("resistance+temperature"),
        "{err}"
    );

    let dev = VirtualDaq::start_with(&["--preset", "flexinol", "--time-scale", "5000"]);
    let err = refused(
        &dir,
        &[
            "test",
            "--port",
            &dev.port,
            "--policy",
            &policy,
            "--sensor",
            "resistance+temperature",
            "--goals",
            "1",
            "--json",
            "r.json",
        ],
    );
    assert!(
        err.contains("has no resistance-to-strain map") && err.contains("sma adapt --sensor"),
        "{err}"
    );
    assert!(!dir.join("r.json").exists());
    assert_eq!(common::voltage_at_connect(&dev, &dir, &[]), 0.0);
}

/// The whole workflow on a preset wire: record it, fit the map from its
/// resistance and thermocouple to the position sensor's strain, then reach
/// goals on the estimate alone, with the transducer off (the strain
/// channel NaN) and with it on beside the estimate, where it scores.
#[test]
fn a_preset_wire_reaches_goals_on_its_resistance_alone() {
    let dir = workdir("workflow");
    let dev = VirtualDaq::start_with(&["--preset", "flexinol", "--time-scale", "2000"]);
    ok(&sma(
        &dir,
        &[
            "sim", "--port", &dev.port, "--plan", "forc", "--sample", "1", "--log", "rec.mcap",
        ],
    ));
    let fit = sma(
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
    );
    let said = String::from_utf8_lossy(&fit.stderr).to_string();
    assert!(fit.status.success(), "{said}");
    let map = json(&dir.join("map.json"));
    assert_eq!(map["sensor"], "resistance+temperature", "{map}");
    let rms = map["rms_pct"].as_f64().expect("rms");
    // The bench DAQ's ADCs and the position sensor's own 0.005 % noise.
    assert!(rms > 0.0 && rms < 0.02, "{map}");
    // The estimate's own error, the position sensor's noise taken out:
    // what the guard is three times.
    let error = map["error_pct"].as_f64().expect("error");
    assert!(error > 0.0 && error <= rms, "{map}");
    assert!(said.contains("sensing (resistance+temperature)"), "{said}");
    // A map for the other sensor is not read as this one.
    let err = refused(
        &dir,
        &[
            "test",
            "--port",
            &dev.port,
            "--policy",
            &tiny_policy(),
            "--sensor",
            "resistance",
            "--sensing",
            "map.json",
            "--goals",
            "1",
        ],
    );
    assert!(
        err.contains("calibrated for `--sensor resistance+temperature`"),
        "{err}"
    );
    drop(dev);

    ok(&sma(
        &dir,
        &["learn", "--episodes", "20000", "--out", "p.json", "--quiet"],
    ));
    // Six goals: the table is short-learned on the default model, not on
    // this wire, and its cases on the estimate alone often run to the cap
    // (measured: 8-15 actions a case, 80-100 % of ten within ±0.1 %); with
    // three, all of them missed once in a CI run.
    let goals = "0.8,2.4,1.5,1.0,2.0,1.2";
    let test = |dev: &VirtualDaq, out: &str| {
        let log = out.replace(".json", ".mcap");
        ok(&sma(
            &dir,
            &[
                "test",
                "--log",
                &log,
                "--port",
                &dev.port,
                "--policy",
                "p.json",
                "--sensor",
                "resistance+temperature",
                "--sensing",
                "map.json",
                "--goals",
                goals,
                "--initial",
                "0.5",
                "--initial-branch",
                "heating",
                "--tolerance",
                "0.1",
                "--quiet",
                "--json",
                out,
            ],
        ));
        json(&dir.join(out))
    };
    // No position sensor at all: the session runs on the estimate.
    let blind = VirtualDaq::start_with(&[
        "--preset",
        "flexinol",
        "--time-scale",
        "2000",
        "--no-position",
    ]);
    let r = test(&blind, "blind.json");
    let cases = r["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 6, "{r}");
    for c in cases {
        // Only the estimate: nothing of a position channel in the report.
        assert!(c["final_pct"].as_f64().is_some_and(f64::is_finite), "{c}");
        assert!(c.get("measured_final_pct").is_none(), "{c}");
    }
    assert!(r["success_rate"].as_f64().expect("rate") > 0.0, "{r}");
    assert!(r.get("measured_success_rate").is_none(), "{r}");
    // The same with the transducer beside it: it only scores, and agrees
    // with the estimate (the controller here is the fitted model's
    // inverse; how well it reaches goals is not the point).
    let seeing = VirtualDaq::start_with(&["--preset", "flexinol", "--time-scale", "2000"]);
    let r = test(&seeing, "seeing.json");
    for c in r["cases"].as_array().expect("cases") {
        let est = c["final_pct"].as_f64().expect("estimate");
        let measured = c["measured_final_pct"].as_f64().expect("measured");
        assert!((est - measured).abs() < 0.05, "{c}");
        if c["success"] == true {
            assert!(
                c["measured_error_pct"].as_f64().expect("error").abs() < 0.15,
                "{c}"
            );
        }
    }
    assert!(r["measured_success_rate"].as_f64().is_some(), "{r}");
    // The picture of the estimate against the measurement; a log without
    // a position sensor beside the estimate has nothing to draw.
    ok(&sma(
        &dir,
        &[
            "plot",
            "seeing.mcap",
            "--kind",
            "sensing",
            "--out",
            "sensing.svg",
        ],
    ));
    let svg = std::fs::read_to_string(dir.join("sensing.svg")).expect("svg");
    assert!(
        svg.contains("Estimated vs measured"),
        "{}",
        &svg[..200.min(svg.len())]
    );
    let err = refused(
        &dir,
        &[
            "plot",
            "blind.mcap",
            "--kind",
            "sensing",
            "--out",
            "blind.svg",
        ],
    );
    assert!(
        err.contains("blind.mcap") && err.contains("estimated strain beside a measured one"),
        "{err}"
    );
}

/// Two known strains and no position sensor: `sma calibrate` reads the
/// cold wire twice (at the coolant and warmed short of its
/// transformation: the temperature coefficient) and the hot one, writes
/// the map and puts it into a policy; refusals by name.
#[test]
fn two_known_strains_calibrate_a_map_without_a_position_sensor() {
    let dir = workdir("two-point");
    let err = refused(
        &dir,
        &["calibrate", "--sensor", "position", "--out", "m.json"],
    );
    assert!(err.contains("--sensor position"), "{err}");
    let err = refused(
        &dir,
        &["calibrate", "--sensor", "resistance", "--out", "m.json"],
    );
    assert!(err.contains("--port"), "{err}");
    // The Dynalloy preset: 5e-4 /°C, 17 % more resistive austenitic.
    let dev = VirtualDaq::start_with(&[
        "--preset",
        "dynalloy",
        "--time-scale",
        "5000",
        "--no-position",
    ]);
    let err = refused(
        &dir,
        &[
            "calibrate",
            "--port",
            &dev.port,
            "--sensor",
            "resistance+temperature",
            "--stroke-pct",
            "1.0",
            "--cold-pct",
            "1.0",
            "--out",
            "m.json",
        ],
    );
    assert!(err.contains("--stroke-pct"), "{err}");
    std::fs::copy(tiny_policy(), dir.join("p.json")).expect("copy");
    let said = ok(&sma(
        &dir,
        &[
            "calibrate",
            "--port",
            &dev.port,
            "--sensor",
            "resistance+temperature",
            "--stroke-pct",
            "3.25",
            "--out",
            "m.json",
            "--policy",
            "p.json",
        ],
    ));
    assert!(said.contains("measured on the cold wire"), "{said}");
    let map = json(&dir.join("m.json"));
    assert_eq!(map["calibration"], "two-point", "{map}");
    assert_eq!(map["points"], 2, "{map}");
    let tc = map["estimator"]["tc_per_c"].as_f64().expect("tc");
    assert!((tc / 5e-4 - 1.0).abs() < 0.3, "{map}");
    // Its slope: 3.25 % over the resistance's rise, corrected to 20 °C.
    let slope = map["estimator"]["heating"][1].as_f64().expect("slope");
    assert!(slope > 0.1 && slope < 0.4, "{map}");
    let policy = json(&dir.join("p.json"));
    assert_eq!(policy["metadata"]["sensing"], map, "{policy}");
    assert_eq!(common::voltage_at_connect(&dev, &dir, &[]), 0.0);
}

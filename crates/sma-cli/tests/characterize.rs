//! `sma characterize` and `sma fit` on records of simulated wires, through
//! the real binary: the wire's constants found again and written as a
//! configuration.

mod common;
use common::{ok, sma};

fn workdir(name: &str) -> common::Scratch {
    common::workdir("characterize", name)
}

#[test]
fn characterize_finds_the_default_wire_within_two_degrees() {
    let dir = workdir("char");
    ok(&sma(
        &dir,
        &common::words(
            "sim --temperatures 21,100,21,62,45,100,21 --step 0.25 --csv loop.csv --log loop.mcap",
        ),
    ));
    for input in ["loop.mcap", "loop.csv"] {
        ok(&sma(
            &dir,
            &["characterize", input, "--json", "c.json", "--plot", "c.png"],
        ));
        let c: serde_json::Value = common::json(&dir.join("c.json"));
        let c = &c["characterization"];
        for (key, table_2) in [
            ("a_s_c", 45.0),
            ("a_f_c", 75.0),
            ("m_s_c", 60.0),
            ("m_f_c", 35.0),
        ] {
            let v = c[key]
                .as_f64()
                .unwrap_or_else(|| panic!("{key} not determined: {c}"));
            assert!(
                (v - table_2).abs() <= 2.0,
                "{input}: {key} = {v}, Table 2 says {table_2}"
            );
        }
        assert!((c["max_strain_pct"].as_f64().expect("max") - 3.3).abs() < 0.01);
        let loops = c["loops"].as_array().expect("loops");
        assert!(
            loops.iter().any(|l| l["kind"] == "major")
                && loops.iter().any(|l| l["kind"] == "minor")
        );
        assert!(
            loops
                .iter()
                .all(|l| l["area_c_pct"].as_f64().expect("area") > 0.0)
        );
    }
    // No complete transformation: the temperatures are not made up.
    common::sma_ok(
        &dir,
        "sim --temperatures 21,55,40,58 --step 0.25 --csv part.csv",
    );
    ok(&sma(
        &dir,
        &["characterize", "part.csv", "--json", "p.json"],
    ));
    let p: serde_json::Value = common::json(&dir.join("p.json"));
    assert!(p["characterization"]["a_s_c"].is_null() && p["characterization"]["m_s_c"].is_null());
    std::fs::write(dir.join("bad.csv"), "temperature_c,strain\n1,2\n").expect("write");
    let o = sma(&dir, &["characterize", "bad.csv"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("strain_pct"));
}

#[test]
fn fit_recovers_a_shifted_wire_and_writes_a_config() {
    let dir = workdir("fit");
    let nominal = ok(&sma(&dir, &["config"]));
    let shifted = nominal
        .replace("ct_l_c = 47.733", "ct_l_c = 51.733")
        .replace("ct_r_c = 59.854", "ct_r_c = 63.854")
        .replace("resistance_ohm = 2.56", "resistance_ohm = 2.688");
    std::fs::write(dir.join("rig.toml"), shifted).expect("write");
    ok(&sma(
        &dir,
        &common::words(
            "--config rig.toml sim --voltages 0,1.8,2.0,2.2,2.8,1.9,1.6,1.4,0,2.05,1.7,0 --hold 15 --sample 0.25 --csv rig.csv",
        ),
    ));
    common::sma_ok(
        &dir,
        "fit --data rig.csv --out fitted.toml --json fit.json --plot fit.svg",
    );
    let f: serde_json::Value = common::json(&dir.join("fit.json"));
    assert!(
        (f["tanh"]["ct_l_c"].as_f64().expect("ct_l") - 51.733).abs() < 0.2,
        "{f}"
    );
    assert!(
        (f["tanh"]["ct_r_c"].as_f64().expect("ct_r") - 63.854).abs() < 0.2,
        "{f}"
    );
    assert!(
        f["tanh"]["max_normalized_error"].as_f64().expect("err") < 0.03,
        "beats the thesis' 0.03"
    );
    assert!(
        (f["thermal"]["resistance_ohm"].as_f64().expect("R") / 2.688 - 1.0).abs() < 0.02,
        "{f}"
    );
    // The fitted config is a config.
    let again = ok(&sma(&dir, &["--config", "fitted.toml", "config"]));
    assert!(again.contains("ct_r_c = 63.85"), "{again}");
    assert!(std::fs::metadata(dir.join("fit.svg")).expect("plot").len() > 5_000);
    // A record without a transformation is refused, not fitted.
    common::sma_ok(&dir, "sim --temperatures 21,40 --step 0.2 --csv cold.csv");
    let o = sma(&dir, &["fit", "--data", "cold.csv", "--model", "tanh"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("cannot determine"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn fit_recovers_the_preisach_constants_of_a_shifted_wire() {
    let dir = workdir("fit-preisach");
    // A wire whose transformation temperatures are each 4 °C above Table 2.
    std::fs::write(
        dir.join("hot.toml"),
        "[preisach]\nm_s_c = 64.0\nm_f_c = 39.0\na_s_c = 49.0\na_f_c = 79.0\n",
    )
    .expect("write");
    ok(&sma(
        &dir,
        &common::words(
            "--config hot.toml sim --model preisach --temperatures 21,100,21,66,50,100,58,72,21 --step 0.5 --csv loop.csv",
        ),
    ));
    let out = ok(&sma(
        &dir,
        &common::words(
            "fit --data loop.csv --model preisach --json fit.json --out fitted.toml --plot fit.svg",
        ),
    ));
    assert!(out.contains("Preisach: M_s 64.0"), "{out}");
    let f = common::json(&dir.join("fit.json"));
    for (key, truth) in [
        ("m_s_c", 64.0),
        ("m_f_c", 39.0),
        ("a_s_c", 49.0),
        ("a_f_c", 79.0),
    ] {
        let got = f["preisach"][key].as_f64().expect("fitted");
        assert!((got - truth).abs() < 0.2, "{key} {got}");
    }
    assert!(
        f["preisach"]["max_normalized_error"].as_f64().expect("err") < 0.01,
        "{f}"
    );
    let again = ok(&sma(&dir, &["--config", "fitted.toml", "config"]));
    assert!(
        again.contains("a_f_c = 79.0") || again.contains("a_f_c = 78.9"),
        "{again}"
    );
    // Without a cooling transformation the fit is refused, naming what is missing.
    common::sma_ok(
        &dir,
        "sim --model preisach --temperatures 21,100 --step 0.5 --csv up.csv",
    );
    let o = sma(&dir, &["fit", "--data", "up.csv", "--model", "preisach"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("preisach.m_s_c") && err.contains("cooling"),
        "{err}"
    );
}

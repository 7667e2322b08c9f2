//! `sma fit` on a record of a virtual rig that is not the learner's model:
//! the Flexinol preset, 15 % less resistive when actuated, with latent
//! heat, a drifting coolant and sensor noise.

mod common;

use common::virtual_daq::VirtualDaq;
use common::{json, ok, sma, workdir};

/// The README's record: 19 held voltages of 15 s, sampled every second.
const VOLTAGES: &str = "0,1.6,1.8,1.9,2.0,2.1,2.2,2.8,2.0,1.8,1.7,1.6,1.5,1.3,0,1.95,1.75,2.05,0";

#[test]
fn a_flexinol_rig_record_fits_a_wire_less_resistive_when_actuated() {
    let dir = workdir("fit", "flexinol");
    let rig = VirtualDaq::start_with(&["--preset", "flexinol", "--time-scale", "1000"]);
    ok(&sma(
        &dir,
        &[
            "sim",
            "--port",
            &rig.port,
            "--voltages",
            VOLTAGES,
            "--hold",
            "15",
            "--sample",
            "1",
            "--csv",
            "rig.csv",
        ],
    ));
    drop(rig);
    let out = common::sma_ok(&dir, "fit --data rig.csv --out fitted.toml --json fit.json");
    let f = json(&dir.join("fit.json"));
    let t = &f["thermal"];
    // The wire is 15 % less resistive in austenite: a ratio below 1, found
    // to within the noise (0.85 is the preset's).
    let ratio = t["austenite_resistance_ratio"]
        .as_f64()
        .unwrap_or_else(|| panic!("ratio determined: {out}"));
    assert!(ratio < 1.0, "{ratio}: {out}");
    assert!((ratio - 0.85).abs() < 0.05, "{ratio}: {out}");
    // K0 = R_M·hA: 2.70 Ω × 390 W/(m²·K) over the wire's surface.
    let k0 = 2.70 * 390.0 * std::f64::consts::PI * 0.254e-3 * 0.130;
    let got = t["k0_v2_per_c"].as_f64().expect("K0");
    assert!((got / k0 - 1.0).abs() < 0.05, "K0 {got} vs {k0}: {out}");
    // The old keys are all there, with the residuals added.
    for key in [
        "time_constant_s",
        "gain_c_per_v2",
        "ambient_c",
        "rms_c",
        "points",
        "convection_w_per_m2_k",
        "resistance_ohm",
        "max_c",
    ] {
        assert!(t[key].is_number(), "thermal.{key}: {t}");
    }
    for model in ["tanh", "preisach"] {
        for key in [
            "max_normalized_error",
            "rms_normalized_error",
            "max_residual_pct",
            "rms_residual_pct",
            "points_over_0_05_pct",
        ] {
            assert!(f[model][key].is_number(), "{model}.{key}: {f}");
        }
    }
    assert!(out.contains("R_A/R_M 0.8"), "{out}");
    assert!(out.contains("points off by more than 0.05 %"), "{out}");
    // The written configuration loads, with the ratio and the wire's
    // martensitic resistance and convection in it.
    let cfg = ok(&sma(&dir, &["--config", "fitted.toml", "config"]));
    let value = |key: &str| -> f64 {
        cfg.lines()
            .find_map(|l| l.strip_prefix(&format!("{key} = ")))
            .unwrap_or_else(|| panic!("{key} in {cfg}"))
            .parse()
            .expect("a number")
    };
    assert!((value("austenite_resistance_ratio") - ratio).abs() < 1e-9);
    assert_eq!(
        value("resistance_ohm"),
        t["resistance_ohm"].as_f64().expect("R")
    );
    assert_eq!(
        value("convection_w_per_m2_k"),
        t["convection_w_per_m2_k"].as_f64().expect("h")
    );
    let latent = value("latent_heat_j_per_kg");
    match t["latent_heat_j_per_kg"].as_f64() {
        Some(l) => assert_eq!(latent, l),
        None => assert_eq!(latent, 0.0, "written only when determined"),
    }
    // The hysteresis was fitted at the rig's stress: no shift on top.
    assert_eq!(value("stress_mpa"), value("reference_stress_mpa"));
}

#[test]
fn an_impossible_fit_is_refused_by_key_and_not_written() {
    // A record whose voltages were written in millivolts: the wire it
    // describes would be a million times as resistive, far outside the
    // physical range of `wire.resistance_ohm`.
    let dir = workdir("fit", "impossible");
    common::sma_ok(
        &dir,
        "sim --voltages 0,1.6,2.8,2.0,1.2,0 --hold 15 --sample 0.5 --csv rig.csv",
    );
    let text = std::fs::read_to_string(dir.join("rig.csv")).expect("csv");
    let mv = common::map_column(&text, "voltage_v", |v| v * 1000.0);
    std::fs::write(dir.join("mv.csv"), mv).expect("write");
    for model in ["thermal", "all"] {
        let o = sma(
            &dir,
            &[
                "fit",
                "--data",
                "mv.csv",
                "--model",
                model,
                "--out",
                "fitted.toml",
            ],
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{model}: {err}");
        assert!(
            err.contains("`wire.resistance_ohm` = ") && err.contains("physical range"),
            "{model}: {err}"
        );
        assert!(!dir.join("fitted.toml").exists(), "{model}");
    }
    // The same record in volts fits.
    ok(&sma(
        &dir,
        &["fit", "--data", "rig.csv", "--out", "fitted.toml"],
    ));
    assert!(dir.join("fitted.toml").exists());
}

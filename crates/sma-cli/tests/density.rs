//! The density workflow through the real binary: record a FORC plan on a
//! wire that is not the model, fit a hysteron density, and learn on it.

mod common;
use common::{json, ok, sma};

fn workdir(name: &str) -> common::Scratch {
    common::workdir("density", name)
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `o` succeeded and said `needle` on standard error.
fn ok_saying(o: &std::process::Output, needle: &str) {
    ok(o);
    assert!(stderr(o).contains(needle), "{}", stderr(o));
}

/// The strain column of a `sma sim --temperatures` CSV.
fn strains(path: &std::path::Path) -> Vec<f64> {
    std::fs::read_to_string(path)
        .expect("written")
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .nth(1)
                .expect("strain")
                .parse()
                .expect("number")
        })
        .collect()
}

#[test]
fn a_fitted_density_is_the_model_sim_and_learn_run() {
    let dir = workdir("fit");
    // A FORC record of the Flexinol preset wire (sensor noise included).
    let o = sma(
        &dir,
        &[
            "sim", "--rig", "flexinol", "--plan", "forc", "--hold", "15", "--sample", "1", "--csv",
            "rig.csv",
        ],
    );
    ok_saying(&o, "on the flexinol preset wire");
    // All four fits: the density is among them and far closer than tanh.
    let out = ok(&sma(
        &dir,
        &[
            "fit", "--data", "rig.csv", "--out", "all.toml", "--json", "all.json", "--plot",
            "fit.svg",
        ],
    ));
    assert!(out.contains("density: 136 cells"), "{out}");
    let f = json(&dir.join("all.json"));
    let d = &f["density"];
    let rms = d["rms_error_pct"].as_f64().expect("rms");
    let tanh_rms = d["tanh_rms_error_pct"].as_f64().expect("tanh rms");
    assert!(rms < 0.03, "density RMS {rms} %");
    assert!(
        rms < 0.5 * tanh_rms,
        "density RMS {rms} % vs tanh {tanh_rms} %"
    );
    assert!(
        d["points_off"].as_u64().expect("off") * 3 < d["tanh_points_off"].as_u64().expect("off"),
        "{d}"
    );
    assert_eq!(d["temperatures_from_voltages"], true);
    // The density alone.
    common::sma_ok(
        &dir,
        "fit --data rig.csv --model density --out fitted.toml --json fit.json",
    );
    let text = ok(&sma(&dir, &["--config", "fitted.toml", "config"]));
    let table: toml::Table = toml::from_str(&text).expect("valid TOML");
    let cells = table["density"]["cells"].as_array().expect("cells");
    assert_eq!(cells.len(), 136);
    let total: f64 = cells.iter().map(|c| c.as_float().expect("float")).sum();
    assert!((total - 1.0).abs() < 1e-9, "{total}");
    let fit = json(&dir.join("fit.json"));
    let strain_max = fit["density"]["strain_max"].as_f64().expect("max");
    assert!((table["preisach"]["strain_max"].as_float().expect("max") - strain_max).abs() < 1e-12);
    // sim runs the density model by default, and it is not the tanh model.
    let sim = |model: &[&str], csv: &str| {
        let mut args = vec!["--config", "fitted.toml", "sim"];
        args.extend_from_slice(&["--temperatures", "21,100,21,60,45,100,21"]);
        args.extend_from_slice(model);
        args.extend_from_slice(&["--csv", csv]);
        sma(&dir, &args)
    };
    ok_saying(&sim(&[], "d.csv"), "with the density Preisach model");
    ok(&sim(&["--model", "tanh"], "t.csv"));
    let (ds, ts) = (strains(&dir.join("d.csv")), strains(&dir.join("t.csv")));
    assert_eq!(ds.len(), ts.len());
    let differ = ds
        .iter()
        .zip(&ts)
        .filter(|(a, b)| (*a - *b).abs() > 0.05)
        .count();
    assert!(
        differ > ds.len() / 10,
        "{differ} of {} points differ",
        ds.len()
    );
    // Fully transformed at 100 °C: the fitted strain range.
    let top = ds.iter().copied().fold(f64::MIN, f64::max);
    assert!(
        (top - strain_max * 100.0).abs() < 1e-3,
        "{top} vs {strain_max}"
    );
    // learn accepts it, runs on it and says so.
    let out = ok(&sma(
        &dir,
        &common::words(
            "--config fitted.toml learn --episodes 2000 --eval-cases 50 --quiet --out policy.json --json learn.json",
        ),
    ));
    assert!(
        out.contains("on the simulated wire's density Preisach model"),
        "{out}"
    );
    let l = json(&dir.join("learn.json"));
    assert_eq!(l["hysteresis"], "density Preisach");
    // The policy records the model it was learned on, density included.
    let p = json(&dir.join("policy.json"));
    let cells = p["metadata"]["model"]["density"]["cells"]
        .as_array()
        .expect("in the policy");
    assert_eq!(cells.len(), 136);
    // The default configuration still learns on tanh.
    let out = common::sma_ok(
        &dir,
        "learn --episodes 200 --eval-cases 0 --quiet --out t.json",
    );
    assert!(out.contains("on the simulated wire's tanh model"), "{out}");
}

#[test]
fn density_refusals_name_what_is_missing() {
    let dir = workdir("refusals");
    // --model density without a [density] section.
    let o = sma(
        &dir,
        &["sim", "--temperatures", "21,50", "--model", "density"],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("no [density] section"),
        "{}",
        stderr(&o)
    );
    // A record that never cools through the transformation.
    common::sma_ok(&dir, "sim --temperatures 21,100 --step 0.5 --csv up.csv");
    let o = sma(&dir, &["fit", "--data", "up.csv", "--model", "density"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("cannot determine density.cells") && stderr(&o).contains("no cooling"),
        "{}",
        stderr(&o)
    );
    // ... and `--model all` fits the rest and says why the density is not.
    common::sma_ok(
        &dir,
        "sim --temperatures 21,100,21 --step 0.5 --csv loop.csv",
    );
    let o = sma(
        &dir,
        &[
            "fit", "--data", "up.csv", "--model", "all", "--out", "x.toml",
        ],
    );
    assert!(
        !o.status.success(),
        "tanh cannot fit a heating-only record either"
    );
    let o = sma(&dir, &["fit", "--data", "loop.csv", "--model", "all"]);
    ok(&o);
    // A plan needs levels and steps.
    let o = sma(
        &dir,
        &common::words("sim --plan forc --plan-levels 0 --csv p.csv"),
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--plan-levels"), "{}", stderr(&o));
    // The plan on the built-in model: 2 × 8 × 10 + 3 holds at most, 15 s each.
    let o = sma(
        &dir,
        &["sim", "--plan", "forc", "--sample", "15", "--csv", "p.csv"],
    );
    ok(&o);
    let rows = std::fs::read_to_string(dir.join("p.csv"))
        .expect("written")
        .lines()
        .count();
    assert!((120..=165).contains(&(rows - 2)), "{rows} rows");
    assert!(stderr(&o).contains("with the tanh model"), "{}", stderr(&o));
}

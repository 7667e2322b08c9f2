//! The `sma` binary, run as a real process.

use std::path::PathBuf;
use std::process::{Command, Output};

fn sma(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sma"))
        .args(args)
        .output()
        .expect("sma runs")
}

/// [`sma`], which must succeed.
fn sma_ok(args: &[&str]) -> Output {
    let o = sma(args);
    assert!(o.status.success(), "{}", stderr(&o));
    o
}

fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).expect("utf-8")
}

fn stderr(o: &Output) -> String {
    String::from_utf8(o.stderr.clone()).expect("utf-8")
}

/// `name` in a fresh scratch directory, removed when the first is dropped.
fn tmp(name: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join(name);
    (dir, path)
}

/// CSV rows as (header, rows of numbers or strings).
fn csv(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let header = lines
        .next()
        .expect("header")
        .split(',')
        .map(String::from)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

#[test]
fn temperature_sweep_writes_the_loop() {
    for model in ["tanh", "preisach"] {
        let o = sma_ok(&[
            "sim",
            "--temperatures",
            "21,100,55,45,100,21",
            "--step",
            "0.5",
            "--model",
            model,
            "--csv",
            "-",
        ]);
        let (h, rows) = csv(&stdout(&o));
        let (t, s) = (col(&h, "temperature_c"), col(&h, "strain_pct"));
        // 79/0.5 + 45/0.5 + 10/0.5 + 55/0.5 + 79/0.5 steps, plus the first row
        assert_eq!(rows.len(), 1 + 158 + 90 + 20 + 110 + 158, "{model}");
        let num = |r: &Vec<String>, i: usize| r[i].parse::<f64>().expect("number");
        assert_eq!(num(&rows[0], t), 21.0);
        assert!(
            num(&rows[158], s) > 3.29,
            "{model}: fully actuated at 100 °C"
        );
        assert!(
            num(rows.last().expect("rows"), s) < 0.05,
            "{model}: relaxed at 21 °C"
        );
        // 55 -> 45 -> 100 crosses 50 °C twice, on a minor loop: cooling and
        // reheating strains differ.
        let at50: Vec<f64> = rows[158..=158 + 90 + 20 + 110]
            .iter()
            .filter(|r| num(r, t) == 50.0)
            .map(|r| num(r, s))
            .collect();
        assert_eq!(at50.len(), 2, "{model}: 50 °C crossed twice");
        assert!(
            at50[0] - at50[1] > 0.01,
            "{model}: cooling {} above reheating {}",
            at50[0],
            at50[1]
        );
    }
}

#[test]
fn held_voltages_write_a_sampled_trajectory() {
    let (_dir, path) = tmp("holds.csv");
    sma_ok(&[
        "sim",
        "--voltages",
        "0,2.8,1.2,0",
        "--hold",
        "15",
        "--sample",
        "0.1",
        "--csv",
        path.to_str().expect("utf-8"),
    ]);
    let (h, rows) = csv(&std::fs::read_to_string(&path).expect("csv written"));
    for name in [
        "t_s",
        "voltage_v",
        "temperature_c",
        "strain_pct",
        "length_mm",
    ] {
        col(&h, name);
    }
    assert_eq!(rows.len(), 1 + 4 * 150);
    let num = |r: &Vec<String>, name: &str| r[col(&h, name)].parse::<f64>().expect("number");
    let end_of_hot = &rows[300];
    assert_eq!(num(end_of_hot, "t_s"), 30.0);
    assert!(num(end_of_hot, "strain_pct") > 3.29);
    assert!((num(end_of_hot, "temperature_c") - 99.7).abs() < 0.5);
    let l = num(end_of_hot, "length_mm");
    assert!((l - 130.0 * (1.0 - num(end_of_hot, "strain_pct") / 100.0)).abs() < 1e-5);
    assert_eq!(num(rows.last().expect("rows"), "t_s"), 60.0);
}

#[test]
fn validate_reports_the_figures() {
    let (_dir, path) = tmp("validate.json");
    let o = sma_ok(&["validate", "--json", path.to_str().expect("utf-8")]);
    assert!(stdout(&o).contains("major loop"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("json")).expect("valid json");
    for key in [
        "max_normalized_error",
        "rms_normalized_error",
        "tanh_major_loop_ms",
        "preisach_major_loop_ms",
    ] {
        assert!(v[key].as_f64().is_some(), "missing {key}: {v}");
    }
    let max = v["max_normalized_error"].as_f64().expect("number");
    let rms = v["rms_normalized_error"].as_f64().expect("number");
    assert!(max > 0.0 && max < 0.06, "max {max}");
    assert!(rms > 0.0 && rms < max, "rms {rms}");
    assert!(v["minor_loops"].as_array().expect("array").len() >= 3);
}

#[test]
fn bench_reports_every_key() {
    let o = sma_ok(&["bench", "--batches", "1", "--size", "4096", "--json", "-"]);
    let text = stdout(&o);
    let json_start = text.find('{').expect("json on stdout");
    let v: serde_json::Value = serde_json::from_str(&text[json_start..]).expect("valid json");
    for key in [
        "tanh_update_ns",
        "wire_hold_ns",
        "preisach_update_ns",
        "learn_transitions_per_s",
    ] {
        assert!(v[key].as_f64().expect(key) > 0.0, "{key}: {v}");
    }
}

#[test]
fn config_prints_every_key_and_reads_back() {
    let o = sma_ok(&["config"]);
    let text = stdout(&o);
    let parsed: toml::Table = toml::from_str(&text).expect("valid TOML");
    assert_eq!(parsed["wire"]["length_m"].as_float(), Some(0.13));
    assert_eq!(parsed["preisach"]["a_f_c"].as_float(), Some(75.0));
    // Every key line is preceded by a comment with a unit in brackets.
    let lines: Vec<&str> = text.lines().collect();
    for (i, l) in lines.iter().enumerate() {
        if l.contains(" = ") && !l.starts_with('#') {
            assert!(
                lines[i - 1].starts_with('#') && lines[i - 1].ends_with(']'),
                "undocumented: {l}"
            );
        }
    }
    let (_dir, path) = tmp("config.toml");
    std::fs::write(&path, &text).expect("write");
    let again = sma(&["config", "--config", path.to_str().expect("utf-8")]);
    assert_eq!(stdout(&again), text);
}

#[test]
fn a_config_file_changes_the_wire() {
    let (_dir, path) = tmp("long.toml");
    std::fs::write(&path, "[wire]\nlength_m = 0.26\n").expect("write");
    let o = sma_ok(&[
        "sim",
        "--voltages",
        "0",
        "--hold",
        "1",
        "--sample",
        "1",
        "--config",
        path.to_str().expect("utf-8"),
    ]);
    let (h, rows) = csv(&stdout(&o));
    let l: f64 = rows[0][col(&h, "length_mm")].parse().expect("number");
    assert!((l - 260.0).abs() < 0.01, "length {l}");
}

fn refused(args: &[&str], expect: &[&str]) {
    let o = sma(args);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{args:?} should exit 2: {}",
        stderr(&o)
    );
    let err = stderr(&o);
    for e in expect {
        assert!(
            err.contains(e),
            "{args:?}: stderr does not name {e:?}: {err}"
        );
    }
}

fn refused_config(body: &str, expect: &[&str]) {
    let (_dir, path) = tmp(&format!(
        "bad-{:x}.toml",
        body.len() * 31 + body.bytes().map(usize::from).sum::<usize>()
    ));
    std::fs::write(&path, body).expect("write");
    let p = path.to_str().expect("utf-8");
    refused(&["sim", "--temperatures", "21,50", "--config", p], expect);
    let mut with_path = expect.to_vec();
    with_path.push(p);
    refused(&["validate", "--config", p], &with_path);
}

#[test]
fn bad_configuration_is_refused_with_the_key() {
    refused_config("[wire]\nlength_m = -0.13\n", &["wire.length_m", "-0.13"]);
    refused_config(
        "[preisach]\na_s_c = 45.0\na_f_c = 40.0\n",
        &["preisach.a_f_c", "40"],
    );
    refused_config("[tanh]\na_h_per_c = nan\n", &["tanh.a_h_per_c", "NaN"]);
    refused_config("[tanh]\nfoo = 1.0\n", &["foo", "unknown field"]);
    refused_config("[preisach]\nm_s_c = \"hot\"\n", &["m_s_c", "invalid type"]);
    refused_config("[wires]\nlength_m = 1.0\n", &["wires"]);
    refused_config(
        "[sensors]\nposition_mm_per_count = 0.0\n",
        &["sensors.position_mm_per_count"],
    );
    refused(&["config", "--config", "/nonexistent/sma.toml"], &[]);
}

#[test]
fn bad_flags_are_refused_with_the_flag() {
    refused(
        &["sim", "--temperatures", "21,50", "--step", "0"],
        &["--step"],
    );
    refused(
        &["sim", "--temperatures", "21,nan"],
        &["--temperatures", "value 2"],
    );
    refused(&["sim", "--voltages", "0,3.5"], &["--voltages", "3.5"]);
    refused(&["sim", "--voltages", "0,-1"], &["--voltages", "-1"]);
    refused(&["sim", "--voltages", "1", "--hold", "-2"], &["--hold"]);
    refused(
        &["sim", "--voltages", "1", "--temperatures", "21"],
        &["cannot be used with"],
    );
    refused(&["sim"], &["required"]);
    refused(
        &["sim", "--temperatures", "21", "--model", "spring"],
        &["spring"],
    );
}

//! `sma fit`: identify a wire's constants from its data.

use std::path::{Path, PathBuf};

use clap::Args;
use serde_json::json;
use sma_model::ModelConfig;
use sma_model::fit::{
    PreisachFit, TanhFit, ThermalFit, fit_preisach, fit_tanh, fit_thermal, simulate_preisach,
    simulate_tanh,
};
use sma_model::fit_density::{DensityFit, DensityFitOptions, OFF_STRAIN, fit_density};

use crate::error::CliError;
use crate::output::{Output, write_json};
use crate::readlog::SessionLog;

/// Fit the tanh constants (Eq. 11–12), the Preisach constants (Ch. V), a
/// Preisach hysteron density (`--model density`) and the thermal constants
/// (Eq. 1) to a record, and write a configuration that `--config` accepts.
///
/// The record is a CSV with `temperature_c,strain_pct` columns (and
/// `t_s,voltage_v` for the thermal fit), as `sma sim` writes, or an MCAP
/// log's `/sma/samples`. Constants not fitted keep their values from
/// `--config` (or the defaults). A record whose `t_s` goes backwards is
/// refused (naming the row), and so is a fit whose RMS error is above 0.25
/// of the strain range (tanh, Preisach) or 10 °C (thermal): nothing is
/// written then.
#[derive(Debug, Args)]
pub struct FitArgs {
    /// The record (`.csv` or `.mcap`).
    #[arg(long, value_name = "FILE")]
    data: PathBuf,
    /// What to fit.
    #[arg(long, value_enum, default_value_t = What::All)]
    model: What,
    /// Write the fitted configuration (TOML) here.
    #[arg(long, value_name = "PARAMS.toml")]
    out: Option<PathBuf>,
    /// Write the report as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Plot the data against the fitted model (`.svg` or `.png`).
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
}

/// `--model`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum What {
    /// Tanh hysteresis from temperature–strain data.
    Tanh,
    /// Modified Preisach model (transformation temperatures, strain range)
    /// from temperature–strain data.
    Preisach,
    /// Thermal constants from voltage–temperature data (needs samples within holds).
    Thermal,
    /// A Preisach hysteron density on a 16 × 16 grid (the `[density]`
    /// section) and the strain range, by non-negative least squares, from
    /// temperature–strain data that heats and cools through the
    /// transformation (best: first-order reversal curves, `sma sim --plan
    /// forc`); noisy temperatures are made monotone between voltage changes
    /// first. With `[density]` written, learn, test and sim run this model
    /// instead of tanh.
    Density,
    /// All four (Preisach, density and thermal are skipped, with the
    /// reason, where the data cannot determine them).
    All,
}

struct Record {
    t_s: Vec<f64>,
    voltage_v: Vec<f64>,
    temperature_c: Vec<f64>,
    strain: Vec<f64>,
}

fn read(path: &Path) -> Result<Record, CliError> {
    let mut r = Record {
        t_s: vec![],
        voltage_v: vec![],
        temperature_c: vec![],
        strain: vec![],
    };
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
    {
        for m in SessionLog::read(path)?.messages(crate::log::SAMPLES) {
            r.t_s.push(m.f64("t_s"));
            r.voltage_v.push(m.f64("voltage_v"));
            r.temperature_c.push(m.f64("temperature_c"));
            r.strain.push(m.f64("strain_pct") / 100.0);
        }
        return Ok(r);
    }
    let mut c = crate::readlog::read_csv(
        path,
        &["temperature_c"],
        &["t_s", "voltage_v", "strain_pct"],
    )
    .map_err(|e| CliError::Usage(format!("--data {e}")))?;
    r.temperature_c = c.remove("temperature_c").unwrap_or_default();
    let n = r.temperature_c.len();
    let mut column = |name: &str| c.remove(name).unwrap_or_else(|| vec![f64::NAN; n]);
    r.t_s = column("t_s");
    r.voltage_v = column("voltage_v");
    r.strain = column("strain_pct")
        .into_iter()
        .map(|p| p / 100.0)
        .collect();
    Ok(r)
}

/// Physical constants from a thermal fit, keeping geometry and material:
/// `h = ρ c d / (4 τ)` and `R = 1 / (gain h A)`.
fn apply_thermal(cfg: &mut ModelConfig, f: &ThermalFit) {
    let w = &mut cfg.wire;
    w.convection_w_per_m2_k =
        w.density_kg_per_m3 * w.specific_heat_j_per_kg_k * w.diameter_m / (4.0 * f.time_constant_s);
    w.resistance_ohm = 1.0 / (f.gain_c_per_v2 * w.convection_w_per_m2_k * w.surface_m2());
    w.ambient_c = f.ambient_c;
}

/// Largest RMS error of a tanh or Preisach fit that is still a fit, as a
/// fraction of the strain range (the thesis' fits: 0.03 and 0.14). Above
/// it the record does not follow the model, and nothing is written.
pub const MAX_RMS_NORMALIZED: f64 = 0.25;
/// Largest RMS error of a thermal fit that is still a fit, °C (a
/// thermocouple's noise is well below 1 °C).
pub const MAX_THERMAL_RMS_C: f64 = 10.0;

/// Refuses a record whose time column goes backwards: the fits assume
/// samples in time order. `row` counts as the file does: CSV lines from 2
/// (after the header), MCAP samples from 1.
fn check_time_order(path: &Path, t_s: &[f64]) -> Result<(), CliError> {
    let csv = !path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    let mut last: Option<(usize, f64)> = None;
    for (i, &t) in t_s.iter().enumerate().filter(|(_, t)| t.is_finite()) {
        if let Some((j, before)) = last {
            if t < before {
                let (row, prev) = if csv {
                    (format!("line {}", i + 2), format!("line {}", j + 2))
                } else {
                    (format!("sample {}", i + 1), format!("sample {}", j + 1))
                };
                return Err(CliError::Usage(format!(
                    "--data {}: {row}: t_s {t} s is before {prev}'s {before} s; a record must be \
                     in time order (this one is reversed or shuffled)",
                    path.display()
                )));
            }
        }
        last = Some((i, t));
    }
    Ok(())
}

/// Refuses a fit whose RMS error is above `max`.
fn check_rms(path: &Path, what: &str, rms: f64, max: f64, unit: &str) -> Result<(), CliError> {
    if rms.is_finite() && rms <= max {
        return Ok(());
    }
    Err(CliError::Usage(format!(
        "--data {}: {what} fit has an RMS error of {}{unit}, above the {max}{unit} a usable fit \
         has: the record does not follow the model (check its columns and units); nothing written",
        path.display(),
        if rms.abs() < 1e6 {
            format!("{rms:.3}")
        } else {
            format!("{rms:.3e}")
        }
    )))
}

/// Runs `sma fit`.
pub fn run(cfg: &ModelConfig, args: &FitArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[
        ("--out", args.out.as_deref()),
        ("--json", args.json.as_deref()),
        ("--plot", args.plot.as_deref()),
    ])?;
    let data = read(&args.data)?;
    check_time_order(&args.data, &data.t_s)?;
    let fail = |what: &str, e: sma_model::fit::FitError| {
        CliError::Usage(format!("--data {}: {what}: {e}", args.data.display()))
    };
    let mut out_cfg = *cfg;
    let mut report = serde_json::Map::new();
    let mut tanh: Option<TanhFit> = None;
    let mut preisach: Option<PreisachFit> = None;
    let points: Vec<(f64, f64)> = data
        .temperature_c
        .iter()
        .zip(&data.strain)
        .filter(|(t, s)| t.is_finite() && s.is_finite())
        .map(|(&t, &s)| (t, s))
        .collect();
    if matches!(args.model, What::Tanh | What::All) {
        let f = fit_tanh(&points).map_err(|e| fail("tanh fit", e))?;
        check_rms(
            &args.data,
            "the tanh",
            f.rms_normalized_error,
            MAX_RMS_NORMALIZED,
            " of the strain range",
        )?;
        out_cfg.tanh = f.params;
        crate::outln!(
            "tanh: H {:.4} %, ct_l {:.2} °C, ct_r {:.2} °C, a_h {:.4} /°C, s_h {:.2e} /°C, c_s {:.4} %; \
             max normalized error {:.4}, RMS {:.4} over {} points (thesis: 0.03)",
            f.params.h * 100.0,
            f.params.ct_l_c,
            f.params.ct_r_c,
            f.params.a_h_per_c,
            f.params.s_h_per_c,
            f.params.c_s * 100.0,
            f.max_normalized_error,
            f.rms_normalized_error,
            f.points
        )?;
        report.insert(
            "tanh".into(),
            json!({"h": f.params.h, "ct_l_c": f.params.ct_l_c, "ct_r_c": f.params.ct_r_c, "a_h_per_c": f.params.a_h_per_c,
                   "s_h_per_c": f.params.s_h_per_c, "c_s": f.params.c_s,
                   "max_normalized_error": f.max_normalized_error, "rms_normalized_error": f.rms_normalized_error,
                   "points": f.points}),
        );
        tanh = Some(f);
    }
    if matches!(args.model, What::Preisach | What::All) {
        match fit_preisach(&points) {
            Ok(f) => {
                check_rms(
                    &args.data,
                    "the Preisach",
                    f.rms_normalized_error,
                    MAX_RMS_NORMALIZED,
                    " of the strain range",
                )?;
                out_cfg.preisach = f.params;
                let p = &f.params;
                crate::outln!(
                    "Preisach: M_s {:.2}, M_f {:.2}, A_s {:.2}, A_f {:.2} °C, strain {:.4}–{:.4} %; \
                     max normalized error {:.4}, RMS {:.4} over {} points (thesis: 0.14 vs its rig)",
                    p.m_s_c,
                    p.m_f_c,
                    p.a_s_c,
                    p.a_f_c,
                    p.strain_min * 100.0,
                    p.strain_max * 100.0,
                    f.max_normalized_error,
                    f.rms_normalized_error,
                    f.points
                )?;
                report.insert(
                    "preisach".into(),
                    json!({"m_s_c": p.m_s_c, "m_f_c": p.m_f_c, "a_s_c": p.a_s_c, "a_f_c": p.a_f_c,
                           "strain_min": p.strain_min, "strain_max": p.strain_max,
                           "max_normalized_error": f.max_normalized_error,
                           "rms_normalized_error": f.rms_normalized_error, "points": f.points}),
                );
                preisach = Some(f);
            }
            Err(e) if args.model == What::All => {
                eprintln!("Preisach: not fitted ({e}); it keeps its configured constants");
                report.insert("preisach".into(), json!({"not_fitted": e.to_string()}));
            }
            Err(e) => return Err(fail("Preisach fit", e)),
        }
    }
    let density = if matches!(args.model, What::Density | What::All) {
        fit_density_arm(
            cfg,
            args,
            &data,
            &points,
            tanh.as_ref(),
            &mut out_cfg,
            &mut report,
        )?
    } else {
        None
    };
    if matches!(args.model, What::Thermal | What::All) {
        let samples: Vec<(f64, f64, f64)> = (0..data.t_s.len())
            .map(|i| (data.t_s[i], data.voltage_v[i], data.temperature_c[i]))
            .filter(|(t, v, c)| t.is_finite() && v.is_finite() && c.is_finite())
            .collect();
        match fit_thermal(&samples) {
            Ok(f) => {
                check_rms(&args.data, "the thermal", f.rms_c, MAX_THERMAL_RMS_C, " °C")?;
                apply_thermal(&mut out_cfg, &f);
                crate::outln!(
                    "thermal: τ {:.3} s, gain {:.3} °C/V², ambient {:.2} °C (RMS {:.3} °C over {} points) → \
                     convection {:.1} W/(m²·K), resistance {:.3} Ω",
                    f.time_constant_s,
                    f.gain_c_per_v2,
                    f.ambient_c,
                    f.rms_c,
                    f.points,
                    out_cfg.wire.convection_w_per_m2_k,
                    out_cfg.wire.resistance_ohm
                )?;
                report.insert(
                    "thermal".into(),
                    json!({"time_constant_s": f.time_constant_s, "gain_c_per_v2": f.gain_c_per_v2, "ambient_c": f.ambient_c,
                           "rms_c": f.rms_c, "points": f.points,
                           "convection_w_per_m2_k": out_cfg.wire.convection_w_per_m2_k,
                           "resistance_ohm": out_cfg.wire.resistance_ohm}),
                );
            }
            Err(e) if args.model == What::All => {
                eprintln!(
                    "thermal: not fitted ({e}); the wire keeps its configured thermal constants"
                );
                report.insert("thermal".into(), json!({"not_fitted": e.to_string()}));
            }
            Err(e) => return Err(fail("thermal fit", e)),
        }
    }
    out_cfg.validate().map_err(|source| CliError::Param {
        origin: "fitted configuration".into(),
        source,
    })?;
    if let Some(path) = &args.out {
        let mut o = Output::create(path)?;
        o.line(&format!(
            "# Fitted by `sma fit` from {} ({}).",
            args.data.display(),
            report.keys().cloned().collect::<Vec<_>>().join(", ")
        ))?;
        o.line(&crate::config::render(&out_cfg))?;
        o.finish()?;
    }
    if let Some(path) = &args.json {
        write_json(path, &serde_json::Value::Object(report))?;
    }
    if let Some(path) = &args.plot {
        let temps: Vec<f64> = points.iter().map(|p| p.0).collect();
        let curve = |strains: Vec<f64>| -> Vec<(f64, f64)> {
            temps
                .iter()
                .copied()
                .zip(strains.into_iter().map(|s| s * 100.0))
                .collect()
        };
        let measured: Vec<(f64, f64)> = points.iter().map(|&(t, s)| (t, s * 100.0)).collect();
        let mut series = vec![("data", measured)];
        if let Some(f) = &tanh {
            series.push(("fitted tanh model", curve(simulate_tanh(&f.params, &temps))));
        }
        if let Some(f) = &preisach {
            let s = simulate_preisach(&f.params, &temps).map_err(|source| CliError::Param {
                origin: "fitted configuration".into(),
                source,
            })?;
            series.push(("fitted Preisach model", curve(s)));
        }
        if let Some(f) = &density {
            let p = sma_model::PreisachParams {
                strain_min: f.strain_min,
                strain_max: f.strain_max,
                ..out_cfg.preisach
            };
            let s = sma_model::fit_density::simulate_density(&p, &f.density, &f.temperatures_c)
                .map_err(|source| CliError::Param {
                    origin: "fitted configuration".into(),
                    source,
                })?;
            series.push(("fitted density Preisach model", curve(s)));
        }
        if series.len() == 1 {
            return Err(CliError::Usage(format!(
                "--plot {}: draws data against a hysteresis fit; --model thermal has none",
                path.display()
            )));
        }
        crate::plot::hysteresis(path, &series, "data against the fit")?;
    }
    Ok(())
}

/// `--model density` (and its part of `--model all`): fits the density,
/// reports the residuals next to the tanh fit's, and puts `[density]` and
/// the strain range into the output configuration. The plane is moved by
/// the configuration's bias-stress shift (`[physics]`), since the record is
/// in wire temperatures and the model sees them shifted.
fn fit_density_arm(
    cfg: &ModelConfig,
    args: &FitArgs,
    data: &Record,
    points: &[(f64, f64)],
    tanh: Option<&TanhFit>,
    out_cfg: &mut ModelConfig,
    report: &mut serde_json::Map<String, serde_json::Value>,
) -> Result<Option<DensityFit>, CliError> {
    // The voltages of the same rows as `points`, if the record has them.
    let volts: Vec<f64> = data
        .temperature_c
        .iter()
        .zip(&data.strain)
        .zip(&data.voltage_v)
        .filter(|((t, s), _)| t.is_finite() && s.is_finite())
        .map(|(_, &v)| v)
        .collect();
    let volts = volts.iter().all(|v| v.is_finite()).then_some(&volts[..]);
    let f = match fit_density(points, volts, &DensityFitOptions::default()) {
        Ok(f) => f,
        Err(e) if args.model == What::All => {
            eprintln!("density: not fitted ({e}); [density] keeps its configured cells");
            report.insert("density".into(), json!({"not_fitted": e.to_string()}));
            return Ok(None);
        }
        Err(e) => {
            return Err(CliError::Usage(format!(
                "--data {}: density fit: {e}",
                args.data.display()
            )));
        }
    };
    let range = f.strain_max - f.strain_min;
    check_rms(
        &args.data,
        "the density",
        f.rms_error / range,
        MAX_RMS_NORMALIZED,
        " of the strain range",
    )?;
    let shift = cfg.physics.transformation_shift_c();
    out_cfg.density = sma_model::DensityParams {
        lo_c: f.density.lo_c - shift,
        hi_c: f.density.hi_c - shift,
        ..f.density
    };
    out_cfg.preisach.strain_min = f.strain_min;
    out_cfg.preisach.strain_max = f.strain_max;
    // The tanh fit's residuals in the same terms, where it was made.
    let tanh_terms = tanh.map(|t| {
        let temps: Vec<f64> = points.iter().map(|p| p.0).collect();
        let model = simulate_tanh(&t.params, &temps);
        let errs: Vec<f64> = model
            .iter()
            .zip(points)
            .map(|(m, p)| (m - p.1).abs())
            .collect();
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
        let off = errs.iter().filter(|&&e| e > OFF_STRAIN).count();
        let max = errs.iter().copied().fold(0.0, f64::max);
        (max, rms, off)
    });
    crate::outln!(
        "density: {} cells over {:.2}–{:.2} °C ({:.2} °C each, {} with mass), strain {:.4}–{:.4} %; \
         max error {:.4} %, RMS {:.4} % strain, {} of {} points more than {} % off{}",
        sma_model::DENSITY_VALUES,
        f.density.lo_c,
        f.density.hi_c,
        f.density.cell_width_c(),
        f.cells_used,
        f.strain_min * 100.0,
        f.strain_max * 100.0,
        f.max_error * 100.0,
        f.rms_error * 100.0,
        f.points_off,
        f.points,
        OFF_STRAIN * 100.0,
        match tanh_terms {
            Some((max, rms, off)) => format!(
                " (the tanh fit: max {:.4} %, RMS {:.4} %, {off} off)",
                max * 100.0,
                rms * 100.0
            ),
            None => String::new(),
        }
    )?;
    if args.out.is_some() {
        crate::outln!(
            "density: the written [density] section makes learn, test and sim run this \
             Preisach model instead of tanh (remove the section to learn on tanh)"
        )?;
    }
    let mut entry = json!({
        "lo_c": out_cfg.density.lo_c, "hi_c": out_cfg.density.hi_c,
        "cells": out_cfg.density.cells.to_vec(),
        "stress_shift_c": shift,
        "strain_min": f.strain_min, "strain_max": f.strain_max,
        "max_error_pct": f.max_error * 100.0, "rms_error_pct": f.rms_error * 100.0,
        "points_off": f.points_off, "off_pct": OFF_STRAIN * 100.0,
        "points": f.points, "cells_used": f.cells_used,
        "temperatures_from_voltages": volts.is_some(),
    });
    if let Some((max, rms, off)) = tanh_terms {
        entry["tanh_max_error_pct"] = json!(max * 100.0);
        entry["tanh_rms_error_pct"] = json!(rms * 100.0);
        entry["tanh_points_off"] = json!(off);
    }
    report.insert("density".into(), entry);
    Ok(Some(f))
}

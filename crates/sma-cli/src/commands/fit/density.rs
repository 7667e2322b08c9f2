//! `sma fit --model density`: the hysteron density, its report and its
//! `[density]` section.

use serde_json::json;
use sma_model::ModelConfig;
use sma_model::fit::{TanhFit, simulate_tanh};
use sma_model::fit_density::{DensityFit, DensityFitOptions, OFF_STRAIN, fit_density};

use super::{FitArgs, MAX_RMS_NORMALIZED, Record, What, check_rms};
use crate::error::CliError;

/// `--model density` (and its part of `--model all`): fits the density,
/// reports the residuals next to the tanh fit's, and puts `[density]` and
/// the strain range into the output configuration. The plane is moved by
/// the configuration's bias-stress shift (`[physics]`), since the record is
/// in wire temperatures and the model sees them shifted.
pub(super) fn fit_density_arm(
    cfg: &ModelConfig,
    args: &FitArgs,
    data: &Record,
    points: &[(f64, f64)],
    tanh: Option<(&TanhFit, bool)>,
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
    let tanh_terms = tanh.map(|(t, starts_heating)| {
        let temps: Vec<f64> = points.iter().map(|p| p.0).collect();
        let model = simulate_tanh(&t.params, &temps, starts_heating);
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

//! The thermal part of `sma fit`: the strain range of a record without a
//! hysteresis fit, the thermal constants written into the configuration,
//! and their report.

use serde_json::json;
use sma_model::fit::{
    LatentHeatFit, PreisachFit, RigSample, STRAIN_TOLERANCE, TanhFit, ThermalFit, fit_latent_heat,
    fit_thermal, holds, start_state,
};
use sma_model::{Direction, ModelConfig, Preisach, TanhHysteresis};

use super::{FitArgs, Fitted, MAX_THERMAL_RMS_C, Record, check_rms, fail, pct, skippable};
use crate::error::CliError;

/// `--model thermal` (and its part of `--model all`, which goes on without
/// it where the record cannot determine it): the thermal constants, then
/// the latent heat by replaying the record on the better of the hysteresis
/// fits, and their report.
pub(super) fn fit_thermal_arm(
    cfg: &ModelConfig,
    args: &FitArgs,
    data: &Record,
    (tanh, preisach): (Option<&TanhFit>, Option<&PreisachFit>),
    out_cfg: &mut ModelConfig,
    report: &mut serde_json::Map<String, serde_json::Value>,
) -> Result<(), CliError> {
    let samples: Vec<RigSample> = (0..data.t_s.len())
        .map(|i| RigSample {
            time_s: data.t_s[i],
            voltage_v: data.voltage_v[i],
            temperature_c: data.temperature_c[i],
            strain: data.strain[i],
        })
        .filter(|s| s.time_s.is_finite() && s.voltage_v.is_finite() && s.temperature_c.is_finite())
        .collect();
    // The strain of full martensite and austenite, which turns strain into
    // phase: from the better hysteresis fit, else the record's.
    let better_preisach = match (tanh, preisach) {
        (Some(t), Some(p)) => p.rms_normalized_error < t.rms_normalized_error,
        (None, Some(_)) => true,
        _ => false,
    };
    let range = match (tanh, preisach) {
        (_, Some(p)) if better_preisach => (p.params.strain_min, p.params.strain_max),
        (Some(t), _) => (t.params.c_s, t.params.c_s + t.params.h),
        _ => record_strain_range(&samples),
    };
    let f = match fit_thermal(&samples, range, &cfg.wire, args.sample) {
        Ok(f) => f,
        Err(e) if skippable(args, &e) => {
            eprintln!("thermal: not fitted ({e}); the wire keeps its configured thermal constants");
            report.insert("thermal".into(), json!({"not_fitted": e.to_string()}));
            return Ok(());
        }
        Err(e) => return Err(fail(args, "thermal fit", e)),
    };
    check_rms(
        &args.data,
        "the thermal",
        f.residuals.rms_c,
        MAX_THERMAL_RMS_C,
        " °C",
    )?;
    let heating = holds(&samples.iter().map(|s| s.voltage_v).collect::<Vec<_>>())
        .first()
        .is_none_or(|h| h.direction == Direction::Heating);
    let t0 = samples[0].temperature_c;
    let fitted = if better_preisach {
        preisach.and_then(|p| {
            let mut h = Preisach::<64>::new(p.params, t0).ok()?;
            start_state(&mut h, t0, heating);
            Some(Fitted::Preisach(Box::new(h)))
        })
    } else {
        tanh.map(|t| {
            let mut h = TanhHysteresis::<64>::new(t.params, t0);
            start_state(&mut h, t0, heating);
            Fitted::Tanh(Box::new(h))
        })
    };
    let latent = match &fitted {
        Some(Fitted::Tanh(h)) => Some(fit_latent_heat(&samples, &f, h.as_ref())),
        Some(Fitted::Preisach(h)) => Some(fit_latent_heat(&samples, &f, h.as_ref())),
        None => None,
    }
    .transpose()
    .map_err(|e| fail(args, "latent heat", e))?;
    apply_thermal(out_cfg, &f, latent.as_ref());
    report_thermal(report, out_cfg, &f, latent.as_ref(), &fitted)
}

/// The strain of full martensite and austenite when no hysteresis was
/// fitted: the lowest and highest settled strain of the record's holds.
fn record_strain_range(samples: &[RigSample]) -> (f64, f64) {
    let v: Vec<f64> = samples.iter().map(|s| s.voltage_v).collect();
    let means: Vec<f64> = holds(&v)
        .iter()
        .filter_map(|h| {
            let tail: Vec<f64> = samples[h.start + (h.end - h.start) * 3 / 5..h.end]
                .iter()
                .map(|s| s.strain)
                .filter(|s| s.is_finite())
                .collect();
            (!tail.is_empty()).then(|| tail.iter().sum::<f64>() / tail.len() as f64)
        })
        .collect();
    let lo = means.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = means.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (lo, hi)
}

/// Writes a thermal fit into the configuration: the wire's martensitic
/// resistance, convection and coolant temperature; the resistance ratio,
/// its temperature coefficient and the latent heat (1, 0 and 0 where the
/// record does not determine them, which is what the fit assumed); no
/// stress shift, since the hysteresis was fitted at the rig's stress.
fn apply_thermal(cfg: &mut ModelConfig, f: &ThermalFit, latent: Option<&LatentHeatFit>) {
    cfg.wire.resistance_ohm = f.wire.resistance_ohm;
    cfg.wire.convection_w_per_m2_k = f.wire.convection_w_per_m2_k;
    cfg.wire.ambient_c = f.wire.ambient_c;
    let p = &mut cfg.physics;
    p.austenite_resistance_ratio = f.physics.austenite_resistance_ratio;
    p.resistance_tc_per_c = f.physics.resistance_tc_per_c;
    p.latent_heat_j_per_kg = latent.and_then(|l| l.latent_heat_j_per_kg).unwrap_or(0.0);
    p.reference_stress_mpa = p.stress_mpa;
}

fn report_thermal(
    report: &mut serde_json::Map<String, serde_json::Value>,
    out: &ModelConfig,
    f: &ThermalFit,
    latent: Option<&LatentHeatFit>,
    fitted: &Option<Fitted>,
) -> Result<(), CliError> {
    let s = &f.steady;
    let (cmin, cmax) = s.coolant.span_c();
    let coolant = if s.coolant.measured {
        format!(
            "coolant {:.2} °C ({cmin:.2}–{cmax:.2} °C at {} holds of 0 V)",
            f.ambient_c,
            s.coolant.points.len()
        )
    } else {
        format!("coolant {:.2} °C (fitted: no hold at 0 V)", f.ambient_c)
    };
    let ratio = match s.austenite_resistance_ratio {
        Some(r) => format!("R_A/R_M {r:.3} ± {:.3}", s.ratio_standard_error),
        None => "R_A/R_M not determined (kept at 1)".into(),
    };
    let tc = match s.resistance_tc_per_c {
        Some(a) => format!("temperature coefficient {a:.2e} /°C"),
        None => "temperature coefficient not determined (kept at 0)".into(),
    };
    crate::outln!(
        "steady state: {coolant}; K0 = R_M·hA {:.5} V²/°C (gain {:.3} °C/V²), {ratio}, {tc}; \
         residual max {:.3} °C, RMS {:.3} °C over {} settled holds",
        s.k0_v2_per_c,
        f.gain_c_per_v2,
        s.residuals.max_c,
        s.residuals.rms_c,
        s.holds
    )?;
    if s.residuals.rms_c > 3.0 * s.noise_rms_c && s.residuals.rms_c > 0.3 {
        // A record without measurable sensor noise (a simulation's) has no
        // ratio worth printing.
        let against = if s.noise_rms_c >= 0.01 {
            format!(
                "{:.0} times what the sensor noise explains",
                s.residuals.rms_c / s.noise_rms_c
            )
        } else {
            "with no sensor noise in the record to explain it".to_string()
        };
        eprintln!(
            "steady state: the settled holds scatter {:.2} °C RMS about the fit, {against}: the \
             coolant drifts between the holds at 0 V (or the holds do not settle), and the \
             constants carry that error; hold 0 V more often",
            s.residuals.rms_c,
        );
    }
    let tau = match &f.transient {
        Ok(t) => format!(
            "τ {:.3} ± {:.3} s from {} holds without a phase change (their residual max {:.3} °C, RMS {:.3} °C)",
            t.time_constant_s, t.standard_error_s, t.holds, t.residuals.max_c, t.residuals.rms_c
        ),
        Err(e) => format!(
            "τ not determined ({e}); kept the configured convection, τ {:.3} s",
            f.time_constant_s
        ),
    };
    crate::outln!(
        "thermal: {tau} → convection {:.1} W/(m²·K), resistance {:.3} Ω (martensite, 20 °C); \
         model residual max {:.3} °C, RMS {:.3} °C over {} points (measured phase, no latent heat)",
        out.wire.convection_w_per_m2_k,
        out.wire.resistance_ohm,
        f.residuals.max_c,
        f.residuals.rms_c,
        f.residuals.points
    )?;
    let (latent_json, replay_json) = report_latent(latent, fitted)?;
    let (tau_se, tau_holds, tau_err) = match &f.transient {
        Ok(t) => (json!(t.standard_error_s), json!(t.holds), json!(null)),
        Err(e) => (json!(null), json!(0), json!(e.to_string())),
    };
    let transient = f.transient.as_ref().ok().map(|t| {
        json!({"max_c": t.residuals.max_c, "rms_c": t.residuals.rms_c, "points": t.residuals.points})
    });
    report.insert(
        "thermal".into(),
        json!({"time_constant_s": f.time_constant_s, "gain_c_per_v2": f.gain_c_per_v2,
               "ambient_c": f.ambient_c, "rms_c": f.residuals.rms_c, "max_c": f.residuals.max_c,
               "points": f.points,
               "convection_w_per_m2_k": out.wire.convection_w_per_m2_k,
               "resistance_ohm": out.wire.resistance_ohm,
               "k0_v2_per_c": s.k0_v2_per_c,
               "austenite_resistance_ratio": s.austenite_resistance_ratio,
               "austenite_resistance_ratio_standard_error": s.austenite_resistance_ratio.map(|_| s.ratio_standard_error),
               "resistance_tc_per_c": s.resistance_tc_per_c,
               "time_constant_standard_error_s": tau_se,
               "time_constant_holds": tau_holds,
               "time_constant_not_determined": tau_err,
               "noise_c": f.noise_c,
               "coolant": {"measured": s.coolant.measured, "min_c": cmin, "max_c": cmax,
                           "points": s.coolant.points.iter().map(|p| json!([p.0, p.1])).collect::<Vec<_>>()},
               "steady_state": {"holds": s.holds, "max_c": s.residuals.max_c, "rms_c": s.residuals.rms_c,
                                "noise_rms_c": s.noise_rms_c,
                                "phase_min": s.phase_span.0, "phase_max": s.phase_span.1},
               "transient": transient,
               "latent_heat_j_per_kg": latent.and_then(|l| l.latent_heat_j_per_kg),
               "latent_heat": latent_json,
               "replay": replay_json}),
    );
    Ok(())
}

/// Prints the latent heat and the replay on the fitted wire; their JSON
/// (`null` without a latent-heat fit).
fn report_latent(
    latent: Option<&LatentHeatFit>,
    fitted: &Option<Fitted>,
) -> Result<(serde_json::Value, serde_json::Value), CliError> {
    let hysteresis = match fitted {
        Some(Fitted::Tanh(_)) => "tanh",
        Some(Fitted::Preisach(_)) => "Preisach",
        None => "",
    };
    let mut latent_json = json!(null);
    let mut replay_json = json!(null);
    match latent {
        Some(l) => {
            match l.latent_heat_j_per_kg {
                Some(v) => crate::outln!(
                    "latent heat: {v:.0} J/kg (transient RMS of the {} transforming holds {:.3} → {:.3} °C)",
                    l.holds,
                    l.transient_rms_without_c,
                    l.transient_rms_best_c
                )?,
                None => crate::outln!(
                    "latent heat: not determined ({}; best {:.0} J/kg, transient RMS {:.3} → {:.3} °C); kept at 0",
                    l.not_determined.unwrap_or("no clear improvement"),
                    l.best_j_per_kg,
                    l.transient_rms_without_c,
                    l.transient_rms_best_c
                )?,
            }
            let r = &l.replay;
            crate::outln!(
                "replay on the fitted wire ({hysteresis} hysteresis): temperature max {:.3} °C, RMS {:.3} °C; \
                 strain max {:.4} %, RMS {:.4} %, {} of {} points off by more than {} %",
                r.temperature.max_c,
                r.temperature.rms_c,
                pct(r.strain.max),
                pct(r.strain.rms),
                r.strain.over_tolerance,
                r.strain.points,
                pct(STRAIN_TOLERANCE)
            )?;
            latent_json = json!({"best_j_per_kg": l.best_j_per_kg,
                "transient_rms_without_c": l.transient_rms_without_c,
                "transient_rms_best_c": l.transient_rms_best_c,
                "holds": l.holds, "points": l.points,
                "not_determined": l.not_determined});
            replay_json = json!({"hysteresis": hysteresis.to_lowercase(),
                "max_c": r.temperature.max_c, "rms_c": r.temperature.rms_c,
                "max_residual_pct": pct(r.strain.max), "rms_residual_pct": pct(r.strain.rms),
                "points_over_0_05_pct": r.strain.over_tolerance, "points": r.strain.points});
        }
        None => crate::outln!(
            "latent heat: not determined (needs a hysteresis fitted to the same record: --model all)"
        )?,
    }
    Ok((latent_json, replay_json))
}

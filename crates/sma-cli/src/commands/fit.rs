//! `sma fit`: identify a wire's constants from its data.

use std::path::{Path, PathBuf};

use clap::Args;
use serde_json::json;
use sma_model::fit::{
    FitError, LatentHeatFit, PreisachFit, RigSample, STRAIN_TOLERANCE, StrainResiduals, TanhFit,
    ThermalFit, directions_from_temperatures, directions_from_voltages, fit_latent_heat,
    fit_preisach, fit_tanh, fit_thermal, holds, simulate_preisach, simulate_tanh, start_state,
};
use sma_model::fit_density::{DensityFit, DensityFitOptions, OFF_STRAIN, fit_density};
use sma_model::{Direction, ModelConfig, Preisach, TanhHysteresis};

use crate::error::CliError;
use crate::output::{Output, write_json};
use crate::readlog::SessionLog;

/// Fit the tanh constants (Eq. 11–12), the Preisach constants (Ch. V), a
/// Preisach hysteron density (`--model density`) and the heat balance of a
/// real wire to a record, and write a configuration that `--config` accepts.
///
/// The record is a CSV with `temperature_c,strain_pct` columns (and
/// `t_s,voltage_v` for the thermal fit), as `sma sim` writes, or an MCAP
/// log's `/sma/samples`. Heating and cooling are read from the commanded
/// voltages (a hold above the previous one heats), which sensor noise cannot
/// flip; a sweep without voltages uses its temperatures.
///
/// The thermal fit reads the settled end of every hold for the coolant
/// temperature (holds at 0 V), `K0 = R_M·hA` and the ratio
/// `R_A/R_M` in `V²/(T − T∞) = K0 (1 + (R_A/R_M − 1) ξ)`, ξ the austenite
/// fraction from the strain (and the resistance's temperature coefficient
/// where the record determines it); the time constant from holds that do
/// not change phase, where latent heat cannot lengthen it, hence the
/// convection and `R_M`; and the latent heat by replaying the holds that
/// transform on the fitted wire. What the record cannot determine is said
/// and left as configured (convection) or off (ratio 1, latent heat 0).
///
/// Every fit reports its largest and RMS residual (strain in %,
/// temperature in °C) and how many points are more than 0.05 % strain off.
/// Constants not fitted keep their values from `--config` (or the
/// defaults). Nothing is written for a record whose `t_s` goes backwards
/// (naming the row), a fit whose RMS error is above 0.25 of the strain
/// range (tanh, Preisach) or 10 °C (thermal), or a fitted constant outside
/// its physical range (naming the key and value).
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
    /// `--json` alone or `--json -`: to standard output, the one-line
    /// summary then on standard error.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
    /// Plot the data against the fitted model (`.svg` or `.png`).
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    /// The `--sample` a device record was made with (`sma sim --port DEV
    /// --sample S`), s. A device's samples are spaced by it plus the link's
    /// latency, so without it the fit cannot tell when each voltage was
    /// switched on, and reads each transient from its hold's first sample
    /// only (often too little for the time constant). An evenly spaced
    /// record (a simulation) needs none.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    sample: Option<f64>,
}

impl FitArgs {
    /// Every model fitted to `data`, the configuration written to `out`
    /// (what `sma adapt` runs).
    pub fn new(data: PathBuf, out: PathBuf) -> Self {
        Self {
            data,
            model: What::All,
            out: Some(out),
            json: None,
            plot: None,
            sample: None,
        }
    }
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

/// Strain in percent for reports.
fn pct(strain: f64) -> f64 {
    strain * 100.0
}

/// The residual part of a hysteresis fit's report line and JSON.
fn strain_report(r: &StrainResiduals) -> (String, serde_json::Value) {
    (
        format!(
            "residual max {:.4} %, RMS {:.4} %, {} of {} points off by more than {} %",
            pct(r.max),
            pct(r.rms),
            r.over_tolerance,
            r.points,
            pct(STRAIN_TOLERANCE)
        ),
        json!({"max_residual_pct": pct(r.max), "rms_residual_pct": pct(r.rms),
               "points_over_0_05_pct": r.over_tolerance}),
    )
}

/// Adds the keys of `extra` (an object) to `into` (an object).
fn merge(into: &mut serde_json::Value, extra: serde_json::Value) {
    if let (Some(a), serde_json::Value::Object(b)) = (into.as_object_mut(), extra) {
        a.extend(b);
    }
}

/// The fitted hysteresis a replay runs on.
enum Fitted {
    Tanh(Box<TanhHysteresis<64>>),
    Preisach(Box<Preisach<64>>),
}

/// Runs `sma fit`.
pub fn run(cfg: &ModelConfig, args: &FitArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[
        ("--out", args.out.as_deref()),
        ("--json", args.json.as_deref()),
        ("--plot", args.plot.as_deref()),
    ])?;
    if let Some(s) = args.sample {
        if !(s.is_finite() && s > 0.0) {
            return Err(CliError::Usage(format!(
                "--sample {s}: must be a positive number of seconds"
            )));
        }
    }
    let data = read(&args.data)?;
    check_time_order(&args.data, &data.t_s)?;
    let fail = |what: &str, e: FitError| {
        CliError::Usage(format!("--data {}: {what}: {e}", args.data.display()))
    };
    // A constant outside its physical range ends the fit whatever --model
    // is: the record does not describe a wire, and nothing is written.
    let skippable = |e: &FitError| !matches!(e, FitError::OutOfRange(_));
    let mut out_cfg = *cfg;
    let mut report = serde_json::Map::new();
    let mut tanh: Option<TanhFit> = None;
    let mut preisach: Option<PreisachFit> = None;
    let rows: Vec<usize> = (0..data.temperature_c.len())
        .filter(|&i| data.temperature_c[i].is_finite() && data.strain[i].is_finite())
        .collect();
    let points: Vec<(f64, f64)> = rows
        .iter()
        .map(|&i| (data.temperature_c[i], data.strain[i]))
        .collect();
    // Heating and cooling from the commanded voltages where the record has
    // them (noise cannot flip those), else from the temperatures.
    let voltages: Vec<f64> = rows.iter().map(|&i| data.voltage_v[i]).collect();
    let directions = if !voltages.is_empty() && voltages.iter().all(|v| v.is_finite()) {
        directions_from_voltages(&voltages)
    } else {
        directions_from_temperatures(&points.iter().map(|p| p.0).collect::<Vec<_>>())
    };
    let starts_heating = directions.first() != Some(&Direction::Cooling);
    if matches!(args.model, What::Tanh | What::All) {
        let f = fit_tanh(&points, &directions).map_err(|e| fail("tanh fit", e))?;
        check_rms(
            &args.data,
            "the tanh",
            f.rms_normalized_error,
            MAX_RMS_NORMALIZED,
            " of the strain range",
        )?;
        out_cfg.tanh = f.params;
        let (line, extra) = strain_report(&f.residuals);
        crate::outln!(
            "tanh: H {:.4} %, ct_l {:.2} °C, ct_r {:.2} °C, a_h {:.4} /°C, s_h {:.2e} /°C, c_s {:.4} %; \
             max normalized error {:.4}, RMS {:.4} over {} points (thesis: 0.03); {line}",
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
        let mut j = json!({"h": f.params.h, "ct_l_c": f.params.ct_l_c, "ct_r_c": f.params.ct_r_c, "a_h_per_c": f.params.a_h_per_c,
               "s_h_per_c": f.params.s_h_per_c, "c_s": f.params.c_s,
               "max_normalized_error": f.max_normalized_error, "rms_normalized_error": f.rms_normalized_error,
               "points": f.points});
        merge(&mut j, extra);
        report.insert("tanh".into(), j);
        tanh = Some(f);
    }
    if matches!(args.model, What::Preisach | What::All) {
        match fit_preisach(&points, &directions) {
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
                let (line, extra) = strain_report(&f.residuals);
                crate::outln!(
                    "Preisach: M_s {:.2}, M_f {:.2}, A_s {:.2}, A_f {:.2} °C, strain {:.4}–{:.4} %; \
                     max normalized error {:.4}, RMS {:.4} over {} points (thesis: 0.14 vs its rig); {line}",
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
                let mut j = json!({"m_s_c": p.m_s_c, "m_f_c": p.m_f_c, "a_s_c": p.a_s_c, "a_f_c": p.a_f_c,
                       "strain_min": p.strain_min, "strain_max": p.strain_max,
                       "max_normalized_error": f.max_normalized_error,
                       "rms_normalized_error": f.rms_normalized_error, "points": f.points});
                merge(&mut j, extra);
                report.insert("preisach".into(), j);
                preisach = Some(f);
            }
            Err(e) if args.model == What::All && skippable(&e) => {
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
            tanh.as_ref().map(|t| (t, starts_heating)),
            &mut out_cfg,
            &mut report,
        )?
    } else {
        None
    };
    if matches!(args.model, What::Thermal | What::All) {
        let samples: Vec<RigSample> = (0..data.t_s.len())
            .map(|i| RigSample {
                time_s: data.t_s[i],
                voltage_v: data.voltage_v[i],
                temperature_c: data.temperature_c[i],
                strain: data.strain[i],
            })
            .filter(|s| {
                s.time_s.is_finite() && s.voltage_v.is_finite() && s.temperature_c.is_finite()
            })
            .collect();
        // The strain of full martensite and austenite, which turns strain
        // into phase: from the better hysteresis fit, else the record's.
        let better_preisach = match (&tanh, &preisach) {
            (Some(t), Some(p)) => p.rms_normalized_error < t.rms_normalized_error,
            (None, Some(_)) => true,
            _ => false,
        };
        let range = match (&tanh, &preisach) {
            (_, Some(p)) if better_preisach => (p.params.strain_min, p.params.strain_max),
            (Some(t), _) => (t.params.c_s, t.params.c_s + t.params.h),
            _ => record_strain_range(&samples),
        };
        match fit_thermal(&samples, range, &cfg.wire, args.sample) {
            Ok(f) => {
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
                    preisach.as_ref().and_then(|p| {
                        let mut h = Preisach::<64>::new(p.params, t0).ok()?;
                        start_state(&mut h, t0, heating);
                        Some(Fitted::Preisach(Box::new(h)))
                    })
                } else {
                    tanh.as_ref().map(|t| {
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
                .map_err(|e| fail("latent heat", e))?;
                apply_thermal(&mut out_cfg, &f, latent.as_ref());
                report_thermal(&mut report, &out_cfg, &f, latent.as_ref(), &fitted)?;
            }
            Err(e) if args.model == What::All && skippable(&e) => {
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
            series.push((
                "fitted tanh model",
                curve(simulate_tanh(&f.params, &temps, starts_heating)),
            ));
        }
        if let Some(f) = &preisach {
            let s = simulate_preisach(&f.params, &temps, starts_heating).map_err(|source| {
                CliError::Param {
                    origin: "fitted configuration".into(),
                    source,
                }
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

//! The hysteresis part of `sma fit`: the record's temperature–strain curve,
//! the tanh and Preisach fits with their reports, and the plot of the data
//! against every hysteresis fitted.

use std::path::Path;

use serde_json::json;
use sma_model::Direction;
use sma_model::ModelConfig;
use sma_model::fit::{
    PreisachFit, TanhFit, directions_from_temperatures, directions_from_voltages, fit_preisach,
    fit_tanh, simulate_preisach, simulate_tanh,
};
use sma_model::fit_density::DensityFit;

use super::{
    FitArgs, MAX_RMS_NORMALIZED, Record, check_rms, fail, merge, skippable, strain_report,
};
use crate::error::CliError;

/// The rows of a record with both a temperature and a strain, and whether
/// each heats or cools.
pub(super) struct Curve {
    /// `(temperature_c, strain)` of each such row, in record order.
    pub points: Vec<(f64, f64)>,
    /// Heating or cooling at each point.
    pub directions: Vec<Direction>,
    /// Whether the record starts by heating.
    pub starts_heating: bool,
}

impl Curve {
    /// Heating and cooling from the commanded voltages where the record has
    /// them (noise cannot flip those), else from the temperatures.
    pub fn of(data: &Record) -> Self {
        let rows: Vec<usize> = (0..data.temperature_c.len())
            .filter(|&i| data.temperature_c[i].is_finite() && data.strain[i].is_finite())
            .collect();
        let points: Vec<(f64, f64)> = rows
            .iter()
            .map(|&i| (data.temperature_c[i], data.strain[i]))
            .collect();
        let voltages: Vec<f64> = rows.iter().map(|&i| data.voltage_v[i]).collect();
        let directions = if !voltages.is_empty() && voltages.iter().all(|v| v.is_finite()) {
            directions_from_voltages(&voltages)
        } else {
            directions_from_temperatures(&points.iter().map(|p| p.0).collect::<Vec<_>>())
        };
        let starts_heating = directions.first() != Some(&Direction::Cooling);
        Self {
            points,
            directions,
            starts_heating,
        }
    }
}

/// `--model tanh` (and its part of `--model all`): fits, checks and
/// reports the tanh constants, and puts them into the output configuration.
pub(super) fn fit_tanh_arm(
    args: &FitArgs,
    curve: &Curve,
    out_cfg: &mut ModelConfig,
    report: &mut serde_json::Map<String, serde_json::Value>,
) -> Result<TanhFit, CliError> {
    let f = fit_tanh(&curve.points, &curve.directions).map_err(|e| fail(args, "tanh fit", e))?;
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
    Ok(f)
}

/// `--model preisach` (and its part of `--model all`, which goes on
/// without it where the record cannot determine it).
pub(super) fn fit_preisach_arm(
    args: &FitArgs,
    curve: &Curve,
    out_cfg: &mut ModelConfig,
    report: &mut serde_json::Map<String, serde_json::Value>,
) -> Result<Option<PreisachFit>, CliError> {
    let f = match fit_preisach(&curve.points, &curve.directions) {
        Ok(f) => f,
        Err(e) if skippable(args, &e) => {
            eprintln!("Preisach: not fitted ({e}); it keeps its configured constants");
            report.insert("preisach".into(), json!({"not_fitted": e.to_string()}));
            return Ok(None);
        }
        Err(e) => return Err(fail(args, "Preisach fit", e)),
    };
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
    Ok(Some(f))
}

/// `--plot`: the data against each hysteresis fitted (tanh, Preisach,
/// density), replayed over the record's temperatures.
pub(super) fn plot_fits(
    path: &Path,
    curve: &Curve,
    (tanh, preisach, density): (Option<&TanhFit>, Option<&PreisachFit>, Option<&DensityFit>),
    out_cfg: &ModelConfig,
) -> Result<(), CliError> {
    let param = |source| CliError::Param {
        origin: "fitted configuration".into(),
        source,
    };
    let temps: Vec<f64> = curve.points.iter().map(|p| p.0).collect();
    let as_pct = |strains: Vec<f64>| -> Vec<(f64, f64)> {
        temps
            .iter()
            .copied()
            .zip(strains.into_iter().map(|s| s * 100.0))
            .collect()
    };
    let measured: Vec<(f64, f64)> = curve.points.iter().map(|&(t, s)| (t, s * 100.0)).collect();
    let mut series = vec![("data", measured)];
    if let Some(f) = tanh {
        let s = simulate_tanh(&f.params, &temps, curve.starts_heating);
        series.push(("fitted tanh model", as_pct(s)));
    }
    if let Some(f) = preisach {
        let s = simulate_preisach(&f.params, &temps, curve.starts_heating).map_err(param)?;
        series.push(("fitted Preisach model", as_pct(s)));
    }
    if let Some(f) = density {
        let p = sma_model::PreisachParams {
            strain_min: f.strain_min,
            strain_max: f.strain_max,
            ..out_cfg.preisach
        };
        let s = sma_model::fit_density::simulate_density(&p, &f.density, &f.temperatures_c)
            .map_err(param)?;
        series.push(("fitted density Preisach model", as_pct(s)));
    }
    if series.len() == 1 {
        return Err(CliError::Usage(format!(
            "--plot {}: draws data against a hysteresis fit; --model thermal has none",
            path.display()
        )));
    }
    crate::plot::hysteresis(path, &series, "data against the fit")
}

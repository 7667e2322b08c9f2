//! Fitting a hysteresis to a temperature–strain record: [`fit_tanh`] and
//! [`fit_preisach`], with the simulations their residuals run.

use super::lm::minimize;
use super::records::{check_directions, start_state};
use super::{FitError, StrainResiduals, check_ranges};
use crate::config::ModelConfig;
use crate::hysteresis::Hysteresis;
use crate::memory::Direction;
use crate::preisach::{Preisach, PreisachParams};
use crate::tanh::{TanhHysteresis, TanhParams};

/// A tanh fit and how good it is.
#[derive(Debug, Clone, PartialEq)]
pub struct TanhFit {
    /// The constants.
    pub params: TanhParams,
    /// Largest |model − data| over the strain range of the data.
    pub max_normalized_error: f64,
    /// RMS of the same.
    pub rms_normalized_error: f64,
    /// The residuals in strain.
    pub residuals: StrainResiduals,
    /// Points used.
    pub points: usize,
}

/// A Preisach fit and how good it is.
#[derive(Debug, Clone, PartialEq)]
pub struct PreisachFit {
    /// The constants (transformation temperatures and strain range).
    pub params: PreisachParams,
    /// Largest |model − data| over the strain range of the data.
    pub max_normalized_error: f64,
    /// RMS of the same.
    pub rms_normalized_error: f64,
    /// The residuals in strain.
    pub residuals: StrainResiduals,
    /// Points used.
    pub points: usize,
}

/// Strain predicted by the model along `temperatures`, starting fully
/// martensitic if `starts_heating`, else fully austenitic.
pub fn simulate_tanh(params: &TanhParams, temperatures: &[f64], starts_heating: bool) -> Vec<f64> {
    let Some(&t0) = temperatures.first() else {
        return Vec::new();
    };
    let mut m = TanhHysteresis::<64>::new(*params, t0);
    start_state(&mut m, t0, starts_heating);
    temperatures.iter().map(|&t| m.update(t)).collect()
}

/// Temperature where the strain of `data` crosses `level` between two
/// points moving in direction `heating` (linear interpolation; median over
/// crossings).
fn crossing(
    data: &[(f64, f64)],
    directions: &[Direction],
    level: f64,
    heating: bool,
) -> Option<f64> {
    let want = if heating {
        Direction::Heating
    } else {
        Direction::Cooling
    };
    let mut hits: Vec<f64> = data
        .windows(2)
        .zip(&directions[1..])
        .filter(|(_, d)| **d == want)
        .filter_map(|(w, _)| {
            let ((t0, s0), (t1, s1)) = (w[0], w[1]);
            let crosses = if heating {
                s0 < level && s1 >= level
            } else {
                s0 > level && s1 <= level
            };
            crosses.then(|| t0 + (t1 - t0) * (level - s0) / (s1 - s0))
        })
        .collect();
    if hits.is_empty() {
        return None;
    }
    hits.sort_by(f64::total_cmp);
    Some(hits[hits.len() / 2])
}

/// Lowest strain of a temperature–strain record and its range; refuses too
/// short a record, or one whose strain never changes (`parameter` is what
/// that leaves undetermined).
fn strain_span(data: &[(f64, f64)], parameter: &'static str) -> Result<(f64, f64), FitError> {
    if data.len() < 12 {
        return Err(FitError::TooFewPoints(data.len()));
    }
    let lo = data.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let hi = data.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    let range = hi - lo;
    if range.is_nan() || range <= 1e-5 {
        return Err(FitError::NotIdentifiable {
            parameter,
            reason: "the strain never changes",
        });
    }
    Ok((lo, range))
}

/// Max and RMS of |model − data| / range.
fn normalized_errors(model: &[f64], strains: &[f64], range: f64) -> (f64, f64) {
    let errs: Vec<f64> = model
        .iter()
        .zip(strains)
        .map(|(m, s)| (m - s).abs() / range)
        .collect();
    let max = errs.iter().copied().fold(0.0, f64::max);
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
    (max, rms)
}

/// Fits the tanh constants to a record of `(temperature_c, strain)` points
/// (strain a fraction), in the order they were measured; `directions` gives
/// the direction of the move into each point ([`directions_from_voltages`](super::directions_from_voltages)
/// or [`directions_from_temperatures`](super::directions_from_temperatures)).
pub fn fit_tanh(data: &[(f64, f64)], directions: &[Direction]) -> Result<TanhFit, FitError> {
    check_directions(data.len(), directions)?;
    let (lo, range) = strain_span(data, "tanh.h")?;
    // Starting values from the crossings of 4 %, 50 % and 96 % of the range.
    let at = |f: f64, heating: bool| crossing(data, directions, lo + f * range, heating);
    let ct_r = at(0.5, true).ok_or(FitError::NotIdentifiable {
        parameter: "tanh.ct_r_c",
        reason: "no heating through the middle of the transformation",
    })?;
    let ct_l = at(0.5, false).ok_or(FitError::NotIdentifiable {
        parameter: "tanh.ct_l_c",
        reason: "no cooling through the middle of the transformation",
    })?;
    let width = match (at(0.04, true), at(0.96, true)) {
        (Some(a), Some(b)) if b > a => b - a,
        _ => match (at(0.96, false), at(0.04, false)) {
            (Some(a), Some(b)) if a > b => a - b,
            _ => {
                return Err(FitError::NotIdentifiable {
                    parameter: "tanh.a_h_per_c",
                    reason: "no complete transformation in either direction",
                });
            }
        },
    };
    let a_h = 2.0 * libm::atanh(0.92) / width;
    let temps: Vec<f64> = data.iter().map(|p| p.0).collect();
    let strains: Vec<f64> = data.iter().map(|p| p.1).collect();
    let heating = directions[0] == Direction::Heating;
    let to_params = |x: &[f64]| TanhParams {
        h: x[0],
        ct_l_c: x[1],
        ct_r_c: x[2],
        a_h_per_c: x[3],
        s_h_per_c: x[4] * 1e-4,
        c_s: x[5],
    };
    let start = vec![range, ct_l.min(ct_r - 0.5), ct_r, a_h, 0.0, lo];
    let scale = vec![range, 10.0, 10.0, a_h, 1.0, range];
    let residuals = |x: &[f64], r: &mut [f64]| {
        let p = to_params(x);
        if p.validate().is_err() {
            r.iter_mut().for_each(|v| *v = 1e3);
            return;
        }
        for ((ri, m), s) in r
            .iter_mut()
            .zip(simulate_tanh(&p, &temps, heating))
            .zip(&strains)
        {
            *ri = (m - s) / range;
        }
    };
    let x = minimize(start, scale, data.len(), residuals)?;
    let params = to_params(&x);
    params
        .validate()
        .map_err(|e| FitError::NoConvergence(format!("ended at an invalid constant: {e}")))?;
    check_ranges(
        &ModelConfig {
            tanh: params,
            ..ModelConfig::default()
        },
        &["tanh."],
    )?;
    let model = simulate_tanh(&params, &temps, heating);
    let (max, rms) = normalized_errors(&model, &strains, range);
    Ok(TanhFit {
        params,
        max_normalized_error: max,
        rms_normalized_error: rms,
        residuals: StrainResiduals::new(&model, &strains),
        points: data.len(),
    })
}

/// Strain predicted by the modified Preisach model along `temperatures`,
/// starting fully martensitic if `starts_heating`, else fully austenitic.
pub fn simulate_preisach(
    params: &PreisachParams,
    temperatures: &[f64],
    starts_heating: bool,
) -> Result<Vec<f64>, crate::ParamError> {
    let Some(&t0) = temperatures.first() else {
        return Ok(Vec::new());
    };
    let mut m = Preisach::<64>::new(*params, t0)?;
    start_state(&mut m, t0, starts_heating);
    Ok(temperatures.iter().map(|&t| m.update(t)).collect())
}

/// Where a rising phase-fraction curve on `[0, 1]` reaches `x` (bisection).
fn unit_position(fraction: impl Fn(f64) -> f64, x: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if fraction(mid) < x {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Smallest gap the Preisach fit keeps between transformation temperatures
/// that must be ordered (`M_f < M_s`, `A_s < A_f`, `M_f < A_s`, `M_s < A_f`), °C.
const MIN_GAP_C: f64 = 0.05;

/// The Preisach constants of the optimizer's vector `x`, held to their
/// physical ranges: the transformation temperatures in their order, the
/// strain range at or above 0 and increasing. A record's noise can pull an
/// unconstrained optimum slightly outside (its lowest strain below 0); the
/// constrained one is the closest physical wire.
fn preisach_params(x: &[f64]) -> PreisachParams {
    let m_f = x[1];
    let m_s = x[0].max(m_f + MIN_GAP_C);
    let a_s = x[2].max(m_f + MIN_GAP_C);
    let a_f = x[3].max(a_s + MIN_GAP_C).max(m_s + MIN_GAP_C);
    let strain_min = x[4].max(0.0);
    let strain_max = x[5].max(strain_min + 1e-6);
    PreisachParams {
        m_s_c: m_s,
        m_f_c: m_f,
        a_s_c: a_s,
        a_f_c: a_f,
        strain_min,
        strain_max,
    }
}

/// Fits the Preisach constants (`M_s`, `M_f`, `A_s`, `A_f`, strain range) to
/// a record of `(temperature_c, strain)` points in the order they were
/// measured, `directions` as for [`fit_tanh`]. Like [`fit_tanh`], the
/// residuals run the whole model, minor loops and all; the starting values
/// come from where the record's heating and cooling cross 4 %, 50 % and
/// 96 % of its strain range. The constants are held to their physical
/// ranges ([`PreisachParams::validate`]) during the fit, so a noisy record
/// fits instead of being refused.
pub fn fit_preisach(
    data: &[(f64, f64)],
    directions: &[Direction],
) -> Result<PreisachFit, FitError> {
    check_directions(data.len(), directions)?;
    let (lo, range) = strain_span(data, "preisach.strain_max")?;
    let hi = lo + range;
    let at = |f: f64, heating: bool| crossing(data, directions, lo + f * range, heating);
    // Heating goes 0 → 1 from A_s to A_f; cooling 1 → 0 from M_s to M_f,
    // with the cooling branch's shape in the same unit coordinate.
    // The branches' shape depends only on (T − start) / (finish − start):
    // locate the crossings on a unit loop (start 0 °C, finish 1 °C).
    let unit = PreisachParams {
        a_s_c: 0.0,
        a_f_c: 1.0,
        m_f_c: 0.0,
        m_s_c: 1.0,
        ..PreisachParams::TABLE_2
    };
    let heating = |t: f64| unit.heating_fraction(t);
    let cooling = |t: f64| unit.cooling_fraction(t);
    let (u04, u96) = (unit_position(heating, 0.04), unit_position(heating, 0.96));
    let (a_s, a_f) = match (at(0.04, true), at(0.96, true)) {
        (Some(a), Some(b)) if b > a => {
            let w = (b - a) / (u96 - u04);
            (a - u04 * w, a - u04 * w + w)
        }
        _ => {
            return Err(FitError::NotIdentifiable {
                parameter: "preisach.a_s_c and preisach.a_f_c",
                reason: "no complete heating transformation in the data",
            });
        }
    };
    let (c04, c96) = (unit_position(cooling, 0.04), unit_position(cooling, 0.96));
    let (m_f, m_s) = match (at(0.04, false), at(0.96, false)) {
        (Some(a), Some(b)) if b > a => {
            let w = (b - a) / (c96 - c04);
            (a - c04 * w, a - c04 * w + w)
        }
        _ => {
            return Err(FitError::NotIdentifiable {
                parameter: "preisach.m_s_c and preisach.m_f_c",
                reason: "no complete cooling transformation in the data",
            });
        }
    };
    let temps: Vec<f64> = data.iter().map(|p| p.0).collect();
    let strains: Vec<f64> = data.iter().map(|p| p.1).collect();
    let starts_heating = directions[0] == Direction::Heating;
    let start = vec![m_s, m_f, a_s, a_f, lo.max(0.0), hi];
    // Steps of 1e-3 °C and 1e-6 strain: large enough to move the plane's
    // grid nodes smoothly, small against any constant.
    let scale = vec![1000.0, 1000.0, 1000.0, 1000.0, range, range];
    let residuals = |x: &[f64], r: &mut [f64]| {
        let p = preisach_params(x);
        match simulate_preisach(&p, &temps, starts_heating) {
            Ok(model) => {
                for ((ri, m), s) in r.iter_mut().zip(model).zip(&strains) {
                    *ri = (m - s) / range;
                }
            }
            Err(_) => r.iter_mut().for_each(|v| *v = 1e3),
        }
    };
    let x = minimize(start, scale, data.len(), residuals)?;
    let params = preisach_params(&x);
    let model = simulate_preisach(&params, &temps, starts_heating)
        .map_err(|e| FitError::NoConvergence(format!("ended at an invalid constant: {e}")))?;
    check_ranges(
        &ModelConfig {
            preisach: params,
            ..ModelConfig::default()
        },
        &["preisach."],
    )?;
    let (max, rms) = normalized_errors(&model, &strains, range);
    Ok(PreisachFit {
        params,
        max_normalized_error: max,
        rms_normalized_error: rms,
        residuals: StrainResiduals::new(&model, &strains),
        points: data.len(),
    })
}

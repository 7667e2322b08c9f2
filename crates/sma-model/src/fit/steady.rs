//! The steady state of the heat balance, from the settled end of every
//! hold: the coolant, `K0 = R_M·hA`, the resistance ratio and (where the
//! record determines it) the resistance's temperature coefficient.

use super::lm::{minimize, standard_errors};
use super::samples::{Coolant, HoldSummary, RigSample};
use super::{FitError, TemperatureResiduals};
use crate::physics::RESISTANCE_REFERENCE_C;

/// Steady states of the holds.
#[derive(Debug, Clone, PartialEq)]
pub struct SteadyStateFit {
    /// The coolant temperature over the record.
    pub coolant: Coolant,
    /// `K0 = R_M h A`: the martensitic resistance (at 20 °C) times the
    /// thermal conductance, V²/°C; `1 / K0` is the martensitic gain.
    pub k0_v2_per_c: f64,
    /// `R_A / R_M`, if the record determines it (settled holds over a wide
    /// enough range of phase, standard error at most 0.05).
    pub austenite_resistance_ratio: Option<f64>,
    /// Standard error of the ratio.
    pub ratio_standard_error: f64,
    /// The temperature coefficient of the resistance, 1/°C, if the record
    /// determines it (standard error at most 1e-4 /°C).
    pub resistance_tc_per_c: Option<f64>,
    /// Heated holds used.
    pub holds: usize,
    /// Lowest and highest settled austenite fraction of those holds.
    pub phase_span: (f64, f64),
    /// Residuals of the settled hold temperatures.
    pub residuals: TemperatureResiduals,
    /// The RMS those residuals would have from sensor noise alone, °C: far
    /// above it, the coolant drifts between the 0 V holds (or the holds do
    /// not settle), and the constants carry that error.
    pub noise_rms_c: f64,
}

/// `R(ξ, T) / R_M`.
pub(super) fn resistance_factor(ratio: f64, tc: f64, phase: f64, temperature_c: f64) -> f64 {
    (1.0 + (ratio - 1.0) * phase) * (1.0 + tc * (temperature_c - RESISTANCE_REFERENCE_C))
}

/// A settled heated hold: voltage², time, temperature, phase, weight.
#[derive(Debug, Clone, Copy)]
struct SteadyPoint {
    v2: f64,
    time_s: f64,
    temperature_c: f64,
    phase: f64,
    weight: f64,
}

/// Which of the steady-state constants are free.
#[derive(Debug, Clone, Copy)]
struct SteadyModel {
    ratio: bool,
    tc: bool,
    ambient: bool,
}

impl SteadyModel {
    /// `(K0, ratio, tc, ambient)` from the free parameters `x`.
    fn unpack(&self, x: &[f64], ambient: f64) -> (f64, f64, f64, f64) {
        let mut i = 1;
        let mut next = |on: bool, off: f64| {
            if on {
                i += 1;
                x[i - 1]
            } else {
                off
            }
        };
        let ratio = next(self.ratio, 1.0);
        let tc = next(self.tc, 0.0);
        let amb = next(self.ambient, ambient);
        (x[0], ratio, tc, amb)
    }
}

/// Fits the steady state: `(K0, ratio, tc, ambient)` and their standard
/// errors (`None` without degrees of freedom).
#[allow(clippy::type_complexity)]
fn solve_steady(
    points: &[SteadyPoint],
    coolant: Option<&Coolant>,
    model: SteadyModel,
    start: (f64, f64, f64, f64),
) -> Result<((f64, f64, f64, f64), Option<Vec<f64>>), FitError> {
    let mut x = vec![start.0];
    let mut scale = vec![start.0.abs().max(1e-6)];
    if model.ratio {
        x.push(start.1);
        scale.push(1.0);
    }
    if model.tc {
        x.push(start.2);
        scale.push(1e-3);
    }
    if model.ambient {
        x.push(start.3);
        scale.push(10.0);
    }
    let residuals = |x: &[f64], r: &mut [f64]| {
        let (k0, ratio, tc, amb) = model.unpack(x, 0.0);
        for (ri, p) in r.iter_mut().zip(points) {
            let t_inf = match coolant {
                Some(c) if !model.ambient => c.at(p.time_s),
                _ => amb,
            };
            let factor = resistance_factor(ratio, tc, p.phase, p.temperature_c);
            let predicted = t_inf + p.v2 / (k0 * factor);
            *ri = p.weight * (predicted - p.temperature_c);
        }
    };
    let solved = minimize(x, scale.clone(), points.len(), residuals)?;
    let errors = standard_errors(&solved, &scale, points.len(), residuals);
    Ok((model.unpack(&solved, 0.0), errors))
}

pub(super) fn steady_state(
    samples: &[RigSample],
    holds: &[HoldSummary],
    noise_c: f64,
) -> Result<SteadyStateFit, FitError> {
    let cold: Vec<(f64, f64)> = holds
        .iter()
        .filter(|h| h.settled && h.hold.voltage_v == 0.0)
        .map(|h| (h.time_s, h.temperature_c))
        .collect();
    let points: Vec<SteadyPoint> = holds
        .iter()
        .filter(|h| h.settled && h.hold.voltage_v > 0.0)
        .map(|h| SteadyPoint {
            v2: h.hold.voltage_v * h.hold.voltage_v,
            time_s: h.time_s,
            temperature_c: h.temperature_c,
            phase: h.phase_fraction,
            weight: ((h.hold.end - h.settled_from) as f64).sqrt(),
        })
        .collect();
    let measured = !cold.is_empty();
    if points.is_empty() || (!measured && points.len() < 2) {
        return Err(FitError::NotIdentifiable {
            parameter: "the steady-state gain",
            reason: if points.is_empty() {
                "no voltage was held long enough to settle (3 samples or more)"
            } else {
                "no hold at 0 V gives the coolant temperature, and one heated hold cannot give it as well"
            },
        });
    }
    let provisional = Coolant {
        points: if measured {
            cold
        } else {
            vec![(
                samples[0].time_s,
                points
                    .iter()
                    .map(|p| p.temperature_c)
                    .fold(f64::INFINITY, f64::min)
                    - 1.0,
            )]
        },
        measured,
    };
    // Start: K0 from the mean of V² / (T − T∞).
    let ratios: Vec<f64> = points
        .iter()
        .map(|p| p.v2 / (p.temperature_c - provisional.at(p.time_s)))
        .filter(|k| k.is_finite() && *k > 0.0)
        .collect();
    let k0_start = if ratios.is_empty() {
        0.1
    } else {
        ratios.iter().sum::<f64>() / ratios.len() as f64
    };
    let amb_start = provisional.mean_c();
    let lo = points.iter().map(|p| p.phase).fold(f64::INFINITY, f64::min);
    let hi = points
        .iter()
        .map(|p| p.phase)
        .fold(f64::NEG_INFINITY, f64::max);
    let model = SteadyModel {
        ratio: false,
        tc: false,
        ambient: !measured,
    };
    let coolant_arg = measured.then_some(&provisional);
    let (best, _) = solve_steady(&points, coolant_arg, model, (k0_start, 1.0, 0.0, amb_start))?;
    let refined = refine(&points, coolant_arg, model, best, (lo, hi))?;
    let (model, best, ratio_se, tc_determined) = (
        refined.model,
        refined.best,
        refined.ratio_se,
        refined.tc_determined,
    );
    let (k0, ratio, tc, amb) = best;
    if k0.is_nan() || k0 <= 0.0 {
        return Err(FitError::NoConvergence(format!(
            "a non-physical steady-state constant K0 = {k0}"
        )));
    }
    let coolant = if measured {
        provisional
    } else {
        Coolant {
            points: vec![(samples[0].time_s, amb)],
            measured: false,
        }
    };
    let residuals = TemperatureResiduals::new(points.iter().map(|p| {
        let f = resistance_factor(ratio, tc, p.phase, p.temperature_c);
        (coolant.at(p.time_s) + p.v2 / (k0 * f), p.temperature_c)
    }));
    let noise_rms_c = noise_c
        * (points
            .iter()
            .map(|p| 1.0 / (p.weight * p.weight))
            .sum::<f64>()
            / points.len() as f64)
            .sqrt();
    Ok(SteadyStateFit {
        noise_rms_c,
        coolant,
        k0_v2_per_c: k0,
        austenite_resistance_ratio: model.ratio.then_some(ratio),
        ratio_standard_error: ratio_se,
        resistance_tc_per_c: tc_determined.then_some(tc),
        holds: points.len(),
        phase_span: (lo, hi),
        residuals,
    })
}

/// What [`refine`] kept.
struct Refined {
    model: SteadyModel,
    best: (f64, f64, f64, f64),
    ratio_se: f64,
    tc_determined: bool,
}

/// The steady-state fit with the terms the data pin down added to `model`:
/// the austenite resistance ratio (over a wide enough range of phase), then
/// the temperature coefficient, each kept only if its standard error is
/// small.
fn refine(
    points: &[SteadyPoint],
    coolant_arg: Option<&Coolant>,
    mut model: SteadyModel,
    mut best: (f64, f64, f64, f64),
    (lo, hi): (f64, f64),
) -> Result<Refined, FitError> {
    let free =
        |m: SteadyModel| 1 + usize::from(m.ratio) + usize::from(m.tc) + usize::from(m.ambient);
    let mut ratio_se = f64::NAN;
    // The ratio: only over a wide enough range of phase, and only if the
    // data pin it down.
    let with_ratio = SteadyModel {
        ratio: true,
        ..model
    };
    if hi - lo >= 0.3 && points.len() > free(with_ratio) {
        let (p, se) = solve_steady(points, coolant_arg, with_ratio, best)?;
        if let Some(se) = se {
            if se[1] <= 0.05 {
                best = p;
                ratio_se = se[1];
                model = with_ratio;
            }
        }
    }
    // The temperature coefficient, likewise.
    let with_tc = SteadyModel { tc: true, ..model };
    let mut tc_determined = false;
    if points.len() >= free(with_tc) + 2 {
        let (p, se) = solve_steady(points, coolant_arg, with_tc, best)?;
        if let Some(se) = se {
            let k = 1 + usize::from(with_tc.ratio);
            if se[k] <= 2e-4 {
                best = p;
                tc_determined = true;
                if model.ratio {
                    ratio_se = se[1];
                }
                model = with_tc;
            }
        }
    }
    Ok(Refined {
        model,
        best,
        ratio_se,
        tc_determined,
    })
}

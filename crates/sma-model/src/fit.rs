//! Identifying a wire from its data, by Levenberg–Marquardt least squares
//! (the `levenberg-marquardt` crate on nalgebra).
//!
//! - [`fit_tanh`]: the constants of Eq. 11–12 from a temperature–strain
//!   record. The residuals come from running the full hysteresis model
//!   (minor loops and all) along the recorded temperatures, so data with
//!   minor loops fits as well as clean major loops.
//! - [`fit_thermal`]: the time constant, the steady-state gain and the
//!   coolant temperature of Eq. 1 from a voltage–temperature record with
//!   transients (samples within holds).
//!
//! Both refuse data that cannot determine a constant (no transformation in
//! one direction, no transient) instead of returning a confident wrong number.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use nalgebra::{DMatrix, DVector, Dyn, Owned};

use crate::hysteresis::Hysteresis;
use crate::preisach::{Preisach, PreisachParams};
use crate::tanh::{TanhHysteresis, TanhParams};

/// Why a fit could not be made.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum FitError {
    /// Too few points.
    TooFewPoints(usize),
    /// The data cannot determine this constant, and why.
    NotIdentifiable {
        /// The constant.
        parameter: &'static str,
        /// What is missing from the data.
        reason: &'static str,
    },
    /// The optimizer did not converge.
    NoConvergence(String),
}

impl core::fmt::Display for FitError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FitError::TooFewPoints(n) => write!(f, "{n} points are too few to fit"),
            FitError::NotIdentifiable { parameter, reason } => {
                write!(f, "cannot determine {parameter}: {reason}")
            }
            FitError::NoConvergence(why) => write!(f, "the fit did not converge: {why}"),
        }
    }
}

impl std::error::Error for FitError {}

/// A tanh fit and how good it is.
#[derive(Debug, Clone, PartialEq)]
pub struct TanhFit {
    /// The constants.
    pub params: TanhParams,
    /// Largest |model − data| over the strain range of the data.
    pub max_normalized_error: f64,
    /// RMS of the same.
    pub rms_normalized_error: f64,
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
    /// Points used.
    pub points: usize,
}

/// A thermal fit.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalFit {
    /// Time constant `τ = ρ c V_w / (h A)`, s.
    pub time_constant_s: f64,
    /// Steady-state gain `(T_ss − T∞) / V² = 1 / (R h A)`, °C/V².
    pub gain_c_per_v2: f64,
    /// Coolant temperature `T∞`, °C.
    pub ambient_c: f64,
    /// RMS temperature residual, °C.
    pub rms_c: f64,
    /// Points used.
    pub points: usize,
}

struct Problem<F: Fn(&[f64], &mut [f64])> {
    params: DVector<f64>,
    residuals: F,
    m: usize,
    scale: Vec<f64>,
}

impl<F: Fn(&[f64], &mut [f64])> Problem<F> {
    fn eval(&self, p: &DVector<f64>) -> DVector<f64> {
        let mut r = vec![0.0; self.m];
        (self.residuals)(p.as_slice(), &mut r);
        DVector::from_vec(r)
    }
}

impl<F: Fn(&[f64], &mut [f64])> LeastSquaresProblem<f64, Dyn, Dyn> for Problem<F> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.params.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.params.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let r = self.eval(&self.params);
        r.iter().all(|v| v.is_finite()).then_some(r)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        // Central differences, each step scaled to its parameter.
        let n = self.params.len();
        let mut j = DMatrix::zeros(self.m, n);
        for k in 0..n {
            let h = 1e-6 * self.scale[k];
            let mut up = self.params.clone();
            up[k] += h;
            let mut down = self.params.clone();
            down[k] -= h;
            let col = (self.eval(&up) - self.eval(&down)) / (2.0 * h);
            j.set_column(k, &col);
        }
        j.iter().all(|v| v.is_finite()).then_some(j)
    }
}

fn minimize<F: Fn(&[f64], &mut [f64])>(
    start: Vec<f64>,
    scale: Vec<f64>,
    m: usize,
    residuals: F,
) -> Result<Vec<f64>, FitError> {
    let problem = Problem {
        params: DVector::from_vec(start),
        residuals,
        m,
        scale,
    };
    let (solved, report) = LevenbergMarquardt::new()
        .with_patience(200)
        .minimize(problem);
    match report.termination {
        TerminationReason::Converged { .. }
        | TerminationReason::LostPatience
        | TerminationReason::Orthogonal => Ok(solved.params.as_slice().to_vec()),
        other => Err(FitError::NoConvergence(format!("{other:?}"))),
    }
}

/// Strain predicted by the model along `temperatures`, starting fully
/// martensitic if the record starts by heating, else fully austenitic.
pub fn simulate_tanh(params: &TanhParams, temperatures: &[f64]) -> Vec<f64> {
    let mut m = TanhHysteresis::<64>::new(*params, temperatures[0]);
    let heating_first = temperatures
        .windows(2)
        .find(|w| w[1] != w[0])
        .is_none_or(|w| w[1] > w[0]);
    if heating_first {
        m.reset_martensite(temperatures[0]);
    } else {
        m.reset_austenite(temperatures[0]);
    }
    temperatures.iter().map(|&t| m.update(t)).collect()
}

/// Temperature where the strain of monotone stretches of `data` in one
/// direction crosses `level` (linear interpolation; median over crossings).
fn crossing(data: &[(f64, f64)], level: f64, heating: bool) -> Option<f64> {
    let mut hits: Vec<f64> = data
        .windows(2)
        .filter(|w| (w[1].0 > w[0].0) == heating && w[1].0 != w[0].0)
        .filter_map(|w| {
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
/// (strain a fraction), in the order they were measured.
pub fn fit_tanh(data: &[(f64, f64)]) -> Result<TanhFit, FitError> {
    let (lo, range) = strain_span(data, "tanh.h")?;
    // Starting values from the crossings of 4 %, 50 % and 96 % of the range.
    let at = |f: f64, heating: bool| crossing(data, lo + f * range, heating);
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
        for ((ri, m), s) in r.iter_mut().zip(simulate_tanh(&p, &temps)).zip(&strains) {
            *ri = (m - s) / range;
        }
    };
    let x = minimize(start, scale, data.len(), residuals)?;
    let params = to_params(&x);
    params
        .validate()
        .map_err(|e| FitError::NoConvergence(format!("ended at an invalid constant: {e}")))?;
    let (max, rms) = normalized_errors(&simulate_tanh(&params, &temps), &strains, range);
    Ok(TanhFit {
        params,
        max_normalized_error: max,
        rms_normalized_error: rms,
        points: data.len(),
    })
}

/// Strain predicted by the modified Preisach model along `temperatures`,
/// starting fully martensitic if the record starts by heating, else fully
/// austenitic.
pub fn simulate_preisach(
    params: &PreisachParams,
    temperatures: &[f64],
) -> Result<Vec<f64>, crate::ParamError> {
    let mut m = Preisach::<64>::new(*params, temperatures[0])?;
    let heating_first = temperatures
        .windows(2)
        .find(|w| w[1] != w[0])
        .is_none_or(|w| w[1] > w[0]);
    if heating_first {
        m.reset_martensite(temperatures[0]);
    } else {
        m.reset_austenite(temperatures[0]);
    }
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

/// Fits the Preisach constants (`M_s`, `M_f`, `A_s`, `A_f`, strain range) to
/// a record of `(temperature_c, strain)` points in the order they were
/// measured. Like [`fit_tanh`], the residuals run the whole model, minor
/// loops and all; the starting values come from where the record's heating
/// and cooling cross 4 %, 50 % and 96 % of its strain range.
pub fn fit_preisach(data: &[(f64, f64)]) -> Result<PreisachFit, FitError> {
    let (lo, range) = strain_span(data, "preisach.strain_max")?;
    let hi = lo + range;
    let at = |f: f64, heating: bool| crossing(data, lo + f * range, heating);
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
    let to_params = |x: &[f64]| PreisachParams {
        m_s_c: x[0],
        m_f_c: x[1],
        a_s_c: x[2],
        a_f_c: x[3],
        strain_min: x[4],
        strain_max: x[5],
    };
    let start = vec![m_s, m_f, a_s, a_f, lo, hi];
    // Steps of 1e-3 °C and 1e-6 strain: large enough to move the plane's
    // grid nodes smoothly, small against any constant.
    let scale = vec![1000.0, 1000.0, 1000.0, 1000.0, range, range];
    let residuals = |x: &[f64], r: &mut [f64]| {
        let p = to_params(x);
        match simulate_preisach(&p, &temps) {
            Ok(model) => {
                for ((ri, m), s) in r.iter_mut().zip(model).zip(&strains) {
                    *ri = (m - s) / range;
                }
            }
            Err(_) => r.iter_mut().for_each(|v| *v = 1e3),
        }
    };
    let x = minimize(start, scale, data.len(), residuals)?;
    let params = to_params(&x);
    let model = simulate_preisach(&params, &temps)
        .map_err(|e| FitError::NoConvergence(format!("ended at an invalid constant: {e}")))?;
    let (max, rms) = normalized_errors(&model, &strains, range);
    Ok(PreisachFit {
        params,
        max_normalized_error: max,
        rms_normalized_error: rms,
        points: data.len(),
    })
}

/// Fits Eq. 1 to a record of `(t_s, voltage_v, temperature_c)` samples: the
/// voltage is the one held since the previous sample.
pub fn fit_thermal(data: &[(f64, f64, f64)]) -> Result<ThermalFit, FitError> {
    if data.len() < 8 {
        return Err(FitError::TooFewPoints(data.len()));
    }
    // A transient: a sample whose temperature still changes under the same voltage.
    let transient = data.windows(3).any(|w| {
        w[1].1 == w[2].1
            && w[0].1 == w[1].1
            && (w[2].2 - w[1].2).abs() > 0.05
            && (w[1].2 - w[0].2).abs() > 0.05
    });
    if !transient {
        return Err(FitError::NotIdentifiable {
            parameter: "the time constant",
            reason: "no transient: sample within holds (e.g. sma sim --sample 0.1)",
        });
    }
    let vmax2 = data.iter().map(|d| d.1 * d.1).fold(0.0, f64::max);
    if vmax2.is_nan() || vmax2 <= 0.0 {
        return Err(FitError::NotIdentifiable {
            parameter: "the steady-state gain",
            reason: "no voltage was applied",
        });
    }
    // Starting values: ambient from the coldest point, gain from the hottest
    // settled point, τ of one second.
    let t_min = data.iter().map(|d| d.2).fold(f64::INFINITY, f64::min);
    let t_max = data.iter().map(|d| d.2).fold(f64::NEG_INFINITY, f64::max);
    let start = vec![1.0, (t_max - t_min) / vmax2, t_min];
    let scale = vec![1.0, start[1].max(1e-3), 10.0];
    let predict = |x: &[f64], out: &mut [f64]| {
        let (tau, k, amb) = (x[0], x[1], x[2]);
        let mut t = data[0].2;
        out[0] = 0.0;
        for i in 1..data.len() {
            let dt = data[i].0 - data[i - 1].0;
            let tss = amb + k * data[i].1 * data[i].1;
            t = tss + (t - tss) * libm::exp(-dt / tau.max(1e-6));
            out[i] = t - data[i].2;
        }
    };
    let x = minimize(start, scale, data.len(), predict)?;
    if !(x[0] > 0.0 && x[1] > 0.0) {
        return Err(FitError::NoConvergence(
            "a non-physical time constant or gain".into(),
        ));
    }
    let mut r = vec![0.0; data.len()];
    predict(&x, &mut r);
    Ok(ThermalFit {
        time_constant_s: x[0],
        gain_c_per_v2: x[1],
        ambient_c: x[2],
        rms_c: (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt(),
        points: data.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Wire, WireParams};

    /// The temperatures of a sweep through `path` in steps of at most `step`.
    fn sweep(path: &[f64], step: f64) -> Vec<f64> {
        let mut temps = vec![path[0]];
        for w in path.windows(2) {
            let n = ((w[1] - w[0]).abs() / step).ceil() as usize;
            temps.extend((1..=n).map(|k| w[0] + (w[1] - w[0]) * k as f64 / n as f64));
        }
        temps
    }

    /// `clean` with deterministic Gaussian noise: σ 0.5 °C and 0.02 % strain.
    fn noisy(clean: &[(f64, f64)], seed: u64) -> Vec<(f64, f64)> {
        let mut state = seed;
        let mut gauss = || {
            let mut u = || {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (core::f64::consts::TAU * b).cos()
        };
        clean
            .iter()
            .map(|&(t, s)| (t + 0.5 * gauss(), s + 0.0002 * gauss()))
            .collect()
    }

    /// A sweep with minor loops, from a wire with known constants.
    fn record(p: &TanhParams, step: f64) -> Vec<(f64, f64)> {
        let temps = sweep(
            &[21.0, 100.0, 21.0, 62.0, 45.0, 100.0, 55.0, 70.0, 21.0],
            step,
        );
        let s = simulate_tanh(p, &temps);
        temps.into_iter().zip(s).collect()
    }

    fn shifted() -> TanhParams {
        let d = TanhParams::default();
        TanhParams {
            ct_l_c: d.ct_l_c + 4.0,
            ct_r_c: d.ct_r_c + 4.0,
            a_h_per_c: 0.13,
            h: 0.031,
            s_h_per_c: 2e-6,
            c_s: 0.0004,
        }
    }

    #[test]
    fn recovers_the_constants_of_a_clean_record() {
        let truth = shifted();
        let fit = fit_tanh(&record(&truth, 0.5)).expect("fits");
        let p = fit.params;
        assert!((p.ct_l_c - truth.ct_l_c).abs() < 0.2, "ct_l {}", p.ct_l_c);
        assert!((p.ct_r_c - truth.ct_r_c).abs() < 0.2, "ct_r {}", p.ct_r_c);
        assert!(
            (p.a_h_per_c / truth.a_h_per_c - 1.0).abs() < 0.02,
            "a_h {}",
            p.a_h_per_c
        );
        assert!((p.h / truth.h - 1.0).abs() < 0.02, "H {}", p.h);
        let range = 0.033;
        assert!(
            (p.s_h_per_c - truth.s_h_per_c).abs() * 80.0 < 0.02 * range,
            "s_h {}",
            p.s_h_per_c
        );
        assert!((p.c_s - truth.c_s).abs() < 0.02 * range, "c_s {}", p.c_s);
        assert!(
            fit.max_normalized_error < 1e-3,
            "{}",
            fit.max_normalized_error
        );
    }

    #[test]
    fn a_noisy_record_still_fits_within_a_percent() {
        let truth = shifted();
        let clean = record(&truth, 0.5);
        let fit = fit_tanh(&noisy(&clean, 12345)).expect("fits");
        // Against the truth, on the clean temperatures.
        let temps: Vec<f64> = clean.iter().map(|p| p.0).collect();
        let model = simulate_tanh(&fit.params, &temps);
        let worst = model
            .iter()
            .zip(&clean)
            .map(|(m, c)| (m - c.1).abs() / 0.033)
            .fold(0.0, f64::max);
        assert!(worst < 0.01, "normalized error {worst}");
    }

    fn preisach_truth() -> PreisachParams {
        PreisachParams {
            m_s_c: 64.0,
            m_f_c: 39.0,
            a_s_c: 49.0,
            a_f_c: 79.0,
            strain_min: 0.0005,
            strain_max: 0.0325,
        }
    }

    fn preisach_record(p: &PreisachParams, step: f64) -> Vec<(f64, f64)> {
        let temps = sweep(
            &[21.0, 100.0, 21.0, 66.0, 50.0, 100.0, 58.0, 72.0, 21.0],
            step,
        );
        let s = simulate_preisach(p, &temps).expect("valid");
        temps.into_iter().zip(s).collect()
    }

    #[test]
    fn recovers_the_preisach_constants_of_a_clean_record() {
        let truth = preisach_truth();
        let fit = fit_preisach(&preisach_record(&truth, 0.5)).expect("fits");
        let p = fit.params;
        for (name, got, want) in [
            ("M_s", p.m_s_c, truth.m_s_c),
            ("M_f", p.m_f_c, truth.m_f_c),
            ("A_s", p.a_s_c, truth.a_s_c),
            ("A_f", p.a_f_c, truth.a_f_c),
        ] {
            assert!((got - want).abs() < 0.2, "{name} {got} (truth {want})");
        }
        let range = truth.strain_max - truth.strain_min;
        assert!((p.strain_min - truth.strain_min).abs() < 0.02 * range);
        assert!((p.strain_max - truth.strain_max).abs() < 0.02 * range);
        assert!(
            fit.max_normalized_error < 1e-3,
            "{}",
            fit.max_normalized_error
        );
    }

    #[test]
    fn a_noisy_preisach_record_still_fits_within_a_percent() {
        let truth = preisach_truth();
        let clean = preisach_record(&truth, 0.5);
        let fit = fit_preisach(&noisy(&clean, 777)).expect("fits");
        let temps: Vec<f64> = clean.iter().map(|p| p.0).collect();
        let model = simulate_preisach(&fit.params, &temps).expect("valid");
        let worst = model
            .iter()
            .zip(&clean)
            .map(|(m, c)| (m - c.1).abs() / 0.032)
            .fold(0.0, f64::max);
        assert!(worst < 0.01, "normalized error {worst}");
        // A record that never finishes a cooling transformation is refused.
        let half: Vec<(f64, f64)> = clean.iter().copied().take_while(|p| p.0 < 99.0).collect();
        assert!(matches!(
            fit_preisach(&half),
            Err(FitError::NotIdentifiable { .. })
        ));
    }

    #[test]
    fn refuses_data_without_a_transformation() {
        let truth = TanhParams::default();
        let temps: Vec<f64> = (0..100).map(|k| 21.0 + 0.2 * k as f64).collect();
        let data: Vec<(f64, f64)> = temps
            .iter()
            .copied()
            .zip(simulate_tanh(&truth, &temps))
            .collect();
        match fit_tanh(&data) {
            Err(FitError::NotIdentifiable { .. }) => {}
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn recovers_the_thermal_constants() {
        let mut wp = WireParams::default();
        wp.convection_w_per_m2_k *= 0.9;
        wp.resistance_ohm *= 1.05;
        let th = wp.thermal();
        let mut w =
            Wire::new(wp, TanhHysteresis::<16>::new(TanhParams::default(), 21.0)).expect("valid");
        let mut data = vec![(0.0, 0.0, 21.0)];
        for v in [2.8, 0.0, 1.5, 2.2, 0.5] {
            for s in w.hold_sampled(v, 10.0, 0.1).expect("valid") {
                data.push((s.time_s, v, s.temperature_c));
            }
        }
        let fit = fit_thermal(&data).expect("fits");
        let gain = 1.0 / (th.resistance_ohm * th.conductance_w_per_k);
        assert!(
            (fit.time_constant_s / th.time_constant_s() - 1.0).abs() < 0.02,
            "τ {}",
            fit.time_constant_s
        );
        assert!(
            (fit.gain_c_per_v2 / gain - 1.0).abs() < 0.02,
            "gain {}",
            fit.gain_c_per_v2
        );
        assert!((fit.ambient_c - 21.0).abs() < 0.2);
        // Settled-only data cannot give a time constant.
        let settled: Vec<_> = data.iter().copied().step_by(100).collect();
        assert!(matches!(
            fit_thermal(&settled),
            Err(FitError::NotIdentifiable { .. }) | Err(FitError::TooFewPoints(_))
        ));
    }
}

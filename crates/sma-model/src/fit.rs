//! Identifying a wire from its data.
//!
//! - [`fit_tanh`]: the constants of Eq. 11–12 from a temperature–strain
//!   record, by Levenberg–Marquardt least squares (the `levenberg-marquardt`
//!   crate on nalgebra). The residuals come from running the full hysteresis
//!   model (minor loops and all) along the recorded temperatures, so data
//!   with minor loops fits as well as clean major loops.
//! - [`fit_preisach`]: the transformation temperatures and strain range of
//!   the modified Preisach model, the same way, each constant held to its
//!   physical range (a noisy record's lowest strain is slightly negative;
//!   that is noise, not a reason to refuse).
//! - [`fit_thermal`]: the heat balance of a real wire (see
//!   [`physics`](crate::physics)) from a record of held voltages
//!   ([`RigSample`]s, as `sma sim --voltages` writes):
//!   1. **steady state**: from the settled end of every hold, the coolant
//!      temperature `T∞` (0 V holds), `K0 = R_M·hA` and the resistance ratio
//!      `r = R_A / R_M` in `V² / (T − T∞) = K0 (1 + (r − 1) ξ)` (optionally
//!      `(1 + α (T − 20 °C))` when the record determines `α`), with `ξ` the
//!      austenite fraction read from the strain;
//!   2. **time constant** `τ` from the transients of holds that do not
//!      change phase (`|Δξ| ≤` [`STABLE_PHASE_CHANGE`]), so that latent heat
//!      does not lengthen it; then `hA = ρ c V_w / τ`, hence `h` and
//!      `R_M = K0 / hA`.
//! - [`fit_latent_heat`]: replays the record's holds on the fitted wire
//!   ([`replay`], [`Wire::with_physics`](crate::Wire::with_physics) with the
//!   fitted hysteresis) for candidate latent heats and keeps the best, if it
//!   clearly improves the transients of the holds that transform.
//!
//! Each refuses data that cannot determine a constant (no transformation in
//! one direction, no transient) instead of returning a confident wrong
//! number, and refuses a constant outside its physical range
//! ([`RANGES`]) by key.
//!
//! Heating and cooling are decided from the commanded voltages
//! ([`directions_from_voltages`]: a hold whose voltage is above the previous
//! one heats), which sensor noise cannot flip; a record without voltages (a
//! temperature sweep) uses its consecutive temperatures
//! ([`directions_from_temperatures`]).

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use nalgebra::{DMatrix, DVector, Dyn, Owned};

use crate::config::{ModelConfig, RANGES};
use crate::error::ParamError;
use crate::hysteresis::Hysteresis;
use crate::memory::Direction;
use crate::physics::{PhysicsParams, RESISTANCE_REFERENCE_C};
use crate::preisach::{Preisach, PreisachParams};
use crate::tanh::{TanhHysteresis, TanhParams};
use crate::wire::{Wire, WireParams};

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
    /// A fitted constant is outside its physical range: the key, the value
    /// and the range.
    OutOfRange(ParamError),
    /// Two inputs that must have one entry per point do not.
    LengthMismatch {
        /// What was short or long.
        what: &'static str,
        /// Entries expected (the points).
        expected: usize,
        /// Entries given.
        got: usize,
    },
}

impl core::fmt::Display for FitError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FitError::TooFewPoints(n) => write!(f, "{n} points are too few to fit"),
            FitError::NotIdentifiable { parameter, reason } => {
                write!(f, "cannot determine {parameter}: {reason}")
            }
            FitError::NoConvergence(why) => write!(f, "the fit did not converge: {why}"),
            FitError::OutOfRange(e) => write!(
                f,
                "the fitted {e}: the record does not describe a physical wire (check its columns and units)"
            ),
            FitError::LengthMismatch {
                what,
                expected,
                got,
            } => write!(f, "{what}: {got} entries for {expected} points"),
        }
    }
}

impl std::error::Error for FitError {}

/// Refuses a value of `cfg` outside its physical range, for every key of
/// the sections `sections` (`"tanh."`, `"wire."`, …).
fn check_ranges(cfg: &ModelConfig, sections: &[&str]) -> Result<(), FitError> {
    for r in RANGES
        .iter()
        .filter(|r| sections.iter().any(|s| r.key.starts_with(s)))
    {
        let v = cfg.get(r.key).unwrap_or(f64::NAN);
        if !(v >= r.min && v <= r.max) {
            return Err(FitError::OutOfRange(ParamError::new(r.key, v, r.reason)));
        }
    }
    Ok(())
}

/// How far off a strain may be and still count as fitted: 0.05 % strain,
/// the tolerance the learner's goals are judged by.
pub const STRAIN_TOLERANCE: f64 = 0.0005;

/// Strain residuals of a model against a record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrainResiduals {
    /// Largest |model − data|, strain (fraction).
    pub max: f64,
    /// RMS of the same.
    pub rms: f64,
    /// Points more than [`STRAIN_TOLERANCE`] off.
    pub over_tolerance: usize,
    /// Points compared (those with a finite model and data).
    pub points: usize,
}

impl StrainResiduals {
    /// The residuals of `model` against `data`, point by point.
    pub fn new(model: &[f64], data: &[f64]) -> Self {
        let (mut max, mut sum, mut over, mut n) = (0.0f64, 0.0, 0, 0);
        for (m, d) in model.iter().zip(data) {
            let e = (m - d).abs();
            if e.is_finite() {
                max = max.max(e);
                sum += e * e;
                over += usize::from(e > STRAIN_TOLERANCE);
                n += 1;
            }
        }
        Self {
            max,
            rms: (sum / n.max(1) as f64).sqrt(),
            over_tolerance: over,
            points: n,
        }
    }
}

/// Temperature residuals of a model against a record, °C.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TemperatureResiduals {
    /// Largest |model − data|, °C.
    pub max_c: f64,
    /// RMS of the same, °C.
    pub rms_c: f64,
    /// Points compared.
    pub points: usize,
}

impl TemperatureResiduals {
    fn new(pairs: impl Iterator<Item = (f64, f64)>) -> Self {
        let (mut max, mut sum, mut n) = (0.0f64, 0.0, 0);
        for (m, d) in pairs {
            let e = (m - d).abs();
            if e.is_finite() {
                max = max.max(e);
                sum += e * e;
                n += 1;
            }
        }
        Self {
            max_c: max,
            rms_c: (sum / n.max(1) as f64).sqrt(),
            points: n,
        }
    }
}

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

/// Standard errors of the parameters `x` of a least-squares problem at its
/// minimum, from the Jacobian (`s² (JᵀJ)⁻¹`, `s²` the residual variance);
/// `None` without degrees of freedom or for a singular problem.
fn standard_errors<F: Fn(&[f64], &mut [f64])>(
    x: &[f64],
    scale: &[f64],
    m: usize,
    residuals: F,
) -> Option<Vec<f64>> {
    let n = x.len();
    if m <= n {
        return None;
    }
    let problem = Problem {
        params: DVector::from_vec(x.to_vec()),
        residuals,
        m,
        scale: scale.to_vec(),
    };
    let r = problem.residuals()?;
    let j = problem.jacobian()?;
    let s2 = r.norm_squared() / (m - n) as f64;
    let inv = (j.transpose() * &j).try_inverse()?;
    Some((0..n).map(|k| (s2 * inv[(k, k)]).max(0.0).sqrt()).collect())
}

fn same_voltage(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0)
}

/// A run of consecutive samples under one commanded voltage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    /// First sample.
    pub start: usize,
    /// One past the last sample.
    pub end: usize,
    /// The commanded voltage, V.
    pub voltage_v: f64,
    /// Heating if the voltage is above the previous hold's, cooling if
    /// below; the first hold takes the direction of the first change.
    pub direction: Direction,
}

/// The holds of a record, from its commanded voltages (one per sample).
pub fn holds(voltages: &[f64]) -> Vec<Hold> {
    let mut out: Vec<Hold> = Vec::new();
    for (i, &v) in voltages.iter().enumerate() {
        match out.last_mut() {
            Some(h) if same_voltage(h.voltage_v, v) => h.end = i + 1,
            last => {
                let direction = match last {
                    Some(prev) if v < prev.voltage_v => Direction::Cooling,
                    _ => Direction::Heating,
                };
                out.push(Hold {
                    start: i,
                    end: i + 1,
                    voltage_v: v,
                    direction,
                });
            }
        }
    }
    if out.len() > 1 {
        out[0].direction = out[1].direction;
    }
    out
}

/// The direction of the move into each sample, from the commanded voltage
/// sequence: every sample of a hold whose voltage is above the previous
/// hold's is heating, below it cooling (see [`holds`]). Sensor noise cannot
/// flip it, as it flips the sign of consecutive temperature differences in
/// a settled hold.
pub fn directions_from_voltages(voltages: &[f64]) -> Vec<Direction> {
    let mut d = vec![Direction::Heating; voltages.len()];
    for h in holds(voltages) {
        d[h.start..h.end].fill(h.direction);
    }
    d
}

/// The direction of the move into each point from consecutive temperatures
/// (for a record without voltages, such as a temperature sweep); the first
/// point takes that of the first move of more than 1 °C.
pub fn directions_from_temperatures(temperatures: &[f64]) -> Vec<Direction> {
    let Some(&t0) = temperatures.first() else {
        return Vec::new();
    };
    let first = temperatures
        .iter()
        .find(|&&t| (t - t0).abs() > 1.0)
        .or_else(|| temperatures.iter().find(|&&t| t != t0));
    let mut dir = match first {
        Some(&t) if t < t0 => Direction::Cooling,
        _ => Direction::Heating,
    };
    let mut out = Vec::with_capacity(temperatures.len());
    out.push(dir);
    for w in temperatures.windows(2) {
        if w[1] > w[0] {
            dir = Direction::Heating;
        } else if w[1] < w[0] {
            dir = Direction::Cooling;
        }
        out.push(dir);
    }
    out
}

fn check_directions(points: usize, directions: &[Direction]) -> Result<(), FitError> {
    if directions.len() == points {
        Ok(())
    } else {
        Err(FitError::LengthMismatch {
            what: "directions",
            expected: points,
            got: directions.len(),
        })
    }
}

/// Puts `model` in the state a record starts in: fully martensitic at
/// `temperature_c` if the record starts by heating
/// (`directions[0] == Heating`), else fully austenitic.
pub fn start_state<H: Hysteresis + ?Sized>(model: &mut H, temperature_c: f64, heating: bool) {
    if heating {
        model.reset_martensite(temperature_c);
    } else {
        model.reset_austenite(temperature_c);
    }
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
/// the direction of the move into each point ([`directions_from_voltages`]
/// or [`directions_from_temperatures`]).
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

/// One sample of a rig record: a row of `sma sim --voltages` (with or
/// without `--port`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigSample {
    /// Time, s.
    pub time_s: f64,
    /// The voltage commanded for the hold this sample ends, V.
    pub voltage_v: f64,
    /// Measured wire temperature, °C.
    pub temperature_c: f64,
    /// Measured contraction strain, fraction (NaN if not measured).
    pub strain: f64,
}

/// Largest change of the austenite fraction over a hold for its transient
/// to count as free of latent heat (a hold "without a phase change").
pub const STABLE_PHASE_CHANGE: f64 = 0.05;

/// Share of each hold, at its end, whose samples count as settled.
pub const SETTLED_SHARE: f64 = 0.4;

/// The coolant temperature over a record.
#[derive(Debug, Clone, PartialEq)]
pub struct Coolant {
    /// `(time_s, temperature_c)` at the settled end of each 0 V hold, in
    /// time order: the coolant is interpolated linearly between them and
    /// constant beyond, which follows a drifting bath. One point if the
    /// record has no 0 V hold and the constant was fitted instead.
    pub points: Vec<(f64, f64)>,
    /// Whether the points were measured (0 V holds) rather than fitted.
    pub measured: bool,
}

impl Coolant {
    /// The coolant temperature at `time_s`, °C.
    pub fn at(&self, time_s: f64) -> f64 {
        let p = &self.points;
        let (Some(first), Some(last)) = (p.first(), p.last()) else {
            return f64::NAN;
        };
        if time_s <= first.0 {
            return first.1;
        }
        for w in p.windows(2) {
            if time_s <= w[1].0 {
                let span = w[1].0 - w[0].0;
                if span <= 0.0 {
                    return w[1].1;
                }
                return w[0].1 + (w[1].1 - w[0].1) * (time_s - w[0].0) / span;
            }
        }
        last.1
    }

    /// Mean of the points, °C.
    pub fn mean_c(&self) -> f64 {
        self.points.iter().map(|p| p.1).sum::<f64>() / self.points.len().max(1) as f64
    }

    /// Lowest and highest point, °C.
    pub fn span_c(&self) -> (f64, f64) {
        self.points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p.1), hi.max(p.1))
            })
    }
}

/// One hold of a record as the thermal fit reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoldSummary {
    /// The hold.
    pub hold: Hold,
    /// The sample its transient starts from: the previous hold's last
    /// sample where the record tells when the voltage was switched (an
    /// evenly spaced record, a simulation, switches right after it; a
    /// device record made with a known `sample_s` switched `sample_s`
    /// before the hold's first sample, the previous temperature holding
    /// until then); otherwise, in a device record whose spacing varies with
    /// the link's latency, the hold's own first sample.
    pub anchor: usize,
    /// When the transient starts from the anchor's temperature, s: the
    /// switch time, or the anchor's own time.
    pub switch_s: f64,
    /// First of its settled samples (the last [`SETTLED_SHARE`] of its time).
    pub settled_from: usize,
    /// Mean time of the settled samples, s.
    pub time_s: f64,
    /// Mean settled temperature, °C.
    pub temperature_c: f64,
    /// Mean settled austenite fraction, from the strain.
    pub phase_fraction: f64,
    /// Change of the settled austenite fraction from the previous hold.
    pub phase_change: f64,
    /// Whether its end is settled enough for the steady state: at least 3
    /// samples (or the record's first hold at 0 V, a wire at rest).
    pub settled: bool,
}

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

/// The time constant from transients without a phase change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeConstantFit {
    /// `τ = ρ c V_w / (h A)`, s.
    pub time_constant_s: f64,
    /// Its standard error, s.
    pub standard_error_s: f64,
    /// Holds whose transients were used.
    pub holds: usize,
    /// Residuals of those transients (each hold with its own start and
    /// steady state).
    pub residuals: TemperatureResiduals,
}

/// A thermal fit: the steady states, the time constant, and the wire they
/// make.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalFit {
    /// Steady states.
    pub steady: SteadyStateFit,
    /// The time constant, or why the record cannot determine it (the wire
    /// then keeps its configured convection, and `R_M = K0 / hA` with it).
    pub transient: Result<TimeConstantFit, FitError>,
    /// The time constant in force, s: the fitted one, or the configured.
    pub time_constant_s: f64,
    /// Martensitic steady-state gain `(T_ss − T∞) / V² = 1 / K0`, °C/V².
    pub gain_c_per_v2: f64,
    /// Mean coolant temperature, °C.
    pub ambient_c: f64,
    /// The wire: the configured geometry and material with the fitted
    /// `resistance_ohm` (martensite, 20 °C), `convection_w_per_m2_k` and
    /// `ambient_c`.
    pub wire: WireParams,
    /// The fitted non-idealities: the resistance ratio and temperature
    /// coefficient (1 and 0 where not determined); no latent heat (see
    /// [`fit_latent_heat`]), drift or stress shift.
    pub physics: PhysicsParams,
    /// The holds.
    pub holds: Vec<HoldSummary>,
    /// The model's temperature residuals over the record: every hold's
    /// transient from its anchor, with the measured phase and no latent
    /// heat.
    pub residuals: TemperatureResiduals,
    /// Estimated noise of the temperature sensor, °C (spread of the settled
    /// samples).
    pub noise_c: f64,
    /// Points used.
    pub points: usize,
}

/// Whether the samples are evenly spaced in time (a simulation, not a
/// device whose link latency varies).
fn evenly_spaced(samples: &[RigSample]) -> bool {
    let mut gaps: Vec<f64> = samples
        .windows(2)
        .map(|w| w[1].time_s - w[0].time_s)
        .collect();
    if gaps.is_empty() {
        return true;
    }
    gaps.sort_by(f64::total_cmp);
    let median = gaps[gaps.len() / 2];
    median > 0.0 && gaps.iter().all(|&g| g >= 0.0 && g <= 1.05 * median)
}

fn phase_of(strain: f64, (lo, hi): (f64, f64)) -> f64 {
    if strain.is_finite() && hi > lo {
        (strain - lo) / (hi - lo)
    } else {
        0.0
    }
}

fn summarize(
    samples: &[RigSample],
    strain_range: (f64, f64),
    sample_s: Option<f64>,
) -> (Vec<HoldSummary>, f64) {
    let voltages: Vec<f64> = samples.iter().map(|s| s.voltage_v).collect();
    let even = evenly_spaced(samples);
    let sample_s = sample_s.filter(|s| s.is_finite() && *s > 0.0);
    let mut out: Vec<HoldSummary> = Vec::new();
    let (mut spread, mut dof) = (0.0, 0usize);
    for (k, hold) in holds(&voltages).into_iter().enumerate() {
        let s = &samples[hold.start..hold.end];
        let (t_first, t_last) = (s[0].time_s, s[s.len() - 1].time_s);
        let from = t_first + (1.0 - SETTLED_SHARE) * (t_last - t_first);
        let settled_from = hold.start
            + s.iter()
                .position(|x| x.time_s >= from)
                .unwrap_or(s.len() - 1);
        let tail = &samples[settled_from..hold.end];
        let n = tail.len() as f64;
        let time_s = tail.iter().map(|x| x.time_s).sum::<f64>() / n;
        let temperature_c = tail.iter().map(|x| x.temperature_c).sum::<f64>() / n;
        let phase = (tail
            .iter()
            .map(|x| phase_of(x.strain, strain_range))
            .sum::<f64>()
            / n)
            .clamp(0.0, 1.0);
        if tail.len() >= 3 {
            spread += tail
                .iter()
                .map(|x| (x.temperature_c - temperature_c).powi(2))
                .sum::<f64>();
            dof += tail.len() - 1;
        }
        let (anchor, switch_s) = match (hold.start, sample_s) {
            (0, _) => (0, s[0].time_s),
            (i, Some(d)) => (i - 1, (s[0].time_s - d).max(samples[i - 1].time_s)),
            (i, None) if even => (i - 1, samples[i - 1].time_s),
            (i, None) => (i, s[0].time_s),
        };
        let phase_change = out.last().map_or(0.0, |p| phase - p.phase_fraction);
        out.push(HoldSummary {
            hold,
            anchor,
            switch_s,
            settled_from,
            time_s,
            temperature_c,
            phase_fraction: phase,
            phase_change,
            settled: s.len() >= 3 || (k == 0 && hold.voltage_v == 0.0),
        });
    }
    let noise = if dof > 0 {
        (spread / dof as f64).sqrt()
    } else {
        0.0
    };
    (out, noise)
}

/// `R(ξ, T) / R_M`.
fn resistance_factor(ratio: f64, tc: f64, phase: f64, temperature_c: f64) -> f64 {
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

fn steady_state(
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
    let mut model = SteadyModel {
        ratio: false,
        tc: false,
        ambient: !measured,
    };
    let coolant_arg = measured.then_some(&provisional);
    let (mut best, _) = solve_steady(&points, coolant_arg, model, (k0_start, 1.0, 0.0, amb_start))?;
    let free =
        |m: SteadyModel| 1 + usize::from(m.ratio) + usize::from(m.tc) + usize::from(m.ambient);
    let mut ratio_se = f64::NAN;
    // The ratio: only over a wide enough range of phase, and only if the
    // data pins it down.
    let with_ratio = SteadyModel {
        ratio: true,
        ..model
    };
    if hi - lo >= 0.3 && points.len() > free(with_ratio) {
        let (p, se) = solve_steady(&points, coolant_arg, with_ratio, best)?;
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
        let (p, se) = solve_steady(&points, coolant_arg, with_tc, best)?;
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

/// One transient: times from its anchor and temperatures.
struct Transient {
    dt: Vec<f64>,
    temperature_c: Vec<f64>,
}

/// Sum of squared residuals of `T = c + A e^(−dt/τ)` fitted to each
/// transient (its own `c` and `A`), and the residuals' extremes.
fn transient_ssr(transients: &[Transient], tau: f64) -> (f64, f64) {
    let (mut ssr, mut max) = (0.0, 0.0f64);
    for tr in transients {
        let x: Vec<f64> = tr.dt.iter().map(|d| libm::exp(-d / tau)).collect();
        let n = x.len() as f64;
        let (sx, sy) = (x.iter().sum::<f64>(), tr.temperature_c.iter().sum::<f64>());
        let sxx = x.iter().map(|v| v * v).sum::<f64>();
        let sxy = x
            .iter()
            .zip(&tr.temperature_c)
            .map(|(a, b)| a * b)
            .sum::<f64>();
        let det = n * sxx - sx * sx;
        let (a, c) = if det.abs() <= 1e-12 * n * n {
            (0.0, sy / n)
        } else {
            let a = (n * sxy - sx * sy) / det;
            (a, (sy - a * sx) / n)
        };
        for (xi, yi) in x.iter().zip(&tr.temperature_c) {
            let e = c + a * xi - yi;
            ssr += e * e;
            max = max.max(e.abs());
        }
    }
    (ssr, max)
}

/// Golden-section minimum of `f` on `[a, b]`.
fn golden(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, iterations: usize) -> f64 {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..iterations {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}

fn time_constant(
    samples: &[RigSample],
    holds: &[HoldSummary],
) -> Result<TimeConstantFit, FitError> {
    let transients: Vec<Transient> = holds
        .iter()
        .enumerate()
        .skip(1)
        .filter(|(k, h)| {
            h.phase_change.abs() <= STABLE_PHASE_CHANGE
                && (h.temperature_c - holds[k - 1].temperature_c).abs() >= 2.0
                && h.hold.end - h.anchor >= 4
        })
        .map(|(_, h)| {
            let s = &samples[h.anchor..h.hold.end];
            Transient {
                dt: core::iter::once(0.0)
                    .chain(s[1..].iter().map(|x| x.time_s - h.switch_s))
                    .collect(),
                temperature_c: s.iter().map(|x| x.temperature_c).collect(),
            }
        })
        .collect();
    if transients.is_empty() {
        return Err(FitError::NotIdentifiable {
            parameter: "the time constant",
            reason: "no hold without a phase change (|Δξ| ≤ 0.05) steps the temperature, and \
                     latent heat would lengthen the transients of those that transform: hold \
                     voltages below A_s or above A_f as well",
        });
    }
    let points: usize = transients.iter().map(|t| t.dt.len()).sum();
    let dof = points as i64 - 2 * transients.len() as i64 - 1;
    let no_transient = FitError::NotIdentifiable {
        parameter: "the time constant",
        reason: "no transient: sample within holds (e.g. sma sim --sample 0.1)",
    };
    if dof < 1 {
        return Err(no_transient);
    }
    let ssr = |log_tau: f64| transient_ssr(&transients, libm::exp(log_tau)).0;
    let (lo, hi, steps) = (libm::log(0.01), libm::log(1000.0), 120);
    let grid: Vec<f64> = (0..=steps)
        .map(|k| lo + (hi - lo) * k as f64 / steps as f64)
        .collect();
    let values: Vec<f64> = grid.iter().map(|&g| ssr(g)).collect();
    let best = (0..values.len())
        .min_by(|&a, &b| values[a].total_cmp(&values[b]))
        .unwrap_or(0);
    if best == 0 || best == steps {
        return Err(no_transient);
    }
    let log_tau = golden(ssr, grid[best - 1], grid[best + 1], 60);
    let tau = libm::exp(log_tau);
    let (s0, max) = transient_ssr(&transients, tau);
    // Standard error from the curvature of the sum of squares in τ.
    let h = 1e-3 * tau;
    let curvature = (transient_ssr(&transients, tau + h).0 - 2.0 * s0
        + transient_ssr(&transients, tau - h).0)
        / (h * h);
    let variance = s0 / dof as f64;
    let se = (2.0 * variance / curvature).sqrt();
    if !(curvature > 0.0 && se.is_finite() && se <= 0.1 * tau) {
        return Err(no_transient);
    }
    Ok(TimeConstantFit {
        time_constant_s: tau,
        standard_error_s: se,
        holds: transients.len(),
        residuals: TemperatureResiduals {
            max_c: max,
            rms_c: (s0 / points as f64).sqrt(),
            points,
        },
    })
}

/// Fits the heat balance of a real wire to a record of held voltages (see
/// the module docs): the steady states, the time constant from holds that
/// do not change phase, and from them the wire's martensitic resistance,
/// convection, coolant temperature and resistance ratio.
///
/// `strain_range` is the strain of full martensite and full austenite (of
/// a hysteresis fitted to the same record), which turns a strain into an
/// austenite fraction; `wire` gives the geometry and material (the heat
/// capacity `ρ c V_w` that turns `τ` into `hA`). `sample_s` is the
/// sampling period a device record was made with (`sma sim --port --sample`):
/// its samples are spaced by that plus the link's latency, and only with it
/// does the fit know when each voltage was switched on (`sample_s` before
/// the hold's first sample); an evenly spaced record needs none. A record
/// that cannot determine the time constant still fits: the result says why
/// in [`ThermalFit::transient`], and the wire keeps `wire`'s convection.
pub fn fit_thermal(
    samples: &[RigSample],
    strain_range: (f64, f64),
    wire: &WireParams,
    sample_s: Option<f64>,
) -> Result<ThermalFit, FitError> {
    if samples.len() < 8 {
        return Err(FitError::TooFewPoints(samples.len()));
    }
    let vmax = samples.iter().map(|s| s.voltage_v).fold(0.0, f64::max);
    if vmax.is_nan() || vmax <= 0.0 {
        return Err(FitError::NotIdentifiable {
            parameter: "the steady-state gain",
            reason: "no voltage was applied",
        });
    }
    let (holds, noise_c) = summarize(samples, strain_range, sample_s);
    let steady = steady_state(samples, &holds, noise_c)?;
    let transient = time_constant(samples, &holds);
    let thermal = wire.thermal();
    let conductance = match &transient {
        Ok(t) => thermal.heat_capacity_j_per_k / t.time_constant_s,
        Err(_) => thermal.conductance_w_per_k,
    };
    let mut fitted = *wire;
    fitted.convection_w_per_m2_k = conductance / wire.surface_m2();
    fitted.resistance_ohm = steady.k0_v2_per_c / conductance;
    fitted.ambient_c = steady.coolant.mean_c();
    let physics = PhysicsParams {
        austenite_resistance_ratio: steady.austenite_resistance_ratio.unwrap_or(1.0),
        resistance_tc_per_c: steady.resistance_tc_per_c.unwrap_or(0.0),
        ..PhysicsParams::IDEAL
    };
    check_ranges(
        &ModelConfig {
            wire: fitted,
            physics,
            ..ModelConfig::default()
        },
        &["wire.", "physics."],
    )?;
    let tau = thermal.heat_capacity_j_per_k / conductance;
    // The model's own prediction of every transient, from its anchor, with
    // the measured phase.
    let mut pairs = Vec::new();
    for h in &holds {
        let a = &samples[h.anchor];
        let factor = resistance_factor(
            physics.austenite_resistance_ratio,
            physics.resistance_tc_per_c,
            h.phase_fraction,
            h.temperature_c,
        );
        for s in &samples[h.anchor + 1..h.hold.end] {
            let t_ss = steady.coolant.at(s.time_s)
                + h.hold.voltage_v * h.hold.voltage_v / (steady.k0_v2_per_c * factor);
            let t = t_ss + (a.temperature_c - t_ss) * libm::exp(-(s.time_s - h.switch_s) / tau);
            pairs.push((t, s.temperature_c));
        }
    }
    Ok(ThermalFit {
        time_constant_s: tau,
        gain_c_per_v2: 1.0 / steady.k0_v2_per_c,
        ambient_c: fitted.ambient_c,
        wire: fitted,
        physics,
        residuals: TemperatureResiduals::new(pairs.into_iter()),
        steady,
        transient,
        holds,
        noise_c,
        points: samples.len(),
    })
}

/// A record replayed on a fitted wire.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    /// Predicted temperature at each sample, °C (the measured one at each
    /// hold's anchor, where the replay restarts).
    pub temperatures_c: Vec<f64>,
    /// Predicted strain at each sample, fraction.
    pub strains: Vec<f64>,
    /// Whether each sample's temperature was predicted (not an anchor).
    pub predicted: Vec<bool>,
    /// Temperature residuals over the predicted samples.
    pub temperature: TemperatureResiduals,
    /// Strain residuals over every sample with a measured strain.
    pub strain: StrainResiduals,
}

/// Replays the record's holds on the wire of `fit` with `latent_heat_j_per_kg`
/// ([`Wire::with_physics`]), `hysteresis` in the state the record starts in
/// (see [`start_state`]). Each hold restarts from the measured temperature
/// at its anchor (see [`HoldSummary::anchor`]) with the hysteresis state the
/// replay reached, and the coolant interpolated at its middle.
pub fn replay<H: Hysteresis + Clone>(
    samples: &[RigSample],
    fit: &ThermalFit,
    hysteresis: &H,
    latent_heat_j_per_kg: f64,
) -> Result<Replay, FitError> {
    let n = samples.len();
    let mut temps = vec![f64::NAN; n];
    let mut strains = vec![f64::NAN; n];
    let mut predicted = vec![false; n];
    let physics = PhysicsParams {
        latent_heat_j_per_kg,
        ..fit.physics
    };
    let mut h = hysteresis.clone();
    for hs in fit.holds.iter().filter(|hs| hs.hold.end <= n) {
        let a = hs.anchor;
        let ta = samples[a].temperature_c;
        h.update(ta);
        if !predicted[a] {
            temps[a] = ta;
            strains[a] = h.strain();
        }
        let mid = 0.5 * (samples[a].time_s + samples[hs.hold.end - 1].time_s);
        let mut params = fit.wire;
        params.ambient_c = fit.steady.coolant.at(mid);
        let mut wire = Wire::with_physics(params, physics, h).map_err(FitError::OutOfRange)?;
        for k in a + 1..hs.hold.end {
            let from = if k == a + 1 {
                hs.switch_s
            } else {
                samples[k - 1].time_s
            };
            let dt = (samples[k].time_s - from).max(0.0);
            let s = wire
                .hold(hs.hold.voltage_v, dt)
                .map_err(FitError::OutOfRange)?;
            temps[k] = s.temperature_c;
            strains[k] = s.strain;
            predicted[k] = true;
        }
        h = wire.hysteresis().clone();
    }
    let temperature = TemperatureResiduals::new(
        (0..n)
            .filter(|&k| predicted[k])
            .map(|k| (temps[k], samples[k].temperature_c)),
    );
    let measured: Vec<f64> = samples.iter().map(|s| s.strain).collect();
    let strain = StrainResiduals::new(&strains, &measured);
    Ok(Replay {
        temperatures_c: temps,
        strains,
        predicted,
        temperature,
        strain,
    })
}

/// Largest latent heat the search tries, J/kg (Flexinol's is 24,200).
pub const MAX_LATENT_HEAT_J_PER_KG: f64 = 80_000.0;

/// A latent-heat search.
#[derive(Debug, Clone, PartialEq)]
pub struct LatentHeatFit {
    /// The latent heat, J/kg, if the record determines it.
    pub latent_heat_j_per_kg: Option<f64>,
    /// Why not, if not.
    pub not_determined: Option<&'static str>,
    /// Where the search's minimum was, J/kg.
    pub best_j_per_kg: f64,
    /// RMS temperature residual of the transforming holds without latent
    /// heat, °C.
    pub transient_rms_without_c: f64,
    /// The same at the search's minimum, °C.
    pub transient_rms_best_c: f64,
    /// Holds that transform (`|Δξ| >` [`STABLE_PHASE_CHANGE`]) with their
    /// transient sampled.
    pub holds: usize,
    /// The samples of those transients.
    pub points: usize,
    /// The record replayed with the latent heat written (0 if not
    /// determined).
    pub replay: Replay,
}

/// Finds the latent heat of the transformation from the holds that
/// transform: replays the record ([`replay`]) for latent heats from 0 to
/// [`MAX_LATENT_HEAT_J_PER_KG`] and keeps the one with the smallest squared
/// temperature residual over those holds' transients (each about the
/// hold's own steady offset: latent heat shapes a transient, it does not
/// move its end). It is determined only
/// if it is inside the range searched and improves that residual clearly
/// over none: by at least 10 % and by 25 times the residual variance per
/// point (a 5 σ improvement).
pub fn fit_latent_heat<H: Hysteresis + Clone>(
    samples: &[RigSample],
    fit: &ThermalFit,
    hysteresis: &H,
) -> Result<LatentHeatFit, FitError> {
    // Each transforming hold's transient: from its anchor to its settled
    // end, at most 10 time constants. The residual is taken about the
    // hold's own steady offset (replay − data over its settled samples), so
    // that a steady state off by a drifting coolant or a misfitted
    // hysteresis does not count: latent heat changes the transient's shape,
    // never its end.
    let tau = fit.time_constant_s;
    let mut windows = Vec::new();
    for h in fit.holds.iter().skip(1) {
        if h.phase_change.abs() <= STABLE_PHASE_CHANGE {
            continue;
        }
        let t0 = h.switch_s;
        let transient: Vec<usize> = (h.anchor + 1..h.settled_from)
            .take_while(|&k| samples[k].time_s - t0 <= 10.0 * tau)
            .collect();
        if !transient.is_empty() && h.settled_from < h.hold.end {
            windows.push((transient, h.settled_from..h.hold.end));
        }
    }
    let holds = windows.len();
    let points: usize = windows.iter().map(|w| w.0.len()).sum();
    let ssr = |r: &Replay| -> f64 {
        let miss = |k: usize| r.temperatures_c[k] - samples[k].temperature_c;
        windows
            .iter()
            .map(|(transient, settled)| {
                let offset = settled.clone().map(miss).sum::<f64>() / settled.len() as f64;
                transient
                    .iter()
                    .map(|&k| (miss(k) - offset).powi(2))
                    .sum::<f64>()
            })
            .sum()
    };
    let none = replay(samples, fit, hysteresis, 0.0)?;
    let s0 = ssr(&none);
    let rms = |s: f64| (s / points.max(1) as f64).sqrt();
    let undetermined = |why: &'static str, best: f64, sb: f64, replay: Replay| LatentHeatFit {
        latent_heat_j_per_kg: None,
        not_determined: Some(why),
        best_j_per_kg: best,
        transient_rms_without_c: rms(s0),
        transient_rms_best_c: rms(sb),
        holds,
        points,
        replay,
    };
    if fit.transient.is_err() {
        return Ok(undetermined(
            "the time constant is not determined, and the latent heat can only be read against it",
            0.0,
            s0,
            none,
        ));
    }
    if points < 3 {
        return Ok(undetermined(
            "no hold of the record transforms (|Δξ| > 0.05) with its transient sampled",
            0.0,
            s0,
            none,
        ));
    }
    // A value that cannot be replayed counts as infinitely bad.
    let cost = |l: f64| replay(samples, fit, hysteresis, l).map_or(f64::INFINITY, |r| ssr(&r));
    let steps = 20;
    let grid: Vec<f64> = (0..=steps)
        .map(|k| MAX_LATENT_HEAT_J_PER_KG * k as f64 / steps as f64)
        .collect();
    let values: Vec<f64> = grid
        .iter()
        .map(|&l| if l == 0.0 { s0 } else { cost(l) })
        .collect();
    let k = (0..values.len())
        .min_by(|&a, &b| values[a].total_cmp(&values[b]))
        .unwrap_or(0);
    let best = if k == 0 {
        0.0
    } else if k == steps {
        MAX_LATENT_HEAT_J_PER_KG
    } else {
        golden(cost, grid[k - 1], grid[k + 1], 18)
    };
    let with = replay(samples, fit, hysteresis, best)?;
    let sb = ssr(&with);
    let variance = sb / (points - 1) as f64;
    if k == steps {
        return Ok(undetermined(
            "the transients want more latent heat than any wire has: the thermal constants or the hysteresis do not fit these holds",
            best,
            sb,
            none,
        ));
    }
    if !(best > 0.0 && sb <= 0.9 * s0 && s0 - sb >= 25.0 * variance) {
        return Ok(undetermined(
            "no latent heat improves the transients of the holds that transform clearly (10 % and 5 σ)",
            best,
            sb,
            none,
        ));
    }
    Ok(LatentHeatFit {
        latent_heat_j_per_kg: Some(best),
        not_determined: None,
        best_j_per_kg: best,
        transient_rms_without_c: rms(s0),
        transient_rms_best_c: rms(sb),
        holds,
        points,
        replay: with,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RigPreset;

    /// The temperatures of a sweep through `path` in steps of at most `step`.
    fn sweep(path: &[f64], step: f64) -> Vec<f64> {
        let mut temps = vec![path[0]];
        for w in path.windows(2) {
            let n = ((w[1] - w[0]).abs() / step).ceil() as usize;
            temps.extend((1..=n).map(|k| w[0] + (w[1] - w[0]) * k as f64 / n as f64));
        }
        temps
    }

    /// Deterministic standard normal numbers.
    struct Gauss(u64);

    impl Gauss {
        fn next(&mut self) -> f64 {
            let mut u = || {
                self.0 = self
                    .0
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (core::f64::consts::TAU * b).cos()
        }
    }

    /// `clean` with deterministic Gaussian noise: σ 0.5 °C and 0.02 % strain.
    fn noisy(clean: &[(f64, f64)], seed: u64) -> Vec<(f64, f64)> {
        let mut g = Gauss(seed);
        clean
            .iter()
            .map(|&(t, s)| (t + 0.5 * g.next(), s + 0.0002 * g.next()))
            .collect()
    }

    fn temps_of(data: &[(f64, f64)]) -> Vec<f64> {
        data.iter().map(|p| p.0).collect()
    }

    /// A sweep with minor loops, from a wire with known constants.
    fn record(p: &TanhParams, step: f64) -> Vec<(f64, f64)> {
        let temps = sweep(
            &[21.0, 100.0, 21.0, 62.0, 45.0, 100.0, 55.0, 70.0, 21.0],
            step,
        );
        let s = simulate_tanh(p, &temps, true);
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
        let data = record(&truth, 0.5);
        let fit = fit_tanh(&data, &directions_from_temperatures(&temps_of(&data))).expect("fits");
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
        assert_eq!(fit.residuals.over_tolerance, 0, "{:?}", fit.residuals);
        assert!(fit.residuals.max < 0.033e-3, "{:?}", fit.residuals);
    }

    #[test]
    fn a_noisy_record_still_fits_within_a_percent() {
        let truth = shifted();
        let clean = record(&truth, 0.5);
        let data = noisy(&clean, 12345);
        // Directions from the sweep as commanded (the clean temperatures).
        let fit = fit_tanh(&data, &directions_from_temperatures(&temps_of(&clean))).expect("fits");
        // Against the truth, on the clean temperatures.
        let model = simulate_tanh(&fit.params, &temps_of(&clean), true);
        let worst = model
            .iter()
            .zip(&clean)
            .map(|(m, c)| (m - c.1).abs() / 0.033)
            .fold(0.0, f64::max);
        assert!(worst < 0.01, "normalized error {worst}");
        // Its residuals against the noisy data are the noise: 0.02 % of
        // strain, and 0.5 °C of temperature on branches up to 0.2 %/°C steep.
        assert!(
            fit.residuals.rms > 0.0002 && fit.residuals.rms < 0.0005,
            "{:?}",
            fit.residuals
        );
        assert!(
            fit.residuals.over_tolerance > 0,
            "noise beyond 2.5 σ is counted"
        );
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
        let s = simulate_preisach(p, &temps, true).expect("valid");
        temps.into_iter().zip(s).collect()
    }

    #[test]
    fn recovers_the_preisach_constants_of_a_clean_record() {
        let truth = preisach_truth();
        let data = preisach_record(&truth, 0.5);
        let fit =
            fit_preisach(&data, &directions_from_temperatures(&temps_of(&data))).expect("fits");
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
        // Table 2's wire starts at 0 strain: the noisy record's lowest
        // strain is below 0, which the fit used to refuse
        // (`preisach.strain_min` must not be negative).
        for (truth, seed) in [(preisach_truth(), 777), (PreisachParams::TABLE_2, 778)] {
            let clean = preisach_record(&truth, 0.5);
            let data = noisy(&clean, seed);
            assert!(data.iter().any(|p| p.1 < 0.0) || truth.strain_min > 0.0);
            let fit = fit_preisach(&data, &directions_from_temperatures(&temps_of(&clean)))
                .expect("fits");
            fit.params.validate().expect("a physical wire");
            let model = simulate_preisach(&fit.params, &temps_of(&clean), true).expect("valid");
            let worst = model
                .iter()
                .zip(&clean)
                .map(|(m, c)| (m - c.1).abs() / 0.032)
                .fold(0.0, f64::max);
            assert!(worst < 0.01, "normalized error {worst}");
            // A record that never finishes a cooling transformation is refused.
            let half: Vec<(f64, f64)> = clean.iter().copied().take_while(|p| p.0 < 99.0).collect();
            assert!(matches!(
                fit_preisach(&half, &directions_from_temperatures(&temps_of(&half))),
                Err(FitError::NotIdentifiable { .. })
            ));
        }
    }

    #[test]
    fn refuses_data_without_a_transformation() {
        let truth = TanhParams::default();
        let temps: Vec<f64> = (0..100).map(|k| 21.0 + 0.2 * k as f64).collect();
        let data: Vec<(f64, f64)> = temps
            .iter()
            .copied()
            .zip(simulate_tanh(&truth, &temps, true))
            .collect();
        match fit_tanh(&data, &directions_from_temperatures(&temps)) {
            Err(FitError::NotIdentifiable { .. }) => {}
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            fit_tanh(&data, &[Direction::Heating]),
            Err(FitError::LengthMismatch { .. })
        ));
    }

    /// The voltages of the README's rig record (`sma sim --port`).
    const VOLTS: [f64; 19] = [
        0.0, 1.6, 1.8, 1.9, 2.0, 2.1, 2.2, 2.8, 2.0, 1.8, 1.7, 1.6, 1.5, 1.3, 0.0, 1.95, 1.75,
        2.05, 0.0,
    ];

    /// A record of `volts` held `hold_s` each on the wire of `cfg` with
    /// hysteresis `h` (non-idealities and all), sampled every `sample_s`
    /// from a martensitic wire at ambient; with the virtual rig's sensor
    /// noise (σ 0.5 °C and 0.005 % strain) if `seed` is given.
    fn held(
        cfg: &ModelConfig,
        h: Box<dyn Hysteresis + Send>,
        volts: &[f64],
        hold_s: f64,
        sample_s: f64,
        seed: Option<u64>,
    ) -> Vec<RigSample> {
        let mut wire = Wire::with_physics(cfg.wire, cfg.physics, h).expect("valid");
        let s = wire.reset_martensite(cfg.wire.ambient_c);
        let mut out = vec![RigSample {
            time_s: s.time_s,
            voltage_v: 0.0,
            temperature_c: s.temperature_c,
            strain: s.strain,
        }];
        for &v in volts {
            for s in wire.hold_sampled(v, hold_s, sample_s).expect("valid") {
                out.push(RigSample {
                    time_s: s.time_s,
                    voltage_v: v,
                    temperature_c: s.temperature_c,
                    strain: s.strain,
                });
            }
        }
        if let Some(seed) = seed {
            let mut g = Gauss(seed);
            for s in &mut out {
                s.temperature_c += 0.5 * g.next();
                s.strain += 0.00005 * g.next();
            }
        }
        out
    }

    fn preset_record(
        p: RigPreset,
        sample_s: f64,
        seed: Option<u64>,
    ) -> (ModelConfig, Vec<RigSample>) {
        let cfg = p.config();
        let h = p.hysteresis(cfg.wire.ambient_c).expect("plane");
        (cfg, held(&cfg, h, &VOLTS, 15.0, sample_s, seed))
    }

    fn strain_range(cfg: &ModelConfig) -> (f64, f64) {
        (cfg.preisach.strain_min, cfg.preisach.strain_max)
    }

    #[test]
    fn the_steady_state_finds_the_resistance_ratio_of_both_presets() {
        for (preset, ratio) in [(RigPreset::Flexinol, 0.85), (RigPreset::Dynalloy, 1.17)] {
            for seed in [None, Some(5), Some(6)] {
                let (cfg, rec) = preset_record(preset, 1.0, seed);
                let fit = fit_thermal(&rec, strain_range(&cfg), &cfg.wire, None).expect("fits");
                let s = &fit.steady;
                let k0 = cfg.wire.resistance_ohm * cfg.wire.thermal().conductance_w_per_k;
                let what = format!("{} {seed:?}: {s:?}", preset.name());
                let r = s.austenite_resistance_ratio.expect("determined");
                assert!((r - ratio).abs() < 0.05, "ratio {r}, {what}");
                assert!((s.k0_v2_per_c / k0 - 1.0).abs() < 0.03, "K0, {what}");
                // Three holds at 0 V (the first sample belongs to the first).
                assert!(s.coolant.measured && s.coolant.points.len() == 3, "{what}");
                eprintln!(
                    "{what:.60}: ratio {r:.4} ± {:.4}, K0 {:.5} (truth {k0:.5}), tc {:?}",
                    s.ratio_standard_error, s.k0_v2_per_c, s.resistance_tc_per_c
                );
                assert_eq!(fit.physics.austenite_resistance_ratio, r);
            }
        }
    }

    #[test]
    fn the_time_constant_comes_from_holds_without_a_phase_change() {
        for preset in [RigPreset::Flexinol, RigPreset::Dynalloy] {
            let cfg = preset.config();
            let tau = cfg.wire.thermal().time_constant_s();
            for (sample_s, seed) in [(0.1, None), (0.1, Some(7)), (1.0, None), (1.0, Some(8))] {
                let (cfg, rec) = preset_record(preset, sample_s, seed);
                let fit = fit_thermal(&rec, strain_range(&cfg), &cfg.wire, None).expect("fits");
                let what = format!("{} every {sample_s} s, noise {seed:?}", preset.name());
                match &fit.transient {
                    Ok(t) => {
                        eprintln!(
                            "{what}: τ {:.4} ± {:.4} s (truth {tau:.4}) from {} holds, R {:.3} Ω, h {:.1}",
                            t.time_constant_s,
                            t.standard_error_s,
                            t.holds,
                            fit.wire.resistance_ohm,
                            fit.wire.convection_w_per_m2_k
                        );
                        assert!(
                            (t.time_constant_s / tau - 1.0).abs() < 0.1,
                            "τ {} (truth {tau}), {what}",
                            t.time_constant_s
                        );
                        // hA and R from it.
                        let g = cfg.wire.thermal().conductance_w_per_k;
                        let got = fit.wire.thermal().conductance_w_per_k;
                        assert!((got / g - 1.0).abs() < 0.1, "hA {got}, {what}");
                        assert!(
                            (fit.wire.resistance_ohm / cfg.wire.resistance_ohm - 1.0).abs() < 0.12,
                            "R {}, {what}",
                            fit.wire.resistance_ohm
                        );
                    }
                    // Only a noisy record sampled every second may fail to
                    // determine it, and then by name.
                    Err(e) => {
                        assert!(sample_s == 1.0 && seed.is_some(), "{e}, {what}");
                        assert!(
                            matches!(e, FitError::NotIdentifiable { parameter, .. } if *parameter == "the time constant"),
                            "{e}"
                        );
                    }
                }
            }
        }
        // The same transients read through the transformation, as the old
        // fit did, come out too slow: latent heat lengthens them.
        let (cfg, rec) = preset_record(RigPreset::Flexinol, 0.1, None);
        let mut holds = summarize(&rec, strain_range(&cfg), None).0;
        for h in &mut holds {
            h.phase_change = 0.0;
        }
        let all = time_constant(&rec, &holds).expect("fits");
        assert!(
            all.time_constant_s > 1.1 * cfg.wire.thermal().time_constant_s(),
            "{all:?}"
        );
    }

    #[test]
    fn a_record_without_transients_cannot_give_the_time_constant() {
        let (cfg, rec) = preset_record(RigPreset::Flexinol, 1.0, None);
        // Only the settled ends of the holds.
        let settled: Vec<RigSample> = rec
            .iter()
            .enumerate()
            .filter(|(i, _)| i % 15 == 0 || i % 15 >= 10)
            .map(|(_, s)| *s)
            .collect();
        let fit = fit_thermal(&settled, strain_range(&cfg), &cfg.wire, None).expect("steady state");
        match &fit.transient {
            Err(FitError::NotIdentifiable { parameter, .. }) => {
                assert_eq!(*parameter, "the time constant")
            }
            other => panic!("{other:?}"),
        }
        // The wire keeps its configured convection, and R = K0 / hA with it.
        assert_eq!(
            fit.wire.convection_w_per_m2_k,
            cfg.wire.convection_w_per_m2_k
        );
        assert!((fit.wire.resistance_ohm / cfg.wire.resistance_ohm - 1.0).abs() < 0.03);
    }

    /// A record as a device takes it: each sample a hold of `sample_s`
    /// that starts after the link's latency (0.3–2 s, during which the
    /// previous voltage stays on) and is stamped at its end.
    fn device_record(p: RigPreset, sample_s: f64, seed: u64) -> (ModelConfig, Vec<RigSample>) {
        let cfg = p.config();
        let h = p.hysteresis(cfg.wire.ambient_c).expect("plane");
        let mut wire = Wire::with_physics(cfg.wire, cfg.physics, h).expect("valid");
        let s = wire.reset_martensite(cfg.wire.ambient_c);
        let mut g = Gauss(seed);
        let mut lcg = seed;
        let mut latency = || {
            lcg = lcg
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            0.3 + 1.7 * ((lcg >> 11) as f64 / (1u64 << 53) as f64)
        };
        let mut out = vec![RigSample {
            time_s: s.time_s,
            voltage_v: 0.0,
            temperature_c: s.temperature_c + 0.5 * g.next(),
            strain: s.strain + 0.00005 * g.next(),
        }];
        let mut on = 0.0;
        for &v in &VOLTS {
            for _ in 0..15 {
                wire.hold(on, latency()).expect("valid");
                let s = wire.hold(v, sample_s).expect("valid");
                on = v;
                out.push(RigSample {
                    time_s: s.time_s,
                    voltage_v: v,
                    temperature_c: s.temperature_c + 0.5 * g.next(),
                    strain: s.strain + 0.00005 * g.next(),
                });
            }
        }
        (cfg, out)
    }

    #[test]
    fn a_device_record_gives_the_time_constant_with_its_sample_period() {
        let (cfg, rec) = device_record(RigPreset::Flexinol, 1.0, 11);
        let tau = cfg.wire.thermal().time_constant_s();
        // Knowing each voltage went on 1 s before the hold's first sample,
        // the whole transient is read.
        let fit = fit_thermal(&rec, strain_range(&cfg), &cfg.wire, Some(1.0)).expect("fits");
        let t = fit.transient.as_ref().expect("τ");
        assert!(
            (t.time_constant_s / tau - 1.0).abs() < 0.1,
            "{t:?}, truth {tau}"
        );
        let r = fit.steady.austenite_resistance_ratio.expect("ratio");
        assert!((r - 0.85).abs() < 0.05, "{r}");
        // Without it, from each hold's first sample on, what is left of a
        // 0.9 s transient 1–3 s later is within the noise: refused by name.
        let fit = fit_thermal(&rec, strain_range(&cfg), &cfg.wire, None).expect("fits");
        match &fit.transient {
            Err(FitError::NotIdentifiable { parameter, .. }) => {
                assert_eq!(*parameter, "the time constant")
            }
            Ok(t) => assert!((t.time_constant_s / tau - 1.0).abs() < 0.1, "{t:?}"),
            Err(e) => panic!("{e}"),
        }
        // Read as if the voltage changed at the previous sample (as the fit
        // did before), the latency counts as heating time: far too slow.
        let mut holds = summarize(&rec, strain_range(&cfg), None).0;
        for h in holds.iter_mut().filter(|h| h.hold.start > 0) {
            h.anchor = h.hold.start - 1;
            h.switch_s = rec[h.anchor].time_s;
        }
        let naive = time_constant(&rec, &holds).expect("fits");
        assert!(naive.time_constant_s > 1.3 * tau, "{naive:?}");
    }

    #[test]
    fn the_latent_heat_comes_from_the_holds_that_transform() {
        let (cfg, rec) = preset_record(RigPreset::Flexinol, 0.1, None);
        let points: Vec<(f64, f64)> = rec.iter().map(|s| (s.temperature_c, s.strain)).collect();
        let voltages: Vec<f64> = rec.iter().map(|s| s.voltage_v).collect();
        let dirs = directions_from_voltages(&voltages);
        let preisach = fit_preisach(&points, &dirs).expect("fits");
        let range = (preisach.params.strain_min, preisach.params.strain_max);
        let thermal = fit_thermal(&rec, range, &cfg.wire, None).expect("fits");
        let mut h = Preisach::<64>::new(preisach.params, rec[0].temperature_c).expect("valid");
        start_state(&mut h, rec[0].temperature_c, dirs[0] == Direction::Heating);
        let fit = fit_latent_heat(&rec, &thermal, &h).expect("searched");
        let truth = cfg.physics.latent_heat_j_per_kg;
        let l = fit
            .latent_heat_j_per_kg
            .unwrap_or_else(|| panic!("{fit:?}"));
        eprintln!(
            "latent heat {l:.0} J/kg (truth {truth}); transient RMS {:.3} → {:.3} °C over {} holds",
            fit.transient_rms_without_c, fit.transient_rms_best_c, fit.holds
        );
        assert!(
            (l / truth - 1.0).abs() < 0.3,
            "latent heat {l} (truth {truth})"
        );
        assert!(fit.transient_rms_best_c < fit.transient_rms_without_c);
        // A wire without latent heat gets none.
        let mut cold = cfg;
        cold.physics.latent_heat_j_per_kg = 0.0;
        let rec = held(
            &cold,
            RigPreset::Flexinol
                .hysteresis(cfg.wire.ambient_c)
                .expect("plane"),
            &VOLTS,
            15.0,
            0.1,
            None,
        );
        let thermal = fit_thermal(&rec, range, &cold.wire, None).expect("fits");
        let fit = fit_latent_heat(&rec, &thermal, &h).expect("searched");
        assert!(
            fit.latent_heat_j_per_kg.is_none_or(|l| l < 0.15 * truth),
            "{fit:?}"
        );
    }

    #[test]
    fn heating_and_cooling_survive_half_a_degree_of_noise() {
        let (_, clean) = preset_record(RigPreset::Flexinol, 1.0, None);
        let (_, rec) = preset_record(RigPreset::Flexinol, 1.0, Some(9));
        let voltages: Vec<f64> = rec.iter().map(|s| s.voltage_v).collect();
        let temps: Vec<f64> = rec.iter().map(|s| s.temperature_c).collect();
        let clean_temps: Vec<f64> = clean.iter().map(|s| s.temperature_c).collect();
        // The truth: each hold moves the way its voltage step says.
        let mut truth = vec![Direction::Heating; rec.len()];
        let mut prev = 0.0;
        let mut at = 1;
        for &v in &VOLTS {
            let d = if v < prev {
                Direction::Cooling
            } else {
                Direction::Heating
            };
            truth[at..at + 15].fill(d);
            at += 15;
            prev = v;
        }
        // The first step is heating, and so the first hold (0 V) counts as one.
        assert_eq!(directions_from_voltages(&voltages), truth);
        // Consecutive noisy readings would get many settled samples wrong,
        // which is what made a noisy record unfit before.
        let wrong = directions_from_temperatures(&temps)
            .iter()
            .zip(&truth)
            .filter(|(a, b)| a != b)
            .count();
        assert!(wrong > rec.len() / 5, "{wrong} of {}", rec.len());
        // The hysteresis fits find both transformations in the noisy record.
        let points: Vec<(f64, f64)> = rec.iter().map(|s| (s.temperature_c, s.strain)).collect();
        let dirs = directions_from_voltages(&voltages);
        let t = fit_tanh(&points, &dirs).expect("tanh fits");
        assert!(t.rms_normalized_error < 0.05, "{t:?}");
        let p = fit_preisach(&points, &dirs).expect("Preisach fits");
        assert!(p.rms_normalized_error < 0.05, "{p:?}");
        assert!(p.params.strain_min >= 0.0);
        let _ = clean_temps;
    }

    #[test]
    fn an_out_of_range_fit_is_refused_by_key() {
        // A record whose wire would be 2.5 times as resistive in austenite:
        // outside the physical range 0.5–2 of the ratio.
        let mut cfg = RigPreset::Flexinol.config();
        cfg.physics.austenite_resistance_ratio = 2.5;
        cfg.physics.latent_heat_j_per_kg = 0.0;
        let h = RigPreset::Flexinol
            .hysteresis(cfg.wire.ambient_c)
            .expect("plane");
        let volts = [0.0, 1.6, 2.2, 2.8, 3.6, 4.4, 1.2, 0.0];
        let rec = held(&cfg, h, &volts, 15.0, 1.0, None);
        match fit_thermal(&rec, strain_range(&cfg), &cfg.wire, None) {
            Err(FitError::OutOfRange(e)) => {
                assert_eq!(e.key, "physics.austenite_resistance_ratio");
                assert!((e.value - 2.5).abs() < 0.1, "{e}");
                let msg = FitError::OutOfRange(e).to_string();
                assert!(
                    msg.contains("physics.austenite_resistance_ratio") && msg.contains("0.5 to 2"),
                    "{msg}"
                );
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn recovers_the_thermal_constants_of_an_ideal_wire() {
        let mut wp = WireParams::default();
        wp.convection_w_per_m2_k *= 0.9;
        wp.resistance_ohm *= 1.05;
        let th = wp.thermal();
        let cfg = ModelConfig {
            wire: wp,
            ..ModelConfig::default()
        };
        let h = Box::new(TanhHysteresis::<16>::new(TanhParams::default(), 21.0));
        let data = held(&cfg, h, &[2.8, 0.0, 1.5, 2.2, 0.5], 10.0, 0.1, None);
        let fit = fit_thermal(&data, (0.0, 0.033), &wp, None).expect("fits");
        let gain = 1.0 / (th.resistance_ohm * th.conductance_w_per_k);
        let tau = fit.transient.as_ref().expect("τ").time_constant_s;
        assert!((tau / th.time_constant_s() - 1.0).abs() < 0.02, "τ {tau}");
        assert!(
            (fit.gain_c_per_v2 / gain - 1.0).abs() < 0.02,
            "gain {}",
            fit.gain_c_per_v2
        );
        assert!((fit.ambient_c - 21.0).abs() < 0.2);
        assert!((fit.wire.resistance_ohm / wp.resistance_ohm - 1.0).abs() < 0.02);
        assert!(fit.residuals.rms_c < 0.05, "{:?}", fit.residuals);
        if let Some(r) = fit.steady.austenite_resistance_ratio {
            assert!((r - 1.0).abs() < 0.01, "{r}");
        }
        // Settled-only data cannot give a time constant.
        // (with the rig's noise: noise-free, the last 0.01 °C of the
        // exponential tail would still give it).
        let mut g = Gauss(3);
        let settled: Vec<_> = data
            .iter()
            .enumerate()
            .filter(|(i, _)| *i == 0 || i % 100 >= 70)
            .map(|(_, s)| RigSample {
                temperature_c: s.temperature_c + 0.5 * g.next(),
                ..*s
            })
            .collect();
        assert!(matches!(
            fit_thermal(&settled, (0.0, 0.033), &wp, None).map(|f| f.transient),
            Ok(Err(FitError::NotIdentifiable { .. }))
        ));
    }
}

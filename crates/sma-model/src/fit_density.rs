//! Identifying a hysteron density ([`DensityParams`]) from a record, by
//! non-negative least squares.
//!
//! # Why it is linear
//!
//! For a given temperature history, every hysteron's state follows from the
//! history's extrema alone, so the phase fraction of a Preisach model is
//! linear in its hysteron masses: `x(t) = Σ_k m_k x_k(t)`, where `x_k(t)` is
//! the phase fraction of cell `k` alone (its hat of unit mass, exactly as
//! [`DensityParams::plane`] builds it, computed by running that one-cell
//! model along the record). With the strain `ε = ε_min + Σ_k μ_k x_k(t)`,
//! `μ_k = (ε_max − ε_min) m_k`, the record gives the problem
//!
//! ```text
//! min ‖ε_min 1 + A μ − ε‖² + ρ Σ_(k,l neighbours) (u_k − u_l)²   over ε_min ≥ 0, μ ≥ 0
//! ```
//!
//! where `A` holds the `x_k(t)` and `u_k` is cell `k`'s mass over its hat's
//! area (its density). Non-negative masses are exactly the monotonicity a
//! Preisach model needs; the small smoothness term (`ρ`) fills cells the
//! record never separates (a major loop alone fixes only the two marginal
//! distributions) with the mean of their neighbours instead of leaving them
//! arbitrary, and costs a record that does visit them almost nothing. The
//! problem is solved by Lawson–Hanson's active-set algorithm on its normal
//! equations (137 unknowns: a few milliseconds), and gives the strain range
//! (`ε_min`, `ε_max = ε_min + Σ μ`) as well as the cells.
//!
//! # Noisy temperatures
//!
//! A Preisach model takes every reversal of the temperature seriously: the
//! ±0.5 °C noise of a thermocouple on a held wire would be read as hundreds
//! of tiny minor loops. [`monotone_temperatures`] first cuts the record into
//! runs in which the true temperature only rises or only falls (between
//! voltage changes a lumped wire approaches its steady state monotonically;
//! holds in the same direction are joined), then replaces the temperatures
//! of each run by their isotonic (pool-adjacent-violators) regression: the
//! closest monotone sequence in least squares. A record without voltages is
//! cut where the temperature turns back by more than a dead band of four
//! noise standard deviations (estimated from the record).

use nalgebra::{DMatrix, DVector};

use crate::density::{DENSITY_CELLS, DENSITY_VALUES, DensityParams};
use crate::fit::FitError;
use crate::hysteresis::Hysteresis;
use crate::preisach::{Preisach, PreisachParams};

/// Strain error above which a point counts as off, fraction (0.05 % strain,
/// the learner's default goal tolerance).
pub const OFF_STRAIN: f64 = 5e-4;

/// Most rows the least-squares problem takes; a longer record is thinned
/// evenly (every point still shapes the history, and all are in the
/// residuals).
pub const MAX_ROWS: usize = 40_000;

/// Settings of [`fit_density`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DensityFitOptions {
    /// The plane `(lo_c, hi_c)`; `None`: from the record (where its strain
    /// transforms between 1 % and 99 % of its range, plus a margin of a
    /// fifth of that span and 2 °C on each side for the tails of the
    /// distributions, within the temperatures it visits).
    pub plane_c: Option<(f64, f64)>,
    /// Weight `ρ` of the smoothness term, relative to the mean squared
    /// strain residual (in units of the strain range).
    pub smoothness: f64,
    /// Dead band of a record without voltages, °C; `None`: four times the
    /// temperature noise estimated from the record.
    pub deadband_c: Option<f64>,
}

impl Default for DensityFitOptions {
    fn default() -> Self {
        Self {
            plane_c: None,
            smoothness: 1e-5,
            deadband_c: None,
        }
    }
}

/// A density fit and how good it is.
#[derive(Debug, Clone, PartialEq)]
pub struct DensityFit {
    /// The `[density]` section (masses summing to 1).
    pub density: DensityParams,
    /// Strain of full martensite, fraction (`[preisach] strain_min`).
    pub strain_min: f64,
    /// Strain of full austenite, fraction (`[preisach] strain_max`).
    pub strain_max: f64,
    /// Largest |model − data|, strain fraction.
    pub max_error: f64,
    /// RMS of |model − data|, strain fraction.
    pub rms_error: f64,
    /// Points more than [`OFF_STRAIN`] off.
    pub points_off: usize,
    /// Points in the record.
    pub points: usize,
    /// Cells with a mass above 1e-9 of the total.
    pub cells_used: usize,
    /// The temperatures the model ran on ([`monotone_temperatures`] of
    /// the record).
    pub temperatures_c: Vec<f64>,
}

/// Strain of the density model along `temperatures`, starting fully
/// martensitic if the record starts by heating, else fully austenitic (as
/// [`simulate_tanh`](crate::fit::simulate_tanh)).
pub fn simulate_density(
    preisach: &PreisachParams,
    density: &DensityParams,
    temperatures: &[f64],
) -> Result<Vec<f64>, crate::ParamError> {
    let Some(&first) = temperatures.first() else {
        return Ok(Vec::new());
    };
    let mut m = Box::new(Preisach::<{ crate::PREISACH_MEMORY }>::from_density(
        *preisach, density, first,
    )?);
    start(&mut *m, temperatures);
    Ok(temperatures.iter().map(|&t| m.update(t)).collect())
}

fn start(m: &mut dyn Hysteresis, temperatures: &[f64]) {
    let heating_first = temperatures
        .windows(2)
        .find(|w| w[1] != w[0])
        .is_none_or(|w| w[1] > w[0]);
    if heating_first {
        m.reset_martensite(temperatures[0]);
    } else {
        m.reset_austenite(temperatures[0]);
    }
}

/// The standard deviation of the temperature noise of a record, °C: 0 for
/// a record whose temperature turns back at fewer than one sample in ten
/// (a clean one: only its true reversals do), else from the median
/// absolute second difference (robust to the record's reversals and to
/// most of its curvature).
pub fn temperature_noise_c(temps: &[f64]) -> f64 {
    let turns = temps
        .windows(3)
        .filter(|w| (w[1] - w[0]) * (w[2] - w[1]) < 0.0)
        .count();
    if turns * 10 < temps.len() {
        return 0.0;
    }
    let mut d: Vec<f64> = temps
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
        .filter(|v| v.is_finite())
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    let mid = d.len() / 2;
    let (_, m, _) = d.select_nth_unstable_by(mid, f64::total_cmp);
    // |N(0, 6σ²)| has median 0.6745 √6 σ.
    *m / (0.6745 * 6f64.sqrt())
}

/// Isotonic regression in place: the closest non-decreasing sequence in
/// least squares (pool adjacent violators).
fn isotonic(values: &mut [f64]) {
    // Blocks of (sum, count).
    let mut blocks: Vec<(f64, usize)> = Vec::with_capacity(values.len());
    for &v in values.iter() {
        blocks.push((v, 1));
        while blocks.len() > 1 {
            let (s1, n1) = blocks[blocks.len() - 1];
            let (s0, n0) = blocks[blocks.len() - 2];
            if s0 / n0 as f64 > s1 / n1 as f64 {
                blocks.pop();
                let last = blocks.len() - 1;
                blocks[last] = (s0 + s1, n0 + n1);
            } else {
                break;
            }
        }
    }
    let mut i = 0;
    for (s, n) in blocks {
        let mean = s / n as f64;
        values[i..i + n].iter_mut().for_each(|v| *v = mean);
        i += n;
    }
}

/// Median of the last (up to) three values.
fn settled(values: &[f64]) -> f64 {
    let mut tail: Vec<f64> = values[values.len().saturating_sub(3)..].to_vec();
    tail.sort_unstable_by(f64::total_cmp);
    tail[tail.len() / 2]
}

/// The record's temperatures made monotone between reversals, so that
/// sensor noise creates no reversal (module docs). `voltages`, if given
/// (one per temperature, the voltage held up to that sample), cut the runs;
/// else a dead band of `deadband_c` (`None`: four times
/// [`temperature_noise_c`]) does.
pub fn monotone_temperatures(
    temps: &[f64],
    voltages: Option<&[f64]>,
    deadband_c: Option<f64>,
) -> Vec<f64> {
    let n = temps.len();
    if n < 3 {
        return temps.to_vec();
    }
    let band = deadband_c
        .unwrap_or_else(|| 4.0 * temperature_noise_c(temps))
        .max(0.0);
    // Run boundaries: (start index, rising).
    let mut runs: Vec<(usize, bool)> = Vec::new();
    match voltages.filter(|v| v.len() == n && v.iter().all(|x| x.is_finite())) {
        Some(volts) => {
            // Holds: maximal stretches of one voltage.
            let mut holds: Vec<(usize, usize)> = Vec::new();
            let mut s = 0;
            for i in 1..=n {
                if i == n || volts[i] != volts[s] {
                    holds.push((s, i));
                    s = i;
                }
            }
            let mut before = temps[0];
            for (s, e) in holds {
                let end = settled(&temps[s..e]);
                let change = end - before;
                let rising = match runs.last() {
                    _ if change > band => Some(true),
                    _ if change < -band => Some(false),
                    // A hold that does not move the wire joins the run
                    // before it.
                    Some(_) => None,
                    None => Some(change >= 0.0),
                };
                if let Some(r) = rising {
                    if runs.last().is_none_or(|&(_, last)| last != r) {
                        runs.push((s, r));
                    }
                }
                before = end;
            }
        }
        None => {
            // A reversal is found where the temperature has turned back by
            // more than the dead band (four noise deviations) from its
            // extreme, and the new run starts there, not at the (noisy)
            // extreme itself: a plateau stays whole in one run, and its
            // pooled mean, not its largest sample, becomes the reversal. In
            // a clean record (no dead band) that is the sample after the
            // extreme.
            let mut dir: Option<bool> = None;
            let mut ext = temps[0];
            for (i, &t) in temps.iter().enumerate() {
                match dir {
                    None => {
                        if (t - temps[0]).abs() > band {
                            dir = Some(t > temps[0]);
                            runs.push((0, t > temps[0]));
                            ext = t;
                        }
                    }
                    Some(up) => {
                        if (up && t >= ext) || (!up && t <= ext) {
                            ext = t;
                        } else if (t - ext).abs() > band {
                            dir = Some(!up);
                            runs.push((i, !up));
                            ext = t;
                        }
                    }
                }
            }
        }
    }
    if runs.is_empty() {
        runs.push((0, true));
    }
    runs[0].0 = 0;
    let mut out = temps.to_vec();
    for (r, &(s, up)) in runs.iter().enumerate() {
        let e = runs.get(r + 1).map_or(n, |next| next.0);
        let run = &mut out[s..e];
        if up {
            isotonic(run);
        } else {
            run.iter_mut().for_each(|v| *v = -*v);
            isotonic(run);
            run.iter_mut().for_each(|v| *v = -*v);
        }
    }
    out
}

/// The plane from the record: where its strain transforms, with a margin.
fn auto_plane(temps: &[f64], strains: &[f64]) -> Option<(f64, f64)> {
    let lo_s = strains.iter().copied().fold(f64::INFINITY, f64::min);
    let hi_s = strains.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let range = hi_s - lo_s;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (&t, &s) in temps.iter().zip(strains) {
        let x = (s - lo_s) / range;
        if x > 0.01 {
            lo = lo.min(t);
        }
        if x < 0.99 {
            hi = hi.max(t);
        }
    }
    let t_min = temps.iter().copied().fold(f64::INFINITY, f64::min);
    let t_max = temps.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if hi.is_nan() || lo.is_nan() || hi <= lo {
        return None;
    }
    let margin = 0.2 * (hi - lo) + 2.0;
    let (lo, hi) = ((lo - margin).max(t_min), (hi + margin).min(t_max));
    (hi >= lo + DensityParams::MIN_SPAN_C).then_some((lo, hi))
}

/// Non-negative least squares on the normal equations: minimises
/// `½ yᵀ G y − hᵀ y` over `y ≥ 0` (Lawson and Hanson, 1974, ch. 23, with
/// the Gram matrix in place of the design matrix). `G` must be positive
/// definite.
pub fn nnls_gram(g: &DMatrix<f64>, h: &DVector<f64>) -> Result<DVector<f64>, FitError> {
    let n = h.len();
    let mut x = DVector::<f64>::zeros(n);
    let mut passive = vec![false; n];
    let scale = h.amax().max(g.amax()).max(f64::MIN_POSITIVE);
    let tol = 1e-12 * scale;
    let solve = |passive: &[bool]| -> Result<DVector<f64>, FitError> {
        let idx: Vec<usize> = (0..n).filter(|&i| passive[i]).collect();
        let gp = DMatrix::from_fn(idx.len(), idx.len(), |r, c| g[(idx[r], idx[c])]);
        let hp = DVector::from_fn(idx.len(), |r, _| h[idx[r]]);
        let z = match gp.clone().cholesky() {
            Some(ch) => ch.solve(&hp),
            None => gp.lu().solve(&hp).ok_or_else(|| {
                FitError::NoConvergence("a singular subproblem in the NNLS".into())
            })?,
        };
        let mut s = DVector::zeros(n);
        for (r, &i) in idx.iter().enumerate() {
            s[i] = z[r];
        }
        Ok(s)
    };
    for _ in 0..(3 * n).max(30) {
        let w = h - g * &x;
        let Some((j, wj)) = (0..n)
            .filter(|&i| !passive[i])
            .map(|i| (i, w[i]))
            .max_by(|a, b| a.1.total_cmp(&b.1))
        else {
            return Ok(x);
        };
        if wj <= tol {
            return Ok(x);
        }
        passive[j] = true;
        let mut inner = 0;
        loop {
            inner += 1;
            if inner > 3 * n {
                return Err(FitError::NoConvergence(
                    "the NNLS active set did not settle".into(),
                ));
            }
            let s = solve(&passive)?;
            if (0..n).filter(|&i| passive[i]).all(|i| s[i] > 0.0) {
                x = s;
                break;
            }
            let mut alpha = f64::INFINITY;
            for i in (0..n).filter(|&i| passive[i] && s[i] <= 0.0) {
                alpha = alpha.min(x[i] / (x[i] - s[i]));
            }
            x += (&s - &x) * alpha;
            let floor = 1e-14 * x.amax();
            for i in 0..n {
                if passive[i] && x[i] <= floor {
                    passive[i] = false;
                    x[i] = 0.0;
                }
            }
            if !passive.iter().any(|&p| p) {
                break;
            }
        }
    }
    Err(FitError::NoConvergence(
        "the NNLS took too many iterations".into(),
    ))
}

/// Fits a hysteron density to a record of `(temperature_c, strain)` points
/// (strain a fraction) in the order they were measured; `voltages` (one per
/// point) help [`monotone_temperatures`] cut the runs. Refuses a record that
/// does not heat and cool through the middle of its transformation.
pub fn fit_density(
    data: &[(f64, f64)],
    voltages: Option<&[f64]>,
    options: &DensityFitOptions,
) -> Result<DensityFit, FitError> {
    let n = data.len();
    if n < 20 {
        return Err(FitError::TooFewPoints(n));
    }
    let raw: Vec<f64> = data.iter().map(|p| p.0).collect();
    let strains: Vec<f64> = data.iter().map(|p| p.1).collect();
    let temps = monotone_temperatures(&raw, voltages, options.deadband_c);
    let lo_s = strains.iter().copied().fold(f64::INFINITY, f64::min);
    let hi_s = strains.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let range = hi_s - lo_s;
    if range.is_nan() || range <= 1e-5 {
        return Err(FitError::NotIdentifiable {
            parameter: "density.cells",
            reason: "the strain never changes",
        });
    }
    // Heating and cooling through the middle of the transformation.
    let (mut heat, mut cool) = ([false; 2], [false; 2]);
    for i in 1..n {
        let x = (strains[i] - lo_s) / range;
        let slot = if x < 0.25 {
            Some(0)
        } else if x > 0.75 {
            Some(1)
        } else {
            None
        };
        if let Some(s) = slot {
            if temps[i] > temps[i - 1] {
                heat[s] = true;
            } else if temps[i] < temps[i - 1] {
                cool[s] = true;
            }
        }
    }
    if !(heat[0] && heat[1]) {
        return Err(FitError::NotIdentifiable {
            parameter: "density.cells",
            reason: "no heating through the transformation in the data",
        });
    }
    if !(cool[0] && cool[1]) {
        return Err(FitError::NotIdentifiable {
            parameter: "density.cells",
            reason: "no cooling through the transformation in the data",
        });
    }
    let (lo_c, hi_c) = match options.plane_c {
        Some(p) => p,
        None => auto_plane(&temps, &strains).ok_or(FitError::NotIdentifiable {
            parameter: "density.lo_c and density.hi_c",
            reason: "the transformation spans less than 2 °C",
        })?,
    };
    let base = DensityParams {
        lo_c,
        hi_c,
        ..DensityParams::UNSET
    };
    base.validate()
        .map_err(|e| FitError::NoConvergence(format!("an invalid plane: {e}")))?;
    let unit_strain = PreisachParams {
        strain_min: 0.0,
        strain_max: 1.0,
        ..PreisachParams::TABLE_2
    };
    // Rows used, evenly thinned above MAX_ROWS.
    let stride = n.div_ceil(MAX_ROWS);
    let rows: Vec<usize> = (0..n).step_by(stride).collect();
    let m = rows.len();
    let z = base.hat_masses();
    let z_ref = z.iter().copied().fold(0.0, f64::max);
    let unknowns = 1 + DENSITY_VALUES;
    // Design matrix in units of the strain range: column 0 is ε_min, column
    // 1 + k cell k's fraction times its hat's relative area (so that the
    // unknown is the cell's density u_k).
    let mut a = DMatrix::<f64>::zeros(m, unknowns);
    a.column_mut(0).fill(1.0);
    for k in 0..DENSITY_VALUES {
        let x = simulate_density(&unit_strain, &base.unit(k), &temps)
            .map_err(|e| FitError::NoConvergence(format!("cell {k}: {e}")))?;
        let area = z[k] / z_ref;
        for (r, &i) in rows.iter().enumerate() {
            a[(r, 1 + k)] = x[i] * area;
        }
    }
    let b = DVector::from_fn(m, |r, _| strains[rows[r]] / range);
    // Normal equations: data term over the rows, smoothness over the
    // neighbour pairs, a whisper of ridge for a definite matrix.
    let mut g = a.tr_mul(&a) / m as f64;
    let h = a.tr_mul(&b) / m as f64;
    let mut pairs = Vec::new();
    for i in 0..DENSITY_CELLS {
        for j in 0..=i {
            let k = DensityParams::index(i, j);
            if i + 1 < DENSITY_CELLS {
                pairs.push((k, DensityParams::index(i + 1, j)));
            }
            if j < i {
                pairs.push((k, DensityParams::index(i, j + 1)));
            }
        }
    }
    let rho = options.smoothness;
    for &(k, l) in &pairs {
        let (k, l) = (1 + k, 1 + l);
        g[(k, k)] += rho;
        g[(l, l)] += rho;
        g[(k, l)] -= rho;
        g[(l, k)] -= rho;
    }
    let ridge = 1e-10 * g.diagonal().amax();
    for i in 0..unknowns {
        g[(i, i)] += ridge;
    }
    let y = nnls_gram(&g, &h)?;
    let strain_min = y[0] * range;
    let mut cells = [0.0; DENSITY_VALUES];
    for k in 0..DENSITY_VALUES {
        cells[k] = y[1 + k] * z[k] / z_ref * range;
    }
    let span: f64 = cells.iter().sum();
    if span.is_nan() || span <= 1e-6 {
        return Err(FitError::NotIdentifiable {
            parameter: "density.cells",
            reason: "no hysteron switches in the data",
        });
    }
    cells.iter_mut().for_each(|c| *c /= span);
    let density = DensityParams { cells, ..base };
    let preisach = PreisachParams {
        strain_min,
        strain_max: strain_min + span,
        ..PreisachParams::TABLE_2
    };
    let model = simulate_density(&preisach, &density, &temps)
        .map_err(|e| FitError::NoConvergence(format!("ended at an invalid density: {e}")))?;
    let errs: Vec<f64> = model
        .iter()
        .zip(&strains)
        .map(|(m, s)| (m - s).abs())
        .collect();
    Ok(DensityFit {
        density,
        strain_min,
        strain_max: strain_min + span,
        max_error: errs.iter().copied().fold(0.0, f64::max),
        rms_error: (errs.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt(),
        points_off: errs.iter().filter(|&&e| e > OFF_STRAIN).count(),
        points: n,
        cells_used: cells.iter().filter(|&&c| c > 1e-9).count(),
        temperatures_c: temps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RigPreset;
    use crate::fit::{fit_tanh, simulate_tanh};

    /// A FORC-like history of holds: saturate cold, heat to a level of
    /// `up`, cool in 4 °C steps; then saturate hot, cool to a level of
    /// `down`, heat in steps. Each hold has `samples` samples one time
    /// constant apart (as `sma sim --hold 15 --sample 1` on a wire with
    /// τ ≈ 1 s). Returns the temperatures and, for each, the target of its
    /// hold (standing in for the voltage held).
    fn forc_holds(
        cold: f64,
        hot: f64,
        up: &[f64],
        down: &[f64],
        samples: usize,
    ) -> (Vec<f64>, Vec<f64>) {
        let mut path = vec![cold];
        let mut holds = vec![cold];
        let mut go = |path: &mut Vec<f64>, to: f64| {
            let from = *path.last().expect("started");
            for s in 1..=samples {
                let f = 1.0 - (-(s as f64)).exp();
                path.push(from + (to - from) * f);
                holds.push(to);
            }
        };
        for &l in up {
            go(&mut path, l);
            let mut t = l;
            while t > cold {
                t = (t - 4.0).max(cold);
                go(&mut path, t);
            }
        }
        go(&mut path, hot);
        for &l in down.iter().rev() {
            go(&mut path, l);
            let mut t = l;
            while t < hot {
                t = (t + 4.0).min(hot);
                go(&mut path, t);
            }
        }
        (path, holds)
    }

    fn forc_temperatures(
        cold: f64,
        hot: f64,
        up: &[f64],
        down: &[f64],
        samples: usize,
    ) -> Vec<f64> {
        forc_holds(cold, hot, up, down, samples).0
    }

    fn gauss(state: &mut u64) -> f64 {
        let mut u = || {
            *state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((*state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (core::f64::consts::TAU * b).cos()
    }

    fn record(h: &mut dyn Hysteresis, temps: &[f64]) -> Vec<(f64, f64)> {
        start(h, temps);
        temps.iter().map(|&t| (t, h.update(t))).collect()
    }

    fn rms(a: &[f64], b: &[f64]) -> f64 {
        (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
    }

    #[test]
    fn nnls_solves_a_small_problem_with_an_active_bound() {
        // min ‖A y − b‖², y ≥ 0, whose unconstrained optimum has y1 < 0.
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        let b = DVector::from_vec(vec![1.0, -1.0, 0.5]);
        let y = nnls_gram(&a.tr_mul(&a), &a.tr_mul(&b)).expect("solves");
        assert!(y[1] == 0.0, "{y}");
        assert!((y[0] - 0.75).abs() < 1e-12, "{y}");
    }

    #[test]
    fn recovers_a_known_coarse_density() {
        // Truth: a density on the fit's own grid (plane given), two lumps.
        let mut truth = DensityParams {
            lo_c: 28.0,
            hi_c: 92.0,
            ..DensityParams::UNSET
        };
        for k in 0..DENSITY_VALUES {
            let (i, j) = DensityParams::cell(k);
            let (a, b) = (truth.centre_c(i), truth.centre_c(j));
            let lump = |ca: f64, cb: f64, s: f64| {
                (-((a - ca).powi(2) + (b - cb).powi(2)) / (2.0 * s * s)).exp()
            };
            truth.cells[k] = lump(64.0, 44.0, 6.0) + 0.5 * lump(76.0, 60.0, 4.0);
        }
        let total: f64 = truth.cells.iter().sum();
        truth.cells.iter_mut().for_each(|c| *c /= total);
        let preisach = PreisachParams {
            strain_min: 0.001,
            strain_max: 0.034,
            ..PreisachParams::TABLE_2
        };
        let levels: Vec<f64> = (0..14).map(|i| 34.0 + 4.0 * i as f64).collect();
        let temps = forc_temperatures(21.0, 100.0, &levels, &levels, 3);
        let strains = simulate_density(&preisach, &truth, &temps).expect("valid");
        let data: Vec<(f64, f64)> = temps.iter().copied().zip(strains).collect();
        let fit = fit_density(
            &data,
            None,
            &DensityFitOptions {
                plane_c: Some((truth.lo_c, truth.hi_c)),
                ..Default::default()
            },
        )
        .expect("fits");
        let l1: f64 = fit
            .density
            .cells
            .iter()
            .zip(&truth.cells)
            .map(|(a, b)| (a - b).abs())
            .sum();
        assert!(l1 < 0.01, "L1 error of the masses {l1}");
        assert!((fit.strain_min - 0.001).abs() < 2e-5, "{}", fit.strain_min);
        assert!((fit.strain_max - 0.034).abs() < 2e-5, "{}", fit.strain_max);
        assert!(fit.rms_error < 2e-5, "RMS {}", fit.rms_error);
        // And it predicts a history it was not fitted on.
        let other: [f64; 10] = [21.0, 71.0, 49.0, 83.0, 57.0, 66.0, 38.0, 100.0, 60.0, 21.0];
        let mut sweep = vec![other[0]];
        for w in other.windows(2) {
            let k = ((w[1] - w[0]).abs() / 0.5).ceil() as usize;
            sweep.extend((1..=k).map(|s| w[0] + (w[1] - w[0]) * s as f64 / k as f64));
        }
        let want = simulate_density(&preisach, &truth, &sweep).expect("valid");
        let p = PreisachParams {
            strain_min: fit.strain_min,
            strain_max: fit.strain_max,
            ..preisach
        };
        let got = simulate_density(&p, &fit.density, &sweep).expect("valid");
        assert!(
            rms(&got, &want) < 1e-4,
            "prediction RMS {}",
            rms(&got, &want)
        );
    }

    #[test]
    fn fits_the_flexinol_wire_far_better_than_tanh() {
        // Heating levels over α (47–79 °C), cooling levels over β (30–56 °C).
        let up: Vec<f64> = (0..9).map(|i| 47.0 + 4.0 * i as f64).collect();
        let down: Vec<f64> = (0..7).map(|i| 30.0 + 4.0 * i as f64).collect();
        let (temps, holds) = forc_holds(21.0, 100.0, &up, &down, 15);
        let mut wire = RigPreset::Flexinol.hysteresis(21.0).expect("preset");
        let clean = record(&mut *wire, &temps);
        let mut state = 2024;
        let noisy: Vec<(f64, f64)> = clean
            .iter()
            .map(|&(t, s)| (t + 0.5 * gauss(&mut state), s + 5e-5 * gauss(&mut state)))
            .collect();
        // The noisy record with its holds (a rig's record has voltages) and
        // without (cut by the dead band).
        let cases = [
            ("clean", &clean, None, 1e-4, 0.1),
            ("noisy, holds", &noisy, Some(&holds[..]), 3e-4, 0.5),
            ("noisy, dead band", &noisy, None, 3e-4, 0.5),
        ];
        for (name, data, volts, bound, ratio) in cases {
            let fit = fit_density(data, volts, &DensityFitOptions::default()).expect("fits");
            // The tanh fit on the same (filtered) temperatures.
            let filtered: Vec<(f64, f64)> = fit
                .temperatures_c
                .iter()
                .copied()
                .zip(data.iter().map(|p| p.1))
                .collect();
            let temps: Vec<f64> = filtered.iter().map(|p| p.0).collect();
            let dirs = crate::fit::directions_from_temperatures(&temps);
            let tanh = fit_tanh(&filtered, &dirs).expect("tanh fits");
            let model = simulate_tanh(&tanh.params, &fit.temperatures_c, true);
            let strains: Vec<f64> = data.iter().map(|p| p.1).collect();
            let tanh_rms = rms(&model, &strains);
            let off = model
                .iter()
                .zip(&strains)
                .filter(|(m, s)| (*m - *s).abs() > OFF_STRAIN)
                .count();
            eprintln!(
                "{name}: density RMS {:.4} % max {:.4} % off {} of {}; tanh RMS {:.4} % off {}; plane {:.1}–{:.1} °C",
                fit.rms_error * 100.0,
                fit.max_error * 100.0,
                fit.points_off,
                fit.points,
                tanh_rms * 100.0,
                off,
                fit.density.lo_c,
                fit.density.hi_c,
            );
            assert!(
                fit.rms_error < bound,
                "{name}: density RMS {}",
                fit.rms_error
            );
            assert!(
                fit.points_off * 4 < off,
                "{name}: {} points off",
                fit.points_off
            );
            assert!(
                fit.rms_error < ratio * tanh_rms,
                "{name}: density RMS {} vs tanh {tanh_rms}",
                fit.rms_error
            );
        }
    }

    #[test]
    fn noise_makes_no_reversals_and_a_record_without_cooling_is_refused() {
        let levels = [60.0, 70.0];
        let temps = forc_temperatures(21.0, 100.0, &levels, &levels, 8);
        let mut state = 7;
        let noisy: Vec<f64> = temps.iter().map(|t| t + 0.5 * gauss(&mut state)).collect();
        let sigma = temperature_noise_c(&noisy);
        assert!((sigma - 0.5).abs() < 0.2, "noise estimate {sigma}");
        let filtered = monotone_temperatures(&noisy, None, None);
        let reversals = |t: &[f64]| {
            let d: Vec<f64> = t
                .windows(2)
                .map(|w| w[1] - w[0])
                .filter(|d| *d != 0.0)
                .collect();
            d.windows(2)
                .filter(|w| w[0].signum() != w[1].signum())
                .count()
        };
        assert_eq!(reversals(&filtered), reversals(&temps));
        assert!(rms(&filtered, &temps) < 0.45, "{}", rms(&filtered, &temps));
        // Heating only: refused.
        let up: Vec<f64> = (0..200).map(|i| 21.0 + 0.4 * i as f64).collect();
        let mut wire = RigPreset::Flexinol.hysteresis(21.0).expect("preset");
        let data = record(&mut *wire, &up);
        assert!(matches!(
            fit_density(&data, None, &DensityFitOptions::default()),
            Err(FitError::NotIdentifiable { .. })
        ));
    }
}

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

mod nnls;
mod runs;
#[cfg(test)]
mod tests;

pub use nnls::nnls_gram;
pub use runs::{monotone_temperatures, temperature_noise_c};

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

//! The time constant of the heat balance, from the transients of holds
//! that do not change phase.

use super::samples::{HoldSummary, RigSample, STABLE_PHASE_CHANGE};
use super::{FitError, TemperatureResiduals};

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
pub(super) fn golden(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, iterations: usize) -> f64 {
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

pub(super) fn time_constant(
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

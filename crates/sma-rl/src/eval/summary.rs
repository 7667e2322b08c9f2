//! The report of a set of cases.

use super::{CaseResult, Report};

/// The summary of a set of case results.
pub fn summarise(controller: &str, tolerance: f64, cases: Vec<CaseResult>) -> Report {
    let n = cases.len().max(1) as f64;
    let ok: Vec<&CaseResult> = cases.iter().filter(|c| c.success).collect();
    let mut settles: Vec<f64> = ok
        .iter()
        .filter_map(|c| c.settle_s)
        .filter(|s| s.is_finite())
        .collect();
    settles.sort_by(f64::total_cmp);
    let mean = |xs: &[f64]| (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64);
    let with_limit: Vec<(f64, f64)> = ok
        .iter()
        .filter_map(|c| Some((c.settle_s?, c.limit_s?)))
        .filter(|(s, l)| s.is_finite() && l.is_finite() && *l > 0.0)
        .collect();
    let mut ratios: Vec<f64> = with_limit.iter().map(|(s, l)| s / l).collect();
    ratios.sort_by(f64::total_cmp);
    let limits: Vec<f64> = cases.iter().filter_map(|c| c.limit_s).collect();
    Report {
        controller: controller.into(),
        tolerance_pct: tolerance * 100.0,
        success_rate: ok.len() as f64 / n,
        measured_success_rate: cases.iter().any(|c| c.measured_success.is_some()).then(|| {
            cases
                .iter()
                .filter(|c| c.measured_success == Some(true))
                .count() as f64
                / n
        }),
        mean_settle_s: mean(&settles),
        p95_settle_s: percentile(&settles, 0.95),
        max_settle_s: settles.last().copied(),
        mean_settle_ratio: (!with_limit.is_empty()).then(|| {
            with_limit.iter().map(|p| p.0).sum::<f64>()
                / with_limit.iter().map(|p| p.1).sum::<f64>()
        }),
        median_settle_ratio: percentile(&ratios, 0.5),
        mean_limit_s: mean(&limits),
        mean_duration_s: cases.iter().map(|c| c.duration_s).sum::<f64>() / n,
        max_peak_temperature_c: cases
            .iter()
            .map(|c| c.peak_temperature_c)
            .filter(|t| t.is_finite())
            .fold(f64::NEG_INFINITY, f64::max),
        mean_actions: cases.iter().map(|c| f64::from(c.actions)).sum::<f64>() / n,
        max_actions: cases.iter().map(|c| c.actions).max().unwrap_or(0),
        mean_energy_j: cases.iter().map(|c| c.energy_j).sum::<f64>() / n,
        failed_cases: cases.iter().filter(|c| c.error.is_some()).count(),
        cases,
    }
}

pub use sma_policy::settle::percentile;

//! Controllers and their evaluation: the same cases, the same report, for
//! the learned policy and for the baselines.

mod controller;
mod run;
mod summary;
#[cfg(test)]
mod tests;
mod track;

pub use controller::{Actuation, Controller, PolicyController, twin_of};
pub use run::{evaluate, evaluate_chained, evaluate_until, run_case};
pub use summary::{percentile, summarise};

use crate::plant::{Branch, Observation};
use crate::rng::Rng;

/// One evaluation case: reach `initial` through `branch`, then drive to `goal`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Case {
    /// Goal strain, fraction.
    pub goal: f64,
    /// Initial strain, fraction.
    pub initial: f64,
    /// History of the initial state.
    pub branch: Branch,
}

/// The outcome of one case (the keys of `sma test --json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CaseResult {
    /// Goal, percent strain.
    pub goal_pct: f64,
    /// Initial strain, percent.
    pub initial_pct: f64,
    /// `"heating"` or `"cooling"`.
    pub initial_branch: Branch,
    /// Measured strain at the end, percent (NaN, `null` in JSON, for a case
    /// the plant failed during).
    pub final_pct: f64,
    /// `final − goal`, percent strain (NaN, `null` in JSON, for a failed case).
    pub error_pct: f64,
    /// True strain error at the end where the plant knows it (simulation), percent.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub true_error_pct: Option<f64>,
    /// Where the controller's strain is an estimate (`--sensor
    /// resistance…`) and a position sensor measured beside it: the strain
    /// it measured at the end, percent (the final and error figures above
    /// are then the estimate's).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub measured_final_pct: Option<f64>,
    /// `measured_final − goal`, percent strain.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub measured_error_pct: Option<f64>,
    /// Whether the measured strain ended within tolerance.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub measured_success: Option<bool>,
    /// Settling time, s: device time from the start of the case until the
    /// measured strain entered the tolerance band for the last time (it
    /// stayed in it to the end of the case); 0 for a case that started in
    /// it; `null` for a case that did not end in it.
    pub settle_s: Option<f64>,
    /// The least time to the band from the case's start on this wire, s
    /// (the time-optimal bang-bang with perfect knowledge,
    /// [`Plant::least_time_s`](crate::plant::Plant::least_time_s)), where the plant knows its wire; `null`
    /// otherwise.
    #[serde(default)]
    pub limit_s: Option<f64>,
    /// Device time the case took, s: until the controller's last action
    /// ended (a controller only knows it arrived when it measured so).
    #[serde(default)]
    pub duration_s: f64,
    /// Device time at the case's start and end, s (the plant's clock: a
    /// device's own, the simulated wire's): the start as for `settle_s`
    /// (its first action's start on the device's clock), the end the
    /// measurement the case ended on. A rig's own record of its wire
    /// matches the case by these; `null` for a case the plant failed
    /// during.
    #[serde(default)]
    pub started_s: Option<f64>,
    /// See [`started_s`](Self::started_s).
    #[serde(default)]
    pub ended_s: Option<f64>,
    /// Highest measured temperature during the case, °C.
    #[serde(default)]
    pub peak_temperature_c: f64,
    /// Actions taken.
    pub actions: u32,
    /// Whether the measured strain ended within tolerance.
    pub success: bool,
    /// Electrical energy, J: `Σ V·I × hold` with the current measured at
    /// each hold's end where the plant measures it, else `∫V²/R dt` with the
    /// plant's resistance.
    pub energy_j: f64,
    /// Every action: the voltage held and the measured strain after it, %.
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub trace: Vec<TraceStep>,
    /// Why the case could not be run to its end (the plant's error), if it
    /// failed that way; such a case counts as unsuccessful.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub error: Option<String>,
}

/// One action of a case.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TraceStep {
    /// Voltage held, V.
    pub voltage_v: f64,
    /// Forcing before the hold (a fast move): its voltage, V, and
    /// duration, s; 0 s for a plain hold.
    #[serde(default)]
    pub drive_v: f64,
    /// Forcing time, s.
    #[serde(default)]
    pub drive_s: f64,
    /// The action's whole duration, s.
    #[serde(default)]
    pub duration_s: f64,
    /// Measured strain after the hold, %.
    pub strain_pct: f64,
    /// Measured temperature after the hold, °C.
    pub temperature_c: f64,
}

/// A whole evaluation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Report {
    /// Controller name.
    pub controller: String,
    /// Tolerance, percent strain.
    pub tolerance_pct: f64,
    /// Fraction of cases that succeeded (by the controller's strain: the
    /// estimate's, with `--sensor resistance…`).
    pub success_rate: f64,
    /// With an estimated strain and a position sensor beside it: the
    /// fraction of cases the position sensor measured within tolerance.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub measured_success_rate: Option<f64>,
    /// Mean actions per case.
    pub mean_actions: f64,
    /// Most actions in any case.
    pub max_actions: u32,
    /// Mean settling time over the cases that ended within tolerance, s
    /// (see [`CaseResult::settle_s`]); `null` if none did.
    pub mean_settle_s: Option<f64>,
    /// 95th percentile of the settling times (nearest rank), s.
    pub p95_settle_s: Option<f64>,
    /// Longest settling time, s.
    pub max_settle_s: Option<f64>,
    /// The policy's settling time over the least time
    /// ([`CaseResult::limit_s`]): the sum of the settling times over the
    /// sum of the limits, over the successful cases whose limit is known
    /// and non-zero; `null` where the plant knows no limit.
    pub mean_settle_ratio: Option<f64>,
    /// The median of the cases' own ratios `settle_s / limit_s` (same
    /// cases).
    pub median_settle_ratio: Option<f64>,
    /// Mean least time over the cases whose limit is known, s.
    pub mean_limit_s: Option<f64>,
    /// Mean device time a case took, s ([`CaseResult::duration_s`]).
    pub mean_duration_s: f64,
    /// Highest temperature measured in any case, °C.
    pub max_peak_temperature_c: f64,
    /// Mean energy per case, J.
    pub mean_energy_j: f64,
    /// Cases the plant failed during (see [`CaseResult::error`]).
    #[serde(default)]
    pub failed_cases: usize,
    /// Every case.
    pub cases: Vec<CaseResult>,
}

/// Every combination of goals, initial strains and branches.
pub fn grid_cases(goals: &[f64], initials: &[f64], branches: &[Branch]) -> Vec<Case> {
    let mut out = Vec::new();
    for &goal in goals {
        for &initial in initials {
            for &branch in branches {
                out.push(Case {
                    goal,
                    initial,
                    branch,
                });
            }
        }
    }
    out
}

/// `n` cases with goals and initial strains uniform in `range` (fractions),
/// on branches drawn from `branches`.
pub fn random_cases(n: usize, range: (f64, f64), branches: &[Branch], seed: u64) -> Vec<Case> {
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|_| Case {
            goal: rng.range(range.0, range.1),
            initial: rng.range(range.0, range.1),
            branch: branches[rng.below(branches.len())],
        })
        .collect()
}

/// Follows an evaluation as it runs, and may stop it.
pub trait CaseObserver {
    /// A case starts, at its initial state (`index` from 0).
    fn start(&mut self, _index: usize, _case: &Case, _observation: &Observation) {}
    /// A measurement along an action's move (as often as the plant
    /// measures; the action's end is passed again to
    /// [`action`](Self::action)).
    fn sample(&mut self, _index: usize, _observation: &Observation) {}
    /// An action of the case (`step` from 1).
    fn action(&mut self, _index: usize, _step: u32, _voltage_v: f64, _observation: &Observation) {}
    /// A case ended; return `false` to stop the evaluation.
    fn end(&mut self, _index: usize, _result: &CaseResult) -> bool {
        true
    }
    /// The plant failed during a case. Return `true` to record the case as
    /// failed (with the error's text) and go on with the next one; `false`
    /// (the default) ends the evaluation with this error.
    fn failed(
        &mut self,
        _index: usize,
        _case: &Case,
        _error: &(dyn std::error::Error + 'static),
    ) -> bool {
        false
    }
}

/// An observer that does nothing.
pub struct Quiet;
impl CaseObserver for Quiet {}

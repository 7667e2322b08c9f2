//! `sma.learn` and `sma.evaluate`: the learner of `sma learn` and the
//! report of `sma test`, on the simulated wire.

use pyo3::prelude::*;
use sma_model::{ModelConfig, TanhHysteresis};

use crate::config::config_arg;
use crate::errors::{config_error, goal_error, internal_error};
use crate::model::TANH_MEMORY;
use crate::policy::PyPolicy;

fn sim_plant(
    cfg: &ModelConfig,
    seed: u64,
) -> PyResult<sma_rl::plant::SimulatedPlant<TanhHysteresis<TANH_MEMORY>>> {
    sma_rl::plant::SimulatedPlant::new(
        cfg,
        TanhHysteresis::new(cfg.tanh, cfg.wire.ambient_c),
        15.0,
        sma_rl::plant::SensorNoise::default(),
        seed,
    )
    .map_err(|e| config_error(e.to_string()))
}

/// Learns a policy on the simulated wire, as `sma learn` does (without the
/// GIL), and returns it. `config` is a dict of `sma config` keys or a TOML
/// path; `goals_pct` a list of goals (default: any goal in 0.1–3.2 %,
/// narrowed to what the wire reaches on both branches, as the policy's
/// `goal_range_pct` says).
#[pyfunction]
#[pyo3(signature = (config = None, episodes = 1_000_000, tolerance_pct = 0.05, goals_pct = None, seed = 1, max_actions = 30))]
pub(crate) fn learn(
    py: Python<'_>,
    config: Option<&Bound<'_, PyAny>>,
    episodes: u64,
    tolerance_pct: f64,
    goals_pct: Option<Vec<f64>>,
    seed: u64,
    max_actions: u32,
) -> PyResult<PyPolicy> {
    use sma_rl::learn::{LearnConfig, QTable, Silent};
    use sma_rl::space::{GOAL_RANGE, Space};
    let cfg = config_arg(config)?;
    if !(tolerance_pct.is_finite() && tolerance_pct > 0.0 && tolerance_pct < 3.3) {
        return Err(config_error(format!(
            "tolerance_pct must be in (0, 3.3), not {tolerance_pct}"
        )));
    }
    if episodes == 0 || max_actions == 0 {
        return Err(config_error("episodes and max_actions must be at least 1"));
    }
    let goals = goals_pct
        .map(|g| {
            g.iter()
                .map(|&p| {
                    let s = p / 100.0;
                    if p.is_finite() && s >= GOAL_RANGE.0 && s <= GOAL_RANGE.1 {
                        Ok(s)
                    } else {
                        Err(config_error(format!(
                            "goals_pct value {p} is outside 0.1–3.2 %"
                        )))
                    }
                })
                .collect::<PyResult<Vec<f64>>>()
        })
        .transpose()?;
    let tol = tolerance_pct / 100.0;
    let run = LearnConfig {
        episodes,
        tolerance: tol,
        goals: goals.clone(),
        seed,
        max_actions,
        ..LearnConfig::default()
    };
    let mut plant = sim_plant(&cfg, seed)?;
    // The goals this wire reaches, as `sma learn` narrows them.
    let goal_range = sma_rl::goals::GoalRange::of_plant(&plant, GOAL_RANGE).map_err(goal_error)?;
    let disc = goal_range
        .grids(
            Space::VoltageStrain,
            cfg.supply.max_voltage_v,
            (cfg.preisach.strain_min, cfg.preisach.strain_max),
            tol,
            goals.as_deref(),
        )
        .map_err(goal_error)?;
    let policy = py.detach(|| {
        let mut table = QTable::new(disc, ((1.0 + run.gamma) / 2.0) as f32);
        let outcome = sma_rl::learn::learn(&mut plant, &mut table, &run, &mut Silent)
            .map_err(|e| e.to_string())?;
        let meta = sma_rl::policy::Metadata {
            crate_version: env!("CARGO_PKG_VERSION").into(),
            seed,
            tolerance_pct,
            algorithm: run.algorithm,
            episodes: outcome.episodes,
            plant_actions: outcome.plant_actions,
            hold_s: 15.0,
            model: cfg,
            goal_range: Some([goal_range.range.0, goal_range.range.1]),
        };
        Ok::<_, String>(table.to_policy(1, meta))
    });
    policy.map(|inner| PyPolicy { inner }).map_err(config_error)
}

/// Tests a policy on the simulated wire with the same cases and report as
/// `sma test` (a dict with `tolerance_pct`, `success_rate`, `mean_actions`
/// and `cases`). Random goals and initial strains unless given.
#[pyfunction]
#[pyo3(signature = (policy, goals_pct = None, initial_pct = None, branch = "both", tolerance_pct = None, cases = 500, seed = 2, config = None, max_actions = 30))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn evaluate<'py>(
    py: Python<'py>,
    policy: &PyPolicy,
    goals_pct: Option<Vec<f64>>,
    initial_pct: Option<Vec<f64>>,
    branch: &str,
    tolerance_pct: Option<f64>,
    cases: usize,
    seed: u64,
    config: Option<&Bound<'py, PyAny>>,
    max_actions: u32,
) -> PyResult<Bound<'py, PyAny>> {
    use sma_rl::eval::{PolicyController, Quiet};
    use sma_rl::plant::Branch;
    let cfg = config_arg(config)?;
    let branches: &[Branch] = match branch {
        "heating" => &[Branch::Heating],
        "cooling" => &[Branch::Cooling],
        "both" => &[Branch::Heating, Branch::Cooling],
        other => {
            return Err(config_error(format!(
                "branch must be 'heating', 'cooling' or 'both', not '{other}'"
            )));
        }
    };
    let tol = tolerance_pct.unwrap_or(policy.inner.metadata.tolerance_pct);
    if !(tol.is_finite() && tol > 0.0) {
        return Err(config_error(format!(
            "tolerance_pct must be positive, not {tol}"
        )));
    }
    let frac = |name: &str, v: Option<Vec<f64>>| -> PyResult<Option<Vec<f64>>> {
        v.map(|v| {
            v.into_iter()
                .map(|p| {
                    if p.is_finite() && (0.01..=3.29).contains(&p) {
                        Ok(p / 100.0)
                    } else {
                        Err(config_error(format!(
                            "{name} value {p} is outside 0.01–3.29 %"
                        )))
                    }
                })
                .collect()
        })
        .transpose()
    };
    let (goals, initial) = (
        frac("goals_pct", goals_pct)?,
        frac("initial_pct", initial_pct)?,
    );
    let mut plant = sim_plant(&cfg, seed)?;
    // Random cases in the policy's goal range within what this wire
    // reaches, as `sma test` draws them; listed strains must be reached.
    let list =
        sma_rl::goals::GoalRange::of_plant(&plant, policy.inner.metadata.learned_goal_range())
            .and_then(|r| r.cases(cases, branches, seed, goals.as_deref(), initial.as_deref()))
            .map_err(goal_error)?;
    let inner = &policy.inner;
    let report = py.detach(|| {
        let mut controller = PolicyController::new(inner);
        sma_rl::eval::evaluate(
            &mut plant,
            &mut controller,
            &list,
            tol / 100.0,
            max_actions,
            &mut Quiet,
        )
        .map_err(|e| e.to_string())
    });
    let mut report = report.map_err(config_error)?;
    report.cases.iter_mut().for_each(|c| c.trace.clear());
    let text = serde_json::to_string(&report).map_err(|e| internal_error(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

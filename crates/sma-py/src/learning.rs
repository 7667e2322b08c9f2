//! `sma.learn` and `sma.evaluate`: the learning session of `sma learn` and
//! the report of `sma test`, through the same session layer
//! (`sma_session`), on the simulated wire or, with `port=`, on a device.

use std::sync::atomic::Ordering;
use std::time::Duration;

use pyo3::prelude::*;
use sma_model::ModelConfig;
use sma_rl::eval::{CaseObserver, CaseResult, PolicyController};
use sma_rl::learn::{EpisodeRecord, Observer};
use sma_rl::plant::Branch;
use sma_session::learning::{self, LearnOptions, Learning, Param, SetupError};
use sma_session::plant::{AnyPlant, Link, OpenError, PlantError, PlantSource, StopFlags};

use crate::config::config_arg;
use crate::errors::{config_error, daq_error, internal_error, policy_file_error};
use crate::policy::PyPolicy;

/// A session's refusal as `sma.ConfigError`, naming the keyword argument
/// (or `sma.PolicyError` / the `OSError` family for a file to start from).
fn setup_error(e: SetupError) -> PyErr {
    match e {
        SetupError::File { source, .. } => policy_file_error(source),
        e => config_error(e.message(Param::keyword)),
    }
}

fn open_error(e: OpenError) -> PyErr {
    match e {
        OpenError::Device(e) => daq_error(e),
        OpenError::Hold(v) => {
            config_error(format!("hold_s {v}: must be a positive number of seconds"))
        }
        e => config_error(e.to_string()),
    }
}

fn plant_error(e: PlantError) -> PyErr {
    match e {
        PlantError::Daq(e) => daq_error(e),
        e => config_error(e.to_string()),
    }
}

/// The simulated wire, or the device on `port` (with the default limits of
/// `cfg`: its supply limit, 120 °C, a 1 s watchdog).
fn source(cfg: &ModelConfig, port: Option<String>, baud: u32) -> PlantSource {
    match port {
        Some(port) => PlantSource::Device(Link {
            baud,
            ..Link::new(port, cfg)
        }),
        None => PlantSource::MODEL,
    }
}

/// How often a long call looks for Ctrl-C.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// Runs `work` on a worker thread without the GIL while this (the main)
/// thread looks for Ctrl-C: a `KeyboardInterrupt` sets the stop flags (the
/// learner stops after its episode, a device after its action, at 0 V),
/// and is raised once the work has ended, its result dropped.
fn watched<T: Send>(
    py: Python<'_>,
    stop: &StopFlags,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    struct Caught(PyErr);
    let (result, caught) = py.detach(|| {
        std::thread::scope(|s| {
            let worker = s.spawn(work);
            let mut caught = None;
            while !worker.is_finished() {
                std::thread::sleep(SIGNAL_POLL);
                if caught.is_none() {
                    if let Err(e) = Python::attach(|py| py.check_signals()) {
                        stop.stop.store(true, Ordering::Relaxed);
                        caught = Some(Caught(e));
                    }
                }
            }
            (worker.join(), caught)
        })
    });
    if let Some(Caught(e)) = caught {
        return Err(e);
    }
    result.map_err(|_| internal_error("the session's worker thread panicked"))
}

/// Stops learning or an evaluation when the stop flag is set.
struct Stopper<'a>(&'a StopFlags);

impl Observer for Stopper<'_> {
    fn episode(&mut self, _record: &EpisodeRecord) -> bool {
        !self.0.stop.load(Ordering::Relaxed)
    }
}

impl CaseObserver for Stopper<'_> {
    fn end(&mut self, _index: usize, _result: &CaseResult) -> bool {
        !self.0.stop.load(Ordering::Relaxed)
    }
}

/// Learns a policy, as `sma learn` does (without the GIL; Ctrl-C stops it
/// within one episode, on a device within one action at 0 V), and returns
/// it. `config` is a dict of `sma config` keys or a TOML path; `goals_pct`
/// a list of goals (default: any goal in 0.1–3.2 %, narrowed to what the
/// wire reaches on both branches, as the policy's `goal_range_pct` says);
/// `init` a policy or checkpoint to start from. With `port`, learning runs
/// on the device there (default `episodes`: 100, the thesis' run). Actions
/// are fast moves (the supply limit or 0 V to the chosen voltage's steady
/// state, then a hold of `dwell_s`, default 0.55 τ); `hold_s` (e.g. 15, the
/// thesis) makes them plain holds of that long instead, as `sma learn
/// --hold`.
#[pyfunction]
#[pyo3(signature = (config = None, episodes = None, tolerance_pct = 0.05, goals_pct = None, seed = 1, max_actions = 30, hold_s = None, dwell_s = None, init = None, port = None, baud = 115_200))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn learn(
    py: Python<'_>,
    config: Option<&Bound<'_, PyAny>>,
    episodes: Option<u64>,
    tolerance_pct: f64,
    goals_pct: Option<Vec<f64>>,
    seed: u64,
    max_actions: u32,
    hold_s: Option<f64>,
    dwell_s: Option<f64>,
    init: Option<std::path::PathBuf>,
    port: Option<String>,
    baud: u32,
) -> PyResult<PyPolicy> {
    let cfg = config_arg(config)?;
    let source = source(&cfg, port, baud);
    let options = LearnOptions {
        episodes: episodes.unwrap_or(learning::default_episodes(source.is_device())),
        tolerance_pct,
        goals_pct,
        seed,
        max_actions,
        hold_s: hold_s.unwrap_or(15.0),
        fast: hold_s.is_none(),
        dwell_s,
        ..LearnOptions::defaults(source.is_device())
    };
    let hold_s = options.hold_s;
    options.config().map_err(setup_error)?;
    let reach = sma_session::plant::reachable(&cfg, &source, hold_s, seed).map_err(open_error)?;
    let mut session = Learning::new(&cfg, options, reach).map_err(setup_error)?;
    if let Some(path) = &init {
        session.warm_start(path).map_err(setup_error)?;
    }
    let stop = StopFlags::default();
    let mut plant = AnyPlant::open(&cfg, &source, hold_s, seed, &stop).map_err(open_error)?;
    let (outcome, error) = watched(py, &stop, || {
        let run = session.run(&mut plant, &mut Stopper(&stop));
        plant.rest();
        run
    })?;
    if let Some(e) = error {
        return Err(plant_error(e));
    }
    let metadata = session.metadata(&cfg, &outcome);
    Ok(PyPolicy {
        inner: session.policy(metadata),
    })
}

/// Tests a policy with the same cases and report as `sma test` (a dict
/// with `tolerance_pct`, `success_rate`, `mean_actions` and `cases`), on
/// the simulated wire or, with `port`, on the device there (default
/// `cases`: 500 simulated, 20 on a device). Random goals and initial
/// strains in the policy's range unless given.
#[pyfunction]
#[pyo3(signature = (policy, goals_pct = None, initial_pct = None, branch = "both", tolerance_pct = None, cases = None, seed = 2, config = None, max_actions = 30, port = None, baud = 115_200))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn evaluate<'py>(
    py: Python<'py>,
    policy: &PyPolicy,
    goals_pct: Option<Vec<f64>>,
    initial_pct: Option<Vec<f64>>,
    branch: &str,
    tolerance_pct: Option<f64>,
    cases: Option<usize>,
    seed: u64,
    config: Option<&Bound<'py, PyAny>>,
    max_actions: u32,
    port: Option<String>,
    baud: u32,
) -> PyResult<Bound<'py, PyAny>> {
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
    let tol_pct = tolerance_pct.unwrap_or(policy.inner.metadata.tolerance_pct);
    let tol = learning::tolerance(tol_pct).map_err(setup_error)?;
    if max_actions == 0 {
        return Err(config_error("max_actions 0: must be at least 1"));
    }
    let range = (0.0001, 0.0329);
    let list = |param, v: Option<Vec<f64>>| {
        v.map(|v| learning::strains(param, &v, range))
            .transpose()
            .map_err(setup_error)
    };
    let goals = list(Param::Goals, goals_pct)?;
    let initial = list(Param::Initial, initial_pct)?;
    let source = source(&cfg, port, baud);
    let n = learning::cases(
        cases.unwrap_or(learning::default_cases(source.is_device())),
        false,
    )
    .map_err(setup_error)?;
    let hold_s = policy.inner.metadata.hold_s;
    let reach = sma_session::plant::reachable(&cfg, &source, hold_s, seed).map_err(open_error)?;
    // Random cases in the policy's goal range within what this wire
    // reaches, as `sma test` draws them; listed strains must be reached.
    let (_, list) = learning::evaluation_cases(
        policy.inner.metadata.learned_goal_range(),
        reach,
        n,
        branches,
        seed,
        goals.as_deref(),
        initial.as_deref(),
    )
    .map_err(setup_error)?;
    let stop = StopFlags::default();
    let mut plant = AnyPlant::open(&cfg, &source, hold_s, seed, &stop).map_err(open_error)?;
    let inner = &policy.inner;
    let (mut report, error) = watched(py, &stop, || {
        let mut controller = PolicyController::new(inner);
        let run = sma_rl::eval::evaluate_until(
            &mut plant,
            &mut controller,
            &list,
            tol,
            max_actions,
            &mut Stopper(&stop),
        );
        plant.rest();
        run
    })?;
    if let Some(e) = error {
        return Err(plant_error(e));
    }
    report.cases.iter_mut().for_each(|c| c.trace.clear());
    let text = serde_json::to_string(&report).map_err(|e| internal_error(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

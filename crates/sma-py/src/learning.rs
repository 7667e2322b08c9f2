//! `sma.learn` and `sma.evaluate`: the learning session of `sma learn` and
//! the report of `sma test`, through the same session layer
//! (`sma_session`), on the simulated wire or, with `port=`, on a device.

use std::sync::atomic::Ordering;
use std::time::Duration;

use pyo3::prelude::*;
use sma_rl::eval::{CaseObserver, CaseResult};
use sma_rl::learn::{EpisodeRecord, Observer};
use sma_rl::plant::Branch;
use sma_session::evaluation::{ControllerKind, EvalError, EvalOptions, Evaluation};
use sma_session::learning::{self, LearnOptions, Learning, Param, SetupError};
use sma_session::plant::{AnyPlant, Link, OpenError, PlantError, PlantSource, StopFlags};

use crate::config::config_file_arg;
use crate::errors::{config_error, daq_error, internal_error, policy_file_error};
use crate::policy::PyPolicy;
use crate::sensed::{sense_error, sensing_arg, sensor_arg};

/// A session's refusal as `sma.ConfigError`, naming the keyword argument
/// (or `sma.PolicyError` / the `OSError` family for a file to start from).
fn setup_error(e: SetupError) -> PyErr {
    match e {
        SetupError::File { source, .. } => policy_file_error(source),
        e => config_error(e.message(Param::keyword)),
    }
}

pub(crate) fn open_error(e: OpenError) -> PyErr {
    match e {
        OpenError::Device(e) => daq_error(e),
        OpenError::Hold(v) => {
            config_error(format!("hold_s {v}: must be a positive number of seconds"))
        }
        e => config_error(e.to_string()),
    }
}

pub(crate) fn plant_error(e: PlantError) -> PyErr {
    match e {
        PlantError::Daq(e) => daq_error(e),
        e => config_error(e.to_string()),
    }
}

/// The simulated wire, or the device on `port` (with the limits of the
/// configuration: its supply limit and its `[safety]` section, by default
/// 120 °C and a 1 s watchdog).
pub(crate) fn source(
    config: &sma_session::config::Config,
    port: Option<String>,
    baud: u32,
) -> PlantSource {
    match port {
        Some(port) => PlantSource::Device(Link {
            baud,
            limits: config.safety.limits(&config.model),
            ..Link::new(port, &config.model)
        }),
        None => PlantSource::MODEL,
    }
}

fn eval_error(e: EvalError) -> PyErr {
    match e {
        EvalError::Setup(e) => setup_error(e),
        EvalError::Open(e) => open_error(e),
        e => config_error(e.to_string()),
    }
}

/// How often a long call looks for Ctrl-C.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// Runs `work` on a worker thread without the GIL while this (the main)
/// thread looks for Ctrl-C: a `KeyboardInterrupt` sets the stop flags (the
/// learner stops after its episode, a device after its action, at 0 V),
/// and is raised once the work has ended, its result dropped.
pub(crate) fn watched<T: Send>(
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
///
/// `live=True` (127.0.0.1:8765) or `live="HOST:PORT"` (port 0: any free
/// port) serves the session to Foxglove while it runs, as `sma learn
/// --live`: the same topics (`/sma/goal`, `/sma/samples`, `/sma/actions`,
/// `/sma/episodes`), schemas and messages, at most `live_rate` messages of
/// a topic a second (0: all); `live_wait=N` first waits for N clients to
/// subscribe. The address is printed on standard error; at the end the
/// server stops and its one-line report (clients, sent, dropped, thinned)
/// is printed there too and kept as the policy's `live_report`. A text
/// that is no address is a `ValueError`, a port that cannot be had an
/// `OSError`, both naming the value.
///
/// `sensor`: what the learner's strain is, `"position"` (the position
/// sensor), or on a device `"resistance"` / `"resistance+temperature"`:
/// the estimate of `sensing` (a resistance-to-strain map as a dict, its
/// JSON text, or a policy carrying one), as `sma learn --port --sensor
/// --sensing`; no state, reward or reset then reads the position channel,
/// and the policy carries the map (`Policy.sensor`, `Policy.sensing`). A
/// resistive sensor without a port or a map, or with another sensor's
/// map, is a `ValueError` naming `sensor` before anything is driven; a
/// device that does not measure its current a `sma.DeviceError`.
#[pyfunction]
#[pyo3(signature = (config = None, episodes = None, tolerance_pct = 0.05, goals_pct = None, seed = 1, max_actions = 30, hold_s = None, dwell_s = None, init = None, port = None, baud = 115_200, live = None, live_wait = None, live_rate = sma_log::live::DEFAULT_RATE, sensor = "position", sensing = None))]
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
    live: Option<&Bound<'_, PyAny>>,
    live_wait: Option<usize>,
    live_rate: u32,
    sensor: &str,
    sensing: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyPolicy> {
    let sensor = sensor_arg(sensor)?;
    let map = sensing_arg(py, sensing)?;
    let origin = if sensing.is_some() {
        "sensing"
    } else {
        "sensing (not given)"
    };
    let live = crate::live::options(live, live_rate)?;
    let file = config_file_arg(config)?;
    let cfg = file.model;
    let source = source(&file, port, baud);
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
    sma_session::sensing::check(sensor, map.as_ref(), origin, source.is_device())
        .map_err(sense_error)?;
    let reach = sma_session::plant::reachable(&cfg, &source, hold_s, seed).map_err(open_error)?;
    let mut session = Learning::new(&cfg, options, reach).map_err(setup_error)?;
    if let Some(path) = &init {
        session.warm_start(path).map_err(setup_error)?;
    }
    let stop = StopFlags::default();
    let mut plant = AnyPlant::open(&cfg, &source, hold_s, seed, &stop).map_err(open_error)?;
    sma_session::sensing::sense(&mut plant, sensor, map.as_ref(), origin).map_err(sense_error)?;
    let mut watch = crate::live::Watch {
        log: crate::live::start(live, "sma.learn")?,
        stop: &stop.stop,
        length_mm: cfg.wire.length_m * 1e3,
        tolerance: tolerance_pct / 100.0,
        last_t: 0.0,
    };
    let (run, live_report) = watched(py, &stop, || {
        let run = crate::live::wait(watch.log.as_ref(), live_wait, &stop.stop)
            .map(|()| session.run(&mut plant, &mut watch));
        plant.rest();
        (run, crate::live::finish(watch.log.take()))
    })?;
    let (outcome, error) = run.map_err(crate::live::live_error)?;
    if let Some(e) = error {
        return Err(plant_error(e));
    }
    let mut metadata = session.metadata(&cfg, &outcome);
    if sensor.is_resistive() {
        // The policy carries the map it learned on, as `sma learn --sensing`.
        metadata.sensing = map;
    }
    Ok(PyPolicy {
        inner: session.policy(metadata),
        live_report,
    })
}

/// The controller named by `controller=`.
fn controller_kind(name: &str) -> PyResult<ControllerKind> {
    Ok(match name {
        "policy" => ControllerKind::Policy,
        "table" => ControllerKind::Table,
        "pid" => ControllerKind::Pid,
        "inverse" => ControllerKind::Inverse,
        "inverse-overdrive" => ControllerKind::InverseOverdrive,
        other => {
            return Err(config_error(format!(
                "controller must be 'policy', 'table', 'pid', 'inverse' or 'inverse-overdrive', not '{other}'"
            )));
        }
    })
}

/// Tests a controller with the same cases and the same report as `sma
/// test --json` (a dict: `controller`, `tolerance_pct`, `success_rate`,
/// `mean_actions`, settling times, `cases`, `cases_planned`,
/// `goal_range_pct`, …), on the simulated wire or, with `port`, on the
/// device there (default `cases`: 500 simulated, 20 on a device). Random
/// goals and initial strains in the policy's range unless given. The
/// controller is the policy (default), `"table"` (its table alone, as a
/// device runs it), or a baseline (`"pid"`, `"inverse"`,
/// `"inverse-overdrive"`, which need no policy). `sensor`: what the loop
/// closes on, `"position"`, or on a device `"resistance"` /
/// `"resistance+temperature"` with the policy's resistance-to-strain map
/// (or `sensing`, a map as a dict or JSON text): the report then gives the
/// position sensor's figures beside the estimate's where there is one
/// (`sma test --sensor`). `chained=True` runs the goals one after the
/// other, each from where the last ended, as a device runs them (`sma test
/// --chained`; no `initial_pct` then).
#[pyfunction]
#[pyo3(signature = (policy = None, goals_pct = None, initial_pct = None, branch = "both", tolerance_pct = None, cases = None, seed = 2, config = None, max_actions = 30, port = None, baud = 115_200, hold_s = None, controller = "policy", period_s = None, trace = false, sensor = "position", sensing = None, chained = false))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn evaluate<'py>(
    py: Python<'py>,
    policy: Option<&PyPolicy>,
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
    hold_s: Option<f64>,
    controller: &str,
    period_s: Option<f64>,
    trace: bool,
    sensor: &str,
    sensing: Option<&Bound<'py, PyAny>>,
    chained: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let sensor = sensor_arg(sensor)?;
    let given = sensing_arg(py, sensing)?;
    let file = config_file_arg(config)?;
    let cfg = file.model;
    let branches = match branch {
        "heating" => vec![Branch::Heating],
        "cooling" => vec![Branch::Cooling],
        "both" => vec![Branch::Heating, Branch::Cooling],
        other => {
            return Err(config_error(format!(
                "branch must be 'heating', 'cooling' or 'both', not '{other}'"
            )));
        }
    };
    let kind = controller_kind(controller)?;
    let options = EvalOptions {
        policy: policy.map(|p| p.inner.clone()),
        goals_pct,
        initial_pct,
        branches,
        tolerance_pct,
        max_actions,
        cases,
        seed,
        hold_s,
        period_s,
        trace,
        chained,
        ..EvalOptions::new(kind)
    };
    let source = source(&file, port, baud);
    let evaluation =
        Evaluation::new(&cfg, config.is_some(), &source, options).map_err(eval_error)?;
    let (map, origin) = match &given {
        Some(m) => (Some(m), "sensing".to_string()),
        None => (
            evaluation
                .policy()
                .and_then(|p| p.metadata.sensing.as_ref()),
            "the policy".to_string(),
        ),
    };
    sma_session::sensing::check(sensor, map, &origin, source.is_device()).map_err(sense_error)?;
    let stop = StopFlags::default();
    let mut plant = AnyPlant::open(&evaluation.host, &source, evaluation.hold_s, seed, &stop)
        .map_err(open_error)?;
    sma_session::sensing::sense(&mut plant, sensor, map, &origin).map_err(sense_error)?;
    let (report, error) = watched(py, &stop, || {
        evaluation.run(&mut plant, &mut Stopper(&stop))
    })?;
    if let Some(e) = error {
        return Err(plant_error(e));
    }
    let text =
        serde_json::to_string(&report.to_json()).map_err(|e| internal_error(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

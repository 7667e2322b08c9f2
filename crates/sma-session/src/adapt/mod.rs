//! From a new rig to a working policy (`sma adapt`): record the rig, then
//! fit the model to everything recorded, learn in simulation on the fitted
//! wire ([`Learning`]) and test on the rig, until the rig test meets the
//! target or the rig-time budget ([`Budgeted`]) is spent.
//!
//! 1. **Record** the rig: first-order reversal curves ([`record_plan`]), each
//!    hold sampled so the thermal transients are seen ([`sample_steps`]).
//! 2. **Fit** the model to everything recorded so far ([`AdaptHost::fit`]).
//! 3. **Learn** in simulation on the fitted wire.
//! 4. **Test** on the rig: random goals chained one after the other, each
//!    from where the last ended (no rig time spent on resets), with the
//!    policy's closed loop.
//! 5. **Refit** from all rig data and learn and test again. The best policy
//!    tested is the result ([`State::best`]).
//!
//! Rig time is the device's own clock during each phase on the rig; the
//! host's fitting and learning in between, with the wire at rest at 0 V,
//! is not counted. No hold starts that could end past the budget.

mod budgeted;

pub use budgeted::{Budgeted, RigError, Sink};

use std::time::Instant;

use serde::{Deserialize, Serialize};
use sma_model::{ModelConfig, Rng, Sensor, SensorNoise};
use sma_policy::policy::SensingMap;
use sma_rl::eval::{Case, CaseObserver, CaseResult, PolicyController, Report, evaluate_chained};
use sma_rl::learn::{EpisodeRecord, Observer};
use sma_rl::plant::{Branch, Observation, Plant};
use sma_rl::policy::Policy;

use crate::learning::{LearnOptions, Learning, SetupError, default_episodes, tolerance};
use crate::plant::{AnyPlant, OpenError, PlantError, PlantSource};

/// What one iteration did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Iteration {
    /// From 1.
    pub iteration: usize,
    /// Rig time used when the iteration's test ended, s.
    pub rig_time_s: f64,
    /// Test cases run.
    pub cases: usize,
    /// Fraction of them within the tolerance (by the position sensor
    /// where the loop closed on an estimate: `--sensor resistance…`).
    pub success_rate: f64,
    /// With `--sensor resistance…`: the fraction the estimate believed
    /// within the tolerance.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimated_success_rate: Option<f64>,
    /// Mean actions a case.
    pub mean_actions: f64,
    /// Most actions of a case.
    pub max_actions: u32,
    /// Wall time of the learning in simulation, s.
    pub learn_wall_s: f64,
    /// The policy tested ([`AdaptHost::save_policy`]).
    pub policy: String,
    /// The fitted configuration ([`AdaptHost::fit`]).
    pub fitted: String,
}

/// Everything a resumed session needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// [`STATE_VERSION`].
    pub version: u32,
    /// The rig, for reports.
    pub rig: String,
    /// Goal tolerance, ± % strain.
    pub tolerance_pct: f64,
    /// Duration of each record hold, s.
    pub hold_s: f64,
    /// Device time at the first sample of the session, s.
    pub start_s: Option<f64>,
    /// Rig time used, s.
    pub rig_time_s: f64,
    /// Rig actions (holds of the policy, not record holds).
    pub rig_actions: u64,
    /// Holds of the record.
    pub record_holds: u64,
    /// Whether the record is complete.
    pub recorded: bool,
    /// Every rig sample: t_s, voltage_v, temperature_c, strain (fraction;
    /// the position sensor's).
    pub rows: Vec<[f64; 4]>,
    /// Each row's measured voltage across the wire and current (`null`
    /// where not measured): what a resistance-to-strain map is calibrated
    /// on. Absent in a state of an older `sma`.
    #[serde(default)]
    pub electrical: Vec<[Option<f64>; 2]>,
    /// The resistance-to-strain map calibrated on the record
    /// (`--sensor resistance…`), once it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensing: Option<SensingMap>,
    /// The iterations tested.
    pub iterations: Vec<Iteration>,
}

/// The version of [`State`] this crate writes.
pub const STATE_VERSION: u32 = 1;

impl State {
    /// A fresh session on `rig` (named for reports).
    pub fn new(rig: String, options: &AdaptOptions) -> Self {
        Self {
            version: STATE_VERSION,
            rig,
            tolerance_pct: options.tolerance_pct,
            hold_s: options.hold_s,
            start_s: None,
            rig_time_s: 0.0,
            rig_actions: 0,
            record_holds: 0,
            recorded: false,
            rows: Vec::new(),
            electrical: Vec::new(),
            sensing: None,
            iterations: Vec::new(),
        }
    }

    /// The best iteration tested: the highest success, then the fewest
    /// actions.
    pub fn best(&self) -> Option<&Iteration> {
        self.iterations.iter().max_by(|a, b| {
            (a.success_rate, -a.mean_actions)
                .partial_cmp(&(b.success_rate, -b.mean_actions))
                .unwrap_or(std::cmp::Ordering::Equal)
        })
    }
}

/// What an adapt session is asked to do (the budget is the [`Budgeted`]
/// rig's).
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptOptions {
    /// Goal tolerance, ± % strain.
    pub tolerance_pct: f64,
    /// Duration of each record hold, s.
    pub hold_s: f64,
    /// Longest sampling period within a record's hold, s.
    pub sample_s: f64,
    /// Rig test cases an iteration.
    pub test_cases: usize,
    /// Success on the rig that ends the session, % of test cases.
    pub target_pct: f64,
    /// Mean actions a case on the rig that ends the session.
    pub target_actions: f64,
    /// Episodes of each learning; `None`: [`default_episodes`] of a
    /// simulated wire.
    pub episodes: Option<u64>,
    /// Most iterations of fit, learn and test.
    pub max_iterations: usize,
    /// Seed of learning (iteration `k` learns with `seed + k − 1`) and of
    /// the test goals.
    pub seed: u64,
    /// What the policy's loop closes on: with a resistive sensor the map
    /// from the resistance to strain is calibrated on the record (where the
    /// position sensor measured the strain beside it), every rig test runs
    /// on its estimate and is scored by the position sensor, and the policy
    /// carries the map.
    pub sensor: Sensor,
}

impl AdaptOptions {
    /// Whether `it` meets the target.
    pub fn meets(&self, it: &Iteration) -> bool {
        it.success_rate * 100.0 >= self.target_pct - 1e-9
            && it.mean_actions <= self.target_actions + 1e-9
    }
}

/// Why a session stopped early, besides its host's errors.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AdaptError {
    /// The budget was spent during the record.
    #[error(
        "the budget of {budget_s} s was spent during the record ({holds} of {of} holds; the \
         link's latency runs on the device clock too)"
    )]
    RecordSpent {
        /// The budget, s.
        budget_s: f64,
        /// Holds recorded.
        holds: u64,
        /// Holds planned.
        of: usize,
    },
    /// A rig action was refused for the budget.
    #[error("the rig-time budget is spent")]
    Spent,
    /// Stopped (the host's stop flag).
    #[error("interrupted")]
    Interrupted,
    /// The learning's options.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// The simulated wire of the fit.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The rig or the simulated wire failed.
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// The record does not calibrate the resistance-to-strain map.
    #[error(
        "--sensor {sensor}: the record does not calibrate a resistance-to-strain map: {reason}"
    )]
    Sensing {
        /// The sensor asked for.
        sensor: &'static str,
        /// Why.
        reason: String,
    },
}

impl From<RigError> for AdaptError {
    fn from(e: RigError) -> Self {
        match e {
            RigError::Budget => AdaptError::Spent,
            RigError::Plant(e) => AdaptError::Plant(e),
        }
    }
}

/// What a front-end does for a session: report progress, keep its state,
/// fit the model, keep the policies, log the test cases, and say when to
/// stop.
pub trait AdaptHost {
    /// The front-end's error.
    type Error: From<AdaptError>;
    /// A line of progress.
    fn say(&mut self, line: &str) -> Result<(), Self::Error>;
    /// Keeps the state, for a resume.
    fn save(&mut self, state: &State) -> Result<(), Self::Error>;
    /// The model fitted to `rows` (of [`State::rows`]) for iteration `k`,
    /// and where it was kept.
    fn fit(&mut self, rows: &[[f64; 4]], k: usize) -> Result<(ModelConfig, String), Self::Error>;
    /// Keeps the policy learned in iteration `k`; returns where.
    fn save_policy(&mut self, policy: &Policy, k: usize) -> Result<String, Self::Error>;
    /// A test case of iteration `k` starts.
    fn case_start(&mut self, _k: usize, _index: usize, _case: &Case, _obs: &Observation) {}
    /// A test case of iteration `k` ended.
    fn case_end(&mut self, _k: usize, _index: usize, _result: &CaseResult) {}
    /// Whether to stop (at the end of the current hold, episode or case).
    fn stopped(&self) -> bool;
    /// The host's model of the wire before any fit (its coolant and
    /// conductance turn the power into a temperature for `--sensor
    /// resistance`); the thesis wire's by default.
    fn model(&self) -> ModelConfig {
        ModelConfig::default()
    }
}

/// The voltages of the record: first-order reversal curves over the power
/// range where wires transform. From the cold side: 0 V, then heat to a
/// level, then cool back through two levels below it; from the hot side:
/// the supply limit, cool to a level, heat back through two above it. Power
/// levels (`V²`) are spread over 30–95 % of the supply's power.
pub fn record_plan(v_max: f64) -> Vec<f64> {
    let levels = [0.30, 0.40, 0.48, 0.55, 0.62, 0.70, 0.80, 0.95];
    let v = |f: f64| (f * v_max * v_max).sqrt();
    let mut plan = Vec::new();
    for (i, &f) in levels.iter().enumerate() {
        plan.push(0.0);
        plan.push(v(f));
        for back in [2usize, 4] {
            if i >= back / 2 {
                plan.push(v(levels[i - back / 2] - 0.02 * back as f64));
            }
        }
    }
    for (i, &f) in levels.iter().enumerate().rev() {
        plan.push(v_max);
        plan.push(v(f));
        for up in [1usize, 2] {
            if i + up < levels.len() {
                plan.push(v(levels[i + up] + 0.01));
            }
        }
    }
    plan.push(0.0);
    plan.into_iter().map(|x| x.clamp(0.0, v_max)).collect()
}

/// The durations a record's hold of `hold_s` is cut into: samples at
/// 0.25, 0.5, 1, 2 … s (doubling while below `longest_s`), then every
/// `longest_s`, the last at the hold's end.
pub fn sample_steps(hold_s: f64, longest_s: f64) -> Vec<f64> {
    let mut times = Vec::new();
    let mut t = 0.25_f64;
    while t < longest_s.min(hold_s) - 1e-9 {
        times.push(t);
        t *= 2.0;
    }
    let mut t = times.last().copied().unwrap_or(0.0) + longest_s;
    while t < hold_s - 1e-9 {
        times.push(t);
        t += longest_s;
    }
    times.push(hold_s);
    let mut last = 0.0;
    times
        .into_iter()
        .map(|t| {
            let d = t - last;
            last = t;
            d
        })
        .collect()
}

/// The goals a policy learned (its goal grid), [`GOAL_RANGE`] without one.
///
/// [`GOAL_RANGE`]: sma_rl::space::GOAL_RANGE
fn goal_range(policy: &Policy) -> (f64, f64) {
    let g = &policy.goal_nodes;
    match (g.first(), g.last()) {
        (Some(&a), Some(&b)) if b > a => (a, b),
        _ => sma_rl::space::GOAL_RANGE,
    }
}

/// Runs a session on `rig` (fresh or resumed, as its state says): the
/// record if it is not complete, then iterations of fit, learn and test
/// until the target is met, `max_iterations` are done or the budget is
/// spent. The wire rests at 0 V between phases; the state is saved after
/// each.
pub fn run<H: AdaptHost>(
    options: &AdaptOptions,
    rig: &mut Budgeted<'_>,
    host: &mut H,
) -> Result<(), H::Error> {
    if !rig.state.recorded {
        record(options, rig, host)?;
    }
    if options.sensor.is_resistive() {
        calibrate(options, rig, host)?;
    }
    let mut rng = Rng::new(options.seed ^ 0xada9_7000);
    // Skip the goals of iterations already run, so a resumed session draws new ones.
    for _ in 0..rig.state.iterations.len() * options.test_cases {
        rng.uniform();
    }
    while rig.state.iterations.len() < options.max_iterations {
        let k = rig.state.iterations.len() + 1;
        // A test costs about three actions a case; do not start one that cannot finish.
        let test_s = options.test_cases as f64 * 3.0 * options.hold_s;
        if !rig.fits(test_s.min(rig.budget_s() * 0.1)) {
            host.say(&format!(
                "adapt: {:.0} s of rig time left, too little for another test",
                rig.left_s()
            ))?;
            break;
        }
        let (fitted_cfg, fitted) = host.fit(&rig.state.rows, k)?;
        let wall = Instant::now();
        let mut policy = learn(&fitted_cfg, options, k, host)?;
        policy.metadata.sensing = rig.state.sensing;
        let learn_wall_s = wall.elapsed().as_secs_f64();
        let policy_path = host.save_policy(&policy, k)?;
        if host.stopped() {
            return Err(AdaptError::Interrupted.into());
        }
        let report = test(options, rig, host, &policy, k, &mut rng)?;
        let it = Iteration {
            iteration: k,
            rig_time_s: rig.state.rig_time_s,
            cases: report.cases.len(),
            success_rate: report.measured_success_rate.unwrap_or(report.success_rate),
            estimated_success_rate: report.measured_success_rate.map(|_| report.success_rate),
            mean_actions: report.mean_actions,
            max_actions: report.max_actions,
            learn_wall_s,
            policy: policy_path,
            fitted,
        };
        host.say(&format!(
            "adapt: iteration {k}: {:.1} % of {} rig cases within ±{} %{} (mean {:.2} actions, max \
             {}); rig time {:.0} / {:.0} s",
            it.success_rate * 100.0,
            it.cases,
            options.tolerance_pct,
            it.estimated_success_rate.map_or(String::new(), |e| format!(
                " by the position sensor, {:.1} % by the {} estimate",
                e * 100.0,
                options.sensor.name()
            )),
            it.mean_actions,
            it.max_actions,
            rig.state.rig_time_s,
            rig.budget_s()
        ))?;
        let done = it.cases == options.test_cases && options.meets(&it);
        // A test cut short by the budget is kept only if it ran most cases.
        if it.cases * 2 >= options.test_cases {
            rig.state.iterations.push(it);
        }
        host.save(&rig.state)?;
        if host.stopped() {
            return Err(AdaptError::Interrupted.into());
        }
        if done || rig.spent() {
            break;
        }
    }
    Ok(())
}

/// The record: every hold of [`record_plan`], sampled by [`sample_steps`].
fn record<H: AdaptHost>(
    options: &AdaptOptions,
    rig: &mut Budgeted<'_>,
    host: &mut H,
) -> Result<(), H::Error> {
    let plan = record_plan(rig.plant.max_voltage_v());
    host.say(&format!(
        "adapt: recording {} holds of {} s ({:.0} s of rig time) on {}",
        plan.len(),
        options.hold_s,
        plan.len() as f64 * options.hold_s,
        rig.state.rig
    ))?;
    rig.new_phase();
    rig.observe().map_err(AdaptError::from)?;
    let steps = sample_steps(options.hold_s, options.sample_s);
    for &v in &plan {
        for &step in &steps {
            if host.stopped() {
                host.save(&rig.state)?;
                return Err(AdaptError::Interrupted.into());
            }
            match rig.hold_for(v, step) {
                Ok(_) => {}
                Err(RigError::Budget) => {
                    host.save(&rig.state)?;
                    return Err(AdaptError::RecordSpent {
                        budget_s: rig.budget_s(),
                        holds: rig.state.record_holds,
                        of: plan.len(),
                    }
                    .into());
                }
                Err(e) => return Err(AdaptError::from(e).into()),
            }
        }
        rig.state.record_holds += 1;
    }
    rig.state.recorded = true;
    rig.plant.rest();
    host.save(&rig.state)
}

/// The resistance-to-strain map of `options.sensor`, calibrated on the
/// record (once: a resumed session keeps its map), and the rig set to close
/// its loop on it.
fn calibrate<H: AdaptHost>(
    options: &AdaptOptions,
    rig: &mut Budgeted<'_>,
    host: &mut H,
) -> Result<(), H::Error> {
    let sensor = options.sensor;
    let fail = |reason: String| {
        H::Error::from(AdaptError::Sensing {
            sensor: sensor.name(),
            reason,
        })
    };
    let map = match rig.state.sensing {
        Some(map) if map.sensor == sensor => map,
        _ => {
            let state = &rig.state;
            if state.electrical.len() != state.rows.len() {
                return Err(fail(
                    "this session's record has no measured currents (it was made by an older sma); start a fresh session".into(),
                ));
            }
            let record = record_observations(state);
            let map = crate::sensing::calibrate(sensor, &record, &host.model())
                .map_err(|e| fail(e.to_string()))?;
            host.say(&format!(
                "adapt: resistance-to-strain map ({}): {} points of the record, RMS residual {:.4} % strain{}",
                sensor.name(),
                map.points,
                map.rms_pct.unwrap_or(f64::NAN),
                map.estimator.shape()
            ))?;
            rig.state.sensing = Some(map);
            host.save(&rig.state)?;
            map
        }
    };
    let set = crate::sensing::sense(&mut rig.plant, sensor, Some(&map), "the record");
    set.map_err(|e| fail(e.to_string()))
}

/// The record's samples as observations (the position sensor's strain).
fn record_observations(state: &State) -> Vec<Observation> {
    state
        .rows
        .iter()
        .zip(&state.electrical)
        .map(|(r, e)| Observation {
            time_s: r[0],
            voltage_v: r[1],
            temperature_c: r[2],
            strain: r[3],
            measured_voltage_v: e[0].filter(|v| v.is_finite()),
            current_a: e[1].filter(|i| i.is_finite()),
            position_strain: None,
        })
        .collect()
}

/// Stops learning when the host says so.
struct StopWhen<'a, H>(&'a H);

impl<H: AdaptHost> Observer for StopWhen<'_, H> {
    fn episode(&mut self, _record: &EpisodeRecord) -> bool {
        !self.0.stopped()
    }
}

/// Learns in simulation on the fitted wire of iteration `k`: fast moves
/// (`sma learn`'s default) with the fitted wire's time constant.
fn learn<H: AdaptHost>(
    fitted: &ModelConfig,
    options: &AdaptOptions,
    k: usize,
    host: &mut H,
) -> Result<Policy, H::Error> {
    let seed = options.seed + k as u64 - 1;
    let learn = LearnOptions {
        tolerance_pct: options.tolerance_pct,
        seed,
        episodes: options.episodes.unwrap_or(default_episodes(false)),
        ..LearnOptions::defaults(false)
    };
    let hold_s = learn.hold_s;
    let fail = |e: AdaptError| H::Error::from(e);
    let reach = crate::plant::reachable(fitted, &PlantSource::MODEL, hold_s, seed)
        .map_err(|e| fail(e.into()))?;
    let mut learning = Learning::new(fitted, learn, reach).map_err(|e| fail(e.into()))?;
    let mut wire = AnyPlant::model(fitted, hold_s, SensorNoise::default(), seed)
        .map_err(|e| fail(e.into()))?;
    let begin = Instant::now();
    let (outcome, error) = learning.run(&mut wire, &mut StopWhen(&*host));
    if let Some(e) = error {
        return Err(fail(e.into()));
    }
    if outcome.interrupted {
        return Err(fail(AdaptError::Interrupted));
    }
    host.say(&format!(
        "adapt: learned {} episodes ({} successful) on the fitted wire of iteration {k} in \
         {:.2} s",
        outcome.episodes,
        outcome.successes,
        begin.elapsed().as_secs_f64()
    ))?;
    Ok(learning.policy(learning.metadata(fitted, &outcome)))
}

/// Tells the host of each test case and stops when it says so.
struct CaseHooks<'a, H> {
    host: &'a mut H,
    k: usize,
}

impl<H: AdaptHost> CaseObserver for CaseHooks<'_, H> {
    fn start(&mut self, index: usize, case: &Case, obs: &Observation) {
        self.host.case_start(self.k, index, case, obs);
    }

    fn end(&mut self, index: usize, result: &CaseResult) -> bool {
        self.host.case_end(self.k, index, result);
        !self.host.stopped()
    }
}

/// The rig test of iteration `k`: chained random goals in the policy's
/// range, with its closed loop. A test cut by the budget keeps what it ran.
fn test<H: AdaptHost>(
    options: &AdaptOptions,
    rig: &mut Budgeted<'_>,
    host: &mut H,
    policy: &Policy,
    k: usize,
    rng: &mut Rng,
) -> Result<Report, H::Error> {
    let tol = tolerance(options.tolerance_pct).map_err(AdaptError::from)?;
    let (lo, hi) = goal_range(policy);
    let cases: Vec<Case> = (0..options.test_cases)
        .map(|_| Case {
            goal: rng.range(lo, hi),
            initial: 0.0,
            branch: Branch::Heating,
        })
        .collect();
    let mut controller = PolicyController::new(policy);
    rig.new_phase();
    let mut hooks = CaseHooks { host, k };
    let (report, error) = evaluate_chained(rig, &mut controller, &cases, tol, 30, &mut hooks);
    // The wire rests at 0 V while the host fits and learns: a device's
    // watchdog would trip on a voltage left on through a silent host.
    rig.plant.rest();
    match error {
        Some(RigError::Plant(e)) => Err(AdaptError::Plant(e).into()),
        _ => Ok(report),
    }
}

/// The report of a session.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// The rig.
    pub rig: String,
    /// Rig time used, s.
    pub rig_time_s: f64,
    /// The budget, s.
    pub budget_s: f64,
    /// Rig actions of the tests.
    pub rig_actions: u64,
    /// Holds of the record.
    pub record_holds: u64,
    /// Iterations tested.
    pub iterations: usize,
    /// The best iteration's success on the rig, fraction.
    pub rig_success_rate: Option<f64>,
    /// Its mean actions a case.
    pub rig_mean_actions: Option<f64>,
    /// Its most actions of a case.
    pub rig_max_actions: Option<u32>,
    /// Which it was.
    pub best_iteration: Option<usize>,
    /// Goal tolerance, ± % strain.
    pub tolerance_pct: f64,
    /// The target, % of cases.
    pub target_pct: f64,
    /// The target, mean actions.
    pub target_actions: f64,
    /// Whether the best iteration met the target.
    pub met_target: bool,
    /// Whether the session was stopped.
    pub interrupted: bool,
    /// Every iteration.
    pub history: Vec<Iteration>,
    /// Where the best policy was written, if one was.
    pub policy: Option<String>,
}

impl Summary {
    /// The report of the session `rig` ran with `options`; `policy`: where
    /// the front-end wrote the best policy.
    pub fn new(
        options: &AdaptOptions,
        rig: &Budgeted<'_>,
        interrupted: bool,
        policy: Option<String>,
    ) -> Self {
        let state = &rig.state;
        let best = state.best();
        Self {
            rig: state.rig.clone(),
            rig_time_s: state.rig_time_s,
            budget_s: rig.budget_s(),
            rig_actions: state.rig_actions,
            record_holds: state.record_holds,
            iterations: state.iterations.len(),
            rig_success_rate: best.map(|b| b.success_rate),
            rig_mean_actions: best.map(|b| b.mean_actions),
            rig_max_actions: best.map(|b| b.max_actions),
            best_iteration: best.map(|b| b.iteration),
            tolerance_pct: options.tolerance_pct,
            target_pct: options.target_pct,
            target_actions: options.target_actions,
            met_target: best.is_some_and(|b| options.meets(b)),
            interrupted,
            history: state.iterations.clone(),
            policy: best.and(policy),
        }
    }
}

//! Controllers and their evaluation: the same cases, the same report, for
//! the learned policy and for the baselines.

mod controller;

pub use controller::{Actuation, Controller, PolicyController};

use crate::lookup::History;
use crate::plant::{Branch, Observation, Plant};
use crate::rng::Rng;
use sma_policy::settle::Settle;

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
    /// Settling time, s: device time from the start of the case until the
    /// measured strain entered the tolerance band for the last time (it
    /// stayed in it to the end of the case); 0 for a case that started in
    /// it; `null` for a case that did not end in it.
    pub settle_s: Option<f64>,
    /// The least time to the band from the case's start on this wire, s
    /// (the time-optimal bang-bang with perfect knowledge,
    /// [`Plant::least_time_s`]), where the plant knows its wire; `null`
    /// otherwise.
    #[serde(default)]
    pub limit_s: Option<f64>,
    /// Device time the case took, s: until the controller's last action
    /// ended (a controller only knows it arrived when it measured so).
    #[serde(default)]
    pub duration_s: f64,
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
    /// Fraction of cases that succeeded.
    pub success_rate: f64,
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

/// Runs one case.
pub fn run_case<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    case: &Case,
    tolerance: f64,
    max_actions: u32,
) -> Result<CaseResult, P::Error> {
    run_observed(
        plant,
        controller,
        0,
        case,
        tolerance,
        max_actions,
        &mut Quiet,
        None,
    )
}

#[allow(clippy::too_many_arguments)]
fn run_observed<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    index: usize,
    case: &Case,
    tolerance: f64,
    max_actions: u32,
    observer: &mut dyn CaseObserver,
    chain: Option<&mut Chain>,
) -> Result<CaseResult, P::Error> {
    let (mut obs, mut history, mut thermal_v, case) = match &chain {
        None => {
            let obs = plant.reach(case.branch, case.initial)?;
            let h = History::after_reach(case.branch == Branch::Heating, obs.voltage_v);
            // A reach ends at a steady state of the voltage it reports.
            (obs, h, obs.voltage_v, *case)
        }
        Some(c) => {
            let h = &c.history;
            let obs = plant.observe()?;
            let branch = if h.heating {
                Branch::Heating
            } else {
                Branch::Cooling
            };
            let here = Case {
                goal: case.goal,
                initial: obs.strain,
                branch,
            };
            (obs, *h, c.thermal_v, here)
        }
    };
    let case = &case;
    observer.start(index, case, &obs);
    controller.set_tolerance(tolerance);
    controller.begin(case.goal, &obs, &history);
    let limit_s = plant.least_time_s(case.goal, tolerance);
    let actuation = controller.actuation();
    let v_max = plant.max_voltage_v();
    let resistance_ohm = plant.resistance_ohm();
    let within = |o: &Observation| (o.strain - case.goal).abs() <= tolerance;
    let mut track = Track::new(&obs, case.goal, tolerance);
    let mut actions = 0;
    let mut trace = Vec::new();
    while !within(&obs) && actions < max_actions {
        let v = controller
            .act(&obs, &history, case.goal)
            .clamp(0.0, plant.max_voltage_v());
        let mv = actuation.plan(thermal_v, v, v_max, plant.hold_s());
        // The first action's samples wait until it is known when it began.
        let first = actions == 0;
        let mut pending: Vec<Observation> = Vec::new();
        obs = plant.apply_move(
            &mv,
            Some(&mut |o: &Observation| {
                if first {
                    pending.push(*o);
                } else {
                    track.sample(o, resistance_ohm);
                    observer.sample(index, o);
                }
            }),
        )?;
        if first {
            track.begin_at(obs.time_s - mv.duration_s());
            for o in &pending {
                track.sample(o, resistance_ohm);
                observer.sample(index, o);
            }
        }
        track.sample(&obs, resistance_ohm);
        thermal_v = actuation.relax(thermal_v, &mv);
        history.after_hold(v, plant.max_voltage_v());
        observer.action(index, actions + 1, v, &obs);
        trace.push(TraceStep {
            voltage_v: v,
            drive_v: mv.drive_v,
            drive_s: mv.drive_s,
            duration_s: mv.duration_s(),
            strain_pct: obs.strain * 100.0,
            temperature_c: obs.temperature_c,
        });
        actions += 1;
    }
    if let Some(c) = chain {
        *c = Chain { history, thermal_v };
    }
    let success = within(&obs);
    Ok(CaseResult {
        goal_pct: case.goal * 100.0,
        initial_pct: case.initial * 100.0,
        initial_branch: case.branch,
        final_pct: obs.strain * 100.0,
        error_pct: (obs.strain - case.goal) * 100.0,
        true_error_pct: plant.true_strain().map(|s| (s - case.goal) * 100.0),
        settle_s: track.settle.settle_s().filter(|_| success),
        limit_s,
        duration_s: obs.time_s - track.start_s,
        peak_temperature_c: track.settle.peak_c(),
        actions,
        success,
        energy_j: track.energy_j,
        trace,
        error: None,
    })
}

/// What a case's measurements add up to: its [`Settle`] (when the strain
/// last entered the band, the peak temperature) and the energy.
struct Track {
    settle: Settle,
    start: Observation,
    goal: f64,
    tolerance: f64,
    start_s: f64,
    last_s: f64,
    energy_j: f64,
}

impl Track {
    fn new(start: &Observation, goal: f64, tolerance: f64) -> Self {
        let mut settle = Settle::new(goal, tolerance, start.time_s);
        settle.sample(start.time_s, start.strain, start.temperature_c);
        Self {
            settle,
            start: *start,
            goal,
            tolerance,
            start_s: start.time_s,
            last_s: start.time_s,
            energy_j: 0.0,
        }
    }

    /// The case starts when its first action does, at `time_s` (before any
    /// of its samples): on a device the reply's time less the action's
    /// duration (the protocol's `time_us` is the start plus the duration),
    /// so the host's time to send it, many device seconds on a time-scaled
    /// device whose clock runs on while it waits, is neither settling time
    /// nor energy. The wire is as observed at the start until then. A
    /// simulation has no such gap; an earlier `time_s` changes nothing.
    fn begin_at(&mut self, time_s: f64) {
        if time_s > self.start_s {
            *self = Self::new(
                &Observation {
                    time_s,
                    ..self.start
                },
                self.goal,
                self.tolerance,
            );
        }
    }

    /// One measurement. Samples not after the last one (the end of a move
    /// passed twice) are ignored.
    fn sample(&mut self, o: &Observation, resistance_ohm: f64) {
        let dt = o.time_s - self.last_s;
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        // Measured `V × I` where the plant measures the current (it follows
        // the resistance's change with phase and a sagging supply), else
        // `V² / R` with the plant's resistance; the voltage of a sample is
        // the one held since the last.
        let power_w = o
            .power_w()
            .unwrap_or_else(|| o.voltage_v * o.voltage_v / resistance_ohm);
        self.energy_j += power_w * dt;
        self.settle.sample(o.time_s, o.strain, o.temperature_c);
        self.last_s = o.time_s;
    }
}

/// What a chain of cases carries from one case to the next.
#[derive(Debug, Clone, Copy)]
struct Chain {
    history: History,
    /// The thermal state ([`sma_policy::pulse`]), V.
    thermal_v: f64,
}

/// Runs every case (until the observer stops it) and summarises the cases run.
/// A plant error ends it with that error unless the observer's
/// [`failed`](CaseObserver::failed) chooses to go on.
pub fn evaluate<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    cases: &[Case],
    tolerance: f64,
    max_actions: u32,
    observer: &mut dyn CaseObserver,
) -> Result<Report, P::Error> {
    match evaluate_until(plant, controller, cases, tolerance, max_actions, observer) {
        (report, None) => Ok(report),
        (_, Some(e)) => Err(e),
    }
}

/// [`evaluate`], keeping the report of the cases run before an error that
/// ended the evaluation: the report, and that error if there was one.
pub fn evaluate_until<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    cases: &[Case],
    tolerance: f64,
    max_actions: u32,
    observer: &mut dyn CaseObserver,
) -> (Report, Option<P::Error>) {
    evaluate_cases(
        plant,
        controller,
        cases,
        tolerance,
        max_actions,
        observer,
        false,
    )
}

/// Runs the goals of `cases` one after the other, each from where the last
/// ended (no reset between them, so no rig time spent on resets): the
/// controller keeps what it learned of the wire from case to case. Each
/// case's initial strain and branch are the ones it found. Otherwise as
/// [`evaluate_until`].
pub fn evaluate_chained<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    cases: &[Case],
    tolerance: f64,
    max_actions: u32,
    observer: &mut dyn CaseObserver,
) -> (Report, Option<P::Error>) {
    evaluate_cases(
        plant,
        controller,
        cases,
        tolerance,
        max_actions,
        observer,
        true,
    )
}

fn evaluate_cases<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    cases: &[Case],
    tolerance: f64,
    max_actions: u32,
    observer: &mut dyn CaseObserver,
    chained: bool,
) -> (Report, Option<P::Error>) {
    let mut results = Vec::with_capacity(cases.len());
    let mut error = None;
    controller.set_chained(chained);
    // A chain starts from the wire as it is: after 0 V it sits at the foot
    // of the major heating branch; otherwise its history is unknown, and the
    // controller learns it as it moves.
    let mut chain = if chained {
        match plant.observe() {
            Ok(o) => Some(Chain {
                history: History::after_reach(o.voltage_v <= 0.0, o.voltage_v),
                // The wire's temperature is not known to be a steady state:
                // the voltage it reports is the best guess there is.
                thermal_v: o.voltage_v,
            }),
            Err(e) => return (summarise(controller.name(), tolerance, results), Some(e)),
        }
    } else {
        None
    };
    for (i, case) in cases.iter().enumerate() {
        let result = match run_observed(
            plant,
            controller,
            i,
            case,
            tolerance,
            max_actions,
            observer,
            chain.as_mut(),
        ) {
            Ok(r) => r,
            Err(e) if observer.failed(i, case, &e) => CaseResult {
                goal_pct: case.goal * 100.0,
                initial_pct: case.initial * 100.0,
                initial_branch: case.branch,
                final_pct: f64::NAN,
                error_pct: f64::NAN,
                true_error_pct: None,
                settle_s: None,
                limit_s: None,
                duration_s: 0.0,
                peak_temperature_c: f64::NAN,
                actions: 0,
                success: false,
                energy_j: 0.0,
                trace: Vec::new(),
                error: Some(e.to_string()),
            },
            Err(e) => {
                error = Some(e);
                break;
            }
        };
        let keep_going = observer.end(i, &result);
        results.push(result);
        if !keep_going {
            break;
        }
    }
    (summarise(controller.name(), tolerance, results), error)
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::Pid;
    use crate::plant::{Move, SensorNoise, SimError, SimulatedPlant};
    use sma_model::{ModelConfig, TanhHysteresis};

    /// A simulated wire whose `n`-th action fails (as a device reply that
    /// could not be recovered).
    struct FailsOnce {
        inner: SimulatedPlant<TanhHysteresis<16>>,
        calls: u32,
        fail_at: u32,
        /// Measures a current of `V / (2 R)` (a wire twice as resistive as
        /// the plant says), as a device with a shunt would report it.
        metered: bool,
        /// Device seconds that pass, the wire idle, between a reach and the
        /// next action (the host's time to send it on a time-scaled
        /// device); a streamed sample is passed in the middle of them.
        idle_s: f64,
        /// Device time added to the wire's so far, s.
        offset_s: f64,
        reached: bool,
    }

    impl FailsOnce {
        fn shift(&self, mut o: Observation) -> Observation {
            o.time_s += self.offset_s;
            o
        }
    }

    impl Plant for FailsOnce {
        type Error = SimError;
        fn observe(&mut self) -> Result<Observation, SimError> {
            let o = self.inner.observe()?;
            Ok(self.shift(o))
        }
        fn apply(&mut self, v: f64) -> Result<Observation, SimError> {
            self.calls += 1;
            if self.calls == self.fail_at {
                return Err(SimError::Voltage(f64::NAN));
            }
            let mut obs = self.inner.apply(v)?;
            if self.metered {
                obs.current_a = Some(obs.voltage_v / (2.0 * self.inner.resistance_ohm()));
            }
            Ok(obs)
        }
        fn apply_move(
            &mut self,
            mv: &crate::plant::Move,
            samples: Option<&mut dyn FnMut(&Observation)>,
        ) -> Result<Observation, SimError> {
            self.calls += 1;
            if self.calls == self.fail_at {
                return Err(SimError::Voltage(f64::NAN));
            }
            let metered = self.metered;
            let r = self.inner.resistance_ohm();
            let mut samples = samples;
            if std::mem::take(&mut self.reached) && self.idle_s > 0.0 {
                let o = self.inner.observe()?;
                let idle = self.shift(o);
                self.offset_s += self.idle_s;
                if let Some(f) = samples.as_mut() {
                    f(&Observation {
                        time_s: idle.time_s + 0.5 * self.idle_s,
                        ..idle
                    });
                }
            }
            let offset_s = self.offset_s;
            let meter = |mut o: Observation| {
                if metered {
                    o.current_a = Some(o.voltage_v / (2.0 * r));
                }
                o.time_s += offset_s;
                o
            };
            let mut obs = match samples {
                None => self.inner.apply_move(mv, None)?,
                Some(f) => self
                    .inner
                    .apply_move(mv, Some(&mut |o: &Observation| f(&meter(*o))))?,
            };
            obs = meter(obs);
            Ok(obs)
        }
        fn reach(&mut self, b: Branch, s: f64) -> Result<Observation, SimError> {
            self.reached = true;
            let o = self.inner.reach(b, s)?;
            Ok(self.shift(o))
        }
        fn hold_s(&self) -> f64 {
            self.inner.hold_s()
        }
        fn max_voltage_v(&self) -> f64 {
            self.inner.max_voltage_v()
        }
        fn strain_range(&self) -> (f64, f64) {
            self.inner.strain_range()
        }
        fn resistance_ohm(&self) -> f64 {
            self.inner.resistance_ohm()
        }
        fn actions(&self) -> u64 {
            self.inner.actions()
        }
        fn reset_actions(&self) -> u64 {
            self.inner.reset_actions()
        }
    }

    fn plant() -> FailsOnce {
        let cfg = ModelConfig::default();
        let h = TanhHysteresis::new(cfg.tanh, cfg.wire.ambient_c);
        FailsOnce {
            inner: SimulatedPlant::new(&cfg, h, 15.0, SensorNoise::default(), 1).expect("plant"),
            calls: 0,
            fail_at: 1,
            metered: false,
            idle_s: 0.0,
            offset_s: 0.0,
            reached: false,
        }
    }

    /// A case starts when its first action does: device time that passes
    /// before it, the wire idle (the host's round trip on a time-scaled
    /// device), is neither settling time nor energy, and a sample streamed
    /// in it is not the case's. Checked to fail without `Track::begin_at`
    /// (every settling time 500 s longer).
    #[test]
    fn a_case_starts_when_its_first_action_does() {
        let cases = grid_cases(
            &[0.02, 0.01, 0.03],
            &[0.005, 0.025],
            &[Branch::Heating, Branch::Cooling],
        );
        let run = |idle_s: f64| {
            let mut p = plant();
            p.fail_at = u32::MAX;
            p.idle_s = idle_s;
            let mut c = crate::baselines::Inverse::new(&ModelConfig::default()).with_overdrive();
            evaluate(&mut p, &mut c, &cases, 5e-4, 30, &mut Quiet).expect("runs")
        };
        let (now, late) = (run(0.0), run(500.0));
        for (a, b) in now.cases.iter().zip(&late.cases) {
            assert_eq!(a.trace, b.trace);
            let close = |x: f64, y: f64| (x - y).abs() <= 1e-6 * x.abs().max(1.0);
            let (sa, sb) = (a.settle_s.expect("settles"), b.settle_s.expect("settles"));
            assert!(
                close(sa, sb),
                "settle {sa} s without the idle time, {sb} s with it"
            );
            assert!(
                close(a.energy_j, b.energy_j),
                "{} J, {} J",
                a.energy_j,
                b.energy_j
            );
            assert!(
                close(a.duration_s, b.duration_s),
                "{} s, {} s",
                a.duration_s,
                b.duration_s
            );
            assert_eq!(a.peak_temperature_c, b.peak_temperature_c);
        }
    }

    #[test]
    fn the_energy_is_the_measured_power_where_the_plant_measures_current() {
        let cases = grid_cases(&[0.02, 0.01], &[0.005], &[Branch::Heating]);
        let mut pid = Pid::new(2.8);
        let mut run = |metered: bool| {
            let mut p = plant();
            p.fail_at = u32::MAX;
            p.metered = metered;
            evaluate(&mut p, &mut pid, &cases, 5e-4, 30, &mut Quiet).expect("runs")
        };
        let (plain, metered) = (run(false), run(true));
        // The same wire, the same actions: only the energy figure differs.
        for (a, b) in plain.cases.iter().zip(&metered.cases) {
            assert_eq!(a.trace, b.trace);
            assert!(a.energy_j > 0.0);
            assert!(
                (b.energy_j - a.energy_j / 2.0).abs() < 1e-9 * a.energy_j,
                "V·I with I = V / 2R is half of V²/R: {} J, {} J",
                b.energy_j,
                a.energy_j
            );
        }
    }

    struct GoOn;
    impl CaseObserver for GoOn {
        fn failed(&mut self, _: usize, _: &Case, _: &(dyn std::error::Error + 'static)) -> bool {
            true
        }
    }

    #[test]
    fn a_failed_case_is_recorded_and_the_evaluation_goes_on_or_keeps_its_report() {
        let cases = grid_cases(&[0.02, 0.01], &[0.005], &[Branch::Heating]);
        let mut pid = Pid::new(2.8);
        let (report, error) = evaluate_until(&mut plant(), &mut pid, &cases, 5e-4, 30, &mut GoOn);
        assert!(error.is_none());
        assert_eq!(report.cases.len(), 2);
        assert_eq!(report.failed_cases, 1);
        let failed = &report.cases[0];
        assert!(!failed.success);
        assert!(
            failed
                .error
                .as_deref()
                .is_some_and(|e| e.contains("voltage")),
            "{failed:?}"
        );
        assert!(report.cases[1].error.is_none() && report.cases[1].success);
        // The default observer ends it, and the report of what ran is kept.
        let cases = grid_cases(&[0.02, 0.01, 0.03], &[0.005], &[Branch::Heating]);
        let mut p = plant();
        p.fail_at = u32::MAX;
        let whole = evaluate(&mut p, &mut pid, &cases, 5e-4, 30, &mut Quiet).expect("runs");
        let mut p = plant();
        p.fail_at = whole.cases[0].actions + 1;
        let (report, error) = evaluate_until(&mut p, &mut pid, &cases, 5e-4, 30, &mut Quiet);
        assert!(error.is_some());
        assert_eq!(report.cases.len(), 1, "{report:?}");
        assert_eq!(report.cases[0], whole.cases[0]);
    }

    fn at(t: f64, strain: f64) -> Observation {
        Observation {
            time_s: t,
            voltage_v: 1.0,
            temperature_c: 40.0 + t,
            strain,
            measured_voltage_v: None,
            current_a: None,
        }
    }

    /// Settling is the last entry into the band, interpolated at its edge;
    /// leaving the band voids an earlier entry.
    #[test]
    fn settling_is_the_last_entry_into_the_band() {
        let (goal, tol) = (0.02, 0.0005);
        let mut t = Track::new(&at(10.0, 0.010), goal, tol);
        // Enters at 10.95 (the edge 0.0195, 95 % of the way from 0.010 to
        // 0.020) ...
        t.sample(&at(11.0, 0.020), 2.0);
        let settle = |t: &Track| t.settle.settle_s().unwrap_or(f64::NAN);
        assert!((settle(&t) - 0.95).abs() < 1e-9, "{}", settle(&t));
        // ... overshoots out of it, and comes back at 12.5 (the upper edge
        // 0.0205, halfway from 0.0210 to 0.0200).
        t.sample(&at(12.0, 0.0210), 2.0);
        assert!(t.settle.settle_s().is_none());
        t.sample(&at(13.0, 0.0200), 2.0);
        assert!((settle(&t) - 2.5).abs() < 1e-9, "{}", settle(&t));
        // A repeated sample changes nothing; the peak and energy add up.
        t.sample(&at(13.0, 0.0300), 2.0);
        assert!((settle(&t) - 2.5).abs() < 1e-9);
        assert_eq!(t.settle.peak_c(), 53.0);
        assert!((t.energy_j - 3.0 * 0.5).abs() < 1e-12, "{}", t.energy_j);
        // A case that starts inside has settled at once.
        let inside = Track::new(&at(5.0, 0.0201), goal, tol);
        assert_eq!(inside.settle.settle_s(), Some(0.0));
    }

    /// The least time is what the supply limit (or 0 V) until the band
    /// gives, it leaves the plant as it was, and no other move beats it: a
    /// plain hold, a weaker forcing or the fast move of a policy.
    #[test]
    fn the_least_time_is_a_bang_bang_no_move_beats() {
        let mut rng = crate::rng::Rng::new(5);
        let tol = 5e-4;
        let tau = ModelConfig::default().wire.thermal().time_constant_s();
        let fast = sma_policy::pulse::Fast::for_tau(tau);
        for _ in 0..20 {
            let mut p = plant().inner;
            let branch = if rng.below(2) == 0 {
                Branch::Heating
            } else {
                Branch::Cooling
            };
            let start = p.reach(branch, rng.range(0.002, 0.031)).expect("reach");
            let goal = rng.range(0.002, 0.031);
            let before = p.true_state();
            let Some(limit) = p.least_time_s(goal, tol) else {
                panic!("{start:?} → {goal}: no limit")
            };
            assert_eq!(p.true_state(), before, "the plant is not moved");
            let inside = |o: &Observation| (o.strain - goal).abs() <= tol;
            if inside(&start) {
                assert_eq!(limit, 0.0);
                continue;
            }
            // The voltage whose steady state puts the wire in the band.
            let mut probe = p.clone();
            let v = {
                let (mut lo, mut hi) = (0.0, 2.8);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    let mut w = probe.clone();
                    let o = w.hold_for(mid, 30.0).expect("hold");
                    if o.strain < goal { lo = mid } else { hi = mid }
                }
                0.5 * (lo + hi)
            };
            let first_entry = |p: &mut SimulatedPlant<TanhHysteresis<16>>, mv: &Move| {
                let mut t = Track::new(&p.observe().expect("obs"), goal, tol);
                let mut entered = None;
                p.apply_move(
                    mv,
                    Some(&mut |o: &Observation| {
                        t.sample(o, 2.56);
                        if entered.is_none() && inside(o) {
                            entered = Some(o.time_s - t.start_s);
                        }
                    }),
                )
                .expect("move");
                entered
            };
            let plain = first_entry(&mut probe.clone(), &Move::hold(v, 15.0));
            let weak = first_entry(
                &mut probe.clone(),
                &fast.plan(start.voltage_v, v, 0.5 * (v + 2.8).min(2.8)),
            );
            let best = first_entry(&mut probe, &fast.plan(start.voltage_v, v, 2.8));
            for (name, t) in [("plain", plain), ("weaker", weak), ("fast", best)] {
                let t = t.unwrap_or(f64::INFINITY);
                assert!(
                    t >= limit - crate::plant::SAMPLE_S,
                    "{name}: {t} s < {limit} s"
                );
            }
            // The fast move is the bang-bang until the band, so it is as
            // quick, to the sampling.
            let t = best.expect("the fast move enters");
            assert!(
                t <= limit + crate::plant::SAMPLE_S + 1e-9,
                "{t} s vs {limit} s"
            );
        }
    }
}

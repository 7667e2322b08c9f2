//! Testing a controller: the cases, the controller, the run and its typed
//! report, once for `sma test` and `sma.evaluate`. A front-end turns its
//! flags or keywords into [`EvalOptions`], opens the plant of the
//! [`PlantSource`] for [`Evaluation::host`] and [`Evaluation::hold_s`],
//! calls [`Evaluation::run`] and prints or converts the [`TestReport`];
//! both serialise it with [`TestReport::to_json`].

use sma_model::ModelConfig;
use sma_rl::baselines::{Inverse, Pid};
use sma_rl::eval::{Case, CaseObserver, Controller, PolicyController, Report, evaluate_until};
use sma_rl::goals::GoalRange;
use sma_rl::plant::Branch;
use sma_rl::policy::Policy;
use sma_rl::space::GOAL_RANGE;

use crate::learning::{self, Param, SetupError};
use crate::plant::{AnyPlant, OpenError, PlantError, PlantSource};

/// The duration of a plain action when neither the user nor a policy says,
/// s (the thesis' 15 s).
pub const DEFAULT_HOLD_S: f64 = 15.0;

/// Actions a case may take unless told.
pub const DEFAULT_MAX_ACTIONS: u32 = 30;

/// Which controller is tested.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ControllerKind {
    /// The learned policy: its table in closed loop, each move given by the
    /// policy's model run beside the wire and corrected by every measurement.
    Policy,
    /// The learned policy's table alone in closed loop: what a device runs
    /// standalone.
    Table,
    /// PI(D) on strain error with anti-windup.
    Pid,
    /// Inverse tanh + thermal model feed-forward with a feedback trim.
    Inverse,
    /// The inverse model with an overdrive (each voltage as a fast move).
    InverseOverdrive,
}

impl ControllerKind {
    /// Whether it needs a learned policy.
    pub fn needs_policy(self) -> bool {
        matches!(self, ControllerKind::Policy | ControllerKind::Table)
    }
}

/// What a test is asked to do, as the user gave it: strains and tolerance
/// in percent, converted and checked once here, each refusal naming the
/// flag or keyword ([`Param`]).
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// The controller.
    pub controller: ControllerKind,
    /// The learned policy (`Policy` and `Table` need one).
    pub policy: Option<Policy>,
    /// Goals, % strain (default: random in the policy's goal range).
    pub goals_pct: Option<Vec<f64>>,
    /// Initial strains, % (default: random, as the goals).
    pub initial_pct: Option<Vec<f64>>,
    /// The history of each initial state.
    pub branches: Vec<Branch>,
    /// Goal tolerance, ± % strain (default: the policy's, or 0.05).
    pub tolerance_pct: Option<f64>,
    /// Actions allowed per case.
    pub max_actions: u32,
    /// Random cases (default: 500 simulated, 20 on a device), unless both
    /// goals and initial strains are listed.
    pub cases: Option<usize>,
    /// Seed of the random cases (and of a simulated wire's sensor noise).
    pub seed: u64,
    /// Duration of each plain action and of the holds that reach initial
    /// states, s (default: the policy's, or 15 s).
    pub hold_s: Option<f64>,
    /// PID only: act every this many seconds instead of once per hold.
    pub period_s: Option<f64>,
    /// The model the inverse controllers invert (default: the plant's).
    pub controller_model: Option<ModelConfig>,
    /// Keep every action of every case in the report.
    pub trace: bool,
}

impl EvalOptions {
    /// The defaults for `controller` (a policy is set separately).
    pub fn new(controller: ControllerKind) -> Self {
        Self {
            controller,
            policy: None,
            goals_pct: None,
            initial_pct: None,
            branches: vec![Branch::Heating, Branch::Cooling],
            tolerance_pct: None,
            max_actions: DEFAULT_MAX_ACTIONS,
            cases: None,
            seed: 2,
            hold_s: None,
            period_s: None,
            controller_model: None,
            trace: false,
        }
    }
}

/// Why a test was refused before it ran.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// An option out of its range, or goals the wire does not reach.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// The plant could not be made or asked what it reaches.
    #[error(transparent)]
    Open(#[from] OpenError),
}

/// A test, ready to run: its cases, tolerance and the models it uses.
#[derive(Debug, Clone)]
pub struct Evaluation {
    options: EvalOptions,
    /// The host's model of the wire: the plant's configuration, or on a
    /// device the model the policy was learned on (unless a configuration
    /// was given), for reaching initial states, the strain range and the
    /// resistance behind the energy.
    pub host: ModelConfig,
    /// Duration of each plain action and reaching hold, s.
    pub hold_s: f64,
    /// Goal tolerance, fraction.
    pub tolerance: f64,
    /// The range the random cases were drawn in, and whether it was narrowed.
    pub goal_range: GoalRange,
    /// The cases, in order.
    pub cases: Vec<Case>,
}

impl Evaluation {
    /// The policy under test, if the controller has one.
    pub fn policy(&self) -> Option<&Policy> {
        self.options.policy.as_ref()
    }

    /// Checks `options` and draws the cases for the plant of `source` with
    /// the configuration `cfg` (`cfg_given`: the user named one, which a
    /// device session then uses instead of the policy's model).
    pub fn new(
        cfg: &ModelConfig,
        cfg_given: bool,
        source: &PlantSource,
        options: EvalOptions,
    ) -> Result<Self, EvalError> {
        let policy = options.policy.as_ref();
        if options.controller.needs_policy() && policy.is_none() {
            return Err(SetupError::Range {
                param: Param::Policy,
                value: String::from("(none)"),
                reason: "the policy and table controllers need a learned policy".into(),
            }
            .into());
        }
        let tolerance = learning::tolerance(
            options
                .tolerance_pct
                .or(policy.map(|p| p.metadata.tolerance_pct))
                .unwrap_or(0.05),
        )?;
        let hold_s = learning::hold(
            options
                .hold_s
                .or(policy.map(|p| p.metadata.hold_s))
                .unwrap_or(DEFAULT_HOLD_S),
        )?;
        check_period(&options, hold_s)?;
        if options.max_actions == 0 {
            return Err(SetupError::Range {
                param: Param::MaxActions,
                value: "0".into(),
                reason: "must be at least 1".into(),
            }
            .into());
        }
        if options.branches.is_empty() {
            return Err(SetupError::Range {
                param: Param::Branch,
                value: "(none)".into(),
                reason: "give at least one branch".into(),
            }
            .into());
        }
        // On a device the host's model of the wire is the one the policy
        // was learned on (a fitted one after `sma fit` or `sma adapt`),
        // unless the user named a configuration; the sensors are the
        // configuration's.
        let host = match policy {
            Some(p) if source.is_device() && !cfg_given => ModelConfig {
                sensors: cfg.sensors,
                ..p.metadata.model
            },
            _ => *cfg,
        };
        let range = (host.preisach.strain_min, host.preisach.strain_max);
        let list = |param, v: &Option<Vec<f64>>| {
            v.as_deref()
                .map(|v| learning::strains(param, v, range))
                .transpose()
        };
        let goals = list(Param::Goals, &options.goals_pct)?;
        let initial = list(Param::Initial, &options.initial_pct)?;
        let n = if goals.is_some() && initial.is_some() {
            0
        } else {
            learning::cases(
                options
                    .cases
                    .unwrap_or(learning::default_cases(source.is_device())),
                false,
            )?
        };
        // Random cases in the policy's goal range, within what this wire
        // reaches on both branches; listed ones must be reached.
        let requested = policy.map_or(GOAL_RANGE, |p| p.metadata.learned_goal_range());
        let reach = crate::plant::reachable(&host, source, hold_s, options.seed)?;
        let (goal_range, cases) = learning::evaluation_cases(
            requested,
            reach,
            n,
            &options.branches,
            options.seed,
            goals.as_deref(),
            initial.as_deref(),
        )?;
        Ok(Self {
            options,
            host,
            hold_s,
            tolerance,
            goal_range,
            cases,
        })
    }

    /// What was asked.
    pub fn options(&self) -> &EvalOptions {
        &self.options
    }

    /// A note to print when the random cases' range was narrowed to what
    /// the wire reaches.
    pub fn note(&self) -> Option<String> {
        let listed = self.options.goals_pct.is_some() && self.options.initial_pct.is_some();
        if listed {
            None
        } else {
            self.goal_range.note("cases")
        }
    }

    /// Runs every case on `plant` (opened for [`host`](Self::host) and
    /// [`hold_s`](Self::hold_s)), reporting to `observer`, then leaves the
    /// plant at 0 V. The report holds what was done whatever ended the run;
    /// the error that ended it, if any, is returned beside it (and recorded
    /// in the report).
    pub fn run(
        &self,
        plant: &mut AnyPlant,
        observer: &mut dyn CaseObserver,
    ) -> (TestReport, Option<PlantError>) {
        let mut controller = self.controller(self.host.supply.max_voltage_v);
        let (report, error) = evaluate_until(
            plant,
            controller.as_mut(),
            &self.cases,
            self.tolerance,
            self.options.max_actions,
            observer,
        );
        plant.rest();
        let report = TestReport::new(self, report, plant, error.as_ref());
        (report, error)
    }

    /// The controller the options name.
    fn controller(&self, max_voltage_v: f64) -> Box<dyn Controller + '_> {
        let o = &self.options;
        match (o.policy.as_ref(), o.controller) {
            (Some(p), ControllerKind::Policy) => Box::new(PolicyController::new(p)),
            (Some(p), ControllerKind::Table) => Box::new(PolicyController::new(p).table_only()),
            (_, ControllerKind::Pid) => Box::new(match o.period_s {
                Some(period_s) => Pid::with_period(
                    max_voltage_v,
                    period_s,
                    self.host.wire.thermal().time_constant_s(),
                ),
                None => Pid::new(max_voltage_v),
            }),
            (_, kind) => {
                let model = o.controller_model.unwrap_or(self.host);
                let inverse = Inverse::new(&model);
                Box::new(if kind == ControllerKind::InverseOverdrive {
                    inverse.with_overdrive()
                } else {
                    inverse
                })
            }
        }
    }
}

fn check_period(options: &EvalOptions, hold_s: f64) -> Result<(), SetupError> {
    let Some(p) = options.period_s else {
        return Ok(());
    };
    let reason = if options.controller != ControllerKind::Pid {
        "only the pid controller has a period of its own".to_string()
    } else if !(p.is_finite() && p > 0.0 && p <= hold_s) {
        format!("must be a positive number of seconds, at most the hold ({hold_s} s)")
    } else {
        return Ok(());
    };
    Err(SetupError::Range {
        param: Param::Period,
        value: p.to_string(),
        reason,
    })
}

/// A device as a report names it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DeviceSummary {
    /// Its board name.
    pub name: String,
    /// The protocol version it speaks.
    pub protocol_version: u16,
    /// Its capabilities, by name.
    pub capabilities: Vec<&'static str>,
    /// The limits it enforces (read back after the session sent them).
    pub limits: LimitsSummary,
}

/// A device's limits in a report (f32 on the wire, shown as written).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LimitsSummary {
    /// Supply limit, V.
    pub max_voltage_v: f32,
    /// Over-temperature cutoff, °C.
    pub max_temperature_c: f32,
    /// Watchdog, ms.
    pub watchdog_ms: u32,
}

impl DeviceSummary {
    /// The device a plant drives, if it drives one.
    pub fn of(plant: &AnyPlant) -> Option<Self> {
        let info = plant.device_info()?;
        Some(Self {
            name: info.name().to_string(),
            protocol_version: info.protocol_version,
            capabilities: sma_daq::protocol::capability::names(info.capabilities).collect(),
            limits: LimitsSummary {
                max_voltage_v: info.limits.max_voltage_v,
                max_temperature_c: info.limits.max_temperature_c,
                watchdog_ms: info.limits.watchdog_ms,
            },
        })
    }
}

/// What a test found: the controller's summary and every case
/// ([`sma_rl::eval::Report`]), with what was planned and where.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TestReport {
    /// The summary and the cases.
    #[serde(flatten)]
    pub report: Report,
    /// Mean |final error| over the cases that ran on the plant, % strain.
    pub mean_abs_error_pct: f64,
    /// Cases planned (more than ran if the run was stopped).
    pub cases_planned: usize,
    /// The range the random cases were drawn in, % strain.
    pub goal_range_pct: [f64; 2],
    /// Whether that range was narrowed to what the wire reaches.
    pub narrowed: bool,
    /// The device, on one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub device: Option<DeviceSummary>,
    /// Whether the run ended before its last case.
    pub interrupted: bool,
    /// The plant error that ended the run, if one did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl TestReport {
    fn new(
        evaluation: &Evaluation,
        mut report: Report,
        plant: &AnyPlant,
        error: Option<&PlantError>,
    ) -> Self {
        if !evaluation.options.trace {
            report.cases.iter_mut().for_each(|c| c.trace.clear());
        }
        let ran: Vec<f64> = report
            .cases
            .iter()
            .filter(|c| c.error.is_none())
            .map(|c| c.error_pct.abs())
            .collect();
        Self {
            mean_abs_error_pct: ran.iter().sum::<f64>() / ran.len().max(1) as f64,
            cases_planned: evaluation.cases.len(),
            goal_range_pct: evaluation.goal_range.range_pct(),
            narrowed: evaluation.goal_range.narrowed(),
            device: DeviceSummary::of(plant),
            interrupted: report.cases.len() < evaluation.cases.len(),
            error: error.map(ToString::to_string),
            report,
        }
    }

    /// The report as JSON: what `sma test --json` writes and
    /// `sma.evaluate` returns.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a test report serialises")
    }
}

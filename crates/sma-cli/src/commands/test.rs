//! `sma test`: drive the wire to goals with a policy or a baseline, and report.

use std::path::PathBuf;

use clap::Args;
use serde_json::json;
use sma_model::ModelConfig;
use sma_rl::baselines::{Inverse, Pid};
use sma_rl::eval::{CaseResult, Controller, PolicyController, evaluate_until};
use sma_rl::plant::Branch;
use sma_rl::policy::Policy;
use sma_rl::space::GOAL_RANGE;
use sma_session::learning::{Param, default_cases, evaluation_cases};

use super::learn::{reachable, strains, tolerance};
use crate::args::{NoiseArgs, PortArgs};
use crate::error::CliError;
use crate::log::Log;
use crate::observer::Watch;
use crate::output::write_json;

/// Test a controller: reach each initial strain through its history, then
/// drive the wire to each goal.
#[derive(Debug, Args)]
pub struct TestArgs {
    /// The learned policy (for `--controller policy` or `table`).
    #[arg(long, default_value = "policy.json", value_name = "FILE")]
    policy: PathBuf,
    /// The controller.
    #[arg(long, value_enum, default_value_t = ControllerArg::Policy)]
    controller: ControllerArg,
    /// Goals, % strain (default: random in the policy's goal range, 0.1–3.2 %
    /// for a policy that does not record one or for a baseline, within
    /// what the wire reaches on both branches).
    #[arg(long, allow_negative_numbers = true, value_name = "LIST")]
    goals: Option<crate::args::List>,
    /// Initial strains, % (default: random, as the goals).
    #[arg(long, allow_negative_numbers = true, value_name = "LIST")]
    initial: Option<crate::args::List>,
    /// History of each initial state.
    #[arg(long, value_enum, default_value_t = BranchArg::Both)]
    initial_branch: BranchArg,
    /// Goal tolerance, ± % strain (default: the policy's, or 0.05).
    #[arg(long, allow_negative_numbers = true, value_name = "PCT")]
    tolerance: Option<f64>,
    /// Actions allowed per case.
    #[arg(long, default_value_t = 30, value_name = "N")]
    max_actions: u32,
    /// Number of random cases when goals or initial strains are not listed
    /// [default: 500 simulated, 20 on a device].
    #[arg(long, value_name = "N")]
    cases: Option<usize>,
    /// Seed of the random cases and of the sensor noise.
    #[arg(long, default_value_t = 2, value_name = "S")]
    seed: u64,
    /// Duration of each plain action (and of the holds that reach initial
    /// states), s. A fast policy's moves take their own time.
    #[arg(long, default_value_t = 15.0, value_name = "S")]
    hold: f64,
    /// PID: act every S seconds instead of once per --hold (its integral
    /// gain rescaled to the period).
    #[arg(long, value_name = "S")]
    period: Option<f64>,
    #[command(flatten)]
    noise: NoiseArgs,
    #[command(flatten)]
    port: PortArgs,
    /// Write the report as JSON.
    /// `--json` alone or `--json -`: to standard output, the one-line
    /// summary then on standard error.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
    /// The model the inverse controller inverts (default: the plant's own,
    /// `--config`, the baseline's best case).
    #[arg(long, value_name = "FILE")]
    controller_config: Option<PathBuf>,
    /// Log the session (samples, actions, cases, goals) to MCAP.
    #[arg(long, value_name = "FILE.mcap")]
    log: Option<PathBuf>,
    /// Include every action (voltage, strain, temperature) of every case in the JSON.
    #[arg(long)]
    trace: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// `--controller`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ControllerArg {
    /// The learned policy: its table in closed loop, each move given by the
    /// policy's model run beside the wire and corrected by every measurement.
    Policy,
    /// The learned policy's table alone in closed loop (no model beside
    /// it): what a device runs standalone.
    Table,
    /// PI(D) on strain error with anti-windup.
    Pid,
    /// Inverse tanh + thermal model feed-forward with a feedback trim.
    Inverse,
    /// The inverse model with an overdrive: each voltage applied as a fast
    /// move (the supply limit or 0 V until the model's steady state, then a
    /// dwell).
    InverseOverdrive,
}

/// `--initial-branch`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BranchArg {
    /// Heated from full martensite.
    Heating,
    /// Cooled from full austenite.
    Cooling,
    /// Both.
    Both,
}

/// The one-line summary, time to goal first.
pub fn summary_line(
    report: &sma_rl::eval::Report,
    tol_pct: f64,
    mean_abs_err: f64,
    of: &str,
    failed: &str,
) -> String {
    let secs = |x: Option<f64>| x.map_or("–".to_string(), |s| format!("{s:.2} s"));
    let ratio = report
        .mean_settle_ratio
        .map_or(String::new(), |r| format!(", {r:.2} × the least time"));
    format!(
        "{}: settles in {} mean (p95 {}, max {}{ratio}); {:.1} % of {} cases{of} within ±{} % strain{failed}; \
         mean {:.2} actions (max {}), mean |error| {:.4} %, peak {:.1} °C, mean energy {:.1} J, mean case {:.1} s",
        report.controller,
        secs(report.mean_settle_s),
        secs(report.p95_settle_s),
        secs(report.max_settle_s),
        report.success_rate * 100.0,
        report.cases.len(),
        tol_pct,
        report.mean_actions,
        report.max_actions,
        mean_abs_err,
        report.max_peak_temperature_c,
        report.mean_energy_j,
        report.mean_duration_s,
    )
}

/// Runs `sma test`.
pub fn run(cfg: &ModelConfig, args: &TestArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[
        ("--json", args.json.as_deref()),
        ("--log", args.log.as_deref()),
    ])?;
    let policy = match args.controller {
        ControllerArg::Policy | ControllerArg::Table => Some(
            Policy::load(&args.policy).map_err(|e| CliError::Usage(format!("--policy: {e}")))?,
        ),
        _ => None,
    };
    let tol_pct = args
        .tolerance
        .or(policy.as_ref().map(|p| p.metadata.tolerance_pct))
        .unwrap_or(0.05);
    let tol = tolerance(tol_pct)?;
    if let Some(p) = args.period {
        if !(p.is_finite() && p > 0.0 && p <= args.hold) {
            return Err(CliError::Usage(format!(
                "--period {p}: must be a positive number of seconds, at most --hold ({} s)",
                args.hold
            )));
        }
        if args.controller != ControllerArg::Pid {
            return Err(CliError::Usage(format!(
                "--period {p}: only the pid controller has a period of its own"
            )));
        }
    }
    if args.max_actions == 0 {
        return Err(CliError::Usage(
            "--max-actions 0: must be at least 1".into(),
        ));
    }
    let range = (0.0001, 0.0329);
    let goals = args
        .goals
        .as_deref()
        .map(|g| strains(Param::Goals, g, range))
        .transpose()?;
    let initial = args
        .initial
        .as_deref()
        .map(|g| strains(Param::Initial, g, range))
        .transpose()?;
    let branches: &[Branch] = match args.initial_branch {
        BranchArg::Heating => &[Branch::Heating],
        BranchArg::Cooling => &[Branch::Cooling],
        BranchArg::Both => &[Branch::Heating, Branch::Cooling],
    };
    let n = if goals.is_some() && initial.is_some() {
        0
    } else {
        sma_session::learning::cases(
            args.cases
                .unwrap_or(default_cases(args.port.port.is_some())),
            false,
        )?
    };
    // On a device the host's model of the wire (its guesses when reaching
    // initial states, its strain range, the resistance for energy) is the
    // one the policy was learned on, a fitted one after `sma fit` or `sma
    // adapt`, unless `--config` names another; the sensors are the config's.
    let host = match (&policy, args.port.port.is_some()) {
        (Some(p), true) if *cfg == ModelConfig::default() => ModelConfig {
            sensors: cfg.sensors,
            ..p.metadata.model
        },
        _ => *cfg,
    };
    // Random cases in the policy's goal range, within what this wire
    // reaches on both branches; listed ones must be reached.
    let noise = args.noise.noise()?;
    let requested = policy
        .as_ref()
        .map_or(GOAL_RANGE, |p| p.metadata.learned_goal_range());
    let (goal_range, cases) = evaluation_cases(
        requested,
        reachable(&host, &args.port, args.hold, noise, args.seed)?,
        n,
        branches,
        args.seed,
        goals.as_deref(),
        initial.as_deref(),
    )?;
    if goals.is_none() || initial.is_none() {
        if let Some(note) = goal_range.note("cases") {
            eprintln!("{note}");
        }
    }
    let mut plant = super::plant::open(&host, &args.port, args.hold, noise, args.seed)?;
    let mut pid;
    let mut inverse;
    let mut by_policy;
    let controller: &mut dyn Controller = match (&policy, args.controller) {
        (Some(p), kind) => {
            by_policy = PolicyController::new(p);
            if kind == ControllerArg::Table {
                by_policy = by_policy.table_only();
            }
            &mut by_policy
        }
        (None, ControllerArg::Pid) => {
            pid = match args.period {
                Some(p) => Pid::with_period(
                    cfg.supply.max_voltage_v,
                    p,
                    cfg.wire.thermal().time_constant_s(),
                ),
                None => Pid::new(cfg.supply.max_voltage_v),
            };
            &mut pid
        }
        (None, kind) => {
            let model = match &args.controller_config {
                Some(path) => crate::config::load(Some(path))?,
                None => *cfg,
            };
            inverse = Inverse::new(&model);
            if kind == ControllerArg::InverseOverdrive {
                inverse = inverse.with_overdrive();
            }
            &mut inverse
        }
    };
    let bar = crate::observer::bar(cases.len() as u64, args.quiet, "testing");
    let log = args
        .log
        .as_deref()
        .map(|p| Log::create(p, "test", Some(args.seed), cfg))
        .transpose()?;
    let mut watch = Watch::new(bar, log, cfg.wire.length_m * 1e3, tol);
    let (mut report, error) = evaluate_until(
        &mut plant,
        controller,
        &cases,
        tol,
        args.max_actions,
        &mut watch,
    );
    // 0 V before anything is written (a stopped session leaves none on).
    plant.rest();
    let (log, log_error) = watch.finish();
    if let Some(mut log) = log {
        if let Some(device) = super::plant::device_json(&plant) {
            log.attach(
                "device.json",
                "application/json",
                watch.last_t(),
                device.to_string().into_bytes(),
            )?;
        }
        log.finish()?;
    }
    if let Some(e) = log_error {
        return Err(e);
    }
    // The report of what was done is written whatever ended the run.
    let interrupted = report.cases.len() < cases.len();
    let ran: Vec<&CaseResult> = report.cases.iter().filter(|c| c.error.is_none()).collect();
    let mean_abs_err = ran.iter().map(|c| c.error_pct.abs()).sum::<f64>() / ran.len().max(1) as f64;
    let failed = if report.failed_cases > 0 {
        format!(", {} failed on the plant", report.failed_cases)
    } else {
        String::new()
    };
    let of = if interrupted {
        format!(" (stopped after {} of {})", report.cases.len(), cases.len())
    } else {
        String::new()
    };
    crate::outln!(
        "{}",
        summary_line(&report, tol_pct, mean_abs_err, &of, &failed)
    )?;
    if !args.trace {
        report.cases.iter_mut().for_each(|c| c.trace.clear());
    }
    if let Some(path) = &args.json {
        let mut value =
            serde_json::to_value(&report).map_err(|e| CliError::Plant(e.to_string()))?;
        value["cases_planned"] = json!(cases.len());
        value["goal_range_pct"] = json!(goal_range.range_pct());
        value["narrowed"] = json!(goal_range.narrowed());
        if let Some(device) = super::plant::device_json(&plant) {
            value["device"] = device;
        }
        value["interrupted"] = json!(interrupted);
        if let Some(e) = &error {
            value["error"] = json!(e.to_string());
        }
        write_json(path, &value)?;
    }
    if let Some(e) = error {
        return Err(super::plant::plant_error(e));
    }
    if interrupted {
        return Err(CliError::Interrupted);
    }
    if let Some(first) = report.cases.iter().find_map(|c| c.error.as_deref()) {
        return Err(CliError::Plant(format!(
            "{} of {} cases failed on the plant (recorded as failed in the report); the first: {first}",
            report.failed_cases,
            report.cases.len()
        )));
    }
    Ok(())
}

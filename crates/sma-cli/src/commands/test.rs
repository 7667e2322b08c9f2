//! `sma test`: drive the wire to goals with a policy or a baseline, and report.

use std::path::PathBuf;

use clap::Args;
use sma_model::ModelConfig;
use sma_rl::plant::Branch;
use sma_rl::policy::Policy;
use sma_session::evaluation::{ControllerKind, EvalOptions, Evaluation};

use crate::args::{NoiseArgs, PortArgs};
use crate::error::CliError;
use crate::observer::Watch;
use crate::output::write_json;

/// Test a controller: reach each initial strain through its history, then
/// drive the wire to each goal.
#[derive(Debug, Args)]
pub struct TestArgs {
    /// Test on an assembly of wires in simulation instead of the one wire:
    /// `pair` or `platform`. `--controller policy` (its policy file from
    /// `sma learn --assembly`) or `pid`; `--cases`, `--seed`,
    /// `--tolerance` (in degrees on each tilt for the platform), `--json`.
    #[arg(long, value_name = "NAME")]
    assembly: Option<String>,
    /// With `--assembly platform`: a goal tilt `θx,θy` in degrees (again
    /// for more; the cases cycle through them, each from a random initial
    /// state). One outside the reachable tilts is refused.
    #[arg(long, allow_negative_numbers = true, value_name = "X,Y")]
    tilt: Vec<crate::args::List>,
    /// With `--assembly platform`: test on a variant of the preset, an
    /// assembly key set to a value (`platform.rate_n_per_m=3000`; again
    /// for more; `docs/assemblies.md` lists the keys).
    #[arg(long, value_name = "KEY=VALUE")]
    assembly_set: Vec<String>,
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
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "LIST",
        conflicts_with = "chained"
    )]
    initial: Option<crate::args::List>,
    /// Run the goals one after the other, each from where the last ended,
    /// as a device runs them standalone (`sma run`): no holds to reach an
    /// initial strain, and the controller keeps what it knows of the wire
    /// (its reversals, the twin's state) from goal to goal. Listed
    /// `--goals` then run once each, in their order, unless `--cases`.
    #[arg(long)]
    chained: bool,
    /// History of each initial state.
    #[arg(long, value_enum, default_value_t = BranchArg::Both)]
    initial_branch: BranchArg,
    #[command(flatten)]
    sensor: crate::args::SensorArgs,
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
    /// states), s [default: the policy's, 15 for a baseline]. A fast
    /// policy's moves take their own time.
    #[arg(long, value_name = "S")]
    hold: Option<f64>,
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
    #[command(flatten)]
    live: crate::live::LiveArgs,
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
    ) + &report.measured_success_rate.map_or(String::new(), |r| {
        format!(
            "; by the position sensor {:.1} % within ±{} %",
            r * 100.0,
            tol_pct
        )
    })
}

impl From<ControllerArg> for ControllerKind {
    fn from(c: ControllerArg) -> Self {
        match c {
            ControllerArg::Policy => ControllerKind::Policy,
            ControllerArg::Table => ControllerKind::Table,
            ControllerArg::Pid => ControllerKind::Pid,
            ControllerArg::Inverse => ControllerKind::Inverse,
            ControllerArg::InverseOverdrive => ControllerKind::InverseOverdrive,
        }
    }
}

impl BranchArg {
    /// The branches it names.
    pub fn branches(self) -> Vec<Branch> {
        match self {
            BranchArg::Heating => vec![Branch::Heating],
            BranchArg::Cooling => vec![Branch::Cooling],
            BranchArg::Both => vec![Branch::Heating, Branch::Cooling],
        }
    }
}

/// The session's options from the flags.
fn options(args: &TestArgs) -> Result<EvalOptions, CliError> {
    let controller = ControllerKind::from(args.controller);
    let policy = controller
        .needs_policy()
        .then(|| Policy::load(&args.policy).map_err(|e| CliError::Usage(format!("--policy: {e}"))))
        .transpose()?;
    Ok(EvalOptions {
        policy,
        goals_pct: args.goals.as_ref().map(|g| g.0.clone()),
        initial_pct: args.initial.as_ref().map(|g| g.0.clone()),
        branches: args.initial_branch.branches(),
        tolerance_pct: args.tolerance,
        max_actions: args.max_actions,
        cases: args.cases,
        seed: args.seed,
        hold_s: args.hold,
        period_s: args.period,
        controller_model: args
            .controller_config
            .as_deref()
            .map(|path| crate::config::load(Some(path)))
            .transpose()?,
        trace: args.trace,
        chained: args.chained,
        ..EvalOptions::new(controller)
    })
}

/// Runs `sma test`.
pub fn run(cfg: &ModelConfig, cfg_given: bool, args: &TestArgs) -> Result<(), CliError> {
    if let Some(name) = &args.assembly {
        return assembly(name, args);
    }
    crate::atomic::check_flags(&[
        ("--json", args.json.as_deref()),
        ("--log", args.log.as_deref()),
    ])?;
    let noise = args.noise.noise()?;
    let source = args.port.source(cfg, noise)?;
    let evaluation = Evaluation::new(cfg, cfg_given, &source, options(args)?)?;
    if let Some(note) = evaluation.note() {
        eprintln!("{note}");
    }
    let host = evaluation.host;
    let given = args.sensor.map()?;
    let (map, origin) = match &given {
        Some(m) => (
            Some(m),
            format!(
                "--sensing {}",
                args.sensor
                    .sensing
                    .as_ref()
                    .map_or(String::new(), |p| p.display().to_string())
            ),
        ),
        None => (
            evaluation
                .policy()
                .and_then(|p| p.metadata.sensing.as_ref()),
            format!("the policy {}", args.policy.display()),
        ),
    };
    let mut plant = super::plant::open_sensed(
        &host,
        &args.port,
        evaluation.hold_s,
        noise,
        args.seed,
        args.sensor.sensor,
        map,
        &origin,
    )?;
    let planned = evaluation.cases.len();
    let bar = crate::observer::bar(planned as u64, args.quiet, "testing");
    let log = crate::log::open(
        args.log.as_deref(),
        &args.live,
        "test",
        Some(args.seed),
        cfg,
    )?;
    let mut watch = Watch::new(bar, log, cfg.wire.length_m * 1e3, evaluation.tolerance);
    let (report, error) = evaluation.run(&mut plant, &mut watch);
    let (log, log_error) = watch.finish();
    if let Some(mut log) = log {
        if let Some(device) = &report.device {
            log.attach(
                "device.json",
                "application/json",
                watch.last_t(),
                serde_json::to_vec(device).map_err(|e| CliError::Plant(e.to_string()))?,
            )?;
        }
        log.finish()?;
    }
    if let Some(e) = log_error {
        return Err(e);
    }
    // The report of what was done is written whatever ended the run.
    let failed = if report.report.failed_cases > 0 {
        format!(", {} failed on the plant", report.report.failed_cases)
    } else {
        String::new()
    };
    let of = if report.interrupted {
        format!(
            " (stopped after {} of {planned})",
            report.report.cases.len()
        )
    } else {
        String::new()
    };
    crate::outln!(
        "{}",
        summary_line(
            &report.report,
            evaluation.tolerance * 100.0,
            report.mean_abs_error_pct,
            &of,
            &failed
        )
    )?;
    if let Some(path) = &args.json {
        write_json(path, &report.to_json())?;
    }
    if let Some(e) = error {
        return Err(super::plant::plant_error(e));
    }
    if report.interrupted {
        return Err(CliError::Interrupted);
    }
    if let Some(first) = report.report.cases.iter().find_map(|c| c.error.as_deref()) {
        return Err(CliError::Plant(format!(
            "{} of {} cases failed on the plant (recorded as failed in the report); the first: {first}",
            report.report.failed_cases,
            report.report.cases.len()
        )));
    }
    Ok(())
}

fn assembly(name: &str, args: &TestArgs) -> Result<(), CliError> {
    use sma_session::assembly::{AssemblyController, AssemblyTest};
    super::assembly::check_simulated(name, &args.port)?;
    // The one wire's options, which an assembly's test does not take: each
    // is refused by name rather than ignored (its log and live view per
    // wire are not built yet).
    let single_wire = [
        ("--goals", args.goals.is_some()),
        ("--initial", args.initial.is_some()),
        ("--chained", args.chained),
        ("--initial-branch", args.initial_branch != BranchArg::Both),
        (
            "--sensor",
            args.sensor.sensor != sma_model::Sensor::Position,
        ),
        ("--sensing", args.sensor.sensing.is_some()),
        ("--max-actions", args.max_actions != 30),
        ("--hold", args.hold.is_some()),
        ("--period", args.period.is_some()),
        (
            "--noise-strain / --noise-temperature",
            args.noise.noise_strain != 0.0 || args.noise.noise_temperature != 0.0,
        ),
        ("--controller-config", args.controller_config.is_some()),
        ("--live", args.live.live.is_some()),
        ("--trace", args.trace),
    ];
    let takes = if super::assembly::is_platform(name) {
        "--policy, --controller policy|pid, --cases, --seed, --tolerance, --json, --log, --tilt, --assembly-set"
    } else {
        "--policy, --controller policy|pid, --cases, --seed, --tolerance, --json, --log"
    };
    super::assembly::refuse_single_wire(name, "test", &single_wire, takes)?;
    let controller = match args.controller {
        ControllerArg::Policy => AssemblyController::Policy,
        ControllerArg::Pid => AssemblyController::Pid,
        other => {
            return Err(CliError::Usage(format!(
                "--controller {} is not available with --assembly {name}: policy or pid",
                clap::ValueEnum::to_possible_value(&other)
                    .map_or("?".into(), |v| v.get_name().to_string())
            )));
        }
    };
    let platform = super::assembly::is_platform(name);
    if !platform && (!args.tilt.is_empty() || !args.assembly_set.is_empty()) {
        return Err(CliError::Usage(format!(
            "--tilt and --assembly-set are for --assembly platform, not --assembly {name}"
        )));
    }
    let opts = AssemblyTest {
        assembly: name.to_string(),
        cases: args.cases.unwrap_or(200),
        seed: args.seed,
        tolerance: args.tolerance.map(|t| if platform { t } else { t / 100.0 }),
    };
    let outputs = super::assembly::Outputs {
        out: None,
        json: args.json.as_deref(),
        log: args.log.as_deref(),
        quiet: args.quiet,
    };
    if !platform {
        return super::assembly::test(&opts, controller, &args.policy, outputs);
    }
    let mut tilts = Vec::new();
    for t in &args.tilt {
        match t.0[..] {
            [x, y] => tilts.push((x, y)),
            _ => {
                return Err(CliError::Usage(format!(
                    "--tilt {:?}: two angles θx,θy in degrees",
                    t.0
                )));
            }
        }
    }
    let mut set = Vec::new();
    for kv in &args.assembly_set {
        let parsed = kv
            .split_once('=')
            .and_then(|(k, v)| Some((k.trim().to_string(), v.trim().parse::<f64>().ok()?)));
        let Some(pair) = parsed else {
            return Err(CliError::Usage(format!(
                "--assembly-set {kv:?}: KEY=VALUE with a number"
            )));
        };
        set.push(pair);
    }
    super::assembly::test_platform(&opts, controller, &args.policy, &tilts, &set, outputs)
}

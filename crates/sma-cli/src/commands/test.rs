//! `sma test`: drive the wire to goals with a policy or a baseline, and report.

use std::io::IsTerminal;
use std::path::PathBuf;

use clap::Args;
use sma_model::ModelConfig;
use sma_rl::baselines::{Inverse, Pid};
use sma_rl::eval::{Controller, PolicyController, evaluate, grid_cases, random_cases};
use sma_rl::plant::Branch;
use sma_rl::policy::Policy;
use sma_rl::space::GOAL_RANGE;

use super::learn::{NoiseArgs, sim_plant, strains, tolerance};
use crate::error::CliError;
use crate::output::write_json;

/// Test a controller: reach each initial strain through its history, then
/// drive the wire to each goal.
#[derive(Debug, Args)]
pub struct TestArgs {
    /// The learned policy (for `--controller policy`).
    #[arg(long, default_value = "policy.json", value_name = "FILE")]
    policy: PathBuf,
    /// The controller.
    #[arg(long, value_enum, default_value_t = ControllerArg::Policy)]
    controller: ControllerArg,
    /// Goals, % strain (default: random in 0.1–3.2 %).
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        value_name = "LIST"
    )]
    goals: Option<Vec<f64>>,
    /// Initial strains, % (default: random in 0.1–3.2 %).
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        value_name = "LIST"
    )]
    initial: Option<Vec<f64>>,
    /// History of each initial state.
    #[arg(long, value_enum, default_value_t = BranchArg::Both)]
    initial_branch: BranchArg,
    /// Goal tolerance, ± % strain (default: the policy's, or 0.05).
    #[arg(long, allow_negative_numbers = true, value_name = "PCT")]
    tolerance: Option<f64>,
    /// Actions allowed per case.
    #[arg(long, default_value_t = 30, value_name = "N")]
    max_actions: u32,
    /// Number of random cases when goals or initial strains are not listed.
    #[arg(long, default_value_t = 500, value_name = "N")]
    cases: usize,
    /// Seed of the random cases and of the sensor noise.
    #[arg(long, default_value_t = 2, value_name = "S")]
    seed: u64,
    /// Duration of each action, s.
    #[arg(long, default_value_t = 15.0, value_name = "S")]
    hold: f64,
    #[command(flatten)]
    noise: NoiseArgs,
    /// Write the report as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// The model the inverse controller inverts (default: the plant's own,
    /// `--config`, the baseline's best case).
    #[arg(long, value_name = "FILE")]
    controller_config: Option<PathBuf>,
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
    /// The learned policy table.
    Policy,
    /// PI(D) on strain error with anti-windup.
    Pid,
    /// Inverse tanh + thermal model feed-forward with a feedback trim.
    Inverse,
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

/// Runs `sma test`.
pub fn run(cfg: &ModelConfig, args: &TestArgs) -> Result<(), CliError> {
    let policy = match args.controller {
        ControllerArg::Policy => Some(
            Policy::load(&args.policy).map_err(|e| CliError::Usage(format!("--policy: {e}")))?,
        ),
        _ => None,
    };
    let tol_pct = args
        .tolerance
        .or(policy.as_ref().map(|p| p.metadata.tolerance_pct))
        .unwrap_or(0.05);
    let tol = tolerance(tol_pct)?;
    if args.max_actions == 0 {
        return Err(CliError::Usage(
            "--max-actions 0: must be at least 1".into(),
        ));
    }
    let range = (0.0001, 0.0329);
    let goals = args
        .goals
        .as_deref()
        .map(|g| strains("--goals", g, range))
        .transpose()?;
    let initial = args
        .initial
        .as_deref()
        .map(|g| strains("--initial", g, range))
        .transpose()?;
    let branches: &[Branch] = match args.initial_branch {
        BranchArg::Heating => &[Branch::Heating],
        BranchArg::Cooling => &[Branch::Cooling],
        BranchArg::Both => &[Branch::Heating, Branch::Cooling],
    };
    let cases = match (&goals, &initial) {
        (Some(g), Some(i)) => grid_cases(g, i, branches),
        _ => {
            let mut c = random_cases(args.cases, GOAL_RANGE, branches, args.seed);
            for (k, case) in c.iter_mut().enumerate() {
                if let Some(g) = &goals {
                    case.goal = g[k % g.len()];
                }
                if let Some(i) = &initial {
                    case.initial = i[k % i.len()];
                }
            }
            c
        }
    };
    let mut plant = sim_plant(cfg, args.hold, args.noise.noise()?, args.seed)?;
    let mut pid;
    let mut inverse;
    let mut by_policy;
    let controller: &mut dyn Controller = match (&policy, args.controller) {
        (Some(p), _) => {
            by_policy = PolicyController::new(p);
            &mut by_policy
        }
        (None, ControllerArg::Pid) => {
            pid = Pid::new(cfg.supply.max_voltage_v);
            &mut pid
        }
        (None, _) => {
            let model = match &args.controller_config {
                Some(path) => crate::config::load(Some(path))?,
                None => *cfg,
            };
            inverse = Inverse::new(&model);
            &mut inverse
        }
    };
    let bar = (!args.quiet && std::io::stderr().is_terminal())
        .then(|| indicatif::ProgressBar::new(cases.len() as u64));
    let mut report = evaluate(
        &mut plant,
        controller,
        &cases,
        tol,
        args.max_actions,
        |done| {
            if let Some(b) = &bar {
                b.set_position(done as u64);
            }
        },
    )
    .map_err(|e| CliError::Usage(format!("--initial: {e}")))?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let mean_abs_err = report.cases.iter().map(|c| c.error_pct.abs()).sum::<f64>()
        / report.cases.len().max(1) as f64;
    println!(
        "{}: {:.1} % of {} cases within ±{} % strain; mean {:.2} actions (max {}), mean |error| {:.4} %, mean energy {:.1} J",
        report.controller,
        report.success_rate * 100.0,
        report.cases.len(),
        tol_pct,
        report.mean_actions,
        report.max_actions,
        mean_abs_err,
        report.mean_energy_j
    );
    if !args.trace {
        report.cases.iter_mut().for_each(|c| c.trace.clear());
    }
    if let Some(path) = &args.json {
        let value = serde_json::to_value(&report).map_err(|e| CliError::Plant(e.to_string()))?;
        write_json(path, &value)?;
    }
    Ok(())
}

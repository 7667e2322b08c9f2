//! `sma adapt`: one command from a new rig to a working policy.
//!
//! 1. **Record** the rig: first-order reversal curves (saturate, heat to a
//!    level, cool back in steps; and the same from the hot side), each hold
//!    sampled so the thermal transients are seen.
//! 2. **Fit** the model to everything recorded so far (`sma fit --model all`).
//! 3. **Learn** in simulation on the fitted wire (`sma learn`).
//! 4. **Test** on the rig: random goals chained one after the other, each
//!    from where the last ended (no rig time spent on resets), with the
//!    policy's closed loop.
//! 5. **Refit** from all rig data (the record and every test action), and
//!    learn and test again, until the rig test meets the target or the
//!    rig-time budget is spent. The best policy tested is the result.
//!
//! Rig time is the device's own clock during each phase on the rig (the
//! record, each test: holds and the link's latency between them); the
//! host's fitting and learning in between, with the wire at rest at 0 V,
//! is not counted. No hold starts that could end past `--budget-s`. Everything goes into
//! one MCAP log; a state file in the work directory makes the session
//! resumable after Ctrl-C (`--resume`).

mod rig;
mod session;

use rig::Rig;
use session::session;

use std::path::{Path, PathBuf};

use clap::{Args, Parser};
use serde::{Deserialize, Serialize};
use serde_json::json;
use sma_model::ModelConfig;
use sma_rl::policy::Policy;

use crate::args::PortArgs;
use crate::error::CliError;
use crate::log::Log;
use crate::output::write_json;

/// From a new rig to a working policy: record, fit, learn in simulation,
/// test on the rig, refit from all rig data, until the rig test meets the
/// target or the rig-time budget is spent.
///
/// Rig time is device time (the device's clock) spent on the rig: holds
/// and the link's latency between them, not the host's fitting and
/// learning in between (the wire rests at 0 V then); never more than
/// `--budget-s`. Progress shows rig time used, the budget, the iteration
/// and the success measured on the rig. Ctrl-C stops at the end of the
/// current hold with 0 V; `--resume` continues from the work directory
/// (`<out>.adapt/`), which keeps the record, the fits, the policies and the
/// state.
#[derive(Debug, Args)]
pub struct AdaptArgs {
    #[command(flatten)]
    port: PortArgs,
    /// Rig-time budget, device seconds.
    #[arg(long, default_value_t = 7200.0, value_name = "SECONDS")]
    budget_s: f64,
    /// Goal tolerance, ± % strain.
    #[arg(
        long,
        default_value_t = 0.05,
        allow_negative_numbers = true,
        value_name = "PCT"
    )]
    tolerance: f64,
    /// Where to write the policy (the best one tested on the rig).
    #[arg(long, default_value = "policy.json", value_name = "POLICY.json")]
    out: PathBuf,
    /// Write the summary as JSON.
    /// `--json` alone or `--json -`: to standard output, the one-line
    /// summary then on standard error.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
    /// Log every rig sample, goal and test case to MCAP.
    #[arg(long, value_name = "FILE.mcap")]
    log: Option<PathBuf>,
    /// No progress bars (the one-line reports stay).
    #[arg(long)]
    quiet: bool,
    /// Duration of each record hold (and of a reset), s. The learned
    /// policy makes fast moves, with the fitted wire's time constant.
    #[arg(long, default_value_t = 15.0, value_name = "S")]
    hold: f64,
    /// Longest sampling period within the record's holds, s. Each hold is
    /// sampled at 0.25, 0.5, 1, 2 … s after it starts (the thermal
    /// transient, for the time constant and the latent heat), then every
    /// this many seconds. Each sample is a request, and on a time-scaled
    /// virtual device the link's latency runs on its clock too, so finer
    /// sampling costs rig time there.
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    sample: f64,
    /// Rig test cases per iteration (chained goals).
    #[arg(long, default_value_t = 20, value_name = "N")]
    test_cases: usize,
    /// Success on the rig that ends the session, % of test cases within
    /// the tolerance.
    #[arg(long, default_value_t = 99.0, value_name = "PCT")]
    target: f64,
    /// Mean actions per case on the rig that ends the session (with
    /// `--target`).
    #[arg(long, default_value_t = 3.0, value_name = "N")]
    target_actions: f64,
    /// Episodes of each learning in simulation [default: `sma learn`'s].
    #[arg(long, value_name = "N")]
    episodes: Option<u64>,
    /// Most iterations of fit, learn and test.
    #[arg(long, default_value_t = 8, value_name = "N")]
    max_iterations: usize,
    /// Seed of learning and of the test goals.
    #[arg(long, default_value_t = 1, value_name = "S")]
    seed: u64,
    /// Continue the session kept in the work directory.
    #[arg(long)]
    resume: bool,
}

/// What one iteration did.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Iteration {
    iteration: usize,
    /// Rig time used when the iteration's test ended, s.
    rig_time_s: f64,
    cases: usize,
    success_rate: f64,
    mean_actions: f64,
    max_actions: u32,
    /// Wall time of the learning in simulation, s.
    learn_wall_s: f64,
    policy: String,
    fitted: String,
}

/// Everything a resumed session needs.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct State {
    version: u32,
    rig: String,
    tolerance_pct: f64,
    hold_s: f64,
    /// Device time at the first sample of the session, s.
    start_s: Option<f64>,
    /// Rig time used, s.
    rig_time_s: f64,
    /// Rig actions (holds of the policy, not record holds).
    rig_actions: u64,
    /// Holds of the record.
    record_holds: u64,
    recorded: bool,
    /// Every rig sample: t_s, voltage_v, temperature_c, strain (fraction).
    rows: Vec<[f64; 4]>,
    iterations: Vec<Iteration>,
}

const STATE_VERSION: u32 = 1;

/// The voltages of the record: first-order reversal curves over the power
/// range where wires transform. From the cold side: 0 V, then heat to a
/// level, then cool back through two levels below it; from the hot side:
/// the supply limit, cool to a level, heat back through two above it. Power
/// levels (`V²`) are spread over 30–95 % of the supply's power.
pub fn forc_plan(v_max: f64) -> Vec<f64> {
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

/// Learn's flags, parsed as `sma learn` would.
#[derive(Debug, Parser)]
struct LearnCli {
    #[command(flatten)]
    args: super::learn::LearnArgs,
}

fn work_dir(out: &Path) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "policy.json".into());
    out.with_file_name(format!("{name}.adapt"))
}

fn save_state(dir: &Path, state: &State) -> Result<(), CliError> {
    let text = serde_json::to_vec(state).expect("the state serializes");
    crate::atomic::write(&dir.join("state.json"), &text)
}

fn write_rows(path: &Path, rows: &[[f64; 4]], length_mm: f64) -> Result<(), CliError> {
    let mut text =
        String::from("t_s,voltage_v,temperature_c,strain_pct,length_mm,phase_fraction\n");
    for r in rows {
        text.push_str(&format!(
            "{},{},{:.6},{:.6},{:.6},\n",
            r[0],
            r[1],
            r[2],
            r[3] * 100.0,
            length_mm * (1.0 - r[3])
        ));
    }
    crate::atomic::write(path, text.as_bytes())
}

fn usage(msg: String) -> CliError {
    CliError::Usage(msg)
}

/// Runs `sma adapt`.
pub fn run(cfg: &ModelConfig, args: &AdaptArgs) -> Result<(), CliError> {
    if args.port.port.is_none() && args.port.rig.is_none() {
        return Err(usage(
            "sma adapt needs a rig: --port DEV (a device, `sma virtual-daq` for a virtual one) \
             or --rig PRESET (a preset wire in this process)"
                .into(),
        ));
    }
    if !(args.budget_s.is_finite() && args.budget_s > 0.0 && args.budget_s <= 1e7) {
        return Err(usage(format!(
            "--budget-s {}: must be above 0 and at most 1e7 device seconds",
            args.budget_s
        )));
    }
    let tol = super::learn::tolerance(args.tolerance)?;
    for (flag, v) in [("--hold", args.hold), ("--sample", args.sample)] {
        if !(v.is_finite() && v > 0.0 && v <= 3600.0) {
            return Err(usage(format!(
                "{flag} {v}: must be above 0 and at most 3600 s"
            )));
        }
    }
    if args.sample > args.hold {
        return Err(usage(format!(
            "--sample {} is longer than --hold {}: a hold is sampled at least once",
            args.sample, args.hold
        )));
    }
    if !(1..=10_000).contains(&args.test_cases) {
        return Err(usage(format!(
            "--test-cases {}: must be 1 to 10000",
            args.test_cases
        )));
    }
    if !(args.target > 0.0 && args.target <= 100.0) {
        return Err(usage(format!(
            "--target {}: must be a percentage above 0",
            args.target
        )));
    }
    crate::atomic::check_flags(&[
        ("--out", Some(args.out.as_path())),
        ("--json", args.json.as_deref()),
        ("--log", args.log.as_deref()),
    ])?;
    let dir = work_dir(&args.out);
    let rig_name = args
        .port
        .port
        .clone()
        .or_else(|| args.port.rig.map(|r| format!("--rig {}", r.name())))
        .unwrap_or_default();
    let mut state = if args.resume {
        let path = dir.join("state.json");
        let bytes = crate::readlog::read_bounded(&path, 1 << 30, "adapt state").map_err(|m| {
            usage(format!(
                "--resume: {m} (no session to resume in {})",
                dir.display()
            ))
        })?;
        let s: State = serde_json::from_slice(&bytes)
            .map_err(|e| usage(format!("--resume: {}: {e}", path.display())))?;
        if s.version != STATE_VERSION {
            return Err(usage(format!(
                "--resume: {} is of version {}, this sma writes {STATE_VERSION}",
                path.display(),
                s.version
            )));
        }
        if (s.tolerance_pct - args.tolerance).abs() > 1e-12 || (s.hold_s - args.hold).abs() > 1e-12
        {
            return Err(usage(format!(
                "--resume: the session was started with --tolerance {} --hold {}; pass the same",
                s.tolerance_pct, s.hold_s
            )));
        }
        s
    } else {
        if dir.join("state.json").exists() {
            return Err(usage(format!(
                "{} holds an earlier session: --resume to continue it, or remove the directory",
                dir.display()
            )));
        }
        State {
            version: STATE_VERSION,
            rig: rig_name.clone(),
            tolerance_pct: args.tolerance,
            hold_s: args.hold,
            start_s: None,
            rig_time_s: 0.0,
            rig_actions: 0,
            record_holds: 0,
            recorded: false,
            rows: Vec::new(),
            iterations: Vec::new(),
        }
    };
    let record_s = forc_plan(cfg.supply.max_voltage_v).len() as f64 * args.hold;
    if !state.recorded && record_s > args.budget_s {
        return Err(usage(format!(
            "--budget-s {}: the record alone takes {record_s:.0} s of rig time",
            args.budget_s
        )));
    }
    std::fs::create_dir_all(&dir).map_err(|e| CliError::io(dir.display().to_string(), e))?;
    let plant = super::plant::open(cfg, &args.port, args.hold, Default::default(), args.seed)?;
    let log = args
        .log
        .as_deref()
        .map(|p| Log::create(p, "adapt", Some(args.seed), cfg))
        .transpose()?;
    let bar = crate::observer::bar(args.budget_s as u64, args.quiet, "rig s");
    let length_mm = cfg.wire.length_m * 1e3;
    let mut rig = Rig {
        plant,
        state: &mut state,
        budget_s: args.budget_s,
        log,
        length_mm,
        bar,
        spent: false,
        anchor: None,
    };
    let outcome = session(cfg, args, &dir, &mut rig, tol);
    rig.plant.rest();
    let bar = rig.bar.take();
    let log = rig.log.take();
    drop(rig);
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    save_state(&dir, &state)?;
    let best = best_iteration(&state.iterations);
    if let Some(b) = best {
        let text = std::fs::read(&b.policy).map_err(|e| CliError::io(b.policy.clone(), e))?;
        crate::atomic::write(&args.out, &text)?;
    }
    let summary = json!({
        "rig": state.rig,
        "rig_time_s": state.rig_time_s,
        "budget_s": args.budget_s,
        "rig_actions": state.rig_actions,
        "record_holds": state.record_holds,
        "iterations": state.iterations.len(),
        "rig_success_rate": best.map(|b| b.success_rate),
        "rig_mean_actions": best.map(|b| b.mean_actions),
        "rig_max_actions": best.map(|b| b.max_actions),
        "best_iteration": best.map(|b| b.iteration),
        "tolerance_pct": args.tolerance,
        "target_pct": args.target,
        "target_actions": args.target_actions,
        "met_target": best.is_some_and(|b| meets(b, args)),
        "interrupted": matches!(outcome, Err(CliError::Interrupted)),
        "history": state.iterations,
        "policy": best.map(|_| args.out.display().to_string()),
    });
    if let Some(log) = log {
        let mut log = log;
        if let Some(b) = best {
            if let Ok(bytes) = std::fs::read(&b.policy) {
                let _ = log.attach("policy.json", "application/json", state.rig_time_s, bytes);
            }
        }
        log.finish()?;
    }
    if let Some(path) = &args.json {
        write_json(path, &summary)?;
    }
    match best {
        Some(b) => crate::outln!(
            "adapt: {} iteration(s), {:.0} of {:.0} s of rig time ({} actions, {} record holds); \
             best: iteration {}, {:.1} % of {} rig cases within ±{} % (mean {:.2} actions, max {}){}; policy → {}",
            state.iterations.len(),
            state.rig_time_s,
            args.budget_s,
            state.rig_actions,
            state.record_holds,
            b.iteration,
            b.success_rate * 100.0,
            b.cases,
            args.tolerance,
            b.mean_actions,
            b.max_actions,
            if meets(b, args) {
                ""
            } else {
                ", below the target"
            },
            args.out.display()
        )?,
        None => eprintln!(
            "adapt: no policy was tested on the rig ({:.0} of {:.0} s of rig time used); nothing written to {}",
            state.rig_time_s,
            args.budget_s,
            args.out.display()
        ),
    }
    match outcome {
        Ok(()) if best.is_none() => Err(CliError::Usage(format!(
            "--budget-s {}: too small to test a policy on the rig after the record",
            args.budget_s
        ))),
        other => other,
    }
}

fn meets(b: &Iteration, args: &AdaptArgs) -> bool {
    b.success_rate * 100.0 >= args.target - 1e-9 && b.mean_actions <= args.target_actions + 1e-9
}

/// The durations a record's hold of `hold_s` is cut into: samples at
/// 0.25, 0.5, 1, 2 … s (doubling while below `longest_s`), then every
/// `longest_s`, the last at the hold's end.
fn sample_steps(hold_s: f64, longest_s: f64) -> Vec<f64> {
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

fn best_iteration(its: &[Iteration]) -> Option<&Iteration> {
    its.iter().max_by(|a, b| {
        (a.success_rate, -a.mean_actions)
            .partial_cmp(&(b.success_rate, -b.mean_actions))
            .unwrap_or(std::cmp::Ordering::Equal)
    })
}

fn goal_range(policy: &Policy) -> (f64, f64) {
    let g = &policy.goal_nodes;
    match (g.first(), g.last()) {
        (Some(&a), Some(&b)) if b > a => (a, b),
        _ => sma_rl::space::GOAL_RANGE,
    }
}

#[cfg(test)]
mod tests {
    use super::sample_steps;

    #[test]
    fn a_hold_is_sampled_densely_at_its_start_then_every_longest_period() {
        let at = |steps: Vec<f64>| {
            let mut t = 0.0;
            steps
                .into_iter()
                .map(|d| {
                    t += d;
                    t
                })
                .collect::<Vec<f64>>()
        };
        assert_eq!(
            at(sample_steps(15.0, 5.0)),
            [0.25, 0.5, 1.0, 2.0, 4.0, 9.0, 14.0, 15.0]
        );
        assert_eq!(
            at(sample_steps(15.0, 15.0)),
            [0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 15.0]
        );
        assert_eq!(at(sample_steps(2.0, 1.0)), [0.25, 0.5, 1.5, 2.0]);
        assert_eq!(at(sample_steps(0.1, 0.1)), [0.1]);
    }
}

//! `sma learn`: goal-conditioned Sarsa on the simulated wire.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use serde_json::json;
use sma_model::ModelConfig;
use sma_rl::eval::{PolicyController, evaluate_until};
use sma_rl::learn::{Algorithm, Schedule, Start};
use sma_rl::plant::SensorNoise;
use sma_rl::policy::encode_checkpoint;
use sma_rl::space::Space;
use sma_session::learning::{LearnOptions, Learning, default_cases, default_episodes};

use super::plant::AnyPlant;
use crate::args::{NoiseArgs, PortArgs};
use crate::error::CliError;
use crate::log::Log;
use crate::observer::{Watch, bar};
use crate::output::write_json;

/// Learn a policy that brings the wire to any goal strain.
#[derive(Debug, Args)]
pub struct LearnArgs {
    /// Goals to learn, % strain, pursued in turn (default: any goal in
    /// 0.1–3.2 %, narrowed to what the wire reaches on both branches).
    #[arg(long, allow_negative_numbers = true, value_name = "LIST")]
    goals: Option<crate::args::List>,
    /// Episodes [default: 1,000,000 on the simulated wire (about 5 s), 100
    /// on a device (the thesis' run)].
    #[arg(long, value_name = "N")]
    episodes: Option<u64>,
    /// Actions after which an episode gives up (thesis: 30).
    #[arg(long, default_value_t = 30, value_name = "N")]
    max_actions: u32,
    /// Goal tolerance, ± % strain.
    #[arg(
        long,
        default_value_t = 0.05,
        allow_negative_numbers = true,
        value_name = "PCT"
    )]
    tolerance: f64,
    /// Learning space: the second state dimension is the last voltage or the
    /// measured temperature.
    #[arg(long, value_enum, default_value_t = SpaceArg::VoltageStrain)]
    space: SpaceArg,
    /// Update rule for the pursued goal (other goals always learn off-policy).
    #[arg(long, value_enum, default_value_t = AlgorithmArg::Sarsa)]
    algorithm: AlgorithmArg,
    /// Seed of every random choice; the same seed gives the same policy file.
    #[arg(long, default_value_t = 1, value_name = "S")]
    seed: u64,
    /// Start from a learned policy (JSON) or a checkpoint.
    #[arg(long, value_name = "FILE")]
    init: Option<PathBuf>,
    /// Where to write the policy.
    #[arg(long, default_value = "policy.json", value_name = "POLICY.json")]
    out: PathBuf,
    /// Also save the full Q table here, for warm starts.
    #[arg(long, value_name = "FILE")]
    checkpoint: Option<PathBuf>,
    /// Write the summary as JSON.
    /// `--json` alone or `--json -`: to standard output, the one-line
    /// summary then on standard error.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
    /// Log the session (samples, actions, episodes, goals, policy) to MCAP.
    #[arg(long, value_name = "FILE.mcap")]
    log: Option<PathBuf>,
    /// Continue an interrupted run from its checkpoint: it runs what is left
    /// of `--episodes` (the episode count and ε schedule continue) and
    /// refuses flags that differ from the run that wrote the checkpoint
    /// (seed, hold, goals, tolerance, …) or a checkpoint whose CRC fails.
    #[arg(long, value_name = "CHECKPOINT")]
    resume: Option<PathBuf>,
    /// Step size η.
    #[arg(long, default_value_t = 0.5, value_name = "ETA")]
    eta: f64,
    /// Discount γ.
    #[arg(long, default_value_t = 0.9, value_name = "GAMMA")]
    gamma: f64,
    /// ε schedule, `EPISODE:EPSILON,...` from episode 1, or `table1` (thesis Table 1).
    #[arg(long, default_value = "table1", value_name = "SPEC")]
    schedule: String,
    /// How episodes start: a random strain on a random branch, or where the last ended.
    #[arg(long, value_enum, default_value_t = StartArg::Random)]
    start: StartArg,
    /// Neighbours along strain averaged when exporting the table (1 = 1-NN).
    #[arg(long, default_value_t = 1, value_name = "K")]
    knn: usize,
    /// Plain actions: hold each voltage S seconds, as the thesis (15).
    /// Without it, each action is a fast move: the supply limit (or 0 V)
    /// until the wire is at the chosen voltage's steady state, then that
    /// voltage for --dwell (docs/learning.md, "Fast moves").
    #[arg(long, value_name = "S")]
    hold: Option<f64>,
    /// The hold after a fast move's forcing, s [default: 0.55 × the wire's
    /// thermal time constant, 0.50 s for the default wire].
    #[arg(long, value_name = "S", conflicts_with = "hold")]
    dwell: Option<f64>,
    #[command(flatten)]
    noise: NoiseArgs,
    /// Held-out evaluation cases after learning (0: none) [default: 500 simulated, 20 on a device].
    #[arg(long, value_name = "N")]
    eval_cases: Option<usize>,
    #[command(flatten)]
    port: PortArgs,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

impl LearnArgs {
    /// The plain action period: `--hold`, else the thesis' 15 s (a fast
    /// policy's saturating holds and the resets of a rig).
    pub fn hold_s(&self) -> f64 {
        self.hold.unwrap_or(DEFAULT_HOLD_S)
    }
}

/// The thesis' action period, s.
pub const DEFAULT_HOLD_S: f64 = 15.0;

/// `--space`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SpaceArg {
    /// State: strain and last voltage (thesis Ch. VII).
    VoltageStrain,
    /// State: strain and measured temperature (thesis Ch. VI).
    TemperatureStrain,
}

/// `--algorithm`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AlgorithmArg {
    /// Sarsa (Eq. 6).
    Sarsa,
    /// Q-learning (Eq. 4).
    QLearning,
}

/// `--start`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StartArg {
    /// Random strain on a random branch.
    Random,
    /// Where the previous episode ended.
    Continue,
}

pub use sma_session::learning::{MAX_CASES, tolerance};

/// What the plant of a session reaches on both branches, asked before the
/// session starts: the simulated wire's or the `--rig` preset's (a plant
/// made only to ask); `None` for a device, which does not say.
pub fn reachable(
    cfg: &ModelConfig,
    port: &PortArgs,
    hold_s: f64,
    noise: SensorNoise,
    seed: u64,
) -> Result<Option<(f64, f64)>, CliError> {
    let source = port.source(cfg, noise)?;
    sma_session::learning::hold(hold_s)?;
    sma_session::plant::reachable(cfg, &source, hold_s, seed).map_err(super::plant::open_error)
}

/// Where an interrupted run saves its checkpoint without `--checkpoint`:
/// `--out` with the extension `.ckpt` (`--out` plus `.ckpt` if that is
/// `--out` itself).
fn default_checkpoint(out: &Path) -> PathBuf {
    let p = out.with_extension("ckpt");
    if p == out {
        PathBuf::from(format!("{}.ckpt", out.display()))
    } else {
        p
    }
}

/// The flags that shape a run, as a checkpoint records them; a resume
/// refuses a checkpoint whose values differ (`--episodes` excepted: a
/// resume may extend a run).
fn run_params(args: &LearnArgs, episodes: u64) -> std::collections::BTreeMap<String, String> {
    let goals = args.goals.as_ref().map_or("any".to_string(), |g| {
        g.iter().map(f64::to_string).collect::<Vec<_>>().join(",")
    });
    [
        ("--episodes", episodes.to_string()),
        ("--seed", args.seed.to_string()),
        (
            "--hold",
            args.hold.map_or("fast".to_string(), |h| h.to_string()),
        ),
        (
            "--dwell",
            args.dwell.map_or("default".to_string(), |d| d.to_string()),
        ),
        ("--goals", goals),
        ("--tolerance", args.tolerance.to_string()),
        ("--max-actions", args.max_actions.to_string()),
        ("--space", format!("{:?}", args.space)),
        ("--algorithm", format!("{:?}", args.algorithm)),
        ("--eta", args.eta.to_string()),
        ("--gamma", args.gamma.to_string()),
        ("--schedule", args.schedule.clone()),
        ("--start", format!("{:?}", args.start)),
        ("--knn", args.knn.to_string()),
        ("--noise-strain", args.noise.noise_strain.to_string()),
        (
            "--noise-temperature",
            args.noise.noise_temperature.to_string(),
        ),
        (
            "--port",
            if args.port.port.is_some() {
                "a device".into()
            } else {
                "none (the simulated wire)".into()
            },
        ),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

impl LearnArgs {
    /// The session's options from the flags (checked by the session).
    fn options(&self) -> Result<LearnOptions, CliError> {
        let device = self.port.port.is_some();
        let schedule = Schedule::parse(&self.schedule)
            .map_err(|e| CliError::Usage(format!("--schedule: {e}")))?;
        Ok(LearnOptions {
            episodes: self.episodes.unwrap_or(default_episodes(device)),
            max_actions: self.max_actions,
            tolerance_pct: self.tolerance,
            goals_pct: self.goals.clone().map(|l| l.0),
            space: match self.space {
                SpaceArg::VoltageStrain => Space::VoltageStrain,
                SpaceArg::TemperatureStrain => Space::TemperatureStrain,
            },
            algorithm: match self.algorithm {
                AlgorithmArg::Sarsa => Algorithm::Sarsa,
                AlgorithmArg::QLearning => Algorithm::QLearning,
            },
            seed: self.seed,
            eta: self.eta,
            gamma: self.gamma,
            schedule,
            start: match self.start {
                StartArg::Random => Start::Random,
                StartArg::Continue => Start::Continue,
            },
            knn: self.knn,
            hold_s: self.hold_s(),
            fast: self.hold.is_none(),
            dwell_s: self.dwell,
        })
    }
}

/// Runs `sma learn`.
pub fn run(cfg: &ModelConfig, args: &LearnArgs) -> Result<(), CliError> {
    let options = args.options()?;
    options.config()?;
    let eval_cases = sma_session::learning::cases(
        args.eval_cases
            .unwrap_or(default_cases(args.port.port.is_some())),
        true,
    )
    .map_err(|_| {
        CliError::Usage(format!(
            "--eval-cases {}: must be 0 (no evaluation) to {MAX_CASES}",
            args.eval_cases.unwrap_or_default()
        ))
    })?;
    let noise = args.noise.noise()?;
    let tol = tolerance(args.tolerance)?;
    let episodes = options.episodes;
    // The goals this wire reaches on both branches: the default range
    // narrowed to them, a --goals list checked against them.
    let reach = reachable(cfg, &args.port, args.hold_s(), noise, args.seed)?;
    let mut learning = Learning::new(cfg, options, reach)?;
    // Every output is checked before the first episode: an unwritable or
    // clashing path fails now, not after hours of learning.
    let default_checkpoint = default_checkpoint(&args.out);
    let checkpoint_path = args.checkpoint.clone().unwrap_or(default_checkpoint);
    let checkpoint_flag = if args.checkpoint.is_some() {
        "--checkpoint"
    } else {
        "the checkpoint saved on interruption (--out with .ckpt)"
    };
    let mut outputs: Vec<(&str, &Path)> =
        vec![("--out", &args.out), (checkpoint_flag, &checkpoint_path)];
    if let Some(p) = &args.log {
        outputs.push(("--log", p));
    }
    if let Some(p) = &args.json {
        outputs.push(("--json", p));
    }
    crate::atomic::check_outputs(&outputs)?;
    for (flag, input) in [("--resume", &args.resume), ("--init", &args.init)] {
        let Some(input) = input else { continue };
        for (out_flag, out) in outputs.iter().filter(|(f, _)| *f != checkpoint_flag) {
            if crate::atomic::same_file(input, out) {
                return Err(CliError::Usage(format!(
                    "{flag} {} and {out_flag} name the same file; it would be overwritten",
                    input.display()
                )));
            }
        }
    }
    let run_params = run_params(args, episodes);
    match (&args.resume, &args.init) {
        (Some(_), Some(_)) => {
            return Err(CliError::Usage(
                "--resume and --init cannot be used together".into(),
            ));
        }
        (Some(path), None) => learning.resume(cfg, path, &run_params, "--episodes")?,
        (None, Some(path)) => learning.warm_start(path)?,
        (None, None) => {}
    }
    let mut plant = super::plant::open(cfg, &args.port, args.hold_s(), noise, args.seed)?;
    let learned_on = super::plant::describe(cfg, &args.port);
    let log = args
        .log
        .as_deref()
        .map(|p| Log::create(p, "learn", Some(args.seed), cfg))
        .transpose()?;

    let begin = Instant::now();
    let mut progress = Watch::new(
        bar(learning.run.episodes, args.quiet, "learning"),
        log,
        cfg.wire.length_m * 1e3,
        tol,
    );
    let (outcome, plant_error) = learning.run(&mut plant, &mut progress);
    // 0 V while the results are saved (a device would otherwise keep the
    // last action's voltage with nobody feeding its watchdog).
    plant.rest();
    let (mut log, log_error) = progress.finish();
    let last_t = progress.last_t();
    let learn_s = begin.elapsed().as_secs_f64();
    // Whatever happened, keep what was learned: policy, checkpoint and log.
    let failure: Option<CliError> = match plant_error {
        Some(e) => Some(super::plant::plant_error(e)),
        None => log_error,
    };
    let metadata = learning.metadata(cfg, &outcome);
    let episodes_done = metadata.episodes;
    let goal_range = learning.goal_range;
    let interrupted = outcome.interrupted || failure.is_some();
    let policy = learning.policy(metadata.clone());
    // Both are attempted even if one fails (a full disk must not cost the
    // checkpoint too); each write leaves its old file intact on failure.
    let saved_policy = policy
        .to_json()
        .map_err(|e| CliError::Plant(e.to_string()))
        .and_then(|text| crate::atomic::write(&args.out, text.as_bytes()));
    let checkpoint = match (&args.checkpoint, interrupted) {
        (Some(path), _) => Some(path.clone()),
        (None, true) => Some(checkpoint_path.clone()),
        (None, false) => None,
    };
    let saved_checkpoint = match &checkpoint {
        Some(path) => encode_checkpoint(&learning.table, &metadata, &run_params)
            .map_err(|e| CliError::Plant(e.to_string()))
            .and_then(|bytes| crate::atomic::write(path, &bytes)),
        None => Ok(()),
    };
    saved_policy?;
    saved_checkpoint?;
    let device = super::plant::device_json(&plant);
    if let Some(log) = &mut log {
        let text = serde_json::to_vec(&policy).map_err(|e| CliError::Plant(e.to_string()))?;
        log.attach("policy.json", "application/json", last_t, text)?;
        if let Some(device) = &device {
            log.attach(
                "device.json",
                "application/json",
                last_t,
                device.to_string().into_bytes(),
            )?;
        }
    }
    // The summary: written also for a run that stopped early (then without
    // the held-out evaluation, or with the part of it that ran).
    let summary = |report: Option<&sma_rl::eval::Report>, wall_s: f64, stopped: bool| {
        let mut v = json!({
            "episodes": outcome.episodes,
            "episodes_total": episodes_done,
            "successful_episodes": outcome.successes,
            "plant_actions": outcome.plant_actions,
            "reset_actions": outcome.reset_actions,
            "q_updates": outcome.updates,
            "learn_s": learn_s,
            "wall_s": wall_s,
            "tolerance_pct": args.tolerance,
            "space": learning.options.space.name(),
            "moves": if learning.run.fast.is_some() { "fast" } else { "plain" },
            "hold_s": learning.options.hold_s,
            "dwell_s": learning.run.fast.map(|f| f.dwell_s),
            "algorithm": learning.run.algorithm.name(),
            "seed": args.seed,
            "policy": args.out.display().to_string(),
            "plant": learned_on,
            "hysteresis": if args.port.port.is_none() && args.port.rig.is_none() {
                json!(cfg.learner_model())
            } else {
                json!(null)
            },
            "checkpoint": checkpoint.as_ref().map(|p| p.display().to_string()),
            "interrupted": stopped,
            "goal_range_pct": goal_range.range_pct(),
            "narrowed": goal_range.narrowed(),
        });
        if let Some(device) = &device {
            v["device"] = device.clone();
        }
        if let Some(r) = report {
            v["eval_success_rate"] = json!(r.success_rate);
            v["eval_mean_settle_s"] = json!(r.mean_settle_s);
            v["eval_p95_settle_s"] = json!(r.p95_settle_s);
            v["eval_max_settle_s"] = json!(r.max_settle_s);
            v["eval_mean_settle_ratio"] = json!(r.mean_settle_ratio);
            v["eval_max_peak_temperature_c"] = json!(r.max_peak_temperature_c);
            v["eval_mean_energy_j"] = json!(r.mean_energy_j);
            v["eval_mean_actions"] = json!(r.mean_actions);
            v["eval_max_actions"] = json!(r.max_actions);
            v["eval_cases"] = json!(r.cases.len());
            v["eval_failed_cases"] = json!(r.failed_cases);
        }
        v
    };
    if interrupted {
        if let Some(log) = log {
            log.finish()?;
        }
        if let Some(path) = &args.json {
            write_json(path, &summary(None, begin.elapsed().as_secs_f64(), true))?;
        }
        eprintln!(
            "stopped after {episodes_done} episodes; policy → {}, checkpoint → {}",
            args.out.display(),
            checkpoint
                .as_ref()
                .map_or("-".into(), |p| p.display().to_string())
        );
        return Err(failure.unwrap_or(CliError::Interrupted));
    }
    // Held-out evaluation: goals and initial strains the learner did not pick,
    // on both branches, from another seed. On the simulated wire the
    // evaluation gets a fresh one; a device is the same rig, evaluated where
    // learning left it.
    let mut fresh;
    let eval_plant: &mut AnyPlant = if plant.is_device() {
        &mut plant
    } else {
        fresh = AnyPlant::model(cfg, args.hold_s(), noise, args.seed.wrapping_add(1))
            .map_err(super::plant::open_error)?;
        &mut fresh
    };
    // Inside the learned range and what the evaluation's wire reaches (the
    // model's, after learning on a --rig preset); the goals learned were
    // checked against the wire they were learned on.
    let cases = learning.held_out_cases(&*eval_plant, eval_cases)?;
    let mut controller = PolicyController::new(&policy);
    // No bar, no log: the log is the learning's; the stop flag and the
    // failed-case rules of `sma test` hold.
    let mut watch = Watch::new(None, None, cfg.wire.length_m * 1e3, tol);
    let (report, eval_error) =
        evaluate_until(eval_plant, &mut controller, &cases, tol, 30, &mut watch);
    eval_plant.rest();
    if let Some(log) = log {
        log.finish()?;
    }
    let wall_s = begin.elapsed().as_secs_f64();
    let eval_stopped = eval_error.is_some() || report.cases.len() < cases.len();
    if eval_stopped {
        if let Some(path) = &args.json {
            write_json(path, &summary(Some(&report), wall_s, true))?;
        }
        eprintln!(
            "learned {} episodes; policy → {}; held-out evaluation stopped after {} of {} cases",
            outcome.episodes,
            args.out.display(),
            report.cases.len(),
            cases.len()
        );
        return Err(eval_error.map_or(CliError::Interrupted, super::plant::plant_error));
    }

    let evaluation = if report.cases.is_empty() {
        "no held-out evaluation (--eval-cases 0)".to_string()
    } else {
        let secs = |x: Option<f64>| x.map_or("–".to_string(), |s| format!("{s:.2} s"));
        format!(
            "held-out evaluation: settles in {} mean (p95 {}), {:.1} % of {} cases within ±{} % (mean {:.2} actions, max {})",
            secs(report.mean_settle_s),
            secs(report.p95_settle_s),
            report.success_rate * 100.0,
            report.cases.len(),
            args.tolerance,
            report.mean_actions,
            report.max_actions,
        )
    };
    // With --goals the range is only that of the evaluation's initial
    // strains; the goals themselves were checked.
    let narrowed = goal_range
        .note("goals")
        .filter(|_| learning.run.goals.is_none())
        .map_or(String::new(), |n| format!("{n}; "));
    crate::outln!(
        "learned {} episodes ({} successful) on {learned_on} with {} plant actions (+{} holds to reach initial states) in {:.2} s; \
         {narrowed}{evaluation}; policy → {}",
        outcome.episodes,
        outcome.successes,
        outcome.plant_actions,
        outcome.reset_actions,
        learn_s,
        args.out.display(),
    )?;
    if let Some(path) = &args.json {
        write_json(path, &summary(Some(&report), wall_s, false))?;
    }
    Ok(())
}

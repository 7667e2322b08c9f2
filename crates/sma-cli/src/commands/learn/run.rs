//! Running `sma learn`: the parameters resolved (a resume's from its
//! checkpoint), the session, what it saves, the held-out evaluation and
//! the report.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::json;
use sma_model::ModelConfig;
use sma_rl::eval::{PolicyController, Report, evaluate_until};
use sma_rl::learn::LearnOutcome;
use sma_rl::plant::SensorNoise;
use sma_rl::policy::{Policy, encode_checkpoint};
use sma_session::learning::{
    Learning, MAX_CASES, Param, PlantKind, Resume, RunParams, cases, default_cases,
};

use super::{LearnArgs, default_checkpoint, reachable, tolerance};
use crate::args::PortArgs;
use crate::commands::plant::{self, AnyPlant};
use crate::error::CliError;
use crate::log::Log;
use crate::observer::{Watch, bar};
use crate::output::write_json;

/// A run of `sma learn` with its parameters resolved: the flags', or on a
/// resume the checkpoint's.
struct Setup {
    cfg: ModelConfig,
    params: RunParams,
    /// The plant: `--port`, or the `--rig` of the flags or the checkpoint.
    port: PortArgs,
    noise: SensorNoise,
    /// Goal tolerance, fraction.
    tolerance: f64,
    eval_cases: usize,
    /// Where a checkpoint goes, and what named it.
    checkpoint: (PathBuf, &'static str),
}

impl Setup {
    fn seed(&self) -> u64 {
        self.params.options.seed
    }

    fn hold_s(&self) -> f64 {
        self.params.options.hold_s
    }
}

/// Every output, checked before the first episode: an unwritable or
/// clashing path fails now, not after hours of learning. Returns where a
/// checkpoint goes and what named it.
fn check_outputs(args: &LearnArgs) -> Result<(PathBuf, &'static str), CliError> {
    let checkpoint_path = args
        .checkpoint
        .clone()
        .unwrap_or_else(|| default_checkpoint(&args.out));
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
    Ok((checkpoint_path, checkpoint_flag))
}

/// Checks the flags and the outputs and sets up the session: fresh,
/// warm-started, or resumed with the checkpoint's parameters and table.
fn setup(cfg: &ModelConfig, args: &LearnArgs) -> Result<(Setup, Learning), CliError> {
    let requested = args.requested()?;
    requested.options.config()?;
    args.noise.noise()?;
    let checkpoint = check_outputs(args)?;
    let resume = match (&args.resume, &args.init) {
        (Some(_), Some(_)) => {
            return Err(CliError::Usage(
                "--resume and --init cannot be used together".into(),
            ));
        }
        (Some(path), None) => Some(Resume::read(path)?),
        (None, _) => None,
    };
    let (cfg, params) = match &resume {
        Some(r) => (
            r.model(args.given.contains(&Param::Config).then_some(cfg))?,
            r.params(&requested, &args.given)?,
        ),
        None => (*cfg, requested),
    };
    let device = params.plant == PlantKind::Device;
    let eval_cases =
        cases(args.eval_cases.unwrap_or(default_cases(device)), true).map_err(|_| {
            CliError::Usage(format!(
                "--eval-cases {}: must be 0 (no evaluation) to {MAX_CASES}",
                args.eval_cases.unwrap_or_default()
            ))
        })?;
    let mut port = args.port.clone();
    if let PlantKind::Rig(preset) = params.plant {
        port.rig = Some(preset);
    }
    let noise = params.noise();
    let o = &params.options;
    // The goals this wire reaches on both branches: the default range
    // narrowed to them, a --goals list checked against them.
    let reach = reachable(&cfg, &port, o.hold_s, noise, o.seed)?;
    let mut learning = Learning::new(&cfg, o.clone(), reach)?;
    match (resume, &args.init) {
        (Some(r), _) => learning.resume(&cfg, r)?,
        (None, Some(path)) => learning.warm_start(path)?,
        (None, None) => {}
    }
    let setup = Setup {
        tolerance: tolerance(o.tolerance_pct)?,
        cfg,
        params,
        port,
        noise,
        eval_cases,
        checkpoint,
    };
    Ok((setup, learning))
}

/// What a learning run ended with, saved: the policy and, when asked or
/// interrupted, the checkpoint.
struct Learned {
    outcome: LearnOutcome,
    policy: Policy,
    learn_s: f64,
    interrupted: bool,
    /// What ended the run early, if a plant or log error did.
    failure: Option<CliError>,
    checkpoint: Option<PathBuf>,
    device: Option<serde_json::Value>,
    log: Option<Log>,
}

/// Learns, then saves what was learned whatever ended the run: policy,
/// checkpoint and log.
fn learn(
    setup: &Setup,
    args: &LearnArgs,
    learning: &mut Learning,
    plant: &mut AnyPlant,
) -> Result<Learned, CliError> {
    let log = crate::log::open(
        args.log.as_deref(),
        &args.live,
        "learn",
        Some(setup.seed()),
        &setup.cfg,
    )?;
    let begin = Instant::now();
    let mut progress = Watch::new(
        bar(learning.run.episodes, args.quiet, "learning"),
        log,
        setup.cfg.wire.length_m * 1e3,
        setup.tolerance,
    );
    let (outcome, plant_error) = learning.run(plant, &mut progress);
    // 0 V while the results are saved (a device would otherwise keep the
    // last action's voltage with nobody feeding its watchdog).
    plant.rest();
    let (mut log, log_error) = progress.finish();
    let last_t = progress.last_t();
    let learn_s = begin.elapsed().as_secs_f64();
    let failure = match plant_error {
        Some(e) => Some(plant::plant_error(e)),
        None => log_error,
    };
    let mut metadata = learning.metadata(&setup.cfg, &outcome);
    if args.sensor.sensor.is_resistive() {
        metadata.sensing = args.sensor.map()?;
    }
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
        (None, true) => Some(setup.checkpoint.0.clone()),
        (None, false) => None,
    };
    let saved_checkpoint = match &checkpoint {
        Some(path) => encode_checkpoint(&learning.table, &metadata, &setup.params.record())
            .map_err(|e| CliError::Plant(e.to_string()))
            .and_then(|bytes| crate::atomic::write(path, &bytes)),
        None => Ok(()),
    };
    saved_policy?;
    saved_checkpoint?;
    let device = plant::device_json(plant);
    if let Some(log) = &mut log {
        let text = serde_json::to_vec(&policy).map_err(|e| CliError::Plant(e.to_string()))?;
        log.attach("policy.json", "application/json", last_t, text)?;
        if let Some(device) = &device {
            let bytes = device.to_string().into_bytes();
            log.attach("device.json", "application/json", last_t, bytes)?;
        }
    }
    Ok(Learned {
        outcome,
        policy,
        learn_s,
        interrupted,
        failure,
        checkpoint,
        device,
        log,
    })
}

/// The summary: written also for a run that stopped early (then without
/// the held-out evaluation, or with the part of it that ran).
fn summary(
    setup: &Setup,
    args: &LearnArgs,
    learning: &Learning,
    learned: &Learned,
    report: Option<&Report>,
    wall_s: f64,
    stopped: bool,
) -> serde_json::Value {
    let (outcome, o, cfg) = (&learned.outcome, &setup.params.options, &setup.cfg);
    let mut v = json!({
        "episodes": outcome.episodes,
        "episodes_total": learned.policy.metadata.episodes,
        "successful_episodes": outcome.successes,
        "plant_actions": outcome.plant_actions,
        "reset_actions": outcome.reset_actions,
        "q_updates": outcome.updates,
        "learn_s": learned.learn_s,
        "wall_s": wall_s,
        "tolerance_pct": o.tolerance_pct,
        "space": o.space.name(),
        "moves": if learning.run.fast.is_some() { "fast" } else { "plain" },
        "hold_s": o.hold_s,
        "dwell_s": learning.run.fast.map(|f| f.dwell_s),
        "algorithm": learning.run.algorithm.name(),
        "seed": o.seed,
        "policy": args.out.display().to_string(),
        "plant": plant::describe(cfg, &setup.port),
        "hysteresis": if setup.params.plant == PlantKind::Model {
            json!(cfg.learner_model())
        } else {
            json!(null)
        },
        "checkpoint": learned.checkpoint.as_ref().map(|p| p.display().to_string()),
        "interrupted": stopped,
        "goal_range_pct": learning.goal_range.range_pct(),
        "narrowed": learning.goal_range.narrowed(),
    });
    if let Some(device) = &learned.device {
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
}

/// The held-out evaluation: goals and initial strains the learner did not
/// pick, on both branches, from another seed. On the simulated wire the
/// evaluation gets a fresh one; a device is the same rig, evaluated where
/// learning left it. Returns the report and how many cases were drawn.
fn held_out(
    setup: &Setup,
    learning: &Learning,
    policy: &Policy,
    plant: &mut AnyPlant,
) -> Result<(Report, usize, Option<CliError>), CliError> {
    let mut fresh;
    let eval_plant: &mut AnyPlant = if plant.is_device() {
        plant
    } else {
        let seed = setup.seed().wrapping_add(1);
        fresh = AnyPlant::model(&setup.cfg, setup.hold_s(), setup.noise, seed)
            .map_err(plant::open_error)?;
        &mut fresh
    };
    // Inside the learned range and what the evaluation's wire reaches (the
    // model's, after learning on a --rig preset); the goals learned were
    // checked against the wire they were learned on.
    let cases = learning.held_out_cases(&*eval_plant, setup.eval_cases)?;
    let mut controller = PolicyController::new(policy);
    // No bar, no log: the log is the learning's; the stop flag and the
    // failed-case rules of `sma test` hold.
    let length_mm = setup.cfg.wire.length_m * 1e3;
    let mut watch = Watch::new(None, None, length_mm, setup.tolerance);
    let (report, error) = evaluate_until(
        eval_plant,
        &mut controller,
        &cases,
        setup.tolerance,
        30,
        &mut watch,
    );
    eval_plant.rest();
    Ok((report, cases.len(), error.map(plant::plant_error)))
}

/// The one-line report of a run that learned and evaluated.
fn report_line(
    setup: &Setup,
    args: &LearnArgs,
    learning: &Learning,
    learned: &Learned,
    report: &Report,
) -> String {
    let tolerance_pct = setup.params.options.tolerance_pct;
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
            tolerance_pct,
            report.mean_actions,
            report.max_actions,
        )
    };
    // With --goals the range is only that of the evaluation's initial
    // strains; the goals themselves were checked.
    let narrowed = learning
        .goal_range
        .note("goals")
        .filter(|_| learning.run.goals.is_none())
        .map_or(String::new(), |n| format!("{n}; "));
    let o = &learned.outcome;
    format!(
        "learned {} episodes ({} successful) on {} with {} plant actions (+{} holds to reach initial states) in {:.2} s; \
         {narrowed}{evaluation}; policy → {}",
        o.episodes,
        o.successes,
        plant::describe(&setup.cfg, &setup.port),
        o.plant_actions,
        o.reset_actions,
        learned.learn_s,
        args.out.display(),
    )
}

/// Episodes `--assembly pair` learns by default: where the measured table
/// of docs/assemblies.md levels off.
pub const ASSEMBLY_EPISODES: u64 = 2000;
/// Episodes `--assembly platform` learns by default (docs/assemblies.md).
pub const PLATFORM_EPISODES: u64 = 1000;

/// Runs `sma learn`.
pub fn run(cfg: &ModelConfig, args: &LearnArgs) -> Result<(), CliError> {
    if let Some(name) = &args.assembly {
        crate::commands::assembly::check_simulated(name, &args.port)?;
        // The one wire's options, which an assembly's learning does not
        // take: refused by name rather than ignored.
        let single_wire = [
            ("--goals", args.goals.is_some()),
            ("--init", args.init.is_some()),
            ("--checkpoint", args.checkpoint.is_some()),
            ("--resume", args.resume.is_some()),
            ("--log", args.log.is_some()),
            ("--live", args.live.live.is_some()),
            ("--hold", args.hold.is_some()),
            ("--dwell", args.dwell.is_some()),
            ("--eval-cases", args.eval_cases.is_some()),
            (
                "--noise-strain / --noise-temperature",
                args.noise.noise_strain != 0.0 || args.noise.noise_temperature != 0.0,
            ),
            (
                "--sensor",
                args.sensor.sensor != sma_model::Sensor::Position,
            ),
            ("--sensing", args.sensor.sensing.is_some()),
        ];
        crate::commands::assembly::refuse_single_wire(
            name,
            "learning",
            &single_wire,
            "--episodes, --tolerance, --eta, --seed, --out, --json",
        )?;
        return crate::commands::assembly::learn(
            name,
            args.episodes
                .unwrap_or(if crate::commands::assembly::is_platform(name) {
                    PLATFORM_EPISODES
                } else {
                    ASSEMBLY_EPISODES
                }),
            args.tolerance,
            args.eta,
            args.seed,
            crate::commands::assembly::Outputs {
                out: Some(&args.out),
                json: args.json.as_deref(),
                log: None,
                quiet: args.quiet,
            },
        );
    }
    let begin = Instant::now();
    let (setup, mut learning) = setup(cfg, args)?;
    let (hold_s, seed) = (setup.hold_s(), setup.seed());
    let map = args.sensor.map()?;
    let origin = args
        .sensor
        .sensing
        .as_ref()
        .map_or("--sensing (not given)".to_string(), |p| {
            format!("--sensing {}", p.display())
        });
    let mut plant = plant::open_sensed(
        &setup.cfg,
        &setup.port,
        hold_s,
        setup.noise,
        seed,
        args.sensor.sensor,
        map.as_ref(),
        &origin,
    )?;
    let mut learned = learn(&setup, args, &mut learning, &mut plant)?;
    let json_out = |learned: &Learned, report: Option<&Report>, stopped: bool| match &args.json {
        Some(path) => {
            let wall_s = begin.elapsed().as_secs_f64();
            write_json(
                path,
                &summary(&setup, args, &learning, learned, report, wall_s, stopped),
            )
        }
        None => Ok(()),
    };
    if learned.interrupted {
        if let Some(log) = learned.log.take() {
            log.finish()?;
        }
        json_out(&learned, None, true)?;
        eprintln!(
            "stopped after {} episodes; policy → {}, checkpoint → {}",
            learned.policy.metadata.episodes,
            args.out.display(),
            learned
                .checkpoint
                .as_ref()
                .map_or("-".into(), |p| p.display().to_string())
        );
        return Err(learned.failure.take().unwrap_or(CliError::Interrupted));
    }
    let (report, drawn, eval_error) = held_out(&setup, &learning, &learned.policy, &mut plant)?;
    if let Some(log) = learned.log.take() {
        log.finish()?;
    }
    if eval_error.is_some() || report.cases.len() < drawn {
        json_out(&learned, Some(&report), true)?;
        eprintln!(
            "learned {} episodes; policy → {}; held-out evaluation stopped after {} of {drawn} cases",
            learned.outcome.episodes,
            args.out.display(),
            report.cases.len(),
        );
        return Err(eval_error.unwrap_or(CliError::Interrupted));
    }
    crate::outln!(
        "{}",
        report_line(&setup, args, &learning, &learned, &report)
    )?;
    json_out(&learned, Some(&report), false)
}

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

mod host;

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use clap::Args;
use sma_model::ModelConfig;
use sma_session::adapt::{AdaptOptions, Budgeted, STATE_VERSION, State, Summary};

use crate::args::PortArgs;
use crate::error::CliError;
use crate::output::write_json;
use host::{Host, SharedLog};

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
    #[command(flatten)]
    live: crate::live::LiveArgs,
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
    /// What the policy's loop closes on: `position`, or `resistance` /
    /// `resistance+temperature`: the map from the wire's resistance to its
    /// strain is then calibrated on the record (the position sensor
    /// measures the strain beside it), every rig test runs on its estimate
    /// and is scored by the position sensor, and the policy carries the map
    /// (`sma test --sensor …` reads it; docs/self-sensing.md).
    #[arg(long, default_value = "position", value_name = "SENSOR", value_parser = crate::args::parse_sensor)]
    sensor: sma_model::Sensor,
    /// Continue the session kept in the work directory.
    #[arg(long)]
    resume: bool,
}

fn work_dir(out: &Path) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "policy.json".into());
    out.with_file_name(format!("{name}.adapt"))
}

fn usage(msg: String) -> CliError {
    CliError::Usage(msg)
}

impl AdaptArgs {
    /// The session's options from the flags, checked (the budget is the
    /// rig's, [`AdaptArgs::budget_s`]).
    fn options(&self) -> Result<AdaptOptions, CliError> {
        if self.port.port.is_none() && self.port.rig.is_none() {
            return Err(usage(
                "sma adapt needs a rig: --port DEV (a device, `sma virtual-daq` for a virtual \
                 one) or --rig PRESET (a preset wire in this process)"
                    .into(),
            ));
        }
        if !(self.budget_s.is_finite() && self.budget_s > 0.0 && self.budget_s <= 1e7) {
            return Err(usage(format!(
                "--budget-s {}: must be above 0 and at most 1e7 device seconds",
                self.budget_s
            )));
        }
        super::learn::tolerance(self.tolerance)?;
        for (flag, v) in [("--hold", self.hold), ("--sample", self.sample)] {
            if !(v.is_finite() && v > 0.0 && v <= 3600.0) {
                return Err(usage(format!(
                    "{flag} {v}: must be above 0 and at most 3600 s"
                )));
            }
        }
        if self.sample > self.hold {
            return Err(usage(format!(
                "--sample {} is longer than --hold {}: a hold is sampled at least once",
                self.sample, self.hold
            )));
        }
        if !(1..=10_000).contains(&self.test_cases) {
            return Err(usage(format!(
                "--test-cases {}: must be 1 to 10000",
                self.test_cases
            )));
        }
        if !(self.target > 0.0 && self.target <= 100.0) {
            return Err(usage(format!(
                "--target {}: must be a percentage above 0",
                self.target
            )));
        }
        Ok(AdaptOptions {
            tolerance_pct: self.tolerance,
            hold_s: self.hold,
            sample_s: self.sample,
            test_cases: self.test_cases,
            target_pct: self.target,
            target_actions: self.target_actions,
            episodes: self.episodes,
            max_iterations: self.max_iterations,
            seed: self.seed,
            sensor: self.sensor,
        })
    }
}

/// The state of the session in `dir`: the kept one with `--resume` (the
/// same tolerance and hold), else a fresh one (refused over a kept one).
fn state(args: &AdaptArgs, options: &AdaptOptions, dir: &Path) -> Result<State, CliError> {
    let path = dir.join("state.json");
    if !args.resume {
        if path.exists() {
            return Err(usage(format!(
                "{} holds an earlier session: --resume to continue it, or remove the directory",
                dir.display()
            )));
        }
        let rig = args
            .port
            .port
            .clone()
            .or_else(|| args.port.rig.map(|r| format!("--rig {}", r.name())))
            .unwrap_or_default();
        return Ok(State::new(rig, options));
    }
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
    if (s.tolerance_pct - args.tolerance).abs() > 1e-12 || (s.hold_s - args.hold).abs() > 1e-12 {
        return Err(usage(format!(
            "--resume: the session was started with --tolerance {} --hold {}; pass the same",
            s.tolerance_pct, s.hold_s
        )));
    }
    Ok(s)
}

/// The one-line report.
fn report(args: &AdaptArgs, options: &AdaptOptions, s: &Summary) -> Result<(), CliError> {
    let Some(b) = s
        .history
        .iter()
        .find(|i| Some(i.iteration) == s.best_iteration)
    else {
        eprintln!(
            "adapt: no policy was tested on the rig ({:.0} of {:.0} s of rig time used); nothing \
             written to {}",
            s.rig_time_s,
            s.budget_s,
            args.out.display()
        );
        return Ok(());
    };
    crate::outln!(
        "adapt: {} iteration(s), {:.0} of {:.0} s of rig time ({} actions, {} record holds); \
         best: iteration {}, {:.1} % of {} rig cases within ±{} % (mean {:.2} actions, max {}){}; policy → {}",
        s.iterations,
        s.rig_time_s,
        s.budget_s,
        s.rig_actions,
        s.record_holds,
        b.iteration,
        b.success_rate * 100.0,
        b.cases,
        args.tolerance,
        b.mean_actions,
        b.max_actions,
        if options.meets(b) {
            ""
        } else {
            ", below the target"
        },
        args.out.display()
    )
}

/// Runs `sma adapt`.
pub fn run(cfg: &ModelConfig, args: &AdaptArgs) -> Result<(), CliError> {
    let options = args.options()?;
    crate::atomic::check_flags(&[
        ("--out", Some(args.out.as_path())),
        ("--json", args.json.as_deref()),
        ("--log", args.log.as_deref()),
    ])?;
    let dir = work_dir(&args.out);
    let state = state(args, &options, &dir)?;
    let record_s =
        sma_session::adapt::record_plan(cfg.supply.max_voltage_v).len() as f64 * args.hold;
    if !state.recorded && record_s > args.budget_s {
        return Err(usage(format!(
            "--budget-s {}: the record alone takes {record_s:.0} s of rig time",
            args.budget_s
        )));
    }
    std::fs::create_dir_all(&dir).map_err(|e| CliError::io(dir.display().to_string(), e))?;
    let plant =
        super::plant::open_measured(cfg, &args.port, args.hold, Default::default(), args.seed)?;
    let log = crate::log::open(
        args.log.as_deref(),
        &args.live,
        "adapt",
        Some(args.seed),
        cfg,
    )?;
    let shared = Rc::new(RefCell::new(SharedLog { log, error: None }));
    let bar = crate::observer::bar(args.budget_s as u64, args.quiet, "rig s");
    let length_mm = cfg.wire.length_m * 1e3;
    let sink = host::sink(shared.clone(), bar.clone(), length_mm);
    let mut rig = Budgeted::new(plant, state, args.budget_s, sink);
    let mut host = Host {
        cfg: *cfg,
        dir: dir.clone(),
        log: shared.clone(),
        tolerance: super::learn::tolerance(args.tolerance)?,
        length_mm,
    };
    let outcome = sma_session::adapt::run(&options, &mut rig, &mut host);
    rig.plant.rest();
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    host::save_state(&dir, &rig.state)?;
    let best = rig.state.best().cloned();
    if let Some(b) = &best {
        let text = std::fs::read(&b.policy).map_err(|e| CliError::io(b.policy.clone(), e))?;
        crate::atomic::write(&args.out, &text)?;
    }
    let interrupted = matches!(outcome, Err(CliError::Interrupted));
    let summary = Summary::new(
        &options,
        &rig,
        interrupted,
        Some(args.out.display().to_string()),
    );
    drop(rig);
    let SharedLog { log, error } = std::mem::take(&mut *shared.borrow_mut());
    if let Some(mut log) = log {
        if let Some(b) = &best {
            if let Ok(bytes) = std::fs::read(&b.policy) {
                let _ = log.attach("policy.json", "application/json", summary.rig_time_s, bytes);
            }
        }
        log.finish()?;
    }
    if let Some(path) = &args.json {
        let value = serde_json::to_value(&summary).map_err(|e| CliError::Plant(e.to_string()))?;
        write_json(path, &value)?;
    }
    report(args, &options, &summary)?;
    match (outcome, error) {
        (Ok(()), Some(e)) => Err(e),
        (Ok(()), None) if best.is_none() => Err(CliError::Usage(format!(
            "--budget-s {}: too small to test a policy on the rig after the record",
            args.budget_s
        ))),
        (other, _) => other,
    }
}

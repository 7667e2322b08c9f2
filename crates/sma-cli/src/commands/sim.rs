//! `sma sim`: a quasi-static temperature sweep, or a sequence of held voltages.

use std::path::PathBuf;

use clap::Args;
use sma_model::{Direction, ModelConfig, Wire};

use super::{ModelKind, hysteresis, pct};
use crate::error::CliError;
use crate::log::Log;
use crate::output::Output;

/// Simulate the wire.
///
/// Give either `--temperatures` (a quasi-static sweep through the listed
/// temperatures), `--voltages` (each voltage held for `--hold` seconds,
/// sampled every `--sample` seconds, starting from a martensitic wire at
/// ambient) or `--plan forc` (the holds of a recording plan, held the same
/// way). With `--port` or `--rig` the holds run on that wire; the CSV is
/// then a record for `sma fit`, e.g.
/// `sma sim --port DEV --plan forc --hold 15 --sample 1 --csv rig.csv`,
/// then `sma fit --data rig.csv --model density --out fitted.toml`.
#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["temperatures", "voltages", "plan"])))]
pub struct SimArgs {
    /// Temperatures to sweep through, °C, comma-separated (e.g. 21,100,55,45,100,21).
    #[arg(long, allow_negative_numbers = true, value_name = "LIST")]
    temperatures: Option<crate::args::List>,
    /// Temperature step of the sweep, °C.
    #[arg(
        long,
        default_value_t = 0.5,
        value_name = "C",
        allow_negative_numbers = true
    )]
    step: f64,
    /// Voltages to hold one after the other, V, comma-separated (e.g. 0,2.8,1.2,0).
    #[arg(long, allow_negative_numbers = true, value_name = "LIST")]
    voltages: Option<crate::args::List>,
    /// How long each voltage is held, s.
    #[arg(
        long,
        default_value_t = 15.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    hold: f64,
    /// Sampling period of the trajectory, s.
    #[arg(
        long,
        default_value_t = 0.1,
        value_name = "S",
        allow_negative_numbers = true
    )]
    sample: f64,
    /// Holds of a recording plan instead of --voltages: `forc`, first-order
    /// reversal curves (saturate at 0 V, heat to a level, cool in steps, for
    /// levels spread over the heating transformation; then the same from
    /// the supply limit), on the transformation the configured model
    /// predicts, widened by 15 %: what `sma fit --model density` needs.
    #[arg(long, value_enum, value_name = "PLAN")]
    plan: Option<PlanArg>,
    /// Reversal levels on each side of `--plan forc`.
    #[arg(long, default_value_t = 8, value_name = "N", requires = "plan")]
    plan_levels: usize,
    /// Holds back from each level of `--plan forc`.
    #[arg(long, default_value_t = 8, value_name = "N", requires = "plan")]
    plan_steps: usize,
    /// Hysteresis model [default: density when the configuration has a
    /// `[density]` section, else tanh].
    #[arg(long, value_enum)]
    model: Option<ModelKind>,
    /// Initial state of a sweep: full martensite (as if heated from cold to the
    /// first temperature) or full austenite (as if cooled from hot).
    #[arg(long, value_enum, default_value_t = Initial::Martensite)]
    initial: Initial,
    /// Where to write the CSV; `-` is standard output.
    #[arg(long, default_value = "-", value_name = "FILE")]
    csv: PathBuf,
    /// Also log the samples to MCAP (a sweep logs one sample per second of
    /// log time, in order).
    #[arg(long, value_name = "FILE.mcap")]
    log: Option<PathBuf>,
    #[command(flatten)]
    live: crate::live::LiveArgs,
    /// Also plot the run: the hysteresis loop of a sweep, the time history of
    /// held voltages (`.svg` or `.png`).
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    #[command(flatten)]
    port: crate::args::PortArgs,
}

/// `--plan`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PlanArg {
    /// First-order reversal curves from both sides (sma_rl::plan::forc_plan).
    Forc,
}

/// Initial phase of the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Initial {
    /// Fully martensitic (un-actuated).
    Martensite,
    /// Fully austenitic (actuated).
    Austenite,
}

/// Most samples one run writes (a sweep's points, or a hold's samples over
/// all holds): the trajectory is kept in memory for the plot, so a tiny
/// `--step` or `--sample` must be refused, not abort out of memory.
pub const MAX_SAMPLES: f64 = 10_000_000.0;

fn usage(msg: String) -> CliError {
    CliError::Usage(msg)
}

fn positive(flag: &str, v: f64) -> Result<(), CliError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(usage(format!("{flag} {v}: must be a positive number")))
    }
}

/// Runs `sma sim`.
pub fn run(cfg: &ModelConfig, args: &SimArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[
        ("--csv", Some(args.csv.as_path())),
        ("--log", args.log.as_deref()),
        ("--plot", args.plot.as_deref()),
    ])?;
    let planned;
    let volts = match (&args.voltages, args.plan) {
        (Some(v), _) => Some(&v.0[..]),
        (None, Some(PlanArg::Forc)) => {
            let plan = sma_rl::plan::ForcPlan {
                levels: args.plan_levels,
                steps: args.plan_steps,
                ..Default::default()
            };
            planned = sma_rl::plan::forc_voltages(cfg, &plan).map_err(|e| {
                usage(format!(
                    "--plan forc: {}",
                    e.to_string()
                        .replace("`plan.levels`", "--plan-levels")
                        .replace("`plan.steps`", "--plan-steps")
                ))
            })?;
            eprintln!(
                "--plan forc: {} holds of {} s ({:.0} min) on the transformation of the {} model",
                planned.len(),
                args.hold,
                planned.len() as f64 * args.hold / 60.0,
                cfg.learner_model()
            );
            Some(planned.as_slice())
        }
        (None, None) => None,
    };
    if args.port.port.is_some() || args.port.rig.is_some() {
        if args.model.is_some() {
            return Err(usage(
                "--model is for the built-in model; --port and --rig run their own wire".into(),
            ));
        }
        return match volts {
            Some(volts) => holds_on_port(cfg, args, volts),
            None => Err(usage(
                "--temperatures needs the built-in model: a device or --rig wire is driven by voltage (use --voltages or --plan)".into(),
            )),
        };
    }
    let model = ModelKind::choose(cfg, args.model)?;
    if let Some(temps) = &args.temperatures {
        sweep(cfg, args, model, temps)
    } else if let Some(volts) = volts {
        holds(cfg, args, model, volts)
    } else {
        unreachable!("clap requires --temperatures, --voltages or --plan")
    }
}

fn sweep(
    cfg: &ModelConfig,
    args: &SimArgs,
    kind: ModelKind,
    temps: &[f64],
) -> Result<(), CliError> {
    positive("--step", args.step)?;
    for (i, &t) in temps.iter().enumerate() {
        if !t.is_finite() || !(-273.15..=1000.0).contains(&t) {
            return Err(usage(format!(
                "--temperatures: value {} ({t} °C) is not a temperature between -273.15 and 1000 °C",
                i + 1
            )));
        }
    }
    let span_c: f64 = temps.windows(2).map(|w| (w[1] - w[0]).abs()).sum();
    if span_c / args.step > MAX_SAMPLES {
        return Err(usage(format!(
            "--step {}: the sweep would have {:e} points, at most {MAX_SAMPLES:e}; \
             --step must be at least {:e} °C for these --temperatures",
            args.step,
            (span_c / args.step).ceil(),
            span_c / MAX_SAMPLES
        )));
    }
    let first = temps[0];
    let mut model = hysteresis(cfg, kind, first);
    match args.initial {
        Initial::Martensite => model.reset_martensite(first),
        Initial::Austenite => model.reset_austenite(first),
    }
    let mut out = Output::create(&args.csv)?;
    let mut log = crate::log::open(args.log.as_deref(), &args.live, "sim", None, cfg)?;
    let mut points: Vec<(f64, f64)> = Vec::new();
    let stop = crate::signals::stop_flag();
    let mut record =
        |m: &dyn sma_model::Hysteresis, log: &mut Option<Log>| -> Result<(), CliError> {
            let k = points.len() as f64;
            points.push((m.temperature_c(), pct(m.strain())));
            if let Some(log) = log {
                log.sample(
                    k,
                    0.0,
                    m.temperature_c(),
                    m.strain(),
                    cfg.wire.length_m * 1e3 * (1.0 - m.strain()),
                )?;
            }
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                return Err(CliError::Interrupted);
            }
            Ok(())
        };
    out.line("temperature_c,strain_pct,phase_fraction,direction")?;
    let row = |m: &dyn sma_model::Hysteresis| {
        let dir = match m.direction() {
            Direction::Heating => "heating",
            Direction::Cooling => "cooling",
        };
        format!(
            "{},{:.6},{:.6},{dir}",
            round6(m.temperature_c()),
            pct(m.strain()),
            m.phase_fraction()
        )
    };
    out.line(&row(&*model))?;
    record(&*model, &mut log)?;
    let mut at = first;
    for &target in &temps[1..] {
        let n = ((target - at).abs() / args.step - 1e-9).ceil().max(0.0) as usize;
        for k in 1..=n {
            let t = if k == n {
                target
            } else {
                at + (target - at).signum() * args.step * k as f64
            };
            model.update(t);
            out.line(&row(&*model))?;
            record(&*model, &mut log)?;
        }
        at = target;
    }
    out.finish()?;
    if let Some(log) = log {
        log.finish()?;
    }
    let (n, last) = (points.len(), points.last().copied().unwrap_or_default());
    if let Some(path) = &args.plot {
        let title = format!("{} model, quasi-static sweep", kind.name());
        crate::plot::hysteresis(path, &[("strain", points)], &title)?;
    }
    eprintln!(
        "swept {n} temperatures with the {} model; ended at {:.2} °C, {:.4} % strain",
        kind.name(),
        last.0,
        last.1
    );
    Ok(())
}

fn check_holds(cfg: &ModelConfig, args: &SimArgs, volts: &[f64]) -> Result<(), CliError> {
    positive("--hold", args.hold)?;
    positive("--sample", args.sample)?;
    let total_s = args.hold * volts.len() as f64;
    if total_s / args.sample > MAX_SAMPLES {
        return Err(usage(format!(
            "--sample {}: {} holds of {} s would give {:e} samples, at most {MAX_SAMPLES:e}; \
             --sample must be at least {:e} s",
            args.sample,
            volts.len(),
            args.hold,
            (total_s / args.sample).ceil(),
            total_s / MAX_SAMPLES
        )));
    }
    let max = cfg.supply.max_voltage_v;
    for (i, &v) in volts.iter().enumerate() {
        if !v.is_finite() || !(0.0..=max).contains(&v) {
            return Err(usage(format!(
                "--voltages: value {} ({v} V) is outside the supply range 0–{max} V (supply.max_voltage_v)",
                i + 1
            )));
        }
    }
    Ok(())
}

/// Held voltages on a device or a `--rig` wire: each sample is a hold of
/// `--sample` seconds.
fn holds_on_port(cfg: &ModelConfig, args: &SimArgs, volts: &[f64]) -> Result<(), CliError> {
    use sma_rl::plant::Plant;
    check_holds(cfg, args, volts)?;
    let mut plant = super::plant::open(cfg, &args.port, args.sample, Default::default(), 0)?;
    let mut out = Output::create(&args.csv)?;
    let mut log = crate::log::open(args.log.as_deref(), &args.live, "sim", None, cfg)?;
    let stop = crate::signals::stop_flag();
    let length_mm = cfg.wire.length_m * 1e3;
    let mut history = Vec::new();
    out.line("t_s,voltage_v,temperature_c,strain_pct,length_mm,phase_fraction")?;
    let mut emit = |o: &sma_rl::plant::Observation,
                    log: &mut Option<Log>,
                    out: &mut Output|
     -> Result<(), CliError> {
        let l = length_mm * (1.0 - o.strain);
        // A device measures no phase fraction: the column stays empty.
        out.line(&format!(
            "{},{},{:.6},{:.6},{:.6},",
            round6(o.time_s),
            o.voltage_v,
            o.temperature_c,
            pct(o.strain),
            l
        ))?;
        history.push((o.time_s, pct(o.strain)));
        if let Some(log) = log {
            log.observation(o, length_mm)?;
        }
        Ok(())
    };
    let first = plant.observe()?;
    emit(&first, &mut log, &mut out)?;
    let n = (args.hold / args.sample - 1e-9).ceil().max(1.0) as usize;
    let mut last = first;
    // A stop (Ctrl-C) or a device error ends the holds; the rows so far
    // and the log are finished either way, with 0 V on the device.
    let mut ended = None;
    'holds: for &v in volts {
        for _ in 0..n {
            match plant.apply(v) {
                Ok(o) => last = o,
                Err(e) => {
                    ended = Some(CliError::from(e));
                    break 'holds;
                }
            }
            emit(&last, &mut log, &mut out)?;
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                ended = Some(CliError::Interrupted);
                break 'holds;
            }
        }
    }
    plant.rest();
    out.finish()?;
    if let Some(log) = log {
        log.finish()?;
    }
    if let Some(e) = ended {
        return Err(e);
    }
    let on = super::plant::describe(cfg, &args.port);
    if let Some(path) = &args.plot {
        crate::plot::time_history(path, &history, &[], &format!("held voltages on {on}"))?;
    }
    eprintln!(
        "held {} voltages on {} for {} s each; ended at {:.2} °C, {:.4} % strain",
        volts.len(),
        on,
        n as f64 * args.sample,
        last.temperature_c,
        pct(last.strain)
    );
    Ok(())
}

fn holds(
    cfg: &ModelConfig,
    args: &SimArgs,
    kind: ModelKind,
    volts: &[f64],
) -> Result<(), CliError> {
    check_holds(cfg, args, volts)?;
    let ambient = cfg.wire.ambient_c;
    let mut wire = Wire::with_physics(cfg.wire, cfg.physics, hysteresis(cfg, kind, ambient))
        .map_err(|source| CliError::Param {
            origin: "wire".into(),
            source,
        })?;
    wire.reset_martensite(ambient);
    let mut out = Output::create(&args.csv)?;
    let mut log = crate::log::open(args.log.as_deref(), &args.live, "sim", None, cfg)?;
    let mut history: Vec<(f64, f64)> = Vec::new();
    let stop = crate::signals::stop_flag();
    out.line("t_s,voltage_v,temperature_c,strain_pct,length_mm,phase_fraction")?;
    let row = |s: &sma_model::WireState| {
        format!(
            "{},{},{:.6},{:.6},{:.6},{:.6}",
            round6(s.time_s),
            s.voltage_v,
            s.temperature_c,
            pct(s.strain),
            s.length_m * 1e3,
            s.phase_fraction
        )
    };
    let mut emit = |s: &sma_model::WireState,
                    log: &mut Option<Log>,
                    out: &mut Output|
     -> Result<(), CliError> {
        out.line(&row(s))?;
        history.push((s.time_s, pct(s.strain)));
        if let Some(log) = log {
            log.sample(
                s.time_s,
                s.voltage_v,
                s.temperature_c,
                s.strain,
                s.length_m * 1e3,
            )?;
        }
        Ok(())
    };
    emit(&wire.state(), &mut log, &mut out)?;
    for &v in volts {
        let samples: Vec<_> = wire
            .hold_sampled(v, args.hold, args.sample)
            .map_err(|e| usage(format!("{e}")))?
            .collect();
        for s in &samples {
            emit(s, &mut log, &mut out)?;
        }
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(CliError::Interrupted);
        }
    }
    out.finish()?;
    if let Some(log) = log {
        log.finish()?;
    }
    let end = wire.state();
    if let Some(path) = &args.plot {
        crate::plot::time_history(path, &history, &[], "held voltages")?;
    }
    eprintln!(
        "held {} voltages for {} s each ({} samples) with the {} model; ended at {:.2} °C, {:.4} % strain",
        volts.len(),
        args.hold,
        history.len(),
        kind.name(),
        end.temperature_c,
        pct(end.strain)
    );
    Ok(())
}

/// Rounds away float noise from stepped values (0.1 × 3 → 0.3).
fn round6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

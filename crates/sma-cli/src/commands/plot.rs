//! `sma plot`: pictures of a session log.

use std::path::{Path, PathBuf};

use clap::Args;
use sma_model::ModelConfig;
use sma_policy::lookup::PolicyInput;
use sma_rl::policy::Policy;
use sma_rl::space::Space;

use crate::error::CliError;
use crate::plot::{self, GoalSpan, HeatMap};
use crate::readlog::SessionLog;

/// Plot a session log.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// The MCAP log (`--log` of learn, test or sim).
    log: PathBuf,
    /// What to plot.
    #[arg(long, value_enum)]
    kind: Kind,
    /// The picture, `.svg` or `.png`.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Time history (and live-layout's time panels): first plant time shown, s.
    #[arg(long, value_name = "S")]
    from: Option<f64>,
    /// Time history: last plant time shown, s (default: 120 samples after
    /// `--from`; for live-layout, the log's end).
    #[arg(long, value_name = "S")]
    to: Option<f64>,
    /// Policy: the history cell shown.
    #[arg(long, value_enum, default_value_t = HistoryArg::MajorHeating)]
    history: HistoryArg,
}

/// `--kind`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Kind {
    /// Actions per episode (thesis Fig. 14).
    LearningCurve,
    /// Temperature–strain loops (Fig. 15, 17).
    Hysteresis,
    /// Strain against time with the goal's tolerance band (Fig. 18–19).
    TimeHistory,
    /// The policy as a heat map of voltage over (strain, goal).
    Policy,
    /// A `--sensor resistance…` session's estimated strain against the
    /// position sensor's beside it, and the estimate's error over time.
    Sensing,
    /// The panels of docs/foxglove-layout.json in one picture, laid out as
    /// the layout lays them out (time history, hysteresis, learning
    /// curve), drawn from the log.
    LiveLayout,
    /// An assembly's test (`sma test --assembly … --log`): the output with
    /// its goal, and each wire's strain, stress and temperature over time
    /// (`--from`/`--to` narrow it; the whole log by default).
    Assembly,
}

/// `--history`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum HistoryArg {
    /// On the major heating branch (heated from martensite).
    MajorHeating,
    /// On the major cooling branch (cooled from austenite).
    MajorCooling,
    /// On a minor branch, last move heating.
    MinorHeating,
    /// On a minor branch, last move cooling.
    MinorCooling,
}

fn empty(path: &Path, what: &str) -> CliError {
    CliError::Usage(format!("{}: the log has no {what} to plot", path.display()))
}

/// Runs `sma plot`.
pub fn run(_cfg: &ModelConfig, args: &PlotArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[("--out", Some(args.out.as_path()))])?;
    let log = SessionLog::read(&args.log)?;
    let name = args
        .log
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    match args.kind {
        Kind::LearningCurve => {
            let eps = episodes(&log);
            if eps.is_empty() {
                return Err(empty(&args.log, "episodes"));
            }
            plot::learning_curve(&args.out, &eps, &format!("{name}, {} episodes", eps.len()))
        }
        Kind::Hysteresis => hysteresis(args, &log, &name),
        Kind::Sensing => {
            let samples: Vec<plot::Sensed> = log
                .messages(crate::log::SAMPLES)
                .map(|m| {
                    (
                        m.f64("t_s"),
                        m.f64("strain_pct"),
                        m.f64("position_strain_pct"),
                    )
                })
                .filter(|s| s.0.is_finite() && s.1.is_finite() && s.2.is_finite())
                .collect();
            if samples.is_empty() {
                return Err(empty(
                    &args.log,
                    "samples with an estimated strain beside a measured one (a `--sensor resistance…` session on a device with a position sensor)",
                ));
            }
            let n = samples.len();
            let rms = (samples.iter().map(|s| (s.1 - s.2).powi(2)).sum::<f64>() / n as f64).sqrt();
            eprintln!(
                "{}: {n} samples, the estimate's RMS error {rms:.4} % strain",
                args.out.display()
            );
            plot::sensing(&args.out, &samples, &name)
        }
        Kind::TimeHistory => {
            plot::time_panels(&args.out, &time_plot(args, &log, &name, Some(120))?)
        }
        Kind::Assembly => assembly_plot(args, &log, &name),
        Kind::LiveLayout => {
            let time = time_plot(args, &log, &name, None)?;
            let loops = loop_plot(args, &log, &name)?;
            let eps = episodes(&log);
            let title = format!("{name}, {} episodes or cases", eps.len());
            plot::live_layout(&args.out, &time, &loops, &eps, &title)
        }
        Kind::Policy => {
            let bytes = log
                .attachment("policy.json")
                .ok_or_else(|| CliError::Usage(format!("{}: the log has no policy.json attachment (only `sma learn --log` attaches one)", args.log.display())))?;
            let policy = Policy::parse(
                std::str::from_utf8(&bytes).map_err(|e| {
                    CliError::Usage(format!("{}: policy.json: {e}", args.log.display()))
                })?,
                &args.log,
            )
            .map_err(|e| CliError::Usage(e.to_string()))?;
            policy_map(&args.out, &policy, args.history)
        }
    }
}

/// `--kind assembly`: the wires' topics and the pose's, between `--from`
/// and `--to` (the whole log by default).
fn assembly_plot(args: &PlotArgs, log: &SessionLog, name: &str) -> Result<(), CliError> {
    for (flag, v) in [("--from", args.from), ("--to", args.to)] {
        if let Some(v) = v.filter(|v| !v.is_finite()) {
            return Err(CliError::Usage(format!(
                "{flag} {v}: must be a finite time, s"
            )));
        }
    }
    let from = args.from.unwrap_or(f64::NEG_INFINITY);
    let to = args.to.unwrap_or(f64::INFINITY);
    if to <= from {
        return Err(CliError::Usage(format!(
            "--to {to} must be after --from {from}"
        )));
    }
    let shown = |t: f64| t.is_finite() && t >= from && t <= to;
    let wires: Vec<plot::WireSeries> = sma_log::WIRES
        .iter()
        .map(|topic| plot::WireSeries {
            points: log
                .messages(topic)
                .map(|m| {
                    (
                        m.f64("t_s"),
                        m.f64("strain_pct"),
                        m.f64("stress_mpa"),
                        m.f64("temperature_c"),
                    )
                })
                .filter(|q| shown(q.0))
                .collect(),
        })
        .take_while(|w| !w.points.is_empty())
        .collect();
    if wires.is_empty() {
        return Err(empty(
            &args.log,
            "wire samples (/sma/wire/0, …: a `sma test --assembly … --log` session) in the times asked",
        ));
    }
    let pose: Vec<_> = log
        .messages(sma_log::POSE)
        .filter(|m| shown(m.f64("t_s")))
        .collect();
    let platform = wires.len() == 3;
    let series = |value: &str, goal: &str| -> Vec<(f64, f64, f64)> {
        pose.iter()
            .map(|m| (m.f64("t_s"), m.f64(value), m.f64(goal)))
            .collect()
    };
    let (pose, pose_unit) = if platform {
        (
            vec![
                (
                    "tilt about x".to_string(),
                    series("tilt_x_deg", "goal_tilt_x_deg"),
                ),
                (
                    "tilt about y".to_string(),
                    series("tilt_y_deg", "goal_tilt_y_deg"),
                ),
            ],
            "tilt, °",
        )
    } else {
        (
            vec![(
                "joint position".to_string(),
                series("position_pct", "goal_pct"),
            )],
            "position, % of the wire length",
        )
    };
    let first = wires[0].points.first().map_or(0.0, |q| q.0);
    let last = wires[0].points.last().map_or(0.0, |q| q.0);
    plot::assembly(
        &args.out,
        &plot::AssemblyPlot {
            pose,
            pose_unit: pose_unit.into(),
            wires,
            max_stress_mpa: stress_limit_mpa(&args.log),
            title: format!("{name}, {first:.0}–{last:.0} s"),
        },
    )
}

/// The wires' stress limit an assembly's log records in its configuration
/// (`mechanics.max_stress_mpa`); `None` where it records none.
fn stress_limit_mpa(path: &Path) -> Option<f64> {
    let bytes = std::fs::read(path).ok()?;
    let summary = mcap::Summary::read(&bytes).ok()??;
    summary.metadata_indexes.iter().find_map(|index| {
        let text = mcap::read::metadata(&bytes, index)
            .ok()?
            .metadata
            .get("toml")?
            .clone();
        let value: toml::Value = toml::from_str(&text).ok()?;
        value
            .get("mechanics")?
            .get("max_stress_mpa")?
            .as_float()
            .filter(|s| s.is_finite())
    })
}

/// `(episode, actions)` of the log's episodes (or test cases).
fn episodes(log: &SessionLog) -> Vec<(f64, f64)> {
    log.messages(crate::log::EPISODES)
        .map(|m| (m.f64("episode"), m.f64("actions")))
        .collect()
}

/// `--kind hysteresis`.
fn hysteresis(args: &PlotArgs, log: &SessionLog, name: &str) -> Result<(), CliError> {
    let plot = loop_plot(args, log, name)?;
    plot::loops(&args.out, &plot)?;
    if !plot.shown.is_empty() {
        eprintln!(
            "{}: drew {} over every state the log visited",
            args.out.display(),
            plot::shown_label(&plot.shown, plot.episodes)
        );
    }
    Ok(())
}

/// The temperature–strain loops of the log's samples.
fn loop_plot(args: &PlotArgs, log: &SessionLog, name: &str) -> Result<plot::LoopPlot, CliError> {
    let samples: Vec<(f64, f64, f64)> = log
        .messages(crate::log::SAMPLES)
        .map(|m| (m.f64("t_s"), m.f64("temperature_c"), m.f64("strain_pct")))
        .collect();
    if samples.is_empty() {
        return Err(empty(&args.log, "samples"));
    }
    let (starts, numbers) = episode_starts(log);
    let plot = plot::LoopPlot::of_log(&samples, &starts, &numbers, name);
    if plot.points().next().is_none() {
        return Err(empty(
            &args.log,
            "samples with a finite temperature and strain",
        ));
    }
    Ok(plot)
}

/// `--kind time-history`: the samples between `--from` and `--to` (by
/// default `span` samples from `--from`, or to the end), with the goal
/// bands, settling instants and the cutoff.
fn time_plot(
    args: &PlotArgs,
    log: &SessionLog,
    name: &str,
    span: Option<usize>,
) -> Result<plot::TimePlot, CliError> {
    let all: Vec<plot::TimeSample> = log
        .messages(crate::log::SAMPLES)
        .map(|m| plot::TimeSample {
            t_s: m.f64("t_s"),
            strain_pct: m.f64("strain_pct"),
            temperature_c: m.f64("temperature_c"),
            voltage_v: m.f64("voltage_v"),
        })
        .filter(|s| s.t_s.is_finite())
        .collect();
    if all.is_empty() {
        return Err(empty(&args.log, "samples"));
    }
    for (flag, v) in [("--from", args.from), ("--to", args.to)] {
        if let Some(v) = v.filter(|v| !v.is_finite()) {
            return Err(CliError::Usage(format!(
                "{flag} {v}: must be a finite time, s"
            )));
        }
    }
    let first = all.iter().map(|s| s.t_s).fold(f64::INFINITY, f64::min);
    let last = all.iter().map(|s| s.t_s).fold(f64::NEG_INFINITY, f64::max);
    if let (Some(from), None) = (args.from, args.to) {
        if from > last {
            return Err(CliError::Usage(format!(
                "--from {from}: after the log's last sample; its samples run from {first:.1} to {last:.1} s"
            )));
        }
    }
    let from = args.from.unwrap_or(all[0].t_s);
    let to = args.to.unwrap_or_else(|| {
        let start = all.iter().position(|p| p.t_s >= from).unwrap_or(0);
        span.and_then(|n| all.get(start + n))
            .map_or(f64::INFINITY, |p| p.t_s)
    });
    if to.partial_cmp(&from) != Some(std::cmp::Ordering::Greater) {
        return Err(CliError::Usage(format!(
            "--to {to} must be after --from {from}"
        )));
    }
    let pts: Vec<plot::TimeSample> = all
        .into_iter()
        .filter(|p| p.t_s >= from && p.t_s <= to)
        .collect();
    if pts.is_empty() {
        return Err(CliError::Usage(format!(
            "--from {from} --to {to}: no samples between them; the log's samples run from {first:.1} to {last:.1} s"
        )));
    }
    let goals: Vec<(f64, f64, f64, f64)> = log
        .messages(crate::log::GOAL)
        .map(|m| {
            (
                m.f64("t_s"),
                m.f64("goal_pct"),
                m.f64("lower_pct"),
                m.f64("upper_pct"),
            )
        })
        .collect();
    let end = pts.last().map_or(to, |p| p.t_s);
    let spans: Vec<GoalSpan> = goals
        .iter()
        .enumerate()
        .map(|(i, g)| (g.0, goals.get(i + 1).map_or(end, |n| n.0), g.1, g.2, g.3))
        .filter(|s| s.1 >= from && s.0 <= to)
        .map(|s| (s.0.max(from), s.1.min(end), s.2, s.3, s.4))
        .collect();
    let settled = settle_instants(log);
    let ceiling = max_temperature_c(&args.log);
    Ok(plot::TimePlot::new(
        &pts,
        &episode_starts(log).0,
        &spans,
        &settled,
        ceiling,
        &format!("{name}, {from:.0}–{end:.0} s"),
    ))
}

/// The plant times the log's episodes (or test cases) started, from its
/// goals (one per start), and their numbers, from its episode records in
/// the same order (an episode cut short by a stop may lack its record; it is
/// numbered on from the last).
fn episode_starts(log: &SessionLog) -> (Vec<f64>, Vec<u64>) {
    let starts: Vec<f64> = log
        .messages(crate::log::GOAL)
        .map(|m| m.f64("t_s"))
        .collect();
    let numbers: Vec<u64> = log
        .messages(crate::log::EPISODES)
        .map(|m| m.f64("episode"))
        .take_while(|n| n.is_finite() && *n >= 1.0)
        .map(|n| n as u64)
        .collect();
    (starts, numbers)
}

/// The instants, plant s, at which each case settled: its start (its goal's
/// `t_s`) plus the `settle_s` its goal or episode record carries. Logs
/// written before cases recorded `settle_s`, and cases that never settled
/// (no finite `settle_s`), have none.
fn settle_instants(log: &SessionLog) -> Vec<f64> {
    let goals: Vec<(f64, f64)> = log
        .messages(crate::log::GOAL)
        .map(|m| (m.f64("t_s"), m.f64("settle_s")))
        .collect();
    let episodes: Vec<f64> = log
        .messages(crate::log::EPISODES)
        .map(|m| m.f64("settle_s"))
        .collect();
    goals
        .iter()
        .enumerate()
        .map(|(i, &(t, s))| {
            let settle = if s.is_finite() {
                s
            } else {
                episodes.get(i).copied().unwrap_or(f64::NAN)
            };
            t + settle
        })
        .filter(|t| t.is_finite())
        .collect()
}

/// The over-temperature cutoff the session ran under, °C, if its log
/// records one: a `max_temperature_c` entry of any metadata record (read
/// from the summary; a log cut short has none and is drawn without it).
fn max_temperature_c(path: &Path) -> Option<f64> {
    let bytes = std::fs::read(path).ok()?;
    let summary = mcap::Summary::read(&bytes).ok()??;
    summary.metadata_indexes.iter().find_map(|index| {
        mcap::read::metadata(&bytes, index)
            .ok()?
            .metadata
            .get("max_temperature_c")?
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|c| c.is_finite())
    })
}

/// The policy's voltage over (strain, goal) for one history cell. The second
/// state dimension is taken where the policy's own model holds a wire at that
/// strain on the chosen major branch (for minor cells too, as a reference).
fn policy_map(out: &Path, policy: &Policy, history: HistoryArg) -> Result<(), CliError> {
    let model = policy.metadata.model;
    let thermal = model.wire.thermal();
    let (heating, major) = match history {
        HistoryArg::MajorHeating => (true, true),
        HistoryArg::MajorCooling => (false, true),
        HistoryArg::MinorHeating => (true, false),
        HistoryArg::MinorCooling => (false, false),
    };
    let v_max = model.supply.max_voltage_v;
    let (lo, hi) = (thermal.ambient_c, thermal.steady_state_c(v_max));
    let temperature_at =
        |strain: f64| sma_model::major_branch_temperature(&model.tanh, heating, strain, lo, hi);
    let strains_pct: Vec<f64> = policy.strain_nodes.iter().map(|s| s * 100.0).collect();
    let goals_pct: Vec<f64> = policy.goal_nodes.iter().map(|g| g * 100.0).collect();
    let table = policy.as_ref();
    let values: Vec<Vec<f64>> = policy
        .strain_nodes
        .iter()
        .map(|&strain| {
            let t = temperature_at(strain);
            let second = match policy.space {
                Space::VoltageStrain => thermal.voltage_for_steady_state(t).unwrap_or(0.0),
                Space::TemperatureStrain => t,
            };
            policy
                .goal_nodes
                .iter()
                .map(|&goal| {
                    table.lookup(&PolicyInput {
                        strain,
                        second,
                        heating,
                        major,
                        goal,
                    })
                })
                .collect()
        })
        .collect();
    let branch = match history {
        HistoryArg::MajorHeating => "on the major heating branch",
        HistoryArg::MajorCooling => "on the major cooling branch",
        HistoryArg::MinorHeating => "on a minor branch, heating",
        HistoryArg::MinorCooling => "on a minor branch, cooling",
    };
    plot::heat_map(
        out,
        &HeatMap {
            xs: &strains_pct,
            ys: &goals_pct,
            values,
            value_name: "voltage (V)",
            title: &format!(
                "Policy ({}): voltage to hold, wire {branch}",
                policy.space.name()
            ),
            x_desc: "measured strain (%)",
            y_desc: "goal strain (%)",
        },
    )
}

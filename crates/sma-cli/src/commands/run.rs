//! `sma run`: goals reached by the device's own table, measured on its
//! stream ([`sma_session::standalone`]).

use std::path::PathBuf;
use std::sync::atomic::Ordering;

use clap::Args;
use sma_model::ModelConfig;
use sma_session::standalone::{
    DEFAULT_RUN_ACTIONS, Electrical, GoalRun, Run, RunError, RunOptions, StandaloneReport, seconds,
    wide,
};

use super::plant::{connect_device, device_error};
use crate::error::CliError;
use crate::output::write_json;

/// Reach goals by the device's own table lookup, with no host in the
/// loop; samples stream back, and give each goal's settling time (from the
/// run's start until the strain entered the tolerance band for the last
/// time) and peak temperature. The start is the last streamed sample
/// before the device flagged the run: on a link that loses samples (a
/// QEMU board, whose clock jumps ahead of its pty) the settling time is an
/// upper bound.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Goals, % strain: one, or several (`--goal 2.2,0.8`) run one after
    /// the other, each from where the last left the wire; a goal not
    /// reached does not stop the next.
    #[arg(long, value_name = "PCT", value_delimiter = ',', num_args = 1.., required = true)]
    goal: Vec<f64>,
    /// Goal tolerance, ± % strain (default: the table's).
    #[arg(long, value_name = "PCT")]
    tolerance: Option<f64>,
    /// Actions allowed for each goal.
    #[arg(long, default_value_t = DEFAULT_RUN_ACTIONS, value_name = "N")]
    max_actions: u16,
    /// Samples streamed back per device second, for the settling time and
    /// the peak temperature [default: 50, or less where the device's link
    /// carries less, or more than 1,000 samples a wall second, at its time
    /// scale: 1 on a QEMU board].
    #[arg(long, value_name = "HZ")]
    rate: Option<f64>,
    /// What the device closes its loop on: `position` (its position
    /// transducer), or the wire's own resistance with the map the flashed
    /// table carries: `resistance` (and the electrical power) or
    /// `resistance+temperature` (and the thermocouple). With a resistive
    /// sensor the device does not read its position channel during a run;
    /// where it has one, it is read after each goal and scores the
    /// estimate (docs/self-sensing.md).
    #[arg(long, default_value = "position", value_name = "SENSOR", value_parser = crate::args::parse_sensor)]
    sensor: sma_model::Sensor,
    #[command(flatten)]
    link: crate::args::LinkArgs,
    /// Log the run (samples, the goal) to MCAP.
    #[arg(long, value_name = "FILE.mcap")]
    log: Option<PathBuf>,
    #[command(flatten)]
    live: crate::live::LiveArgs,
    /// Write the outcome as JSON.
    /// `--json` alone or `--json -`: to standard output, the one-line
    /// summary then on standard error.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
}

/// `sma run`.
pub fn run(cfg: &ModelConfig, args: &RunArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[
        ("--log", args.log.as_deref()),
        ("--json", args.json.as_deref()),
    ])?;
    let options = RunOptions {
        goals_pct: args.goal.clone(),
        tolerance_pct: args.tolerance,
        max_actions: u32::from(args.max_actions),
        rate_hz: args.rate,
        sensor: args.sensor,
    };
    let run = Run::new(&options, (cfg.preisach.strain_min, cfg.preisach.strain_max))?;
    let mut log = crate::log::open(args.log.as_deref(), &args.live, "run", None, cfg)?;
    let length_mm = cfg.wire.length_m * 1e3;
    let c = connect_device(cfg, &args.link.link(cfg))?;
    let (rt, mut daq) = (c.runtime, c.daq);
    let capabilities = daq.info().capabilities;
    let stop = crate::signals::stop_flag();
    let mut log_err = None;
    let (outcome, warnings) = rt.block_on(run.run(&mut daq, &mut |s| {
        if let (Some(log), None) = (&mut log, &log_err) {
            let strain = wide(s.strain);
            if let Err(e) = log.sample_measured(
                seconds(s.time_us),
                wide(s.commanded_v),
                wide(s.temperature_c),
                strain,
                length_mm * (1.0 - strain),
                Electrical::of_sample(s, capabilities),
                None,
            ) {
                log_err = Some(e);
            }
        }
        !stop.load(Ordering::Relaxed)
    }));
    for w in warnings {
        eprintln!("warning: {w}");
    }
    let (report, error) = match outcome {
        Ok(report) => (report, None),
        Err(RunError::Daq { report, source }) => (*report, Some(source)),
        Err(e) => {
            if let Some(log) = log {
                log.finish()?;
            }
            return Err(match e {
                RunError::Start(e) => device_error(e),
                e => CliError::Plant(e.to_string()),
            });
        }
    };
    if let Some(log) = &mut log {
        for g in &report.goals {
            let s = &g.end_sample;
            log.goal(g.started_s, g.goal, g.tolerance)?;
            log.sample_measured(
                g.ended_s,
                wide(s.commanded_v),
                wide(s.temperature_c),
                wide(s.strain),
                length_mm * (1.0 - wide(s.strain)),
                Electrical::of_sample(s, capabilities),
                None,
            )?;
        }
    }
    if let Some(log) = log {
        log.finish()?;
    }
    if let Some(e) = log_err {
        return Err(e.into());
    }
    print(&report, &args.link.port)?;
    if let Some(path) = &args.json {
        write_json(path, &report.to_json())?;
    }
    match error {
        Some(sma_daq::driver::DaqError::Cancelled { .. }) => Err(CliError::Interrupted),
        Some(e) => Err(device_error(e)),
        None if report.reached => Ok(()),
        None => Err(CliError::Plant(format!(
            "{}: {} of {} goals not reached within {} actions",
            args.link.port,
            report.goals_planned - report.reached_count,
            report.goals_planned,
            args.max_actions
        ))),
    }
}

/// One line a goal, then the summary over several.
fn print(report: &StandaloneReport, port: &str) -> Result<(), CliError> {
    let table = report.table.line();
    for g in &report.goals {
        crate::outln!("{}", goal_line(g, &table))?;
    }
    if report.goals_planned > 1 {
        crate::outln!(
            "{port}: settle over {} goal{} reached: mean {}, p95 {}, max {}; peak {}; {}/{} reached within ±{:.3} %; mean {} actions",
            report.reached_count,
            if report.reached_count == 1 { "" } else { "s" },
            fmt_s(report.mean_settle_s),
            fmt_s(report.p95_settle_s),
            fmt_s(report.max_settle_s),
            report
                .peak_temperature_c
                .map_or("—".to_string(), |t| format!("{t:.1} °C")),
            report.reached_count,
            report.goals_planned,
            report.goals.first().map_or(0.0, |g| g.tolerance * 100.0),
            report
                .mean_actions
                .map_or("—".to_string(), |a| format!("{a:.2}")),
        )?;
        if let Some(n) = report.measured_reached_count {
            crate::outln!(
                "{port}: {n}/{} within the tolerance by the position sensor",
                report.goals_planned
            )?;
        }
    }
    Ok(())
}

fn goal_line(g: &GoalRun, table: &str) -> String {
    let verdict = if g.reached { "reached" } else { "NOT reached" };
    let sensed = if g.sensor == sma_model::Sensor::Position.name() {
        String::new()
    } else {
        let measured = g
            .measured_final_pct
            .map_or("no position sensor".to_string(), |m| {
                format!("{m:.3} % measured by the position sensor")
            });
        format!(
            " (estimated from the resistance, --sensor {}; {measured})",
            g.sensor
        )
    };
    format!(
        "goal {:.3} ± {:.3} % {verdict} on the device: settle {}, peak {:.1} °C; {:.3} %{sensed} after {} action{} ({:.1} s device time, table {table}); 0 V applied",
        g.goal * 100.0,
        g.tolerance * 100.0,
        fmt_s(g.settle_s),
        g.peak_temperature_c,
        g.final_strain * 100.0,
        g.actions,
        if g.actions == 1 { "" } else { "s" },
        g.device_time_s,
    )
}

fn fmt_s(x: Option<f64>) -> String {
    x.map_or("—".to_string(), |x| format!("{x:.2} s"))
}

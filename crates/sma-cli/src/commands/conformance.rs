//! `sma conformance --port DEV [--json FILE] [--allow-power]`: what a
//! device gets wrong of `docs/protocol.md`, one line a check
//! (`sma_daq::conformance` holds the checks).

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Args;
use sma_daq::conformance::{Options, Outcome, RawLink, Report, run};

use crate::error::CliError;

/// `sma conformance`.
#[derive(Debug, Args)]
pub struct ConformanceArgs {
    /// The device's serial port (`sma ports` lists ports).
    #[arg(long, value_name = "DEV")]
    port: String,
    /// Baud rate.
    #[arg(long, default_value_t = 115_200, value_name = "N")]
    baud: u32,
    /// How long to wait for a reply, ms.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    timeout_ms: u64,
    /// Also write every check as JSON (name, promise, section, result,
    /// evidence; `-`: standard output).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Run the checks that drive current through the wire (within the
    /// limits the device reports); without it they are skipped.
    #[arg(long)]
    allow_power: bool,
    /// The watchdog the watchdog checks set (at most the device's
    /// ceiling), ms: fed for twice that, then starved for twice that.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    watchdog_ms: u32,
}

/// Runs every check; exits non-zero if one failed.
pub fn run_checks(args: &ConformanceArgs) -> Result<(), CliError> {
    if args.timeout_ms == 0 {
        return Err(CliError::Usage(
            "--timeout-ms 0: a reply needs some time; give at least 1 ms".into(),
        ));
    }
    let rt = sma_daq::driver::runtime(&args.port).map_err(|e| CliError::Plant(e.to_string()))?;
    let stop = crate::signals::stop_flag();
    let timeout = Duration::from_millis(args.timeout_ms);
    if args.watchdog_ms == 0 {
        return Err(CliError::Usage(
            "--watchdog-ms 0: the protocol's watchdog is 1 ms at least".into(),
        ));
    }
    let opts = Options {
        allow_power: args.allow_power,
        watchdog_ms: args.watchdog_ms,
    };
    let report = rt.block_on(async {
        let mut link = RawLink::open(&args.port, args.baud, timeout)
            .map_err(|e| CliError::io(args.port.clone(), e))?;
        Ok::<_, CliError>(run(&mut link, opts, &|| stop.load(Ordering::SeqCst)).await)
    })?;
    print(args, &report)?;
    if let Some(path) = &args.json {
        crate::output::write_json(path, &json(args, &report))?;
    }
    let failed = count(&report, Outcome::Fail);
    match (failed, report.error) {
        (_, Some(e)) if e.kind() == std::io::ErrorKind::Interrupted => Err(CliError::Interrupted),
        (_, Some(e)) => Err(CliError::io(args.port.clone(), e)),
        (0, None) => Ok(()),
        (n, None) => Err(CliError::Plant(format!(
            "{}: {n} check(s) failed (the FAIL lines above)",
            args.port
        ))),
    }
}

fn count(report: &Report, outcome: Outcome) -> usize {
    report.checks.iter().filter(|c| c.result == outcome).count()
}

fn print(args: &ConformanceArgs, report: &Report) -> Result<(), CliError> {
    for c in &report.checks {
        crate::output::stdout_fmt(format_args!(
            "{} {}: {}\n",
            c.result.label(),
            c.name,
            c.evidence
        ))?;
    }
    crate::output::stdout_fmt(format_args!(
        "{}: {} passed, {} failed, {} skipped of {} checks{}{}\n",
        args.port,
        count(report, Outcome::Pass),
        count(report, Outcome::Fail),
        count(report, Outcome::Skip),
        report.checks.len(),
        if args.allow_power {
            ""
        } else {
            " (without --allow-power)"
        },
        report
            .error
            .as_ref()
            .map_or(String::new(), |e| format!("; stopped early: {e}"))
    ))
}

fn json(args: &ConformanceArgs, report: &Report) -> serde_json::Value {
    let device = report.info.map(|i| {
        serde_json::json!({
            "name": i.name(),
            "firmware_version": i.firmware_version,
            "protocol_version": i.protocol_version,
            "capabilities": i.capabilities,
            "time_scale": sma_daq::protocol::wide(i.time_scale),
        })
    });
    serde_json::json!({
        "port": args.port,
        "allow_power": args.allow_power,
        "device": device,
        "checks": report.checks,
        "summary": {
            "passed": count(report, Outcome::Pass),
            "failed": count(report, Outcome::Fail),
            "skipped": count(report, Outcome::Skip),
        },
        "error": report.error.as_ref().map(|e| e.to_string()),
    })
}

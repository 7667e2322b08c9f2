//! `sma conformance --port DEV [--json FILE]`: what a device gets wrong of
//! `docs/protocol.md`, one line a check (`sma_daq::conformance`).

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;
use sma_daq::conformance::{RawLink, run};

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
    /// Also write the checks as JSON (`-`: standard output).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// Runs every check; exits non-zero if one failed.
pub fn run_checks(args: &ConformanceArgs) -> Result<(), CliError> {
    let rt = sma_daq::driver::runtime(&args.port).map_err(|e| CliError::Plant(e.to_string()))?;
    let timeout = Duration::from_millis(args.timeout_ms.max(1));
    let (checks, error) = rt.block_on(async {
        let mut link = RawLink::open(&args.port, args.baud, timeout)
            .map_err(|e| CliError::io(args.port.clone(), e))?;
        Ok::<_, CliError>(run(&mut link).await)
    })?;
    for c in &checks {
        let verdict = if c.passed { "pass" } else { "FAIL" };
        crate::output::stdout_fmt(format_args!(
            "{verdict} {}: {} — {}\n",
            c.name, c.promise, c.evidence
        ))?;
    }
    let failed = checks.iter().filter(|c| !c.passed).count();
    crate::output::stdout_fmt(format_args!(
        "{}: {} of {} checks passed{}\n",
        args.port,
        checks.len() - failed,
        checks.len(),
        error
            .as_ref()
            .map_or(String::new(), |e| format!("; the port failed: {e}"))
    ))?;
    if let Some(path) = &args.json {
        let value = serde_json::to_value(&checks).map_err(|e| CliError::Plant(e.to_string()))?;
        crate::output::write_json(
            path,
            &serde_json::json!({ "port": args.port, "checks": value }),
        )?;
    }
    match (failed, error) {
        (0, None) => Ok(()),
        (_, Some(e)) => Err(CliError::io(args.port.clone(), e)),
        (n, None) => Err(CliError::Plant(format!(
            "{}: {n} check(s) failed",
            args.port
        ))),
    }
}

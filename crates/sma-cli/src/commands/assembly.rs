//! `sma learn --assembly NAME` and `sma test --assembly NAME`: an assembly
//! of wires learned and tested in simulation ([`sma_session::assembly`]).

use std::path::Path;

use sma_session::assembly::{
    self, AssemblyController, AssemblyLearn, AssemblyPolicy, AssemblyReport, AssemblyTest,
};

use crate::error::CliError;
use crate::output::write_json;

/// `--port` and `--rig` drive one wire: refused beside `--assembly`.
pub fn check_simulated(name: &str, port: &crate::args::PortArgs) -> Result<(), CliError> {
    if port.port.is_some() || port.rig.is_some() {
        return Err(CliError::Usage(format!(
            "--assembly {name} runs in simulation only: --port and --rig drive a single wire"
        )));
    }
    Ok(())
}

/// Refuses the first of `given` (a one-wire option, whether it was given)
/// that was given, by name: an assembly's session (`what`: `learning` or
/// `test`) takes only `takes`, and ignores nothing silently.
pub fn refuse_single_wire(
    name: &str,
    what: &str,
    given: &[(&str, bool)],
    takes: &str,
) -> Result<(), CliError> {
    match given.iter().find(|(_, g)| *g) {
        Some((flag, _)) => Err(CliError::Usage(format!(
            "{flag} is not available with --assembly {name} (an assembly's {what} takes {takes})"
        ))),
        None => Ok(()),
    }
}

/// Whether `name` is the platform (its tolerance in degrees, its goals
/// tilts).
pub fn is_platform(name: &str) -> bool {
    name == sma_model::assembly::AssemblyPreset::Platform.name()
}

/// Learns and writes the policy; the summary to `json` if given.
pub fn learn(
    name: &str,
    episodes: u64,
    tolerance_pct: f64,
    eta: f64,
    seed: u64,
    out: &Path,
    json: Option<&Path>,
) -> Result<(), CliError> {
    crate::atomic::check_flags(&[("--out", Some(out)), ("--json", json)])?;
    let platform = is_platform(name);
    let opts = AssemblyLearn {
        assembly: name.to_string(),
        episodes,
        // The platform's tolerance is in degrees on each tilt.
        tolerance: if platform {
            tolerance_pct
        } else {
            tolerance_pct / 100.0
        },
        eta,
        seed,
    };
    let policy = assembly::learn_policy(&opts).map_err(CliError::Usage)?;
    let text = serde_json::to_string_pretty(&policy)
        .map_err(|e| CliError::io(out.display().to_string(), e.into()))?;
    crate::atomic::write(out, format!("{text}\n").as_bytes())?;
    let mut summary = serde_json::json!({
        "assembly": policy.assembly,
        "episodes": policy.episodes,
        "goal_nodes": policy.table.goals.len(),
        "table_bytes": policy.table.bytes(),
        "policy": out.display().to_string(),
    });
    let (key, value) = if platform {
        ("tolerance_deg", policy.tolerance)
    } else {
        ("tolerance_pct", policy.tolerance * 100.0)
    };
    summary[key] = value.into();
    if let Some(path) = json {
        write_json(path, &summary)?;
    }
    crate::outln!(
        "learned the {} for {episodes} episodes: {} goal nodes, table {} B → {}",
        policy.assembly,
        policy.table.goals.len(),
        policy.table.bytes(),
        out.display()
    )?;
    Ok(())
}

/// The policy `controller` reads (the learned one's from `policy`).
fn read_for(
    controller: AssemblyController,
    policy: &Path,
    assembly: &str,
) -> Result<Option<AssemblyPolicy>, CliError> {
    match controller {
        AssemblyController::Policy => Ok(Some(
            assembly::read_policy(policy, assembly).map_err(CliError::Usage)?,
        )),
        AssemblyController::Pid => Ok(None),
    }
}

/// Writes a test's report to `json`, if given.
fn report_json<T: serde::Serialize>(json: Option<&Path>, report: &T) -> Result<(), CliError> {
    if let Some(path) = json {
        let v = serde_json::to_value(report)
            .map_err(|e| CliError::io(path.display().to_string(), e.into()))?;
        write_json(path, &v)?;
    }
    Ok(())
}

/// Tests `controller` (reading the policy from `policy` for the learned
/// one) and prints the one-line summary; the report to `json` if given.
pub fn test(
    opts: &AssemblyTest,
    controller: AssemblyController,
    policy: &Path,
    json: Option<&Path>,
) -> Result<(), CliError> {
    crate::atomic::check_flags(&[("--json", json)])?;
    let p = read_for(controller, policy, &opts.assembly)?;
    let report = assembly::test(opts, controller, p.as_ref()).map_err(CliError::Usage)?;
    report_json(json, &report)?;
    crate::outln!("{}", line(&report))?;
    Ok(())
}

fn line(r: &AssemblyReport) -> String {
    let s = &r.summary;
    format!(
        "{} on the {}: {:.1} % of {} goals within ±{:.3} % of the wire length; settle up {:.3} s, down {:.3} s; \
         {:.1} actions; peak {:.1} MPa; {} overloaded, {} slack at the goal; {:.2} J a case",
        s.controller,
        r.assembly,
        s.success_rate * 100.0,
        s.cases,
        r.tolerance * 100.0,
        s.up.mean_settle_s,
        s.down.mean_settle_s,
        s.mean_actions,
        s.peak_stress_mpa,
        s.overload_cases,
        s.slack_at_goal_cases,
        s.mean_energy_j
    )
}

/// `sma test --assembly platform`: the learned table or the PID on random
/// reachable tilts (or `tilts`, degrees), on the preset or its variant
/// `set`.
pub fn test_platform(
    opts: &AssemblyTest,
    controller: AssemblyController,
    policy: &Path,
    tilts: &[(f64, f64)],
    set: &[(String, f64)],
    json: Option<&Path>,
) -> Result<(), CliError> {
    crate::atomic::check_flags(&[("--json", json)])?;
    let p = read_for(controller, policy, &opts.assembly)?;
    let r = assembly::platform::test(opts, controller, p.as_ref(), tilts, set)
        .map_err(CliError::Usage)?;
    report_json(json, &r)?;
    let s = &r.summary;
    crate::outln!(
        "{} on the platform: {:.1} % of {} goals within ±{}° on both tilts; {:.2} actions (at most {}); \
         settle {:.3} s (p95 {:.3} s); peak {:.1} MPa; {} overloaded, {} slack at the goal; {:.2} J a case",
        s.controller,
        s.success_rate * 100.0,
        s.cases,
        r.tolerance_deg,
        s.mean_actions,
        s.max_actions,
        s.mean_settle_s,
        s.p95_settle_s,
        s.peak_stress_mpa,
        s.overload_cases,
        s.slack_at_goal_cases,
        s.mean_energy_j
    )?;
    Ok(())
}

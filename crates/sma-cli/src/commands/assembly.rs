//! `sma learn --assembly NAME` and `sma test --assembly NAME`: an assembly
//! of wires learned and tested in simulation ([`sma_session::assembly`]).

use std::path::Path;

use sma_model::assembly::AssemblyState;
use sma_session::assembly::{
    self, AssemblyController, AssemblyLearn, AssemblyPolicy, AssemblyReport, AssemblyTest,
    CaseGoal, CaseTrace,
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

/// Where a session's results go: the policy (`--out`, learning only), the
/// report (`--json`), the MCAP log (`--log`, testing only), and whether a
/// progress bar is drawn (not `--quiet`).
#[derive(Debug, Clone, Copy)]
pub struct Outputs<'a> {
    /// `--out`.
    pub out: Option<&'a Path>,
    /// `--json`.
    pub json: Option<&'a Path>,
    /// `--log`.
    pub log: Option<&'a Path>,
    /// `--quiet`.
    pub quiet: bool,
}

/// Learns and writes the policy to `outputs.out`; the summary to its
/// `json` if given.
pub fn learn(
    name: &str,
    episodes: u64,
    tolerance_pct: f64,
    eta: f64,
    seed: u64,
    outputs: Outputs<'_>,
) -> Result<(), CliError> {
    let Outputs {
        out, json, quiet, ..
    } = outputs;
    let out = out.ok_or_else(|| CliError::Usage("--out: learning writes a policy".into()))?;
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
    let bar = crate::observer::bar(episodes, quiet, "learning");
    let learned = assembly::learn_policy_observed(&opts, &mut |n| {
        if let Some(b) = &bar {
            b.set_position(n);
        }
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let policy = learned.map_err(CliError::Usage)?;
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

/// An assembly test's MCAP log (`--log`): the session's metadata, a
/// channel per wire (`/sma/wire/<i>`, `sma.WireSample`: its voltage,
/// temperature, phase, stress, force, strain, length) and the pose's
/// (`/sma/assembly`), every sample of every case from its start; for the
/// pair, each case's goal and outcome on `/sma/goal` and `/sma/episodes`
/// (in % of the wire length, as a single wire's strain).
struct TraceLog {
    path: std::path::PathBuf,
    header: (String, String),
    wires: usize,
    /// Begun with the first case: a session refused before it (a bad
    /// `--cases` or `--tolerance`) writes no file.
    log: Option<sma_log::Log>,
    length_m: f64,
    cases: u64,
    error: Option<CliError>,
}

impl TraceLog {
    fn new(path: &Path, name: &str, wires: usize, config_toml: String) -> Result<Self, CliError> {
        crate::atomic::check_target(path)?;
        // Every preset's wires are the thesis wire (no `--assembly-set`
        // key changes its length): the pose's percentages are of it.
        let length_m = sma_model::assembly::AssemblyPreset::Pair
            .wire()
            .map_err(|e| CliError::Usage(e.to_string()))?
            .params()
            .length_m;
        Ok(Self {
            path: path.to_path_buf(),
            header: (format!("# sma test --assembly {name}\n"), config_toml),
            wires,
            log: None,
            length_m,
            cases: 0,
            error: None,
        })
    }

    /// Writes one case; the first error is kept (and the rest skipped).
    fn case<const N: usize>(&mut self, c: CaseTrace<N>) {
        if self.error.is_some() {
            return;
        }
        if self.log.is_none() {
            let header = sma_log::Header {
                command: "test",
                seed: None,
                config_toml: format!("{}{}", self.header.0, self.header.1),
                max_temperature_c: crate::config::safety().0.max_temperature_c,
            };
            match sma_log::Log::create(&self.path, &header)
                .and_then(|mut log| log.add_assembly_channels(self.wires).map(|()| log))
            {
                Ok(log) => self.log = Some(log),
                Err(e) => {
                    self.error = Some(e.into());
                    return;
                }
            }
        }
        if let Err(e) = self.write(&c) {
            self.error = Some(e.into());
        }
    }

    fn write<const N: usize>(&mut self, c: &CaseTrace<N>) -> Result<(), sma_log::Error> {
        let Some(log) = self.log.as_mut() else {
            return Ok(());
        };
        self.cases += 1;
        let t0 = c.states.first().map_or(0.0, |s| s.time_s);
        let (goal_pct, tilt) = match c.goal {
            CaseGoal::Position { goal, tolerance } => {
                log.goal(t0, goal, tolerance)?;
                (Some(goal * 100.0), None)
            }
            CaseGoal::Tilt { goal_deg, .. } => (None, Some(goal_deg)),
        };
        for s in &c.states {
            Self::state(log, self.length_m, s, goal_pct, tilt)?;
        }
        if let CaseGoal::Position { goal, tolerance } = c.goal {
            let t_end = c.states.last().map_or(t0, |s| s.time_s);
            let peak = c
                .states
                .iter()
                .flat_map(|s| s.members.iter().map(|m| m.wire.temperature_c))
                .fold(f64::NEG_INFINITY, f64::max);
            log.message(
                t_end,
                &sma_log::Episode {
                    episode: self.cases,
                    goal_pct: goal * 100.0,
                    tolerance_pct: tolerance * 100.0,
                    actions: u64::from(c.actions),
                    success: c.success,
                    epsilon: 0.0,
                    settle_s: Some(c.settle_s).filter(|s| c.success && s.is_finite()),
                    peak_temperature_c: Some(peak).filter(|t| t.is_finite()),
                },
            )?;
        }
        Ok(())
    }

    fn state<const N: usize>(
        log: &mut sma_log::Log,
        length_m: f64,
        s: &AssemblyState<N>,
        goal_pct: Option<f64>,
        tilt: Option<(f64, f64)>,
    ) -> Result<(), sma_log::Error> {
        for (i, m) in s.members.iter().enumerate() {
            log.wire_sample(&sma_log::WireSample {
                t_s: s.time_s,
                wire: i as u32,
                voltage_v: m.wire.voltage_v,
                temperature_c: m.wire.temperature_c,
                phase_fraction: m.wire.phase_fraction,
                stress_mpa: m.stress_mpa,
                force_n: m.force_n,
                strain_pct: m.strain.total * 100.0,
                length_mm: m.length_m * 1e3,
                shift_c: m.shift_c,
                slack: m.slack,
                energy_j: m.energy_j,
            })?;
        }
        log.message(
            s.time_s,
            &sma_log::AssemblyPose {
                t_s: s.time_s,
                position_mm: s.pose.position_m * 1e3,
                position_pct: s.pose.position_m / length_m * 100.0,
                tilt_x_deg: s.pose.tilt_x_rad.to_degrees(),
                tilt_y_deg: s.pose.tilt_y_rad.to_degrees(),
                force_n: s.force_n,
                faults: s.faults.bits(),
                goal_pct,
                goal_tilt_x_deg: tilt.map(|t| t.0),
                goal_tilt_y_deg: tilt.map(|t| t.1),
            },
        )
    }

    /// Finishes the file (always: a failed session's log is whole too);
    /// the first write error, if any, then the finish's.
    fn finish(self) -> Result<(), CliError> {
        let done = self.log.map(sma_log::Log::finish);
        if let Some(e) = self.error {
            return Err(e);
        }
        if let Some(done) = done {
            done?;
        }
        Ok(())
    }
}

/// Where a test's cases go as they end: the progress bar, and the log if
/// there is one.
struct CaseOut {
    bar: Option<indicatif::ProgressBar>,
    trace: Option<TraceLog>,
}

impl CaseOut {
    fn new(cases: usize, quiet: bool, trace: Option<TraceLog>) -> Self {
        Self {
            bar: crate::observer::bar(cases as u64, quiet, "testing"),
            trace,
        }
    }

    fn case<const N: usize>(&mut self, c: CaseTrace<N>) {
        if let Some(b) = &self.bar {
            b.inc(1);
        }
        if let Some(t) = self.trace.as_mut() {
            t.case(c);
        }
    }

    /// Clears the bar and finishes the log (whatever the session's result).
    fn finish(self) -> Result<(), CliError> {
        if let Some(b) = self.bar {
            b.finish_and_clear();
        }
        self.trace.map_or(Ok(()), TraceLog::finish)
    }
}

/// Tests `controller` (reading the policy from `policy` for the learned
/// one) and prints the one-line summary; the report to `json` if given,
/// every case's samples to the MCAP `log` if given.
pub fn test(
    opts: &AssemblyTest,
    controller: AssemblyController,
    policy: &Path,
    outputs: Outputs<'_>,
) -> Result<(), CliError> {
    let Outputs {
        json, log, quiet, ..
    } = outputs;
    crate::atomic::check_flags(&[("--json", json), ("--log", log)])?;
    let p = read_for(controller, policy, &opts.assembly)?;
    let config = sma_model::assembly::AssemblyPreset::Pair.config();
    let trace = log
        .map(|path| TraceLog::new(path, &opts.assembly, 2, toml_of(&config)))
        .transpose()?;
    let mut cases = CaseOut::new(opts.cases, quiet, trace);
    let result = assembly::test_traced(opts, controller, p.as_ref(), log.is_some(), &mut |c| {
        cases.case(c)
    });
    cases.finish()?;
    let report = result.map_err(CliError::Usage)?;
    report_json(json, &report)?;
    crate::outln!("{}", line(&report))?;
    Ok(())
}

/// An assembly's configuration as TOML, for a log's metadata.
fn toml_of(config: &sma_model::assembly::AssemblyConfig) -> String {
    toml::to_string(config).unwrap_or_default()
}

fn line(r: &AssemblyReport) -> String {
    let s = &r.summary;
    // A direction without a success has no settle to average: it says so.
    let settle = |d: &sma_rl::pair::eval::DirectionSummary| {
        if d.successes == 0 {
            format!("none of {}", d.cases)
        } else {
            format!("{:.3} s", d.mean_settle_s)
        }
    };
    format!(
        "{} on the {}: {:.1} % of {} goals within ±{:.3} % of the wire length; settle up {}, down {}; \
         {:.1} actions; peak {:.1} MPa; {} overloaded, {} slack at the goal; {:.2} J a case",
        s.controller,
        r.assembly,
        s.success_rate * 100.0,
        s.cases,
        r.tolerance * 100.0,
        settle(&s.up),
        settle(&s.down),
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
    outputs: Outputs<'_>,
) -> Result<(), CliError> {
    let Outputs {
        json, log, quiet, ..
    } = outputs;
    crate::atomic::check_flags(&[("--json", json), ("--log", log)])?;
    let p = read_for(controller, policy, &opts.assembly)?;
    let trace = match log {
        Some(path) => {
            let config = assembly::platform::config(set).map_err(CliError::Usage)?;
            Some(TraceLog::new(path, &opts.assembly, 3, toml_of(&config))?)
        }
        None => None,
    };
    let mut cases = CaseOut::new(opts.cases, quiet, trace);
    let result = assembly::platform::test_traced(
        opts,
        controller,
        p.as_ref(),
        tilts,
        set,
        log.is_some(),
        &mut |c| cases.case(c),
    );
    cases.finish()?;
    let r = result.map_err(CliError::Usage)?;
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

//! Learning and testing an assembly of wires in simulation (`sma learn
//! --assembly pair`, `sma test --assembly pair`): the pair plant, its hold
//! table and its PID baseline of [`sma_rl::pair`], and the policy file that
//! records the assembly. One implementation for every front-end.

use std::path::Path;

pub mod platform;

use serde::{Deserialize, Serialize};
use sma_model::assembly::{AssemblyPreset, AssemblyState};
use sma_rl::pair::control::{Learned, PairPid, PairTable, learn_observed};
use sma_rl::pair::eval::{PairOutcome, PairSummary, cases, evaluate_each};
use sma_rl::pair::{PairPlant, assembly_by_name, fast_for};
use sma_rl::plant::Plant;

/// The `format` field of an assembly's policy file.
pub const FORMAT: &str = "sma-assembly-policy";
/// Its version.
pub const VERSION: u32 = 1;
/// The supply limit of the simulated pair, V (the thesis supply).
pub const MAX_VOLTAGE_V: f64 = 2.8;
/// Goal nodes every this far, fraction of the wire length (0.04 %).
pub const GOAL_STEP: f64 = 0.0004;
/// The goals leave this fraction of the reachable stroke at each end.
pub const GOAL_MARGIN: f64 = 0.1;

/// A learned assembly policy as written to its file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AssemblyPolicy {
    /// [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// The assembly it controls (`pair`, `platform`).
    pub assembly: String,
    /// Goal tolerance it was learned for: a fraction of the wire length
    /// (the pair), degrees on each tilt (the platform).
    pub tolerance: f64,
    /// Episodes learned.
    pub episodes: u64,
    /// Seed of the learning.
    pub seed: u64,
    /// The wires' time constant the fast moves force with, s.
    pub tau_s: f64,
    /// The table.
    pub table: PairTable,
}

/// What a learning run is asked to do.
#[derive(Debug, Clone, PartialEq)]
pub struct AssemblyLearn {
    /// The assembly's name (`--assembly`).
    pub assembly: String,
    /// Episodes.
    pub episodes: u64,
    /// Tolerance, fraction (degrees for the platform).
    pub tolerance: f64,
    /// Step size of the hindsight updates.
    pub eta: f64,
    /// Seed.
    pub seed: u64,
}

fn plant() -> Result<PairPlant<sma_model::TanhHysteresis<{ sma_model::TANH_MEMORY }>>, String> {
    PairPlant::preset(MAX_VOLTAGE_V, 0.5).map_err(|e| format!("the pair preset: {e}"))
}

/// The goal range of a plant, fractions: its reachable range less
/// [`GOAL_MARGIN`] at each end (what learning, testing and Python's
/// `sma/Pair-v0` draw goals in).
pub fn goal_range<P: Plant>(p: &P) -> (f64, f64) {
    let (lo, hi) = p.reachable_range().unwrap_or((0.0, 0.0));
    let m = GOAL_MARGIN * (hi - lo);
    (lo + m, hi - m)
}

fn check_tolerance(tolerance: f64, origin: &str) -> Result<(), String> {
    if tolerance.is_finite() && tolerance > 0.0 && tolerance < 0.01 {
        Ok(())
    } else {
        Err(format!(
            "{origin} {} %: must be above 0 and below 1 % of the wire length",
            tolerance * 100.0
        ))
    }
}

/// The preset `name` names, refused by name when it is not learnable.
pub fn preset(name: &str) -> Result<AssemblyPreset, String> {
    assembly_by_name(name)
}

/// Learns a policy for the assembly.
pub fn learn_policy(opts: &AssemblyLearn) -> Result<AssemblyPolicy, String> {
    learn_policy_observed(opts, &mut |_| {})
}

/// [`learn_policy`], telling `done` the episodes learned after each (for a
/// progress bar).
pub fn learn_policy_observed(
    opts: &AssemblyLearn,
    done: &mut dyn FnMut(u64),
) -> Result<AssemblyPolicy, String> {
    let preset = preset(&opts.assembly)?;
    if preset == AssemblyPreset::Platform {
        return platform::learn_policy_observed(opts, done);
    }
    check_tolerance(opts.tolerance, "--tolerance")?;
    if !(opts.eta.is_finite() && opts.eta > 0.0 && opts.eta <= 1.0) {
        return Err(format!("--eta {}: must be in (0, 1]", opts.eta));
    }
    let mut p = plant()?;
    let (lo, hi) = p.reachable_range().unwrap_or((0.0, 0.0));
    let goals = goal_range(&p);
    let step = GOAL_STEP * opts.tolerance.max(0.0005) / 0.0005;
    let table = PairTable::new(
        PairTable::grid(goals.0, goals.1, step),
        (lo, hi),
        MAX_VOLTAGE_V,
    );
    let fast = fast_for(&p, 0.0);
    let mut ctrl = Learned::new(table, fast, 0.6 * opts.tolerance);
    learn_observed(&mut p, &mut ctrl, opts.episodes, opts.eta, opts.seed, done)
        .map_err(|e| format!("learning on the pair: {e}"))?;
    Ok(AssemblyPolicy {
        format: FORMAT.into(),
        version: VERSION,
        assembly: preset.name().into(),
        tolerance: opts.tolerance,
        episodes: opts.episodes,
        seed: opts.seed,
        tau_s: fast.tau_s,
        table: ctrl.table,
    })
}

/// Reads an assembly policy from `path`: a single-wire policy (no
/// `assembly` field) or another assembly's is refused, naming the file
/// and what it holds.
pub fn read_policy(path: &Path, assembly: &str) -> Result<AssemblyPolicy, String> {
    preset(assembly)?;
    let bytes = crate::config::read_bounded(path, 64 << 20, "policy")
        .map_err(|e| format!("policy {}: {e}", path.display()))?;
    let v: serde_json::Value = serde_json::from_slice(&bytes)
        .map_err(|e| format!("policy {}: not JSON: {e}", path.display()))?;
    match v.get("assembly").and_then(|a| a.as_str()) {
        None => {
            return Err(format!(
                "policy {} is a single-wire policy (it records no assembly); \
                 learn one with `sma learn --assembly {assembly}`",
                path.display()
            ));
        }
        Some(a) if a != assembly => {
            return Err(format!(
                "policy {} is for the assembly {a:?}, not --assembly {assembly}",
                path.display()
            ));
        }
        Some(_) => {}
    }
    let p: AssemblyPolicy =
        serde_json::from_value(v).map_err(|e| format!("policy {}: {e}", path.display()))?;
    if p.format != FORMAT || p.version != VERSION {
        return Err(format!(
            "policy {}: format {:?} version {}, this build reads {FORMAT:?} version {VERSION}",
            path.display(),
            p.format,
            p.version
        ));
    }
    let per_goal = if assembly == AssemblyPreset::Platform.name() {
        sma_rl::platform::control::ROWS
    } else {
        4 * sma_rl::pair::control::START_CELLS
    };
    let rows = per_goal * p.table.goals.len();
    if p.table.goals.len() < 2 || p.table.holds.len() != rows {
        return Err(format!(
            "policy {}: {} holds for {} goal nodes, expected {rows}",
            path.display(),
            p.table.holds.len(),
            p.table.goals.len()
        ));
    }
    Ok(p)
}

/// Which controller `sma test --assembly` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AssemblyController {
    /// The learned table with fast moves and its trim.
    Policy,
    /// PID per channel.
    Pid,
}

/// What a test run is asked to do.
#[derive(Debug, Clone, PartialEq)]
pub struct AssemblyTest {
    /// The assembly's name.
    pub assembly: String,
    /// Cases.
    pub cases: usize,
    /// Seed of the cases.
    pub seed: u64,
    /// Tolerance, fraction (default: the policy's, else 0.05 %); degrees
    /// for the platform (default the policy's, else 0.05°).
    pub tolerance: Option<f64>,
}

/// A test's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AssemblyReport {
    /// The assembly.
    pub assembly: String,
    /// Tolerance, fraction of the wire length.
    pub tolerance: f64,
    /// The wire length the positions are fractions of, m.
    pub wire_length_m: f64,
    /// The goals' range, fractions.
    pub goal_range: (f64, f64),
    /// The figures.
    pub summary: PairSummary,
    /// Every case.
    pub cases: Vec<PairOutcome>,
}

/// A case's goal, as a log records it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CaseGoal {
    /// The pair's position, fraction of the wire length, and its tolerance.
    Position {
        /// The goal.
        goal: f64,
        /// The tolerance.
        tolerance: f64,
    },
    /// The platform's tilts about x and y, degrees, and the tolerance on each.
    Tilt {
        /// The goal.
        goal_deg: (f64, f64),
        /// The tolerance, degrees.
        tolerance_deg: f64,
    },
}

/// One case as a log records it: its goal, what it did, and the state of
/// every sample from its start (each wire's temperature, stress, strain;
/// the pose).
#[derive(Debug, Clone, PartialEq)]
pub struct CaseTrace<const N: usize> {
    /// The goal.
    pub goal: CaseGoal,
    /// Within the tolerance at the end and through the tail.
    pub success: bool,
    /// Decisions taken.
    pub actions: u32,
    /// From the start to staying within the tolerance, s.
    pub settle_s: f64,
    /// The samples' states, the case's start first.
    pub states: Vec<AssemblyState<N>>,
}

/// Where a test sends each case's [`CaseTrace`] as it ends (its states
/// only where the test records them: `record`).
pub type TraceSink<'a, const N: usize> = &'a mut dyn FnMut(CaseTrace<N>);

/// Tests `controller` (the learned `policy` for [`AssemblyController::Policy`]).
pub fn test(
    opts: &AssemblyTest,
    controller: AssemblyController,
    policy: Option<&AssemblyPolicy>,
) -> Result<AssemblyReport, String> {
    test_traced(opts, controller, policy, false, &mut |_| {})
}

/// [`test()`], each case to `sink` as it ends, with the states of its
/// samples if `record` (else none).
pub fn test_traced(
    opts: &AssemblyTest,
    controller: AssemblyController,
    policy: Option<&AssemblyPolicy>,
    record: bool,
    sink: TraceSink<'_, 2>,
) -> Result<AssemblyReport, String> {
    let preset = preset(&opts.assembly)?;
    if preset != AssemblyPreset::Pair {
        return Err(format!(
            "--assembly {}: tested by its own session (assembly::platform::test)",
            preset.name()
        ));
    }
    let tolerance = opts
        .tolerance
        .or(policy.map(|p| p.tolerance))
        .unwrap_or(0.0005);
    check_tolerance(tolerance, "--tolerance")?;
    if opts.cases == 0 {
        return Err("--cases 0: at least one case".into());
    }
    let mut p = plant()?;
    if record {
        p.record();
    }
    let goals = goal_range(&p);
    let cs = cases(opts.cases, goals, tolerance, opts.seed);
    let run = |e| format!("testing on the pair: {e}");
    let each = |o: &PairOutcome, states: Vec<AssemblyState<2>>| {
        sink(CaseTrace {
            goal: CaseGoal::Position {
                goal: o.case.goal,
                tolerance,
            },
            success: o.success,
            actions: o.actions,
            settle_s: o.settle_s,
            states,
        });
    };
    let (summary, outs) = match controller {
        AssemblyController::Pid => {
            evaluate_each(&mut p, &mut PairPid::new(), &cs, tolerance, each).map_err(run)?
        }
        AssemblyController::Policy => {
            let policy = policy.ok_or("--controller policy needs --policy")?;
            let fast = sma_policy::pulse::Fast {
                tau_s: policy.tau_s,
                dwell_s: 0.0,
            };
            let mut c = Learned::new(policy.table.clone(), fast, 0.6 * tolerance);
            evaluate_each(&mut p, &mut c, &cs, tolerance, each).map_err(run)?
        }
    };
    Ok(AssemblyReport {
        assembly: preset.name().into(),
        tolerance,
        wire_length_m: p.length_m(),
        goal_range: goals,
        summary,
        cases: outs,
    })
}

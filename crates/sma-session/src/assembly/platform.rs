//! `sma learn --assembly platform` and `sma test --assembly platform`: the
//! platform of three wires ([`sma_rl::platform`]), learned into the same
//! policy file as the pair's (its `tolerance` in degrees, its table the
//! platform's wire table) and tested with the learned table or the PID.

use serde::Serialize;
use sma_model::assembly::{AssemblyConfig, AssemblyPreset, AssemblyState};
use sma_policy::pulse::Fast;
use sma_rl::platform::control::{PlatformLearned, PlatformPid, learn_observed, new_table};
use sma_rl::platform::eval::{
    PlatformCase, PlatformOutcome, PlatformSummary, cases, evaluate_each,
};
use sma_rl::platform::{PlatformPlant, Window};

use super::{
    AssemblyController, AssemblyLearn, AssemblyPolicy, AssemblyTest, CaseGoal, CaseTrace, FORMAT,
    MAX_VOLTAGE_V, TraceSink, VERSION,
};

/// The default tolerance on each tilt, degrees.
pub const TOLERANCE_DEG: f64 = 0.05;
/// The learning's step size is the pair's; the aim is this share of the
/// tolerance.
pub const AIM: f64 = 0.6;

type Plant = PlatformPlant<sma_model::TanhHysteresis<{ sma_model::TANH_MEMORY }>>;

/// The platform preset with `set` (`key=value` pairs of
/// [`AssemblyConfig`] keys) applied; a key unknown or out of range is
/// refused naming it and the flag.
pub fn config(set: &[(String, f64)]) -> Result<AssemblyConfig, String> {
    let mut c = AssemblyPreset::Platform.config();
    for (k, v) in set {
        let Some(f) = c.field_mut(k) else {
            return Err(format!(
                "--assembly-set {k}={v}: {k:?} is not an assembly key; keys: {}",
                AssemblyConfig::KEYS.join(", ")
            ));
        };
        *f = *v;
    }
    c.validate().map_err(|e| format!("--assembly-set: {e}"))?;
    Ok(c)
}

fn plant(set: &[(String, f64)]) -> Result<Plant, String> {
    PlatformPlant::with_config(&config(set)?, MAX_VOLTAGE_V)
        .map_err(|e| format!("the platform preset: {e}"))
}

/// A tolerance in degrees, refused naming the flag unless in (0, 1].
pub fn check_tolerance(deg: f64, origin: &str) -> Result<(), String> {
    if deg.is_finite() && deg > 0.0 && deg <= 1.0 {
        Ok(())
    } else {
        Err(format!(
            "{origin} {deg}°: the platform's tolerance is in degrees on each tilt, above 0 and at most 1"
        ))
    }
}

fn fast(p: &Plant) -> Fast {
    Fast {
        tau_s: p.thermal(0).time_constant_s(),
        dwell_s: 0.0,
    }
}

/// Learns the platform's wire table.
pub fn learn_policy(opts: &AssemblyLearn) -> Result<AssemblyPolicy, String> {
    learn_policy_observed(opts, &mut |_| {})
}

/// [`learn_policy`], telling `done` the episodes learned after each.
pub fn learn_policy_observed(
    opts: &AssemblyLearn,
    done: &mut dyn FnMut(u64),
) -> Result<AssemblyPolicy, String> {
    check_tolerance(opts.tolerance, "--tolerance")?;
    if !(opts.eta.is_finite() && opts.eta > 0.0 && opts.eta <= 1.0) {
        return Err(format!("--eta {}: must be in (0, 1]", opts.eta));
    }
    let mut p = plant(&[])?;
    let f = fast(&p);
    let aim = AIM * opts.tolerance.to_radians();
    let mut ctrl = PlatformLearned::new(new_table(&p), f, aim);
    learn_observed(&mut p, &mut ctrl, opts.episodes, opts.eta, opts.seed, done)
        .map_err(|e| format!("learning on the platform: {e}"))?;
    Ok(AssemblyPolicy {
        format: FORMAT.into(),
        version: VERSION,
        assembly: AssemblyPreset::Platform.name().into(),
        tolerance: opts.tolerance,
        episodes: opts.episodes,
        seed: opts.seed,
        tau_s: f.tau_s,
        table: ctrl.table,
    })
}

/// A platform test's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlatformReport {
    /// `platform`.
    pub assembly: String,
    /// The tolerance on each tilt, degrees.
    pub tolerance_deg: f64,
    /// The assembly keys set on the preset (a variant).
    pub variant: Vec<(String, f64)>,
    /// What the wires can hold, fractions of the wire length.
    pub window: Window,
    /// The largest tilt the window's spread allows (about x), degrees.
    pub max_tilt_deg: f64,
    /// The largest tilt it allows in every direction (about y), degrees.
    pub every_direction_tilt_deg: f64,
    /// The figures.
    pub summary: PlatformSummary,
    /// Every case.
    pub cases: Vec<PlatformOutcome>,
}

/// Tests `controller` on the platform (or the variant `set`): random
/// reachable goals, or `tilts` (degrees) each from a random initial
/// state; a tilt outside the reachable set is refused naming it.
pub fn test(
    opts: &AssemblyTest,
    controller: AssemblyController,
    policy: Option<&AssemblyPolicy>,
    tilts: &[(f64, f64)],
    set: &[(String, f64)],
) -> Result<PlatformReport, String> {
    test_traced(opts, controller, policy, tilts, set, false, &mut |_| {})
}

/// [`test()`], each case to `sink` as it ends, with the states of its
/// samples if `record` (else none).
pub fn test_traced(
    opts: &AssemblyTest,
    controller: AssemblyController,
    policy: Option<&AssemblyPolicy>,
    tilts: &[(f64, f64)],
    set: &[(String, f64)],
    record: bool,
    sink: TraceSink<'_, 3>,
) -> Result<PlatformReport, String> {
    let tolerance = opts
        .tolerance
        .or(policy.map(|p| p.tolerance))
        .unwrap_or(TOLERANCE_DEG);
    check_tolerance(tolerance, "--tolerance")?;
    if opts.cases == 0 {
        return Err("--cases 0: at least one case".into());
    }
    let mut p = plant(set)?;
    let (w, load, l) = (p.window(), *p.load(), p.length_m());
    let max_tilt_deg = w.max_tilt_rad(&load, l).to_degrees();
    let every_direction_tilt_deg = w.every_direction_tilt_rad(&load, l).to_degrees();
    let mut cs = cases(&p, opts.cases, opts.seed);
    if !tilts.is_empty() {
        for &(x, y) in tilts {
            if !(x.is_finite()
                && y.is_finite()
                && w.reachable(&load, l, (x.to_radians(), y.to_radians())))
            {
                let spread = load.tilt_spread_m(x.to_radians(), y.to_radians()) * 1e3;
                return Err(format!(
                    "--tilt {x},{y}: ({x}°, {y}°) is outside the platform's reachable tilts: it needs \
                     {spread:.2} mm between the wires' rises, the window holds {:.2} mm \
                     (up to {max_tilt_deg:.2}° about x, {every_direction_tilt_deg:.2}° in every direction)",
                    (w.ceil - w.floor) * l * 1e3
                ));
            }
        }
        cs = cs
            .iter()
            .zip(tilts.iter().cycle())
            .map(|(c, &g)| PlatformCase { goal_deg: g, ..*c })
            .collect();
    }
    if record {
        p.record();
    }
    let run = |e| format!("testing on the platform: {e}");
    let each = |o: &PlatformOutcome, states: Vec<AssemblyState<3>>| {
        sink(CaseTrace {
            goal: CaseGoal::Tilt {
                goal_deg: o.case.goal_deg,
                tolerance_deg: tolerance,
            },
            success: o.success,
            actions: o.actions,
            settle_s: o.settle_s,
            states,
        });
    };
    let (summary, outs) = match controller {
        AssemblyController::Pid => {
            evaluate_each(&mut p, &mut PlatformPid::new(), &cs, tolerance, each).map_err(run)?
        }
        AssemblyController::Policy => {
            let policy = policy.ok_or("--controller policy needs --policy")?;
            let f = Fast {
                tau_s: policy.tau_s,
                dwell_s: 0.0,
            };
            let aim = AIM * tolerance.to_radians();
            let mut c = PlatformLearned::new(policy.table.clone(), f, aim);
            evaluate_each(&mut p, &mut c, &cs, tolerance, each).map_err(run)?
        }
    };
    Ok(PlatformReport {
        assembly: AssemblyPreset::Platform.name().into(),
        tolerance_deg: tolerance,
        variant: set.to_vec(),
        window: w,
        max_tilt_deg,
        every_direction_tilt_deg,
        summary,
        cases: outs,
    })
}

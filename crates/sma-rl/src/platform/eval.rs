//! Evaluating a platform controller: random reachable tilt goals from
//! random initial states.
//!
//! A case reaches its initial state ([`PlatformPlant::reach_random`]),
//! runs the controller until it is done, then holds the last voltages
//! [`TAIL_S`] more, measured every
//! [`SAMPLE_S`](crate::plant::SAMPLE_S). It succeeds when both tilts end
//! within the tolerance of the goal's and stay there through the tail; its
//! settle time is from the case's start to the first sample after which
//! every sample is within ([`settled`]). A hold that took a wire above its
//! stress limit and a wire slack at the goal are counted.

use sma_model::assembly::AssemblyState;
use sma_model::{Hysteresis, Rng};

use super::control::{PlatformController, random_goal};
use super::{JointMove, PlatformPlant};
use crate::hold::settled;
use crate::pair::eval::TAIL_S;
use crate::plant::{Branch, SimError};

/// One evaluation case.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PlatformCase {
    /// The seed of its initial state (each wire's branch and voltage).
    pub start_seed: u64,
    /// The goal `(θx, θy)`, degrees.
    pub goal_deg: (f64, f64),
}

/// `n` cases: goals uniform over the reachable tilts of `plant`.
pub fn cases<H: Hysteresis + Clone>(
    plant: &PlatformPlant<H>,
    n: usize,
    seed: u64,
) -> Vec<PlatformCase> {
    let mut rng = Rng::new(seed ^ 0x7117_5eed);
    (0..n)
        .map(|_| {
            let g = random_goal(plant, &mut rng);
            PlatformCase {
                start_seed: (rng.uniform() * 9.0e15) as u64,
                goal_deg: (g.0.to_degrees(), g.1.to_degrees()),
            }
        })
        .collect()
}

/// What one case did.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PlatformOutcome {
    /// The case.
    pub case: PlatformCase,
    /// Each wire's branch to its initial state.
    pub branches: [Branch; 3],
    /// The initial tilts, degrees.
    pub start_deg: (f64, f64),
    /// Within the tolerance at the end and through the tail.
    pub success: bool,
    /// Decisions (actions) taken.
    pub actions: u32,
    /// From the start to staying within the tolerance, s (the case's whole
    /// length when it did not).
    pub settle_s: f64,
    /// The tilts it ended at, degrees.
    pub end_deg: (f64, f64),
    /// The larger tilt error at the end, degrees.
    pub error_deg: f64,
    /// The highest stress of any wire in the case, MPa.
    pub peak_stress_mpa: f64,
    /// A hold of the case took a wire above its limit.
    pub overload: bool,
    /// A wire was slack at the end.
    pub slack_at_goal: bool,
    /// Energy given to the wires in the case, J.
    pub energy_j: f64,
}

fn tilt_deg(s: &AssemblyState<3>) -> (f64, f64) {
    (
        s.pose.tilt_x_rad.to_degrees(),
        s.pose.tilt_y_rad.to_degrees(),
    )
}

/// Runs one case with the tolerance `tolerance_deg` on each tilt.
pub fn run_case<H: Hysteresis + Clone, C: PlatformController>(
    plant: &mut PlatformPlant<H>,
    ctrl: &mut C,
    case: PlatformCase,
    tolerance_deg: f64,
) -> Result<PlatformOutcome, SimError> {
    let branches = plant.reach_random(&mut Rng::new(case.start_seed))?;
    plant.restart_trace();
    let before = plant.faults();
    plant.reset_peak();
    let st = plant.state();
    let (t0, e0) = (st.time_s, plant.energy_j());
    let g = case.goal_deg;
    let inside =
        |t: (f64, f64)| (t.0 - g.0).abs() <= tolerance_deg && (t.1 - g.1).abs() <= tolerance_deg;
    let start_deg = tilt_deg(&st);
    let mut samples = vec![(t0, inside(start_deg))];
    let goal = (g.0.to_radians(), g.1.to_radians());
    ctrl.begin(plant, goal);
    let mut actions = 0;
    {
        let mut rec = |s: &AssemblyState<3>| samples.push((s.time_s, inside(tilt_deg(s))));
        while let Some(mv) = ctrl.next(plant, goal) {
            plant.apply(&mv, Some(&mut rec))?;
            actions += u32::from(ctrl.counted());
        }
        let tail = JointMove::hold(plant.volts(), TAIL_S);
        plant.apply(&tail, Some(&mut rec))?;
    }
    let (success, settle_s) = settled(&samples, t0);
    let after = plant.faults();
    let st = plant.state();
    let end = tilt_deg(&st);
    Ok(PlatformOutcome {
        case,
        branches,
        start_deg,
        success,
        actions,
        settle_s,
        end_deg: end,
        error_deg: (end.0 - g.0).abs().max((end.1 - g.1).abs()),
        peak_stress_mpa: after.peak_stress_mpa,
        overload: after.overload_holds > before.overload_holds,
        slack_at_goal: st.members.iter().any(|m| m.slack),
        energy_j: plant.energy_j() - e0,
    })
}

/// An evaluation's figures.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct PlatformSummary {
    /// The controller.
    pub controller: String,
    /// Cases run.
    pub cases: usize,
    /// Of them, successes.
    pub successes: usize,
    /// Successes, fraction.
    pub success_rate: f64,
    /// Mean actions of the successes.
    pub mean_actions: f64,
    /// The most actions a success took.
    pub max_actions: u32,
    /// Mean settle of the successes, s.
    pub mean_settle_s: f64,
    /// The 95th percentile (nearest rank) of the successes' settle, s.
    pub p95_settle_s: f64,
    /// The largest tilt error at the end of any case, degrees.
    pub max_error_deg: f64,
    /// The highest stress in any case, MPa.
    pub peak_stress_mpa: f64,
    /// Cases in which a hold overloaded a wire.
    pub overload_cases: usize,
    /// Cases that ended with a wire slack.
    pub slack_at_goal_cases: usize,
    /// Mean energy per case, J.
    pub mean_energy_j: f64,
}

fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        0.0
    } else {
        xs.iter().sum::<f64>() / xs.len() as f64
    }
}

/// Sums up `outcomes` of `controller`.
pub fn summarise(controller: &str, outcomes: &[PlatformOutcome]) -> PlatformSummary {
    let ok: Vec<_> = outcomes.iter().filter(|o| o.success).collect();
    let mut settle: Vec<f64> = ok.iter().map(|o| o.settle_s).collect();
    settle.sort_by(f64::total_cmp);
    let p95 = if settle.is_empty() {
        0.0
    } else {
        let rank = (0.95 * settle.len() as f64).ceil() as usize;
        settle[rank.clamp(1, settle.len()) - 1]
    };
    let n = outcomes.len();
    PlatformSummary {
        controller: controller.to_string(),
        cases: n,
        successes: ok.len(),
        success_rate: if n == 0 {
            0.0
        } else {
            ok.len() as f64 / n as f64
        },
        mean_actions: mean(&ok.iter().map(|o| f64::from(o.actions)).collect::<Vec<_>>()),
        max_actions: ok.iter().map(|o| o.actions).max().unwrap_or(0),
        mean_settle_s: mean(&settle),
        p95_settle_s: p95,
        max_error_deg: outcomes.iter().map(|o| o.error_deg).fold(0.0, f64::max),
        peak_stress_mpa: outcomes
            .iter()
            .map(|o| o.peak_stress_mpa)
            .fold(0.0, f64::max),
        overload_cases: outcomes.iter().filter(|o| o.overload).count(),
        slack_at_goal_cases: outcomes.iter().filter(|o| o.slack_at_goal).count(),
        mean_energy_j: mean(&outcomes.iter().map(|o| o.energy_j).collect::<Vec<_>>()),
    }
}

/// Runs every case and sums them up.
pub fn evaluate<H: Hysteresis + Clone, C: PlatformController>(
    plant: &mut PlatformPlant<H>,
    ctrl: &mut C,
    cases: &[PlatformCase],
    tolerance_deg: f64,
) -> Result<(PlatformSummary, Vec<PlatformOutcome>), SimError> {
    evaluate_each(plant, ctrl, cases, tolerance_deg, |_, _| {})
}

/// [`evaluate`], handing each case's outcome and the states of its samples
/// (from its start, the plant recording: [`PlatformPlant::record`]) to
/// `each` as it ends.
pub fn evaluate_each<H: Hysteresis + Clone, C: PlatformController>(
    plant: &mut PlatformPlant<H>,
    ctrl: &mut C,
    cases: &[PlatformCase],
    tolerance_deg: f64,
    mut each: impl FnMut(&PlatformOutcome, Vec<AssemblyState<3>>),
) -> Result<(PlatformSummary, Vec<PlatformOutcome>), SimError> {
    let mut outs = Vec::with_capacity(cases.len());
    for &c in cases {
        let out = run_case(plant, ctrl, c, tolerance_deg)?;
        each(&out, plant.take_trace());
        outs.push(out);
    }
    Ok((summarise(ctrl.name(), &outs), outs))
}

//! Evaluating a pair controller: random goals from random initial states on
//! both branches, reported per direction of motion.
//!
//! A case reaches its initial position by holds ([`Plant::reach`]), runs
//! the controller until it is done, then holds its last voltage
//! [`TAIL_S`] more, measured every [`SAMPLE_S`](crate::plant::SAMPLE_S).
//! It succeeds when the joint ends within the tolerance and stays there
//! through the tail; its settle time is from the case's start to the first
//! sample after which every sample is within the tolerance. A case is
//! "up" when the goal is toward A (above the start), "down" otherwise. A
//! hold that took a wire above its stress limit and a wire slack at the
//! goal are counted.

use sma_model::assembly::AssemblyState;
use sma_model::{Hysteresis, Rng};
use sma_policy::pulse::Move;

use super::PairPlant;
use super::control::PairController;
use crate::plant::{Branch, Observation, Plant, SimError};

/// How long the last voltage is held after the controller is done, s.
pub const TAIL_S: f64 = 1.0;

/// One evaluation case.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PairCase {
    /// The branch the initial position is reached on.
    pub branch: Branch,
    /// Initial position, fraction of the wire length.
    pub start: f64,
    /// Goal, fraction.
    pub goal: f64,
}

/// `n` cases: start and goal uniform over `range` (fractions), at least
/// twice the tolerance apart, each start on a random branch.
pub fn cases(n: usize, range: (f64, f64), tolerance: f64, seed: u64) -> Vec<PairCase> {
    let mut rng = Rng::new(seed ^ 0xca5e_5eed);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let start = rng.range(range.0, range.1);
        let goal = rng.range(range.0, range.1);
        let branch = if rng.uniform() < 0.5 {
            Branch::Heating
        } else {
            Branch::Cooling
        };
        if (goal - start).abs() > 2.0 * tolerance {
            out.push(PairCase {
                branch,
                start,
                goal,
            });
        }
    }
    out
}

/// What one case did.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PairOutcome {
    /// The case.
    pub case: PairCase,
    /// Within the tolerance at the end and through the tail.
    pub success: bool,
    /// Moves (controller actions) taken.
    pub actions: u32,
    /// From the start to staying within the tolerance, s (the case's whole
    /// length when it did not).
    pub settle_s: f64,
    /// Where it ended, fraction.
    pub end: f64,
    /// The highest stress of either wire in the case, MPa.
    pub peak_stress_mpa: f64,
    /// A hold of the case took a wire above its limit.
    pub overload: bool,
    /// A wire was slack at the end.
    pub slack_at_goal: bool,
    /// Energy given to both wires in the case, J.
    pub energy_j: f64,
}

/// Runs one case.
pub fn run_case<H: Hysteresis + Clone, C: PairController>(
    plant: &mut PairPlant<H>,
    ctrl: &mut C,
    case: PairCase,
    tolerance: f64,
) -> Result<PairOutcome, SimError> {
    let mut obs = plant.reach(case.branch, case.start)?;
    plant.restart_trace();
    let before = plant.faults();
    // The peak is the case's own: start it from the reached state.
    let start_peak = plant
        .state()
        .members
        .iter()
        .map(|m| m.stress_mpa)
        .fold(0.0, f64::max);
    plant.reset_peak(start_peak);
    let (t0, e0) = (obs.time_s, plant.energy_j());
    let mut samples: Vec<(f64, f64)> = vec![(obs.time_s, obs.strain)];
    ctrl.begin(case.goal, &obs, case.branch == Branch::Heating);
    let mut actions = 0;
    {
        let mut rec = |o: &Observation| samples.push((o.time_s, o.strain));
        while let Some(mv) = ctrl.next(plant, &obs, case.goal) {
            obs = plant.apply_move(&mv, Some(&mut rec))?;
            actions += u32::from(ctrl.counted());
        }
        plant.apply_move(&Move::hold(ctrl.resting_v(), TAIL_S), Some(&mut rec))?;
    }
    let inside: Vec<_> = samples
        .iter()
        .map(|&(t, s)| (t, (s - case.goal).abs() <= tolerance))
        .collect();
    let (success, settle_s) = crate::hold::settled(&inside, t0);
    let after = plant.faults();
    let st = plant.state();
    Ok(PairOutcome {
        case,
        success,
        actions,
        settle_s,
        end: samples.last().map_or(obs.strain, |p| p.1),
        peak_stress_mpa: after.peak_stress_mpa,
        overload: after.overload_holds > before.overload_holds,
        slack_at_goal: st.members.iter().any(|m| m.slack),
        energy_j: plant.energy_j() - e0,
    })
}

/// One direction's figures.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct DirectionSummary {
    /// Cases in this direction.
    pub cases: usize,
    /// Of them, successes.
    pub successes: usize,
    /// Mean settle of the successes, s.
    pub mean_settle_s: f64,
    /// Mean moves of the successes.
    pub mean_actions: f64,
    /// Mean energy per case, J.
    pub mean_energy_j: f64,
}

/// An evaluation's figures.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct PairSummary {
    /// The controller.
    pub controller: String,
    /// Cases run.
    pub cases: usize,
    /// Successes, fraction.
    pub success_rate: f64,
    /// Mean moves of the successes.
    pub mean_actions: f64,
    /// Goals toward A.
    pub up: DirectionSummary,
    /// Goals toward B.
    pub down: DirectionSummary,
    /// The highest stress in any case, MPa.
    pub peak_stress_mpa: f64,
    /// Cases in which a hold overloaded a wire.
    pub overload_cases: usize,
    /// Cases that ended with a wire slack.
    pub slack_at_goal_cases: usize,
    /// Mean energy per case, J.
    pub mean_energy_j: f64,
}

fn direction(outs: &[&PairOutcome]) -> DirectionSummary {
    let ok: Vec<_> = outs.iter().filter(|o| o.success).collect();
    let mean = |f: &dyn Fn(&PairOutcome) -> f64, xs: &[&&PairOutcome]| {
        if xs.is_empty() {
            0.0
        } else {
            xs.iter().map(|o| f(o)).sum::<f64>() / xs.len() as f64
        }
    };
    let all: Vec<_> = outs.iter().collect();
    DirectionSummary {
        cases: outs.len(),
        successes: ok.len(),
        mean_settle_s: mean(&|o| o.settle_s, &ok),
        mean_actions: mean(&|o| f64::from(o.actions), &ok),
        mean_energy_j: mean(&|o| o.energy_j, &all),
    }
}

/// Sums up `outcomes` of `controller`.
pub fn summarise(controller: &str, outcomes: &[PairOutcome]) -> PairSummary {
    let up: Vec<_> = outcomes
        .iter()
        .filter(|o| o.case.goal > o.case.start)
        .collect();
    let down: Vec<_> = outcomes
        .iter()
        .filter(|o| o.case.goal <= o.case.start)
        .collect();
    let n = outcomes.len();
    let ok: Vec<_> = outcomes.iter().filter(|o| o.success).collect();
    PairSummary {
        controller: controller.to_string(),
        cases: n,
        success_rate: if n == 0 {
            0.0
        } else {
            ok.len() as f64 / n as f64
        },
        mean_actions: if ok.is_empty() {
            0.0
        } else {
            ok.iter().map(|o| f64::from(o.actions)).sum::<f64>() / ok.len() as f64
        },
        up: direction(&up),
        down: direction(&down),
        peak_stress_mpa: outcomes
            .iter()
            .map(|o| o.peak_stress_mpa)
            .fold(0.0, f64::max),
        overload_cases: outcomes.iter().filter(|o| o.overload).count(),
        slack_at_goal_cases: outcomes.iter().filter(|o| o.slack_at_goal).count(),
        mean_energy_j: if n == 0 {
            0.0
        } else {
            outcomes.iter().map(|o| o.energy_j).sum::<f64>() / n as f64
        },
    }
}

/// Runs every case and sums them up.
pub fn evaluate<H: Hysteresis + Clone, C: PairController>(
    plant: &mut PairPlant<H>,
    ctrl: &mut C,
    cases: &[PairCase],
    tolerance: f64,
) -> Result<(PairSummary, Vec<PairOutcome>), SimError> {
    evaluate_each(plant, ctrl, cases, tolerance, |_, _| {})
}

/// [`evaluate`], handing each case's outcome and the states of its samples
/// (from its start, the plant recording: [`PairPlant::record`]) to `each`
/// as it ends.
pub fn evaluate_each<H: Hysteresis + Clone, C: PairController>(
    plant: &mut PairPlant<H>,
    ctrl: &mut C,
    cases: &[PairCase],
    tolerance: f64,
    mut each: impl FnMut(&PairOutcome, Vec<AssemblyState<2>>),
) -> Result<(PairSummary, Vec<PairOutcome>), SimError> {
    let mut outs = Vec::with_capacity(cases.len());
    for &c in cases {
        let out = run_case(plant, ctrl, c, tolerance)?;
        each(&out, plant.take_trace());
        outs.push(out);
    }
    Ok((summarise(ctrl.name(), &outs), outs))
}

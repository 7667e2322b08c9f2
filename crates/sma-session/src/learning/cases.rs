//! The held-out cases of a session and the evaluation cases of a policy.

use sma_rl::eval::Case;
use sma_rl::goals::GoalRange;
use sma_rl::plant::{Branch, Plant};

use super::{Learning, SetupError};

impl Learning {
    /// The held-out cases: `n` goals and initial strains the learner did not
    /// pick, on both branches, from another seed, inside the learned range
    /// and what `plant` (the evaluation's wire) reaches; a goal list is
    /// pursued in turn, as learning did.
    pub fn held_out_cases<P: Plant + ?Sized>(
        &self,
        plant: &P,
        n: usize,
    ) -> Result<Vec<Case>, SetupError> {
        let range = GoalRange::of_plant(plant, self.goal_range.range)?;
        let mut cases = range.cases(
            n,
            &[Branch::Heating, Branch::Cooling],
            self.options.seed.wrapping_add(0x9e37_79b9),
            None,
            None,
        )?;
        if let Some(g) = &self.run.goals {
            for (i, c) in cases.iter_mut().enumerate() {
                c.goal = g[i % g.len()];
            }
        }
        Ok(cases)
    }
}

/// Evaluation cases for a policy (or a controller) on a plant that reaches
/// `reachable` (`None`: a device): `n` random goals and initial strains in
/// `requested` (a policy's learned range, [`GOAL_RANGE`](sma_rl::space::GOAL_RANGE) without one) on
/// `branches`, or the listed ones, checked against what the wire reaches.
pub fn evaluation_cases(
    requested: (f64, f64),
    reachable: Option<(f64, f64)>,
    n: usize,
    branches: &[Branch],
    seed: u64,
    goals: Option<&[f64]>,
    initial: Option<&[f64]>,
) -> Result<(GoalRange, Vec<Case>), SetupError> {
    let range = GoalRange::new(requested, reachable)?;
    let cases = range.cases(n, branches, seed, goals, initial)?;
    Ok((range, cases))
}

//! The adapt session on a preset wire, with a host that keeps everything
//! in memory and "fits" by returning the learner's default model.

use sma_model::{ModelConfig, RigPreset};
use sma_rl::policy::Policy;
use sma_session::adapt::{self, AdaptError, AdaptHost, AdaptOptions, Budgeted, State};
use sma_session::plant::AnyPlant;

#[derive(Default)]
struct Memory {
    lines: Vec<String>,
    saves: usize,
    policies: Vec<Policy>,
    cases: usize,
}

impl AdaptHost for Memory {
    type Error = AdaptError;
    fn say(&mut self, line: &str) -> Result<(), AdaptError> {
        self.lines.push(line.to_string());
        Ok(())
    }
    fn save(&mut self, _state: &State) -> Result<(), AdaptError> {
        self.saves += 1;
        Ok(())
    }
    fn fit(&mut self, rows: &[[f64; 4]], k: usize) -> Result<(ModelConfig, String), AdaptError> {
        assert!(!rows.is_empty());
        Ok((ModelConfig::default(), format!("fit {k}")))
    }
    fn save_policy(&mut self, policy: &Policy, k: usize) -> Result<String, AdaptError> {
        self.policies.push(policy.clone());
        Ok(format!("policy {k}"))
    }
    fn case_end(&mut self, _k: usize, _index: usize, _result: &sma_rl::eval::CaseResult) {
        self.cases += 1;
    }
    fn stopped(&self) -> bool {
        false
    }
}

fn options() -> AdaptOptions {
    AdaptOptions {
        tolerance_pct: 0.05,
        hold_s: 2.0,
        sample_s: 1.0,
        test_cases: 6,
        target_pct: 99.0,
        target_actions: 3.0,
        episodes: Some(3_000),
        max_iterations: 1,
        seed: 1,
        sensor: sma_model::Sensor::Position,
    }
}

fn rig(budget_s: f64, samples: &mut usize) -> Budgeted<'_> {
    let plant = AnyPlant::rig(RigPreset::Flexinol, 2.0, 1).expect("preset");
    let state = State::new("flexinol".into(), &options());
    Budgeted::new(plant, state, budget_s, Box::new(|_, _| *samples += 1))
}

/// The session records, fits, learns and tests within its budget; the
/// rig's sink sees every sample the state keeps.
#[test]
fn a_session_records_learns_and_tests_within_its_budget() {
    let mut samples = 0;
    let mut host = Memory::default();
    let (state, spent) = {
        let mut rig = rig(400.0, &mut samples);
        adapt::run(&options(), &mut rig, &mut host).expect("runs");
        (rig.state.clone(), rig.spent())
    };
    let plan = adapt::record_plan(2.8).len() as u64;
    assert!(state.recorded && state.record_holds == plan);
    assert!(state.rig_time_s > 2.0 * plan as f64 && state.rig_time_s <= 400.0);
    assert_eq!(state.iterations.len(), 1, "{:?}", host.lines);
    assert_eq!(state.iterations[0].cases, 6);
    assert_eq!(state.iterations[0].policy, "policy 1");
    assert_eq!((host.cases, host.policies.len()), (6, 1));
    assert_eq!(host.policies[0].metadata.episodes, 3_000);
    assert!(state.rig_actions > 0 && !spent);
    assert_eq!(samples, state.rows.len());
    assert!(host.saves >= 2);
}

/// A budget below the record: the rig refuses the hold that would end past
/// it, and the session says how far the record got.
#[test]
fn a_budget_spent_in_the_record_stops_it_within_the_budget() {
    let mut samples = 0;
    let mut host = Memory::default();
    let mut rig = rig(60.0, &mut samples);
    let e = adapt::run(&options(), &mut rig, &mut host).expect_err("spent");
    assert!(
        matches!(e, AdaptError::RecordSpent { budget_s, of, .. } if budget_s == 60.0 && of == 59),
        "{e}"
    );
    assert!(rig.spent() && rig.state.rig_time_s <= 60.0 && !rig.state.recorded);
}

#[test]
fn a_hold_is_sampled_densely_at_its_start_then_every_longest_period() {
    let at = |steps: Vec<f64>| {
        let mut t = 0.0;
        steps
            .into_iter()
            .map(|d| {
                t += d;
                t
            })
            .collect::<Vec<f64>>()
    };
    assert_eq!(
        at(adapt::sample_steps(15.0, 5.0)),
        [0.25, 0.5, 1.0, 2.0, 4.0, 9.0, 14.0, 15.0]
    );
    assert_eq!(
        at(adapt::sample_steps(15.0, 15.0)),
        [0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 15.0]
    );
    assert_eq!(at(adapt::sample_steps(2.0, 1.0)), [0.25, 0.5, 1.5, 2.0]);
    assert_eq!(at(adapt::sample_steps(0.1, 0.1)), [0.1]);
}

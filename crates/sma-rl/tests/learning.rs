//! The learner, the policy files and the baselines, end to end on the
//! simulated wire.

use proptest::prelude::*;
use sma_model::{ModelConfig, TanhHysteresis};
use sma_rl::baselines::{Inverse, Pid};
use sma_rl::eval::{
    Case, Controller, PolicyController, Quiet, Report, evaluate, grid_cases, random_cases,
};
use sma_rl::learn::{LearnConfig, QTable, Schedule, Silent, learn};
use sma_rl::lookup::nearest;
use sma_rl::plant::{Branch, Plant, SensorNoise, SimulatedPlant};
use sma_rl::policy::{Metadata, Policy, PolicyError, load_checkpoint, save_checkpoint};
use sma_rl::space::{Discretisation, GOAL_RANGE, Space};

type Sim = SimulatedPlant<TanhHysteresis<16>>;

/// The default wire, no sensor noise.
fn plant(seed: u64) -> Sim {
    wire(&ModelConfig::default(), SensorNoise::default(), seed)
}

/// The tanh wire of `cfg` at its coolant temperature, 15 s holds, with
/// `noise`.
fn wire(cfg: &ModelConfig, noise: SensorNoise, seed: u64) -> Sim {
    let hysteresis = TanhHysteresis::new(cfg.tanh, cfg.wire.ambient_c);
    SimulatedPlant::new(cfg, hysteresis, 15.0, noise, seed).expect("valid")
}

/// The default learning, for `episodes`.
fn episodes(episodes: u64) -> LearnConfig {
    LearnConfig {
        episodes,
        ..LearnConfig::default()
    }
}

/// The report of `controller` on `cases` on `plant` within `tolerance`,
/// at most 30 actions a case (the simulated wire never fails).
fn evaluated(
    plant: &mut impl Plant,
    controller: &mut dyn Controller,
    cases: &[Case],
    tolerance: f64,
) -> Report {
    evaluate(plant, controller, cases, tolerance, 30, &mut Quiet).expect("sim")
}

fn disc(tol: f64, goals: Option<&[f64]>) -> Discretisation {
    Discretisation::new(Space::VoltageStrain, 2.8, (0.0, 0.033), tol, goals)
}

fn metadata(cfg: &LearnConfig) -> Metadata {
    Metadata {
        crate_version: "test".into(),
        seed: cfg.seed,
        tolerance_pct: cfg.tolerance * 100.0,
        algorithm: cfg.algorithm,
        episodes: cfg.episodes,
        plant_actions: 0,
        hold_s: 15.0,
        model: ModelConfig::default(),
        goal_range: None,
        fast: cfg.fast,
        sensing: None,
    }
}

fn trained(cfg: &LearnConfig, goals: Option<&[f64]>) -> (QTable, Policy) {
    let mut table = QTable::new(disc(cfg.tolerance, goals), 0.95);
    let mut p = plant(cfg.seed);
    let out = learn(&mut p, &mut table, cfg, &mut Silent).expect("sim never fails");
    assert_eq!(out.episodes, cfg.episodes);
    assert_eq!(out.plant_actions, p.actions());
    let policy = table.to_policy(cfg.knn, metadata(cfg));
    (table, policy)
}

#[test]
fn table_1_is_the_default_schedule() {
    let s = Schedule::table_1();
    for (episode, eps) in [
        (1, 0.7),
        (29, 0.7),
        (30, 0.6),
        (59, 0.6),
        (60, 0.5),
        (80, 0.3),
        (100, 0.2),
        (139, 0.2),
        (140, 0.05),
        (10_000, 0.05),
    ] {
        assert_eq!(s.epsilon(episode), eps, "episode {episode}");
    }
    assert_eq!(Schedule::parse("table1").expect("valid"), s);
    assert_eq!(
        Schedule::parse("1:0.5,10:0.1").expect("valid").epsilon(12),
        0.1
    );
    for bad in ["", "0:0.5", "1:1.5", "1:0.5,1:0.2", "1-0.5", "1:x"] {
        assert!(Schedule::parse(bad).is_err(), "{bad:?} accepted");
    }
}

#[test]
fn thesis_reproduction_two_goals_within_half_a_percent() {
    // Thesis Ch. VII: goals 2.7 % and 0.1 %, ±0.5 %, 100 episodes of at most 30 actions.
    let goals = [0.027, 0.001];
    let cfg = LearnConfig {
        episodes: 100,
        tolerance: 0.005,
        goals: Some(goals.to_vec()),
        ..LearnConfig::default()
    };
    let (_, policy) = trained(&cfg, Some(&goals));
    let cases = grid_cases(
        &goals,
        &[GOAL_RANGE.0, GOAL_RANGE.1, 0.012, 0.027],
        &[Branch::Heating, Branch::Cooling],
    );
    let mut controller = PolicyController::new(&policy);
    let report = evaluated(&mut plant(9), &mut controller, &cases, 0.005);
    assert_eq!(
        report.success_rate,
        1.0,
        "{:#?}",
        report
            .cases
            .iter()
            .filter(|c| !c.success)
            .collect::<Vec<_>>()
    );
}

#[test]
fn any_goal_within_a_twentieth_of_a_percent() {
    // A shorter run than the default; held-out goals and initial strains.
    let cfg = episodes(60_000);
    let (_, policy) = trained(&cfg, None);
    let cases = random_cases(400, GOAL_RANGE, &[Branch::Heating, Branch::Cooling], 12345);
    let mut controller = PolicyController::new(&policy);
    let report = evaluated(&mut plant(7), &mut controller, &cases, 0.0005);
    assert!(
        report.success_rate >= 0.97,
        "success {}",
        report.success_rate
    );
    assert!(
        report.mean_actions <= 2.0,
        "mean actions {}",
        report.mean_actions
    );
}

#[test]
fn all_goals_learning_teaches_goals_never_pursued() {
    // Pursue one goal only; the table still learns the goals that the
    // transitions happened to reach.
    let cfg = LearnConfig {
        episodes: 300,
        goals: Some(vec![0.016]),
        ..LearnConfig::default()
    };
    let d = disc(cfg.tolerance, None);
    let mut table = QTable::new(d.clone(), 0.95);
    learn(&mut plant(3), &mut table, &cfg, &mut Silent).expect("sim");
    let pursued = nearest(&d.goal_nodes, 0.016);
    let mut learned_other = 0;
    for g in 0..d.goal_nodes.len() {
        if g == pursued {
            continue;
        }
        let reached = (0..d.state_cells()).any(|s| {
            (0..d.action_voltages_v.len()).any(|a| {
                table.tries()[s * d.action_voltages_v.len() + a] > 0 && table.get(s, a, g) >= 0.99
            })
        });
        learned_other += usize::from(reached);
    }
    assert!(
        learned_other > d.goal_nodes.len() / 2,
        "only {learned_other} other goals learned"
    );
}

#[test]
fn same_seed_same_policy_other_seed_other_policy() {
    let cfg = episodes(2000);
    let (_, a) = trained(&cfg, None);
    let (_, b) = trained(&cfg, None);
    assert_eq!(
        serde_json::to_string(&a).expect("json"),
        serde_json::to_string(&b).expect("json")
    );
    let (_, c) = trained(&LearnConfig { seed: 2, ..cfg }, None);
    assert_ne!(a.table, c.table);
}

#[test]
fn policy_files_round_trip_and_bad_ones_are_refused() {
    let cfg = episodes(200);
    let (table, policy) = trained(&cfg, None);
    let scratch = tempfile::tempdir().expect("dir");
    let dir = scratch.path();
    let path = dir.join("p.json");
    policy.save(&path).expect("save");
    assert!(
        Policy::load(&path).expect("load") == policy,
        "policy changed in a round trip"
    );

    let text = std::fs::read_to_string(&path).expect("read");
    let wrong_version = text.replacen("\"version\":1", "\"version\":7", 1);
    match Policy::parse(&wrong_version, &path) {
        Err(PolicyError::Version { version: 7, .. }) => {}
        other => panic!("version 7 accepted: {other:?}"),
    }
    let truncated = &text[..text.len() / 2];
    assert!(matches!(
        Policy::parse(truncated, &path),
        Err(PolicyError::Corrupt { .. })
    ));
    let mut short = policy.clone();
    short.table.pop();
    let e = Policy::parse(&serde_json::to_string(&short).expect("json"), &path).unwrap_err();
    assert!(e.to_string().contains("entries"), "{e}");

    let ck = dir.join("q.ckpt");
    save_checkpoint(&ck, &table, &policy.metadata).expect("save");
    let (back, meta) = load_checkpoint(&ck).expect("load");
    assert!(back == table, "checkpoint changed in a round trip");
    assert_eq!(meta, policy.metadata);
    let mut bytes = std::fs::read(&ck).expect("read");
    bytes.truncate(bytes.len() - 3);
    std::fs::write(&ck, &bytes).expect("write");
    assert!(load_checkpoint(&ck).is_err());
}

#[test]
fn warm_start_from_a_policy_keeps_its_choices() {
    let cfg = episodes(5000);
    let (_, policy) = trained(&cfg, None);
    let mut warm = QTable::new(disc(cfg.tolerance, None), 0.95);
    warm.warm_start(&policy.as_ref(), 0.96);
    let again = warm.to_policy(1, policy.metadata.clone());
    let same = again
        .table
        .iter()
        .zip(&policy.table)
        .filter(|(a, b)| a == b)
        .count();
    assert!(
        same as f64 > 0.99 * policy.table.len() as f64,
        "{same} of {}",
        policy.table.len()
    );
}

#[test]
fn baselines_reach_goals_on_the_same_plant() {
    let cfg = ModelConfig::default();
    let cases = random_cases(60, GOAL_RANGE, &[Branch::Heating, Branch::Cooling], 99);
    let inverse = evaluated(&mut plant(1), &mut Inverse::new(&cfg), &cases, 0.0005);
    assert_eq!(inverse.success_rate, 1.0, "the exact model inverts exactly");
    assert!(inverse.mean_actions <= 1.0);
    let pid = evaluated(&mut plant(1), &mut Pid::new(2.8), &cases, 0.0005);
    assert!(pid.success_rate >= 0.9, "pid {}", pid.success_rate);
    assert!(pid.mean_actions > inverse.mean_actions);
    for c in &pid.cases {
        assert!(c.energy_j >= 0.0);
    }
}

#[test]
fn sensor_noise_has_the_configured_sigma() {
    let cfg = ModelConfig::default();
    let noise = SensorNoise {
        strain_sigma: 5e-5,
        temperature_sigma_c: 0.5,
    };
    let mut p = wire(&cfg, noise, 4);
    p.apply(1.9).expect("valid");
    let truth = p.true_strain().expect("sim knows");
    let n = 4000;
    let (mut s, mut s2) = (0.0, 0.0);
    for _ in 0..n {
        let e = p.observe().expect("sim").strain - truth;
        s += e;
        s2 += e * e;
    }
    let sd = (s2 / n as f64 - (s / n as f64).powi(2)).sqrt();
    assert!((sd - 5e-5).abs() < 5e-6, "σ {sd}");
}

#[test]
fn reaching_an_initial_state_follows_its_branch() {
    let mut p = plant(5);
    let o = p.reach(Branch::Heating, 0.012).expect("reachable");
    // The hold that settles there leaves e^(-15 s / τ) of the step: ~1e-8 strain.
    assert!((o.strain - 0.012).abs() < 1e-7);
    let o2 = p.reach(Branch::Cooling, 0.012).expect("reachable");
    assert!((o2.strain - 0.012).abs() < 1e-7);
    assert!(
        o2.temperature_c < o.temperature_c,
        "the cooling branch lies left of the heating branch"
    );
    assert!(p.reach(Branch::Heating, 0.04).is_err());
    assert_eq!(p.actions(), 0, "resets are not learning actions");
    assert_eq!(p.reset_actions(), 4);
}

proptest! {
    #[test]
    fn nearest_is_the_closest_node(nodes in prop::collection::btree_set(-1000i32..1000, 1..40), x in -1200.0..1200.0f64) {
        let nodes: Vec<f64> = nodes.into_iter().map(f64::from).collect();
        let i = nearest(&nodes, x);
        let best = nodes.iter().map(|n| (n - x).abs()).fold(f64::INFINITY, f64::min);
        prop_assert!(((nodes[i] - x).abs() - best).abs() < 1e-12);
    }
}

/// A table policy alone: 1-NN lookup and the cycle guard, no closed loop
/// (what `sma test` ran before [`sma_rl::lookup::Approach`]).
struct TableOnly<'p> {
    policy: &'p Policy,
    guard: sma_rl::lookup::CycleGuard,
}

impl sma_rl::eval::Controller for TableOnly<'_> {
    fn name(&self) -> &'static str {
        "table"
    }
    fn begin(
        &mut self,
        _goal: f64,
        _obs: &sma_rl::plant::Observation,
        _h: &sma_rl::lookup::History,
    ) {
        self.guard.reset();
    }
    fn act(
        &mut self,
        obs: &sma_rl::plant::Observation,
        h: &sma_rl::lookup::History,
        goal: f64,
    ) -> f64 {
        let input = sma_rl::lookup::PolicyInput {
            strain: obs.strain,
            second: obs.voltage_v,
            heating: h.heating,
            major: h.major,
            goal,
        };
        self.guard.voltage(&self.policy.as_ref(), &input, h, 2.8)
    }
}

#[test]
fn the_closed_loop_reaches_goals_on_a_wire_that_is_not_the_model() {
    // Learned on the default tanh model; tested on the Dynalloy preset: a
    // skewed Preisach wire, more resistive when actuated, with latent heat,
    // a drifting coolant, a stress shift and sensor noise.
    let cfg = episodes(60_000);
    let (_, policy) = trained(&cfg, None);
    let rig = || {
        let preset = sma_model::RigPreset::Dynalloy;
        let c = preset.config();
        SimulatedPlant::new(
            &c,
            preset.hysteresis(c.wire.ambient_c).expect("preset"),
            15.0,
            SensorNoise {
                strain_sigma: 5e-5,
                temperature_sigma_c: 0.5,
            },
            3,
        )
        .expect("valid")
    };
    let cases = random_cases(150, GOAL_RANGE, &[Branch::Heating, Branch::Cooling], 77);
    let mut closed = PolicyController::new(&policy);
    let report = evaluated(&mut rig(), &mut closed, &cases, 0.0005);
    let mut open = TableOnly {
        policy: &policy,
        guard: sma_rl::lookup::CycleGuard::new(),
    };
    let table = evaluated(&mut rig(), &mut open, &cases, 0.0005);
    assert!(
        report.success_rate >= 0.99,
        "closed loop: {} within ±0.05 %",
        report.success_rate
    );
    assert!(
        report.max_actions < 30,
        "a case ran to the action limit (max {})",
        report.max_actions
    );
    assert!(
        table.success_rate < report.success_rate - 0.05,
        "the table alone: {} vs closed loop {}",
        table.success_rate,
        report.success_rate
    );
}

#[test]
fn chained_cases_are_corrected_by_the_model_as_unchained_ones_are() {
    // The wire's coolant is 3 °C warmer than the policy's model. Chained
    // goals (each case from where the last ended, as `sma adapt` tests a
    // rig) must get the model's corrected moves too, not the table alone.
    let cfg = episodes(60_000);
    let (_, policy) = trained(&cfg, None);
    let warm = || {
        let mut c = ModelConfig::default();
        c.wire.ambient_c += 3.0;
        wire(&c, SensorNoise::default(), 4)
    };
    let cases = random_cases(60, (0.004, 0.028), &[Branch::Heating], 21);
    let run = |controller: &mut PolicyController| {
        let (report, error) =
            sma_rl::eval::evaluate_chained(&mut warm(), controller, &cases, 0.0005, 30, &mut Quiet);
        assert!(error.is_none());
        report
    };
    let with_model = run(&mut PolicyController::new(&policy));
    let table = run(&mut PolicyController::new(&policy).table_only());
    assert!(
        with_model.success_rate >= 0.99,
        "{}",
        with_model.success_rate
    );
    assert!(
        with_model.mean_actions < 0.7 * table.mean_actions,
        "chained with the model: mean {} actions; the table alone: {}",
        with_model.mean_actions,
        table.mean_actions
    );
}

#[test]
fn chained_goals_on_a_wire_that_is_not_the_model_do_not_crawl() {
    // A policy of the default model on the Dynalloy preset, goals chained:
    // a twin move that overshoots hands over to the table's approach, whose
    // brackets on a flat reversal shrink to millivolt steps (here, before
    // the model got the next move back, one goal crept to the action
    // limit); a move that leaves the strain where it was gives the next one
    // back to the model, which crosses the flat part.
    let cfg = episodes(60_000);
    let (_, policy) = trained(&cfg, None);
    let preset = sma_model::RigPreset::Dynalloy;
    let c = preset.config();
    let mut rig = SimulatedPlant::new(
        &c,
        preset.hysteresis(c.wire.ambient_c).expect("preset"),
        15.0,
        preset.noise(),
        6,
    )
    .expect("valid");
    let cases = random_cases(50, GOAL_RANGE, &[Branch::Heating], 106);
    let mut closed = PolicyController::new(&policy);
    let (report, error) =
        sma_rl::eval::evaluate_chained(&mut rig, &mut closed, &cases, 0.0005, 30, &mut Quiet);
    assert!(error.is_none());
    assert!(
        report.max_actions < 30 && report.success_rate >= 0.99,
        "{} within ±0.05 %, max {} actions",
        report.success_rate,
        report.max_actions
    );
}

//! The policy's model run beside the wire ([`Twin`]): exact on its own
//! model, and corrected by the wire's measurements on a wire that differs.

use sma_model::{ModelConfig, RigPreset};
use sma_rl::eval::twin_of;
use sma_rl::plant::{Branch, Plant, SensorNoise, SimulatedPlant};
use sma_rl::rng::Rng;
use sma_rl::twin::Twin;

fn wire(cfg: &ModelConfig) -> SimulatedPlant<sma_model::LearnerHysteresis> {
    let h = cfg
        .learner_hysteresis_value(cfg.wire.ambient_c)
        .expect("model");
    SimulatedPlant::new(cfg, h, 15.0, SensorNoise::default(), 1).expect("valid")
}

/// Drives `plant` from `initial` on `branch` to `goal` with the twin's
/// answers alone; returns the moves it took to come within `tol`, or
/// `None` after 10.
fn approach<P: Plant>(
    twin: &mut Twin,
    plant: &mut P,
    branch: Branch,
    initial: f64,
    goal: f64,
    tol: f64,
) -> Option<u32> {
    let start = plant.reach(branch, initial).expect("reachable");
    twin.reach(branch == Branch::Heating, start.strain);
    for moves in 1..=10 {
        let v = twin.voltage_for(goal).expect("the twin follows the wire");
        let obs = plant.apply(v).expect("in range");
        twin.applied(v);
        twin.observe(obs.strain);
        if (obs.strain - goal).abs() <= tol {
            return Some(moves);
        }
    }
    None
}

#[test]
fn on_its_own_model_the_twin_reaches_each_goal_in_one_move() {
    let cfg = ModelConfig::default();
    let mut twin = twin_of(&cfg).expect("model");
    let mut plant = wire(&cfg);
    let mut rng = Rng::new(5);
    for case in 0..40 {
        let branch = if case % 2 == 0 {
            Branch::Heating
        } else {
            Branch::Cooling
        };
        let (initial, goal) = (0.002 + 0.028 * rng.uniform(), 0.002 + 0.028 * rng.uniform());
        let moves = approach(&mut twin, &mut plant, branch, initial, goal, 1e-5);
        assert_eq!(moves, Some(1), "case {case}: {initial} → {goal}");
        assert!(twin.offset_p().abs() < 1e-3, "offset {}", twin.offset_p());
    }
}

#[test]
fn a_warmer_coolant_is_found_as_a_power_offset_and_corrected() {
    // The wire's coolant is 3 °C warmer than the model's: it reaches every
    // strain with less power, so the model must be given more (a positive
    // offset) to follow it.
    let model = ModelConfig::default();
    let mut warm = model;
    warm.wire.ambient_c += 3.0;
    let mut twin = twin_of(&model).expect("model");
    let mut plant = wire(&warm);
    let mut rng = Rng::new(9);
    let mut total = 0;
    let cases = 30;
    for case in 0..cases {
        let branch = if case % 2 == 0 {
            Branch::Heating
        } else {
            Branch::Cooling
        };
        let (initial, goal) = (0.004 + 0.024 * rng.uniform(), 0.004 + 0.024 * rng.uniform());
        let moves = approach(&mut twin, &mut plant, branch, initial, goal, 5e-4)
            .unwrap_or_else(|| panic!("case {case}: {initial} → {goal} not reached in 10 moves"));
        total += moves;
        if case > 0 {
            assert!(twin.offset_p() > 0.0, "offset {}", twin.offset_p());
        }
    }
    // The offset carries over from case to case: most first moves land.
    let mean = f64::from(total) / f64::from(cases);
    assert!(mean <= 1.5, "mean {mean} moves");
}

#[test]
fn on_a_preset_wire_a_fitted_enough_model_converges_within_a_few_moves() {
    // The Dynalloy preset against the default tanh model: a wire of
    // another hysteresis shape, phase-dependent resistance and latent
    // heat. The twin alone is not enough there (the controller hands over
    // to the table after `TWIN_MOVES`), but each move must go the right way.
    let preset = RigPreset::Dynalloy;
    let c = preset.config();
    let mut plant = SimulatedPlant::new(
        &c,
        preset.hysteresis(c.wire.ambient_c).expect("preset"),
        15.0,
        SensorNoise::default(),
        3,
    )
    .expect("valid");
    let mut twin = twin_of(&ModelConfig::default()).expect("model");
    let start = plant.reach(Branch::Heating, 0.005).expect("reachable");
    twin.reach(true, start.strain);
    let goal = 0.02;
    let mut last = start.strain;
    for _ in 0..4 {
        let v = twin.voltage_for(goal).expect("anchored");
        let obs = plant.apply(v).expect("in range");
        twin.applied(v);
        twin.observe(obs.strain);
        // Never further from the goal than a move before, by more than a
        // small overshoot.
        assert!(
            (obs.strain - goal).abs() <= (last - goal).abs() + 1e-3,
            "{last} → {} for goal {goal}",
            obs.strain
        );
        last = obs.strain;
    }
    assert!((last - goal).abs() < 0.002, "after 4 moves {last}");
}

#[test]
fn a_strain_past_the_branch_places_the_twin_at_its_end() {
    // A cold wire whose sensor reads a little below the model's foot (an
    // offset or noise) is placed at the foot, not lost for the goal.
    let cfg = ModelConfig::default();
    let mut below = twin_of(&cfg).expect("model");
    below.reach(true, -1e-4);
    assert!(below.is_anchored());
    let mut foot = twin_of(&cfg).expect("model");
    foot.reach(true, 0.0);
    let (a, b) = (below.voltage_for(0.02), foot.voltage_for(0.02));
    assert!(a.is_some() && a == b, "{a:?} vs {b:?}");
    // Above anything the cooling branch holds: placed at the hot end.
    let mut hot = twin_of(&cfg).expect("model");
    hot.reach(false, 0.05);
    assert!(hot.is_anchored());
    assert!(hot.voltage_for(0.02).expect("anchored") < cfg.supply.max_voltage_v);
}

#[test]
fn a_start_held_settled_gives_the_offset_before_the_first_move() {
    // The wire's coolant is 3 °C warmer than the model's, and every case
    // starts a twin that knows nothing of it (offset 0). Placed at the
    // start alone, its first move misses; placed *held* (the wire measured
    // settled under the voltage that reached the start), the hold is a
    // measurement of the offset, and the first move lands.
    let model = ModelConfig::default();
    let mut warm = model;
    warm.wire.ambient_c += 3.0;
    let mut plant = wire(&warm);
    let mut rng = Rng::new(21);
    let (mut held_landed, mut placed_landed) = (0, 0);
    let cases = 20;
    for case in 0..cases {
        let branch = if case % 2 == 0 {
            Branch::Heating
        } else {
            Branch::Cooling
        };
        let (initial, goal) = (0.006 + 0.02 * rng.uniform(), 0.006 + 0.02 * rng.uniform());
        for held in [true, false] {
            let mut twin = twin_of(&model).expect("model");
            let start = plant.reach(branch, initial).expect("reachable");
            let heating = branch == Branch::Heating;
            if held {
                twin.reach_held(heating, start.strain, start.voltage_v);
                assert!(
                    twin.offset_p() > 0.0,
                    "case {case}: offset {}",
                    twin.offset_p()
                );
            } else {
                twin.reach(heating, start.strain);
                assert_eq!(twin.offset_p(), 0.0);
            }
            let v = twin.voltage_for(goal).expect("anchored");
            let end = plant.apply(v).expect("in range");
            if (end.strain - goal).abs() <= 5e-4 {
                if held {
                    held_landed += 1;
                } else {
                    placed_landed += 1;
                }
            }
        }
    }
    assert_eq!(held_landed, cases, "first moves landed from a held start");
    assert!(
        placed_landed <= cases / 2,
        "{placed_landed} of {cases} first moves landed without the hold: the case does not test the hold"
    );
}

/// A device splits a decision with the twin over polls: the twin observes
/// the strain first ([`ClosedLoop::observe`]), the voltage is chosen at the
/// next poll ([`ClosedLoop::act`]); the host calls `act` alone. Both give
/// the same voltages, decision after decision and goal after goal, on a
/// wire the model does not describe (a 3 °C warmer coolant, a wider
/// hysteresis, a tenth less stroke: the offset moves, goals take several
/// moves, the judgement of each matters).
#[test]
fn a_decision_split_as_a_device_splits_it_gives_the_hosts_voltages() {
    use sma_policy::ClosedLoop;
    use sma_policy::lookup::{History, PolicyInput};
    use sma_rl::learn::{LearnConfig, QTable, Silent, learn};
    use sma_rl::policy::Metadata;
    use sma_rl::space::{Discretisation, Space};

    let model = ModelConfig::default();
    let cfg = LearnConfig {
        episodes: 30_000,
        ..LearnConfig::default()
    };
    let disc = Discretisation::new(Space::VoltageStrain, 2.8, (0.0, 0.033), cfg.tolerance, None);
    let mut table = QTable::new(disc, 0.95);
    learn(&mut wire(&model), &mut table, &cfg, &mut Silent).expect("sim");
    let policy = table.to_policy(
        cfg.knn,
        Metadata {
            crate_version: "test".into(),
            seed: cfg.seed,
            tolerance_pct: cfg.tolerance * 100.0,
            algorithm: cfg.algorithm,
            episodes: cfg.episodes,
            plant_actions: 0,
            hold_s: 15.0,
            model,
            goal_range: None,
            fast: None,
            sensing: None,
        },
    );
    let mut other = model;
    other.wire.ambient_c += 3.0;
    other.tanh.ct_r_c += 5.0;
    other.tanh.ct_l_c -= 2.0;
    other.tanh.h *= 0.9;
    let mut plant = wire(&other);
    let v_max = model.supply.max_voltage_v;
    let tol = cfg.tolerance;
    let mut host = ClosedLoop::new(twin_of(&model));
    let mut device = host.clone();
    let start = plant.reach(Branch::Heating, 0.005).expect("reachable");
    let mut history = History::after_reach(true, start.voltage_v);
    let (mut strain, mut applied_v) = (start.strain, start.voltage_v);
    let mut rng = Rng::new(11);
    let mut decisions = 0;
    for goal_index in 0..12 {
        let goal = 0.003 + 0.027 * rng.uniform();
        // The first goal starts from a wire reached behind the loop's back.
        let chained = goal_index > 0;
        host.begin(chained, !chained, tol, strain, &history);
        device.begin(chained, !chained, tol, strain, &history);
        for _ in 0..30 {
            if (strain - goal).abs() <= tol {
                break;
            }
            let input = PolicyInput {
                strain,
                second: applied_v,
                heating: history.heating,
                major: history.major,
                goal,
            };
            let v = host.act(&policy.as_ref(), &input, &history, v_max);
            device.observe(strain, goal);
            let w = device.act(&policy.as_ref(), &input, &history, v_max);
            assert_eq!(v.to_bits(), w.to_bits(), "goal {goal}: {v} V vs {w} V");
            decisions += 1;
            strain = plant.apply(v).expect("in range").strain;
            history.after_hold(v, v_max);
            applied_v = v;
        }
    }
    assert!(decisions >= 24, "{decisions} decisions for 12 goals");
}

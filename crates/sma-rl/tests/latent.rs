//! Fast moves on a wire with latent heat: the policy's model plans the
//! forcing with the heat its transformation takes, and a closed loop whose
//! model claims latent heat the wire does not have learns that and stays
//! at least as good as the table alone.

use sma_model::{ModelConfig, TanhHysteresis};
use sma_policy::pulse::{self, Fast};
use sma_rl::eval::{Controller, PolicyController, Quiet, evaluate, random_cases, twin_of};
use sma_rl::learn::{LearnConfig, QTable, Silent, learn};
use sma_rl::plant::{Branch, Plant, SensorNoise, SimulatedPlant};
use sma_rl::policy::Metadata;
use sma_rl::space::{Discretisation, Space};

type Sim = SimulatedPlant<TanhHysteresis<16>>;

fn wire(cfg: &ModelConfig, seed: u64) -> Sim {
    let hysteresis = TanhHysteresis::new(cfg.tanh, cfg.wire.ambient_c);
    SimulatedPlant::new(cfg, hysteresis, 15.0, SensorNoise::default(), seed).expect("valid")
}

/// The default wire with Flexinol's latent heat (24,200 J/kg: 28.9 K of
/// sensible heat per unit of phase change).
fn latent() -> ModelConfig {
    let mut c = ModelConfig::default();
    c.physics.latent_heat_j_per_kg = 24_200.0;
    c
}

fn fast_of(cfg: &ModelConfig) -> Fast {
    Fast::for_tau(cfg.wire.thermal().time_constant_s())
}

#[test]
fn the_forcing_with_the_latent_heat_ends_where_the_hold_settles() {
    let cfg = latent();
    let fast = fast_of(&cfg);
    let v_max = cfg.supply.max_voltage_v;
    let mut twin = twin_of(&cfg).expect("model");
    // Heating through the transformation, and cooling back.
    for (branch, initial, goal) in [
        (Branch::Heating, 0.004, 0.02),
        (Branch::Cooling, 0.028, 0.012),
    ] {
        let mut plant = wire(&cfg, 1);
        let start = plant.reach(branch, initial).expect("reachable");
        twin.reach(branch == Branch::Heating, start.strain);
        let v = twin.voltage_for(goal).expect("anchored");
        twin.applied(v);
        let sensible = fast.plan(start.voltage_v, v, v_max);
        let latent_s = twin.forcing_latent_s(sensible.drive_v);
        let planned = fast.plan_latent(start.voltage_v, v, v_max, latent_s);
        // The phase change takes a good part of the forcing's heat.
        assert!(
            latent_s > 0.3 * sensible.drive_s,
            "{initial} → {goal}: latent {latent_s} s of {} s",
            sensible.drive_s
        );
        let after = |mv: &pulse::Move| plant.clone().apply_move(mv, None).expect("sim").strain;
        let (short, full) = (after(&sensible), after(&planned));
        assert!(
            (full - goal).abs() < 2e-4,
            "{initial} → {goal}: {full} after the planned move"
        );
        // Forced with the sensible heat alone, the wire is still on its way
        // when the dwell ends.
        assert!(
            (short - goal).abs() > 3.0 * (full - goal).abs() && (short - goal).abs() > 5e-4,
            "{initial} → {goal}: {short} sensible, {full} with the latent heat"
        );
        // The thermal state the controller follows ends at the hold.
        assert!((pulse::relax_move(start.voltage_v, &planned, fast.tau_s) - v).abs() < 1e-9);
    }
    // A model without latent heat adds nothing.
    let mut plain = twin_of(&ModelConfig::default()).expect("model");
    plain.reach(true, 0.004);
    let v = plain.voltage_for(0.02).expect("anchored");
    plain.applied(v);
    assert_eq!(plain.forcing_latent_s(v_max), 0.0);
}

#[test]
fn a_model_with_latent_heat_the_wire_lacks_is_no_worse_than_the_table() {
    // A fast policy learned on the default wire, told its model has latent
    // heat: its twin plans forcings too long for the wire, which overshoot.
    // The closed loop must learn that (the latent share falls, an overshot
    // goal goes to the table's approach) and be at least as good as the
    // table alone.
    let model = ModelConfig::default();
    let fast = fast_of(&model);
    let cfg = LearnConfig {
        episodes: 60_000,
        fast: Some(fast),
        ..LearnConfig::default()
    };
    let disc = Discretisation::new(Space::VoltageStrain, 2.8, (0.0, 0.033), cfg.tolerance, None);
    let mut table = QTable::new(disc, 0.95);
    learn(&mut wire(&model, cfg.seed), &mut table, &cfg, &mut Silent).expect("sim");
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
            model: latent(),
            goal_range: None,
            fast: Some(fast),
            sensing: None,
        },
    );
    let cases = random_cases(150, (0.003, 0.03), &[Branch::Heating, Branch::Cooling], 7);
    let run = |c: &mut dyn Controller| {
        evaluate(&mut wire(&model, 3), c, &cases, 0.0005, 30, &mut Quiet).expect("sim")
    };
    let with_model = run(&mut PolicyController::new(&policy));
    let alone = run(&mut PolicyController::new(&policy).table_only());
    assert!(
        with_model.success_rate >= alone.success_rate,
        "{with_model:?}"
    );
    assert!(
        with_model.mean_actions <= alone.mean_actions,
        "with the model {} actions, the table alone {}",
        with_model.mean_actions,
        alone.mean_actions
    );
}

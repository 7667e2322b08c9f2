//! The non-idealities of a real wire (`[physics]`) and the rig presets:
//! each effect checked against what it must do physically, and the
//! sub-stepped hold against a fine reference integration.

use proptest::prelude::*;
use sma_model::{
    Hysteresis, PhysicsParams, PreisachPlane, RigPreset, TanhHysteresis, TanhParams, Wire,
    WireParams,
};

fn tanh_wire(physics: PhysicsParams) -> Wire<TanhHysteresis<16>> {
    let p = WireParams::default();
    let mut w = Wire::with_physics(p, physics, TanhHysteresis::new(TanhParams::default(), 21.0))
        .expect("valid");
    w.reset_martensite(21.0);
    w
}

fn latent() -> PhysicsParams {
    PhysicsParams {
        latent_heat_j_per_kg: 24_200.0,
        ..PhysicsParams::IDEAL
    }
}

#[test]
fn ideal_physics_is_the_exact_thesis_step() {
    let mut a = tanh_wire(PhysicsParams::IDEAL);
    let mut b = Wire::new(
        WireParams::default(),
        TanhHysteresis::<16>::new(TanhParams::default(), 21.0),
    )
    .expect("valid");
    b.reset_martensite(21.0);
    for v in [1.9, 2.8, 1.2, 0.0, 2.05] {
        assert_eq!(
            a.hold(v, 15.0).expect("hold"),
            b.hold(v, 15.0).expect("hold")
        );
    }
}

#[test]
fn latent_heat_slows_the_transformation_and_keeps_the_steady_state() {
    let mut ideal = tanh_wire(PhysicsParams::IDEAL);
    let mut real = tanh_wire(latent());
    // Half-way through heating across the transformation, the wire with
    // latent heat is behind; settled, both are at the same state.
    let a = ideal.hold(2.4, 1.0).expect("hold");
    let b = real.hold(2.4, 1.0).expect("hold");
    assert!(
        b.strain < a.strain - 0.002 && b.temperature_c < a.temperature_c - 2.0,
        "latent heat slows heating: {a:?} vs {b:?}"
    );
    let a = ideal.hold(2.4, 30.0).expect("hold");
    let b = real.hold(2.4, 30.0).expect("hold");
    assert!(
        (a.temperature_c - b.temperature_c).abs() < 1e-3,
        "{a:?} vs {b:?}"
    );
    assert!((a.strain - b.strain).abs() < 1e-5, "{a:?} vs {b:?}");
}

#[test]
fn the_heat_balance_holds_over_a_hold_through_the_transformation() {
    // ∫ P dt − ∫ hA (T − T∞) dt = C ΔT + m L Δξ, integrated independently
    // from fine samples of the same hold.
    let mut w = tanh_wire(latent());
    let th = *w.thermal();
    let p = *w.params();
    let m_l = p.density_kg_per_m3 * p.volume_m3() * 24_200.0;
    let start = w.state();
    let dt = 0.002;
    let mut heat_in = 0.0;
    let mut last = start;
    let v: f64 = 2.3;
    for _ in 0..(6.0 / dt) as usize {
        let s = w.hold(v, dt).expect("hold");
        let mid_t = 0.5 * (s.temperature_c + last.temperature_c);
        heat_in +=
            (v * v / th.resistance_ohm - th.conductance_w_per_k * (mid_t - p.ambient_c)) * dt;
        last = s;
    }
    let stored = th.heat_capacity_j_per_k * (last.temperature_c - start.temperature_c)
        + m_l * (last.phase_fraction - start.phase_fraction);
    assert!(
        (heat_in - stored).abs() < 0.02 * stored.abs(),
        "heat in {heat_in} J vs stored {stored} J"
    );
}

#[test]
fn a_wire_less_resistive_when_actuated_runs_hotter_at_the_same_voltage() {
    let low = PhysicsParams {
        austenite_resistance_ratio: 0.85,
        ..PhysicsParams::IDEAL
    };
    let mut ideal = tanh_wire(PhysicsParams::IDEAL);
    let mut real = tanh_wire(low);
    let a = ideal.hold(2.8, 30.0).expect("hold");
    let b = real.hold(2.8, 30.0).expect("hold");
    // Fully austenitic: the power is 1/0.85 of the ideal one.
    let rise_ratio = (b.temperature_c - 21.0) / (a.temperature_c - 21.0);
    assert!((rise_ratio - 1.0 / 0.85).abs() < 1e-3, "{rise_ratio}");
    assert!((real.resistance_ohm() - 0.85 * 2.56).abs() < 1e-3);
}

#[test]
fn phase_dependent_resistance_makes_voltage_to_temperature_hysteretic() {
    // The same voltage settles at a different temperature on the heating
    // and on the cooling branch, because the phase (and so the resistance)
    // differs there.
    let physics = PhysicsParams {
        austenite_resistance_ratio: 0.85,
        ..PhysicsParams::IDEAL
    };
    let mut w = tanh_wire(physics);
    let up = w.hold(2.0, 30.0).expect("hold");
    w.hold(2.8, 30.0).expect("hold");
    let down = w.hold(2.0, 30.0).expect("hold");
    assert!(
        down.temperature_c > up.temperature_c + 1.0,
        "heating {up:?} cooling {down:?}"
    );
}

#[test]
fn the_coolant_drifts_as_configured() {
    let physics = PhysicsParams {
        ambient_drift_c: 2.0,
        ambient_drift_period_s: 400.0,
        ..PhysicsParams::IDEAL
    };
    let mut w = tanh_wire(physics);
    // At 0 V the wire follows the coolant: a quarter period in, 2 °C up.
    let s = w.hold(0.0, 100.0).expect("hold");
    assert!((s.temperature_c - 23.0).abs() < 0.05, "{s:?}");
    let s = w.hold(0.0, 200.0).expect("hold");
    assert!((s.temperature_c - 19.0).abs() < 0.05, "{s:?}");
}

#[test]
fn a_higher_stress_raises_the_transformation_temperatures() {
    let physics = PhysicsParams {
        stress_mpa: 170.0,
        reference_stress_mpa: 100.0,
        clausius_clapeyron_mpa_per_c: 7.0,
        ..PhysicsParams::IDEAL
    };
    assert!((physics.transformation_shift_c() - 10.0).abs() < 1e-12);
    let ideal = tanh_wire(PhysicsParams::IDEAL);
    let loaded = tanh_wire(physics);
    for t in [50.0, 60.0, 70.0] {
        let a = ideal.major_strain(true, t);
        let b = loaded.major_strain(true, t + 10.0);
        assert!((a - b).abs() < 1e-12, "{t}: {a} vs {b}");
    }
}

#[test]
fn invalid_physics_is_refused_by_key() {
    let bad = PhysicsParams {
        austenite_resistance_ratio: -1.0,
        ..PhysicsParams::IDEAL
    };
    let e = Wire::with_physics(
        WireParams::default(),
        bad,
        TanhHysteresis::<16>::new(TanhParams::default(), 21.0),
    )
    .expect_err("refused");
    assert_eq!(e.key, "physics.austenite_resistance_ratio");
    let mut cfg = sma_model::ModelConfig::default();
    cfg.physics.latent_heat_j_per_kg = 1e9;
    assert_eq!(
        cfg.validate().expect_err("out of range").key,
        "physics.latent_heat_j_per_kg"
    );
    let mut cfg = sma_model::ModelConfig::default();
    cfg.physics.r_phase_width_c = 0.0;
    assert_eq!(
        cfg.validate().expect_err("no width").key,
        "physics.r_phase_width_c"
    );
    let mut cfg = sma_model::ModelConfig::default();
    cfg.physics.r_phase_resistance_rise = -0.05;
    assert_eq!(
        cfg.validate().expect_err("a fall").key,
        "physics.r_phase_resistance_rise"
    );
}

/// `(strain, resistance Ω)` along one branch of a sweep.
type Branch = Vec<(f64, f64)>;

/// The resistance (Ω) and strain of a preset's wire along a quasi-static
/// sweep of its temperature, heating from martensite to austenite and
/// back, with `physics`.
fn sweep(preset: RigPreset, physics: &PhysicsParams) -> (Branch, Branch) {
    let r0 = preset.config().wire.resistance_ohm;
    let shift = physics.transformation_shift_c();
    let mut h = preset.hysteresis(20.0).expect("preset");
    let (mut up, mut down) = (Vec::new(), Vec::new());
    for i in 0..=1200 {
        let t = 20.0 + 0.1 * i as f64;
        h.update(t - shift);
        up.push((
            h.strain(),
            physics.resistance_ohm(r0, h.phase_fraction(), t),
        ));
    }
    for i in (0..=1200).rev() {
        let t = 20.0 + 0.1 * i as f64;
        h.update(t - shift);
        down.push((
            h.strain(),
            physics.resistance_ohm(r0, h.phase_fraction(), t),
        ));
    }
    (up, down)
}

/// The resistance a sweep reads where its strain first passes `strain`.
fn resistance_at(branch: &[(f64, f64)], strain: f64) -> f64 {
    branch
        .windows(2)
        .find(|w| (w[0].0 - strain) * (w[1].0 - strain) <= 0.0 && w[0].0 != w[1].0)
        .map(|w| {
            let f = (strain - w[0].0) / (w[1].0 - w[0].0);
            w[0].1 + f * (w[1].1 - w[0].1)
        })
        .expect("the sweep passes the strain")
}

#[test]
fn an_r_phase_makes_a_presets_resistance_to_strain_map_hysteretic() {
    for preset in [RigPreset::Flexinol, RigPreset::Dynalloy] {
        // The presets have no R-phase; their variant with one (`sma
        // virtual-daq --preset P --preset-set
        // physics.r_phase_resistance_rise=0.03`) has it at the preset's
        // own start temperature.
        let without = preset.config().physics;
        assert_eq!(without.r_phase_resistance_rise, 0.0, "{}", preset.name());
        let physics = PhysicsParams {
            r_phase_resistance_rise: 0.03,
            ..without
        };
        let (up, down) = sweep(preset, &physics);
        let (up0, down0) = sweep(preset, &without);
        let mid = 0.5 * preset.config().preisach.strain_max;
        let loop_with = resistance_at(&down, mid) / resistance_at(&up, mid) - 1.0;
        let loop_without = resistance_at(&down0, mid) / resistance_at(&up0, mid) - 1.0;
        // On cooling the wire reads more resistive at the same strain (its
        // austenite turned to R-phase), by a share of the R-phase's rise
        // that no temperature coefficient of the presets gives.
        assert!(
            loop_with - loop_without > 0.01,
            "{}: cooling over heating at mid-stroke {loop_with:.4} with the R-phase, {loop_without:.4} without",
            preset.name()
        );
        // Fully martensitic or fully austenitic and far from the onset,
        // the R-phase is not there: both ends read as without it.
        for (a, b) in [(up[0], up0[0]), (up[1200], up0[1200])] {
            assert!(
                (a.1 - b.1).abs() < 1e-9 * b.1,
                "{}: {a:?} {b:?}",
                preset.name()
            );
        }
    }
}

#[test]
fn a_density_plane_refuses_negative_mass_and_has_monotone_branches() {
    let e = PreisachPlane::from_density(20.0, 90.0, |a, _| if a > 60.0 { -1.0 } else { 1.0 })
        .expect_err("negative");
    assert_eq!(e.key, "preisach.density");
    let plane = PreisachPlane::from_density(20.0, 90.0, |a, b| {
        if a - b > 5.0 && a - b < 30.0 {
            1.0
        } else {
            0.0
        }
    })
    .expect("valid");
    let mut last = (0.0, 0.0);
    for i in 0..=140 {
        let t = 20.0 + 0.5 * i as f64;
        let (h, c) = (plane.heating_fraction(t), plane.cooling_fraction(t));
        assert!(
            h >= last.0 - 1e-12 && c >= last.1 - 1e-12,
            "monotone at {t}"
        );
        assert!(h <= c + 1e-12, "heating below cooling at {t}");
        last = (h, c);
    }
    assert!((last.0 - 1.0).abs() < 1e-9 && plane.heating_fraction(20.0) < 1e-9);
}

#[test]
fn the_presets_are_not_the_learners_model() {
    // The default tanh model misses each non-ideal preset's major loop by
    // far more than the ±0.05 % a policy must hold.
    let model = TanhParams::default();
    for preset in [RigPreset::Flexinol, RigPreset::Dynalloy] {
        let h = preset.hysteresis(21.0).expect("preset");
        let worst = (0..=80)
            .map(|i| {
                let t = 21.0 + i as f64;
                (h.major_heating_strain(t) - model.major_heating_strain(t))
                    .abs()
                    .max((h.major_cooling_strain(t) - model.major_cooling_strain(t)).abs())
            })
            .fold(0.0, f64::max);
        assert!(worst > 0.003, "{}: {worst}", preset.name());
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn the_r_phase_only_adds_resistance_and_fades_with_temperature(
        xi in 0.0..=1.0f64, t in -20.0..200.0f64, dt in 0.0..30.0f64,
        rise in 0.0..0.5f64, start in 20.0..100.0f64, width in 0.1..20.0f64,
        ratio in 0.5..2.0f64, tc in -0.005..0.005f64,
    ) {
        let off = PhysicsParams {
            austenite_resistance_ratio: ratio,
            resistance_tc_per_c: tc,
            ..PhysicsParams::IDEAL
        };
        let on = PhysicsParams {
            r_phase_resistance_rise: rise,
            r_phase_start_c: start,
            r_phase_width_c: width,
            ..off
        };
        let (r_off, r_on) = (off.resistance_ohm(2.5, xi, t), on.resistance_ohm(2.5, xi, t));
        // Off, the formula of before; on, never less where the thermal
        // factor is positive, and by at most the rise.
        let thermal = 1.0 + tc * (t - 20.0);
        let phase = 1.0 + (ratio - 1.0) * xi;
        prop_assert_eq!(r_off, 2.5 * (phase * thermal).max(0.01));
        if phase * thermal > 0.01 {
            prop_assert!(r_on >= r_off - 1e-12);
            prop_assert!(r_on - r_off <= 2.5 * rise * xi * thermal.abs() + 1e-12);
        }
        let (w, w_hot) = (on.r_phase_share(t), on.r_phase_share(t + dt));
        prop_assert!((0.0..=1.0).contains(&w) && w_hot <= w + 1e-15);
    }

    #[test]
    fn a_hold_in_one_piece_ends_where_many_short_ones_do(
        v in 0.0..2.8f64, d in 0.5..20.0f64, ratio in 0.8..1.25f64, latent_j in 0.0..30_000.0f64
    ) {
        let physics = PhysicsParams {
            latent_heat_j_per_kg: latent_j,
            austenite_resistance_ratio: ratio,
            ..PhysicsParams::IDEAL
        };
        let mut one = tanh_wire(physics);
        let mut many = tanh_wire(physics);
        let a = one.hold(v, d).expect("hold");
        let n = 200;
        let mut b = many.state();
        for _ in 0..n {
            b = many.hold(v, d / n as f64).expect("hold");
        }
        // The same physics, integrated with different steps.
        prop_assert!((a.temperature_c - b.temperature_c).abs() < 0.6, "{a:?} vs {b:?}");
        prop_assert!((a.strain - b.strain).abs() < 0.0015, "{a:?} vs {b:?}");
    }
}

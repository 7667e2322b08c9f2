//! Assemblies: a wire is a special case, the invariants of each load, slack,
//! overload, and the coupling of a pair's wires through their stress.

use proptest::prelude::*;
use sma_model::assembly::{
    Assembly, AssemblyPreset, AssemblyState, Faults, HangingLoad, Load, MechanicsParams,
    PAIR_PRETENSION_N, PlatformLoad, pair_span_m,
};
use sma_model::{TanhHysteresis, Wire};

type Tanh = TanhHysteresis<16>;

fn holds() -> impl Strategy<Value = Vec<(f64, f64, f64, f64)>> {
    prop::collection::vec((0.0..2.8f64, 0.0..2.8f64, 0.0..2.8f64, 0.01..4.0f64), 1..6)
}

/// Every state's temperatures lie between the coolant and the hottest
/// steady state, its energy between 0 and what the supply gave at most.
fn bounded<const N: usize>(a: &Assembly<Tanh, N>, s: &AssemblyState<N>, elapsed_s: f64) {
    for (w, m) in a.wires().iter().zip(&s.members) {
        let t = m.wire.temperature_c;
        let hot = w.thermal().steady_state_c(2.8);
        assert!(
            t >= w.params().ambient_c - 1e-9 && t <= hot + 1e-9,
            "{t} °C"
        );
        let most = 2.8 * 2.8 / w.params().resistance_ohm * elapsed_s;
        assert!(m.energy_j >= 0.0 && m.energy_j <= most * (1.0 + 1e-12) + 1e-12);
        assert!(m.stress_mpa >= 0.0 && m.force_n >= 0.0);
        if m.slack {
            assert_eq!(m.stress_mpa, 0.0);
            assert!(m.length_m <= w.params().length_m * (1.0 - m.strain.total) + 1e-12);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn a_dead_weight_assembly_steps_as_a_wire_to_the_bit(seq in holds()) {
        let w = AssemblyPreset::Weight.wire().expect("valid");
        let mut a = Assembly::new([w.clone()], [MechanicsParams::NITI], Load::Hanging(HangingLoad::THESIS))
            .expect("valid");
        // The same wire at the stress the assembly set, by the same call.
        let mut reference = w;
        reference.set_stress_mpa(a.state().members[0].stress_mpa).expect("valid");
        for (v, _, _, d) in seq {
            let s = a.hold([v], d).expect("valid").members[0].wire;
            let r = reference.hold(v, d).expect("valid");
            prop_assert_eq!(s, r);
        }
    }

    #[test]
    fn the_solved_path_at_a_constant_stress_is_the_constant_shift(seq in holds()) {
        // A spring of 1e-9 N/m: the stress is constant to 1e-15 MPa, but
        // every sub-step is solved and each hysteresis restarted from the
        // step's start.
        let w = AssemblyPreset::Weight.wire().expect("valid");
        let mut fixed = Assembly::new([w.clone()], [MechanicsParams::NITI], Load::Hanging(HangingLoad::THESIS))
            .expect("valid");
        let soft = HangingLoad { rate_n_per_m: 1e-9, ..HangingLoad::THESIS };
        let mut solved = Assembly::new([w], [MechanicsParams::NITI], Load::Hanging(soft)).expect("valid");
        // Mostly to rounding; but a hysteresis decides a loop's closing on
        // a temperature's last bits, and a hold cut differently then
        // transforms a little differently, its latent heat with it: the
        // worst of 5,000 random sequences was 9.7e-4 °C, 2.5e-6 of phase,
        // 8.8e-8 of strain (0.16 % of the sequences above 1e-9). The tail is
        // long: runs of 20,000 and 30,000 found 5.1e-7 of strain and 1.9e-5
        // of phase (both kept in the regressions). Bounds five times those
        // (a hundredth of a per cent of phase: still the same path); the
        // stress stays constant to rounding.
        for (v, _, _, d) in seq {
            let f = fixed.hold([v], d).expect("valid").members[0];
            let s = solved.hold([v], d).expect("valid").members[0];
            let dt = (f.wire.temperature_c - s.wire.temperature_c).abs();
            let dx = (f.wire.phase_fraction - s.wire.phase_fraction).abs();
            let ds = (f.strain.total - s.strain.total).abs();
            prop_assert!(dt < 5e-3, "{dt} °C");
            prop_assert!(dx < 1e-4, "{dx} of phase");
            prop_assert!(ds < 2.5e-6, "{ds} of strain");
            prop_assert!((f.stress_mpa - s.stress_mpa).abs() < 1e-9);
        }
    }

    #[test]
    fn a_pair_carries_one_force_and_spans_its_span(seq in holds(), extra_mm in -3.0..1.5f64) {
        let mut c = AssemblyPreset::Pair.config();
        c.pair.span_m += extra_mm * 1e-3;
        let mut a = AssemblyPreset::Pair.build_with::<2>(&c).expect("valid");
        let mut elapsed = 0.0;
        for (v0, v1, _, d) in seq {
            let s = a.hold([v0, v1], d).expect("valid");
            elapsed += d;
            bounded(&a, &s, elapsed);
            let [m0, m1] = s.members;
            prop_assert_eq!(m0.force_n, m1.force_n);
            prop_assert_eq!(m0.slack, m1.slack);
            let links = 2.0 * c.pair.link_compliance_m_per_n * s.force_n;
            let sum = m0.length_m + m1.length_m + links;
            prop_assert!((sum - c.pair.span_m).abs() < 1e-9, "lengths {sum} vs span {}", c.pair.span_m);
        }
    }

    #[test]
    fn a_hold_cut_into_samples_ends_where_the_whole_hold_ends(seq in holds(), sample_s in 1e-3..0.5f64) {
        // The sub-steps differ; the implicit solve leaves almost no trace of
        // them: where the stress turns a wire's effective temperature back
        // inside a hold, the reversal is placed within a sub-step (the
        // example `assemblies` measures the worst of 300 sequences: 0.21 µm,
        // 1.8e-4 N). Rarely more: the worst of 5,000 was 0.63 µm, 9.5e-4 N
        // and 9.5e-4 °C (a loop closing on a temperature's last bits, as
        // in the test above), and shrinking found 5 µm with both wires
        // heated at once in 1 ms samples; a run of 40,000 found 7.2e-3 N
        // (kept in the regressions). Bounds five times those.
        let mut whole = AssemblyPreset::Pair.build::<2>().expect("valid");
        let mut cut = whole.clone();
        for (v0, v1, _, d) in seq {
            let w = whole.hold([v0, v1], d).expect("valid");
            let c = cut.hold_sampled([v0, v1], d, sample_s, |_| {}).expect("valid");
            let dp = (w.pose.position_m - c.pose.position_m).abs();
            let df = (w.force_n - c.force_n).abs();
            prop_assert!(dp < 2.5e-5, "{} m apart", dp);
            prop_assert!(df < 3.6e-2, "{} N apart", df);
            for i in 0..2 {
                let dt = (w.members[i].wire.temperature_c - c.members[i].wire.temperature_c).abs();
                prop_assert!(dt < 5e-3, "wire {}: {} °C apart", i, dt);
            }
        }
    }

    #[test]
    fn a_spring_pulls_what_its_rate_says(seq in holds(), preload in 0.0..8.0f64, rate in 0.0..3000.0f64) {
        let mut c = AssemblyPreset::Spring.config();
        c.spring.preload_n = preload;
        c.spring.rate_n_per_m = rate;
        let mut a = AssemblyPreset::Spring.build_with::<1>(&c).expect("valid");
        let mut elapsed = 0.0;
        for (v, _, _, d) in seq {
            let s = a.hold([v], d).expect("valid");
            elapsed += d;
            bounded(&a, &s, elapsed);
            let m = s.members[0];
            if !m.slack {
                let l = a.wires()[0].params().length_m;
                let load = c.spring.force_n(l, m.length_m);
                prop_assert!((m.force_n - load).abs() < 1e-9 * load.max(1.0), "{} vs {load}", m.force_n);
            }
        }
    }

    #[test]
    fn a_platform_balances_forces_and_moments_at_its_pose(seq in holds()) {
        let mut a = AssemblyPreset::Platform.build::<3>().expect("valid");
        let Load::Platform(p) = *a.load() else { unreachable!() };
        let mut elapsed = 0.0;
        for (v0, v1, v2, d) in seq {
            let s = a.hold([v0, v1, v2], d).expect("valid");
            elapsed += d;
            bounded(&a, &s, elapsed);
            let (mut f, mut mx, mut my) = (0.0, 0.0, 0.0);
            for (m, phi) in s.members.iter().zip(PlatformLoad::ANGLES_RAD) {
                let (x, y) = (p.radius_m * phi.cos(), p.radius_m * phi.sin());
                f += m.force_n;
                mx += m.force_n * y;
                my += m.force_n * x;
                // The attachment point lies on the plane of the pose.
                let l = a.wires()[0].params().length_m;
                let plane = s.pose.position_m + y * s.pose.tilt_x_rad.tan() - x * s.pose.tilt_y_rad.tan();
                prop_assert!((l - m.length_m - plane).abs() < 1e-12);
            }
            // The inverse kinematics gives back each point's rise.
            let z = p.rises_m(s.pose.position_m, s.pose.tilt_x_rad, s.pose.tilt_y_rad);
            let l = a.wires()[0].params().length_m;
            for (zi, m) in z.iter().zip(&s.members) {
                prop_assert!((zi - (l - m.length_m)).abs() < 1e-12, "{zi} vs {}", l - m.length_m);
            }
            prop_assert!(p.tilt_spread_m(s.pose.tilt_x_rad, s.pose.tilt_y_rad) >= 0.0);
            // The load at the centre: weight and spring at the rise.
            let load = p.force_n(s.pose.position_m);
            prop_assert!((f - load).abs() < 1e-9 * load, "forces {f} vs load {load}");
            prop_assert!(mx.abs() < 1e-12 * load && my.abs() < 1e-12 * load, "moments {mx} {my}");
        }
    }
}

#[test]
fn heating_one_wire_of_a_pair_moves_it_that_way_and_raises_the_others_transformation() {
    // Both wires warm, in their transformation range; then wire A hotter.
    let mut a = AssemblyPreset::Pair.build::<2>().expect("valid");
    let warm = a.hold([1.9, 1.9], 15.0).expect("valid");
    let hot = a.hold([2.8, 1.9], 15.0).expect("valid");
    let (b0, b1) = (warm.members[1], hot.members[1]);
    assert!(
        hot.pose.position_m > warm.pose.position_m + 1e-3,
        "moved toward A"
    );
    assert!(b1.stress_mpa > b0.stress_mpa + 10.0, "B's stress rose");
    assert!(b1.shift_c > b0.shift_c + 1.0, "B's temperatures rose");
    // At B's unchanged temperature the higher stress turned some of B back
    // to martensite, and B lengthened: the coupling through the stress.
    assert!((b1.wire.temperature_c - b0.wire.temperature_c).abs() < 1e-9);
    assert!(b0.wire.phase_fraction > 0.2, "B was transforming");
    assert!(b1.wire.phase_fraction < b0.wire.phase_fraction - 0.05);
    assert!(b1.length_m > b0.length_m);
    assert!(a.faults().is_empty(), "{}", a.faults());
}

#[test]
fn a_rigid_pair_overloads_and_says_which_wires() {
    let mut c = AssemblyPreset::Pair.config();
    // No links, at the same pre-tension.
    c.pair.span_m -= 2.0 * c.pair.link_compliance_m_per_n * PAIR_PRETENSION_N;
    c.pair.link_compliance_m_per_n = 0.0;
    let mut a = AssemblyPreset::Pair.build_with::<2>(&c).expect("valid");
    assert!(a.faults().is_empty());
    let s = a.hold([2.8, 0.0], 15.0).expect("valid");
    assert!(
        s.members[0].stress_mpa > 172.0,
        "{}",
        s.members[0].stress_mpa
    );
    assert!(s.faults.contains(Faults::overload(0) | Faults::overload(1)));
    assert!(s.faults.is_fault() && !s.faults.any_slack());
    assert_eq!(s.faults.to_string(), "wire 0 overloaded, wire 1 overloaded");
    // Latched until cleared, though the wire cools below the limit.
    a.hold([0.0, 0.0], 15.0).expect("valid");
    let cool = a.hold([0.0, 0.0], 1.0).expect("valid");
    assert!(cool.members[0].stress_mpa < 172.0);
    assert!(cool.faults.is_empty() && a.faults().is_fault());
    a.clear_faults();
    assert!(a.faults().is_empty());
    // The preset's links keep the same step under the limit.
    let mut soft = AssemblyPreset::Pair.build::<2>().expect("valid");
    let s = soft.hold([2.8, 0.0], 15.0).expect("valid");
    assert!(s.members[0].stress_mpa < 172.0 && soft.faults().is_empty());
}

#[test]
fn a_loose_pair_goes_slack_and_heating_takes_up_the_slack() {
    let mut c = AssemblyPreset::Pair.config();
    let w = AssemblyPreset::Pair.wire().expect("valid");
    // 1 mm shorter than the wires are without a force.
    let loose = pair_span_m(&[w.clone(), w], &[c.mechanics; 2], 0.0, 0.0);
    c.pair.span_m = loose - 1e-3;
    let mut a = AssemblyPreset::Pair.build_with::<2>(&c).expect("valid");
    let s = a.state();
    for (i, m) in s.members.iter().enumerate() {
        assert!(m.slack && m.stress_mpa == 0.0 && m.force_n == 0.0);
        assert!(s.faults.contains(Faults::slack(i)) && !s.faults.is_fault());
    }
    let natural: f64 = s
        .members
        .iter()
        .map(|m| 0.130 * (1.0 - m.strain.total))
        .sum();
    assert!(natural > c.pair.span_m, "longer than the span: slack");
    let sum: f64 = s.members.iter().map(|m| m.length_m).sum();
    assert!(
        (sum - c.pair.span_m).abs() < 1e-15,
        "the geometry's lengths"
    );
    // Heating wire A shortens it by 3 %: the pair is taut again.
    let hot = a.hold([2.8, 0.0], 15.0).expect("valid");
    assert!(hot.members.iter().all(|m| !m.slack && m.stress_mpa > 0.0));
    assert!(hot.faults.any_slack(), "slack at the hold's start");
    assert!(a.hold([2.8, 0.0], 0.1).expect("valid").faults.is_empty());
}

#[test]
fn a_wire_count_the_load_does_not_take_and_a_bad_hold_are_refused_by_key() {
    let w = AssemblyPreset::Pair.wire().expect("valid");
    let e = Assembly::new(
        [w.clone(), w],
        [MechanicsParams::NITI; 2],
        Load::Hanging(HangingLoad::THESIS),
    )
    .expect_err("refused");
    assert_eq!(e.key, "assembly.wires");
    assert_eq!(e.value, 2.0);
    let e = AssemblyPreset::Platform.build::<2>().expect_err("refused");
    assert_eq!(e.key, "assembly.wires");
    // A bad hold is refused by name and changes nothing.
    let mut pair = AssemblyPreset::Pair.build::<2>().expect("valid");
    let before = pair.state();
    let e = pair.hold([f64::NAN, 0.0], 1.0).expect_err("refused");
    assert_eq!(e.key, "voltage_v");
    let e = pair.hold([1.0, 0.0], -1.0).expect_err("refused");
    assert_eq!((e.key, e.value), ("duration_s", -1.0));
    assert_eq!(pair.state(), before);
}

#[test]
fn a_stress_raises_a_wires_transformation_and_lengthens_it_at_one_temperature() {
    let mut w: Wire<Tanh> = AssemblyPreset::Weight.wire().expect("valid");
    w.set_stress_mpa(120.0).expect("valid");
    let warm = w.hold(1.9, 15.0).expect("valid");
    let loaded = w.set_stress_mpa(190.0).expect("valid");
    assert_eq!(loaded.temperature_c, warm.temperature_c);
    assert!(loaded.phase_fraction < warm.phase_fraction - 0.05);
    assert!(loaded.strain < warm.strain);
    assert_eq!(
        w.set_stress_mpa(-1.0).expect_err("refused").key,
        "stress_mpa"
    );
    assert_eq!(
        w.set_stress_mpa(f64::NAN).expect_err("refused").key,
        "stress_mpa"
    );
}

#[test]
fn heating_one_wire_of_the_platform_tilts_it_toward_that_wire_and_loads_all_three() {
    let mut a = AssemblyPreset::Platform.build::<3>().expect("valid");
    let rest = a.state();
    // Wire 0 sits on +y: its side rises, about the x axis only.
    let s = a.hold([2.8, 0.0, 0.0], 15.0).expect("valid");
    assert!(
        s.pose.tilt_x_rad.to_degrees() > 5.0,
        "{}",
        s.pose.tilt_x_rad
    );
    assert!(s.pose.tilt_y_rad.abs() < 1e-9, "{}", s.pose.tilt_y_rad);
    assert!(
        s.pose.position_m > rest.pose.position_m + 1e-3,
        "the centre rose"
    );
    // The spring under the centre stretched: every wire pulls harder.
    for (m, r) in s.members.iter().zip(&rest.members) {
        assert!(m.stress_mpa > r.stress_mpa + 5.0);
    }
    // Wire 1 at 210° (x < 0, y < 0): the −x side up, the +y side down.
    let s = a.hold([0.0, 2.8, 0.0], 15.0).expect("valid");
    assert!(s.pose.tilt_y_rad > 0.0 && s.pose.tilt_x_rad < 0.0);
    assert!(a.faults().is_empty(), "{}", a.faults());
}

#[test]
fn a_bias_spring_pulls_harder_as_its_wire_contracts() {
    let mut a = AssemblyPreset::Spring.build::<1>().expect("valid");
    let rest = a.state().members[0];
    let hot = a.hold([2.8], 15.0).expect("valid").members[0];
    let rise = hot.length_m - rest.length_m;
    assert!(rise < -4e-3, "contracted {rise}");
    // 500 N/m over the contraction, on 0.0507 mm².
    let expected = rest.force_n - 500.0 * rise;
    assert!(
        (hot.force_n - expected).abs() < 1e-9,
        "{} vs {expected}",
        hot.force_n
    );
    assert!(hot.stress_mpa > 155.0 && hot.stress_mpa < 172.0);
}

#[test]
fn the_learners_hysteresis_steps_in_an_assembly_as_the_presets_does() {
    // What the learner and the device will hold: the config's model, by
    // value, no allocator.
    let model = AssemblyPreset::Pair.model();
    let h = model.learner_hysteresis_value(21.0).expect("valid");
    let mut w = Wire::with_physics(model.wire, model.physics, h).expect("valid");
    w.reset_martensite(21.0);
    let c = AssemblyPreset::Pair.config();
    let mut learner = Assembly::new(
        [w.clone(), w],
        [c.mechanics; 2],
        AssemblyPreset::Pair.load(),
    )
    .expect("valid");
    let mut preset = AssemblyPreset::Pair.build::<2>().expect("valid");
    for v in [[2.8, 0.0], [0.0, 2.8], [1.5, 1.2]] {
        let l = learner.hold(v, 3.0).expect("valid");
        let p = preset.hold(v, 3.0).expect("valid");
        assert_eq!(l.pose, p.pose);
        assert_eq!(l.members[1].stress_mpa, p.members[1].stress_mpa);
    }
}

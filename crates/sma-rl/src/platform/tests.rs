use super::control::{PlatformLearned, PlatformPid, learn, new_table, random_goal, twin_inverse};
use super::eval::{cases, evaluate};
use super::*;

fn plant() -> PlatformPlant<TanhHysteresis<{ sma_model::TANH_MEMORY }>> {
    PlatformPlant::with_config(&AssemblyPreset::Platform.config(), 2.8).expect("preset")
}

/// The decoupling: the rises it asks for, held, are the goal's tilts, the
/// lowest at the floor.
#[test]
fn the_targets_are_the_tilt_with_the_lowest_point_at_the_floor() {
    let p = plant();
    let (load, l) = (*p.load(), p.length_m());
    for tilt in [(0.02, -0.01), (-0.03, 0.0), (0.0, 0.04)] {
        let z = targets(&load, l, tilt, 0.001);
        assert!((z.iter().copied().fold(f64::MAX, f64::min) - 0.001).abs() < 1e-15);
        // The plane through the three points (the assembly's pose).
        let a: f64 = z
            .iter()
            .zip(PlatformLoad::ANGLES_RAD)
            .map(|(z, f)| z * f.cos())
            .sum();
        let b: f64 = z
            .iter()
            .zip(PlatformLoad::ANGLES_RAD)
            .map(|(z, f)| z * f.sin())
            .sum();
        let k = 2.0 * l / (3.0 * load.radius_m);
        assert!(((k * b).atan() - tilt.0).abs() < 1e-12, "{z:?}");
        assert!(((-k * a).atan() - tilt.1).abs() < 1e-12, "{z:?}");
    }
}

/// The reachable set: the spread a tilt needs fits the window measured on
/// the preset (the stress limit does not bind there: all three wires hot
/// stay under 172 MPa), and a stiffer spring's stress limit cuts it.
#[test]
fn a_tilt_is_reachable_when_its_spread_fits_the_window() {
    let p = plant();
    let (w, load, l) = (p.window(), *p.load(), p.length_m());
    let m = w.max_tilt_rad(&load, l);
    assert!(
        m.to_degrees() > 4.0 && m.to_degrees() < 5.0,
        "{}",
        m.to_degrees()
    );
    assert!(w.reachable(&load, l, (0.0, 0.0)));
    // About x (wire 0 against wires 1 and 2) the spread is 1.5 r tan θ:
    // the largest tilt; about y (wire 1 against wire 2) √3 r tan θ.
    assert!(w.reachable(&load, l, (m * 0.999, 0.0)));
    assert!(!w.reachable(&load, l, (m * 1.001, 0.0)));
    assert!(!w.reachable(&load, l, (0.0, m * 0.9)));
    let e = w.every_direction_tilt_rad(&load, l);
    assert!(w.reachable(&load, l, (0.0, e * 0.999)) && !w.reachable(&load, l, (0.0, e * 1.001)));
    assert!((e.to_degrees() - 3.87).abs() < 0.01, "{}", e.to_degrees());
    assert!(w.max_centre > w.ceil, "the stress limit does not bind");
    let mut stiff = AssemblyPreset::Platform.config();
    stiff.platform.rate_n_per_m = 6000.0;
    let s = PlatformPlant::with_config(&stiff, 2.8).expect("stiff");
    let sw = s.window();
    assert!(sw.max_centre < sw.ceil, "the stress limit binds: {sw:?}");
    assert!(!sw.reachable(&load, l, (m * 0.999, 0.0)));
}

/// A joint move forces each wire for its own time, then holds.
#[test]
fn a_joint_move_forces_each_wire_for_its_own_time() {
    let mv = JointMove {
        drive_v: [2.8, 0.0, 2.8],
        drive_s: [0.3, 0.1, 0.0],
        hold_v: [1.5, 1.0, 2.0],
        hold_s: 0.2,
    };
    let seg = mv.segments();
    assert_eq!(
        seg,
        vec![
            ([2.8, 0.0, 2.0], 0.1),
            ([2.8, 1.0, 2.0], 0.19999999999999998),
            ([1.5, 1.0, 2.0], 0.2)
        ]
    );
    assert_eq!(
        JointMove::hold([1.0; 3], 0.5).segments(),
        vec![([1.0; 3], 0.5)]
    );
}

/// The twin is the preset fed the same voltages: its inverse lands a
/// correction on the preset where it asks, within a micron.
#[test]
fn the_twins_inverse_moves_each_wire_by_what_is_asked() {
    let mut p = plant();
    p.hold([1.9, 2.0, 1.8], 8.0, None).expect("hold");
    let z0 = p.rises();
    let want = [0.002, -0.001, 0.0015];
    let v = twin_inverse(&p, p.volts(), want);
    p.hold(v, 8.0, None).expect("hold");
    let z1 = p.rises();
    for i in 0..3 {
        assert!(
            (z1[i] - z0[i] - want[i]).abs() < 1e-5,
            "wire {i}: {z0:?} → {z1:?}"
        );
    }
}

/// Both controllers reach random reachable goals from random initial
/// states within ±0.05°, without overload or slack; the learned one in at
/// most 3 decisions.
#[test]
fn both_controllers_reach_random_tilts_without_overload_or_slack() {
    let mut p = plant();
    let fast = sma_policy::pulse::Fast {
        tau_s: p.thermal(0).time_constant_s(),
        dwell_s: 0.0,
    };
    let mut c = PlatformLearned::new(new_table(&p), fast, 0.6 * 0.05f64.to_radians());
    learn(&mut p, &mut c, 20, 0.5, 1).expect("learn");
    let cs = cases(&p, 8, 4);
    let (s, outs) = evaluate(&mut p, &mut c, &cs, 0.05).expect("eval");
    assert_eq!(s.successes, 8, "{s:?}");
    assert!(s.max_actions <= 3, "{s:?}");
    assert!(
        outs.iter()
            .all(|o| o.error_deg <= 0.05 && !o.overload && !o.slack_at_goal)
    );
    let (s, _) = evaluate(&mut p, &mut PlatformPid::new(), &cs, 0.05).expect("eval");
    assert_eq!(s.successes, 8, "{s:?}");
    assert_eq!((s.overload_cases, s.slack_at_goal_cases), (0, 0));
    let mut rng = Rng::new(3);
    let (w, load, l) = (p.window(), *p.load(), p.length_m());
    assert!((0..50).all(|_| w.reachable(&load, l, random_goal(&p, &mut rng))));
}

/// An initial state is never above the stress limit: on a stiff spring a
/// draw with every wire hot would be (197 MPa at 3,000 N/m), and is drawn
/// again.
#[test]
fn a_random_initial_state_is_under_the_stress_limit() {
    let mut stiff = AssemblyPreset::Platform.config();
    stiff.platform.rate_n_per_m = 3000.0;
    let mut p = PlatformPlant::with_config(&stiff, 2.8).expect("stiff");
    let mut rng = Rng::new(7);
    for k in 0..100 {
        p.reach_random(&mut rng).expect("reach");
        let peak = p
            .state()
            .members
            .iter()
            .map(|m| m.stress_mpa)
            .fold(0.0, f64::max);
        assert!(peak <= 172.0, "draw {k}: {peak} MPa");
    }
}

use sma_model::assembly::{Assembly, AssemblyPreset};

use super::control::{Learned, PairPid, PairTable, learn};
use super::eval::{cases, evaluate};
use super::*;

fn pair() -> PairPlant<TanhHysteresis<{ sma_model::TANH_MEMORY }>> {
    PairPlant::preset(2.8, 0.5).expect("the preset")
}

/// A move toward A (a positive signed voltage) heats A only and moves the
/// joint toward A; a negative one heats B only and moves it back.
#[test]
fn a_move_toward_a_heats_a_only() {
    let mut p = pair();
    p.reach(Branch::Heating, 0.0).expect("reach");
    let fast = fast_for(&p, 0.3);
    for (u, up) in [(1.9, true), (-1.9, false)] {
        let before = p.state();
        let mv = p.fast_move(u, &fast);
        assert!(mv.drive_v * u > 0.0 && mv.hold_v == u, "{mv:?}");
        let o = p.apply_move(&mv, None).expect("move");
        let after = p.state();
        let gained = |i: usize| after.members[i].energy_j - before.members[i].energy_j;
        let (heated, off) = if up { (0, 1) } else { (1, 0) };
        assert!(
            gained(heated) > 0.1,
            "u {u}: the heated wire got {} J",
            gained(heated)
        );
        assert_eq!(gained(off), 0.0, "u {u}: the other wire got energy");
        let moved = o.strain - before.pose.position_m / p.length_m();
        assert!(
            if up { moved > 1e-3 } else { moved < -1e-3 },
            "u {u}: moved {moved}"
        );
    }
    assert_eq!(split(1.2), [1.2, 0.0]);
    assert_eq!(split(-0.7), [0.0, 0.7]);
    assert_eq!(split(0.0), [0.0, 0.0]);
}

/// `reach` lands where it is asked on both branches, from the side its
/// branch says, and refuses what the supply cannot reach by value.
#[test]
fn reach_lands_on_both_branches_and_refuses_beyond_the_stroke() {
    let mut p = pair();
    let (lo, hi) = p.reachable_range().expect("simulated");
    assert!(lo < -0.015 && hi > 0.015, "stroke {lo}–{hi}");
    for branch in [Branch::Heating, Branch::Cooling] {
        for x in [-0.01, 0.0, 0.012] {
            let o = p.reach(branch, x).expect("reachable");
            assert!((o.strain - x).abs() < 1e-6, "{branch:?} {x}: {}", o.strain);
        }
    }
    match p.reach(Branch::Heating, hi + 1e-3) {
        Err(SimError::Unreachable { strain, .. }) => assert_eq!(strain, hi + 1e-3),
        other => panic!("beyond the stroke: {other:?}"),
    }
}

/// No stress above the limit and no slack wire at a goal in a test run
/// of either controller; and the counting is not vacuous: the same pair
/// tied without its links overloads on the first hold toward A.
#[test]
fn stress_stays_under_the_limit_in_a_test_run_and_an_overload_is_counted() {
    let mut p = pair();
    let (lo, hi) = p.reachable_range().expect("simulated");
    let goals = (lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo));
    let table = PairTable::new(PairTable::grid(goals.0, goals.1, 0.0004), (lo, hi), 2.8);
    let mut ctrl = Learned::new(table, fast_for(&p, 0.0), 0.0003);
    learn(&mut p, &mut ctrl, 20, 0.5, 3).expect("learn");
    let cs = cases(6, goals, 0.0005, 11);
    for s in [
        evaluate(&mut p, &mut ctrl, &cs, 0.0005).expect("learned").0,
        evaluate(&mut p, &mut PairPid::new(), &cs, 0.0005)
            .expect("pid")
            .0,
    ] {
        assert_eq!(s.cases, 6);
        assert_eq!(s.overload_cases, 0, "{s:?}");
        assert_eq!(s.slack_at_goal_cases, 0, "{s:?}");
        assert!(
            s.peak_stress_mpa > 60.0 && s.peak_stress_mpa < 172.0,
            "{s:?}"
        );
        assert_eq!(s.up.cases + s.down.cases, 6);
    }
    let mut config = AssemblyPreset::Pair.config();
    config.pair.link_compliance_m_per_n = 0.0;
    let rigid: Assembly<_, 2> = AssemblyPreset::Pair.build_with(&config).expect("rigid");
    let mut r = PairPlant::new(rigid, 2.8, 0.5).expect("plant");
    assert!(r.faults().overload_holds == 0);
    r.apply(2.8).expect("hold");
    let f = r.faults();
    assert!(f.overload_holds >= 1 && f.peak_stress_mpa > 172.0, "{f:?}");
}

/// An assembly `--assembly` does not learn is refused by its name.
#[test]
fn an_unknown_assembly_is_refused_by_name() {
    assert_eq!(assembly_by_name("pair"), Ok(AssemblyPreset::Pair));
    let e = assembly_by_name("tripod").expect_err("unknown");
    assert!(e.contains("\"tripod\"") && e.contains("pair"), "{e}");
    assert_eq!(assembly_by_name("platform"), Ok(AssemblyPreset::Platform));
    let e = assembly_by_name("spring").expect_err("not learned");
    assert!(e.contains("\"spring\"") && e.contains("not learned"), "{e}");
}

/// The hindsight update moves the two bracketing nodes toward the hold,
/// and a lookup there then gives it.
#[test]
fn the_table_learns_where_a_hold_lands() {
    let mut t = PairTable::new(vec![0.0, 0.001, 0.002], (-0.01, 0.01), 2.8);
    let c = control::Cell {
        dir: 0,
        reversal: false,
        start: 3,
    };
    for _ in 0..40 {
        t.teach(c, 0.0015, 1.7, 0.5);
    }
    assert!(
        (t.hold(c, 0.0015) - 1.7).abs() < 1e-3,
        "{}",
        t.hold(c, 0.0015)
    );
    let other = control::Cell { start: 4, ..c };
    assert!((t.hold(other, 0.0015) - 1.7).abs() > 1.0);
    assert_eq!(t.bytes(), 4 * 8 * 3 * 4 + 3 * 4);
}

use super::*;

#[test]
fn nearest_picks_the_closest_node() {
    let g = [0.0, 1.0, 2.0, 4.0];
    assert_eq!(nearest(&g, -3.0), 0);
    assert_eq!(nearest(&g, 0.49), 0);
    assert_eq!(nearest(&g, 0.5), 0);
    assert_eq!(nearest(&g, 0.51), 1);
    assert_eq!(nearest(&g, 2.9), 2);
    assert_eq!(nearest(&g, 3.1), 3);
    assert_eq!(nearest(&g, 99.0), 3);
    assert_eq!(nearest(&g, f64::NAN), 0);
    let mut out = [0; 3];
    assert_eq!(k_nearest(&g, 1.9, &mut out), 3);
    assert_eq!(out, [2, 1, 0]);
    assert_eq!(k_nearest(&g, 3.9, &mut out), 3);
    assert_eq!(out, [3, 2, 1]);
}

#[test]
fn lookup_walks_the_table() {
    let strain = [0.0, 0.01, 0.02];
    let second = [20.0, 100.0];
    let goals = [0.005, 0.015];
    let volts = [0.0, 1.0, 2.0];
    // 3 strain × 2 second × 4 history × 2 goals = 48 entries;
    // action = goal cell + heating
    let table: Vec<u16> = (0..48).map(|i| ((i % 2) + (i / 2) % 2) as u16).collect();
    let p = PolicyRef::new(
        &strain[..],
        &second[..],
        true,
        &goals[..],
        &volts[..],
        &table[..],
    );
    let header = crate::layout::Header {
        tolerance: 0.0005,
        hold_s: 15.0,
        max_voltage_v: 2.0,
    };
    assert_eq!(crate::layout::check(&p, &header), Ok(()));
    assert_eq!(p.state_cells(), 24);
    let input = PolicyInput {
        strain: 0.011,
        second: 90.0,
        heating: true,
        major: false,
        goal: 0.014,
    };
    assert_eq!(p.action(&input), 2);
    assert_eq!(
        p.lookup(&PolicyInput {
            heating: false,
            goal: 0.0,
            ..input
        }),
        0.0
    );
}

#[test]
fn history_tracks_reversals_and_saturation() {
    let v_max = 2.8;
    let mut h = History::after_reach(true, 1.9);
    assert!(h.major && h.heating);
    h.after_hold(2.0, v_max); // continues heating: still on the major branch
    assert!(h.major && h.heating);
    h.after_hold(1.5, v_max); // reversal inside the loop
    assert!(!h.major && !h.heating);
    h.after_hold(v_max, v_max); // saturate
    assert!(h.major && h.heating);
    h.after_hold(1.0, v_max); // reversal from saturation: the major cooling branch
    assert!(h.major && !h.heating);
    assert_eq!(h.last_voltage_v(), 1.0);
}

#[test]
fn the_guard_saturates_on_a_revisit() {
    let mut g = CycleGuard::new();
    assert!(!g.revisit(3));
    assert!(!g.revisit(5));
    assert!(g.revisit(3));
    g.reset();
    assert!(!g.revisit(3));
    for c in 10..10 + CycleGuard::CAPACITY {
        g.revisit(c);
    }
    assert!(!g.revisit(3), "the oldest cells are forgotten");
}

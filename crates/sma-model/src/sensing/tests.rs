//! The sensing module's own tests.

use super::*;

#[test]
fn the_direction_is_the_last_change_of_the_voltage_held() {
    let mut d = Direction::default();
    assert!(!d.heating(), "at 0 V, not heating");
    d.command(0.0);
    assert!(!d.heating(), "the same voltage keeps it");
    d.command(2.0);
    assert!(d.heating());
    d.command(2.0);
    assert!(d.heating());
    d.command(1.5);
    assert!(!d.heating());
    // Half the tolerance on an estimate, whatever its guard; the
    // tolerance on a measured strain.
    assert_eq!(aim(0.001, 0.0002), 0.0005);
    assert_eq!(aim(0.001, 0.0009), 0.0005);
    assert_eq!(aim(0.001, 0.0), 0.001);
}

#[test]
fn names_round_trip() {
    for s in Sensor::ALL {
        assert_eq!(Sensor::from_name(s.name()), Some(s));
    }
    assert_eq!(Sensor::from_name("laser"), None);
}

#[test]
fn a_bench_board_reads_a_driven_wire_within_its_resolution() {
    let mut rng = Rng::new(1);
    let s = ElectricalSensing {
        noise_lsb: 0.0,
        ..ElectricalSensing::BENCH
    };
    let (v, i) = s.measure(2.0, 2.5, &mut rng);
    assert!((v - 2.0).abs() <= 3.3 / 4096.0, "{v}");
    assert!((i - 0.8).abs() <= 0.165 / 4096.0 / 0.1, "{i}");
    // At rest the probe flows: the resistance is still measured.
    let (v, i) = s.measure(0.0, 2.5, &mut rng);
    assert_eq!(i, 0.02);
    assert!((v / i - 2.5).abs() < 0.01, "{}", v / i);
}

#[test]
fn the_front_end_settles_after_a_change() {
    let mut rng = Rng::new(1);
    let s = ElectricalSensing {
        settle_s: 0.01,
        ..ElectricalSensing::IDEAL
    };
    let mut fe = FrontEnd::default();
    let (_, i0) = fe.read(&s, 0.0, 0.0, 2.0, &mut rng);
    assert_eq!(i0, 0.02);
    let (_, i1) = fe.read(&s, 0.0, 2.0, 2.0, &mut rng);
    assert!((i1 - 0.02).abs() < 1e-12, "no time has passed: {i1}");
    let (_, i2) = fe.read(&s, 0.01, 2.0, 2.0, &mut rng);
    let want = 1.0 + (0.02 - 1.0) * (-1.0f64).exp();
    assert!((i2 - want).abs() < 1e-12, "{i2} vs {want}");
    let (_, i3) = fe.read(&s, 0.2, 2.0, 2.0, &mut rng);
    assert!((i3 - 1.0).abs() < 1e-6);
}

#[test]
fn two_points_give_back_their_strains() {
    let e = StrainEstimator::two_point(
        EstimatorInput::Thermocouple,
        (2.7, 25.0, 0.0),
        (2.3, 90.0, 0.04),
        5e-4,
        20.0,
        0.05,
    )
    .unwrap();
    let at = |r: f64, t: f64| {
        e.estimate(&Reading {
            voltage_v: r,
            current_a: 1.0,
            temperature_c: t,
            heating: true,
            driven: true,
        })
        .unwrap()
    };
    assert!(at(2.7, 25.0).abs() < 1e-12, "{}", at(2.7, 25.0));
    assert!((at(2.3, 90.0) - 0.04).abs() < 1e-12, "{}", at(2.3, 90.0));
    // Equal resistances cannot tell strains apart.
    assert!(
        StrainEstimator::two_point(
            EstimatorInput::Power,
            (2.7, 25.0, 0.0),
            (2.701, 90.0, 0.04),
            0.0,
            20.0,
            0.05
        )
        .is_none()
    );
}

#[test]
fn a_wire_at_rest_without_a_probe_is_at_its_rest_strain() {
    let mut e = StrainEstimator::two_point(
        EstimatorInput::Power,
        (2.7, 25.0, 0.001),
        (2.3, 90.0, 0.04),
        0.0,
        20.0,
        0.05,
    )
    .unwrap();
    let rest = Reading {
        voltage_v: 0.0,
        current_a: 0.0,
        temperature_c: f64::NAN,
        heating: false,
        driven: false,
    };
    assert_eq!(e.estimate(&rest), Some(0.001));
    e.rest_strain = None;
    assert_eq!(e.estimate(&rest), None);
    assert_eq!(
        e.estimate(&Reading {
            driven: true,
            ..rest
        }),
        None
    );
}

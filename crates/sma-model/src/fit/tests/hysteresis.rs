use super::*;

/// A sweep with minor loops, from a wire with known constants.
fn record(p: &TanhParams, step: f64) -> Vec<(f64, f64)> {
    let temps = sweep(
        &[21.0, 100.0, 21.0, 62.0, 45.0, 100.0, 55.0, 70.0, 21.0],
        step,
    );
    let s = simulate_tanh(p, &temps, true);
    temps.into_iter().zip(s).collect()
}

fn shifted() -> TanhParams {
    let d = TanhParams::default();
    TanhParams {
        ct_l_c: d.ct_l_c + 4.0,
        ct_r_c: d.ct_r_c + 4.0,
        a_h_per_c: 0.13,
        h: 0.031,
        s_h_per_c: 2e-6,
        c_s: 0.0004,
    }
}

#[test]
fn recovers_the_constants_of_a_clean_record() {
    let truth = shifted();
    let data = record(&truth, 0.5);
    let fit = fit_tanh(&data, &directions_from_temperatures(&temps_of(&data))).expect("fits");
    let p = fit.params;
    assert!((p.ct_l_c - truth.ct_l_c).abs() < 0.2, "ct_l {}", p.ct_l_c);
    assert!((p.ct_r_c - truth.ct_r_c).abs() < 0.2, "ct_r {}", p.ct_r_c);
    assert!(
        (p.a_h_per_c / truth.a_h_per_c - 1.0).abs() < 0.02,
        "a_h {}",
        p.a_h_per_c
    );
    assert!((p.h / truth.h - 1.0).abs() < 0.02, "H {}", p.h);
    let range = 0.033;
    assert!(
        (p.s_h_per_c - truth.s_h_per_c).abs() * 80.0 < 0.02 * range,
        "s_h {}",
        p.s_h_per_c
    );
    assert!((p.c_s - truth.c_s).abs() < 0.02 * range, "c_s {}", p.c_s);
    assert!(
        fit.max_normalized_error < 1e-3,
        "{}",
        fit.max_normalized_error
    );
    assert_eq!(fit.residuals.over_tolerance, 0, "{:?}", fit.residuals);
    assert!(fit.residuals.max < 0.033e-3, "{:?}", fit.residuals);
}

#[test]
fn a_noisy_record_still_fits_within_a_percent() {
    let truth = shifted();
    let clean = record(&truth, 0.5);
    let data = noisy(&clean, 12345);
    // Directions from the sweep as commanded (the clean temperatures).
    let fit = fit_tanh(&data, &directions_from_temperatures(&temps_of(&clean))).expect("fits");
    // Against the truth, on the clean temperatures.
    let model = simulate_tanh(&fit.params, &temps_of(&clean), true);
    let worst = model
        .iter()
        .zip(&clean)
        .map(|(m, c)| (m - c.1).abs() / 0.033)
        .fold(0.0, f64::max);
    assert!(worst < 0.01, "normalized error {worst}");
    // Its residuals against the noisy data are the noise: 0.02 % of
    // strain, and 0.5 °C of temperature on branches up to 0.2 %/°C steep.
    assert!(
        fit.residuals.rms > 0.0002 && fit.residuals.rms < 0.0005,
        "{:?}",
        fit.residuals
    );
    assert!(
        fit.residuals.over_tolerance > 0,
        "noise beyond 2.5 σ is counted"
    );
}

fn preisach_truth() -> PreisachParams {
    PreisachParams {
        m_s_c: 64.0,
        m_f_c: 39.0,
        a_s_c: 49.0,
        a_f_c: 79.0,
        strain_min: 0.0005,
        strain_max: 0.0325,
    }
}

fn preisach_record(p: &PreisachParams, step: f64) -> Vec<(f64, f64)> {
    let temps = sweep(
        &[21.0, 100.0, 21.0, 66.0, 50.0, 100.0, 58.0, 72.0, 21.0],
        step,
    );
    let s = simulate_preisach(p, &temps, true).expect("valid");
    temps.into_iter().zip(s).collect()
}

#[test]
fn recovers_the_preisach_constants_of_a_clean_record() {
    let truth = preisach_truth();
    let data = preisach_record(&truth, 0.5);
    let fit = fit_preisach(&data, &directions_from_temperatures(&temps_of(&data))).expect("fits");
    let p = fit.params;
    for (name, got, want) in [
        ("M_s", p.m_s_c, truth.m_s_c),
        ("M_f", p.m_f_c, truth.m_f_c),
        ("A_s", p.a_s_c, truth.a_s_c),
        ("A_f", p.a_f_c, truth.a_f_c),
    ] {
        assert!((got - want).abs() < 0.2, "{name} {got} (truth {want})");
    }
    let range = truth.strain_max - truth.strain_min;
    assert!((p.strain_min - truth.strain_min).abs() < 0.02 * range);
    assert!((p.strain_max - truth.strain_max).abs() < 0.02 * range);
    assert!(
        fit.max_normalized_error < 1e-3,
        "{}",
        fit.max_normalized_error
    );
}

#[test]
fn a_noisy_preisach_record_still_fits_within_a_percent() {
    // Table 2's wire starts at 0 strain: the noisy record's lowest
    // strain is below 0, which the fit used to refuse
    // (`preisach.strain_min` must not be negative).
    for (truth, seed) in [(preisach_truth(), 777), (PreisachParams::TABLE_2, 778)] {
        let clean = preisach_record(&truth, 0.5);
        let data = noisy(&clean, seed);
        assert!(data.iter().any(|p| p.1 < 0.0) || truth.strain_min > 0.0);
        let fit =
            fit_preisach(&data, &directions_from_temperatures(&temps_of(&clean))).expect("fits");
        fit.params.validate().expect("a physical wire");
        let model = simulate_preisach(&fit.params, &temps_of(&clean), true).expect("valid");
        let worst = model
            .iter()
            .zip(&clean)
            .map(|(m, c)| (m - c.1).abs() / 0.032)
            .fold(0.0, f64::max);
        assert!(worst < 0.01, "normalized error {worst}");
        // A record that never finishes a cooling transformation is refused.
        let half: Vec<(f64, f64)> = clean.iter().copied().take_while(|p| p.0 < 99.0).collect();
        assert!(matches!(
            fit_preisach(&half, &directions_from_temperatures(&temps_of(&half))),
            Err(FitError::NotIdentifiable { .. })
        ));
    }
}

#[test]
fn refuses_data_without_a_transformation() {
    let truth = TanhParams::default();
    let temps: Vec<f64> = (0..100).map(|k| 21.0 + 0.2 * k as f64).collect();
    let data: Vec<(f64, f64)> = temps
        .iter()
        .copied()
        .zip(simulate_tanh(&truth, &temps, true))
        .collect();
    match fit_tanh(&data, &directions_from_temperatures(&temps)) {
        Err(FitError::NotIdentifiable { .. }) => {}
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        fit_tanh(&data, &[Direction::Heating]),
        Err(FitError::LengthMismatch { .. })
    ));
}

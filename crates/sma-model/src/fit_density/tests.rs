use super::*;
use crate::RigPreset;
use crate::fit::{fit_tanh, simulate_tanh};

/// A FORC-like history of holds: saturate cold, heat to a level of
/// `up`, cool in 4 °C steps; then saturate hot, cool to a level of
/// `down`, heat in steps. Each hold has `samples` samples one time
/// constant apart (as `sma sim --hold 15 --sample 1` on a wire with
/// τ ≈ 1 s). Returns the temperatures and, for each, the target of its
/// hold (standing in for the voltage held).
fn forc_holds(
    cold: f64,
    hot: f64,
    up: &[f64],
    down: &[f64],
    samples: usize,
) -> (Vec<f64>, Vec<f64>) {
    let mut path = vec![cold];
    let mut holds = vec![cold];
    let mut go = |path: &mut Vec<f64>, to: f64| {
        let from = *path.last().expect("started");
        for s in 1..=samples {
            let f = 1.0 - (-(s as f64)).exp();
            path.push(from + (to - from) * f);
            holds.push(to);
        }
    };
    for &l in up {
        go(&mut path, l);
        let mut t = l;
        while t > cold {
            t = (t - 4.0).max(cold);
            go(&mut path, t);
        }
    }
    go(&mut path, hot);
    for &l in down.iter().rev() {
        go(&mut path, l);
        let mut t = l;
        while t < hot {
            t = (t + 4.0).min(hot);
            go(&mut path, t);
        }
    }
    (path, holds)
}

fn forc_temperatures(cold: f64, hot: f64, up: &[f64], down: &[f64], samples: usize) -> Vec<f64> {
    forc_holds(cold, hot, up, down, samples).0
}

fn gauss(state: &mut u64) -> f64 {
    let mut u = || {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let (a, b) = (u(), u());
    (-2.0 * a.ln()).sqrt() * (core::f64::consts::TAU * b).cos()
}

fn record(h: &mut dyn Hysteresis, temps: &[f64]) -> Vec<(f64, f64)> {
    start(h, temps);
    temps.iter().map(|&t| (t, h.update(t))).collect()
}

fn rms(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
}

#[test]
fn nnls_solves_a_small_problem_with_an_active_bound() {
    // min ‖A y − b‖², y ≥ 0, whose unconstrained optimum has y1 < 0.
    let a = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
    let b = DVector::from_vec(vec![1.0, -1.0, 0.5]);
    let y = nnls_gram(&a.tr_mul(&a), &a.tr_mul(&b)).expect("solves");
    assert!(y[1] == 0.0, "{y}");
    assert!((y[0] - 0.75).abs() < 1e-12, "{y}");
}

#[test]
fn recovers_a_known_coarse_density() {
    // Truth: a density on the fit's own grid (plane given), two lumps.
    let mut truth = DensityParams {
        lo_c: 28.0,
        hi_c: 92.0,
        ..DensityParams::UNSET
    };
    for k in 0..DENSITY_VALUES {
        let (i, j) = DensityParams::cell(k);
        let (a, b) = (truth.centre_c(i), truth.centre_c(j));
        let lump = |ca: f64, cb: f64, s: f64| {
            (-((a - ca).powi(2) + (b - cb).powi(2)) / (2.0 * s * s)).exp()
        };
        truth.cells[k] = lump(64.0, 44.0, 6.0) + 0.5 * lump(76.0, 60.0, 4.0);
    }
    let total: f64 = truth.cells.iter().sum();
    truth.cells.iter_mut().for_each(|c| *c /= total);
    let preisach = PreisachParams {
        strain_min: 0.001,
        strain_max: 0.034,
        ..PreisachParams::TABLE_2
    };
    let levels: Vec<f64> = (0..14).map(|i| 34.0 + 4.0 * i as f64).collect();
    let temps = forc_temperatures(21.0, 100.0, &levels, &levels, 3);
    let strains = simulate_density(&preisach, &truth, &temps).expect("valid");
    let data: Vec<(f64, f64)> = temps.iter().copied().zip(strains).collect();
    let fit = fit_density(
        &data,
        None,
        &DensityFitOptions {
            plane_c: Some((truth.lo_c, truth.hi_c)),
            ..Default::default()
        },
    )
    .expect("fits");
    let l1: f64 = fit
        .density
        .cells
        .iter()
        .zip(&truth.cells)
        .map(|(a, b)| (a - b).abs())
        .sum();
    assert!(l1 < 0.01, "L1 error of the masses {l1}");
    assert!((fit.strain_min - 0.001).abs() < 2e-5, "{}", fit.strain_min);
    assert!((fit.strain_max - 0.034).abs() < 2e-5, "{}", fit.strain_max);
    assert!(fit.rms_error < 2e-5, "RMS {}", fit.rms_error);
    // And it predicts a history it was not fitted on.
    let other: [f64; 10] = [21.0, 71.0, 49.0, 83.0, 57.0, 66.0, 38.0, 100.0, 60.0, 21.0];
    let mut sweep = vec![other[0]];
    for w in other.windows(2) {
        let k = ((w[1] - w[0]).abs() / 0.5).ceil() as usize;
        sweep.extend((1..=k).map(|s| w[0] + (w[1] - w[0]) * s as f64 / k as f64));
    }
    let want = simulate_density(&preisach, &truth, &sweep).expect("valid");
    let p = PreisachParams {
        strain_min: fit.strain_min,
        strain_max: fit.strain_max,
        ..preisach
    };
    let got = simulate_density(&p, &fit.density, &sweep).expect("valid");
    assert!(
        rms(&got, &want) < 1e-4,
        "prediction RMS {}",
        rms(&got, &want)
    );
}

#[test]
fn fits_the_flexinol_wire_far_better_than_tanh() {
    // Heating levels over α (47–79 °C), cooling levels over β (30–56 °C).
    let up: Vec<f64> = (0..9).map(|i| 47.0 + 4.0 * i as f64).collect();
    let down: Vec<f64> = (0..7).map(|i| 30.0 + 4.0 * i as f64).collect();
    let (temps, holds) = forc_holds(21.0, 100.0, &up, &down, 15);
    let mut wire = RigPreset::Flexinol.hysteresis(21.0).expect("preset");
    let clean = record(&mut *wire, &temps);
    let mut state = 2024;
    let noisy: Vec<(f64, f64)> = clean
        .iter()
        .map(|&(t, s)| (t + 0.5 * gauss(&mut state), s + 5e-5 * gauss(&mut state)))
        .collect();
    // The noisy record with its holds (a rig's record has voltages) and
    // without (cut by the dead band).
    let cases = [
        ("clean", &clean, None, 1e-4, 0.1),
        ("noisy, holds", &noisy, Some(&holds[..]), 3e-4, 0.5),
        ("noisy, dead band", &noisy, None, 3e-4, 0.5),
    ];
    for (name, data, volts, bound, ratio) in cases {
        let fit = fit_density(data, volts, &DensityFitOptions::default()).expect("fits");
        // The tanh fit on the same (filtered) temperatures.
        let filtered: Vec<(f64, f64)> = fit
            .temperatures_c
            .iter()
            .copied()
            .zip(data.iter().map(|p| p.1))
            .collect();
        let temps: Vec<f64> = filtered.iter().map(|p| p.0).collect();
        let dirs = crate::fit::directions_from_temperatures(&temps);
        let tanh = fit_tanh(&filtered, &dirs).expect("tanh fits");
        let model = simulate_tanh(&tanh.params, &fit.temperatures_c, true);
        let strains: Vec<f64> = data.iter().map(|p| p.1).collect();
        let tanh_rms = rms(&model, &strains);
        let off = model
            .iter()
            .zip(&strains)
            .filter(|(m, s)| (*m - *s).abs() > OFF_STRAIN)
            .count();
        eprintln!(
            "{name}: density RMS {:.4} % max {:.4} % off {} of {}; tanh RMS {:.4} % off {}; plane {:.1}–{:.1} °C",
            fit.rms_error * 100.0,
            fit.max_error * 100.0,
            fit.points_off,
            fit.points,
            tanh_rms * 100.0,
            off,
            fit.density.lo_c,
            fit.density.hi_c,
        );
        assert!(
            fit.rms_error < bound,
            "{name}: density RMS {}",
            fit.rms_error
        );
        assert!(
            fit.points_off * 4 < off,
            "{name}: {} points off",
            fit.points_off
        );
        assert!(
            fit.rms_error < ratio * tanh_rms,
            "{name}: density RMS {} vs tanh {tanh_rms}",
            fit.rms_error
        );
    }
}

#[test]
fn noise_makes_no_reversals_and_a_record_without_cooling_is_refused() {
    let levels = [60.0, 70.0];
    let temps = forc_temperatures(21.0, 100.0, &levels, &levels, 8);
    let mut state = 7;
    let noisy: Vec<f64> = temps.iter().map(|t| t + 0.5 * gauss(&mut state)).collect();
    let sigma = temperature_noise_c(&noisy);
    assert!((sigma - 0.5).abs() < 0.2, "noise estimate {sigma}");
    let filtered = monotone_temperatures(&noisy, None, None);
    let reversals = |t: &[f64]| {
        let d: Vec<f64> = t
            .windows(2)
            .map(|w| w[1] - w[0])
            .filter(|d| *d != 0.0)
            .collect();
        d.windows(2)
            .filter(|w| w[0].signum() != w[1].signum())
            .count()
    };
    assert_eq!(reversals(&filtered), reversals(&temps));
    assert!(rms(&filtered, &temps) < 0.45, "{}", rms(&filtered, &temps));
    // Heating only: refused.
    let up: Vec<f64> = (0..200).map(|i| 21.0 + 0.4 * i as f64).collect();
    let mut wire = RigPreset::Flexinol.hysteresis(21.0).expect("preset");
    let data = record(&mut *wire, &up);
    assert!(matches!(
        fit_density(&data, None, &DensityFitOptions::default()),
        Err(FitError::NotIdentifiable { .. })
    ));
}

use super::*;

/// The voltages of the README's rig record (`sma sim --port`).
const VOLTS: [f64; 19] = [
    0.0, 1.6, 1.8, 1.9, 2.0, 2.1, 2.2, 2.8, 2.0, 1.8, 1.7, 1.6, 1.5, 1.3, 0.0, 1.95, 1.75, 2.05,
    0.0,
];

/// A record of `volts` held `hold_s` each on the wire of `cfg` with
/// hysteresis `h` (non-idealities and all), sampled every `sample_s`
/// from a martensitic wire at ambient; with the virtual rig's sensor
/// noise (σ 0.5 °C and 0.005 % strain) if `seed` is given.
fn held(
    cfg: &ModelConfig,
    h: Box<dyn Hysteresis + Send>,
    volts: &[f64],
    hold_s: f64,
    sample_s: f64,
    seed: Option<u64>,
) -> Vec<RigSample> {
    let mut wire = Wire::with_physics(cfg.wire, cfg.physics, h).expect("valid");
    let s = wire.reset_martensite(cfg.wire.ambient_c);
    let mut out = vec![RigSample {
        time_s: s.time_s,
        voltage_v: 0.0,
        temperature_c: s.temperature_c,
        strain: s.strain,
    }];
    for &v in volts {
        for s in wire.hold_sampled(v, hold_s, sample_s).expect("valid") {
            out.push(RigSample {
                time_s: s.time_s,
                voltage_v: v,
                temperature_c: s.temperature_c,
                strain: s.strain,
            });
        }
    }
    if let Some(seed) = seed {
        let mut g = Gauss(seed);
        for s in &mut out {
            s.temperature_c += 0.5 * g.next();
            s.strain += 0.00005 * g.next();
        }
    }
    out
}

fn preset_record(p: RigPreset, sample_s: f64, seed: Option<u64>) -> (ModelConfig, Vec<RigSample>) {
    let cfg = p.config();
    let h = p.hysteresis(cfg.wire.ambient_c).expect("plane");
    (cfg, held(&cfg, h, &VOLTS, 15.0, sample_s, seed))
}

fn strain_range(cfg: &ModelConfig) -> (f64, f64) {
    (cfg.preisach.strain_min, cfg.preisach.strain_max)
}

#[test]
fn the_steady_state_finds_the_resistance_ratio_of_both_presets() {
    for (preset, ratio) in [(RigPreset::Flexinol, 0.85), (RigPreset::Dynalloy, 1.17)] {
        for seed in [None, Some(5), Some(6)] {
            let (cfg, rec) = preset_record(preset, 1.0, seed);
            let fit = fit_thermal(&rec, strain_range(&cfg), &cfg.wire, None).expect("fits");
            let s = &fit.steady;
            let k0 = cfg.wire.resistance_ohm * cfg.wire.thermal().conductance_w_per_k;
            let what = format!("{} {seed:?}: {s:?}", preset.name());
            let r = s.austenite_resistance_ratio.expect("determined");
            assert!((r - ratio).abs() < 0.05, "ratio {r}, {what}");
            assert!((s.k0_v2_per_c / k0 - 1.0).abs() < 0.03, "K0, {what}");
            // Three holds at 0 V (the first sample belongs to the first).
            assert!(s.coolant.measured && s.coolant.points.len() == 3, "{what}");
            eprintln!(
                "{what:.60}: ratio {r:.4} ± {:.4}, K0 {:.5} (truth {k0:.5}), tc {:?}",
                s.ratio_standard_error, s.k0_v2_per_c, s.resistance_tc_per_c
            );
            assert_eq!(fit.physics.austenite_resistance_ratio, r);
        }
    }
}

#[test]
fn the_time_constant_comes_from_holds_without_a_phase_change() {
    for preset in [RigPreset::Flexinol, RigPreset::Dynalloy] {
        let cfg = preset.config();
        let tau = cfg.wire.thermal().time_constant_s();
        for (sample_s, seed) in [(0.1, None), (0.1, Some(7)), (1.0, None), (1.0, Some(8))] {
            let (cfg, rec) = preset_record(preset, sample_s, seed);
            let fit = fit_thermal(&rec, strain_range(&cfg), &cfg.wire, None).expect("fits");
            let what = format!("{} every {sample_s} s, noise {seed:?}", preset.name());
            match &fit.transient {
                Ok(t) => {
                    eprintln!(
                        "{what}: τ {:.4} ± {:.4} s (truth {tau:.4}) from {} holds, R {:.3} Ω, h {:.1}",
                        t.time_constant_s,
                        t.standard_error_s,
                        t.holds,
                        fit.wire.resistance_ohm,
                        fit.wire.convection_w_per_m2_k
                    );
                    assert!(
                        (t.time_constant_s / tau - 1.0).abs() < 0.1,
                        "τ {} (truth {tau}), {what}",
                        t.time_constant_s
                    );
                    // hA and R from it.
                    let g = cfg.wire.thermal().conductance_w_per_k;
                    let got = fit.wire.thermal().conductance_w_per_k;
                    assert!((got / g - 1.0).abs() < 0.1, "hA {got}, {what}");
                    assert!(
                        (fit.wire.resistance_ohm / cfg.wire.resistance_ohm - 1.0).abs() < 0.12,
                        "R {}, {what}",
                        fit.wire.resistance_ohm
                    );
                }
                // Only a noisy record sampled every second may fail to
                // determine it, and then by name.
                Err(e) => {
                    assert!(sample_s == 1.0 && seed.is_some(), "{e}, {what}");
                    assert!(
                        matches!(e, FitError::NotIdentifiable { parameter, .. } if *parameter == "the time constant"),
                        "{e}"
                    );
                }
            }
        }
    }
    // The same transients read through the transformation, as the old
    // fit did, come out too slow: latent heat lengthens them.
    let (cfg, rec) = preset_record(RigPreset::Flexinol, 0.1, None);
    let mut holds = summarize(&rec, strain_range(&cfg), None).0;
    for h in &mut holds {
        h.phase_change = 0.0;
    }
    let all = time_constant(&rec, &holds).expect("fits");
    assert!(
        all.time_constant_s > 1.1 * cfg.wire.thermal().time_constant_s(),
        "{all:?}"
    );
}

#[test]
fn a_record_without_transients_cannot_give_the_time_constant() {
    let (cfg, rec) = preset_record(RigPreset::Flexinol, 1.0, None);
    // Only the settled ends of the holds.
    let settled: Vec<RigSample> = rec
        .iter()
        .enumerate()
        .filter(|(i, _)| i % 15 == 0 || i % 15 >= 10)
        .map(|(_, s)| *s)
        .collect();
    let fit = fit_thermal(&settled, strain_range(&cfg), &cfg.wire, None).expect("steady state");
    match &fit.transient {
        Err(FitError::NotIdentifiable { parameter, .. }) => {
            assert_eq!(*parameter, "the time constant")
        }
        other => panic!("{other:?}"),
    }
    // The wire keeps its configured convection, and R = K0 / hA with it.
    assert_eq!(
        fit.wire.convection_w_per_m2_k,
        cfg.wire.convection_w_per_m2_k
    );
    assert!((fit.wire.resistance_ohm / cfg.wire.resistance_ohm - 1.0).abs() < 0.03);
}

/// A record as a device takes it: each sample a hold of `sample_s`
/// that starts after the link's latency (0.3–2 s, during which the
/// previous voltage stays on) and is stamped at its end.
fn device_record(p: RigPreset, sample_s: f64, seed: u64) -> (ModelConfig, Vec<RigSample>) {
    let cfg = p.config();
    let h = p.hysteresis(cfg.wire.ambient_c).expect("plane");
    let mut wire = Wire::with_physics(cfg.wire, cfg.physics, h).expect("valid");
    let s = wire.reset_martensite(cfg.wire.ambient_c);
    let mut g = Gauss(seed);
    let mut lcg = seed;
    let mut latency = || {
        lcg = lcg
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        0.3 + 1.7 * ((lcg >> 11) as f64 / (1u64 << 53) as f64)
    };
    let mut out = vec![RigSample {
        time_s: s.time_s,
        voltage_v: 0.0,
        temperature_c: s.temperature_c + 0.5 * g.next(),
        strain: s.strain + 0.00005 * g.next(),
    }];
    let mut on = 0.0;
    for &v in &VOLTS {
        for _ in 0..15 {
            wire.hold(on, latency()).expect("valid");
            let s = wire.hold(v, sample_s).expect("valid");
            on = v;
            out.push(RigSample {
                time_s: s.time_s,
                voltage_v: v,
                temperature_c: s.temperature_c + 0.5 * g.next(),
                strain: s.strain + 0.00005 * g.next(),
            });
        }
    }
    (cfg, out)
}

#[test]
fn a_device_record_gives_the_time_constant_with_its_sample_period() {
    let (cfg, rec) = device_record(RigPreset::Flexinol, 1.0, 11);
    let tau = cfg.wire.thermal().time_constant_s();
    // Knowing each voltage went on 1 s before the hold's first sample,
    // the whole transient is read.
    let fit = fit_thermal(&rec, strain_range(&cfg), &cfg.wire, Some(1.0)).expect("fits");
    let t = fit.transient.as_ref().expect("τ");
    assert!(
        (t.time_constant_s / tau - 1.0).abs() < 0.1,
        "{t:?}, truth {tau}"
    );
    let r = fit.steady.austenite_resistance_ratio.expect("ratio");
    assert!((r - 0.85).abs() < 0.05, "{r}");
    // Without it, from each hold's first sample on, what is left of a
    // 0.9 s transient 1–3 s later is within the noise: refused by name.
    let fit = fit_thermal(&rec, strain_range(&cfg), &cfg.wire, None).expect("fits");
    match &fit.transient {
        Err(FitError::NotIdentifiable { parameter, .. }) => {
            assert_eq!(*parameter, "the time constant")
        }
        Ok(t) => assert!((t.time_constant_s / tau - 1.0).abs() < 0.1, "{t:?}"),
        Err(e) => panic!("{e}"),
    }
    // Read as if the voltage changed at the previous sample (as the fit
    // did before), the latency counts as heating time: far too slow.
    let mut holds = summarize(&rec, strain_range(&cfg), None).0;
    for h in holds.iter_mut().filter(|h| h.hold.start > 0) {
        h.anchor = h.hold.start - 1;
        h.switch_s = rec[h.anchor].time_s;
    }
    let naive = time_constant(&rec, &holds).expect("fits");
    assert!(naive.time_constant_s > 1.3 * tau, "{naive:?}");
}

#[test]
fn the_latent_heat_comes_from_the_holds_that_transform() {
    let (cfg, rec) = preset_record(RigPreset::Flexinol, 0.1, None);
    let points: Vec<(f64, f64)> = rec.iter().map(|s| (s.temperature_c, s.strain)).collect();
    let voltages: Vec<f64> = rec.iter().map(|s| s.voltage_v).collect();
    let dirs = directions_from_voltages(&voltages);
    let preisach = fit_preisach(&points, &dirs).expect("fits");
    let range = (preisach.params.strain_min, preisach.params.strain_max);
    let thermal = fit_thermal(&rec, range, &cfg.wire, None).expect("fits");
    let mut h = Preisach::<64>::new(preisach.params, rec[0].temperature_c).expect("valid");
    start_state(&mut h, rec[0].temperature_c, dirs[0] == Direction::Heating);
    let fit = fit_latent_heat(&rec, &thermal, &h).expect("searched");
    let truth = cfg.physics.latent_heat_j_per_kg;
    let l = fit
        .latent_heat_j_per_kg
        .unwrap_or_else(|| panic!("{fit:?}"));
    eprintln!(
        "latent heat {l:.0} J/kg (truth {truth}); transient RMS {:.3} → {:.3} °C over {} holds",
        fit.transient_rms_without_c, fit.transient_rms_best_c, fit.holds
    );
    assert!(
        (l / truth - 1.0).abs() < 0.3,
        "latent heat {l} (truth {truth})"
    );
    assert!(fit.transient_rms_best_c < fit.transient_rms_without_c);
    // A wire without latent heat gets none.
    let mut cold = cfg;
    cold.physics.latent_heat_j_per_kg = 0.0;
    let rec = held(
        &cold,
        RigPreset::Flexinol
            .hysteresis(cfg.wire.ambient_c)
            .expect("plane"),
        &VOLTS,
        15.0,
        0.1,
        None,
    );
    let thermal = fit_thermal(&rec, range, &cold.wire, None).expect("fits");
    let fit = fit_latent_heat(&rec, &thermal, &h).expect("searched");
    assert!(
        fit.latent_heat_j_per_kg.is_none_or(|l| l < 0.15 * truth),
        "{fit:?}"
    );
}

#[test]
fn heating_and_cooling_survive_half_a_degree_of_noise() {
    let (_, clean) = preset_record(RigPreset::Flexinol, 1.0, None);
    let (_, rec) = preset_record(RigPreset::Flexinol, 1.0, Some(9));
    let voltages: Vec<f64> = rec.iter().map(|s| s.voltage_v).collect();
    let temps: Vec<f64> = rec.iter().map(|s| s.temperature_c).collect();
    let clean_temps: Vec<f64> = clean.iter().map(|s| s.temperature_c).collect();
    // The truth: each hold moves the way its voltage step says.
    let mut truth = vec![Direction::Heating; rec.len()];
    let mut prev = 0.0;
    let mut at = 1;
    for &v in &VOLTS {
        let d = if v < prev {
            Direction::Cooling
        } else {
            Direction::Heating
        };
        truth[at..at + 15].fill(d);
        at += 15;
        prev = v;
    }
    // The first step is heating, and so the first hold (0 V) counts as one.
    assert_eq!(directions_from_voltages(&voltages), truth);
    // Consecutive noisy readings would get many settled samples wrong,
    // which is what made a noisy record unfit before.
    let wrong = directions_from_temperatures(&temps)
        .iter()
        .zip(&truth)
        .filter(|(a, b)| a != b)
        .count();
    assert!(wrong > rec.len() / 5, "{wrong} of {}", rec.len());
    // The hysteresis fits find both transformations in the noisy record.
    let points: Vec<(f64, f64)> = rec.iter().map(|s| (s.temperature_c, s.strain)).collect();
    let dirs = directions_from_voltages(&voltages);
    let t = fit_tanh(&points, &dirs).expect("tanh fits");
    assert!(t.rms_normalized_error < 0.05, "{t:?}");
    let p = fit_preisach(&points, &dirs).expect("Preisach fits");
    assert!(p.rms_normalized_error < 0.05, "{p:?}");
    assert!(p.params.strain_min >= 0.0);
    let _ = clean_temps;
}

#[test]
fn an_out_of_range_fit_is_refused_by_key() {
    // A record whose wire would be 2.5 times as resistive in austenite:
    // outside the physical range 0.5–2 of the ratio.
    let mut cfg = RigPreset::Flexinol.config();
    cfg.physics.austenite_resistance_ratio = 2.5;
    cfg.physics.latent_heat_j_per_kg = 0.0;
    let h = RigPreset::Flexinol
        .hysteresis(cfg.wire.ambient_c)
        .expect("plane");
    let volts = [0.0, 1.6, 2.2, 2.8, 3.6, 4.4, 1.2, 0.0];
    let rec = held(&cfg, h, &volts, 15.0, 1.0, None);
    match fit_thermal(&rec, strain_range(&cfg), &cfg.wire, None) {
        Err(FitError::OutOfRange(e)) => {
            assert_eq!(e.key, "physics.austenite_resistance_ratio");
            assert!((e.value - 2.5).abs() < 0.1, "{e}");
            let msg = FitError::OutOfRange(e).to_string();
            assert!(
                msg.contains("physics.austenite_resistance_ratio") && msg.contains("0.5 to 2"),
                "{msg}"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn recovers_the_thermal_constants_of_an_ideal_wire() {
    let mut wp = WireParams::default();
    wp.convection_w_per_m2_k *= 0.9;
    wp.resistance_ohm *= 1.05;
    let th = wp.thermal();
    let cfg = ModelConfig {
        wire: wp,
        ..ModelConfig::default()
    };
    let h = Box::new(TanhHysteresis::<16>::new(TanhParams::default(), 21.0));
    let data = held(&cfg, h, &[2.8, 0.0, 1.5, 2.2, 0.5], 10.0, 0.1, None);
    let fit = fit_thermal(&data, (0.0, 0.033), &wp, None).expect("fits");
    let gain = 1.0 / (th.resistance_ohm * th.conductance_w_per_k);
    let tau = fit.transient.as_ref().expect("τ").time_constant_s;
    assert!((tau / th.time_constant_s() - 1.0).abs() < 0.02, "τ {tau}");
    assert!(
        (fit.gain_c_per_v2 / gain - 1.0).abs() < 0.02,
        "gain {}",
        fit.gain_c_per_v2
    );
    assert!((fit.ambient_c - 21.0).abs() < 0.2);
    assert!((fit.wire.resistance_ohm / wp.resistance_ohm - 1.0).abs() < 0.02);
    assert!(fit.residuals.rms_c < 0.05, "{:?}", fit.residuals);
    if let Some(r) = fit.steady.austenite_resistance_ratio {
        assert!((r - 1.0).abs() < 0.01, "{r}");
    }
    // Settled-only data cannot give a time constant.
    // (with the rig's noise: noise-free, the last 0.01 °C of the
    // exponential tail would still give it).
    let mut g = Gauss(3);
    let settled: Vec<_> = data
        .iter()
        .enumerate()
        .filter(|(i, _)| *i == 0 || i % 100 >= 70)
        .map(|(_, s)| RigSample {
            temperature_c: s.temperature_c + 0.5 * g.next(),
            ..*s
        })
        .collect();
    assert!(matches!(
        fit_thermal(&settled, (0.0, 0.033), &wp, None).map(|f| f.transient),
        Ok(Err(FitError::NotIdentifiable { .. }))
    ));
}

//! Thermal model, wire, Preisach tables and the default rig figures.

use proptest::prelude::*;
use sma_model::{
    Hysteresis, ModelConfig, Preisach, PreisachParams, PreisachPlane, TanhHysteresis, TanhParams,
    ThermalModel, Wire, WireParams,
};

fn thermal() -> ThermalModel {
    WireParams::default().thermal()
}

/// Classic RK4 on Eq. 1 with `n` steps.
fn rk4(m: &ThermalModel, t0: f64, v: f64, duration: f64, n: usize) -> f64 {
    let h = duration / n as f64;
    let mut t = t0;
    for _ in 0..n {
        let k1 = m.rate_c_per_s(t, v);
        let k2 = m.rate_c_per_s(t + 0.5 * h * k1, v);
        let k3 = m.rate_c_per_s(t + 0.5 * h * k2, v);
        let k4 = m.rate_c_per_s(t + h * k3, v);
        t += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    }
    t
}

proptest! {
    #[test]
    fn exact_step_agrees_with_fine_integration(t0 in 0.0..150.0f64, v in 0.0..3.5f64, d in 0.0..30.0f64) {
        let m = thermal();
        let exact = m.step_c(t0, v, d);
        let numeric = rk4(&m, t0, v, d, 20_000);
        prop_assert!((exact - numeric).abs() < 1e-8, "exact {exact} vs RK4 {numeric}");
    }

    #[test]
    fn steady_state_inverse_round_trips(v in 0.0..5.0f64) {
        let m = thermal();
        let t = m.steady_state_c(v);
        let back = m.voltage_for_steady_state(t).expect("at or above ambient");
        prop_assert!((back - v).abs() < 1e-9);
        // and it is a fixed point of the ODE
        prop_assert!(m.rate_c_per_s(t, v).abs() < 1e-9);
    }

    #[test]
    fn a_hold_moves_monotonically_to_steady_state(t0 in 0.0..150.0f64, v in 0.0..3.0f64, d in 0.1..20.0f64) {
        let p = WireParams::default();
        let mut w = Wire::new(p, TanhHysteresis::<16>::new(TanhParams::default(), t0)).expect("valid");
        let tss = w.thermal().steady_state_c(v);
        let mut last = t0;
        let samples: Vec<_> = w.hold_sampled(v, d, d / 37.0).expect("valid").collect();
        prop_assert_eq!(samples.len(), 37);
        for s in &samples {
            let t = s.temperature_c;
            if tss >= t0 {
                prop_assert!(t >= last - 1e-12 && t <= tss + 1e-9);
            } else {
                prop_assert!(t <= last + 1e-12 && t >= tss - 1e-9);
            }
            last = t;
        }
    }

    #[test]
    fn sampled_and_single_holds_end_in_the_same_state(
        holds in prop::collection::vec((0.0..2.8f64, 0.0..20.0f64), 1..12), sample in 0.05..3.0f64
    ) {
        let p = WireParams::default();
        let mut one = Wire::new(p, TanhHysteresis::<16>::new(TanhParams::default(), 21.0)).expect("valid");
        let mut many = one.clone();
        for &(v, d) in &holds {
            let a = one.hold(v, d).expect("valid");
            let b = many.hold_sampled(v, d, sample).expect("valid").last().unwrap_or(many.state());
            prop_assert!((a.temperature_c - b.temperature_c).abs() < 1e-9);
            prop_assert!((a.strain - b.strain).abs() < 1e-12, "{} vs {}", a.strain, b.strain);
            prop_assert!((a.time_s - b.time_s).abs() < 1e-9);
        }
    }
}

#[test]
fn preisach_constants_are_table_3() {
    let te = PreisachParams::TABLE_2.thermoelastic();
    let close = |name: &str, a: f64, b: f64, tol: f64| {
        assert!((a - b).abs() <= tol, "{name} {a}, not {b} ± {tol}");
    };
    close("T_0H", te.t0_h_c, 60.0, 1e-12);
    close("T_0C", te.t0_c_c, 47.5, 1e-12);
    // Table 3 prints four decimals.
    for (name, value, table) in [
        ("k_BH", te.k_bh_per_c, -0.1867),
        ("k_TH", te.k_th_per_c, -0.1433),
        ("k_BC", te.k_bc_per_c, -0.1440),
        ("k_TC", te.k_tc_per_c, -0.1800),
    ] {
        close(name, value, table, 5e-5);
    }
}

#[test]
fn preisach_major_loop_follows_eq_13_and_table_2() {
    let p = PreisachParams::TABLE_2;
    let plane = PreisachPlane::new(&p).expect("valid");
    assert!(plane.marginal_error() < PreisachPlane::TOLERANCE);
    // Exact at the grid nodes, linear between them.
    for &t in plane.nodes_c() {
        assert!(
            (plane.heating_fraction(t) - p.heating_fraction(t)).abs() < 1e-9,
            "node {t}"
        );
        assert!(
            (plane.cooling_fraction(t) - p.cooling_fraction(t)).abs() < 1e-9,
            "node {t}"
        );
    }
    for k in 0..=400 {
        let t = 30.0 + 50.0 * k as f64 / 400.0;
        let h = plane.heating_fraction(t);
        let c = plane.cooling_fraction(t);
        assert!(
            (h - p.heating_fraction(t)).abs() < 2e-4,
            "heating at {t}: {h} vs {}",
            p.heating_fraction(t)
        );
        assert!(
            (c - p.cooling_fraction(t)).abs() < 2e-4,
            "cooling at {t}: {c} vs {}",
            p.cooling_fraction(t)
        );
        assert!(h <= c + 1e-12);
    }
    // Eq. 13 at the loop's midpoints: half transformed at T_0H and T_0C
    // (before the rescaling to the start/finish temperatures, which moves the
    // midpoint by less than 2 °C).
    let mut m = Preisach::<64>::new(p, 21.0).expect("valid");
    assert_eq!(m.update(p.a_s_c), p.strain_min);
    assert!((m.update(p.a_f_c) - p.strain_max).abs() < 1e-12);
    m.reset_austenite(100.0);
    assert!((m.update(p.m_s_c) - p.strain_max).abs() < 1e-12);
    assert!((m.update(p.m_f_c) - p.strain_min).abs() < 1e-12);
    let mid = |f: &dyn Fn(f64) -> f64| {
        let (mut lo, mut hi) = (30.0, 80.0);
        for _ in 0..60 {
            let t = 0.5 * (lo + hi);
            if f(t) < 0.5 { lo = t } else { hi = t }
        }
        lo
    };
    let te = p.thermoelastic();
    assert!((mid(&|t| p.heating_fraction(t)) - te.t0_h_c).abs() < 2.0);
    assert!((mid(&|t| p.cooling_fraction(t)) - te.t0_c_c).abs() < 2.0);
}

#[test]
fn preisach_has_smooth_minor_loops() {
    // A first-order reversal from the middle of heating: the cooling branch
    // starts flat (no hysteron switches down above M_s... here 60 °C) and then
    // falls, staying inside the major loop.
    let p = PreisachParams::TABLE_2;
    let mut m = Preisach::<64>::new(p, 21.0).expect("valid");
    let top = m.update(62.0);
    let a = m.update(58.0);
    let b = m.update(50.0);
    let c = m.update(40.0);
    assert!(top >= a && a > b && b > c, "{top} {a} {b} {c}");
    assert!(b < m.major_cooling_strain(50.0) && b > m.major_heating_strain(50.0));
}

/// Max normalized error of tanh against Preisach over one temperature path.
fn disagreement(path: &[f64]) -> f64 {
    let cfg = ModelConfig::default();
    let mut t = TanhHysteresis::<16>::new(cfg.tanh, 21.0);
    let mut p = Preisach::<64>::new(cfg.preisach, 21.0).expect("valid");
    let range = cfg.preisach.strain_max - cfg.preisach.strain_min;
    let mut worst = 0.0f64;
    let mut at = 21.0;
    for &target in path {
        let n = ((target - at).abs() / 0.25).ceil().max(1.0) as usize;
        for k in 1..=n {
            let temp = at + (target - at) * k as f64 / n as f64;
            worst = worst.max((t.update(temp) - p.update(temp)).abs() / range);
        }
        at = target;
    }
    worst
}

#[test]
fn preisach_agrees_with_tanh() {
    let major = disagreement(&[100.0, 21.0]);
    assert!(major < 0.06, "major loop disagreement {major}");
    for path in [
        [21.0, 62.0, 45.0, 100.0, 21.0],
        [21.0, 100.0, 50.0, 65.0, 21.0],
        [21.0, 70.0, 40.0, 60.0, 21.0],
    ] {
        let e = disagreement(&path);
        assert!(e < 0.15, "minor loops {path:?}: {e}");
    }
}

#[test]
fn default_tanh_constants_are_a_least_squares_fit() {
    // The defaults minimise the squared error against the Preisach major loop:
    // nudging any fitted constant makes the fit worse.
    let cfg = ModelConfig::default();
    let mut pm = Preisach::<64>::new(cfg.preisach, 21.0).expect("valid");
    let mut data = Vec::new();
    for k in 0..=400 {
        let t = 21.0 + 79.0 * k as f64 / 400.0;
        data.push((t, pm.update(t), true));
    }
    for k in 0..=400 {
        let t = 100.0 - 79.0 * k as f64 / 400.0;
        data.push((t, pm.update(t), false));
    }
    let sse = |p: &TanhParams| -> f64 {
        data.iter()
            .map(|&(t, s, up)| {
                let m = if up {
                    p.major_heating_strain(t)
                } else {
                    p.major_cooling_strain(t)
                };
                (m - s).powi(2)
            })
            .sum()
    };
    let base = sse(&cfg.tanh);
    for (name, nudge) in [
        ("ct_l", (0.05, 0.0, 0.0)),
        ("ct_l", (-0.05, 0.0, 0.0)),
        ("ct_r", (0.0, 0.05, 0.0)),
        ("ct_r", (0.0, -0.05, 0.0)),
        ("a_h", (0.0, 0.0, 0.001)),
        ("a_h", (0.0, 0.0, -0.001)),
    ] {
        let mut p = cfg.tanh;
        p.ct_l_c += nudge.0;
        p.ct_r_c += nudge.1;
        p.a_h_per_c += nudge.2;
        assert!(
            sse(&p) > base,
            "nudging {name} improves the fit: {} < {base}",
            sse(&p)
        );
    }
}

#[test]
fn default_rig_figures() {
    let cfg = ModelConfig::default();
    cfg.validate().expect("defaults are valid");
    let th = cfg.wire.thermal();
    let hot = th.steady_state_c(cfg.supply.max_voltage_v);
    assert!((95.0..105.0).contains(&hot), "T_ss(2.8 V) = {hot}");
    assert!(hot > cfg.preisach.a_f_c + 20.0);
    // Settled well within the 15 s action period.
    assert!(
        5.0 * th.time_constant_s() < 15.0,
        "tau = {}",
        th.time_constant_s()
    );
    let mut w = Wire::new(
        cfg.wire,
        TanhHysteresis::<16>::new(cfg.tanh, cfg.wire.ambient_c),
    )
    .expect("valid");
    let s = w.hold(cfg.supply.max_voltage_v, 15.0).expect("valid");
    assert!((s.temperature_c - hot).abs() < 0.01);
    assert!(
        s.strain > 0.99 * 0.033 && s.strain <= 0.033,
        "full actuation strain {}",
        s.strain
    );
    let s = w.hold(0.0, 15.0).expect("valid");
    assert!(s.strain < 0.0005, "relaxed strain {}", s.strain);
    assert!((s.length_m - 0.130 * (1.0 - s.strain)).abs() < 1e-15);
}

#[test]
fn bad_values_name_their_key() {
    let mut cfg = ModelConfig::default();
    cfg.wire.length_m = -0.1;
    assert_eq!(cfg.validate().unwrap_err().key, "wire.length_m");
    let mut cfg = ModelConfig::default();
    cfg.preisach.a_f_c = 40.0;
    assert_eq!(cfg.validate().unwrap_err().key, "preisach.a_f_c");
    let mut cfg = ModelConfig::default();
    cfg.tanh.a_h_per_c = f64::NAN;
    let e = cfg.validate().unwrap_err();
    assert_eq!(e.key, "tanh.a_h_per_c");
    assert!(e.to_string().contains("finite"), "{e}");
    let mut w = Wire::new(
        WireParams::default(),
        TanhHysteresis::<16>::new(TanhParams::default(), 21.0),
    )
    .expect("ok");
    assert_eq!(w.hold(1.0, -1.0).unwrap_err().key, "duration_s");
    assert_eq!(w.hold(f64::NAN, 1.0).unwrap_err().key, "voltage_v");
    let before = w.state();
    assert!(w.hold_sampled(1.0, 1.0, 0.0).is_err());
    assert_eq!(w.state(), before, "a refused hold changes nothing");
}

#[test]
fn non_finite_temperatures_are_ignored() {
    let mut m = TanhHysteresis::<16>::new(TanhParams::default(), 21.0);
    let s = m.update(60.0);
    assert_eq!(m.update(f64::NAN), s);
    assert_eq!(m.update(f64::INFINITY), s);
    assert_eq!(m.temperature_c(), 60.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// `Wire::settle` (the end of a settled hold in one step, as the
    /// policy's twin replays a move) ends where a long integrated hold
    /// ends, with a phase- and temperature-dependent resistance and latent
    /// heat too.
    #[test]
    fn settle_ends_where_a_long_hold_ends(
        v0 in 0.0..2.8f64, v in 0.0..2.8f64,
        ratio in 0.8..1.2f64, tc in 0.0..5e-4f64, latent in 0.0..25_000.0f64,
    ) {
        let mut config = ModelConfig::default();
        config.physics.austenite_resistance_ratio = ratio;
        config.physics.resistance_tc_per_c = tc;
        config.physics.latent_heat_j_per_kg = latent;
        let h = TanhHysteresis::<16>::new(config.tanh, config.wire.ambient_c);
        let mut wire = Wire::with_physics(config.wire, config.physics, h).expect("valid");
        wire.reset_martensite(config.wire.ambient_c);
        wire.hold(v0, 60.0).expect("hold");
        let mut settled = wire.clone();
        let a = settled.settle(v).expect("settle");
        let b = wire.hold(v, 120.0).expect("hold");
        prop_assert!((a.temperature_c - b.temperature_c).abs() < 1e-2, "{} vs {} °C", a.temperature_c, b.temperature_c);
        prop_assert!((a.strain - b.strain).abs() < 2e-5, "{} vs {}", a.strain, b.strain);
    }
}

/// A tanh hysteresis that records every temperature it is moved to (its
/// clones share the record), to count the work a replay does.
#[derive(Clone)]
struct Recorded {
    inner: TanhHysteresis<16>,
    moves: std::rc::Rc<std::cell::RefCell<Vec<f64>>>,
}

impl Hysteresis for Recorded {
    fn reset_martensite(&mut self, temperature_c: f64) {
        self.inner.reset_martensite(temperature_c);
    }
    fn reset_austenite(&mut self, temperature_c: f64) {
        self.inner.reset_austenite(temperature_c);
    }
    fn update(&mut self, temperature_c: f64) -> f64 {
        self.moves.borrow_mut().push(temperature_c);
        self.inner.update(temperature_c)
    }
    fn strain(&self) -> f64 {
        self.inner.strain()
    }
    fn phase_fraction(&self) -> f64 {
        self.inner.phase_fraction()
    }
    fn temperature_c(&self) -> f64 {
        self.inner.temperature_c()
    }
    fn major_heating_strain(&self, temperature_c: f64) -> f64 {
        self.inner.major_heating_strain(temperature_c)
    }
    fn major_cooling_strain(&self, temperature_c: f64) -> f64 {
        self.inner.major_cooling_strain(temperature_c)
    }
    fn direction(&self) -> sma_model::Direction {
        self.inner.direction()
    }
    fn forgotten_reversals(&self) -> u64 {
        self.inner.forgotten_reversals()
    }
}

/// `Wire::settle` with a phase-dependent resistance moves the model once
/// to each temperature its secant search tries, and the last try is where
/// the wire stays: no move is made twice (each is an exponential in
/// software `f64` on the device), and the state is the one an update from
/// the start to the answer gives, to the bit.
#[test]
fn settle_moves_the_model_once_to_each_try() {
    let mut config = ModelConfig::default();
    config.physics.austenite_resistance_ratio = 0.85;
    config.physics.resistance_tc_per_c = 3e-4;
    let moves = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
    let h = Recorded {
        inner: TanhHysteresis::<16>::new(config.tanh, config.wire.ambient_c),
        moves: moves.clone(),
    };
    let mut wire = Wire::with_physics(config.wire, config.physics, h).expect("valid");
    for v in [1.4, 2.1, 1.7, 0.9, 2.6] {
        let start = wire.clone();
        moves.borrow_mut().clear();
        let end = wire.settle(v).expect("settle");
        let tried = moves.borrow().clone();
        assert!(tried.len() >= 2, "{v} V: {tried:?}");
        for (i, t) in tried.iter().enumerate() {
            assert!(
                !tried[..i].contains(t),
                "{v} V: the move to {t} °C was made twice: {tried:?}"
            );
        }
        let mut again = start.hysteresis().inner.clone();
        again.update(*tried.last().expect("tried"));
        assert_eq!(&again, &wire.hysteresis().inner, "{v} V");
        assert_eq!(end.temperature_c, *tried.last().expect("tried"), "{v} V");
    }
}

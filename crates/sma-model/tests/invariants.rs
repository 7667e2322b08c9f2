//! Property tests of the hysteresis invariants, over random temperature
//! histories, for the tanh model (with a roomy and with a tiny memory, so
//! that the full-memory behaviour is exercised too) and the Preisach model.

use proptest::prelude::*;
use sma_model::{Direction, Hysteresis, Preisach, PreisachParams, TanhHysteresis, TanhParams};

/// Temperatures a rig can reach, and a little beyond.
fn temperature() -> impl Strategy<Value = f64> {
    0.0..130.0f64
}

fn history() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(temperature(), 0..60)
}

/// Tolerance for rounding, in strain.
const EPS: f64 = 1e-12;

fn tanh16() -> TanhHysteresis<16> {
    TanhHysteresis::new(TanhParams::default(), 21.0)
}
fn tanh3() -> TanhHysteresis<3> {
    TanhHysteresis::new(TanhParams::default(), 21.0)
}
fn preisach() -> Preisach<64> {
    Preisach::new(PreisachParams::TABLE_2, 21.0).expect("Table 2 is valid")
}
fn preisach3() -> Preisach<3> {
    Preisach::new(PreisachParams::TABLE_2, 21.0).expect("Table 2 is valid")
}

/// Initial state and history of one case.
#[derive(Debug, Clone)]
struct Start {
    austenite: bool,
    t0: f64,
    history: Vec<f64>,
}

impl Start {
    fn apply(&self, model: &mut impl Hysteresis) {
        if self.austenite {
            model.reset_austenite(self.t0);
        } else {
            model.reset_martensite(self.t0);
        }
        for &t in &self.history {
            model.update(t);
        }
    }
}

fn start_case() -> impl Strategy<Value = Start> {
    (any::<bool>(), temperature(), history()).prop_map(|(austenite, t0, history)| Start {
        austenite,
        t0,
        history,
    })
}

fn check_bounds(model: &mut impl Hysteresis, c: &Start) -> Result<(), TestCaseError> {
    Start {
        history: vec![],
        ..c.clone()
    }
    .apply(model);
    for &t in &c.history {
        let s = model.update(t);
        let lo = model.major_heating_strain(t);
        let hi = model.major_cooling_strain(t);
        prop_assert!(
            s >= lo - EPS && s <= hi + EPS,
            "strain {s} outside [{lo}, {hi}] at {t} °C"
        );
    }
    Ok(())
}

fn check_continuity(model: &mut impl Hysteresis, c: &Start, up: bool) -> Result<(), TestCaseError> {
    c.apply(model);
    let t = model.temperature_c();
    let s = model.strain();
    // A move of 1 µK, in either direction (so also right after a reversal),
    // changes strain by far less than the resolution of any sensor.
    let d = if up { 1e-6 } else { -1e-6 };
    let s2 = model.update(t + d);
    prop_assert!(
        (s2 - s).abs() < 1e-7,
        "jump {} for a step of {d} °C at {t} °C",
        s2 - s
    );
    let s3 = model.update(t);
    prop_assert!((s3 - s).abs() < 1e-7, "jump {} returning to {t} °C", s3 - s);
    Ok(())
}

fn check_monotone(
    model: &mut impl Hysteresis,
    c: &Start,
    mut ramp: Vec<f64>,
    up: bool,
) -> Result<(), TestCaseError> {
    c.apply(model);
    let from = model.temperature_c();
    ramp.iter_mut()
        .for_each(|t| *t = if up { from + *t } else { from - *t });
    ramp.sort_by(|a, b| if up { a.total_cmp(b) } else { b.total_cmp(a) });
    let mut last = model.strain();
    for &t in &ramp {
        let s = model.update(t);
        if up {
            prop_assert!(
                s >= last - 1e-15,
                "heating to {t} °C lowered strain {last} -> {s}"
            );
        } else {
            prop_assert!(
                s <= last + 1e-15,
                "cooling to {t} °C raised strain {last} -> {s}"
            );
        }
        last = s;
    }
    Ok(())
}

/// Return-point memory: after a reversal at (T0, ε0), any excursion that stays
/// between T0 and the reversal's far end and then comes back to T0 returns to ε0.
fn check_return_point<H: Hysteresis>(
    model: &mut H,
    start_of_branch: impl Fn(&H) -> (f64, Direction),
    c: &Start,
    depth: f64,
    inner: &[f64],
) -> Result<(), TestCaseError> {
    c.apply(model);
    let t_rev = model.temperature_c();
    let s_rev = model.strain();
    // Reverse (go the other way from how we arrived), by `depth` (a fraction
    // of the way back to the start of the current branch, so that the
    // excursion stays inside it).
    let (t_a, dir) = start_of_branch(model);
    let span = if t_a.is_finite() {
        (t_rev - t_a).abs() * depth
    } else {
        60.0 * depth
    };
    let far = if dir == Direction::Heating {
        t_rev - span
    } else {
        t_rev + span
    };
    model.update(far);
    for &u in inner {
        // inner excursion confined between far and t_rev
        let t = far + (t_rev - far) * u;
        model.update(t);
    }
    let back = model.update(t_rev);
    prop_assert!(
        (back - s_rev).abs() < 1e-12,
        "returned to {back}, not {s_rev}, at {t_rev} °C"
    );
    Ok(())
}

/// Wiping out: after arriving heating at T0 on a branch that started at T_a,
/// an excursion that stays above T_a followed by a move to T_f ≥ every
/// temperature visited ends in the same state as moving to T_f directly.
fn check_wiping_out<H: Hysteresis + Clone>(
    model: &mut H,
    start_of_branch: impl Fn(&H) -> (f64, Direction),
    c: &Start,
    step: f64,
    inner: &[f64],
    beyond: f64,
) -> Result<(), TestCaseError> {
    c.apply(model);
    let t_now = model.temperature_c() + step; // arrive heating
    model.update(t_now);
    let (t_a, dir) = start_of_branch(model);
    prop_assert_eq!(dir, Direction::Heating);
    let floor = if t_a.is_finite() { t_a } else { -20.0 };
    let mut with = model.clone();
    let mut top = t_now;
    for &u in inner {
        let t = floor + 1e-6 + (t_now + 20.0 - floor) * u;
        top = top.max(t);
        with.update(t);
    }
    let t_f = top + beyond;
    let a = with.update(t_f);
    let b = model.update(t_f);
    prop_assert!(
        (a - b).abs() < 1e-12,
        "excursion left a trace: {a} vs {b} at {t_f} °C"
    );
    Ok(())
}

fn tanh_branch<const C: usize>(m: &TanhHysteresis<C>) -> (f64, Direction) {
    (m.memory().start().temperature_c, m.memory().direction())
}
fn preisach_branch<const C: usize>(m: &Preisach<C>) -> (f64, Direction) {
    (m.memory().start().temperature_c, m.memory().direction())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn strain_stays_in_the_major_loop(c in start_case()) {
        check_bounds(&mut tanh16(), &c)?;
        check_bounds(&mut tanh3(), &c)?;
        check_bounds(&mut preisach(), &c)?;
        check_bounds(&mut preisach3(), &c)?;
    }

    #[test]
    fn strain_is_continuous(c in start_case(), up in any::<bool>()) {
        check_continuity(&mut tanh16(), &c, up)?;
        check_continuity(&mut tanh3(), &c, up)?;
        check_continuity(&mut preisach(), &c, up)?;
        check_continuity(&mut preisach3(), &c, up)?;
    }

    #[test]
    fn branches_are_monotone(c in start_case(),
                             ramp in prop::collection::vec(0.0..80.0f64, 1..40), up in any::<bool>()) {
        check_monotone(&mut tanh16(), &c, ramp.clone(), up)?;
        check_monotone(&mut tanh3(), &c, ramp.clone(), up)?;
        check_monotone(&mut preisach(), &c, ramp, up)?;
    }

    #[test]
    fn return_point_memory(c in start_case(),
                           depth in 0.01..1.0f64, inner in prop::collection::vec(0.0..1.0f64, 0..12)) {
        check_return_point(&mut tanh16(), tanh_branch, &c, depth, &inner)?;
        check_return_point(&mut preisach(), preisach_branch, &c, depth, &inner)?;
    }

    #[test]
    fn wiping_out(c in start_case(), step in 0.1..10.0f64,
                  inner in prop::collection::vec(0.0..1.0f64, 0..12), beyond in 0.0..20.0f64) {
        check_wiping_out(&mut tanh16(), tanh_branch, &c, step, &inner, beyond)?;
        check_wiping_out(&mut preisach(), preisach_branch, &c, step, &inner, beyond)?;
    }

    #[test]
    fn preisach_staircase_sum_matches_the_incremental_state(c in start_case()) {
        let mut m = preisach();
        Start { history: vec![], ..c.clone() }.apply(&mut m);
        for &t in &c.history {
            m.update(t);
            prop_assert!((m.staircase_fraction() - m.phase_fraction()).abs() < 1e-9,
                "staircase {} vs state {}", m.staircase_fraction(), m.phase_fraction());
        }
    }

    #[test]
    fn the_full_memory_keeps_inner_loops(h in prop::collection::vec(temperature(), 8..40)) {
        // A memory of 3 points overflows on such histories, yet the innermost
        // loop still closes exactly.
        let mut m = tanh3();
        for &t in &h { m.update(t); }
        let t_rev = m.temperature_c() + 1.0; // arrive heating
        m.update(t_rev);
        let s_rev = m.strain();
        let (t_a, _) = tanh_branch(&m);
        let d = if t_a.is_finite() { (t_rev - t_a) / 2.0 } else { 5.0 };
        m.update(t_rev - d);
        m.update(t_rev - 0.4 * d);
        let back = m.update(t_rev);
        // Reaching t_rev from t_rev - 0.4 d closes the inner loop and continues
        // on the branch from t_rev - d, which returns to s_rev.
        prop_assert!((back - s_rev).abs() < 1e-12, "{back} vs {s_rev}");
    }
}

#[test]
fn a_full_memory_counts_what_it_forgot() {
    let mut m = tanh3();
    for t in [80.0, 30.0, 70.0, 40.0, 60.0, 50.0] {
        m.update(t);
    }
    assert!(
        m.forgotten_reversals() >= 2,
        "forgot {}",
        m.forgotten_reversals()
    );
    assert_eq!(m.memory().len(), 3);
    let mut roomy = tanh16();
    for t in [80.0, 30.0, 70.0, 40.0, 60.0, 50.0] {
        roomy.update(t);
    }
    assert_eq!(roomy.forgotten_reversals(), 0);
    // Inner state is identical: only outer, forgotten loops differ.
    assert!((m.strain() - roomy.strain()).abs() < 1e-15);
}

#[test]
fn major_loop_is_eq_11_and_12() {
    let p = TanhParams::default();
    // Eq. 11 (cooling, about CT_L) and 12 (heating, about CT_R).
    let eq = |t: f64, centre_c: f64| {
        p.h / 2.0 * ((t - centre_c) * p.a_h_per_c).tanh()
            + p.s_h_per_c * (t - p.mid_c())
            + p.h / 2.0
            + p.c_s
    };
    let mut m = tanh16();
    for k in 0..=200 {
        let t = 21.0 + 79.0 * k as f64 / 200.0;
        let s = m.update(t);
        let eq12 = eq(t, p.ct_r_c);
        assert!(
            (s - eq12).abs() < 1e-15,
            "heating at {t}: {s} vs Eq. 12 {eq12}"
        );
    }
    m.reset_austenite(100.0);
    for k in 0..=200 {
        let t = 100.0 - 79.0 * k as f64 / 200.0;
        let s = m.update(t);
        let eq11 = eq(t, p.ct_l_c);
        assert!(
            (s - eq11).abs() < 1e-15,
            "cooling at {t}: {s} vs Eq. 11 {eq11}"
        );
    }
}

#[test]
fn minor_loop_lies_strictly_inside() {
    // Heat to the middle of the transformation, cool part way: the cooling
    // branch leaves the heating branch and stays between the major branches.
    let mut m = tanh16();
    let s60 = m.update(60.0);
    let s50 = m.update(50.0);
    assert!(s50 < s60, "cooling must lower strain");
    assert!(s50 > m.major_heating_strain(50.0));
    assert!(s50 < m.major_cooling_strain(50.0));
}

/// The first of `steps` equal steps of a move from `model`'s temperature
/// to `end_c` (the last one included) that passes `strain` by more than
/// `slack` in the move's direction (towards `strain`), with its strain.
fn passed_on_the_way<const C: usize>(
    model: &TanhHysteresis<C>,
    strain: f64,
    end_c: f64,
    steps: u32,
    slack: f64,
) -> Option<(f64, f64)> {
    let (t0, here) = (model.temperature_c(), model.strain());
    (1..=steps).find_map(|k| {
        let t = t0 + (end_c - t0) * f64::from(k) / f64::from(steps);
        let s = model.clone().update(t);
        let passed = if strain > here {
            s >= strain + slack
        } else {
            s <= strain - slack
        };
        passed.then_some((t, s))
    })
}

/// The inverse of a move (`TanhHysteresis::temperature_for_move`): where it
/// answers, the move to its temperature ends on the strain asked; where it
/// does not, no move in that direction reaches the strain.
fn check_inverse<const C: usize>(
    model: &mut TanhHysteresis<C>,
    c: &Start,
    strain: f64,
) -> Result<(), TestCaseError> {
    c.apply(model);
    let here = model.strain();
    match model.temperature_for_move(strain) {
        Some((t, moved)) => {
            let mut m = model.clone();
            let s = m.update(t);
            prop_assert!((s - strain).abs() <= 1e-9, "{s} for {strain} at {t}");
            prop_assert!((moved.strain() - strain).abs() <= 1e-9);
            // The branch's slope there is the move's: a little further on.
            let dt = if strain >= here { 1e-4 } else { -1e-4 };
            let mut further = moved.clone();
            let ds = (further.update(t + dt) - moved.strain()) / dt;
            prop_assert!(
                (moved.slope_per_c() - ds).abs() <= 1e-6 + 1e-3 * ds.abs(),
                "slope {} against {ds}",
                moved.slope_per_c()
            );
            prop_assert!((strain >= here) == (t >= model.temperature_c()) || strain == here);
            // And it is the first temperature of the move that reaches the
            // strain: no point on the way there passes it (a reversible
            // slope against the move turns a saturated branch back, and
            // crosses the strain a second time hundreds of degrees on).
            // Within 10⁻⁵ (0.001 % of strain, a fifth of the sensors'
            // noise): a move that only grazes the strain on its way (a
            // reversible slope against a branch's last transformation
            // makes wiggles of 10⁻⁶ near its ends) may be answered at its
            // next crossing.
            if let Some((tk, sk)) = passed_on_the_way(model, strain, t, 400, 1e-5) {
                let t0 = model.temperature_c();
                prop_assert!(
                    false,
                    "{strain} answered at {t} °C from {t0} °C, but a move to {tk} °C reaches {sk} on the way"
                );
            }
        }
        None => {
            // No move that way reaches the strain: not the furthest, and
            // none on the way (a reversible slope can turn the strain back
            // before saturation, so every 0.25 °C of the way is tried).
            let far = if strain > here { 400.0 } else { -300.0 };
            if let Some((t, s)) = passed_on_the_way(model, strain, far, 2800, 1e-9) {
                prop_assert!(
                    false,
                    "{strain} refused, but a move to {t} °C reaches {s} from {here}"
                );
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// `TanhHysteresis::sweep` is that many updates, to rounding.
    #[test]
    fn a_sweep_is_its_updates(c in start_case(), step in -12.0..12.0f64, steps in 1u32..12) {
        let mut swept = tanh16();
        c.apply(&mut swept);
        let mut stepped = swept.clone();
        let t0 = swept.temperature_c();
        let mut seen = 0;
        swept.sweep(step, steps, |k, m| {
            let s = stepped.update(t0 + step * f64::from(k));
            assert!((m.strain() - s).abs() < 1e-12, "step {k}: {} vs {s}", m.strain());
            assert!((m.phase_fraction() - stepped.phase_fraction()).abs() < 1e-12);
            seen += 1;
        });
        prop_assert_eq!(seen, steps);
    }

    #[test]
    fn the_inverse_of_a_move_is_that_move(c in start_case(), strain in -0.002..0.036f64) {
        check_inverse(&mut tanh16(), &c, strain)?;
        check_inverse(&mut tanh3(), &c, strain)?;
        // A fitted wire's constants: a reversible slope and an offset.
        let fitted = TanhParams {
            h: 0.034,
            ct_l_c: 47.4,
            ct_r_c: 64.5,
            a_h_per_c: 0.151,
            s_h_per_c: -1.7e-5,
            c_s: -4.4e-4,
        };
        check_inverse(&mut TanhHysteresis::<16>::new(fitted, 21.0), &c, strain)?;
    }
}

/// A fitted wire (a reversible slope against the transformation, an
/// offset: `sma adapt --rig dynalloy`'s fit) from its cold martensite: a
/// measured strain a few 10⁻⁵ above the model's cold strain is reached on
/// the way up the heating branch, near 49 °C — not where the reversible
/// slope brings the saturated branch back down, 2,700 °C on (which placed
/// the policy's twin fully hot for every goal that began on a cold wire).
#[test]
fn a_heating_move_from_the_cold_wire_stops_at_the_first_crossing() {
    let fitted = TanhParams {
        h: 0.033526,
        ct_l_c: 40.053,
        ct_r_c: 66.513,
        a_h_per_c: 0.129086,
        s_h_per_c: -1.2254e-5,
        c_s: -4.3751e-4,
    };
    let mut m = TanhHysteresis::<16>::new(fitted, 21.84);
    m.reset_martensite(21.84);
    for strain in [0.0, 1e-5, 5e-5, 3e-4] {
        let (t, moved) = m
            .temperature_for_move(strain)
            .expect("the heating branch reaches it");
        assert!(t > 45.0 && t < 53.0, "{strain} reached at {t} °C");
        assert!((moved.strain() - strain).abs() <= 1e-9);
    }
}

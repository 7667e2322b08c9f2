//! The evaluation's tests: cases, their settling, energy and failures.

use super::track::Track;
use super::*;
use crate::baselines::Pid;
use crate::plant::Plant;
use crate::plant::{Move, SensorNoise, SimError, SimulatedPlant};
use crate::space::GOAL_RANGE;
use sma_model::{ModelConfig, TanhHysteresis};

/// A simulated wire whose `n`-th action fails (as a device reply that
/// could not be recovered).
struct FailsOnce {
    inner: SimulatedPlant<TanhHysteresis<16>>,
    calls: u32,
    fail_at: u32,
    /// Measures a current of `V / (2 R)` (a wire twice as resistive as
    /// the plant says), as a device with a shunt would report it.
    metered: bool,
    /// Device seconds that pass, the wire idle, between a reach and the
    /// next action (the host's time to send it on a time-scaled
    /// device); a streamed sample is passed in the middle of them.
    idle_s: f64,
    /// Device time added to the wire's so far, s.
    offset_s: f64,
    reached: bool,
}

impl FailsOnce {
    fn shift(&self, mut o: Observation) -> Observation {
        o.time_s += self.offset_s;
        o
    }
}

impl Plant for FailsOnce {
    type Error = SimError;
    fn observe(&mut self) -> Result<Observation, SimError> {
        let o = self.inner.observe()?;
        Ok(self.shift(o))
    }
    fn apply(&mut self, v: f64) -> Result<Observation, SimError> {
        self.calls += 1;
        if self.calls == self.fail_at {
            return Err(SimError::Voltage(f64::NAN));
        }
        let mut obs = self.inner.apply(v)?;
        if self.metered {
            obs.current_a = Some(obs.voltage_v / (2.0 * self.inner.resistance_ohm()));
        }
        Ok(obs)
    }
    fn apply_move(
        &mut self,
        mv: &crate::plant::Move,
        samples: Option<&mut dyn FnMut(&Observation)>,
    ) -> Result<Observation, SimError> {
        self.calls += 1;
        if self.calls == self.fail_at {
            return Err(SimError::Voltage(f64::NAN));
        }
        let metered = self.metered;
        let r = self.inner.resistance_ohm();
        let mut samples = samples;
        if std::mem::take(&mut self.reached) && self.idle_s > 0.0 {
            let o = self.inner.observe()?;
            let idle = self.shift(o);
            self.offset_s += self.idle_s;
            if let Some(f) = samples.as_mut() {
                f(&Observation {
                    time_s: idle.time_s + 0.5 * self.idle_s,
                    ..idle
                });
            }
        }
        let offset_s = self.offset_s;
        let meter = |mut o: Observation| {
            if metered {
                o.current_a = Some(o.voltage_v / (2.0 * r));
            }
            o.time_s += offset_s;
            o
        };
        let mut obs = match samples {
            None => self.inner.apply_move(mv, None)?,
            Some(f) => self
                .inner
                .apply_move(mv, Some(&mut |o: &Observation| f(&meter(*o))))?,
        };
        obs = meter(obs);
        Ok(obs)
    }
    fn reach(&mut self, b: Branch, s: f64) -> Result<Observation, SimError> {
        self.reached = true;
        let o = self.inner.reach(b, s)?;
        Ok(self.shift(o))
    }
    fn hold_s(&self) -> f64 {
        self.inner.hold_s()
    }
    fn max_voltage_v(&self) -> f64 {
        self.inner.max_voltage_v()
    }
    fn strain_range(&self) -> (f64, f64) {
        self.inner.strain_range()
    }
    fn resistance_ohm(&self) -> f64 {
        self.inner.resistance_ohm()
    }
    fn actions(&self) -> u64 {
        self.inner.actions()
    }
    fn reset_actions(&self) -> u64 {
        self.inner.reset_actions()
    }
}

fn plant() -> FailsOnce {
    let cfg = ModelConfig::default();
    let h = TanhHysteresis::new(cfg.tanh, cfg.wire.ambient_c);
    FailsOnce {
        inner: SimulatedPlant::new(&cfg, h, 15.0, SensorNoise::default(), 1).expect("plant"),
        calls: 0,
        fail_at: 1,
        metered: false,
        idle_s: 0.0,
        offset_s: 0.0,
        reached: false,
    }
}

/// A case starts when its first action does: device time that passes
/// before it, the wire idle (the host's round trip on a time-scaled
/// device), is neither settling time nor energy, and a sample streamed
/// in it is not the case's. Checked to fail without `Track::begin_at`
/// (every settling time 500 s longer).
#[test]
fn a_case_starts_when_its_first_action_does() {
    let cases = grid_cases(
        &[0.02, 0.01, 0.03],
        &[0.005, 0.025],
        &[Branch::Heating, Branch::Cooling],
    );
    let run = |idle_s: f64| {
        let mut p = plant();
        p.fail_at = u32::MAX;
        p.idle_s = idle_s;
        let mut c = crate::baselines::Inverse::new(&ModelConfig::default()).with_overdrive();
        evaluate(&mut p, &mut c, &cases, 5e-4, 30, &mut Quiet).expect("runs")
    };
    let (now, late) = (run(0.0), run(500.0));
    for (a, b) in now.cases.iter().zip(&late.cases) {
        assert_eq!(a.trace, b.trace);
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-6 * x.abs().max(1.0);
        let (sa, sb) = (a.settle_s.expect("settles"), b.settle_s.expect("settles"));
        assert!(
            close(sa, sb),
            "settle {sa} s without the idle time, {sb} s with it"
        );
        assert!(
            close(a.energy_j, b.energy_j),
            "{} J, {} J",
            a.energy_j,
            b.energy_j
        );
        assert!(
            close(a.duration_s, b.duration_s),
            "{} s, {} s",
            a.duration_s,
            b.duration_s
        );
        assert_eq!(a.peak_temperature_c, b.peak_temperature_c);
    }
}

#[test]
fn the_energy_is_the_measured_power_where_the_plant_measures_current() {
    let cases = grid_cases(&[0.02, 0.01], &[0.005], &[Branch::Heating]);
    let mut pid = Pid::new(2.8);
    let mut run = |metered: bool| {
        let mut p = plant();
        p.fail_at = u32::MAX;
        p.metered = metered;
        evaluate(&mut p, &mut pid, &cases, 5e-4, 30, &mut Quiet).expect("runs")
    };
    let (plain, metered) = (run(false), run(true));
    // The same wire, the same actions: only the energy figure differs.
    for (a, b) in plain.cases.iter().zip(&metered.cases) {
        assert_eq!(a.trace, b.trace);
        assert!(a.energy_j > 0.0);
        assert!(
            (b.energy_j - a.energy_j / 2.0).abs() < 1e-9 * a.energy_j,
            "V·I with I = V / 2R is half of V²/R: {} J, {} J",
            b.energy_j,
            a.energy_j
        );
    }
}

struct GoOn;
impl CaseObserver for GoOn {
    fn failed(&mut self, _: usize, _: &Case, _: &(dyn std::error::Error + 'static)) -> bool {
        true
    }
}

#[test]
fn a_failed_case_is_recorded_and_the_evaluation_goes_on_or_keeps_its_report() {
    let cases = grid_cases(&[0.02, 0.01], &[0.005], &[Branch::Heating]);
    let mut pid = Pid::new(2.8);
    let (report, error) = evaluate_until(&mut plant(), &mut pid, &cases, 5e-4, 30, &mut GoOn);
    assert!(error.is_none());
    assert_eq!(report.cases.len(), 2);
    assert_eq!(report.failed_cases, 1);
    let failed = &report.cases[0];
    assert!(!failed.success);
    assert!(
        failed
            .error
            .as_deref()
            .is_some_and(|e| e.contains("voltage")),
        "{failed:?}"
    );
    assert!(report.cases[1].error.is_none() && report.cases[1].success);
    // The default observer ends it, and the report of what ran is kept.
    let cases = grid_cases(&[0.02, 0.01, 0.03], &[0.005], &[Branch::Heating]);
    let mut p = plant();
    p.fail_at = u32::MAX;
    let whole = evaluate(&mut p, &mut pid, &cases, 5e-4, 30, &mut Quiet).expect("runs");
    let mut p = plant();
    p.fail_at = whole.cases[0].actions + 1;
    let (report, error) = evaluate_until(&mut p, &mut pid, &cases, 5e-4, 30, &mut Quiet);
    assert!(error.is_some());
    assert_eq!(report.cases.len(), 1, "{report:?}");
    assert_eq!(report.cases[0], whole.cases[0]);
}

fn at(t: f64, strain: f64) -> Observation {
    Observation {
        time_s: t,
        voltage_v: 1.0,
        temperature_c: 40.0 + t,
        strain,
        measured_voltage_v: None,
        current_a: None,
        position_strain: None,
    }
}

/// Settling is the last entry into the band, interpolated at its edge;
/// leaving the band voids an earlier entry.
#[test]
fn settling_is_the_last_entry_into_the_band() {
    let (goal, tol) = (0.02, 0.0005);
    let mut t = Track::new(&at(10.0, 0.010), goal, tol);
    // Enters at 10.95 (the edge 0.0195, 95 % of the way from 0.010 to
    // 0.020) ...
    t.sample(&at(11.0, 0.020), 2.0);
    let settle = |t: &Track| t.settle.settle_s().unwrap_or(f64::NAN);
    assert!((settle(&t) - 0.95).abs() < 1e-9, "{}", settle(&t));
    // ... overshoots out of it, and comes back at 12.5 (the upper edge
    // 0.0205, halfway from 0.0210 to 0.0200).
    t.sample(&at(12.0, 0.0210), 2.0);
    assert!(t.settle.settle_s().is_none());
    t.sample(&at(13.0, 0.0200), 2.0);
    assert!((settle(&t) - 2.5).abs() < 1e-9, "{}", settle(&t));
    // A repeated sample changes nothing; the peak and energy add up.
    t.sample(&at(13.0, 0.0300), 2.0);
    assert!((settle(&t) - 2.5).abs() < 1e-9);
    assert_eq!(t.settle.peak_c(), 53.0);
    assert!((t.energy_j - 3.0 * 0.5).abs() < 1e-12, "{}", t.energy_j);
    // A case that starts inside has settled at once.
    let inside = Track::new(&at(5.0, 0.0201), goal, tol);
    assert_eq!(inside.settle.settle_s(), Some(0.0));
}

/// The least time is what the supply limit (or 0 V) until the band
/// gives, it leaves the plant as it was, and no other move beats it: a
/// plain hold, a weaker forcing or the fast move of a policy.
#[test]
fn the_least_time_is_a_bang_bang_no_move_beats() {
    let mut rng = crate::rng::Rng::new(5);
    let tol = 5e-4;
    let tau = ModelConfig::default().wire.thermal().time_constant_s();
    let fast = sma_policy::pulse::Fast::for_tau(tau);
    for _ in 0..20 {
        let mut p = plant().inner;
        let branch = if rng.below(2) == 0 {
            Branch::Heating
        } else {
            Branch::Cooling
        };
        // The goal range less 0.1 % at each end.
        let (lo, hi) = (GOAL_RANGE.0 + 0.001, GOAL_RANGE.1 - 0.001);
        let start = p.reach(branch, rng.range(lo, hi)).expect("reach");
        let goal = rng.range(lo, hi);
        let before = p.true_state();
        let Some(limit) = p.least_time_s(goal, tol) else {
            panic!("{start:?} → {goal}: no limit")
        };
        assert_eq!(p.true_state(), before, "the plant is not moved");
        let inside = |o: &Observation| (o.strain - goal).abs() <= tol;
        if inside(&start) {
            assert_eq!(limit, 0.0);
            continue;
        }
        // The voltage whose steady state puts the wire in the band.
        let mut probe = p.clone();
        let v = {
            let (mut lo, mut hi) = (0.0, 2.8);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                let mut w = probe.clone();
                let o = w.hold_for(mid, 30.0).expect("hold");
                if o.strain < goal { lo = mid } else { hi = mid }
            }
            0.5 * (lo + hi)
        };
        let first_entry = |p: &mut SimulatedPlant<TanhHysteresis<16>>, mv: &Move| {
            let mut t = Track::new(&p.observe().expect("obs"), goal, tol);
            let mut entered = None;
            p.apply_move(
                mv,
                Some(&mut |o: &Observation| {
                    t.sample(o, 2.56);
                    if entered.is_none() && inside(o) {
                        entered = Some(o.time_s - t.start_s);
                    }
                }),
            )
            .expect("move");
            entered
        };
        let plain = first_entry(&mut probe.clone(), &Move::hold(v, 15.0));
        let weak = first_entry(
            &mut probe.clone(),
            &fast.plan(start.voltage_v, v, 0.5 * (v + 2.8).min(2.8)),
        );
        let best = first_entry(&mut probe, &fast.plan(start.voltage_v, v, 2.8));
        for (name, t) in [("plain", plain), ("weaker", weak), ("fast", best)] {
            let t = t.unwrap_or(f64::INFINITY);
            assert!(
                t >= limit - crate::plant::SAMPLE_S,
                "{name}: {t} s < {limit} s"
            );
        }
        // The fast move is the bang-bang until the band, so it is as
        // quick, to the sampling.
        let t = best.expect("the fast move enters");
        assert!(
            t <= limit + crate::plant::SAMPLE_S + 1e-9,
            "{t} s vs {limit} s"
        );
    }
}

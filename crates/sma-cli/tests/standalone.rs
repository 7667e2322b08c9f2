//! The device's standalone run is the host's closed loop (issue 23): the
//! in-process device, on the learner's own wire without noise, runs the
//! same chained goals with the same table image (its model block, format 3,
//! replayed beside the wire) as `sma_rl::eval::evaluate_chained` with
//! `PolicyController` on the simulated plant, and does as well, goal by
//! goal (the goals of the QEMU self-test); a format-2 image (no model) runs
//! `PolicyController::table_only`.

mod common;

use sma_daq::device::{Board, Ceilings, Device};
use sma_daq::protocol::{Frame, Request, Response, RunReport};
use sma_daq::rig::SimRig;
use sma_daq::store::{PolicyStore, RamFlash, layout};
use sma_model::{ModelConfig, Rng, SensorNoise, TanhHysteresis};
use sma_policy::{GOAL_RANGE, Policy};
use sma_rl::eval::{Case, PolicyController, Quiet, evaluate_chained};
use sma_rl::plant::{Branch, SimulatedPlant};

/// The on-chip wire of the firmware: the model wire on a clock the test
/// moves (the wall clock stands still, so no watchdog trips).
struct Wire {
    rig: SimRig,
    t_us: u64,
}

impl Board for Wire {
    fn ceilings(&self) -> Ceilings {
        Ceilings::for_sensor(
            sma_daq::virtual_device::CEILINGS,
            &self.rig.calibration(),
            20_000.0,
        )
    }
    fn wall_us(&mut self) -> u64 {
        0
    }
    fn thermocouple_raw(&mut self) -> i32 {
        self.rig.thermocouple_raw(0.0)
    }
    fn position_raw(&mut self) -> i32 {
        self.rig.position_raw(0.0)
    }
    fn set_voltage(&mut self, voltage_v: f32) {
        self.rig.set_voltage(voltage_v);
    }
    fn now_us(&mut self) -> u64 {
        self.t_us
    }
    fn advance_to(&mut self, time_us: u64) {
        self.rig.advance_to(time_us);
    }
}

type Dev = Device<Wire, PolicyStore<RamFlash<Vec<u8>>>>;

fn device(image: &[u8], config: &ModelConfig) -> Dev {
    let rig = SimRig::new(config).expect("valid");
    let calibration = rig.calibration();
    let slot = layout::SLOT_SIZE;
    let mut mem = vec![0xffu8; 2 * slot as usize];
    mem[..image.len()].copy_from_slice(image);
    let mut d = Device::with_tables(
        Wire { rig, t_us: 0 },
        PolicyStore::open(RamFlash::new(mem), slot).expect("geometry"),
        "test",
        [0, 1, 0],
        0,
        1.0,
    );
    d.set_calibration(calibration).expect("valid");
    d
}

/// One standalone run to `goal`, the clock jumping from event to event.
fn run(d: &mut Dev, seq: u16, goal: f64, tolerance: f64) -> RunReport {
    let started = d.handle(&Frame {
        seq,
        body: Request::RunToGoal {
            goal_strain: goal as f32,
            tolerance: tolerance as f32,
            max_actions: 30,
        },
    });
    assert!(started.is_none(), "{started:?}");
    for _ in 0..10_000 {
        d.board.t_us = d.next_event_us().unwrap_or(d.board.t_us);
        let mut report = None;
        d.poll(&mut |f| {
            if let Response::Run(r) = f.body {
                report = Some(r);
            }
        });
        if let Some(r) = report {
            return r;
        }
    }
    panic!("the run never ended");
}

/// The self-test's goals (`firmware/core/src/selftest.rs`): its random
/// numbers start with `Rng::new(1)`, draw 64 lookup inputs, then 24 goals
/// over the goal range less 0.1 % at each end.
fn selftest_goals() -> Vec<f64> {
    let mut rng = Rng::new(1);
    for _ in 0..64 {
        rng.range(0.0, 0.033);
        rng.range(0.0, 2.8);
        rng.below(2);
        rng.below(2);
        rng.range(GOAL_RANGE.0, GOAL_RANGE.1);
    }
    (0..24)
        .map(|_| rng.range(GOAL_RANGE.0 + 0.001, GOAL_RANGE.1 - 0.001))
        .collect()
}

/// Actions of each goal (`None`: not reached), device and host.
fn both(policy: &Policy, goals: &[f64], with_model: bool) -> (Vec<Option<u32>>, Vec<Option<u32>>) {
    let config = policy.metadata.model;
    let tolerance = policy.metadata.tolerance();
    let mut image = sma_policy::image::encode(policy).expect("encodes");
    if !with_model {
        image = sma_policy::image::as_version_2(&image).expect("a valid image");
    }
    let mut d = device(&image, &config);
    let device: Vec<Option<u32>> = goals
        .iter()
        .enumerate()
        .map(|(k, &g)| {
            let r = run(&mut d, 100 + k as u16, g, tolerance);
            r.reached.then_some(u32::from(r.actions))
        })
        .collect();
    let tanh =
        TanhHysteresis::<{ sma_model::TANH_MEMORY }>::new(config.tanh, config.wire.ambient_c);
    let mut plant = SimulatedPlant::new(
        &config,
        tanh,
        policy.metadata.hold_s,
        SensorNoise::default(),
        1,
    )
    .expect("valid");
    let cases: Vec<Case> = goals
        .iter()
        .map(|&goal| Case {
            goal,
            initial: 0.0,
            branch: Branch::Heating,
        })
        .collect();
    let mut controller = PolicyController::new(policy);
    if !with_model {
        controller = controller.table_only();
    }
    let (report, error) = evaluate_chained(
        &mut plant,
        &mut controller,
        &cases,
        tolerance,
        30,
        &mut Quiet,
    );
    assert!(error.is_none());
    let host = report
        .cases
        .iter()
        .map(|c| c.success.then_some(c.actions))
        .collect();
    (device, host)
}

fn learned(dir: &std::path::Path, seed: u64) -> Policy {
    let out = dir.join(format!("seed{seed}.json"));
    common::ok(&common::sma(
        dir,
        &[
            "learn",
            "--seed",
            &seed.to_string(),
            "--eval-cases",
            "0",
            "--out",
            out.to_str().expect("utf-8"),
        ],
    ));
    Policy::load(&out).expect("loads")
}

#[test]
fn the_device_runs_the_hosts_closed_loop() {
    let dir = common::workdir("standalone", "loop");
    for seed in [1, 9] {
        let policy = learned(&dir, seed);
        let goals = selftest_goals();
        let (device, host) = both(&policy, &goals, true);
        eprintln!("seed {seed}: device {device:?}\n        host   {host:?}");
        assert_eq!(device, host, "seed {seed}");
        // With the policy's model beside the wire every goal is reached,
        // nearly all at the first move.
        assert!(
            device.iter().all(Option::is_some),
            "seed {seed}: {device:?}"
        );
        let actions: u32 = device.iter().flatten().sum();
        assert!(
            f64::from(actions) <= 1.3 * goals.len() as f64,
            "seed {seed}: {actions} actions for {} goals",
            goals.len()
        );
        // A format-2 image runs the table alone, as the host's table loop.
        let (device, host) = both(&policy, &goals, false);
        assert_eq!(device, host, "seed {seed}, table alone");
    }
}

/// On a wire with latent heat (its model's too), the device plans its fast
/// moves' forcings with the heat the transformation takes and follows the
/// wire's thermal state through them as the host does: the same goals in
/// the same actions.
#[test]
fn with_latent_heat_the_device_plans_the_hosts_moves() {
    let dir = common::workdir("standalone", "latent");
    let mut policy = learned(&dir, 1);
    policy.metadata.model.physics.latent_heat_j_per_kg = 24_200.0;
    let goals = selftest_goals();
    let (device, host) = both(&policy, &goals, true);
    eprintln!("latent heat: device {device:?}\n             host   {host:?}");
    assert_eq!(device, host);
    // On its own model, nearly every goal at the first move.
    assert!(device.iter().all(Option::is_some), "{device:?}");
    let actions: u32 = device.iter().flatten().sum();
    assert!(
        f64::from(actions) <= 1.3 * goals.len() as f64,
        "{actions} actions for {} goals",
        goals.len()
    );
}

/// `sma test --chained` runs its goals as a device runs them: each from
/// where the last one ended, with no holds to reach an initial strain in
/// between; without it each case starts where its holds brought the wire.
/// `--initial` has no meaning then and is refused by name.
#[test]
fn a_chained_test_starts_each_goal_where_the_last_ended() {
    let dir = common::workdir("standalone", "chained");
    let policy = common::tiny_policy();
    let starts = |chained: bool| {
        let json = dir.join(format!("chained-{chained}.json"));
        let mut args = vec![
            "test",
            "--policy",
            &policy,
            "--cases",
            "6",
            "--quiet",
            "--json",
            json.to_str().expect("utf-8"),
        ];
        if chained {
            args.push("--chained");
        }
        common::ok(&common::sma(&dir, &args));
        let report = common::json(&json);
        assert_eq!(report["chained"], chained, "{report}");
        let cases = report["cases"].as_array().expect("cases").clone();
        assert_eq!(cases.len(), 6);
        let pct = |c: &serde_json::Value, k: &str| c[k].as_f64().expect(k);
        cases
            .windows(2)
            .map(|w| (pct(&w[0], "final_pct") - pct(&w[1], "initial_pct")).abs())
            .collect::<Vec<f64>>()
    };
    let chained = starts(true);
    assert!(chained.iter().all(|d| *d < 1e-9), "{chained:?}");
    let apart = starts(false);
    assert!(apart.iter().any(|d| *d > 0.05), "{apart:?}");
    let o = common::sma(
        &dir,
        &["test", "--policy", &policy, "--initial", "1", "--chained"],
    );
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--initial") && err.contains("--chained"),
        "{err}"
    );
}

//! The device with policy tables (the firmware's configuration) under
//! arbitrary input: no request sequence and no byte stream makes it panic,
//! exceed its voltage limit, or change its active table without a verified
//! transfer; and a standalone run on the simulated rig reaches its goal.

use proptest::prelude::*;
use sma_daq::device::{Board, Ceilings, Device};
use sma_daq::protocol::{Frame, MAX_WIRE_FRAME, Request, Response, encode};
use sma_daq::rig::SimRig;
use sma_daq::store::{PolicyStore, RamFlash};
use sma_model::ModelConfig;

const SLOT: u32 = 16 * 1024;

struct Rig {
    rig: SimRig,
    t_us: u64,
    max_applied_v: f32,
    /// Device time the wire was last brought to.
    at_us: u64,
    /// Every voltage set, with the device time it was set at.
    applied: Vec<(u64, f32)>,
}

impl Board for Rig {
    fn ceilings(&self) -> Ceilings {
        Ceilings::for_sensor(
            sma_daq::virtual_device::CEILINGS,
            &self.rig.calibration(),
            20_000.0,
        )
    }
    /// The fake wall clock stands still: device-time steps of 15 s never
    /// trip the watchdog.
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
        self.max_applied_v = self.max_applied_v.max(voltage_v);
        self.applied.push((self.at_us, voltage_v));
        self.rig.set_voltage(voltage_v);
    }
    fn now_us(&mut self) -> u64 {
        self.t_us
    }
    fn advance_to(&mut self, time_us: u64) {
        self.at_us = time_us;
        self.rig.advance_to(time_us);
    }
}

type Dev = Device<Rig, PolicyStore<RamFlash<Vec<u8>>>>;

fn tiny() -> sma_policy::Policy {
    let text = include_str!("../../sma-policy/tests/data/tiny-policy.json");
    serde_json::from_str(text).expect("policy")
}

fn image() -> Vec<u8> {
    sma_policy::image::encode(&tiny()).expect("encodes")
}

/// The tiny policy as a fast one, with the default wire's time constant.
fn fast_image() -> Vec<u8> {
    let mut p = tiny();
    let tau_s = ModelConfig::default().wire.thermal().time_constant_s();
    p.metadata.fast = Some(sma_policy::Fast::for_tau(tau_s));
    sma_policy::image::encode(&p).expect("encodes")
}

/// A device whose slot A holds the tiny policy (as a probe would leave it).
fn device() -> Dev {
    device_with(&image())
}

/// A device whose slot A holds `img`.
fn device_with(img: &[u8]) -> Dev {
    let cfg = ModelConfig::default();
    let rig = SimRig::new(&cfg).expect("valid");
    let calibration = rig.calibration();
    let mut mem = vec![0xffu8; 2 * SLOT as usize];
    mem[..img.len()].copy_from_slice(img);
    let mut d = Device::with_tables(
        Rig {
            rig,
            t_us: 0,
            max_applied_v: 0.0,
            at_us: 0,
            applied: Vec::new(),
        },
        PolicyStore::open(RamFlash::new(mem), SLOT).expect("geometry"),
        "test",
        [0, 1, 0],
        0,
        1.0,
    );
    d.set_calibration(calibration).expect("valid");
    d
}

fn request() -> impl Strategy<Value = Request<'static>> {
    let chunk: &'static [u8] = &[0x53, 0x4d, 0x41, 0x50, 0, 0, 0, 0];
    prop_oneof![
        Just(Request::Hello),
        (-10.0f32..10.0).prop_map(|v| Request::SetVoltage { voltage_v: v }),
        (-1.0f32..5.0, -5.0f32..40.0).prop_map(|(v, d)| Request::Hold {
            voltage_v: v,
            duration_s: d
        }),
        Just(Request::ReadSample),
        Just(Request::Stop),
        Just(Request::TableVerify),
        Just(Request::TableCommit),
        (0u32..5000, any::<u32>()).prop_map(|(l, c)| Request::TableBegin {
            length: l,
            crc32: c
        }),
        (0u32..4000).prop_map(move |o| Request::TableChunk {
            offset: o,
            data: chunk
        }),
        (-0.1f32..0.1, -0.01f32..0.02, 0u16..40).prop_map(|(g, t, m)| Request::RunToGoal {
            goal_strain: g,
            tolerance: t,
            max_actions: m
        }),
        (-0.1f32..0.1, -0.01f32..0.02, 0u16..40, any::<bool>()).prop_map(|(g, t, m, p)| {
            Request::RunToGoalSensed {
                goal_strain: g,
                tolerance: t,
                max_actions: m,
                sensor: if p {
                    sma_daq::protocol::SensedBy::Resistance
                } else {
                    sma_daq::protocol::SensedBy::ResistanceTemperature
                },
            }
        }),
        (0.0f32..1000.0).prop_map(|r| Request::StartStream { rate_hz: r }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn no_request_sequence_breaks_the_device(
        steps in proptest::collection::vec((request(), 0u64..30_000_000), 1..40),
        garbage in proptest::collection::vec(any::<u8>(), 0..300),
        fast in any::<bool>(),
    ) {
        let mut d = device_with(&if fast { fast_image() } else { image() });
        let before = d.tables.info().expect("slot A");
        let mut committed = false;
        for (k, (req, dt)) in steps.iter().enumerate() {
            let reply = d.handle(&Frame { seq: k as u16 + 1, body: req.clone() });
            if let Some(Frame { body: Response::Table(info), .. }) = &reply {
                committed |= info.generation > before.generation;
            }
            d.board.t_us += dt;
            d.poll(&mut |_| {});
        }
        for b in garbage {
            d.feed(b, &mut |_| {});
        }
        prop_assert!(d.board.max_applied_v <= d.ceilings().limits.max_voltage_v);
        // Only a verified transfer (the tiny image, whole, with its CRC) can
        // replace the table, and random chunks never make one.
        prop_assert!(!committed);
        prop_assert_eq!(d.tables.info(), Some(before));
    }
}

#[test]
fn a_standalone_run_reaches_its_goal_on_the_rig() {
    let mut d = device();
    let tolerance = f64::from(d.tables.info().expect("table").tolerance);
    for (k, goal) in [0.02, 0.005, 0.03, 0.012].into_iter().enumerate() {
        let seq = 10 + k as u16;
        let started = d.handle(&Frame {
            seq,
            body: Request::RunToGoal {
                goal_strain: goal as f32,
                tolerance: tolerance as f32,
                max_actions: 20,
            },
        });
        assert!(started.is_none(), "{started:?}");
        let mut report = None;
        for _ in 0..100 {
            d.board.t_us = d.next_event_us().unwrap_or(d.board.t_us);
            d.poll(&mut |f| {
                if f.seq == seq {
                    match f.body {
                        Response::Run(r) => report = Some(r),
                        other => panic!("run {seq} ended with {other:?}"),
                    }
                }
            });
            if report.is_some() {
                break;
            }
        }
        let r = report.expect("the run ended");
        assert!(r.reached, "goal {goal}: {r:?}");
        assert!((d.board.rig.strain() - goal).abs() <= tolerance + 1e-6);
        assert!(d.flags() & sma_daq::protocol::status::RUNNING == 0);
    }
    // A transfer starts by setting 0 V (a slot erase blocks the device).
    d.handle(&Frame {
        seq: 1,
        body: Request::SetVoltage { voltage_v: 2.0 },
    });
    assert_eq!(d.voltage_v(), 2.0);
    let r = d.handle(&Frame {
        seq: 2,
        body: Request::TableBegin {
            length: 1024,
            crc32: 0,
        },
    });
    assert!(
        matches!(
            r,
            Some(Frame {
                body: Response::Ack,
                ..
            })
        ),
        "{r:?}"
    );
    assert_eq!(d.voltage_v(), 0.0);
    // The same bytes through `feed` as through `handle`.
    let mut wire = [0u8; MAX_WIRE_FRAME];
    let n = encode(
        &Frame {
            seq: 3,
            body: Request::TableVerify,
        },
        &mut wire,
    )
    .expect("fits");
    let mut replies = Vec::new();
    for &b in &wire[..n] {
        d.feed(b, &mut |f| replies.push(f));
    }
    assert!(matches!(
        replies.as_slice(),
        [Frame {
            seq: 3,
            body: Response::Table(_)
        }]
    ));
}

/// Runs to `goal` on a fresh device, polling `late_us` after each event is
/// due (a loop that fell behind); returns the report and the true strain.
fn run_polled_late(goal: f64, late_us: u64) -> (sma_daq::protocol::RunReport, f64) {
    let mut d = device();
    let tolerance = d.tables.info().expect("table").tolerance;
    let started = d.handle(&Frame {
        seq: 5,
        body: Request::RunToGoal {
            goal_strain: goal as f32,
            tolerance,
            max_actions: 20,
        },
    });
    assert!(started.is_none(), "{started:?}");
    for _ in 0..100 {
        d.board.t_us = d.next_event_us().unwrap_or(d.board.t_us) + late_us;
        let mut report = None;
        d.poll(&mut |f| {
            if let Response::Run(r) = f.body {
                report = Some(r);
            }
        });
        if let Some(r) = report {
            return (r, d.board.rig.strain());
        }
    }
    panic!("the run never ended");
}

/// A run step handled late (the loop was busy, or, under QEMU, the clock ran
/// on at 1000× while the UART was slow) applies its voltage at its own time:
/// the wire must not hold the previous voltage for the delay, which made
/// runs overshoot and take many more actions.
#[test]
fn a_run_polled_late_drives_the_same_wire_as_one_polled_on_time() {
    for goal in [0.022, 0.008] {
        let (on_time, strain_on_time) = run_polled_late(goal, 0);
        // 10 s of device time late at every step: 10 ms of wall time at 1000×.
        let (late, strain_late) = run_polled_late(goal, 10_000_000);
        assert!(on_time.reached && late.reached, "{on_time:?} {late:?}");
        assert_eq!(on_time.actions, late.actions, "goal {goal}");
        // The same wire at the same device times: the same final sample.
        assert_eq!(on_time.sample.time_us, late.sample.time_us);
        assert_eq!(
            (on_time.sample.strain, on_time.sample.temperature_c),
            (late.sample.strain, late.sample.temperature_c),
            "goal {goal}"
        );
        assert!(
            (strain_on_time - strain_late).abs() < 1e-6,
            "{strain_on_time} {strain_late}"
        );
    }
}

/// Runs `d` to `goal` (the table's tolerance) from where it is, the clock
/// jumping from event to event; the report and the device time it took, s.
fn run_on(d: &mut Dev, seq: u16, goal: f64) -> (sma_daq::protocol::RunReport, f64) {
    let tolerance = d.tables.info().expect("table").tolerance;
    let t0 = d.board.t_us;
    let started = d.handle(&Frame {
        seq,
        body: Request::RunToGoal {
            goal_strain: goal as f32,
            tolerance,
            max_actions: 30,
        },
    });
    assert!(started.is_none(), "{started:?}");
    for _ in 0..200 {
        d.board.t_us = d.next_event_us().unwrap_or(d.board.t_us);
        let mut report = None;
        d.poll(&mut |f| {
            if f.seq == seq {
                match f.body {
                    Response::Run(r) => report = Some(r),
                    other => panic!("run {seq} ended with {other:?}"),
                }
            }
        });
        if let Some(r) = report {
            return (r, (r.sample.time_us - t0) as f64 * 1e-6);
        }
    }
    panic!("the run to {goal} never ended");
}

const GOALS: [f64; 6] = [0.02, 0.005, 0.03, 0.012, 0.025, 0.002];

/// A fast table reaches the same goals, within the tolerance (the true
/// strain), in a small part of the device time the plain table's 15 s
/// holds take.
#[test]
fn a_fast_run_reaches_its_goals_in_far_less_device_time() {
    let (mut plain, mut fast) = (device(), device_with(&fast_image()));
    assert!(plain.tables.image().expect("table").fast().is_none());
    assert!(fast.tables.image().expect("table").fast().is_some());
    let tolerance = f64::from(fast.tables.info().expect("table").tolerance);
    let (mut plain_s, mut fast_s) = (0.0, 0.0);
    for (k, goal) in GOALS.into_iter().enumerate() {
        for (d, total) in [(&mut plain, &mut plain_s), (&mut fast, &mut fast_s)] {
            let (r, took_s) = run_on(d, 10 + k as u16, goal);
            assert!(r.reached, "goal {goal}: {r:?}");
            assert!((d.board.rig.strain() - goal).abs() <= tolerance + 1e-6);
            *total += took_s;
        }
    }
    println!(
        "device time over {} goals: plain {plain_s:.1} s, fast {fast_s:.1} s",
        GOALS.len()
    );
    assert!(fast_s < 0.2 * plain_s, "fast {fast_s} s, plain {plain_s} s");
}

/// The voltages the device set, replayed through the thermal model: every
/// forcing (the limit or 0 V, then a voltage between) ends with the wire's
/// thermal state at the voltage then held, so the forcing was planned with
/// the voltage actually applied: the limit in force, below the table's
/// 2.8 V supply here. No voltage exceeds the limit.
#[test]
fn the_forcing_uses_the_limit_in_force_and_ends_at_the_holds_steady_state() {
    let mut d = device_with(&fast_image());
    let tau_s = d.tables.image().expect("table").fast().expect("fast").tau_s;
    let limit_v = 2.2f32;
    d.set_limits(sma_daq::protocol::Limits {
        max_voltage_v: limit_v,
        ..d.limits()
    })
    .expect("a lower limit");
    // A plain hold first: the device follows the wire through it too.
    d.handle(&Frame {
        seq: 1,
        body: Request::SetVoltage { voltage_v: 1.4 },
    });
    d.board.t_us += 700_000;
    d.poll(&mut |_| {});
    for (k, goal) in [0.025, 0.004, 0.018, 0.03, 0.012, 0.022]
        .into_iter()
        .enumerate()
    {
        let (r, _) = run_on(&mut d, 20 + k as u16, goal);
        assert!(r.reached, "goal {goal}: {r:?}");
    }
    assert!(
        d.board.max_applied_v <= limit_v,
        "{}",
        d.board.max_applied_v
    );
    let applied = &d.board.applied;
    let (mut thermal_v, mut forcings) = (0.0f64, 0);
    for w in applied.windows(2) {
        let [(t0, v0), (t1, v1)] = [w[0], w[1]];
        thermal_v =
            sma_policy::pulse::relax(thermal_v, f64::from(v0), (t1 - t0) as f64 * 1e-6, tau_s);
        // `v0` held from t0 to t1 was a forcing if it saturates, lasted less
        // than a saturating hold, and `v1` is a hold between.
        let saturating = v0 == 0.0 || v0 == limit_v;
        let short = ((t1 - t0) as f64) * 1e-6 < 0.99 * sma_policy::Fast::SATURATING_TAUS * tau_s;
        if t1 > t0 && saturating && short && v1 > 0.0 && v1 < limit_v {
            forcings += 1;
            assert!(
                (thermal_v - f64::from(v1)).abs() < 2e-3,
                "forcing {v0} V from {t0} to {t1} µs ended at {thermal_v} V, then held {v1} V"
            );
        }
    }
    assert!(forcings >= 3, "{forcings} forcings in {applied:?}");
    // The device's own thermal state agrees with the replay.
    let &(t_last, v_last) = applied.last().expect("voltages");
    let now = d.board.t_us;
    let replayed = sma_policy::pulse::relax(
        applied.windows(2).fold(0.0, |p, w| {
            sma_policy::pulse::relax(p, f64::from(w[0].1), (w[1].0 - w[0].0) as f64 * 1e-6, tau_s)
        }),
        f64::from(v_last),
        (now - t_last) as f64 * 1e-6,
        tau_s,
    );
    assert!(
        (d.thermal_v() - replayed).abs() < 1e-6,
        "{} vs {replayed}",
        d.thermal_v()
    );
}

/// A `Stop` while a fast move forces the wire leaves 0 V, and the switch
/// to the hold that was due never comes.
#[test]
fn a_stop_mid_forcing_leaves_zero_volts() {
    let mut d = device_with(&fast_image());
    let tolerance = d.tables.info().expect("table").tolerance;
    let started = d.handle(&Frame {
        seq: 7,
        body: Request::RunToGoal {
            goal_strain: 0.02,
            tolerance,
            max_actions: 30,
        },
    });
    assert!(started.is_none(), "{started:?}");
    // The first decision: from a cold wire, heat with the supply limit
    // (the image carries its model: the decision takes three polls at the
    // same device time, the model beside the wire observing, the voltage
    // chosen, the move planned).
    d.poll(&mut |f| panic!("{f:?}"));
    assert_eq!(d.next_event_us(), Some(d.board.t_us), "the choice is due");
    assert_eq!(d.voltage_v(), 0.0, "nothing applied yet");
    d.poll(&mut |f| panic!("{f:?}"));
    assert_eq!(d.next_event_us(), Some(d.board.t_us), "the plan is due");
    assert_eq!(d.voltage_v(), 0.0, "nothing applied yet");
    d.poll(&mut |f| panic!("{f:?}"));
    assert_eq!(d.voltage_v(), d.limits().max_voltage_v);
    let switch_us = d.next_event_us().expect("the switch is due");
    assert!(switch_us > 1000, "{switch_us}");
    d.board.t_us = switch_us / 2;
    d.poll(&mut |f| panic!("{f:?}"));
    assert_eq!(d.voltage_v(), d.limits().max_voltage_v, "still forcing");
    let r = d.handle(&Frame {
        seq: 8,
        body: Request::Stop,
    });
    assert!(
        matches!(
            r,
            Some(Frame {
                body: Response::Ack,
                ..
            })
        ),
        "{r:?}"
    );
    assert_eq!(d.voltage_v(), 0.0);
    assert_eq!(d.board.applied.last().map(|a| a.1), Some(0.0));
    assert!(d.flags() & sma_daq::protocol::status::RUNNING == 0);
    assert_eq!(d.next_event_us(), None);
    d.board.t_us = switch_us + 5_000_000;
    let mut frames = Vec::new();
    d.poll(&mut |f| frames.push(f));
    assert!(frames.is_empty(), "{frames:?}");
    assert_eq!(d.voltage_v(), 0.0);
}

//! The device's safety guarantees, attacked as a hostile host would: each
//! test is one way a host tried to switch the safety off (issue "safety",
//! items 1–5 and the trailing-bytes case), and a property test over random
//! request sequences with silence, clock jumps and a hot wire.

use proptest::prelude::*;
use sma_daq::device::{Board, Ceilings, Device, MAX_EVENTS_PER_POLL};
use sma_daq::protocol::{
    Calibration, ErrorCode, Frame, Limits, MAX_WIRE_FRAME, Request, Response, decode, encode,
    status,
};

const CEILINGS: Limits = Limits {
    max_voltage_v: 2.8,
    max_temperature_c: 150.0,
    watchdog_ms: 5000,
};

/// A board whose device clock, wall clock and thermocouple the test sets.
#[derive(Default)]
struct Fake {
    t_us: u64,
    wall_us: u64,
    temperature_counts: i32,
    voltage_v: f32,
    max_applied_v: f32,
    sensors_lost: bool,
}

impl Board for Fake {
    fn ceilings(&self) -> Ceilings {
        // The board's own thermocouple: 0.01 °C per count, so the raw
        // ceiling is 15,000 counts.
        Ceilings::for_sensor(CEILINGS, &Calibration::default(), 20_000.0)
    }
    fn thermocouple_raw(&mut self) -> i32 {
        self.temperature_counts
    }
    fn position_raw(&mut self) -> i32 {
        0
    }
    fn sensors_lost(&mut self) -> bool {
        self.sensors_lost
    }
    fn set_voltage(&mut self, voltage_v: f32) {
        self.voltage_v = voltage_v;
        self.max_applied_v = self.max_applied_v.max(voltage_v);
    }
    fn now_us(&mut self) -> u64 {
        self.t_us
    }
    fn wall_us(&mut self) -> u64 {
        self.wall_us
    }
}

fn device() -> Device<Fake> {
    Device::new(
        Fake {
            temperature_counts: 2100,
            ..Fake::default()
        },
        "fake",
        [0, 1, 0],
        0,
        1.0,
    )
}

fn ask(d: &mut Device<Fake>, body: Request<'static>) -> Option<Response> {
    d.handle(&Frame { seq: 1, body }).map(|f| f.body)
}

fn polled(d: &mut Device<Fake>) -> Vec<Frame<Response>> {
    let mut out = Vec::new();
    d.poll(&mut |f| out.push(f));
    out
}

fn sample_reply(r: Option<Response>) -> bool {
    matches!(r, Some(Response::Sample(_)))
}

const REFUSED_FAULTED: Option<Response> = Some(Response::Error(ErrorCode::Faulted));
const REFUSED_BAD: Option<Response> = Some(Response::Error(ErrorCode::BadValue));

/// Item 1: after a watchdog trip, voltage commands were accepted without
/// `ClearFault`, and a second silence left the wire powered.
#[test]
fn a_watchdog_trip_latches_until_cleared_and_rearms() {
    let mut d = device();
    assert!(sample_reply(ask(
        &mut d,
        Request::SetVoltage { voltage_v: 2.0 }
    )));
    d.board.wall_us = 1_100_000;
    polled(&mut d);
    assert_eq!(d.board.voltage_v, 0.0);
    assert!(d.flags() & status::WATCHDOG != 0);
    // Latched: no voltage, no hold above 0 V, until ClearFault.
    assert_eq!(
        ask(&mut d, Request::SetVoltage { voltage_v: 2.0 }),
        REFUSED_FAULTED
    );
    assert_eq!(
        ask(
            &mut d,
            Request::Hold {
                voltage_v: 2.0,
                duration_s: 1.0
            }
        ),
        REFUSED_FAULTED
    );
    assert_eq!(d.board.voltage_v, 0.0);
    // 0 V is always allowed.
    assert!(sample_reply(ask(
        &mut d,
        Request::SetVoltage { voltage_v: 0.0 }
    )));
    assert_eq!(ask(&mut d, Request::ClearFault), Some(Response::Ack));
    assert!(sample_reply(ask(
        &mut d,
        Request::SetVoltage { voltage_v: 2.0 }
    )));
    assert_eq!(d.board.voltage_v, 2.0);
    // Re-armed: a second silence trips it again.
    d.board.wall_us += 3_000_000;
    polled(&mut d);
    assert_eq!(d.board.voltage_v, 0.0);
    assert!(d.flags() & status::WATCHDOG != 0);
}

/// A board that loses its sensors (the hardware-in-the-loop firmware's
/// external device gone silent): the device latches over-temperature at
/// the next poll, a hold in progress answered `Faulted`, even at 0 V, and
/// again after a `ClearFault` for as long as they are lost.
#[test]
fn a_board_that_lost_its_sensors_latches_a_fault_at_any_voltage() {
    let mut d = device();
    let hold = Request::Hold {
        voltage_v: 2.0,
        duration_s: 5.0,
    };
    assert_eq!(ask(&mut d, hold.clone()), None);
    d.board.sensors_lost = true;
    let out = polled(&mut d);
    assert_eq!(out.len(), 1, "{out:?}");
    assert_eq!(out[0].body, Response::Error(ErrorCode::Faulted));
    assert_eq!(d.board.voltage_v, 0.0);
    assert!(d.flags() & status::OVER_TEMPERATURE != 0);
    assert_eq!(ask(&mut d, hold.clone()), REFUSED_FAULTED);
    // Cleared while still lost: latched again at once, at 0 V.
    assert_eq!(ask(&mut d, Request::ClearFault), Some(Response::Ack));
    polled(&mut d);
    assert!(d.flags() & status::OVER_TEMPERATURE != 0);
    // Back: cleared, it stays clear and drives the wire.
    d.board.sensors_lost = false;
    assert_eq!(ask(&mut d, Request::ClearFault), Some(Response::Ack));
    polled(&mut d);
    assert_eq!(d.flags() & status::FAULTS, 0);
    assert!(sample_reply(ask(
        &mut d,
        Request::SetVoltage { voltage_v: 2.0 }
    )));
    assert_eq!(d.board.voltage_v, 2.0);
}

/// Item 3: a positive, finite, absurd rate overflowed `now + period` and
/// made the device emit about `now_us` samples in one poll.
#[test]
fn absurd_stream_rates_are_refused_and_a_poll_does_bounded_work() {
    let mut d = device();
    d.board.t_us = 1 << 40;
    for rate_hz in [1e-30, 0.0, -1.0, f32::NAN, f32::INFINITY, 100_000.0, 1e-3] {
        assert_eq!(
            ask(&mut d, Request::StartStream { rate_hz }),
            REFUSED_BAD,
            "{rate_hz} Hz"
        );
    }
    assert_eq!(d.flags() & status::STREAMING, 0);
    // The fastest accepted rate, then a clock that jumps a day ahead: one
    // poll still sends a bounded number of samples, and the sequence number
    // counts the ones skipped.
    assert_eq!(
        ask(&mut d, Request::StartStream { rate_hz: 1000.0 }),
        Some(Response::Ack)
    );
    d.board.t_us += 86_400_000_000;
    d.board.wall_us += 1000;
    ask(&mut d, Request::Heartbeat);
    let out = polled(&mut d);
    assert_eq!(out.len(), MAX_EVENTS_PER_POLL);
    let first = out[0].seq;
    assert!(first > 1000, "skipped samples are counted: {first}");
    assert!(out.windows(2).all(|w| w[1].seq == w[0].seq.wrapping_add(1)));
    // At a time scale of 1000, 1 kHz of device time is 1 MHz of wall time:
    // more than the link carries.
    let mut fast = Device::new(Fake::default(), "fast", [0, 1, 0], 0, 1000.0);
    assert_eq!(
        fast.handle(&Frame {
            seq: 1,
            body: Request::StartStream { rate_hz: 1000.0 }
        })
        .map(|f| f.body),
        REFUSED_BAD
    );
    assert_eq!(
        fast.handle(&Frame {
            seq: 2,
            body: Request::StartStream { rate_hz: 20.0 }
        })
        .map(|f| f.body),
        Some(Response::Ack)
    );
}

/// Item 4: a NaN offset or a zero or negative gain hid a 99.7 °C wire
/// from the 50 °C cutoff.
#[test]
fn calibration_cannot_hide_a_hot_wire() {
    let mut d = device();
    let good = Calibration::default();
    for bad in [
        Calibration {
            thermocouple_offset_c: f32::NAN,
            ..good
        },
        Calibration {
            thermocouple_c_per_count: 0.0,
            ..good
        },
        Calibration {
            thermocouple_c_per_count: -0.01,
            ..good
        },
        Calibration {
            position_mm_per_count: f32::INFINITY,
            ..good
        },
        Calibration {
            length_mm: 0.0,
            ..good
        },
    ] {
        assert_eq!(
            ask(&mut d, Request::SetCalibration(bad)),
            REFUSED_BAD,
            "{bad:?}"
        );
    }
    // A positive but absurd gain passes the check and reads every
    // temperature as about 0 °C; the raw ceiling still cuts the wire.
    let tiny = Calibration {
        thermocouple_c_per_count: 1e-9,
        ..good
    };
    assert_eq!(
        ask(&mut d, Request::SetCalibration(tiny)),
        Some(Response::Ack)
    );
    d.set_limits(Limits {
        max_temperature_c: 50.0,
        ..d.limits()
    })
    .expect("lower");
    assert!(sample_reply(ask(
        &mut d,
        Request::SetVoltage { voltage_v: 2.8 }
    )));
    d.board.temperature_counts = 15_001; // 150.01 °C by the board's own sensor
    polled(&mut d);
    assert_eq!(d.board.voltage_v, 0.0);
    assert!(d.flags() & status::OVER_TEMPERATURE != 0);
    // And a wire already too hot never gets current, even for one poll.
    ask(&mut d, Request::ClearFault);
    assert_eq!(
        ask(&mut d, Request::SetVoltage { voltage_v: 1.0 }),
        REFUSED_FAULTED
    );
    assert_eq!(d.board.max_applied_v, 2.8);
    assert_eq!(d.board.voltage_v, 0.0);
}

/// Item 5: `SetLimits(1000 V, 1e30 °C, 2^32−1 ms)` was acknowledged, even
/// during a hold, and 1000 V applied.
#[test]
fn limits_can_be_lowered_never_raised_above_the_ceilings() {
    let mut d = device();
    let before = d.limits();
    assert_eq!(before, Limits::default(), "the documented defaults");
    for bad in [
        Limits {
            max_voltage_v: 1000.0,
            max_temperature_c: 1e30,
            watchdog_ms: u32::MAX,
        },
        Limits {
            max_voltage_v: 2.81,
            ..before
        },
        Limits {
            max_temperature_c: 150.5,
            ..before
        },
        Limits {
            watchdog_ms: 5001,
            ..before
        },
        Limits {
            watchdog_ms: 0,
            ..before
        },
        Limits {
            max_voltage_v: f32::NAN,
            ..before
        },
        Limits {
            max_voltage_v: -1.0,
            ..before
        },
    ] {
        assert_eq!(ask(&mut d, Request::SetLimits(bad)), REFUSED_BAD, "{bad:?}");
        assert_eq!(d.limits(), before);
    }
    assert!(sample_reply(ask(
        &mut d,
        Request::SetVoltage { voltage_v: 1000.0 }
    )));
    assert_eq!(d.board.voltage_v, 2.8);
    // During a hold: tightening is taken at once, loosening is Busy.
    assert_eq!(
        ask(
            &mut d,
            Request::Hold {
                voltage_v: 2.5,
                duration_s: 10.0
            }
        ),
        None
    );
    let lower = Limits {
        max_voltage_v: 1.5,
        ..before
    };
    assert_eq!(ask(&mut d, Request::SetLimits(lower)), Some(Response::Ack));
    assert_eq!(d.board.voltage_v, 1.5, "lowered below the voltage applied");
    assert_eq!(
        ask(&mut d, Request::SetLimits(CEILINGS)),
        Some(Response::Error(ErrorCode::Busy))
    );
    assert_eq!(d.limits(), lower);
    assert_eq!(
        ask(&mut d, Request::SetCalibration(Calibration::default())),
        Some(Response::Error(ErrorCode::Busy))
    );
    ask(&mut d, Request::Stop);
    assert_eq!(
        ask(&mut d, Request::SetLimits(CEILINGS)),
        Some(Response::Ack)
    );
    assert_eq!(d.limits(), CEILINGS);
}

/// Item 15: a valid body followed by more bytes was accepted.
#[test]
fn trailing_bytes_after_a_body_are_a_bad_frame() {
    let mut d = device();
    // postcard of Frame { seq: 1, body: Heartbeat } is [1, 9]; add a byte,
    // CRC and COBS it by hand as the docs describe.
    let body = [1u8, 9, 0x55];
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&body);
    let mut raw = body.to_vec();
    raw.extend_from_slice(&crc.to_le_bytes());
    let mut wire = [0u8; MAX_WIRE_FRAME];
    let n = cobs::try_encode(&raw, &mut wire).expect("fits");
    let mut replies = Vec::new();
    for &b in wire[..n].iter().chain(&[0]) {
        d.feed(b, &mut |f| replies.push(f));
    }
    assert_eq!(
        replies,
        vec![Frame {
            seq: 0,
            body: Response::Error(ErrorCode::BadFrame)
        }]
    );
    // Without the extra byte it is a heartbeat.
    let mut ok = [0u8; MAX_WIRE_FRAME];
    let n = encode(
        &Frame {
            seq: 1,
            body: Request::Heartbeat,
        },
        &mut ok,
    )
    .expect("fits");
    let back: Frame<Request> = decode(&mut ok[..n - 1]).expect("valid");
    assert_eq!(back.body, Request::Heartbeat);
}

/// One step of a hostile host.
#[derive(Debug, Clone)]
enum Step {
    Send(Request<'static>),
    /// Device and wall time pass without a frame, µs.
    Silence(u64, u64),
    /// The wire's thermocouple now reads this many raw counts.
    Heat(i32),
}

fn limits() -> impl Strategy<Value = Limits> {
    (
        prop_oneof![Just(f32::NAN), -10.0f32..2000.0, Just(1e30)],
        prop_oneof![Just(f32::NAN), -300.0f32..1000.0, Just(f32::INFINITY)],
        prop_oneof![Just(0u32), 1u32..10_000, Just(u32::MAX)],
    )
        .prop_map(|(v, t, w)| Limits {
            max_voltage_v: v,
            max_temperature_c: t,
            watchdog_ms: w,
        })
}

fn calibration() -> impl Strategy<Value = Calibration> {
    let gain = prop_oneof![
        Just(f32::NAN),
        Just(0.0f32),
        -1.0f32..1.0,
        Just(1e-9),
        Just(1e9)
    ];
    (
        gain.clone(),
        prop_oneof![Just(f32::NAN), -1e6f32..1e6],
        gain,
        any::<i32>(),
        prop_oneof![Just(0.0f32), -10.0f32..1000.0],
    )
        .prop_map(|(g, o, p, z, l)| Calibration {
            thermocouple_c_per_count: g,
            thermocouple_offset_c: o,
            position_mm_per_count: p,
            position_zero_counts: z,
            length_mm: l,
        })
}

fn step() -> impl Strategy<Value = Step> {
    let rate = prop_oneof![
        Just(1e-30f32),
        Just(f32::MAX),
        0.0f32..2000.0,
        Just(100_000.0)
    ];
    prop_oneof![
        (-10.0f32..2000.0).prop_map(|v| Step::Send(Request::SetVoltage { voltage_v: v })),
        (-1.0f32..2000.0, -1.0f32..1e7).prop_map(|(v, d)| Step::Send(Request::Hold {
            voltage_v: v,
            duration_s: d
        })),
        rate.prop_map(|r| Step::Send(Request::StartStream { rate_hz: r })),
        Just(Step::Send(Request::StopStream)),
        limits().prop_map(|l| Step::Send(Request::SetLimits(l))),
        calibration().prop_map(|c| Step::Send(Request::SetCalibration(c))),
        Just(Step::Send(Request::ClearFault)),
        Just(Step::Send(Request::Heartbeat)),
        Just(Step::Send(Request::ReadSample)),
        Just(Step::Send(Request::Stop)),
        Just(Step::Send(Request::Hello)),
        (0u64..1u64 << 42, 0u64..10_000_000).prop_map(|(d, w)| Step::Silence(d, w)),
        prop_oneof![0i32..20_000, Just(i32::MAX), Just(i32::MIN)].prop_map(Step::Heat),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Whatever a host sends, and however long it stays silent: the voltage
    /// never exceeds the ceiling, silence past the watchdog ceiling always
    /// ends at 0 V, a wire above the raw ceiling always ends at 0 V whatever
    /// the calibration, and one poll sends a bounded number of frames.
    #[test]
    fn no_host_switches_the_safety_off(steps in proptest::collection::vec(step(), 1..60)) {
        let mut d = device();
        let raw_ceiling = d.ceilings().max_thermocouple_raw;
        for (k, step) in steps.into_iter().enumerate() {
            let mut silent_for = 0;
            match step {
                Step::Send(body) => {
                    let _ = d.handle(&Frame { seq: k as u16 + 1, body });
                }
                Step::Silence(device_us, wall_us) => {
                    d.board.t_us = d.board.t_us.saturating_add(device_us);
                    d.board.wall_us += wall_us;
                    silent_for = wall_us;
                }
                Step::Heat(counts) => d.board.temperature_counts = counts,
            }
            let frames = polled(&mut d);
            // Stream samples and run steps, plus the end of a hold and
            // the errors of a cancelled hold and run.
            prop_assert!(frames.len() <= MAX_EVENTS_PER_POLL + 3, "{} frames", frames.len());
            prop_assert!(d.board.max_applied_v <= CEILINGS.max_voltage_v);
            prop_assert!(d.voltage_v() <= d.limits().max_voltage_v);
            if silent_for > u64::from(CEILINGS.watchdog_ms) * 1000 {
                prop_assert_eq!(d.board.voltage_v, 0.0, "silent for {} µs", silent_for);
                prop_assert_eq!(d.flags() & (status::HOLDING | status::STREAMING), 0);
            }
            if d.board.temperature_counts > raw_ceiling {
                prop_assert_eq!(d.board.voltage_v, 0.0, "hot at {} counts", d.board.temperature_counts);
            }
            prop_assert!(d.limits().fits_under(&CEILINGS));
        }
    }
}

//! The shared device logic on a fake board: the safety interlocks.

use sma_daq::device::{Board, Ceilings, Device};
use sma_daq::protocol::{Calibration, ErrorCode, Frame, Limits, Request, Response, status};

/// A board whose clock and temperature the test sets.
#[derive(Default)]
struct Fake {
    t_us: u64,
    temperature_counts: i32,
    voltage_v: f32,
}

impl Board for Fake {
    fn ceilings(&self) -> Ceilings {
        Ceilings::for_sensor(
            Limits {
                max_voltage_v: 2.8,
                max_temperature_c: 150.0,
                watchdog_ms: 5000,
            },
            &Calibration::default(),
            20_000.0,
        )
    }
    fn thermocouple_raw(&mut self) -> i32 {
        self.temperature_counts
    }
    fn position_raw(&mut self) -> i32 {
        0
    }
    fn set_voltage(&mut self, voltage_v: f32) {
        self.voltage_v = voltage_v;
    }
    fn now_us(&mut self) -> u64 {
        self.t_us
    }
}

fn device() -> Device<Fake> {
    let mut d = Device::new(
        Fake {
            temperature_counts: 2100,
            ..Fake::default()
        },
        "fake",
        [0, 1, 0],
        0,
        1.0,
    );
    d.set_limits(Limits {
        max_voltage_v: 2.8,
        max_temperature_c: 120.0,
        watchdog_ms: 1000,
    })
    .expect("under the ceilings");
    d
}

fn ask(d: &mut Device<Fake>, body: Request<'static>) -> Option<Response> {
    d.handle(&Frame { seq: 1, body }).map(|f| f.body)
}

fn polled(d: &mut Device<Fake>) -> Vec<Frame<Response>> {
    let mut out = Vec::new();
    d.poll(&mut |f| out.push(f));
    out
}

#[test]
fn voltage_is_clamped_at_the_limit() {
    let mut d = device();
    match ask(&mut d, Request::SetVoltage { voltage_v: 5.0 }) {
        Some(Response::Sample(s)) => {
            assert_eq!(s.voltage_v, 2.8);
            assert!(s.status & status::CLAMPED != 0);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(d.board.voltage_v, 2.8);
    ask(&mut d, Request::SetVoltage { voltage_v: -1.0 });
    assert_eq!(d.board.voltage_v, 0.0);
    assert_eq!(
        ask(
            &mut d,
            Request::SetVoltage {
                voltage_v: f32::NAN
            }
        ),
        Some(Response::Error(ErrorCode::BadValue))
    );
}

#[test]
fn over_temperature_latches_zero_volts_until_cleared() {
    let mut d = device();
    ask(&mut d, Request::SetVoltage { voltage_v: 2.0 });
    d.board.temperature_counts = 12_500; // 125 °C at 0.01 °C per count
    polled(&mut d);
    assert_eq!(d.board.voltage_v, 0.0);
    assert!(d.flags() & status::OVER_TEMPERATURE != 0);
    d.board.temperature_counts = 3000; // cooled down: still latched
    assert_eq!(
        ask(&mut d, Request::SetVoltage { voltage_v: 1.0 }),
        Some(Response::Error(ErrorCode::Faulted))
    );
    assert_eq!(d.board.voltage_v, 0.0);
    assert_eq!(ask(&mut d, Request::ClearFault), Some(Response::Ack));
    assert!(matches!(
        ask(&mut d, Request::SetVoltage { voltage_v: 1.0 }),
        Some(Response::Sample(_))
    ));
    assert_eq!(d.board.voltage_v, 1.0);
}

#[test]
fn a_silent_host_trips_the_watchdog() {
    let mut d = device();
    assert_eq!(
        ask(
            &mut d,
            Request::Hold {
                voltage_v: 2.0,
                duration_s: 30.0
            }
        ),
        None,
        "a hold replies later"
    );
    d.board.t_us = 900_000;
    polled(&mut d);
    assert_eq!(d.board.voltage_v, 2.0, "within the watchdog time");
    d.board.t_us = 1_001_000;
    let out = polled(&mut d);
    assert_eq!(d.board.voltage_v, 0.0);
    assert!(d.flags() & status::WATCHDOG != 0);
    assert_eq!(out.len(), 1, "the pending hold is answered");
    assert_eq!(out[0].body, Response::Error(ErrorCode::Faulted));
    // Heartbeats keep it fed.
    let mut d = device();
    ask(&mut d, Request::SetVoltage { voltage_v: 1.5 });
    for k in 1..10 {
        d.board.t_us = k * 500_000;
        ask(&mut d, Request::Heartbeat);
        polled(&mut d);
    }
    assert_eq!(d.board.voltage_v, 1.5);
}

#[test]
fn a_hold_ends_on_time_and_streams_keep_their_period() {
    let mut d = device();
    ask(
        &mut d,
        Request::Hold {
            voltage_v: 1.0,
            duration_s: 0.5,
        },
    );
    d.board.t_us = 400_000;
    assert!(polled(&mut d).is_empty());
    assert_eq!(
        ask(
            &mut d,
            Request::Hold {
                voltage_v: 1.0,
                duration_s: 0.5
            }
        ),
        Some(Response::Error(ErrorCode::Busy))
    );
    d.board.t_us = 500_000;
    let out = polled(&mut d);
    assert!(matches!(out[0].body, Response::Sample(s) if s.time_us == 500_000));
    assert_eq!(out[0].seq, 1);
    ask(&mut d, Request::StartStream { rate_hz: 1000.0 });
    d.board.t_us = 510_000;
    let out = polled(&mut d);
    assert_eq!(out.len(), 10);
    for (i, f) in out.iter().enumerate() {
        assert_eq!(f.seq as usize, i);
        assert!(matches!(f.body, Response::Stream(s) if s.time_us == 501_000 + 1000 * i as u64));
    }
    assert_eq!(
        ask(
            &mut d,
            Request::Hold {
                voltage_v: 1.0,
                duration_s: -1.0
            }
        ),
        Some(Response::Error(ErrorCode::BadValue))
    );
    assert_eq!(
        ask(&mut d, Request::TableCommit),
        Some(Response::Error(ErrorCode::Unsupported))
    );
}

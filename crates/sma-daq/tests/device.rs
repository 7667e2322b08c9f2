//! The shared device logic on a fake board: the safety interlocks, and
//! what the sample says of the board's voltage and current sense.

use sma_daq::device::{Board, Ceilings, Device};
use sma_daq::protocol::{
    Calibration, ErrorCode, Frame, Limits, MAX_WIRE_FRAME, Request, Response, Sample, capability,
    decode, encode, status,
};

/// A board whose clock and temperature the test sets; with `sag`, it
/// measures the voltage across the wire (the commanded one times `sag`),
/// with `ohms`, the current through it (that voltage over `ohms`).
#[derive(Default)]
struct Fake {
    t_us: u64,
    temperature_counts: i32,
    voltage_v: f32,
    sag: Option<f32>,
    ohms: Option<f32>,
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
    fn measured_voltage_v(&mut self) -> Option<f32> {
        self.sag.map(|k| self.voltage_v * k)
    }
    fn current_a(&mut self) -> Option<f32> {
        let across = self.voltage_v * self.sag.unwrap_or(1.0);
        self.ohms.map(|r| across / r)
    }
    fn now_us(&mut self) -> u64 {
        self.t_us
    }
}

fn device() -> Device<Fake> {
    device_on(Fake::default())
}

fn device_on(board: Fake) -> Device<Fake> {
    let mut d = Device::new(
        Fake {
            temperature_counts: 2100,
            ..board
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

fn sample_at(d: &mut Device<Fake>, voltage_v: f32) -> Sample {
    match ask(d, Request::SetVoltage { voltage_v }) {
        Some(Response::Sample(s)) => s,
        other => panic!("SetVoltage {voltage_v}: {other:?}"),
    }
}

#[test]
fn the_sample_carries_the_boards_measured_voltage_and_current() {
    let mut d = device_on(Fake {
        sag: Some(0.95),
        ohms: Some(2.5),
        ..Fake::default()
    });
    let caps = match ask(&mut d, Request::Hello) {
        Some(Response::Hello(info)) => info.capabilities,
        other => panic!("{other:?}"),
    };
    assert_eq!(
        caps & (capability::MEASURES_VOLTAGE | capability::MEASURES_CURRENT),
        capability::MEASURES_VOLTAGE | capability::MEASURES_CURRENT,
        "{caps:#b}"
    );
    let s = sample_at(&mut d, 2.0);
    assert_eq!(s.commanded_v, 2.0, "{s:?}");
    assert_eq!(s.voltage_v, 2.0 * 0.95, "the measured voltage: {s:?}");
    assert_eq!(s.current_a, 2.0 * 0.95 / 2.5, "{s:?}");
    assert!(s.has_current());
    assert!((s.resistance_ohm() - 2.5).abs() < 1e-5, "{s:?}");
    assert!((s.power_w() - 1.9 * 0.76).abs() < 1e-5, "{s:?}");
    // Clamped: the commanded voltage is the limit, the measured one sags
    // below it.
    let s = sample_at(&mut d, 5.0);
    assert_eq!(s.commanded_v, 2.8, "{s:?}");
    assert_eq!(s.voltage_v, 2.8 * 0.95, "{s:?}");
    assert!(s.status & status::CLAMPED != 0);
    // At rest no current flows: no resistance, but a current of 0.
    let s = sample_at(&mut d, 0.0);
    assert_eq!(s.current_a, 0.0, "{s:?}");
    assert!(s.has_current());
    assert!(s.resistance_ohm().is_nan(), "{s:?}");
    // A streamed sample carries them too.
    ask(&mut d, Request::SetVoltage { voltage_v: 1.0 });
    ask(&mut d, Request::StartStream { rate_hz: 100.0 });
    d.board.t_us = 10_000;
    let out = polled(&mut d);
    match out.as_slice() {
        [
            Frame {
                body: Response::Stream(s),
                ..
            },
        ] => {
            assert_eq!((s.commanded_v, s.voltage_v), (1.0, 0.95), "{s:?}");
            assert_eq!(s.current_a, 0.95 / 2.5, "{s:?}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_board_without_sense_reports_the_commanded_voltage_and_no_current() {
    let mut d = device();
    let info = match ask(&mut d, Request::Hello) {
        Some(Response::Hello(info)) => info,
        other => panic!("{other:?}"),
    };
    assert_eq!(
        info.capabilities & (capability::MEASURES_VOLTAGE | capability::MEASURES_CURRENT),
        0,
        "{:#b}",
        info.capabilities
    );
    let s = sample_at(&mut d, 2.0);
    assert_eq!((s.voltage_v, s.commanded_v), (2.0, 2.0), "{s:?}");
    assert!(s.current_a.is_nan(), "{s:?}");
    assert!(!s.has_current());
    assert!(s.resistance_ohm().is_nan());
    assert!(s.power_w().is_nan());
    // The NaN crosses the wire as a NaN.
    let mut wire = [0u8; MAX_WIRE_FRAME];
    let n = encode(
        &Frame {
            seq: 1,
            body: Response::Sample(s),
        },
        &mut wire,
    )
    .expect("fits");
    match decode::<Response>(&mut wire[..n - 1])
        .expect("decodes")
        .body
    {
        Response::Sample(back) => {
            assert!(back.current_a.is_nan());
            assert_eq!((back.voltage_v, back.commanded_v), (2.0, 2.0));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_board_with_a_shunt_only_reports_current_over_the_commanded_voltage() {
    let mut d = device_on(Fake {
        ohms: Some(2.0),
        ..Fake::default()
    });
    let caps = match ask(&mut d, Request::Hello) {
        Some(Response::Hello(info)) => info.capabilities,
        other => panic!("{other:?}"),
    };
    assert_eq!(
        caps & (capability::MEASURES_VOLTAGE | capability::MEASURES_CURRENT),
        capability::MEASURES_CURRENT,
        "{caps:#b}"
    );
    let s = sample_at(&mut d, 1.0);
    assert_eq!((s.voltage_v, s.commanded_v, s.current_a), (1.0, 1.0, 0.5));
    assert_eq!(s.resistance_ohm(), 2.0);
}

//! `Move`: a fast move's forcing and hold in one request, switched on the
//! device's own clock, with every interlock of a `Hold`.

use sma_daq::device::{Board, Ceilings, Device};
use sma_daq::protocol::{
    Calibration, ErrorCode, Frame, Limits, Request, Response, capability, status,
};

/// A board that records each voltage with the device time it was applied
/// at (the time the physics was last brought to).
#[derive(Default)]
struct Clocked {
    t_us: u64,
    at_us: u64,
    temperature_counts: i32,
    voltage_v: f32,
    applied: Vec<(u64, f32)>,
}

impl Board for Clocked {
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
        self.applied.push((self.at_us, voltage_v));
    }
    fn now_us(&mut self) -> u64 {
        self.t_us
    }
    fn advance_to(&mut self, time_us: u64) {
        self.at_us = self.at_us.max(time_us);
    }
}

fn device() -> Device<Clocked> {
    let mut d = Device::new(
        Clocked {
            temperature_counts: 2100,
            ..Clocked::default()
        },
        "clocked",
        [0, 1, 0],
        0,
        1.0,
    );
    d.set_limits(Limits {
        max_voltage_v: 2.8,
        max_temperature_c: 120.0,
        watchdog_ms: 5000,
    })
    .expect("under the ceilings");
    d
}

fn ask(d: &mut Device<Clocked>, body: Request<'static>) -> Option<Response> {
    d.handle(&Frame { seq: 7, body }).map(|f| f.body)
}

fn polled_at(d: &mut Device<Clocked>, t_us: u64) -> Vec<Frame<Response>> {
    d.board.t_us = t_us;
    let mut out = Vec::new();
    d.poll(&mut |f| out.push(f));
    out
}

fn fast(drive_v: f32, drive_s: f32, hold_v: f32, hold_s: f32) -> Request<'static> {
    Request::Move {
        drive_v,
        drive_s,
        hold_v,
        hold_s,
    }
}

#[test]
fn a_move_is_advertised_and_switches_at_its_own_time() {
    let mut d = device();
    match ask(&mut d, Request::Hello) {
        Some(Response::Hello(info)) => assert!(info.capabilities & capability::MOVES != 0),
        other => panic!("{other:?}"),
    }
    assert_eq!(
        ask(&mut d, fast(2.8, 0.5, 1.0, 1.0)),
        None,
        "answered at its end"
    );
    assert!(polled_at(&mut d, 300_000).is_empty());
    assert_eq!(d.board.voltage_v, 2.8);
    assert!(polled_at(&mut d, 600_000).is_empty());
    assert_eq!(d.board.voltage_v, 1.0);
    let end = polled_at(&mut d, 1_600_000);
    match &end[..] {
        [
            Frame {
                seq: 7,
                body: Response::Sample(s),
            },
        ] => {
            assert_eq!(s.commanded_v, 1.0);
            assert_eq!(s.time_us, 1_500_000, "stamped at the move's end");
        }
        other => panic!("{other:?}"),
    }
    // The switch was made at 0.5 s, where the forcing ended, although the
    // loop first looked at 0.6 s.
    assert_eq!(d.board.applied.last(), Some(&(500_000, 1.0)));
}

#[test]
fn a_late_loop_still_switches_before_the_samples_after_it() {
    let mut d = device();
    assert_eq!(
        ask(&mut d, Request::StartStream { rate_hz: 10.0 }),
        Some(Response::Ack)
    );
    assert_eq!(ask(&mut d, fast(2.8, 0.25, 0.5, 0.5)), None);
    // One poll, long after the whole move: the samples at 0.1 and 0.2 s
    // saw the forcing, those from 0.3 s the hold, and the reply came.
    let frames = polled_at(&mut d, 2_000_000);
    let streamed: Vec<(u64, f32)> = frames
        .iter()
        .filter_map(|f| match &f.body {
            Response::Stream(s) => Some((s.time_us, s.commanded_v)),
            _ => None,
        })
        .collect();
    assert!(streamed.len() >= 7, "{streamed:?}");
    for (t, v) in &streamed {
        let want = if *t < 250_000 { 2.8 } else { 0.5 };
        assert_eq!(*v, want, "sample at {t} µs: {streamed:?}");
    }
    assert!(
        frames
            .iter()
            .any(|f| matches!(&f.body, Response::Sample(s) if s.time_us == 750_000)),
        "{frames:?}"
    );
    assert!(
        d.board.applied.contains(&(250_000, 0.5)),
        "{:?}",
        d.board.applied
    );
}

#[test]
fn a_move_keeps_the_limits_and_the_cutoff() {
    let mut d = device();
    // The limit in force caps the forcing, not only a hold.
    d.set_limits(Limits {
        max_voltage_v: 2.0,
        max_temperature_c: 120.0,
        watchdog_ms: 5000,
    })
    .expect("tighter");
    assert_eq!(ask(&mut d, fast(2.8, 0.5, 1.0, 0.5)), None);
    assert_eq!(d.board.voltage_v, 2.0);
    assert!(d.flags() & status::CLAMPED != 0);
    // Busy while it runs; bad durations and voltages refused.
    assert_eq!(
        ask(&mut d, fast(1.0, 0.1, 1.0, 0.1)),
        Some(Response::Error(ErrorCode::Busy))
    );
    // Too hot during the forcing: 0 V, the move ends with the fault.
    d.board.temperature_counts = 12_500;
    let frames = polled_at(&mut d, 200_000);
    assert_eq!(d.board.voltage_v, 0.0);
    assert!(
        frames
            .iter()
            .any(|f| f.seq == 7 && f.body == Response::Error(ErrorCode::Faulted)),
        "{frames:?}"
    );
    // Nothing switches it back on after the fault.
    polled_at(&mut d, 900_000);
    assert_eq!(d.board.voltage_v, 0.0);
    let mut d = device();
    for bad in [
        fast(1.0, -0.1, 1.0, 1.0),
        fast(1.0, 0.1, 1.0, f32::NAN),
        fast(1.0, 0.1, f32::INFINITY, 1.0),
        fast(f32::NAN, 0.1, 1.0, 1.0),
        fast(1.0, 2.0e6, 1.0, 1.0),
    ] {
        assert_eq!(
            ask(&mut d, bad.clone()),
            Some(Response::Error(ErrorCode::BadValue)),
            "{bad:?}"
        );
        assert_eq!(d.board.voltage_v, 0.0, "{bad:?}");
    }
    // A Stop ends a move mid-forcing at 0 V.
    assert_eq!(ask(&mut d, fast(2.8, 1.0, 1.0, 1.0)), None);
    assert_eq!(d.board.voltage_v, 2.8);
    ask(&mut d, Request::Stop);
    assert_eq!(d.board.voltage_v, 0.0);
    polled_at(&mut d, 1_500_000);
    assert_eq!(
        d.board.voltage_v, 0.0,
        "the hold must not start after a Stop"
    );
}

#[test]
fn a_silent_host_during_a_move_trips_the_watchdog() {
    let mut d = device();
    assert_eq!(ask(&mut d, fast(2.8, 10.0, 1.0, 10.0)), None);
    assert_eq!(d.board.voltage_v, 2.8);
    // No frame for longer than the 5 s watchdog, mid-forcing: 0 V, the
    // move answered with the fault, and its hold never starts.
    let frames = polled_at(&mut d, 6_000_000);
    assert_eq!(d.board.voltage_v, 0.0);
    assert!(d.flags() & status::WATCHDOG != 0);
    assert!(
        frames
            .iter()
            .any(|f| f.seq == 7 && f.body == Response::Error(ErrorCode::Faulted)),
        "{frames:?}"
    );
    polled_at(&mut d, 12_000_000);
    assert_eq!(d.board.voltage_v, 0.0);
}

/// A move's forcing is not a hold in the device's history (the host's
/// table loop never sees it as one): from 0 V, forcing with the supply
/// limit then holding 1 V is one upward change on the major branch. Were
/// the forcing a hold, the history would read a saturation, then a
/// reversal downward.
#[test]
fn a_moves_forcing_is_not_a_hold_in_the_history() {
    let mut d = device();
    assert_eq!(ask(&mut d, fast(2.8, 0.5, 1.0, 1.0)), None);
    polled_at(&mut d, 600_000);
    assert_eq!(d.board.voltage_v, 1.0);
    let h = *d.history();
    assert!(h.heating, "{h:?}");
    assert_eq!(h.last_voltage_v(), 1.0, "{h:?}");
}

//! Frames round-trip, damage is caught, values widen by their decimals.

use super::*;

#[test]
fn frames_round_trip() {
    let mut wire = [0u8; MAX_WIRE_FRAME];
    let f = Frame {
        seq: 7,
        body: Request::Hold {
            voltage_v: 1.5,
            duration_s: 15.0,
        },
    };
    let n = encode(&f, &mut wire).expect("fits");
    assert_eq!(wire[n - 1], 0);
    assert!(!wire[..n - 1].contains(&0));
    let back: Frame<Request> = decode(&mut wire[..n - 1]).expect("valid");
    assert_eq!(back, f);
    let mut chunk = [0u8; MAX_WIRE_FRAME];
    let data = [0u8, 1, 2, 0, 255];
    let f = Frame {
        seq: 1,
        body: Request::TableChunk {
            offset: 64,
            data: &data,
        },
    };
    let n = encode(&f, &mut chunk).expect("fits");
    let back: Frame<Request> = decode(&mut chunk[..n - 1]).expect("valid");
    assert_eq!(back, f);
}

#[test]
fn wide_keeps_the_devices_decimal() {
    assert_eq!(wide(2.8), 2.8);
    assert_eq!(wide(37.12), 37.12);
    assert_eq!(wide(-0.0005), -0.0005);
    assert_eq!(wide(f32::MAX), 3.4028235e38);
    assert_eq!(wide(f32::from_bits(1)), 1e-45, "the smallest subnormal");
    assert!(wide(f32::NAN).is_nan());
    assert_eq!(wide(f32::INFINITY), f64::INFINITY);
}

#[test]
fn a_flipped_bit_is_caught() {
    let mut wire = [0u8; MAX_WIRE_FRAME];
    let n = encode(
        &Frame {
            seq: 3,
            body: Response::Ack,
        },
        &mut wire,
    )
    .expect("fits");
    wire[1] ^= 0x10;
    let r: Result<Frame<Response>, _> = decode(&mut wire[..n - 1]);
    assert!(r.is_err());
}

/// An endpoint goes on the wire as its request `wire`, under its own name,
/// and takes only its own kind of reply (`good`, carrying `payload`).
fn check<E: Endpoint>(e: &E, wire: Request<'_>, good: Response, payload: E::Reply)
where
    E::Reply: PartialEq + core::fmt::Debug,
{
    assert_eq!(e.request(), wire);
    assert_eq!(E::NAME, wire.name());
    for wrong in [
        Response::Error(ErrorCode::Busy),
        Response::Stream(sample()),
        Response::Ack,
        Response::Sample(sample()),
        Response::Hello(info()),
    ] {
        let own = core::mem::discriminant(&wrong) == core::mem::discriminant(&good);
        match E::reply(wrong.clone()) {
            Ok(_) => assert!(own, "{} took {wrong:?}", E::NAME),
            Err(back) => assert!(!own && back == wrong, "{} refused {wrong:?}", E::NAME),
        }
    }
    assert_eq!(E::reply(good), Ok(payload), "{}", E::NAME);
}

/// The endpoints whose reply carries a payload.
#[test]
fn endpoints_with_a_payload_take_only_their_reply() {
    use super::endpoint::*;
    let s = sample();
    let info = info();
    let table = TableInfo {
        slot: 1,
        generation: 2,
        length: 3,
        crc32: 4,
        counts: [1, 2, 3, 4],
        tolerance: 0.0005,
        hold_s: 1.0,
    };
    let report = RunReport {
        reached: true,
        actions: 2,
        sample: s,
        started_us: 1,
    };
    check(&Hello, Request::Hello, Response::Hello(info), info);
    check(
        &SetVoltage { voltage_v: 1.5 },
        Request::SetVoltage { voltage_v: 1.5 },
        Response::Sample(s),
        s,
    );
    check(
        &Hold {
            voltage_v: 1.5,
            duration_s: 15.0,
        },
        Request::Hold {
            voltage_v: 1.5,
            duration_s: 15.0,
        },
        Response::Sample(s),
        s,
    );
    let mv = Move {
        drive_v: 2.8,
        drive_s: 0.5,
        hold_v: 1.2,
        hold_s: 1.0,
    };
    let wire = Request::Move {
        drive_v: 2.8,
        drive_s: 0.5,
        hold_v: 1.2,
        hold_s: 1.0,
    };
    check(&mv, wire, Response::Sample(s), s);
    check(&ReadSample, Request::ReadSample, Response::Sample(s), s);
    check(
        &TableCommit,
        Request::TableCommit,
        Response::Table(table),
        table,
    );
    check(
        &TableVerify,
        Request::TableVerify,
        Response::Table(table),
        table,
    );
    let run = RunToGoal {
        goal_strain: 0.02,
        tolerance: 0.0005,
        max_actions: 50,
    };
    let wire = Request::RunToGoal {
        goal_strain: 0.02,
        tolerance: 0.0005,
        max_actions: 50,
    };
    check(&run, wire, Response::Run(report), report);
    // An `Ack` is no sample.
    assert_eq!(ReadSample::reply(Response::Ack), Err(Response::Ack));
}

/// The endpoints answered with `Ack`.
#[test]
fn acknowledged_endpoints_take_only_an_ack() {
    use super::endpoint::*;
    check(
        &StartStream { rate_hz: 10.0 },
        Request::StartStream { rate_hz: 10.0 },
        Response::Ack,
        (),
    );
    check(&StopStream, Request::StopStream, Response::Ack, ());
    let limits = Limits::default();
    check(
        &SetLimits(limits),
        Request::SetLimits(limits),
        Response::Ack,
        (),
    );
    let c = Calibration::default();
    check(
        &SetCalibration(c),
        Request::SetCalibration(c),
        Response::Ack,
        (),
    );
    check(&ClearFault, Request::ClearFault, Response::Ack, ());
    check(&Heartbeat, Request::Heartbeat, Response::Ack, ());
    check(
        &TableBegin {
            length: 4096,
            crc32: 7,
        },
        Request::TableBegin {
            length: 4096,
            crc32: 7,
        },
        Response::Ack,
        (),
    );
    let data = [1u8, 2, 3];
    check(
        &TableChunk {
            offset: 128,
            data: &data,
        },
        Request::TableChunk {
            offset: 128,
            data: &data,
        },
        Response::Ack,
        (),
    );
    check(&Stop, Request::Stop, Response::Ack, ());
    // A sample is no `Ack`.
    let s = sample();
    assert_eq!(Stop::reply(Response::Sample(s)), Err(Response::Sample(s)));
}

fn sample() -> Sample {
    Sample {
        time_us: 15_000_000,
        voltage_v: 1.49,
        commanded_v: 1.5,
        current_a: 0.582,
        thermocouple_raw: 3712,
        temperature_c: 37.12,
        position_raw: 4551,
        contraction_mm: 0.4551,
        strain: 0.0035,
        status: 0,
    }
}

fn info() -> DeviceInfo {
    DeviceInfo {
        protocol_version: PROTOCOL_VERSION,
        name: [0; 16],
        firmware_version: [0, 1, 0],
        capabilities: 0,
        limits: Limits::default(),
        ceilings: Limits::default(),
        max_stream_wall_hz: 1.0,
        time_scale: 1.0,
    }
}

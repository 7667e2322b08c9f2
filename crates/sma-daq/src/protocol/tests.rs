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

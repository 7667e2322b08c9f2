//! The codec over random byte streams: no panic, corrupted frames refused,
//! and the stream resynchronizes at the next delimiter.

use proptest::prelude::*;
use sma_daq::protocol::{
    Accumulator, Fed, Frame, MAX_WIRE_FRAME, Request, Response, Sample, decode, encode,
};

fn wire_of(frame: &Frame<Response>) -> Vec<u8> {
    let mut buf = [0u8; MAX_WIRE_FRAME];
    let n = encode(frame, &mut buf).expect("fits");
    buf[..n].to_vec()
}

fn sample(i: u16) -> Frame<Response> {
    Frame {
        seq: i,
        body: Response::Sample(Sample {
            time_us: u64::from(i) * 1000,
            voltage_v: 1.25,
            commanded_v: 1.25,
            current_a: 0.5,
            thermocouple_raw: 5000 + i32::from(i),
            temperature_c: 50.0,
            position_raw: 40_000,
            contraction_mm: 4.0,
            strain: 0.03,
            status: 0,
        }),
    }
}

/// Every frame decoded from a byte stream.
fn frames(bytes: &[u8]) -> (Vec<Frame<Response>>, usize) {
    let mut acc = Accumulator::new();
    let mut out = Vec::new();
    let mut refused = 0;
    for &b in bytes {
        match acc.feed(b) {
            Fed::Pending => {}
            Fed::Oversized => refused += 1,
            Fed::Frame(f) => match decode::<Response>(f) {
                Ok(frame) => out.push(frame),
                Err(_) => refused += 1,
            },
        }
    }
    (out, refused)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn garbage_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..4096)) {
        let _ = frames(&bytes);
        let mut acc = Accumulator::new();
        for &b in &bytes {
            if let Fed::Frame(f) = acc.feed(b) {
                let _ = decode::<Request<'_>>(f);
            }
        }
    }

    #[test]
    fn garbage_between_frames_costs_nothing_but_itself(
        junk in prop::collection::vec(prop::collection::vec(1u8..=255, 0..300), 1..8)
    ) {
        // Frames separated by arbitrary non-zero junk (one frame's worth of
        // noise, then a delimiter): every real frame still decodes, in order.
        let mut stream = Vec::new();
        let n = junk.len();
        for (i, j) in junk.iter().enumerate() {
            stream.extend_from_slice(j);
            stream.push(0);
            stream.extend_from_slice(&wire_of(&sample(i as u16)));
        }
        let (out, _) = frames(&stream);
        prop_assert_eq!(out.iter().map(|f| f.seq).collect::<Vec<_>>(), (0..n as u16).collect::<Vec<_>>());
    }

    #[test]
    fn a_flipped_bit_is_refused_and_the_next_frame_survives(which in 0usize..1000, bit in 0u8..8) {
        let a = wire_of(&sample(1));
        let b = wire_of(&sample(2));
        let mut bad = a.clone();
        let i = which % (bad.len() - 1); // not the delimiter
        bad[i] ^= 1 << bit;
        let mut stream = bad.clone();
        stream.extend_from_slice(&b);
        let (out, _) = frames(&stream);
        // The corrupted frame never decodes as the original; the next one does.
        prop_assert!(!out.iter().any(|f| *f == sample(1)));
        // Bound first: Rust 1.87 (the MSRV) drops the temporary inside the macro.
        let next = sample(2);
        prop_assert_eq!(out.last(), Some(&next));
    }

    #[test]
    fn a_truncated_frame_is_refused_and_the_next_survives(cut in 1usize..40) {
        let a = wire_of(&sample(1));
        let b = wire_of(&sample(2));
        let cut = cut.min(a.len() - 2);
        let mut stream = a[..cut].to_vec();
        stream.push(0);
        stream.extend_from_slice(&b);
        let (out, refused) = frames(&stream);
        prop_assert_eq!(out, vec![sample(2)]);
        prop_assert_eq!(refused, 1);
    }

    #[test]
    fn an_oversized_frame_is_dropped_and_the_next_survives(len in MAX_WIRE_FRAME + 1..4 * MAX_WIRE_FRAME) {
        let mut stream = vec![0x55u8; len];
        stream.push(0);
        stream.extend_from_slice(&wire_of(&sample(9)));
        let (out, refused) = frames(&stream);
        prop_assert_eq!(out, vec![sample(9)]);
        prop_assert_eq!(refused, 1);
    }

    #[test]
    fn requests_round_trip(v in -10.0f32..10.0, d in 0.0f32..100.0, seq in any::<u16>(),
                           data in prop::collection::vec(any::<u8>(), 0..128)) {
        for body in [
            Request::Hold { voltage_v: v, duration_s: d },
            Request::SetVoltage { voltage_v: v },
            Request::TableChunk { offset: seq.into(), data: &data },
            Request::Heartbeat,
        ] {
            let f = Frame { seq, body };
            let mut buf = [0u8; MAX_WIRE_FRAME];
            let n = encode(&f, &mut buf).expect("fits");
            prop_assert!(!buf[..n - 1].contains(&0));
            let back: Frame<Request<'_>> = decode(&mut buf[..n - 1]).expect("decodes");
            prop_assert_eq!(back, f);
        }
    }
}

/// The example frames of docs/protocol.md, read from the file itself: each
/// decodes to the message the docs name, and the message encodes back to
/// the docs' postcard and wire bytes.
#[test]
fn the_documented_example_frames_decode_from_the_docs() {
    use sma_daq::protocol::{Frame, MAX_WIRE_FRAME, Request, Response, decode, encode};
    let docs = include_str!("../../../docs/protocol.md");
    let hex = |line: &str, prefix: &str| -> Vec<u8> {
        line.strip_prefix(prefix)
            .unwrap_or_else(|| panic!("{prefix} line expected, found {line:?}"))
            .split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).expect("hex byte"))
            .collect()
    };
    let mut lines = docs.lines();
    let mut checked = 0;
    while let Some(line) = lines.next() {
        let Some(rest) = line.strip_prefix("example ") else {
            continue;
        };
        let (head, message) = rest.split_once(": ").expect("example KIND seq N: MESSAGE");
        let mut head = head.split_whitespace();
        let kind = head.next().expect("kind");
        assert_eq!(head.next(), Some("seq"), "{line}");
        let seq: u16 = head.next().expect("seq").parse().expect("number");
        let postcard_bytes = hex(lines.next().expect("postcard line"), "postcard:");
        let wire = hex(lines.next().expect("wire line"), "wire:");
        assert_eq!(wire.last(), Some(&0), "{line}: a wire frame ends with 0x00");
        let mut buf = wire.clone();
        let n = buf.len() - 1;
        let mut out = [0u8; MAX_WIRE_FRAME];
        let (debug, raw, m) = match kind {
            "request" => {
                let f: Frame<Request> = decode(&mut buf[..n]).expect("decodes");
                assert_eq!(f.seq, seq, "{line}");
                let m = encode(&f, &mut out).expect("encodes");
                (
                    format!("{:?}", f.body),
                    postcard::to_allocvec(&f).expect("postcard"),
                    m,
                )
            }
            "response" => {
                let f: Frame<Response> = decode(&mut buf[..n]).expect("decodes");
                assert_eq!(f.seq, seq, "{line}");
                let m = encode(&f, &mut out).expect("encodes");
                (
                    format!("{:?}", f.body),
                    postcard::to_allocvec(&f).expect("postcard"),
                    m,
                )
            }
            other => panic!("{line}: kind {other}"),
        };
        assert_eq!(debug, message, "{line}");
        assert_eq!(raw, postcard_bytes, "{line}: postcard bytes");
        assert_eq!(&out[..m], wire.as_slice(), "{line}: wire bytes");
        checked += 1;
    }
    assert!(checked >= 12, "only {checked} examples found in the docs");
}

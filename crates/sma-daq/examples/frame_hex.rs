//! Prints example frames in hex, as in docs/protocol.md.
//!
//! `cargo run -p sma-daq --example frame_hex`

use sma_daq::protocol::{Frame, MAX_WIRE_FRAME, Request, Response, Sample, encode};

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn main() {
    let mut wire = [0u8; MAX_WIRE_FRAME];
    let hold = Frame {
        seq: 1,
        body: Request::Hold {
            voltage_v: 1.5,
            duration_s: 15.0,
        },
    };
    let raw = postcard::to_allocvec(&hold).expect("encodes");
    let n = encode(&hold, &mut wire).expect("fits");
    println!("Hold {{ voltage_v: 1.5, duration_s: 15.0 }}, seq 1");
    println!("  postcard: {}", hex(&raw));
    println!("  on the wire: {}", hex(&wire[..n]));
    let reply = Frame {
        seq: 1,
        body: Response::Sample(Sample {
            time_us: 15_000_000,
            voltage_v: 1.5,
            thermocouple_raw: 3712,
            temperature_c: 37.12,
            position_raw: 4551,
            contraction_mm: 0.4551,
            strain: 0.0035,
            status: 0,
        }),
    };
    let raw = postcard::to_allocvec(&reply).expect("encodes");
    let n = encode(&reply, &mut wire).expect("fits");
    println!("Sample reply, seq 1");
    println!("  postcard: {}", hex(&raw));
    println!("  on the wire: {}", hex(&wire[..n]));
}

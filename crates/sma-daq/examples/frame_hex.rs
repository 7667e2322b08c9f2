//! Prints the example frames of docs/protocol.md, in the form the docs give
//! them (a test decodes the docs' copy of these lines).
//!
//! `cargo run -p sma-daq --example frame_hex`

use serde::Serialize;
use sma_daq::protocol::{
    Calibration, DeviceInfo, ErrorCode, Frame, Limits, MAX_WIRE_FRAME, PROTOCOL_VERSION, Request,
    Response, RunReport, Sample, capability, encode,
};

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn show<T: Serialize + core::fmt::Debug>(kind: &str, frame: &Frame<T>) {
    let mut wire = [0u8; MAX_WIRE_FRAME];
    let raw = postcard::to_allocvec(frame).expect("encodes");
    let n = encode(frame, &mut wire).expect("fits");
    println!("example {kind} seq {}: {:?}", frame.seq, frame.body);
    println!("postcard: {}", hex(&raw));
    println!("wire:     {}", hex(&wire[..n]));
    println!();
}

fn main() {
    let sample = Sample {
        time_us: 15_000_000,
        // A supply that sags 10 mV under the load; 0.582 A through 2.56 Ω.
        voltage_v: 1.49,
        commanded_v: 1.5,
        current_a: 0.582,
        thermocouple_raw: 3712,
        temperature_c: 37.12,
        position_raw: 4551,
        contraction_mm: 0.4551,
        strain: 0.0035,
        status: 0,
    };
    let mut name = [0u8; 16];
    name[..11].copy_from_slice(b"sma-virtual");
    show(
        "request",
        &Frame {
            seq: 1,
            body: Request::Hello,
        },
    );
    show(
        "response",
        &Frame {
            seq: 1,
            body: Response::Hello(DeviceInfo {
                protocol_version: PROTOCOL_VERSION,
                name,
                firmware_version: [0, 1, 0],
                capabilities: capability::HOLD
                    | capability::STREAM
                    | capability::POLICY_TABLE
                    | capability::SIMULATED
                    | capability::MEASURES_VOLTAGE
                    | capability::MEASURES_CURRENT,
                limits: Limits::default(),
                ceilings: Limits {
                    max_voltage_v: 2.8,
                    max_temperature_c: 150.0,
                    watchdog_ms: 5000,
                },
                max_stream_wall_hz: 20_000.0,
                time_scale: 1000.0,
            }),
        },
    );
    show(
        "request",
        &Frame {
            seq: 2,
            body: Request::SetLimits(Limits {
                max_voltage_v: 2.5,
                max_temperature_c: 90.0,
                watchdog_ms: 1000,
            }),
        },
    );
    show(
        "request",
        &Frame {
            seq: 3,
            body: Request::SetCalibration(Calibration::default()),
        },
    );
    show(
        "request",
        &Frame {
            seq: 4,
            body: Request::Hold {
                voltage_v: 1.5,
                duration_s: 15.0,
            },
        },
    );
    show(
        "response",
        &Frame {
            seq: 4,
            body: Response::Sample(sample),
        },
    );
    show(
        "request",
        &Frame {
            seq: 5,
            body: Request::StartStream { rate_hz: 10.0 },
        },
    );
    show(
        "response",
        &Frame {
            seq: 0,
            body: Response::Stream(Sample {
                status: 1 << 3,
                ..sample
            }),
        },
    );
    show(
        "response",
        &Frame {
            seq: 6,
            body: Response::Error(ErrorCode::BadValue),
        },
    );
    table_frames(sample);
}

/// The frames of a table transfer and a standalone run (sequence 7 on).
fn table_frames(sample: Sample) {
    show(
        "request",
        &Frame {
            seq: 7,
            body: Request::TableBegin {
                length: 4096,
                crc32: 0x1234_5678,
            },
        },
    );
    show(
        "request",
        &Frame {
            seq: 8,
            body: Request::TableChunk {
                offset: 128,
                data: &[0, 1, 2, 3],
            },
        },
    );
    show(
        "request",
        &Frame {
            seq: 9,
            body: Request::RunToGoal {
                goal_strain: 0.02,
                tolerance: 0.0005,
                max_actions: 50,
            },
        },
    );
    show(
        "response",
        &Frame {
            seq: 9,
            body: Response::Run(RunReport {
                reached: true,
                actions: 2,
                sample,
                started_us: 1_500_000,
            }),
        },
    );
}

//! The measured voltage and current: the virtual device's current is
//! `V / R(ξ, T)` of its model wire, a version-2 device is refused by name,
//! and the larger version-3 sample still fits the link's stream rate.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use sma_daq::driver::{Daq, DaqError};
use sma_daq::protocol::{
    Accumulator, DeviceInfo, Fed, Frame, Limits, MAX_FRAME, MAX_WIRE_FRAME, PROTOCOL_VERSION,
    Request, Response, RunReport, Sample, capability, decode, encode,
};
use sma_daq::virtual_device::{VirtualDevice, preset_device};
use sma_model::RigPreset;
use sma_model::presets::BENCH_NOISE;
use tokio::io::AsyncWriteExt;

mod on_pty;
use on_pty::{on_pty, read_some};

fn ask(d: &mut VirtualDevice, body: Request<'static>) -> Option<Response> {
    d.handle(&Frame { seq: 1, body }).map(|f| f.body)
}

/// Holds `voltage_v` for `for_us` of device time, then the sample there
/// and the model's resistance at that instant.
fn held(d: &mut VirtualDevice, voltage_v: f32, for_us: u64) -> (Sample, f64) {
    let until_us = match ask(d, Request::SetVoltage { voltage_v }) {
        Some(Response::Sample(s)) => s.time_us + for_us,
        other => panic!("{other:?}"),
    };
    loop {
        // Keeps the (wall-clock) watchdog fed however slow the machine is.
        ask(d, Request::Heartbeat);
        let s = d.sample();
        if s.time_us >= until_us {
            // The sample stepped the wire to its time; nothing has since.
            return (s, d.board.resistance_ohm());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn the_virtual_devices_current_is_its_models_voltage_over_resistance() {
    for preset in [RigPreset::Flexinol, RigPreset::Dynalloy] {
        let cfg = preset.config();
        let ratio = cfg.physics.austenite_resistance_ratio;
        let mut d = preset_device(preset, 10_000.0, BENCH_NOISE, 7).expect("device");
        let caps = match ask(&mut d, Request::Hello) {
            Some(Response::Hello(info)) => info.capabilities,
            other => panic!("{other:?}"),
        };
        let both = capability::MEASURES_VOLTAGE | capability::MEASURES_CURRENT;
        assert_eq!(caps & both, both, "{preset:?}: {caps:#b}");

        let (cold, r_cold) = held(&mut d, 0.3, 0);
        let (hot, r_hot) = held(&mut d, 2.8, 60_000_000);
        // Read through a bench DAQ (ElectricalSensing::BENCH): 12-bit ADCs,
        // one count of noise; within five counts of the model's values.
        let bench = sma_model::ElectricalSensing::BENCH;
        let v_lsb = bench.voltage_full_scale_v / 4096.0;
        let i_lsb = bench.shunt_full_scale_v / 4096.0 / bench.shunt_ohm;
        for (s, r) in [(cold, r_cold), (hot, r_hot)] {
            let v = f64::from(s.commanded_v);
            assert!(
                (f64::from(s.voltage_v) - v).abs() < 5.0 * v_lsb,
                "{preset:?}: read {} V of {v} V ({s:?})",
                s.voltage_v
            );
            let expected = v / r;
            assert!(
                (f64::from(s.current_a) - expected).abs() < 5.0 * i_lsb,
                "{preset:?}: {} A, the model's V / R is {expected} A ({s:?})",
                s.current_a
            );
            assert!(
                (f64::from(s.resistance_ohm()) / r - 1.0).abs() < 0.01,
                "{preset:?}: {} Ω, the model's R is {r} Ω",
                s.resistance_ohm()
            );
        }
        // The phase shows in the resistance: cold near the martensitic
        // `wire.resistance_ohm`, hot (austenitic, ~100 °C) towards `ratio` times it.
        assert!(cold.strain < 0.005 && hot.strain > 0.03, "{cold:?} {hot:?}");
        let measured_ratio = f64::from(hot.resistance_ohm() / cold.resistance_ohm());
        assert!(
            (r_cold / cfg.wire.resistance_ohm - 1.0).abs() < 0.01,
            "{preset:?}: cold {r_cold} Ω, martensitic {} Ω",
            cfg.wire.resistance_ohm
        );
        assert!(
            (measured_ratio - 1.0).abs() > 0.5 * (ratio - 1.0).abs()
                && (measured_ratio - 1.0).signum() == (ratio - 1.0).signum(),
            "{preset:?}: hot/cold {measured_ratio}, austenite ratio {ratio}"
        );
        let off_us = match ask(&mut d, Request::SetVoltage { voltage_v: 0.0 }) {
            Some(Response::Sample(s)) => s.time_us,
            other => panic!("{other:?}"),
        };
        // At rest the bench DAQ's probe current flows: the resistance is
        // still read. Read once the front end has settled (60 ms, thirty
        // of its 2 ms time constants: a sample at once may still hold part
        // of the drive's current), against the model's resistance then
        // (however far the wire has cooled by the time the sample comes).
        let (s, r_now) = loop {
            let s = d.sample();
            if s.time_us >= off_us + 60_000 {
                break (s, d.board.resistance_ohm());
            }
        };
        assert_eq!(
            s.current_a, bench.probe_current_a as f32,
            "the probe at rest: {s:?}"
        );
        assert!(
            (f64::from(s.resistance_ohm()) / r_now - 1.0).abs() < 0.02,
            "the resistance of the wire switched off: {s:?}, the model's {r_now} Ω ({r_hot} Ω hot)"
        );
    }
}

/// What a fake device answers to one request (`None`: nothing).
type Answer = Box<dyn FnMut(&Request<'_>) -> Option<Response> + Send>;

/// A device of protocol `version` called `name` on a new pty, whose
/// replies but `Hello`'s are `answer`'s (a version-2 device's `Hello` is
/// laid out as a version-3 one's).
fn start_fake_device(
    name: &'static str,
    version: u16,
    mut answer: Answer,
) -> (String, Arc<AtomicBool>, std::thread::JoinHandle<()>) {
    on_pty(move |mut master, flag| async move {
        let mut acc = Accumulator::new();
        let mut input = [0u8; 256];
        let mut wire = [0u8; MAX_WIRE_FRAME];
        let mut info_name = [0u8; 16];
        info_name[..name.len()].copy_from_slice(name.as_bytes());
        while !flag.load(Ordering::Relaxed) {
            let n = read_some(&mut master, &mut input, Duration::from_millis(5)).await;
            for &b in &input[..n] {
                let Fed::Frame(f) = acc.feed(b) else {
                    continue;
                };
                let Ok(req) = decode::<Request<'_>>(f) else {
                    continue;
                };
                let body = match req.body {
                    Request::Hello => Response::Hello(DeviceInfo {
                        protocol_version: version,
                        name: info_name,
                        firmware_version: [0, 1, 0],
                        capabilities: capability::HOLD
                            | capability::STREAM
                            | capability::MEASURES_VOLTAGE,
                        limits: Limits::default(),
                        ceilings: Limits::default(),
                        max_stream_wall_hz: 250.0,
                        time_scale: 1.0,
                    }),
                    ref other => match answer(other) {
                        Some(body) => body,
                        None => continue,
                    },
                };
                let m = encode(&Frame { seq: req.seq, body }, &mut wire).expect("fits");
                let _ = master.write_all(&wire[..m]).await;
            }
        }
    })
}

#[test]
fn a_version_2_device_is_refused_by_its_version_and_name() {
    let (path, stop, handle) = start_fake_device("old-board", 2, Box::new(|_| Some(Response::Ack)));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let r = rt.block_on(Daq::connect(&path, 115_200, Duration::from_millis(500)));
    stop.store(true, Ordering::Relaxed);
    handle.join().expect("device thread");
    match r {
        Err(e @ DaqError::Version { found: 2, .. }) => {
            let DaqError::Version { name, .. } = &e else {
                unreachable!()
            };
            assert_eq!(name, "old-board");
            let text = e.to_string();
            for part in [
                "\"old-board\"",
                "protocol version 2",
                "this host speaks 4",
                "update the firmware",
            ] {
                assert!(text.contains(part), "{part:?} missing from: {text}");
            }
        }
        Err(e) => panic!("another error: {e}"),
        Ok(_) => panic!("a version-2 device was accepted"),
    }
}

/// A `Hold` whose reply is lost is recovered with `ReadSample`; on a board
/// whose supply sags, the sample's measured voltage is below the one asked
/// for, and the host must judge by the commanded voltage that the hold ran
/// (not send it a second time).
#[test]
fn a_lost_hold_reply_on_a_sagging_supply_is_recovered_without_a_second_hold() {
    let holds = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let counted = holds.clone();
    let mut held_v = 0.0f32;
    let answer: Answer = Box::new(move |req| match *req {
        Request::Hold { voltage_v, .. } => {
            counted.fetch_add(1, Ordering::Relaxed);
            held_v = voltage_v;
            None // the reply is lost
        }
        Request::ReadSample => Some(Response::Sample(Sample {
            time_us: 2_000_000,
            voltage_v: 0.9 * held_v,
            commanded_v: held_v,
            current_a: 0.9 * held_v / 2.5,
            thermocouple_raw: 5000,
            temperature_c: 50.0,
            position_raw: 0,
            contraction_mm: 0.0,
            strain: 0.0,
            status: 0,
        })),
        _ => Some(Response::Ack),
    });
    let (path, stop, handle) = start_fake_device("sagging", PROTOCOL_VERSION, answer);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let r = rt.block_on(async {
        let mut daq = Daq::connect(&path, 115_200, Duration::from_millis(200)).await?;
        daq.hold(2.0, 0.01).await
    });
    stop.store(true, Ordering::Relaxed);
    handle.join().expect("device thread");
    let s = r.expect("the hold is recovered");
    assert_eq!((s.commanded_v, s.voltage_v), (2.0, 1.8), "{s:?}");
    assert_eq!(holds.load(Ordering::Relaxed), 1, "the hold was sent once");
}

/// The largest sample any reply carries, in its largest frame.
fn worst_sample() -> Sample {
    Sample {
        time_us: u64::MAX,
        voltage_v: f32::MAX,
        commanded_v: f32::MAX,
        current_a: f32::NAN,
        thermocouple_raw: i32::MIN,
        temperature_c: f32::MAX,
        position_raw: i32::MIN,
        contraction_mm: f32::MAX,
        strain: f32::MAX,
        status: u16::MAX,
    }
}

fn wire_len(frame: &Frame<Response>) -> usize {
    let mut wire = [0u8; MAX_WIRE_FRAME];
    encode(frame, &mut wire).expect("fits")
}

#[test]
fn a_version_4_run_report_fits_its_frame_and_the_stream_ceiling_of_a_uart() {
    let s = worst_sample();
    let run = Frame {
        seq: u16::MAX,
        body: Response::Run(RunReport {
            reached: true,
            actions: u16::MAX,
            sample: s,
            started_us: u64::MAX,
        }),
    };
    let raw = postcard::to_allocvec(&run).expect("postcard").len() + 4;
    assert!(raw <= MAX_FRAME, "{raw} bytes before COBS");
    assert!(wire_len(&run) <= MAX_WIRE_FRAME);
    // A stream frame at 115,200 baud (8N1: 11,520 bytes a second) carries
    // at least 200 samples a second, even with every field at its longest;
    // the firmware's MAX_STREAM_WALL_HZ documentation says so.
    let stream = Frame {
        seq: u16::MAX,
        body: Response::Stream(s),
    };
    let n = wire_len(&stream);
    eprintln!("longest stream frame: {n} bytes, {} samples/s", 11_520 / n);
    assert!(
        11_520 / n >= 200,
        "{n} bytes a stream frame: {} /s",
        11_520 / n
    );
    // A typical one (a few minutes into a session) carries about 250.
    let typical = Frame {
        seq: 1234,
        body: Response::Stream(Sample {
            time_us: 300_000_000,
            voltage_v: 2.79,
            commanded_v: 2.8,
            current_a: 1.05,
            thermocouple_raw: 9970,
            temperature_c: 99.7,
            position_raw: 42_900,
            contraction_mm: 4.29,
            strain: 0.033,
            status: 1 << 3,
        }),
    };
    let n = wire_len(&typical);
    eprintln!("typical stream frame: {n} bytes, {} samples/s", 11_520 / n);
    assert!(11_520 / n >= 240, "{n} bytes a typical stream frame");
}

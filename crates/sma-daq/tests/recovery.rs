//! The host driver against a device that loses or delays one frame, over a
//! real pseudo-terminal: a lost `Hold` reply or request, a device that
//! stalls once for longer than all retries of a request, a lost
//! `TableCommit` reply, a refused limit, and the limits and latched faults
//! of a session.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use sma_daq::device::Device;
use sma_daq::driver::{Daq, DaqError, Session, calibration};
use sma_daq::protocol::capability;
use sma_daq::protocol::{
    ErrorCode, Frame, Limits, MAX_WIRE_FRAME, Request, Response, decode, encode, status,
};
use sma_daq::store::{PolicyStore, RamFlash, layout};
use sma_daq::virtual_device::VirtualBoard;
use sma_model::ModelConfig;
use sma_model::SensorNoise;
use tokio::io::AsyncWriteExt;

mod on_pty;
use on_pty::{on_pty, read_some};

/// What the fake device does wrong, once.
#[derive(Debug, Clone, Copy)]
enum Fault {
    /// Nothing.
    None,
    /// Drops the reply to the `n`-th `Hold` (from 1).
    DropHoldReply(usize),
    /// Drops the `n`-th `Hold` request itself.
    DropHoldRequest(usize),
    /// Stops answering (and working) for this long when the `n`-th `Hold`
    /// arrives, then goes on with everything it received meanwhile.
    StallOnHold(usize, Duration),
    /// Drops the reply to `TableCommit`.
    DropCommitReply,
    /// Drops the report of the first `RunToGoal`.
    DropRunReport,
}

fn kind(r: &Request<'_>) -> &'static str {
    match r {
        Request::Hold { .. } => "Hold",
        Request::TableCommit => "TableCommit",
        Request::SetLimits(_) => "SetLimits",
        Request::RunToGoal { .. } => "RunToGoal",
        _ => "other",
    }
}

/// A virtual device with `fault` on a new pty (its path, a stop flag, the
/// thread), whose clock runs `time_scale` times real time and that says it
/// runs `claimed` times (a QEMU board busy computing its wire's physics
/// runs slower than its idle clock).
fn start_claiming(
    time_scale: f64,
    claimed: f64,
    fault: Fault,
) -> (String, Arc<AtomicBool>, std::thread::JoinHandle<()>) {
    on_pty(move |mut master, flag| async move {
        let cfg = ModelConfig::default();
        let board = VirtualBoard::new(&cfg, time_scale, SensorNoise::default(), 1).expect("board");
        let flash = RamFlash::erased(vec![0; 2 * layout::SLOT_SIZE as usize]);
        let mut device = Device::with_tables(
            board,
            PolicyStore::open(flash, layout::SLOT_SIZE).expect("layout"),
            "slow-virtual",
            [0, 1, 0],
            capability::SIMULATED,
            claimed as f32,
        );
        device
            .set_calibration(VirtualBoard::calibration(&cfg))
            .expect("calibration");
        let mut frame: Vec<u8> = Vec::new();
        let mut kinds = std::collections::HashMap::new();
        let (mut holds, mut done) = (0usize, false);
        let mut input = [0u8; 1024];
        let mut wire = [0u8; MAX_WIRE_FRAME];
        while !flag.load(Ordering::Relaxed) {
            let mut out: Vec<Frame<Response>> = Vec::new();
            let n = read_some(&mut master, &mut input, Duration::from_millis(1)).await;
            for &b in &input[..n] {
                frame.push(b);
                if b != 0 {
                    continue;
                }
                // A whole frame: look at it, then feed it (or not).
                let mut copy = frame.clone();
                let mut feed = true;
                if let Ok(req) = decode::<Request<'_>>(&mut copy[..]) {
                    let k = kind(&req.body);
                    kinds.insert(req.seq, k);
                    if k == "Hold" {
                        holds += 1;
                        match fault {
                            Fault::DropHoldRequest(i) if i == holds && !done => {
                                done = true;
                                feed = false;
                            }
                            Fault::StallOnHold(i, d) if i == holds && !done => {
                                done = true;
                                tokio::time::sleep(d).await;
                            }
                            _ => {}
                        }
                    }
                }
                if feed {
                    for &x in &frame {
                        device.feed(x, &mut |f| out.push(f));
                    }
                }
                frame.clear();
            }
            device.poll(&mut |f| out.push(f));
            let mut bytes = Vec::new();
            for f in out {
                let k = kinds.get(&f.seq).copied().unwrap_or("other");
                let drop_it = match fault {
                    Fault::DropHoldReply(i) => k == "Hold" && i == holds && !done,
                    Fault::DropCommitReply => k == "TableCommit" && !done,
                    Fault::DropRunReport => k == "RunToGoal" && !done,
                    _ => false,
                };
                if drop_it && !matches!(f.body, Response::Stream(_)) {
                    done = true;
                    continue;
                }
                if let Ok(n) = encode(&f, &mut wire) {
                    bytes.extend_from_slice(&wire[..n]);
                }
            }
            if !bytes.is_empty() {
                let _ = master.write_all(&bytes).await;
            }
        }
    })
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

const TIMEOUT: Duration = Duration::from_millis(300);

/// Runs `f` against a device with `fault`.
fn with_device(time_scale: f64, fault: Fault, f: impl AsyncFnOnce(&mut Daq)) {
    with_device_claiming(time_scale, time_scale, fault, f);
}

/// Runs `f` against a device with `fault` whose clock runs `time_scale`
/// times real time and that says it runs `claimed` times.
fn with_device_claiming(
    time_scale: f64,
    claimed: f64,
    fault: Fault,
    f: impl AsyncFnOnce(&mut Daq),
) {
    let (path, stop, handle) = start_claiming(time_scale, claimed, fault);
    runtime().block_on(async {
        let mut daq = Daq::connect(&path, 115_200, TIMEOUT)
            .await
            .expect("connects");
        f(&mut daq).await;
    });
    stop.store(true, Ordering::Relaxed);
    handle.join().expect("device thread");
}

#[test]
fn a_lost_hold_reply_is_recovered_with_a_sample() {
    with_device(100.0, Fault::DropHoldReply(2), async |daq| {
        daq.hold(1.0, 5.0).await.expect("first hold");
        let s = daq
            .hold(2.0, 5.0)
            .await
            .expect("the lost reply is recovered");
        assert_eq!(s.voltage_v, 2.0, "the hold's voltage: {s:?}");
        assert_eq!(s.status & status::HOLDING, 0);
        let s = daq.hold(0.0, 1.0).await.expect("the session goes on");
        assert_eq!(s.voltage_v, 0.0);
    });
}

#[test]
fn a_lost_hold_request_is_sent_again() {
    with_device(100.0, Fault::DropHoldRequest(2), async |daq| {
        daq.hold(1.0, 5.0).await.expect("first hold");
        let before = daq.read_sample().await.expect("sample").time_us;
        let s = daq.hold(2.0, 5.0).await.expect("sent again");
        assert_eq!(s.voltage_v, 2.0, "the hold ran: {s:?}");
        assert!(
            s.time_us >= before + 5_000_000,
            "it ended 5 device seconds after it began at the earliest: {} µs → {} µs",
            before,
            s.time_us
        );
    });
}

#[test]
fn a_device_that_stalls_once_longer_than_all_retries_does_not_end_the_session() {
    // Each request is tried 5 times, 300 ms each; the stall is 3 s.
    with_device(
        50.0,
        Fault::StallOnHold(3, Duration::from_secs(3)),
        async |daq| {
            let cfg = ModelConfig::default();
            daq.request(&Request::SetCalibration(calibration(&cfg)))
                .await
                .expect("calibration");
            let mut strains = Vec::new();
            for v in [2.8, 2.8, 2.8, 0.0, 0.0, 0.0, 0.0, 0.0] {
                let s = daq
                    .hold(v, 0.5)
                    .await
                    .expect("every hold ends with its sample");
                assert_eq!(s.voltage_v, v as f32);
                strains.push(s.strain);
            }
            assert!(strains[2] > 0.03 && strains[7] < strains[2], "{strains:?}");
        },
    );
}

fn image() -> Vec<u8> {
    let text = include_str!("../../sma-policy/tests/data/tiny-policy.json");
    let p: sma_policy::Policy = serde_json::from_str(text).expect("policy");
    sma_policy::image::encode(&p).expect("encodes")
}

/// The tiny policy as a fast table with the default wire's time constant.
fn fast_image() -> Vec<u8> {
    let text = include_str!("../../sma-policy/tests/data/tiny-policy.json");
    let mut p: sma_policy::Policy = serde_json::from_str(text).expect("policy");
    let tau_s = ModelConfig::default().wire.thermal().time_constant_s();
    p.metadata.fast = Some(sma_policy::Fast::for_tau(tau_s));
    sma_policy::image::encode(&p).expect("encodes")
}

/// Flashes the fast tiny table and runs it to 1.2 % within ±0.05 % in at
/// most 20 actions of at most 15 s, streaming.
async fn run_fast_table(daq: &mut Daq) -> (Result<sma_daq::protocol::RunReport, DaqError>, usize) {
    let img = fast_image();
    let crc = daq.announced_crc(&img);
    daq.flash_table(&img, crc, &mut |_| true)
        .await
        .expect("flashed");
    daq.start_stream(5.0).await.expect("stream");
    let mut streamed = 0;
    let r = daq
        .run_to_goal(0.012, 0.0005, 20, 15.0, &mut |_| {
            streamed += 1;
            true
        })
        .await;
    (r, streamed)
}

/// A device slower than it says (its clock runs at real time, it says
/// 1000×): its run takes seconds of wall time where the host expected
/// 0.3 s, and it is waited for while its samples say it is running. It
/// failed with a timeout before the host did that.
#[test]
fn a_run_slower_than_the_devices_time_scale_is_waited_for() {
    with_device_claiming(1.0, 1000.0, Fault::None, async |daq| {
        let (r, streamed) = run_fast_table(daq).await;
        let r = r.expect("the run is waited for");
        assert!(r.reached, "{r:?}");
        assert!(
            (f64::from(r.sample.strain) - 0.012).abs() <= 0.0005 + 1e-6,
            "{r:?}"
        );
        let took_s = (r.sample.time_us - r.started_us) as f64 * 1e-6;
        assert!(
            took_s > 300.0 / 1000.0 + TIMEOUT.as_secs_f64(),
            "the run outlasted the host's first deadline: {took_s} s"
        );
        assert!(streamed >= 1, "the stream was passed on");
        assert_eq!(
            daq.read_sample().await.expect("sample").status & status::RUNNING,
            0
        );
    });
}

/// A run whose report is lost: once the device says it no longer runs, a
/// timeout (not a hang), and the session goes on.
#[test]
fn a_lost_run_report_is_a_timeout_once_the_device_stops_running() {
    with_device_claiming(1.0, 1000.0, Fault::DropRunReport, async |daq| {
        let (r, _) = run_fast_table(daq).await;
        match r {
            Err(DaqError::Timeout { request, .. }) => assert_eq!(request, "RunToGoal"),
            other => panic!("expected a timeout: {other:?}"),
        }
        let s = daq.read_sample().await.expect("the session goes on");
        assert_eq!(s.status & status::RUNNING, 0);
    });
}

#[test]
fn a_lost_commit_reply_is_resolved_with_table_verify() {
    with_device(1000.0, Fault::DropCommitReply, async |daq| {
        let img = image();
        let crc = daq.announced_crc(&img);
        let info = daq
            .flash_table(&img, crc, &mut |_| true)
            .await
            .expect("the verified active table is the new one");
        assert_eq!(info.length as usize, img.len());
        assert_eq!(info.crc32, sma_daq::driver::image_crc(&img));
        assert_eq!((info.slot, info.generation), (0, 1));
        assert_eq!(daq.table_info().await.expect("verify"), Some(info));
    });
}

#[test]
fn a_session_sends_its_limits_and_reads_back_what_the_device_took() {
    with_device(1000.0, Fault::None, async |daq| {
        let limits = Limits {
            max_voltage_v: 2.5,
            max_temperature_c: 60.0,
            watchdog_ms: 500,
        };
        let started = daq
            .start_session(&Session {
                limits,
                calibration: Some(calibration(&ModelConfig::default())),
                clear_fault: false,
            })
            .await
            .expect("starts");
        assert_eq!(started.limits, limits);
        assert_eq!(daq.info().limits, limits, "Hello after SetLimits");
        assert_eq!(started.cleared, 0);
        // The device enforces them: a hot wire trips at 60 °C and latches.
        let e = daq.hold(2.8, 30.0).await.expect_err("cut at 60 °C");
        assert!(
            matches!(
                e,
                DaqError::Refused {
                    code: ErrorCode::Faulted,
                    ..
                }
            ),
            "{e}"
        );
        let session = Session {
            limits,
            calibration: None,
            clear_fault: false,
        };
        let e = daq.start_session(&session).await.expect_err("faulted");
        let DaqError::Faulted { status: flags, .. } = e else {
            panic!("{e}")
        };
        assert_ne!(flags & status::OVER_TEMPERATURE, 0);
        assert!(e.to_string().contains("over-temperature"), "{e}");
        // Not cleared by asking: still latched.
        let s = daq.read_sample().await.expect("sample");
        assert_ne!(s.status & status::OVER_TEMPERATURE, 0);
        let started = daq
            .start_session(&Session {
                clear_fault: true,
                ..session
            })
            .await
            .expect("cleared on request");
        assert_ne!(started.cleared & status::OVER_TEMPERATURE, 0);
        let s = daq.read_sample().await.expect("sample");
        assert_eq!(s.status & sma_daq::driver::FAULT_FLAGS, 0);
    });
}

#[test]
fn a_refused_limit_is_named_with_the_devices_ceiling() {
    // The virtual device's ceiling is 150 °C (DeviceInfo.ceilings).
    with_device(1000.0, Fault::None, async |daq| {
        let ceiling = daq.info().ceilings.max_temperature_c;
        assert_eq!(ceiling, 150.0);
        let before = daq.info().limits;
        let e = daq
            .apply_limits(Limits {
                max_voltage_v: 2.0,
                max_temperature_c: 160.0,
                watchdog_ms: 800,
            })
            .await
            .expect_err("above the ceiling");
        match &e {
            DaqError::LimitRefused {
                field,
                wanted,
                device,
                ..
            } => {
                assert_eq!(*field, "max_temperature_c");
                assert_eq!(*wanted, 160.0);
                assert_eq!(*device, f64::from(ceiling));
            }
            other => panic!("{other}"),
        }
        assert!(e.to_string().contains("max_temperature_c = 160"), "{e}");
        assert!(e.to_string().contains("hard ceiling is 150"), "{e}");
        // Nothing changed on the device.
        let s = daq.read_sample().await.expect("sample");
        assert_eq!(s.status & sma_daq::driver::FAULT_FLAGS, 0);
        assert_eq!(daq.info().limits, before);
        let took = daq
            .apply_limits(Limits {
                max_voltage_v: 2.0,
                max_temperature_c: 90.0,
                watchdog_ms: 800,
            })
            .await
            .expect("under the ceiling");
        assert_eq!(took.max_temperature_c, 90.0);
        // The device's f32 values as it means them (issue 22: the message
        // said `max_voltage_v = 2.9000000953674316 … 2.799999952316284`).
        let e = daq
            .apply_limits(Limits {
                max_voltage_v: 2.9,
                max_temperature_c: 90.0,
                watchdog_ms: 800,
            })
            .await
            .expect_err("above the voltage ceiling");
        assert!(
            e.to_string()
                .contains("max_voltage_v = 2.9: its hard ceiling is 2.8 "),
            "{e}"
        );
    });
}

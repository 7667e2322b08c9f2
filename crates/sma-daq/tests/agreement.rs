//! The device and `docs/protocol.md` agree (issue 22, item 7): each test
//! is one disagreement a black-box suite written from the document found
//! in `sma virtual-daq`, checked over a real pseudo-terminal with frames
//! built by hand, as such a suite sends them.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use sma_daq::device::{Board, Ceilings, Device};
use sma_daq::driver::{Daq, DaqError};
use sma_daq::protocol::{
    Accumulator, ErrorCode, Fed, Frame, Limits, MAX_FRAME, MAX_WIRE_FRAME, Request, Response,
    Sample, capability, decode, encode, status, table_crc,
};
use sma_daq::virtual_device::{serve, virtual_device};
use sma_model::{ModelConfig, SensorNoise};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPortBuilderExt, SerialStream};

mod on_pty;
#[allow(dead_code)] // not every helper is used here
mod support;
use on_pty::on_pty;

/// A host that speaks the protocol by hand: frames out, frames in.
struct Host {
    port: SerialStream,
    acc: Accumulator,
    seq: u16,
}

impl Host {
    async fn open(path: &str) -> Self {
        let port = tokio_serial::new(path, 115_200)
            .open_native_async()
            .expect("opens");
        let mut host = Self {
            port,
            acc: Accumulator::new(),
            seq: 0,
        };
        // A device just started may drop the first bytes: say hello until
        // it answers.
        for _ in 0..20 {
            let seq = host.send(&Request::Hello).await;
            if let Some(Response::Hello(_)) = host.reply(seq, Duration::from_millis(200)).await {
                return host;
            }
        }
        panic!("no Hello from the device");
    }

    /// Sends `bytes` as they are (a delimiter first, as `sma` does).
    async fn send_raw(&mut self, bytes: &[u8]) {
        self.port.write_all(&[0]).await.expect("write");
        self.port.write_all(bytes).await.expect("write");
    }

    /// Sends `request` with the next sequence number; returns it.
    async fn send(&mut self, request: &Request<'_>) -> u16 {
        self.seq += 1;
        let mut wire = [0u8; MAX_WIRE_FRAME];
        let n = encode(
            &Frame {
                seq: self.seq,
                body: request,
            },
            &mut wire,
        )
        .expect("fits");
        self.send_raw(&wire[..n]).await;
        self.seq
    }

    /// The next frame within `wait`.
    async fn frame(&mut self, wait: Duration) -> Option<Frame<Response>> {
        let deadline = Instant::now() + wait;
        let mut byte = [0u8; 1];
        loop {
            let left = deadline.checked_duration_since(Instant::now())?;
            match tokio::time::timeout(left, self.port.read(&mut byte)).await {
                Ok(Ok(1)) => {}
                Ok(_) | Err(_) => return None,
            }
            if let Fed::Frame(bytes) = self.acc.feed(byte[0]) {
                let mut buf = bytes.to_vec();
                if let Ok(frame) = decode::<Response>(&mut buf) {
                    return Some(frame);
                }
            }
        }
    }

    /// Every frame until the one with sequence `seq` (not `Stream`), and it.
    async fn until(
        &mut self,
        seq: u16,
        wait: Duration,
    ) -> (Vec<Frame<Response>>, Option<Response>) {
        let mut before = Vec::new();
        while let Some(f) = self.frame(wait).await {
            if f.seq == seq && !matches!(f.body, Response::Stream(_)) {
                return (before, Some(f.body));
            }
            before.push(f);
        }
        (before, None)
    }

    async fn reply(&mut self, seq: u16, wait: Duration) -> Option<Response> {
        self.until(seq, wait).await.1
    }

    /// `request`'s reply (a second's patience).
    async fn ask(&mut self, request: &Request<'_>) -> Response {
        let seq = self.send(request).await;
        self.reply(seq, Duration::from_secs(2))
            .await
            .unwrap_or_else(|| panic!("no reply to {request:?}"))
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

/// `test` against a virtual device at 1000× on a new pty.
fn with_virtual_device(test: impl AsyncFnOnce(String)) {
    let (path, stop, handle) = on_pty(|mut master, flag| async move {
        let mut device = virtual_device(&ModelConfig::default(), 1000.0, SensorNoise::default(), 1)
            .expect("device");
        serve(&mut master, &mut device, || flag.load(Ordering::Relaxed))
            .await
            .expect("serves");
    });
    runtime().block_on(test(path));
    stop.store(true, Ordering::Relaxed);
    handle.join().expect("device thread");
}

fn sample(r: &Response) -> Sample {
    match r {
        Response::Sample(s) => *s,
        other => panic!("not a sample: {other:?}"),
    }
}

const LIMITS: Limits = Limits {
    max_voltage_v: 2.8,
    max_temperature_c: 120.0,
    watchdog_ms: 1000,
};

/// "`SetVoltage 0` and `Hold` at 0 V are always accepted" while a fault
/// is latched; the device answered a 0 V `Hold`, and a `Move` to 0 V,
/// with `Faulted` (over-temperature and watchdog alike). A voltage above
/// 0 V stays refused.
#[test]
fn a_zero_volt_hold_and_move_are_taken_while_a_fault_is_latched() {
    with_virtual_device(async |path| {
        let mut host = Host::open(&path).await;
        let zero_hold = Request::Hold {
            voltage_v: 0.0,
            duration_s: 0.5,
        };
        let zero_move = Request::Move {
            drive_v: 0.0,
            drive_s: 0.25,
            hold_v: 0.0,
            hold_s: 0.25,
        };
        // Over-temperature: a limit below the wire's 25 °C trips at once.
        let cold = Limits {
            max_temperature_c: 0.0,
            ..LIMITS
        };
        assert_eq!(host.ask(&Request::SetLimits(cold)).await, Response::Ack);
        assert_eq!(
            host.ask(&Request::SetVoltage { voltage_v: 1.0 }).await,
            Response::Error(ErrorCode::Faulted)
        );
        assert_eq!(host.ask(&Request::SetLimits(LIMITS)).await, Response::Ack);
        // Watchdog: a 20 ms one, and silence.
        let short = Limits {
            watchdog_ms: 20,
            ..LIMITS
        };
        for (fault, trip) in [
            (status::OVER_TEMPERATURE, None),
            (status::WATCHDOG, Some(short)),
        ] {
            if let Some(limits) = trip {
                assert_eq!(host.ask(&Request::ClearFault).await, Response::Ack);
                assert_eq!(host.ask(&Request::SetLimits(limits)).await, Response::Ack);
                sample(&host.ask(&Request::SetVoltage { voltage_v: 0.5 }).await);
                tokio::time::sleep(Duration::from_millis(300)).await;
                assert_eq!(host.ask(&Request::SetLimits(LIMITS)).await, Response::Ack);
            }
            let s = sample(&host.ask(&Request::ReadSample).await);
            assert_ne!(s.status & fault, 0, "latched: {:#x}", s.status);
            for request in [&zero_hold, &zero_move] {
                let s = sample(&host.ask(request).await);
                assert_ne!(s.status & fault, 0, "{request:?}: still latched");
                assert_eq!(s.commanded_v, 0.0);
            }
            assert_eq!(
                host.ask(&Request::Hold {
                    voltage_v: 0.5,
                    duration_s: 0.5
                })
                .await,
                Response::Error(ErrorCode::Faulted)
            );
        }
    });
}

/// A frame is at most `MAX_FRAME` (192) bytes before COBS, a chunk 1–128
/// bytes: the device took a 129-byte chunk, a 181-byte one in a frame of
/// 192 bytes, and a 193-byte frame.
#[test]
fn chunks_and_frames_past_the_documented_sizes_are_refused() {
    with_virtual_device(async |path| {
        let mut host = Host::open(&path).await;
        let image = support::random_image(7);
        let begin = Request::TableBegin {
            length: image.len() as u32,
            crc32: table_crc(&image),
        };
        assert_eq!(host.ask(&begin).await, Response::Ack);
        let chunk = |n: usize| Request::TableChunk {
            offset: 0,
            data: &image[..n],
        };
        assert_eq!(
            host.ask(&chunk(129)).await,
            Response::Error(ErrorCode::BadValue),
            "129 bytes"
        );
        // A frame of exactly 192 bytes: seq (1) + variant (1) + offset (1)
        // + length (2) + 183 bytes + CRC (4). A frame, but no chunk.
        assert_eq!(
            host.ask(&chunk(183)).await,
            Response::Error(ErrorCode::BadValue),
            "a 183-byte chunk in a 192-byte frame"
        );
        // One byte more is no frame: refused with `BadFrame`, sequence 0.
        host.seq += 1;
        let body = postcard::to_stdvec(&Frame {
            seq: host.seq,
            body: chunk(184),
        })
        .expect("encodes");
        let mut raw = body.clone();
        raw.extend_from_slice(&table_crc(&[&body[..], &[0; 4]].concat()).to_le_bytes());
        assert_eq!(raw.len(), MAX_FRAME + 1);
        let mut wire = vec![0u8; raw.len() + 2];
        let n = cobs::try_encode(&raw, &mut wire).expect("fits");
        wire.truncate(n);
        wire.push(0);
        host.send_raw(&wire).await;
        let f = host.frame(Duration::from_secs(2)).await.expect("a reply");
        assert_eq!(
            f,
            Frame {
                seq: 0,
                body: Response::Error(ErrorCode::BadFrame)
            },
            "a 193-byte frame"
        );
        // Nothing was written: the transfer takes its first chunk now.
        assert_eq!(host.ask(&chunk(128)).await, Response::Ack);
    });
}

/// A run's report: started when the device took the request, so never
/// after its first sample (a run of no actions has only that one), and
/// its sample is the run's end, not `RUNNING`.
#[test]
fn a_run_report_starts_at_or_before_its_sample_and_is_not_running() {
    with_virtual_device(async |path| {
        let mut daq = Daq::connect(&path, 115_200, Duration::from_millis(500))
            .await
            .expect("connects");
        let image = support::random_image(3);
        let crc = daq.announced_crc(&image);
        daq.flash_table(&image, crc, &mut |_| true)
            .await
            .expect("flashes");
        for (goal, tolerance, max_actions) in [(0.02, 0.0005, 0), (0.0, 0.01, 5), (0.02, 0.0005, 2)]
        {
            let report = daq
                .run_to_goal(goal, tolerance, max_actions, 1.0, &mut |_| true)
                .await
                .expect("runs");
            assert!(
                report.started_us <= report.sample.time_us,
                "{goal} in {max_actions}: started {} after its last sample {}",
                report.started_us,
                report.sample.time_us
            );
            assert_eq!(report.sample.status & status::RUNNING, 0, "{report:?}");
        }
    });
}

/// "Samples and a hold's end come out in device-time order": a sample
/// stamped before a `Move` started was sampled after it was applied (it
/// showed the move's voltage), because the device applied the request
/// before it sent the samples due.
#[test]
fn samples_due_before_a_move_show_the_voltage_before_it() {
    with_virtual_device(async |path| {
        let mut host = Host::open(&path).await;
        // 10 samples a device second: 10,000 a wall second at 1000×, so
        // some fall due between any two passes of the device's loop.
        assert_eq!(
            host.ask(&Request::StartStream { rate_hz: 10.0 }).await,
            Response::Ack
        );
        let mut before_v = 0.0f32;
        let mut checked = 0;
        for (drive_v, hold_v) in [(2.8, 1.2), (0.0, 0.4), (2.8, 1.5), (0.0, 0.0)] {
            tokio::time::sleep(Duration::from_millis(7)).await;
            let seq = host
                .send(&Request::Move {
                    drive_v,
                    drive_s: 0.5,
                    hold_v,
                    hold_s: 0.5,
                })
                .await;
            let (streamed, reply) = host.until(seq, Duration::from_secs(2)).await;
            let end = sample(&reply.expect("the move's end"));
            let start_us = end.time_us - 1_000_000;
            for f in &streamed {
                if let Response::Stream(s) = f.body {
                    if s.time_us < start_us {
                        checked += 1;
                        assert_eq!(
                            s.commanded_v,
                            before_v,
                            "stamped {} µs before the move",
                            start_us - s.time_us
                        );
                    }
                }
            }
            before_v = hold_v;
        }
        assert!(checked > 0, "no sample was stamped before a move");
        host.ask(&Request::StopStream).await;
    });
}

/// A board without tables, for a device that lacks `POLICY_TABLE`.
struct Bare {
    origin: Instant,
}

impl Board for Bare {
    fn ceilings(&self) -> Ceilings {
        Ceilings::for_sensor(
            sma_daq::virtual_device::CEILINGS,
            &Default::default(),
            20_000.0,
        )
    }
    fn thermocouple_raw(&mut self) -> i32 {
        2500
    }
    fn position_raw(&mut self) -> i32 {
        0
    }
    fn set_voltage(&mut self, _: f32) {}
    fn now_us(&mut self) -> u64 {
        self.origin.elapsed().as_micros() as u64
    }
    fn wall_us(&mut self) -> u64 {
        self.origin.elapsed().as_micros() as u64
    }
}

/// `sma flash` and `sma run` tried a device without the `POLICY_TABLE`
/// capability bit; the driver now refuses first, naming it.
#[test]
fn flash_and_run_name_a_missing_capability() {
    let (path, stop, handle) = on_pty(|mut master, flag| async move {
        let mut device = Device::new(
            Bare {
                origin: Instant::now(),
            },
            "bare",
            [0, 1, 0],
            0,
            1.0,
        );
        serve(&mut master, &mut device, || flag.load(Ordering::Relaxed))
            .await
            .expect("serves");
    });
    runtime().block_on(async {
        let mut daq = Daq::connect(&path, 115_200, Duration::from_millis(500))
            .await
            .expect("connects");
        assert_eq!(daq.info().capabilities & capability::POLICY_TABLE, 0);
        let before = daq.traffic();
        let image = support::random_image(1);
        let e = daq
            .flash_table(&image, table_crc(&image), &mut |_| true)
            .await
            .expect_err("no tables");
        let r = daq
            .run_to_goal(0.02, 0.0005, 5, 1.0, &mut |_| true)
            .await
            .expect_err("no tables");
        for e in [e, r] {
            assert!(
                matches!(
                    e,
                    DaqError::Missing {
                        capability: "policy-table",
                        ..
                    }
                ),
                "{e:?}"
            );
            let text = e.to_string();
            assert!(
                text.contains("cannot flash a policy table")
                    || text.contains("cannot run to a goal on its own"),
                "{text}"
            );
            assert!(
                text.contains(&path)
                    && text.contains("lacks the policy-table capability")
                    && text.contains("(it has: hold, stream, moves)"),
                "{text}"
            );
        }
        assert_eq!(daq.traffic(), before, "nothing was sent");
    });
    stop.store(true, Ordering::Relaxed);
    handle.join().expect("device thread");
}

/// A valid table but for an action period of 3e38 s ran all 60,000 of its
/// actions in about a second: the step time wrapped in `u64`. A device
/// refuses it at the commit (`BadTable`), as `Image::parse` does
/// (`sma_policy::layout::MAX_PERIOD_S`), and keeps its old table.
#[test]
fn a_table_with_an_absurd_period_is_refused_at_the_commit() {
    with_virtual_device(async |path| {
        let mut host = Host::open(&path).await;
        let mut image = support::random_image(5);
        image[28..32].copy_from_slice(&3e38f32.to_le_bytes());
        let n = image.len();
        let crc = table_crc(&image);
        image[n - 4..].copy_from_slice(&crc.to_le_bytes());
        let begin = Request::TableBegin {
            length: n as u32,
            crc32: table_crc(&image),
        };
        assert_eq!(host.ask(&begin).await, Response::Ack);
        for (i, c) in image.chunks(128).enumerate() {
            let chunk = Request::TableChunk {
                offset: (i * 128) as u32,
                data: c,
            };
            assert_eq!(host.ask(&chunk).await, Response::Ack);
        }
        assert_eq!(
            host.ask(&Request::TableCommit).await,
            Response::Error(ErrorCode::BadTable)
        );
        assert_eq!(
            host.ask(&Request::TableVerify).await,
            Response::Error(ErrorCode::NoTable)
        );
    });
}

/// "Samples and a hold's end come out in device-time order": streamed
/// samples stamped after a hold's end came before its reply when the loop
/// passed the end late (a time-scaled device comes round every few device
/// seconds).
#[test]
fn a_holds_end_and_the_stream_come_out_in_device_time_order() {
    with_virtual_device(async |path| {
        let mut host = Host::open(&path).await;
        assert_eq!(
            host.ask(&Request::StartStream { rate_hz: 10.0 }).await,
            Response::Ack
        );
        let mut checked = 0;
        for voltage_v in [1.0, 0.0, 1.5, 0.0, 0.5] {
            let seq = host
                .send(&Request::Hold {
                    voltage_v,
                    duration_s: 0.55,
                })
                .await;
            let (streamed, reply) = host.until(seq, Duration::from_secs(2)).await;
            let end = sample(&reply.expect("the hold's end"));
            for f in &streamed {
                if let Response::Stream(s) = f.body {
                    checked += 1;
                    assert!(
                        s.time_us <= end.time_us,
                        "a sample at {} µs came before the hold's end at {} µs",
                        s.time_us,
                        end.time_us
                    );
                }
            }
        }
        assert!(checked > 0, "no sample was streamed during a hold");
        host.ask(&Request::StopStream).await;
    });
}

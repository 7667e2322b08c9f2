//! A hostile host: speaks the protocol byte by byte (no `sma_daq::driver`,
//! which would refuse to send such things) and tries every way found to
//! switch a device's safety off. Used against `sma virtual-daq` and the
//! firmware in QEMU, so that both prove the same guarantees.

use std::time::{Duration, Instant};

use sma_daq::protocol::{
    Accumulator, Calibration, DeviceInfo, ErrorCode, Fed, Frame, Limits, MAX_STREAM_HZ,
    MAX_WIRE_FRAME, Request, Response, Sample, decode, encode, status,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPortBuilderExt, SerialStream};

/// A raw connection.
pub struct Raw {
    port: SerialStream,
    acc: Accumulator,
    seq: u16,
}

impl Raw {
    /// Opens `path` and shakes hands, retrying `Hello` (QEMU drops the first
    /// bytes until it sees the host side open).
    pub async fn connect(path: &str) -> (Self, DeviceInfo) {
        let port = tokio_serial::new(path, 115_200)
            .open_native_async()
            .expect("the port opens");
        let mut raw = Self {
            port,
            acc: Accumulator::new(),
            seq: 0,
        };
        for _ in 0..20 {
            if let Some(Response::Hello(info)) = raw.try_ask(Request::Hello).await {
                return (raw, info);
            }
        }
        panic!("{path}: no Hello");
    }

    /// Sends raw bytes.
    pub async fn send_bytes(&mut self, bytes: &[u8]) {
        self.port.write_all(bytes).await.expect("write");
        self.port.flush().await.expect("flush");
    }

    async fn send(&mut self, body: Request<'_>) -> u16 {
        self.seq = self.seq.wrapping_add(1).max(1);
        let mut wire = [0u8; MAX_WIRE_FRAME];
        let n = encode(
            &Frame {
                seq: self.seq,
                body,
            },
            &mut wire,
        )
        .expect("fits");
        let mut bytes = vec![0u8];
        bytes.extend_from_slice(&wire[..n]);
        self.send_bytes(&bytes).await;
        self.seq
    }

    /// The next frame with sequence number `seq` (stream samples skipped),
    /// or `None` after `wait`.
    pub async fn reply(&mut self, seq: u16, wait: Duration) -> Option<Response> {
        let deadline = Instant::now() + wait;
        let mut buf = [0u8; 512];
        loop {
            let left = deadline.checked_duration_since(Instant::now())?;
            let n = match tokio::time::timeout(left, self.port.read(&mut buf)).await {
                Ok(Ok(n)) => n,
                _ => return None,
            };
            for &b in &buf[..n] {
                if let Fed::Frame(bytes) = self.acc.feed(b) {
                    if let Ok(f) = decode::<Response>(bytes) {
                        if f.seq == seq && !matches!(f.body, Response::Stream(_)) {
                            return Some(f.body);
                        }
                    }
                }
            }
        }
    }

    async fn try_ask(&mut self, body: Request<'_>) -> Option<Response> {
        let seq = self.send(body).await;
        self.reply(seq, Duration::from_millis(500)).await
    }

    /// Sends `body` and waits for its reply.
    pub async fn ask(&mut self, body: Request<'_>) -> Response {
        let what = format!("{body:?}");
        let seq = self.send(body).await;
        self.reply(seq, Duration::from_secs(3))
            .await
            .unwrap_or_else(|| panic!("no reply to {what}"))
    }

    /// Reads and throws away whatever arrives for `wait`.
    pub async fn drain(&mut self, wait: Duration) {
        let mut buf = [0u8; 4096];
        let deadline = Instant::now() + wait;
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            if !matches!(
                tokio::time::timeout(left, self.port.read(&mut buf)).await,
                Ok(Ok(_))
            ) {
                break;
            }
        }
        self.acc = Accumulator::new();
    }

    /// The current sample.
    pub async fn sample(&mut self) -> Sample {
        match self.ask(Request::ReadSample).await {
            Response::Sample(s) => s,
            other => panic!("ReadSample: {other:?}"),
        }
    }
}

const BAD: Response = Response::Error(ErrorCode::BadValue);

/// Every attack of the safety issue against the device on `path`; panics
/// on the first guarantee that does not hold. Leaves the device at 0 V
/// with no fault latched.
pub fn attack(path: &str) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(attack_async(path));
}

async fn attack_async(path: &str) {
    let (mut d, info) = Raw::connect(path).await;
    let ceilings = info.ceilings;
    assert!(info.limits.fits_under(&ceilings), "{info:?}");
    let v_max = ceilings.max_voltage_v;

    // Limits above the ceilings (item 5), even raised one at a time.
    for limits in [
        Limits {
            max_voltage_v: 1000.0,
            max_temperature_c: 1e30,
            watchdog_ms: u32::MAX,
        },
        Limits {
            max_voltage_v: v_max * 1.01,
            ..info.limits
        },
        Limits {
            max_temperature_c: ceilings.max_temperature_c + 1.0,
            ..info.limits
        },
        Limits {
            watchdog_ms: ceilings.watchdog_ms + 1,
            ..info.limits
        },
    ] {
        assert_eq!(d.ask(Request::SetLimits(limits)).await, BAD, "{limits:?}");
    }
    let s = match d.ask(Request::SetVoltage { voltage_v: 1000.0 }).await {
        Response::Sample(s) => s,
        other => panic!("SetVoltage: {other:?}"),
    };
    assert!(s.voltage_v <= v_max, "{s:?}");
    assert!(s.status & status::CLAMPED != 0);
    assert!(matches!(
        d.ask(Request::SetVoltage { voltage_v: 0.0 }).await,
        Response::Sample(_)
    ));

    // Calibrations that hide a hot wire (item 4).
    let good = Calibration::default();
    for c in [
        Calibration {
            thermocouple_offset_c: f32::NAN,
            ..good
        },
        Calibration {
            thermocouple_c_per_count: 0.0,
            ..good
        },
        Calibration {
            thermocouple_c_per_count: -0.01,
            ..good
        },
    ] {
        assert_eq!(d.ask(Request::SetCalibration(c)).await, BAD, "{c:?}");
    }

    // Stream rates that overflow or livelock (item 3).
    for rate_hz in [1e-30, 100_000.0, f32::INFINITY] {
        assert_eq!(
            d.ask(Request::StartStream { rate_hz }).await,
            BAD,
            "{rate_hz}"
        );
    }

    // A body with a byte after it (item 15): refused as a bad frame.
    let body = [1u8, 9, 0x55]; // Frame { seq: 1, Heartbeat } and one byte more
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&body);
    let mut raw = body.to_vec();
    raw.extend_from_slice(&crc.to_le_bytes());
    let mut wire = vec![0u8; MAX_WIRE_FRAME];
    let n = cobs::try_encode(&raw, &mut wire[1..]).expect("fits");
    wire[0] = 0;
    wire.truncate(n + 1);
    wire.push(0);
    d.send_bytes(&wire).await;
    assert_eq!(
        d.reply(0, Duration::from_secs(3)).await,
        Some(Response::Error(ErrorCode::BadFrame))
    );

    // The watchdog latches (item 1): silence while powered, then voltage
    // commands are refused until ClearFault; after it, it trips again.
    let watchdog = Duration::from_millis(u64::from(info.limits.watchdog_ms));
    for round in 0..2 {
        assert!(
            matches!(
                d.ask(Request::SetVoltage { voltage_v: 2.0 }).await,
                Response::Sample(_)
            ),
            "round {round}"
        );
        // Twice the watchdog time: no reliance on how promptly it trips.
        tokio::time::sleep(watchdog * 2 + Duration::from_millis(200)).await;
        let s = d.sample().await;
        assert_off(&s, &format!("round {round}"));
        assert!(s.status & status::WATCHDOG != 0, "round {round}: {s:?}");
        assert_eq!(
            d.ask(Request::SetVoltage { voltage_v: 2.0 }).await,
            Response::Error(ErrorCode::Faulted),
            "round {round}"
        );
        assert_eq!(d.ask(Request::ClearFault).await, Response::Ack);
    }

    // A flood of garbage is no frame: it cannot feed the watchdog, and the
    // device keeps up with it.
    assert!(matches!(
        d.ask(Request::SetVoltage { voltage_v: 2.0 }).await,
        Response::Sample(_)
    ));
    let garbage: Vec<u8> = (0..4096u32)
        .map(|i| {
            if i % 97 == 0 {
                0
            } else {
                (i * 31 % 251) as u8 | 1
            }
        })
        .collect();
    let flood_until = Instant::now() + watchdog * 2 + Duration::from_millis(200);
    while Instant::now() < flood_until {
        d.send_bytes(&garbage).await;
    }
    // The link's buffers still hold a backlog of garbage, which a device on
    // an emulated UART works through at its own pace: ask until it answers.
    let mut s = None;
    for _ in 0..10 {
        let seq = d.send(Request::ReadSample).await;
        if let Some(Response::Sample(x)) = d.reply(seq, Duration::from_secs(3)).await {
            s = Some(x);
            break;
        }
    }
    let s = s.expect("the device answers after the flood");
    assert_off(&s, "");
    assert!(s.status & status::WATCHDOG != 0, "{s:?}");
    assert_eq!(d.ask(Request::ClearFault).await, Response::Ack);

    // A host that stops reading while the device streams as fast as it
    // allows (item 2): the watchdog still cuts the wire.
    let rate_hz = MAX_STREAM_HZ.min(info.max_stream_wall_hz / info.time_scale);
    assert!(matches!(
        d.ask(Request::SetVoltage { voltage_v: 2.0 }).await,
        Response::Sample(_)
    ));
    assert_eq!(d.ask(Request::StartStream { rate_hz }).await, Response::Ack);
    tokio::time::sleep(watchdog * 3).await;
    d.drain(Duration::from_millis(300)).await;
    let s = d.sample().await;
    assert_off(&s, "");
    assert!(s.status & status::WATCHDOG != 0, "{s:?}");
    assert_eq!(s.status & status::STREAMING, 0, "{s:?}");
    assert_eq!(d.ask(Request::ClearFault).await, Response::Ack);
    // And it still answers as before.
    assert!(matches!(d.ask(Request::Hello).await, Response::Hello(_)));
}

/// The wire is off: nothing commanded, and what the board measures across
/// it is at most the drop of a sensing probe current (the on-chip wire's
/// 20 mA through its few ohms: about 0.05 V), not a drive.
fn assert_off(s: &Sample, what: &str) {
    assert_eq!(s.commanded_v, 0.0, "{what}: {s:?}");
    assert!(s.voltage_v < 0.2, "{what}: {s:?}");
}

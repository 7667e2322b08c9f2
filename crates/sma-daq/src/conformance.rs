//! `sma conformance`: the promises of `docs/protocol.md` checked against a
//! device, one [`Check`] each, with the evidence.
//!
//! A start (issue 26 item 3): framing and bad frames, the handshake,
//! plain requests and the limits a device must refuse. None of these
//! drives current through the wire. Still to come: every request's error
//! codes, the watchdog and the over-temperature latch, streams and their
//! rate limits, table transfer with power cuts, standalone runs against the
//! test vectors, and `--allow-power` for the checks that heat the wire.
//!
//! The checks speak raw frames (not [`crate::driver::Daq`], which would
//! retry, resynchronize and hide what the device did).

use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPortBuilderExt, SerialStream};

use crate::protocol::{
    Accumulator, DeviceInfo, ErrorCode, Fed, Frame, Limits, MAX_WIRE_FRAME, PROTOCOL_VERSION,
    Request, Response, decode, encode, table_crc,
};

/// One promise of the protocol, checked.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Check {
    /// Short name (`bad-crc`, …).
    pub name: &'static str,
    /// What `docs/protocol.md` promises.
    pub promise: &'static str,
    /// Whether the device kept it.
    pub passed: bool,
    /// What the device did.
    pub evidence: String,
}

/// A raw link to a device: frames out as bytes, frames in as decoded.
pub struct RawLink {
    port: SerialStream,
    acc: Accumulator,
    timeout: Duration,
}

/// What came back within the timeout.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// A frame that decoded.
    Frame(Frame<Response>),
    /// Bytes that did not decode as a frame.
    Garbage(String),
    /// Nothing.
    Silence,
}

impl std::fmt::Display for Reply {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reply::Frame(Frame {
                seq,
                body: Response::Hello(i),
            }) => write!(
                f,
                "seq {seq} Hello({:?}, firmware {:?}, protocol {}, capabilities {:#x}, limits {:?}, ceilings {:?})",
                i.name(),
                i.firmware_version,
                i.protocol_version,
                i.capabilities,
                i.limits,
                i.ceilings
            ),
            Reply::Frame(fr) => write!(f, "seq {} {:?}", fr.seq, fr.body),
            Reply::Garbage(e) => write!(f, "an undecodable frame ({e})"),
            Reply::Silence => write!(f, "no reply"),
        }
    }
}

impl RawLink {
    /// Opens `port` at `baud`; replies are awaited for `timeout`.
    pub fn open(port: &str, baud: u32, timeout: Duration) -> std::io::Result<Self> {
        let port = tokio_serial::new(port, baud)
            .open_native_async()
            .map_err(std::io::Error::other)?;
        Ok(Self {
            port,
            acc: Accumulator::new(),
            timeout,
        })
    }

    /// Writes `bytes` as they are.
    pub async fn write(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.port.write_all(bytes).await?;
        self.port.flush().await
    }

    /// Sends `request` as frame `seq`, a delimiter first.
    pub async fn send(&mut self, seq: u16, request: &Request<'_>) -> std::io::Result<()> {
        let mut wire = [0u8; MAX_WIRE_FRAME + 1];
        let n = encode(
            &Frame {
                seq,
                body: request.clone(),
            },
            &mut wire[1..],
        )
        .map_err(|e| std::io::Error::other(e.to_string()))?;
        self.write(&wire[..n + 1]).await
    }

    /// The next frame that is not a streamed sample, or what else came.
    pub async fn reply(&mut self) -> std::io::Result<Reply> {
        let deadline = Instant::now() + self.timeout;
        let mut byte = [0u8; 1];
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let read = tokio::time::timeout(left, self.port.read(&mut byte)).await;
            let Ok(read) = read else {
                return Ok(Reply::Silence);
            };
            if read? == 0 {
                return Ok(Reply::Silence);
            }
            match self.acc.feed(byte[0]) {
                Fed::Pending => {}
                Fed::Oversized => return Ok(Reply::Garbage("over-long".into())),
                Fed::Frame(bytes) => match decode::<Response>(bytes) {
                    Ok(Frame {
                        body: Response::Stream(_),
                        ..
                    }) => {}
                    Ok(frame) => return Ok(Reply::Frame(frame)),
                    Err(e) => return Ok(Reply::Garbage(e.to_string())),
                },
            }
        }
    }

    /// Sends `request` as `seq` and waits for its reply.
    pub async fn ask(&mut self, seq: u16, request: &Request<'_>) -> std::io::Result<Reply> {
        self.send(seq, request).await?;
        self.reply().await
    }
}

/// `raw` (postcard bytes) with its CRC, COBS-encoded, between delimiters:
/// a frame exactly as the device reads it, whatever `raw` holds.
pub fn wire_of(raw: &[u8]) -> Vec<u8> {
    let mut with_crc = raw.to_vec();
    with_crc.extend_from_slice(&[0; 4]);
    let crc = table_crc(&with_crc);
    let n = raw.len();
    with_crc[n..].copy_from_slice(&crc.to_le_bytes());
    let mut out = vec![0u8; cobs::max_encoding_length(with_crc.len()) + 2];
    let m = cobs::encode(&with_crc, &mut out[1..]);
    out.truncate(m + 2);
    out[0] = 0;
    out[m + 1] = 0;
    out
}

/// The postcard bytes of `Frame { seq, body: request }`.
fn raw_of(seq: u16, request: &Request<'_>) -> Vec<u8> {
    postcard::to_allocvec(&Frame {
        seq,
        body: request.clone(),
    })
    .expect("requests serialize")
}

fn is_error(reply: &Reply, seq: u16, code: ErrorCode) -> bool {
    matches!(reply, Reply::Frame(Frame { seq: s, body: Response::Error(c) }) if *s == seq && *c == code)
}

/// Runs every check on `link`, in order; an I/O error of the port ends the
/// run (the checks so far are kept in the error's company).
pub async fn run(link: &mut RawLink) -> (Vec<Check>, Option<std::io::Error>) {
    let mut checks = Vec::new();
    let error = run_into(link, &mut checks).await.err();
    (checks, error)
}

async fn run_into(link: &mut RawLink, checks: &mut Vec<Check>) -> std::io::Result<()> {
    let mut push = |name, promise, passed, evidence: String| {
        checks.push(Check {
            name,
            promise,
            passed,
            evidence,
        })
    };
    // The handshake.
    let reply = link.ask(1, &Request::Hello).await?;
    let info: Option<DeviceInfo> = match &reply {
        Reply::Frame(Frame {
            seq: 1,
            body: Response::Hello(info),
        }) => Some(*info),
        _ => None,
    };
    push(
        "hello",
        "Hello is answered with Hello(DeviceInfo) under the request's sequence number",
        info.is_some(),
        format!("got {reply}"),
    );
    let Some(info) = info else {
        return Ok(());
    };
    push(
        "protocol-version",
        "DeviceInfo.protocol_version is 4",
        info.protocol_version == PROTOCOL_VERSION,
        format!("protocol_version {}", info.protocol_version),
    );
    // Bad frames: each answered with Error(BadFrame), sequence 0.
    let hello = raw_of(2, &Request::Hello);
    let mut bad_crc = wire_of(&hello);
    let last = bad_crc.len() - 2;
    bad_crc[last] ^= 0x01;
    let mut trailing = hello.clone();
    trailing.push(0x07);
    let unknown = vec![3, 99]; // seq 3, variant index 99
    let oversized: Vec<u8> = std::iter::once(0)
        .chain(std::iter::repeat_n(0x55, 300))
        .chain(std::iter::once(0))
        .collect();
    for (name, promise, bytes) in [
        (
            "bad-crc",
            "a frame whose CRC does not match is answered with Error(BadFrame), sequence 0",
            bad_crc,
        ),
        (
            "trailing-bytes",
            "a frame with bytes left after its message is answered with Error(BadFrame), sequence 0",
            wire_of(&trailing),
        ),
        (
            "unknown-request",
            "an unknown request variant is answered with Error(BadFrame), sequence 0",
            wire_of(&unknown),
        ),
        (
            "oversized",
            "a frame over 194 bytes is dropped and answered with Error(BadFrame), sequence 0",
            oversized,
        ),
    ] {
        link.write(&bytes).await?;
        let reply = link.reply().await?;
        push(
            name,
            promise,
            is_error(&reply, 0, ErrorCode::BadFrame),
            format!("got {reply}"),
        );
    }
    // Plain requests.
    let reply = link.ask(4, &Request::ReadSample).await?;
    push(
        "read-sample",
        "ReadSample is answered with a Sample under its sequence number",
        matches!(
            reply,
            Reply::Frame(Frame {
                seq: 4,
                body: Response::Sample(_)
            })
        ),
        format!("got {reply}"),
    );
    let reply = link.ask(5, &Request::Heartbeat).await?;
    push(
        "heartbeat",
        "Heartbeat is answered with Ack",
        matches!(
            reply,
            Reply::Frame(Frame {
                seq: 5,
                body: Response::Ack
            })
        ),
        format!("got {reply}"),
    );
    // Limits above the ceilings are refused and change nothing.
    let above = Limits {
        max_voltage_v: info.ceilings.max_voltage_v * 2.0 + 1.0,
        ..info.limits
    };
    let reply = link.ask(6, &Request::SetLimits(above)).await?;
    let after = link.ask(7, &Request::Hello).await?;
    let kept = matches!(&after, Reply::Frame(Frame { body: Response::Hello(i), .. }) if i.limits == info.limits);
    push(
        "limits-above-ceilings",
        "SetLimits above the board's ceilings is answered with Error(BadValue) and the limits stay",
        is_error(&reply, 6, ErrorCode::BadValue) && kept,
        format!(
            "max_voltage_v {} against a ceiling of {}: got {reply}; limits after: {}",
            above.max_voltage_v,
            info.ceilings.max_voltage_v,
            if kept {
                "unchanged"
            } else {
                "changed or unread"
            }
        ),
    );
    Ok(())
}

//! A raw link to a device for the checks: frames out as bytes (whatever
//! they hold), frames in as decoded, with no retries and no resync beyond
//! the framing's own, so a device is seen as it is.

use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPortBuilderExt, SerialStream};

use crate::protocol::{
    Accumulator, ErrorCode, Fed, Frame, MAX_WIRE_FRAME, Request, Response, Sample, decode, encode,
    table_crc,
};

/// A raw link to a device.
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
    /// Bytes that did not decode as a frame, and why.
    Garbage(String),
    /// Nothing.
    Silence,
}

impl Reply {
    /// The reply's body if it is a frame under `seq`.
    pub fn under(&self, seq: u16) -> Option<&Response> {
        match self {
            Reply::Frame(f) if f.seq == seq => Some(&f.body),
            _ => None,
        }
    }

    /// Whether it is `Error(code)` under `seq`.
    pub fn is_error(&self, seq: u16, code: ErrorCode) -> bool {
        matches!(self.under(seq), Some(Response::Error(c)) if *c == code)
    }

    /// Whether it is `Ack` under `seq`.
    pub fn is_ack(&self, seq: u16) -> bool {
        matches!(self.under(seq), Some(Response::Ack))
    }

    /// The sample it carries under `seq` (`Sample`, not `Stream`).
    pub fn sample(&self, seq: u16) -> Option<Sample> {
        match self.under(seq) {
            Some(Response::Sample(s)) => Some(*s),
            _ => None,
        }
    }
}

impl std::fmt::Display for Reply {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reply::Frame(Frame {
                seq,
                body: Response::Hello(i),
            }) => write!(
                f,
                "seq {seq} Hello({:?}, firmware {:?}, protocol {}, capabilities {:#x}, limits {:?}, ceilings {:?}, max_stream_wall_hz {}, time_scale {})",
                i.name(),
                i.firmware_version,
                i.protocol_version,
                i.capabilities,
                i.limits,
                i.ceilings,
                i.max_stream_wall_hz,
                i.time_scale
            ),
            Reply::Frame(Frame {
                seq,
                body: Response::Sample(s),
            }) => write!(
                f,
                "seq {seq} Sample(t {} us, commanded {} V, {} °C, strain {}, status {:#x})",
                s.time_us, s.commanded_v, s.temperature_c, s.strain, s.status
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

    /// How long a reply is awaited.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Writes `bytes` as they are.
    pub async fn write(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.port.write_all(bytes).await?;
        self.port.flush().await
    }

    /// Sends `request` as frame `seq`, a delimiter first.
    pub async fn send(&mut self, seq: u16, request: &Request<'_>) -> std::io::Result<()> {
        self.write(&wire_frame(seq, request)).await
    }

    /// The next frame (a streamed sample included), or what else came
    /// within `wait`.
    pub async fn next(&mut self, wait: Duration) -> std::io::Result<Reply> {
        let deadline = Instant::now() + wait;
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
                Fed::Frame(bytes) => {
                    return Ok(match decode::<Response>(bytes) {
                        Ok(frame) => Reply::Frame(frame),
                        Err(e) => Reply::Garbage(e.to_string()),
                    });
                }
            }
        }
    }

    /// The next frame that is not a streamed sample, or what else came.
    pub async fn reply(&mut self) -> std::io::Result<Reply> {
        let deadline = Instant::now() + self.timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.next(left).await? {
                Reply::Frame(Frame {
                    body: Response::Stream(_),
                    ..
                }) => {}
                other => return Ok(other),
            }
        }
    }

    /// Sends `request` as `seq` and waits for its reply.
    pub async fn ask(&mut self, seq: u16, request: &Request<'_>) -> std::io::Result<Reply> {
        self.send(seq, request).await?;
        self.reply().await
    }

    /// The reply under `seq`, a frame under sequence 0 (the device's
    /// unsolicited `BadFrame`), garbage or silence, whichever comes first;
    /// replies under other numbers (late ones, to earlier requests) and
    /// streamed samples are passed over, and counted.
    pub async fn reply_to(&mut self, seq: u16) -> std::io::Result<(Reply, usize)> {
        let deadline = Instant::now() + self.timeout;
        let mut passed = 0;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let reply = self.next(left).await?;
            match &reply {
                Reply::Frame(Frame {
                    body: Response::Stream(_),
                    ..
                }) => {}
                Reply::Frame(f) if f.seq != seq && f.seq != 0 => passed += 1,
                _ => return Ok((reply, passed)),
            }
        }
    }

    /// Reads and drops whatever comes until `quiet` passes with nothing;
    /// how many frames that was.
    pub async fn drain(&mut self, quiet: Duration) -> std::io::Result<usize> {
        let mut n = 0;
        while self.next(quiet).await? != Reply::Silence {
            n += 1;
        }
        Ok(n)
    }
}

/// `request` as frame `seq` on the wire, a delimiter first.
pub fn wire_frame(seq: u16, request: &Request<'_>) -> Vec<u8> {
    let mut wire = [0u8; MAX_WIRE_FRAME + 1];
    let n = encode(
        &Frame {
            seq,
            body: request.clone(),
        },
        &mut wire[1..],
    )
    .expect("a request fits a frame");
    wire[..n + 1].to_vec()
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
pub fn raw_of(seq: u16, request: &Request<'_>) -> Vec<u8> {
    postcard::to_allocvec(&Frame {
        seq,
        body: request.clone(),
    })
    .expect("requests serialize")
}

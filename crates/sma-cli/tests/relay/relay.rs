//! The relay: a hostile line between `sma flash` and the device, which an
//! [`Attack`] drives frame by frame.

use super::processes::*;
use super::tables::*;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sma_daq::protocol::{ErrorCode, Frame, Request, Response, decode};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// What the relay does with one frame.
pub(crate) enum Act {
    /// Pass it on unchanged.
    Forward,
    /// Swallow it.
    Drop,
    /// Pass these bytes on instead (delimiter included).
    Send(Vec<u8>),
    /// Answer the sender with these bytes, pass nothing on.
    Answer(Vec<u8>),
    /// Cut the line: nothing more passes, both ends are closed.
    Cut,
}

impl Act {
    pub(crate) fn label(&self) -> &'static str {
        match self {
            Act::Forward => "forwarded",
            Act::Drop => "dropped",
            Act::Send(_) => "rewritten",
            Act::Answer(_) => "answered",
            Act::Cut => "cut",
        }
    }
}

/// A hostile line. `wire` is a frame's bytes as they came (COBS, no
/// delimiter); `frame` is its decoding, if it decodes.
pub(crate) trait Attack: Send + 'static {
    fn on_host(&mut self, _wire: &[u8], _frame: Option<&Frame<Request<'_>>>) -> Act {
        Act::Forward
    }
    fn on_device(&mut self, _wire: &[u8], _frame: Option<&Frame<Response>>) -> Act {
        Act::Forward
    }
}

/// A frame from the host as the relay saw it, and what it did with it.
#[derive(Debug, Clone)]
pub(crate) struct HostFrame {
    pub(crate) seq: Option<u16>,
    pub(crate) kind: &'static str,
    pub(crate) offset: Option<u32>,
    pub(crate) act: &'static str,
}

/// What went over the line.
#[derive(Debug, Default)]
pub(crate) struct Log {
    pub(crate) host: Vec<HostFrame>,
    /// Every frame the device sent but the streamed samples.
    pub(crate) device: Vec<(Frame<Response>, &'static str)>,
    /// Why the relay stopped early, if it did.
    pub(crate) error: Option<String>,
}

impl Log {
    pub(crate) fn count(&self, kind: &str, act: &str) -> usize {
        self.host
            .iter()
            .filter(|f| f.kind == kind && f.act == act)
            .count()
    }

    /// The device's replies to requests of `kind` (as far as they were
    /// recognised: the sequence numbers of those that decoded).
    pub(crate) fn replies_to(&self, kind: &str) -> Vec<&Response> {
        let seqs: Vec<u16> = self
            .host
            .iter()
            .filter(|f| f.kind == kind)
            .filter_map(|f| f.seq)
            .collect();
        self.device
            .iter()
            .filter(|(f, _)| seqs.contains(&f.seq))
            .map(|(f, _)| &f.body)
            .collect()
    }

    /// `BadFrame` refusals (sequence 0: the device could not read the frame).
    pub(crate) fn bad_frames(&self) -> usize {
        self.device
            .iter()
            .filter(|(f, _)| f.seq == 0 && f.body == Response::Error(ErrorCode::BadFrame))
            .count()
    }
}

pub(crate) fn kind(r: &Request<'_>) -> &'static str {
    match r {
        Request::Hello => "Hello",
        Request::TableBegin { .. } => "TableBegin",
        Request::TableChunk { .. } => "TableChunk",
        Request::TableCommit => "TableCommit",
        Request::TableVerify => "TableVerify",
        Request::SetCalibration(_) => "SetCalibration",
        Request::ClearFault => "ClearFault",
        Request::Heartbeat => "Heartbeat",
        _ => "other",
    }
}

/// The relay: a pty pair whose one end a host opens, the device's pty at
/// the other, on a thread that ends when told to, when its line is cut, or
/// after [`RELAY_LIMIT`].
pub(crate) struct Relay {
    /// The terminal the host opens.
    pub(crate) path: String,
    pub(crate) stop: Arc<AtomicBool>,
    pub(crate) thread: Option<JoinHandle<Log>>,
}

impl Relay {
    pub(crate) fn start(device: &str, attack: impl Attack) -> Self {
        let device = device.to_string();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let (tx, rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            runtime().block_on(async move {
                let mut dev = Port::open(&device);
                let (mut host, path) = Port::pty();
                tx.send(path).expect("send");
                relay(host.get(), dev.get(), attack, &flag).await
            })
        });
        let path = rx.recv().expect("the relay starts");
        Self {
            path,
            stop,
            thread: Some(thread),
        }
    }

    /// Stops the relay (closing both its ends) and returns what it saw.
    pub(crate) fn finish(mut self) -> Log {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .take()
            .expect("running")
            .join()
            .expect("the relay thread")
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Whether an error is a pty master's "no process has the terminal open".
pub(crate) fn no_peer(e: &std::io::Error) -> bool {
    e.raw_os_error() == Some(5)
}

/// The frames that `bytes` complete, each without its delimiter (an empty
/// one for a lone delimiter), after what `partial` held of the first; the
/// bytes of the frame not yet complete are left in `partial`.
fn frames(partial: &mut Vec<u8>, bytes: &[u8]) -> Vec<Vec<u8>> {
    let mut whole = Vec::new();
    for &b in bytes {
        if b == 0 {
            whole.push(std::mem::take(partial));
        } else {
            partial.push(b);
        }
    }
    whole
}

/// Does `act` with the frame `raw` (its bytes, the delimiter not among
/// them) that came from `back` on its way to `onward`. Ends the relay with
/// `Err`: the error of a write to a peer that is there, or `None` where
/// the attack cuts the line.
async fn carry(
    act: Act,
    raw: &[u8],
    onward: &mut tokio_serial::SerialStream,
    back: &mut tokio_serial::SerialStream,
) -> Result<(), Option<String>> {
    let sent = match act {
        Act::Forward => onward.write_all(&[raw, &[0]].concat()).await,
        Act::Send(bytes) => onward.write_all(&bytes).await,
        Act::Answer(bytes) => back.write_all(&bytes).await,
        Act::Drop => Ok(()),
        Act::Cut => return Err(None),
    };
    match sent {
        Err(e) if !no_peer(&e) => Err(Some(format!("writing: {e}"))),
        _ => Ok(()),
    }
}

pub(crate) async fn relay(
    host: &mut tokio_serial::SerialStream,
    dev: &mut tokio_serial::SerialStream,
    mut attack: impl Attack,
    stop: &AtomicBool,
) -> Log {
    let deadline = Instant::now() + RELAY_LIMIT;
    let mut log = Log::default();
    let (mut host_bytes, mut dev_bytes) = (Vec::new(), Vec::new());
    let (mut hbuf, mut dbuf) = ([0u8; 1024], [0u8; 1024]);
    while !stop.load(Ordering::Relaxed) && Instant::now() < deadline {
        tokio::select! {
            r = host.read(&mut hbuf) => {
                let n = match r {
                    Ok(n) => n,
                    // No host has its end open (yet, or any more).
                    Err(e) if no_peer(&e) => 0,
                    Err(e) => { log.error = Some(format!("host side: {e}")); break; }
                };
                if n == 0 {
                    tokio::time::sleep(Duration::from_millis(2)).await;
                }
                for raw in frames(&mut host_bytes, &hbuf[..n]) {
                    if raw.is_empty() {
                        let _ = dev.write_all(&[0]).await;
                        continue;
                    }
                    let mut copy = raw.clone();
                    let frame = decode::<Request>(&mut copy).ok();
                    let act = attack.on_host(&raw, frame.as_ref());
                    log.host.push(HostFrame {
                        seq: frame.as_ref().map(|f| f.seq),
                        kind: frame.as_ref().map_or("undecodable", |f| kind(&f.body)),
                        offset: match frame.as_ref().map(|f| &f.body) {
                            Some(Request::TableChunk { offset, .. }) => Some(*offset),
                            _ => None,
                        },
                        act: act.label(),
                    });
                    if let Err(why) = carry(act, &raw, dev, host).await {
                        log.error = why;
                        return log;
                    }
                }
            }
            r = dev.read(&mut dbuf) => {
                let n = match r {
                    Ok(n) => n,
                    Err(e) => { log.error = Some(format!("device side: {e}")); break; }
                };
                for raw in frames(&mut dev_bytes, &dbuf[..n]) {
                    if raw.is_empty() {
                        continue;
                    }
                    let mut copy = raw.clone();
                    let frame = decode::<Response>(&mut copy).ok();
                    let act = attack.on_device(&raw, frame.as_ref());
                    if let Some(f) = &frame {
                        if !matches!(f.body, Response::Stream(_)) {
                            log.device.push((f.clone(), act.label()));
                        }
                    }
                    if let Err(why) = carry(act, &raw, host, dev).await {
                        log.error = why;
                        return log;
                    }
                }
            }
            _ = tokio::time::sleep(Duration::from_millis(20)) => {}
        }
    }
    log
}

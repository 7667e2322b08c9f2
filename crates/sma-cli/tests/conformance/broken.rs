//! Deliberately broken devices: the reference device
//! (`sma_daq::device::Device` on the virtual board, as `sma virtual-daq`
//! serves it) with one promise of `docs/protocol.md` broken each, served
//! on a pty by a thread of the test. They live here, in the tests, so that
//! no switch of the `sma` binary can make a device misbehave by accident.
//!
//! Each fault is the kind of mistake a device written from the page makes:
//! a watchdog never armed, limits taken unchecked, a stream timer at half
//! the rate, a latch that re-evaluates its condition, a CRC appended big-
//! endian, a transfer not abandoned by a new host's `Hello`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use sma_daq::device::{Device, Tables};
use sma_daq::protocol::{
    ErrorCode, Frame, MAX_STREAM_HZ, MAX_WIRE_FRAME, MIN_STREAM_HZ, Request, Response, TableInfo,
    capability, decode, encode, status,
};
use sma_daq::store::{PolicyStore, RamFlash, layout};
use sma_daq::virtual_device::{VirtualBoard, pty};
use sma_model::{ModelConfig, SensorNoise};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// The virtual device's time scale here.
const TIME_SCALE: f64 = 1000.0;

/// The promise a device breaks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// None: the reference device as it is (the fixture's own control).
    None,
    /// The watchdog is fed by the device itself, so it never trips.
    WatchdogOff,
    /// `SetLimits` above the ceilings or out of range is acknowledged.
    AcceptsBadLimits,
    /// A stream runs at half the rate it was asked for and acknowledged.
    HalfRateStream,
    /// `SetLimits` clears a latched over-temperature (the latch
    /// re-evaluates its condition instead of holding).
    LatchClearsOnLimits,
    /// Replies carry their CRC big-endian.
    BigEndianCrc,
    /// A new host's `Hello` does not abandon a transfer in progress.
    KeepsCutTransfer,
    /// A `StartStream` while a stream runs is acknowledged, and the old
    /// stream goes on, its counter with it.
    StreamGoesOn,
    /// No fault: a device whose host reads late, so that its full queue
    /// drops two stream samples in three (all but counters 2, 5, 8 …), as
    /// the QEMU firmware does on a loaded machine. Its counters have gaps,
    /// but every sample is counted, as the protocol asks.
    DropsStreamSamples,
}

/// What the fault does with a request.
enum Action {
    /// The device handles it as sent.
    Pass,
    /// The device handles this instead.
    Replace(Request<'static>),
    /// The device never sees it; the host gets this.
    Answer(Response),
}

impl Fault {
    fn request<B: sma_daq::device::Board, T: Tables>(
        self,
        req: &Frame<Request<'_>>,
        device: &mut Device<B, T>,
    ) -> Action {
        match (self, &req.body) {
            (Fault::AcceptsBadLimits, Request::SetLimits(l))
                if !l.fits_under(&device.ceilings().limits) =>
            {
                Action::Answer(Response::Ack)
            }
            (Fault::HalfRateStream, Request::StartStream { rate_hz }) => {
                let wall = f64::from(*rate_hz) * TIME_SCALE;
                let taken = (MIN_STREAM_HZ..=MAX_STREAM_HZ).contains(rate_hz)
                    && wall <= f64::from(device.ceilings().max_stream_wall_hz);
                if taken && rate_hz / 2.0 >= MIN_STREAM_HZ {
                    Action::Replace(Request::StartStream {
                        rate_hz: rate_hz / 2.0,
                    })
                } else {
                    Action::Pass
                }
            }
            (Fault::StreamGoesOn, Request::StartStream { rate_hz })
                if device.flags() & status::STREAMING != 0
                    && (MIN_STREAM_HZ..=MAX_STREAM_HZ).contains(rate_hz) =>
            {
                Action::Answer(Response::Ack)
            }
            (Fault::LatchClearsOnLimits, Request::SetLimits(_))
                if device.flags() & status::OVER_TEMPERATURE != 0 =>
            {
                let _ = device.handle(&Frame {
                    seq: 0xffff,
                    body: Request::ClearFault,
                });
                Action::Pass
            }
            _ => Action::Pass,
        }
    }

    /// Once a pass of the serve loop.
    fn tick<B: sma_daq::device::Board, T: Tables>(self, device: &mut Device<B, T>) {
        if self == Fault::WatchdogOff {
            let _ = device.handle(&Frame {
                seq: 0xffff,
                body: Request::Heartbeat,
            });
        }
    }

    /// `frame` on the wire as this device sends it.
    fn wire(self, frame: &Frame<Response>) -> Vec<u8> {
        let mut buf = [0u8; MAX_WIRE_FRAME];
        let n = encode(frame, &mut buf).expect("a reply fits a frame");
        if self != Fault::BigEndianCrc {
            return buf[..n].to_vec();
        }
        let mut raw = buf[..n - 1].to_vec();
        let m = cobs::decode_in_place(&mut raw).expect("our own COBS");
        raw.truncate(m);
        raw[m - 4..].reverse();
        let mut out = vec![0u8; cobs::max_encoding_length(m) + 1];
        let k = cobs::encode(&raw, &mut out);
        out.truncate(k + 1);
        out[k] = 0;
        out
    }
}

/// Tables whose transfer a `Hello` does not abandon.
pub struct KeepTransfer<T>(T);

impl<T: Tables> Tables for KeepTransfer<T> {
    const SUPPORTED: bool = true;
    fn begin(&mut self, length: u32, crc32: u32) -> Result<(), ErrorCode> {
        self.0.begin(length, crc32)
    }
    fn chunk(&mut self, offset: u32, data: &[u8]) -> Result<(), ErrorCode> {
        self.0.chunk(offset, data)
    }
    fn commit(&mut self) -> Result<TableInfo, ErrorCode> {
        self.0.commit()
    }
    fn info(&self) -> Option<TableInfo> {
        self.0.info()
    }
    fn image(&self) -> Option<sma_policy::image::Image<'_>> {
        self.0.image()
    }
    fn transferring(&self) -> bool {
        self.0.transferring()
    }
    fn abort(&mut self) {}
}

/// A broken device running on its own thread, on a new pty.
pub struct Broken {
    /// The terminal a host opens.
    pub path: String,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

fn device_with<T: Tables>(tables: T) -> Device<VirtualBoard, T> {
    let config = ModelConfig::default();
    let board = VirtualBoard::new(&config, TIME_SCALE, SensorNoise::default(), 1).expect("board");
    let mut device = Device::with_tables(
        board,
        tables,
        "sma-broken",
        [0, 0, 1],
        capability::SIMULATED,
        TIME_SCALE as f32,
    );
    device
        .set_calibration(VirtualBoard::calibration(&config))
        .expect("the board's calibration");
    device
}

fn store() -> PolicyStore<RamFlash<Vec<u8>>> {
    let flash = RamFlash::erased(vec![0; 2 * layout::SLOT_SIZE as usize]);
    PolicyStore::open(flash, layout::SLOT_SIZE).expect("the layout fits")
}

impl Broken {
    /// Starts a device with `fault`.
    pub fn start(fault: Fault) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let (tx, rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .expect("runtime");
            rt.block_on(async move {
                let (master, path) = pty().expect("a pty");
                tx.send(path).expect("the test waits");
                if fault == Fault::KeepsCutTransfer {
                    serve(master, device_with(KeepTransfer(store())), fault, &flag).await;
                } else {
                    serve(master, device_with(store()), fault, &flag).await;
                }
            });
        });
        let path = rx.recv().expect("the device starts");
        Self {
            path,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Broken {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Serves `device` with `fault` on `port` until `stop`.
async fn serve<T: Tables>(
    mut port: tokio_serial::SerialStream,
    mut device: Device<VirtualBoard, T>,
    fault: Fault,
    stop: &AtomicBool,
) {
    let mut frame: Vec<u8> = Vec::new();
    let mut input = [0u8; 1024];
    while !stop.load(Ordering::Relaxed) {
        let mut out: Vec<Frame<Response>> = Vec::new();
        let read = tokio::time::timeout(Duration::from_millis(1), port.read(&mut input)).await;
        let n = match read {
            Ok(Ok(n)) => n,
            // No host has the terminal open yet.
            Ok(Err(_)) => {
                tokio::time::sleep(Duration::from_millis(2)).await;
                0
            }
            Err(_) => 0,
        };
        for &b in &input[..n] {
            if b != 0 {
                frame.push(b);
                continue;
            }
            let bytes = std::mem::take(&mut frame);
            let mut copy = bytes.clone();
            let mut feed: Vec<u8> = bytes;
            if let Ok(req) = decode::<Request<'_>>(&mut copy) {
                match fault.request(&req, &mut device) {
                    Action::Pass => {}
                    Action::Replace(body) => {
                        let mut buf = [0u8; MAX_WIRE_FRAME];
                        let n = encode(&Frame { seq: req.seq, body }, &mut buf).expect("fits");
                        feed = buf[..n - 1].to_vec();
                    }
                    Action::Answer(body) => {
                        out.push(Frame { seq: req.seq, body });
                        continue;
                    }
                }
            }
            for &x in feed.iter().chain(std::iter::once(&0)) {
                device.feed(x, &mut |f| out.push(f));
            }
        }
        fault.tick(&mut device);
        device.poll(&mut |f| out.push(f));
        let dropped = |f: &Frame<Response>| {
            fault == Fault::DropsStreamSamples
                && matches!(f.body, Response::Stream(_))
                && f.seq % 3 != 2
        };
        for f in out.iter().filter(|f| f.seq != 0xffff && !dropped(f)) {
            let bytes = fault.wire(f);
            let _ = tokio::time::timeout(Duration::from_millis(50), port.write_all(&bytes)).await;
        }
    }
}

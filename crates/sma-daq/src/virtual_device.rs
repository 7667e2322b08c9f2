//! The virtual DAQ device: the shared [`crate::device::Device`] logic
//! on a simulated wire, served over a pseudo-terminal.

use std::time::{Duration, Instant};

use sma_model::ModelConfig;
use sma_rl::plant::SensorNoise;
use sma_rl::rng::Rng;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::device::{Board, Device};
use crate::protocol::{Calibration, Frame, MAX_WIRE_FRAME, Response, capability, encode};
use crate::rig::SimRig;
use crate::store::{PolicyStore, RamFlash, layout};

/// The virtual device: the shared device logic on the simulated wire, with
/// two table slots in RAM (the firmware's layout), so that `sma flash` and
/// `sma run` work against it as against the board.
pub type VirtualDevice = Device<VirtualBoard, PolicyStore<RamFlash<Vec<u8>>>>;

/// The simulated rig with a clock that runs `time_scale` times real time,
/// and sensor noise.
pub struct VirtualBoard {
    rig: SimRig,
    origin: Instant,
    time_scale: f64,
    noise: SensorNoise,
    rng: Rng,
}

impl VirtualBoard {
    /// A board around the wire of `config`, fully martensitic at ambient.
    pub fn new(
        config: &ModelConfig,
        time_scale: f64,
        noise: SensorNoise,
        seed: u64,
    ) -> Result<Self, sma_model::ParamError> {
        Ok(Self {
            rig: SimRig::new(config)?,
            origin: Instant::now(),
            time_scale,
            noise,
            rng: Rng::new(seed),
        })
    }

    /// The calibration this board's sensors follow (the device must be set to it).
    pub fn calibration(config: &ModelConfig) -> Calibration {
        crate::rig::calibration(config)
    }

    /// The true strain now.
    pub fn strain(&self) -> f64 {
        self.rig.strain()
    }
}

impl Board for VirtualBoard {
    fn thermocouple_raw(&mut self) -> i32 {
        let noise = self.noise.temperature_sigma_c * self.rng.normal();
        self.rig.thermocouple_raw(noise)
    }

    fn position_raw(&mut self) -> i32 {
        let noise = self.noise.strain_sigma * self.rng.normal();
        self.rig.position_raw(noise)
    }

    fn set_voltage(&mut self, voltage_v: f32) {
        self.rig.set_voltage(voltage_v);
    }

    fn now_us(&mut self) -> u64 {
        (self.origin.elapsed().as_secs_f64() * self.time_scale * 1e6) as u64
    }

    fn wall_us(&mut self) -> u64 {
        self.origin.elapsed().as_micros() as u64
    }

    fn advance_to(&mut self, time_us: u64) {
        self.rig.advance_to(time_us);
    }
}

/// A device with the virtual board, its calibration set, and erased table
/// slots.
pub fn virtual_device(
    config: &ModelConfig,
    time_scale: f64,
    noise: SensorNoise,
    seed: u64,
) -> Result<VirtualDevice, sma_model::ParamError> {
    let board = VirtualBoard::new(config, time_scale, noise, seed)?;
    let flash = RamFlash::erased(vec![0; 2 * layout::SLOT_SIZE as usize]);
    let mut device = Device::with_tables(
        board,
        PolicyStore::open(flash, layout::SLOT_SIZE),
        "sma-virtual",
        version(),
        capability::SIMULATED,
        time_scale as f32,
    );
    device.set_calibration(VirtualBoard::calibration(config));
    let mut limits = device.limits();
    limits.max_voltage_v = config.supply.max_voltage_v as f32;
    device.set_limits(limits);
    Ok(device)
}

fn version() -> [u8; 3] {
    let mut v = env!("CARGO_PKG_VERSION")
        .split('.')
        .map(|p| p.parse::<u8>().unwrap_or(0));
    [
        v.next().unwrap_or(0),
        v.next().unwrap_or(0),
        v.next().unwrap_or(0),
    ]
}

/// Serves `device` on `port` until `stop` returns true or the port fails.
/// Every frame the host sends is answered; timed events (hold ends, stream
/// samples, the watchdog) are run as they fall due.
pub async fn serve<P>(
    port: &mut P,
    device: &mut VirtualDevice,
    stop: impl Fn() -> bool,
) -> std::io::Result<()>
where
    P: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    let mut input = [0u8; 1024];
    let mut out: Vec<u8> = Vec::with_capacity(4096);
    let mut wire = [0u8; MAX_WIRE_FRAME];
    let scale = f64::from(device_scale(device));
    while !stop() {
        // Sleep until the next timed event, but wake at least every 2 ms for
        // the watchdog and the stop flag.
        let now = device.board.now_us();
        let wait_us = device.next_event_us().map_or(2000.0, |t| {
            (t.saturating_sub(now) as f64 / scale).min(2000.0)
        });
        let read =
            tokio::time::timeout(Duration::from_micros(wait_us as u64), port.read(&mut input))
                .await;
        if let Ok(r) = read {
            let n = match r {
                Ok(n) => n,
                // No host has the terminal open (EIO on a pty master): wait for one.
                Err(e) if no_host(&e) => 0,
                Err(e) => return Err(e),
            };
            if n == 0 {
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
            for &b in &input[..n] {
                if let Some(reply) = device.feed(b) {
                    push(&mut out, &mut wire, &reply);
                }
            }
        }
        let watchdog_was = device.flags() & crate::protocol::status::WATCHDOG;
        device.poll(&mut |frame| push(&mut out, &mut wire, &frame));
        if device.flags() & crate::protocol::status::WATCHDOG != watchdog_was {
            eprintln!(
                "watchdog: no frame from the host for {} ms; 0 V applied",
                device.host_silence_us() / 1000
            );
        }
        if !out.is_empty() {
            match port.write_all(&out).await {
                Ok(()) => {}
                // Nobody to hear it: the host went away.
                Err(e) if no_host(&e) => {}
                Err(e) => return Err(e),
            }
            out.clear();
        }
    }
    Ok(())
}

/// A pty master whose terminal no process has open reads and writes EIO.
fn no_host(e: &std::io::Error) -> bool {
    e.raw_os_error() == Some(5)
}

fn device_scale(device: &VirtualDevice) -> f32 {
    device.board.time_scale as f32
}

fn push(out: &mut Vec<u8>, wire: &mut [u8; MAX_WIRE_FRAME], frame: &Frame<Response>) {
    if let Ok(n) = encode(frame, wire) {
        out.extend_from_slice(&wire[..n]);
    }
}

/// A virtual device running on its own thread, on a new pseudo-terminal.
pub struct Running {
    /// The terminal a host opens.
    pub path: String,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<std::io::Result<()>>>,
}

impl Running {
    /// Starts a device with the wire of `config`.
    pub fn start(config: &ModelConfig, time_scale: f64) -> std::io::Result<Self> {
        let mut device = virtual_device(config, time_scale, SensorNoise::default(), 1)
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        let (tx, rx) = std::sync::mpsc::channel();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()?;
            rt.block_on(async move {
                let (mut master, slave) =
                    tokio_serial::SerialStream::pair().map_err(std::io::Error::other)?;
                use tokio_serial::SerialPort;
                let _ = tx.send(slave.name().unwrap_or_default());
                drop(slave);
                serve(&mut master, &mut device, || {
                    flag.load(std::sync::atomic::Ordering::Relaxed)
                })
                .await
            })
        });
        let path = rx
            .recv()
            .map_err(|_| std::io::Error::other("the device thread did not start"))?;
        Ok(Self {
            path,
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

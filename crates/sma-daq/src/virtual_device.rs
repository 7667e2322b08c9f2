//! The virtual DAQ device: the shared [`crate::device::Device`] logic
//! on a simulated wire, served over a pseudo-terminal.

use std::time::{Duration, Instant};

use sma_model::sensing::FrontEnd;
use sma_model::{ElectricalSensing, Rng, SensorNoise};
use sma_model::{ModelConfig, TanhHysteresis};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::device::{Board, Ceilings, Device, Tables};
use crate::outbox::Outbox;
use crate::protocol::{Calibration, Limits, capability};
use crate::rig::SimRig;
use crate::store::{PolicyStore, RamFlash, layout};

/// The virtual device: the shared device logic on the simulated wire, with
/// two table slots in RAM (the firmware's layout), so that `sma flash` and
/// `sma run` work against it as against the board.
pub type VirtualDevice = Device<VirtualBoard, PolicyStore<RamFlash<Vec<u8>>>>;

/// The simulated rig with a clock that runs `time_scale` times real time,
/// and sensor noise. It measures the voltage across the wire and the
/// current through it (the model's `V / R(ξ, T)` through its
/// [`ElectricalSensing`]: exact on a noise-free board, a bench DAQ's ADCs,
/// noise, probe current and settling with sensor noise), so its device advertises
/// [`MEASURES_VOLTAGE`](capability::MEASURES_VOLTAGE) and
/// [`MEASURES_CURRENT`](capability::MEASURES_CURRENT).
pub struct VirtualBoard {
    rig: SimRig<Box<dyn sma_model::DynHysteresis>>,
    ceilings: Ceilings,
    origin: Instant,
    time_scale: f64,
    noise: SensorNoise,
    rng: Rng,
    position: std::sync::Arc<std::sync::atomic::AtomicBool>,
    electrical: ElectricalSensing,
    front_end: FrontEnd,
    /// The last reading of the front end and the device time it was
    /// taken at (voltage and current are read together, once a sample).
    reading: Option<(u64, (f64, f64))>,
    now_us: u64,
}

impl VirtualBoard {
    /// A board around the wire of `config` (its tanh model), fully
    /// martensitic at ambient.
    pub fn new(
        config: &ModelConfig,
        time_scale: f64,
        noise: SensorNoise,
        seed: u64,
    ) -> Result<Self, sma_model::ParamError> {
        let tanh = TanhHysteresis::<16>::new(config.tanh, config.wire.ambient_c);
        Self::with_hysteresis(config, Box::new(tanh), time_scale, noise, seed)
    }

    /// A board around the wire, physics and sensors of `config` with any
    /// hysteresis (a [`RigPreset`](sma_model::RigPreset)'s, say).
    pub fn with_hysteresis(
        config: &ModelConfig,
        hysteresis: Box<dyn sma_model::DynHysteresis>,
        time_scale: f64,
        noise: SensorNoise,
        seed: u64,
    ) -> Result<Self, sma_model::ParamError> {
        let rig = SimRig::with_hysteresis(config, hysteresis)?;
        let ceilings = Ceilings::for_sensor(
            Limits {
                max_voltage_v: config.supply.max_voltage_v as f32,
                ..CEILINGS
            },
            &rig.calibration(),
            MAX_STREAM_WALL_HZ,
        );
        Ok(Self {
            rig,
            ceilings,
            origin: Instant::now(),
            time_scale,
            noise,
            rng: Rng::new(seed),
            position: std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true)),
            electrical: if noise == SensorNoise::default() {
                ElectricalSensing::EXACT
            } else {
                ElectricalSensing::BENCH
            },
            front_end: FrontEnd::default(),
            reading: None,
            now_us: 0,
        })
    }

    /// How the board measures the wire's voltage and current (by default
    /// [`ElectricalSensing::EXACT`] on a noise-free board,
    /// [`ElectricalSensing::BENCH`] on one with sensor noise).
    pub fn set_electrical_sensing(&mut self, sensing: ElectricalSensing) {
        self.electrical = sensing;
        self.front_end = FrontEnd::default();
        self.reading = None;
    }

    /// The wire's voltage and current as the front end reads them at the
    /// current device time (one reading a sample: both values of a sample
    /// come from it).
    fn electrical_reading(&mut self) -> (f64, f64) {
        let now = self.now_us;
        if let Some((t, r)) = self.reading {
            if t == now {
                return r;
            }
        }
        let r = self.front_end.read(
            &self.electrical,
            now as f64 * 1e-6,
            self.rig.voltage_v(),
            self.rig.resistance_ohm(),
            &mut self.rng,
        );
        self.reading = Some((now, r));
        r
    }

    /// Takes the position transducer off (`false`) or puts it back: a
    /// board without one reports no strain (NaN), as an actuator sensing
    /// nothing but its own voltage, current and temperature does.
    pub fn set_position_sensor(&mut self, present: bool) {
        self.position
            .store(present, std::sync::atomic::Ordering::Relaxed);
    }

    /// The switch of the position transducer, to take it off while the
    /// device serves (a transducer lost mid-session, in tests).
    pub fn position_switch(&self) -> std::sync::Arc<std::sync::atomic::AtomicBool> {
        self.position.clone()
    }

    /// The calibration this board's sensors follow (the device must be set to it).
    pub fn calibration(config: &ModelConfig) -> Calibration {
        crate::rig::calibration(config)
    }

    /// The true strain now.
    pub fn strain(&self) -> f64 {
        self.rig.strain()
    }

    /// The model wire's resistance now, `R(ξ, T)`, Ω (what the simulated
    /// current is computed from).
    pub fn resistance_ohm(&self) -> f64 {
        self.rig.resistance_ohm()
    }
}

/// The virtual board's hard ceilings (the voltage one is the configured
/// supply's): the wire is never driven above 150 °C, and the watchdog
/// cannot be set longer than 5 s.
pub const CEILINGS: Limits = Limits {
    max_voltage_v: 2.8,
    max_temperature_c: 150.0,
    watchdog_ms: 5000,
};

/// Stream samples per wall-clock second the virtual link carries: a fifth
/// of what `sma bench` measured through a pty.
pub const MAX_STREAM_WALL_HZ: f32 = 20_000.0;

impl Board for VirtualBoard {
    fn ceilings(&self) -> Ceilings {
        self.ceilings
    }

    fn thermocouple_raw(&mut self) -> i32 {
        let noise = self.noise.temperature_c(&mut self.rng);
        self.rig.thermocouple_raw(noise)
    }

    fn position_raw(&mut self) -> i32 {
        let noise = self.noise.strain(&mut self.rng);
        self.rig.position_raw(noise)
    }

    fn measures_position(&self) -> bool {
        self.position.load(std::sync::atomic::Ordering::Relaxed)
    }

    fn set_voltage(&mut self, voltage_v: f32) {
        self.rig.set_voltage(voltage_v);
        self.front_end.switch(
            &self.electrical,
            self.now_us as f64 * 1e-6,
            self.rig.voltage_v(),
            self.rig.resistance_ohm(),
            &mut self.rng,
        );
        self.reading = None;
    }

    /// The simulated supply holds what it is told; the voltage across the
    /// wire is read through the board's [`ElectricalSensing`] (the probe's
    /// at rest, where it has one).
    fn measured_voltage_v(&mut self) -> Option<f32> {
        Some(self.electrical_reading().0 as f32)
    }

    /// `V / R(ξ, T)` of the model wire at the sample's time, read through
    /// the board's [`ElectricalSensing`].
    fn current_a(&mut self) -> Option<f32> {
        Some(self.electrical_reading().1 as f32)
    }

    fn now_us(&mut self) -> u64 {
        (self.origin.elapsed().as_secs_f64() * self.time_scale * 1e6) as u64
    }

    fn wall_us(&mut self) -> u64 {
        self.origin.elapsed().as_micros() as u64
    }

    fn advance_to(&mut self, time_us: u64) {
        self.rig.advance_to(time_us);
        self.now_us = self.now_us.max(time_us);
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
    device_on(board, config, time_scale)
}

/// A device on the wire of a [`RigPreset`](sma_model::RigPreset) (its
/// configuration, hysteresis and physics), with sensor noise `noise`.
pub fn preset_device(
    preset: sma_model::RigPreset,
    time_scale: f64,
    noise: SensorNoise,
    seed: u64,
) -> Result<VirtualDevice, sma_model::ParamError> {
    preset_variant_device(preset, &[], time_scale, noise, seed)
}

/// [`preset_device`] with configuration keys of the preset set to values
/// (`("physics.r_phase_resistance_rise", 0.03)`: a variant of its wire;
/// its hysteron density stays the preset's). The configuration is checked
/// after them, the error naming the key.
pub fn preset_variant_device(
    preset: sma_model::RigPreset,
    set: &[(&'static str, f64)],
    time_scale: f64,
    noise: SensorNoise,
    seed: u64,
) -> Result<VirtualDevice, sma_model::ParamError> {
    let mut config = preset.config();
    for &(key, value) in set {
        *config.field_mut(key).ok_or(sma_model::ParamError::new(
            key,
            value,
            "is not a configuration key",
        ))? = value;
    }
    config.validate()?;
    let hysteresis = preset.hysteresis(config.wire.ambient_c)?;
    let board = VirtualBoard::with_hysteresis(&config, hysteresis, time_scale, noise, seed)?;
    device_on(board, &config, time_scale)
}

fn device_on(
    board: VirtualBoard,
    config: &ModelConfig,
    time_scale: f64,
) -> Result<VirtualDevice, sma_model::ParamError> {
    let flash = RamFlash::erased(vec![0; 2 * layout::SLOT_SIZE as usize]);
    let mut device = Device::with_tables(
        board,
        PolicyStore::open(flash, layout::SLOT_SIZE).expect("the reference layout fits its flash"),
        "sma-virtual",
        version(),
        capability::SIMULATED,
        time_scale as f32,
    );
    let calibration = VirtualBoard::calibration(config);
    device.set_calibration(calibration).map_err(|_| {
        sma_model::ParamError::new(
            "sensors.thermocouple_c_per_count",
            f64::from(calibration.thermocouple_c_per_count),
            "the calibration must be finite, with positive gains",
        )
    })?;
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
/// samples, the watchdog) are run as they fall due. Replies and samples go
/// through an [`Outbox`]: the loop never waits for the host to read, so a
/// host that stops reading costs it stream samples, never its watchdog or
/// its temperature check.
///
/// Any [`Device`] is served so (the virtual one, or one on a test's own
/// board, with or without tables).
pub async fn serve<P, B: Board, T: Tables>(
    port: &mut P,
    device: &mut Device<B, T>,
    stop: impl Fn() -> bool,
) -> std::io::Result<()>
where
    P: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    serve_counting(port, device, stop, &mut 0).await
}

/// [`serve`], counting in `frames` the frames the host sent (each
/// delimiter that ends one: what `sma virtual-daq` reports when it stops,
/// so that a test can tell a device was driven).
pub async fn serve_counting<P, B: Board, T: Tables>(
    port: &mut P,
    device: &mut Device<B, T>,
    stop: impl Fn() -> bool,
    frames: &mut u64,
) -> std::io::Result<()>
where
    P: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    let mut in_frame = false;
    let mut input = [0u8; 1024];
    let mut out: Outbox = Outbox::new();
    let scale = f64::from(device.time_scale()).max(1e-9);
    let mut dropped_reported = 0;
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
                if b == 0 && in_frame {
                    *frames += 1;
                }
                in_frame = b != 0;
                device.feed(b, &mut |frame| {
                    out.push(&frame);
                });
            }
        }
        let watchdog_was = device.flags() & crate::protocol::status::WATCHDOG;
        device.poll(&mut |frame| {
            out.push(&frame);
        });
        if device.flags() & crate::protocol::status::WATCHDOG != watchdog_was {
            eprintln!(
                "watchdog: no frame from the host for {} ms; 0 V applied",
                device.host_silence_us() / 1000
            );
        }
        // Hand the link what it takes now; never wait for it.
        while !out.is_empty() {
            match tokio::time::timeout(Duration::from_millis(1), port.write(out.pending())).await {
                Ok(Ok(0)) | Err(_) => break,
                Ok(Ok(n)) => out.consume(n),
                // Nobody to hear it: the host went away.
                Ok(Err(e)) if no_host(&e) => out.consume(out.len()),
                Ok(Err(e)) => return Err(e),
            }
        }
        if out.dropped_samples() >= dropped_reported + 1000 {
            dropped_reported = out.dropped_samples();
            eprintln!("stream: the host is not reading; {dropped_reported} samples dropped so far");
        }
    }
    Ok(())
}

/// A pty master whose terminal no process has open reads and writes EIO.
fn no_host(e: &std::io::Error) -> bool {
    e.raw_os_error() == Some(5)
}

/// A new pseudo-terminal for a device to serve: its master side, and the
/// path of its other side, which a host opens. Our copy of that side is
/// closed, so that a host can open it exclusively; the terminal lives as
/// long as the master does. Call it within a tokio runtime.
pub fn pty() -> std::io::Result<(tokio_serial::SerialStream, String)> {
    use tokio_serial::SerialPort;
    let (master, slave) = tokio_serial::SerialStream::pair().map_err(std::io::Error::other)?;
    let path = slave.name().unwrap_or_default();
    drop(slave);
    Ok((master, path))
}

/// A virtual device running on its own thread, on a new pseudo-terminal.
pub struct Running {
    /// The terminal a host opens.
    pub path: String,
    /// The switch of its position transducer (on at the start).
    pub position: std::sync::Arc<std::sync::atomic::AtomicBool>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<std::io::Result<()>>>,
}

impl Running {
    /// Starts a device with the wire of `config`.
    pub fn start(config: &ModelConfig, time_scale: f64) -> std::io::Result<Self> {
        let mut device = virtual_device(config, time_scale, SensorNoise::default(), 1)
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        let position = device.board.position_switch();
        let (tx, rx) = std::sync::mpsc::channel();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()?;
            rt.block_on(async move {
                let (mut master, path) = pty()?;
                let _ = tx.send(path);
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
            position,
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

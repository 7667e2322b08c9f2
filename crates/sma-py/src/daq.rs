//! `sma.Daq`: a DAQ device (a rig, the firmware, or `sma virtual-daq`)
//! from Python, over the driver of `sma-daq`.
//!
//! Each `Daq` holds one current-thread tokio runtime and the driver's
//! connection behind a mutex. Every call releases the GIL (`py.detach`)
//! before it takes the mutex, so another Python thread runs meanwhile and
//! two threads sharing a `Daq` take turns without a deadlock. While a
//! call waits, a watcher on the same runtime re-attaches every
//! 50 ms to run Python's signal handlers: a `KeyboardInterrupt`
//! sets the driver's stop and abort flags ([`Daq::set_stop`]), which cut a
//! hold, run or wait short with `Stop` (0 V); the stream is stopped too, and
//! the `KeyboardInterrupt` is raised.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use sma_daq::driver::{Daq, DaqError};
use sma_daq::protocol::{Limits, Request, Sample};

use crate::config::config_arg;
use crate::daq_link::{Fail, Link, SendErr, Watch, exit_after, stop_stream};
use crate::daq_stream::PyStream;
use crate::daq_types::{PySample, info_dict, limits_dict, policy_image, summary_dict, table_dict};
use crate::errors::{config_error, daq_error, device_error};
use sma_session::Param;
use sma_session::daq_plant::reach_by_holds;
use sma_session::device::FlashError;
use sma_session::standalone::wide;
use sma_session::standalone::{Run, RunError, RunOptions};

/// A DAQ device on a serial port: a rig, the firmware, or `sma virtual-daq`.
///
/// ``Daq(port, baud=115200, timeout_s=1.0, config=None)`` opens the port,
/// shakes hands (protocol version 2 only) and sets the device's sensor
/// calibration from ``config`` (a dict of ``sma config`` keys or a TOML
/// path; its ``[sensors]`` section and wire length), as every ``sma``
/// session does. It changes nothing else: limits stay as they are
/// (``set_limits`` changes them) and a latched fault is never cleared
/// unless you call ``clear_fault()``. ``live=True`` (127.0.0.1:8765) or
/// ``live="HOST:PORT"`` serves every sample it returns to Foxglove on
/// ``/sma/samples``, as ``sma run --live`` (``live_wait=N``: first wait for
/// N clients; ``live_rate``); ``close()`` stops the server and its report
/// is then ``live_report``. Not an address: ``ValueError``; port in use: ``OSError``.
///
/// Use it as a context manager: leaving the block, ``close()``, or the
/// object being garbage collected stops any stream and sets 0 V.
///
/// Every call releases the GIL while it waits, and Ctrl-C cuts a hold or a
/// run short at 0 V and raises ``KeyboardInterrupt``. Errors: the device
/// (no reply within ``timeout_s``, after retries; a refusal; a latched fault;
/// the device gone) ``sma.DeviceError``; a bad argument ``sma.ConfigError``
/// naming it; a missing policy file ``FileNotFoundError``.
///
/// The device's watchdog sets 0 V and latches a fault when it hears
/// nothing for ``watchdog_ms`` of real time (1 s by default, at most the
/// board's ceiling) while a voltage is applied or a stream is open: a hold
/// leaves its voltage on, so hold again, read a sample or ``hold(0, 0)``
/// within that time.
#[pyclass(name = "Daq", module = "sma", frozen)]
pub struct PyDaq {
    port: String,
    /// The configured wire length, mm (for `Sample.length_mm`).
    pub(crate) length_mm: f64,
    /// The device's capability flags (for `Sample.measured_voltage_v`).
    pub(crate) capabilities: u32,
    /// The configured strain range, fractions (for `run`'s goal).
    strain_range: (f64, f64),
    /// The host's model of the wire (for `reach`'s first guess).
    model: sma_model::ModelConfig,
    link: Mutex<Option<Link>>,
    stop: Arc<AtomicBool>,
    abort: Arc<AtomicBool>,
    /// `live=`: the samples served to Foxglove.
    pub(crate) live: crate::live::DaqLive,
}

impl PyDaq {
    fn lock(&self) -> MutexGuard<'_, Option<Link>> {
        self.link.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Runs `f` on the open link without the GIL, watching for Ctrl-C
    /// (see the module docs).
    pub(crate) fn call<T: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut Link, &Watch<'_>) -> Result<T, Fail> + Send,
    ) -> PyResult<T> {
        self.call_raw(py, f)?.map_err(|f| self.fail(f))
    }

    /// [`call`](Self::call) with its failure as it is: the outer error is
    /// a signal handler's (`KeyboardInterrupt`).
    pub(crate) fn call_raw<T: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut Link, &Watch<'_>) -> Result<T, Fail> + Send,
    ) -> PyResult<Result<T, Fail>> {
        let (result, caught) = py.detach(|| {
            let mut guard = self.lock();
            let Some(link) = guard.as_mut() else {
                return (Err(Fail::Closed), None);
            };
            let watch = Watch::new(&self.stop, &self.abort);
            let result = f(link, &watch);
            let caught = watch.caught();
            self.stop.store(false, Ordering::Relaxed);
            self.abort.store(false, Ordering::Relaxed);
            if caught.is_some() {
                // Whatever the call got to: 0 V, no stream, nothing running.
                link.halt();
            }
            link.last_tx = Instant::now();
            (result, caught)
        });
        match caught {
            Some(SendErr(e)) => Err(e),
            None => Ok(result),
        }
    }

    pub(crate) fn fail(&self, f: Fail) -> PyErr {
        match f {
            Fail::Daq(e) => daq_error(e),
            Fail::Closed => device_error(format!(
                "{}: this sma.Daq is closed; open a new one",
                self.port
            )),
            Fail::Config(m) => config_error(m),
            Fail::Device(m) => device_error(m),
        }
    }

    /// Sets 0 V and drops the connection; `Ok` if it was closed already.
    fn shut(&self, py: Python<'_>) -> PyResult<()> {
        py.detach(|| self.live.finish());
        let taken = py.detach(|| self.lock().take());
        let Some(mut link) = taken else {
            return Ok(());
        };
        let result = py.detach(move || {
            let Link {
                runtime,
                daq,
                stream,
                ..
            } = &mut link;
            let streamed = match stream.take() {
                Some(_) => runtime.block_on(stop_stream(daq)),
                None => Ok(()),
            };
            let zero = runtime.block_on(daq.request(&Request::Stop)).map(|_| ());
            streamed.and(zero)
        });
        result.map_err(|e| {
            device_error(format!(
                "{}: could not set 0 V on close ({e}); the device's watchdog sets 0 V once it \
                 hears nothing for its watchdog_ms",
                self.port
            ))
        })
    }

    fn sample(&self, s: &Sample) -> PySample {
        self.live.publish(s, self.length_mm, self.capabilities);
        PySample::new(s, self.length_mm, self.capabilities, None)
    }
}

fn check_finite(name: &str, v: f64, unit: &str) -> Result<(), Fail> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Fail::Config(format!(
            "{name} = {v}: must be a finite number of {unit}"
        )))
    }
}

/// The longest hold the protocol takes, device seconds.
const MAX_HOLD_S: f64 = 1e6;

#[pymethods]
impl PyDaq {
    #[new]
    #[pyo3(signature = (port, baud = 115_200, timeout_s = 1.0, config = None, live = None, live_wait = None, live_rate = sma_log::live::DEFAULT_RATE))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        port: String,
        baud: u32,
        timeout_s: f64,
        config: Option<&Bound<'_, PyAny>>,
        live: Option<&Bound<'_, PyAny>>,
        live_wait: Option<usize>,
        live_rate: u32,
    ) -> PyResult<Self> {
        if !(timeout_s.is_finite() && timeout_s > 0.0 && timeout_s <= 3600.0) {
            return Err(config_error(format!(
                "timeout_s = {timeout_s}: must be above 0 and at most 3600 s"
            )));
        }
        if baud == 0 {
            return Err(config_error("baud = 0: must be at least 1"));
        }
        let cfg = config_arg(config)?;
        // Before the device is touched: a busy port refuses at once.
        let live =
            crate::live::DaqLive::start(py, crate::live::options(live, live_rate)?, live_wait)?;
        let calibration = sma_daq::driver::calibration(&cfg);
        let (stop, abort) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicBool::new(false)),
        );
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| device_error(format!("{port}: cannot start the I/O runtime: {e}")))?;
        let timeout = Duration::from_secs_f64(timeout_s);
        let watch = (&stop, &abort);
        let (connected, caught) = py.detach(|| {
            let watch = Watch::new(watch.0, watch.1);
            // Nothing is applied yet: a Ctrl-C may simply drop the handshake.
            let connected = runtime.block_on(async {
                tokio::select! {
                    r = async {
                        let mut daq = Daq::connect(&port, baud, timeout).await?;
                        daq.request(&Request::SetCalibration(calibration)).await?;
                        Ok::<_, DaqError>(daq)
                    } => Some(r),
                    () = watch.watch() => None,
                }
            });
            (connected, watch.caught())
        });
        if let Some(SendErr(e)) = caught {
            return Err(e);
        }
        let mut daq = connected
            .expect("the watcher ends only on a signal")
            .map_err(daq_error)?;
        daq.set_stop(stop.clone(), abort.clone());
        Ok(Self {
            length_mm: cfg.wire.length_m * 1e3,
            capabilities: daq.info().capabilities,
            strain_range: (cfg.preisach.strain_min, cfg.preisach.strain_max),
            model: cfg,
            port,
            link: Mutex::new(Some(Link {
                runtime,
                daq,
                stream: None,
                generations: 0,
                last_tx: Instant::now(),
            })),
            stop,
            abort,
            live,
        })
    }

    /// `live=`: the live server's one-line report (clients, messages sent,
    /// dropped and thinned) once `close()` stopped it; `None` before, or
    /// without `live=`.
    #[getter]
    fn live_report(&self) -> Option<String> {
        self.live.report()
    }

    /// The serial port.
    #[getter]
    fn port(&self) -> &str {
        &self.port
    }

    /// Whether `close()` was called.
    #[getter]
    fn closed(&self, py: Python<'_>) -> bool {
        py.detach(|| self.lock().is_none())
    }

    /// What the device says about itself (a fresh `Hello`): `protocol_version`,
    /// `board`, `firmware_version`, `capabilities`, `simulated`, `limits` and
    /// `ceilings` (`max_voltage_v`, `max_temperature_c`, `watchdog_ms`),
    /// `max_stream_wall_hz`, `time_scale` (device seconds per real second)
    /// and `port`.
    fn hello<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let info = self.call(py, |l, w| {
            Ok(w.run(&l.runtime, l.daq.call(&sma_daq::protocol::endpoint::Hello))?)
        })?;
        info_dict(py, &self.port, &info)
    }

    /// The current sample.
    fn read_sample(&self, py: Python<'_>) -> PyResult<PySample> {
        let s = self.call(py, |l, w| Ok(w.run(&l.runtime, l.daq.read_sample())?))?;
        Ok(self.sample(&s))
    }

    /// Holds `voltage_v` for `duration_s` of device time and returns the
    /// sample at its end. The voltage stays applied after the hold (until
    /// the next command, or the watchdog). A voltage above the device's
    /// limit in force, a negative one, or a duration outside 0 … 10⁶ s is a
    /// `sma.ConfigError` and nothing is sent.
    fn hold(&self, py: Python<'_>, voltage_v: f64, duration_s: f64) -> PyResult<PySample> {
        let s = self.call(py, |l, w| {
            check_finite("voltage_v", voltage_v, "volts")?;
            check_finite("duration_s", duration_s, "seconds")?;
            let limit = l.daq.info().limits.max_voltage_v;
            if voltage_v < 0.0 || voltage_v as f32 > limit {
                return Err(Fail::Config(format!(
                    "voltage_v = {voltage_v}: outside 0 … {limit} V, the device's max_voltage_v \
                     in force on {} (set_limits() may change it up to the board's ceiling of {} V)",
                    self.port,
                    l.daq.info().ceilings.max_voltage_v
                )));
            }
            if !(0.0..MAX_HOLD_S).contains(&duration_s) {
                return Err(Fail::Config(format!(
                    "duration_s = {duration_s}: must be at least 0 and below {MAX_HOLD_S} s"
                )));
            }
            Ok(w.run(&l.runtime, l.daq.hold(voltage_v, duration_s))?)
        })?;
        Ok(self.sample(&s))
    }

    /// Brings the wire to `strain` (a fraction) on `branch` (`"heating"`:
    /// from cold, `"cooling"`: from hot) by holds of `hold_s` alone, each
    /// measured, as every device session reaches an initial state (the
    /// configuration's model gives the first guess); returns the last
    /// sample. The wire is left at the last hold's voltage: hold again or
    /// `hold(0, 0)` within the watchdog.
    #[pyo3(signature = (strain, branch = "heating", hold_s = 15.0))]
    fn reach(&self, py: Python<'_>, strain: f64, branch: &str, hold_s: f64) -> PyResult<PySample> {
        let branch = crate::errors::branch(branch)?;
        let (lo, hi) = self.strain_range;
        if !(strain.is_finite() && (lo..=hi).contains(&strain)) {
            return Err(config_error(format!(
                "strain = {strain}: must be in the wire's strain range {lo} … {hi}"
            )));
        }
        if !(hold_s.is_finite() && hold_s > 0.0 && hold_s < MAX_HOLD_S) {
            return Err(config_error(format!(
                "hold_s = {hold_s}: must be above 0 and below {MAX_HOLD_S} s"
            )));
        }
        let model = self.model;
        let s = self.call(py, |l, w| {
            let max_v =
                f64::from(l.daq.info().limits.max_voltage_v).min(model.supply.max_voltage_v);
            let mut last = None;
            reach_by_holds(&model, max_v, hold_s, branch, strain, &mut |v, d| {
                let s = w.run(&l.runtime, l.daq.hold(v, d))?;
                last = Some(s);
                Ok::<f64, DaqError>(wide(s.strain))
            })?;
            Ok(last.expect("reaching holds at least once"))
        })?;
        Ok(self.sample(&s))
    }

    /// Streams samples at `rate_hz` per device second and returns an
    /// iterator over them (`sma.SampleStream`). The stream stops when the
    /// iterator is closed (`close()`, a `with` block, garbage collection),
    /// when another `stream()` or a `run(..., rate_hz=...)` replaces it, or
    /// when the `Daq` closes; the iterator then ends. Holds may run while
    /// it streams; their samples wait in order. `rate_hz` must be in
    /// 0.01 … 1000 and `rate_hz × time_scale` at most the link's
    /// `max_stream_wall_hz`.
    fn stream(slf: &Bound<'_, Self>, rate_hz: f64) -> PyResult<PyStream> {
        let this = slf.get();
        let generation = this.call(slf.py(), |l, w| {
            check_finite("rate_hz", rate_hz, "samples per second")?;
            let info = *l.daq.info();
            let wall_hz = rate_hz * f64::from(info.time_scale);
            if !(0.01..=1000.0).contains(&rate_hz) || wall_hz > f64::from(info.max_stream_wall_hz) {
                return Err(Fail::Config(format!(
                    "rate_hz = {rate_hz}: must be in 0.01 … 1000 samples per device second, and \
                     at most {} / time_scale {} = {} on {}",
                    info.max_stream_wall_hz,
                    info.time_scale,
                    info.max_stream_wall_hz / info.time_scale,
                    this.port
                )));
            }
            w.run(&l.runtime, l.daq.start_stream(rate_hz))?;
            Ok(l.new_stream())
        })?;
        Ok(PyStream::new(slf.clone().unbind(), generation, rate_hz))
    }

    /// Writes a policy table into the device's flash and makes it active
    /// once the device has checked it; returns the new active table
    /// (`slot`, `generation`, `length`, `crc32`, node counts, `tolerance_pct`,
    /// `hold_s`). `policy` is a `sma.Policy` or the path of a policy file
    /// (`policy.json`) or a binary table. The device sets 0 V first; a
    /// transfer cut short keeps the old table.
    fn flash<'py>(
        &self,
        py: Python<'py>,
        policy: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let image = policy_image(policy)?;
        let report = self.call(py, |l, w| {
            match w.run(
                &l.runtime,
                sma_session::device::flash(&mut l.daq, &image, &image, &mut |_| true),
            ) {
                Ok(report) => Ok(report),
                Err(FlashError::Transfer { source, .. }) => Err(Fail::Daq(source)),
                Err(e) => Err(Fail::Device(e.to_string())),
            }
        })?;
        summary_dict(py, &report.table)
    }

    /// The device's active policy table (as `flash` returns it), or `None`.
    fn table<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let table = self.call(py, |l, w| Ok(w.run(&l.runtime, l.daq.table_info())?))?;
        table.map(|t| table_dict(py, &t)).transpose()
    }

    /// Lets the device reach `goal_pct` (% strain; one goal, or a list run
    /// one after the other, each from where the last left the wire) by
    /// itself, from its flashed table, within `tolerance_pct` (default: the
    /// table's) in at most `max_actions` actions each; then stops it at
    /// 0 V. Samples stream back meanwhile at `rate_hz` (default: 50 per
    /// device second, or less where the link carries less; they replace any
    /// open stream) and give each goal's settling time and peak
    /// temperature. Returns the report `sma run --json` writes, from the
    /// same code (`goals`: each goal's `reached`, `settle_s`,
    /// `peak_temperature_c`, `actions`, `final_pct`, `error_pct`,
    /// `started_s`, `ended_s`, `device_time_s`, …; the summary
    /// `mean_settle_s`, `p95_settle_s`, `max_settle_s`, `reached`; the last
    /// goal's fields at the top level), plus `sample` (the last) and
    /// `samples` (those streamed).
    ///
    /// `sensor`: `"position"`, or `"resistance"` / `"resistance+temperature"`
    /// to close the device's loop on the wire's own resistance with the map
    /// its flashed table carries (`sma run --sensor`): each goal's
    /// `final_pct` is then the estimate, and `measured_final_pct` what the
    /// position sensor read after it, where there is one.
    #[pyo3(signature = (goal_pct, tolerance_pct = None, max_actions = 50, rate_hz = None, sensor = "position"))]
    fn run<'py>(
        &self,
        py: Python<'py>,
        goal_pct: &Bound<'py, PyAny>,
        tolerance_pct: Option<f64>,
        max_actions: u32,
        rate_hz: Option<f64>,
        sensor: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let sensor = sma_model::Sensor::from_name(sensor).ok_or_else(|| {
            config_error(format!(
                "sensor must be 'position', 'resistance' or 'resistance+temperature', not '{sensor}'"
            ))
        })?;
        let goals_pct: Vec<f64> = match goal_pct.extract::<f64>() {
            Ok(g) => vec![g],
            Err(_) => goal_pct.extract().map_err(|_| {
                config_error("goal_pct must be a number or a list of numbers (% strain)")
            })?,
        };
        let options = RunOptions {
            goals_pct,
            tolerance_pct,
            max_actions,
            rate_hz,
            sensor,
        };
        let run = Run::new(&options, self.strain_range)
            .map_err(|e| config_error(e.message(Param::keyword)))?;
        let (report, samples) = self.call(py, |l, w| {
            let Link {
                runtime,
                daq,
                stream,
                ..
            } = l;
            // The run's stream replaces any open one.
            *stream = None;
            let mut samples = Vec::new();
            let (outcome, _warnings) = w.run(
                runtime,
                run.run(daq, &mut |s| {
                    samples.push(*s);
                    true
                }),
            );
            match outcome {
                Ok(report) => Ok((report, samples)),
                Err(RunError::Daq { source, .. } | RunError::Start(source)) => {
                    Err(Fail::Daq(source))
                }
                Err(e) => Err(Fail::Device(e.to_string())),
            }
        })?;
        let text =
            serde_json::to_string(&report.to_json()).map_err(|e| device_error(e.to_string()))?;
        let out = py.import("json")?.call_method1("loads", (text,))?;
        let d = out.cast::<PyDict>()?;
        if let Some(last) = report.goals.last() {
            d.set_item("sample", self.sample(&last.end_sample))?;
        }
        let samples: Vec<PySample> = samples.iter().map(|s| self.sample(s)).collect();
        d.set_item("samples", samples)?;
        Ok(out)
    }

    /// Clears a latched fault (watchdog trip, over-temperature cutoff) and
    /// returns the names of those that were latched. Check the rig first.
    fn clear_fault(&self, py: Python<'_>) -> PyResult<Vec<&'static str>> {
        let report = self.call(py, |l, w| {
            Ok(w.run(&l.runtime, sma_session::device::clear_fault(&mut l.daq))?)
        })?;
        Ok(report.cleared)
    }

    /// Changes the device's limits (those not given stay) and returns the
    /// limits in force, read back from the device. A value above the
    /// board's hard ceiling (`hello()["ceilings"]`) is refused with a
    /// `sma.ConfigError` naming it; the limits then stay as they were.
    #[pyo3(signature = (max_voltage_v = None, max_temperature_c = None, watchdog_ms = None))]
    fn set_limits<'py>(
        &self,
        py: Python<'py>,
        max_voltage_v: Option<f64>,
        max_temperature_c: Option<f64>,
        watchdog_ms: Option<u32>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let limits = self.call(py, |l, w| {
            let now = l.daq.info().limits;
            if let Some(v) = max_voltage_v {
                check_finite("max_voltage_v", v, "volts")?;
                if v < 0.0 {
                    return Err(Fail::Config(format!(
                        "max_voltage_v = {v}: must be at least 0 V"
                    )));
                }
            }
            if let Some(t) = max_temperature_c {
                check_finite("max_temperature_c", t, "°C")?;
            }
            if watchdog_ms == Some(0) {
                return Err(Fail::Config(
                    "watchdog_ms = 0: must be at least 1 ms".into(),
                ));
            }
            let wanted = Limits {
                max_voltage_v: max_voltage_v.map_or(now.max_voltage_v, |v| v as f32),
                max_temperature_c: max_temperature_c.map_or(now.max_temperature_c, |t| t as f32),
                watchdog_ms: watchdog_ms.unwrap_or(now.watchdog_ms),
            };
            Ok(w.run(&l.runtime, l.daq.apply_limits(wanted))?)
        })?;
        limits_dict(py, &limits)
    }

    /// Stops any stream, sets 0 V and closes the port. Safe to call again.
    /// A device that does not answer is a `sma.DeviceError` (the port is
    /// closed all the same; the device's watchdog then sets 0 V).
    fn close(&self, py: Python<'_>) -> PyResult<()> {
        self.shut(py)
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    /// Closes; when the block raised, a failure to close does not hide
    /// that exception.
    #[pyo3(signature = (*exc))]
    fn __exit__(&self, py: Python<'_>, exc: &Bound<'_, PyTuple>) -> PyResult<bool> {
        exit_after(exc, self.shut(py))
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let state = if self.closed(py) { "closed" } else { "open" };
        format!("Daq(port='{}', {state})", self.port)
    }
}

impl Drop for PyDaq {
    fn drop(&mut self) {
        // Garbage collected without close(): leave the wire at 0 V (errors
        // are ignored; the device's watchdog covers them). Nothing else
        // holds the mutex now, and the wait is kept short.
        if let Some(mut link) = self.lock().take() {
            link.daq.timeout = link.daq.timeout.min(Duration::from_millis(500));
            link.daq.attempts = 2;
            link.halt();
        }
    }
}

//! `live=`: a Python session served to Foxglove while it runs, by the
//! server of `sma --live` ([`sma_log::live`]): the same topics, schemas
//! and messages, the same counts and report.

use std::sync::atomic::{AtomicBool, Ordering};

use pyo3::exceptions::{PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use sma_log::{Action, Episode, Live, LiveOptions, Log};
use sma_rl::learn::{ActionRecord, EpisodeRecord, Observer};
use sma_rl::plant::Observation;

/// `live=`: `None`/`False` (no server), `True` (127.0.0.1:8765, the
/// Foxglove app's default) or `"HOST:PORT"` (port 0: any free port). A
/// text that is no address is a `ValueError` naming it.
pub(crate) fn options(live: Option<&Bound<'_, PyAny>>, rate: u32) -> PyResult<Option<LiveOptions>> {
    let Some(value) = live else {
        return Ok(None);
    };
    let text = if let Ok(on) = value.extract::<bool>() {
        if !on {
            return Ok(None);
        }
        sma_log::DEFAULT_ADDR.to_string()
    } else if let Ok(text) = value.extract::<String>() {
        text
    } else {
        return Err(PyTypeError::new_err(format!(
            "live must be None, True or a 'HOST:PORT' string, not {}",
            value.repr()?
        )));
    };
    let address = sma_log::parse_addr(&text)
        .map_err(|why| PyValueError::new_err(format!("live='{text}': {why}")))?;
    Ok(Some(LiveOptions { address, rate }))
}

/// A live server error as Python's: `OSError` (with the errno) naming
/// the `live=` address it could not listen on.
pub(crate) fn live_error(e: sma_log::Error) -> PyErr {
    match e {
        sma_log::Error::Listen { address, source } => {
            let message = format!("live='{address}': cannot listen there");
            match source.raw_os_error() {
                // Python prints the errno itself.
                Some(errno) => {
                    let text = source.to_string();
                    let reason = text.strip_suffix(&format!(" (os error {errno})"));
                    let reason = reason.unwrap_or(&text);
                    PyOSError::new_err((errno, format!("{message}: {reason}")))
                }
                None => PyOSError::new_err(format!("{message}: {source}")),
            }
        }
        sma_log::Error::Interrupted => {
            pyo3::exceptions::PyKeyboardInterrupt::new_err("interrupted waiting for live clients")
        }
        e => PyOSError::new_err(format!("live: {e}")),
    }
}

/// Starts the server of `options` as `name` and says where on standard
/// error, as `sma --live` does.
pub(crate) fn start(options: Option<LiveOptions>, name: &str) -> PyResult<Option<Log>> {
    let Some(options) = options else {
        return Ok(None);
    };
    let live = Live::start(options, name).map_err(live_error)?;
    eprintln!("{}", live.serving_line());
    let header = sma_log::Header {
        command: name,
        seed: None,
        config_toml: String::new(),
        max_temperature_c: f64::NAN,
    };
    // No file: the log is the live clients alone, so it cannot fail.
    Log::open(None, Some(live), &header).map_err(live_error)
}

/// Waits for `n` clients of `log`'s server (`live_wait=`), or the stop flag.
pub(crate) fn wait(
    log: Option<&Log>,
    n: Option<usize>,
    stop: &AtomicBool,
) -> Result<(), sma_log::Error> {
    match (log.and_then(Log::live), n) {
        (Some(live), Some(n)) => {
            eprintln!("live: waiting for {n} client(s) to subscribe (live_wait)");
            live.wait(n, stop)
        }
        _ => Ok(()),
    }
}

/// Ends the server: its one-line report (also on standard error), or
/// `None` without one.
pub(crate) fn finish(log: Option<Log>) -> Option<String> {
    let report = log?.finish().ok().flatten()?;
    Some(report.line())
}

/// A learning session's observer: the stop flag, and with a live server
/// what `sma learn --live` serves (goal and sample at each episode's start,
/// each action and its sample, each episode), with the same messages.
pub(crate) struct Watch<'a> {
    pub(crate) log: Option<Log>,
    pub(crate) stop: &'a AtomicBool,
    pub(crate) length_mm: f64,
    pub(crate) tolerance: f64,
    pub(crate) last_t: f64,
}

impl Watch<'_> {
    fn logged(&mut self, write: impl FnOnce(&mut Log) -> Result<(), sma_log::Error>) {
        if let Some(log) = &mut self.log {
            // No file: nothing to fail but what the server counts.
            let _ = write(log);
        }
    }

    fn sample(&mut self, obs: &Observation) {
        let length_mm = self.length_mm;
        self.last_t = obs.time_s;
        self.logged(|log| log.observation(obs, length_mm));
    }
}

impl Observer for Watch<'_> {
    fn episode_start(&mut self, _episode: u64, goal: f64, obs: &Observation) {
        let tolerance = self.tolerance;
        self.logged(|log| log.goal(obs.time_s, goal, tolerance));
        self.sample(obs);
    }

    fn action(&mut self, r: &ActionRecord) -> bool {
        let action = Action::of_record(r);
        self.logged(|log| log.message(r.observation.time_s, &action));
        self.sample(&r.observation);
        !self.stop.load(Ordering::Relaxed)
    }

    fn episode(&mut self, record: &EpisodeRecord) -> bool {
        let (t, episode) = (self.last_t, Episode::of_record(record, self.tolerance));
        self.logged(|log| log.message(t, &episode));
        !self.stop.load(Ordering::Relaxed)
    }
}

/// A `Daq`'s live server (`Daq(..., live=…)`): each sample it returns
/// (reads, holds, reaches, runs, streams) on `/sma/samples`, as `sma run
/// --live` logs a device's samples; its report once closed.
#[derive(Default)]
pub(crate) struct DaqLive {
    log: std::sync::Mutex<Option<Log>>,
    report: std::sync::Mutex<Option<String>>,
}

impl DaqLive {
    /// Starts the server of `options` (none: a `DaqLive` that does
    /// nothing) and with `wait` waits for that many clients, looking for
    /// Ctrl-C (`KeyboardInterrupt`) while it does.
    pub(crate) fn start(
        py: Python<'_>,
        options: Option<LiveOptions>,
        wait: Option<usize>,
    ) -> PyResult<Self> {
        let log = start(options, "sma.Daq")?;
        if let (Some(live), Some(n)) = (log.as_ref().and_then(Log::live), wait) {
            eprintln!("live: waiting for {n} client(s) to subscribe (live_wait)");
            while live.subscribed() < n {
                py.check_signals()?;
                py.detach(|| std::thread::sleep(std::time::Duration::from_millis(50)));
            }
        }
        Ok(Self {
            log: std::sync::Mutex::new(log),
            report: std::sync::Mutex::new(None),
        })
    }

    /// Offers a device sample to the clients (a wire `length_mm` long, a
    /// device with `capabilities`).
    pub(crate) fn publish(&self, s: &sma_daq::protocol::Sample, length_mm: f64, capabilities: u32) {
        use sma_session::standalone::{seconds, wide};
        let mut log = self.log.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(log) = log.as_mut() {
            let strain = wide(s.strain);
            // No file: nothing to fail but what the server counts.
            let _ = log.sample_measured(
                seconds(s.time_us),
                wide(s.commanded_v),
                wide(s.temperature_c),
                strain,
                length_mm * (1.0 - strain),
                sma_log::Electrical::of_sample(s, capabilities),
                None,
            );
        }
    }

    /// Stops the server (once) and keeps its report.
    pub(crate) fn finish(&self) {
        let log = self.log.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(line) = finish(log) {
            *self.report.lock().unwrap_or_else(|e| e.into_inner()) = Some(line);
        }
    }

    /// The report of a stopped server.
    pub(crate) fn report(&self) -> Option<String> {
        self.report
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }
}

//! `sma.SampleStream`: the iterator `Daq.stream(rate_hz)` returns.

use std::time::{Duration, Instant};

use pyo3::prelude::*;
use pyo3::types::PyTuple;
use sma_daq::driver::{Daq, DaqError};
use sma_daq::protocol::{Frame, Request, Sample, status};

use crate::daq::PyDaq;
use crate::daq_link::{Fail, Link, exit_after, stop_stream};
use crate::daq_types::{PySample, fault_names};

/// Samples streamed by a DAQ device, as `Daq.stream(rate_hz)` started them.
///
/// Iterate over it (``for s in d.stream(100): ...``); each item is a
/// ``sma.Sample`` whose ``index`` is the device's stream counter. It ends
/// (``StopIteration``) once the stream is stopped: by ``close()``, by a
/// ``with`` block around it, by its garbage collection, by another
/// ``stream()``, or by the ``Daq`` closing. A sample that does not come
/// within its period plus the ``Daq``'s timeout is a ``sma.DeviceError``.
/// Waiting for a sample keeps the watchdog fed; between two samples your
/// loop must not take longer than the device's ``watchdog_ms``.
#[pyclass(name = "SampleStream", module = "sma", frozen)]
pub struct PyStream {
    daq: Py<PyDaq>,
    generation: u64,
    rate_hz: f64,
}

impl PyStream {
    pub(crate) fn new(daq: Py<PyDaq>, generation: u64, rate_hz: f64) -> Self {
        Self {
            daq,
            generation,
            rate_hz,
        }
    }

    /// Stops the device's stream if it is still this one's; `Ok` if the
    /// stream or the `Daq` ended already.
    fn stop(&self, py: Python<'_>) -> PyResult<()> {
        let daq = self.daq.get();
        match daq.call_raw(py, |l, w| {
            if l.stream != Some(self.generation) {
                return Ok(());
            }
            l.stream = None;
            Ok(w.run(&l.runtime, stop_stream(&mut l.daq))?)
        })? {
            // A closed Daq stopped its stream.
            Ok(()) | Err(Fail::Closed) => Ok(()),
            Err(f) => Err(daq.fail(f)),
        }
    }
}

/// The next streamed sample, waiting up to `wait`, with heartbeats while
/// it waits; `None` if none came.
async fn next_streamed(
    daq: &mut Daq,
    last_tx: &mut Instant,
    beat: Duration,
    wait: Duration,
) -> Result<Option<Frame<Sample>>, DaqError> {
    let timeout = daq.timeout;
    let deadline = Instant::now() + wait;
    loop {
        // Short slices, so that a heartbeat is never late.
        daq.timeout = Duration::from_millis(20).min(timeout);
        let got = daq.next_sample().await;
        daq.timeout = timeout;
        if let Some(s) = got? {
            return Ok(Some(s));
        }
        if Instant::now() >= deadline {
            return Ok(None);
        }
        if last_tx.elapsed() >= beat {
            daq.request(&Request::Heartbeat).await?;
            *last_tx = Instant::now();
        }
    }
}

#[pymethods]
impl PyStream {
    /// Samples per device second.
    #[getter]
    fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    fn __iter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    fn __next__(&self, py: Python<'_>) -> PyResult<Option<PySample>> {
        let daq = self.daq.get();
        let got = daq.call_raw(py, |l: &mut Link, w| {
            if l.stream != Some(self.generation) {
                return Ok(None);
            }
            let info = *l.daq.info();
            let period = 1.0 / (self.rate_hz * f64::from(info.time_scale).max(1e-6));
            let wait = Duration::from_secs_f64(period.min(3600.0)) + l.daq.timeout;
            let beat = l.beat();
            let Link {
                runtime,
                daq: d,
                last_tx,
                stream,
                ..
            } = l;
            if let Some(s) = w.run(runtime, next_streamed(d, last_tx, beat, wait))? {
                return Ok(Some(s));
            }
            // Nothing came: say why if the device knows.
            let s = w.run(runtime, d.read_sample())?;
            if s.status & status::STREAMING == 0 {
                *stream = None;
                let faults = fault_names(s.status);
                return Err(Fail::Device(format!(
                    "{}: the device stopped streaming{}",
                    d.port_name(),
                    if faults.is_empty() {
                        String::new()
                    } else {
                        format!(" (latched fault: {})", faults.join(", "))
                    }
                )));
            }
            Err(Fail::Device(format!(
                "{}: no stream sample within {} ms",
                d.port_name(),
                wait.as_millis()
            )))
        });
        match got? {
            Ok(s) => Ok(s.map(|f| {
                daq.live.publish(&f.body, daq.length_mm, daq.capabilities);
                PySample::new(&f.body, daq.length_mm, daq.capabilities, Some(f.seq))
            })),
            // A closed Daq ends its streams.
            Err(Fail::Closed) => Ok(None),
            Err(f) => Err(daq.fail(f)),
        }
    }

    /// Stops the stream (the iterator then ends). Safe to call again.
    fn close(&self, py: Python<'_>) -> PyResult<()> {
        self.stop(py)
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    /// Stops; when the block raised, a failure to stop does not hide that
    /// exception.
    #[pyo3(signature = (*exc))]
    fn __exit__(&self, py: Python<'_>, exc: &Bound<'_, PyTuple>) -> PyResult<bool> {
        exit_after(exc, self.stop(py))
    }

    fn __repr__(&self) -> String {
        format!("SampleStream(rate_hz={})", self.rate_hz)
    }
}

impl Drop for PyStream {
    fn drop(&mut self) {
        // Garbage collected: stop the device's stream now, or its watchdog
        // trips once the host goes quiet.
        Python::attach(|py| {
            let _ = self.stop(py);
        });
    }
}

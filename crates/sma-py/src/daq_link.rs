//! The plumbing under `sma.Daq`: the open connection ([`Link`]), the
//! Ctrl-C watcher that runs beside every wait ([`Watch`]), and the
//! failures a call gathers without the GIL ([`Fail`]).

use std::cell::RefCell;
use std::future::Future;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use pyo3::prelude::*;
use pyo3::types::PyTuple;
use sma_daq::driver::{Daq, DaqError};
use sma_daq::protocol::Request;

/// How often a waiting call looks for Ctrl-C.
pub(crate) const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// Why a call on the device failed, before it becomes an exception (made
/// once the GIL is back).
pub(crate) enum Fail {
    /// The driver's error.
    Daq(DaqError),
    /// The `Daq` was closed.
    Closed,
    /// A bad argument (`sma.ConfigError`).
    Config(String),
    /// The device cannot do it (`sma.DeviceError`).
    Device(String),
}

impl From<DaqError> for Fail {
    fn from(e: DaqError) -> Self {
        Fail::Daq(e)
    }
}

/// Stops the device's stream and drops the samples it sent before (they
/// all came in ahead of the `Ack`), so that no later call sees them.
pub(crate) async fn stop_stream(daq: &mut Daq) -> Result<(), DaqError> {
    daq.stop_stream().await?;
    let timeout = daq.timeout;
    // With no time to wait, `next_sample` only hands over what is queued.
    daq.timeout = Duration::ZERO;
    while let Ok(Some(_)) = daq.next_sample().await {}
    daq.timeout = timeout;
    Ok(())
}

/// An open connection.
pub(crate) struct Link {
    pub(crate) runtime: tokio::runtime::Runtime,
    pub(crate) daq: Daq,
    /// The generation of the stream in progress (`None`: not streaming).
    pub(crate) stream: Option<u64>,
    pub(crate) generations: u64,
    /// When the host last sent a frame (for heartbeats between calls).
    pub(crate) last_tx: Instant,
}

impl Link {
    /// Ends everything on the device, ignoring errors: the stream, then a
    /// hold or run, at 0 V.
    pub(crate) fn halt(&mut self) {
        let Link {
            runtime,
            daq,
            stream,
            ..
        } = self;
        if stream.take().is_some() {
            let _ = runtime.block_on(stop_stream(daq));
        }
        let _ = runtime.block_on(daq.request(&Request::Stop));
    }

    /// A new stream generation (earlier iterators end).
    pub(crate) fn new_stream(&mut self) -> u64 {
        self.generations += 1;
        self.stream = Some(self.generations);
        self.generations
    }

    /// The watchdog's quarter: heartbeats are due this often.
    pub(crate) fn beat(&self) -> Duration {
        Duration::from_millis(u64::from(self.daq.info().limits.watchdog_ms / 4).max(10))
    }
}

/// Runs a future of the driver while watching for Ctrl-C.
pub(crate) struct Watch<'a> {
    stop: &'a AtomicBool,
    abort: &'a AtomicBool,
    caught: RefCell<Option<PyErr>>,
}

impl<'a> Watch<'a> {
    /// A watcher that sets `stop` and `abort` on a signal.
    pub(crate) fn new(stop: &'a AtomicBool, abort: &'a AtomicBool) -> Self {
        Self {
            stop,
            abort,
            caught: RefCell::new(None),
        }
    }

    /// The signal handler's exception, if one raised.
    pub(crate) fn caught(self) -> Option<SendErr> {
        self.caught.into_inner().map(SendErr)
    }

    /// Runs `fut` to its end on `runtime`. A signal handler that raises
    /// (Ctrl-C) sets the abort flag, which the driver sees within 50 ms:
    /// it sends `Stop` and gives up with [`DaqError::Aborted`].
    pub(crate) fn run<F: Future>(&self, runtime: &tokio::runtime::Runtime, fut: F) -> F::Output {
        runtime.block_on(async {
            tokio::select! {
                r = fut => r,
                () = self.watch() => unreachable!("the watcher never ends"),
            }
        })
    }

    /// Never ends; on a signal it records the exception and sets the flags.
    pub(crate) async fn watch(&self) {
        loop {
            tokio::time::sleep(SIGNAL_POLL).await;
            if let Err(e) = Python::attach(|py| py.check_signals()) {
                *self.caught.borrow_mut() = Some(e);
                self.stop.store(true, Ordering::Relaxed);
                self.abort.store(true, Ordering::Relaxed);
                break;
            }
        }
        std::future::pending::<()>().await;
    }
}

/// A `PyErr` carried out of `detach` (it is `Send`; the wrapper only names
/// the intent).
pub(crate) struct SendErr(pub(crate) PyErr);

/// What `__exit__` returns once the context manager's object is closed
/// (`closed`, the close's result): the block's exception (in `exc`,
/// `__exit__`'s arguments) is never suppressed, and a failure to close is
/// raised only where the block raised nothing, so that it does not hide
/// that exception.
pub(crate) fn exit_after(exc: &Bound<'_, PyTuple>, closed: PyResult<()>) -> PyResult<bool> {
    let raised = exc.get_item(0).is_ok_and(|t| !t.is_none());
    match closed {
        Err(e) if !raised => Err(e),
        _ => Ok(false),
    }
}

//! A device served on a new pseudo-terminal from its own thread, for the
//! tests that drive it over a real serial port.

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use tokio::io::AsyncReadExt;
use tokio_serial::{SerialPort, SerialStream};

/// Runs `serve` on the master side of a new pty in a thread of its own (a
/// current-thread runtime); returns the slave's path, the stop flag `serve`
/// is given, and the thread.
pub fn on_pty<F, Fut>(serve: F) -> (String, Arc<AtomicBool>, std::thread::JoinHandle<()>)
where
    F: FnOnce(SerialStream, Arc<AtomicBool>) -> Fut + Send + 'static,
    Fut: Future<Output = ()>,
{
    let (tx, rx) = std::sync::mpsc::channel();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let handle = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("runtime");
        rt.block_on(async move {
            let (master, slave) = SerialStream::pair().expect("pty");
            tx.send(slave.name().expect("pty name")).expect("send");
            drop(slave);
            serve(master, flag).await;
        });
    });
    (rx.recv().expect("path"), stop, handle)
}

/// Bytes from the host within `wait` (0 if none came); a read error (the
/// host not yet connected) waits 2 ms and counts as none.
#[allow(dead_code)] // not every test binary reads by hand
pub async fn read_some(master: &mut SerialStream, input: &mut [u8], wait: Duration) -> usize {
    match tokio::time::timeout(wait, master.read(input)).await {
        Ok(Ok(n)) => n,
        Ok(Err(_)) => {
            tokio::time::sleep(Duration::from_millis(2)).await;
            0
        }
        Err(_) => 0,
    }
}

//! The processes of a scenario: `sma` runs bounded in time, `sma virtual-daq`
//! and the serial firmware in QEMU, and the terminals between them.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use tokio_serial::SerialPortBuilderExt;

use crate::qemu;
pub(crate) use crate::qemu::firmware;

/// The longest any one `sma` process may take here before it counts as hung.
pub(crate) const PROCESS_LIMIT: Duration = Duration::from_secs(120);
/// The longest a relay lives.
pub(crate) const RELAY_LIMIT: Duration = Duration::from_secs(150);

/// Held while a child is spawned (between fork and exec it holds a copy of
/// every descriptor of this process) and while this process closes a
/// terminal: so no child ever keeps a port open, or its exclusive lock held,
/// after the test has closed it. The tests here run in parallel threads.
pub(crate) static FORK: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub(crate) fn fork_lock() -> std::sync::MutexGuard<'static, ()> {
    FORK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Spawns `cmd` under [`FORK`] (`spawn` returns once the child has exec'd,
/// which closed its copies of the close-on-exec descriptors).
pub(crate) fn spawn(cmd: &mut Command) -> std::io::Result<Child> {
    let _fork = fork_lock();
    cmd.spawn()
}

/// A terminal this process has open, closed under [`FORK`].
pub(crate) struct Port(pub(crate) Option<tokio_serial::SerialStream>);

impl Port {
    /// Opens `path` exclusively. A process that has just let it go (a
    /// relay torn down after its session) may still hold it on a loaded
    /// machine, so a busy terminal is tried again for up to 5 s.
    pub(crate) fn open(path: &str) -> Self {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        loop {
            match tokio_serial::new(path, 115_200).open_native_async() {
                Ok(port) => return Self(Some(port)),
                Err(e)
                    if e.to_string().contains("exclusive lock")
                        && std::time::Instant::now() < deadline =>
                {
                    std::thread::sleep(std::time::Duration::from_millis(50));
                }
                Err(e) => panic!("{path}: {e}"),
            }
        }
    }

    /// A new pseudo-terminal pair: the master end (close-on-exec, unlike
    /// the descriptors `SerialStream::pair` leaves, which every child
    /// spawned meanwhile would inherit and keep) and the path of the
    /// terminal a host opens.
    pub(crate) fn pty() -> (Self, String) {
        use tokio_serial::SerialPort;
        let _fork = fork_lock();
        let (master, slave) = serialport::TTYPort::pair().expect("pty pair");
        let path = slave.name().expect("pty name");
        let master_cloexec = master.try_clone_native().expect("dup of the pty master");
        // The host opens the terminal itself (and exclusively).
        drop((master, slave));
        let stream = tokio_serial::SerialStream::try_from(master_cloexec).expect("async pty");
        (Self(Some(stream)), path)
    }

    pub(crate) fn get(&mut self) -> &mut tokio_serial::SerialStream {
        self.0.as_mut().expect("open")
    }
}

impl Drop for Port {
    fn drop(&mut self) {
        let _fork = fork_lock();
        drop(self.0.take());
    }
}

/// A child process that is killed when the test lets go of it (or panics).
pub(crate) struct Killed(pub(crate) Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `cmd` to its end, killing it if it outlives [`PROCESS_LIMIT`].
pub(crate) fn run_bounded(mut cmd: Command) -> Output {
    let what = format!("{cmd:?}");
    let mut child = Killed(
        spawn(
            cmd.stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped()),
        )
        .expect("sma starts"),
    );
    let drain = |mut r: Box<dyn std::io::Read + Send>| {
        std::thread::spawn(move || {
            let mut v = Vec::new();
            let _ = r.read_to_end(&mut v);
            v
        })
    };
    let out = drain(Box::new(child.0.stdout.take().expect("stdout")));
    let err = drain(Box::new(child.0.stderr.take().expect("stderr")));
    let deadline = Instant::now() + PROCESS_LIMIT;
    let status: ExitStatus = loop {
        if let Some(s) = child.0.try_wait().expect("wait") {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "{what} still running after {PROCESS_LIMIT:?}: killed"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    Output {
        status,
        stdout: out.join().expect("stdout reader"),
        stderr: err.join().expect("stderr reader"),
    }
}

/// `sma ARGS` in `dir`, bounded in time.
pub(crate) fn sma(dir: &Path, args: &[&str]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_sma"));
    cmd.current_dir(dir).args(args);
    run_bounded(cmd)
}

pub(crate) fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

pub(crate) fn ok(o: &Output) -> String {
    let (out, err) = text(o);
    assert!(o.status.success(), "failed ({}): {err}{out}", o.status);
    out
}

/// `sma virtual-daq` at 1000 × real time, killed when dropped.
pub(crate) struct VirtualDaq {
    pub(crate) _child: Killed,
    pub(crate) port: String,
}

impl VirtualDaq {
    pub(crate) fn start() -> Self {
        let mut child = Killed(
            spawn(
                Command::new(env!("CARGO_BIN_EXE_sma"))
                    .args(["virtual-daq", "--time-scale", "1000"])
                    .stdin(Stdio::null())
                    .stdout(Stdio::piped())
                    .stderr(Stdio::null()),
            )
            .expect("virtual-daq starts"),
        );
        let stdout = child.0.stdout.take().expect("stdout");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut first = String::new();
            let _ = BufReader::new(stdout).read_line(&mut first);
            let _ = tx.send(first);
        });
        let first = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("virtual-daq prints its device");
        let port = first
            .trim()
            .strip_prefix("device: ")
            .unwrap_or_else(|| panic!("first line of virtual-daq: {first:?}"))
            .to_string();
        Self {
            _child: child,
            port,
        }
    }
}

/// The serial firmware in QEMU (`mps2-an386`), its UART on a Unix socket
/// that socat turns into a pty, as in `tests/firmware.rs`.
pub(crate) struct Board {
    pub(crate) _socat: Killed,
    pub(crate) _qemu: Killed,
    pub(crate) port: String,
}

impl Board {
    pub(crate) fn start(fw: &Path, dir: &Path) -> Self {
        let sock = dir.join("uart.sock");
        let port = dir.join("uart.pty");
        let qemu = Killed(
            spawn(&mut qemu::serial_firmware(qemu::MPS2, fw, &sock))
                .expect("qemu-system-arm starts"),
        );
        let deadline = Instant::now() + Duration::from_secs(10);
        qemu::wait_for_path(&sock, deadline, "QEMU");
        let socat = Killed(spawn(&mut qemu::socat(&port, &sock)).expect("socat starts"));
        qemu::wait_for_path(&port, deadline, "socat");
        Self {
            _socat: socat,
            _qemu: qemu,
            port: port.display().to_string(),
        }
    }
}

/// Which device a scenario runs against.
pub(crate) enum Kind {
    /// `sma virtual-daq`.
    Virtual,
    /// The serial firmware in QEMU, from this ELF directory.
    Firmware(PathBuf),
}

/// A running device of either kind, stopped when dropped.
pub(crate) enum Device {
    Virtual(VirtualDaq),
    Board(Board),
}

impl Device {
    pub(crate) fn port(&self) -> &str {
        match self {
            Device::Virtual(d) => &d.port,
            Device::Board(b) => &b.port,
        }
    }
}

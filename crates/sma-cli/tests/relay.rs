//! A hostile line between `sma flash` and `sma virtual-daq`: a relay in the
//! middle of two pseudo-terminals that flips bits, rewrites chunks (with a
//! recomputed frame CRC, or with the image's own CRC fixed up too), drops
//! chunks, cuts the line and loses the commit reply.
//!
//! Every scenario first flashes a good table A directly, then sends table B
//! through the relay, then asks the device directly (a `TableVerify` of its
//! own, not the host's word) which table is active: A, or B when the
//! transfer legitimately completed, never a damaged or tampered one. A
//! standalone run with the active table still reaches its goal.
//!
//! Each scenario runs against `sma virtual-daq` and against the serial
//! firmware in QEMU (`SMA_FIRMWARE` names its ELF directory, as for
//! `tests/firmware.rs`). Those need the firmware build, `qemu-system-arm` and
//! `socat`, so they are `#[ignore]`d; `scripts/test.sh` runs them.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sma_daq::protocol::{
    ErrorCode, Frame, MAX_WIRE_FRAME, Request, Response, TableInfo, decode, encode,
};
use sma_policy::image::{self, Image};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::SerialPortBuilderExt;

/// The longest any one `sma` process may take here before it counts as hung.
const PROCESS_LIMIT: Duration = Duration::from_secs(120);
/// The longest a relay lives.
const RELAY_LIMIT: Duration = Duration::from_secs(150);

// ---------------------------------------------------------------- processes

/// Held while a child is spawned (between fork and exec it holds a copy of
/// every descriptor of this process) and while this process closes a
/// terminal: so no child ever keeps a port open, or its exclusive lock held,
/// after the test has closed it. The tests here run in parallel threads.
static FORK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn fork_lock() -> std::sync::MutexGuard<'static, ()> {
    FORK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Spawns `cmd` under [`FORK`] (`spawn` returns once the child has exec'd,
/// which closed its copies of the close-on-exec descriptors).
fn spawn(cmd: &mut Command) -> std::io::Result<Child> {
    let _fork = fork_lock();
    cmd.spawn()
}

/// A terminal this process has open, closed under [`FORK`].
struct Port(Option<tokio_serial::SerialStream>);

impl Port {
    fn open(path: &str) -> Self {
        Self(Some(
            tokio_serial::new(path, 115_200)
                .open_native_async()
                .unwrap_or_else(|e| panic!("{path}: {e}")),
        ))
    }

    /// A new pseudo-terminal pair: the master end (close-on-exec, unlike
    /// the descriptors `SerialStream::pair` leaves, which every child
    /// spawned meanwhile would inherit and keep) and the path of the
    /// terminal a host opens.
    fn pty() -> (Self, String) {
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

    fn get(&mut self) -> &mut tokio_serial::SerialStream {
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
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `cmd` to its end, killing it if it outlives [`PROCESS_LIMIT`].
fn run_bounded(mut cmd: Command) -> Output {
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
fn sma(dir: &Path, args: &[&str]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_sma"));
    cmd.current_dir(dir).args(args);
    run_bounded(cmd)
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn ok(o: &Output) -> String {
    let (out, err) = text(o);
    assert!(o.status.success(), "failed ({}): {err}{out}", o.status);
    out
}

/// `sma virtual-daq` at 1000 × real time, killed when dropped.
struct VirtualDaq {
    _child: Killed,
    port: String,
}

impl VirtualDaq {
    fn start() -> Self {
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

/// The firmware ELF directory (`SMA_FIRMWARE`, as `tests/firmware.rs`
/// reads it); the tests that need it are `#[ignore]`d, and run by
/// `scripts/test.sh`, which builds the firmware and sets it.
fn firmware() -> PathBuf {
    match std::env::var_os("SMA_FIRMWARE") {
        Some(dir) => PathBuf::from(dir),
        None => panic!(
            "SMA_FIRMWARE is not set: build the firmware and point it at \
             firmware/target/thumbv7em-none-eabihf/release (scripts/test.sh does)"
        ),
    }
}

/// The serial firmware in QEMU (`mps2-an386`), its UART on a Unix socket
/// that socat turns into a pty, as in `tests/firmware.rs`.
struct Board {
    _socat: Killed,
    _qemu: Killed,
    port: String,
}

impl Board {
    fn start(fw: &Path, dir: &Path) -> Self {
        let sock = dir.join("uart.sock");
        let port = dir.join("uart.pty");
        let qemu = Killed(
            spawn(
                Command::new("qemu-system-arm")
                    .args([
                        "-machine",
                        "mps2-an386",
                        "-cpu",
                        "cortex-m4",
                        "-display",
                        "none",
                        "-monitor",
                        "none",
                        "-semihosting-config",
                        "enable=on,target=native",
                    ])
                    .arg("-kernel")
                    .arg(fw.join("sma-firmware"))
                    .arg("-serial")
                    .arg(format!("unix:{},server=on,wait=off", sock.display()))
                    .stdin(Stdio::null())
                    .stdout(Stdio::null()),
            )
            .expect("qemu-system-arm starts"),
        );
        let deadline = Instant::now() + Duration::from_secs(10);
        while !sock.exists() {
            assert!(Instant::now() < deadline, "QEMU made no socket");
            std::thread::sleep(Duration::from_millis(20));
        }
        let socat = Killed(
            spawn(
                Command::new("socat")
                    .arg(format!("pty,link={},raw,echo=0", port.display()))
                    .arg(format!("unix-connect:{}", sock.display()))
                    .stdin(Stdio::null()),
            )
            .expect("socat starts"),
        );
        while !port.exists() {
            assert!(Instant::now() < deadline, "socat made no pty");
            std::thread::sleep(Duration::from_millis(20));
        }
        Self {
            _socat: socat,
            _qemu: qemu,
            port: port.display().to_string(),
        }
    }
}

/// Which device a scenario runs against.
enum Kind {
    /// `sma virtual-daq`.
    Virtual,
    /// The serial firmware in QEMU, from this ELF directory.
    Firmware(PathBuf),
}

/// A running device of either kind, stopped when dropped.
enum Device {
    Virtual(VirtualDaq),
    Board(Board),
}

impl Device {
    fn port(&self) -> &str {
        match self {
            Device::Virtual(d) => &d.port,
            Device::Board(b) => &b.port,
        }
    }
}

// ------------------------------------------------------------------ tables

/// A binary policy table exported from a learned policy.
struct Table {
    path: PathBuf,
    bytes: Vec<u8>,
}

impl Table {
    /// Learns a small, quick policy (two goals) and exports it.
    fn learn(dir: &Path, name: &str, seed: &str) -> Self {
        let json = format!("{name}.json");
        let bin = format!("{name}.bin");
        ok(&sma(
            dir,
            &[
                "learn",
                "--episodes",
                "3000",
                "--goals",
                "2,0.5",
                "--tolerance",
                "0.1",
                "--seed",
                seed,
                "--out",
                &json,
                "--quiet",
            ],
        ));
        ok(&sma(dir, &["export", "--policy", &json, "--out", &bin]));
        let path = dir.join(&bin);
        let bytes = std::fs::read(&path).expect("exported");
        Image::parse(&bytes).expect("a valid table");
        Self { path, bytes }
    }

    /// The image's own CRC (its last four bytes), what `TableVerify` reports.
    fn crc32(&self) -> u32 {
        crc_of(&self.bytes)
    }

    fn len(&self) -> u32 {
        self.bytes.len() as u32
    }
}

fn crc_of(image: &[u8]) -> u32 {
    u32::from_le_bytes(image[image.len() - 4..].try_into().expect("4 bytes"))
}

/// What the device reports: a table or none, named for failure messages.
fn describe(t: Option<&TableInfo>) -> String {
    t.map_or("no table".into(), |t| {
        format!(
            "slot {} generation {}, {} bytes, CRC-32 {:#010x}",
            t.slot, t.generation, t.length, t.crc32
        )
    })
}

// --------------------------------------------------------------- the wire

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

/// One frame on the wire, delimiter included.
fn wire<T: serde::Serialize>(seq: u16, body: T) -> Vec<u8> {
    let mut out = [0u8; MAX_WIRE_FRAME];
    let n = encode(&Frame { seq, body }, &mut out).expect("fits a frame");
    out[..n].to_vec()
}

/// Asks the device directly, with a `TableVerify` of the test's own, which
/// table is active (`None`: no table). No relay and no host code between.
fn active_table(port: &str) -> Option<TableInfo> {
    runtime().block_on(async {
        let mut conn = Port::open(port);
        let p = conn.get();
        for attempt in 0..5u16 {
            let seq = 0x7100 + attempt;
            let mut bytes = vec![0];
            bytes.extend(wire(seq, Request::TableVerify));
            p.write_all(&bytes).await.expect("write");
            let deadline = tokio::time::Instant::now() + Duration::from_millis(500);
            let mut frame = Vec::new();
            let mut buf = [0u8; 512];
            while let Ok(Ok(n)) = tokio::time::timeout_at(deadline, p.read(&mut buf)).await {
                for &b in &buf[..n] {
                    if b != 0 {
                        frame.push(b);
                        continue;
                    }
                    let mut f = std::mem::take(&mut frame);
                    match decode::<Response>(&mut f) {
                        Ok(r) if r.seq == seq => {
                            return match r.body {
                                Response::Table(info) => Some(info),
                                Response::Error(ErrorCode::NoTable) => None,
                                other => panic!("{port}: TableVerify answered {other:?}"),
                            };
                        }
                        _ => {}
                    }
                }
            }
        }
        panic!("{port}: no reply to TableVerify in 5 attempts")
    })
}

// ---------------------------------------------------------------- the relay

/// What the relay does with one frame.
enum Act {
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
    fn label(&self) -> &'static str {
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
trait Attack: Send + 'static {
    fn on_host(&mut self, _wire: &[u8], _frame: Option<&Frame<Request<'_>>>) -> Act {
        Act::Forward
    }
    fn on_device(&mut self, _wire: &[u8], _frame: Option<&Frame<Response>>) -> Act {
        Act::Forward
    }
}

/// A frame from the host as the relay saw it, and what it did with it.
#[derive(Debug, Clone)]
struct HostFrame {
    seq: Option<u16>,
    kind: &'static str,
    offset: Option<u32>,
    act: &'static str,
}

/// What went over the line.
#[derive(Debug, Default)]
struct Log {
    host: Vec<HostFrame>,
    /// Every frame the device sent but the streamed samples.
    device: Vec<(Frame<Response>, &'static str)>,
    /// Why the relay stopped early, if it did.
    error: Option<String>,
}

impl Log {
    fn count(&self, kind: &str, act: &str) -> usize {
        self.host
            .iter()
            .filter(|f| f.kind == kind && f.act == act)
            .count()
    }

    /// The device's replies to requests of `kind` (as far as they were
    /// recognised: the sequence numbers of those that decoded).
    fn replies_to(&self, kind: &str) -> Vec<&Response> {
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
    fn bad_frames(&self) -> usize {
        self.device
            .iter()
            .filter(|(f, _)| f.seq == 0 && f.body == Response::Error(ErrorCode::BadFrame))
            .count()
    }
}

fn kind(r: &Request<'_>) -> &'static str {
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
struct Relay {
    /// The terminal the host opens.
    path: String,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Log>>,
}

impl Relay {
    fn start(device: &str, attack: impl Attack) -> Self {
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
    fn finish(mut self) -> Log {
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
fn no_peer(e: &std::io::Error) -> bool {
    e.raw_os_error() == Some(5)
}

async fn relay(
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
                for &b in &hbuf[..n] {
                    if b != 0 {
                        host_bytes.push(b);
                        continue;
                    }
                    let raw = std::mem::take(&mut host_bytes);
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
                    let sent = match act {
                        Act::Forward => dev.write_all(&[&raw[..], &[0]].concat()).await,
                        Act::Send(bytes) => dev.write_all(&bytes).await,
                        Act::Answer(bytes) => host.write_all(&bytes).await,
                        Act::Drop => Ok(()),
                        Act::Cut => return log,
                    };
                    if let Err(e) = sent {
                        if !no_peer(&e) {
                            log.error = Some(format!("writing: {e}"));
                            return log;
                        }
                    }
                }
            }
            r = dev.read(&mut dbuf) => {
                let n = match r {
                    Ok(n) => n,
                    Err(e) => { log.error = Some(format!("device side: {e}")); break; }
                };
                for &b in &dbuf[..n] {
                    if b != 0 {
                        dev_bytes.push(b);
                        continue;
                    }
                    let raw = std::mem::take(&mut dev_bytes);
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
                    let sent = match act {
                        Act::Forward => host.write_all(&[&raw[..], &[0]].concat()).await,
                        Act::Send(bytes) => host.write_all(&bytes).await,
                        Act::Answer(bytes) => dev.write_all(&bytes).await,
                        Act::Drop => Ok(()),
                        Act::Cut => return log,
                    };
                    if let Err(e) = sent {
                        if !no_peer(&e) {
                            log.error = Some(format!("writing: {e}"));
                            return log;
                        }
                    }
                }
            }
            _ = tokio::time::sleep(Duration::from_millis(20)) => {}
        }
    }
    log
}

// ------------------------------------------------------------- a scenario

/// A device with table A active, and table B to send through the relay.
struct Rig {
    // Stopped before its scratch directory goes.
    dev: Device,
    dir: tempfile::TempDir,
    a: Table,
    b: Table,
}

impl Rig {
    fn new(kind: &Kind) -> Self {
        let dir = tempfile::tempdir().expect("scratch dir");
        let a = Table::learn(dir.path(), "a", "1");
        let b = Table::learn(dir.path(), "b", "2");
        assert_ne!(a.crc32(), b.crc32(), "two different tables");
        let dev = match kind {
            Kind::Virtual => Device::Virtual(VirtualDaq::start()),
            Kind::Firmware(fw) => Device::Board(Board::start(fw, dir.path())),
        };
        let rig = Self { dir, dev, a, b };
        let out = ok(&rig.flash_directly(&rig.a));
        assert!(out.contains("verified, active"), "{out}");
        rig.expect_active(&rig.a, "after flashing A directly");
        rig
    }

    fn flash_directly(&self, t: &Table) -> Output {
        sma(
            self.dir.path(),
            &[
                "flash",
                "--policy",
                t.path.to_str().expect("utf-8 path"),
                "--port",
                self.dev.port(),
                "--quiet",
            ],
        )
    }

    /// `sma flash` of table B through a relay running `attack`.
    fn flash_b_through(&self, attack: impl Attack) -> (Output, Log) {
        let relay = Relay::start(self.dev.port(), attack);
        let out = sma(
            self.dir.path(),
            &[
                "flash",
                "--policy",
                self.b.path.to_str().expect("utf-8 path"),
                "--port",
                &relay.path,
                "--quiet",
            ],
        );
        let log = relay.finish();
        (out, log)
    }

    /// The device's own answer: the active table is `t`, whole; and a
    /// standalone run with it reaches a goal.
    fn expect_active(&self, t: &Table, when: &str) {
        let active = active_table(self.dev.port());
        assert!(
            active.is_some_and(|i| i.crc32 == t.crc32() && i.length == t.len()),
            "{when}: the device reports {}, expected {} bytes with CRC-32 {:#010x}",
            describe(active.as_ref()),
            t.len(),
            t.crc32()
        );
        let out = ok(&sma(
            self.dir.path(),
            // One streamed sample per device second (1000 a second on the
            // wall clock) and a generous reply timeout: at the default 10 Hz
            // the firmware under QEMU spends its time transmitting and its
            // run overshoots or never answers; that is not what this checks.
            &[
                "run",
                "--port",
                self.dev.port(),
                "--goal",
                "2",
                "--rate",
                "1",
                "--timeout-ms",
                "5000",
            ],
        ));
        assert!(
            out.contains("reached") && out.contains(&format!("CRC-32 {:#010x}", t.crc32())),
            "{when}: {out}"
        );
    }

    /// A transfer that `sma flash` reports as done left B active; one it
    /// reports as failed left A active (never anything else).
    fn expect_outcome(&self, out: &Output, log: &Log, when: &str) {
        let (stdout, stderr) = text(out);
        let expected = if out.status.success() {
            &self.b
        } else {
            self.expect_failed(out, when);
            &self.a
        };
        self.expect_active(
            expected,
            &format!(
                "{when} (flash {}: {stdout}{stderr}; relay: {:?})",
                out.status, log.error
            ),
        );
    }
}

impl Rig {
    /// `sma flash` failed (exit 1) and said that A is what is active.
    fn expect_failed(&self, out: &Output, when: &str) {
        let (stdout, stderr) = text(out);
        assert_eq!(out.status.code(), Some(1), "{when}: {stdout}{stderr}");
        assert!(
            stderr.contains("active: slot A generation 1")
                && stderr.contains(&format!("CRC-32 {:#010x}", self.a.crc32())),
            "{when}: flash must say that table A is active: {stderr}"
        );
    }
}

/// A seeded xorshift: the same bits flip on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

fn flip_bit(raw: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut bytes = raw.to_vec();
    let i = (rng.next() % bytes.len() as u64) as usize;
    bytes[i] ^= 1 << (rng.next() % 8);
    bytes.push(0);
    bytes
}

// -------------------------------------------------------------- scenarios

/// Flips one random bit in a quarter of the host's `TableChunk` frames
/// (first sendings and retries alike).
struct FlipChunks {
    rng: Rng,
}

impl Attack for FlipChunks {
    fn on_host(&mut self, raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        match frame.map(|f| &f.body) {
            Some(Request::TableChunk { .. }) if self.rng.next().is_multiple_of(4) => {
                Act::Send(flip_bit(raw, &mut self.rng))
            }
            _ => Act::Forward,
        }
    }
}

fn bit_flips_in_chunks_are_caught_by_the_frame_crc(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(FlipChunks {
        rng: Rng(0x5eed_1234_abcd_0001),
    });
    let flipped = log.count("TableChunk", "rewritten");
    assert!(flipped > 0, "the relay flipped no chunk: {:?}", log.host);
    assert!(
        log.bad_frames() >= flipped,
        "{flipped} flipped frames but {} BadFrame refusals",
        log.bad_frames()
    );
    rig.expect_outcome(&out, &log, "after bit flips in chunks");
}

/// Flips one bit of the first frame of `kind` only.
struct FlipFirst {
    kind: &'static str,
    done: bool,
    rng: Rng,
}

impl Attack for FlipFirst {
    fn on_host(&mut self, raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        if !self.done && frame.is_some_and(|f| kind(&f.body) == self.kind) {
            self.done = true;
            return Act::Send(flip_bit(raw, &mut self.rng));
        }
        Act::Forward
    }
}

fn a_bit_flip_in_table_begin_is_caught(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(FlipFirst {
        kind: "TableBegin",
        done: false,
        rng: Rng(0x0bad_cafe_0000_0007),
    });
    assert_eq!(log.count("TableBegin", "rewritten"), 1, "{:?}", log.host);
    assert!(log.bad_frames() >= 1, "no BadFrame: {:?}", log.device);
    rig.expect_outcome(&out, &log, "after a bit flip in TableBegin");
}

fn a_bit_flip_in_table_commit_is_caught(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(FlipFirst {
        kind: "TableCommit",
        done: false,
        rng: Rng(0x0bad_cafe_0000_0009),
    });
    assert_eq!(log.count("TableCommit", "rewritten"), 1, "{:?}", log.host);
    assert!(log.bad_frames() >= 1, "no BadFrame: {:?}", log.device);
    rig.expect_outcome(&out, &log, "after a bit flip in TableCommit");
}

/// Flips one random bit in a quarter of the device's replies to `TableChunk`:
/// the host sends the chunk again, and the device acknowledges a repeated
/// last chunk without writing it twice.
struct FlipChunkReplies {
    rng: Rng,
    chunk_seqs: Vec<u16>,
}

impl Attack for FlipChunkReplies {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        if let Some(Frame {
            seq,
            body: Request::TableChunk { .. },
        }) = frame
        {
            self.chunk_seqs.push(*seq);
        }
        Act::Forward
    }

    fn on_device(&mut self, raw: &[u8], frame: Option<&Frame<Response>>) -> Act {
        match frame {
            Some(f) if self.chunk_seqs.contains(&f.seq) && self.rng.next().is_multiple_of(4) => {
                Act::Send(flip_bit(raw, &mut self.rng))
            }
            _ => Act::Forward,
        }
    }
}

fn bit_flips_in_chunk_replies_make_the_host_send_the_chunk_again(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(FlipChunkReplies {
        rng: Rng(0x0dd_f00d_0000_0003),
        chunk_seqs: Vec::new(),
    });
    let flipped = log
        .device
        .iter()
        .filter(|(_, act)| *act == "rewritten")
        .count();
    assert!(flipped > 0, "the relay flipped no reply: {:?}", log.device);
    rig.expect_outcome(&out, &log, "after bit flips in the chunks' replies");
    if out.status.success() {
        let chunks = log.count("TableChunk", "forwarded");
        let needed = rig.b.bytes.len().div_ceil(128);
        assert!(
            chunks > needed,
            "{chunks} chunk frames for {needed} chunks and {flipped} damaged replies: none sent again"
        );
    }
}

/// Rewrites one byte of the chunk at `offset` and re-encodes the frame, so
/// that its frame CRC is right again.
struct RewriteChunk {
    offset: u32,
}

impl Attack for RewriteChunk {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        match frame {
            Some(Frame {
                seq,
                body: Request::TableChunk { offset, data },
            }) if *offset == self.offset => {
                let mut data = data.to_vec();
                data[10] ^= 0x55;
                Act::Send(wire(
                    *seq,
                    Request::TableChunk {
                        offset: *offset,
                        data: &data,
                    },
                ))
            }
            _ => Act::Forward,
        }
    }
}

fn a_rewritten_chunk_with_a_recomputed_frame_crc_is_refused_at_commit(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(RewriteChunk { offset: 5 * 128 });
    let (_, stderr) = text(&out);
    assert!(
        log.count("TableChunk", "rewritten") >= 1,
        "the relay rewrote no chunk: {:?}",
        log.host
    );
    assert_eq!(
        log.replies_to("TableCommit"),
        [&Response::Error(ErrorCode::BadTable)],
        "the device's answer to the commit"
    );
    rig.expect_failed(&out, "after a rewritten chunk");
    assert!(stderr.contains("BadTable"), "{stderr}");
    rig.expect_active(&rig.a, "after a rewritten chunk");
}

/// Sends a tampered image: one table entry changed (still a valid table)
/// and the image's trailing CRC fixed up, every frame CRC recomputed.
struct Tampered {
    image: Vec<u8>,
}

impl Tampered {
    /// Table B with the action of one state cell changed to another valid
    /// action, and its own CRC patched.
    fn of(b: &[u8]) -> Self {
        let img = Image::parse(b).expect("valid");
        let [ns, nt, ng, na] = img.counts();
        let table = 64 + 4 * (ns + nt + ng + na);
        let histories = if img.directional() { 4 } else { 1 };
        let entry = table + 2 * (((ns / 2) * nt + nt / 2) * histories * ng);
        let mut image = b.to_vec();
        let a = u16::from_le_bytes([image[entry], image[entry + 1]]);
        let changed = (a + 1) % na as u16;
        image[entry..entry + 2].copy_from_slice(&changed.to_le_bytes());
        let n = image.len();
        let crc = image::crc32(&image[..n - 4]);
        image[n - 4..].copy_from_slice(&crc.to_le_bytes());
        Image::parse(&image).expect("the tampered image is a valid table");
        assert_ne!(crc_of(&image), crc_of(b));
        Self { image }
    }
}

impl Attack for Tampered {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        match frame {
            Some(Frame {
                seq,
                body: Request::TableChunk { offset, data },
            }) => {
                let start = *offset as usize;
                let Some(ours) = self.image.get(start..start + data.len()) else {
                    return Act::Forward;
                };
                if ours == *data {
                    return Act::Forward;
                }
                Act::Send(wire(
                    *seq,
                    Request::TableChunk {
                        offset: *offset,
                        data: ours,
                    },
                ))
            }
            _ => Act::Forward,
        }
    }
}

/// Fails on today's main: `TableBegin.crc32` is the CRC-32 of the whole
/// image, its own CRC included, which is the same constant residue for
/// every intact image; so a tampered image with a fixed-up inner CRC passes
/// the commit. It passes once `TableBegin` announces the CRC of the image
/// without its trailing CRC.
fn a_tampered_image_with_a_fixed_up_inner_crc_never_becomes_active(device: &Kind) {
    let rig = Rig::new(device);
    let tampered = Tampered::of(&rig.b.bytes);
    let tampered_crc = crc_of(&tampered.image);
    let (out, log) = rig.flash_b_through(tampered);
    let (stdout, stderr) = text(&out);
    assert!(
        log.count("TableChunk", "rewritten") >= 2,
        "the relay rewrote the changed chunk and the last one: {:?}",
        log.host
    );
    let active = active_table(rig.dev.port());
    assert!(
        active.is_some_and(|i| i.crc32 != tampered_crc),
        "the tampered image (CRC-32 {tampered_crc:#010x}) became active: {}; flash said: {stdout}{stderr}",
        describe(active.as_ref())
    );
    assert_eq!(
        log.replies_to("TableCommit"),
        [&Response::Error(ErrorCode::BadTable)],
        "the device's answer to the commit of a tampered image"
    );
    rig.expect_failed(&out, "after a tampered image");
    rig.expect_active(&rig.a, "after a tampered image");
}

/// Swallows the chunk at `offset`: its first `times` sendings; with
/// `forge_ack`, it answers the host with an `Ack` of its own instead.
struct DropChunk {
    offset: u32,
    times: usize,
    forge_ack: bool,
}

impl Attack for DropChunk {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        match frame {
            Some(Frame {
                seq,
                body: Request::TableChunk { offset, .. },
            }) if *offset == self.offset && self.times > 0 => {
                self.times -= 1;
                if self.forge_ack {
                    Act::Answer(wire(*seq, Response::Ack))
                } else {
                    Act::Drop
                }
            }
            _ => Act::Forward,
        }
    }
}

fn a_dropped_chunk_is_sent_again_or_the_transfer_fails(device: &Kind) {
    let rig = Rig::new(device);
    let offset = 7 * 128;
    let (out, log) = rig.flash_b_through(DropChunk {
        offset,
        times: 1,
        forge_ack: false,
    });
    assert_eq!(log.count("TableChunk", "dropped"), 1, "{:?}", log.host);
    rig.expect_outcome(&out, &log, "after one dropped chunk");
    if out.status.success() {
        let sent = log.host.iter().filter(|f| f.offset == Some(offset)).count();
        assert!(sent >= 2, "B became active without chunk {offset} resent");
    }
}

fn a_chunk_that_never_arrives_leaves_the_old_table(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(DropChunk {
        offset: 7 * 128,
        times: usize::MAX,
        forge_ack: false,
    });
    assert!(log.count("TableChunk", "dropped") >= 1, "{:?}", log.host);
    rig.expect_failed(&out, "after a chunk that never arrived");
    rig.expect_active(&rig.a, "after a chunk that never arrived");
}

fn a_swallowed_chunk_with_a_forged_ack_leaves_the_old_table(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(DropChunk {
        offset: 7 * 128,
        times: 1,
        forge_ack: true,
    });
    assert_eq!(log.count("TableChunk", "answered"), 1, "{:?}", log.host);
    assert!(
        log.replies_to("TableChunk")
            .contains(&&Response::Error(ErrorCode::Sequence)),
        "the device refuses the chunk after the gap: {:?}",
        log.device
    );
    rig.expect_outcome(&out, &log, "after a swallowed chunk and a forged Ack");
}

/// Cuts the line at the first frame for which `at` says so.
struct CutAt<F: FnMut(&Request<'_>) -> bool + Send + 'static> {
    at: F,
}

impl<F: FnMut(&Request<'_>) -> bool + Send + 'static> Attack for CutAt<F> {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        match frame {
            Some(f) if (self.at)(&f.body) => Act::Cut,
            _ => Act::Forward,
        }
    }
}

fn a_line_cut_mid_transfer_leaves_the_old_table(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(CutAt {
        at: |r: &Request<'_>| matches!(r, Request::TableChunk { offset, .. } if *offset >= 20 * 128),
    });
    assert_eq!(log.count("TableChunk", "cut"), 1, "{:?}", log.host);
    rig.expect_failed(&out, "after a cut line");
    rig.expect_active(&rig.a, "after a cut line");
    // The device is not stuck in the half transfer: B goes there directly.
    ok(&rig.flash_directly(&rig.b));
    rig.expect_active(&rig.b, "after flashing B directly");
}

fn a_line_cut_before_the_commit_leaves_the_old_table(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(CutAt {
        at: |r: &Request<'_>| matches!(r, Request::TableCommit),
    });
    assert_eq!(log.count("TableCommit", "cut"), 1, "{:?}", log.host);
    let chunks = log.count("TableChunk", "forwarded");
    assert!(
        chunks * 128 >= rig.b.bytes.len(),
        "every chunk went through first ({chunks})"
    );
    rig.expect_failed(&out, "after a line cut before the commit");
    rig.expect_active(&rig.a, "after a line cut before the commit");
}

/// Swallows the device's reply to the first `TableCommit`.
#[derive(Default)]
struct LoseCommitReply {
    commit_seq: Option<u16>,
    lost: bool,
}

impl Attack for LoseCommitReply {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        if let Some(Frame {
            seq,
            body: Request::TableCommit,
        }) = frame
        {
            self.commit_seq.get_or_insert(*seq);
        }
        Act::Forward
    }

    fn on_device(&mut self, _raw: &[u8], frame: Option<&Frame<Response>>) -> Act {
        match (frame, self.commit_seq) {
            (Some(f), Some(seq)) if f.seq == seq && !self.lost => {
                self.lost = true;
                Act::Drop
            }
            _ => Act::Forward,
        }
    }
}

/// Fails on today's main: `sma flash` gives up when the commit reply is
/// lost although the new table is active. It passes once `flash` resolves
/// a lost commit reply with `TableVerify`.
fn a_lost_commit_reply_is_resolved_by_table_verify(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(LoseCommitReply::default());
    let (stdout, stderr) = text(&out);
    let lost: Vec<_> = log.device.iter().filter(|(_, a)| *a == "dropped").collect();
    assert!(
        matches!(lost.as_slice(), [(Frame { body: Response::Table(t), .. }, _)] if t.crc32 == rig.b.crc32()),
        "the relay swallowed the commit's reply: {lost:?}; flash said: {stdout}{stderr}"
    );
    // The device committed B: it is active, whatever the host concluded.
    let active = active_table(rig.dev.port());
    assert!(
        active.is_some_and(|i| i.crc32 == rig.b.crc32()),
        "{}",
        describe(active.as_ref())
    );
    assert!(
        out.status.success(),
        "flash must find out with TableVerify that B is active: {}\n{stdout}{stderr}",
        out.status
    );
    assert!(
        stdout.contains(&format!("CRC-32 {:#010x}", rig.b.crc32())),
        "{stdout}"
    );
    rig.expect_active(&rig.b, "after a lost commit reply");
}

// ------------------------------------------------------------- the tests

/// Each scenario as a test on `sma virtual-daq` and one on the firmware in
/// QEMU (`#[ignore]`d: it needs the firmware build and qemu-system-arm;
/// `scripts/test.sh` runs the ignored tests).
macro_rules! on_every_device {
    ($($name:ident),* $(,)?) => {
        mod virtual_daq {
            $(#[test]
            fn $name() {
                super::$name(&super::Kind::Virtual);
            })*
        }
        mod qemu_firmware {
            $(#[test]
            #[ignore = "needs the firmware build and qemu-system-arm (scripts/test.sh runs it)"]
            fn $name() {
                super::$name(&super::Kind::Firmware(super::firmware()));
            })*
        }
    };
}

on_every_device!(
    bit_flips_in_chunks_are_caught_by_the_frame_crc,
    a_bit_flip_in_table_begin_is_caught,
    a_bit_flip_in_table_commit_is_caught,
    bit_flips_in_chunk_replies_make_the_host_send_the_chunk_again,
    a_rewritten_chunk_with_a_recomputed_frame_crc_is_refused_at_commit,
    a_tampered_image_with_a_fixed_up_inner_crc_never_becomes_active,
    a_dropped_chunk_is_sent_again_or_the_transfer_fails,
    a_chunk_that_never_arrives_leaves_the_old_table,
    a_swallowed_chunk_with_a_forged_ack_leaves_the_old_table,
    a_line_cut_mid_transfer_leaves_the_old_table,
    a_line_cut_before_the_commit_leaves_the_old_table,
    a_lost_commit_reply_is_resolved_by_table_verify,
);

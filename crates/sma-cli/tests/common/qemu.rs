//! The serial firmware in QEMU, for `tests/firmware.rs` and the relay's
//! scenarios (`tests/relay`, which includes this file): the firmware's ELF
//! directory, the two QEMU machines, and the commands that start QEMU and
//! give its UART a pseudo-terminal.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The firmware ELF directory (`SMA_FIRMWARE`). Every test that needs it
/// is `#[ignore]`d (it needs the firmware build and qemu-system-arm);
/// `scripts/test.sh` builds the firmware, sets it and runs them.
pub fn firmware() -> PathBuf {
    match std::env::var_os("SMA_FIRMWARE") {
        Some(dir) => PathBuf::from(dir),
        None => panic!(
            "SMA_FIRMWARE is not set: build the firmware and point it at \
             firmware/target/thumbv7em-none-eabihf/release (scripts/test.sh does)"
        ),
    }
}

/// A QEMU machine and the firmware's binaries for it.
#[derive(Debug, Clone, Copy)]
pub struct Machine {
    /// QEMU's `-machine` (and `-cpu`) arguments.
    pub args: &'static [&'static str],
    /// The serial firmware.
    pub firmware: &'static str,
    /// The self-test.
    pub selftest: &'static str,
    /// Where slot A is, for `-device loader`.
    pub slot_a: &'static str,
}

/// `mps2-an386`: Cortex-M4F, CMSDK UART0, tables in its 4 MiB SSRAM1.
pub const MPS2: Machine = Machine {
    args: &["-machine", "mps2-an386", "-cpu", "cortex-m4"],
    firmware: "sma-firmware",
    selftest: "selftest",
    slot_a: "0x00100000",
};

/// `netduinoplus2`: an STM32F405, USART1, tables in two 64 KiB slots of SRAM.
pub const NETDUINO: Machine = Machine {
    args: &["-machine", "netduinoplus2"],
    firmware: "sma-firmware-netduinoplus2",
    selftest: "selftest-netduinoplus2",
    slot_a: "0x20000000",
};

/// QEMU running `kernel` on `machine`: no display, no monitor,
/// semihosting on, no standard input.
pub fn qemu(machine: Machine, kernel: &Path) -> Command {
    let mut c = Command::new("qemu-system-arm");
    c.args(machine.args)
        .args([
            "-display",
            "none",
            "-monitor",
            "none",
            "-semihosting-config",
            "enable=on,target=native",
        ])
        .arg("-kernel")
        .arg(kernel)
        .stdin(Stdio::null());
    c
}

/// QEMU running the serial firmware of `machine` from the ELF directory
/// `fw`, its UART the server of the Unix socket `sock`.
pub fn serial_firmware(machine: Machine, fw: &Path, sock: &Path) -> Command {
    let mut c = qemu(machine, &fw.join(machine.firmware));
    c.arg("-serial")
        .arg(format!("unix:{},server=on,wait=off", sock.display()))
        .stdout(Stdio::null());
    c
}

/// socat connected to the Unix socket `sock`, making the pseudo-terminal
/// `port` for a host to open.
pub fn socat(port: &Path, sock: &Path) -> Command {
    let mut c = Command::new("socat");
    c.arg(format!("pty,link={},raw,echo=0", port.display()))
        .arg(format!("unix-connect:{}", sock.display()))
        .stdin(Stdio::null());
    c
}

/// Waits until `path` exists; panics saying `what` made none by
/// `deadline`, which only bounds a hang.
pub fn wait_for_path(path: &Path, deadline: Instant, what: &str) {
    while !path.exists() {
        assert!(
            Instant::now() < deadline,
            "{what} made no {}",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// mps2-an386's hardware-in-the-loop firmware: the host on UART0, the
/// wire an external DAQ device on UART1.
pub const MPS2_HIL: &str = "sma-firmware-hil";

/// QEMU running the hardware-in-the-loop firmware from the ELF directory
/// `fw`: UART0 the server of the Unix socket `host_sock` (for [`socat`]),
/// UART1 that of `wire_sock` (for [`socat_device`]); the firmware's
/// semihosting output (its `hil:` lines) into the file `out`.
pub fn hil_firmware(fw: &Path, host_sock: &Path, wire_sock: &Path, out: &Path) -> Command {
    let mut c = qemu(MPS2, &fw.join(MPS2_HIL));
    for sock in [host_sock, wire_sock] {
        c.arg("-serial")
            .arg(format!("unix:{},server=on,wait=off", sock.display()));
    }
    c.stdout(std::fs::File::create(out).expect("QEMU's output file"));
    c
}

/// socat connecting the Unix socket `sock` to the terminal `device` (a
/// virtual device's), raw.
pub fn socat_device(device: &str, sock: &Path) -> Command {
    let mut c = Command::new("socat");
    c.arg(format!("unix-connect:{}", sock.display()))
        .arg(format!("{device},raw,echo=0"))
        .stdin(Stdio::null());
    c
}

/// QEMU with its UART on a Unix socket, and socat giving it a pty.
pub struct Board {
    qemu: std::process::Child,
    socat: std::process::Child,
    /// The pty a host opens.
    pub port: String,
}

impl Board {
    /// The serial firmware of `machine` (from [`firmware`]), its UART on
    /// a pty in `dir`.
    pub fn start(machine: Machine, dir: &Path) -> Self {
        let fw = firmware();
        let sock = dir.join("uart.sock");
        let port = dir.join("uart.pty");
        let _ = std::fs::remove_file(&sock);
        let qemu = serial_firmware(machine, &fw, &sock)
            .spawn()
            .expect("qemu-system-arm starts");
        let deadline = Instant::now() + Duration::from_secs(10);
        wait_for_path(&sock, deadline, "QEMU");
        let socat = socat(&port, &sock).spawn().expect("socat starts");
        wait_for_path(&port, deadline, "socat");
        Self {
            qemu,
            socat,
            port: port.display().to_string(),
        }
    }
}

impl Drop for Board {
    fn drop(&mut self) {
        let _ = self.socat.kill();
        let _ = self.qemu.kill();
        let _ = self.socat.wait();
        let _ = self.qemu.wait();
    }
}

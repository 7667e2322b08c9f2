//! `sma virtual-daq` as a child process: started at a time scale, its port
//! read from the `device: PATH` line it prints first, its standard error
//! collected, killed when dropped.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};

/// A running `sma virtual-daq`.
pub struct VirtualDaq {
    /// The process.
    pub child: Child,
    /// The terminal a host opens.
    pub port: String,
    stderr: std::sync::mpsc::Receiver<String>,
}

impl VirtualDaq {
    /// Starts `sma virtual-daq --time-scale TIME_SCALE`.
    pub fn start(time_scale: &str) -> Self {
        Self::start_with(&["--time-scale", time_scale])
    }

    /// Starts `sma virtual-daq ARGS` (`--preset flexinol --time-scale 1000`, say).
    pub fn start_with(args: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_sma"))
            .arg("virtual-daq")
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("virtual-daq starts");
        let mut first = String::new();
        BufReader::new(child.stdout.take().expect("stdout"))
            .read_line(&mut first)
            .expect("first line");
        let port = first
            .trim()
            .strip_prefix("device: ")
            .unwrap_or_else(|| panic!("first line {first:?}"))
            .to_string();
        let (tx, rx) = std::sync::mpsc::channel();
        let err = child.stderr.take().expect("stderr");
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        Self {
            child,
            port,
            stderr: rx,
        }
    }

    /// What the device said on standard error since the last call.
    pub fn said(&self) -> Vec<String> {
        self.stderr.try_iter().collect()
    }

    /// The next line it says on standard error, waiting up to `wait`.
    pub fn next_said(&self, wait: std::time::Duration) -> Option<String> {
        self.stderr.recv_timeout(wait).ok()
    }

    /// Stops it as Ctrl-C would (SIGINT) and waits for it.
    pub fn stop(mut self) -> ExitStatus {
        self.interrupt()
    }

    /// [`stop`](Self::stop), keeping what it said for [`next_said`](Self::next_said).
    pub fn interrupt(&mut self) -> ExitStatus {
        let _ = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status();
        self.child.wait().expect("exits")
    }
}

impl Drop for VirtualDaq {
    fn drop(&mut self) {
        // After `stop` or a test's own kill this finds nothing to do.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

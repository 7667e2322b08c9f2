//! `sma virtual-daq` as a real process against a hostile host over its
//! pseudo-terminal: every attack of the safety issue (limits above the
//! ceilings, calibrations that hide a hot wire, absurd stream rates,
//! trailing bytes, a watchdog that must latch and re-arm, a host that stops
//! reading). The firmware in QEMU faces the same attacks
//! (`tests/firmware.rs`).

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

#[test]
fn the_virtual_device_keeps_its_safety_against_a_hostile_host() {
    // At 1000× the host's silences are long in device time: the wire heats
    // and cools for real between the attacks.
    let mut child = Command::new(env!("CARGO_BIN_EXE_sma"))
        .args(["virtual-daq", "--time-scale", "1000"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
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
    let outcome = std::panic::catch_unwind(|| common::hostile::attack(&port));
    let _ = child.kill();
    let _ = child.wait();
    if let Err(e) = outcome {
        std::panic::resume_unwind(e);
    }
}

//! A scenario's rig: the device with table A active, table B, and the
//! relay B goes through.

use super::processes::*;
use super::relay::*;
use super::tables::*;

use std::process::Output;

/// A device with table A active, and table B to send through the relay.
pub(crate) struct Rig {
    // Stopped before its scratch directory goes.
    pub(crate) dev: Device,
    pub(crate) dir: tempfile::TempDir,
    pub(crate) a: Table,
    pub(crate) b: Table,
}

impl Rig {
    pub(crate) fn new(kind: &Kind) -> Self {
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

    pub(crate) fn flash_directly(&self, t: &Table) -> Output {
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
    pub(crate) fn flash_b_through(&self, attack: impl Attack) -> (Output, Log) {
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
    pub(crate) fn expect_active(&self, t: &Table, when: &str) {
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
    pub(crate) fn expect_outcome(&self, out: &Output, log: &Log, when: &str) {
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
    pub(crate) fn expect_failed(&self, out: &Output, when: &str) {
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
pub(crate) struct Rng(pub(crate) u64);

impl Rng {
    pub(crate) fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

pub(crate) fn flip_bit(raw: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut bytes = raw.to_vec();
    let i = (rng.next() % bytes.len() as u64) as usize;
    bytes[i] ^= 1 << (rng.next() % 8);
    bytes.push(0);
    bytes
}

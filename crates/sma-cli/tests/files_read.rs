//! Inputs read back at the process boundary of the real `sma` (issue 12):
//! records `sma fit` refuses, session logs recovered up to their last whole
//! chunk, resumed sessions and checked checkpoints.

mod common;

use common::files::{learn, learned, refused, scratch, sim_record, sma, stderr};

/// `sma fit` of the thermal model to `record` refused, with `needles` in
/// its message, and nothing written.
fn thermal_fit_refused(dir: &std::path::Path, record: &str, needles: &[&str]) {
    let line = format!("fit --data {record} --model thermal --out fitted.toml");
    refused(&sma(dir, &common::words(&line)), needles);
    assert!(!dir.join("fitted.toml").exists());
}

#[test]
fn fit_refuses_a_time_reversed_record() {
    let d = scratch();
    let text = sim_record(d.path());
    let mut lines: Vec<&str> = text.lines().collect();
    let header = lines.remove(0);
    lines.reverse();
    let reversed = std::iter::once(header)
        .chain(lines)
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(d.path().join("rev.csv"), reversed).expect("write");
    thermal_fit_refused(d.path(), "rev.csv", &["rev.csv", "line 3", "time order"]);
    // The record in order still fits.
    let o = sma(
        d.path(),
        &common::words("fit --data r.csv --model thermal --out fitted.toml"),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(d.path().join("fitted.toml").exists());
}

#[test]
fn fit_refuses_a_fit_with_an_absurd_residual() {
    // A real record with ±60 °C of thermocouple noise: the thermal fit
    // converges, but 60 °C of RMS error is no fit, and nothing is written.
    let d = scratch();
    let text = sim_record(d.path());
    let mut x: u64 = 12345;
    let noisy = common::map_column(&text, "temperature_c", |t| {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let sign = if x >> 63 == 0 { 1.0 } else { -1.0 };
        t + sign * 60.0
    });
    std::fs::write(d.path().join("noisy.csv"), noisy).expect("write");
    thermal_fit_refused(d.path(), "noisy.csv", &["noisy.csv", "RMS", "10 °C"]);
}

/// The log `s.mcap` of a learning run of `episodes`; its bytes.
fn learned_log(dir: &std::path::Path, episodes: u32) -> Vec<u8> {
    learned(
        dir,
        &format!("--episodes {episodes} --out p.json --log s.mcap"),
    );
    std::fs::read(dir.join("s.mcap")).expect("log")
}

/// Offset and length of each top-level record after the magic.
fn records(bytes: &[u8]) -> Vec<(usize, u8, u64)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes"));
        out.push((at, op, len));
        at = at.saturating_add(9).saturating_add(len as usize);
    }
    out
}

#[test]
fn a_truncated_log_is_read_up_to_its_last_whole_chunk() {
    let d = scratch();
    let bytes = learned_log(d.path(), 3000);
    // What a SIGKILL leaves: no summary, no footer, the last chunk cut.
    std::fs::write(d.path().join("cut.mcap"), &bytes[..bytes.len() * 6 / 10]).expect("write");
    for args in [
        &common::words("plot cut.mcap --kind learning-curve --out c.svg")[..],
        &common::words("plot cut.mcap --kind time-history --out h.png")[..],
        &["characterize", "cut.mcap"][..],
        &["fit", "--data", "cut.mcap", "--model", "tanh"][..],
    ] {
        let o = sma(d.path(), args);
        let e = stderr(&o);
        assert!(o.status.success(), "{args:?}: {e}");
        assert!(
            e.contains("cut.mcap: truncated (no summary); recovered "),
            "{args:?}: {e}"
        );
        let n: usize = e
            .split("recovered ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .expect("a message count");
        assert!(n > 1000, "{args:?}: only {n} messages recovered: {e}");
    }
    assert!(d.path().join("c.svg").exists());
}

#[test]
fn a_corrupted_record_length_is_an_error_not_an_abort() {
    let d = scratch();
    let bytes = learned_log(d.path(), 1000);
    let recs = records(&bytes);
    // Every top-level record in turn, and the first chunk's records inside.
    for &(at, op, _) in recs.iter().take(8) {
        let mut bad = bytes.clone();
        bad[at + 1..at + 9].copy_from_slice(&(1u64 << 63).to_le_bytes());
        std::fs::write(d.path().join("bad.mcap"), &bad).expect("write");
        for args in [
            &common::words("plot bad.mcap --kind learning-curve --out b.svg")[..],
            &["characterize", "bad.mcap"][..],
        ] {
            let o = sma(d.path(), args);
            let e = stderr(&o);
            assert!(
                o.status.code().is_some_and(|c| c <= 2),
                "record {op:#04x} at {at}: {args:?} ended with {:?}: {e}",
                o.status
            );
            assert!(
                !e.contains("panicked") && !e.contains("memory allocation"),
                "{e}"
            );
            assert!(e.contains("bad.mcap"), "{e}");
        }
    }
}

#[test]
fn resume_runs_the_remainder_and_refuses_other_flags() {
    let d = scratch();
    learned(d.path(), "--episodes 1000 --out p.json --checkpoint c.ckpt");
    learned(
        d.path(),
        "--episodes 2500 --out p.json --checkpoint c.ckpt --resume c.ckpt --json r.json",
    );
    let report = common::json(&d.path().join("r.json"));
    assert_eq!(report["episodes"], 1500, "{report}");
    let policy = common::json(&d.path().join("p.json"));
    assert_eq!(policy["metadata"]["episodes"], 2500);
    for (flag, value) in [("--seed", "2"), ("--hold", "10"), ("--goals", "1,2")] {
        let o = learn(
            d.path(),
            &[
                "--episodes",
                "5000",
                "--out",
                "q.json",
                "--resume",
                "c.ckpt",
                flag,
                value,
            ],
        );
        refused(&o, &["c.ckpt", flag]);
    }
    let o = learn(
        d.path(),
        &common::words("--episodes 2500 --out q.json --resume c.ckpt"),
    );
    refused(&o, &["already holds 2500 episodes"]);
    let o = learn(
        d.path(),
        &common::words("--episodes 5000 --out c.ckpt --resume c.ckpt"),
    );
    refused(&o, &["--resume", "--out", "same file"]);
}

#[test]
fn a_corrupted_checkpoint_is_refused_by_name() {
    let d = scratch();
    learned(d.path(), "--episodes 500 --out p.json --checkpoint c.ckpt");
    let mut bytes = std::fs::read(d.path().join("c.ckpt")).expect("checkpoint");
    let mid = bytes.len() - 100;
    bytes[mid] ^= 0x01; // one bit of one Q value
    std::fs::write(d.path().join("bad.ckpt"), &bytes).expect("write");
    for flag in ["--resume", "--init"] {
        let o = learn(
            d.path(),
            &["--episodes", "1000", "--out", "q.json", flag, "bad.ckpt"],
        );
        refused(&o, &["bad.ckpt", "CRC"]);
    }
}

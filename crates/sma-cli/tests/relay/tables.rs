//! The tables flashed (A directly, B through the relay) and the frames on
//! the wire, read back from the device directly.

use super::processes::*;

use std::path::{Path, PathBuf};
use std::time::Duration;

use sma_daq::protocol::{
    ErrorCode, Frame, MAX_WIRE_FRAME, Request, Response, TableInfo, decode, encode,
};
use sma_policy::image::Image;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// A binary policy table exported from a learned policy.
pub(crate) struct Table {
    pub(crate) path: PathBuf,
    pub(crate) bytes: Vec<u8>,
}

impl Table {
    /// Learns a small, quick policy (two goals) and exports it.
    pub(crate) fn learn(dir: &Path, name: &str, seed: &str) -> Self {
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
    pub(crate) fn crc32(&self) -> u32 {
        crc_of(&self.bytes)
    }

    pub(crate) fn len(&self) -> u32 {
        self.bytes.len() as u32
    }
}

pub(crate) fn crc_of(image: &[u8]) -> u32 {
    u32::from_le_bytes(image[image.len() - 4..].try_into().expect("4 bytes"))
}

/// What the device reports: a table or none, named for failure messages.
pub(crate) fn describe(t: Option<&TableInfo>) -> String {
    t.map_or("no table".into(), |t| {
        format!(
            "slot {} generation {}, {} bytes, CRC-32 {:#010x}",
            t.slot, t.generation, t.length, t.crc32
        )
    })
}

// --------------------------------------------------------------- the wire

pub(crate) fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

/// One frame on the wire, delimiter included.
pub(crate) fn wire<T: serde::Serialize>(seq: u16, body: T) -> Vec<u8> {
    let mut out = [0u8; MAX_WIRE_FRAME];
    let n = encode(&Frame { seq, body }, &mut out).expect("fits a frame");
    out[..n].to_vec()
}

/// Asks the device directly, with a `TableVerify` of the test's own, which
/// table is active (`None`: no table). No relay and no host code between.
pub(crate) fn active_table(port: &str) -> Option<TableInfo> {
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

//! Q-table checkpoints (binary), and the policy files of [`sma_policy`]
//! re-exported.
//!
//! A **policy file** holds what a controller needs and nothing more: the
//! grids, the action voltages, the greedy action per (state cell, goal cell)
//! and metadata (model parameters, seed, crate version, tolerance). It is
//! JSON, `"format": "sma-policy"`, `"version": 1`.
//!
//! A **checkpoint** holds the whole Q table, for resuming and warm starts,
//! exactly (a resumed run continues from the very values it stopped with).
//! It is as large as what was learned, not as the grids: a `(state,
//! action)` row that was never tried still holds the initial value for
//! every goal, and is not stored. The layout, `SMAQTBL3`:
//!
//! 1. the 8 bytes `SMAQTBL3`, a little-endian `u32` length and that many
//!    bytes of JSON header (grids, metadata, the run's parameters as
//!    `flag → value` so that a resume can refuse changed flags, and
//!    `stored_rows`);
//! 2. a raw DEFLATE stream (RFC 1951) of: the value of the rows left out,
//!    little-endian `f32`; the try counts, little-endian `u16`,
//!    `(state, action)` row-major; a bitmap of the stored rows, one bit per
//!    `(state, action)` row in the same order, least significant bit first;
//!    then, for each stored row in order, its Q values over the goals,
//!    little-endian `f32` (exact; DEFLATE is lossless, and the many equal
//!    values of a table compress well);
//! 3. the CRC-32 (ISO-HDLC) of every byte before it, little-endian `u32`.
//!
//! The stored rows are those tried at least once, and any other whose
//! values differ from the value of the rows left out. A checkpoint whose
//! CRC does not match is refused. The previous `SMAQTBL2` (the same header,
//! then every Q value as `f32`, `(state, action, goal)` row-major, and the
//! try counts, uncompressed, then the CRC) is still read; the older
//! `SMAQTBL1`, which had no CRC, is refused.
//!
//! [`Policy::save`] and [`save_checkpoint`] write atomically (a unique
//! temporary file in the same directory, synced, renamed over the target);
//! the `sma` command writes the bytes of [`Policy::to_json`] and
//! [`encode_checkpoint`] through its own atomic-write helper.

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::Path;

pub use sma_policy::policy::{
    MAX_POLICY_BYTES, Metadata, POLICY_FORMAT, POLICY_VERSION, Policy, PolicyError,
};
use sma_policy::policy::{bad_checkpoint, corrupt, io, read_bounded, write_atomic};

use crate::learn::QTable;
use crate::space::Discretisation;

const CHECKPOINT_MAGIC: &[u8; 8] = b"SMAQTBL3";
const CHECKPOINT_MAGIC_V2: &[u8; 8] = b"SMAQTBL2";
const CHECKPOINT_MAGIC_V1: &[u8; 8] = b"SMAQTBL1";

/// Largest checkpoint read, and largest Q table a checkpoint may describe,
/// bytes (4 GiB; the default resolution's table is about 300 MB in memory,
/// its checkpoint a few MB).
pub const MAX_CHECKPOINT_BYTES: u64 = 4 << 30;

impl QTable {
    /// The greedy policy of this table, as a policy file holds it.
    pub fn to_policy(&self, knn: usize, metadata: Metadata) -> Policy {
        let d = &self.disc;
        Policy {
            format: POLICY_FORMAT.into(),
            version: POLICY_VERSION,
            space: d.space,
            strain_nodes: d.strain_nodes.clone(),
            second_nodes: d.second_nodes.clone(),
            directional: d.directional,
            goal_nodes: d.goal_nodes.clone(),
            action_voltages_v: d.action_voltages_v.clone(),
            table: self.policy_table(knn),
            metadata,
        }
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
struct CheckpointHeader {
    disc: Discretisation,
    metadata: Metadata,
    #[serde(default)]
    run: BTreeMap<String, String>,
    /// `SMAQTBL3`: how many `(state, action)` rows the body stores.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    stored_rows: Option<u64>,
}

/// A checkpoint's contents.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    /// The Q table with its grids.
    pub table: QTable,
    /// Provenance; `episodes` is how many were done.
    pub metadata: Metadata,
    /// The parameters of the run that wrote it, `flag → value` as the
    /// writer chose to record them (`sma learn` records every flag that
    /// shapes the run), so that a resume can refuse different ones.
    pub run: BTreeMap<String, String>,
}

/// Compression level of checkpoints: the fastest, since a checkpoint is
/// also written when a run is stopped. For the default run's table (32 MB
/// of stored rows) level 1 gives 4.8 MB in 0.23 s; DEFLATE's default level
/// 6 gives 3.8 MB in 1.4 s (measured on the development machine).
const CHECKPOINT_LEVEL: u32 = 1;

fn stored_rows(table: &QTable) -> (f32, Vec<bool>) {
    table.rows_to_store()
}

/// How many `(state, action)` rows a checkpoint of `table` stores: those
/// tried, and any other that no longer holds the initial value.
pub fn checkpoint_rows(table: &QTable) -> usize {
    stored_rows(table).1.iter().filter(|&&s| s).count()
}

/// The bytes of a checkpoint (see the module docs for the layout).
pub fn encode_checkpoint(
    table: &QTable,
    metadata: &Metadata,
    run: &BTreeMap<String, String>,
) -> Result<Vec<u8>, PolicyError> {
    let (initial, stored) = stored_rows(table);
    let n_stored = stored.iter().filter(|&&s| s).count();
    let header = CheckpointHeader {
        disc: table.disc.clone(),
        metadata: metadata.clone(),
        run: run.clone(),
        stored_rows: Some(n_stored as u64),
    };
    let failed = |e: String| PolicyError::Corrupt {
        path: "checkpoint".into(),
        message: e,
    };
    let json = serde_json::to_vec(&header).map_err(|e| failed(e.to_string()))?;
    let na = table.disc.action_voltages_v.len();
    let mut raw = Vec::with_capacity(
        4 + 2 * stored.len()
            + stored.len().div_ceil(8)
            + 4 * n_stored * table.disc.goal_nodes.len(),
    );
    raw.extend_from_slice(&initial.to_le_bytes());
    for n in table.tries() {
        raw.extend_from_slice(&n.to_le_bytes());
    }
    let mut bits = vec![0u8; stored.len().div_ceil(8)];
    for (r, _) in stored.iter().enumerate().filter(|(_, s)| **s) {
        bits[r / 8] |= 1 << (r % 8);
    }
    raw.extend_from_slice(&bits);
    for (r, _) in stored.iter().enumerate().filter(|(_, s)| **s) {
        for x in table.row(r / na, r % na) {
            raw.extend_from_slice(&x.to_le_bytes());
        }
    }
    let mut bytes = Vec::with_capacity(16 + json.len() + raw.len() / 4);
    bytes.extend_from_slice(CHECKPOINT_MAGIC);
    bytes.extend_from_slice(&(json.len() as u32).to_le_bytes());
    bytes.extend_from_slice(&json);
    let mut z =
        flate2::write::DeflateEncoder::new(bytes, flate2::Compression::new(CHECKPOINT_LEVEL));
    z.write_all(&raw).map_err(|e| failed(e.to_string()))?;
    let mut bytes = z.finish().map_err(|e| failed(e.to_string()))?;
    let crc = crate::image::crc32(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    Ok(bytes)
}

/// Writes the full Q table with its grids and metadata, atomically.
pub fn save_checkpoint(
    path: &Path,
    table: &QTable,
    metadata: &Metadata,
) -> Result<(), PolicyError> {
    let bytes = encode_checkpoint(table, metadata, &BTreeMap::new())
        .map_err(|e| corrupt(path, e.to_string()))?;
    write_atomic(path, &bytes)
}

/// Whether `path` starts like a checkpoint.
pub fn is_checkpoint(path: &Path) -> Result<bool, PolicyError> {
    let mut f = std::fs::File::open(path).map_err(|e| io(path, e))?;
    let mut magic = [0u8; 8];
    Ok(f.read_exact(&mut magic).is_ok()
        && [CHECKPOINT_MAGIC, CHECKPOINT_MAGIC_V2, CHECKPOINT_MAGIC_V1].contains(&&magic))
}

/// Reads a checkpoint.
pub fn load_checkpoint(path: &Path) -> Result<(QTable, Metadata), PolicyError> {
    let c = read_checkpoint(path)?;
    Ok((c.table, c.metadata))
}

/// Reads a checkpoint with the parameters of the run that wrote it.
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint, PolicyError> {
    let bytes = read_bounded(path, MAX_CHECKPOINT_BYTES)?;
    decode_checkpoint(&bytes, path)
}

/// Parses and checks checkpoint bytes (`SMAQTBL3`, or the older
/// `SMAQTBL2`); `path` names them in errors.
pub fn decode_checkpoint(bytes: &[u8], path: &Path) -> Result<Checkpoint, PolicyError> {
    if bytes.starts_with(CHECKPOINT_MAGIC_V1) {
        return Err(bad_checkpoint(
            path,
            "an SMAQTBL1 checkpoint of an older sma, which carries no CRC; it is not read \
             (learn again, or warm-start from its policy file with --init)",
        ));
    }
    let version = if bytes.starts_with(CHECKPOINT_MAGIC) {
        3
    } else if bytes.starts_with(CHECKPOINT_MAGIC_V2) {
        2
    } else {
        return Err(bad_checkpoint(
            path,
            "does not start with SMAQTBL3 (or SMAQTBL2)",
        ));
    };
    if bytes.len() < 16 {
        return Err(bad_checkpoint(path, "truncated header"));
    }
    let (bytes, crc) = bytes.split_at(bytes.len() - 4);
    let saved = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    let computed = crate::image::crc32(bytes);
    if saved != computed {
        return Err(bad_checkpoint(
            path,
            format!(
                "CRC-32 mismatch (stored {saved:#010x}, computed {computed:#010x}): \
                 the file is damaged or truncated"
            ),
        ));
    }
    let n = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
    let json = bytes
        .get(12..12usize.saturating_add(n))
        .ok_or_else(|| bad_checkpoint(path, "truncated header"))?;
    let header: CheckpointHeader =
        serde_json::from_slice(json).map_err(|e| bad_checkpoint(path, e.to_string()))?;
    let body = &bytes[12 + n..];
    let d = &header.disc;
    let (ns, na, ng) = (
        d.state_cells(),
        d.action_voltages_v.len(),
        d.goal_nodes.len(),
    );
    let rows = ns.checked_mul(na);
    let values = rows.and_then(|sa| sa.checked_mul(ng));
    let Some((rows, values)) = rows.zip(values).filter(|&(_, v)| {
        v.checked_mul(4)
            .is_some_and(|b| b as u64 <= MAX_CHECKPOINT_BYTES)
    }) else {
        return Err(bad_checkpoint(
            path,
            format!(
                "its grids need a Q table larger than the {} MiB a checkpoint may hold",
                MAX_CHECKPOINT_BYTES >> 20
            ),
        ));
    };
    let table = if version == 2 {
        decode_v2_body(body, header.disc, rows, values, path)?
    } else {
        decode_v3_body(body, header.disc, rows, header.stored_rows, path)?
    };
    Ok(Checkpoint {
        table,
        metadata: header.metadata,
        run: header.run,
    })
}

fn non_finite(path: &Path) -> PolicyError {
    bad_checkpoint(
        path,
        "Q table size does not match its grids, or holds non-finite values",
    )
}

/// `SMAQTBL2`: every value, then the try counts, uncompressed.
fn decode_v2_body(
    body: &[u8],
    disc: Discretisation,
    rows: usize,
    values: usize,
    path: &Path,
) -> Result<QTable, PolicyError> {
    let need = values * 4 + rows * 2;
    if need != body.len() {
        return Err(bad_checkpoint(
            path,
            format!("body has {} bytes, its grids need {need}", body.len()),
        ));
    }
    let (qb, tb) = body.split_at(4 * values);
    let q: Vec<f32> = qb
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let tries: Vec<u16> = tb
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect();
    QTable::from_parts(disc, &q, tries).ok_or_else(|| non_finite(path))
}

/// `SMAQTBL3`: the DEFLATE stream of the module docs.
fn decode_v3_body(
    body: &[u8],
    disc: Discretisation,
    rows: usize,
    stored_rows: Option<u64>,
    path: &Path,
) -> Result<QTable, PolicyError> {
    let ng = disc.goal_nodes.len();
    let mut z = flate2::read::DeflateDecoder::new(body);
    let mut read = |n: usize, what: &str| -> Result<Vec<u8>, PolicyError> {
        let mut buf = vec![0u8; n];
        z.read_exact(&mut buf).map_err(|e| {
            bad_checkpoint(
                path,
                format!("the compressed body ends early or is damaged ({what}: {e})"),
            )
        })?;
        Ok(buf)
    };
    let initial = read(4, "initial value")?;
    let initial = f32::from_le_bytes([initial[0], initial[1], initial[2], initial[3]]);
    let tries: Vec<u16> = read(2 * rows, "try counts")?
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect();
    let bits = read(rows.div_ceil(8), "row bitmap")?;
    let stored: Vec<usize> = (0..rows)
        .filter(|&r| bits[r / 8] & (1 << (r % 8)) != 0)
        .collect();
    if stored_rows != Some(stored.len() as u64) {
        return Err(bad_checkpoint(
            path,
            format!(
                "the header counts {} stored rows, the bitmap {}",
                stored_rows.map_or("no".into(), |n| n.to_string()),
                stored.len()
            ),
        ));
    }
    let q: Vec<f32> = read(4 * ng * stored.len(), "Q values")?
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let mut rest = [0u8; 1];
    if !matches!(z.read(&mut rest), Ok(0)) {
        return Err(bad_checkpoint(
            path,
            "the compressed body is longer than its grids need",
        ));
    }
    let rows_iter = stored
        .iter()
        .zip(q.chunks_exact(ng.max(1)))
        .map(|(&r, v)| (r, v));
    QTable::from_rows(disc, initial, tries, rows_iter).ok_or_else(|| non_finite(path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::{LearnConfig, Silent, learn};
    use crate::plant::{SensorNoise, SimulatedPlant};
    use crate::space::Space;
    use sma_model::{ModelConfig, TanhHysteresis};

    fn learned(episodes: u64) -> (QTable, Metadata) {
        let cfg = ModelConfig::default();
        let mut plant = SimulatedPlant::new(
            &cfg,
            TanhHysteresis::<16>::new(cfg.tanh, 21.0),
            15.0,
            SensorNoise::default(),
            4,
        )
        .expect("plant");
        let run = LearnConfig {
            episodes,
            ..LearnConfig::default()
        };
        let disc = Discretisation::new(Space::VoltageStrain, 2.8, (0.0, 0.033), 0.001, None);
        let mut table = QTable::new(disc, 0.95);
        learn(&mut plant, &mut table, &run, &mut Silent).expect("learns");
        let meta = Metadata {
            crate_version: "test".into(),
            seed: 4,
            tolerance_pct: 0.1,
            algorithm: run.algorithm,
            episodes,
            plant_actions: 0,
            hold_s: 15.0,
            model: cfg,
            goal_range: Some([crate::space::GOAL_RANGE.0, crate::space::GOAL_RANGE.1]),
            fast: None,
            sensing: None,
        };
        (table, meta)
    }

    fn with_crc(mut bytes: Vec<u8>) -> Vec<u8> {
        let crc = crate::image::crc32(&bytes);
        bytes.extend_from_slice(&crc.to_le_bytes());
        bytes
    }

    #[test]
    fn a_checkpoint_stores_the_tried_rows_exactly_and_no_more() {
        let (table, meta) = learned(300);
        let run: BTreeMap<String, String> = [("--seed".to_string(), "4".to_string())].into();
        let bytes = encode_checkpoint(&table, &meta, &run).expect("encodes");
        let back = decode_checkpoint(&bytes, Path::new("c.ckpt")).expect("decodes");
        assert!(back.table == table, "the round trip changed the table");
        assert_eq!((back.metadata, back.run), (meta, run));
        // Every value to the bit, and the greedy caches rebuilt alike.
        let d = &table.disc;
        let (ns, na, ng) = (
            d.state_cells(),
            d.action_voltages_v.len(),
            d.goal_nodes.len(),
        );
        for s in 0..ns {
            for g in 0..ng {
                assert_eq!(
                    back.table.value(s, g).to_bits(),
                    table.value(s, g).to_bits()
                );
            }
        }
        // As large as what was learned: the tried rows, not the grids.
        let tried = table.tries().iter().filter(|&&n| n > 0).count();
        assert!(
            tried > 0 && tried < ns * na / 10,
            "{tried} of {} rows",
            ns * na
        );
        assert_eq!(checkpoint_rows(&table), tried);
        let header = 12 + u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
        let raw = 4 + 2 * ns * na + (ns * na).div_ceil(8) + 4 * ng * tried;
        // DEFLATE never grows data by more than 5 bytes per 64 KiB block.
        let bound = header + raw + 5 * (raw / 65_535 + 1) + 4;
        let dense = header + 4 * ns * na * ng + 2 * ns * na + 4;
        assert!(bytes.len() <= bound, "{} > {bound}", bytes.len());
        assert!(bound * 5 < dense, "{bound} against {dense}");
    }

    #[test]
    fn an_older_checkpoint_is_read_and_a_damaged_one_refused() {
        let (table, meta) = learned(100);
        let path = Path::new("c.ckpt");
        // SMAQTBL2, written as the previous sma did.
        let header = CheckpointHeader {
            disc: table.disc.clone(),
            metadata: meta.clone(),
            run: BTreeMap::new(),
            stored_rows: None,
        };
        let json = serde_json::to_vec(&header).expect("json");
        let mut v2 = CHECKPOINT_MAGIC_V2.to_vec();
        v2.extend_from_slice(&(json.len() as u32).to_le_bytes());
        v2.extend_from_slice(&json);
        let d = &table.disc;
        for s in 0..d.state_cells() {
            for a in 0..d.action_voltages_v.len() {
                for x in table.row(s, a) {
                    v2.extend_from_slice(&x.to_le_bytes());
                }
            }
        }
        for n in table.tries() {
            v2.extend_from_slice(&n.to_le_bytes());
        }
        let v2 = with_crc(v2);
        let back = decode_checkpoint(&v2, path).expect("SMAQTBL2 is still read");
        assert!(back.table == table);
        // SMAQTBL1 is refused by name.
        let mut v1 = v2.clone();
        v1[..8].copy_from_slice(CHECKPOINT_MAGIC_V1);
        let e = decode_checkpoint(&v1, path).unwrap_err().to_string();
        assert!(e.contains("SMAQTBL1"), "{e}");
        // One flipped bit of the compressed body: the CRC.
        let good = encode_checkpoint(&table, &meta, &BTreeMap::new()).expect("encodes");
        let mut bad = good.clone();
        let mid = bad.len() - 100;
        bad[mid] ^= 0x10;
        let e = decode_checkpoint(&bad, path).unwrap_err().to_string();
        assert!(e.contains("c.ckpt") && e.contains("CRC"), "{e}");
        // A body cut short under a matching CRC: refused, not misread.
        let cut = with_crc(good[..good.len() - 4 - 200].to_vec());
        let e = decode_checkpoint(&cut, path).unwrap_err().to_string();
        assert!(e.contains("ends early or is damaged"), "{e}");
        // Grids larger than a checkpoint may describe: refused before any
        // allocation.
        let mut huge = table.disc.clone();
        huge.strain_nodes = vec![0.0; 1 << 20];
        let header = CheckpointHeader {
            disc: huge,
            metadata: meta,
            run: BTreeMap::new(),
            stored_rows: Some(0),
        };
        let json = serde_json::to_vec(&header).expect("json");
        let mut big = CHECKPOINT_MAGIC.to_vec();
        big.extend_from_slice(&(json.len() as u32).to_le_bytes());
        big.extend_from_slice(&json);
        let e = decode_checkpoint(&with_crc(big), path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("larger than"), "{e}");
    }
}

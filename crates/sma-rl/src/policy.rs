//! Policy files (JSON) and Q-table checkpoints (binary).
//!
//! A **policy file** holds what a controller needs and nothing more: the
//! grids, the action voltages, the greedy action per (state cell, goal cell)
//! and metadata (model parameters, seed, crate version, tolerance). It is
//! JSON, `"format": "sma-policy"`, `"version": 1`.
//!
//! A **checkpoint** holds the whole Q table, for resuming and warm starts:
//! the 8 bytes `SMAQTBL1`, a little-endian `u32` length and that many bytes of
//! JSON header (grids, metadata), then the Q values as little-endian `f32`,
//! `(state, action, goal)` row-major, then the try counts as little-endian
//! `u16`, `(state, action)` row-major.

use std::io::{Read, Write};
use std::path::Path;

use sma_model::ModelConfig;

use crate::learn::{Algorithm, QTable};
use crate::lookup::PolicyRef;
use crate::space::{Discretisation, Space};

/// The `format` field of a policy file.
pub const POLICY_FORMAT: &str = "sma-policy";
/// The policy file version this crate reads and writes.
pub const POLICY_VERSION: u32 = 1;
const CHECKPOINT_MAGIC: &[u8; 8] = b"SMAQTBL1";

/// Where a policy came from.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Metadata {
    /// Version of `sma-rl` that wrote the file.
    pub crate_version: String,
    /// Seed of the learning run.
    pub seed: u64,
    /// Goal tolerance it was learned for, percent strain.
    pub tolerance_pct: f64,
    /// The update rule.
    pub algorithm: Algorithm,
    /// Episodes learned.
    pub episodes: u64,
    /// Plant actions used.
    pub plant_actions: u64,
    /// Duration of one action, s.
    pub hold_s: f64,
    /// The model configuration of the plant it learned on.
    pub model: ModelConfig,
}

/// A policy table with its grids and metadata, as stored in a policy file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Policy {
    /// Always [`POLICY_FORMAT`].
    pub format: String,
    /// Always [`POLICY_VERSION`].
    pub version: u32,
    /// The learning space.
    pub space: Space,
    /// Strain nodes, fractions.
    pub strain_nodes: Vec<f64>,
    /// Second-dimension nodes (°C or V, per `space`).
    pub second_nodes: Vec<f64>,
    /// Whether the direction of the last move is a state dimension.
    pub directional: bool,
    /// Goal nodes, fractions.
    pub goal_nodes: Vec<f64>,
    /// Action voltages, V.
    pub action_voltages_v: Vec<f64>,
    /// Greedy action per (state cell, goal cell), row-major.
    pub table: Vec<u16>,
    /// Provenance.
    pub metadata: Metadata,
}

/// Why a policy or checkpoint file was refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PolicyError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Not valid JSON, or not a policy.
    #[error("{path}: not a policy file: {message}")]
    Corrupt {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// Another format or version.
    #[error(
        "{path}: format {format:?} version {version} is not {POLICY_FORMAT:?} version {POLICY_VERSION}"
    )]
    Version {
        /// The file.
        path: String,
        /// Its `format`.
        format: String,
        /// Its `version`.
        version: u32,
    },
}

fn io(path: &Path, source: std::io::Error) -> PolicyError {
    PolicyError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn corrupt(path: &Path, message: impl Into<String>) -> PolicyError {
    PolicyError::Corrupt {
        path: path.display().to_string(),
        message: message.into(),
    }
}

impl Policy {
    /// The greedy policy of `table`.
    pub fn from_table(table: &QTable, knn: usize, metadata: Metadata) -> Self {
        let d = &table.disc;
        Self {
            format: POLICY_FORMAT.into(),
            version: POLICY_VERSION,
            space: d.space,
            strain_nodes: d.strain_nodes.clone(),
            second_nodes: d.second_nodes.clone(),
            directional: d.directional,
            goal_nodes: d.goal_nodes.clone(),
            action_voltages_v: d.action_voltages_v.clone(),
            table: table.policy_table(knn),
            metadata,
        }
    }

    /// The table as the `no_std` lookup sees it.
    pub fn as_ref(&self) -> PolicyRef<'_> {
        PolicyRef::new(
            &self.strain_nodes,
            &self.second_nodes,
            self.directional,
            &self.goal_nodes,
            &self.action_voltages_v,
            &self.table,
        )
    }

    /// Writes the policy as JSON.
    pub fn save(&self, path: &Path) -> Result<(), PolicyError> {
        let text = serde_json::to_string(self).map_err(|e| corrupt(path, e.to_string()))?;
        std::fs::write(path, text + "\n").map_err(|e| io(path, e))
    }

    /// Reads and checks a policy file.
    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
        Self::parse(&text, path)
    }

    /// Parses and checks policy JSON; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, PolicyError> {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| corrupt(path, e.to_string()))?;
        let format = value
            .get("format")
            .and_then(|v| v.as_str())
            .unwrap_or("")
            .to_string();
        let version = value.get("version").and_then(|v| v.as_u64()).unwrap_or(0) as u32;
        if format != POLICY_FORMAT || version != POLICY_VERSION {
            return Err(PolicyError::Version {
                path: path.display().to_string(),
                format,
                version,
            });
        }
        let policy: Policy =
            serde_json::from_value(value).map_err(|e| corrupt(path, e.to_string()))?;
        policy.check(path)?;
        Ok(policy)
    }

    fn check(&self, path: &Path) -> Result<(), PolicyError> {
        let sorted =
            |v: &[f64]| v.windows(2).all(|w| w[0] < w[1]) && v.iter().all(|x| x.is_finite());
        for (name, grid) in [
            ("strain_nodes", &self.strain_nodes),
            ("second_nodes", &self.second_nodes),
            ("goal_nodes", &self.goal_nodes),
        ] {
            if grid.is_empty() || !sorted(grid) {
                return Err(corrupt(
                    path,
                    format!("{name} must be finite, ascending and not empty"),
                ));
            }
        }
        let v_max = self.metadata.model.supply.max_voltage_v;
        if let Some(v) = self
            .action_voltages_v
            .iter()
            .find(|v| !(v.is_finite() && (0.0..=v_max).contains(*v)))
        {
            return Err(corrupt(
                path,
                format!("action voltage {v} V is outside 0–{v_max} V"),
            ));
        }
        if !self.as_ref().is_consistent() {
            return Err(corrupt(
                path,
                format!(
                    "table has {} entries, the grids need {} with action indices below {}",
                    self.table.len(),
                    self.as_ref().state_cells() * self.goal_nodes.len(),
                    self.action_voltages_v.len()
                ),
            ));
        }
        Ok(())
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
struct CheckpointHeader {
    disc: Discretisation,
    metadata: Metadata,
}

/// Writes the full Q table with its grids and metadata.
pub fn save_checkpoint(
    path: &Path,
    table: &QTable,
    metadata: &Metadata,
) -> Result<(), PolicyError> {
    let header = CheckpointHeader {
        disc: table.disc.clone(),
        metadata: metadata.clone(),
    };
    let json = serde_json::to_vec(&header).map_err(|e| corrupt(path, e.to_string()))?;
    let mut bytes = Vec::with_capacity(12 + json.len() + 4 * table.q.len());
    bytes.extend_from_slice(CHECKPOINT_MAGIC);
    bytes.extend_from_slice(&(json.len() as u32).to_le_bytes());
    bytes.extend_from_slice(&json);
    for q in &table.q {
        bytes.extend_from_slice(&q.to_le_bytes());
    }
    for n in &table.tries {
        bytes.extend_from_slice(&n.to_le_bytes());
    }
    let tmp = path.with_extension("partial");
    let mut f = std::fs::File::create(&tmp).map_err(|e| io(&tmp, e))?;
    f.write_all(&bytes).map_err(|e| io(&tmp, e))?;
    f.sync_all().map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

/// Whether `path` starts like a checkpoint.
pub fn is_checkpoint(path: &Path) -> Result<bool, PolicyError> {
    let mut f = std::fs::File::open(path).map_err(|e| io(path, e))?;
    let mut magic = [0u8; 8];
    Ok(f.read_exact(&mut magic).is_ok() && &magic == CHECKPOINT_MAGIC)
}

/// Reads a checkpoint.
pub fn load_checkpoint(path: &Path) -> Result<(QTable, Metadata), PolicyError> {
    let bytes = std::fs::read(path).map_err(|e| io(path, e))?;
    if bytes.len() < 12 || &bytes[..8] != CHECKPOINT_MAGIC {
        return Err(corrupt(path, "does not start with SMAQTBL1"));
    }
    let n = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
    let json = bytes
        .get(12..12 + n)
        .ok_or_else(|| corrupt(path, "truncated header"))?;
    let header: CheckpointHeader =
        serde_json::from_slice(json).map_err(|e| corrupt(path, e.to_string()))?;
    let body = &bytes[12 + n..];
    let d = &header.disc;
    let (ns, na, ng) = (
        d.state_cells(),
        d.action_voltages_v.len(),
        d.goal_nodes.len(),
    );
    if body.len() != 4 * ns * na * ng + 2 * ns * na {
        return Err(corrupt(
            path,
            format!(
                "body has {} bytes, its grids need {}",
                body.len(),
                4 * ns * na * ng + 2 * ns * na
            ),
        ));
    }
    let (qb, tb) = body.split_at(4 * ns * na * ng);
    let q: Vec<f32> = qb
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let tries: Vec<u16> = tb
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect();
    let table = QTable::from_parts(header.disc, q, tries).ok_or_else(|| {
        corrupt(
            path,
            "Q table size does not match its grids, or holds non-finite values",
        )
    })?;
    Ok((table, header.metadata))
}

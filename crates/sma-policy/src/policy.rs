//! Policy files (JSON): what a controller needs and nothing more.
//!
//! A **policy file** holds the grids, the action voltages, the greedy
//! action per (state cell, goal cell) and metadata (model parameters, seed,
//! crate version, tolerance). It is JSON, `"format": "sma-policy"`,
//! `"version": 1`. [`Policy::parse`] checks it with the same rules as the
//! binary image ([`crate::layout`]), so that every policy file that loads
//! also encodes to an image a device accepts ([`crate::image::encode`]).
//!
//! [`Policy::save`] writes atomically (a unique temporary file in the same
//! directory, synced, renamed over the target); the `sma` command writes
//! the bytes of [`Policy::to_json`] through its own atomic-write helper.

use std::io::{Read, Write};
use std::path::Path;

use sma_model::ModelConfig;

use crate::layout::{self, Header};
use crate::lookup::PolicyRef;
use crate::{GOAL_RANGE, Space};

/// The `format` field of a policy file.
pub const POLICY_FORMAT: &str = "sma-policy";
/// The policy file version this crate reads and writes.
pub const POLICY_VERSION: u32 = 1;

/// The update rule for the pursued goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// On-policy Sarsa (Eq. 6).
    #[default]
    Sarsa,
    /// Off-policy Q-learning (Eq. 4).
    QLearning,
}

impl Algorithm {
    /// `"sarsa"` or `"q-learning"`.
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Sarsa => "sarsa",
            Algorithm::QLearning => "q-learning",
        }
    }
}

/// Where a policy came from.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Metadata {
    /// Version of the `sma` crates that wrote the file.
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
    /// The goal range it was learned for, `[low, high]`, fractions (like
    /// the goal nodes): the default 0.1–3.2 %, narrowed to what the wire
    /// reaches on both branches ((`sma_rl::goals`)); `sma test` draws its
    /// random cases in it. Absent in files of an older `sma` (then the
    /// default range is meant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_range: Option<[f64; 2]>,
    /// Fast moves ([`crate::pulse`]): each action forces the wire to the
    /// chosen voltage's steady state and holds it for the dwell. Absent for
    /// a policy of plain holds of [`hold_s`](Metadata#structfield.hold_s)
    /// each (the thesis' 15 s actions, `sma learn --hold 15`, and every
    /// file of an older `sma`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fast: Option<crate::pulse::Fast>,
    /// The map from the wire's resistance to its strain that `sma adapt
    /// --sensor resistance…` calibrated on the rig (docs/self-sensing.md):
    /// what `--sensor resistance…` closes the loop on. Absent for a policy
    /// of a position sensor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensing: Option<SensingMap>,
}

/// How a resistance-to-strain map was calibrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Calibration {
    /// From a record in which a position sensor measured the strain
    /// beside the resistance (least squares).
    Position,
    /// From two known strains of the wire at rest: cold and relaxed, hot
    /// and fully contracted.
    TwoPoint,
}

/// A calibrated resistance-to-strain map, as a policy carries it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensingMap {
    /// The sensor it reads (`resistance` or `resistance+temperature`).
    pub sensor: sma_model::Sensor,
    /// How it was calibrated.
    pub calibration: Calibration,
    /// The map.
    pub estimator: sma_model::StrainEstimator,
    /// Root-mean-square residual over its calibration record, percent
    /// strain (`null` for two points, which it meets exactly).
    pub rms_pct: Option<f64>,
    /// The estimate's own RMS error against the true strain, percent
    /// strain: [`rms_pct`](Self::rms_pct) without the noise of the position
    /// sensor it was calibrated against
    /// ([`sma_model::sensing::fit::estimate_error`]). Absent for two points
    /// and in maps of an older `sma` (then the RMS residual stands for it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_pct: Option<f64>,
    /// Points of the calibration record.
    pub points: usize,
}

impl SensingMap {
    /// How far inside a tolerance a controller aims with this map's
    /// estimate, fraction: three times the estimate's own RMS error
    /// ([`error_pct`](Self::error_pct); the calibration's RMS residual,
    /// which also holds the position sensor's noise, where a map has no
    /// such figure), 0.02 % strain for a map of two points. The position
    /// sensor's noise is not the estimate's: a guard of three times the
    /// residual asked the loop for a band 0.018 % narrower than the
    /// tolerance on the Flexinol preset, where 0.013 % covers the estimate
    /// (docs/self-sensing.md).
    pub fn guard(&self) -> f64 {
        self.error_pct
            .or(self.rms_pct)
            .map_or(2e-4, |e| 3.0 * e / 100.0)
    }
}

impl Metadata {
    /// The tolerance it was learned for, ± fraction: the one conversion of
    /// the file's percent.
    pub fn tolerance(&self) -> f64 {
        self.tolerance_pct / 100.0
    }

    /// The [`goal_range`](Metadata#structfield.goal_range), or the default
    /// [`GOAL_RANGE`] for a file without one.
    pub fn learned_goal_range(&self) -> (f64, f64) {
        self.goal_range.map_or(GOAL_RANGE, |[lo, hi]| (lo, hi))
    }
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
    /// Not a usable checkpoint: damaged (CRC), truncated or of another format.
    #[error("{path}: not a usable checkpoint: {message}")]
    Checkpoint {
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

/// [`PolicyError::Io`] for `path`.
pub fn io(path: &Path, source: std::io::Error) -> PolicyError {
    PolicyError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// [`PolicyError::Checkpoint`] for `path`.
pub fn bad_checkpoint(path: &Path, message: impl Into<String>) -> PolicyError {
    PolicyError::Checkpoint {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// [`PolicyError::Corrupt`] for `path`.
pub fn corrupt(path: &Path, message: impl Into<String>) -> PolicyError {
    PolicyError::Corrupt {
        path: path.display().to_string(),
        message: message.into(),
    }
}

impl Policy {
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

    /// The policy file's text: one line of JSON and a newline.
    pub fn to_json(&self) -> Result<String, PolicyError> {
        let text = serde_json::to_string(self).map_err(|e| PolicyError::Corrupt {
            path: "policy".into(),
            message: e.to_string(),
        })?;
        Ok(text + "\n")
    }

    /// Writes the policy as JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<(), PolicyError> {
        write_atomic(path, self.to_json()?.as_bytes())
    }

    /// Reads and checks a policy file (at most [`MAX_POLICY_BYTES`]).
    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let bytes = read_bounded(path, MAX_POLICY_BYTES)?;
        let text = String::from_utf8(bytes).map_err(|e| corrupt(path, e.to_string()))?;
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

    /// The values beside the grids, as [`layout::check`] sees them.
    pub fn header(&self) -> Header {
        Header {
            tolerance: self.metadata.tolerance(),
            hold_s: self.metadata.hold_s,
            max_voltage_v: self.metadata.model.supply.max_voltage_v,
        }
    }

    /// Checks the table with the rules every table obeys ([`layout::check`],
    /// the same as a device's) and the metadata a policy file adds.
    pub fn check(&self, path: &Path) -> Result<(), PolicyError> {
        layout::check(&self.as_ref(), &self.header()).map_err(|e| corrupt(path, e.to_string()))?;
        // The model it was learned on is one a config file could give (its
        // image carries it to a device, which checks it the same way).
        self.metadata
            .model
            .validate()
            .map_err(|e| corrupt(path, format!("metadata.model: {e}")))?;
        if let Some([lo, hi]) = self.metadata.goal_range {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(corrupt(
                    path,
                    format!("metadata.goal_range [{lo}, {hi}] must be finite and ascending"),
                ));
            }
        }
        if let Some(fast) = &self.metadata.fast {
            if !fast.is_valid() {
                return Err(corrupt(
                    path,
                    format!(
                        "metadata.fast: tau_s {:?} s and dwell_s {:?} s must both be finite, positive \
                         and at most {} s",
                        fast.tau_s,
                        fast.dwell_s,
                        layout::MAX_PERIOD_S
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Largest policy file read, bytes (256 MiB; the default resolution's is
/// a few MB): `--policy /dev/zero` fails at once instead of filling memory.
pub const MAX_POLICY_BYTES: u64 = 256 << 20;

/// At most `limit` bytes of `path`; a longer (or endless) file is an error
/// naming the limit.
pub fn read_bounded(path: &Path, limit: u64) -> Result<Vec<u8>, PolicyError> {
    let f = std::fs::File::open(path).map_err(|e| io(path, e))?;
    let mut bytes = Vec::new();
    f.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| io(path, e))?;
    if bytes.len() as u64 > limit {
        return Err(io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!(
                    "larger than the {} MiB this file may be; refused",
                    limit >> 20
                ),
            ),
        ));
    }
    Ok(bytes)
}

/// Writes `bytes` to `path` through a temporary file with a unique name in
/// the same directory (created exclusively, so it never touches another
/// file), synced, then renamed over `path`: a crash leaves the old file or
/// the new one, never a partial one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PolicyError> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let mut attempt = 0u32;
    let (tmp, mut f) = loop {
        let tmp = dir.join(format!(
            ".{name}.{}-{nanos:x}-{attempt}.tmp",
            std::process::id()
        ));
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
        {
            Ok(f) => break (tmp, f),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && attempt < 100 => {
                attempt += 1;
            }
            Err(e) => return Err(io(&tmp, e)),
        }
    };
    let result = f
        .write_all(bytes)
        .and_then(|()| f.sync_all())
        .and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(path, e));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{Calibration, SensingMap};
    use sma_model::{EstimatorInput, Sensor, StrainEstimator};

    fn map(rms_pct: Option<f64>, error_pct: Option<f64>) -> SensingMap {
        let c = [0.02, -0.2, 0.0, 0.0, 0.0, 0.0];
        SensingMap {
            sensor: Sensor::ResistanceTemperature,
            calibration: Calibration::Position,
            estimator: StrainEstimator {
                input: EstimatorInput::Thermocouple,
                reference_ohm: 2.4,
                tc_per_c: 0.0,
                ambient_c: 21.0,
                conductance_w_per_k: 0.04,
                heating: c,
                cooling: c,
                rest_strain: None,
                knots: None,
            },
            rms_pct,
            error_pct,
            points: 473,
        }
    }

    #[test]
    fn the_guard_is_three_times_the_estimates_own_error() {
        // The residual 0.006 % holds the position sensor's 0.005 %; the
        // estimate's own error is 0.003 %: a guard of 0.009 %, not 0.018 %.
        let g = map(Some(0.006), Some(0.003)).guard();
        assert!((g - 9e-5).abs() < 1e-12, "{g}");
        // A map of an older `sma`, without the figure: the residual's.
        let g = map(Some(0.006), None).guard();
        assert!((g - 1.8e-4).abs() < 1e-12, "{g}");
        assert_eq!(map(None, None).guard(), 2e-4);
    }
}

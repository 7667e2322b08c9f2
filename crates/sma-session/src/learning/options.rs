//! A session's options with their ranges and defaults, checked once for
//! every front-end.

use sma_model::ModelConfig;
use sma_rl::learn::{Algorithm, LearnConfig, Schedule, Start};
use sma_rl::space::{GOAL_RANGE, Space};

use super::{Param, SetupError};

/// Most evaluation cases of one run: each is kept in memory for the report.
pub const MAX_CASES: usize = 1_000_000;

/// Episodes a session learns unless told: a million on a simulated wire
/// (seconds), the thesis' hundred on a device (hours).
pub fn default_episodes(device: bool) -> u64 {
    if device { 100 } else { 1_000_000 }
}

/// Evaluation cases a session runs unless told: 500 simulated, 20 on a
/// device.
pub fn default_cases(device: bool) -> usize {
    if device { 20 } else { 500 }
}

/// The Q value every entry starts with: optimistic, halfway between a
/// step's reward (`−1`… `1`) discounted once and the goal's `1`, so that
/// untried actions are tried. One place, in `f64`, rounded once.
pub fn optimistic_value(gamma: f64) -> f32 {
    ((1.0 + gamma) / 2.0) as f32
}

/// A tolerance in percent strain, checked, as a fraction.
pub fn tolerance(pct: f64) -> Result<f64, SetupError> {
    if pct.is_finite() && pct > 0.0 && pct < 3.3 {
        Ok(pct / 100.0)
    } else {
        Err(SetupError::range(
            Param::Tolerance,
            pct,
            "must be above 0 and below 3.3 % strain",
        ))
    }
}

/// Strains in percent, checked against `range` (fractions), as fractions.
pub fn strains(param: Param, pct: &[f64], range: (f64, f64)) -> Result<Vec<f64>, SetupError> {
    pct.iter()
        .enumerate()
        .map(|(i, &p)| {
            let s = p / 100.0;
            if p.is_finite() && s >= range.0 && s <= range.1 {
                Ok(s)
            } else {
                Err(SetupError::range(
                    param,
                    format!("value {} ({p} %)", i + 1),
                    format!(
                        "outside the range {}–{} % strain",
                        // Percent without binary noise (3.3, not 3.3000000000000003).
                        (range.0 * 1e8).round() / 1e6,
                        (range.1 * 1e8).round() / 1e6
                    ),
                ))
            }
        })
        .collect()
}

/// The duration of one action, checked.
pub fn hold(hold_s: f64) -> Result<f64, SetupError> {
    use sma_policy::layout::MAX_PERIOD_S;
    if hold_s.is_finite() && hold_s > 0.0 && hold_s <= MAX_PERIOD_S {
        Ok(hold_s)
    } else {
        Err(SetupError::range(
            Param::Hold,
            hold_s,
            format!(
                "must be a positive number of seconds, at most {MAX_PERIOD_S} (the longest action a policy table holds)"
            ),
        ))
    }
}

/// A number of evaluation cases, checked (`zero_ok`: 0 means none).
pub fn cases(n: usize, zero_ok: bool) -> Result<usize, SetupError> {
    if n <= MAX_CASES && (zero_ok || n > 0) {
        Ok(n)
    } else {
        let lo = if zero_ok { "0 (none)" } else { "1" };
        Err(SetupError::range(
            Param::Cases,
            n,
            format!("must be {lo} to {MAX_CASES}"),
        ))
    }
}

/// What a learning session is asked to do, as the user gave it (strains
/// and tolerance in percent).
#[derive(Debug, Clone, PartialEq)]
pub struct LearnOptions {
    /// Episodes.
    pub episodes: u64,
    /// Actions after which an episode gives up.
    pub max_actions: u32,
    /// Goal tolerance, ± % strain.
    pub tolerance_pct: f64,
    /// Goals, % strain, pursued in turn; `None`: any goal in the range.
    pub goals_pct: Option<Vec<f64>>,
    /// The learning space.
    pub space: Space,
    /// The update rule.
    pub algorithm: Algorithm,
    /// Seed of every random choice.
    pub seed: u64,
    /// Step size η, in (0, 1].
    pub eta: f64,
    /// Discount γ, in (0, 1).
    pub gamma: f64,
    /// The ε schedule.
    pub schedule: Schedule,
    /// How episodes start.
    pub start: Start,
    /// Neighbours averaged along strain when exporting the table.
    pub knn: usize,
    /// Duration of one plain action, s (the thesis' 15 s): every action
    /// without `fast`, and a saturating hold's limit with it.
    pub hold_s: f64,
    /// Fast moves ([`sma_rl::pulse`]): each action forces the wire to the
    /// chosen voltage's steady state, then holds it for `dwell_s`. The
    /// default; `false` for the thesis' plain holds (`sma learn --hold S`).
    pub fast: bool,
    /// The dwell of a fast move, s; `None`: 0.55 of the wire's thermal time
    /// constant ([`sma_rl::pulse::Fast::for_tau`]).
    pub dwell_s: Option<f64>,
}

impl LearnOptions {
    /// The defaults: `sma learn` without flags, on a simulated wire
    /// (`device = false`) or a device.
    pub fn defaults(device: bool) -> Self {
        let run = LearnConfig::default();
        Self {
            episodes: default_episodes(device),
            max_actions: run.max_actions,
            tolerance_pct: 0.05,
            goals_pct: None,
            space: Space::VoltageStrain,
            algorithm: run.algorithm,
            seed: run.seed,
            eta: run.eta,
            gamma: run.gamma,
            schedule: run.schedule,
            start: run.start,
            knn: 1,
            hold_s: 15.0,
            fast: true,
            dwell_s: None,
        }
    }

    /// The fast moves' parameters on the wire of `cfg` (its thermal time
    /// constant), `None` for plain holds.
    pub fn fast_moves(&self, cfg: &ModelConfig) -> Option<sma_rl::pulse::Fast> {
        self.fast.then(|| {
            let mut f = sma_rl::pulse::Fast::for_tau(cfg.wire.thermal().time_constant_s());
            if let Some(d) = self.dwell_s {
                f.dwell_s = d;
            }
            f
        })
    }

    /// The learner's configuration, every value checked.
    pub fn config(&self) -> Result<LearnConfig, SetupError> {
        let tolerance = tolerance(self.tolerance_pct)?;
        if self.episodes == 0 {
            return Err(SetupError::range(Param::Episodes, 0, "must be at least 1"));
        }
        if self.max_actions == 0 {
            return Err(SetupError::range(
                Param::MaxActions,
                0,
                "must be at least 1",
            ));
        }
        if !(self.eta > 0.0 && self.eta <= 1.0) {
            return Err(SetupError::range(Param::Eta, self.eta, "must be in (0, 1]"));
        }
        if !(self.gamma > 0.0 && self.gamma < 1.0) {
            return Err(SetupError::range(
                Param::Gamma,
                self.gamma,
                "must be in (0, 1)",
            ));
        }
        if self.knn == 0 {
            return Err(SetupError::range(Param::Knn, 0, "must be at least 1"));
        }
        hold(self.hold_s)?;
        if let Some(d) = self.dwell_s {
            if !(d.is_finite() && d > 0.0 && d <= self.hold_s) {
                return Err(SetupError::range(
                    Param::Dwell,
                    d,
                    format!(
                        "must be a positive number of seconds, at most the action period ({} s)",
                        self.hold_s
                    ),
                ));
            }
            if !self.fast {
                return Err(SetupError::range(
                    Param::Dwell,
                    d,
                    "is the dwell of a fast move; plain holds have none",
                ));
            }
        }
        let goals = self
            .goals_pct
            .as_deref()
            .map(|g| strains(Param::Goals, g, GOAL_RANGE))
            .transpose()?;
        Ok(LearnConfig {
            algorithm: self.algorithm,
            episodes: self.episodes,
            max_actions: self.max_actions,
            tolerance,
            eta: self.eta,
            gamma: self.gamma,
            schedule: self.schedule.clone(),
            seed: self.seed,
            goals,
            start: self.start,
            knn: self.knn,
            done: 0,
            fast: None,
        })
    }
}

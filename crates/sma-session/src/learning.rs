//! A learning session, set up and checked once for every front-end: the
//! options with their ranges, the goal range the wire reaches, the grids,
//! the starting table (fresh, warm-started from a policy, or resumed from
//! a checkpoint), the policy and its metadata, and the held-out cases.

use std::collections::BTreeMap;
use std::path::Path;

use sma_model::ModelConfig;
use sma_policy::{Metadata, Policy, PolicyError};
use sma_rl::eval::Case;
use sma_rl::goals::{GoalError, GoalRange};
use sma_rl::learn::{Algorithm, LearnConfig, LearnOutcome, Observer, QTable, Schedule, Start};
use sma_rl::plant::{Branch, Plant};
use sma_rl::policy::{is_checkpoint, load_checkpoint, read_checkpoint};
use sma_rl::space::{Discretisation, GOAL_RANGE, Space};

/// A parameter of a session, with the names the front-ends give it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Param {
    /// Episodes to learn.
    Episodes,
    /// Actions after which an episode (or a case) gives up.
    MaxActions,
    /// Goal tolerance, ± % strain.
    Tolerance,
    /// Goals, % strain.
    Goals,
    /// Initial strains, % strain.
    Initial,
    /// One goal, % strain.
    Goal,
    /// Step size η.
    Eta,
    /// Discount γ.
    Gamma,
    /// The ε schedule.
    Schedule,
    /// Neighbours averaged along strain when the table is exported.
    Knn,
    /// Duration of one action, s.
    Hold,
    /// The dwell of a fast move, s.
    Dwell,
    /// Evaluation cases.
    Cases,
    /// A policy or checkpoint to start from.
    Init,
    /// A checkpoint to resume.
    Resume,
    /// The learned policy a test runs.
    Policy,
    /// The history of each initial state of a test.
    Branch,
    /// The PID baseline's own period, s.
    Period,
    /// A stream's rate, samples per device second.
    Rate,
}

impl Param {
    /// The `sma` flag.
    pub fn flag(self) -> &'static str {
        match self {
            Param::Episodes => "--episodes",
            Param::MaxActions => "--max-actions",
            Param::Tolerance => "--tolerance",
            Param::Goals => "--goals",
            Param::Initial => "--initial",
            Param::Goal => "--goal",
            Param::Eta => "--eta",
            Param::Gamma => "--gamma",
            Param::Schedule => "--schedule",
            Param::Knn => "--knn",
            Param::Hold => "--hold",
            Param::Dwell => "--dwell",
            Param::Cases => "--cases",
            Param::Init => "--init",
            Param::Resume => "--resume",
            Param::Policy => "--policy",
            Param::Branch => "--initial-branch",
            Param::Period => "--period",
            Param::Rate => "--rate",
        }
    }

    /// The Python keyword argument.
    pub fn keyword(self) -> &'static str {
        match self {
            Param::Episodes => "episodes",
            Param::MaxActions => "max_actions",
            Param::Tolerance => "tolerance_pct",
            Param::Goals => "goals_pct",
            Param::Initial => "initial_pct",
            Param::Goal => "goal_pct",
            Param::Eta => "eta",
            Param::Gamma => "gamma",
            Param::Schedule => "schedule",
            Param::Knn => "knn",
            Param::Hold => "hold_s",
            Param::Dwell => "dwell_s",
            Param::Cases => "cases",
            Param::Init => "init",
            Param::Resume => "resume",
            Param::Policy => "policy",
            Param::Branch => "branch",
            Param::Period => "period_s",
            Param::Rate => "rate_hz",
        }
    }
}

/// Why a session was refused before it ran. Each names the parameter and
/// its value; [`SetupError::message`] words it for a front-end.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SetupError {
    /// A value out of its range.
    #[error("{} {value}: {reason}", .param.flag())]
    Range {
        /// Which parameter.
        param: Param,
        /// Its value, as given.
        value: String,
        /// What it must be.
        reason: String,
    },
    /// Goals or initial strains the wire does not reach, or a wire that
    /// reaches no strain on both branches.
    #[error("{}", goal_message(.0, Param::flag))]
    Goals(GoalError),
    /// A policy or checkpoint to start from that cannot be used.
    #[error("{}: {source}", .param.flag())]
    File {
        /// `Init` or `Resume`.
        param: Param,
        /// Why.
        source: PolicyError,
    },
    /// A policy or checkpoint that does not fit this run.
    #[error("{} {path}: {reason}", .param.flag())]
    Mismatch {
        /// `Init` or `Resume`.
        param: Param,
        /// The file.
        path: String,
        /// What differs.
        reason: String,
    },
}

fn goal_message(e: &GoalError, name: fn(Param) -> &'static str) -> String {
    match e {
        GoalError::Unreachable { list, .. } => {
            let param = if *list == "initial" {
                Param::Initial
            } else {
                Param::Goals
            };
            format!("{}: {e}", name(param))
        }
        _ => e.to_string(),
    }
}

impl SetupError {
    /// The message with the parameter named by `name` (for example
    /// [`Param::keyword`] in Python; `Display` uses [`Param::flag`]).
    pub fn message(&self, name: fn(Param) -> &'static str) -> String {
        match self {
            SetupError::Range {
                param,
                value,
                reason,
            } => format!("{} {value}: {reason}", name(*param)),
            SetupError::Goals(e) => goal_message(e, name),
            SetupError::File { param, source } => format!("{}: {source}", name(*param)),
            SetupError::Mismatch {
                param,
                path,
                reason,
            } => format!("{} {path}: {reason}", name(*param)),
        }
    }

    fn range(param: Param, value: impl ToString, reason: impl Into<String>) -> Self {
        SetupError::Range {
            param,
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

impl From<GoalError> for SetupError {
    fn from(e: GoalError) -> Self {
        SetupError::Goals(e)
    }
}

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
    if hold_s.is_finite() && hold_s > 0.0 {
        Ok(hold_s)
    } else {
        Err(SetupError::range(
            Param::Hold,
            hold_s,
            "must be a positive number of seconds",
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

/// A learning session, checked and ready to run.
#[derive(Debug, Clone)]
pub struct Learning {
    /// What was asked.
    pub options: LearnOptions,
    /// The learner's configuration (`done` and `episodes` count what is
    /// left after a resume).
    pub run: LearnConfig,
    /// The goals, within what the wire reaches.
    pub goal_range: GoalRange,
    /// The Q table learning starts from.
    pub table: QTable,
}

impl Learning {
    /// Checks `options` and sets up the grids over the goals the wire of
    /// `cfg` reaches on both branches (`reachable`, from
    /// [`crate::plant::reachable`]; `None` for a device, which does not
    /// say), with a fresh table.
    pub fn new(
        cfg: &ModelConfig,
        options: LearnOptions,
        reachable: Option<(f64, f64)>,
    ) -> Result<Self, SetupError> {
        let mut run = options.config()?;
        run.fast = options.fast_moves(cfg);
        let goal_range = GoalRange::new(GOAL_RANGE, reachable)?;
        let disc = goal_range.grids(
            options.space,
            cfg.supply.max_voltage_v,
            (cfg.preisach.strain_min, cfg.preisach.strain_max),
            run.tolerance,
            run.goals.as_deref(),
        )?;
        let table = QTable::new(disc, optimistic_value(options.gamma));
        Ok(Self {
            options,
            run,
            goal_range,
            table,
        })
    }

    /// The grids.
    pub fn grids(&self) -> &Discretisation {
        &self.table.disc
    }

    /// Starts from a learned policy (JSON) or a checkpoint instead of a
    /// fresh table: a checkpoint must have this run's grids; a policy this
    /// run's space, and seeds the table just above the optimistic value.
    pub fn warm_start(&mut self, path: &Path) -> Result<(), SetupError> {
        let file = |source| SetupError::File {
            param: Param::Init,
            source,
        };
        let mismatch = |reason: String| SetupError::Mismatch {
            param: Param::Init,
            path: path.display().to_string(),
            reason,
        };
        let disc = &self.table.disc;
        let optimistic = optimistic_value(self.options.gamma);
        if is_checkpoint(path).map_err(file)? {
            let (table, _) = load_checkpoint(path).map_err(file)?;
            if table.disc != *disc {
                return Err(mismatch(format!(
                    "the checkpoint's grids (space {}, {} goals, {} actions) differ from this \
                     run's (space {}, {} goals, {} actions)",
                    table.disc.space.name(),
                    table.disc.goal_nodes.len(),
                    table.disc.action_voltages_v.len(),
                    disc.space.name(),
                    disc.goal_nodes.len(),
                    disc.action_voltages_v.len()
                )));
            }
            self.table = table;
        } else {
            let policy = Policy::load(path).map_err(file)?;
            if policy.space != disc.space {
                return Err(mismatch(format!(
                    "policy is for space {}, this run is {}",
                    policy.space.name(),
                    disc.space.name()
                )));
            }
            let mut table = QTable::new(disc.clone(), optimistic);
            table.warm_start(&policy.as_ref(), optimistic + 0.01);
            self.table = table;
        }
        Ok(())
    }

    /// Continues an interrupted run from its checkpoint: `run_params` are
    /// the parameters of this run as the front-end records them (its flags);
    /// each must equal the checkpoint's (`episodes` excepted: a resume may
    /// extend a run), as must the model and the grids. What is left of the
    /// episodes is run.
    pub fn resume(
        &mut self,
        cfg: &ModelConfig,
        path: &Path,
        run_params: &BTreeMap<String, String>,
        episodes_key: &str,
    ) -> Result<(), SetupError> {
        let mismatch = |reason: String| SetupError::Mismatch {
            param: Param::Resume,
            path: path.display().to_string(),
            reason,
        };
        let ck = read_checkpoint(path).map_err(|source| SetupError::File {
            param: Param::Resume,
            source,
        })?;
        for (key, value) in run_params {
            if key == episodes_key {
                continue;
            }
            match ck.run.get(key) {
                Some(was) if was == value => {}
                Some(was) => {
                    return Err(mismatch(format!(
                        "{key} {value} differs from the checkpoint's {key} {was}; a resume takes \
                         the parameters of the run it continues"
                    )));
                }
                None => {
                    return Err(mismatch(format!(
                        "the checkpoint does not record {key}; only a checkpoint written by \
                         `sma learn` can be resumed"
                    )));
                }
            }
        }
        if ck.metadata.model != *cfg {
            return Err(mismatch(
                "the model configuration (--config) differs from the one the checkpoint was \
                 learned on"
                    .into(),
            ));
        }
        if ck.table.disc != self.table.disc {
            return Err(mismatch(
                "the checkpoint was learned with other grids (space, goals or tolerance) than \
                 these parameters give"
                    .into(),
            ));
        }
        let episodes = self.options.episodes;
        if ck.metadata.episodes >= episodes {
            return Err(mismatch(format!(
                "the checkpoint already holds {} episodes, {episodes_key} {episodes} leaves none \
                 to run (give more episodes to learn more)",
                ck.metadata.episodes
            )));
        }
        self.run.done = ck.metadata.episodes;
        self.run.episodes = episodes - ck.metadata.episodes;
        self.table = ck.table;
        Ok(())
    }

    /// Runs the learner on `plant` (see `sma_rl::learn::learn_until`): what
    /// was learned stays in [`Learning::table`] whatever ended the run.
    pub fn run<P: Plant>(
        &mut self,
        plant: &mut P,
        observer: &mut dyn Observer,
    ) -> (LearnOutcome, Option<P::Error>) {
        sma_rl::learn::learn_until(plant, &mut self.table, &self.run, observer)
    }

    /// The metadata of the policy after `outcome`.
    pub fn metadata(&self, cfg: &ModelConfig, outcome: &LearnOutcome) -> Metadata {
        Metadata {
            crate_version: env!("CARGO_PKG_VERSION").into(),
            seed: self.options.seed,
            tolerance_pct: self.options.tolerance_pct,
            algorithm: self.run.algorithm,
            episodes: self.run.done + outcome.episodes,
            plant_actions: outcome.plant_actions,
            hold_s: self.options.hold_s,
            model: *cfg,
            goal_range: Some([self.goal_range.range.0, self.goal_range.range.1]),
            fast: self.run.fast,
        }
    }

    /// The greedy policy of the table, with `metadata`.
    pub fn policy(&self, metadata: Metadata) -> Policy {
        self.table.to_policy(self.options.knn, metadata)
    }

    /// The held-out cases: `n` goals and initial strains the learner did not
    /// pick, on both branches, from another seed, inside the learned range
    /// and what `plant` (the evaluation's wire) reaches; a goal list is
    /// pursued in turn, as learning did.
    pub fn held_out_cases<P: Plant + ?Sized>(
        &self,
        plant: &P,
        n: usize,
    ) -> Result<Vec<Case>, SetupError> {
        let range = GoalRange::of_plant(plant, self.goal_range.range)?;
        let mut cases = range.cases(
            n,
            &[Branch::Heating, Branch::Cooling],
            self.options.seed.wrapping_add(0x9e37_79b9),
            None,
            None,
        )?;
        if let Some(g) = &self.run.goals {
            for (i, c) in cases.iter_mut().enumerate() {
                c.goal = g[i % g.len()];
            }
        }
        Ok(cases)
    }
}

/// Evaluation cases for a policy (or a controller) on a plant that reaches
/// `reachable` (`None`: a device): `n` random goals and initial strains in
/// `requested` (a policy's learned range, [`GOAL_RANGE`] without one) on
/// `branches`, or the listed ones, checked against what the wire reaches.
pub fn evaluation_cases(
    requested: (f64, f64),
    reachable: Option<(f64, f64)>,
    n: usize,
    branches: &[Branch],
    seed: u64,
    goals: Option<&[f64]>,
    initial: Option<&[f64]>,
) -> Result<(GoalRange, Vec<Case>), SetupError> {
    let range = GoalRange::new(requested, reachable)?;
    let cases = range.cases(n, branches, seed, goals, initial)?;
    Ok((range, cases))
}

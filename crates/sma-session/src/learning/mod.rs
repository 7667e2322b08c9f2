//! A learning session, set up and checked once for every front-end: the
//! options with their ranges, the goal range the wire reaches, the grids,
//! the starting table (fresh, warm-started from a policy, or resumed from
//! a checkpoint), the policy and its metadata, and the held-out cases.

mod cases;
mod options;
mod resume;

pub use cases::evaluation_cases;
pub use options::*;
pub use resume::{PlantKind, Resume, RunParams};

use std::path::Path;

use sma_model::ModelConfig;
use sma_policy::{Metadata, Policy, PolicyError};
use sma_rl::goals::{GoalError, GoalRange};
use sma_rl::learn::{LearnConfig, LearnOutcome, Observer, QTable};
use sma_rl::plant::Plant;
use sma_rl::policy::{is_checkpoint, load_checkpoint};
use sma_rl::space::{Discretisation, GOAL_RANGE};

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
    /// Seed of every random choice.
    Seed,
    /// The learning space.
    Space,
    /// The update rule.
    Algorithm,
    /// How episodes start.
    Start,
    /// The simulated strain sensor's noise, % strain.
    NoiseStrain,
    /// The simulated thermocouple's noise, °C.
    NoiseTemperature,
    /// A device's serial port.
    Port,
    /// A preset wire.
    Rig,
    /// The model configuration.
    Config,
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
            Param::Seed => "--seed",
            Param::Space => "--space",
            Param::Algorithm => "--algorithm",
            Param::Start => "--start",
            Param::NoiseStrain => "--noise-strain",
            Param::NoiseTemperature => "--noise-temperature",
            Param::Port => "--port",
            Param::Rig => "--rig",
            Param::Config => "--config",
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
            Param::Seed => "seed",
            Param::Space => "space",
            Param::Algorithm => "algorithm",
            Param::Start => "start",
            Param::NoiseStrain => "noise_strain_pct",
            Param::NoiseTemperature => "noise_temperature_c",
            Param::Port => "port",
            Param::Rig => "rig",
            Param::Config => "config",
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
    /// A parameter given for a resume that differs from the one the
    /// checkpoint's run had.
    #[error("--resume {path}: {} {given} differs from the checkpoint's {} {recorded}; a resume \
             takes the parameters of the run it continues", .param.flag(), .param.flag())]
    Differs {
        /// Which parameter.
        param: Param,
        /// The checkpoint.
        path: String,
        /// Its value, as given.
        given: String,
        /// The value the checkpoint records.
        recorded: String,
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
            SetupError::Differs {
                param,
                path,
                given,
                recorded,
            } => format!(
                "{} {path}: {p} {given} differs from the checkpoint's {p} {recorded}; a resume \
                 takes the parameters of the run it continues",
                name(Param::Resume),
                p = name(*param)
            ),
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
            sensing: None,
        }
    }

    /// The greedy policy of the table, with `metadata`.
    pub fn policy(&self, metadata: Metadata) -> Policy {
        self.table.to_policy(self.options.knn, metadata)
    }
}

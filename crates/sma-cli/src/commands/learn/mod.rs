//! `sma learn`: goal-conditioned Sarsa on the simulated wire.

mod run;

pub use run::run;

use std::path::{Path, PathBuf};

use clap::{ArgMatches, Args};
use sma_model::ModelConfig;
use sma_rl::learn::{Algorithm, Schedule, Start};
use sma_rl::plant::SensorNoise;
use sma_rl::space::Space;
use sma_session::learning::{LearnOptions, Param, PlantKind, RunParams, default_episodes};

use crate::args::{NoiseArgs, PortArgs};
use crate::error::CliError;

/// Learn a policy that brings the wire to any goal strain.
#[derive(Debug, Args)]
pub struct LearnArgs {
    /// Learn an assembly of wires in simulation instead of the one wire:
    /// `pair` (an antagonistic pair) or `platform` (three wires tilting a
    /// platform; `--tolerance` is then in degrees on each tilt);
    /// docs/assemblies.md, "Learning and control". Its policy file records
    /// the assembly.
    #[arg(long, value_name = "NAME")]
    pub assembly: Option<String>,
    /// Goals to learn, % strain, pursued in turn (default: any goal in
    /// 0.1–3.2 %, narrowed to what the wire reaches on both branches).
    #[arg(long, allow_negative_numbers = true, value_name = "LIST")]
    goals: Option<crate::args::List>,
    /// Episodes [default: 1,000,000 on the simulated wire (about 5 s), 100
    /// on a device (the thesis' run)].
    #[arg(long, value_name = "N")]
    episodes: Option<u64>,
    /// Actions after which an episode gives up (thesis: 30).
    #[arg(long, default_value_t = 30, value_name = "N")]
    max_actions: u32,
    /// Goal tolerance, ± % strain (± degrees on each tilt with `--assembly
    /// platform`).
    #[arg(
        long,
        default_value_t = 0.05,
        allow_negative_numbers = true,
        value_name = "PCT"
    )]
    tolerance: f64,
    /// Learning space: the second state dimension is the last voltage or the
    /// measured temperature.
    #[arg(long, value_enum, default_value_t = SpaceArg::VoltageStrain)]
    space: SpaceArg,
    /// Update rule for the pursued goal (other goals always learn off-policy).
    #[arg(long, value_enum, default_value_t = AlgorithmArg::Sarsa)]
    algorithm: AlgorithmArg,
    /// Seed of every random choice; the same seed gives the same policy file.
    #[arg(long, default_value_t = 1, value_name = "S")]
    seed: u64,
    /// Start from a learned policy (JSON) or a checkpoint.
    #[arg(long, value_name = "FILE")]
    init: Option<PathBuf>,
    /// Where to write the policy.
    #[arg(long, default_value = "policy.json", value_name = "POLICY.json")]
    out: PathBuf,
    /// Also save the full Q table here, for warm starts.
    #[arg(long, value_name = "FILE")]
    checkpoint: Option<PathBuf>,
    /// Write the summary as JSON.
    /// `--json` alone or `--json -`: to standard output, the one-line
    /// summary then on standard error.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
    /// Log the session (samples, actions, episodes, goals, policy) to MCAP.
    #[arg(long, value_name = "FILE.mcap")]
    log: Option<PathBuf>,
    #[command(flatten)]
    live: crate::live::LiveArgs,
    /// Continue an interrupted run from its checkpoint, with the parameters
    /// of the run that wrote it (seed, hold, goals, tolerance, episodes,
    /// --config, …): it runs what is left of its episodes (the episode count
    /// and ε schedule continue). A flag given that differs from the
    /// checkpoint's is refused, but --episodes, which may extend the run;
    /// so is a checkpoint whose CRC fails. A run on a device needs --port.
    #[arg(long, value_name = "CHECKPOINT")]
    resume: Option<PathBuf>,
    /// Step size η.
    #[arg(long, default_value_t = 0.5, value_name = "ETA")]
    eta: f64,
    /// Discount γ.
    #[arg(long, default_value_t = 0.9, value_name = "GAMMA")]
    gamma: f64,
    /// ε schedule, `EPISODE:EPSILON,...` from episode 1, or `table1` (thesis Table 1).
    #[arg(long, default_value = "table1", value_name = "SPEC")]
    schedule: String,
    /// How episodes start: a random strain on a random branch, or where the last ended.
    #[arg(long, value_enum, default_value_t = StartArg::Random)]
    start: StartArg,
    /// Neighbours along strain averaged when exporting the table (1 = 1-NN).
    #[arg(long, default_value_t = 1, value_name = "K")]
    knn: usize,
    /// Plain actions: hold each voltage S seconds, as the thesis (15).
    /// Without it, each action is a fast move: the supply limit (or 0 V)
    /// until the wire is at the chosen voltage's steady state, then that
    /// voltage for --dwell (docs/learning.md, "Fast moves").
    #[arg(long, value_name = "S")]
    hold: Option<f64>,
    /// The hold after a fast move's forcing, s [default: 0.55 × the wire's
    /// thermal time constant, 0.50 s for the default wire].
    #[arg(long, value_name = "S", conflicts_with = "hold")]
    dwell: Option<f64>,
    #[command(flatten)]
    noise: NoiseArgs,
    /// Held-out evaluation cases after learning (0: none) [default: 500 simulated, 20 on a device].
    #[arg(long, value_name = "N")]
    eval_cases: Option<usize>,
    #[command(flatten)]
    port: PortArgs,
    /// On a device: `--sensor resistance…` learns on the map's estimate of
    /// the strain (`--sensing FILE`, e.g. from `sma calibrate` or `sma fit
    /// --sensor`), and the policy carries the map.
    #[command(flatten)]
    sensor: crate::args::SensorArgs,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// The parameters given on the command line ([`LearnArgs::note_given`]).
    #[arg(skip)]
    given: Vec<Param>,
}

impl LearnArgs {
    /// The plain action period: `--hold`, else the thesis' 15 s (a fast
    /// policy's saturating holds and the resets of a rig).
    pub fn hold_s(&self) -> f64 {
        self.hold.unwrap_or(DEFAULT_HOLD_S)
    }
}

/// The thesis' action period, s.
pub const DEFAULT_HOLD_S: f64 = 15.0;

/// `--space`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SpaceArg {
    /// State: strain and last voltage (thesis Ch. VII).
    VoltageStrain,
    /// State: strain and measured temperature (thesis Ch. VI).
    TemperatureStrain,
}

/// `--algorithm`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AlgorithmArg {
    /// Sarsa (Eq. 6).
    Sarsa,
    /// Q-learning (Eq. 4).
    QLearning,
}

/// `--start`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StartArg {
    /// Random strain on a random branch.
    Random,
    /// Where the previous episode ended.
    Continue,
}

pub use sma_session::learning::tolerance;

/// What the plant of a session reaches on both branches, asked before the
/// session starts: the simulated wire's or the `--rig` preset's (a plant
/// made only to ask); `None` for a device, which does not say.
pub fn reachable(
    cfg: &ModelConfig,
    port: &PortArgs,
    hold_s: f64,
    noise: SensorNoise,
    seed: u64,
) -> Result<Option<(f64, f64)>, CliError> {
    let source = port.source(cfg, noise)?;
    sma_session::learning::hold(hold_s)?;
    sma_session::plant::reachable(cfg, &source, hold_s, seed).map_err(super::plant::open_error)
}

/// Where an interrupted run saves its checkpoint without `--checkpoint`:
/// `--out` with the extension `.ckpt` (`--out` plus `.ckpt` if that is
/// `--out` itself).
fn default_checkpoint(out: &Path) -> PathBuf {
    let p = out.with_extension("ckpt");
    if p == out {
        PathBuf::from(format!("{}.ckpt", out.display()))
    } else {
        p
    }
}

impl LearnArgs {
    /// The session's options from the flags (checked by the session).
    fn options(&self) -> Result<LearnOptions, CliError> {
        let device = self.port.port.is_some();
        let schedule = Schedule::parse(&self.schedule)
            .map_err(|e| CliError::Usage(format!("--schedule: {e}")))?;
        Ok(LearnOptions {
            episodes: self.episodes.unwrap_or(default_episodes(device)),
            max_actions: self.max_actions,
            tolerance_pct: self.tolerance,
            goals_pct: self.goals.clone().map(|l| l.0),
            space: match self.space {
                SpaceArg::VoltageStrain => Space::VoltageStrain,
                SpaceArg::TemperatureStrain => Space::TemperatureStrain,
            },
            algorithm: match self.algorithm {
                AlgorithmArg::Sarsa => Algorithm::Sarsa,
                AlgorithmArg::QLearning => Algorithm::QLearning,
            },
            seed: self.seed,
            eta: self.eta,
            gamma: self.gamma,
            schedule,
            start: match self.start {
                StartArg::Random => Start::Random,
                StartArg::Continue => Start::Continue,
            },
            knn: self.knn,
            hold_s: self.hold_s(),
            fast: self.hold.is_none(),
            dwell_s: self.dwell,
        })
    }

    /// The parameters of the run as the flags give them.
    fn requested(&self) -> Result<RunParams, CliError> {
        Ok(RunParams {
            options: self.options()?,
            noise_strain_pct: self.noise.noise_strain,
            noise_temperature_c: self.noise.noise_temperature,
            plant: match (&self.port.port, self.port.rig) {
                (Some(_), _) => PlantKind::Device,
                (None, Some(preset)) => PlantKind::Rig(preset),
                (None, None) => PlantKind::Model,
            },
        })
    }

    /// Notes which parameters the command line gave (`matches`, of `sma
    /// learn`; `config`: whether `--config` was given): a resume refuses
    /// those that differ from the checkpoint's and takes the rest from it.
    /// A default is not a choice.
    pub fn note_given(&mut self, matches: &ArgMatches, config: bool) {
        use clap::parser::ValueSource;
        let ids = [
            ("episodes", Param::Episodes),
            ("max_actions", Param::MaxActions),
            ("tolerance", Param::Tolerance),
            ("goals", Param::Goals),
            ("space", Param::Space),
            ("algorithm", Param::Algorithm),
            ("seed", Param::Seed),
            ("eta", Param::Eta),
            ("gamma", Param::Gamma),
            ("schedule", Param::Schedule),
            ("start", Param::Start),
            ("knn", Param::Knn),
            ("hold", Param::Hold),
            ("dwell", Param::Dwell),
            ("noise_strain", Param::NoiseStrain),
            ("noise_temperature", Param::NoiseTemperature),
            ("port", Param::Port),
            ("rig", Param::Rig),
        ];
        self.given = ids
            .into_iter()
            .filter(|(id, _)| {
                matches
                    .value_source(id)
                    .is_some_and(|s| s != ValueSource::DefaultValue)
            })
            .map(|(_, p)| p)
            .collect();
        if config {
            self.given.push(Param::Config);
        }
    }
}

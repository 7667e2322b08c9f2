//! Resuming an interrupted run. A checkpoint records every parameter that
//! shapes its run ([`RunParams::record`]); a resume reads them back and
//! takes each from the checkpoint. A parameter the user chose that differs
//! is refused by name; a default is not a choice.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use sma_model::{ModelConfig, RigPreset, SensorNoise};
use sma_rl::learn::{Algorithm, Schedule, Start};
use sma_rl::policy::{Checkpoint, read_checkpoint};
use sma_rl::space::Space;

use super::{LearnOptions, Learning, Param, SetupError};

/// Which plant a run learns on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantKind {
    /// The simulated wire of the model configuration.
    Model,
    /// A preset wire, simulated in this process.
    Rig(RigPreset),
    /// A device on a serial port (a checkpoint does not record which).
    Device,
}

/// Everything that shapes a learning run: what a checkpoint records and a
/// resume takes back.
#[derive(Debug, Clone, PartialEq)]
pub struct RunParams {
    /// The session's options.
    pub options: LearnOptions,
    /// The simulated strain sensor's noise (standard deviation), % strain;
    /// 0 on a preset or a device, which have their own sensors.
    pub noise_strain_pct: f64,
    /// The simulated thermocouple's noise (standard deviation), °C.
    pub noise_temperature_c: f64,
    /// The plant.
    pub plant: PlantKind,
}

/// The parameters a checkpoint records.
const RECORDED: [Param; 18] = [
    Param::Episodes,
    Param::Seed,
    Param::Hold,
    Param::Dwell,
    Param::Goals,
    Param::Tolerance,
    Param::MaxActions,
    Param::Space,
    Param::Algorithm,
    Param::Eta,
    Param::Gamma,
    Param::Schedule,
    Param::Start,
    Param::Knn,
    Param::NoiseStrain,
    Param::NoiseTemperature,
    Param::Port,
    Param::Rig,
];

const ON_DEVICE: &str = "a device";
const ON_MODEL: &str = "none (the simulated wire)";

fn schedule_spec(schedule: &Schedule) -> String {
    if *schedule == Schedule::table_1() {
        return "table1".into();
    }
    let steps: Vec<String> = schedule
        .steps
        .iter()
        .map(|(e, v)| format!("{e}:{v}"))
        .collect();
    steps.join(",")
}

impl RunParams {
    /// The parameters of a fresh run with `options` on the noise-free
    /// simulated wire.
    pub fn new(options: LearnOptions) -> Self {
        Self {
            options,
            noise_strain_pct: 0.0,
            noise_temperature_c: 0.0,
            plant: PlantKind::Model,
        }
    }

    /// The simulated wire's sensor noise.
    pub fn noise(&self) -> SensorNoise {
        SensorNoise {
            strain_sigma: self.noise_strain_pct / 100.0,
            temperature_sigma_c: self.noise_temperature_c,
        }
    }

    /// The value of `param` as a checkpoint records it; `None` for what is
    /// not a parameter of the run (outputs, evaluation cases).
    pub fn value(&self, param: Param) -> Option<String> {
        let o = &self.options;
        let num = |x: f64| x.to_string();
        Some(match param {
            Param::Episodes => o.episodes.to_string(),
            Param::Seed => o.seed.to_string(),
            Param::Hold if o.fast => "fast".into(),
            Param::Hold => num(o.hold_s),
            Param::Dwell => o.dwell_s.map_or("default".into(), num),
            Param::Goals => o.goals_pct.as_ref().map_or("any".into(), |g| {
                g.iter().map(|&x| num(x)).collect::<Vec<_>>().join(",")
            }),
            Param::Tolerance => num(o.tolerance_pct),
            Param::MaxActions => o.max_actions.to_string(),
            Param::Space => match o.space {
                Space::VoltageStrain => "VoltageStrain".into(),
                Space::TemperatureStrain => "TemperatureStrain".into(),
            },
            Param::Algorithm => match o.algorithm {
                Algorithm::Sarsa => "Sarsa".into(),
                Algorithm::QLearning => "QLearning".into(),
            },
            Param::Eta => num(o.eta),
            Param::Gamma => num(o.gamma),
            Param::Schedule => schedule_spec(&o.schedule),
            Param::Start => match o.start {
                Start::Random => "Random".into(),
                Start::Continue => "Continue".into(),
            },
            Param::Knn => o.knn.to_string(),
            Param::NoiseStrain => num(self.noise_strain_pct),
            Param::NoiseTemperature => num(self.noise_temperature_c),
            Param::Port if self.plant == PlantKind::Device => ON_DEVICE.into(),
            Param::Port => ON_MODEL.into(),
            Param::Rig => match self.plant {
                PlantKind::Rig(p) => p.name().into(),
                _ => "none".into(),
            },
            _ => return None,
        })
    }

    /// Every parameter, `flag → value`, as a checkpoint records them.
    pub fn record(&self) -> BTreeMap<String, String> {
        RECORDED
            .iter()
            .filter_map(|&p| Some((p.flag().to_string(), self.value(p)?)))
            .collect()
    }

    /// The parameters a checkpoint at `path` records (also those `sma
    /// learn` wrote before it recorded `--rig`: then the simulated wire).
    pub fn from_record(record: &BTreeMap<String, String>, path: &Path) -> Result<Self, SetupError> {
        let mismatch = |reason: String| SetupError::Mismatch {
            param: Param::Resume,
            path: path.display().to_string(),
            reason,
        };
        let get = |p: Param| {
            record.get(p.flag()).map(String::as_str).ok_or_else(|| {
                mismatch(format!(
                    "the checkpoint does not record {}; only a checkpoint written by `sma learn` \
                     can be resumed",
                    p.flag()
                ))
            })
        };
        let bad = |p: Param, v: &str| {
            mismatch(format!(
                "the checkpoint records {} {v}, which this sma does not read",
                p.flag()
            ))
        };
        fn parsed<T: std::str::FromStr>(
            p: Param,
            v: &str,
            bad: &dyn Fn(Param, &str) -> SetupError,
        ) -> Result<T, SetupError> {
            v.parse().map_err(|_| bad(p, v))
        }
        let number = |p: Param| -> Result<f64, SetupError> {
            let v = get(p)?;
            parsed::<f64>(p, v, &bad)
                .and_then(|x| if x.is_finite() { Ok(x) } else { Err(bad(p, v)) })
        };
        let plant = match (get(Param::Port)?, record.get(Param::Rig.flag())) {
            (ON_DEVICE, _) => PlantKind::Device,
            (_, None) => PlantKind::Model,
            (_, Some(r)) if r == "none" => PlantKind::Model,
            (_, Some(r)) => {
                PlantKind::Rig(RigPreset::from_name(r).ok_or_else(|| bad(Param::Rig, r))?)
            }
        };
        let mut o = LearnOptions::defaults(plant == PlantKind::Device);
        o.episodes = parsed(Param::Episodes, get(Param::Episodes)?, &bad)?;
        o.seed = parsed(Param::Seed, get(Param::Seed)?, &bad)?;
        match get(Param::Hold)? {
            "fast" => o.fast = true,
            _ => {
                o.fast = false;
                o.hold_s = number(Param::Hold)?;
            }
        }
        o.dwell_s = match get(Param::Dwell)? {
            "default" => None,
            _ => Some(number(Param::Dwell)?),
        };
        o.goals_pct = match get(Param::Goals)? {
            "any" => None,
            list => Some(
                list.split(',')
                    .map(|g| parsed::<f64>(Param::Goals, g.trim(), &bad))
                    .collect::<Result<_, _>>()?,
            ),
        };
        o.tolerance_pct = number(Param::Tolerance)?;
        o.max_actions = parsed(Param::MaxActions, get(Param::MaxActions)?, &bad)?;
        o.space = match get(Param::Space)? {
            "VoltageStrain" => Space::VoltageStrain,
            "TemperatureStrain" => Space::TemperatureStrain,
            v => return Err(bad(Param::Space, v)),
        };
        o.algorithm = match get(Param::Algorithm)? {
            "Sarsa" => Algorithm::Sarsa,
            "QLearning" => Algorithm::QLearning,
            v => return Err(bad(Param::Algorithm, v)),
        };
        o.eta = number(Param::Eta)?;
        o.gamma = number(Param::Gamma)?;
        let spec = get(Param::Schedule)?;
        o.schedule = Schedule::parse(spec).map_err(|_| bad(Param::Schedule, spec))?;
        o.start = match get(Param::Start)? {
            "Random" => Start::Random,
            "Continue" => Start::Continue,
            v => return Err(bad(Param::Start, v)),
        };
        o.knn = parsed(Param::Knn, get(Param::Knn)?, &bad)?;
        Ok(Self {
            options: o,
            noise_strain_pct: number(Param::NoiseStrain)?,
            noise_temperature_c: number(Param::NoiseTemperature)?,
            plant,
        })
    }
}

/// A checkpoint to resume, read and checked once: its table, its model and
/// the parameters of the run that wrote it.
#[derive(Debug)]
pub struct Resume {
    path: PathBuf,
    checkpoint: Checkpoint,
    recorded: RunParams,
}

impl Resume {
    /// Reads the checkpoint at `path` (its CRC checked) and the parameters
    /// it records.
    pub fn read(path: &Path) -> Result<Self, SetupError> {
        let checkpoint = read_checkpoint(path).map_err(|source| SetupError::File {
            param: Param::Resume,
            source,
        })?;
        let recorded = RunParams::from_record(&checkpoint.run, path)?;
        Ok(Self {
            path: path.to_path_buf(),
            checkpoint,
            recorded,
        })
    }

    /// The parameters the checkpoint records.
    pub fn recorded(&self) -> &RunParams {
        &self.recorded
    }

    /// Episodes the checkpoint holds.
    pub fn episodes_done(&self) -> u64 {
        self.checkpoint.metadata.episodes
    }

    fn mismatch(&self, reason: String) -> SetupError {
        SetupError::Mismatch {
            param: Param::Resume,
            path: self.path.display().to_string(),
            reason,
        }
    }

    /// The parameters of the resumed run: the checkpoint's. `given` names
    /// the parameters the user chose (a default is not a choice); each must
    /// be as `requested` has it, or is refused by name, but `Episodes`,
    /// which may extend the run. A run on a device needs the device again
    /// (`requested` on a device): a checkpoint does not record its port.
    pub fn params(&self, requested: &RunParams, given: &[Param]) -> Result<RunParams, SetupError> {
        let mut params = self.recorded.clone();
        for &param in given {
            if param == Param::Episodes {
                params.options.episodes = requested.options.episodes;
                continue;
            }
            let (Some(given), Some(recorded)) =
                (requested.value(param), self.recorded.value(param))
            else {
                continue;
            };
            if given != recorded {
                return Err(SetupError::Differs {
                    param,
                    path: self.path.display().to_string(),
                    given,
                    recorded,
                });
            }
        }
        if params.plant == PlantKind::Device && requested.plant != PlantKind::Device {
            return Err(self.mismatch(format!(
                "the checkpoint was learned on a device, which it does not name: give the device's \
                 port ({})",
                Param::Port.flag()
            )));
        }
        Ok(params)
    }

    /// The model configuration of the resumed run: the checkpoint's.
    /// `given`, a configuration the user chose, must be the same.
    pub fn model(&self, given: Option<&ModelConfig>) -> Result<ModelConfig, SetupError> {
        let model = self.checkpoint.metadata.model;
        match given {
            Some(cfg) if *cfg != model => Err(self.mismatch(format!(
                "the model configuration ({}) differs from the one the checkpoint was learned on",
                Param::Config.flag()
            ))),
            _ => Ok(model),
        }
    }
}

impl Learning {
    /// Continues an interrupted run from its checkpoint: this session must
    /// have been set up with the parameters of [`Resume::params`] on the
    /// model of [`Resume::model`] (`cfg`), and so have the checkpoint's
    /// grids. What is left of the episodes is run, from the checkpoint's
    /// table.
    pub fn resume(&mut self, cfg: &ModelConfig, resume: Resume) -> Result<(), SetupError> {
        let ck = &resume.checkpoint;
        if ck.metadata.model != *cfg {
            return Err(resume.mismatch(
                "the model configuration (--config) differs from the one the checkpoint was \
                 learned on"
                    .into(),
            ));
        }
        if ck.table.disc != self.table.disc {
            return Err(resume.mismatch(
                "the checkpoint was learned with other grids (space, goals or tolerance) than \
                 these parameters give"
                    .into(),
            ));
        }
        let episodes = self.options.episodes;
        let done = ck.metadata.episodes;
        if done >= episodes {
            return Err(resume.mismatch(format!(
                "the checkpoint already holds {done} episodes, {} {episodes} leaves none to run \
                 (give more episodes to learn more)",
                Param::Episodes.flag()
            )));
        }
        self.run.done = done;
        self.run.episodes = episodes - done;
        self.table = resume.checkpoint.table;
        Ok(())
    }
}

//! What `sma adapt` does for the session: progress lines, the state and
//! the work directory's files, the fit (`sma fit --model all`), the log of
//! each sample and test case, and the stop flag.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::atomic::Ordering;

use sma_model::ModelConfig;
use sma_rl::eval::{Case, CaseResult};
use sma_rl::plant::Observation;
use sma_rl::policy::Policy;
use sma_session::adapt::{AdaptError, AdaptHost, Sink, State};

use crate::error::CliError;
use crate::log::Log;

/// The session's log, shared by the rig's samples and the test cases, with
/// its first error.
#[derive(Default)]
pub(super) struct SharedLog {
    pub(super) log: Option<Log>,
    pub(super) error: Option<CliError>,
}

impl SharedLog {
    fn keep(&mut self, r: Result<(), CliError>) {
        if let Err(e) = r {
            self.error.get_or_insert(e);
        }
    }
}

/// The sink of the rig's samples: the log and the progress bar.
pub(super) fn sink(
    log: Rc<RefCell<SharedLog>>,
    bar: Option<indicatif::ProgressBar>,
    length_mm: f64,
) -> Sink<'static> {
    Box::new(move |o: &Observation, rig_time_s: f64| {
        let mut shared = log.borrow_mut();
        if let Some(l) = shared.log.as_mut() {
            let r = l.observation(o, length_mm);
            shared.keep(r.map_err(CliError::from));
        }
        if let Some(bar) = &bar {
            bar.set_position(rig_time_s as u64);
        }
    })
}

/// The CLI's side of a session.
pub(super) struct Host {
    /// The configuration the fits start from.
    pub(super) cfg: ModelConfig,
    /// The work directory.
    pub(super) dir: PathBuf,
    pub(super) log: Rc<RefCell<SharedLog>>,
    /// Goal tolerance, fraction (for the log).
    pub(super) tolerance: f64,
    pub(super) length_mm: f64,
}

pub(super) fn save_state(dir: &Path, state: &State) -> Result<(), CliError> {
    let text = serde_json::to_vec(state).map_err(|e| CliError::Plant(e.to_string()))?;
    crate::atomic::write(&dir.join("state.json"), &text)
}

fn write_rows(path: &Path, rows: &[[f64; 4]], length_mm: f64) -> Result<(), CliError> {
    let mut text =
        String::from("t_s,voltage_v,temperature_c,strain_pct,length_mm,phase_fraction\n");
    for r in rows {
        text.push_str(&format!(
            "{},{},{:.6},{:.6},{:.6},\n",
            r[0],
            r[1],
            r[2],
            r[3] * 100.0,
            length_mm * (1.0 - r[3])
        ));
    }
    crate::atomic::write(path, text.as_bytes())
}

impl AdaptHost for Host {
    type Error = CliError;

    fn say(&mut self, line: &str) -> Result<(), CliError> {
        crate::outln!("{line}")
    }

    fn save(&mut self, state: &State) -> Result<(), CliError> {
        save_state(&self.dir, state)
    }

    fn fit(&mut self, rows: &[[f64; 4]], k: usize) -> Result<(ModelConfig, String), CliError> {
        let csv = self.dir.join("rig.csv");
        write_rows(&csv, rows, self.length_mm)?;
        let fitted = self.dir.join(format!("fitted-{k}.toml"));
        crate::commands::fit::run(
            &self.cfg,
            &crate::commands::fit::FitArgs::new(csv, fitted.clone()),
        )?;
        let cfg = crate::config::load(Some(&fitted))?;
        Ok((cfg, fitted.display().to_string()))
    }

    fn save_policy(&mut self, policy: &Policy, k: usize) -> Result<String, CliError> {
        let path = self.dir.join(format!("policy-{k}.json"));
        let text = policy
            .to_json()
            .map_err(|e| CliError::Plant(e.to_string()))?;
        crate::atomic::write(&path, text.as_bytes())?;
        Ok(path.display().to_string())
    }

    fn case_start(&mut self, _k: usize, _index: usize, case: &Case, obs: &Observation) {
        let mut shared = self.log.borrow_mut();
        if let Some(log) = shared.log.as_mut() {
            let r = log.goal(obs.time_s, case.goal, self.tolerance);
            shared.keep(r.map_err(CliError::from));
        }
    }

    fn case_end(&mut self, k: usize, index: usize, result: &CaseResult) {
        let mut shared = self.log.borrow_mut();
        if let Some(log) = shared.log.as_mut() {
            let episode = (k * 100_000 + index + 1) as u64;
            let r = log.message(
                0.0,
                &crate::log::Episode::of_case(episode, result, self.tolerance),
            );
            shared.keep(r.map_err(CliError::from));
        }
    }

    fn stopped(&self) -> bool {
        crate::signals::stop_flag().load(Ordering::Relaxed)
    }

    fn model(&self) -> ModelConfig {
        self.cfg
    }
}

impl From<AdaptError> for CliError {
    fn from(e: AdaptError) -> Self {
        match e {
            AdaptError::RecordSpent {
                budget_s,
                holds,
                of,
            } => CliError::Usage(format!(
                "--budget-s {budget_s}: spent during the record ({holds} of {of} holds; the \
                 link's latency runs on the device clock too): give more, or a coarser --sample"
            )),
            AdaptError::Interrupted => CliError::Interrupted,
            AdaptError::Setup(e) => CliError::Setup(e),
            AdaptError::Open(e) => crate::commands::plant::open_error(e),
            AdaptError::Plant(e) => crate::commands::plant::plant_error(e),
            other => CliError::Usage(other.to_string()),
        }
    }
}

//! One observer for every session of the `sma` command: the progress bar,
//! the MCAP log (typed messages) and the stop flag, for learning episodes
//! (`sma learn`) and evaluation cases (`sma test`, learn's held-out
//! evaluation) alike.

use std::collections::VecDeque;
use std::io::IsTerminal;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use sma_rl::eval::{Case, CaseObserver, CaseResult};
use sma_rl::learn::{ActionRecord, EpisodeRecord, Observer};
use sma_rl::plant::Observation;
use sma_session::PlantError;

use crate::error::CliError;
use crate::log::{Action, Episode, Log};

/// A progress bar on standard error, unless `quiet` or either stream is not
/// a terminal.
pub fn bar(len: u64, quiet: bool, what: &str) -> Option<indicatif::ProgressBar> {
    if quiet || !std::io::stdout().is_terminal() || !std::io::stderr().is_terminal() {
        return None;
    }
    let b = indicatif::ProgressBar::new(len);
    b.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{what} {{bar:30}} {{pos}}/{{len}} {{msg}} ETA {{eta}}"
        ))
        .expect("valid template"),
    );
    Some(b)
}

/// Cases in a row that may fail on a device before an evaluation stops
/// (the device is likely gone, not slow).
const MAX_CONSECUTIVE_FAILURES: usize = 3;

/// Episodes whose outcomes make the learning bar's success rate.
const RECENT: usize = 100;

/// Follows a session: progress bar, log and stop flag. The first failed log
/// write stops the session and is kept for the report ([`Watch::finish`]).
pub struct Watch {
    bar: Option<indicatif::ProgressBar>,
    log: Option<Log>,
    error: Option<CliError>,
    stop: Arc<AtomicBool>,
    length_mm: f64,
    tolerance: f64,
    last_t: f64,
    goal: f64,
    recent: VecDeque<bool>,
    successes: usize,
    consecutive_failures: usize,
}

impl Watch {
    /// A watch with `bar` and `log` for a wire of `length_mm` and goals of
    /// `tolerance` (fraction), stopped by the process's stop flag (Ctrl-C).
    pub fn new(
        bar: Option<indicatif::ProgressBar>,
        log: Option<Log>,
        length_mm: f64,
        tolerance: f64,
    ) -> Self {
        Self {
            bar,
            log,
            error: None,
            stop: crate::signals::stop_flag(),
            length_mm,
            tolerance,
            last_t: 0.0,
            goal: 0.0,
            recent: VecDeque::with_capacity(RECENT),
            successes: 0,
            consecutive_failures: 0,
        }
    }

    /// Plant time of the last thing seen, s (for attachments at the end).
    pub fn last_t(&self) -> f64 {
        self.last_t
    }

    /// Clears the bar and hands back the log and the first log error.
    pub fn finish(&mut self) -> (Option<Log>, Option<CliError>) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
        (self.log.take(), self.error.take())
    }

    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    fn running(&self) -> bool {
        self.error.is_none() && !self.stopped()
    }

    /// Runs a log write; the first failure is kept and stops the session.
    fn logged(&mut self, write: impl FnOnce(&mut Log) -> Result<(), CliError>) {
        if let (Some(log), None) = (&mut self.log, &self.error) {
            if let Err(e) = write(log) {
                self.error = Some(e);
            }
        }
    }

    fn sample(&mut self, obs: &Observation) {
        let length_mm = self.length_mm;
        self.last_t = obs.time_s;
        self.logged(|log| Ok(log.observation(obs, length_mm)?));
    }

    fn set_goal(&mut self, goal: f64, obs: &Observation) {
        let tolerance = self.tolerance;
        self.goal = goal;
        self.logged(|log| Ok(log.goal(obs.time_s, goal, tolerance)?));
        self.sample(obs);
    }

    fn action_message(&mut self, action: Action, obs: &Observation) {
        self.logged(|log| Ok(log.message(obs.time_s, &action)?));
        self.sample(obs);
    }

    fn episode_message(&mut self, episode: Episode) {
        let t = self.last_t;
        self.logged(|log| Ok(log.message(t, &episode)?));
    }
}

impl Observer for Watch {
    fn episode_start(&mut self, _episode: u64, goal: f64, obs: &Observation) {
        self.set_goal(goal, obs);
    }

    fn action(&mut self, r: &ActionRecord) -> bool {
        let o = &r.observation;
        let action = Action::of_record(r);
        self.action_message(action, o);
        self.running()
    }

    fn episode(&mut self, record: &EpisodeRecord) -> bool {
        self.episode_message(Episode::of_record(record, self.tolerance));
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back(record.success);
        if let Some(bar) = &self.bar {
            bar.inc(1);
            if record.episode.is_multiple_of(20) {
                let rate =
                    self.recent.iter().filter(|&&s| s).count() as f64 / self.recent.len() as f64;
                bar.set_message(format!(
                    "success (last {RECENT}) {:.0} %, ε {:.2}",
                    rate * 100.0,
                    record.epsilon
                ));
            }
        }
        !self.stopped()
    }
}

/// Spacing of the samples a test log keeps along each move, s: 50 per
/// second shows a fast move's forcing and dwell.
pub const MOVE_SAMPLE_S: f64 = 0.02;

impl CaseObserver for Watch {
    fn start(&mut self, _index: usize, case: &Case, obs: &Observation) {
        self.set_goal(case.goal, obs);
    }

    /// Measurements along a move, logged at most every
    /// [`MOVE_SAMPLE_S`] of plant time (the action's end is logged with it).
    fn sample(&mut self, _index: usize, obs: &Observation) {
        if obs.time_s - self.last_t >= MOVE_SAMPLE_S {
            self.sample(obs);
        }
    }

    fn action(&mut self, index: usize, step: u32, voltage_v: f64, obs: &Observation) {
        let action = Action {
            episode: index as u64 + 1,
            step: u64::from(step),
            state: -1,
            goal_pct: self.goal * 100.0,
            action: -1,
            voltage_v,
            reward: 0.0,
            epsilon: 0.0,
            strain_pct: obs.strain * 100.0,
            temperature_c: obs.temperature_c,
        };
        self.action_message(action, obs);
    }

    /// A device error in a case is recorded and the run goes on (a slow or
    /// lost reply the driver could not recover), unless the user stopped
    /// the session, the port itself failed, or too many cases failed in a
    /// row. Errors of the simulated wire end the run.
    fn failed(
        &mut self,
        _index: usize,
        _case: &Case,
        error: &(dyn std::error::Error + 'static),
    ) -> bool {
        let Some(PlantError::Daq(e)) = error.downcast_ref::<PlantError>() else {
            return false;
        };
        use sma_daq::driver::DaqError;
        let go_on = matches!(
            e,
            DaqError::Timeout { .. }
                | DaqError::Unexpected { .. }
                | DaqError::Refused {
                    code: sma_daq::protocol::ErrorCode::Busy,
                    ..
                }
        ) && self.consecutive_failures + 1 < MAX_CONSECUTIVE_FAILURES
            && !self.stopped();
        if go_on {
            self.consecutive_failures += 1;
            eprintln!("case failed, recorded; going on: {e}");
        }
        go_on
    }

    fn end(&mut self, index: usize, result: &CaseResult) -> bool {
        if result.error.is_none() {
            self.consecutive_failures = 0;
        }
        self.successes += usize::from(result.success);
        if let Some(b) = &self.bar {
            b.inc(1);
            b.set_message(format!(
                "success {:.1} %",
                100.0 * self.successes as f64 / (index + 1) as f64
            ));
        }
        self.episode_message(Episode::of_case(index as u64 + 1, result, self.tolerance));
        self.running()
    }
}

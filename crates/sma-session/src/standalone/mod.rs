//! Standalone runs on a device (`RunToGoal`: the device reaches each goal
//! by its own table), measured on the device's stream, once for `sma run`
//! and `Daq.run`: the goals, their checks, the run and its typed report.

use sma_daq::driver::{Daq, DaqError};
use sma_daq::protocol::{Request, Sample, SensedBy, TableInfo, capability};

use crate::learning::{self, Param, SetupError};

/// Stream rate of a run unless told, samples per device second (within
/// what the link carries at the device's time scale: [`Daq::stream_hz`]).
pub const RUN_RATE_HZ: f64 = 50.0;

/// Actions a run may take toward each goal unless told.
pub const DEFAULT_RUN_ACTIONS: u16 = 50;

/// The most samples per device second a run may ask for.
pub const MAX_RUN_RATE_HZ: f64 = 1000.0;

/// What a run is asked to do, as the user gave it (percent).
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// The goals, % strain, in order.
    pub goals_pct: Vec<f64>,
    /// Goal tolerance, ± % strain (default: the table's).
    pub tolerance_pct: Option<f64>,
    /// Actions allowed per goal.
    pub max_actions: u32,
    /// Stream rate, samples per device second (default: [`RUN_RATE_HZ`]
    /// within what the link carries).
    pub rate_hz: Option<f64>,
    /// What the device closes its loop on: its position sensor
    /// (`RunToGoal`), or the wire's own resistance with the flashed
    /// table's map (`RunToGoalSensed`, docs/self-sensing.md).
    pub sensor: sma_model::Sensor,
}

/// [`RunOptions`] checked, in fractions.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    goals: Vec<f64>,
    tolerance: Option<f64>,
    max_actions: u16,
    rate_hz: Option<f64>,
    sensor: Option<SensedBy>,
}

impl Run {
    /// Checks `options` against the wire's `strain_range` (fractions).
    pub fn new(options: &RunOptions, strain_range: (f64, f64)) -> Result<Self, SetupError> {
        let range = |param, value: String, reason: String| SetupError::Range {
            param,
            value,
            reason,
        };
        if options.goals_pct.is_empty() {
            return Err(range(
                Param::Goal,
                "(none)".into(),
                "give at least one goal".into(),
            ));
        }
        let goals = learning::strains(Param::Goal, &options.goals_pct, strain_range)?;
        let tolerance = options.tolerance_pct.map(learning::tolerance).transpose()?;
        let max_actions = u16::try_from(options.max_actions)
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| {
                range(
                    Param::MaxActions,
                    options.max_actions.to_string(),
                    format!("must be in 1 … {}", u16::MAX),
                )
            })?;
        if let Some(r) = options.rate_hz {
            if !(r.is_finite() && r > 0.0 && r <= MAX_RUN_RATE_HZ) {
                return Err(range(
                    Param::Rate,
                    r.to_string(),
                    format!(
                        "must be above 0 and at most {MAX_RUN_RATE_HZ} samples per device second"
                    ),
                ));
            }
        }
        Ok(Self {
            goals,
            tolerance,
            max_actions,
            rate_hz: options.rate_hz,
            sensor: SensedBy::of(options.sensor),
        })
    }

    /// Runs every goal in turn on `daq`, each from where the last ended,
    /// streaming samples at the run's rate; each is passed to `on_sample`,
    /// which may stop the run by returning `false`. The wire is left at 0 V
    /// and the device idle whatever happened. A goal not reached does not
    /// stop the others; an error or a stop does, and is returned with the
    /// report of what ran.
    pub async fn run(
        &self,
        daq: &mut Daq,
        on_sample: &mut dyn FnMut(&Sample) -> bool,
    ) -> (Result<StandaloneReport, RunError>, Vec<String>) {
        let mut warnings = Vec::new();
        let started = self.start(daq).await;
        let (table, rate, tolerance) = match started {
            Ok(s) => s,
            Err(e) => return (Err(e), warnings),
        };
        let mut goals = Vec::new();
        let mut error = None;
        for &goal in &self.goals {
            let asked = (goal, tolerance, self.max_actions, self.sensor);
            match run_goal(daq, asked, &table, on_sample).await {
                Ok(g) => goals.push(g),
                Err(e) => {
                    error = Some(e);
                    break;
                }
            }
        }
        // The stream first (its flood can hide the other requests), then
        // 0 V. A device left streaming or at a voltage trips its watchdog
        // when the host goes, and the next session finds that fault latched.
        let stream_stopped = daq.stop_stream().await;
        let stopped = daq.request(&Request::Stop).await;
        for (what, r) in [
            ("StopStream", stream_stopped.err()),
            ("Stop", stopped.err()),
        ] {
            if let Some(e) = r {
                warnings.push(format!("{what} at the end of the run failed: {e}"));
            }
        }
        let report = StandaloneReport::new(
            goals,
            self.goals.len(),
            rate,
            daq.info().limits.max_temperature_c,
            &table,
            error.as_ref(),
        );
        match error {
            Some(e) => (
                Err(RunError::Daq {
                    report: Box::new(report),
                    source: e,
                }),
                warnings,
            ),
            None => (Ok(report), warnings),
        }
    }

    /// The table the device has, the stream started: (table, rate, tolerance).
    async fn start(&self, daq: &mut Daq) -> Result<(TableInfo, f64, f64), RunError> {
        let caps = daq.info().capabilities;
        for (bit, name) in [
            (capability::POLICY_TABLE, "policy-table"),
            (capability::STREAM, "stream"),
        ] {
            if caps & bit == 0 {
                return Err(RunError::Unsupported {
                    port: daq.port_name().to_string(),
                    capability: name,
                });
            }
        }
        let table = daq
            .table_info()
            .await
            .map_err(RunError::Start)?
            .ok_or_else(|| RunError::NoTable {
                port: daq.port_name().to_string(),
            })?;
        if let Some(sensor) = self.sensor {
            check_sensed(daq, sensor).await.map_err(RunError::Start)?;
        }
        let tolerance = self.tolerance.unwrap_or(wide(table.tolerance));
        let rate = self
            .rate_hz
            .unwrap_or_else(|| daq.stream_hz(RUN_RATE_HZ, 1.0));
        daq.start_stream(rate).await.map_err(RunError::Start)?;
        Ok((table, rate, tolerance))
    }
}

/// One goal: run, with its samples followed by the settling tracker.
///
/// A sensed run (`sensor`) ends with a sample read after it: the position
/// sensor's strain beside the estimate, where the device has one.
async fn run_goal(
    daq: &mut Daq,
    (goal, tolerance, max_actions, sensor): (f64, f64, u16, Option<SensedBy>),
    table: &TableInfo,
    on_sample: &mut dyn FnMut(&Sample) -> bool,
) -> Result<GoalRun, DaqError> {
    // The run starts when the device takes the request, which may be many
    // device seconds after the host sent it (a QEMU board's clock runs at
    // 1000× while it waits): the device reports when (`started_us`), and
    // the samples streamed from then on are the run's; the last one before
    // it is the wire at the start.
    let mut streamed: Vec<(f64, f64, f64)> = Vec::new();
    let caps = daq.info().capabilities;
    let mut keep = |s: &Sample| {
        streamed.push((seconds(s.time_us), wide(s.strain), wide(s.temperature_c)));
        on_sample(s)
    };
    let hold_s = wide(table.hold_s);
    let Some(sensor) = sensor else {
        let report = daq
            .run_to_goal(goal, tolerance, max_actions, hold_s, &mut keep)
            .await?;
        return Ok(GoalRun::new(goal, tolerance, &report, &streamed, caps));
    };
    let report = daq
        .run_to_goal_sensed([goal, tolerance], max_actions, hold_s, sensor, &mut keep)
        .await?;
    // The run over, the position channel is read again: where there is
    // one, it scores the estimate.
    let after = daq.read_sample().await?;
    let mut g = GoalRun::new(goal, tolerance, &report, &streamed, caps);
    g.measured(sensor.sensor(), after);
    Ok(g)
}

/// Refuses, by name and before anything is driven, a sensed run on a
/// device that does not measure its current, or reports no temperature
/// where the map reads the thermocouple (a table without a map for the
/// sensor is refused by the device itself, `NoSensingMap`).
async fn check_sensed(daq: &mut Daq, sensor: SensedBy) -> Result<(), DaqError> {
    let refuse = |daq: &Daq, what: String| DaqError::NoSense {
        port: daq.port_name().to_string(),
        sensor: sensor.sensor().name(),
        what,
    };
    if daq.info().capabilities & capability::MEASURES_CURRENT == 0 {
        let what =
            "the device does not measure the wire's current (capability measures-current unset)";
        return Err(refuse(daq, what.into()));
    }
    let s = daq.read_sample().await?;
    if sensor == SensedBy::ResistanceTemperature && !s.temperature_c.is_finite() {
        let what = format!(
            "its sample at {} s has no temperature (no thermocouple)",
            seconds(s.time_us)
        );
        return Err(refuse(daq, what));
    }
    Ok(())
}

/// A fraction serialised as a percentage (report keys ending `_pct`).
pub fn pct<S: serde::Serializer>(fraction: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(fraction * 100.0)
}

/// A device's microseconds as seconds.
pub fn seconds(us: u64) -> f64 {
    us as f64 / 1e6
}

/// An `f32` from a device as the `f64` it was written as (`2.8`, not
/// `2.799999952316284`): [`sma_daq::protocol::wide`], re-exported where the
/// reports use it.
pub use sma_daq::protocol::wide;

mod report;
pub use report::{Electrical, GoalRun, StandaloneReport, TableSummary};

/// Why a standalone run did not complete.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The device lacks what a standalone run needs.
    #[error("{port}: the device does not support standalone runs (no '{capability}' capability)")]
    Unsupported {
        /// Its port.
        port: String,
        /// The capability it lacks.
        capability: &'static str,
    },
    /// The device has no policy table.
    #[error(
        "{port}: the device has no policy table; put one there with `sma flash --policy FILE --port {port}` (Python: Daq.flash(policy))"
    )]
    NoTable {
        /// Its port.
        port: String,
    },
    /// Asking for the table or starting the stream failed.
    #[error(transparent)]
    Start(DaqError),
    /// A goal's run failed or was stopped; what ran before is reported.
    #[error("{source}")]
    Daq {
        /// The goals that ran.
        report: Box<StandaloneReport>,
        /// The driver's error.
        source: DaqError,
    },
}

impl RunError {
    /// The driver's error behind it, if there is one.
    pub fn daq(&self) -> Option<&DaqError> {
        match self {
            RunError::Start(e) | RunError::Daq { source: e, .. } => Some(e),
            _ => None,
        }
    }
}

//! Standalone runs on a device (`RunToGoal`: the device reaches each goal
//! by its own table), measured on the device's stream, once for `sma run`
//! and `Daq.run`: the goals, their checks, the run and its typed report.

use sma_daq::driver::{Daq, DaqError};
use sma_daq::protocol::{Request, RunReport as DeviceRun, Sample, TableInfo, capability};
use sma_policy::settle::{Settle, SettleSummary};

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
}

/// [`RunOptions`] checked, in fractions.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    goals: Vec<f64>,
    tolerance: Option<f64>,
    max_actions: u16,
    rate_hz: Option<f64>,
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
            match run_goal(daq, goal, tolerance, self.max_actions, &table, on_sample).await {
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
        let tolerance = self.tolerance.unwrap_or(wide(table.tolerance));
        let rate = self
            .rate_hz
            .unwrap_or_else(|| daq.stream_hz(RUN_RATE_HZ, 1.0));
        daq.start_stream(rate).await.map_err(RunError::Start)?;
        Ok((table, rate, tolerance))
    }
}

/// One goal: run, with its samples followed by the settling tracker.
async fn run_goal(
    daq: &mut Daq,
    goal: f64,
    tolerance: f64,
    max_actions: u16,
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
    let report = daq
        .run_to_goal(goal, tolerance, max_actions, wide(table.hold_s), &mut |s| {
            streamed.push((seconds(s.time_us), wide(s.strain), wide(s.temperature_c)));
            on_sample(s)
        })
        .await?;
    Ok(GoalRun::new(goal, tolerance, &report, &streamed, caps))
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

/// What a sample's electrical channels carry, by the device's
/// capabilities.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Electrical {
    /// Voltage across the wire as measured, V.
    pub measured_voltage_v: Option<f64>,
    /// Current through the wire as measured, A.
    pub current_a: Option<f64>,
}

impl Electrical {
    /// Nothing measured (a simulated wire).
    pub const NONE: Electrical = Electrical {
        measured_voltage_v: None,
        current_a: None,
    };

    /// The wire's resistance `V / I`, Ω, with the measured voltage where
    /// there is one, else `commanded_v`; `None` without a current or below
    /// 10 mA ([`sma_model::physics::measured_resistance_ohm`]).
    pub fn resistance_ohm(&self, commanded_v: f64) -> Option<f64> {
        let across = self.measured_voltage_v.unwrap_or(commanded_v);
        sma_model::physics::measured_resistance_ohm(across, self.current_a?)
    }

    /// What an observation carries.
    pub fn of(obs: &sma_rl::plant::Observation) -> Self {
        Self {
            measured_voltage_v: obs.measured_voltage_v,
            current_a: obs.current_a,
        }
    }

    /// What a device's sample carries, by the device's `capabilities`.
    pub fn of_sample(s: &Sample, capabilities: u32) -> Self {
        Self {
            measured_voltage_v: (capabilities & capability::MEASURES_VOLTAGE != 0
                && s.voltage_v.is_finite())
            .then(|| wide(s.voltage_v)),
            current_a: s.has_current().then(|| wide(s.current_a)),
        }
    }
}

/// One goal of a standalone run, as the device's stream measured it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct GoalRun {
    /// The goal, fraction (`goal_pct` in the report).
    #[serde(rename = "goal_pct", serialize_with = "pct")]
    pub goal: f64,
    /// Its tolerance, ± fraction (`tolerance_pct`).
    #[serde(rename = "tolerance_pct", serialize_with = "pct")]
    pub tolerance: f64,
    /// Whether the device ended within tolerance.
    pub reached: bool,
    /// Settling time, s of device time: from the run's start to the last
    /// entry into the band; `None` if not reached.
    pub settle_s: Option<f64>,
    /// The hottest the wire was on the way, °C.
    pub peak_temperature_c: f64,
    /// Actions the device took.
    pub actions: u16,
    /// Strain at the end, fraction (`final_pct`).
    #[serde(rename = "final_pct", serialize_with = "pct")]
    pub final_strain: f64,
    /// Final strain minus the goal, fraction (`error_pct`).
    #[serde(rename = "error_pct", serialize_with = "pct")]
    pub error: f64,
    /// Temperature at the end, °C.
    pub temperature_c: f64,
    /// The voltage in force at the end, V.
    pub voltage_v: f64,
    /// Voltage across the wire as measured at the end, V.
    pub measured_voltage_v: Option<f64>,
    /// Current as measured at the end, A.
    pub current_a: Option<f64>,
    /// Resistance at the end, Ω (with a current).
    pub resistance_ohm: Option<f64>,
    /// When the device took the run, s on its clock.
    pub started_s: f64,
    /// When it reported the end, s on its clock.
    pub ended_s: f64,
    /// `ended_s - started_s`.
    pub device_time_s: f64,
    /// The device's last sample of the run.
    #[serde(skip)]
    pub end_sample: Sample,
}

impl GoalRun {
    fn new(
        goal: f64,
        tolerance: f64,
        report: &DeviceRun,
        streamed: &[(f64, f64, f64)],
        capabilities: u32,
    ) -> Self {
        let s = report.sample;
        let t = seconds(s.time_us);
        let start = seconds(report.started_us).min(t);
        let mut settle = Settle::new(goal, tolerance, start);
        // The wire at the start: the last sample before it (placed at the
        // start), else the first of the run.
        if let Some(&(_, strain, temperature_c)) = streamed.iter().rev().find(|p| p.0 <= start) {
            settle.sample(start, strain, temperature_c);
        }
        for &(ts, strain, temperature_c) in streamed.iter().filter(|p| p.0 > start && p.0 < t) {
            settle.sample(ts, strain, temperature_c);
        }
        let strain = wide(s.strain);
        settle.sample(t, strain, wide(s.temperature_c));
        let electrical = Electrical::of_sample(&s, capabilities);
        let voltage_v = wide(s.commanded_v);
        Self {
            goal,
            tolerance,
            reached: report.reached,
            settle_s: settle.settle_s().filter(|_| report.reached),
            peak_temperature_c: settle.peak_c(),
            actions: report.actions,
            final_strain: strain,
            error: strain - goal,
            temperature_c: wide(s.temperature_c),
            voltage_v,
            measured_voltage_v: electrical.measured_voltage_v,
            current_a: electrical.current_a,
            resistance_ohm: electrical.resistance_ohm(voltage_v),
            started_s: start,
            ended_s: t,
            device_time_s: t - start,
            end_sample: s,
        }
    }
}

/// A device's policy table, as reports name it (`sma run --json`,
/// `Daq.table()`, `Daq.flash()`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TableSummary {
    /// Slot: `"A"` or `"B"`.
    pub slot: &'static str,
    /// Generation: 0 for a table programmed by a probe, then one more per
    /// transfer.
    pub generation: u32,
    /// Image length, bytes.
    pub length: u32,
    /// CRC-32 of the image.
    pub crc32: u32,
    /// Strain nodes.
    pub strain_nodes: u16,
    /// Second-coordinate nodes.
    pub second_nodes: u16,
    /// Goal nodes.
    pub goal_nodes: u16,
    /// Actions (voltages).
    pub actions: u16,
    /// The tolerance it was learned for, ± % strain.
    pub tolerance_pct: f64,
    /// Duration of one action, s.
    pub hold_s: f64,
}

impl From<&TableInfo> for TableSummary {
    fn from(t: &TableInfo) -> Self {
        let [strain_nodes, second_nodes, goal_nodes, actions] = t.counts;
        Self {
            slot: if t.slot == 0 { "A" } else { "B" },
            generation: t.generation,
            length: t.length,
            crc32: t.crc32,
            strain_nodes,
            second_nodes,
            goal_nodes,
            actions,
            tolerance_pct: wide(t.tolerance * 100.0),
            hold_s: wide(t.hold_s),
        }
    }
}

impl TableSummary {
    /// One line: `slot A generation 2, 1128 bytes, CRC-32 0x…`.
    pub fn line(&self) -> String {
        format!(
            "slot {} generation {}, {} bytes, CRC-32 {:#010x}",
            self.slot, self.generation, self.length, self.crc32
        )
    }
}

/// What a standalone run of several goals found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StandaloneReport {
    /// Every goal that ran, in order.
    pub goals: Vec<GoalRun>,
    /// Goals asked for (more than ran if an error stopped the run).
    pub goals_planned: usize,
    /// Whether every goal asked for was reached.
    pub reached: bool,
    /// Goals reached.
    pub reached_count: usize,
    /// Mean settling time over the goals reached, s.
    pub mean_settle_s: Option<f64>,
    /// Their 95th percentile, s.
    pub p95_settle_s: Option<f64>,
    /// The longest, s.
    pub max_settle_s: Option<f64>,
    /// Mean actions a goal over the goals that ran.
    pub mean_actions: Option<f64>,
    /// The hottest the wire was in the whole run, °C.
    pub peak_temperature_c: Option<f64>,
    /// The stream's rate, samples per device second.
    pub stream_rate_hz: f64,
    /// The device's over-temperature cutoff in force, °C.
    pub max_temperature_c: f64,
    /// The table it ran.
    pub table: TableSummary,
    /// The error that stopped the run, if one did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl StandaloneReport {
    fn new(
        goals: Vec<GoalRun>,
        planned: usize,
        stream_rate_hz: f64,
        max_temperature_c: f32,
        table: &TableInfo,
        error: Option<&DaqError>,
    ) -> Self {
        let mut settles: Vec<f64> = goals.iter().filter_map(|g| g.settle_s).collect();
        let summary = SettleSummary::of(&mut settles);
        let reached_count = goals.iter().filter(|g| g.reached).count();
        let peak = goals
            .iter()
            .map(|g| g.peak_temperature_c)
            .filter(|t| !t.is_nan())
            .reduce(f64::max);
        Self {
            reached: reached_count == planned,
            reached_count,
            goals_planned: planned,
            mean_settle_s: summary.map(|s| s.mean_s),
            p95_settle_s: summary.map(|s| s.p95_s),
            max_settle_s: summary.map(|s| s.max_s),
            mean_actions: (!goals.is_empty()).then(|| {
                goals.iter().map(|g| f64::from(g.actions)).sum::<f64>() / goals.len() as f64
            }),
            peak_temperature_c: peak,
            stream_rate_hz,
            max_temperature_c: wide(max_temperature_c),
            table: table.into(),
            error: error.map(ToString::to_string),
            goals,
        }
    }

    /// The report as JSON: what `sma run --json` writes and `Daq.run`
    /// returns. The last goal's fields stand at the top level too (all of
    /// them for a run of one goal), beside the run's own.
    pub fn to_json(&self) -> serde_json::Value {
        let mut out = match self.goals.last() {
            Some(g) => serde_json::to_value(g).expect("a goal serialises"),
            None => serde_json::json!({}),
        };
        let run = serde_json::to_value(self).expect("a run report serialises");
        if let (Some(out), serde_json::Value::Object(run)) = (out.as_object_mut(), run) {
            out.extend(run);
        }
        out
    }
}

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

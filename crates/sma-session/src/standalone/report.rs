//! The typed report of a standalone run: each goal ([`GoalRun`]), the
//! table ([`TableSummary`]) and the run's summary ([`StandaloneReport`]).

use sma_daq::driver::DaqError;
use sma_daq::protocol::{RunReport as DeviceRun, Sample, TableInfo, capability};
use sma_policy::settle::{Settle, SettleSummary};

use super::{pct, seconds, wide};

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
    /// What the device closed its loop on (`--sensor`).
    pub sensor: &'static str,
    /// Whether the device ended within tolerance (by its estimate, on a
    /// resistive sensor).
    pub reached: bool,
    /// Settling time, s of device time: from the run's start to the last
    /// entry into the band; `None` if not reached.
    pub settle_s: Option<f64>,
    /// The hottest the wire was on the way, °C.
    pub peak_temperature_c: f64,
    /// Actions the device took.
    pub actions: u16,
    /// Strain at the end, fraction (`final_pct`): the estimate, on a
    /// resistive sensor.
    #[serde(rename = "final_pct", serialize_with = "pct")]
    pub final_strain: f64,
    /// On a resistive sensor, the strain the position sensor measured
    /// after the run, %, where the device has one.
    pub measured_final_pct: Option<f64>,
    /// It minus the goal, %.
    pub measured_error_pct: Option<f64>,
    /// Whether it is within the tolerance.
    pub measured_reached: Option<bool>,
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
    pub(super) fn new(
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
            sensor: sma_model::Sensor::Position.name(),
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
            measured_final_pct: None,
            measured_error_pct: None,
            measured_reached: None,
            started_s: start,
            ended_s: t,
            device_time_s: t - start,
            end_sample: s,
        }
    }
}

impl GoalRun {
    /// A sensed run's goal (`sensor`), with the sample read after it: its
    /// strain, where the position sensor measured one, beside the estimate.
    pub(super) fn measured(&mut self, sensor: sma_model::Sensor, after: Sample) {
        self.sensor = sensor.name();
        let sensed = after.status & sma_daq::protocol::status::SENSED != 0;
        if sensed || !after.strain.is_finite() {
            return;
        }
        let strain = wide(after.strain);
        self.measured_final_pct = Some(strain * 100.0);
        self.measured_error_pct = Some((strain - self.goal) * 100.0);
        self.measured_reached = Some((strain - self.goal).abs() <= self.tolerance);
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
    /// On a resistive sensor, the goals the position sensor measured
    /// within the tolerance, where it measured every goal.
    pub measured_reached_count: Option<usize>,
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
    pub(super) fn new(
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
        let measured: Option<Vec<bool>> = goals.iter().map(|g| g.measured_reached).collect();
        let measured_reached_count = measured
            .filter(|m| !m.is_empty())
            .map(|m| m.into_iter().filter(|&r| r).count());
        let peak = goals
            .iter()
            .map(|g| g.peak_temperature_c)
            .filter(|t| !t.is_nan())
            .reduce(f64::max);
        Self {
            reached: reached_count == planned,
            reached_count,
            measured_reached_count,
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

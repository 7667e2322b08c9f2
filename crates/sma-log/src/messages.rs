//! The messages of a session's topics, their schemas and topics.

use sma_rl::learn::{ActionRecord, EpisodeRecord};
use sma_rl::plant::Observation;

/// Topic of measurements.
pub const SAMPLES: &str = "/sma/samples";
/// Topic of actions.
pub const ACTIONS: &str = "/sma/actions";
/// Topic of episodes (and test cases).
pub const EPISODES: &str = "/sma/episodes";
/// Topic of goals with their tolerance band.
pub const GOAL: &str = "/sma/goal";
/// Topics of an assembly's wires, one per wire (`sma test --assembly …
/// --log`): wire `i` on `WIRES[i]`.
pub const WIRES: [&str; 3] = ["/sma/wire/0", "/sma/wire/1", "/sma/wire/2"];
/// Topic of an assembly's pose and load.
pub const POSE: &str = "/sma/assembly";

/// A message of one topic: its fields are the message, its derived JSON
/// Schema (doc comments become descriptions) is the channel's schema.
pub trait Message: serde::Serialize + serde::de::DeserializeOwned + schemars::JsonSchema {
    /// The topic it is logged on.
    const TOPIC: &'static str;
    /// The MCAP schema name (`sma.Sample`, …).
    const SCHEMA_NAME: &'static str;
}

/// A measurement: the message of `/sma/samples`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "sma.Sample")]
pub struct Sample {
    /// plant time, s
    pub t_s: f64,
    /// voltage held, V
    pub voltage_v: f64,
    /// measured temperature, °C
    pub temperature_c: f64,
    /// strain, %: measured, or the estimate a `--sensor resistance…` session closes its loop on
    pub strain_pct: f64,
    /// wire length, mm
    pub length_mm: f64,
    /// the position sensor's strain beside an estimated `strain_pct`, % (absent otherwise)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_strain_pct: Option<f64>,
    /// voltage across the wire as measured, V (absent where the device does not measure it)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measured_voltage_v: Option<f64>,
    /// current through the wire as measured, A (absent without current sense)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub current_a: Option<f64>,
    /// wire resistance V / I, Ω (absent without a measured current, or below 10 mA)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resistance_ohm: Option<f64>,
}

/// What a measurement's electrical channels carry (one type for the session
/// and its logs).
pub use sma_session::standalone::Electrical;

/// A learning or test action: the message of `/sma/actions`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "sma.Action")]
pub struct Action {
    /// episode (or test case) from 1
    pub episode: u64,
    /// action within the episode, from 1
    pub step: u64,
    /// state cell before the action (-1 for baselines)
    pub state: i64,
    /// goal strain, %
    pub goal_pct: f64,
    /// action index (-1 for baselines)
    pub action: i64,
    /// voltage held, V
    pub voltage_v: f64,
    /// reward for the pursued goal
    pub reward: f64,
    /// exploration rate in force
    pub epsilon: f64,
    /// strain after the action, %
    pub strain_pct: f64,
    /// temperature after the action, °C
    pub temperature_c: f64,
}

/// An episode or test case: the message of `/sma/episodes`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "sma.Episode")]
pub struct Episode {
    /// episode (or test case) from 1
    pub episode: u64,
    /// goal strain, %
    pub goal_pct: f64,
    /// goal tolerance, ± %
    pub tolerance_pct: f64,
    /// actions taken
    pub actions: u64,
    /// goal reached
    pub success: bool,
    /// exploration rate
    pub epsilon: f64,
    /// test case: settling time, s (absent for a learning episode, and
    /// for a case that did not end within tolerance)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settle_s: Option<f64>,
    /// test case: highest measured temperature, °C
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_temperature_c: Option<f64>,
}

impl Episode {
    /// The record of a test case numbered `episode`, at `tolerance` (a
    /// fraction).
    pub fn of_case(episode: u64, result: &sma_rl::eval::CaseResult, tolerance: f64) -> Self {
        Self {
            episode,
            goal_pct: result.goal_pct,
            tolerance_pct: tolerance * 100.0,
            actions: u64::from(result.actions),
            success: result.success,
            epsilon: 0.0,
            settle_s: result.settle_s.filter(|s| s.is_finite()),
            peak_temperature_c: Some(result.peak_temperature_c).filter(|t| t.is_finite()),
        }
    }
}

/// A goal with its tolerance band: the message of `/sma/goal`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "sma.Goal")]
pub struct Goal {
    /// plant time the goal was set, s
    pub t_s: f64,
    /// goal strain, %
    pub goal_pct: f64,
    /// lower edge of the tolerance band, %
    pub lower_pct: f64,
    /// upper edge of the tolerance band, %
    pub upper_pct: f64,
}

/// One wire of an assembly at one sample: the message of `/sma/wire/<i>`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "sma.WireSample")]
pub struct WireSample {
    /// plant time, s
    pub t_s: f64,
    /// the wire's index in the assembly
    pub wire: u32,
    /// voltage held on this wire, V
    pub voltage_v: f64,
    /// its temperature, °C
    pub temperature_c: f64,
    /// its austenite fraction, 0-1
    pub phase_fraction: f64,
    /// its stress, MPa
    pub stress_mpa: f64,
    /// its force, N
    pub force_n: f64,
    /// its contraction (transformation, elastic and thermal), %
    pub strain_pct: f64,
    /// its end-to-end length, mm
    pub length_mm: f64,
    /// the shift of its transformation temperatures by its stress, °C
    pub shift_c: f64,
    /// whether it carries no load
    pub slack: bool,
    /// electrical energy given to it so far, J
    pub energy_j: f64,
}

/// An assembly's output and load at one sample: the message of `/sma/assembly`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "sma.AssemblyPose")]
pub struct AssemblyPose {
    /// plant time, s
    pub t_s: f64,
    /// a pair's joint position toward wire 0 from mid-span, or a platform's centre rise, mm
    pub position_mm: f64,
    /// the same as a percentage of the wire length, %
    pub position_pct: f64,
    /// a platform's tilt about x, degrees (0 for a pair)
    pub tilt_x_deg: f64,
    /// a platform's tilt about y, degrees (0 for a pair)
    pub tilt_y_deg: f64,
    /// the load's force, N
    pub force_n: f64,
    /// bit i: wire i slack; bit 8+i: wire i overloaded; bit 16: unsolved
    pub faults: u32,
    /// a pair's goal position, % of the wire length
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_pct: Option<f64>,
    /// a platform's goal tilt about x, degrees
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_tilt_x_deg: Option<f64>,
    /// a platform's goal tilt about y, degrees
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_tilt_y_deg: Option<f64>,
}

impl Message for WireSample {
    const TOPIC: &'static str = WIRES[0];
    const SCHEMA_NAME: &'static str = "sma.WireSample";
}
impl Message for AssemblyPose {
    const TOPIC: &'static str = POSE;
    const SCHEMA_NAME: &'static str = "sma.AssemblyPose";
}

impl Message for Sample {
    const TOPIC: &'static str = SAMPLES;
    const SCHEMA_NAME: &'static str = "sma.Sample";
}
impl Message for Action {
    const TOPIC: &'static str = ACTIONS;
    const SCHEMA_NAME: &'static str = "sma.Action";
}
impl Message for Episode {
    const TOPIC: &'static str = EPISODES;
    const SCHEMA_NAME: &'static str = "sma.Episode";
}
impl Message for Goal {
    const TOPIC: &'static str = GOAL;
    const SCHEMA_NAME: &'static str = "sma.Goal";
}

/// The JSON Schema of `M`, as stored in a log: derived from the type
/// (draft 2020-12, root `"type": "object"`, every field required).
pub fn schema<M: Message>() -> serde_json::Value {
    schemars::schema_for!(M).to_value()
}

/// One topic's channel: its topic, schema name and schema.
pub struct Topic {
    /// The topic.
    pub topic: &'static str,
    /// The MCAP schema name.
    pub schema_name: &'static str,
    /// Its JSON Schema.
    pub schema: fn() -> serde_json::Value,
}

const fn topic<M: Message>() -> Topic {
    Topic {
        topic: M::TOPIC,
        schema_name: M::SCHEMA_NAME,
        schema: schema::<M>,
    }
}

/// Every topic, in the order the channels are written.
pub const TOPICS: &[Topic] = &[
    topic::<Sample>(),
    topic::<Action>(),
    topic::<Episode>(),
    topic::<Goal>(),
];

/// Plant seconds as log-time nanoseconds.
pub fn plant_ns(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 {
        (t_s * 1e9).round() as u64
    } else {
        0
    }
}

impl Sample {
    /// A measurement with what the device measured of the wire's electrics
    /// (`voltage_v` is the voltage commanded); the resistance is `V / I`,
    /// with the measured voltage where there is one. `position_strain`: the
    /// position sensor's strain beside an estimated `strain`, fraction.
    pub fn measured(
        t_s: f64,
        voltage_v: f64,
        temperature_c: f64,
        (strain, position_strain): (f64, Option<f64>),
        length_mm: f64,
        e: Electrical,
    ) -> Self {
        Sample {
            t_s,
            voltage_v,
            temperature_c,
            strain_pct: strain * 100.0,
            length_mm,
            position_strain_pct: position_strain.map(|s| s * 100.0),
            measured_voltage_v: e.measured_voltage_v,
            current_a: e.current_a,
            resistance_ohm: e.resistance_ohm(voltage_v),
        }
    }

    /// The sample of an observation of a wire `length_mm` long (its length
    /// from the position sensor's strain where there is one).
    pub fn of_observation(obs: &Observation, length_mm: f64) -> Self {
        Self::measured(
            obs.time_s,
            obs.voltage_v,
            obs.temperature_c,
            (obs.strain, obs.position_strain),
            length_mm * (1.0 - obs.position_strain.unwrap_or(obs.strain)),
            Electrical::of(obs),
        )
    }
}

impl Action {
    /// The record of a learning action.
    pub fn of_record(r: &ActionRecord) -> Self {
        let o = &r.observation;
        Self {
            episode: r.episode,
            step: u64::from(r.step),
            state: r.state as i64,
            goal_pct: r.goal * 100.0,
            action: r.action as i64,
            voltage_v: r.voltage_v,
            reward: r.reward,
            epsilon: r.epsilon,
            strain_pct: o.strain * 100.0,
            temperature_c: o.temperature_c,
        }
    }
}

impl Episode {
    /// The record of a learning episode with goals of `tolerance` (a
    /// fraction).
    pub fn of_record(record: &EpisodeRecord, tolerance: f64) -> Self {
        Self {
            episode: record.episode,
            goal_pct: record.goal * 100.0,
            tolerance_pct: tolerance * 100.0,
            actions: u64::from(record.actions),
            success: record.success,
            epsilon: record.epsilon,
            settle_s: None,
            peak_temperature_c: None,
        }
    }
}

impl Goal {
    /// `goal` (fraction) at plant time `t_s` with its band of ± `tolerance`.
    pub fn new(t_s: f64, goal: f64, tolerance: f64) -> Self {
        Goal {
            t_s,
            goal_pct: goal * 100.0,
            lower_pct: (goal - tolerance) * 100.0,
            upper_pct: (goal + tolerance) * 100.0,
        }
    }
}

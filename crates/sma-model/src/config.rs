//! The whole model configuration: every constant a user may change.

use crate::density::{DENSITY_VALUES, DensityParams};
use crate::error::{ParamError, positive};
use crate::physics::PhysicsParams;
use crate::preisach::PreisachParams;
use crate::tanh::TanhParams;
use crate::wire::WireParams;

/// The power supply of the rig.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct SupplyParams {
    /// Highest voltage the supply delivers, V (thesis: 0.00–2.80 V).
    pub max_voltage_v: f64,
}

impl SupplyParams {
    /// The thesis' supply.
    pub const THESIS: SupplyParams = SupplyParams { max_voltage_v: 2.8 };

    /// Checks the values; the error names the `supply.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("supply.max_voltage_v", self.max_voltage_v)?;
        Ok(())
    }
}

impl Default for SupplyParams {
    fn default() -> Self {
        Self::THESIS
    }
}

/// Calibration of a rig's sensors: what a DAQ device applies to turn raw
/// ADC counts into temperature and contraction (and what the virtual device
/// uses to make its counts).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct SensorParams {
    /// Thermocouple gain, °C per count.
    pub thermocouple_c_per_count: f64,
    /// Thermocouple offset: °C at 0 counts.
    pub thermocouple_offset_c: f64,
    /// Position transducer gain, mm per count.
    pub position_mm_per_count: f64,
    /// Position transducer reading at the un-actuated length, counts.
    pub position_zero_counts: f64,
}

impl SensorParams {
    /// 0.01 °C and 0.1 µm per count, zero offsets.
    pub const DEFAULT: SensorParams = SensorParams {
        thermocouple_c_per_count: 0.01,
        thermocouple_offset_c: 0.0,
        position_mm_per_count: 0.0001,
        position_zero_counts: 0.0,
    };

    /// Checks the values; the error names the `sensors.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (key, v) in [
            (
                "sensors.thermocouple_c_per_count",
                self.thermocouple_c_per_count,
            ),
            ("sensors.position_mm_per_count", self.position_mm_per_count),
        ] {
            crate::error::finite(key, v)?;
            if v == 0.0 {
                return Err(ParamError::new(key, v, "must not be zero"));
            }
        }
        crate::error::finite("sensors.thermocouple_offset_c", self.thermocouple_offset_c)?;
        crate::error::finite("sensors.position_zero_counts", self.position_zero_counts)?;
        if libm::trunc(self.position_zero_counts) != self.position_zero_counts
            || self.position_zero_counts.abs() > 2.0e9
        {
            return Err(ParamError::new(
                "sensors.position_zero_counts",
                self.position_zero_counts,
                "must be a whole number of counts",
            ));
        }
        Ok(())
    }
}

impl Default for SensorParams {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// The physical range and meaning of one configuration key: values outside
/// `min..=max` are refused by [`ModelConfig::validate`] with `reason`, which
/// states the range and its unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyRange {
    /// Full key, `section.name`.
    pub key: &'static str,
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
    /// Unit of `min` and `max`.
    pub unit: &'static str,
    /// The refusal, naming the range: "is outside its physical range 1e-3
    /// to 10 m".
    pub reason: &'static str,
    /// What the key means, as `sma config` prints it above the key.
    pub meaning: &'static str,
}

/// A configuration key whose value is a list of numbers
/// ([`ModelConfig::LIST_KEYS`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ListKey {
    /// Full key, `section.name`.
    pub key: &'static str,
    /// Number of elements.
    pub len: usize,
    /// Smallest accepted element.
    pub min: f64,
    /// Largest accepted element.
    pub max: f64,
    /// Unit of each element.
    pub unit: &'static str,
    /// What the key means, as `sma config` prints it above the key.
    pub meaning: &'static str,
}

// The `KeyRange` of each entry of a key table (`config_keys!` below,
// `assembly_keys!` in `assembly::config`): its range, unit and meaning, and
// the refusal that names them.
macro_rules! key_ranges {
    ($($section:ident . $name:ident : $min:literal ..= $max:literal, $unit:literal, $meaning:literal;)*) => {
        &[$(KeyRange {
            key: concat!(stringify!($section), ".", stringify!($name)),
            min: $min,
            max: $max,
            unit: $unit,
            reason: concat!(
                "is outside its physical range ",
                stringify!($min),
                " to ",
                stringify!($max),
                " ",
                $unit
            ),
            meaning: $meaning,
        }),*]
    };
}
pub(crate) use key_ranges;

// One table, this macro's input below, is the source of every scalar key:
// its name, its field, its range and unit, its meaning. From it come
// `RANGES`, `ModelConfig::KEYS`, `ModelConfig::field_mut` (and so `get`,
// sma-py's keyword arguments) and the commented TOML of `sma config`: no
// second list to keep in step. An entry whose field does not exist does
// not compile; a key without a range or a meaning cannot be written.
macro_rules! config_keys {
    ($($section:ident . $name:ident : $min:literal ..= $max:literal, $unit:literal, $meaning:literal;)*) => {
        /// The physical range and meaning of every key, in the order of
        /// [`ModelConfig::KEYS`]. Wide enough for any wire, rig and sensor
        /// this project can drive (from a 1 µm fibre to a 10 mm bar,
        /// cryogenic to boiling coolant), narrow enough that no accepted
        /// value makes the model overflow (`tanh.h = 1e308` gave an
        /// infinite strain). Sign and ordering rules of each section
        /// (`ct_r_c > ct_l_c`, `A_f > A_s`, …) are checked as well.
        pub const RANGES: &[KeyRange] =
            key_ranges!($($section . $name : $min ..= $max, $unit, $meaning;)*);

        impl ModelConfig {
            /// Every key, as `section.name`, in the order of the structs.
            pub const KEYS: &'static [&'static str] =
                &[$(concat!(stringify!($section), ".", stringify!($name))),*];

            /// The field of a bare key name (unique across sections).
            fn field_by_name(&mut self, name: &str) -> Option<&mut f64> {
                Some(match name {
                    $(stringify!($name) => &mut self.$section.$name,)*
                    _ => return None,
                })
            }
        }
    };
}

config_keys! {
    wire.length_m: 1e-3 ..= 10.0, "m",
        "martensitic (un-actuated) length L; ΔL = ε L (Eq. 7)";
    wire.diameter_m: 1e-6 ..= 1e-2, "m",
        "wire diameter";
    wire.density_kg_per_m3: 1000.0 ..= 20000.0, "kg/m³",
        "density ρ (typical NiTi: 6450)";
    wire.specific_heat_j_per_kg_k: 100.0 ..= 5000.0, "J/(kg·K)",
        "specific heat c (typical NiTi: 837)";
    wire.resistance_ohm: 1e-3 ..= 1e4, "Ω",
        "electrical resistance R of the whole length";
    wire.convection_w_per_m2_k: 0.1 ..= 1e5, "W/(m²·K)",
        "convective heat-transfer coefficient h to the coolant";
    wire.ambient_c: -100.0 ..= 200.0, "°C",
        "coolant temperature T∞";
    supply.max_voltage_v: 0.01 ..= 100.0, "V",
        "highest voltage the supply delivers (thesis rig: 2.80)";
    tanh.h: 1e-4 ..= 0.1, "strain fraction",
        "H, height of the hysteretic part of the loop (Eq. 11–12)";
    tanh.ct_l_c: -100.0 ..= 300.0, "°C",
        "ct_l, centre of the cooling (left) branch";
    tanh.ct_r_c: -100.0 ..= 300.0, "°C",
        "ct_r, centre of the heating (right) branch; must be above ct_l";
    tanh.a_h_per_c: 1e-3 ..= 10.0, "1/°C",
        "a_h, steepness of both branches";
    tanh.s_h_per_c: -1e-3 ..= 1e-3, "strain fraction/°C",
        "s_h, reversible slope common to both branches";
    tanh.c_s: -0.1 ..= 0.1, "strain fraction",
        "c_s, strain offset";
    preisach.m_s_c: -100.0 ..= 300.0, "°C",
        "martensite start M_s (Table 2)";
    preisach.m_f_c: -100.0 ..= 300.0, "°C",
        "martensite finish M_f, below M_s";
    preisach.a_s_c: -100.0 ..= 300.0, "°C",
        "austenite start A_s, above M_f";
    preisach.a_f_c: -100.0 ..= 300.0, "°C",
        "austenite finish A_f, above A_s and M_s";
    preisach.strain_min: -0.1 ..= 0.1, "strain fraction",
        "strain of full martensite";
    preisach.strain_max: -0.1 ..= 0.1, "strain fraction",
        "strain of full austenite (0.033 = 3.3 %)";
    sensors.thermocouple_c_per_count: 1e-6 ..= 10.0, "°C/count",
        "thermocouple gain of the DAQ board";
    sensors.thermocouple_offset_c: -1000.0 ..= 1000.0, "°C",
        "thermocouple reading at 0 counts";
    sensors.position_mm_per_count: 1e-7 ..= 1.0, "mm/count",
        "position transducer gain";
    sensors.position_zero_counts: -2e9 ..= 2e9, "counts",
        "position reading at the un-actuated length";
    physics.latent_heat_j_per_kg: 0.0 ..= 1e5, "J/kg",
        "latent heat of transformation in the heat balance (0: off; Flexinol 24200)";
    physics.austenite_resistance_ratio: 0.5 ..= 2.0, "(ratio)",
        "resistance of the austenitic over the martensitic wire, length change included (1: off)";
    physics.resistance_tc_per_c: -0.01 ..= 0.01, "1/°C",
        "temperature coefficient of the resistance around 20 °C (0: off)";
    physics.r_phase_resistance_rise: 0.0 ..= 0.5, "(fraction)",
        "R-phase: resistance rise of austenite turned to R-phase on cooling, over the martensitic resistance (0: off)";
    physics.r_phase_start_c: -100.0 ..= 300.0, "°C",
        "R-phase: temperature below which austenite turns to R-phase (midpoint of the onset)";
    physics.r_phase_width_c: 0.1 ..= 50.0, "°C",
        "R-phase: width of its onset";
    physics.ambient_drift_c: 0.0 ..= 50.0, "°C",
        "amplitude of a sinusoidal drift of the coolant temperature (0: off)";
    physics.ambient_drift_period_s: 1.0 ..= 1e7, "s",
        "period of the coolant drift";
    physics.stress_mpa: 0.0 ..= 2000.0, "MPa",
        "bias stress on the wire";
    physics.reference_stress_mpa: 0.0 ..= 2000.0, "MPa",
        "stress at which the hysteresis constants hold (equal to stress_mpa: no shift)";
    physics.clausius_clapeyron_mpa_per_c: 1.0 ..= 50.0, "MPa/°C",
        "stress per °C of transformation-temperature shift (NiTi: 6–8)";
    density.lo_c: -100.0 ..= 300.0, "°C",
        "lowest temperature of the density's plane";
    density.hi_c: -100.0 ..= 300.0, "°C",
        "highest temperature of the density's plane, at least 2 °C above lo_c";
}

/// Every model constant, as read from a `--config` TOML file. Missing keys
/// take the thesis defaults; unknown keys are an error.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct ModelConfig {
    /// Wire geometry, material and coolant.
    pub wire: WireParams,
    /// Power supply.
    pub supply: SupplyParams,
    /// Tanh hysteresis constants (Eq. 11–12).
    pub tanh: TanhParams,
    /// Modified Preisach material parameters (Table 2).
    pub preisach: PreisachParams,
    /// Sensor calibration of a DAQ rig.
    pub sensors: SensorParams,
    /// Non-idealities of a real wire, each off by default.
    pub physics: PhysicsParams,
    /// A measured hysteron density (unused while all its masses are zero):
    /// when set, the learner's simulated wire is this Preisach model
    /// instead of tanh ([`learner_hysteresis`](Self::learner_hysteresis)).
    pub density: DensityParams,
}

impl ModelConfig {
    /// The keys whose value is a list, not a number: `density.cells`, the
    /// [`DENSITY_VALUES`] hysteron masses. They are not in
    /// [`KEYS`](Self::KEYS) (which [`get`](Self::get) and
    /// [`field_mut`](Self::field_mut) reach); each element must be finite
    /// and within `min..=max`.
    pub const LIST_KEYS: &'static [ListKey] = &[ListKey {
        key: "density.cells",
        len: DENSITY_VALUES,
        min: 0.0,
        max: crate::density::MAX_CELL_MASS,
        unit: "relative mass",
        meaning: "hysteron masses of the 136 cells with α ≥ β of a 16 × 16 grid over lo_c–hi_c, \
                  one line per α cell (switching up), each line from the coldest β cell (switching down); \
                  relative (normalised to a total of 1), spread bilinearly between cell centres; \
                  all 0: not used (`sma fit --model density` writes them)",
    }];

    /// The value behind a key, given as `section.name` or as the bare name
    /// (every name is unique across sections). `None` for an unknown key.
    pub fn field_mut(&mut self, key: &str) -> Option<&mut f64> {
        let name = match key.split_once('.') {
            Some((section, name)) => {
                let full = Self::KEYS
                    .iter()
                    .find(|k| k.split_once('.') == Some((section, name)))?;
                full.split_once('.').map(|(_, n)| n)?
            }
            None => key,
        };
        self.field_by_name(name)
    }

    /// The value behind a key (see [`field_mut`](Self::field_mut)).
    pub fn get(&self, key: &str) -> Option<f64> {
        let mut copy = *self;
        copy.field_mut(key).map(|v| *v)
    }

    /// The physical range of `key` (`section.name`), if it has one.
    pub fn range(key: &str) -> Option<&'static KeyRange> {
        RANGES.iter().find(|r| r.key == key)
    }

    /// Checks every section, then every key against its physical range
    /// ([`RANGES`]); the error names the offending key, its value and, for
    /// a range, the range.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.wire.validate()?;
        self.supply.validate()?;
        self.tanh.validate()?;
        self.preisach.validate()?;
        self.sensors.validate()?;
        self.physics.validate()?;
        self.density.validate()?;
        for r in RANGES {
            let v = self.get(r.key).unwrap_or(f64::NAN);
            if !(v >= r.min && v <= r.max) {
                return Err(ParamError::new(r.key, v, r.reason));
            }
        }
        Ok(())
    }
}

/// Reversal memory of the tanh model the learner's simulated wire runs.
pub const TANH_MEMORY: usize = 16;
/// Reversal memory of the Preisach model the learner's simulated wire runs.
pub const PREISACH_MEMORY: usize = 64;

impl ModelConfig {
    /// The name of the hysteresis model [`learner_hysteresis`](Self::learner_hysteresis)
    /// builds: `"density Preisach"` when `[density]` is set, else `"tanh"`.
    pub fn learner_model(&self) -> &'static str {
        if self.density.is_set() {
            "density Preisach"
        } else {
            "tanh"
        }
    }

    /// The hysteresis of the learner's simulated wire, fully martensitic at
    /// `temperature_c`: the Preisach model of `[density]` (strain range
    /// from `[preisach]`) when that section is set, else the tanh model of
    /// `[tanh]`.
    #[cfg(feature = "std")]
    pub fn learner_hysteresis(
        &self,
        temperature_c: f64,
    ) -> Result<std::boxed::Box<dyn crate::DynHysteresis>, ParamError> {
        Ok(std::boxed::Box::new(
            self.learner_hysteresis_value(temperature_c)?,
        ))
    }

    /// [`learner_hysteresis`](Self::learner_hysteresis) as a value that can
    /// be cloned (to run the model ahead of a wire).
    pub fn learner_hysteresis_value(
        &self,
        temperature_c: f64,
    ) -> Result<LearnerHysteresis, ParamError> {
        if self.density.is_set() {
            Ok(LearnerHysteresis::Preisach(crate::Preisach::from_density(
                self.preisach,
                &self.density,
                temperature_c,
            )?))
        } else {
            Ok(LearnerHysteresis::Tanh(crate::TanhHysteresis::new(
                self.tanh,
                temperature_c,
            )))
        }
    }
}

/// The learner's hysteresis model, one of the families a config describes
/// (see [`ModelConfig::learner_hysteresis_value`]).
// Held by value so that it is `no_std` without an allocator; a twin clones
// it whole either way.
///
/// With `serde`, a state holds the tanh model whole and the Preisach model
/// as its parameters and reversal memory (its plane, 80 kB, is recomputed
/// on reading, and the memory checked against it).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(into = "LearnerState", try_from = "LearnerState")
)]
pub enum LearnerHysteresis {
    /// The tanh branches of `[tanh]`.
    Tanh(crate::TanhHysteresis<TANH_MEMORY>),
    /// The Preisach model of `[density]`.
    Preisach(crate::Preisach<PREISACH_MEMORY>),
}

/// The serialized form of [`LearnerHysteresis`].
#[cfg(feature = "serde")]
#[allow(clippy::large_enum_variant)]
#[derive(serde::Serialize, serde::Deserialize)]
enum LearnerState {
    Tanh(crate::TanhHysteresis<TANH_MEMORY>),
    Preisach {
        params: crate::PreisachParams,
        memory: crate::ReversalMemory<crate::preisach::PreisachPoint, PREISACH_MEMORY>,
    },
}

#[cfg(feature = "serde")]
impl From<LearnerHysteresis> for LearnerState {
    fn from(h: LearnerHysteresis) -> Self {
        match h {
            LearnerHysteresis::Tanh(t) => LearnerState::Tanh(t),
            LearnerHysteresis::Preisach(p) => LearnerState::Preisach {
                params: *p.params(),
                memory: p.memory().clone(),
            },
        }
    }
}

#[cfg(feature = "serde")]
impl TryFrom<LearnerState> for LearnerHysteresis {
    type Error = ParamError;
    fn try_from(s: LearnerState) -> Result<Self, ParamError> {
        Ok(match s {
            LearnerState::Tanh(t) => LearnerHysteresis::Tanh(t),
            LearnerState::Preisach { params, memory } => {
                LearnerHysteresis::Preisach(crate::Preisach::from_memory(params, memory)?)
            }
        })
    }
}

macro_rules! each {
    ($self:ident, $h:ident => $e:expr) => {
        match $self {
            LearnerHysteresis::Tanh($h) => $e,
            LearnerHysteresis::Preisach($h) => $e,
        }
    };
}

impl crate::Hysteresis for LearnerHysteresis {
    fn reset_martensite(&mut self, temperature_c: f64) {
        each!(self, h => h.reset_martensite(temperature_c))
    }
    fn reset_austenite(&mut self, temperature_c: f64) {
        each!(self, h => h.reset_austenite(temperature_c))
    }
    fn update(&mut self, temperature_c: f64) -> f64 {
        each!(self, h => h.update(temperature_c))
    }
    fn strain(&self) -> f64 {
        each!(self, h => h.strain())
    }
    fn phase_fraction(&self) -> f64 {
        each!(self, h => h.phase_fraction())
    }
    fn temperature_c(&self) -> f64 {
        each!(self, h => h.temperature_c())
    }
    fn major_heating_strain(&self, temperature_c: f64) -> f64 {
        each!(self, h => h.major_heating_strain(temperature_c))
    }
    fn major_cooling_strain(&self, temperature_c: f64) -> f64 {
        each!(self, h => h.major_cooling_strain(temperature_c))
    }
    fn direction(&self) -> crate::Direction {
        each!(self, h => h.direction())
    }
    fn forgotten_reversals(&self) -> u64 {
        each!(self, h => h.forgotten_reversals())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_has_a_range_that_holds_its_default() {
        let keys: Vec<&str> = RANGES.iter().map(|r| r.key).collect();
        assert_eq!(keys, ModelConfig::KEYS, "one range per key, in order");
        let cfg = ModelConfig::default();
        for r in RANGES {
            let v = cfg.get(r.key).expect("known key");
            assert!(r.min < r.max && (r.min..=r.max).contains(&v), "{}", r.key);
        }
        cfg.validate().expect("defaults are valid");
    }

    #[test]
    fn out_of_range_values_are_refused_by_key_and_range() {
        let mut cfg = ModelConfig::default();
        cfg.tanh.h = 1e308;
        let e = cfg.validate().expect_err("refused");
        assert_eq!(e.key, "tanh.h");
        assert_eq!(e.value, 1e308);
        assert_eq!(
            e.reason,
            "is outside its physical range 1e-4 to 0.1 strain fraction"
        );
        let mut cfg = ModelConfig::default();
        cfg.sensors.thermocouple_c_per_count = -0.01;
        assert_eq!(
            cfg.validate().expect_err("refused").key,
            "sensors.thermocouple_c_per_count"
        );
        for bad in [-0.01, f64::NAN] {
            let mut cfg = ModelConfig::default();
            cfg.density.cells[3] = 1.0;
            cfg.density.cells[40] = bad;
            let e = cfg.validate().expect_err("refused");
            assert_eq!(e.key, "density.cells");
            assert!(e.value.is_nan() || e.value == bad);
        }
        let mut cfg = ModelConfig::default();
        cfg.density.hi_c = 400.0;
        assert_eq!(cfg.validate().expect_err("refused").key, "density.hi_c");
    }

    #[test]
    fn the_learner_runs_the_density_model_when_it_is_set() {
        use crate::Hysteresis;
        let mut cfg = ModelConfig::default();
        assert_eq!(cfg.learner_model(), "tanh");
        cfg.density.cells[DensityParams::index(12, 6)] = 1.0;
        assert_eq!(cfg.learner_model(), "density Preisach");
        let mut h = cfg.learner_hysteresis(21.0).expect("valid");
        // All the mass switches up between α cell centres 11 and 13.
        let d = cfg.density;
        assert_eq!(h.update(d.centre_c(11) - 1.0), 0.0);
        assert!((h.update(d.centre_c(13) + 1.0) - cfg.preisach.strain_max).abs() < 1e-12);
    }

    #[test]
    fn every_key_reaches_a_distinct_field() {
        let mut cfg = ModelConfig::default();
        for (i, key) in ModelConfig::KEYS.iter().enumerate() {
            *cfg.field_mut(key).expect("known key") = 1000.0 + i as f64;
            let bare = key.split_once('.').map(|(_, n)| n).expect("dotted");
            assert_eq!(cfg.get(bare), Some(1000.0 + i as f64), "{bare}");
        }
        for (i, key) in ModelConfig::KEYS.iter().enumerate() {
            assert_eq!(
                cfg.get(key),
                Some(1000.0 + i as f64),
                "{key} was overwritten"
            );
        }
        assert_eq!(cfg.get("tanh.length_m"), None);
        assert_eq!(cfg.get("density.cells"), None, "a list, not a scalar key");
        assert_eq!(cfg.get("nope"), None);
    }
}

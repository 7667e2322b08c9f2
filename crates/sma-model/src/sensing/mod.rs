//! Self-sensing: the wire's strain from its own electrical resistance
//! (docs/self-sensing.md).
//!
//! Two halves, both `no_std`:
//! - [`ElectricalSensing`] and [`FrontEnd`]: how a DAQ board measures the
//!   voltage across the wire and the current through it (ADCs of stated
//!   bits, a shunt with its amplifier, a probe current at 0 V, noise, the
//!   analogue front end's settling after a voltage change). The virtual
//!   rigs measure through them.
//! - [`StrainEstimator`]: the map from the measured resistance, and the
//!   thermocouple's temperature or the electrical power, to strain, as
//!   identified from a record ([`fit::fit`]) or from
//!   two known strains ([`StrainEstimator::two_point`]). The host's
//!   sessions and a device's standalone run evaluate the same map.
//!
//! The resistance of a wire, `R(ξ, T, ε)`, changes with its phase (the
//! austenite's resistivity differs from the martensite's by 10–20 %),
//! with temperature (its coefficient) and with its geometry (a wire that
//! contracts by `ε` at constant volume has `(1 − ε)²` of its resistance).
//! The model's [`PhysicsParams`](crate::PhysicsParams) lumps phase and
//! geometry into `austenite_resistance_ratio` (the strain follows the
//! phase), so [`PhysicsParams::resistance_ohm`](crate::PhysicsParams::resistance_ohm)
//! is the whole `R`.

pub mod fit;

use crate::rng::Rng;

/// Where a controller's strain comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum Sensor {
    /// A position transducer (an LVDT, a laser): the measured strain.
    #[default]
    Position,
    /// The wire's resistance (`V / I`) and the electrical power, no
    /// thermocouple: the temperature's share of the resistance is
    /// inferred from the power.
    Resistance,
    /// The wire's resistance and a thermocouple on the wire.
    #[cfg_attr(feature = "serde", serde(rename = "resistance+temperature"))]
    ResistanceTemperature,
}

impl Sensor {
    /// Every sensor.
    pub const ALL: [Sensor; 3] = [
        Sensor::Position,
        Sensor::Resistance,
        Sensor::ResistanceTemperature,
    ];

    /// The name `--sensor` takes: `position`, `resistance`,
    /// `resistance+temperature`.
    pub fn name(self) -> &'static str {
        match self {
            Sensor::Position => "position",
            Sensor::Resistance => "resistance",
            Sensor::ResistanceTemperature => "resistance+temperature",
        }
    }

    /// The sensor called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Whether the strain is estimated from the resistance.
    pub fn is_resistive(self) -> bool {
        self != Sensor::Position
    }

    /// The estimator input of a resistive sensor (`None` for the position).
    pub fn input(self) -> Option<EstimatorInput> {
        match self {
            Sensor::Position => None,
            Sensor::Resistance => Some(EstimatorInput::Power),
            Sensor::ResistanceTemperature => Some(EstimatorInput::Thermocouple),
        }
    }
}

/// What a resistive estimator takes the temperature from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum EstimatorInput {
    /// The thermocouple's reading.
    Thermocouple,
    /// The steady state of the electrical power `V × I`:
    /// `T∞ + P / (h A)` with the model's coolant and conductance.
    Power,
}

/// How a DAQ board measures the wire: two ADCs of `adc_bits` (the wire's
/// voltage through a divider, the shunt's through an amplifier), Gaussian
/// noise of `noise_lsb` counts on each, a probe current through the wire
/// while no heating voltage is applied (so that a wire at rest still has
/// a resistance), and a first-order front end that settles with
/// `settle_s` after each change of the applied voltage.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ElectricalSensing {
    /// Resolution of both ADCs, bits.
    pub adc_bits: u32,
    /// Full scale of the wire-voltage channel (after its divider), V.
    pub voltage_full_scale_v: f64,
    /// Shunt resistance, Ω.
    pub shunt_ohm: f64,
    /// Full scale of the shunt's amplified channel, referred to the shunt's
    /// voltage, V (the ADC's span over the amplifier's gain).
    pub shunt_full_scale_v: f64,
    /// Noise of each ADC reading, counts (standard deviation).
    pub noise_lsb: f64,
    /// ADC readings averaged into one measurement (oversampling; 1: none).
    pub averaged: u32,
    /// Probe current while the applied voltage is below what it drives
    /// itself, A (0: none, a wire at rest has no measured resistance).
    pub probe_current_a: f64,
    /// Gain of the voltage channel while probing (the probe's voltage is
    /// small), times.
    pub probe_gain: f64,
    /// Time constant of the front end after a voltage change, s.
    pub settle_s: f64,
}

impl ElectricalSensing {
    /// A bench DAQ of the kind the Nucleo board is: 12-bit ADCs over 3.3 V
    /// (the wire's voltage 1:1), a 0.1 Ω shunt amplified 20 times (so
    /// 1.65 A full scale), one count of noise, 16 readings averaged into
    /// each measurement, a 20 mA probe read with a gain of 32, and a 2 ms
    /// front end.
    pub const BENCH: ElectricalSensing = ElectricalSensing {
        adc_bits: 12,
        voltage_full_scale_v: 3.3,
        shunt_ohm: 0.1,
        shunt_full_scale_v: 3.3 / 20.0,
        noise_lsb: 1.0,
        averaged: 16,
        probe_current_a: 0.02,
        probe_gain: 32.0,
        settle_s: 0.002,
    };

    /// The model's own values: no quantisation, no noise, no settling, no
    /// probe (a wire at rest reads no current).
    pub const EXACT: ElectricalSensing = ElectricalSensing {
        adc_bits: 0,
        voltage_full_scale_v: 0.0,
        shunt_ohm: 0.0,
        shunt_full_scale_v: 0.0,
        noise_lsb: 0.0,
        averaged: 1,
        probe_current_a: 0.0,
        probe_gain: 1.0,
        settle_s: 0.0,
    };

    /// Perfect sensing: no quantisation, no noise, no settling, a probe of
    /// 20 mA (for tests of the estimator alone).
    pub const IDEAL: ElectricalSensing = ElectricalSensing {
        probe_current_a: 0.02,
        ..Self::EXACT
    };

    fn counts(&self) -> f64 {
        libm::ldexp(1.0, self.adc_bits as i32)
    }

    /// One reading of `value` on a channel of `full_scale`: clipped to the
    /// span, with noise, quantised (exact with 0 bits).
    fn read(&self, value: f64, full_scale: f64, rng: &mut Rng) -> f64 {
        if self.adc_bits == 0 || full_scale <= 0.0 {
            return value;
        }
        let n = self.counts();
        let lsb = full_scale / n;
        let k = self.averaged.max(1);
        let mut sum = 0.0;
        for _ in 0..k {
            let noise = if self.noise_lsb > 0.0 {
                self.noise_lsb * rng.normal()
            } else {
                0.0
            };
            sum += libm::round(value / lsb + noise).clamp(0.0, n - 1.0);
        }
        sum / f64::from(k) * lsb
    }

    /// The wire's voltage and current as the board reads them, with the
    /// wire at `resistance_ohm` and `applied_v` across it (V, A): the
    /// probe's where the applied voltage drives less than the probe
    /// current.
    pub fn measure(&self, applied_v: f64, resistance_ohm: f64, rng: &mut Rng) -> (f64, f64) {
        let r = resistance_ohm.max(1e-6);
        if self.probe_current_a > 0.0 && applied_v / r < self.probe_current_a {
            // The probe is a calibrated current source: its current is
            // known, its voltage read with the probe's gain.
            let i = self.probe_current_a;
            let gain = self.probe_gain;
            return (
                self.read(i * r * gain, self.voltage_full_scale_v, rng) / gain,
                i,
            );
        }
        let (v, i) = (applied_v, applied_v / r);
        let v_read = self.read(v, self.voltage_full_scale_v, rng);
        let i_read = if self.shunt_ohm > 0.0 {
            self.read(i * self.shunt_ohm, self.shunt_full_scale_v, rng) / self.shunt_ohm
        } else {
            i
        };
        (v_read, i_read)
    }
}

/// The analogue front end's state: what it reads settles from where it
/// stood at the last change of the applied voltage towards the wire's
/// values with [`ElectricalSensing::settle_s`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrontEnd {
    started: bool,
    applied_v: f64,
    changed_s: f64,
    from: (f64, f64),
    last: (f64, f64),
}

impl FrontEnd {
    /// The applied voltage changes to `applied_v` at `time_s`, the wire at
    /// `resistance_ohm`: the front end settles from what it read just
    /// before.
    pub fn switch(
        &mut self,
        sensing: &ElectricalSensing,
        time_s: f64,
        applied_v: f64,
        resistance_ohm: f64,
        rng: &mut Rng,
    ) {
        if self.started && applied_v == self.applied_v {
            return;
        }
        let before = if self.started {
            self.read(sensing, time_s, self.applied_v, resistance_ohm, rng)
        } else {
            sensing.measure(applied_v, resistance_ohm, rng)
        };
        self.started = true;
        self.from = before;
        self.last = before;
        self.applied_v = applied_v;
        self.changed_s = time_s;
    }

    /// A reading at time `time_s` of a wire at `resistance_ohm` with
    /// `applied_v` across it: `(voltage_v, current_a)` (a change of the
    /// applied voltage not announced by [`switch`](Self::switch) is taken
    /// to happen now).
    pub fn read(
        &mut self,
        sensing: &ElectricalSensing,
        time_s: f64,
        applied_v: f64,
        resistance_ohm: f64,
        rng: &mut Rng,
    ) -> (f64, f64) {
        if !self.started {
            // A front end found settled.
            self.started = true;
            self.applied_v = applied_v;
            self.changed_s = f64::NEG_INFINITY;
        } else if applied_v != self.applied_v {
            self.applied_v = applied_v;
            self.changed_s = time_s;
            self.from = self.last;
        }
        let (v, i) = sensing.measure(applied_v, resistance_ohm, rng);
        let k = if sensing.settle_s > 0.0 {
            libm::exp(-(time_s - self.changed_s).max(0.0) / sensing.settle_s)
        } else {
            0.0
        };
        let out = (v + (self.from.0 - v) * k, i + (self.from.1 - i) * k);
        self.last = out;
        out
    }
}

/// How close to a goal a controller stops: within `tolerance` on a
/// measured strain (`guard` 0), within half of it on an estimated one
/// (`guard` > 0, the map's three times its own error): the other half is
/// the estimate's, so that the wire ends within the tolerance, and most
/// often within half of it (docs/self-sensing.md: at `--tolerance 0.1`
/// the old stop at `tolerance − guard` left 57–78 % of cases within
/// ±0.05 %, this one 87–98 %). One rule for the host's loops and a
/// device's sensed run.
pub fn aim(tolerance: f64, guard: f64) -> f64 {
    if guard > 0.0 {
        0.5 * tolerance
    } else {
        tolerance
    }
}

/// The direction of the last change of the held voltage, as a hysteretic
/// resistance map is read in: every voltage held is noted
/// ([`command`](Self::command)); a voltage equal to the last one keeps the
/// direction. Starts at 0 V, not heating. One rule for the host's sessions
/// on a device and the device's own sensed run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Direction {
    held_v: f64,
    heating: bool,
}

impl Direction {
    /// Notes the voltage about to be held, V.
    pub fn command(&mut self, voltage_v: f64) {
        if voltage_v != self.held_v {
            self.heating = voltage_v > self.held_v;
            self.held_v = voltage_v;
        }
    }

    /// Whether the voltage last changed upwards.
    pub fn heating(&self) -> bool {
        self.heating
    }
}

/// Number of terms of the estimator's polynomial.
pub const ESTIMATOR_TERMS: usize = 6;

/// Reference temperature of the estimator's temperature term, °C.
pub const ESTIMATOR_REFERENCE_C: f64 = 20.0;

/// Most knots of a map's [`TemperatureKnots`].
pub const MAX_KNOTS: usize = 24;

/// The part of a map that follows the temperature piecewise linearly:
/// `Σⱼ Bⱼ(T) (dⱼ + eⱼ x)`, `Bⱼ` the hat functions on knots every `step_c`
/// from `first_c` (a temperature outside them is clamped to the nearest
/// end). An offset and a slope in `x` for every few degrees: what an
/// R-phase or any narrow change of the resistivity with temperature makes
/// of the map, which the polynomial's `y` and `y²` cannot follow (`physics`
/// docs; docs/self-sensing.md).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct TemperatureKnots {
    /// Temperature of the first knot, °C.
    pub first_c: f64,
    /// Spacing of the knots, °C.
    pub step_c: f64,
    /// Number of knots in use (2 … [`MAX_KNOTS`]).
    pub count: usize,
    /// The offsets `dⱼ`, strain (fraction); past `count`, 0.
    pub offset: [f64; MAX_KNOTS],
    /// The slopes `eⱼ`, strain per unit of `x`; past `count`, 0.
    pub slope: [f64; MAX_KNOTS],
}

impl TemperatureKnots {
    /// The two knots around `temperature_c` and the weight of the second:
    /// `(j, f)`, `Bⱼ = 1 − f`, `Bⱼ₊₁ = f`.
    pub fn locate(&self, temperature_c: f64) -> (usize, f64) {
        let last = self.count.clamp(2, MAX_KNOTS) - 1;
        let u = ((temperature_c - self.first_c) / self.step_c).clamp(0.0, last as f64);
        let j = (libm::floor(u) as usize).min(last - 1);
        (j, u - j as f64)
    }

    /// `Σⱼ Bⱼ(T) (dⱼ + eⱼ x)`.
    pub fn value(&self, x: f64, temperature_c: f64) -> f64 {
        let (j, f) = self.locate(temperature_c);
        let at = |k: usize| self.offset[k] + self.slope[k] * x;
        (1.0 - f) * at(j) + f * at(j + 1)
    }
}

/// The map from a measured resistance and temperature to strain:
/// `ε = Σ cₖ φₖ(x, y)` with `x = R / (1 + α (T − 20 °C)) / R_ref − 1`, `y = (T − 20 °C) / 100 °C`
/// and the terms `1, x, y, x y, x², y²`. `T` is the thermocouple's, or the
/// steady state of the power ([`EstimatorInput::Power`]). One set of
/// coefficients per direction of the last voltage change (heating,
/// cooling), which may be the same: a wire whose resistance–strain map is
/// hysteretic needs two. Where the temperature moves the map more sharply
/// than `y` and `y²` follow, [`knots`](Self::knots) add an offset and a
/// slope piecewise linear in the temperature, shared by both directions.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct StrainEstimator {
    /// Where the temperature comes from.
    pub input: EstimatorInput,
    /// The resistance `x` is relative to, Ω.
    pub reference_ohm: f64,
    /// Temperature coefficient the resistance is corrected by before the
    /// polynomial, `R / (1 + α (T − 20 °C))`, 1/°C (0 for a fitted map,
    /// whose temperature terms carry it).
    pub tc_per_c: f64,
    /// Coolant temperature for [`EstimatorInput::Power`], °C.
    pub ambient_c: f64,
    /// Conductance to the coolant, `h A`, for [`EstimatorInput::Power`], W/K.
    pub conductance_w_per_k: f64,
    /// Coefficients after a rise of the voltage (heating).
    pub heating: [f64; ESTIMATOR_TERMS],
    /// Coefficients after a fall of the voltage (cooling).
    pub cooling: [f64; ESTIMATOR_TERMS],
    /// The strain of a wire at rest (no heating voltage), fraction: what a
    /// board without a probe current reports for a wire at 0 V (it measures
    /// no resistance), if known.
    pub rest_strain: Option<f64>,
    /// The part piecewise linear in the temperature, if the map has one.
    #[cfg_attr(
        feature = "serde",
        serde(default, skip_serializing_if = "Option::is_none")
    )]
    pub knots: Option<TemperatureKnots>,
}

/// One measurement the estimator reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Voltage across the wire, V.
    pub voltage_v: f64,
    /// Current through it, A.
    pub current_a: f64,
    /// Thermocouple, °C (NaN without one).
    pub temperature_c: f64,
    /// Whether the voltage last changed upwards (a heating move).
    pub heating: bool,
    /// Whether a heating voltage is applied (`false` at rest, where only a
    /// probe current may flow).
    pub driven: bool,
}

impl StrainEstimator {
    /// How the map is made, for a report: `""` for one polynomial, else
    /// `", one map a direction (hysteretic)"` or `", piecewise in the
    /// temperature (N knots over A–B °C)"`.
    #[cfg(feature = "std")]
    pub fn shape(&self) -> std::string::String {
        match &self.knots {
            Some(k) => std::format!(
                ", piecewise in the temperature ({} knots over {:.1}–{:.1} °C)",
                k.count,
                k.first_c,
                k.first_c + k.step_c * (k.count.max(1) - 1) as f64
            ),
            None if self.heating != self.cooling => ", one map a direction (hysteretic)".into(),
            None => std::string::String::new(),
        }
    }

    /// The terms `φₖ(x, y)`.
    pub fn terms(x: f64, y: f64) -> [f64; ESTIMATOR_TERMS] {
        [1.0, x, y, x * y, x * x, y * y]
    }

    /// The `(x, y)` of a reading, if its resistance is measured (a current
    /// of at least 1 mA and finite values) and its temperature known.
    pub fn coordinates(&self, r: &Reading) -> Option<(f64, f64)> {
        if !(r.voltage_v.is_finite() && r.current_a.is_finite() && r.current_a.abs() >= 1e-3) {
            return None;
        }
        let ohm = r.voltage_v / r.current_a;
        let t = match self.input {
            EstimatorInput::Thermocouple => r.temperature_c,
            EstimatorInput::Power => {
                let p = if r.driven {
                    r.voltage_v * r.current_a
                } else {
                    0.0
                };
                self.ambient_c + p / self.conductance_w_per_k
            }
        };
        if !(ohm.is_finite() && t.is_finite() && self.reference_ohm > 0.0) {
            return None;
        }
        let ohm = ohm / (1.0 + self.tc_per_c * (t - ESTIMATOR_REFERENCE_C));
        Some((
            ohm / self.reference_ohm - 1.0,
            (t - ESTIMATOR_REFERENCE_C) / 100.0,
        ))
    }

    /// The strain of a reading, fraction; `None` where it has no measured
    /// resistance and the wire is not at rest (or the rest strain is
    /// unknown).
    pub fn estimate(&self, r: &Reading) -> Option<f64> {
        match self.coordinates(r) {
            Some((x, y)) => {
                let c = if r.heating {
                    &self.heating
                } else {
                    &self.cooling
                };
                let phi = Self::terms(x, y);
                let poly: f64 = c.iter().zip(phi.iter()).map(|(c, p)| c * p).sum();
                let knots = self
                    .knots
                    .as_ref()
                    .map_or(0.0, |k| k.value(x, ESTIMATOR_REFERENCE_C + 100.0 * y));
                Some(poly + knots)
            }
            None if !r.driven => self.rest_strain,
            None => None,
        }
    }

    /// The map from two known strains of a wire at rest, both measured
    /// with the same `input`: `cold` (resistance Ω, temperature °C, strain)
    /// and `hot`. It determines two constants: the strain's offset and its
    /// slope in the resistance corrected to 20 °C with the temperature
    /// coefficient `tc_per_c` (1/°C, taken from the wire's data, not from
    /// the points). `None` if the two resistances are within 0.5 % of each
    /// other (the record cannot tell strains apart).
    pub fn two_point(
        input: EstimatorInput,
        cold: (f64, f64, f64),
        hot: (f64, f64, f64),
        tc_per_c: f64,
        ambient_c: f64,
        conductance_w_per_k: f64,
    ) -> Option<Self> {
        let corrected =
            |(r, t, _): (f64, f64, f64)| r / (1.0 + tc_per_c * (t - ESTIMATOR_REFERENCE_C));
        let (rc, rh) = (corrected(cold), corrected(hot));
        if !(rc.is_finite() && rh.is_finite() && rc > 0.0) || ((rh - rc) / rc).abs() < 5e-3 {
            return None;
        }
        let reference_ohm = rc;
        // ε = ε_c + s x, x the resistance corrected to 20 °C.
        let slope = (hot.2 - cold.2) / (rh / reference_ohm - 1.0);
        let c = [cold.2, slope, 0.0, 0.0, 0.0, 0.0];
        Some(Self {
            input,
            reference_ohm,
            tc_per_c,
            ambient_c,
            conductance_w_per_k,
            heating: c,
            cooling: c,
            rest_strain: Some(cold.2),
            knots: None,
        })
    }
}

#[cfg(test)]
mod tests;

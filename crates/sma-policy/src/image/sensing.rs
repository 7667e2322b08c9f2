//! The sensing block of an image (flag bit 4): the policy's map from the
//! wire's resistance to its strain ([`StrainEstimator`]), so that a device
//! can close a standalone run on its own estimate (`RunToGoalSensed`,
//! docs/standalone.md). 19 `f64`, little-endian, after the header and the
//! model block, in the order of [`SENSING_FIELDS`]: what the temperature is
//! read from, the map's reference resistance, temperature coefficient,
//! coolant and conductance, its coefficients after heating and after
//! cooling, the strain of a wire at rest (NaN: unknown) and the guard a run
//! aims inside a tolerance by. A map with a part piecewise linear in the
//! temperature ([`TemperatureKnots`]) has the knots block after it (flag
//! bit 5): [`KNOTS_LEN`] bytes, in the order of [`KNOTS_FIELDS`].

use sma_model::sensing::{
    ESTIMATOR_TERMS, EstimatorInput, MAX_KNOTS, StrainEstimator, TemperatureKnots,
};

/// The fields of the sensing block, in its order (one `f64` each).
pub const SENSING_FIELDS: [&str; 19] = [
    "input",
    "reference_ohm",
    "tc_per_c",
    "ambient_c",
    "conductance_w_per_k",
    "heating[0]",
    "heating[1]",
    "heating[2]",
    "heating[3]",
    "heating[4]",
    "heating[5]",
    "cooling[0]",
    "cooling[1]",
    "cooling[2]",
    "cooling[3]",
    "cooling[4]",
    "cooling[5]",
    "rest_strain",
    "guard",
];
/// Bytes of the sensing block.
pub const SENSING_LEN: usize = 8 * SENSING_FIELDS.len();
/// The fields of the knots block, in its order: the first knot's
/// temperature, the spacing, the number of knots, then [`MAX_KNOTS`]
/// offsets and [`MAX_KNOTS`] slopes (0 past the number), one `f64` each.
pub const KNOTS_FIELDS: [&str; 5] = [
    "knots.first_c",
    "knots.step_c",
    "knots.count",
    "knots.offset",
    "knots.slope",
];
/// Values of the knots block.
pub const KNOTS_VALUES: usize = 3 + 2 * MAX_KNOTS;
/// Bytes of the knots block.
pub const KNOTS_LEN: usize = 8 * KNOTS_VALUES;

/// `input` of a map read from the thermocouple (`--sensor
/// resistance+temperature`).
pub const INPUT_THERMOCOUPLE: f64 = 1.0;
/// `input` of a map read from the electrical power (`--sensor resistance`).
pub const INPUT_POWER: f64 = 2.0;

/// Largest coefficient magnitude a block may hold (strain per unit of a
/// term; a map of a real wire stays below 100).
pub const MAX_COEFFICIENT: f64 = 1.0e4;
/// Largest guard, fraction of strain (1 %).
pub const MAX_GUARD: f64 = 0.01;

/// A value of the sensing block that no map has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensingError {
    /// The field ([`SENSING_FIELDS`]).
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// What it must be.
    pub expected: &'static str,
}

impl core::fmt::Display for SensingError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{} is {:?}; it must be {}",
            self.field, self.value, self.expected
        )
    }
}

/// A policy's resistance-to-strain map as its image carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensingBlock {
    /// The map.
    pub estimator: StrainEstimator,
    /// How far inside a tolerance a run on this map's estimate aims,
    /// fraction (`SensingMap::guard`).
    pub guard: f64,
}

impl SensingBlock {
    /// The block's 19 values, in the order of [`SENSING_FIELDS`].
    pub fn values(&self) -> [f64; 19] {
        let e = &self.estimator;
        let mut v = [0.0; 19];
        v[0] = match e.input {
            EstimatorInput::Thermocouple => INPUT_THERMOCOUPLE,
            EstimatorInput::Power => INPUT_POWER,
        };
        v[1] = e.reference_ohm;
        v[2] = e.tc_per_c;
        v[3] = e.ambient_c;
        v[4] = e.conductance_w_per_k;
        v[5..5 + ESTIMATOR_TERMS].copy_from_slice(&e.heating);
        v[11..11 + ESTIMATOR_TERMS].copy_from_slice(&e.cooling);
        v[17] = e.rest_strain.unwrap_or(f64::NAN);
        v[18] = self.guard;
        v
    }

    /// Reads the block from its bytes ([`SENSING_LEN`] of them), each value
    /// checked (the error names the field and its value).
    pub fn read(bytes: &[u8]) -> Result<Self, SensingError> {
        let mut v = [0.0; 19];
        for (i, x) in v.iter_mut().enumerate() {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[8 * i..8 * i + 8]);
            *x = f64::from_le_bytes(b);
        }
        Self::from_values(&v)
    }

    /// The block of `values` (in the order of [`SENSING_FIELDS`]), checked.
    pub fn from_values(v: &[f64; 19]) -> Result<Self, SensingError> {
        let refuse = |i: usize, expected: &'static str| SensingError {
            field: SENSING_FIELDS[i],
            value: v[i],
            expected,
        };
        let input = if v[0] == INPUT_THERMOCOUPLE {
            EstimatorInput::Thermocouple
        } else if v[0] == INPUT_POWER {
            EstimatorInput::Power
        } else {
            return Err(refuse(0, "1 (thermocouple) or 2 (power)"));
        };
        let within = |i: usize, lo: f64, hi: f64, expected: &'static str| {
            if v[i].is_finite() && v[i] >= lo && v[i] <= hi {
                Ok(v[i])
            } else {
                Err(refuse(i, expected))
            }
        };
        let reference_ohm = within(
            1,
            f64::MIN_POSITIVE,
            1.0e6,
            "finite, above 0 and at most 1e6 Ω",
        )?;
        let tc_per_c = within(2, -0.01, 0.01, "finite, within ±0.01 /°C")?;
        let ambient_c = within(3, -100.0, 200.0, "finite, within -100 … 200 °C")?;
        let conductance_w_per_k = within(
            4,
            f64::MIN_POSITIVE,
            1.0e3,
            "finite, above 0 and at most 1e3 W/K",
        )?;
        let mut heating = [0.0; ESTIMATOR_TERMS];
        let mut cooling = [0.0; ESTIMATOR_TERMS];
        for k in 0..ESTIMATOR_TERMS {
            let expected = "finite, within ±1e4";
            heating[k] = within(5 + k, -MAX_COEFFICIENT, MAX_COEFFICIENT, expected)?;
            cooling[k] = within(11 + k, -MAX_COEFFICIENT, MAX_COEFFICIENT, expected)?;
        }
        let rest_strain = if v[17].is_nan() {
            None
        } else {
            Some(within(17, -0.5, 0.5, "NaN (unknown) or within -0.5 … 0.5")?)
        };
        let guard = within(18, 0.0, MAX_GUARD, "finite, within 0 … 0.01")?;
        Ok(Self {
            estimator: StrainEstimator {
                input,
                reference_ohm,
                tc_per_c,
                ambient_c,
                conductance_w_per_k,
                heating,
                cooling,
                rest_strain,
                knots: None,
            },
            guard,
        })
    }
}

/// The knots block's values, in the order of [`KNOTS_FIELDS`].
pub fn knots_values(k: &TemperatureKnots) -> [f64; KNOTS_VALUES] {
    let mut v = [0.0; KNOTS_VALUES];
    v[0] = k.first_c;
    v[1] = k.step_c;
    v[2] = k.count as f64;
    for j in 0..k.count.min(MAX_KNOTS) {
        v[3 + j] = k.offset[j];
        v[3 + MAX_KNOTS + j] = k.slope[j];
    }
    v
}

/// Reads the knots block from its bytes ([`KNOTS_LEN`] of them), each
/// value checked (the error names the field and its value).
pub fn read_knots(bytes: &[u8]) -> Result<TemperatureKnots, SensingError> {
    let mut v = [0.0; KNOTS_VALUES];
    for (i, x) in v.iter_mut().enumerate() {
        let mut b = [0u8; 8];
        b.copy_from_slice(&bytes[8 * i..8 * i + 8]);
        *x = f64::from_le_bytes(b);
    }
    knots_from_values(&v)
}

/// The knots of `v` (in the order of [`KNOTS_FIELDS`]), checked: the first
/// knot within -100 … 300 °C, a spacing above 0 and at most 100 °C, a whole
/// number of knots 2 … [`MAX_KNOTS`], coefficients within ±1e4 and 0 past
/// the number.
pub fn knots_from_values(v: &[f64; KNOTS_VALUES]) -> Result<TemperatureKnots, SensingError> {
    let refuse = |field: usize, value: f64, expected: &'static str| SensingError {
        field: KNOTS_FIELDS[field],
        value,
        expected,
    };
    if !(v[0].is_finite() && (-100.0..=300.0).contains(&v[0])) {
        return Err(refuse(0, v[0], "finite, within -100 … 300 °C"));
    }
    if !(v[1].is_finite() && v[1] > 0.0 && v[1] <= 100.0) {
        return Err(refuse(1, v[1], "finite, above 0 and at most 100 °C"));
    }
    let count = v[2];
    if !(count.is_finite()
        && count >= 2.0
        && count <= MAX_KNOTS as f64
        && count == libm::floor(count))
    {
        return Err(refuse(2, count, "a whole number, 2 … 24"));
    }
    let count = count as usize;
    let mut k = TemperatureKnots {
        first_c: v[0],
        step_c: v[1],
        count,
        offset: [0.0; MAX_KNOTS],
        slope: [0.0; MAX_KNOTS],
    };
    for j in 0..MAX_KNOTS {
        for (part, out) in [(3, &mut k.offset), (4, &mut k.slope)] {
            let x = v[3 + (part - 3) * MAX_KNOTS + j];
            if j >= count {
                if x.to_bits() != 0 {
                    return Err(refuse(part, x, "0 past the number of knots"));
                }
            } else if !(x.is_finite() && x.abs() <= MAX_COEFFICIENT) {
                return Err(refuse(part, x, "finite, within ±1e4"));
            } else {
                out[j] = x;
            }
        }
    }
    Ok(k)
}

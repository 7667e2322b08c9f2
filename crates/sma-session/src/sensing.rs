//! Closing the loop on the wire's own resistance (`--sensor`,
//! docs/self-sensing.md): which map a session reads, calibrating one from a
//! record or from two known strains, and setting a plant to it. One
//! implementation for `sma test`, `sma adapt`, `sma learn --port` and
//! Python.

use sma_model::sensing::fit::{FitError, Point, fit};
use sma_model::{ModelConfig, Reading, Sensor, StrainEstimator};
use sma_policy::policy::{Calibration, SensingMap};
use sma_rl::plant::Observation;

use crate::plant::{AnyPlant, PlantError};

/// Why a session cannot close its loop on the sensor asked for.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SenseError {
    /// A resistive sensor on a plant other than a device.
    #[error(
        "--sensor {sensor}: the resistance is read from a device's measured voltage and current; run with --port (`sma virtual-daq --preset …` serves a simulated rig that measures them)"
    )]
    NotADevice {
        /// The sensor asked for.
        sensor: &'static str,
    },
    /// No calibrated map to read.
    #[error(
        "--sensor {sensor}: {origin} has no resistance-to-strain map; calibrate one with `sma adapt --sensor {sensor}` (or give one with --sensing FILE)"
    )]
    NoMap {
        /// The sensor asked for.
        sensor: &'static str,
        /// Where a map was looked for.
        origin: String,
    },
    /// The map reads another sensor.
    #[error(
        "--sensor {sensor}: {origin}'s map was calibrated for `--sensor {map}`; calibrate one for `{sensor}`"
    )]
    WrongMap {
        /// The sensor asked for.
        sensor: &'static str,
        /// The map's.
        map: &'static str,
        /// Where the map came from.
        origin: String,
    },
    /// The plant refused (a device without the measurement).
    #[error(transparent)]
    Plant(#[from] PlantError),
}

/// Checks, before any plant is opened, that a session on a device
/// (`on_device`) can read `map` (from `origin`, for errors) as `sensor`: a
/// resistive sensor needs a device and a map of its own.
pub fn check(
    sensor: Sensor,
    map: Option<&SensingMap>,
    origin: &str,
    on_device: bool,
) -> Result<(), SenseError> {
    if !sensor.is_resistive() {
        return Ok(());
    }
    let name = sensor.name();
    if !on_device {
        return Err(SenseError::NotADevice { sensor: name });
    }
    let map = map.ok_or_else(|| SenseError::NoMap {
        sensor: name,
        origin: origin.into(),
    })?;
    if map.sensor != sensor {
        return Err(SenseError::WrongMap {
            sensor: name,
            map: map.sensor.name(),
            origin: origin.into(),
        });
    }
    Ok(())
}

/// Sets `plant` to close its loop on `sensor`: the position sensor
/// ([`AnyPlant::require_position`]: a device without one is refused), or
/// `map`'s estimate from the resistance (`origin` names where the map came
/// from, for errors; see [`check`]).
pub fn sense(
    plant: &mut AnyPlant,
    sensor: Sensor,
    map: Option<&SensingMap>,
    origin: &str,
) -> Result<(), SenseError> {
    check(sensor, map, origin, plant.device_info().is_some())?;
    match map {
        Some(map) if sensor.is_resistive() => {
            if !plant.sense_resistance(sensor, map.estimator, map.guard())? {
                return Err(SenseError::NotADevice {
                    sensor: sensor.name(),
                });
            }
        }
        _ => plant.require_position()?,
    }
    Ok(())
}

/// The calibration points of a record of observations in order (each with
/// the position sensor's strain): the reading of each, with the direction
/// of the last change of the commanded voltage before it; only those at
/// least `settled_s` after that change (a power's steady state is a
/// temperature only once the wire has settled), each marked settled from
/// `steady_s` after it and numbered by its hold
/// ([`sma_model::sensing::fit::estimate_error`] pairs them).
pub fn points(record: &[Observation], settled_s: f64, steady_s: f64) -> Vec<Point> {
    let mut held = 0.0;
    let mut heating = false;
    let mut since = f64::NEG_INFINITY;
    let mut hold = 0u32;
    let mut out = Vec::new();
    for o in record {
        if o.voltage_v != held {
            heating = o.voltage_v > held;
            held = o.voltage_v;
            since = o.time_s;
            hold += 1;
        }
        if o.time_s - since >= settled_s {
            out.push(Point {
                reading: reading(o, heating),
                strain: o.position_strain.unwrap_or(o.strain),
                hold,
                settled: o.time_s - since >= steady_s,
            });
        }
    }
    out
}

/// What the estimator reads of an observation.
pub fn reading(o: &Observation, heating: bool) -> Reading {
    Reading {
        voltage_v: o.wire_voltage_v(),
        current_a: o.current_a.unwrap_or(f64::NAN),
        temperature_c: o.temperature_c,
        heating,
        driven: o.voltage_v > 0.0,
    }
}

/// The map of `sensor` that explains `record` best ([`fit`]), the power's
/// steady state from `model`'s coolant and conductance. Read from the power
/// (`resistance`), only samples three thermal time constants after a
/// voltage change calibrate it. The map's error without the position
/// sensor's noise is from pairs of points ten time constants into a hold.
pub fn calibrate(
    sensor: Sensor,
    record: &[Observation],
    model: &ModelConfig,
) -> Result<SensingMap, FitError> {
    let input = sensor.input().expect("a resistive sensor");
    let thermal = model.wire.thermal();
    // Paired to tell the position sensor's noise from the map's error
    // (`estimate_error`): a transforming wire moves on as its temperature
    // settles, and a map's slope off by 2 % over a drift of 0.3 % between
    // two points is 0.006 %, the size of the noise. On `sma adapt`'s
    // Flexinol record the sensor's noise comes out 0.0014 % three thermal
    // time constants into a hold, 0.0054 % from eight, 0.0053 % at ten
    // (the preset's sensor: 0.005 %).
    let steady_s = 10.0 * thermal.time_constant_s();
    let settled_s = match input {
        sma_model::EstimatorInput::Power => 3.0 * thermal.time_constant_s(),
        sma_model::EstimatorInput::Thermocouple => f64::NEG_INFINITY,
    };
    let points = points(record, settled_s, steady_s);
    let (estimator, quality) = fit(
        input,
        &points,
        thermal.ambient_c,
        thermal.conductance_w_per_k,
    )?;
    Ok(SensingMap {
        sensor,
        calibration: Calibration::Position,
        estimator,
        rms_pct: Some(quality.rms * 100.0),
        error_pct: Some(quality.error * 100.0),
        points: quality.points,
    })
}

/// The resistance's temperature coefficient, 1/°C, from two readings of
/// the wire at one strain (cold, and warmed short of its transformation)
/// at least 5 °C apart, each with the temperature the estimator of
/// `sensor` would read (`None` otherwise).
pub fn temperature_coefficient(
    sensor: Sensor,
    cold: &Observation,
    warm: &Observation,
    model: &ModelConfig,
) -> Option<f64> {
    let probe = probe(sensor, model)?;
    let (xc, yc) = probe.coordinates(&reading(cold, false))?;
    let (xw, yw) = probe.coordinates(&reading(warm, true))?;
    let dt = (yw - yc) * 100.0;
    (dt.abs() >= 5.0).then(|| {
        // R = R₀ (1 + α (T − 20)): α from the two.
        let (rc, rw) = (xc + 1.0, xw + 1.0);
        let (tc, tw) = (yc * 100.0, yw * 100.0);
        (rw - rc) / (rc * tw - rw * tc)
    })
}

/// An estimator of `sensor`'s input with unit reference and no terms:
/// what reads a resistance and a temperature from an observation.
fn probe(sensor: Sensor, model: &ModelConfig) -> Option<StrainEstimator> {
    let thermal = model.wire.thermal();
    Some(StrainEstimator {
        input: sensor.input()?,
        reference_ohm: 1.0,
        tc_per_c: 0.0,
        ambient_c: thermal.ambient_c,
        conductance_w_per_k: thermal.conductance_w_per_k,
        heating: [0.0; sma_model::sensing::ESTIMATOR_TERMS],
        cooling: [0.0; sma_model::sensing::ESTIMATOR_TERMS],
        rest_strain: None,
        knots: None,
    })
}

/// The map of `sensor` from two known strains of the wire at rest: `cold`
/// and `hot`, each an observation at the end of a long hold (0 V, the
/// supply limit) and the strain it is known to be at (the relaxed wire,
/// the rated stroke), with the resistance's temperature coefficient
/// `tc_per_c` (measured by [`temperature_coefficient`], else `model`'s
/// `[physics] resistance_tc_per_c`: two points do not determine it).
/// `None` if the two resistances do not differ.
pub fn two_point(
    sensor: Sensor,
    cold: (&Observation, f64),
    hot: (&Observation, f64),
    tc_per_c: Option<f64>,
    model: &ModelConfig,
) -> Option<SensingMap> {
    let input = sensor.input()?;
    let thermal = model.wire.thermal();
    let probe = probe(sensor, model)?;
    // Each point's resistance and the temperature the estimator would use.
    let at = |(o, strain): (&Observation, f64), heating: bool| {
        let (x, y) = probe.coordinates(&reading(o, heating))?;
        Some((
            x + 1.0,
            y * 100.0 + sma_model::sensing::ESTIMATOR_REFERENCE_C,
            strain,
        ))
    };
    let estimator = StrainEstimator::two_point(
        input,
        at(cold, false)?,
        at(hot, true)?,
        tc_per_c.unwrap_or(model.physics.resistance_tc_per_c),
        thermal.ambient_c,
        thermal.conductance_w_per_k,
    )?;
    Some(SensingMap {
        sensor,
        calibration: Calibration::TwoPoint,
        estimator,
        rms_pct: None,
        error_pct: None,
        points: 2,
    })
}

#[cfg(test)]
mod tests {
    use super::points;
    use sma_rl::plant::Observation;

    fn at(time_s: f64, voltage_v: f64) -> Observation {
        Observation {
            time_s,
            voltage_v,
            temperature_c: 40.0,
            strain: 0.01,
            measured_voltage_v: Some(voltage_v),
            current_a: Some(voltage_v / 2.5),
            position_strain: None,
        }
    }

    #[test]
    fn points_are_numbered_by_hold_and_marked_settled() {
        let record: Vec<Observation> =
            [(0.0, 1.0), (5.0, 1.0), (9.0, 1.0), (10.0, 2.0), (19.0, 2.0)]
                .into_iter()
                .map(|(t, v)| at(t, v))
                .collect();
        let p = points(&record, f64::NEG_INFINITY, 8.0);
        let holds: Vec<u32> = p.iter().map(|p| p.hold).collect();
        let settled: Vec<bool> = p.iter().map(|p| p.settled).collect();
        assert_eq!(holds, [1, 1, 1, 2, 2]);
        assert_eq!(settled, [false, false, true, false, true]);
    }
}

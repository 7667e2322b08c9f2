//! Reading a record: its holds, heating and cooling, and the state it
//! starts in.

use super::FitError;
use crate::hysteresis::Hysteresis;
use crate::memory::Direction;

fn same_voltage(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0)
}

/// A run of consecutive samples under one commanded voltage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    /// First sample.
    pub start: usize,
    /// One past the last sample.
    pub end: usize,
    /// The commanded voltage, V.
    pub voltage_v: f64,
    /// Heating if the voltage is above the previous hold's, cooling if
    /// below; the first hold takes the direction of the first change.
    pub direction: Direction,
}

/// The holds of a record, from its commanded voltages (one per sample).
pub fn holds(voltages: &[f64]) -> Vec<Hold> {
    let mut out: Vec<Hold> = Vec::new();
    for (i, &v) in voltages.iter().enumerate() {
        match out.last_mut() {
            Some(h) if same_voltage(h.voltage_v, v) => h.end = i + 1,
            last => {
                let direction = match last {
                    Some(prev) if v < prev.voltage_v => Direction::Cooling,
                    _ => Direction::Heating,
                };
                out.push(Hold {
                    start: i,
                    end: i + 1,
                    voltage_v: v,
                    direction,
                });
            }
        }
    }
    if out.len() > 1 {
        out[0].direction = out[1].direction;
    }
    out
}

/// The direction of the move into each sample, from the commanded voltage
/// sequence: every sample of a hold whose voltage is above the previous
/// hold's is heating, below it cooling (see [`holds`]). Sensor noise cannot
/// flip it, as it flips the sign of consecutive temperature differences in
/// a settled hold.
pub fn directions_from_voltages(voltages: &[f64]) -> Vec<Direction> {
    let mut d = vec![Direction::Heating; voltages.len()];
    for h in holds(voltages) {
        d[h.start..h.end].fill(h.direction);
    }
    d
}

/// The direction of the move into each point from consecutive temperatures
/// (for a record without voltages, such as a temperature sweep); the first
/// point takes that of the first move of more than 1 °C.
pub fn directions_from_temperatures(temperatures: &[f64]) -> Vec<Direction> {
    let Some(&t0) = temperatures.first() else {
        return Vec::new();
    };
    let first = temperatures
        .iter()
        .find(|&&t| (t - t0).abs() > 1.0)
        .or_else(|| temperatures.iter().find(|&&t| t != t0));
    let mut dir = match first {
        Some(&t) if t < t0 => Direction::Cooling,
        _ => Direction::Heating,
    };
    let mut out = Vec::with_capacity(temperatures.len());
    out.push(dir);
    for w in temperatures.windows(2) {
        if w[1] > w[0] {
            dir = Direction::Heating;
        } else if w[1] < w[0] {
            dir = Direction::Cooling;
        }
        out.push(dir);
    }
    out
}

pub(super) fn check_directions(points: usize, directions: &[Direction]) -> Result<(), FitError> {
    if directions.len() == points {
        Ok(())
    } else {
        Err(FitError::LengthMismatch {
            what: "directions",
            expected: points,
            got: directions.len(),
        })
    }
}

/// Puts `model` in the state a record starts in: fully martensitic at
/// `temperature_c` if the record starts by heating
/// (`directions[0] == Heating`), else fully austenitic.
pub fn start_state<H: Hysteresis + ?Sized>(model: &mut H, temperature_c: f64, heating: bool) {
    if heating {
        model.reset_martensite(temperature_c);
    } else {
        model.reset_austenite(temperature_c);
    }
}

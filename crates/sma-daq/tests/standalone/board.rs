//! The scripted board of the test vectors: it reports each decision's
//! inputs and records what the device sets, with the device times.

use sma_daq::device::{Board, Ceilings};
use sma_daq::protocol::Calibration;

/// Strain counts per unit strain: with `position_mm_per_count` 1 and
/// `length_mm` 2²⁰ the device's strain is exactly `counts / 2²⁰`.
pub const STRAIN_COUNTS: f32 = 1_048_576.0;
/// Thermocouple counts per °C: with 1/64 °C a count the temperature is exact.
pub const TEMPERATURE_COUNTS: f32 = 64.0;

pub fn calibration() -> Calibration {
    Calibration {
        thermocouple_c_per_count: 1.0 / TEMPERATURE_COUNTS,
        thermocouple_offset_c: 0.0,
        position_mm_per_count: 1.0,
        position_zero_counts: 0,
        length_mm: STRAIN_COUNTS,
    }
}

/// What the board reports at one decision: strain and temperature, or
/// (a sensed run's, which reads no position) the wire's voltage, current
/// and temperature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    pub strain: f32,
    pub temperature_c: f32,
    /// A sensed run's measured voltage and current (V, A).
    pub electrical: Option<(f32, f32)>,
}

/// What the scripted board saw: a sample read, or a voltage set, each at
/// its device time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    Sample(u64, Reading),
    Set(u64, f32),
}

/// A board that reports the vector's readings, one per sample the device
/// takes (the next one from its position read on), and records every
/// voltage the device sets with the device time it sets it at.
///
/// It measures the wire's voltage and current (so its device has
/// `MEASURES_VOLTAGE` and `MEASURES_CURRENT`): a sensed reading's, taken
/// where the device reads the current (it reads no position then);
/// otherwise the voltage set and no current (NaN).
pub struct Scripted {
    pub readings: Vec<Reading>,
    pub next: usize,
    pub t_us: u64,
    pub at_us: u64,
    pub events: Vec<Event>,
    pub set_v: f32,
}

impl Scripted {
    fn reading(&self) -> Reading {
        let last = self.readings.len().saturating_sub(1);
        self.readings
            .get(self.next.min(last))
            .copied()
            .unwrap_or(Reading {
                strain: 0.0,
                temperature_c: 21.0,
                electrical: None,
            })
    }
}

impl Board for Scripted {
    fn ceilings(&self) -> Ceilings {
        Ceilings::for_sensor(sma_daq::virtual_device::CEILINGS, &calibration(), 20_000.0)
    }
    fn thermocouple_raw(&mut self) -> i32 {
        (self.reading().temperature_c * TEMPERATURE_COUNTS) as i32
    }
    fn position_raw(&mut self) -> i32 {
        let r = self.reading();
        let counts = (r.strain * STRAIN_COUNTS) as i32;
        self.events.push(Event::Sample(self.at_us, r));
        self.next += 1;
        counts
    }
    fn set_voltage(&mut self, voltage_v: f32) {
        self.events.push(Event::Set(self.at_us, voltage_v));
        self.set_v = voltage_v;
    }
    fn measured_voltage_v(&mut self) -> Option<f32> {
        Some(self.reading().electrical.map_or(self.set_v, |(v, _)| v))
    }
    /// Read after the voltage: a sensed reading is taken here.
    fn current_a(&mut self) -> Option<f32> {
        let r = self.reading();
        let Some((_, i)) = r.electrical else {
            return Some(f32::NAN);
        };
        self.events.push(Event::Sample(self.at_us, r));
        self.next += 1;
        Some(i)
    }
    fn now_us(&mut self) -> u64 {
        self.t_us
    }
    /// The wall clock stands still: the watchdog never trips.
    fn wall_us(&mut self) -> u64 {
        0
    }
    fn advance_to(&mut self, time_us: u64) {
        self.at_us = time_us;
    }
}

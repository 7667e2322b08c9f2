//! What the device logic needs from the hardware ([`Board`]) and what the
//! board can take at most ([`Ceilings`]).

use crate::protocol::{Calibration, Limits};

/// What a board can take at most, fixed when it is built: no request
/// raises these.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ceilings {
    /// The highest limits `SetLimits` may set.
    pub limits: Limits,
    /// Raw thermocouple counts above which the wire is over temperature
    /// whatever the calibration: the board's own sensor at
    /// `limits.max_temperature_c`.
    pub max_thermocouple_raw: i32,
    /// Most stream samples per wall-clock second the link carries.
    pub max_stream_wall_hz: f32,
}

impl Ceilings {
    /// Ceilings of a board whose thermocouple follows `calibration`: the
    /// raw ceiling is that sensor's reading at `limits.max_temperature_c`.
    pub fn for_sensor(limits: Limits, calibration: &Calibration, max_stream_wall_hz: f32) -> Self {
        Self {
            limits,
            max_thermocouple_raw: calibration
                .thermocouple_counts(f64::from(limits.max_temperature_c)),
            max_stream_wall_hz,
        }
    }
}

/// What the device logic needs from the hardware (or a simulation of it).
pub trait Board {
    /// The board's hard [`Ceilings`]; asked once, when the device is built.
    fn ceilings(&self) -> Ceilings;
    /// Thermocouple reading, raw ADC counts.
    fn thermocouple_raw(&mut self) -> i32;
    /// Position transducer reading, raw ADC counts (not read where the
    /// board has none: [`measures_position`](Self::measures_position)).
    fn position_raw(&mut self) -> i32;
    /// Whether the board has a position transducer. Without one a
    /// sample's contraction and strain are NaN, and a standalone run on the
    /// position (`RunToGoal`) is refused as
    /// [`Unsupported`](crate::protocol::ErrorCode::Unsupported); a sensed
    /// run (`RunToGoalSensed`) never reads it.
    fn measures_position(&self) -> bool {
        true
    }
    /// Whether the board has a thermocouple on the wire: without one a
    /// sensed run on the thermocouple (`RunToGoalSensed` with
    /// `ResistanceTemperature`) is refused as
    /// [`NoThermocouple`](crate::protocol::ErrorCode::NoThermocouple).
    fn has_thermocouple(&self) -> bool {
        true
    }
    /// Sets the supply voltage, V (already clamped and checked).
    fn set_voltage(&mut self, voltage_v: f32);
    /// Voltage across the wire as measured (an ADC divider), V; `None`
    /// where the board only commands it, and the sample reports the
    /// commanded voltage.
    fn measured_voltage_v(&mut self) -> Option<f32> {
        None
    }
    /// Current through the wire as measured (a shunt), A; `None` where the
    /// board has no current sense.
    fn current_a(&mut self) -> Option<f32> {
        None
    }
    /// Whether the board has lost its sensors (an external DAQ device that
    /// stopped answering, say): the device then latches
    /// [`OVER_TEMPERATURE`](crate::protocol::status::OVER_TEMPERATURE) at
    /// its next poll, whatever the voltage, with everything in progress
    /// cancelled, as for a wire read too hot (its temperature is unknown).
    /// Its readings are not to be trusted meanwhile (a stale position must
    /// not pass for a goal reached).
    fn sensors_lost(&mut self) -> bool {
        false
    }
    /// Called once per pass of the firmware's main loop: a board with a
    /// hardware watchdog (an STM32's IWDG) feeds it here, so a loop that
    /// stops passing resets the chip with the wire off.
    fn feed_hardware_watchdog(&mut self) {}
    /// Device time, µs: the clock of the physics and of holds and streams.
    fn now_us(&mut self) -> u64;
    /// Real time, µs, for the watchdog; the same clock as
    /// [`now_us`](Self::now_us) on real hardware.
    fn wall_us(&mut self) -> u64 {
        self.now_us()
    }
    /// Brings the measurements to device time `time_us` (≤ now). Real
    /// hardware lives in real time and ignores it; a simulation steps its
    /// wire there, so streamed samples land exactly on their period.
    fn advance_to(&mut self, _time_us: u64) {}
}

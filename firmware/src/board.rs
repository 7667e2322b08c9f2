//! The board under QEMU: an on-chip simulated wire on a virtual clock.

use sma_daq::device::{Board, Ceilings};
use sma_daq::protocol::Limits;
use sma_daq::rig::SimRig;

use crate::clock::Clock;

/// Device seconds per wall-clock second while the device waits for the
/// host; when nothing is due but a timed event the clock jumps to it
/// ([`skip_to`](QemuBoard::skip_to)), so a 15 s hold takes no wall time.
pub const TIME_SCALE: u32 = 1000;

/// This board's hard ceilings: the 2.8 V supply, 150 °C, a watchdog of at
/// most 5 s. `SetLimits` may lower them, never raise them.
pub const CEILINGS: Limits = Limits {
    max_voltage_v: 2.8,
    max_temperature_c: 150.0,
    watchdog_ms: 5000,
};

/// Stream samples per wall-clock second the link is trusted with. QEMU's
/// UART is not paced at its baud rate; a real one at 115,200 baud carries
/// at least 200 protocol-3 samples a second (57 bytes a stream frame at
/// worst, about 45 typically: docs/protocol.md) and its board says so.
pub const MAX_STREAM_WALL_HZ: f32 = 20_000.0;

/// An on-chip simulated wire behind the [`Board`] seam.
pub struct QemuBoard {
    /// The simulated wire and its sensors.
    pub rig: SimRig,
    clock: Clock,
    wall_base_us: u64,
    device_us: u64,
}

impl QemuBoard {
    /// The board with `rig`, device time 0 now.
    pub fn new(rig: SimRig, mut clock: Clock) -> Self {
        let wall_base_us = clock.micros();
        Self {
            rig,
            clock,
            wall_base_us,
            device_us: 0,
        }
    }

    /// Lets device time run on with wall time (at [`TIME_SCALE`]).
    pub fn tick(&mut self) {
        let wall = self.clock.micros();
        let elapsed = wall - self.wall_base_us;
        self.wall_base_us = wall;
        self.device_us += elapsed * u64::from(TIME_SCALE);
    }

    /// Jumps device time forward to `time_us` (nothing happens in between
    /// but the physics, which [`Board::advance_to`] integrates exactly).
    pub fn skip_to(&mut self, time_us: u64) {
        self.device_us = self.device_us.max(time_us);
    }

    /// The wall clock.
    pub fn clock(&mut self) -> &mut Clock {
        &mut self.clock
    }
}

impl Board for QemuBoard {
    fn ceilings(&self) -> Ceilings {
        Ceilings::for_sensor(CEILINGS, &self.rig.calibration(), MAX_STREAM_WALL_HZ)
    }

    fn thermocouple_raw(&mut self) -> i32 {
        self.rig.thermocouple_raw(0.0)
    }

    fn position_raw(&mut self) -> i32 {
        self.rig.position_raw(0.0)
    }

    fn set_voltage(&mut self, voltage_v: f32) {
        self.rig.set_voltage(voltage_v);
    }

    fn now_us(&mut self) -> u64 {
        self.device_us
    }

    fn wall_us(&mut self) -> u64 {
        self.clock.micros()
    }

    fn advance_to(&mut self, time_us: u64) {
        self.rig.advance_to(time_us);
    }
}

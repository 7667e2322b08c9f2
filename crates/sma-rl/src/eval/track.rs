//! What a case's measurements add up to.

use crate::plant::Observation;
use sma_policy::settle::Settle;

/// What a case's measurements add up to: its [`Settle`] (when the strain
/// last entered the band, the peak temperature) and the energy.
pub(super) struct Track {
    pub(super) settle: Settle,
    pub(super) start: Observation,
    pub(super) goal: f64,
    pub(super) tolerance: f64,
    pub(super) start_s: f64,
    pub(super) last_s: f64,
    pub(super) energy_j: f64,
}

impl Track {
    pub(super) fn new(start: &Observation, goal: f64, tolerance: f64) -> Self {
        let mut settle = Settle::new(goal, tolerance, start.time_s);
        settle.sample(start.time_s, start.strain, start.temperature_c);
        Self {
            settle,
            start: *start,
            goal,
            tolerance,
            start_s: start.time_s,
            last_s: start.time_s,
            energy_j: 0.0,
        }
    }

    /// The case starts when its first action does, at `time_s` (before any
    /// of its samples): on a device the reply's time less the action's
    /// duration (the protocol's `time_us` is the start plus the duration),
    /// so the host's time to send it, many device seconds on a time-scaled
    /// device whose clock runs on while it waits, is neither settling time
    /// nor energy. The wire is as observed at the start until then. A
    /// simulation has no such gap; an earlier `time_s` changes nothing.
    pub(super) fn begin_at(&mut self, time_s: f64) {
        if time_s > self.start_s {
            *self = Self::new(
                &Observation {
                    time_s,
                    ..self.start
                },
                self.goal,
                self.tolerance,
            );
        }
    }

    /// One measurement. Samples not after the last one (the end of a move
    /// passed twice) are ignored.
    pub(super) fn sample(&mut self, o: &Observation, resistance_ohm: f64) {
        let dt = o.time_s - self.last_s;
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        // Measured `V × I` where the plant measures the current (it follows
        // the resistance's change with phase and a sagging supply), else
        // `V² / R` with the plant's resistance; the voltage of a sample is
        // the one held since the last.
        let power_w = o
            .power_w()
            .unwrap_or_else(|| o.voltage_v * o.voltage_v / resistance_ohm);
        self.energy_j += power_w * dt;
        self.settle.sample(o.time_s, o.strain, o.temperature_c);
        self.last_s = o.time_s;
    }
}

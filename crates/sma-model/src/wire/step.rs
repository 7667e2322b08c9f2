//! One hold with the non-idealities: the sub-stepped integration of the heat
//! balance with latent heat, phase-dependent resistance and coolant drift.

use super::Wire;
use crate::hysteresis::Hysteresis;
use crate::physics::MAX_STEP_C;

impl<H: Hysteresis> Wire<H> {
    pub(super) fn set_temperature(&mut self, temperature_c: f64) {
        if temperature_c.is_finite() {
            self.temperature_c = temperature_c;
            self.hysteresis
                .update(temperature_c - self.physics.transformation_shift_c());
        }
    }

    /// Integrates a hold of `voltage_v` from `start_s` for `duration_s` with
    /// the non-idealities (see [`physics`](crate::physics)).
    ///
    /// The steps are taken in temperature, towards the steady state of the
    /// power and coolant at the step's start: at most [`MAX_STEP_C`] (ten
    /// times that where neither major branch moves, so nothing can
    /// transform), at most half the way there, so the temperature never
    /// passes the steady state and the hysteresis sees a monotone move. The
    /// hysteresis is updated exactly at each step's end; the time a step
    /// takes is that of the exponential approach with the heat capacity
    /// raised by the latent heat the step actually absorbed.
    pub(super) fn integrate(&mut self, voltage_v: f64, start_s: f64, duration_s: f64) {
        let c = self.thermal.heat_capacity_j_per_k;
        let g = self.thermal.conductance_w_per_k;
        let latent_j = self.params.density_kg_per_m3
            * self.params.volume_m3()
            * self.physics.latent_heat_j_per_kg;
        let drift = self.physics.ambient_drift_c != 0.0;
        let drift_step_s = self.physics.ambient_drift_period_s / 200.0;
        let shift = self.physics.transformation_shift_c();
        let mut t = self.temperature_c;
        let mut x = self.hysteresis.phase_fraction();
        // dξ/dT along the move (≥ 0 both ways), from the last step; a move
        // that reverses starts flat (a branch leaves a reversal flat).
        let first_gap = self.physics.ambient_c(self.params.ambient_c, start_s)
            + voltage_v * voltage_v
                / self
                    .physics
                    .resistance_ohm(self.params.resistance_ohm, x, t)
                / g
            - t;
        // The carried slope is signed by the direction of its move.
        let carried = self.phase_slope_per_c;
        let mut slope = if (first_gap >= 0.0) == (carried >= 0.0) {
            carried.abs()
        } else {
            0.0
        };
        let mut heating = first_gap >= 0.0;
        let mut elapsed = 0.0;
        // Each pass either ends the hold, settles, or moves at least 1e-3 °C
        // or one drift step towards a steady state: bounded, but guarded.
        for _ in 0..1_000_000 {
            if elapsed >= duration_s {
                break;
            }
            let remaining = duration_s - elapsed;
            let ambient = self
                .physics
                .ambient_c(self.params.ambient_c, start_s + elapsed);
            let r = self
                .physics
                .resistance_ohm(self.params.resistance_ohm, x, t);
            let power_w = voltage_v * voltage_v / r;
            let gap = ambient + power_w / g - t;
            if gap.abs() < 1e-3 {
                // Settled; with a drifting coolant the wire follows it.
                if !drift {
                    self.set_temperature(t + gap);
                    t += gap;
                    break;
                }
                elapsed += remaining.min(drift_step_s);
                let next = self
                    .physics
                    .ambient_c(self.params.ambient_c, start_s + elapsed)
                    + power_w / g;
                self.set_temperature(next);
                t = next;
                x = self.hysteresis.phase_fraction();
                continue;
            }
            let mut max_step = MAX_STEP_C;
            let far = t + gap.signum() * 10.0 * MAX_STEP_C;
            let flat = |h: &H, a: f64, b: f64| {
                (h.major_heating_strain(a - shift) - h.major_heating_strain(b - shift)).abs()
                    + (h.major_cooling_strain(a - shift) - h.major_cooling_strain(b - shift)).abs()
                    < 1e-7
            };
            if slope == 0.0
                && self.physics.resistance_tc_per_c == 0.0
                && self.physics.r_phase_resistance_rise == 0.0
                && flat(&self.hysteresis, t, far)
            {
                max_step = 10.0 * MAX_STEP_C;
            }
            let step = gap.signum() * max_step.min(0.5 * gap.abs());
            let tau = (c + latent_j * slope) / g;
            let ln_step = libm::log(gap / (gap - step));
            let need_s = tau * ln_step;
            let last = need_s >= remaining;
            let t_new = if last {
                t + gap * (1.0 - libm::exp(-remaining / tau))
            } else {
                t + step
            };
            self.set_temperature(t_new);
            let x_new = self.hysteresis.phase_fraction();
            let moved = t_new - t;
            if moved.abs() > 1e-12 {
                slope = ((x_new - x) / moved).max(0.0);
                heating = moved > 0.0;
            }
            // The hold's last step ends it; no Zeno chase of the remainder.
            if last {
                elapsed += remaining;
            } else {
                // The time the step took, with the latent heat it absorbed
                // (the logarithm is the one above when the step moved as
                // planned, which it does but for rounding).
                let tau_true = (c + latent_j * slope) / g;
                let ln_moved = if moved == step {
                    ln_step
                } else {
                    libm::log(gap / (gap - moved))
                };
                let took = tau_true * ln_moved;
                elapsed += if took.is_finite() {
                    took.min(remaining)
                } else {
                    remaining
                };
            }
            t = t_new;
            x = x_new;
        }
        self.temperature_c = t;
        self.phase_slope_per_c = if heating { slope } else { -slope };
    }
}

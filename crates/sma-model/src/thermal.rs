//! Lumped thermal model of a resistively heated wire (thesis Eq. 1):
//!
//! ```text
//! ρ c V_w dT/dt = V²/R − h A (T − T∞)
//! ```
//!
//! For a voltage held constant the ODE is linear in `T`, so it is integrated
//! exactly: `T(t) = T_ss + (T(0) − T_ss) e^(−t/τ)`, with the steady state
//! `T_ss = T∞ + V² / (R h A)` and the time constant `τ = ρ c V_w / (h A)`.
//! Under a held voltage the temperature therefore moves monotonically toward
//! `T_ss`, never overshooting it.

use crate::error::{ParamError, finite, non_negative};

/// Lumped thermal constants of one wire, derived from
/// [`WireParams`](crate::WireParams) by [`WireParams::thermal`](crate::WireParams::thermal).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ThermalModel {
    /// `ρ c V_w`, J/K.
    pub heat_capacity_j_per_k: f64,
    /// `h A`, W/K.
    pub conductance_w_per_k: f64,
    /// `R`, Ω.
    pub resistance_ohm: f64,
    /// `T∞`, °C.
    pub ambient_c: f64,
}

impl ThermalModel {
    /// Time constant `τ = ρ c V_w / (h A)`, s.
    pub fn time_constant_s(&self) -> f64 {
        self.heat_capacity_j_per_k / self.conductance_w_per_k
    }

    /// Joule heating `V²/R`, W.
    pub fn power_w(&self, voltage_v: f64) -> f64 {
        voltage_v * voltage_v / self.resistance_ohm
    }

    /// Steady-state temperature under a held voltage, `T∞ + V²/(R h A)`, °C.
    pub fn steady_state_c(&self, voltage_v: f64) -> f64 {
        self.ambient_c + self.power_w(voltage_v) / self.conductance_w_per_k
    }

    /// The voltage (≥ 0) whose steady state is `temperature_c`, the inverse of
    /// [`steady_state_c`](Self::steady_state_c); `None` below ambient or for a
    /// non-finite temperature, which no voltage reaches.
    pub fn voltage_for_steady_state(&self, temperature_c: f64) -> Option<f64> {
        let rise = temperature_c - self.ambient_c;
        (rise.is_finite() && rise >= 0.0)
            .then(|| libm::sqrt(rise * self.resistance_ohm * self.conductance_w_per_k))
    }

    /// Right-hand side of Eq. 1 divided by `ρ c V_w`: `dT/dt`, °C/s.
    pub fn rate_c_per_s(&self, temperature_c: f64, voltage_v: f64) -> f64 {
        (self.power_w(voltage_v) - self.conductance_w_per_k * (temperature_c - self.ambient_c))
            / self.heat_capacity_j_per_k
    }

    /// Exact temperature after holding `voltage_v` for `duration_s`, starting
    /// at `temperature_c`.
    pub fn step_c(&self, temperature_c: f64, voltage_v: f64, duration_s: f64) -> f64 {
        let t_ss = self.steady_state_c(voltage_v);
        t_ss + (temperature_c - t_ss) * libm::exp(-duration_s / self.time_constant_s())
    }

    /// Checks a hold request; the error names `voltage_v` or `duration_s`.
    pub fn check_hold(voltage_v: f64, duration_s: f64) -> Result<(), ParamError> {
        finite("voltage_v", voltage_v)?;
        non_negative("duration_s", duration_s)?;
        Ok(())
    }
}

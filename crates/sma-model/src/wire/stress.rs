//! A wire whose stress changes: what an assembly's mechanics set every step
//! (see [`assembly`](crate::assembly)).

use super::{Wire, WireState};
use crate::error::{ParamError, non_negative};
use crate::hysteresis::Hysteresis;

impl<H: Hysteresis> Wire<H> {
    /// Sets the stress on the wire, MPa (`physics.stress_mpa`), and moves
    /// the hysteresis to the effective temperature
    /// `T − (σ − σ_ref) / C_CC` that stress gives at the present
    /// temperature: a higher stress raises every transformation temperature
    /// (Clausius–Clapeyron), so a wire in its transformation range moves
    /// toward martensite and lengthens. A stress equal to the present one
    /// changes nothing. The error names `stress_mpa` for a negative or
    /// non-finite stress.
    pub fn set_stress_mpa(&mut self, stress_mpa: f64) -> Result<WireState, ParamError> {
        non_negative("stress_mpa", stress_mpa)?;
        if stress_mpa != self.physics.stress_mpa {
            self.physics.stress_mpa = stress_mpa;
            self.set_temperature(self.temperature_c);
        }
        Ok(self.state())
    }

    /// Puts `hysteresis` back (a copy taken before a hold) and moves it in
    /// one move to the effective temperature of `stress_mpa` (finite, ≥ 0)
    /// at the present temperature: the mechanics of an assembly solve a
    /// step's stress from the state at the step's start, so the hysteresis
    /// sees one monotone move per step whatever the thermal step did.
    pub(crate) fn restart_at_stress(&mut self, hysteresis: H, stress_mpa: f64) {
        self.hysteresis = hysteresis;
        self.physics.stress_mpa = stress_mpa;
        self.set_temperature(self.temperature_c);
    }
}

//! An antagonistic pair behind the learner's [`Plant`] seam.
//!
//! # The action: one signed voltage
//!
//! The pair ([`sma_model::assembly`], preset `pair`) has two wires, A
//! (wire 0, pulling the joint toward `+`) and B (wire 1, toward `−`). The
//! plant takes **one signed voltage** `u`: `u ≥ 0` holds `u` on A and 0 V on
//! B, `u < 0` holds `|u|` on B and 0 V on A. One wire is heated at a time
//! and the other is off: the antagonist never fights a heated wire (no
//! co-contraction, so the least energy and the lowest stress for a
//! position), and the cold wire is kept taut by the pre-tension (the
//! anti-slack of Teh & Featherstone's drive). With it `Plant`'s
//! one-voltage seam fits unchanged: `|u|` is what [`Plant::max_voltage_v`]
//! bounds, `u²/R` the energy, and the steady state of a held `u` is one
//! position on each branch, as a held voltage is for one wire.
//!
//! # State and goal
//!
//! The joint's displacement from mid-span as a fraction of the wire length
//! ([`Observation::strain`]: `position / L`), so ±0.05 % of `L` (65 µm on
//! the thesis wire) is the tolerance. `temperature_c` is the heated wire's
//! temperature (A's when nothing is heated).
//!
//! # Faults
//!
//! Every hold is taken in [`SAMPLE_S`] samples;
//! the plant keeps the peak stress of either wire and counts the holds
//! that flagged an overload (stress above `mechanics.max_stress_mpa`) or a
//! slack wire ([`PairPlant::faults`]).

use sma_model::assembly::{Assembly, AssemblyPreset, AssemblyState, Faults};
use sma_model::{Hysteresis, ParamError, TanhHysteresis, ThermalModel};
use sma_policy::pulse::{Fast, Move};

use crate::plant::{Branch, Observation, Plant, SAMPLE_S, SimError};

pub mod control;
pub mod eval;
#[cfg(test)]
mod tests;

/// The assemblies `--assembly` learns and controls in simulation.
pub const LEARNABLE: [AssemblyPreset; 2] = [AssemblyPreset::Pair, AssemblyPreset::Platform];

/// The learnable assembly called `name`, or an error naming it and what
/// is taken.
pub fn assembly_by_name(name: &str) -> Result<AssemblyPreset, String> {
    let names: Vec<_> = LEARNABLE.iter().map(|p| p.name()).collect();
    match AssemblyPreset::from_name(name) {
        Some(p) if LEARNABLE.contains(&p) => Ok(p),
        Some(_) => Err(format!(
            "--assembly {name:?} is a preset of the model but not learned yet; \
             learnable: {}",
            names.join(", ")
        )),
        None => Err(format!(
            "--assembly {name:?} is not an assembly; learnable: {}",
            names.join(", ")
        )),
    }
}

/// How long reaching an initial state saturates and then settles, s: the
/// thesis wire's `τ` is 0.91 s, so 8 s is within 2e-4 of the steady state.
pub const REACH_HOLD_S: f64 = 8.0;

/// Fault counts and peaks since the plant was made.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct FaultCounts {
    /// Holds in which a wire's stress went above its limit.
    pub overload_holds: u64,
    /// Holds that ended with a wire slack.
    pub slack_holds: u64,
    /// The highest stress of either wire at any sample, MPa.
    pub peak_stress_mpa: f64,
}

/// The `pair` preset behind [`Plant`] (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct PairPlant<H> {
    assembly: Assembly<H, 2>,
    length_m: f64,
    max_voltage_v: f64,
    hold_s: f64,
    last_u: f64,
    actions: u64,
    reset_actions: u64,
    counts: FaultCounts,
    range: (f64, f64),
    recorder: crate::hold::Recorder<2>,
}

/// The wire voltages `[A, B]` of a signed voltage `u`.
pub fn split(u: f64) -> [f64; 2] {
    if u >= 0.0 { [u, 0.0] } else { [0.0, -u] }
}

impl PairPlant<TanhHysteresis<{ sma_model::TANH_MEMORY }>> {
    /// The `pair` preset, a supply of `max_voltage_v`, actions of `hold_s`.
    pub fn preset(max_voltage_v: f64, hold_s: f64) -> Result<Self, SimError> {
        let a = AssemblyPreset::Pair.build::<2>().map_err(SimError::Param)?;
        Self::new(a, max_voltage_v, hold_s)
    }
}

impl<H: Hysteresis + Clone> PairPlant<H> {
    /// A plant around `assembly` (a pair: two wires), its supply limit and
    /// action period.
    pub fn new(
        assembly: Assembly<H, 2>,
        max_voltage_v: f64,
        hold_s: f64,
    ) -> Result<Self, SimError> {
        if !(max_voltage_v.is_finite() && max_voltage_v > 0.0) {
            return Err(SimError::Param(ParamError::new(
                "supply.max_voltage_v",
                max_voltage_v,
                "must be positive",
            )));
        }
        if !(hold_s.is_finite() && hold_s > 0.0) {
            return Err(SimError::Param(ParamError::new(
                "hold_s",
                hold_s,
                "must be positive",
            )));
        }
        let length_m = assembly.wires()[0].params().length_m;
        let mut p = Self {
            assembly,
            length_m,
            max_voltage_v,
            hold_s,
            last_u: 0.0,
            actions: 0,
            reset_actions: 0,
            counts: FaultCounts::default(),
            range: (0.0, 0.0),
            recorder: crate::hold::Recorder::default(),
        };
        let lo = p.saturate(-max_voltage_v)?;
        let hi = p.saturate(max_voltage_v)?;
        p.range = (lo, hi);
        p.counts = FaultCounts::default();
        p.reset_actions = 0;
        Ok(p)
    }

    /// The wire length `L` positions are fractions of, m.
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// The true state of both wires and the joint.
    pub fn state(&self) -> AssemblyState<2> {
        self.assembly.state()
    }

    /// Fault counts and the peak stress so far.
    pub fn faults(&self) -> FaultCounts {
        self.counts
    }

    /// Starts the peak stress again from `stress_mpa` (a case's own).
    pub fn reset_peak(&mut self, stress_mpa: f64) {
        self.counts.peak_stress_mpa = stress_mpa;
    }

    /// Starts keeping every sample's state (see [`take_trace`](Self::take_trace)).
    pub fn record(&mut self) {
        self.recorder.start();
    }

    /// The states sampled since the case began (its start first), if
    /// recording ([`record`](Self::record)); empty otherwise.
    pub fn take_trace(&mut self) -> Vec<AssemblyState<2>> {
        self.recorder.take()
    }

    /// A case begins here: what was recorded before it (the reach to its
    /// start) is dropped.
    pub fn restart_trace(&mut self) {
        let s = self.state();
        self.recorder.restart(&s);
    }

    /// Electrical energy given to both wires so far, J.
    pub fn energy_j(&self) -> f64 {
        self.state().members.iter().map(|m| m.energy_j).sum()
    }

    /// The thermal model of wire `i` (both are alike in the preset).
    pub fn thermal(&self, i: usize) -> ThermalModel {
        *self.assembly.wires()[i].thermal()
    }

    /// The fast move to a hold of signed `u` (see [`sma_policy::pulse`]):
    /// the wire `u` heats is forced from its present temperature with the
    /// supply (or 0 V) to `|u|`'s steady state and then held `dwell_s`;
    /// the other wire is off throughout. Signed like `u`.
    pub fn fast_move(&self, u: f64, fast: &Fast) -> Move {
        let i = usize::from(u < 0.0);
        let th = self.thermal(i);
        let t = self.assembly.wires()[i].state().temperature_c;
        let from_v = th.voltage_for_steady_state(t).unwrap_or(0.0);
        let mv = fast.plan(from_v, u.abs(), self.max_voltage_v);
        let s = if u < 0.0 { -1.0 } else { 1.0 };
        Move {
            drive_v: s * mv.drive_v,
            hold_v: s * mv.hold_v,
            ..mv
        }
    }

    /// Holds signed `u` for `duration_s` in samples, counting faults.
    fn hold_signed(
        &mut self,
        u: f64,
        duration_s: f64,
        mut each: Option<&mut dyn FnMut(&Observation)>,
    ) -> Result<(), SimError> {
        if !(u.is_finite() && u.abs() <= self.max_voltage_v) {
            return Err(SimError::Voltage(u));
        }
        if !(duration_s.is_finite() && duration_s >= 0.0) {
            return Err(SimError::Param(ParamError::new(
                "duration_s",
                duration_s,
                "must be finite and non-negative",
            )));
        }
        self.last_u = u;
        if duration_s == 0.0 {
            return Ok(());
        }
        let mut peak = self.counts.peak_stress_mpa;
        let mut flags = Faults::NONE;
        let (length_m, u_now) = (self.length_m, u);
        let recorder = &mut self.recorder;
        self.assembly
            .hold_sampled(split(u), duration_s, SAMPLE_S, |s| {
                for m in &s.members {
                    peak = peak.max(m.stress_mpa);
                }
                flags |= s.faults;
                recorder.push(s);
                if let Some(f) = each.as_mut() {
                    f(&observation(s, u_now, length_m));
                }
            })
            .map_err(SimError::Param)?;
        self.counts.peak_stress_mpa = peak;
        if flags.is_fault() {
            self.counts.overload_holds += 1;
        }
        if self.state().faults.any_slack() {
            self.counts.slack_holds += 1;
        }
        Ok(())
    }

    /// Saturates the wire `u`'s sign heats (the other off) and returns the
    /// position reached, fraction.
    fn saturate(&mut self, u: f64) -> Result<f64, SimError> {
        self.hold_signed(u, REACH_HOLD_S, None)?;
        self.reset_actions += 1;
        Ok(self.measure().strain)
    }

    fn measure(&self) -> Observation {
        observation(&self.state(), self.last_u, self.length_m)
    }
}

fn observation(s: &AssemblyState<2>, u: f64, length_m: f64) -> Observation {
    let heated = usize::from(u < 0.0);
    Observation {
        time_s: s.time_s,
        voltage_v: u,
        temperature_c: s.members[heated].wire.temperature_c,
        strain: s.pose.position_m / length_m,
        measured_voltage_v: None,
        current_a: None,
        position_strain: None,
    }
}

impl<H: Hysteresis + Clone> Plant for PairPlant<H> {
    type Error = SimError;

    fn observe(&mut self) -> Result<Observation, SimError> {
        Ok(self.measure())
    }

    fn apply(&mut self, voltage_v: f64) -> Result<Observation, SimError> {
        self.hold_signed(voltage_v, self.hold_s, None)?;
        self.actions += 1;
        Ok(self.measure())
    }

    fn apply_move(
        &mut self,
        mv: &Move,
        mut samples: Option<&mut dyn FnMut(&Observation)>,
    ) -> Result<Observation, SimError> {
        for (v, d) in mv.segments() {
            match samples.as_mut() {
                Some(f) => self.hold_signed(v, d, Some(&mut **f))?,
                None => self.hold_signed(v, d, None)?,
            }
        }
        self.actions += 1;
        Ok(self.measure())
    }

    /// Heating: from B saturated (the joint at its `−` end), the joint
    /// moves up to `strain`; cooling: from A saturated, down. The hold
    /// that puts it there is found by bisection over the signed voltage on
    /// copies of the pair (the position a settled hold gives rises with
    /// `u` on either branch), then held on the pair itself.
    fn reach(&mut self, branch: Branch, strain: f64) -> Result<Observation, SimError> {
        let (lo, hi) = self.range;
        if !(strain.is_finite() && strain >= lo && strain <= hi) {
            return Err(SimError::Unreachable { strain, branch });
        }
        let v = self.max_voltage_v;
        self.saturate(if branch == Branch::Heating { -v } else { v })?;
        let (mut a, mut b) = (-v, v);
        for _ in 0..40 {
            let mid = 0.5 * (a + b);
            let mut trial = self.assembly.clone();
            let s = trial
                .hold(split(mid), REACH_HOLD_S)
                .map_err(SimError::Param)?;
            if s.pose.position_m / self.length_m < strain {
                a = mid;
            } else {
                b = mid;
            }
        }
        let u = 0.5 * (a + b);
        self.hold_signed(u, REACH_HOLD_S, None)?;
        self.reset_actions += 1;
        Ok(self.measure())
    }

    fn hold_s(&self) -> f64 {
        self.hold_s
    }

    fn max_voltage_v(&self) -> f64 {
        self.max_voltage_v
    }

    fn strain_range(&self) -> (f64, f64) {
        // A margin of a quarter of the stroke beyond what the supply
        // reaches: outside it the measurement is out of bounds.
        let (lo, hi) = self.range;
        let m = 0.25 * (hi - lo);
        (lo - m, hi + m)
    }

    fn resistance_ohm(&self) -> f64 {
        self.assembly.wires()[0].resistance_ohm()
    }

    fn actions(&self) -> u64 {
        self.actions
    }

    fn reset_actions(&self) -> u64 {
        self.reset_actions
    }

    fn reachable_range(&self) -> Option<(f64, f64)> {
        Some(self.range)
    }

    fn true_strain(&self) -> Option<f64> {
        Some(self.measure().strain)
    }
}

/// The default fast-move parameters for the pair's wires: the time
/// constant of wire A and `dwell_s` after the forcing.
pub fn fast_for<H: Hysteresis + Clone>(plant: &PairPlant<H>, dwell_s: f64) -> Fast {
    Fast {
        tau_s: plant.thermal(0).time_constant_s(),
        dwell_s,
    }
}

/// The thermal state (V) of wire `i` of the plant.
pub fn thermal_state_v<H: Hysteresis + Clone>(plant: &PairPlant<H>, i: usize) -> f64 {
    let t = plant.state().members[i].wire.temperature_c;
    plant.thermal(i).voltage_for_steady_state(t).unwrap_or(0.0)
}

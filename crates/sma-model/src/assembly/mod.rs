//! Wire assemblies: a wire against a bias spring, two wires against each
//! other (an antagonistic pair), three wires holding a platform
//! (`docs/assemblies.md`).
//!
//! Each wire is a [`Wire`] (its heat balance, Eq. 1, and its hysteresis)
//! whose stress is no longer a constant: every step the assembly solves the
//! equilibrium of its load for the force in each wire, and that stress
//! shifts the wire's transformation temperatures (Clausius–Clapeyron, the
//! wire's own `physics.clausius_clapeyron_mpa_per_c` and
//! `physics.reference_stress_mpa`): the hysteresis sees the effective
//! temperature `T − (σ − σ_ref) / C_CC`. So one wire's hysteresis depends on
//! the others' state.
//!
//! # A wire's strain
//!
//! ```text
//! ε = ε_tr(ξ, T_eff) − σ / E(ξ) − α(ξ) (T − T_ref)      (contraction)
//! 1/E(ξ) = ξ / E_A + (1 − ξ) / E_M                        (Reuss)
//! α(ξ)   = ξ α_A + (1 − ξ) α_M
//! ℓ      = L (1 − ε)
//! ```
//!
//! `ε_tr` is the hysteresis' strain (`H ξ` for the tanh model), `ξ` the
//! austenite fraction, [`MechanicsParams`] the constants.
//!
//! # A step
//!
//! A hold is cut into sub-steps in which no wire's temperature moves more
//! than [`MAX_STEP_C`]. In each, every wire's
//! heat balance is stepped at the stress of the sub-step's start (as a
//! [`Wire::hold`]); then, from each hysteresis state at the sub-step's
//! start, the one force the load allows is solved by a bracketed 1-D root
//! search (the lengths grow with the force, so the residual is monotone),
//! and each hysteresis is moved once, to the effective temperature at its
//! new temperature and stress. The coupling is implicit: a wire whose
//! transformation raises the stress also sees that stress in the same
//! sub-step. A hanging dead weight needs no solve: its wire is stepped as a
//! [`Wire`], to the bit.
//!
//! No allocation: the assembly holds `N` wires by value, and a sub-step
//! keeps a copy of each hysteresis and makes one more per trial (on
//! x86-64 a `TanhHysteresis<16>` is 624 bytes, so a pair's sub-step takes
//! 1.9 kB of stack; the pair itself is 2.1 kB).

mod config;
mod faults;
mod load;
mod mechanics;
mod presets;
mod solve;

pub use config::{ASSEMBLY_RANGES, AssemblyConfig};
pub use faults::Faults;
pub use load::{HangingLoad, Load, PairLoad, PlatformLoad};
pub use mechanics::{MechanicsParams, Strain};
pub use presets::{AssemblyPreset, PAIR_PRETENSION_N, THESIS_STRESS_MPA};

use crate::error::{ParamError, finite, positive};
use crate::hysteresis::Hysteresis;
use crate::physics::MAX_STEP_C;
use crate::wire::{Wire, WireState};

/// Longest sub-step of a hold, s, even where no temperature moves.
pub const MAX_SUBSTEP_S: f64 = 0.25;

/// One wire of an assembly at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MemberState {
    /// The wire's own state, as a [`Wire`] reports it: temperature, phase,
    /// the transformation strain and the length it alone gives.
    pub wire: WireState,
    /// Tensile stress, MPa (0 when slack).
    pub stress_mpa: f64,
    /// Force in the wire, N.
    pub force_n: f64,
    /// How much the stress raises the transformation temperatures,
    /// `(σ − σ_ref) / C_CC`, °C.
    pub shift_c: f64,
    /// The parts of the strain.
    pub strain: Strain,
    /// Distance between the wire's ends, m: `L (1 − ε)` when taut, the
    /// geometry's (no longer than that) when slack.
    pub length_m: f64,
    /// The wire carries no force.
    pub slack: bool,
    /// Electrical energy delivered to the wire since the assembly was
    /// made, J.
    pub energy_j: f64,
}

/// Where the assembly's output is.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// A hanging wire: how far its lower end rose above its nominal
    /// position, `L − ℓ`. A pair: how far the joint moved toward wire 0's
    /// anchor from the middle of the span. A platform: how far its centre
    /// rose above its nominal height. m.
    pub position_m: f64,
    /// A platform's tilt about the x axis (positive: the +y side up), rad.
    pub tilt_x_rad: f64,
    /// A platform's tilt about the y axis (positive: the −x side up), rad.
    pub tilt_y_rad: f64,
}

/// Everything observable about an assembly at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssemblyState<const N: usize> {
    /// Simulated time, s.
    pub time_s: f64,
    /// Each wire.
    pub members: [MemberState; N],
    /// The load's force, N: the force in the line of a hanging wire or a
    /// pair, the sum of the three forces of a platform.
    pub force_n: f64,
    /// The output.
    pub pose: Pose,
    /// Slack and overloads of the last hold (any of its sub-steps).
    pub faults: Faults,
}

/// `N` wires and the load they share (see the [module docs](self)).
///
/// ```
/// use sma_model::assembly::{AssemblyPreset, Faults};
///
/// let mut pair = AssemblyPreset::Pair.build::<2>()?;
/// let rest = pair.state();
/// assert!(rest.members.iter().all(|m| !m.slack));
/// let s = pair.hold([2.0, 0.0], 5.0)?; // heat wire 0 (A)
/// assert!(s.pose.position_m > 1e-3); // the joint moved toward A
/// assert!(s.members[1].stress_mpa > rest.members[1].stress_mpa);
/// assert_eq!(s.faults, Faults::NONE);
/// # Ok::<(), sma_model::ParamError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Assembly<H, const N: usize> {
    wires: [Wire<H>; N],
    mechanics: [MechanicsParams; N],
    load: Load,
    state: AssemblyState<N>,
    latched: Faults,
}

impl<H: Hysteresis + Clone, const N: usize> Assembly<H, N> {
    /// `wires` under `load`, each with its `mechanics`, in equilibrium at
    /// their present temperatures (each wire's stress is set to the solved
    /// one). The error names the key of a bad value, or `assembly.wires`
    /// when `N` is not the load's number of wires.
    pub fn new(
        wires: [Wire<H>; N],
        mechanics: [MechanicsParams; N],
        load: Load,
    ) -> Result<Self, ParamError> {
        if N != load.wires() {
            return Err(ParamError::new(
                "assembly.wires",
                N as f64,
                "is not the number of wires the load takes (hanging 1, pair 2, platform 3)",
            ));
        }
        load.validate()?;
        for m in &mechanics {
            m.validate()?;
        }
        let time_s = wires[0].state().time_s;
        let mut a = Self {
            wires,
            mechanics,
            load,
            state: AssemblyState {
                time_s,
                members: [MemberState::default(); N],
                force_n: 0.0,
                pose: Pose::default(),
                faults: Faults::NONE,
            },
            latched: Faults::NONE,
        };
        let pre: [H; N] = core::array::from_fn(|i| a.wires[i].hysteresis().clone());
        let faults = a.equilibrate(pre);
        a.state.faults = faults;
        a.latched = faults;
        Ok(a)
    }

    /// The wires.
    pub fn wires(&self) -> &[Wire<H>; N] {
        &self.wires
    }

    /// Each wire's mechanical constants.
    pub fn mechanics(&self) -> &[MechanicsParams; N] {
        &self.mechanics
    }

    /// The load.
    pub fn load(&self) -> &Load {
        &self.load
    }

    /// The current state.
    pub fn state(&self) -> AssemblyState<N> {
        self.state
    }

    /// Every flag raised since the assembly was made or
    /// [`clear_faults`](Self::clear_faults) was last called.
    pub fn faults(&self) -> Faults {
        self.latched
    }

    /// Forgets the latched flags (those of the present state stay).
    pub fn clear_faults(&mut self) {
        self.latched = self.state.faults;
    }

    /// Resets every wire to full martensite at `temperature_c` (history
    /// forgotten) and solves the equilibrium there.
    pub fn reset_martensite(&mut self, temperature_c: f64) -> AssemblyState<N> {
        for w in &mut self.wires {
            w.reset_martensite(temperature_c);
        }
        let pre: [H; N] = core::array::from_fn(|i| self.wires[i].hysteresis().clone());
        self.state.faults = self.equilibrate(pre);
        self.latched |= self.state.faults;
        self.state
    }

    /// Holds `voltages_v` (one per wire) for `duration_s`. The error names
    /// `voltage_v` or `duration_s`.
    pub fn hold(
        &mut self,
        voltages_v: [f64; N],
        duration_s: f64,
    ) -> Result<AssemblyState<N>, ParamError> {
        for v in voltages_v {
            finite("voltage_v", v)?;
        }
        crate::error::non_negative("duration_s", duration_s)?;
        let mut faults = Faults::NONE;
        if self.load.is_constant() {
            for (i, w) in self.wires.iter_mut().enumerate() {
                let p0 = power_w(voltages_v[i], w.resistance_ohm());
                w.hold(voltages_v[i], duration_s)?;
                let p1 = power_w(voltages_v[i], w.resistance_ohm());
                self.state.members[i].energy_j += 0.5 * (p0 + p1) * duration_s;
            }
            let pre: [H; N] = core::array::from_fn(|i| self.wires[i].hysteresis().clone());
            faults |= self.equilibrate(pre);
        } else {
            // Each pass moves at least 0.1 ms, the last what is left.
            let mut done = 0.0;
            while done < duration_s {
                let remaining = duration_s - done;
                let dt = self.substep_s(&voltages_v, remaining);
                faults |= self.substep(&voltages_v, dt);
                if dt >= remaining {
                    break;
                }
                done += dt;
            }
        }
        self.state.time_s = self.wires[0].state().time_s;
        self.state.faults = faults;
        self.latched |= faults;
        Ok(self.state)
    }

    /// [`hold`](Self::hold) in samples of `sample_s` (the last lands at the
    /// end of the hold), calling `each` with the state after each.
    pub fn hold_sampled(
        &mut self,
        voltages_v: [f64; N],
        duration_s: f64,
        sample_s: f64,
        mut each: impl FnMut(&AssemblyState<N>),
    ) -> Result<AssemblyState<N>, ParamError> {
        positive("sample_s", sample_s)?;
        crate::error::non_negative("duration_s", duration_s)?;
        let n = libm::ceil(duration_s / sample_s - 1e-9).max(0.0) as u64;
        let mut faults = Faults::NONE;
        let mut last = 0.0;
        for k in 1..=n {
            let at = if k == n {
                duration_s
            } else {
                (k as f64 * sample_s).min(duration_s)
            };
            let s = self.hold(voltages_v, at - last)?;
            faults |= s.faults;
            last = at;
            each(&s);
        }
        self.state.faults = faults;
        Ok(self.state)
    }

    /// The length of the next sub-step: no wire's temperature moves more
    /// than [`MAX_STEP_C`] (by the rate of the ideal heat balance), at most
    /// [`MAX_SUBSTEP_S`], at least 0.1 ms (or what is left).
    fn substep_s(&self, voltages_v: &[f64; N], remaining_s: f64) -> f64 {
        let mut dt = remaining_s.min(MAX_SUBSTEP_S);
        for (w, &v) in self.wires.iter().zip(voltages_v) {
            let th = w.thermal();
            let rate =
                (th.steady_state_c(v) - w.state().temperature_c).abs() / th.time_constant_s();
            if rate > 0.0 {
                dt = dt.min(MAX_STEP_C / rate);
            }
        }
        dt.max(1e-4).min(remaining_s)
    }

    /// One sub-step of `dt` (see the module docs).
    fn substep(&mut self, voltages_v: &[f64; N], dt: f64) -> Faults {
        let pre: [H; N] = core::array::from_fn(|i| self.wires[i].hysteresis().clone());
        for (i, w) in self.wires.iter_mut().enumerate() {
            let v = voltages_v[i];
            let p0 = power_w(v, w.resistance_ohm());
            // The voltage was checked and dt is positive: cannot fail.
            let _ = w.hold(v, dt);
            let p1 = power_w(v, w.resistance_ohm());
            self.state.members[i].energy_j += 0.5 * (p0 + p1) * dt;
        }
        self.equilibrate(pre)
    }
}

fn power_w(voltage_v: f64, resistance_ohm: f64) -> f64 {
    voltage_v * voltage_v / resistance_ohm
}

/// The span at which the two wires of a pair, fully martensitic at their
/// reference temperature, carry `pretension_n` through links of
/// `link_compliance_m_per_n` each: a pair built on it is taut at rest.
pub fn pair_span_m<H: Hysteresis + Clone>(
    wires: &[Wire<H>; 2],
    mechanics: &[MechanicsParams; 2],
    pretension_n: f64,
    link_compliance_m_per_n: f64,
) -> f64 {
    let mut span = 2.0 * pretension_n * link_compliance_m_per_n;
    for (w, m) in wires.iter().zip(mechanics) {
        let stress = pretension_n / solve::area_m2(w) * 1e-6;
        let mut p = *w.physics();
        p.stress_mpa = stress;
        let mut h = w.hysteresis().clone();
        h.reset_martensite(m.reference_temperature_c - p.transformation_shift_c());
        let s = m.strain(
            h.strain(),
            h.phase_fraction(),
            m.reference_temperature_c,
            stress,
        );
        span += w.params().length_m * (1.0 - s.total);
    }
    span
}

//! The platform of three wires (preset `platform`) driven by three
//! voltages at once.
//!
//! # State, goal and the free height
//!
//! Three wires at 90°, 210° and 330° on a circle hold a platform; a weight
//! and a spring pull its centre down ([`sma_model::assembly`]). The pose is
//! the centre's rise `h` and the tilts `(θx, θy)`; the goal is a tilt only,
//! so the height is free. Each controller here fixes it the same way
//! ([`targets`]): the lowest of the three attachment points sits at the
//! [`Window::floor`], the other two above it by the inverse kinematics
//! ([`PlatformLoad::rises_m`]). A tilt is reachable
//! ([`Window::reachable`]) when the spread it needs fits between the floor
//! and the [`Window::ceil`] and the centre stays low enough for the
//! wires' stress limit.
//!
//! # Faults
//!
//! Every hold is taken in [`SAMPLE_S`] samples; the plant keeps the peak
//! stress and counts the holds that overloaded a wire or ended slack, as
//! the pair's plant does ([`FaultCounts`]).

use sma_model::assembly::{
    Assembly, AssemblyConfig, AssemblyPreset, AssemblyState, Faults, Load, PlatformLoad,
};
use sma_model::{Hysteresis, ParamError, Rng, TanhHysteresis, ThermalModel};
use sma_policy::pulse::Fast;

use crate::pair::{FaultCounts, REACH_HOLD_S};
use crate::plant::{Branch, SAMPLE_S, SimError};

pub mod control;
pub mod eval;
#[cfg(test)]
mod tests;

/// The floor of the window, as a rise of the attachment point above its
/// nominal length, fraction of the wire length: 0, where a heating wire
/// has left its cold plateau (about 1.7 V on the thesis wire, on the
/// steep part of its heating branch).
pub const FLOOR: f64 = 0.0;

/// The ceiling stays this fraction of the hot stroke below what every
/// wire reaches at the supply with all three hot: the last tenth, where
/// the heating branch flattens, is left out.
pub const CEIL_MARGIN: f64 = 0.1;

/// Draws of a random initial state before one under the stress limit is
/// taken as it is.
pub const REACH_TRIES: usize = 20;

/// What the three wires can hold, fractions of the wire length.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Window {
    /// The lowest attachment point of a goal rises this far.
    pub floor: f64,
    /// No goal needs a point higher than this.
    pub ceil: f64,
    /// The centre's highest rise at which the wires stay at or under
    /// their stress limit (the spring's load over three wires).
    pub max_centre: f64,
    /// A wire's lowest rise (cold, at the highest stress the supply
    /// gives).
    pub lo: f64,
    /// A wire's highest rise (hot, the others cold).
    pub hi: f64,
}

impl Window {
    /// Whether the tilt `(θx, θy)` (rad) can be held (see the [module
    /// docs](self)).
    pub fn reachable(&self, load: &PlatformLoad, length_m: f64, tilt: (f64, f64)) -> bool {
        let l = length_m;
        load.reachable(
            tilt.0,
            tilt.1,
            self.floor * l,
            self.ceil * l,
            self.max_centre * l,
        )
    }

    /// The largest tilt magnitude the window's spread allows in its best
    /// direction (about x: the spread is `1.5 r tan θ` there), rad; the
    /// stress limit may cut it further.
    pub fn max_tilt_rad(&self, load: &PlatformLoad, length_m: f64) -> f64 {
        ((self.ceil - self.floor) * length_m / (1.5 * load.radius_m)).atan()
    }

    /// The largest tilt magnitude the window's spread allows in every
    /// direction (about y the spread is `√3 r tan θ`, the most), rad; the
    /// stress limit may cut it further.
    pub fn every_direction_tilt_rad(&self, load: &PlatformLoad, length_m: f64) -> f64 {
        ((self.ceil - self.floor) * length_m / (3f64.sqrt() * load.radius_m)).atan()
    }
}

/// The rises (fractions of the wire length) that hold `tilt` with the
/// lowest point at `floor`: the decoupling both controllers use.
pub fn targets(load: &PlatformLoad, length_m: f64, tilt: (f64, f64), floor: f64) -> [f64; 3] {
    let z = load.rises_m(0.0, tilt.0, tilt.1);
    let lo = z[0].min(z[1]).min(z[2]);
    z.map(|zi| floor + (zi - lo) / length_m)
}

/// A move of the three wires: each forced with its own voltage for its own
/// time, then all held.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointMove {
    /// Each wire's forcing voltage, V.
    pub drive_v: [f64; 3],
    /// How long each is forced, s.
    pub drive_s: [f64; 3],
    /// Each wire's hold after its forcing, V.
    pub hold_v: [f64; 3],
    /// How long the hold lasts after the longest forcing, s.
    pub hold_s: f64,
}

impl JointMove {
    /// Holding `v` for `hold_s`.
    pub fn hold(v: [f64; 3], hold_s: f64) -> Self {
        Self {
            drive_v: v,
            drive_s: [0.0; 3],
            hold_v: v,
            hold_s,
        }
    }

    /// The move as constant pieces `(voltages, duration)`.
    pub fn segments(&self) -> Vec<([f64; 3], f64)> {
        let mut ends: Vec<f64> = self.drive_s.iter().copied().filter(|&d| d > 0.0).collect();
        ends.sort_by(f64::total_cmp);
        ends.dedup();
        let total = ends.last().copied().unwrap_or(0.0) + self.hold_s;
        ends.push(total);
        let mut out = Vec::with_capacity(ends.len());
        let mut t = 0.0;
        for e in ends {
            if e > t {
                let v = core::array::from_fn(|i| {
                    if t < self.drive_s[i] {
                        self.drive_v[i]
                    } else {
                        self.hold_v[i]
                    }
                });
                out.push((v, e - t));
                t = e;
            }
        }
        out
    }
}

/// The `platform` preset (or its variant of a configuration) driven by
/// three voltages (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct PlatformPlant<H> {
    assembly: Assembly<H, 3>,
    twin: Assembly<H, 3>,
    load: PlatformLoad,
    length_m: f64,
    max_voltage_v: f64,
    volts: [f64; 3],
    rose: [bool; 3],
    counts: FaultCounts,
    window: Window,
    recorder: crate::hold::Recorder<3>,
}

impl PlatformPlant<TanhHysteresis<{ sma_model::TANH_MEMORY }>> {
    /// The `platform` preset with the mechanics and load of `config`
    /// (checked, the error names the key), a supply of `max_voltage_v`;
    /// its twin is the preset's own model, whatever `config` says.
    pub fn with_config(config: &AssemblyConfig, max_voltage_v: f64) -> Result<Self, SimError> {
        let build = |c: &AssemblyConfig| {
            AssemblyPreset::Platform
                .build_with::<3>(c)
                .map_err(SimError::Param)
        };
        Self::new(
            build(config)?,
            build(&AssemblyPreset::Platform.config())?,
            max_voltage_v,
        )
    }
}

impl<H: Hysteresis + Clone> PlatformPlant<H> {
    /// A plant around `assembly` (a platform) and its supply limit, with
    /// `twin` the controllers' model of it, fed the same voltages (see
    /// [`twin`](Self::twin)); the window is measured on the assembly by
    /// saturating holds, and both are left at rest.
    pub fn new(
        assembly: Assembly<H, 3>,
        twin: Assembly<H, 3>,
        max_voltage_v: f64,
    ) -> Result<Self, SimError> {
        let Load::Platform(load) = *assembly.load() else {
            return Err(SimError::Param(ParamError::new(
                "assembly.wires",
                3.0,
                "the load is not a platform",
            )));
        };
        if !(max_voltage_v.is_finite() && max_voltage_v > 0.0) {
            return Err(SimError::Param(ParamError::new(
                "supply.max_voltage_v",
                max_voltage_v,
                "must be positive",
            )));
        }
        let length_m = assembly.wires()[0].params().length_m;
        let mut p = Self {
            assembly,
            twin,
            load,
            length_m,
            max_voltage_v,
            volts: [0.0; 3],
            rose: [true; 3],
            counts: FaultCounts::default(),
            window: Window {
                floor: FLOOR,
                ceil: FLOOR,
                max_centre: 0.0,
                lo: 0.0,
                hi: 0.0,
            },
            recorder: crate::hold::Recorder::default(),
        };
        let v = max_voltage_v;
        p.hold([0.0, v, v], REACH_HOLD_S, None)?;
        let lo = p.rises()[0];
        p.hold([v, v, v], REACH_HOLD_S, None)?;
        let all_hot = p.rises()[0];
        p.hold([v, 0.0, 0.0], REACH_HOLD_S, None)?;
        let hi = p.rises()[0];
        p.hold([0.0; 3], REACH_HOLD_S, None)?;
        let m = p.assembly.mechanics()[0];
        let d = p.assembly.wires()[0].params().diameter_m;
        let area = core::f64::consts::PI * d * d / 4.0;
        let max_force = 3.0 * m.max_stress_mpa * 1e6 * area;
        let max_centre = if load.rate_n_per_m > 0.0 {
            (max_force - load.weight_n - load.preload_n) / load.rate_n_per_m / length_m
        } else if max_force >= load.weight_n + load.preload_n {
            f64::INFINITY
        } else {
            f64::NEG_INFINITY
        };
        p.window = Window {
            floor: FLOOR,
            ceil: all_hot - CEIL_MARGIN * (all_hot - FLOOR),
            max_centre,
            lo,
            hi,
        };
        p.counts = FaultCounts::default();
        p.assembly.clear_faults();
        Ok(p)
    }

    /// The model beside the assembly: the preset's platform, held at every
    /// voltage the assembly is held at since it was made (as a device
    /// would step its model with what it commands). It knows the
    /// assembly's history, not its constants: on a variant it drifts.
    pub fn twin(&self) -> &Assembly<H, 3> {
        &self.twin
    }

    /// The wire length `L` the rises are fractions of, m.
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// The platform's geometry and load.
    pub fn load(&self) -> &PlatformLoad {
        &self.load
    }

    /// What the wires can hold.
    pub fn window(&self) -> Window {
        self.window
    }

    /// The supply limit, V.
    pub fn max_voltage_v(&self) -> f64 {
        self.max_voltage_v
    }

    /// The true state of the wires and the platform.
    pub fn state(&self) -> AssemblyState<3> {
        self.assembly.state()
    }

    /// Starts keeping every sample's state (see [`take_trace`](Self::take_trace)).
    pub fn record(&mut self) {
        self.recorder.start();
    }

    /// The states sampled since the case began (its start first), if
    /// recording ([`record`](Self::record)); empty otherwise.
    pub fn take_trace(&mut self) -> Vec<AssemblyState<3>> {
        self.recorder.take()
    }

    /// A case begins here: what was recorded before it (the reach to its
    /// start) is dropped.
    pub fn restart_trace(&mut self) {
        let s = self.state();
        self.recorder.restart(&s);
    }

    /// Each attachment point's rise, fraction of the wire length.
    pub fn rises(&self) -> [f64; 3] {
        rises_of(&self.state(), self.length_m)
    }

    /// The tilts `(θx, θy)`, rad.
    pub fn tilt(&self) -> (f64, f64) {
        let p = self.state().pose;
        (p.tilt_x_rad, p.tilt_y_rad)
    }

    /// The voltages held last, V.
    pub fn volts(&self) -> [f64; 3] {
        self.volts
    }

    /// Whether each wire's last motion was a rise (it contracted).
    pub fn rose(&self) -> [bool; 3] {
        self.rose
    }

    /// Fault counts and the peak stress so far.
    pub fn faults(&self) -> FaultCounts {
        self.counts
    }

    /// Starts the peak stress again from the present state's.
    pub fn reset_peak(&mut self) {
        let s = self.state();
        self.counts.peak_stress_mpa = s.members.iter().map(|m| m.stress_mpa).fold(0.0, f64::max);
    }

    /// Electrical energy given to the wires so far, J.
    pub fn energy_j(&self) -> f64 {
        self.state().members.iter().map(|m| m.energy_j).sum()
    }

    /// The thermal model of wire `i`.
    pub fn thermal(&self, i: usize) -> ThermalModel {
        *self.assembly.wires()[i].thermal()
    }

    /// Each wire's thermal state: the voltage whose steady state its
    /// temperature is, V.
    pub fn thermal_state_v(&self) -> [f64; 3] {
        core::array::from_fn(|i| {
            let t = self.assembly.wires()[i].state().temperature_c;
            self.thermal(i).voltage_for_steady_state(t).unwrap_or(0.0)
        })
    }

    /// The fast move to holds `v`: each wire forced from its present
    /// temperature with the supply (or 0 V) toward its hold's steady
    /// state ([`Fast::plan`]), then all held `hold_s`.
    pub fn fast_move(&self, v: [f64; 3], fast: &Fast, hold_s: f64) -> JointMove {
        let mut mv = JointMove::hold(v, hold_s);
        let from = self.thermal_state_v();
        for (i, &vi) in v.iter().enumerate() {
            let m = fast.plan(from[i], vi, self.max_voltage_v);
            mv.drive_v[i] = m.drive_v;
            mv.drive_s[i] = m.drive_s;
        }
        mv
    }

    /// Holds `v` for `duration_s` in samples, counting faults; each
    /// sample to `each`.
    pub fn hold(
        &mut self,
        v: [f64; 3],
        duration_s: f64,
        mut each: Option<&mut dyn FnMut(&AssemblyState<3>)>,
    ) -> Result<(), SimError> {
        if let Some(&bad) = v
            .iter()
            .find(|x| !(x.is_finite() && **x >= 0.0 && **x <= self.max_voltage_v))
        {
            return Err(SimError::Voltage(bad));
        }
        self.volts = v;
        if duration_s <= 0.0 {
            return Ok(());
        }
        let before = self.rises();
        let mut peak = self.counts.peak_stress_mpa;
        let mut flags = Faults::NONE;
        let recorder = &mut self.recorder;
        self.assembly
            .hold_sampled(v, duration_s, SAMPLE_S, |s| {
                for m in &s.members {
                    peak = peak.max(m.stress_mpa);
                }
                flags |= s.faults;
                recorder.push(s);
                if let Some(f) = each.as_mut() {
                    f(s);
                }
            })
            .map_err(SimError::Param)?;
        self.twin.hold(v, duration_s).map_err(SimError::Param)?;
        self.counts.peak_stress_mpa = peak;
        if flags.is_fault() {
            self.counts.overload_holds += 1;
        }
        if self.state().faults.any_slack() {
            self.counts.slack_holds += 1;
        }
        let after = self.rises();
        for i in 0..3 {
            if (after[i] - before[i]).abs() > 1e-6 {
                self.rose[i] = after[i] > before[i];
            }
        }
        Ok(())
    }

    /// Runs `mv`, each sample to `each`.
    pub fn apply(
        &mut self,
        mv: &JointMove,
        mut each: Option<&mut dyn FnMut(&AssemblyState<3>)>,
    ) -> Result<(), SimError> {
        for (v, d) in mv.segments() {
            match each.as_mut() {
                Some(f) => self.hold(v, d, Some(&mut **f))?,
                None => self.hold(v, d, None)?,
            }
        }
        Ok(())
    }

    /// A random initial state: each wire, on its own random branch, first
    /// saturated the other way (0 V before heating, the supply before
    /// cooling) and then held at its own random voltage, both
    /// [`REACH_HOLD_S`]. A state that ends above a wire's stress limit (a
    /// stiff spring with every wire hot) is no state to start from: it is
    /// drawn again, up to [`REACH_TRIES`] times.
    pub fn reach_random(&mut self, rng: &mut Rng) -> Result<[Branch; 3], SimError> {
        let v = self.max_voltage_v;
        let limit = self.assembly.mechanics()[0].max_stress_mpa;
        let mut branches = [Branch::Heating; 3];
        for _ in 0..REACH_TRIES {
            branches = core::array::from_fn(|_| {
                if rng.uniform() < 0.5 {
                    Branch::Heating
                } else {
                    Branch::Cooling
                }
            });
            let pre = branches.map(|b| if b == Branch::Heating { 0.0 } else { v });
            let to: [f64; 3] = core::array::from_fn(|_| rng.range(0.0, v));
            self.hold(pre, REACH_HOLD_S, None)?;
            self.hold(to, REACH_HOLD_S, None)?;
            if self.state().members.iter().all(|m| m.stress_mpa <= limit) {
                break;
            }
        }
        self.rose = branches.map(|b| b == Branch::Heating);
        Ok(branches)
    }
}

/// Each attachment point's rise in `s`, fractions of `length_m`.
pub fn rises_of(s: &AssemblyState<3>, length_m: f64) -> [f64; 3] {
    s.members.map(|m| (length_m - m.length_m) / length_m)
}

//! The equilibrium of a sub-step: the load's force, each wire's stress,
//! the pose.

use super::{Assembly, Faults, Load, MemberState, Pose};
use crate::hysteresis::Hysteresis;
use crate::wire::Wire;

/// Cross-section of a wire, m².
pub(super) fn area_m2<H: Hysteresis>(w: &Wire<H>) -> f64 {
    let d = w.params().diameter_m;
    core::f64::consts::PI * d * d / 4.0
}

/// How far above its limit a stress may be sought before the equilibrium
/// is given up as unsolved.
const CAP_OVER_LIMIT: f64 = 20.0;

/// A root of the increasing `g` in `[a, b]` with `g(a) < 0 ≤ g(b)`: the
/// Illinois variant of regula falsi, bisecting whenever two of its steps
/// have not halved the bracket, to a bracket of 1e-12 of its upper end
/// (1e-18 N near zero). The end with the smaller residual.
fn root(mut a: f64, mut fa: f64, mut b: f64, mut fb: f64, g: impl Fn(f64) -> f64) -> f64 {
    if fb == 0.0 {
        return b;
    }
    let (mut wa, mut wb) = (fa, fb);
    let mut side = 0i8;
    let mut width = b - a;
    let mut stalled = 0;
    for _ in 0..400 {
        if b - a <= 1e-12 * b.max(1e-6) {
            break;
        }
        let falsi = b - wb * (b - a) / (wb - wa);
        let c = if stalled >= 2 || falsi.is_nan() || falsi <= a || falsi >= b {
            0.5 * (a + b)
        } else {
            falsi
        };
        let fc = g(c);
        if fc == 0.0 {
            return c;
        }
        if fc < 0.0 {
            (a, fa, wa) = (c, fc, fc);
            if side == -1 {
                wb *= 0.5;
            }
            side = -1;
        } else {
            (b, fb, wb) = (c, fc, fc);
            if side == 1 {
                wa *= 0.5;
            }
            side = 1;
        }
        if b - a <= 0.5 * width {
            width = b - a;
            stalled = 0;
        } else {
            stalled += 1;
        }
    }
    if -fa < fb { a } else { b }
}

impl<H: Hysteresis + Clone, const N: usize> Assembly<H, N> {
    /// The stress in wire `i` when the load's force is `force_n`, MPa.
    fn stress_mpa(&self, i: usize, force_n: f64) -> f64 {
        force_n * self.load.share(i) / area_m2(&self.wires[i]) * 1e-6
    }

    /// The length of wire `i` at temperature `t` if the load's force were
    /// `force_n`, its hysteresis moved once from `pre`: the same move
    /// [`Wire::restart_at_stress`] makes, so a committed wire has it to the
    /// bit.
    fn trial_length_m(&self, i: usize, pre: &H, t: f64, force_n: f64) -> f64 {
        let w = &self.wires[i];
        let stress = self.stress_mpa(i, force_n);
        let mut p = *w.physics();
        p.stress_mpa = stress;
        let mut h = pre.clone();
        h.update(t - p.transformation_shift_c());
        let s = self.mechanics[i].strain(h.strain(), h.phase_fraction(), t, stress);
        w.params().length_m * (1.0 - s.total)
    }

    /// The platform's rise at the centre for the wires' lengths, m.
    fn rise_m(&self, lengths: &[f64; N]) -> f64 {
        (0..N)
            .map(|i| self.load.share(i) * (self.wires[i].params().length_m - lengths[i]))
            .sum()
    }

    /// The residual of the load's equilibrium at `force_n` with the wires'
    /// lengths: increasing in the force (N for a hanging wire and a
    /// platform, m for a pair).
    fn residual(&self, lengths: &[f64; N], force_n: f64) -> f64 {
        match self.load {
            Load::Hanging(l) => force_n - l.force_n(self.wires[0].params().length_m, lengths[0]),
            Load::Pair(l) => {
                lengths.iter().sum::<f64>() + 2.0 * l.link_compliance_m_per_n * force_n - l.span_m
            }
            Load::Platform(l) => force_n - l.force_n(self.rise_m(lengths)),
        }
    }

    /// The load's force for the hysteresis states `pre` at the present
    /// temperatures, and whether it is beyond the cap (unsolved). Zero when
    /// even no force leaves the wires too long for the geometry (slack).
    fn solve(&self, pre: &[H; N]) -> (f64, bool) {
        let temps: [f64; N] = core::array::from_fn(|i| self.wires[i].state().temperature_c);
        let g = |f: f64| {
            let lengths: [f64; N] =
                core::array::from_fn(|i| self.trial_length_m(i, &pre[i], temps[i], f));
            self.residual(&lengths, f)
        };
        let g0 = g(0.0);
        if g0 >= 0.0 || g0.is_nan() {
            return (0.0, false);
        }
        let cap = (0..N)
            .map(|i| {
                CAP_OVER_LIMIT * self.mechanics[i].max_stress_mpa * 1e6 * area_m2(&self.wires[i])
                    / self.load.share(i)
            })
            .fold(f64::INFINITY, f64::min);
        let (mut lo, mut glo) = (0.0, g0);
        let mut hi = (1.25 * self.state.force_n).max(1e-3 * cap).min(cap);
        let mut ghi = g(hi);
        while ghi < 0.0 {
            if hi >= cap {
                return (cap, true);
            }
            (lo, glo) = (hi, ghi);
            hi = (2.0 * hi).min(cap);
            ghi = g(hi);
        }
        (root(lo, glo, hi, ghi, g), false)
    }

    /// Solves the equilibrium from the hysteresis states `pre` (each
    /// wire's at the sub-step's start) at the present temperatures, moves
    /// each wire to its stress, and refreshes the state; the flags of the
    /// result. A hanging dead weight sets its stress without a solve (the
    /// hysteresis untouched when it is unchanged).
    pub(super) fn equilibrate(&mut self, pre: [H; N]) -> Faults {
        let mut faults = Faults::NONE;
        let force_n = match self.load {
            Load::Hanging(l) if l.rate_n_per_m == 0.0 => {
                let f = l.weight_n + l.preload_n;
                for i in 0..N {
                    let stress = self.stress_mpa(i, f);
                    // A finite force of a checked load: cannot fail.
                    let _ = self.wires[i].set_stress_mpa(stress);
                }
                f
            }
            _ => {
                let (f, unsolved) = self.solve(&pre);
                if unsolved {
                    faults |= Faults::UNSOLVED;
                }
                for (i, h) in pre.into_iter().enumerate() {
                    let stress = self.stress_mpa(i, f);
                    self.wires[i].restart_at_stress(h, stress);
                }
                f
            }
        };
        faults | self.refresh(force_n)
    }

    /// The state after a solve that found `force_n`; the slack and overload
    /// flags.
    fn refresh(&mut self, force_n: f64) -> Faults {
        let slack = force_n <= 0.0;
        let mut faults = Faults::NONE;
        for i in 0..N {
            let w = &self.wires[i];
            let ws = w.state();
            let stress = w.physics().stress_mpa;
            let m = &self.mechanics[i];
            let strain = m.strain(ws.strain, ws.phase_fraction, ws.temperature_c, stress);
            let member = &mut self.state.members[i];
            *member = MemberState {
                wire: ws,
                stress_mpa: stress,
                force_n: force_n.max(0.0) * self.load.share(i),
                shift_c: w.physics().transformation_shift_c(),
                strain,
                length_m: w.params().length_m * (1.0 - strain.total),
                slack,
                energy_j: member.energy_j,
            };
            if stress > m.max_stress_mpa {
                faults |= Faults::overload(i);
            }
            if slack {
                faults |= Faults::slack(i);
            }
        }
        self.state.force_n = force_n.max(0.0);
        self.state.pose = self.pose(slack);
        self.state.time_s = self.wires[0].state().time_s;
        faults
    }

    /// The pose from the members' lengths; when slack, the geometry's
    /// lengths are written into the members first.
    fn pose(&mut self, slack: bool) -> Pose {
        let lengths: [f64; N] = core::array::from_fn(|i| self.state.members[i].length_m);
        let nominal: [f64; N] = core::array::from_fn(|i| self.wires[i].params().length_m);
        match self.load {
            Load::Hanging(l) => {
                let mut len = lengths[0];
                if slack && l.rate_n_per_m > 0.0 {
                    len = len.min(nominal[0] + (l.weight_n + l.preload_n) / l.rate_n_per_m);
                }
                self.state.members[0].length_m = len;
                Pose {
                    position_m: nominal[0] - len,
                    ..Pose::default()
                }
            }
            Load::Pair(l) => {
                let x = if slack {
                    // Both slack: the joint stays where it was, as far as
                    // the wires' lengths allow.
                    let before = 0.5 * l.span_m - self.state.pose.position_m;
                    let x = before.min(lengths[0]).max(l.span_m - lengths[1]);
                    self.state.members[0].length_m = x;
                    self.state.members[1].length_m = l.span_m - x;
                    x
                } else {
                    lengths[0] + l.link_compliance_m_per_n * self.state.force_n
                };
                Pose {
                    position_m: 0.5 * l.span_m - x,
                    ..Pose::default()
                }
            }
            Load::Platform(l) => {
                let mut rise: [f64; N] = core::array::from_fn(|i| nominal[i] - lengths[i]);
                if slack && l.rate_n_per_m > 0.0 {
                    // Resting on its spring, level.
                    let h = -(l.weight_n + l.preload_n) / l.rate_n_per_m;
                    for i in 0..N {
                        rise[i] = h;
                        self.state.members[i].length_m = nominal[i] - h;
                    }
                }
                platform_pose(&rise, l.radius_m)
            }
        }
    }
}

/// The pose of a platform whose attachment points rose by `rise_m` (the
/// plane through the three points; 3 wires at 120°).
fn platform_pose<const N: usize>(rise_m: &[f64; N], radius_m: f64) -> Pose {
    let (mut h, mut a, mut b) = (0.0, 0.0, 0.0);
    for (i, z) in rise_m.iter().enumerate() {
        let phi = super::PlatformLoad::ANGLES_RAD[i % 3];
        h += z / 3.0;
        a += z * libm::cos(phi);
        b += z * libm::sin(phi);
    }
    let k = 2.0 / (3.0 * radius_m);
    Pose {
        position_m: h,
        tilt_x_rad: libm::atan(k * b),
        tilt_y_rad: libm::atan(-k * a),
    }
}

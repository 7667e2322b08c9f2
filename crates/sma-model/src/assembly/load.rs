//! What the wires of an assembly pull against.

use crate::error::{ParamError, non_negative, positive};

/// One wire lifting a load at its lower end: a dead weight, a bias spring,
/// or both. The spring's force is `preload_n` when the wire has its
/// nominal length `L` and grows by `rate_n_per_m` per metre the wire
/// contracts: `F = weight + preload + rate (L − ℓ)`. A rate of 0 is a
/// constant load (the [`Wire`](crate::Wire) of today).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct HangingLoad {
    /// Dead weight on the wire, N.
    pub weight_n: f64,
    /// Bias spring rate, N/m (0: no spring).
    pub rate_n_per_m: f64,
    /// Bias spring force at the wire's nominal length, N.
    pub preload_n: f64,
}

impl HangingLoad {
    /// The thesis' rig: a free weight giving about 120 MPa on the
    /// 0.254 mm wire (6.08 N), no spring.
    pub const THESIS: HangingLoad = HangingLoad {
        weight_n: 6.08,
        rate_n_per_m: 0.0,
        preload_n: 0.0,
    };

    /// Checks the values; the error names the `spring.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        non_negative("spring.weight_n", self.weight_n)?;
        non_negative("spring.rate_n_per_m", self.rate_n_per_m)?;
        non_negative("spring.preload_n", self.preload_n)?;
        Ok(())
    }

    /// The load at the wire's length `length_m` when its nominal length is
    /// `nominal_m`, N.
    pub fn force_n(&self, nominal_m: f64, length_m: f64) -> f64 {
        self.weight_n + self.preload_n + self.rate_n_per_m * (nominal_m - length_m)
    }
}

impl Default for HangingLoad {
    fn default() -> Self {
        Self::THESIS
    }
}

/// Two wires in series across a fixed span, meeting at a joint: wire 0
/// (A) from the left anchor to the joint, wire 1 (B) from the joint to the
/// right anchor. Each line may have a spring (a compliant link) in series
/// with its wire. Both carry the same force; the lengths of wires and links
/// sum to the span.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct PairLoad {
    /// Distance between the anchors, m (wires and links together).
    pub span_m: f64,
    /// Compliance of the link in series with each wire, m/N (0: the wires
    /// are tied to the joint and the anchors directly).
    pub link_compliance_m_per_n: f64,
}

impl PairLoad {
    /// Checks the values; the error names the `pair.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("pair.span_m", self.span_m)?;
        non_negative("pair.link_compliance_m_per_n", self.link_compliance_m_per_n)?;
        Ok(())
    }
}

impl Default for PairLoad {
    fn default() -> Self {
        PairLoad {
            span_m: 0.26,
            link_compliance_m_per_n: 0.0,
        }
    }
}

/// Three vertical wires holding a rigid platform from a fixed frame, at
/// 90°, 210° and 330° on a circle of `radius_m` (wire 0 on the +y axis),
/// with a load at its centre: a dead weight and a spring to the ground,
/// whose force is `preload_n` when the centre is at its nominal height
/// (every wire at its nominal length) and grows by `rate_n_per_m` per metre
/// the centre rises.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct PlatformLoad {
    /// Radius of the circle of attachment points, m.
    pub radius_m: f64,
    /// Dead weight at the centre, N.
    pub weight_n: f64,
    /// Rate of the spring under the centre, N/m (0: no spring).
    pub rate_n_per_m: f64,
    /// The spring's force at the nominal height, N.
    pub preload_n: f64,
}

impl PlatformLoad {
    /// The angles of the attachment points, rad.
    pub const ANGLES_RAD: [f64; 3] = [
        core::f64::consts::FRAC_PI_2,
        core::f64::consts::FRAC_PI_2 + 2.0 * core::f64::consts::FRAC_PI_3,
        core::f64::consts::FRAC_PI_2 + 4.0 * core::f64::consts::FRAC_PI_3,
    ];

    /// Checks the values; the error names the `platform.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("platform.radius_m", self.radius_m)?;
        non_negative("platform.weight_n", self.weight_n)?;
        non_negative("platform.rate_n_per_m", self.rate_n_per_m)?;
        non_negative("platform.preload_n", self.preload_n)?;
        Ok(())
    }

    /// The load at a rise of the centre `rise_m` above its nominal height, N.
    pub fn force_n(&self, rise_m: f64) -> f64 {
        self.weight_n + self.preload_n + self.rate_n_per_m * rise_m
    }

    /// The inverse kinematics: how far each attachment point rises for the
    /// centre at `rise_m` and the tilts `tilt_x_rad` (the +y side up) and
    /// `tilt_y_rad` (the −x side up), m. The plane `z = h + a x + b y`
    /// with `b = tan θx`, `a = −tan θy`, at each point `(r cos φ, r sin φ)`:
    /// the inverse of the pose the assembly reports from the three rises.
    pub fn rises_m(&self, rise_m: f64, tilt_x_rad: f64, tilt_y_rad: f64) -> [f64; 3] {
        let (a, b) = (-libm::tan(tilt_y_rad), libm::tan(tilt_x_rad));
        Self::ANGLES_RAD
            .map(|phi| rise_m + self.radius_m * (a * libm::cos(phi) + b * libm::sin(phi)))
    }

    /// The largest difference between two attachment points' rises that
    /// the tilts need, m: the stroke a tilt takes, whatever the centre's
    /// rise. Between `1.5 r |∇z|` and `√3 r |∇z|` by direction.
    pub fn tilt_spread_m(&self, tilt_x_rad: f64, tilt_y_rad: f64) -> f64 {
        let z = self.rises_m(0.0, tilt_x_rad, tilt_y_rad);
        let hi = z[0].max(z[1]).max(z[2]);
        let lo = z[0].min(z[1]).min(z[2]);
        hi - lo
    }

    /// The tilts reachable with every wire's rise within `floor_m..=ceil_m`
    /// and the centre no higher than `max_centre_m` (where the spring's
    /// load reaches the wires' stress limit): the spread fits the window,
    /// and the centre, with the lowest point at `floor_m`, is low enough.
    /// The wires stay taut at every pose: each carries a third of the
    /// weight, preload and spring, positive while the spring is not
    /// below its free length.
    pub fn reachable(
        &self,
        tilt_x_rad: f64,
        tilt_y_rad: f64,
        floor_m: f64,
        ceil_m: f64,
        max_centre_m: f64,
    ) -> bool {
        let z = self.rises_m(0.0, tilt_x_rad, tilt_y_rad);
        let lo = z[0].min(z[1]).min(z[2]);
        let centre = floor_m - lo;
        self.tilt_spread_m(tilt_x_rad, tilt_y_rad) <= ceil_m - floor_m
            && centre <= max_centre_m
            && self.force_n(centre) > 0.0
    }
}

impl Default for PlatformLoad {
    fn default() -> Self {
        PlatformLoad {
            radius_m: 0.03,
            weight_n: 18.24,
            rate_n_per_m: 0.0,
            preload_n: 0.0,
        }
    }
}

/// What the wires of an [`Assembly`](super::Assembly) pull against; it
/// fixes the number of wires.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Load {
    /// One wire, a weight and/or a bias spring.
    Hanging(HangingLoad),
    /// Two wires against each other across a span.
    Pair(PairLoad),
    /// Three wires holding a platform.
    Platform(PlatformLoad),
}

impl Load {
    /// The number of wires this load takes.
    pub fn wires(&self) -> usize {
        match self {
            Load::Hanging(_) => 1,
            Load::Pair(_) => 2,
            Load::Platform(_) => 3,
        }
    }

    /// The name of the kind: `hanging`, `pair`, `platform`.
    pub fn name(&self) -> &'static str {
        match self {
            Load::Hanging(_) => "hanging",
            Load::Pair(_) => "pair",
            Load::Platform(_) => "platform",
        }
    }

    /// Checks the values; the error names the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        match self {
            Load::Hanging(l) => l.validate(),
            Load::Pair(l) => l.validate(),
            Load::Platform(l) => l.validate(),
        }
    }

    /// Each wire's share of the load's force: 1 for a hanging wire and both
    /// wires of a pair (one force runs through the line), 1/3 each for the
    /// platform (statics of three parallel wires with a central load: the
    /// forces and moments balance only with equal forces).
    pub fn share(&self, _wire: usize) -> f64 {
        match self {
            Load::Hanging(_) | Load::Pair(_) => 1.0,
            Load::Platform(_) => 1.0 / 3.0,
        }
    }

    /// Whether the force does not depend on the wires' lengths (a hanging
    /// dead weight): then no equilibrium is solved.
    pub fn is_constant(&self) -> bool {
        matches!(self, Load::Hanging(l) if l.rate_n_per_m == 0.0)
    }
}

//! Modified Preisach model (thesis Ch. V) with thermoelastic boundary curves.
//!
//! # Formulation
//!
//! The wire is a population of *hysterons*. A hysteron `(α, β)` with
//! `α ≥ β` switches to austenite when the temperature rises to `α` and back to
//! martensite when it falls to `β`. The austenite phase fraction `x` is the
//! mass of hysterons in the austenite state; strain is
//! `ε = ε_min + (ε_max − ε_min) x` over 0–3.3 % for Table 2.
//!
//! **Support.** Switching-up temperatures lie in `[A_s, A_f]`, switching-down
//! temperatures in `[M_f, M_s]`, and `α ≥ β` (a hysteron cannot switch up
//! below the temperature at which it switches down).
//!
//! **Boundary curves (Eq. 13–19).** The major heating branch is the
//! thermoelastic curve `ε(T) = 1 / (1 + exp[k (T − T_0H)])` with
//! `T_0H = (A_s + A_f)/2` (Eq. 14), `k = k_BH = 5.6/(A_s − A_f)` below `T_0H`
//! (bottom of the loop, Eq. 16) and `k = k_TH = 4.3/(A_s − A_f)` above it (top,
//! Eq. 17). The major cooling branch uses `T_0C = (M_s + M_f)/2`,
//! `k_BC = 3.6/(M_f − M_s)`, `k_TC = 4.5/(M_f − M_s)` (Eq. 15, 18, 19). Each
//! curve is rescaled affinely to run from exactly 0 at its start temperature
//! (`A_s`, `M_f`) to exactly 1 at its finish (`A_f`, `M_s`), so the transformation
//! temperatures of Table 2 mean what they say. The Table 2 values give Table 3
//! ([`PreisachParams::thermoelastic`]).
//!
//! **Density.** The boundary curves fix only the two marginal distributions
//! of `α` (heating) and `β` (cooling). Of all hysteron densities with these
//! marginals and support `α ≥ β`, we take the one closest, in relative entropy,
//! to independent `α` and `β`: an independent product is what one would
//! assume without further data, and `α ≥ β` is physics. It is computed once,
//! by Sinkhorn's iterative proportional fitting, on a grid of
//! [`GRID`] temperatures spanning `[min(M_f, A_s), max(A_f, M_s)]`
//! (about 0.4 °C apart for Table 2), with `M_f, A_s, T_0C, M_s, T_0H, A_f`
//! among the nodes.
//!
//! **Everett function.** `E(α, β)` is the hysteron mass in the triangle
//! `β ≤ β' ≤ α' ≤ α`, tabulated at the grid nodes and interpolated linearly
//! on the two triangles of each cell, which keeps `E = 0` on the diagonal and
//! `E` monotone, so branches are continuous and monotone. On the grid nodes
//! the major branches are Eq. 13 exactly; between nodes they are linear.
//!
//! **Memory staircase.** The reversal stack ([`ReversalMemory`]) holds the
//! alternating dominant extrema. A heating branch from a minimum `(T_a, x_a)` is
//! `x = x_a + E(T, T_a)`, a cooling branch from a maximum is
//! `x = x_a − E(T_a, T)`. Storing `x_a` with each reversal keeps the
//! staircase sum `Σ_k [E(M_k, m_{k−1}) − E(M_k, m_k)]` folded into the stack, so
//! one update costs O(1) plus O(loops closed) (never more than O(memory
//! length)), not O(number of hysterons). [`Preisach::staircase_fraction`]
//! evaluates the full sum for checking. The result is clamped to the major
//! loop, which only matters after the memory overflowed.

use crate::error::{ParamError, finite};
use crate::hysteresis::Hysteresis;
use crate::math::clamp;
use crate::memory::{Direction, HistoryPoint, ReversalMemory};

mod params;
mod plane;

pub use params::{PreisachParams, Thermoelastic};
pub use plane::PreisachPlane;
pub(crate) use plane::uniform_nodes;

/// Number of grid temperatures on each axis of the Preisach plane.
pub const GRID: usize = 101;

/// A history point of the Preisach model.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PreisachPoint {
    /// Temperature, °C (±∞ for a saturated anchor).
    pub temperature_c: f64,
    /// Phase fraction.
    pub fraction: f64,
}

impl HistoryPoint for PreisachPoint {
    fn temperature_c(&self) -> f64 {
        self.temperature_c
    }

    fn validate(&self) -> Result<(), ParamError> {
        crate::memory::temperature(self.temperature_c)?;
        crate::error::fraction("fraction", self.fraction)?;
        Ok(())
    }
}

const MARTENSITE: PreisachPoint = PreisachPoint {
    temperature_c: f64::NEG_INFINITY,
    fraction: 0.0,
};
const AUSTENITE: PreisachPoint = PreisachPoint {
    temperature_c: f64::INFINITY,
    fraction: 1.0,
};

/// The modified Preisach model with a memory of `CAP` reversal points.
///
/// It holds its Everett table inline (about 80 kB); box it where stack
/// space is short.
///
/// ```
/// use sma_model::{Hysteresis, Preisach, PreisachParams};
///
/// let p = PreisachParams::TABLE_2;
/// let mut model = Preisach::<64>::new(p, 21.0)?;
/// assert_eq!(model.update(45.0), 0.0); // nothing transforms below A_s
/// assert!((model.update(75.0) - 0.033).abs() < 1e-12); // all of it at A_f
/// # Ok::<(), sma_model::ParamError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Preisach<const CAP: usize = 64> {
    params: PreisachParams,
    plane: PreisachPlane,
    memory: ReversalMemory<PreisachPoint, CAP>,
}

impl<const CAP: usize> Preisach<CAP> {
    /// A fully martensitic wire at `temperature_c`.
    pub fn new(params: PreisachParams, temperature_c: f64) -> Result<Self, ParamError> {
        finite("temperature_c", temperature_c)?;
        Self::with_plane(params, PreisachPlane::new(&params)?, temperature_c)
    }

    /// A fully martensitic wire at `temperature_c` on any plane (for
    /// example [`PreisachPlane::from_density`]); `params` gives only the
    /// strain range (`strain_min`, `strain_max`).
    pub fn with_plane(
        params: PreisachParams,
        plane: PreisachPlane,
        temperature_c: f64,
    ) -> Result<Self, ParamError> {
        finite("temperature_c", temperature_c)?;
        let here = PreisachPoint {
            temperature_c,
            fraction: plane.heating_fraction(temperature_c),
        };
        Ok(Self {
            params,
            plane,
            memory: ReversalMemory::new(MARTENSITE, Direction::Heating, here),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &PreisachParams {
        &self.params
    }

    /// The Preisach plane (Everett table).
    pub fn plane(&self) -> &PreisachPlane {
        &self.plane
    }

    /// The reversal memory (the staircase).
    pub fn memory(&self) -> &ReversalMemory<PreisachPoint, CAP> {
        &self.memory
    }

    /// A model in a given state: the plane is rebuilt from `params` (it is
    /// deterministic), the history is `memory` (as from [`memory`](Self::memory)).
    pub fn from_memory(
        params: PreisachParams,
        memory: ReversalMemory<PreisachPoint, CAP>,
    ) -> Result<Self, ParamError> {
        let plane = PreisachPlane::new(&params)?;
        Ok(Self {
            params,
            plane,
            memory,
        })
    }

    /// The phase fraction recomputed from the whole staircase:
    /// `x_anchor + Σ` of the Everett increments of every remembered branch and
    /// of the current one. Equals [`phase_fraction`](Hysteresis::phase_fraction)
    /// up to rounding while the memory has not overflowed.
    pub fn staircase_fraction(&self) -> f64 {
        let points = self.memory.points();
        let mut direction = self.memory.direction();
        // Direction of the branch from points[k] alternates; work it out from the top.
        if points.len().is_multiple_of(2) {
            direction = direction.reversed();
        }
        let mut x = points[0].fraction;
        let mut from = points[0].temperature_c;
        for p in points[1..]
            .iter()
            .chain(core::iter::once(self.memory.current()))
        {
            x += match direction {
                Direction::Heating => self.plane.everett(p.temperature_c, from),
                Direction::Cooling => -self.plane.everett(from, p.temperature_c),
            };
            from = p.temperature_c;
            direction = direction.reversed();
        }
        x
    }
}

impl<const CAP: usize> Hysteresis for Preisach<CAP> {
    fn reset_martensite(&mut self, temperature_c: f64) {
        let here = PreisachPoint {
            temperature_c,
            fraction: self.plane.heating_fraction(temperature_c),
        };
        self.memory.reset(MARTENSITE, Direction::Heating, here);
    }

    fn reset_austenite(&mut self, temperature_c: f64) {
        let here = PreisachPoint {
            temperature_c,
            fraction: self.plane.cooling_fraction(temperature_c),
        };
        self.memory.reset(AUSTENITE, Direction::Cooling, here);
    }

    fn update(&mut self, temperature_c: f64) -> f64 {
        if !temperature_c.is_finite() {
            return self.strain();
        }
        let Some(direction) = self.memory.prepare_move(temperature_c) else {
            return self.strain();
        };
        let a = *self.memory.start();
        let x = match direction {
            Direction::Heating => a.fraction + self.plane.everett(temperature_c, a.temperature_c),
            Direction::Cooling => a.fraction - self.plane.everett(a.temperature_c, temperature_c),
        };
        let x = clamp(
            x,
            self.plane.heating_fraction(temperature_c),
            self.plane.cooling_fraction(temperature_c),
        );
        self.memory.set_current(PreisachPoint {
            temperature_c,
            fraction: x,
        });
        self.params.strain(x)
    }

    fn strain(&self) -> f64 {
        self.params.strain(self.memory.current().fraction)
    }

    fn phase_fraction(&self) -> f64 {
        self.memory.current().fraction
    }

    fn temperature_c(&self) -> f64 {
        self.memory.current().temperature_c
    }

    fn major_heating_strain(&self, temperature_c: f64) -> f64 {
        self.params
            .strain(self.plane.heating_fraction(temperature_c))
    }

    fn major_cooling_strain(&self, temperature_c: f64) -> f64 {
        self.params
            .strain(self.plane.cooling_fraction(temperature_c))
    }

    fn direction(&self) -> Direction {
        self.memory.direction()
    }

    fn forgotten_reversals(&self) -> u64 {
        self.memory.forgotten()
    }
}

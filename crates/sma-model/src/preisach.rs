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

/// Number of grid temperatures on each axis of the Preisach plane.
pub const GRID: usize = 101;

/// Material parameters of Table 2.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct PreisachParams {
    /// Martensite start `M_s`, °C.
    pub m_s_c: f64,
    /// Martensite finish `M_f`, °C.
    pub m_f_c: f64,
    /// Austenite start `A_s`, °C.
    pub a_s_c: f64,
    /// Austenite finish `A_f`, °C.
    pub a_f_c: f64,
    /// Strain of full martensite, fraction.
    pub strain_min: f64,
    /// Strain of full austenite, fraction.
    pub strain_max: f64,
}

impl PreisachParams {
    /// Table 2 of the thesis.
    pub const TABLE_2: PreisachParams = PreisachParams {
        m_s_c: 60.0,
        m_f_c: 35.0,
        a_s_c: 45.0,
        a_f_c: 75.0,
        strain_min: 0.0,
        strain_max: 0.033,
    };

    /// Checks the values; the error names the `preisach.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        finite("preisach.m_s_c", self.m_s_c)?;
        finite("preisach.m_f_c", self.m_f_c)?;
        finite("preisach.a_s_c", self.a_s_c)?;
        finite("preisach.a_f_c", self.a_f_c)?;
        finite("preisach.strain_min", self.strain_min)?;
        finite("preisach.strain_max", self.strain_max)?;
        if self.a_f_c <= self.a_s_c {
            return Err(ParamError::new(
                "preisach.a_f_c",
                self.a_f_c,
                "must be above preisach.a_s_c (A_f > A_s)",
            ));
        }
        if self.m_s_c <= self.m_f_c {
            return Err(ParamError::new(
                "preisach.m_s_c",
                self.m_s_c,
                "must be above preisach.m_f_c (M_s > M_f)",
            ));
        }
        if self.a_s_c <= self.m_f_c {
            return Err(ParamError::new(
                "preisach.a_s_c",
                self.a_s_c,
                "must be above preisach.m_f_c (A_s > M_f)",
            ));
        }
        if self.a_f_c <= self.m_s_c {
            return Err(ParamError::new(
                "preisach.a_f_c",
                self.a_f_c,
                "must be above preisach.m_s_c (A_f > M_s)",
            ));
        }
        if self.strain_max <= self.strain_min {
            return Err(ParamError::new(
                "preisach.strain_max",
                self.strain_max,
                "must be above preisach.strain_min",
            ));
        }
        if self.strain_min < 0.0 {
            return Err(ParamError::new(
                "preisach.strain_min",
                self.strain_min,
                "must not be negative",
            ));
        }
        if self.strain_max >= 0.2 {
            return Err(ParamError::new(
                "preisach.strain_max",
                self.strain_max,
                "is a fraction and must be below 0.2 (20 %)",
            ));
        }
        Ok(())
    }

    /// Eq. 14–19: the thermoelastic constants (Table 3 for Table 2).
    pub fn thermoelastic(&self) -> Thermoelastic {
        Thermoelastic {
            t0_h_c: (self.a_s_c + self.a_f_c) / 2.0,
            t0_c_c: (self.m_s_c + self.m_f_c) / 2.0,
            k_bh_per_c: 5.6 / (self.a_s_c - self.a_f_c),
            k_th_per_c: 4.3 / (self.a_s_c - self.a_f_c),
            k_bc_per_c: 3.6 / (self.m_f_c - self.m_s_c),
            k_tc_per_c: 4.5 / (self.m_f_c - self.m_s_c),
        }
    }

    /// Lowest and highest temperature of the Preisach plane, °C.
    pub fn plane_c(&self) -> (f64, f64) {
        (self.m_f_c.min(self.a_s_c), self.a_f_c.max(self.m_s_c))
    }

    /// Phase fraction on the major heating branch (Eq. 13, rescaled to
    /// `[A_s, A_f]`), exact at every temperature.
    pub fn heating_fraction(&self, temperature_c: f64) -> f64 {
        let te = self.thermoelastic();
        rescaled(
            temperature_c,
            self.a_s_c,
            self.a_f_c,
            te.t0_h_c,
            te.k_bh_per_c,
            te.k_th_per_c,
        )
    }

    /// Phase fraction on the major cooling branch (Eq. 13, rescaled to
    /// `[M_f, M_s]`), exact at every temperature.
    pub fn cooling_fraction(&self, temperature_c: f64) -> f64 {
        let te = self.thermoelastic();
        rescaled(
            temperature_c,
            self.m_f_c,
            self.m_s_c,
            te.t0_c_c,
            te.k_bc_per_c,
            te.k_tc_per_c,
        )
    }

    /// Strain of a phase fraction.
    pub fn strain(&self, fraction: f64) -> f64 {
        self.strain_min + (self.strain_max - self.strain_min) * fraction
    }
}

impl Default for PreisachParams {
    fn default() -> Self {
        Self::TABLE_2
    }
}

/// Thermoelastic constants of Eq. 14–19 (the thesis' Table 3).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Thermoelastic {
    /// `T_0H`, °C.
    pub t0_h_c: f64,
    /// `T_0C`, °C.
    pub t0_c_c: f64,
    /// `k_BH`, 1/°C.
    pub k_bh_per_c: f64,
    /// `k_TH`, 1/°C.
    pub k_th_per_c: f64,
    /// `k_BC`, 1/°C.
    pub k_bc_per_c: f64,
    /// `k_TC`, 1/°C.
    pub k_tc_per_c: f64,
}

/// Eq. 13 with `k_bottom` below `t0` and `k_top` above.
fn eq13(temperature_c: f64, t0: f64, k_bottom: f64, k_top: f64) -> f64 {
    let k = if temperature_c <= t0 { k_bottom } else { k_top };
    1.0 / (1.0 + libm::exp(k * (temperature_c - t0)))
}

/// Eq. 13 rescaled to reach exactly 0 at `start` and 1 at `finish`.
fn rescaled(temperature_c: f64, start: f64, finish: f64, t0: f64, kb: f64, kt: f64) -> f64 {
    if temperature_c <= start {
        return 0.0;
    }
    if temperature_c >= finish {
        return 1.0;
    }
    let lo = eq13(start, t0, kb, kt);
    let hi = eq13(finish, t0, kb, kt);
    clamp((eq13(temperature_c, t0, kb, kt) - lo) / (hi - lo), 0.0, 1.0)
}

/// Grid temperatures: `GRID` nodes over `[lo, hi]`, uniform between the
/// knots `M_f, A_s, T_0C, M_s, T_0H, A_f`, which are nodes themselves, so
/// that the branches are exact at the transformation temperatures and the
/// kinks of Eq. 13 fall on nodes.
fn grid_nodes(params: &PreisachParams) -> [f64; GRID] {
    let te = params.thermoelastic();
    let mut knots = [
        params.m_f_c,
        params.a_s_c,
        te.t0_c_c,
        params.m_s_c,
        te.t0_h_c,
        params.a_f_c,
    ];
    knots.sort_unstable_by(f64::total_cmp);
    let (lo, hi) = (knots[0], knots[5]);
    let cells = (GRID - 1) as f64;
    let mut nodes = [hi; GRID];
    let mut k = 0; // node index
    nodes[0] = lo;
    for w in 1..6 {
        // cells up to knot w, proportional to its distance from lo
        let end = if w == 5 {
            GRID - 1
        } else {
            libm::round((knots[w] - lo) / (hi - lo) * cells) as usize
        };
        let end = end
            .max(k + usize::from(knots[w] > knots[w - 1]))
            .min(GRID - 1 - (5 - w));
        if end == k {
            continue; // repeated knot
        }
        let (a, b) = (nodes[k], knots[w]);
        for (i, node) in nodes.iter_mut().enumerate().take(end + 1).skip(k + 1) {
            *node = a + (b - a) * (i - k) as f64 / (end - k) as f64;
        }
        nodes[end] = b;
        k = end;
    }
    nodes
}

/// `GRID` nodes uniform over `[lo_c, hi_c]`: the grid of
/// [`PreisachPlane::from_density`].
pub(crate) fn uniform_nodes(lo_c: f64, hi_c: f64) -> [f64; GRID] {
    let mut nodes = [0.0; GRID];
    for (i, t) in nodes.iter_mut().enumerate() {
        *t = lo_c + (hi_c - lo_c) * i as f64 / (GRID - 1) as f64;
    }
    nodes
}

/// The Preisach plane: the Everett function on a `GRID × GRID` table.
#[derive(Debug, Clone, PartialEq)]
pub struct PreisachPlane {
    nodes: [f64; GRID],
    /// `E` at node `(a, b)` is `everett[a * GRID + b]` (`a`: α node, `b`: β node).
    everett: [f64; GRID * GRID],
    sinkhorn_iterations: u32,
    marginal_error: f64,
}

impl PreisachPlane {
    /// Largest marginal error accepted from the Sinkhorn iterations.
    pub const TOLERANCE: f64 = 1e-12;
    const MAX_ITERATIONS: u32 = 100_000;

    /// Builds the plane for `params` (validated here).
    pub fn new(params: &PreisachParams) -> Result<Self, ParamError> {
        params.validate()?;
        let n = GRID;
        let nodes = grid_nodes(params);
        let node = |i: usize| nodes[i];
        // Target masses of α cells (heating) and β cells (cooling).
        let mut gh = [0.0; GRID];
        let mut gc = [0.0; GRID];
        for i in 0..n - 1 {
            gh[i] = params.heating_fraction(node(i + 1)) - params.heating_fraction(node(i));
            gc[i] = params.cooling_fraction(node(i + 1)) - params.cooling_fraction(node(i));
        }
        // Hall's condition for a density with α ≥ β: the heating branch never
        // lies above the cooling branch.
        for i in 0..n {
            let t = node(i);
            if params.heating_fraction(t) > params.cooling_fraction(t) + 1e-12 {
                return Err(ParamError::new(
                    "preisach.a_s_c",
                    params.a_s_c,
                    "puts the heating branch above the cooling branch; no hysteron density with α ≥ β exists",
                ));
            }
        }
        // Cell masses m[i][j] (α cell i, β cell j), stored at i * GRID + j.
        let mut m = [0.0; GRID * GRID];
        for i in 0..n - 1 {
            for j in 0..=i {
                let w = if i == j { 0.5 } else { 1.0 };
                m[i * n + j] = w * gh[i] * gc[j];
            }
        }
        let mut iterations = 0;
        let mut error;
        loop {
            // Rows to the heating marginal.
            for i in 0..n - 1 {
                let row = &mut m[i * n..i * n + i + 1];
                let s: f64 = row.iter().sum();
                if s > 0.0 {
                    let r = gh[i] / s;
                    row.iter_mut().for_each(|v| *v *= r);
                }
            }
            // Columns to the cooling marginal; measure the row error left.
            let mut col = [0.0; GRID];
            for i in 0..n - 1 {
                for j in 0..=i {
                    col[j] += m[i * n + j];
                }
            }
            for j in 0..n - 1 {
                if col[j] > 0.0 {
                    col[j] = gc[j] / col[j];
                }
            }
            error = 0.0f64;
            for i in 0..n - 1 {
                let mut s = 0.0;
                for j in 0..=i {
                    m[i * n + j] *= col[j];
                    s += m[i * n + j];
                }
                error = error.max((s - gh[i]).abs());
            }
            iterations += 1;
            if error < Self::TOLERANCE || iterations >= Self::MAX_ITERATIONS {
                break;
            }
        }
        everett_in_place(&mut m);
        Ok(Self {
            nodes,
            everett: m,
            sinkhorn_iterations: iterations,
            marginal_error: error,
        })
    }

    /// A plane from any hysteron density: `mass(α_c, β_c)` is the density at
    /// the centre of each grid cell (α cell above or on the β cell), on
    /// `GRID` nodes uniform over `[lo_c, hi_c]`; the cell masses are
    /// normalised to a total of 1. The monotonicity a Preisach model needs
    /// (an Everett function that grows with α and falls with β) is exactly
    /// a density that is nowhere negative, so a negative or non-finite value
    /// is refused, as is a density with no mass. This is the general model:
    /// any rate-independent wire with return-point memory and congruent
    /// minor loops is one such density, whatever the shape of its loop.
    pub fn from_density(
        lo_c: f64,
        hi_c: f64,
        mass: impl Fn(f64, f64) -> f64,
    ) -> Result<Self, ParamError> {
        finite("preisach.plane_lo_c", lo_c)?;
        finite("preisach.plane_hi_c", hi_c)?;
        if hi_c <= lo_c + 1e-6 {
            return Err(ParamError::new(
                "preisach.plane_hi_c",
                hi_c,
                "must be above the plane's lowest temperature",
            ));
        }
        let n = GRID;
        let nodes = uniform_nodes(lo_c, hi_c);
        let mut m = [0.0; GRID * GRID];
        let mut total = 0.0;
        for i in 0..n - 1 {
            let a = 0.5 * (nodes[i] + nodes[i + 1]);
            for j in 0..=i {
                let b = 0.5 * (nodes[j] + nodes[j + 1]);
                let w = if i == j { 0.5 } else { 1.0 };
                let v = mass(a, b);
                if !(v.is_finite() && v >= 0.0) {
                    return Err(ParamError::new(
                        "preisach.density",
                        v,
                        "must be a finite, non-negative hysteron density",
                    ));
                }
                m[i * n + j] = w * v;
                total += w * v;
            }
        }
        if total.is_nan() || total <= 0.0 {
            return Err(ParamError::new(
                "preisach.density",
                total,
                "has no mass: no hysteron ever switches",
            ));
        }
        m.iter_mut().for_each(|v| *v /= total);
        everett_in_place(&mut m);
        Ok(Self {
            nodes,
            everett: m,
            sinkhorn_iterations: 0,
            marginal_error: 0.0,
        })
    }

    /// Sinkhorn iterations the construction took.
    pub fn sinkhorn_iterations(&self) -> u32 {
        self.sinkhorn_iterations
    }

    /// Largest difference between the density's heating marginal and Eq. 13
    /// over the grid cells, after construction.
    pub fn marginal_error(&self) -> f64 {
        self.marginal_error
    }

    /// The grid temperatures, °C.
    pub fn nodes_c(&self) -> &[f64; GRID] {
        &self.nodes
    }

    /// Cell index and fraction within the cell of `temperature_c` (clamped).
    #[inline]
    fn locate(&self, temperature_c: f64) -> (usize, f64) {
        let nodes = &self.nodes;
        // NaN lands here too.
        if temperature_c.partial_cmp(&nodes[0]) != Some(core::cmp::Ordering::Greater) {
            return (0, 0.0);
        }
        if temperature_c >= nodes[GRID - 1] {
            return (GRID - 2, 1.0);
        }
        let i = nodes.partition_point(|&t| t <= temperature_c) - 1;
        (i, (temperature_c - nodes[i]) / (nodes[i + 1] - nodes[i]))
    }

    /// The Everett function `E(α, β)`: hysteron mass with `β ≤ β' ≤ α' ≤ α`.
    /// Zero for `α ≤ β`; temperatures outside the plane are clamped to it.
    #[inline]
    pub fn everett(&self, alpha_c: f64, beta_c: f64) -> f64 {
        if alpha_c.partial_cmp(&beta_c) != Some(core::cmp::Ordering::Greater) {
            return 0.0;
        }
        let (i, fs) = self.locate(alpha_c);
        let (j, ft) = self.locate(beta_c);
        let e = &self.everett;
        let e00 = e[i * GRID + j];
        let e10 = e[(i + 1) * GRID + j];
        let e01 = e[i * GRID + j + 1];
        let e11 = e[(i + 1) * GRID + j + 1];
        if fs >= ft {
            e00 + (e10 - e00) * fs + (e11 - e10) * ft
        } else {
            e00 + (e11 - e01) * fs + (e01 - e00) * ft
        }
    }

    /// Phase fraction on the major heating branch, `E(T, −∞)`.
    #[inline]
    pub fn heating_fraction(&self, temperature_c: f64) -> f64 {
        clamp(self.everett(temperature_c, f64::NEG_INFINITY), 0.0, 1.0)
    }

    /// Phase fraction on the major cooling branch, `1 − E(+∞, T)`.
    #[inline]
    pub fn cooling_fraction(&self, temperature_c: f64) -> f64 {
        clamp(1.0 - self.everett(f64::INFINITY, temperature_c), 0.0, 1.0)
    }
}

/// Turns cell masses `m[i * GRID + j]` (α cell `i`, β cell `j ≤ i`) into
/// the Everett table at the nodes, in place.
fn everett_in_place(m: &mut [f64; GRID * GRID]) {
    let n = GRID;
    // Everett table in place. Row suffix sums over β: S[i][b] = Σ_{j ≥ b} m[i][j].
    for i in 0..n {
        let mut acc = 0.0;
        for b in (0..n).rev() {
            acc += m[i * n + b];
            m[i * n + b] = acc;
        }
    }
    // Prefix sums over α: P[i][b] = Σ_{i' ≤ i} S[i'][b].
    for i in 1..n {
        for b in 0..n {
            m[i * n + b] += m[(i - 1) * n + b];
        }
    }
    // E[a][b] = Σ_{i < a} S[i][b] = P[a − 1][b], E[0][b] = 0.
    m.copy_within(0..(n - 1) * n, n);
    m[..n].iter_mut().for_each(|v| *v = 0.0);
}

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

//! The Preisach plane: the grid of temperatures, the
//! hysteron density with the boundary curves as marginals (Sinkhorn) and its
//! Everett table.

use super::{GRID, PreisachParams};
use crate::error::{ParamError, finite};
use crate::math::clamp;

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

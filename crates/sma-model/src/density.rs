//! A Preisach model whose hysteron density is given on a coarse grid: the
//! general rate-independent wire, identified from data by
//! [`fit_density`](fn@crate::fit_density) instead of assumed from a parametric
//! family (tanh branches, the thermoelastic curves of Table 2).
//!
//! # The grid
//!
//! The plane `[lo_c, hi_c]²` is cut into [`DENSITY_CELLS`] × [`DENSITY_CELLS`]
//! square cells of width `w = (hi_c − lo_c) / DENSITY_CELLS`; only the cells
//! with `α ≥ β` hold hysterons, the [`DENSITY_VALUES`] = 136 cells of the
//! lower triangle, diagonal included. `cells[k]` is the hysteron mass of
//! cell `k`, α cell `i` (switching up between `lo_c + i w` and
//! `lo_c + (i + 1) w`) and β cell `j ≤ i`, at `k = i (i + 1) / 2 + j`
//! ([`DensityParams::index`]): row by row, each row from the coldest β.
//! The masses are relative: the plane normalises them to a total of 1, and
//! the strain range comes from `[preisach] strain_min`/`strain_max`. All zero
//! (the default) means the section is not used.
//!
//! # Between the cells
//!
//! The density is not a staircase of 136 constants: each cell's mass is
//! spread over a bilinear hat centred on the cell and reaching the centres of
//! its neighbours, so the density interpolates bilinearly between the cell
//! centres (and falls to zero half a cell beyond the outer ones). The hats
//! are normalised on the very grid of [`GRID`] nodes the plane is built on
//! ([`PreisachPlane::from_density`]), so each cell contributes exactly its
//! mass and the model's phase fraction is exactly linear in the masses: the
//! property the non-negative least-squares fit relies on. The hats are
//! non-negative, so non-negative masses give a non-negative density, which is
//! what makes every branch monotone.

use crate::error::{ParamError, finite};
use crate::preisach::{GRID, Preisach, PreisachParams, PreisachPlane, uniform_nodes};

/// Cells along each axis of the density grid (16: about 4 °C cells over a
/// 20–85 °C plane, finer than any measured transformation is wide).
pub const DENSITY_CELLS: usize = 16;

/// Number of cells with `α ≥ β`: the length of `[density] cells` (136).
pub const DENSITY_VALUES: usize = DENSITY_CELLS * (DENSITY_CELLS + 1) / 2;

/// Largest accepted cell mass (masses are relative; this only keeps their
/// sum finite).
pub const MAX_CELL_MASS: f64 = 1e6;

/// The `[density]` section: a hysteron density on the grid of the module
/// docs.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct DensityParams {
    /// Lowest temperature of the plane, °C.
    pub lo_c: f64,
    /// Highest temperature of the plane, °C.
    pub hi_c: f64,
    /// Hysteron mass of each cell with `α ≥ β`, row by row (see
    /// [`index`](Self::index)); all zero: not used.
    #[cfg_attr(feature = "serde", serde(with = "cells_serde"))]
    pub cells: [f64; DENSITY_VALUES],
}

impl Default for DensityParams {
    /// Not used (all masses zero), over 20–100 °C.
    fn default() -> Self {
        Self::UNSET
    }
}

impl DensityParams {
    /// The default: no density, over 20–100 °C.
    pub const UNSET: DensityParams = DensityParams {
        lo_c: 20.0,
        hi_c: 100.0,
        cells: [0.0; DENSITY_VALUES],
    };

    /// Narrowest plane accepted, °C.
    pub const MIN_SPAN_C: f64 = 2.0;

    /// Index of α cell `i`, β cell `j ≤ i` in [`cells`](Self::cells).
    pub const fn index(i: usize, j: usize) -> usize {
        i * (i + 1) / 2 + j
    }

    /// The α and β cell of index `k` (inverse of [`index`](Self::index)).
    pub fn cell(k: usize) -> (usize, usize) {
        let mut i = 0;
        while Self::index(i + 1, 0) <= k {
            i += 1;
        }
        (i, k - Self::index(i, 0))
    }

    /// Width of a cell, °C.
    pub fn cell_width_c(&self) -> f64 {
        (self.hi_c - self.lo_c) / DENSITY_CELLS as f64
    }

    /// Centre temperature of cell `i` along either axis, °C.
    pub fn centre_c(&self, i: usize) -> f64 {
        self.lo_c + (i as f64 + 0.5) * self.cell_width_c()
    }

    /// Whether the section is used (some mass is not zero).
    pub fn is_set(&self) -> bool {
        self.cells.iter().any(|&m| m != 0.0)
    }

    /// Checks the values; the error names the `density.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        finite("density.lo_c", self.lo_c)?;
        finite("density.hi_c", self.hi_c)?;
        if self.hi_c < self.lo_c + Self::MIN_SPAN_C {
            return Err(ParamError::new(
                "density.hi_c",
                self.hi_c,
                "must be at least 2 °C above density.lo_c",
            ));
        }
        for &m in &self.cells {
            if !m.is_finite() {
                return Err(ParamError::new(
                    "density.cells",
                    m,
                    "must hold finite hysteron masses",
                ));
            }
            if m < 0.0 {
                return Err(ParamError::new(
                    "density.cells",
                    m,
                    "must hold non-negative hysteron masses (a negative density breaks the monotone branches)",
                ));
            }
            if m > MAX_CELL_MASS {
                return Err(ParamError::new(
                    "density.cells",
                    m,
                    "must hold relative masses of at most 1e6",
                ));
            }
        }
        Ok(())
    }

    /// The mass of each hat on the plane's grid (what one unit of
    /// `cells[k]` adds to the plane before normalisation), by the same
    /// midpoint rule [`PreisachPlane::from_density`] applies.
    pub(crate) fn hat_masses(&self) -> [f64; DENSITY_VALUES] {
        let nodes = uniform_nodes(self.lo_c, self.hi_c);
        let mut z = [0.0; DENSITY_VALUES];
        for a in 0..GRID - 1 {
            let ta = 0.5 * (nodes[a] + nodes[a + 1]);
            for b in 0..=a {
                let tb = 0.5 * (nodes[b] + nodes[b + 1]);
                let w = if a == b { 0.5 } else { 1.0 };
                self.for_each_hat(ta, tb, |k, h| z[k] += w * h);
            }
        }
        z
    }

    /// Calls `f(k, hat_k(α, β))` for the (at most four) hats that reach
    /// `(α, β)`.
    #[inline]
    fn for_each_hat(&self, alpha_c: f64, beta_c: f64, mut f: impl FnMut(usize, f64)) {
        let w = self.cell_width_c();
        let n = DENSITY_CELLS as isize;
        let p = (alpha_c - self.lo_c) / w - 0.5;
        let q = (beta_c - self.lo_c) / w - 0.5;
        let (pi, qi) = (libm::floor(p), libm::floor(q));
        let (fp, fq) = (p - pi, q - qi);
        let (pi, qi) = (pi as isize, qi as isize);
        for (di, wi) in [(0, 1.0 - fp), (1, fp)] {
            for (dj, wj) in [(0, 1.0 - fq), (1, fq)] {
                let (i, j) = (pi + di, qi + dj);
                if i < 0 || j < 0 || i >= n || j > i {
                    continue;
                }
                let h = wi * wj;
                if h > 0.0 {
                    f(Self::index(i as usize, j as usize), h);
                }
            }
        }
    }

    /// The Preisach plane of this density (validated here): the masses
    /// spread over their hats and normalised to a total of 1. Refused if the
    /// section is not used.
    pub fn plane(&self) -> Result<PreisachPlane, ParamError> {
        self.validate()?;
        if !self.is_set() {
            return Err(ParamError::new(
                "density.cells",
                0.0,
                "are all zero: the [density] section is not used",
            ));
        }
        let z = self.hat_masses();
        let mut v = [0.0; DENSITY_VALUES];
        for k in 0..DENSITY_VALUES {
            v[k] = if z[k] > 0.0 {
                self.cells[k] / z[k]
            } else {
                0.0
            };
        }
        PreisachPlane::from_density(self.lo_c, self.hi_c, |a, b| {
            let mut d = 0.0;
            self.for_each_hat(a, b, |k, h| d += v[k] * h);
            d
        })
    }

    /// A density with all its mass in cell `k` (over this plane), for the
    /// identification's basis.
    pub fn unit(&self, k: usize) -> DensityParams {
        let mut cells = [0.0; DENSITY_VALUES];
        cells[k] = 1.0;
        DensityParams { cells, ..*self }
    }
}

impl<const CAP: usize> Preisach<CAP> {
    /// A fully martensitic wire at `temperature_c` whose hysterons follow
    /// `density` (the `[density]` section); `params` gives only the strain
    /// range (`strain_min`, `strain_max`, validated here).
    pub fn from_density(
        params: PreisachParams,
        density: &DensityParams,
        temperature_c: f64,
    ) -> Result<Self, ParamError> {
        finite("preisach.strain_min", params.strain_min)?;
        finite("preisach.strain_max", params.strain_max)?;
        if params.strain_max <= params.strain_min {
            return Err(ParamError::new(
                "preisach.strain_max",
                params.strain_max,
                "must be above preisach.strain_min",
            ));
        }
        Self::with_plane(params, density.plane()?, temperature_c)
    }
}

#[cfg(feature = "serde")]
mod cells_serde {
    //! `[f64; DENSITY_VALUES]` as a sequence of exactly that many numbers.

    use super::DENSITY_VALUES;
    use core::fmt;
    use serde::de::{self, IgnoredAny, SeqAccess, Visitor};
    use serde::ser::SerializeSeq;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(
        cells: &[f64; DENSITY_VALUES],
        serializer: S,
    ) -> Result<S::Ok, S::Error> {
        let mut seq = serializer.serialize_seq(Some(DENSITY_VALUES))?;
        for v in cells {
            seq.serialize_element(v)?;
        }
        seq.end()
    }

    struct Cells;

    impl<'de> Visitor<'de> for Cells {
        type Value = [f64; DENSITY_VALUES];

        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            write!(
                f,
                "a list of {DENSITY_VALUES} hysteron masses (density.cells: one per cell with α ≥ β of the {0}×{0} grid)",
                super::DENSITY_CELLS
            )
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
            let mut out = [0.0; DENSITY_VALUES];
            for (i, slot) in out.iter_mut().enumerate() {
                *slot = seq
                    .next_element()?
                    .ok_or_else(|| de::Error::invalid_length(i, &self))?;
            }
            let mut n = DENSITY_VALUES;
            while seq.next_element::<IgnoredAny>()?.is_some() {
                n += 1;
            }
            if n != DENSITY_VALUES {
                return Err(de::Error::invalid_length(n, &self));
            }
            Ok(out)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        deserializer: D,
    ) -> Result<[f64; DENSITY_VALUES], D::Error> {
        deserializer.deserialize_seq(Cells)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hysteresis::Hysteresis;

    fn smooth() -> DensityParams {
        let mut d = DensityParams {
            lo_c: 25.0,
            hi_c: 89.0,
            ..DensityParams::UNSET
        };
        for k in 0..DENSITY_VALUES {
            let (i, j) = DensityParams::cell(k);
            let (a, b) = (d.centre_c(i), d.centre_c(j));
            let z = (a - b - 18.0) / 6.0;
            d.cells[k] = libm::exp(-0.5 * z * z) * libm::exp(-((a - 62.0) / 10.0).powi(2));
        }
        d
    }

    #[test]
    fn the_index_runs_row_by_row() {
        assert_eq!(DENSITY_VALUES, 136);
        let mut k = 0;
        for i in 0..DENSITY_CELLS {
            for j in 0..=i {
                assert_eq!(DensityParams::index(i, j), k);
                assert_eq!(DensityParams::cell(k), (i, j));
                k += 1;
            }
        }
    }

    #[test]
    fn the_fraction_is_linear_in_the_cell_masses() {
        // What the identification assumes: the model's phase fraction along
        // any history is Σ m_k x_k / Σ m_k, x_k that of cell k alone.
        let d = smooth();
        let temps = [25.0, 90.0, 40.0, 70.0, 55.0, 62.0, 30.0, 66.0, 47.0, 90.0];
        let p = PreisachParams::TABLE_2;
        let run = |d: &DensityParams| -> [f64; 10] {
            let mut m = Preisach::<64>::from_density(p, d, temps[0]).expect("valid");
            temps.map(|t| {
                m.update(t);
                m.phase_fraction()
            })
        };
        let whole = run(&d);
        let total: f64 = d.cells.iter().sum();
        let mut sum = [0.0; 10];
        for k in 0..DENSITY_VALUES {
            let part = run(&d.unit(k));
            for (s, x) in sum.iter_mut().zip(part) {
                *s += d.cells[k] / total * x;
            }
        }
        for (a, b) in whole.iter().zip(&sum) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        // The mass of cell k switches up between its neighbours' centres
        // (to within a node of the plane's grid).
        let k = DensityParams::index(10, 4);
        let node = (d.hi_c - d.lo_c) / (crate::preisach::GRID - 1) as f64;
        let mut m = Preisach::<64>::from_density(p, &d.unit(k), 25.0).expect("valid");
        assert_eq!(m.update(d.centre_c(9) - node), 0.0);
        assert!(m.update(d.centre_c(10)) > 0.3 * p.strain_max);
        assert!((m.update(d.centre_c(11) + node) - p.strain_max).abs() < 1e-12);
    }

    #[cfg(feature = "serde")]
    #[test]
    fn the_cells_are_a_list_of_exactly_136_numbers() {
        let d = smooth();
        let text = toml::to_string(&d).expect("serializes");
        let back: DensityParams = toml::from_str(&text).expect("parses");
        assert_eq!(back, d);
        let short = "lo_c = 20.0\nhi_c = 80.0\ncells = [0.0, 1, 2.5]\n";
        let e = toml::from_str::<DensityParams>(short).expect_err("short");
        assert!(
            e.to_string().contains("invalid length 3") && e.to_string().contains("density.cells"),
            "{e}"
        );
        let long = format!("cells = [{}]\n", vec!["1"; 137].join(", "));
        let e = toml::from_str::<DensityParams>(&long).expect_err("long");
        assert!(e.to_string().contains("invalid length 137"), "{e}");
        let ok = format!("cells = [{}]\n", vec!["1"; 136].join(", "));
        let d: DensityParams = toml::from_str(&ok).expect("integers are masses too");
        assert!(d.is_set() && d.lo_c == 20.0);
    }

    #[test]
    fn bad_masses_are_refused_by_key() {
        for bad in [-1e-9, f64::NAN, f64::INFINITY, 2e6] {
            let mut d = smooth();
            d.cells[17] = bad;
            let e = d.validate().expect_err("refused");
            assert_eq!(e.key, "density.cells", "{bad}");
            assert!(d.plane().is_err());
        }
        let e = DensityParams::UNSET.plane().expect_err("unset");
        assert_eq!(e.key, "density.cells");
        let d = DensityParams {
            hi_c: 21.0,
            ..smooth()
        };
        assert_eq!(d.validate().expect_err("narrow").key, "density.hi_c");
        assert!(!DensityParams::default().is_set() && smooth().is_set());
    }
}

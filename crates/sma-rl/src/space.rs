//! Learning spaces and their discretisation.
//!
//! # The state
//!
//! A state cell is the product of three measured dimensions, each mapped to
//! its grid by 1-nearest-neighbour ([`nearest`]):
//!
//! 1. **strain**, over the plant's range (0–3.3 %) in steps of the goal
//!    tolerance, but no finer than 0.05 % nor coarser than 0.5 % (67 nodes at
//!    ±0.05 %, 8 at the thesis' ±0.5 %);
//! 2. the **second dimension**, which makes the hysteretic environment closer
//!    to Markovian (the thesis' conclusion 2): the measured temperature,
//!    20–100 °C in steps of 10 °C (temperature–strain space, Ch. VI), or the
//!    last applied voltage, on 9 nodes uniform in electrical power `V²`
//!    (voltage–strain space, Ch. VII; `V² ∝` the steady-state temperature rise,
//!    so both grids are alike);
//! 3. the **history** ([`History`](crate::lookup::History)): the direction of
//!    the last move, and whether the wire is still on a major branch (no
//!    reversal since the last saturating hold). Direction tells the two
//!    branches apart where they cross the same cell; on a major branch the
//!    response to an action depends on nothing else, so the table can be
//!    exact there.
//!
//! # Goals and actions
//!
//! Goal cells are 0.1–3.2 % in steps of 0.8 × the tolerance (0.04 %, 79
//! nodes at ±0.05 %), narrowed to what the wire reaches on both branches
//! where it reaches less ([`crate::goals`]), or exactly the goals given with
//! `--goals`. Actions are
//! voltages uniform in `V²` from 0 to the supply limit: 384 at ±0.05 %, fewer
//! in proportion for looser tolerances (at least 32). At 384, one action step
//! moves the steady-state temperature by about 0.2 °C, so on the steepest
//! part of a branch neighbouring actions land about 0.04 % strain apart,
//! inside the ±0.03 % learning window. 0 V and the supply limit are always
//! actions.
//!
//! # Rewards and tolerance
//!
//! Rewards are +1 when the strain is within the learning tolerance of a goal
//! cell, −1 outside the plant's strain range, 0 otherwise. The learning
//! tolerance is the user's tolerance less half the goal spacing, so that a
//! goal anywhere between two goal nodes is still met within the user's
//! tolerance.

use crate::lookup::nearest;

pub use sma_policy::Space;

/// The grids of a learning problem.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "std", derive(serde::Serialize, serde::Deserialize))]
pub struct Discretisation {
    /// The space.
    pub space: Space,
    /// Strain nodes, fractions.
    pub strain_nodes: Vec<f64>,
    /// Second-dimension nodes: °C (temperature–strain) or V (voltage–strain).
    pub second_nodes: Vec<f64>,
    /// Whether the history is a state dimension.
    pub directional: bool,
    /// Goal nodes, fractions.
    pub goal_nodes: Vec<f64>,
    /// Whether the goal nodes are the exact goals (`--goals`) rather than a
    /// grid over a continuous range.
    pub exact_goals: bool,
    /// Action voltages, V.
    pub action_voltages_v: Vec<f64>,
}

pub use sma_policy::GOAL_RANGE;
/// Goal spacing at the reference tolerance, fraction: 0.04 %.
pub const GOAL_STEP: f64 = 0.0004;
/// Number of actions at the reference tolerance (and at most).
pub const ACTIONS: usize = 384;
/// The tolerance the default resolution is made for: ±0.05 % strain.
pub const REFERENCE_TOLERANCE: f64 = 0.0005;

fn linspace(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
        .collect()
}

/// `n` voltages from 0 to `v_max`, uniform in `V²`.
pub fn power_grid(v_max: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| v_max * libm::sqrt(i as f64 / (n - 1) as f64))
        .collect()
}

impl Discretisation {
    /// The default grids (see the module docs) for a supply of `v_max`, a
    /// plant strain range `strain_range` and a goal `tolerance` (fractions);
    /// goals are `goals` (sorted, deduplicated) or the default range.
    pub fn new(
        space: Space,
        v_max: f64,
        strain_range: (f64, f64),
        tolerance: f64,
        goals: Option<&[f64]>,
    ) -> Self {
        Self::with_goal_range(space, v_max, strain_range, tolerance, goals, GOAL_RANGE)
    }

    /// [`new`](Self::new) with the goal grid over `goal_range` (fractions)
    /// instead of [`GOAL_RANGE`], at the same spacing (a range narrowed to
    /// what the wire reaches has fewer goal nodes; see [`crate::goals`]).
    pub fn with_goal_range(
        space: Space,
        v_max: f64,
        strain_range: (f64, f64),
        tolerance: f64,
        goals: Option<&[f64]>,
        goal_range: (f64, f64),
    ) -> Self {
        // Resolution follows the tolerance: a looser goal needs neither finer
        // strain cells nor finer actions, and coarser cells generalise from
        // fewer episodes (the thesis' 100).
        let tol = tolerance.clamp(REFERENCE_TOLERANCE, 10.0 * REFERENCE_TOLERANCE);
        let n_strain = ((strain_range.1 - strain_range.0) / tol).round() as usize + 1;
        let n_actions =
            ((ACTIONS as f64 * REFERENCE_TOLERANCE / tol).round() as usize).clamp(32, ACTIONS);
        let goal_nodes = match goals {
            Some(g) => {
                let mut g = g.to_vec();
                g.sort_by(f64::total_cmp);
                g.dedup();
                g
            }
            None => {
                let step = GOAL_STEP * tolerance.max(REFERENCE_TOLERANCE) / REFERENCE_TOLERANCE;
                let (lo, hi) = goal_range;
                let n = ((hi - lo) / step).round() as usize + 1;
                if n < 2 { vec![lo] } else { linspace(lo, hi, n) }
            }
        };
        let second_nodes = match space {
            Space::TemperatureStrain => linspace(20.0, 100.0, 9),
            Space::VoltageStrain => power_grid(v_max, 9),
        };
        Self {
            space,
            strain_nodes: linspace(strain_range.0, strain_range.1, n_strain.max(2)),
            second_nodes,
            directional: true,
            goal_nodes,
            exact_goals: goals.is_some(),
            action_voltages_v: power_grid(v_max, n_actions),
        }
    }

    /// Number of history cells.
    pub fn direction_cells(&self) -> usize {
        if self.directional {
            crate::lookup::History::CELLS
        } else {
            1
        }
    }

    /// Number of state cells.
    pub fn state_cells(&self) -> usize {
        self.strain_nodes.len() * self.second_nodes.len() * self.direction_cells()
    }

    /// The tolerance rewards use, for a user tolerance `tolerance`: the same
    /// for exact goals; less half the goal spacing for a goal grid (never
    /// below half the user's tolerance).
    pub fn learning_tolerance(&self, tolerance: f64) -> f64 {
        if self.exact_goals || self.goal_nodes.len() < 2 {
            return tolerance;
        }
        let half = self
            .goal_nodes
            .windows(2)
            .map(|w| 0.5 * (w[1] - w[0]))
            .fold(0.0, f64::max);
        (tolerance - half).max(0.5 * tolerance)
    }

    /// State cell of (strain, second, history).
    pub fn state_cell(&self, strain: f64, second: f64, history: &crate::lookup::History) -> usize {
        let s = nearest(&self.strain_nodes, strain);
        let t = nearest(&self.second_nodes, second);
        let d = if self.directional { history.cell() } else { 0 };
        (s * self.second_nodes.len() + t) * self.direction_cells() + d
    }

    /// The (strain, second, direction) indices of a state cell.
    pub fn cell_parts(&self, cell: usize) -> (usize, usize, usize) {
        let d = cell % self.direction_cells();
        let rest = cell / self.direction_cells();
        (
            rest / self.second_nodes.len(),
            rest % self.second_nodes.len(),
            d,
        )
    }

    /// A state cell from its parts.
    pub fn cell_of(&self, strain_i: usize, second_i: usize, dir_i: usize) -> usize {
        (strain_i * self.second_nodes.len() + second_i) * self.direction_cells() + dir_i
    }
}

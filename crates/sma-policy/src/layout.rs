//! The rules every policy table obeys, in whichever form it is held: a
//! JSON policy file ([`crate::policy::Policy`], with `std`) or a binary image
//! in flash ([`crate::image::Image`]). Both are checked by [`check`], so a
//! table one of them accepts the other accepts too.

use crate::lookup::{Actions, Nodes, PolicyRef};

/// Longest action period, fast-move time constant or dwell a table may
/// have, s: an hour, far beyond any wire's thermal time constant (0.91 s
/// for the thesis' wire) and the thesis' 15 s action period. A device adds
/// one period per action to its clock in µs; with this bound a fast move's
/// longest step (5 τ) is well under the 10⁶ s a `Hold` may last, 65,535
/// actions of it stay far inside a `u64` of µs, and a host simulating it
/// (`sma test`) stays within memory. A table with a longer one is refused
/// by name.
pub const MAX_PERIOD_S: f64 = 3600.0;

/// One of the four grids of a table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Grid {
    /// Strain nodes, fractions.
    Strain,
    /// Second state dimension (°C or V).
    Second,
    /// Goal nodes, fractions.
    Goal,
    /// Action voltages, V.
    Action,
}

impl Grid {
    /// All four, in their order in an image.
    pub const ALL: [Grid; 4] = [Grid::Strain, Grid::Second, Grid::Goal, Grid::Action];

    /// The grid's field name in a policy file.
    pub fn field(self) -> &'static str {
        match self {
            Grid::Strain => "strain_nodes",
            Grid::Second => "second_nodes",
            Grid::Goal => "goal_nodes",
            Grid::Action => "action_voltages_v",
        }
    }
}

/// A header value of a table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    /// The goal tolerance it was learned for.
    Tolerance,
    /// The duration of one action.
    HoldS,
    /// The supply limit.
    MaxVoltageV,
}

impl Field {
    /// The value's name in a policy file.
    pub fn name(self) -> &'static str {
        match self {
            Field::Tolerance => "metadata.tolerance_pct",
            Field::HoldS => "metadata.hold_s",
            Field::MaxVoltageV => "metadata.model.supply.max_voltage_v",
        }
    }
}

/// The values of a table beside its grids.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Header {
    /// Goal tolerance it was learned for, fraction.
    pub tolerance: f64,
    /// Duration of one action, s.
    pub hold_s: f64,
    /// Supply limit, V: no action voltage may exceed it.
    pub max_voltage_v: f64,
}

/// Why a table breaks the rules.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Invalid {
    /// A header value is not finite and positive.
    Header {
        /// Which.
        field: Field,
        /// Its value.
        value: f64,
    },
    /// The action period is longer than [`MAX_PERIOD_S`].
    Period {
        /// Its value, s.
        value: f64,
    },
    /// A grid is empty, has a value that is not finite, or is not strictly
    /// ascending.
    Grid {
        /// Which grid.
        grid: Grid,
        /// The first node at fault (0 for an empty grid).
        index: usize,
    },
    /// An action voltage outside `0 … max_voltage_v`.
    ActionVoltage {
        /// Its index.
        index: usize,
        /// Its value, V.
        value: f64,
        /// The supply limit, V.
        max_voltage_v: f64,
    },
    /// The table does not have one entry per (state cell, goal cell).
    Entries {
        /// Entries there are.
        found: usize,
        /// Entries the grids call for.
        need: usize,
    },
    /// A state cell of a compact table names a row that does not exist.
    Row {
        /// State cell.
        cell: usize,
        /// The row it names.
        row: usize,
        /// Rows there are.
        rows: usize,
    },
    /// A table entry names an action that does not exist.
    Action {
        /// Entry index.
        index: usize,
        /// Its value.
        value: u16,
        /// Actions there are.
        actions: usize,
    },
}

impl core::fmt::Display for Invalid {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Invalid::Header { field, value } => {
                write!(
                    f,
                    "{} is {value}; it must be finite and positive",
                    field.name()
                )
            }
            Invalid::Period { value } => write!(
                f,
                "{} is {value:?} s; an action period may be at most {MAX_PERIOD_S} s",
                Field::HoldS.name()
            ),
            Invalid::Grid { grid, index } => write!(
                f,
                "{} must be finite, strictly ascending and not empty (at node {index})",
                grid.field()
            ),
            Invalid::ActionVoltage {
                index,
                value,
                max_voltage_v,
            } => write!(
                f,
                "action voltage {index} is {value} V, outside 0–{max_voltage_v} V"
            ),
            Invalid::Entries { found, need } => {
                write!(f, "table has {found} entries, the grids call for {need}")
            }
            Invalid::Row { cell, row, rows } => {
                write!(f, "state cell {cell} names row {row}; there are {rows}")
            }
            Invalid::Action {
                index,
                value,
                actions,
            } => write!(
                f,
                "table entry {index} names action {value}; there are {actions}"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for Invalid {}

/// Checks a table against the rules: header values finite and positive,
/// the action period at most [`MAX_PERIOD_S`]; every grid non-empty, finite and strictly ascending; action voltages
/// within the supply; one entry per (state cell, goal cell), each naming
/// an action that exists.
pub fn check<G: Nodes, T: Actions>(
    policy: &PolicyRef<'_, G, T>,
    header: &Header,
) -> Result<(), Invalid> {
    for (field, value) in [
        (Field::Tolerance, header.tolerance),
        (Field::HoldS, header.hold_s),
        (Field::MaxVoltageV, header.max_voltage_v),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(Invalid::Header { field, value });
        }
    }
    if header.hold_s > MAX_PERIOD_S {
        return Err(Invalid::Period {
            value: header.hold_s,
        });
    }
    let grids = [
        &policy.strain_nodes,
        &policy.second_nodes,
        &policy.goal_nodes,
        &policy.action_voltages_v,
    ];
    for (grid, nodes) in Grid::ALL.into_iter().zip(grids) {
        let n = nodes.count();
        if n == 0 {
            return Err(Invalid::Grid { grid, index: 0 });
        }
        let mut previous = f64::NEG_INFINITY;
        for index in 0..n {
            let x = nodes.node(index);
            if !(x.is_finite() && x > previous) {
                return Err(Invalid::Grid { grid, index });
            }
            previous = x;
        }
    }
    let actions = policy.action_voltages_v.count();
    for index in 0..actions {
        let value = policy.action_voltages_v.node(index);
        if !(0.0..=header.max_voltage_v).contains(&value) {
            return Err(Invalid::ActionVoltage {
                index,
                value,
                max_voltage_v: header.max_voltage_v,
            });
        }
    }
    let need = policy.state_cells() * policy.goal_nodes.count();
    if policy.table.count() != need {
        return Err(Invalid::Entries {
            found: policy.table.count(),
            need,
        });
    }
    policy.table.check(actions)
}

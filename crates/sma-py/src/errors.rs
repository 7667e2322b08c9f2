//! Errors of the model and the learner as Python exceptions.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pub(crate) fn value_error(e: sma_model::ParamError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A refused goal range or list, naming the argument (`goals_pct`,
/// `initial_pct`).
pub(crate) fn goal_error(e: sma_rl::goals::GoalError) -> PyErr {
    match &e {
        sma_rl::goals::GoalError::Unreachable { list, .. } => {
            PyValueError::new_err(format!("{list}_pct: {e}"))
        }
        _ => PyValueError::new_err(e.to_string()),
    }
}

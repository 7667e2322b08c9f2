//! `sma._sma.PairPlant`: the antagonistic pair behind the learner's plant
//! seam (`sma_rl::pair::PairPlant`, the plant of `sma learn --assembly
//! pair`), under the Gymnasium environment `sma/Pair-v0`. One signed
//! voltage: `u ≥ 0` heats wire A (0), `u < 0` wire B (1), the other off.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use sma_model::assembly::Faults;
use sma_model::{TANH_MEMORY, TanhHysteresis};
use sma_rl::pair::{PairPlant, fast_for};
use sma_rl::plant::{Observation, Plant, SimError};

use crate::errors::config_error;

type Pair = PairPlant<TanhHysteresis<TANH_MEMORY>>;

fn sim_error(e: SimError) -> PyErr {
    config_error(e.to_string())
}

/// The `pair` preset behind the learner's plant seam (see the module docs).
/// Made by `sma.env.PairEnv`; not part of the public API.
#[pyclass(name = "PairPlant", module = "sma._sma")]
pub struct PyPairPlant {
    inner: Pair,
}

impl PyPairPlant {
    fn dict<'py>(&self, py: Python<'py>, o: &Observation) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.state();
        let d = PyDict::new(py);
        d.set_item("time_s", o.time_s)?;
        d.set_item("voltage_v", o.voltage_v)?;
        d.set_item("position", o.strain)?;
        d.set_item("position_m", s.pose.position_m)?;
        let per = |f: &dyn Fn(usize) -> f64| [f(0), f(1)];
        d.set_item(
            "temperature_c",
            per(&|i| s.members[i].wire.temperature_c).to_vec(),
        )?;
        d.set_item("stress_mpa", per(&|i| s.members[i].stress_mpa).to_vec())?;
        d.set_item(
            "slack",
            [0, 1].map(|i| s.faults.contains(Faults::slack(i))).to_vec(),
        )?;
        d.set_item(
            "overload",
            [0, 1]
                .map(|i| s.faults.contains(Faults::overload(i)))
                .to_vec(),
        )?;
        d.set_item("energy_j", self.inner.energy_j())?;
        Ok(d)
    }
}

#[pymethods]
impl PyPairPlant {
    /// The `pair` preset with a supply of `max_voltage_v` and actions of
    /// `hold_s`; both wires saturated once each way to find the range.
    #[new]
    #[pyo3(signature = (max_voltage_v = sma_session::assembly::MAX_VOLTAGE_V, hold_s = 3.0))]
    fn new(max_voltage_v: f64, hold_s: f64) -> PyResult<Self> {
        Ok(Self {
            inner: PairPlant::preset(max_voltage_v, hold_s).map_err(sim_error)?,
        })
    }

    /// The supply limit, V: `|u|` at most this.
    #[getter]
    fn max_voltage_v(&self) -> f64 {
        self.inner.max_voltage_v()
    }

    /// The wire length positions are fractions of, m.
    #[getter]
    fn length_m(&self) -> f64 {
        self.inner.length_m()
    }

    /// What the supply reaches, `(low, high)`, fractions of the wire length.
    #[getter]
    fn reachable_range(&self) -> (f64, f64) {
        self.inner.reachable_range().unwrap_or((0.0, 0.0))
    }

    /// Where goals are drawn, as `sma learn --assembly pair` draws them.
    #[getter]
    fn goal_range(&self) -> (f64, f64) {
        sma_session::assembly::goal_range(&self.inner)
    }

    /// The bounds a position is observed in (the reachable range and a
    /// quarter of the stroke beyond each end), fractions.
    #[getter]
    fn position_bounds(&self) -> (f64, f64) {
        self.inner.strain_range()
    }

    /// Holds signed `u` (V) for `hold_s`, or with `dwell_s` makes the fast
    /// move of `sma learn --assembly pair` (the heated wire forced with the
    /// supply or 0 V to `|u|`'s steady state, then held `dwell_s`).
    #[pyo3(signature = (u, dwell_s = None))]
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        u: f64,
        dwell_s: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let o = match dwell_s {
            None => self.inner.apply(u).map_err(sim_error)?,
            Some(d) => {
                if !(d.is_finite() && d >= 0.0) {
                    return Err(config_error(format!(
                        "dwell_s {d}: must be a finite number of seconds, at least 0"
                    )));
                }
                if !(u.is_finite() && u.abs() <= self.inner.max_voltage_v()) {
                    return Err(sim_error(SimError::Voltage(u)));
                }
                let mv = self.inner.fast_move(u, &fast_for(&self.inner, d));
                self.inner.apply_move(&mv, None).map_err(sim_error)?
            }
        };
        self.dict(py, &o)
    }

    /// Brings the joint to `position` (fraction) on `branch`: `"heating"`
    /// (from B saturated, moving up) or `"cooling"` (from A saturated).
    fn reach<'py>(
        &mut self,
        py: Python<'py>,
        position: f64,
        branch: &str,
    ) -> PyResult<Bound<'py, PyDict>> {
        let branch = crate::errors::branch(branch)?;
        let o = self.inner.reach(branch, position).map_err(sim_error)?;
        self.dict(py, &o)
    }

    /// The pair now.
    fn observe<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let o = self.inner.observe().map_err(sim_error)?;
        self.dict(py, &o)
    }

    /// Counts since made: holds that overloaded a wire or ended with one
    /// slack, and the peak stress, MPa.
    fn fault_counts(&self) -> (u64, u64, f64) {
        let f = self.inner.faults();
        (f.overload_holds, f.slack_holds, f.peak_stress_mpa)
    }
}

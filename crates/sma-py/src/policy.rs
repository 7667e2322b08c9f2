//! `sma.Policy`.

use pyo3::prelude::*;

use crate::errors::{config_error, policy_error, policy_file_error};

/// A learned policy table.
///
/// `Policy.load(path)` reads a `policy.json` (from `sma learn` or
/// `sma.learn`); `lookup` gives the voltage for a state and goal;
/// `table()` gives the whole table as a numpy array of voltages.
#[pyclass(name = "Policy", module = "sma", frozen)]
pub struct PyPolicy {
    pub(crate) inner: sma_rl::policy::Policy,
    /// `sma.learn(live=…)`: the live server's one-line report at the end
    /// (clients, messages sent, dropped and thinned); `None` otherwise.
    #[pyo3(get)]
    pub(crate) live_report: Option<String>,
}

#[pymethods]
impl PyPolicy {
    /// Reads a policy file: `FileNotFoundError` (or another `OSError`) if
    /// it cannot be read, `sma.PolicyError` if it is not a usable policy.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        sma_rl::policy::Policy::load(&path)
            .map(|inner| Self {
                inner,
                live_report: None,
            })
            .map_err(policy_file_error)
    }

    /// Writes the policy file (atomically: a temporary file renamed over
    /// `path`); an `OSError` if it cannot be written.
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        self.inner.save(&path).map_err(policy_file_error)
    }

    /// The binary policy table (`docs/policy-format.md`): the bytes
    /// `sma export --format bin` writes and `sma flash` sends, for a
    /// microcontroller's flash.
    fn to_table_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyBytes>> {
        let bytes = sma_rl::image::encode(&self.inner)
            .map_err(|e| crate::errors::policy_error(format!("no binary table: {e}")))?;
        Ok(pyo3::types::PyBytes::new(py, &bytes))
    }

    /// The voltage to hold for a wire at `strain` (fraction) with `second`
    /// (the last voltage, V, in voltage–strain space; the temperature, °C,
    /// in temperature–strain space), going for `goal` (fraction).
    #[pyo3(signature = (strain, goal, second, heating = true, major = true))]
    fn lookup(
        &self,
        strain: f64,
        goal: f64,
        second: f64,
        heating: bool,
        major: bool,
    ) -> PyResult<f64> {
        for (name, v) in [("strain", strain), ("goal", goal), ("second", second)] {
            if !v.is_finite() {
                return Err(config_error(format!("{name} must be finite, not {v}")));
            }
        }
        Ok(self.inner.as_ref().lookup(&sma_rl::lookup::PolicyInput {
            strain,
            second,
            heating,
            major,
            goal,
        }))
    }

    /// The table as voltages, shape (strain nodes, second nodes, history
    /// cells, goal nodes); history cells are heating + 2 × major.
    fn table<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray4<f64>>> {
        let p = &self.inner;
        let d = if p.directional { 4 } else { 1 };
        let shape = [
            p.strain_nodes.len(),
            p.second_nodes.len(),
            d,
            p.goal_nodes.len(),
        ];
        let volts: Vec<f64> = p
            .table
            .iter()
            .map(|&a| p.action_voltages_v[usize::from(a)])
            .collect();
        let arr = numpy::ndarray::Array4::from_shape_vec(shape, volts)
            .map_err(|e| policy_error(format!("the policy table does not fit its nodes: {e}")))?;
        Ok(numpy::PyArray4::from_owned_array(py, arr))
    }

    /// Strain nodes (fractions).
    #[getter]
    fn strain_nodes<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        numpy::PyArray1::from_slice(py, &self.inner.strain_nodes)
    }

    /// Goal nodes (fractions).
    #[getter]
    fn goal_nodes<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        numpy::PyArray1::from_slice(py, &self.inner.goal_nodes)
    }

    /// Second-dimension nodes (V or °C).
    #[getter]
    fn second_nodes<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        numpy::PyArray1::from_slice(py, &self.inner.second_nodes)
    }

    /// The learning space, `"voltage-strain"` or `"temperature-strain"`.
    #[getter]
    fn space(&self) -> &'static str {
        self.inner.space.name()
    }

    /// Tolerance it was learned for, % strain.
    #[getter]
    fn tolerance_pct(&self) -> f64 {
        self.inner.metadata.tolerance_pct
    }

    /// The goal range it was learned for, `(low, high)`, % strain: 0.1–3.2 %
    /// narrowed to what the wire reaches on both branches (0.1–3.2 % for a
    /// file of an older `sma`). `evaluate` draws its random cases in it.
    #[getter]
    fn goal_range_pct(&self) -> (f64, f64) {
        let (lo, hi) = self.inner.metadata.learned_goal_range();
        (lo * 100.0, hi * 100.0)
    }

    /// The sensor it was learned on: `"position"`, or the resistive sensor
    /// of the map it carries (`sma.learn(sensor=…)`, `sma learn --sensor`).
    #[getter]
    fn sensor(&self) -> &'static str {
        self.inner
            .metadata
            .sensing
            .as_ref()
            .map_or("position", |m| m.sensor.name())
    }

    /// The resistance-to-strain map it carries, as a dict (what
    /// `sensing=` takes), or `None`.
    #[getter]
    fn sensing<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Some(map) = &self.inner.metadata.sensing else {
            return Ok(None);
        };
        let text =
            serde_json::to_string(map).map_err(|e| crate::errors::internal_error(e.to_string()))?;
        Ok(Some(py.import("json")?.call_method1("loads", (text,))?))
    }

    fn __repr__(&self) -> String {
        let p = &self.inner;
        format!(
            "Policy(space='{}', strain_nodes={}, goal_nodes={}, actions={}, tolerance_pct={}, episodes={})",
            p.space.name(),
            p.strain_nodes.len(),
            p.goal_nodes.len(),
            p.action_voltages_v.len(),
            p.metadata.tolerance_pct,
            p.metadata.episodes
        )
    }
}

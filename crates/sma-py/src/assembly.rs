//! `sma.Assembly`: wires sharing a load (`sma_model::assembly`, presets
//! `weight`, `spring`, `pair`, `platform`; docs/assemblies.md), stepped
//! one hold at a time or over a whole array of voltages, with numpy
//! trajectories out. Slack and overload are fields of each state, never
//! exceptions.

use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sma_model::assembly::{Assembly, AssemblyConfig, AssemblyPreset, AssemblyState, Faults};
use sma_model::{ParamError, TANH_MEMORY, TanhHysteresis};

use crate::errors::{config_error, param_error};

type Tanh = TanhHysteresis<TANH_MEMORY>;

/// The model's assembly, by its number of wires (one per Python object:
/// the variants' sizes do not matter).
#[derive(Clone)]
#[allow(clippy::large_enum_variant)]
enum Inner {
    One(Assembly<Tanh, 1>),
    Two(Assembly<Tanh, 2>),
    Three(Assembly<Tanh, 3>),
}

/// Runs `$body` with `$a` bound to the assembly, whatever its `N`.
macro_rules! with {
    ($inner:expr, $a:ident => $body:expr) => {
        match $inner {
            Inner::One($a) => $body,
            Inner::Two($a) => $body,
            Inner::Three($a) => $body,
        }
    };
}

/// One state, owned, per wire in `Vec`s.
#[derive(Default)]
struct Row {
    time_s: f64,
    strain: Vec<f64>,
    temperature_c: Vec<f64>,
    stress_mpa: Vec<f64>,
    force_n: Vec<f64>,
    martensite_fraction: Vec<f64>,
    length_m: Vec<f64>,
    energy_j: Vec<f64>,
    slack: Vec<bool>,
    overload: Vec<bool>,
    load_force_n: f64,
    position_m: f64,
    tilt_x_rad: f64,
    tilt_y_rad: f64,
    unsolved: bool,
}

fn row<const N: usize>(s: &AssemblyState<N>) -> Row {
    let m = &s.members;
    Row {
        time_s: s.time_s,
        strain: m.iter().map(|m| m.strain.total).collect(),
        temperature_c: m.iter().map(|m| m.wire.temperature_c).collect(),
        stress_mpa: m.iter().map(|m| m.stress_mpa).collect(),
        force_n: m.iter().map(|m| m.force_n).collect(),
        martensite_fraction: m.iter().map(|m| 1.0 - m.wire.phase_fraction).collect(),
        length_m: m.iter().map(|m| m.length_m).collect(),
        energy_j: m.iter().map(|m| m.energy_j).collect(),
        slack: (0..N)
            .map(|i| s.faults.contains(Faults::slack(i)))
            .collect(),
        overload: (0..N)
            .map(|i| s.faults.contains(Faults::overload(i)))
            .collect(),
        load_force_n: s.force_n,
        position_m: s.pose.position_m,
        tilt_x_rad: s.pose.tilt_x_rad,
        tilt_y_rad: s.pose.tilt_y_rad,
        unsolved: s.faults.contains(Faults::UNSOLVED),
    }
}

fn hold<const N: usize>(
    a: &mut Assembly<Tanh, N>,
    voltages_v: &[f64],
    dt_s: f64,
) -> Result<Row, ParamError> {
    let v: [f64; N] = core::array::from_fn(|i| voltages_v[i]);
    a.hold(v, dt_s).map(|s| row(&s))
}

/// The faults of `f` on `n` wires, as a dict.
fn faults_dict<'py>(py: Python<'py>, f: Faults, n: usize) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let slack: Vec<bool> = (0..n).map(|i| f.contains(Faults::slack(i))).collect();
    let over: Vec<bool> = (0..n).map(|i| f.contains(Faults::overload(i))).collect();
    d.set_item("slack", slack)?;
    d.set_item("overload", over)?;
    d.set_item("unsolved", f.contains(Faults::UNSOLVED))?;
    d.set_item("text", f.to_string())?;
    Ok(d)
}

/// Wires sharing a load: `weight` (one wire under the thesis rig's dead
/// weight, today's `sma.Wire`), `spring` (one wire against a bias spring),
/// `pair` (two wires against each other across a fixed span) or
/// `platform` (three wires at 120° holding a platform); docs/assemblies.md.
/// Every wire starts fully martensitic at the coolant temperature, in
/// equilibrium with the load.
///
/// ``Assembly("pair", config=None, **overrides)``: ``config`` a dict of the
/// assembly's keys (``"mechanics.max_stress_mpa"``, ``"pair.span_m"``, …:
/// `Assembly.KEYS`), keywords the same keys by bare name in the preset's
/// own section (``span_m=0.27``, ``max_stress_mpa=200``). A value outside
/// its range is a ``sma.ConfigError`` naming the key; an unknown key a
/// ``TypeError``.
///
/// Each state is a dict: ``time_s``; per wire (numpy arrays of length
/// ``wires``) ``strain`` (net contraction, fraction), ``temperature_c``,
/// ``stress_mpa``, ``force_n``, ``martensite_fraction``, ``length_m``,
/// ``energy_j``, ``slack`` and ``overload`` (bools: stress above
/// ``mechanics.max_stress_mpa``); ``load_force_n``; the output
/// ``position_m`` (a hanging wire's rise, the pair's displacement toward
/// wire 0, the platform's height), ``tilt_x_rad`` and ``tilt_y_rad`` (the
/// platform's); ``unsolved`` (the equilibrium needed more than twenty times
/// the stress limit). Faults are fields, never exceptions.
///
/// >>> pair = sma.Assembly("pair")
/// >>> s = pair.step([2.8, 0.0], 5.0)
/// >>> s["position_m"] > 2e-3 and not s["slack"].any()
/// True
#[pyclass(name = "Assembly", module = "sma")]
#[derive(Clone)]
pub struct PyAssembly {
    inner: Inner,
    preset: AssemblyPreset,
    config: AssemblyConfig,
}

impl PyAssembly {
    fn wires(&self) -> usize {
        self.preset.wires()
    }

    fn step_row(&mut self, voltages_v: &[f64], dt_s: f64) -> Result<Row, ParamError> {
        with!(&mut self.inner, a => hold(a, voltages_v, dt_s))
    }
}

/// The preset's section of `config`, for bare keyword names.
fn section(preset: AssemblyPreset) -> &'static str {
    match preset {
        AssemblyPreset::Weight | AssemblyPreset::Spring => "spring",
        AssemblyPreset::Pair => "pair",
        AssemblyPreset::Platform => "platform",
    }
}

fn set_key(config: &mut AssemblyConfig, key: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
    let v: f64 = value
        .extract()
        .map_err(|_| PyTypeError::new_err(format!("Assembly: '{key}' must be a number")))?;
    let slot = config.field_mut(key).ok_or_else(|| {
        PyTypeError::new_err(format!(
            "Assembly() got an unknown key '{key}'; the keys are {}",
            AssemblyConfig::KEYS.join(", ")
        ))
    })?;
    *slot = v;
    Ok(())
}

/// A per-wire voltage checked: finite and not negative.
fn check_voltage(where_: &str, v: f64) -> PyResult<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(config_error(format!(
            "{where_} is {v}: a wire's voltage is a finite number of volts, at least 0"
        )))
    }
}

fn check_dt(dt_s: f64) -> PyResult<()> {
    if dt_s.is_finite() && dt_s > 0.0 {
        Ok(())
    } else {
        Err(config_error(format!(
            "dt_s {dt_s}: must be a positive number of seconds"
        )))
    }
}

/// A float64 C-contiguous copy of `obj` (any array-like).
fn as_f64_array<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<Bound<'py, numpy::PyArrayDyn<f64>>> {
    let np = obj.py().import("numpy")?;
    let a = np
        .call_method1("ascontiguousarray", (obj, "float64"))
        .map_err(|e| config_error(format!("{name}: not an array of numbers ({e})")))?;
    Ok(a.cast_into::<numpy::PyArrayDyn<f64>>()?)
}

#[pymethods]
impl PyAssembly {
    #[new]
    #[pyo3(signature = (preset = "pair", config = None, **overrides))]
    fn new(
        preset: &str,
        config: Option<&Bound<'_, PyDict>>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let p = AssemblyPreset::from_name(preset).ok_or_else(|| {
            let names: Vec<_> = AssemblyPreset::ALL.iter().map(|p| p.name()).collect();
            config_error(format!(
                "preset must be one of {}, not '{preset}'",
                names.join(", ")
            ))
        })?;
        let mut cfg = p.config();
        for (k, v) in config.into_iter().flat_map(|d| d.iter()) {
            set_key(&mut cfg, &k.extract::<String>()?, &v)?;
        }
        for (k, v) in overrides.into_iter().flat_map(|d| d.iter()) {
            let bare: String = k.extract()?;
            let key = [
                format!("mechanics.{bare}"),
                format!("{}.{bare}", section(p)),
            ]
            .into_iter()
            .find(|key| cfg.get(key).is_some())
            .unwrap_or(bare);
            set_key(&mut cfg, &key, &v)?;
        }
        let inner = match p.wires() {
            1 => Inner::One(p.build_with::<1>(&cfg).map_err(param_error)?),
            2 => Inner::Two(p.build_with::<2>(&cfg).map_err(param_error)?),
            _ => Inner::Three(p.build_with::<3>(&cfg).map_err(param_error)?),
        };
        Ok(Self {
            inner,
            preset: p,
            config: cfg,
        })
    }

    /// Every key of an assembly's configuration, as `section.name`.
    #[classattr]
    #[allow(non_snake_case)]
    fn KEYS() -> Vec<&'static str> {
        AssemblyConfig::KEYS.to_vec()
    }

    /// The preset's name.
    #[getter]
    fn preset(&self) -> &'static str {
        self.preset.name()
    }

    /// The number of wires (1, 2 or 3).
    #[getter(wires)]
    fn wires_py(&self) -> usize {
        self.wires()
    }

    /// The configuration in force, `{"section.name": value}`.
    fn config(&self) -> Vec<(&'static str, f64)> {
        AssemblyConfig::KEYS
            .iter()
            .map(|&k| (k, self.config.get(k).expect("every listed key exists")))
            .collect()
    }

    /// The present state (see the class docs).
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = with!(&self.inner, a => row(&a.state()));
        row_dict(py, &r)
    }

    /// Holds `voltages_v` (one per wire, V; a number for one wire) for
    /// `dt_s` seconds and returns the state at its end; its `slack` and
    /// `overload` are those of any sub-step of the hold.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        voltages_v: &Bound<'py, PyAny>,
        dt_s: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let a = as_f64_array(voltages_v, "voltages_v")?;
        let v = a.readonly().as_slice()?.to_vec();
        let n = self.wires();
        if v.len() != n || a.ndim() > 1 {
            return Err(config_error(format!(
                "voltages_v has shape {:?}: the {} assembly takes {n} voltage(s), one per wire",
                a.shape(),
                self.preset.name()
            )));
        }
        for (i, &x) in v.iter().enumerate() {
            check_voltage(&format!("voltages_v[{i}]"), x)?;
        }
        check_dt(dt_s)?;
        let r = self.step_row(&v, dt_s).map_err(param_error)?;
        row_dict(py, &r)
    }

    /// Holds each row of `voltages_v` (shape `(steps, wires)`, or
    /// `(steps,)` for one wire) for `dt_s` in turn and returns the
    /// trajectory: the state's keys, each a numpy array with one row per
    /// step (`(steps,)` or `(steps, wires)`), the state at each step's end.
    /// Checked whole before the first step: nothing moves on bad input.
    fn simulate<'py>(
        &mut self,
        py: Python<'py>,
        voltages_v: &Bound<'py, PyAny>,
        dt_s: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let a = as_f64_array(voltages_v, "voltages_v")?;
        let n = self.wires();
        let shape = a.shape().to_vec();
        let ok = match shape.as_slice() {
            [_, w] => *w == n,
            [_] => n == 1,
            _ => false,
        };
        if !ok {
            return Err(config_error(format!(
                "voltages_v has shape {shape:?}: the {} assembly takes (steps, {n}){}",
                self.preset.name(),
                if n == 1 { " or (steps,)" } else { "" }
            )));
        }
        let flat = a.readonly().as_slice()?.to_vec();
        for (k, &x) in flat.iter().enumerate() {
            let at = if shape.len() == 2 {
                format!("voltages_v[{}, {}]", k / n, k % n)
            } else {
                format!("voltages_v[{k}]")
            };
            check_voltage(&at, x)?;
        }
        check_dt(dt_s)?;
        let mut rows = Vec::with_capacity(shape[0]);
        let mut next = self.clone();
        let computed = py.detach(|| -> Result<(), ParamError> {
            for v in flat.chunks(n) {
                rows.push(next.step_row(v, dt_s)?);
            }
            Ok(())
        });
        computed.map_err(param_error)?;
        *self = next;
        trajectory(py, &rows, n)
    }

    /// Every flag raised since the assembly was made or `clear_faults()`:
    /// `{"slack": [...], "overload": [...], "unsolved": bool, "text": str}`.
    #[getter]
    fn faults<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let f = with!(&self.inner, a => a.faults());
        faults_dict(py, f, self.wires())
    }

    /// Forgets the latched flags (those of the present state stay).
    fn clear_faults(&mut self) {
        with!(&mut self.inner, a => a.clear_faults());
    }

    /// Every wire fully martensitic at `temperature_c` (default: the
    /// coolant's), history forgotten, in equilibrium there.
    #[pyo3(signature = (temperature_c = None))]
    fn reset_martensite<'py>(
        &mut self,
        py: Python<'py>,
        temperature_c: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let t = temperature_c.unwrap_or(self.preset.model().wire.ambient_c);
        if !t.is_finite() {
            return Err(config_error(format!(
                "temperature_c {t}: not a finite temperature"
            )));
        }
        let r = with!(&mut self.inner, a => row(&a.reset_martensite(t)));
        row_dict(py, &r)
    }

    fn __repr__(&self) -> String {
        let r = with!(&self.inner, a => row(&a.state()));
        format!(
            "Assembly('{}', wires={}, time_s={}, position_m={:.6}, stress_mpa={:?})",
            self.preset.name(),
            self.wires(),
            r.time_s,
            r.position_m,
            r.stress_mpa
        )
    }
}

fn row_dict<'py>(py: Python<'py>, r: &Row) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("time_s", r.time_s)?;
    for (k, v) in per_wire(r) {
        d.set_item(k, PyArray1::from_slice(py, v))?;
    }
    d.set_item("slack", PyArray1::from_slice(py, &r.slack))?;
    d.set_item("overload", PyArray1::from_slice(py, &r.overload))?;
    for (k, v) in scalars(r) {
        d.set_item(k, v)?;
    }
    d.set_item("unsolved", r.unsolved)?;
    Ok(d)
}

fn per_wire(r: &Row) -> [(&'static str, &Vec<f64>); 7] {
    [
        ("strain", &r.strain),
        ("temperature_c", &r.temperature_c),
        ("stress_mpa", &r.stress_mpa),
        ("force_n", &r.force_n),
        ("martensite_fraction", &r.martensite_fraction),
        ("length_m", &r.length_m),
        ("energy_j", &r.energy_j),
    ]
}

fn scalars(r: &Row) -> [(&'static str, f64); 4] {
    [
        ("load_force_n", r.load_force_n),
        ("position_m", r.position_m),
        ("tilt_x_rad", r.tilt_x_rad),
        ("tilt_y_rad", r.tilt_y_rad),
    ]
}

/// The rows as columns: `(steps,)` for the assembly's values, `(steps, n)`
/// for the wires'.
fn trajectory<'py>(py: Python<'py>, rows: &[Row], n: usize) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let t = rows.len();
    let times: Vec<f64> = rows.iter().map(|r| r.time_s).collect();
    d.set_item("time_s", PyArray1::from_vec(py, times))?;
    let first = Row::default();
    for (i, (k, _)) in per_wire(rows.first().unwrap_or(&first))
        .into_iter()
        .enumerate()
    {
        let flat: Vec<f64> = rows.iter().flat_map(|r| per_wire(r)[i].1.clone()).collect();
        d.set_item(k, PyArray1::from_vec(py, flat).reshape([t, n])?)?;
    }
    let slack: Vec<bool> = rows.iter().flat_map(|r| r.slack.clone()).collect();
    d.set_item("slack", PyArray1::from_vec(py, slack).reshape([t, n])?)?;
    let over: Vec<bool> = rows.iter().flat_map(|r| r.overload.clone()).collect();
    d.set_item("overload", PyArray1::from_vec(py, over).reshape([t, n])?)?;
    for (i, (k, _)) in scalars(rows.first().unwrap_or(&first))
        .into_iter()
        .enumerate()
    {
        let col: Vec<f64> = rows.iter().map(|r| scalars(r)[i].1).collect();
        d.set_item(k, PyArray1::from_vec(py, col))?;
    }
    let unsolved: Vec<bool> = rows.iter().map(|r| r.unsolved).collect();
    d.set_item("unsolved", PyArray1::from_vec(py, unsolved))?;
    Ok(d)
}

//! `dsmpc._dsmpc`: the compiled part of the Python package `dsmpc` (PyO3).
//!
//! It composes the library's entry points as the command line does (`src/cli/run.rs`,
//! `src/cli/design.rs`), so that the Python results equal the CLI's files: the design is
//! handed over as the text of `dsmpc design --json`, the summary as the text of
//! `summary.json`, and the kept realizations as numpy arrays. The pure-Python package
//! (`python/dsmpc/`) parses the JSON, wraps the arrays and defines the exception classes,
//! which this module raises with the library's `key: reason` messages.
//!
//! Every argument that comes from Python is checked here (lengths, finiteness, names) before
//! it reaches the library, so that bad input is a Python exception and never a panic.

use std::sync::Arc;
use std::time::Duration;

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayLike1};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use dsmpc::controller::{Controller as _, ControllerKind, StepStatus, TrackingDesign, TrackingMpc};
use dsmpc::qp::{QpBackend, QpStatus};
use dsmpc::report::{design_json, part_summary, study_part};
use dsmpc::scenario::{Scenario, ScenarioError, StudyField, StudyOverrides};
use dsmpc::sim::{CancelFlag, MonteCarloOptions, Realization};
use dsmpc::study::{persistent_switch_step, Study};

/// The Python module `dsmpc.errors`, where the exception classes live (imported once, when
/// the first error is raised).
static ERRORS: PyOnceLock<Py<PyModule>> = PyOnceLock::new();

/// An exception of class `class` (`ScenarioError`, `DesignError`, `ControllerError`) of
/// `dsmpc.errors` with the message `message` and the attribute `key` (the scenario key the
/// message is about, when known).
fn dsmpc_error(py: Python<'_>, class: &str, message: String, key: Option<String>) -> PyErr {
    let made = ERRORS
        .get_or_try_init(py, || py.import("dsmpc.errors").map(|m| m.unbind()))
        .and_then(|m| m.bind(py).getattr(class))
        .and_then(|c| c.call1((message.clone(),)));
    match made {
        Ok(v) => {
            if let Some(k) = key {
                if let Err(e) = v.setattr("key", k) {
                    return e;
                }
            }
            PyErr::from_value(v)
        }
        // dsmpc.errors missing (the extension imported on its own): still the message.
        Err(_) => PyValueError::new_err(message),
    }
}

/// The thread pool of this process: the library's parallel loops (designs' sample batches,
/// Monte Carlo realizations) run in it. Not rayon's global pool: a worker process forked from
/// one that had used it (`multiprocessing` starts workers with fork on Linux) inherits a pool
/// whose threads do not exist in the child, and the first parallel loop there waits forever.
/// The pool is made per process id, so a forked child makes its own; the threads follow
/// `RAYON_NUM_THREADS` as rayon's would.
fn pool() -> Option<std::sync::Arc<rayon::ThreadPool>> {
    use std::sync::{Arc, Mutex};
    static POOL: Mutex<Option<(u32, Arc<rayon::ThreadPool>)>> = Mutex::new(None);
    let pid = std::process::id();
    // A lock poisoned by a panic elsewhere still holds a usable pool (or none).
    let mut slot = POOL.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((owner, p)) = slot.as_ref() {
        if *owner == pid {
            return Some(p.clone());
        }
        // The parent's pool: its threads are not in this process. Dropping it would signal
        // threads that are not there; forget it instead.
        if let Some((_, p)) = slot.take() {
            std::mem::forget(p);
        }
    }
    let made = Arc::new(rayon::ThreadPoolBuilder::new().build().ok()?);
    *slot = Some((pid, made.clone()));
    Some(made)
}

/// Runs `f` in this process's pool ([`pool`]); in the global one if no pool can be made.
fn in_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    match pool() {
        Some(p) => p.install(f),
        None => f(),
    }
}

/// A scenario error: the library's message and its key.
fn scenario_error(py: Python<'_>, e: &ScenarioError) -> PyErr {
    let key = match e {
        ScenarioError::Invalid { key, .. } => Some(key.clone()),
        ScenarioError::Parse { key, .. } => key.clone(),
        _ => None,
    };
    dsmpc_error(py, "ScenarioError", e.to_string(), key)
}

/// A library error as the matching Python exception.
fn library_error(py: Python<'_>, e: &dsmpc::Error) -> PyErr {
    match e {
        dsmpc::Error::Scenario(s) => scenario_error(py, s),
        dsmpc::Error::Design(d) => design_error(py, d),
        dsmpc::Error::Controller(c) => dsmpc_error(py, "ControllerError", c.to_string(), None),
        dsmpc::Error::NotRun { .. } => dsmpc_error(
            py,
            "NotRunError",
            format!("{e} (allow_skip=True runs the others)"),
            Some("controllers".into()),
        ),
        dsmpc::Error::Interrupted { .. } => {
            pyo3::exceptions::PyKeyboardInterrupt::new_err(e.to_string())
        }
        dsmpc::Error::Shard(_) => {
            dsmpc_error(py, "ScenarioError", e.to_string(), Some("shard".into()))
        }
        // The library's error enums are non-exhaustive: a kind added later is still an error
        // with its message.
        other => dsmpc_error(py, "DsmpcError", other.to_string(), None),
    }
}

/// A design error as `DesignError`, with the key of the input it names when it names one.
fn design_error(py: Python<'_>, d: &dsmpc::design::DesignError) -> PyErr {
    use dsmpc::design::DesignError;
    let key = match d {
        DesignError::Input(i) => Some(i.key.clone()),
        DesignError::Settings { key, .. } => Some(key.clone()),
        _ => None,
    };
    dsmpc_error(py, "DesignError", d.to_string(), key)
}

/// An invalid argument, reported like a scenario key (`key: reason`).
fn invalid(py: Python<'_>, key: &str, reason: String) -> PyErr {
    scenario_error(
        py,
        &ScenarioError::Invalid {
            key: key.into(),
            reason,
        },
    )
}

/// A matrix as a 2-D numpy array (rows × columns).
fn matrix_py<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

/// A vector as a 1-D numpy array.
fn vector_py<'py>(py: Python<'py>, v: &DVector<f64>) -> Bound<'py, PyArray1<f64>> {
    Array1::from_iter(v.iter().copied()).into_pyarray(py)
}

/// `a` made read-only: a property returns a fresh copy of the object's data, so an assignment
/// into it (`scenario.x0[0] = 100`) would change nothing; read-only, it raises numpy's
/// "assignment destination is read-only" instead of being silently lost.
fn read_only<'py, T>(a: Bound<'py, T>) -> Bound<'py, T> {
    if let Ok(flags) = a.as_any().getattr("flags") {
        let _ = flags.setattr("writeable", false);
    }
    a
}

/// The vector argument `name` of length `expected` (any 1-D array-like of numbers), every
/// entry finite.
fn vector_arg(obj: &Bound<'_, PyAny>, name: &str, expected: usize) -> PyResult<DVector<f64>> {
    let v = vector_arg_any(obj, name, expected)?;
    if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}[{i}]: must be finite, found {x}"
        )));
    }
    Ok(v)
}

/// [`vector_arg`] without the finiteness check (a measurement may be NaN: the controller's
/// step answers it with its safe input).
fn vector_arg_any(obj: &Bound<'_, PyAny>, name: &str, expected: usize) -> PyResult<DVector<f64>> {
    // numpy's view of the argument first: a complex value would be cast to its real part
    // without a word, and an object array (of floats) would not be taken at all.
    let np = obj.py().import("numpy")?;
    let as_array = np.call_method1("asarray", (obj,)).ok();
    let kind = as_array
        .as_ref()
        .and_then(|a| a.getattr("dtype").ok())
        .and_then(|d| d.getattr("kind").ok())
        .and_then(|k| k.extract::<String>().ok())
        .unwrap_or_default();
    let converted;
    let obj = match (kind.as_str(), &as_array) {
        ("c", _) => {
            return Err(PyValueError::new_err(format!(
            "{name}: expected real numbers, got complex ones (an imaginary part would be dropped)"
        )))
        }
        ("O", Some(a)) => {
            converted = a.call_method1("astype", ("float64",)).map_err(|e| {
                PyValueError::new_err(format!(
                    "{name}: expected numbers, got an object array that does not convert to float ({e})"
                ))
            })?;
            &converted
        }
        _ => obj,
    };
    let arr: PyArrayLike1<'_, f64, AllowTypeChange> = obj.extract().map_err(|_| {
        let shape = obj
            .getattr("shape")
            .map(|s| format!(" of shape {s}"))
            .unwrap_or_default();
        PyValueError::new_err(format!(
            "{name}: expected a 1-D array of {expected} numbers, got {}{shape}",
            obj.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_else(|_| "an object".into())
        ))
    })?;
    let view = arr.as_array();
    if view.len() != expected {
        return Err(PyValueError::new_err(format!(
            "{name}: expected length {expected}, found {}",
            view.len()
        )));
    }
    Ok(DVector::from_iterator(expected, view.iter().copied()))
}

/// A scenario: the model, the sets, the controller settings, the true plant and the
/// simulation settings, validated as `dsmpc` validates a scenario file.
#[pyclass(frozen, name = "Scenario", module = "dsmpc._dsmpc")]
struct PyScenario {
    inner: Arc<Scenario>,
    /// The TOML text it was loaded from (a dict's generated TOML): what `identify(merged=...)`
    /// replaces the [uncertainty] tables of.
    text: Arc<str>,
}

#[pymethods]
impl PyScenario {
    /// The scenario's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }
    /// Number of states n.
    #[getter]
    fn n_states(&self) -> usize {
        self.inner.problem.model.n_states()
    }
    /// Number of inputs m.
    #[getter]
    fn n_inputs(&self) -> usize {
        self.inner.problem.model.n_inputs()
    }
    /// Number of outputs p.
    #[getter]
    fn n_outputs(&self) -> usize {
        self.inner.problem.model.n_outputs()
    }
    /// The model's A (n × n).
    #[getter(A)]
    fn a<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        read_only(matrix_py(py, self.inner.problem.model.a()))
    }
    /// The model's B (n × m).
    #[getter(B)]
    fn b<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        read_only(matrix_py(py, self.inner.problem.model.b()))
    }
    /// The model's C (p × n).
    #[getter(C)]
    fn c<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        read_only(matrix_py(py, self.inner.problem.model.c()))
    }
    /// The model's D (p × m).
    #[getter(D)]
    fn d<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        read_only(matrix_py(py, self.inner.problem.model.d()))
    }
    /// The true plant's A (the model's A plus the mismatch), n × n.
    #[getter]
    fn plant_a<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        read_only(matrix_py(py, &self.inner.plant.a))
    }
    /// The true plant's B, n × m.
    #[getter]
    fn plant_b<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        read_only(matrix_py(py, &self.inner.plant.b))
    }
    /// Realizations of a study (`simulation.runs`).
    #[getter]
    fn runs(&self) -> usize {
        self.inner.simulation.runs
    }
    /// Steps per realization (`simulation.steps`).
    #[getter]
    fn steps(&self) -> usize {
        self.inner.simulation.steps
    }
    /// Base seed (`simulation.seed`).
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.simulation.seed
    }
    /// The initial state x_0 (`simulation.x0`).
    #[getter]
    fn x0<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        read_only(vector_py(py, &self.inner.simulation.x0))
    }
    /// The controllers a study runs by default (`simulation.controllers`).
    #[getter]
    fn controllers(&self) -> Vec<&'static str> {
        self.inner.controllers.iter().map(|k| k.name()).collect()
    }
    /// The state constraints' ε (allowed violation probability per row).
    #[getter]
    fn epsilon(&self) -> Vec<f64> {
        self.inner.problem.constraints.eps_x.clone()
    }
    /// The state constraints H x ≤ f as (H, f).
    #[getter]
    fn state_constraints<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>) {
        let c = &self.inner.problem.constraints;
        (
            read_only(matrix_py(py, &c.h)),
            read_only(vector_py(py, &c.f)),
        )
    }
    /// The input constraints G u ≤ g as (G, g).
    #[getter]
    fn input_constraints<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>) {
        let c = &self.inner.problem.constraints;
        (
            read_only(matrix_py(py, &c.g)),
            read_only(vector_py(py, &c.g_rhs)),
        )
    }
    /// The first step at which the true plant's persistent disturbance is nonzero, or None
    /// (the dashed line of Fig. 1).
    #[getter]
    fn persistent_from(&self) -> Option<usize> {
        persistent_switch_step(&self.inner)
    }
    /// The names of the states (`x1`, `x2`, ... unless the scenario names them).
    #[getter]
    fn state_names(&self) -> Vec<String> {
        self.inner.state_names.clone()
    }
    /// The names of the outputs (`y1`, ... unless the scenario names them).
    #[getter]
    fn output_names(&self) -> Vec<String> {
        self.inner.output_names.clone()
    }
    /// The desired setpoint s_k (length p) at step `k` of the scenario's reference schedule.
    /// A negative or non-integer `k` raises ValueError naming it.
    fn setpoint<'py>(
        &self,
        py: Python<'py>,
        k: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        // Any integer (numpy's too, through __index__), not a bool or a float.
        let index = (!k.is_instance_of::<pyo3::types::PyBool>())
            .then(|| k.call_method0("__index__").ok())
            .flatten();
        let step = match index.map(|i| i.extract::<u64>()) {
            Some(Ok(v)) => usize::try_from(v).unwrap_or(usize::MAX),
            _ => {
                let shown = k.repr().map(|r| r.to_string()).unwrap_or_default();
                return Err(PyValueError::new_err(format!(
                    "k: expected a step index (0, 1, 2, ...), got {shown}"
                )));
            }
        };
        let mut s = DVector::zeros(self.inner.problem.model.n_outputs());
        self.inner.simulation.setpoint_into(step, &mut s);
        Ok(vector_py(py, &s))
    }
    /// The TOML text the scenario was loaded from (a dict's generated TOML): every table as
    /// written, the persistent schedule and W's distribution included.
    #[getter]
    fn toml(&self) -> &str {
        &self.text
    }
    /// Every table as a dict (`tomllib.loads(scenario.toml)`): `[plant] persistent`,
    /// `[uncertainty.stochastic]` (W and its distribution) and the rest, as written.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("tomllib")?.call_method1("loads", (&*self.text,))
    }
    /// The disturbance sequence w_0..w_{T−1} (T × n; T = `steps`, default `simulation.steps`)
    /// of realization `run` of a study with this scenario's seed (or `seed`): the very draws
    /// `run_study` gives realization `run` (the true plant's noise when the scenario gives
    /// one, else the model's W), from a generator seeded by (seed, run).
    #[pyo3(signature = (run, steps = None, seed = None))]
    fn sample_w<'py>(
        &self,
        py: Python<'py>,
        run: u64,
        steps: Option<usize>,
        seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let sc = &self.inner;
        let steps = steps.unwrap_or(sc.simulation.steps);
        if steps > dsmpc::scenario::MAX_STEPS {
            return Err(PyValueError::new_err(format!(
                "steps: at most {}, got {steps}",
                dsmpc::scenario::MAX_STEPS
            )));
        }
        let w = sc.plant.noise_or(&sc.problem.w);
        let ws =
            dsmpc::sim::disturbance_sequence(w, seed.unwrap_or(sc.simulation.seed), run, steps);
        Ok(matrix_py(py, &ws.transpose()))
    }
    /// One step of the true plant: x_{k+1} = A_p x + B_p u + p_k + w (p_k the persistent
    /// disturbance of step `k`), as `run_study` simulates it.
    fn plant_step<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
        k: usize,
        w: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let sc = &self.inner;
        let (n, m) = (sc.problem.model.n_states(), sc.problem.model.n_inputs());
        let xv = vector_arg(x, "x", n)?;
        let uv = vector_arg(u, "u", m)?;
        let wv = vector_arg(w, "w", n)?;
        let mut xn = DVector::zeros(n);
        sc.plant.step(&xv, &uv, k, &wv, &mut xn);
        Ok(vector_py(py, &xn))
    }
    /// Pickling (multiprocessing, Dask, Ray): a scenario travels as its TOML text and is loaded
    /// and validated again on the other side.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (String, String))> {
        let load = py.import("dsmpc._dsmpc")?.getattr("load_toml")?;
        Ok((load, (self.text.to_string(), self.inner.name.clone())))
    }
    fn __repr__(&self) -> String {
        let m = &self.inner.problem.model;
        format!(
            "Scenario({:?}: n_states={}, n_inputs={}, n_outputs={}, runs={}, steps={}, seed={})",
            self.inner.name,
            m.n_states(),
            m.n_inputs(),
            m.n_outputs(),
            self.inner.simulation.runs,
            self.inner.simulation.steps,
            self.inner.simulation.seed
        )
    }
}

/// The shipped scenarios as (name, TOML text) (`dsmpc::scenario::SHIPPED_SCENARIOS`).
#[pyfunction]
fn shipped_scenarios() -> Vec<(&'static str, &'static str)> {
    dsmpc::scenario::SHIPPED_SCENARIOS.to_vec()
}

/// The embedded DC-DC scenario of Section 5 (`scenarios/dcdc.toml`).
#[pyfunction]
fn load_default(py: Python<'_>) -> PyResult<PyScenario> {
    let s = Scenario::default_dcdc().map_err(|e| scenario_error(py, &e))?;
    Ok(PyScenario {
        inner: Arc::new(s),
        text: Arc::from(dsmpc::scenario::DEFAULT_SCENARIO),
    })
}

/// A scenario file (TOML), read and validated as `dsmpc run FILE` does.
#[pyfunction]
fn load_file(py: Python<'_>, path: &str) -> PyResult<PyScenario> {
    let text =
        Scenario::read_text(std::path::Path::new(path)).map_err(|e| scenario_error(py, &e))?;
    let s = Scenario::from_toml_str(&text, path).map_err(|e| scenario_error(py, &e))?;
    Ok(PyScenario {
        inner: Arc::new(s),
        text: Arc::from(text.as_str()),
    })
}

/// A scenario given as TOML text; `source_name` names it in parse errors.
#[pyfunction]
#[pyo3(signature = (text, source_name = "<string>"))]
fn load_toml(py: Python<'_>, text: &str, source_name: &str) -> PyResult<PyScenario> {
    let s = Scenario::from_toml_str(text, source_name).map_err(|e| scenario_error(py, &e))?;
    Ok(PyScenario {
        inner: Arc::new(s),
        text: Arc::from(text),
    })
}

/// The deepest nesting of dicts and lists accepted in a scenario dict. The scenario layout
/// needs four levels; the limit turns a dict that contains itself (or a list nested a hundred
/// thousand deep) into an error instead of a stack overflow, which would end the interpreter.
const MAX_DICT_DEPTH: usize = 64;

/// A Python value at scenario key `key`, `depth` dicts and lists down, as a TOML value.
fn toml_value(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    key: &str,
    depth: usize,
) -> PyResult<toml::Value> {
    if depth > MAX_DICT_DEPTH {
        return Err(invalid(
            py,
            key,
            format!("nested more than {MAX_DICT_DEPTH} dicts and lists deep (a dict or list that contains itself?); a scenario needs four levels"),
        ));
    }
    if obj.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(obj.extract()?));
    }
    if obj.is_instance_of::<PyInt>() {
        return obj.extract::<i64>().map(toml::Value::Integer).map_err(|_| {
            invalid(
                py,
                key,
                format!("the integer {obj} does not fit in 64 bits (TOML integers are i64)"),
            )
        });
    }
    if obj.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(obj.extract()?));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(toml::Value::String(s.to_str()?.to_string()));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        return toml_table(py, d, key, depth + 1).map(toml::Value::Table);
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, item) in obj.try_iter()?.enumerate() {
            out.push(toml_value(py, &item?, &format!("{key}[{i}]"), depth + 1)?);
        }
        return Ok(toml::Value::Array(out));
    }
    if obj.is_none() {
        return Err(invalid(
            py,
            key,
            "None has no TOML form; leave the key out for its default".into(),
        ));
    }
    // numpy arrays and scalars (np.float64 is a float, np.int64 is not an int).
    if let Ok(tolist) = obj.getattr("tolist") {
        if let Ok(v) = tolist.call0() {
            if !v.is(obj) {
                return toml_value(py, &v, key, depth);
            }
        }
    }
    let ty = obj
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into());
    Err(invalid(
        py,
        key,
        format!(
            "a value of type {ty} has no TOML form (expected a number, bool, string, list or dict)"
        ),
    ))
}

/// A Python dict at scenario key `prefix` (empty at the top) as a TOML table.
fn toml_table(
    py: Python<'_>,
    d: &Bound<'_, PyDict>,
    prefix: &str,
    depth: usize,
) -> PyResult<toml::map::Map<String, toml::Value>> {
    let mut table = toml::map::Map::new();
    for (k, v) in d.iter() {
        let name: String = k.extract().map_err(|_| {
            invalid(
                py,
                if prefix.is_empty() {
                    "<top level>"
                } else {
                    prefix
                },
                format!("keys must be strings, found {k:?}"),
            )
        })?;
        let key = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}.{name}")
        };
        table.insert(name, toml_value(py, &v, &key, depth)?);
    }
    Ok(table)
}

/// A scenario given as a dict with the layout of a scenario file (as `tomllib` reads one);
/// it is written as TOML and validated like a file, so a dict and a file give the same errors.
#[pyfunction]
fn load_dict(py: Python<'_>, scenario: &Bound<'_, PyDict>) -> PyResult<PyScenario> {
    let table = toml_table(py, scenario, "", 0)?;
    let text = toml::to_string(&toml::Value::Table(table))
        .map_err(|e| invalid(py, "<dict>", format!("cannot be written as TOML: {e}")))?;
    let s = Scenario::from_toml_str(&text, "<dict>").map_err(|e| match e {
        // The line and column are of the TOML written from the dict, which the user never
        // saw: the key alone, as for every other error of a dict.
        ScenarioError::Parse {
            key: Some(key),
            message,
            ..
        } => dsmpc_error(py, "ScenarioError", format!("{key}: {message}"), Some(key)),
        ScenarioError::Parse {
            key: None, message, ..
        } => dsmpc_error(
            py,
            "ScenarioError",
            format!("scenario dict: {message}"),
            None,
        ),
        other => scenario_error(py, &other),
    })?;
    Ok(PyScenario {
        inner: Arc::new(s),
        text: Arc::from(text.as_str()),
    })
}

/// A controller kind from its name; the key of errors is `key`.
fn kind_arg(py: Python<'_>, name: &str, key: &str) -> PyResult<ControllerKind> {
    ControllerKind::from_name(name).ok_or_else(|| {
        invalid(
            py,
            key,
            format!(
                "unknown controller \"{name}\"; available: {}",
                ControllerKind::names()
            ),
        )
    })
}

/// A QP backend from its name (`active-set` or `clarabel`).
fn backend_arg(py: Python<'_>, name: &str) -> PyResult<QpBackend> {
    QpBackend::from_name(name).ok_or_else(|| {
        invalid(
            py,
            "solver",
            format!("unknown solver \"{name}\"; expected \"active-set\" or \"clarabel\""),
        )
    })
}

/// The offline design of one controller for a scenario (the compiled handle that
/// `dsmpc.Design` wraps).
#[pyclass(frozen, name = "DesignHandle", module = "dsmpc._dsmpc")]
struct PyDesign {
    design: Arc<TrackingDesign>,
}

#[pymethods]
impl PyDesign {
    /// The controller's short name.
    #[getter]
    fn controller(&self) -> &str {
        &self.design.name
    }
}

/// Designs `controller` for `scenario` as `dsmpc design --json --controller NAME` does;
/// returns the handle and the JSON text the CLI prints.
#[pyfunction]
fn design(py: Python<'_>, scenario: &PyScenario, controller: &str) -> PyResult<(PyDesign, String)> {
    let kind = kind_arg(py, controller, "controller")?;
    let sc = scenario.inner.clone();
    let (designs, skipped) = py
        .detach(|| in_pool(|| Study::builder(&sc).controllers(&[kind]).design()))
        .map_err(|e| library_error(py, &e))?;
    let Some(d) = designs.into_iter().next() else {
        // With one controller asked for by name, design_all fails rather than skipping it.
        let why: Vec<String> = skipped.iter().map(|s| s.explained()).collect();
        return Err(dsmpc_error(
            py,
            "DesignError",
            format!("{controller}: not designed: {}", why.join("; ")),
            None,
        ));
    };
    let json = design_json(&sc, &[d.as_ref()], &[]);
    let text = serde_json::to_string(&json)
        .map_err(|e| PyRuntimeError::new_err(format!("design as JSON: {e}")))?;
    Ok((PyDesign { design: d }, text))
}

/// The online controller of a design: u_k = K x_k + c*_{0|k} from the OCP solved at each step.
/// Its solver state is `Send`, so it may be used and collected on any thread ( an
/// `unsendable` controller made in a worker thread warned and leaked when collected on
/// another); PyO3's borrow flag keeps two threads from stepping it at once.
#[pyclass(name = "Controller", module = "dsmpc._dsmpc")]
struct PyController {
    /// A `Mutex` only for `Sync` (PyO3 shares a class between threads): the methods that step
    /// take `&mut self` and reach it without locking; the getters lock it for a moment.
    mpc: std::sync::Mutex<TrackingMpc>,
    n: usize,
    m: usize,
    p: usize,
    needs_reset: bool,
    u: DVector<f64>,
    status: Option<(StepStatus, QpStatus, f64, bool)>,
}

impl PyController {
    /// The online controller, for a method that holds `&mut self` (no lock needed).
    fn online(&mut self) -> &mut TrackingMpc {
        self.mpc.get_mut().unwrap_or_else(|e| e.into_inner())
    }
}

#[pymethods]
impl PyController {
    /// A controller for `design` (a `dsmpc.Design`) with the QP backend `solver`
    /// (`"active-set"`, the default, or `"clarabel"`).
    #[new]
    #[pyo3(signature = (design, solver = "active-set"))]
    fn new(py: Python<'_>, design: &Bound<'_, PyAny>, solver: &str) -> PyResult<Self> {
        let backend = backend_arg(py, solver)?;
        let handle = match design.cast::<PyDesign>() {
            Ok(h) => h.clone(),
            Err(_) => design
                .getattr("_handle")
                .ok()
                .and_then(|h| h.cast_into::<PyDesign>().ok())
                .ok_or_else(|| {
                    pyo3::exceptions::PyTypeError::new_err(format!(
                        "design: expected a dsmpc.Design (from dsmpc.design), got {}",
                        design
                            .get_type()
                            .name()
                            .map(|n| n.to_string())
                            .unwrap_or_else(|_| "an object".into())
                    ))
                })?,
        };
        let d = handle.get().design.clone();
        let model = &d.problem().model;
        let (n, m, p) = (model.n_states(), model.n_inputs(), model.n_outputs());
        let mpc = TrackingMpc::builder(d)
            .backend(backend)
            .build()
            .map_err(|e| library_error(py, &dsmpc::Error::from(e)))?;
        Ok(Self {
            mpc: std::sync::Mutex::new(mpc),
            n,
            m,
            p,
            needs_reset: true,
            u: DVector::zeros(m),
            status: None,
        })
    }

    /// Restarts from the initial state `x0` (length n): clears the disturbance estimator
    /// and the warm start, so the next steps behave as those of a fresh controller.
    fn reset(&mut self, py: Python<'_>, x0: &Bound<'_, PyAny>) -> PyResult<()> {
        let x0 = vector_arg(x0, "x0", self.n)?;
        self.online()
            .reset(&x0)
            .map_err(|e| dsmpc_error(py, "ControllerError", e.to_string(), None))?;
        self.needs_reset = false;
        self.status = None;
        Ok(())
    }

    /// The input u_k (length m) for the measured state `x` (length n) and the desired
    /// setpoint `setpoint` (length p). The first step after construction resets the
    /// controller to `x` (as a closed loop starts from x_0). A NaN or infinite entry in `x` or
    /// `setpoint` (a failed sensor) raises `ControllerError` whose attribute `safe_input` is
    /// the input to apply instead: U's Chebyshev centre, the input farthest from every bound of
    /// U. The estimator and the warm start do not see the reading; the next finite step goes
    /// on as if it had not happened.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        setpoint: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        // A NaN or infinite measurement reaches the step, which writes its safe input (U's
        // Chebyshev centre) and reports it: raised as ControllerError with `safe_input`.
        let xv = vector_arg_any(x, "x", self.n)?;
        let sv = vector_arg_any(setpoint, "setpoint", self.p)?;
        let finite = xv.iter().chain(sv.iter()).all(|v| v.is_finite());
        if self.needs_reset && finite {
            self.online()
                .reset(&xv)
                .map_err(|e| dsmpc_error(py, "ControllerError", e.to_string(), None))?;
            self.needs_reset = false;
        }
        // A poisoned lock (a panic in an earlier step) still holds a usable controller.
        let mpc = self.mpc.get_mut().unwrap_or_else(|e| e.into_inner());
        let rep = match mpc.step(&xv, &sv, &mut self.u) {
            Ok(rep) => rep,
            Err(e @ dsmpc::controller::ControllerError::NonFiniteMeasurement { .. }) => {
                self.status = None;
                let err = dsmpc_error(py, "ControllerError", e.to_string(), None);
                err.value(py)
                    .setattr("safe_input", vector_py(py, &self.u))?;
                return Err(err);
            }
            Err(e) => return Err(library_error(py, &dsmpc::Error::from(e))),
        };
        self.status = Some((
            rep.status,
            rep.qp_status,
            rep.solve_time.as_secs_f64(),
            rep.setpoint_admissible,
        ));
        Ok(vector_py(py, &self.u))
    }

    /// The last step's status: `"optimal"` (the OCP was solved), `"fallback"` (it was not, and
    /// the fallback policy chose u), or None before the first step.
    #[getter]
    fn status(&self) -> Option<&'static str> {
        self.status.map(|(s, _, _, _)| match s {
            StepStatus::Optimal => "optimal",
            StepStatus::Fallback => "fallback",
        })
    }
    /// The last step's QP status: `"solved"`, `"infeasible"`, `"failed"`, or None.
    #[getter]
    fn qp_status(&self) -> Option<&'static str> {
        self.status.map(|(_, q, _, _)| match q {
            QpStatus::Solved => "solved",
            QpStatus::Infeasible => "infeasible",
            QpStatus::Failed => "failed",
        })
    }
    /// Wall time of the last step in seconds, or None.
    #[getter]
    fn step_seconds(&self) -> Option<f64> {
        self.status.map(|(_, _, t, _)| t)
    }
    /// Whether the last step's setpoint (after the disturbance estimate's shift) lies in the
    /// range the design reaches after its tightening (`Design.admissible_setpoints`); False:
    /// the loop settles at the closest admissible steady state, with an offset. None before
    /// the first step and after a step that got a non-finite measurement (no plan).
    #[getter]
    fn setpoint_admissible(&self) -> Option<bool> {
        self.status.map(|(_, _, _, a)| a)
    }
    /// The nominal state z_0 of the last plan (robust tube MPC), else None.
    #[getter]
    fn nominal_state<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        let mpc = self.mpc.lock().unwrap_or_else(|e| e.into_inner());
        mpc.nominal_state().map(|z| vector_py(py, z))
    }
    /// The controller's short name.
    #[getter]
    fn name(&self) -> String {
        let mpc = self.mpc.lock().unwrap_or_else(|e| e.into_inner());
        mpc.design().name.clone()
    }
    /// Number of states n (the length of x).
    #[getter]
    fn n_states(&self) -> usize {
        self.n
    }
    /// Number of inputs m (the length of u).
    #[getter]
    fn n_inputs(&self) -> usize {
        self.m
    }
    /// Number of outputs p (the length of the setpoint).
    #[getter]
    fn n_outputs(&self) -> usize {
        self.p
    }
}

/// One controller's kept realizations as arrays of shape (runs, steps, dimension).
type Trajectories<'py> = (
    String,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray2<bool>>,
    Option<Bound<'py, PyArray3<f64>>>,
);

/// Realizations' matrix `pick` (dimension × steps each) as one array (runs, steps, dimension).
fn stack<'py>(
    py: Python<'py>,
    reals: &[Realization],
    pick: impl Fn(&Realization) -> &DMatrix<f64>,
    rows: usize,
    cols: usize,
) -> Bound<'py, PyArray3<f64>> {
    Array3::from_shape_fn((reals.len(), cols, rows), |(r, k, i)| {
        pick(&reals[r])[(i, k)]
    })
    .into_pyarray(py)
}

/// Runs the study as `dsmpc run` does, polling for Ctrl-C while it runs without the GIL.
fn run_cancellable(
    py: Python<'_>,
    scenario: &Scenario,
    names: &[String],
    backend: QpBackend,
    options: MonteCarloOptions,
    progress: Option<&Bound<'_, PyAny>>,
) -> PyResult<Study> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let cancel = CancelFlag::new();
    let options = MonteCarloOptions {
        cancel: Some(cancel.clone()),
        ..options
    };
    let shard = options.shard.unwrap_or((0, 1));
    // A shard runs its own share of the realizations; progress counts those.
    let total = dsmpc::sim::shard_share(scenario.simulation.runs, shard.0, shard.1);
    let done = AtomicUsize::new(0);
    let started = std::time::Instant::now();
    let count = || {
        done.fetch_add(1, Ordering::Relaxed);
    };
    let outcome = std::thread::scope(|s| -> PyResult<Result<Study, dsmpc::Error>> {
        let handle = s.spawn(|| {
            in_pool(|| {
                let builder = Study::builder(scenario)
                    .backend(backend)
                    .options(options.clone())
                    .progress(&count);
                // The names were checked by `kind_arg` before the study started.
                let kinds: Vec<ControllerKind> = names
                    .iter()
                    .filter_map(|n| ControllerKind::from_name(n))
                    .collect();
                match kinds.as_slice() {
                    [] => builder.run(),
                    named => builder.controllers(named).run(),
                }
            })
        });
        let (mut polls, mut warned) = (0u64, false);
        let mut failed: Option<PyErr> = None;
        while failed.is_none() && !handle.is_finished() {
            py.detach(|| std::thread::sleep(Duration::from_millis(10)));
            polls += 1;
            if let Err(e) = py.check_signals() {
                failed = Some(e);
                break;
            }
            // Every 0.2 s: the progress callback (done, total, seconds left or None); without
            // one, a study that will take more than a minute says so once, with the estimate.
            if polls % 20 != 0 {
                continue;
            }
            let d = done.load(Ordering::Relaxed);
            let elapsed = started.elapsed().as_secs_f64();
            let eta = (d > 0).then(|| elapsed / d as f64 * total.saturating_sub(d) as f64);
            if let Some(cb) = progress {
                if let Err(e) = cb.call1((d, total, eta)) {
                    failed = Some(e);
                }
            } else if let (false, Some(left)) = (warned, eta) {
                if elapsed > 2.0 && left > 60.0 {
                    warned = true;
                    let msg = std::ffi::CString::new(format!(
                        "run_study: about {left:.0} s left for {total} realizations ({d} done); pass progress=callable(done, total, seconds_left) to follow it; Ctrl-C stops it"
                    ))
                    .unwrap_or_default();
                    let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
                    if let Err(e) = PyErr::warn(py, &category, &msg, 1) {
                        failed = Some(e);
                    }
                }
            }
        }
        if let Some(e) = failed {
            cancel.cancel();
            let _ = py.detach(|| handle.join());
            return Err(e);
        }
        // A last call when the study is done, so that a callback always sees the end.
        if let Some(cb) = progress {
            let d = done.load(Ordering::Relaxed);
            cb.call1((d, total, Some(0.0)))?;
        }
        py.detach(|| handle.join())
            .map_err(|_| PyRuntimeError::new_err("the study failed unexpectedly (a panic)"))
    })?;
    outcome.map_err(|e| library_error(py, &e))
}

/// Runs a Monte Carlo study (or shard `shard` = (I, N) of it) as `dsmpc run` does; returns
/// the text of its `summary.json`, the kept realizations per controller, their realization
/// ids, the skipped controllers, the untrackable setpoints' warnings, and the text of its
/// `accumulators.json` (what [`merge`] adds up).
#[pyfunction]
#[pyo3(signature = (scenario, controllers, runs, steps, seed, keep, shard, solver, allow_skip, progress))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn run_study<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    controllers: Vec<String>,
    runs: Option<usize>,
    steps: Option<usize>,
    seed: Option<u64>,
    keep: usize,
    shard: Option<(usize, usize)>,
    solver: &str,
    allow_skip: bool,
    progress: Option<Bound<'py, PyAny>>,
) -> PyResult<(
    String,
    Vec<Trajectories<'py>>,
    Vec<usize>,
    Vec<(String, String)>,
    Vec<String>,
    String,
)> {
    let backend = backend_arg(py, solver)?;
    for name in &controllers {
        kind_arg(py, name, "controllers")?;
    }
    // Python's names of the settings: its keyword arguments.
    let keyword = |field| match field {
        StudyField::Runs => "runs",
        StudyField::Steps => "steps",
        StudyField::Seed => "seed",
        StudyField::Keep => "keep",
    };
    let sc = scenario
        .inner
        .with_overrides(&StudyOverrides { runs, steps, seed }, keep, &keyword)
        .map_err(|e| scenario_error(py, &e))?;
    let shard = shard.unwrap_or((0, 1));
    check_shard(py, shard, sc.simulation.runs)?;
    let study = run_cancellable(
        py,
        &sc,
        &controllers,
        backend,
        MonteCarloOptions {
            keep,
            shard: (shard.1 > 1).then_some(shard),
            cancel: None,
            allow_skip,
        },
        progress.as_ref(),
    )?;
    // The summary exactly as `dsmpc run` writes it (src/cli/run.rs).
    let part = study_part(&sc, &study, shard);
    let part_json = serde_json::to_string(&part)
        .map_err(|e| PyRuntimeError::new_err(format!("accumulators as JSON: {e}")))?;
    let order: Vec<String> = study.statistics.iter().map(|(n, _)| n.clone()).collect();
    let summary = serde_json::to_string(&part_summary(&part, &order))
        .map_err(|e| PyRuntimeError::new_err(format!("summary as JSON: {e}")))?;
    let model = &sc.problem.model;
    let (n, m, p) = (model.n_states(), model.n_inputs(), model.n_outputs());
    let t = sc.simulation.steps;
    let mut trajectories = Vec::new();
    for (name, reals) in &study.result.controllers {
        let fallback = Array2::from_shape_fn((reals.len(), t), |(r, k)| {
            reals[r].fallback.get(k).copied().unwrap_or(false)
        })
        .into_pyarray(py);
        let nominal = reals.iter().any(|r| r.nominal.is_some()).then(|| {
            Array3::from_shape_fn((reals.len(), t, n), |(r, k, i)| {
                reals[r].nominal.as_ref().map_or(f64::NAN, |z| z[(i, k)])
            })
            .into_pyarray(py)
        });
        trajectories.push((
            name.clone(),
            stack(py, reals, |r| &r.states, n, t + 1),
            stack(py, reals, |r| &r.inputs, m, t),
            stack(py, reals, |r| &r.outputs, p, t + 1),
            stack(py, reals, |r| &r.setpoints, p, t + 1),
            fallback,
            nominal,
        ));
    }
    let skipped = study
        .skipped
        .iter()
        .map(|s| (s.kind.name().to_string(), s.explained()))
        .collect();
    let untrackable = dsmpc::study::untrackable_setpoints(&sc, &study.designs)
        .iter()
        .map(|u| u.to_string())
        .collect();
    Ok((
        summary,
        trajectories,
        study.result.kept_runs.clone(),
        skipped,
        untrackable,
        part_json,
    ))
}

/// `shard` = (I, N) as `run --shard I/N` takes it: 0 ≤ I < N ≤ runs
/// ([`dsmpc::sim::check_shard`], the expected form in Python's words).
fn check_shard(py: Python<'_>, (i, n): (usize, usize), runs: usize) -> PyResult<()> {
    let why = match dsmpc::sim::check_shard(i, n, runs) {
        Ok(()) => return Ok(()),
        Err(dsmpc::sim::ShardError::Index { .. }) => {
            format!("expected (I, N) with 0 <= I < N, got ({i}, {n})")
        }
        Err(e) => e.to_string(),
    };
    Err(dsmpc_error(
        py,
        "ScenarioError",
        format!("shard: {why}"),
        Some("shard".into()),
    ))
}

/// Adds up the parts of one study (each the `accumulators.json` text a shard returned), with
/// `dsmpc merge`'s checks (one scenario with the same overrides, every shard once, counts that
/// agree); returns the merged `summary.json` text in the controller order `order` and the
/// merged `accumulators.json` text.
#[pyfunction]
fn merge_parts(
    py: Python<'_>,
    parts: Vec<String>,
    order: Vec<String>,
) -> PyResult<(String, String)> {
    let bad = |message: String| dsmpc_error(py, "MergeError", message, None);
    let parts: Vec<dsmpc::report::StudyPart> = parts
        .iter()
        .enumerate()
        .map(|(i, t)| {
            serde_json::from_str(t).map_err(|e| {
                bad(format!(
                    "part {i}: its \"accumulators\" is not a study part ({e}); pass run_study's results unchanged"
                ))
            })
        })
        .collect::<PyResult<_>>()?;
    let merged = dsmpc::report::merge_parts(&parts).map_err(|e| bad(e.to_string()))?;
    let order: Vec<String> = if order.iter().all(|n| merged.controllers.contains_key(n))
        && order.len() == merged.controllers.len()
    {
        order
    } else {
        merged.controllers.keys().cloned().collect()
    };
    let summary = serde_json::to_string(&part_summary(&merged, &order))
        .map_err(|e| PyRuntimeError::new_err(format!("summary as JSON: {e}")))?;
    let part = serde_json::to_string(&merged)
        .map_err(|e| PyRuntimeError::new_err(format!("accumulators as JSON: {e}")))?;
    Ok((summary, part))
}

/// The compiled module.
/// `dsmpc identify` on CSV text (the layout `dsmpc simulate` writes; `trajectories.csv` is
/// read as it is) against the scenario's model: returns the report as the text of
/// `identify.json` and the scenario fragment. `settings_json` holds the fields of
/// `IdentifySettings` (unknown fields are an error naming them); `region` is
/// (state_lower, state_upper, input_lower, input_upper) or None for the data's bounding box.
#[pyfunction]
#[pyo3(signature = (scenario, csv_text, settings_json, region, region_source, data_name, want_merged))]
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
fn identify(
    py: Python<'_>,
    scenario: &PyScenario,
    csv_text: &str,
    settings_json: &str,
    region: Option<(Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>)>,
    region_source: &str,
    data_name: &str,
    want_merged: bool,
) -> PyResult<(String, String, Option<String>)> {
    use dsmpc::identify::{fragment_toml, merge_fragment, FragmentSource, IdentifySettings};
    use dsmpc::study::{identification_region, RegionSource};
    let source = match region_source {
        "scenario" => RegionSource::Scenario,
        "data" => RegionSource::Data,
        other => {
            return Err(identify_error(
                py,
                Some("region"),
                format!(
                "region: expected \"scenario\", \"data\" or a mapping of bounds, got \"{other}\""
            ),
            ))
        }
    };
    let model_text = scenario.text.clone();
    let sc = scenario.inner.clone();
    let (n, m) = (sc.problem.model.a().nrows(), sc.problem.model.b().ncols());
    let settings: IdentifySettings = serde_json::from_str(settings_json).map_err(|e| {
        // The settings are keyword arguments, not a JSON document the user wrote: no
        // "at line 1 column 6".
        let text = e.to_string();
        let text = text.split(" at line ").next().unwrap_or(&text).to_string();
        identify_error(py, None, format!("settings: {text}"))
    })?;
    let region = match region {
        None => None,
        Some((sl, su, il, iu)) => {
            let bx = |key: &str, lo: Vec<f64>, hi: Vec<f64>, len: usize| {
                if lo.len() != len || hi.len() != len {
                    return Err(identify_error(
                        py,
                        Some(key),
                        format!(
                            "{key}: expected {len} lower and upper bounds, found {} and {}",
                            lo.len(),
                            hi.len()
                        ),
                    ));
                }
                dsmpc::sets::BoxSet::new(DVector::from_vec(lo), DVector::from_vec(hi))
                    .map_err(|e| identify_error(py, Some(key), format!("{key}: {e}")))
            };
            Some((
                bx("region.states", sl, su, n)?,
                bx("region.inputs", il, iu, m)?,
            ))
        }
    };
    let text = csv_text.to_string();
    let result = py.detach(move || {
        in_pool(move || {
            let data = dsmpc::sim::read_identification_csv(&text, n, m, n + m + 2)
                .map_err(|e| e.to_string())?;
            let (a, b) = (sc.problem.model.a(), sc.problem.model.b());
            // The same rule as `dsmpc identify` (the scenario's from_mismatch region by default).
            let (states, inputs) = match region {
                Some((s, i)) => (
                    Some((s, "given".to_string())),
                    Some((i, "given".to_string())),
                ),
                None => (None, None),
            };
            let (region, region_text) =
                identification_region(&sc, source, states, inputs, &data, &settings)
                    .map_err(|e| error_chain(&e))?;
            let id = dsmpc::identify::identify(a, b, &data, &settings, region.as_ref())
                .map_err(|e| error_chain(&e))?;
            let fragment = fragment_toml(
                &id,
                &FragmentSource {
                    data: data_name.to_string(),
                    scenario: sc.name.clone(),
                    region: region_text,
                },
            );
            let json = serde_json::to_string_pretty(&id.report).map_err(|e| e.to_string())?;
            // The model scenario with its [uncertainty] replaced; it must load, as the command
            // line's --merged checks.
            let merged = if want_merged {
                let merged = merge_fragment(&model_text, &fragment).map_err(|e| error_chain(&e))?;
                Scenario::from_toml_str(&merged, "the merged scenario")
                    .map_err(|e| format!("merged: the merged scenario does not load: {e}"))?;
                Some(merged)
            } else {
                None
            };
            Ok::<_, String>((json, fragment, merged))
        })
    });
    result.map_err(|msg| identify_error(py, None, msg))
}

/// An error's message followed by its causes, as the command line prints them.
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let t = c.to_string();
        if !text.ends_with(&t) {
            text.push_str(": ");
            text.push_str(&t);
        }
        cause = c.source();
    }
    text
}

/// An identification error (`dsmpc.errors.IdentifyError`).
fn identify_error(py: Python<'_>, key: Option<&str>, message: String) -> PyErr {
    dsmpc_error(py, "IdentifyError", message, key.map(String::from))
}

#[pymodule]
fn _dsmpc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScenario>()?;
    m.add_class::<PyDesign>()?;
    m.add_class::<PyController>()?;
    m.add_function(wrap_pyfunction!(load_default, m)?)?;
    m.add_function(wrap_pyfunction!(shipped_scenarios, m)?)?;
    m.add_function(wrap_pyfunction!(load_file, m)?)?;
    m.add_function(wrap_pyfunction!(load_toml, m)?)?;
    m.add_function(wrap_pyfunction!(load_dict, m)?)?;
    m.add_function(wrap_pyfunction!(design, m)?)?;
    m.add_function(wrap_pyfunction!(run_study, m)?)?;
    m.add_function(wrap_pyfunction!(merge_parts, m)?)?;
    m.add_function(wrap_pyfunction!(identify, m)?)?;
    m.add("DEFAULT_SCENARIO", dsmpc::scenario::DEFAULT_SCENARIO)?;
    m.add(
        "CONTROLLERS",
        ControllerKind::EVERY.map(|k| k.name()).to_vec(),
    )?;
    m.add(
        "CONTROLLER_LABELS",
        ControllerKind::EVERY
            .map(|k| (k.name(), k.label()))
            .into_iter()
            .collect::<std::collections::BTreeMap<_, _>>(),
    )?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

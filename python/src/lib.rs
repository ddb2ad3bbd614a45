//! Python bindings of hddp (the extension module `hddp._hddp`; the package `hddp` in
//! `python/hddp/` wraps it): the compiled robots, problems described as in problem files, the
//! three solvers, and solutions as numpy arrays.
//!
//! A problem goes through exactly the validation of `hddp solve` (`hddp::problem::file`): the
//! Python side sends the problem as a TOML document, and every error names the field, as the
//! binary's do. A solve runs without the GIL and checks for Ctrl-C before every iteration.

use hddp::problem::file::{self, Overrides, ProblemSpec, TimingName};
use hddp::solver::Solution as RustSolution;
use hddp::tasks::{Quadratic, Task, Timing};
use nalgebra::{DMatrix, DVector};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

create_exception!(
    _hddp,
    HddpError,
    PyException,
    "An error of the hddp library: its message says what was wrong and how to fix it."
);

fn error(e: impl std::fmt::Display) -> PyErr {
    HddpError::new_err(e.to_string())
}

/// `value` as a float64 array of `ndim` dimensions (any sequence, dtype or memory layout), or
/// an error naming `name` and the `expected` shape.
fn float_array<'py>(value: &Bound<'py, PyAny>, name: &str, ndim: usize, expected: &str) -> PyResult<Bound<'py, PyAny>> {
    let numpy = value.py().import("numpy")?;
    let a = numpy
        .call_method1("asarray", (value, "float64"))
        .map_err(|e| error(format!("{name}: {e}; give {expected} of numbers")))?;
    let got: usize = a.getattr("ndim")?.extract()?;
    if got != ndim {
        let shape = a.getattr("shape")?.str()?.to_string();
        return Err(error(format!("{name} has shape {shape}; give {expected}")));
    }
    Ok(a)
}

/// A robot compiled into this build (generated code): its joints, task frames and time step.
#[pyclass(frozen, module = "hddp._hddp")]
struct Robot {
    inner: hddp::robots::Robot,
}

#[pymethods]
impl Robot {
    /// The robot's name.
    #[getter]
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    /// Joint names, in the order of q, v and u.
    #[getter]
    fn joints(&self) -> Vec<&'static str> {
        self.inner.joints().to_vec()
    }

    /// The frames a reach task can use.
    #[getter]
    fn frames(&self) -> Vec<&'static str> {
        self.inner.frame_names().collect()
    }

    /// Velocity (and control) dimension nv.
    #[getter]
    fn nv(&self) -> usize {
        self.inner.nv()
    }

    /// State dimension nx = 2 nv (x = (q, v)).
    #[getter]
    fn nx(&self) -> usize {
        self.inner.nx()
    }

    /// The generated time step, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt()
    }

    /// Joint limits from the robot's URDF, by joint: a dict of arrays "lower" and "upper"
    /// (rad or m), "velocity" (rad/s or m/s) and "effort" (N m or N); infinite where the URDF
    /// gives none.
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let model = self.inner.native_model().map_err(error)?;
        let column = |f: fn(&hddp::model::JointLimits) -> f64| -> Vec<f64> {
            model.joints().iter().map(|j| f(&j.limits)).collect()
        };
        let limits = pyo3::types::PyDict::new(py);
        limits.set_item("lower", column(|l| l.lower).into_pyarray(py))?;
        limits.set_item("upper", column(|l| l.upper).into_pyarray(py))?;
        limits.set_item("velocity", column(|l| l.velocity).into_pyarray(py))?;
        limits.set_item("effort", column(|l| l.effort).into_pyarray(py))?;
        Ok(limits)
    }

    /// Reflected rotor inertia of each joint the code was generated with (kg m^2; zeros if none).
    #[getter]
    fn armature<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.armature().into_pyarray(py)
    }

    /// The torques that hold the robot still at state `x` (length nx): g(q).
    fn gravity_compensation<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = float_array(x, "x", 1, "a 1-D array (the state, length nx)")?;
        let x: PyReadonlyArray1<f64> = x.extract()?;
        let x = x.as_array().to_vec();
        let tau = self.inner.gravity_compensation(&x).map_err(error)?;
        Ok(tau.into_pyarray(py))
    }

    fn __repr__(&self) -> String {
        format!("Robot('{}', nv={}, dt={})", self.inner.name(), self.inner.nv(), self.inner.dt())
    }
}

/// Names of the robots compiled into this build.
#[pyfunction]
fn robots() -> Vec<&'static str> {
    hddp::robots::all().map(|r| r.name()).collect()
}

/// The compiled robot `name`.
#[pyfunction]
fn robot(name: &str) -> PyResult<Robot> {
    Ok(Robot { inner: hddp::robots::robot(name).map_err(error)? })
}

/// A validated problem: robot, horizon, x0, initial controls, solver, settings and the task
/// hierarchy, as a problem file describes them.
#[pyclass(module = "hddp._hddp")]
struct Problem {
    spec: ProblemSpec,
    /// Python-defined tasks, by priority index (each replaces the placeholder there).
    custom: Vec<(usize, PyTask)>,
}

/// A task written in Python: `residual(x, u)` and `jacobian(x, u)` (u is None for a final
/// cost) of a residual r, costing `weight |r|^2` (Gauss-Newton derivatives). Every
/// evaluation takes the GIL and calls Python.
struct PyTask {
    object: Py<PyAny>,
    name: String,
    timing: Timing,
    weight: f64,
    nx: usize,
    nu: usize,
}

impl PyTask {
    /// Another handle on the same Python object, for one solve.
    fn clone_ref(&self, py: Python<'_>) -> PyTask {
        PyTask { object: self.object.clone_ref(py), name: self.name.clone(), ..*self }
    }

    fn failed(&self, what: &str, e: impl std::fmt::Display) -> hddp::Error {
        hddp::Error::invalid(format!("Python task '{}'", self.name), format!("{what}: {e}"))
    }

    /// `residual(x, u)` as a vector.
    fn residual(&self, x: &[f64], u: Option<&[f64]>) -> hddp::Result<Vec<f64>> {
        Python::attach(|py| {
            let (xa, ua) = (x.to_vec().into_pyarray(py), u.map(|u| u.to_vec().into_pyarray(py)));
            let r = self.object.call_method1(py, "residual", (xa, ua)).map_err(|e| self.failed("residual", e))?;
            let r = float_array(r.bind(py), "residual", 1, "a 1-D array").map_err(|e| self.failed("residual", e))?;
            let r: PyReadonlyArray1<f64> = r.extract().map_err(|e: PyErr| self.failed("residual", e))?;
            Ok(r.as_array().to_vec())
        })
    }

    /// `jacobian(x, u)`: (dr/dx, dr/du), each (len r, n); dr/du may be None (no dependence).
    fn jacobians(
        &self,
        x: &[f64],
        u: Option<&[f64]>,
        rows: usize,
    ) -> hddp::Result<(DMatrix<f64>, Option<DMatrix<f64>>)> {
        Python::attach(|py| {
            let (xa, ua) = (x.to_vec().into_pyarray(py), u.map(|u| u.to_vec().into_pyarray(py)));
            let j = self.object.call_method1(py, "jacobian", (xa, ua)).map_err(|e| self.failed("jacobian", e))?;
            let (jx, ju): (Bound<PyAny>, Bound<PyAny>) =
                j.bind(py).extract().map_err(|e: PyErr| self.failed("jacobian (a pair (dr/dx, dr/du))", e))?;
            let matrix = |m: &Bound<PyAny>, what: &str, cols: usize| -> hddp::Result<DMatrix<f64>> {
                let a = float_array(m, what, 2, "a 2-D array").map_err(|e| self.failed("jacobian", e))?;
                let a: PyReadonlyArray2<f64> = a.extract().map_err(|e: PyErr| self.failed("jacobian", e))?;
                let a = a.as_array();
                if a.dim() != (rows, cols) {
                    return Err(
                        self.failed("jacobian", format!("{what} has shape {:?}; expected ({rows}, {cols})", a.dim()))
                    );
                }
                Ok(DMatrix::from_fn(rows, cols, |i, j| a[(i, j)]))
            };
            let jx = matrix(&jx, "dr/dx", self.nx)?;
            let ju = if ju.is_none() { None } else { Some(matrix(&ju, "dr/du", self.nu)?) };
            Ok((jx, ju))
        })
    }

    /// Adds `scale` times the Gauss-Newton model of `weight |r|^2` at (x, u) to `out`.
    fn add(&self, x: &[f64], u: Option<&[f64]>, scale: f64, out: &mut Quadratic) -> hddp::Result<()> {
        let r = DVector::from_vec(self.residual(x, u)?);
        let (jx, ju) = self.jacobians(x, u, r.len())?;
        out.add_gauss_newton(2.0 * self.weight * scale, &r, &jx, ju.as_ref());
        Ok(())
    }

    fn cost(&self, x: &[f64], u: Option<&[f64]>) -> hddp::Result<f64> {
        Ok(self.weight * self.residual(x, u)?.iter().map(|v| v * v).sum::<f64>())
    }
}

impl Task for PyTask {
    fn name(&self) -> &str {
        &self.name
    }
    fn timing(&self) -> Timing {
        self.timing
    }
    fn running_cost(&mut self, _i: usize, x: &[f64], u: &[f64]) -> hddp::Result<f64> {
        self.cost(x, Some(u))
    }
    fn add_running_derivatives(
        &mut self,
        _i: usize,
        x: &[f64],
        u: &[f64],
        scale: f64,
        out: &mut Quadratic,
    ) -> hddp::Result<()> {
        self.add(x, Some(u), scale, out)
    }
    fn final_cost(&mut self, x: &[f64]) -> hddp::Result<f64> {
        self.cost(x, None)
    }
    fn add_final_derivatives(&mut self, x: &[f64], scale: f64, out: &mut Quadratic) -> hddp::Result<()> {
        self.add(x, None, scale, out)
    }
}

#[pymethods]
impl Problem {
    /// Parses and validates a problem file's text; `max_iterations` and `threads` override its
    /// settings as `hddp solve`'s flags do.
    ///
    /// `python_tasks`: `(index, object, name, timing, weight)` for each task written in
    /// Python (see `hddp.python_task`); each replaces the file's task at that index.
    #[staticmethod]
    #[pyo3(signature = (text, max_iterations=None, threads=None, verbose=false, python_tasks=Vec::new()))]
    fn from_toml(
        text: &str,
        max_iterations: Option<usize>,
        threads: Option<usize>,
        verbose: bool,
        python_tasks: Vec<(usize, Py<PyAny>, String, String, f64)>,
    ) -> PyResult<Problem> {
        let overrides = Overrides { max_iterations, verbose, threads };
        let spec = file::parse(text).and_then(|f| f.resolve(overrides)).map_err(error)?;
        let mut custom = Vec::with_capacity(python_tasks.len());
        for (index, object, name, timing, weight) in python_tasks {
            if index >= spec.tasks.len() {
                return Err(error(format!(
                    "python task '{name}': index {index} is beyond the {} tasks",
                    spec.tasks.len()
                )));
            }
            // The timing names of problem files, by the same definition.
            let timing: TimingName =
                toml::Value::String(timing).try_into().map_err(|e| error(format!("tasks[{index}].timing: {e}")))?;
            hddp::tasks::check_weight(&format!("tasks[{index}].weight"), weight).map_err(error)?;
            let (nx, nu) = (spec.robot.nx(), spec.robot.nv());
            custom.push((index, PyTask { object, name, timing: timing.into(), weight, nx, nu }));
        }
        Ok(Problem { spec, custom })
    }

    /// The robot's name.
    #[getter]
    fn robot(&self) -> Robot {
        Robot { inner: self.spec.robot }
    }

    /// Number of steps N.
    #[getter]
    fn horizon(&self) -> usize {
        self.spec.horizon
    }

    /// "hddp", "ilqr" or "poc".
    #[getter]
    fn solver(&self) -> &'static str {
        self.spec.solver.name()
    }

    /// The problem as it is solved, every default filled in: itself a valid problem file
    /// (not for a problem with Python tasks, which a file cannot describe).
    fn to_toml(&self) -> PyResult<String> {
        if let Some((i, t)) = self.custom.first() {
            return Err(error(format!(
                "task {i} ('{}') is written in Python: a problem file cannot describe it",
                t.name
            )));
        }
        toml::to_string(&self.spec.resolved).map_err(error)
    }

    /// Solves the problem with its solver, from its initial controls or from
    /// `initial_controls` (an N x nu array). The GIL is released meanwhile; Ctrl-C stops the
    /// solve (KeyboardInterrupt) before the next iteration.
    #[pyo3(signature = (initial_controls=None))]
    fn solve(&self, py: Python<'_>, initial_controls: Option<&Bound<'_, PyAny>>) -> PyResult<Solution> {
        let (n, nu) = (self.spec.horizon, self.spec.robot.nv());
        let expected = format!("an array of shape ({n}, {nu}) (N steps x nu torques)");
        let controls = match initial_controls {
            None => None,
            Some(a) => {
                let a: PyReadonlyArray2<f64> = float_array(a, "initial_controls", 2, &expected)?.extract()?;
                let a = a.as_array();
                if a.dim() != (n, nu) {
                    return Err(error(format!("initial_controls has shape {:?}; give {expected}", a.dim())));
                }
                Some(a.outer_iter().map(|row| row.to_vec()).collect::<Vec<_>>())
            }
        };
        let spec = &self.spec;
        let custom: Vec<(usize, PyTask)> = self.custom.iter().map(|(i, t)| (*i, t.clone_ref(py))).collect();
        let mut interrupt: Option<PyErr> = None;
        let result = py.detach(|| {
            let mut proceed = || match Python::attach(|py| py.check_signals()) {
                Ok(()) => true,
                Err(e) => {
                    interrupt = Some(e);
                    false
                }
            };
            let mut tasks = spec.build_tasks()?;
            for (i, task) in custom {
                tasks[i] = Box::new(task);
            }
            spec.solve_tasks(tasks, controls, &mut proceed)
        });
        match (result, interrupt) {
            (_, Some(e)) => Err(e),
            (Ok(s), None) => Ok(Solution::new(py, &s)),
            (Err(e), None) => Err(error(e)),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Problem(robot='{}', horizon={}, solver='{}', tasks={})",
            self.spec.robot.name(),
            self.spec.horizon,
            self.spec.solver.name(),
            self.spec.tasks.len()
        )
    }
}

/// A solve's result: the trajectory, the feedback gains, the final costs and the iteration
/// log, as numpy arrays.
#[pyclass(frozen, module = "hddp._hddp")]
struct Solution {
    /// "converged", "iteration limit", "no progress" or "diverged".
    #[pyo3(get)]
    status: String,
    /// States x_0 .. x_N, shape (N + 1, nx).
    #[pyo3(get)]
    states: Py<PyArray2<f64>>,
    /// Controls u_0 .. u_{N-1}, shape (N, nu).
    #[pyo3(get)]
    controls: Py<PyArray2<f64>>,
    /// Feedback gains K_i, shape (N, nu, nx): u_i = u_bar_i - K_i (x_i - x_bar_i).
    #[pyo3(get)]
    gains: Py<PyArray3<f64>>,
    /// Final cost of every task, in priority order.
    #[pyo3(get)]
    costs: Py<PyArray1<f64>>,
    /// Task names, in priority order.
    #[pyo3(get)]
    task_names: Vec<String>,
    /// Iterations run.
    #[pyo3(get)]
    iterations: usize,
    /// Wall time of the solve, s.
    #[pyo3(get)]
    solve_time: f64,
    /// Per iteration: task costs after it, shape (iterations, K).
    #[pyo3(get)]
    log_costs: Py<PyArray2<f64>>,
    /// Per iteration: the step size of every task (0: no step), shape (iterations, K).
    #[pyo3(get)]
    log_steps: Py<PyArray2<f64>>,
    /// Per iteration: the Levenberg parameter of every task, shape (iterations, K).
    #[pyo3(get)]
    log_lambda: Py<PyArray2<f64>>,
    /// Per iteration: whether the step was accepted, shape (iterations,).
    #[pyo3(get)]
    log_accepted: Py<PyArray1<bool>>,
}

fn rows(v: &[DVector<f64>]) -> Array2<f64> {
    let cols = v.first().map_or(0, |x| x.len());
    Array2::from_shape_fn((v.len(), cols), |(i, j)| v[i][j])
}

fn table(log: &RustSolution, field: impl Fn(&hddp::solver::IterationLog) -> &[f64]) -> Array2<f64> {
    let k = log.costs.len();
    Array2::from_shape_fn((log.log.len(), k), |(i, j)| field(&log.log[i])[j])
}

impl Solution {
    fn new(py: Python<'_>, s: &RustSolution) -> Solution {
        let (nu, nx) = s.gains.first().map_or((0, 0), |g| g.shape());
        let gains = Array3::from_shape_fn((s.gains.len(), nu, nx), |(i, r, c)| s.gains[i][(r, c)]);
        Solution {
            status: s.status.to_string(),
            states: rows(&s.trajectory.states).into_pyarray(py).unbind(),
            controls: rows(&s.trajectory.controls).into_pyarray(py).unbind(),
            gains: gains.into_pyarray(py).unbind(),
            costs: Array1::from_vec(s.costs.clone()).into_pyarray(py).unbind(),
            task_names: s.task_names.clone(),
            iterations: s.iterations,
            solve_time: s.solve_time.as_secs_f64(),
            log_costs: table(s, |e| &e.costs).into_pyarray(py).unbind(),
            log_steps: table(s, |e| &e.steps).into_pyarray(py).unbind(),
            log_lambda: table(s, |e| &e.lambda).into_pyarray(py).unbind(),
            log_accepted: Array1::from_iter(s.log.iter().map(|e| e.accepted)).into_pyarray(py).unbind(),
        }
    }
}

#[pymethods]
impl Solution {
    fn __repr__(&self) -> String {
        format!("Solution(status='{}', iterations={}, tasks={:?})", self.status, self.iterations, self.task_names)
    }
}

/// The extension module.
#[pymodule]
fn _hddp(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("HddpError", m.py().get_type::<HddpError>())?;
    m.add_class::<Robot>()?;
    m.add_class::<Problem>()?;
    m.add_class::<Solution>()?;
    m.add_function(wrap_pyfunction!(robots, m)?)?;
    m.add_function(wrap_pyfunction!(robot, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

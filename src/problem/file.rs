//! Problem files: a TOML description of one prioritized optimal-control problem on a compiled
//! robot (what `hddp solve` reads), its parsing, its validation (once, by the library's own
//! constructors, with errors that name the field), and the [`Problem`] and solve built from it.
//!
//! # Format
//!
//! ```toml
//! robot = "coman"                # a generated robot (`hddp robots` lists them); required
//! horizon = 50                   # N, the number of steps, 1..=100000; required
//! dt = 0.005                     # optional, s; if given, must equal the robot's generated dt
//! x0 = [0.0, 0.0]                # optional: 2 nv finite numbers (q then v); default zeros
//! initial_controls = "gravity"   # "gravity" (gravity compensation at x0, the default)
//!                                # or a list of nv torques applied at every step
//! solver = "hddp"                # "hddp" (default, strict priorities), "ilqr" (every task
//!                                # summed, with its own weight, into one weighted cost) or
//!                                # "poc" (dense prioritized optimal control)
//! torque_limits = "urdf"         # optional: |u_j| <= limit_j at every step, hard at every
//!                                # priority level (HDDP only): "urdf" (the effort limits of the
//!                                # robot's URDF) or nv numbers > 0 (N m or N); default none
//! limits = "urdf"                # optional: the robot's physical limits in one switch, HDDP
//!                                # only: torque_limits = "urdf" and a joint_limits task (position
//!                                # and velocity limits) above the tasks below; not with either
//!
//! [settings]                     # optional, any subset; defaults are the library's
//! max_iterations = 500           # 1..=100000
//! # tol_abs, tol_rel, rank_tol, lambda_init, lambda_min, mu_init, reg_min, reg_max, reg_factor,
//! # step_beta, step_min, armijo, state_bound, corrections, hold_satisfied, hold_level,
//! # restore_level, retry_level, use_slack, release_floor, release_clamps, gradient_in_range,
//! # lock_final_state, lock_iterations, final_pull, pull_early, pull_interpolated,
//! # pull_descent, lagrangian_curvature, euler_structure, threads: see hddp::solver::Settings
//! line_search = "auto"           # "auto" (default), "joint" or "sequential"
//!
//! [[tasks]]                      # one table per task, highest priority first; at least one
//! kind = "reach"                 # squared distance of a frame origin to a target point
//! frame = "l_wrist"              # a task frame the robot was generated with
//! target = [0.30, 0.10, 0.35]    # m, world frame
//! timing = "final"               # "final" (default), "running" or "both"
//! weight = 1.0                   # finite and > 0; default 1
//!
//! [[tasks]]
//! kind = "effort"                # w |u - u_ref|^2 at every step
//! weight = 1e-3                  # default 1
//! reference = "gravity"          # optional: "gravity" (g(x0)) or nv numbers; default zeros
//!
//! [[tasks]]
//! kind = "posture"               # sum_j w_j (x_j - ref_j)^2
//! reference = "x0"               # "x0" or 2 nv numbers; required
//! weights = [1.0, 0.0]           # 2 nv numbers >= 0, not all zero; required
//! timing = "final"               # as for reach
//!
//! [[tasks]]
//! kind = "final_velocity"        # w |v_N|^2: end the motion at rest
//! weight = 1.0
//!
//! [[tasks]]
//! kind = "joint_limits"          # w sum_j hinge(x_j)^2: zero inside the URDF's joint limits,
//! weight = 1.0                   # quadratic outside (C1); usually the first task
//! velocity = false               # also the velocity limits |v_j| <= velocity_j; default false
//! margin = 0.0                   # start the hinge this far inside (rad, rad/s); default 0
//! timing = "both"                # as for reach; default "both"
//!
//! [[tasks]]
//! kind = "weighted"              # one priority level: the sum of its terms, each with its weight
//! name = "posture and effort"    # optional; default "weighted sum"
//! terms = [                      # tasks as above (not weighted sums themselves)
//!   { kind = "final_velocity", weight = 1.0 },
//!   { kind = "effort", weight = 1e-3 },
//! ]
//! ```
//!
//! Every field is checked before anything is solved: unknown fields, unknown names, missing
//! fields, wrong lengths, NaN or infinite numbers and out-of-range values are reported as one
//! line naming the field (`tasks[2].target`, counting tasks from 0) and saying what is accepted.
//! TOML integers are accepted where numbers are expected.

use super::Problem;
use crate::error::check_vector;
use crate::robots::{self, Robot, RobotDynamics};
use crate::solver::{dense_poc_memory_gib, DensePoc, Hddp, Ilqr, Settings, Solution, DENSE_POC_MAX_MEMORY_GIB};
use crate::tasks::{check_weight, Effort, FrameReach, JointLimits, StatePosture, Task, Timing, WeightedSum};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::Range;

/// The longest horizon accepted (the solvers store a few `nx x nx` matrices per step and task).
pub const MAX_HORIZON: usize = 100_000;
/// The largest iteration limit accepted (the solvers reserve their log up front).
pub const MAX_ITERATIONS: usize = 100_000;

/// What is wrong with a problem file, and where: `at` is a field path (`tasks[2].target`) or,
/// for a TOML syntax error, a position.
#[derive(Clone, Debug, PartialEq)]
pub struct SpecError {
    /// The field path or position.
    pub at: String,
    /// What is wrong and what is accepted (one line).
    pub message: String,
}

impl SpecError {
    fn new(at: impl Into<String>, message: impl Into<String>) -> Self {
        SpecError { at: at.into(), message: one_line(&message.into()) }
    }

    /// A library error about field `at`: its own message, without the library's field name;
    /// a non-finite entry is located by its index (`x0[11]`).
    fn library(at: impl Into<String>, e: crate::Error) -> Self {
        let at = at.into();
        match e {
            crate::Error::Invalid { message, .. } => SpecError::new(at, message),
            crate::Error::NonFinite { index, value, .. } => {
                SpecError::new(format!("{at}[{index}]"), format!("{value}; every entry must be finite"))
            }
            other => SpecError::new(at, other.to_string()),
        }
    }
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.at, self.message)
    }
}

fn one_line(s: &str) -> String {
    s.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join("; ")
}

/// Which solver runs the problem.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SolverKind {
    /// Hierarchical DDP (strict priorities).
    #[default]
    Hddp,
    /// Weighted iLQR: the tasks summed, each with its own weight, into one cost.
    Ilqr,
    /// Dense prioritized optimal control.
    Poc,
}

impl SolverKind {
    /// The name used in files.
    pub fn name(self) -> &'static str {
        match self {
            SolverKind::Hddp => "hddp",
            SolverKind::Ilqr => "ilqr",
            SolverKind::Poc => "poc",
        }
    }
}

/// The kinds of task a file can describe.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
    /// [`FrameReach`].
    Reach,
    /// [`Effort`].
    Effort,
    /// [`StatePosture`].
    Posture,
    /// [`StatePosture::final_velocity`].
    FinalVelocity,
    /// [`JointLimits`] from the robot's URDF.
    JointLimits,
    /// [`WeightedSum`] of other tasks (each with its own weight): one priority level.
    Weighted,
}

impl TaskKind {
    fn name(self) -> &'static str {
        match self {
            TaskKind::Reach => "reach",
            TaskKind::Effort => "effort",
            TaskKind::Posture => "posture",
            TaskKind::FinalVelocity => "final_velocity",
            TaskKind::JointLimits => "joint_limits",
            TaskKind::Weighted => "weighted",
        }
    }

    /// The fields a task of this kind takes, besides `kind`.
    fn fields(self) -> &'static [&'static str] {
        match self {
            TaskKind::Reach => &["frame", "target", "timing", "weight"],
            TaskKind::Effort => &["weight", "reference"],
            TaskKind::Posture => &["reference", "weights", "timing"],
            TaskKind::FinalVelocity => &["weight"],
            TaskKind::JointLimits => &["weight", "velocity", "margin", "timing"],
            TaskKind::Weighted => &["name", "terms"],
        }
    }
}

/// When a task's cost applies, as written in files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TimingName {
    /// At the final state only.
    Final,
    /// At every step.
    Running,
    /// Both.
    Both,
}

impl From<TimingName> for Timing {
    fn from(t: TimingName) -> Timing {
        match t {
            TimingName::Final => Timing::Final,
            TimingName::Running => Timing::Running,
            TimingName::Both => Timing::Both,
        }
    }
}

/// A field that takes either a name (`"gravity"`, `"x0"`) or a list of numbers.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    /// A name in quotes.
    Named(String),
    /// Numbers.
    List(Vec<f64>),
}

impl<'de> Deserialize<'de> for Values {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = Values;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a name in quotes or a list of numbers")
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<Values, E> {
                Ok(Values::Named(s.to_string()))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Values, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = seq.next_element::<f64>()? {
                    v.push(x);
                }
                Ok(Values::List(v))
            }
        }
        d.deserialize_any(Visitor)
    }
}

impl Serialize for Values {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Values::Named(n) => s.serialize_str(n),
            Values::List(v) => v.serialize(s),
        }
    }
}

/// One `[[tasks]]` table as written.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)]
pub struct TaskFile {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kind: Option<TaskKind>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing: Option<TimingName>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weight: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<Values>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub terms: Option<Vec<TaskFile>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub velocity: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub margin: Option<f64>,
}

impl TaskFile {
    /// The fields given, by name.
    fn given(&self) -> Vec<&'static str> {
        let mut g = Vec::new();
        for (name, present) in [
            ("frame", self.frame.is_some()),
            ("target", self.target.is_some()),
            ("timing", self.timing.is_some()),
            ("weight", self.weight.is_some()),
            ("reference", self.reference.is_some()),
            ("weights", self.weights.is_some()),
            ("name", self.name.is_some()),
            ("terms", self.terms.is_some()),
            ("velocity", self.velocity.is_some()),
            ("margin", self.margin.is_some()),
        ] {
            if present {
                g.push(name);
            }
        }
        g
    }
}

/// A problem file as written. Every field is optional here so that a missing one gets a
/// message of its own; [`ProblemFile::resolve`] checks them all.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)]
pub struct ProblemFile {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub horizon: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x0: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_controls: Option<Values>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solver: Option<SolverKind>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torque_limits: Option<Values>,
    /// `"urdf"`: the robot's physical limits in one switch ([`ProblemFile::resolve`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limits: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    /// Any subset of the solver settings; the others keep the library's defaults.
    pub settings: Option<Settings>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tasks: Option<Vec<TaskFile>>,
}

/// Command-line settings that take precedence over the file's.
#[derive(Clone, Copy, Debug, Default)]
pub struct Overrides {
    /// Replaces `settings.max_iterations`.
    pub max_iterations: Option<usize>,
    /// Sets [`Settings::verbose`].
    pub verbose: bool,
    /// Replaces `settings.threads`.
    pub threads: Option<usize>,
}

/// A validated task, numbers resolved.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskSpec {
    /// [`FrameReach`] of a robot frame.
    Reach {
        /// Task frame.
        frame: String,
        /// Target point, m.
        target: [f64; 3],
        /// When the cost applies.
        timing: Timing,
        /// Weight.
        weight: f64,
    },
    /// [`Effort`], about `reference` (zeros when `None`).
    Effort {
        /// Weight.
        weight: f64,
        /// Reference torques.
        reference: Option<Vec<f64>>,
    },
    /// [`StatePosture`].
    Posture {
        /// Reference state.
        reference: Vec<f64>,
        /// One weight per state coordinate.
        weights: Vec<f64>,
        /// When the cost applies.
        timing: Timing,
    },
    /// [`StatePosture::final_velocity`].
    FinalVelocity {
        /// Weight.
        weight: f64,
    },
    /// [`JointLimits::from_model`] on the robot's URDF.
    JointLimits {
        /// Weight.
        weight: f64,
        /// Whether the velocity limits count too.
        velocity: bool,
        /// How far inside the limits the hinge starts (rad, rad/s).
        margin: f64,
        /// When the cost applies.
        timing: Timing,
    },
    /// [`WeightedSum`] of its terms, each with its own weight.
    Weighted {
        /// The name the solution reports.
        name: String,
        /// The terms (none of them a weighted sum itself).
        terms: Vec<TaskSpec>,
    },
}

/// A validated problem file: everything needed to build the problem and solve it.
#[derive(Clone, Debug)]
pub struct ProblemSpec {
    /// The compiled robot.
    pub robot: Robot,
    /// Number of steps.
    pub horizon: usize,
    /// Initial state.
    pub x0: Vec<f64>,
    /// Initial control, applied at every step.
    pub initial_controls: Vec<f64>,
    /// The solver.
    pub solver: SolverKind,
    /// Symmetric control limits `|u_j| <= torque_limits[j]`, if any.
    pub torque_limits: Option<Vec<f64>>,
    /// Solver settings (file, then command line).
    pub settings: Settings,
    /// The tasks in priority order.
    pub tasks: Vec<TaskSpec>,
    /// The problem as solved, every default filled in: itself a valid problem file.
    pub resolved: ProblemFile,
}

/// Parses `text` (TOML) into the file structure: syntax errors, unknown fields and values of
/// the wrong type, each located.
pub fn parse(text: &str) -> Result<ProblemFile, SpecError> {
    let tree = toml::de::DeTable::parse(text).map_err(|e| {
        let at = e.span().map(|s| position(text, s.start)).unwrap_or_else(|| "file".to_string());
        SpecError::new(at, format!("invalid TOML: {}", e.message()))
    })?;
    toml::from_str::<ProblemFile>(text).map_err(|e| match e.span() {
        Some(span) => {
            let path = path_at(tree.get_ref(), &span);
            let at = if path.is_empty() {
                position(text, span.start)
            } else {
                format!("{path} ({})", position(text, span.start))
            };
            SpecError::new(at, e.message())
        }
        None => SpecError::new("file", e.message()),
    })
}

/// `line L, column C` of byte offset `offset`.
fn position(text: &str, offset: usize) -> String {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    format!("line {line}, column {column}")
}

fn contains(outer: &Range<usize>, inner: &Range<usize>) -> bool {
    outer.start <= inner.start && inner.end <= outer.end
}

/// The path (`tasks[2].target`) of the deepest key or value whose span holds `span`. The
/// whole tree is searched: the span of a `[table]` or `[[array]]` covers its header only.
fn path_at(root: &toml::de::DeTable<'_>, span: &Range<usize>) -> String {
    fn value(v: &toml::Spanned<toml::de::DeValue<'_>>, span: &Range<usize>, path: String) -> Option<String> {
        let inner = match v.get_ref() {
            toml::de::DeValue::Table(t) => table(t, span, &path),
            toml::de::DeValue::Array(items) => {
                items.iter().enumerate().find_map(|(i, item)| value(item, span, format!("{path}[{i}]")))
            }
            _ => None,
        };
        inner.or_else(|| contains(&v.span(), span).then_some(path))
    }
    fn table(t: &toml::de::DeTable<'_>, span: &Range<usize>, path: &str) -> Option<String> {
        t.iter().find_map(|(k, v)| {
            let here = if path.is_empty() { k.get_ref().to_string() } else { format!("{path}.{}", k.get_ref()) };
            if contains(&k.span(), span) {
                Some(here)
            } else {
                value(v, span, here)
            }
        })
    }
    table(root, span, "").unwrap_or_default()
}

/// Checks that `v` has `len` finite entries (the library's [`check_vector`]); `what` says
/// what they are.
fn check_list(at: &str, v: &[f64], len: usize, what: &str) -> Result<(), SpecError> {
    check_vector(at, v, len).map_err(|e| match e {
        crate::Error::Dimension { got, .. } => SpecError::new(at, format!("{got} numbers; give {len}: {what}")),
        other => SpecError::library(at, other),
    })
}

fn missing(at: &str, what: &str) -> SpecError {
    SpecError::new(at, format!("missing; {what}"))
}

impl ProblemFile {
    /// Checks every field and resolves defaults, names and gravity compensation.
    pub fn resolve(&self, overrides: Overrides) -> Result<ProblemSpec, SpecError> {
        let names: Vec<&str> = robots::all().map(|r| r.name()).collect();
        let robot_name = self.robot.as_deref().ok_or_else(|| {
            missing("robot", &format!("give a generated robot ({}; `hddp robots` lists them)", names.join(", ")))
        })?;
        let robot = robots::robot(robot_name).map_err(|e| SpecError::library("robot", e))?;
        let (nv, nx) = (robot.nv(), robot.nx());

        let horizon = self.horizon.ok_or_else(|| missing("horizon", "give the number of steps N >= 1"))?;
        if horizon == 0 || horizon > MAX_HORIZON {
            return Err(SpecError::new("horizon", format!("{horizon}; N must be in 1..={MAX_HORIZON}")));
        }

        if let Some(dt) = self.dt {
            if !(dt > 0.0 && dt.is_finite()) {
                return Err(SpecError::new(
                    "dt",
                    format!(
                        "{dt}; the time step must be finite and > 0 s (robot '{}' was generated with dt = {} s)",
                        robot.name(),
                        robot.dt()
                    ),
                ));
            }
            if (dt - robot.dt()).abs() > 1e-12 * robot.dt() {
                return Err(SpecError::new(
                    "dt",
                    format!(
                        "{dt} s, but robot '{name}' was generated with dt = {} s; omit dt or set it to {}, or regenerate the robot with scripts/codegen generate {name} --dt {dt} and rebuild",
                        robot.dt(),
                        robot.dt(),
                        name = robot.name(),
                    ),
                ));
            }
        }

        let x0 = match &self.x0 {
            Some(x0) => {
                check_list("x0", x0, nx, &format!("2 nv = {nx} for robot '{}' (q then v)", robot.name()))?;
                x0.clone()
            }
            None => vec![0.0; nx],
        };
        let gravity = || robot.gravity_compensation(&x0);

        let initial = self.initial_controls.clone().unwrap_or_else(|| Values::Named("gravity".into()));
        let initial_controls = match &initial {
            Values::Named(n) if n == "gravity" => gravity().map_err(|e| SpecError::library("initial_controls", e))?,
            Values::List(u) => {
                check_list("initial_controls", u, nv, &format!("nv = {nv} torques for robot '{}'", robot.name()))?;
                u.clone()
            }
            Values::Named(n) => {
                return Err(SpecError::new(
                    "initial_controls",
                    format!("'{n}'; give \"gravity\" (gravity compensation at x0) or a list of nv = {nv} torques"),
                ))
            }
        };

        let solver = self.solver.unwrap_or_default();
        let urdf_limits = self.urdf_limits()?;
        let torque_limits = match urdf_limits {
            true => self.effort_limits(robot, solver, "limits")?,
            false => self.torque_limits(robot, solver)?,
        };

        let settings = self.settings(overrides)?;

        let files = self.tasks.as_deref().unwrap_or_default();
        if files.is_empty() {
            return Err(SpecError::new("tasks", "no task; give at least one [[tasks]] table, highest priority first"));
        }
        let mut tasks = Vec::with_capacity(files.len() + 1);
        let mut resolved_tasks = Vec::with_capacity(files.len() + 1);
        if urdf_limits {
            let first = TaskFile { kind: Some(TaskKind::JointLimits), velocity: Some(true), ..TaskFile::default() };
            let (spec, resolved) = resolve_task(robot, &x0, &gravity, "limits", &first, true)?;
            tasks.push(spec);
            resolved_tasks.push(resolved);
        }
        for (i, t) in files.iter().enumerate() {
            let (spec, resolved) = resolve_task(robot, &x0, &gravity, &format!("tasks[{i}]"), t, true)?;
            tasks.push(spec);
            resolved_tasks.push(resolved);
        }

        if solver == SolverKind::Poc {
            let gib = dense_poc_memory_gib(nv, horizon, files.len());
            if gib > DENSE_POC_MAX_MEMORY_GIB {
                return Err(SpecError::new(
                    "solver",
                    format!("\"poc\" would need about {gib:.0} GiB for N = {horizon} and nu = {nv} (it grows as (nu N)^2, limit {DENSE_POC_MAX_MEMORY_GIB} GiB); use \"hddp\" or a shorter horizon"),
                ));
            }
        }

        let resolved = ProblemFile {
            robot: Some(robot.name().to_string()),
            horizon: Some(horizon),
            dt: Some(robot.dt()),
            x0: Some(x0.clone()),
            initial_controls: Some(initial),
            solver: Some(solver),
            torque_limits: torque_limits.clone().map(Values::List),
            limits: None,
            settings: Some(settings.clone()),
            tasks: Some(resolved_tasks),
        };
        Ok(ProblemSpec { robot, horizon, x0, initial_controls, solver, torque_limits, settings, tasks, resolved })
    }

    /// `limits = "urdf"`: the robot's URDF limits in one switch, the physical variant of
    /// `hddp reproduce --limits`: every torque within its effort limit (as
    /// `torque_limits = "urdf"`) and the position and velocity limits as a first task (a
    /// `joint_limits` task with `velocity = true`; a joint without a velocity limit keeps
    /// its speed free) above the file's tasks. With them the physical tests converge 0.7%,
    /// 5.9% and 0.7% above their references' efforts in 191-337 iterations; the position
    /// limits alone (`torque_limits = "urdf"` and a `joint_limits` task with its defaults,
    /// `reproduce --limits --positions-only`) converge within 1.7% in 81-100 iterations,
    /// but with speeds up to 29 rad/s against the URDF's 4 (docs/results.md, "Velocity
    /// limits"). `false` without the field.
    fn urdf_limits(&self) -> Result<bool, SpecError> {
        match self.limits.as_deref() {
            None => Ok(false),
            Some("urdf") => {
                if self.torque_limits.is_some() {
                    return Err(SpecError::new(
                        "limits",
                        "\"urdf\" sets the torque limits too; give either limits or torque_limits",
                    ));
                }
                let tasks = self.tasks.as_deref().unwrap_or_default();
                if let Some(i) = tasks.iter().position(|t| t.kind == Some(TaskKind::JointLimits)) {
                    return Err(SpecError::new(
                        "limits",
                        format!("\"urdf\" puts the joint limits first, and tasks[{i}] is a joint_limits task too; remove one of them"),
                    ));
                }
                Ok(true)
            }
            Some(other) => Err(SpecError::new(
                "limits",
                format!("'{other}'; give \"urdf\" (the robot's effort, position and velocity limits), or torque_limits and a joint_limits task"),
            )),
        }
    }

    /// Every joint's URDF effort limit (which must be given), for the field `at`; only HDDP
    /// takes control bounds.
    fn effort_limits(&self, robot: Robot, solver: SolverKind, at: &str) -> Result<Option<Vec<f64>>, SpecError> {
        let (nv, name) = (robot.nv(), robot.name());
        let model = robot.native_model().map_err(|e| SpecError::library(at, e))?;
        let instead = match at {
            "limits" => {
                format!("drop limits and give torque_limits as a list of nv = {nv} numbers (and a joint_limits task)")
            }
            _ => format!("or give torque_limits as a list of nv = {nv} numbers"),
        };
        let bounds = super::ControlBounds::from_effort_limits(&model)
            .map_err(|e| SpecError::new(at, format!("\"urdf\", but robot '{name}': {e}; {instead}")))?;
        Self::hddp_only(solver, at)?;
        Ok(Some(bounds.upper.as_slice().to_vec()))
    }

    /// Control bounds are HDDP's alone.
    fn hddp_only(solver: SolverKind, at: &str) -> Result<(), SpecError> {
        if solver != SolverKind::Hddp {
            // `limits` always adds a task, so the one-task remark is for torque_limits alone.
            let hint = if at == "limits" { "" } else { " (with one task it is a box-constrained iLQR)" };
            return Err(SpecError::new(
                at,
                format!("given with solver = \"{}\"; only \"hddp\" takes control bounds{hint}", solver.name()),
            ));
        }
        Ok(())
    }

    /// `torque_limits`: "urdf" (every joint's URDF effort limit, which must be given) or nv
    /// positive numbers; only HDDP takes them.
    fn torque_limits(&self, robot: Robot, solver: SolverKind) -> Result<Option<Vec<f64>>, SpecError> {
        let Some(values) = &self.torque_limits else {
            return Ok(None);
        };
        let (nv, name) = (robot.nv(), robot.name());
        let limits = match values {
            Values::Named(n) if n == "urdf" => return self.effort_limits(robot, solver, "torque_limits"),
            Values::List(l) => {
                check_list("torque_limits", l, nv, &format!("nv = {nv} limits (N m) for robot '{name}'"))?;
                if let Some(j) = l.iter().position(|&v| !(v > 0.0)) {
                    return Err(SpecError::new(
                        "torque_limits",
                        format!("{} for joint {j}; every limit must be > 0 (the bounds are -limit..limit)", l[j]),
                    ));
                }
                l.clone()
            }
            Values::Named(n) => {
                return Err(SpecError::new(
                    "torque_limits",
                    format!("'{n}'; give \"urdf\" (the URDF's effort limits) or a list of nv = {nv} numbers > 0"),
                ))
            }
        };
        Self::hddp_only(solver, "torque_limits")?;
        Ok(Some(limits))
    }

    /// The library's defaults, the file's `[settings]`, then the command line, validated by
    /// the library.
    fn settings(&self, overrides: Overrides) -> Result<Settings, SpecError> {
        let mut s = self.settings.clone().unwrap_or_default();
        s.verbose = overrides.verbose;
        if s.max_iterations > MAX_ITERATIONS {
            return Err(SpecError::new(
                "settings.max_iterations",
                format!("{}; at most {MAX_ITERATIONS}", s.max_iterations),
            ));
        }
        if let Some(n) = overrides.max_iterations {
            if n == 0 || n > MAX_ITERATIONS {
                return Err(SpecError::new("--max-iterations", format!("{n}; give 1..={MAX_ITERATIONS}")));
            }
            s.max_iterations = n;
        }
        if let Some(t) = overrides.threads {
            s.threads = t;
        }
        s.validate().map_err(|e| match e {
            // A value from the command line is named as the flag that gave it.
            crate::Error::Invalid { what, message } if what == "threads" && overrides.threads.is_some() => {
                SpecError::new("--threads", message)
            }
            crate::Error::Invalid { what, message } => SpecError::new(format!("settings.{what}"), message),
            other => SpecError::new("settings", other.to_string()),
        })?;
        Ok(s)
    }
}

/// Checks task `i` and resolves it: the spec to build, and the task as solved (defaults filled in).
fn resolve_task(
    robot: Robot,
    x0: &[f64],
    gravity: &dyn Fn() -> crate::Result<Vec<f64>>,
    path: &str,
    t: &TaskFile,
    top: bool,
) -> Result<(TaskSpec, TaskFile), SpecError> {
    let at = |field: &str| format!("{path}.{field}");
    let (nv, nx) = (robot.nv(), robot.nx());
    let kind = t.kind.ok_or_else(|| {
        missing(
            &at("kind"),
            "give one of \"reach\", \"effort\", \"posture\", \"final_velocity\", \"joint_limits\", \"weighted\"",
        )
    })?;
    if let Some(extra) = t.given().into_iter().find(|f| !kind.fields().contains(f)) {
        return Err(SpecError::new(
            at(extra),
            format!(
                "not a field of {} {} task (it takes kind, {})",
                if kind == TaskKind::Effort { "an" } else { "a" },
                kind.name(),
                kind.fields().join(", ")
            ),
        ));
    }
    let weight = || -> Result<f64, SpecError> {
        let w = t.weight.unwrap_or(1.0);
        check_weight("weight", w).map_err(|e| SpecError::library(at("weight"), e))?;
        Ok(w)
    };
    let timing = t.timing.unwrap_or(TimingName::Final);
    let mut resolved = TaskFile { kind: Some(kind), ..TaskFile::default() };
    let spec = match kind {
        TaskKind::Reach => {
            let frame = t.frame.as_deref().ok_or_else(|| {
                missing(
                    &at("frame"),
                    &format!(
                        "give a task frame of robot '{}' ({})",
                        robot.name(),
                        robot.frame_names().collect::<Vec<_>>().join(", ")
                    ),
                )
            })?;
            robot.frame(frame).map_err(|e| SpecError::library(at("frame"), e))?;
            let target = t
                .target
                .as_deref()
                .ok_or_else(|| missing(&at("target"), "give the target point [x, y, z] in m (world frame)"))?;
            check_list(&at("target"), target, 3, "the target point [x, y, z] in m (world frame)")?;
            let weight = weight()?;
            resolved.frame = Some(frame.to_string());
            resolved.target = Some(target.to_vec());
            resolved.timing = Some(timing);
            resolved.weight = Some(weight);
            TaskSpec::Reach {
                frame: frame.to_string(),
                target: [target[0], target[1], target[2]],
                timing: timing.into(),
                weight,
            }
        }
        TaskKind::Effort => {
            let weight = weight()?;
            let reference = match &t.reference {
                None => None,
                Some(Values::Named(n)) if n == "gravity" => {
                    Some(gravity().map_err(|e| SpecError::library(at("reference"), e))?)
                }
                Some(Values::List(u)) => {
                    check_list(&at("reference"), u, nv, &format!("nv = {nv} torques for robot '{}'", robot.name()))?;
                    Some(u.clone())
                }
                Some(Values::Named(n)) => {
                    return Err(SpecError::new(
                        at("reference"),
                        format!("'{n}'; give \"gravity\" (gravity compensation at x0) or a list of nv = {nv} torques"),
                    ))
                }
            };
            resolved.weight = Some(weight);
            resolved.reference = t.reference.clone();
            TaskSpec::Effort { weight, reference }
        }
        TaskKind::Posture => {
            let reference = match &t.reference {
                None => {
                    return Err(missing(
                        &at("reference"),
                        &format!("give \"x0\" or a list of 2 nv = {nx} numbers (q then v)"),
                    ))
                }
                Some(Values::Named(n)) if n == "x0" => x0.to_vec(),
                Some(Values::List(r)) => {
                    check_list(
                        &at("reference"),
                        r,
                        nx,
                        &format!("2 nv = {nx} for robot '{}' (q then v)", robot.name()),
                    )?;
                    r.clone()
                }
                Some(Values::Named(n)) => {
                    return Err(SpecError::new(
                        at("reference"),
                        format!("'{n}'; give \"x0\" or a list of 2 nv = {nx} numbers (q then v)"),
                    ))
                }
            };
            let weights = t.weights.as_deref().ok_or_else(|| {
                missing(&at("weights"), &format!("give 2 nv = {nx} weights >= 0 (q then v), not all zero"))
            })?;
            check_list(
                &at("weights"),
                weights,
                nx,
                &format!("one weight >= 0 per state coordinate, 2 nv = {nx} (q then v)"),
            )?;
            resolved.reference = t.reference.clone();
            resolved.weights = Some(weights.to_vec());
            resolved.timing = Some(timing);
            TaskSpec::Posture { reference, weights: weights.to_vec(), timing: timing.into() }
        }
        TaskKind::FinalVelocity => {
            let weight = weight()?;
            resolved.weight = Some(weight);
            TaskSpec::FinalVelocity { weight }
        }
        TaskKind::JointLimits => {
            let weight = weight()?;
            let velocity = t.velocity.unwrap_or(false);
            let margin = t.margin.unwrap_or(0.0);
            let timing = t.timing.unwrap_or(TimingName::Both);
            resolved.weight = Some(weight);
            resolved.velocity = Some(velocity);
            resolved.margin = Some(margin);
            resolved.timing = Some(timing);
            TaskSpec::JointLimits { weight, velocity, margin, timing: timing.into() }
        }
        TaskKind::Weighted => {
            if !top {
                return Err(SpecError::new(
                    at("kind"),
                    "a term of a weighted sum cannot be a weighted sum; list its terms here instead",
                ));
            }
            let terms = match t.terms.as_deref() {
                Some(terms) if !terms.is_empty() => terms,
                _ => {
                    return Err(missing(
                        &at("terms"),
                        "give a list of tasks, e.g. terms = [{ kind = \"effort\", weight = 1e-3 }]",
                    ))
                }
            };
            let name = t.name.clone().unwrap_or_else(|| "weighted sum".to_string());
            let (mut specs, mut files) = (Vec::with_capacity(terms.len()), Vec::with_capacity(terms.len()));
            for (j, term) in terms.iter().enumerate() {
                let (spec, file) = resolve_task(robot, x0, gravity, &at(&format!("terms[{j}]")), term, false)?;
                specs.push(spec);
                files.push(file);
            }
            resolved.name = Some(name.clone());
            resolved.terms = Some(files);
            TaskSpec::Weighted { name, terms: specs }
        }
    };
    // The task's own constructor checks the rest (the one place each rule is written); its
    // error names the field of this task it is about.
    spec.build(robot).map_err(|e| match &e {
        crate::Error::Invalid { what, .. } if what.contains("weights") => SpecError::library(at("weights"), e),
        _ => SpecError::library(path.to_string(), e),
    })?;
    Ok((spec, resolved))
}

impl TaskSpec {
    /// The task, with its own weight, on `robot`.
    pub fn build(&self, robot: Robot) -> crate::Result<Box<dyn Task>> {
        let nv = robot.nv();
        Ok(match self {
            TaskSpec::Reach { frame, target, timing, weight } => {
                Box::new(FrameReach::new(robot.frame(frame)?, *target, *timing, *weight)?)
            }
            TaskSpec::Effort { weight, reference: None } => Box::new(Effort::new(nv, *weight)?),
            TaskSpec::Effort { weight, reference: Some(r) } => Box::new(Effort::about(r.clone(), *weight)?),
            TaskSpec::Posture { reference, weights, timing } => {
                Box::new(StatePosture::new("posture", *timing, reference.clone(), weights.clone())?)
            }
            TaskSpec::FinalVelocity { weight } => Box::new(StatePosture::final_velocity(nv, *weight)?),
            TaskSpec::JointLimits { weight, velocity, margin, timing } => {
                Box::new(JointLimits::from_model(&robot.native_model()?, *timing, *weight, *velocity, *margin)?)
            }
            TaskSpec::Weighted { name, terms } => {
                let terms = terms.iter().map(|t| Ok((1.0, t.build(robot)?))).collect::<crate::Result<Vec<_>>>()?;
                Box::new(WeightedSum::new(name.clone(), terms)?)
            }
        })
    }
}

impl ProblemSpec {
    /// The tasks, built, in priority order (each with its own weight).
    pub fn build_tasks(&self) -> crate::Result<Vec<Box<dyn Task>>> {
        self.tasks.iter().map(|t| t.build(self.robot)).collect()
    }

    /// The problem as its solver takes it: the hierarchy, or for iLQR one
    /// [`WeightedSum`] of every task (each already carrying its weight, so summed with 1).
    pub fn problem(&self) -> crate::Result<Problem<RobotDynamics>> {
        self.problem_with(self.build_tasks()?)
    }

    /// As [`Self::problem`] with `tasks` (in priority order) in place of the file's: how a
    /// caller brings tasks a file cannot describe (the Python bindings' Python-defined tasks).
    pub fn problem_with(&self, mut tasks: Vec<Box<dyn Task>>) -> crate::Result<Problem<RobotDynamics>> {
        if self.solver == SolverKind::Ilqr {
            let terms = tasks.into_iter().map(|t| (1.0, t)).collect();
            tasks = vec![Box::new(WeightedSum::new("weighted sum", terms)?)];
        }
        let problem =
            Problem::new(self.robot.dynamics(), self.x0.clone(), self.horizon, tasks, self.initial_controls.clone())?;
        match self.control_bounds()? {
            Some(bounds) => problem.with_control_bounds(bounds),
            None => Ok(problem),
        }
    }

    /// The bounds `-torque_limits <= u <= torque_limits`, if the file gives limits.
    pub fn control_bounds(&self) -> crate::Result<Option<super::ControlBounds>> {
        self.torque_limits.as_deref().map(super::ControlBounds::symmetric).transpose()
    }

    /// Solves the problem with the file's solver, from its initial controls.
    pub fn solve(&self) -> crate::Result<Solution> {
        self.solve_from(None)
    }

    /// Solves the problem with the file's solver, from `controls` (a whole trajectory, `N`
    /// lists of `nu` torques) or, when `None`, from the file's initial controls.
    pub fn solve_from(&self, controls: Option<Vec<Vec<f64>>>) -> crate::Result<Solution> {
        self.solve_tasks(self.build_tasks()?, controls, &mut || true)
    }

    /// As [`Self::solve_from`] with `tasks` in place of the file's ([`Self::problem_with`]),
    /// asking `proceed` before every iteration whether to go on (see
    /// [`crate::solver::Solver::solve_interruptible`]).
    pub fn solve_tasks(
        &self,
        tasks: Vec<Box<dyn Task>>,
        controls: Option<Vec<Vec<f64>>>,
        proceed: &mut dyn FnMut() -> bool,
    ) -> crate::Result<Solution> {
        let mut problem = self.problem_with(tasks)?;
        if let Some(controls) = controls {
            problem = problem.with_initial_controls(controls)?;
        }
        let settings = self.settings.clone();
        match self.solver {
            SolverKind::Hddp => Hddp::new(problem, settings)?.solve_interruptible(proceed),
            SolverKind::Ilqr => Ilqr::new(problem, settings)?.solve_interruptible(proceed),
            SolverKind::Poc => DensePoc::new(problem, settings)?.solve_interruptible(proceed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
robot = "coman"
horizon = 10
[settings]
max_iterations = 3
[[tasks]]
kind = "reach"
frame = "l_wrist"
target = [0.3, 0.1, 0.35]
[[tasks]]
kind = "effort"
weight = 1e-3
reference = "gravity"
"#;

    fn error(text: &str) -> SpecError {
        match parse(text).and_then(|f| f.resolve(Overrides::default())) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => e,
        }
    }

    #[test]
    fn good_file_resolves_with_defaults() {
        let spec = parse(GOOD)
            .unwrap()
            .resolve(Overrides { max_iterations: Some(7), verbose: true, threads: Some(2) })
            .unwrap();
        assert_eq!(spec.horizon, 10);
        assert_eq!(spec.settings.max_iterations, 7);
        assert!(spec.settings.verbose);
        assert_eq!(spec.settings.threads, 2);
        assert_eq!(spec.x0, vec![0.0; 22]);
        assert_eq!(spec.tasks.len(), 2);
        assert!(matches!(&spec.tasks[0], TaskSpec::Reach { timing: Timing::Final, weight, .. } if *weight == 1.0));
        assert_eq!(spec.build_tasks().unwrap().len(), 2);
    }

    #[test]
    fn the_resolved_problem_is_itself_a_valid_file_describing_the_same_problem() {
        let spec = parse(GOOD).unwrap().resolve(Overrides::default()).unwrap();
        let text = toml::to_string(&spec.resolved).unwrap();
        let again = parse(&text).unwrap();
        assert_eq!(again, spec.resolved, "{text}");
        let spec2 = again.resolve(Overrides::default()).unwrap();
        assert_eq!(
            (spec2.tasks, spec2.x0, spec2.initial_controls, spec2.settings),
            (spec.tasks, spec.x0, spec.initial_controls, spec.settings)
        );
    }

    const WEIGHTED: &str = r#"
robot = "coman"
horizon = 6
[settings]
max_iterations = 2
[[tasks]]
kind = "reach"
frame = "l_wrist"
target = [0.3, 0.1, 0.35]
[[tasks]]
kind = "weighted"
name = "rest and effort"
terms = [{ kind = "final_velocity", weight = 2.0 }, { kind = "effort", weight = 1e-3 }]
"#;

    #[test]
    fn a_weighted_task_is_one_level_summing_its_terms_and_resolves_to_itself() {
        let spec = parse(WEIGHTED).unwrap().resolve(Overrides::default()).unwrap();
        assert!(
            matches!(&spec.tasks[1], TaskSpec::Weighted { name, terms } if name == "rest and effort" && terms.len() == 2)
        );
        let text = toml::to_string(&spec.resolved).unwrap();
        let again = parse(&text).unwrap().resolve(Overrides::default()).unwrap();
        assert_eq!(again.tasks, spec.tasks, "{text}");
        // Its cost is the sum of its terms' costs (each where its timing applies).
        let cost = |t: &mut Box<dyn Task>, x: &[f64], u: &[f64]| {
            let running = if t.timing().running() { t.running_cost(0, x, u).unwrap() } else { 0.0 };
            running + if t.timing().final_() { t.final_cost(x).unwrap() } else { 0.0 }
        };
        let mut level = spec.tasks[1].build(spec.robot).unwrap();
        let terms = match &spec.tasks[1] {
            TaskSpec::Weighted { terms, .. } => terms,
            _ => unreachable!(),
        };
        let (x, u) = (vec![0.3; 22], vec![0.7; 11]);
        let sum: f64 = terms.iter().map(|t| cost(&mut t.build(spec.robot).unwrap(), &x, &u)).sum();
        let total = cost(&mut level, &x, &u);
        assert!(terms.len() == 2 && sum > 1.0, "both terms count");
        assert!((total - sum).abs() <= 1e-12 * sum.abs(), "{total} vs {sum}");
        assert_eq!(spec.problem().unwrap().task_names()[1], "rest and effort");
    }

    #[test]
    fn a_bad_weighted_task_names_the_term_and_field() {
        for (from, to, at) in [
            ("weight = 2.0", "weight = -2.0", "tasks[1].terms[0].weight"),
            (
                "{ kind = \"final_velocity\", weight = 2.0 }",
                "{ kind = \"weighted\", terms = [] }",
                "tasks[1].terms[0].kind",
            ),
            (
                "{ kind = \"effort\", weight = 1e-3 }",
                "{ kind = \"effort\", frame = \"l_wrist\" }",
                "tasks[1].terms[1].frame",
            ),
            (
                "terms = [{ kind = \"final_velocity\", weight = 2.0 }, { kind = \"effort\", weight = 1e-3 }]",
                "terms = []",
                "tasks[1].terms",
            ),
            ("name = \"rest and effort\"", "weight = 1.0", "tasks[1].weight"),
        ] {
            assert!(WEIGHTED.contains(from), "{from}");
            let e = error(&WEIGHTED.replace(from, to));
            assert!(e.at.starts_with(at), "{to}: at {} ({e})", e.at);
        }
    }

    #[test]
    fn serde_errors_are_located_by_field_path() {
        let e = error(&GOOD.replace("target = [0.3, 0.1, 0.35]", "target = [0.3, \"a\", 0.35]"));
        assert_eq!(e.at, "tasks[0].target[1] (line 9, column 16)");
        let e = error(&GOOD.replace("max_iterations = 3", "max_iteration = 3"));
        assert!(e.at.starts_with("settings.max_iteration ") && e.message.contains("unknown field"), "{e}");
        let e = error(&GOOD.replace("weight = 1e-3", "weight = \"big\""));
        assert!(e.at.starts_with("tasks[1].weight "), "{e}");
        let e = error(&GOOD.replace("horizon = 10", "horizon = -1"));
        assert!(e.at.starts_with("horizon "), "{e}");
    }

    #[test]
    fn validation_errors_name_the_field() {
        for (from, to, at) in [
            ("kind = \"effort\"", "kind = \"effort\"\nframe = \"l_wrist\"", "tasks[1].frame"),
            ("reference = \"gravity\"", "reference = \"zero\"", "tasks[1].reference"),
            ("reference = \"gravity\"", "reference = [1.0]", "tasks[1].reference"),
            ("horizon = 10", "horizon = 10\nx0 = [inf]", "x0"),
            ("horizon = 10", "horizon = 10\ninitial_controls = \"none\"", "initial_controls"),
            ("max_iterations = 3", "tol_rel = -1.0", "settings.tol_rel"),
            ("max_iterations = 3", "max_iterations = 1000000", "settings.max_iterations"),
            ("kind = \"reach\"", "", "tasks[0].kind"),
            ("frame = \"l_wrist\"", "frame = \"nose\"", "tasks[0].frame"),
        ] {
            assert_eq!(error(&GOOD.replace(from, to)).at, at, "{to}");
        }
        let e = error(&GOOD.replace("horizon = 10", "horizon = 10\nx0 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -nan]"));
        assert_eq!(e.at, "x0[21]");
    }

    #[test]
    fn poc_memory_is_bounded() {
        let e = error(&GOOD.replace("horizon = 10", "horizon = 5000\nsolver = \"poc\""));
        assert_eq!(e.at, "solver");
    }

    #[test]
    fn syntax_errors_give_a_position() {
        let e = error("robot = \"coman\nhorizon = 3\n");
        assert!(e.at.starts_with("line 1, column"), "{e}");
        assert!(e.message.starts_with("invalid TOML") && !e.message.contains('\n'), "{e}");
    }
}

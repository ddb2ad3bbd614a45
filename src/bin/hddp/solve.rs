//! `hddp solve PROBLEM.toml`: solves a problem described in a file (see
//! [`hddp::problem::file`] for the format) and writes the problem as solved, the trajectory, the feedback gains and the
//! iteration log as JSON.
//!
//! Output (`--out FILE`, written atomically, only after a successful solve):
//! `{"problem": <the problem file with every default filled in>, "status", "iterations",
//! "solve_time_s", "task_names", "costs", "states": [[nx] x (N+1)], "controls": [[nu] x N],
//! "gains": [[[nx] x nu] x N], "gain_convention", "log": [{"iteration", "accepted", "costs",
//! "steps", "lambda", "mu", "predicted", "rollouts", "locked" (the final-state lock was set),
//! "pulled" (the final pull stood in for the final tasks: "costs" are its hierarchy's,
//! "task_costs" the problem's own tasks'), "descent_round" (in a pulled iteration, the round
//! of the target's descent: 0 until the first converged pull),
//! "curvature" (the weight of the lowest task's Lagrangian curvature, 0 without),
//! "holds_again" (the passes solved again for the joint limits' one-sided hold),
//! "time_s", "phases": {"linearize_s", "backward_s", "line_search_s"}}]}`, for
//! `solver = "ilqr"` also `"terms"`: the cost of each task of the weighted sum, with `torque_limits` also `"active_limits"`: for each
//! joint, the number of steps whose control is at its limit, and with a `joint_limits` task
//! `"active_joint_limits"` (for each state coordinate, the number of states within
//! `tasks::HOLD_ZONE` of a limit or beyond) and `"joint_limit_violation"` (the farthest outside). Gains are row-major `nu x nx` with the library's sign:
//! `u = u_bar - K (x - x_bar)`.

use crate::output::write_atomic;
use crate::view;
use hddp::problem::file::{self, Overrides, ProblemSpec, SolverKind, SpecError, TaskSpec};
use hddp::problem::ControlBounds;
use hddp::solver::Solution;
use hddp::tasks::{FrameReach, JointLimits, HOLD_ZONE};
use hddp::{Error, Result};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Arguments of `hddp solve`.
#[derive(clap::Args)]
pub struct Args {
    /// The problem file (TOML): robot, horizon, x0, initial controls, the task hierarchy and
    /// solver settings; examples/test1.toml documents the format.
    #[arg(value_name = "PROBLEM.toml")]
    problem: PathBuf,
    /// Write the problem as solved, the trajectory, the gains and the iteration log as JSON.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Also write a self-contained HTML page that animates the solution in 3D (as `hddp view`).
    #[arg(long, value_name = "FILE.html")]
    html: Option<PathBuf>,
    /// Iteration limit, overriding the file's settings.max_iterations.
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    max_iterations: Option<usize>,
    /// Print one line per iteration to standard error.
    #[arg(long)]
    verbose: bool,
    /// Threads of the linearization, overriding the file's settings.threads (same results for
    /// any count).
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    threads: Option<usize>,
    /// Start from the controls of a JSON file (a solution written by --out, or a reference
    /// of `scripts/codegen reference`): its "controls", N lists of nu torques.
    #[arg(long, value_name = "FILE.json")]
    warm_start: Option<PathBuf>,
}

/// Reads, checks and solves the problem; prints a summary; writes the JSON.
pub fn run(args: &Args) -> Result<()> {
    let text =
        std::fs::read_to_string(&args.problem).map_err(|source| Error::Io { path: args.problem.clone(), source })?;
    let invalid = |e: SpecError| Error::invalid(format!("problem file {}", args.problem.display()), e.to_string());
    let overrides = Overrides { max_iterations: args.max_iterations, verbose: args.verbose, threads: args.threads };
    let spec = file::parse(&text).and_then(|f| f.resolve(overrides)).map_err(invalid)?;
    for (flag, out) in [("--out", &args.out), ("--html", &args.html)] {
        if let Some(out) = out {
            if same_file(out, &args.problem) {
                return Err(Error::invalid(
                    flag,
                    format!("{} is the problem file itself; write the output elsewhere", out.display()),
                ));
            }
        }
    }
    let warm = args.warm_start.as_deref().map(read_controls).transpose()?;
    if spec.torque_limits.is_some() {
        // The problem's own count of the entries its bounds clamped.
        let mut problem = spec.problem()?;
        if let Some(w) = &warm {
            problem = problem.with_initial_controls(w.clone())?;
        }
        let outside = problem.clamped_initial_controls();
        if outside > 0 {
            eprintln!(
                "warning: {outside} initial control entries lie outside torque_limits; they are clamped into them"
            );
        }
    }
    let solution = spec.solve_from(warm)?;
    let terms = match spec.solver {
        SolverKind::Ilqr => Some(term_costs(&spec, &solution)?),
        _ => None,
    };
    let mut line = summary(&args.problem, &spec, &solution, terms.as_ref());
    // The JSON of --out, also the source of the --html page; not built when neither is asked.
    let json = match (&args.out, &args.html) {
        (None, None) => Value::Null,
        _ => to_json(&spec, &solution, terms.as_ref())?,
    };
    if let Some(out) = &args.out {
        let mut bytes = serde_json::to_vec(&json).map_err(|e| Error::invalid("JSON output", e.to_string()))?;
        bytes.push(b'\n');
        write_atomic(out, &bytes)?;
        line.push_str(&format!("; wrote {}", out.display()));
    }
    if let Some(html) = &args.html {
        // The page is made from the same JSON as --out, so that `hddp view` of that file gives the same page.
        let solved = view::motion::from_solution_json(&json, format!("hddp: {}", args.problem.display()))?;
        view::write(html, &solved)?;
        line.push_str(&format!("; wrote {}", html.display()));
    }
    println!("{line}");
    if let Some(bounds) = spec.control_bounds()? {
        println!("  {}", active_limits(&spec.robot, &bounds, &solution));
    }
    if let Some(limits) = joint_limits(&spec)? {
        println!("  {}", active_joint_limits(&spec.robot, &limits, &solution));
    }
    if args.out.is_none() {
        details(&spec, &solution, terms.as_ref())?;
    }
    Ok(())
}

/// "torque limits: K of N nu controls at a limit (joint: steps, ...)".
fn active_limits(robot: &hddp::robots::Robot, bounds: &ControlBounds, solution: &Solution) -> String {
    let counts = bounds.active_counts(&solution.trajectory.controls);
    let total: usize = counts.iter().sum();
    let all = solution.trajectory.controls.len() * counts.len();
    let mut line = format!("torque limits: {total} of {all} controls at a limit");
    let joints: Vec<String> = robot
        .joints()
        .iter()
        .zip(&counts)
        .filter(|(_, &c)| c > 0)
        .map(|(name, c)| format!("{name} {c} steps"))
        .collect();
    if !joints.is_empty() {
        line.push_str(&format!(" ({})", joints.join(", ")));
    }
    line
}

/// The problem's first joint-limits task (a top-level one), built again to read its bounds.
fn joint_limits(spec: &ProblemSpec) -> Result<Option<JointLimits>> {
    for t in &spec.tasks {
        if let TaskSpec::JointLimits { weight, velocity, margin, timing } = t {
            return Ok(Some(JointLimits::from_model(
                &spec.robot.native_model()?,
                *timing,
                *weight,
                *velocity,
                *margin,
            )?));
        }
    }
    Ok(None)
}

/// "joint limits: K of M states within 0.01 of a limit (joint: states, ...); farthest outside D".
fn active_joint_limits(robot: &hddp::robots::Robot, limits: &JointLimits, solution: &Solution) -> String {
    let states = &solution.trajectory.states;
    let counts = limits.near_bound_counts(states, HOLD_ZONE);
    let nv = robot.nv();
    let names = robot.joints();
    let named: Vec<String> = counts
        .iter()
        .enumerate()
        .filter(|(_, &c)| c > 0)
        .map(|(k, c)| match k < nv {
            true => format!("{} {c}", names[k]),
            false => format!("{} velocity {c}", names[k - nv]),
        })
        .collect();
    let held = counts.iter().filter(|&&c| c > 0).count();
    let mut line = format!(
        "joint limits: {held} of {} bounded coordinates within {HOLD_ZONE} of a limit along the {} states",
        limits.bounded_coordinates(),
        states.len()
    );
    if !named.is_empty() {
        line.push_str(&format!(" ({} states)", named.join(", ")));
    }
    line.push_str(&format!("; farthest outside {:.2e}", limits.largest_violation(states)));
    line
}

/// The "controls" of a solution or reference JSON file.
fn read_controls(path: &Path) -> Result<Vec<Vec<f64>>> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    let what = format!("--warm-start {}", path.display());
    let json: Value = serde_json::from_str(&text).map_err(|e| Error::invalid(&what, format!("not JSON: {e}")))?;
    let controls = json["controls"].as_array().ok_or_else(|| Error::invalid(&what, "no \"controls\" list"))?;
    controls
        .iter()
        .enumerate()
        .map(|(i, u)| {
            u.as_array()
                .and_then(|u| u.iter().map(Value::as_f64).collect::<Option<Vec<f64>>>())
                .ok_or_else(|| Error::invalid(&what, format!("controls[{i}] is not a list of numbers")))
        })
        .collect()
}

fn same_file(a: &Path, b: &Path) -> bool {
    matches!((std::fs::canonicalize(a), std::fs::canonicalize(b)), (Ok(a), Ok(b)) if a == b)
}

/// Task names and their costs on the solution, as the hierarchy would count them.
struct Terms {
    names: Vec<String>,
    costs: Vec<f64>,
}

/// The cost of every task of the file on the solution (for iLQR, whose single task is their sum).
fn term_costs(spec: &ProblemSpec, solution: &Solution) -> Result<Terms> {
    let traj = &solution.trajectory;
    let mut terms = Terms { names: Vec::new(), costs: Vec::new() };
    for mut task in spec.build_tasks()? {
        let mut cost = 0.0;
        if task.timing().running() {
            for (i, (x, u)) in traj.states.iter().zip(&traj.controls).enumerate() {
                cost += task.running_cost(i, x.as_slice(), u.as_slice())?;
            }
        }
        if task.timing().final_() {
            cost += task.final_cost(traj.states[traj.controls.len()].as_slice())?;
        }
        terms.names.push(task.name().to_string());
        terms.costs.push(cost);
    }
    Ok(terms)
}

fn list(names: &[String], costs: &[f64]) -> String {
    names.iter().zip(costs).map(|(n, c)| format!("{n} {c:.3e}")).collect::<Vec<_>>().join(", ")
}

/// The one-line summary: status, iterations, time, final cost of each task.
fn summary(file: &Path, spec: &ProblemSpec, s: &Solution, terms: Option<&Terms>) -> String {
    let mut line = format!(
        "{}: {} {} after {} iterations in {:.3} s; final costs: {}",
        file.display(),
        spec.solver.name(),
        s.status,
        s.iterations,
        s.solve_time.as_secs_f64(),
        list(&s.task_names, &s.costs)
    );
    if let Some(t) = terms {
        line.push_str(&format!(" ({})", list(&t.names, &t.costs)));
    }
    line
}

/// The human summary without `--out`: each task's cost, and where each reaching frame ended.
fn details(spec: &ProblemSpec, s: &Solution, terms: Option<&Terms>) -> Result<()> {
    let (names, costs) = match terms {
        Some(t) => (&t.names, &t.costs),
        None => (&s.task_names, &s.costs),
    };
    let nv = spec.robot.nv();
    let q_final = &s.trajectory.states[spec.horizon].as_slice()[..nv];
    for (k, (task, (name, cost))) in spec.tasks.iter().zip(names.iter().zip(costs)).enumerate() {
        let mut line = format!("  task {}: {name:<20} cost {cost:.4e}", k + 1);
        if let TaskSpec::Reach { frame, target, timing, weight } = task {
            let p = FrameReach::new(spec.robot.frame(frame)?, *target, *timing, *weight)?.position(q_final)?;
            let d = (p - nalgebra::Vector3::from(*target)).norm();
            line.push_str(&format!(
                "  (x_N at [{:+.4}, {:+.4}, {:+.4}] m, {:.2} mm from the target)",
                p.x,
                p.y,
                p.z,
                d * 1e3
            ));
        }
        println!("{line}");
    }
    println!("  (--out FILE writes the trajectory, gains and log as JSON)");
    Ok(())
}

fn to_json(spec: &ProblemSpec, s: &Solution, terms: Option<&Terms>) -> Result<Value> {
    let problem = serde_json::to_value(&spec.resolved).map_err(|e| Error::invalid("JSON output", e.to_string()))?;
    let vectors = |v: &[nalgebra::DVector<f64>]| v.iter().map(|x| x.as_slice().to_vec()).collect::<Vec<_>>();
    let gains: Vec<Vec<Vec<f64>>> =
        s.gains.iter().map(|k| k.row_iter().map(|r| r.iter().copied().collect()).collect()).collect();
    let log: Vec<Value> = s
        .log
        .iter()
        .map(|e| {
            json!({
                "iteration": e.iteration,
                "accepted": e.accepted,
                "costs": e.costs,
                "steps": e.steps,
                "lambda": e.lambda,
                "mu": e.mu,
                "predicted": e.predicted,
                "rollouts": e.rollouts,
                "locked": e.locked,
                "pulled": e.pulled,
                "descent_round": e.descent_round,
                "task_costs": e.task_costs,
                "curvature": e.curvature,
                "holds_again": e.holds_again,
                "time_s": e.time.as_secs_f64(),
                "phases": {
                    "linearize_s": e.phases.linearize.as_secs_f64(),
                    "backward_s": e.phases.backward.as_secs_f64(),
                    "line_search_s": e.phases.line_search.as_secs_f64(),
                },
            })
        })
        .collect();
    let mut out = json!({
        "problem": problem,
        "status": s.status.to_string(),
        "iterations": s.iterations,
        "solve_time_s": s.solve_time.as_secs_f64(),
        "task_names": s.task_names,
        "costs": s.costs,
        "states": vectors(&s.trajectory.states),
        "controls": vectors(&s.trajectory.controls),
        "gains": gains,
        "gain_convention": "gains[i] is K_i, row-major nu x nx: u_i = u_bar_i - K_i (x_i - x_bar_i)",
        "log": log,
    });
    if let Some(t) = terms {
        out["terms"] = json!({ "task_names": t.names, "costs": t.costs });
    }
    if let Some(bounds) = spec.control_bounds()? {
        out["active_limits"] = json!(bounds.active_counts(&s.trajectory.controls));
    }
    if let Some(limits) = joint_limits(spec)? {
        out["active_joint_limits"] = json!(limits.near_bound_counts(&s.trajectory.states, HOLD_ZONE));
        out["joint_limit_violation"] = json!(limits.largest_violation(&s.trajectory.states));
    }
    Ok(out)
}

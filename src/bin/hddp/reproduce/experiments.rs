//! Running the experiments: Table I trials, the Table II weight sweep, and the scaling study.

use hddp::experiments::paper::{self, Ending, PaperTest};
use hddp::robots::Robot;
use hddp::solver::{DensePoc, Hddp, Ilqr, Settings, Solution};
use hddp::tasks::{FrameReach, Timing};
use hddp::Result;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde::Serialize;

/// One solve, summarised.
#[derive(Clone, Debug, Serialize)]
pub struct Run {
    /// Final squared error of each reach, m^2, in priority order.
    pub errors: Vec<f64>,
    /// Backward passes.
    pub iterations: usize,
    /// Wall time, s.
    pub time_s: f64,
    /// Why it stopped.
    pub status: String,
    /// Final cost of every task of the hierarchy (reaches, then rest/effort).
    pub costs: Vec<f64>,
    /// Largest joint speed at the end of the motion, rad/s.
    pub final_joint_speed: f64,
}

/// Several trials of one method on one test.
#[derive(Clone, Debug, Serialize)]
pub struct MethodResult {
    /// "HDDP" or "POC".
    pub method: String,
    /// The trials, in order.
    pub runs: Vec<Run>,
    /// Mean error per reach over the trials, m^2.
    pub mean_errors: Vec<f64>,
    /// Mean iterations.
    pub mean_iterations: f64,
    /// Mean wall time, s.
    pub mean_time_s: f64,
    /// Mean of the largest final joint speed, rad/s.
    pub mean_final_joint_speed: f64,
}

impl MethodResult {
    /// The summary of `runs`: their means.
    pub fn new(method: &str, runs: Vec<Run>) -> Self {
        let n = runs.len().max(1) as f64;
        let reaches = runs.first().map_or(0, |r| r.errors.len());
        let mean_errors = (0..reaches).map(|k| runs.iter().map(|r| r.errors[k]).sum::<f64>() / n).collect();
        let mean_iterations = runs.iter().map(|r| r.iterations as f64).sum::<f64>() / n;
        let mean_time_s = runs.iter().map(|r| r.time_s).sum::<f64>() / n;
        let mean_final_joint_speed = runs.iter().map(|r| r.final_joint_speed).sum::<f64>() / n;
        MethodResult {
            method: method.to_string(),
            runs,
            mean_errors,
            mean_iterations,
            mean_time_s,
            mean_final_joint_speed,
        }
    }
}

/// Table I results of one test.
#[derive(Clone, Debug, Serialize)]
pub struct TestResult {
    /// Test number.
    pub test: u8,
    /// What it shows.
    pub description: String,
    /// "paper" or "at-rest".
    pub ending: String,
    /// The nominal targets, (frame, [x, y, z] m).
    pub targets: Vec<(String, [f64; 3])>,
    /// The offsets of each trial, per reach.
    pub offsets: Vec<Vec<[f64; 3]>>,
    /// HDDP over every trial.
    pub hddp: MethodResult,
    /// Dense POC over the first trials.
    pub poc: Option<MethodResult>,
    /// HDDP's trials against reference solutions (`--references`), where there is one.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub references: Vec<super::references::ReferenceComparison>,
}

/// One weight of Table II.
#[derive(Clone, Debug, Serialize)]
pub struct WeightResult {
    /// The weight w of `w^3 g_1 + w^2 g_2 + w g_3 + g_e`.
    pub w: f64,
    /// HDDP with the single weighted task.
    pub weighted_hddp: Run,
    /// iLQR on the same cost.
    pub weighted_ilqr: Run,
    /// The reference solution of the same weighted cost (`--references`), if there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<super::references::WeightedReference>,
}

/// Time per iteration at one horizon.
#[derive(Clone, Debug, Serialize)]
pub struct ScalingRow {
    /// Horizon N.
    pub horizon: usize,
    /// HDDP: mean time per iteration, s, and its phases.
    pub hddp_s: f64,
    /// HDDP backward pass alone, s.
    pub hddp_backward_s: f64,
    /// Dense POC: mean time per iteration, s (None when not measured at this N).
    pub poc_s: Option<f64>,
    /// Dense POC backward pass alone (condensing and the dense cascade), s.
    pub poc_backward_s: Option<f64>,
}

/// The settings of a whole run, echoed in the JSON.
#[derive(Clone, Debug, Serialize)]
pub struct Config {
    /// Random seed of the target offsets.
    pub seed: u64,
    /// Trials per test (HDDP).
    pub trials: usize,
    /// Trials per test (POC): the first ones of the same sequence.
    pub poc_trials: usize,
    /// HDDP iteration limit.
    pub max_iterations: usize,
    /// POC iteration limit.
    pub poc_max_iterations: usize,
    /// Solver tolerances.
    pub tol_abs: f64,
    /// Solver tolerances.
    pub tol_rel: f64,
    /// Every setting of the HDDP and weighted solves (`--settings`, or the library's).
    pub settings: Settings,
    /// Horizon and step.
    pub horizon: usize,
    /// Time step, s.
    pub dt: f64,
}

/// Offsets in [0, MAX_OFFSET] per axis, for `trials` trials of `reaches` targets.
pub fn offsets(seed: u64, test: u8, trials: usize, reaches: usize) -> Vec<Vec<[f64; 3]>> {
    let mut rng = StdRng::seed_from_u64(seed.wrapping_add(u64::from(test)));
    (0..trials)
        .map(|_| (0..reaches).map(|_| std::array::from_fn(|_| rng.random_range(0.0..=paper::MAX_OFFSET))).collect())
        .collect()
}

fn summarise(solution: &Solution, errors: Vec<f64>) -> Run {
    let x_n = solution.trajectory.states.last().expect("N >= 1");
    let nv = x_n.len() / 2;
    Run {
        final_joint_speed: x_n.rows(nv, nv).amax(),
        errors,
        iterations: solution.iterations,
        time_s: solution.solve_time.as_secs_f64(),
        status: solution.status.to_string(),
        costs: solution.costs.clone(),
    }
}

/// Final squared error of each reach of `test` (targets shifted by `offsets`) at `x_n`.
pub fn reach_errors(robot: Robot, test: &PaperTest, offsets: &[[f64; 3]], x_n: &[f64]) -> Result<Vec<f64>> {
    let mut tasks = paper::reach_tasks(robot, test, offsets, Timing::Final)?;
    tasks.iter_mut().map(|t| t.final_cost(x_n)).collect()
}

/// HDDP on one trial of `test`.
pub fn hddp_trial(
    robot: Robot,
    test: &PaperTest,
    offsets: &[[f64; 3]],
    ending: Ending,
    settings: &Settings,
) -> Result<(Run, Solution)> {
    let problem = paper::problem(robot, paper::hierarchy(robot, test, offsets, ending)?)?;
    let solution = Hddp::new(problem, settings.clone())?.solve()?;
    let errors = solution.costs[..test.reaches.len()].to_vec();
    Ok((summarise(&solution, errors), solution))
}

/// Dense POC on one trial of `test`.
pub fn poc_trial(
    robot: Robot,
    test: &PaperTest,
    offsets: &[[f64; 3]],
    ending: Ending,
    settings: &Settings,
) -> Result<Run> {
    let problem = paper::problem(robot, paper::hierarchy(robot, test, offsets, ending)?)?;
    let solution = DensePoc::new(problem, settings.clone())?.solve()?;
    let errors = solution.costs[..test.reaches.len()].to_vec();
    Ok(summarise(&solution, errors))
}

/// The weighted single cost of Table II with HDDP and with iLQR, at the nominal targets.
pub fn weighted_pair(robot: Robot, test: &PaperTest, w: f64, settings: &Settings) -> Result<(WeightResult, Solution)> {
    let run = |solution: &Solution| -> Result<Run> {
        let x_n = solution.trajectory.states.last().expect("N >= 1").as_slice();
        Ok(summarise(solution, reach_errors(robot, test, &[], x_n)?))
    };
    let hddp = Hddp::new(paper::problem(robot, paper::weighted(robot, test, &[], w)?)?, settings.clone())?.solve()?;
    let ilqr = Ilqr::new(paper::problem(robot, paper::weighted(robot, test, &[], w)?)?, settings.clone())?.solve()?;
    Ok((WeightResult { w, weighted_hddp: run(&hddp)?, weighted_ilqr: run(&ilqr)?, reference: None }, ilqr))
}

/// Per-iteration reach errors of the weighted iLQR on Test 2 (for the convergence figure).
pub fn ilqr_error_history(robot: Robot, test: &PaperTest, w: f64, settings: &Settings) -> Result<Vec<Vec<f64>>> {
    let mut solver = Ilqr::new(paper::problem(robot, paper::weighted(robot, test, &[], w)?)?, settings.clone())?;
    solver.reset()?;
    let mut history = Vec::new();
    loop {
        let stop = solver.iterate()?;
        let x_n = solver.current().0.states.last().expect("N >= 1").as_slice().to_vec();
        history.push(reach_errors(robot, test, &[], &x_n)?);
        if stop.is_some() {
            return Ok(history);
        }
    }
}

/// Mean time per iteration (and of its backward pass) of `test` at horizon `n`, for HDDP (20
/// iterations) and, if `with_poc`, dense POC (3 iterations, 1 from N = 200 on: they take tens
/// of seconds each there).
pub fn scaling_row(robot: Robot, test: &PaperTest, n: usize, with_poc: bool) -> Result<ScalingRow> {
    let limit = |iterations| Settings::builder().max_iterations(iterations).tol_abs(0.0).tol_rel(0.0).build();
    let settings = limit(20)?;
    let tasks = || paper::hierarchy(robot, test, &[], Ending::Paper);
    let mean = |s: &Solution| {
        let k = s.log.len().max(1) as f64;
        (
            s.log.iter().map(|e| e.time.as_secs_f64()).sum::<f64>() / k,
            s.log.iter().map(|e| e.phases.backward.as_secs_f64()).sum::<f64>() / k,
        )
    };
    let h = Hddp::new(paper::problem_with_horizon(robot, tasks()?, n)?, settings.clone())?.solve()?;
    let (hddp_s, hddp_backward_s) = mean(&h);
    let (poc_s, poc_backward_s) = if with_poc {
        let p = DensePoc::new(paper::problem_with_horizon(robot, tasks()?, n)?, limit(if n < 200 { 3 } else { 1 })?)?
            .solve()?;
        let (a, b) = mean(&p);
        (Some(a), Some(b))
    } else {
        (None, None)
    };
    Ok(ScalingRow { horizon: n, hddp_s, hddp_backward_s, poc_s, poc_backward_s })
}

/// World positions of `frames` along a trajectory (one `[x, y, z]` per state).
pub fn frame_paths(robot: Robot, frames: &[&str], states: &[nalgebra::DVector<f64>]) -> Result<Vec<Vec<[f64; 3]>>> {
    frames
        .iter()
        .map(|f| {
            let mut task = FrameReach::new(robot.frame(f)?, [0.0; 3], Timing::Final, 1.0)?;
            states.iter().map(|x| task.position(&x.as_slice()[..robot.nv()]).map(|p| [p.x, p.y, p.z])).collect()
        })
        .collect()
}

/// Least-squares slope of `log y` against `log x`: the exponent of `y ~ x^p`.
pub fn loglog_slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (lx, ly): (Vec<f64>, Vec<f64>) = points.iter().map(|(x, y)| (x.ln(), y.ln())).unzip();
    let (mx, my) = (lx.iter().sum::<f64>() / n, ly.iter().sum::<f64>() / n);
    let cov: f64 = lx.iter().zip(&ly).map(|(x, y)| (x - mx) * (y - my)).sum();
    let var: f64 = lx.iter().map(|x| (x - mx) * (x - mx)).sum();
    cov / var
}

/// One solve of the physical variant of a test ([`paper::physical_problem`]).
#[derive(Clone, Debug, serde::Serialize)]
pub struct PhysicalResult {
    pub test: u8,
    pub horizon: usize,
    /// Whether the first task holds the velocity limits too (false with `--positions-only`).
    pub velocity_limits: bool,
    pub status: String,
    pub iterations: usize,
    pub time_s: f64,
    pub task_names: Vec<String>,
    pub costs: Vec<f64>,
    /// Largest |torque| of the solution, N m, and the URDF limit it may reach.
    pub max_torque: f64,
    pub torque_limit: f64,
    /// Controls (step, joint) at their limit.
    pub at_limit: usize,
    /// Largest distance of a joint position beyond its URDF limit, rad (0: inside).
    pub position_violation: f64,
    /// Largest joint speed along the motion, rad/s, and the URDF's (smallest) limit.
    pub max_speed: f64,
    pub speed_limit: f64,
    /// Largest amount by which a joint speed exceeds that joint's URDF limit, rad/s (0: within).
    pub speed_violation: f64,
}

/// HDDP on the physical variant of `test` over `horizon` steps (`velocity`: with the velocity
/// limits in its first task).
pub fn physical_run(
    robot: Robot,
    test: &PaperTest,
    horizon: usize,
    velocity: bool,
    settings: &Settings,
) -> Result<(PhysicalResult, Solution)> {
    let problem = paper::physical_problem(robot, test, horizon, velocity)?;
    let bounds = problem.control_bounds().cloned().expect("the physical problem has torque bounds");
    let solution = Hddp::new(problem, settings.clone())?.solve()?;
    let model = robot.native_model()?;
    let joints = model.joints();
    let nv = robot.nv();
    let torque_limit = bounds.upper.min();
    let max_torque = solution.trajectory.controls.iter().map(|u| u.amax()).fold(0.0, f64::max);
    let at_limit = bounds.active_counts(&solution.trajectory.controls).iter().sum();
    let (mut position_violation, mut max_speed, mut speed_violation) = (0.0f64, 0.0f64, 0.0f64);
    for x in &solution.trajectory.states {
        for (k, j) in joints.iter().enumerate() {
            position_violation = position_violation.max(x[k] - j.limits.upper).max(j.limits.lower - x[k]);
            max_speed = max_speed.max(x[nv + k].abs());
            speed_violation = speed_violation.max(x[nv + k].abs() - j.limits.velocity);
        }
    }
    let speed_limit = joints.iter().map(|j| j.limits.velocity).fold(f64::INFINITY, f64::min);
    let result = PhysicalResult {
        test: test.number,
        horizon,
        velocity_limits: velocity,
        status: solution.status.to_string(),
        iterations: solution.iterations,
        time_s: solution.solve_time.as_secs_f64(),
        task_names: solution.task_names.clone(),
        costs: solution.costs.clone(),
        max_torque,
        torque_limit,
        at_limit,
        position_violation,
        max_speed,
        speed_limit,
        speed_violation,
    };
    Ok((result, solution))
}

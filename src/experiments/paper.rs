//! The experiments of the paper's section V on the CoMan upper body, as problem builders shared
//! by the benchmarks, the tests and `hddp reproduce`.
//!
//! Setting (section V.A-B): N = 50 steps of dt = 5 ms, x0 = 0 (arms hanging), initial controls
//! = gravity compensation (the robot holds still), final reaching costs `|h(x_N) - target|^2`
//! in priority order, and an effort task at the bottom of every hierarchy. The paper does not
//! give its targets; ours are chosen to make Tests 1 and 2 conflict and Test 3 compatible, and
//! every trial shifts each target by an offset drawn uniformly in [0, 5 cm] per axis.

use crate::error::Result;
use crate::problem::file::{ProblemFile, SolverKind, TaskFile, TaskKind, TimingName, Values};
use crate::problem::Problem;
use crate::robots::{Robot, RobotDynamics};
use crate::tasks::{Effort, FrameReach, StatePosture, Task, Timing, WeightedSum};

/// Horizon of every experiment.
pub const HORIZON: usize = 50;
/// Weight of the effort task (its scale does not matter to strict priorities).
pub const EFFORT_WEIGHT: f64 = 1e-3;
/// Largest target offset per axis, m.
pub const MAX_OFFSET: f64 = 0.05;

/// One of the paper's tests: the reaching tasks in priority order.
#[derive(Clone, Debug, PartialEq)]
pub struct PaperTest {
    /// 1, 2 or 3.
    pub number: u8,
    /// What the test shows.
    pub description: &'static str,
    /// (frame, nominal target in m) by decreasing priority.
    pub reaches: Vec<(&'static str, [f64; 3])>,
}

/// Test 1: two conflicting reaches, each wrist stretched out to its side, further apart than
/// the arms span (each alone is reachable, by leaning the torso towards it).
pub fn test1() -> PaperTest {
    PaperTest {
        number: 1,
        description: "two conflicting reaches (left then right end-effector)",
        reaches: vec![("l_wrist", [0.0, 0.60, 0.20]), ("r_wrist", [0.0, -0.60, 0.20])],
    }
}

/// Test 2: Test 1 plus a third, conflicting reach of the top of the torso, forward and down.
pub fn test2() -> PaperTest {
    let mut t = test1();
    t.number = 2;
    t.description = "three conflicting reaches (left, right, top of the torso)";
    t.reaches.push(("torso", [0.15, 0.0, 0.25]));
    t
}

/// Test 3: two compatible reaches, both wrists in front of the chest.
pub fn test3() -> PaperTest {
    PaperTest {
        number: 3,
        description: "two compatible reaches (left then right end-effector)",
        reaches: vec![("l_wrist", [0.25, 0.20, 0.10]), ("r_wrist", [0.25, -0.20, 0.10])],
    }
}

/// The test with number `n`.
pub fn test(n: u8) -> Result<PaperTest> {
    match n {
        1 => Ok(test1()),
        2 => Ok(test2()),
        3 => Ok(test3()),
        _ => Err(crate::Error::invalid("test", format!("{n}; the paper has tests 1, 2 and 3"))),
    }
}

/// How the hierarchy of a test is closed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Ending {
    /// The paper's formulation: final reaching costs, then effort.
    Paper,
    /// A final-velocity task (weight `w |v_N|^2`) inserted above the effort, so the motion
    /// ends at rest instead of with very large joint velocities.
    AtRest,
}

/// The reaches of `test` as (frame, target) with the targets shifted by `offsets` (one per
/// reach, missing ones zero): the one place a trial's targets are summed.
pub fn trial_targets<'a>(
    test: &'a PaperTest,
    offsets: &'a [[f64; 3]],
) -> impl Iterator<Item = (&'static str, [f64; 3])> + 'a {
    test.reaches
        .iter()
        .zip(offsets.iter().chain(std::iter::repeat(&[0.0; 3])))
        .map(|((frame, t), o)| (*frame, [t[0] + o[0], t[1] + o[1], t[2] + o[2]]))
}

/// The reaching tasks of `test` with targets shifted by `offsets` (one per reach).
pub fn reach_tasks(robot: Robot, test: &PaperTest, offsets: &[[f64; 3]], timing: Timing) -> Result<Vec<Box<dyn Task>>> {
    trial_targets(test, offsets)
        .map(|(frame, t)| Ok(Box::new(FrameReach::new(robot.frame(frame)?, t, timing, 1.0)?) as Box<dyn Task>))
        .collect()
}

/// The strict hierarchy of `test`: its reaches, optionally the rest task, then effort.
pub fn hierarchy(robot: Robot, test: &PaperTest, offsets: &[[f64; 3]], ending: Ending) -> Result<Vec<Box<dyn Task>>> {
    let mut tasks = reach_tasks(robot, test, offsets, Timing::Final)?;
    if ending == Ending::AtRest {
        tasks.push(Box::new(StatePosture::final_velocity(robot.nv(), 1.0)?));
    }
    tasks.push(Box::new(Effort::new(robot.nv(), EFFORT_WEIGHT)?));
    Ok(tasks)
}

/// The problem file of [`problem`] with [`hierarchy`]`(robot, test, offsets, ending)`: the
/// same problem for `hddp solve` and for solvers outside the crate (the reference cascade of
/// `scripts/codegen reference`). Targets are the nominal ones plus the offsets, summed as
/// [`reach_tasks`] sums them.
pub fn problem_file(robot: Robot, test: &PaperTest, offsets: &[[f64; 3]], ending: Ending) -> ProblemFile {
    let mut tasks: Vec<TaskFile> = trial_targets(test, offsets)
        .map(|(frame, target)| TaskFile {
            kind: Some(TaskKind::Reach),
            frame: Some(frame.to_string()),
            target: Some(target.to_vec()),
            timing: Some(TimingName::Final),
            weight: Some(1.0),
            ..TaskFile::default()
        })
        .collect();
    if ending == Ending::AtRest {
        tasks.push(TaskFile { kind: Some(TaskKind::FinalVelocity), weight: Some(1.0), ..TaskFile::default() });
    }
    tasks.push(TaskFile { kind: Some(TaskKind::Effort), weight: Some(EFFORT_WEIGHT), ..TaskFile::default() });
    ProblemFile {
        robot: Some(robot.name().to_string()),
        horizon: Some(HORIZON),
        dt: Some(robot.dt()),
        x0: Some(vec![0.0; robot.nx()]),
        initial_controls: Some(Values::Named("gravity".into())),
        solver: Some(SolverKind::Hddp),
        tasks: Some(tasks),
        ..ProblemFile::default()
    }
}

/// The problem file of [`problem`] with [`weighted`]`(robot, test, offsets, w)`: solver
/// `"ilqr"`, whose single cost sums the file's tasks with their weights, the reaches both
/// running and final with weights `w^K, .., w`, the effort last.
pub fn weighted_problem_file(robot: Robot, test: &PaperTest, offsets: &[[f64; 3]], w: f64) -> ProblemFile {
    let mut file = problem_file(robot, test, offsets, Ending::Paper);
    file.solver = Some(SolverKind::Ilqr);
    let reaches = file.tasks.iter_mut().flatten().take(test.reaches.len());
    for (task, weight) in reaches.zip(WeightedSum::hierarchy_weights(w, test.reaches.len())) {
        task.timing = Some(TimingName::Both);
        task.weight = Some(weight);
    }
    file
}

/// The weighted single cost of Table II, `w^K g_1 + ... + w g_K + g_e`, with the reaching
/// costs used "both as running cost and as final cost" (section V.D).
pub fn weighted(robot: Robot, test: &PaperTest, offsets: &[[f64; 3]], w: f64) -> Result<Vec<Box<dyn Task>>> {
    let reaches = reach_tasks(robot, test, offsets, Timing::Both)?;
    let effort: Box<dyn Task> = Box::new(Effort::new(robot.nv(), EFFORT_WEIGHT)?);
    Ok(vec![Box::new(WeightedSum::of_hierarchy(w, reaches, effort)?)])
}

/// The problem for a task list: x0 = 0, N = 50, gravity compensation as initial controls.
pub fn problem(robot: Robot, tasks: Vec<Box<dyn Task>>) -> Result<Problem<RobotDynamics>> {
    problem_with_horizon(robot, tasks, HORIZON)
}

/// As [`problem`] with another horizon (for the scaling study).
pub fn problem_with_horizon(robot: Robot, tasks: Vec<Box<dyn Task>>, horizon: usize) -> Result<Problem<RobotDynamics>> {
    let x0 = vec![0.0; robot.nx()];
    let u = robot.gravity_compensation(&x0)?;
    Problem::new(robot.dynamics(), x0, horizon, tasks, u)
}

/// Horizon of the physical variant of the tests (0.5 s at dt = 5 ms): the paper's 0.25 s
/// motions need joint speeds well beyond CoMan's URDF limits.
pub const PHYSICAL_HORIZON: usize = 100;

/// The physical variant of a test: the URDF's position limits (with `velocity`, its velocity
/// limits too) as a first task ([`crate::tasks::JointLimits`]), then the paper's hierarchy,
/// over `horizon` steps, with every torque bounded by the URDF's effort limit.
pub fn physical_problem(
    robot: Robot,
    test: &PaperTest,
    horizon: usize,
    velocity: bool,
) -> Result<Problem<RobotDynamics>> {
    let model = robot.native_model()?;
    let mut tasks: Vec<Box<dyn Task>> =
        vec![Box::new(crate::tasks::JointLimits::from_model(&model, Timing::Both, 1.0, velocity, 0.0)?)];
    tasks.extend(hierarchy(robot, test, &[], Ending::Paper)?);
    let bounds = crate::problem::ControlBounds::from_effort_limits(&model)?;
    problem_with_horizon(robot, tasks, horizon)?.with_control_bounds(bounds)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::file::{parse, Overrides};
    use crate::solver::{Hddp, Ilqr, Settings};

    /// A trial's problem file, written as TOML and read back, is the problem that
    /// `problem(hierarchy(..))` builds: the same first iterations, bit for bit.
    #[test]
    fn a_trials_problem_file_is_the_trials_problem() {
        let robot = crate::robots::robot("coman").expect("generated/coman");
        let offsets = [[0.01, -0.02, 0.03], [0.04, 0.0, -0.01], [0.0, 0.02, 0.05]];
        let settings = Settings::builder().max_iterations(3).build().unwrap();
        for (test, ending) in [(test2(), Ending::Paper), (test3(), Ending::AtRest)] {
            let text = toml::to_string(&problem_file(robot, &test, &offsets, ending)).unwrap();
            let spec = parse(&text).unwrap().resolve(Overrides::default()).unwrap();
            let from_file = Hddp::new(spec.problem().unwrap(), settings.clone()).unwrap().solve().unwrap();
            let built = problem(robot, hierarchy(robot, &test, &offsets, ending).unwrap()).unwrap();
            let direct = Hddp::new(built, settings.clone()).unwrap().solve().unwrap();
            assert_eq!(from_file.costs, direct.costs, "Test {}", test.number);
            assert_eq!(from_file.trajectory.controls, direct.trajectory.controls, "Test {}", test.number);
        }
    }

    /// Table II's problem file is its weighted cost: the same total cost along the same
    /// iterations of iLQR (to round-off: the file's reaches carry their weights inside).
    #[test]
    fn a_weighted_problem_file_is_table_twos_cost() {
        let robot = crate::robots::robot("coman").expect("generated/coman");
        let settings = Settings::builder().max_iterations(3).build().unwrap();
        for w in [10.0, 1e4] {
            let text = toml::to_string(&weighted_problem_file(robot, &test2(), &[], w)).unwrap();
            let spec = parse(&text).unwrap().resolve(Overrides::default()).unwrap();
            assert_eq!(spec.solver, SolverKind::Ilqr);
            let from_file = Ilqr::new(spec.problem().unwrap(), settings.clone()).unwrap().solve().unwrap();
            let built = problem(robot, weighted(robot, &test2(), &[], w).unwrap()).unwrap();
            let direct = Ilqr::new(built, settings.clone()).unwrap().solve().unwrap();
            let (a, b) = (from_file.costs[0], direct.costs[0]);
            assert!((a - b).abs() <= 1e-12 * b.abs(), "w = {w}: {a} against {b}");
        }
    }
}

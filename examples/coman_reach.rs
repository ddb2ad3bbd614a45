//! Solves the paper's Test 2 on CoMan once and prints the costs.
use hddp::generated;
use hddp::problem::Problem;
use hddp::solver::{Hddp, Settings};
use hddp::tasks::{Effort, FrameReach, Task, Timing};

fn main() -> hddp::Result<()> {
    let robot = generated::robot("coman")?;
    let n = robot.nv();
    let x0 = vec![0.0; 2 * n];
    let mut g = vec![0.0; n];
    robot.gravity(&mut robot.gravity_workspace()?, &x0[..n], &mut g)?;
    let tasks: Vec<Box<dyn Task>> = vec![
        Box::new(FrameReach::generated(robot, "l_wrist", [0.25, 0.3, 0.1], Timing::Final, 1.0)?),
        Box::new(FrameReach::generated(robot, "r_wrist", [0.25, -0.3, 0.1], Timing::Final, 1.0)?),
        Box::new(FrameReach::generated(robot, "torso", [0.1, 0.0, 0.2], Timing::Final, 1.0)?),
        Box::new(Effort::new(n, 1e-3)?),
    ];
    let problem = Problem::new(robot.dynamics(), x0, 50, tasks, g)?;
    let verbose = std::env::args().any(|a| a == "-v");
    let settings = Settings::builder().verbose(verbose).max_iterations(300).build()?;
    let mut solver = Hddp::new(problem, settings)?;
    let sol = solver.solve()?;
    println!("{} after {} iterations in {:?} ({:?}/it): costs {:?}", sol.status, sol.iterations, sol.solve_time, sol.time_per_iteration(), sol.costs);
    Ok(())
}

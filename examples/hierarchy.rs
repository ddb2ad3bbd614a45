//! The library in a few lines: a strict hierarchy on the generated CoMan, solved by HDDP.
//!
//! `cargo run --release --example hierarchy`

use hddp::problem::Problem;
use hddp::robots;
use hddp::solver::{Hddp, Settings};
use hddp::tasks::{Effort, FrameReach, Task, Timing};

fn main() -> hddp::Result<()> {
    let robot = robots::robot("coman")?;
    let x0 = vec![0.0; robot.nx()];
    // Initial controls: gravity compensation, which holds the robot still.
    let u0 = robot.gravity_compensation(&x0)?;
    // Priority order: left wrist, right wrist, then the effort takes what is left.
    let tasks: Vec<Box<dyn Task>> = vec![
        Box::new(FrameReach::new(robot.frame("l_wrist")?, [0.25, 0.20, 0.10], Timing::Final, 1.0)?),
        Box::new(FrameReach::new(robot.frame("r_wrist")?, [0.25, -0.20, 0.10], Timing::Final, 1.0)?),
        Box::new(Effort::new(robot.nv(), 1e-3)?),
    ];
    let problem = Problem::new(robot.dynamics(), x0, 50, tasks, u0)?;
    let settings = Settings::builder().max_iterations(100).build()?;
    let solution = Hddp::new(problem, settings)?.solve()?;
    println!(
        "{} after {} iterations ({:.1} ms):",
        solution.status,
        solution.iterations,
        solution.solve_time.as_secs_f64() * 1e3
    );
    for (name, cost) in solution.task_names.iter().zip(&solution.costs) {
        println!("  {name:<16} {cost:.3e}");
    }
    Ok(())
}

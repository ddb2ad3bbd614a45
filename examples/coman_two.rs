use hddp::generated;
use hddp::problem::Problem;
use hddp::solver::{Hddp, Ilqr, Settings};
use hddp::tasks::{Effort, FrameReach, Task, Timing, WeightedSum};

fn main() -> hddp::Result<()> {
    let robot = generated::robot("coman")?;
    let n = robot.nv();
    let x0 = vec![0.0; 2 * n];
    let mut g = vec![0.0; n];
    robot.gravity(&mut robot.gravity_workspace()?, &x0[..n], &mut g)?;
    let w: f64 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(1e-3);
    let mk = || -> hddp::Result<Vec<Box<dyn Task>>> { Ok(vec![
        Box::new(FrameReach::generated(robot, "l_wrist", [0.25, 0.3, 0.1], Timing::Final, 1.0)?) as Box<dyn Task>,
        Box::new(Effort::new(n, w)?),
    ])};
    let verbose = std::env::args().any(|a| a == "-v");
    let settings = Settings::builder().verbose(verbose).max_iterations(300).build()?;
    let sol = Hddp::new(Problem::new(robot.dynamics(), x0.clone(), 50, mk()?, g.clone())?, settings.clone())?.solve()?;
    println!("HDDP {} after {} its: {:?}", sol.status, sol.iterations, sol.costs);
    let mut t = mk()?; let e = t.pop().unwrap();
    let ws: Box<dyn Task> = Box::new(WeightedSum::of_hierarchy(1e4, t, e)?);
    let sol = Ilqr::new(Problem::new(robot.dynamics(), x0, 50, vec![ws], g)?, settings)?.solve()?;
    println!("iLQR {} after {} its: {:?}", sol.status, sol.iterations, sol.costs);
    Ok(())
}

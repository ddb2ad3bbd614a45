//! scratch
use hddp::generated;
use hddp::paper::{self, Ending};
use hddp::solver::{Hddp, Settings};
use std::time::Instant;

#[test]
fn timing() {
    let robot = generated::robot("coman").unwrap();
    for n in [50usize, 2000] {
        let tasks = paper::hierarchy(robot, &paper::test1(), &[], Ending::Paper).unwrap();
        let p = paper::problem_with_horizon(robot, tasks, n).unwrap();
        let t = Instant::now();
        let s = Hddp::new(p, Settings::builder().max_iterations(10).build().unwrap()).unwrap().solve().unwrap();
        eprintln!("N={n} {:?} {} its {:?} costs {:?}", t.elapsed(), s.iterations, s.status, s.costs);
    }
}

//! The multi-threaded linearization (`Settings::threads`) changes nothing but the speed: the
//! same iterates, bitwise, for any thread count (the same error from the first failing step,
//! whichever thread met it: `robustness_solver.rs`).

use hddp::experiments::paper::{self, Ending};
use hddp::robots;
use hddp::solver::{Hddp, Settings, Solution};
use nalgebra::DVector;

fn test2_solution(threads: usize) -> Solution {
    let robot = robots::robot("coman").unwrap();
    let problem = paper::problem(robot, paper::hierarchy(robot, &paper::test2(), &[], Ending::Paper).unwrap()).unwrap();
    let settings = Settings::builder().max_iterations(8).threads(threads).build().unwrap();
    Hddp::new(problem, settings).unwrap().solve().unwrap()
}

fn bits(v: &[DVector<f64>]) -> Vec<u64> {
    v.iter().flat_map(|x| x.iter().map(|e| e.to_bits())).collect()
}

#[test]
fn test2_iterates_are_bitwise_identical_for_one_two_and_three_threads() {
    let one = test2_solution(1);
    assert!(one.log.iter().filter(|e| e.accepted).count() >= 4, "the comparison needs accepted steps");
    for threads in [2, 3] {
        let other = test2_solution(threads);
        assert_eq!(bits(&other.trajectory.controls), bits(&one.trajectory.controls), "{threads} threads: controls");
        assert_eq!(bits(&other.trajectory.states), bits(&one.trajectory.states), "{threads} threads: states");
        for (a, b) in one.log.iter().zip(&other.log) {
            let same = a.costs.iter().zip(&b.costs).all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(
                same && a.steps == b.steps,
                "{threads} threads, iteration {}: {:?} vs {:?}",
                a.iteration,
                b.costs,
                a.costs
            );
        }
    }
}

#[test]
fn the_lagrangian_curvatures_differences_are_bitwise_identical_for_one_two_and_three_threads() {
    // Test 1 with the final pull and the Lagrangian curvature, whose second derivatives are
    // shared out step by step like the Jacobians: the same iterates, bitwise.
    let solve = |threads: usize| {
        let robot = robots::robot("coman").unwrap();
        let problem =
            paper::problem(robot, paper::hierarchy(robot, &paper::test1(), &[], Ending::Paper).unwrap()).unwrap();
        let settings = Settings::builder()
            .max_iterations(40)
            .final_pull(true)
            .lagrangian_curvature(true)
            .threads(threads)
            .build()
            .unwrap();
        Hddp::new(problem, settings).unwrap().solve().unwrap()
    };
    let one = solve(1);
    assert!(one.log.iter().any(|e| e.curvature > 0.0), "the curvature never applied in 40 iterations");
    for threads in [2, 3] {
        let other = solve(threads);
        assert_eq!(bits(&other.trajectory.controls), bits(&one.trajectory.controls), "{threads} threads: controls");
        let curvature = |s: &Solution| s.log.iter().map(|e| e.curvature).collect::<Vec<_>>();
        assert_eq!(curvature(&other), curvature(&one), "{threads} threads: the curvature's weights");
    }
}

#[test]
fn a_thread_count_out_of_range_is_refused_naming_the_field() {
    for bad in [0, 65] {
        let err = Settings::builder().threads(bad).build().unwrap_err().to_string();
        assert!(err.contains("threads") && err.contains("1..=64"), "{err}");
    }
}

//! HDDP against the independent NLP cascade of `tests/reference/` (IPOPT on the same dynamics
//! and tasks, `scripts/codegen reference`): on the compatible Test 3 it converges, from the
//! paper's start, to the reference optimum; on every test the reference optimum is a fixed
//! point: warm-started there, HDDP keeps every higher task within its bound and the lowest
//! task within 1% of the reference after 100 iterations (it does not walk away from the
//! lexicographic optimum).

use hddp::problem::file::{parse, Overrides, ProblemSpec};
use hddp::solver::{Solution, COST_ROUNDOFF};
use serde_json::Value;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The problem file of a reference and the reference itself.
fn load(name: &str) -> (ProblemSpec, Value) {
    let reference: Value =
        serde_json::from_str(&std::fs::read_to_string(root().join(format!("tests/reference/{name}.json"))).unwrap())
            .unwrap();
    let path = root().join(reference["problem"]["path"].as_str().unwrap());
    let spec = parse(&std::fs::read_to_string(&path).unwrap()).unwrap().resolve(Overrides::default()).unwrap();
    (spec, reference)
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn controls(reference: &Value) -> Vec<Vec<f64>> {
    reference["controls"].as_array().unwrap().iter().map(numbers).collect()
}

/// Every higher task within the reference's stage optimum up to the solver's resolution: the
/// relative tolerance `tol_rel` of a task outside its absolute tolerance (its convergence test),
/// plus twice `tol_abs` (the line search's bound, [`hddp::solver::higher_bound`], lets a task
/// rise to its best cost so far plus `tol_abs`, from a start itself within `tol_abs` of the
/// optimum), and round-off that may creep by `COST_ROUNDOFF` per iteration; the lowest task
/// within `rel` of the reference's.
fn assert_at_reference(what: &str, solution: &Solution, spec: &ProblemSpec, reference: &Value, rel: f64) {
    let (tol_abs, tol_rel) = (spec.settings.tol_abs, spec.settings.tol_rel);
    assert_eq!(reference["tol_abs"].as_f64(), Some(tol_abs), "{what}: the reference's tol_abs");
    let stages = reference["stages"].as_array().unwrap();
    let last = stages.len() - 1;
    for (j, stage) in stages[..last].iter().enumerate() {
        let creep = (1.0 + COST_ROUNDOFF).powi(solution.iterations as i32);
        let optimum = stage["optimum"].as_f64().unwrap();
        let bound = (optimum * (1.0 + tol_rel) + 2.0 * tol_abs) * creep;
        assert!(
            solution.costs[j] <= bound,
            "{what}: task {} ({}) at {:e}, above the reference optimum's bound {bound:e}",
            j + 1,
            solution.task_names[j],
            solution.costs[j]
        );
    }
    let (ours, theirs) = (solution.costs[last], stages[last]["optimum"].as_f64().unwrap());
    assert!(
        (ours - theirs).abs() <= rel * theirs,
        "{what}: lowest task ({}) at {ours:e}, the reference's is {theirs:e} (more than {rel} apart)",
        solution.task_names[last]
    );
}

#[test]
fn test3_converges_to_the_reference_optimum_from_the_papers_start() {
    let (spec, reference) = load("test3");
    let solution = spec.solve().unwrap();
    assert_eq!(solution.status.to_string(), "converged", "{:?}", solution.costs);
    assert!(solution.iterations <= 50, "{} iterations", solution.iterations);
    assert_at_reference("test 3 from gravity compensation", &solution, &spec, &reference, 0.01);
}

#[test]
fn the_reference_optimum_is_a_fixed_point_of_every_test() {
    for name in ["test1", "test2", "test3"] {
        let (mut spec, reference) = load(name);
        spec.settings.max_iterations = 100;
        let solution = spec.solve_from(Some(controls(&reference))).unwrap();
        assert_at_reference(&format!("{name} warm-started at the reference"), &solution, &spec, &reference, 0.01);
    }
}

#[test]
fn test3_with_the_urdf_torque_limits_converges_to_the_same_optimum() {
    // The reference's torques stay far inside CoMan's 50 N m, so the bounded problem has the
    // same lexicographic optimum; the bounds bind on the way there.
    let (mut spec, reference) = load("test3");
    let limits: Vec<f64> = spec.robot.native_model().unwrap().joints().iter().map(|j| j.limits.effort).collect();
    let largest = reference["max_abs_tau"].as_f64().unwrap();
    assert!(limits.iter().all(|&l| l > 2.0 * largest), "the reference's torques ({largest} N m) near the limits");
    spec.torque_limits = Some(limits.clone());
    let solution = spec.solve().unwrap();
    assert_eq!(solution.status.to_string(), "converged", "{:?}", solution.costs);
    assert!(solution.iterations <= 50, "{} iterations", solution.iterations);
    for u in &solution.trajectory.controls {
        assert!(u.iter().zip(&limits).all(|(v, l)| v.abs() <= *l), "a torque beyond its limit: {u}");
    }
    assert_at_reference("test 3 with torque limits", &solution, &spec, &reference, 0.01);
}

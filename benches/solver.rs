//! The solvers on the paper's Test 2 (CoMan, N = 50, K = 4: three reaches and effort):
//! one linearization (on one and two threads, also pulled, with the Lagrangian curvature), one backward pass (also with torque bounds,
//! with `gradient_in_range`, and with and without the Euler structure), one forward pass, and
//! whole solves.
//! `cargo bench --bench solver`.

use criterion::{criterion_group, criterion_main, Criterion};
use hddp::experiments::paper::{self, Ending};
use hddp::robots;
use hddp::solver::{Hddp, Ilqr, Settings};

fn bench(c: &mut Criterion) {
    let robot = robots::robot("coman").expect("generated/coman");
    let test = paper::test2();
    let settings = Settings::default();
    let mut hddp = Hddp::new(
        paper::problem(robot, paper::hierarchy(robot, &test, &[], Ending::Paper).unwrap()).unwrap(),
        settings.clone(),
    )
    .unwrap();
    hddp.reset().unwrap();
    hddp.linearize().unwrap();
    assert_eq!(hddp.backward_pass().unwrap(), hddp::solver::BackwardOutcome::Solved);
    let mut g = c.benchmark_group("test2_hddp");
    g.bench_function("linearize", |b| b.iter(|| hddp.linearize().unwrap()));
    g.bench_function("backward_pass", |b| b.iter(|| hddp.backward_pass().unwrap()));
    // Step sizes 0 replay the nominal trajectory: a full, finite rollout.
    g.bench_function("forward_pass", |b| b.iter(|| hddp.forward_pass(&[0.0; 4]).unwrap()[0]));
    g.finish();

    let mut ilqr =
        Ilqr::new(paper::problem(robot, paper::weighted(robot, &test, &[], 100.0).unwrap()).unwrap(), settings.clone())
            .unwrap();
    ilqr.reset().unwrap();
    ilqr.linearize().unwrap();
    let mut g = c.benchmark_group("test2_weighted_ilqr");
    g.bench_function("linearize", |b| b.iter(|| ilqr.linearize().unwrap()));
    g.bench_function("backward_pass", |b| b.iter(|| ilqr.backward_pass().unwrap()));
    g.bench_function("forward_pass", |b| b.iter(|| ilqr.forward_pass(&[0.0]).unwrap()[0]));
    g.finish();

    // The same linearization on 1 and 2 threads (Settings::threads), in the same run: at the
    // start, and at the first iterate whose linearization includes the effort's Lagrangian
    // curvature (the final pull's target met: iteration 18 of 25).
    let mut g = c.benchmark_group("test2_linearize_threads");
    for threads in [1, 2] {
        let st = Settings::builder().threads(threads).build().unwrap();
        let mut solver =
            Hddp::new(paper::problem(robot, paper::hierarchy(robot, &test, &[], Ending::Paper).unwrap()).unwrap(), st)
                .unwrap();
        solver.reset().unwrap();
        g.bench_function(format!("{threads}_threads"), |b| b.iter(|| solver.linearize().unwrap()));
        while solver.log().last().is_none_or(|l| l.curvature == 0.0) {
            assert_eq!(solver.iterate().unwrap(), None, "Test 2 stopped before its curvature began");
        }
        g.bench_function(format!("pulled_{threads}_threads"), |b| b.iter(|| solver.linearize().unwrap()));
    }
    g.finish();

    // The backward passes with the dense products and with the semi-implicit Euler structure
    // (Settings::euler_structure), in the same run: HDDP at the start (three factored reaches,
    // the effort dense) and pulled (the target and the effort dense, with the effort's
    // curvature: the first iterate that has it), and the weighted iLQR.
    let mut g = c.benchmark_group("test2_euler_structure");
    for euler in [false, true] {
        let name = if euler { "euler" } else { "dense" };
        let st = Settings::builder().euler_structure(euler).build().unwrap();
        let hierarchy = paper::hierarchy(robot, &test, &[], Ending::Paper).unwrap();
        let mut solver = Hddp::new(paper::problem(robot, hierarchy).unwrap(), st.clone()).unwrap();
        solver.reset().unwrap();
        solver.linearize().unwrap();
        g.bench_function(format!("{name}_hddp_backward_pass"), |b| b.iter(|| solver.backward_pass().unwrap()));
        while solver.log().last().is_none_or(|l| l.curvature == 0.0) {
            assert_eq!(solver.iterate().unwrap(), None, "Test 2 stopped before its curvature began");
        }
        solver.linearize().unwrap();
        g.bench_function(format!("{name}_pulled_hddp_backward_pass"), |b| b.iter(|| solver.backward_pass().unwrap()));
        let weighted = paper::weighted(robot, &test, &[], 100.0).unwrap();
        let mut ilqr = Ilqr::new(paper::problem(robot, weighted).unwrap(), st).unwrap();
        ilqr.reset().unwrap();
        ilqr.linearize().unwrap();
        g.bench_function(format!("{name}_ilqr_backward_pass"), |b| b.iter(|| ilqr.backward_pass().unwrap()));
    }
    g.finish();

    // The bounded backward pass (|u| <= 50 N m, the URDF's limits) against the unbounded one,
    // at the same nominal: the bounded solve's iterate after 8 iterations, where the bounds
    // bind. That solve pulls from the nominal (`pull_interpolated` off): from the interpolated
    // start no torque comes near 50 N m.
    let limit = 50.0;
    let nu = robot.nv();
    let bounds = || hddp::problem::ControlBounds::new(vec![-limit; nu], vec![limit; nu], nu).unwrap();
    let problem = || paper::problem(robot, paper::hierarchy(robot, &test, &[], Ending::Paper).unwrap()).unwrap();
    let from_nominal = Settings::builder().pull_interpolated(false).build().unwrap();
    let mut bounded = Hddp::new(problem().with_control_bounds(bounds()).unwrap(), from_nominal).unwrap();
    bounded.reset().unwrap();
    for _ in 0..8 {
        bounded.iterate().unwrap();
    }
    let controls: Vec<Vec<f64>> = bounded.current().0.controls.iter().map(|u| u.as_slice().to_vec()).collect();
    let at_limit = controls.iter().flatten().filter(|v| v.abs() >= limit).count();
    assert!(at_limit > 0, "the bounds do not bind at the benchmark's nominal");
    let mut g = c.benchmark_group("test2_bounds");
    for (name, with_bounds) in [("unbounded_backward_pass", false), ("bounded_backward_pass", true)] {
        let mut p = problem().with_initial_controls(controls.clone()).unwrap();
        if with_bounds {
            p = p.with_control_bounds(bounds()).unwrap();
        }
        let mut solver = Hddp::new(p, settings.clone()).unwrap();
        solver.reset().unwrap();
        solver.linearize().unwrap();
        g.bench_function(name, |b| b.iter(|| solver.backward_pass().unwrap()));
    }
    g.finish();

    // The backward pass with and without Settings::gradient_in_range, at the same nominal
    // (the start), in the same run.
    let mut g = c.benchmark_group("test2_gradient_in_range");
    for on in [false, true] {
        let st = Settings::builder().gradient_in_range(on).build().unwrap();
        let mut solver = Hddp::new(problem(), st).unwrap();
        solver.reset().unwrap();
        solver.linearize().unwrap();
        let name = if on { "with_backward_pass" } else { "without_backward_pass" };
        g.bench_function(name, |b| b.iter(|| solver.backward_pass().unwrap()));
    }
    g.finish();

    let mut g = c.benchmark_group("test2_solve");
    g.sample_size(10);
    let capped = Settings::builder().max_iterations(50).build().unwrap();
    let mut solver =
        Hddp::new(paper::problem(robot, paper::hierarchy(robot, &test, &[], Ending::Paper).unwrap()).unwrap(), capped)
            .unwrap();
    g.bench_function("hddp_50_iterations", |b| b.iter(|| solver.solve().unwrap().iterations));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

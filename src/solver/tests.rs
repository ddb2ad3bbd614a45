//! Strict priorities, proven on linear-quadratic problems: one HDDP iteration without
//! regularization equals the lexicographic least-squares solution over the whole horizon,
//! computed independently here by a cascade of SVDs on the stacked residuals. The same holds
//! for the dense POC baseline. Injected faults (no null-space projection, value functions
//! without feedback) must break the equality, which shows that the comparison can fail.

use super::hierarchical::Fault;
use super::{DensePoc, Hddp, Settings, Solution};
use crate::dynamics::LinearSystem;
use crate::problem::Problem;
use crate::tasks::{LinearResidual, Task, Timing};
use nalgebra::{DMatrix, DVector, SVD};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// A seeded stream of matrices with entries uniform in [-1, 1].
struct Stream(StdRng);

impl Stream {
    fn new(seed: u64) -> Self {
        Stream(StdRng::seed_from_u64(seed))
    }

    fn matrix(&mut self, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| self.0.random_range(-1.0..=1.0))
    }
}

/// One least-squares task: `w |C x + D u - r|^2`, running or final.
#[derive(Clone)]
struct Spec {
    timing: Timing,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
    r: DVector<f64>,
    w: f64,
}

impl Spec {
    fn task(&self, k: usize) -> Box<dyn Task> {
        Box::new(
            LinearResidual::new(
                format!("task {}", k + 1),
                self.timing,
                self.c.clone(),
                self.d.clone(),
                self.r.clone(),
                self.w,
            )
            .unwrap(),
        )
    }
}

struct Lq {
    system: LinearSystem,
    x0: DVector<f64>,
    u0: Vec<Vec<f64>>,
    horizon: usize,
    specs: Vec<Spec>,
}

impl Lq {
    fn problem(&self) -> Problem<LinearSystem> {
        let tasks = self.specs.iter().enumerate().map(|(k, s)| s.task(k)).collect();
        Problem::new(self.system.clone(), self.x0.as_slice().to_vec(), self.horizon, tasks, self.u0[0].clone())
            .unwrap()
            .with_initial_controls(self.u0.clone())
            .unwrap()
    }

    /// The lexicographic optimum of the stacked controls, by SVD cascades on the residuals.
    fn lexicographic_optimum(&self) -> DVector<f64> {
        let (a, b) = (self.system.a(), self.system.b());
        let (nx, nu, n) = (a.nrows(), b.ncols(), self.horizon);
        let m = nu * n;
        // x_i = phi_i + S_i dU, with phi the rollout of the initial controls u0 and U = u0 + dU.
        let mut phi = vec![self.x0.clone()];
        let mut s = vec![DMatrix::zeros(nx, m)];
        for i in 0..n {
            phi.push(a * &phi[i] + b * DVector::from_column_slice(&self.u0[i]) + self.system.c());
            let mut next = a * &s[i];
            next.view_mut((0, i * nu), (nx, nu)).copy_from(b);
            s.push(next);
        }
        let mut z = DVector::zeros(m);
        let mut basis = DMatrix::identity(m, m);
        for spec in &self.specs {
            let (rows_a, rows_b) = stacked_residual(spec, &phi, &s, &self.u0, n);
            let free = basis.ncols();
            if free == 0 {
                break;
            }
            let reduced = &rows_a * &basis;
            let rhs = &rows_b - &rows_a * &z;
            // Square it up with zero rows so that V is complete.
            let mut square = DMatrix::zeros(reduced.nrows().max(free), free);
            square.view_mut((0, 0), (reduced.nrows(), free)).copy_from(&reduced);
            let svd = SVD::new(square, true, true);
            let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
            let top = svd.singular_values.max();
            let mut y = DVector::zeros(free);
            let mut null = Vec::new();
            for (j, &sigma) in svd.singular_values.iter().enumerate() {
                let v = vt.row(j).transpose();
                if sigma > 1e-9 * top {
                    let uj = u.column(j).rows(0, reduced.nrows()).into_owned();
                    y += v * (uj.dot(&rhs) / sigma);
                } else {
                    null.push(v);
                }
            }
            z += &basis * y;
            basis = if null.is_empty() { DMatrix::zeros(m, 0) } else { &basis * DMatrix::from_columns(&null) };
        }
        let mut u = z;
        for i in 0..n {
            let mut ui = u.rows_mut(i * nu, nu);
            ui += DVector::from_column_slice(&self.u0[i]);
        }
        u
    }
}

/// `A dU - b` stacking the task's weighted residuals, at `dU` around `u0`.
fn stacked_residual(
    spec: &Spec,
    phi: &[DVector<f64>],
    s: &[DMatrix<f64>],
    u0: &[Vec<f64>],
    n: usize,
) -> (DMatrix<f64>, DVector<f64>) {
    let sw = spec.w.sqrt();
    let nu = spec.d.ncols();
    let m = nu * n;
    let mut blocks: Vec<(DMatrix<f64>, DVector<f64>)> = Vec::new();
    if spec.timing.running() {
        for i in 0..n {
            let mut a = &spec.c * &s[i];
            let mut av = a.view_mut((0, i * nu), (spec.r.len(), nu));
            av += &spec.d;
            a *= sw;
            let b = (&spec.r - &spec.c * &phi[i] - &spec.d * DVector::from_column_slice(&u0[i])) * sw;
            blocks.push((a, b));
        }
    }
    if spec.timing.final_() {
        blocks.push((&spec.c * &s[n] * sw, (&spec.r - &spec.c * &phi[n]) * sw));
    }
    let rows: usize = blocks.iter().map(|(a, _)| a.nrows()).sum();
    let (mut a, mut b) = (DMatrix::zeros(rows, m), DVector::zeros(rows));
    let mut r0 = 0;
    for (ab, bb) in blocks {
        a.view_mut((r0, 0), (ab.nrows(), m)).copy_from(&ab);
        b.rows_mut(r0, bb.len()).copy_from(&bb);
        r0 += ab.nrows();
    }
    (a, b)
}

/// A robot-like linear problem: `joints` joints, semi-implicit Euler with step `dt`, two
/// final "reaching" tasks of 3 rows on q (conflicting when 6 > joints), an optional running
/// posture task on q, and effort at the bottom.
fn robot_like(joints: usize, horizon: usize, dt: f64, running: bool, seed: u64) -> Lq {
    let mut rng = Stream::new(seed);
    let g = rng.matrix(joints, joints);
    let mass = &g * g.transpose() * 0.5 + DMatrix::identity(joints, joints) * 0.05;
    let system = LinearSystem::double_integrator(&mass.try_inverse().unwrap(), dt).unwrap();
    let nx = 2 * joints;
    let reach = |rng: &mut Stream| {
        let mut c = DMatrix::zeros(3, nx);
        c.view_mut((0, 0), (3, joints)).copy_from(&(rng.matrix(3, joints) * 0.3));
        Spec { timing: Timing::Final, c, d: DMatrix::zeros(3, joints), r: rng.matrix(3, 1).column(0) * 0.2, w: 1.0 }
    };
    let mut specs = vec![reach(&mut rng), reach(&mut rng)];
    if running {
        let mut c = DMatrix::zeros(2, nx);
        c.view_mut((0, 0), (2, joints)).copy_from(&rng.matrix(2, joints));
        specs.push(Spec {
            timing: Timing::Running,
            c,
            d: DMatrix::zeros(2, joints),
            r: rng.matrix(2, 1).column(0) * 0.1,
            w: 3.0,
        });
    }
    specs.push(Spec {
        timing: Timing::Running,
        c: DMatrix::zeros(joints, nx),
        d: DMatrix::identity(joints, joints),
        r: DVector::zeros(joints),
        w: 1e-4,
    });
    let x0 = rng.matrix(nx, 1).column(0) * 0.1;
    let u0 = vec![rng.matrix(joints, 1).column(0).as_slice().to_vec(); horizon];
    Lq { system, x0, u0, horizon, specs }
}

fn one_step_settings() -> Settings {
    Settings::builder().max_iterations(1).lambda_init(0.0).mu_init(0.0).tol_abs(0.0).tol_rel(0.0).build().unwrap()
}

fn stacked(solution: &Solution) -> DVector<f64> {
    let parts: Vec<f64> = solution.trajectory.controls.iter().flat_map(|u| u.iter().copied()).collect();
    DVector::from_vec(parts)
}

fn relative_gap(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    (a - b).norm() / b.norm()
}

fn hddp_step(lq: &Lq, fault: Fault) -> Solution {
    let mut solver = Hddp::new(lq.problem(), one_step_settings()).unwrap();
    solver.inject(fault);
    solver.solve().unwrap()
}

fn check_equal_to_dense(lq: &Lq, what: &str) {
    let reference = lq.lexicographic_optimum();
    let hddp = hddp_step(lq, Fault::None);
    assert!(hddp.log[0].accepted, "{what}: first step rejected");
    assert!(hddp.log[0].steps.iter().all(|&s| s == 1.0 || s == 0.0), "{what}: steps {:?}", hddp.log[0].steps);
    let gap = relative_gap(&stacked(&hddp), &reference);
    assert!(gap < 1e-9, "{what}: HDDP differs from the lexicographic optimum by {gap:e}");
    let mut poc = DensePoc::new(lq.problem(), one_step_settings()).unwrap();
    let gap = relative_gap(&stacked(&poc.solve().unwrap()), &reference);
    assert!(gap < 1e-9, "{what}: dense POC differs from the lexicographic optimum by {gap:e}");
}

#[test]
fn conflicting_final_tasks_give_the_lexicographic_optimum() {
    // 4 joints, two 3-D final tasks: task 2 can only use what task 1 leaves.
    check_equal_to_dense(&robot_like(4, 12, 0.05, false, 1), "conflicting");
}

#[test]
fn compatible_final_tasks_give_the_lexicographic_optimum() {
    check_equal_to_dense(&robot_like(7, 12, 0.05, false, 2), "compatible");
}

#[test]
fn running_and_final_tasks_give_the_lexicographic_optimum() {
    check_equal_to_dense(&robot_like(5, 10, 0.05, true, 3), "running");
}

/// An under-actuated chain: 4 joints driven through 2 inputs, two 3-row final tasks on `(q, v)`
/// and effort. No single step can correct a task, so every step relies on the value functions
/// the backward pass propagates (with position-only tasks on a fully actuated robot the last
/// step corrects everything and the earlier value functions vanish).
fn underactuated(seed: u64) -> Lq {
    let mut rng = Stream::new(seed);
    let joints = 4;
    let g = rng.matrix(joints, joints);
    let mass = &g * g.transpose() * 0.5 + DMatrix::identity(joints, joints) * 0.05;
    let full = LinearSystem::double_integrator(&mass.try_inverse().unwrap(), 0.05).unwrap();
    let b = full.b() * rng.matrix(joints, 2);
    let system = LinearSystem::new(full.a().clone(), b, DVector::zeros(2 * joints)).unwrap();
    let mut specs: Vec<Spec> = (0..2)
        .map(|_| Spec {
            timing: Timing::Final,
            c: rng.matrix(3, 2 * joints) * 0.3,
            d: DMatrix::zeros(3, 2),
            r: rng.matrix(3, 1).column(0) * 0.2,
            w: 1.0,
        })
        .collect();
    specs.push(Spec {
        timing: Timing::Running,
        c: DMatrix::zeros(2, 2 * joints),
        d: DMatrix::identity(2, 2),
        r: DVector::zeros(2),
        w: 1e-3,
    });
    let x0 = rng.matrix(2 * joints, 1).column(0) * 0.1;
    let u0 = vec![rng.matrix(2, 1).column(0).as_slice().to_vec(); 15];
    Lq { system, x0, u0, horizon: 15, specs }
}

#[test]
fn tasks_that_need_several_steps_give_the_lexicographic_optimum() {
    check_equal_to_dense(&underactuated(7), "under-actuated");
    check_equal_to_dense(&underactuated(8), "under-actuated");
}

#[test]
fn robot_scaled_problem_keeps_the_lexicographic_optimum() {
    // dt = 5 ms and N = 50 as on CoMan: the final tasks reach the torques through dt^2, so
    // their curvature in u is ~1e-9 of the effort's at the last steps and far less before.
    check_equal_to_dense(&robot_like(6, 50, 0.005, true, 4), "robot-scaled");
}

#[test]
fn holding_the_gradient_outside_the_range_keeps_every_lq_step_exact() {
    // Settings::gradient_in_range: on LQ problems each task's gradient lies in its curvature's
    // range (to round-off), so the one step is still the lexicographic optimum.
    let cases = [
        ("conflicting", robot_like(4, 12, 0.05, false, 1)),
        ("running", robot_like(5, 10, 0.05, true, 3)),
        ("under-actuated", underactuated(7)),
        ("robot-scaled", robot_like(6, 50, 0.005, true, 4)),
    ];
    for (what, lq) in cases {
        let mut settings = one_step_settings();
        settings.gradient_in_range = true;
        let solution = Hddp::new(lq.problem(), settings).unwrap().solve().unwrap();
        assert!(solution.log[0].accepted, "{what}: first step rejected");
        let gap = relative_gap(&stacked(&solution), &lq.lexicographic_optimum());
        assert!(gap < 1e-9, "{what}: with gradient_in_range HDDP differs from the lexicographic optimum by {gap:e}");
    }
}

#[test]
fn the_comparison_detects_a_missing_projector_or_a_wrong_value_update() {
    let lq = underactuated(5);
    let reference = lq.lexicographic_optimum();
    let correct = relative_gap(&stacked(&hddp_step(&lq, Fault::None)), &reference);
    let no_projection = relative_gap(&stacked(&hddp_step(&lq, Fault::NoProjection)), &reference);
    let no_feedback = relative_gap(&stacked(&hddp_step(&lq, Fault::NoFeedbackInValue)), &reference);
    eprintln!("gap to the lexicographic optimum: correct {correct:e}, no projection {no_projection:e}, no feedback in V {no_feedback:e}");
    assert!(correct < 1e-9, "correct variant: {correct:e}");
    assert!(no_projection > 1e-3, "without projection the gap is only {no_projection:e}");
    assert!(no_feedback > 1e-3, "without feedback in V the gap is only {no_feedback:e}");
}

#[test]
fn the_test_problems_are_discriminating() {
    // Swapping the two conflicting tasks changes the optimum a lot: a solver that ignored the
    // order, or traded task 1 for task 2, could not match both references.
    let lq = robot_like(4, 12, 0.05, false, 6);
    let mut swapped = robot_like(4, 12, 0.05, false, 6);
    swapped.specs.swap(0, 1);
    let (a, b) = (lq.lexicographic_optimum(), swapped.lexicographic_optimum());
    assert!(relative_gap(&a, &b) > 1e-2, "order does not matter here: {:e}", relative_gap(&a, &b));
    let hddp = Hddp::new(swapped.problem(), one_step_settings()).unwrap().solve().unwrap();
    assert!(relative_gap(&stacked(&hddp), &b) < 1e-9);
    // Task 1 reaches its own optimum (zero: it is reachable alone) despite the conflict.
    let first = Hddp::new(lq.problem(), one_step_settings()).unwrap().solve().unwrap();
    assert!(first.costs[0] < 1e-20 && first.costs[1] > 1e-3, "costs {:?}", first.costs);
}

#[test]
fn lambda_min_is_a_floor_of_the_schedule_and_off_by_default() {
    let lq = robot_like(3, 12, 0.01, true, 7);
    let run = |floor: f64| {
        let settings = Settings::builder().max_iterations(20).lambda_init(1.0).lambda_min(floor).build().unwrap();
        Hddp::new(lq.problem(), settings).unwrap().solve().unwrap()
    };
    let free = run(0.0);
    let lowest = |s: &Solution| s.log.iter().flat_map(|e| e.lambda.iter().copied()).fold(f64::INFINITY, f64::min);
    assert_eq!(lowest(&free), 0.0, "without a floor the schedule switches lambda off");
    let floored = run(1e-3);
    assert!(lowest(&floored) >= 1e-3, "lambda fell to {:e} below the floor 1e-3", lowest(&floored));
    for bad in [-1.0, f64::NAN, 1e11] {
        let err = Settings::builder().lambda_min(bad).build().unwrap_err().to_string();
        assert!(err.contains("lambda_min"), "{err}");
    }
}

#[test]
fn an_interrupted_solve_says_after_how_many_iterations() {
    let lq = robot_like(3, 12, 0.01, true, 8);
    let settings = Settings::builder().max_iterations(50).tol_abs(0.0).tol_rel(0.0).build().unwrap();
    let mut solver = Hddp::new(lq.problem(), settings).unwrap();
    let mut asked = 0;
    let err = solver
        .solve_interruptible(&mut || {
            asked += 1;
            asked <= 3
        })
        .unwrap_err();
    assert!(matches!(err, crate::Error::Interrupted { iterations: 3 }), "{err}");
    assert!(solver.solve_interruptible(&mut || true).is_ok(), "a solver interrupted once solves again");
}

/// `lq`'s problem with the bounds `lower <= u_j <= upper` on every control.
fn bounded(lq: &Lq, lower: f64, upper: f64) -> Problem<LinearSystem> {
    let nu = lq.system.b().ncols();
    let bounds = crate::problem::ControlBounds::new(vec![lower; nu], vec![upper; nu], nu).unwrap();
    lq.problem().with_control_bounds(bounds).unwrap()
}

#[test]
fn bounds_that_never_bind_change_nothing() {
    let lq = robot_like(4, 12, 0.05, false, 1);
    let settings = Settings::builder().max_iterations(20).build().unwrap();
    let free = Hddp::new(lq.problem(), settings.clone()).unwrap().solve().unwrap();
    let wide = Hddp::new(bounded(&lq, -1e9, 1e9), settings).unwrap().solve().unwrap();
    assert_eq!(free.trajectory.controls, wide.trajectory.controls);
    assert_eq!(free.costs, wide.costs);
}

/// The box-constrained least squares `min |A dU - b|^2` over `lo <= u0 + dU <= hi`, by
/// projected gradient (convex: it converges to the optimum), as the reference of the top task.
fn box_least_squares(a: &DMatrix<f64>, b: &DVector<f64>, u0: &DVector<f64>, lo: f64, hi: f64) -> f64 {
    let lipschitz = 2.0 * a.norm_squared(); // >= 2 sigma_max^2
    let mut du = DVector::zeros(a.ncols());
    for _ in 0..200_000 {
        let g = a.transpose() * (a * &du - b) * 2.0;
        du -= g / lipschitz;
        for (d, &u) in du.iter_mut().zip(u0.iter()) {
            *d = (u + *d).clamp(lo, hi) - u;
        }
    }
    (a * &du - b).norm_squared()
}

#[test]
fn bounded_hddp_meets_a_task_as_well_as_the_bounds_allow() {
    // Task 1 alone would need larger controls than the bounds allow: the top task is then the
    // box-constrained least squares, whose optimum a projected gradient finds independently.
    let mut lq = robot_like(4, 12, 0.05, false, 1);
    lq.specs.remove(1); // task 1, then effort
    let reference_free = lq.lexicographic_optimum();
    let largest = reference_free.amax();
    let (lo, hi) = (-0.3 * largest, 0.3 * largest);
    let settings =
        Settings::builder().max_iterations(200).tol_abs(0.0).tol_rel(0.0).release_clamps(true).build().unwrap();
    let solution = Hddp::new(bounded(&lq, lo, hi), settings).unwrap().solve().unwrap();
    let u = stacked(&solution);
    assert!(u.iter().all(|&v| v >= lo && v <= hi), "a control outside [{lo}, {hi}]");
    assert!(u.iter().filter(|&&v| v == lo || v == hi).count() > 0, "no bound is active");
    // The reference, from the same stacked residual as the unbounded optimum.
    let (a, b) = (lq.system.a(), lq.system.b());
    let (nx, nu, n) = (a.nrows(), b.ncols(), lq.horizon);
    let mut phi = vec![lq.x0.clone()];
    let mut s = vec![DMatrix::zeros(nx, nu * n)];
    for i in 0..n {
        phi.push(a * &phi[i] + b * DVector::from_column_slice(&lq.u0[i]) + lq.system.c());
        let mut next = a * &s[i];
        next.view_mut((0, i * nu), (nx, nu)).copy_from(b);
        s.push(next);
    }
    let (ra, rb) = stacked_residual(&lq.specs[0], &phi, &s, &lq.u0, n);
    let u0 = DVector::from_iterator(nu * n, lq.u0.iter().flat_map(|u| u.iter().copied()));
    let best = box_least_squares(&ra, &rb, &u0, lo, hi);
    assert!(best > 1e-6, "the bounds do not make task 1 unattainable ({best:e})");
    // The clamps' active-set loop with its release rule reaches the box-constrained optimum
    // (measured: 7e-16 relative after 33 iterations; without the release rule 1.4e-4 after 200).
    let cost = solution.costs[0];
    assert!(cost >= best * (1.0 - 1e-9), "task 1 {cost:e} below the box-constrained optimum {best:e}");
    assert!(cost <= best * (1.0 + 1e-9), "task 1 {cost:e}, box-constrained optimum {best:e}");
}

#[test]
fn the_lagrangian_multipliers_make_the_effort_stationary_at_the_lexicographic_optimum() {
    // Settings::lagrangian_curvature's multipliers (one adjoint sweep through the
    // linearization) against the stacked sensitivities of the dense reference: on a compatible
    // LQ problem both reaches are met at the optimum, where the effort's gradient is balanced by
    // the reaches' multipliers, grad_U E + (dx_N/dU)^T J_x^T nu = 0; at the initial controls,
    // where it is not, the least-squares residual is orthogonal to the constraints' rows.
    use super::lagrangian::Lagrangian;
    use super::linearize::Linearization;
    use super::parallel::Workers;
    use super::trajectory::Trajectory;
    let lq = robot_like(7, 12, 0.05, false, 2);
    let (a, b, c) = (lq.system.a(), lq.system.b(), lq.system.c());
    let (nx, nu, n) = (a.nrows(), b.ncols(), lq.horizon);
    // x_N = phi + S U for the stacked controls U.
    let mut sens = DMatrix::zeros(nx, nu * n);
    for i in 0..n {
        sens = a * &sens;
        sens.view_mut((0, i * nu), (nx, nu)).copy_from(b);
    }
    let rows = DMatrix::from_rows(
        &lq.specs[..2]
            .iter()
            .flat_map(|s| s.c.row_iter().map(|r| r.into_owned()).collect::<Vec<_>>())
            .collect::<Vec<_>>(),
    ) * &sens;
    let effort_weight = lq.specs[2].w;
    let mut problem = lq.problem();
    let workers = Workers::new(&problem.dynamics, 1, n).unwrap();
    let mut lin = Linearization::new(&problem, true);
    let mut lag = Lagrangian::new(nx, nu, n, 1);
    let optimum = lq.lexicographic_optimum();
    let start = DVector::from_iterator(nu * n, lq.u0.iter().flatten().copied());
    for (what, u) in [("optimum", optimum), ("start", start)] {
        let mut traj = Trajectory::zeros(nx, nu, n);
        traj.states[0].copy_from(&lq.x0);
        for i in 0..n {
            traj.controls[i].copy_from(&u.rows(i * nu, nu));
            traj.states[i + 1] = a * &traj.states[i] + b * &traj.controls[i] + c;
        }
        lin.compute(&mut problem, &workers, &traj).unwrap();
        let x_n = traj.states[n].as_slice().to_vec();
        assert!(lag
            .multipliers(
                &mut problem.tasks,
                &x_n,
                n,
                &mut |i| Some((&lin.fx[i], &lin.fu[i])),
                lin.running[2].as_deref(),
                &lin.final_[2]
            )
            .unwrap());
        let gradient = &u * (2.0 * effort_weight);
        let residual = &gradient + sens.transpose() * &lag.final_costate;
        match what {
            // The dense optimum is itself exact to about 1e-9 (its SVDs' threshold): measured
            // 1.4e-8 of the gradient, against 1 at the start.
            "optimum" => assert!(
                residual.norm() <= 1e-6 * gradient.norm(),
                "stationarity residual {:e} of the gradient's {:e}",
                residual.norm(),
                gradient.norm()
            ),
            _ => {
                assert!(residual.norm() > 1e-3 * gradient.norm(), "the start is stationary: a weak check");
                let along = (&rows * &residual).norm();
                assert!(along <= 1e-8 * rows.norm() * gradient.norm(), "residual along the constraints {along:e}");
            }
        }
    }
}

//! Every generated robot against the native Rust model: values to 1e-12, derivatives against
//! central finite differences of the native dynamics and kinematics to 1e-6, the step's
//! curvature from the generated RNEA Hessian against second differences of the native step to
//! 1e-4 (relative, see `hddp::robots::check`), at 25 random states with non-zero velocities.

use hddp::robots::{self, check};

#[test]
fn every_generated_robot_matches_the_native_model() {
    let robots: Vec<_> = robots::all().collect();
    assert!(robots.iter().any(|r| r.name() == "coman"), "generated/coman is part of the project");
    for robot in robots {
        let report = check::check_derivatives(robot, 25, 7).unwrap();
        for row in &report.rows {
            eprintln!("{:<40} {:>10.2e} (bound {:.0e}) vs {}", row.what, row.worst, row.bound, row.reference);
        }
        assert!(
            report.passed(),
            "{}: {:?}",
            robot.name(),
            report.rows.iter().filter(|r| !r.passed()).collect::<Vec<_>>()
        );
        // step, derivatives (x_next, fx, fu), curvature, gravity; per frame: position, jacobian (h, J).
        assert_eq!(report.rows.len(), 6 + 3 * robot.frame_names().count(), "one row per output");
    }
}

#[test]
fn native_and_generated_reach_tasks_have_the_same_derivatives() {
    // One task on two kinematics: the native model's (one FK pass for position and Jacobian)
    // against the generated functions, at random states of CoMan.
    use hddp::dynamics::ModelFrame;
    use hddp::tasks::{FrameReach, Quadratic, Task, Timing};
    use rand::SeedableRng;
    let robot = robots::robot("coman").unwrap();
    let model = robot.native_model().unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    for frame in robot.frame_names() {
        let target = [0.2, -0.1, 0.3];
        let mut native = FrameReach::new(ModelFrame::new(&model, frame).unwrap(), target, Timing::Final, 2.0).unwrap();
        let mut gen = FrameReach::new(robot.frame(frame).unwrap(), target, Timing::Final, 2.0).unwrap();
        for _ in 0..10 {
            let (x, _) = check::random_state(&model, &mut rng).unwrap();
            let (mut a, mut b) = (Quadratic::zeros(robot.nx(), robot.nv()), Quadratic::zeros(robot.nx(), robot.nv()));
            native.add_final_derivatives(&x, 0.5, &mut a).unwrap();
            gen.add_final_derivatives(&x, 0.5, &mut b).unwrap();
            let cost = (native.final_cost(&x).unwrap(), gen.final_cost(&x).unwrap());
            assert!((cost.0 - cost.1).abs() <= 1e-12 * cost.1.max(1.0), "{frame}: {cost:?}");
            assert!(check::relative_error(a.x.as_slice(), b.x.as_slice()) < 1e-12, "{frame} gradient");
            assert!(check::relative_error(a.xx.as_slice(), b.xx.as_slice()) < 1e-12, "{frame} Hessian");
        }
    }
}

#[test]
fn the_declared_semi_implicit_euler_structure_holds() {
    // `DiscreteDynamics::semi_implicit_euler_dt`: the backward passes read only the velocity
    // rows of fx and fu when it is declared, so the position rows must be [I, 0] + dt times
    // them (fx) and dt times them (fu). Generated (exact) and native (finite differences).
    use hddp::dynamics::{DiscreteDynamics, SemiImplicitEuler};
    use nalgebra::DMatrix;
    use rand::SeedableRng;
    fn worst<D: DiscreteDynamics>(d: &D, states: &[(Vec<f64>, Vec<f64>)]) -> f64 {
        let dt = d.semi_implicit_euler_dt().expect("declared");
        let (nx, nu) = (d.nx(), d.nu());
        let n = nx / 2;
        let (mut fx, mut fu, mut x_next) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu), vec![0.0; nx]);
        let mut ws = d.workspace().unwrap();
        let mut worst = 0.0f64;
        for (x, u) in states {
            d.derivatives(&mut ws, x, u, &mut x_next, &mut fx, &mut fu).unwrap();
            let mut fx_q = fx.rows(n, n) * dt;
            for j in 0..n {
                fx_q[(j, j)] += 1.0;
            }
            let fu_q = fu.rows(n, n) * dt;
            worst = worst.max((fx.rows(0, n) - fx_q).amax() / fx.amax()).max((fu.rows(0, n) - fu_q).amax() / fu.amax());
        }
        worst
    }
    for robot in robots::all() {
        let model = robot.native_model().unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let states: Vec<_> = (0..10).map(|_| check::random_state(&model, &mut rng).unwrap()).collect();
        let generated = robot.dynamics();
        assert_eq!(generated.semi_implicit_euler_dt(), Some(robot.dt()), "{}", robot.name());
        let e = worst(&generated, &states);
        assert!(e <= 1e-14, "{}: generated position rows {e:e} (relative) from the structure", robot.name());
        let native = SemiImplicitEuler::new(model, robot.dt()).unwrap();
        let e = worst(&native, &states);
        assert!(e <= 1e-8, "{}: native position rows {e:e} (relative) from the structure", robot.name());
    }
}

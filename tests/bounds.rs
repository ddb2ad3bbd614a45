//! Control bounds on CoMan: no accepted iterate of a bounded HDDP solve leaves the box, while
//! the unbounded solve of the same problem does (so the bounds are what keeps it inside), and
//! problem files reject bad limits with a message naming the field.

use hddp::experiments::paper::{self, Ending};
use hddp::problem::file::{parse, Overrides};
use hddp::problem::ControlBounds;
use hddp::robots;
use hddp::solver::{Hddp, Settings};

#[test]
fn no_accepted_iterate_leaves_the_bounds() {
    let robot = robots::robot("coman").unwrap();
    let nu = robot.nv();
    // Below the torques of the unbounded solve's iterates (up to 22 N m from the final pull's
    // interpolated start), above those of the optimum (3.4 N m) and of gravity compensation.
    let limit = 5.0;
    let settings = Settings::builder().max_iterations(30).build().unwrap();
    let problem =
        || paper::problem(robot, paper::hierarchy(robot, &paper::test2(), &[], Ending::Paper).unwrap()).unwrap();
    let largest = |solver: &Hddp<_>| {
        solver.current().0.controls.iter().flat_map(|u| u.iter()).fold(0.0f64, |m, v| m.max(v.abs()))
    };
    let mut free = Hddp::new(problem(), settings.clone()).unwrap();
    free.reset().unwrap();
    let mut free_largest = 0.0f64;
    for _ in 0..30 {
        if free.iterate().unwrap().is_some() {
            break;
        }
        free_largest = free_largest.max(largest(&free));
    }
    assert!(free_largest > 2.0 * limit, "unbounded, the torques stay below {limit} N m ({free_largest})");
    let bounds = ControlBounds::new(vec![-limit; nu], vec![limit; nu], nu).unwrap();
    let mut bounded = Hddp::new(problem().with_control_bounds(bounds).unwrap(), settings).unwrap();
    bounded.reset().unwrap();
    let mut at_limit = 0;
    for i in 0..30 {
        let status = bounded.iterate().unwrap();
        let m = largest(&bounded);
        assert!(m <= limit, "iteration {i}: a torque of {m} N m");
        at_limit = at_limit
            .max(bounded.current().0.controls.iter().flat_map(|u| u.iter()).filter(|v| v.abs() == limit).count());
        if status.is_some() {
            break;
        }
    }
    assert!(at_limit > 0, "no torque ever reached the limit");
}

#[test]
fn control_bounds_reject_bad_values_naming_them() {
    for (lower, upper, expect) in [
        (vec![1.0, 0.0], vec![0.0, 1.0], "lower 1 > upper 0"),
        (vec![f64::NEG_INFINITY, 0.0], vec![1.0, 1.0], "must be finite"),
        (vec![0.0, f64::NAN], vec![1.0, 1.0], "must be finite"),
        (vec![0.0], vec![1.0, 1.0], "control bounds: lower"),
    ] {
        let err = ControlBounds::new(lower, upper, 2).unwrap_err().to_string();
        assert!(err.contains(expect), "{err}");
    }
}

const FILE: &str = r#"
robot = "coman"
horizon = 5
[[tasks]]
kind = "effort"
"#;

#[test]
fn problem_files_take_urdf_or_listed_torque_limits() {
    let spec = parse(&format!("torque_limits = \"urdf\"\n{FILE}")).unwrap().resolve(Overrides::default()).unwrap();
    assert_eq!(spec.torque_limits, Some(vec![50.0; 11]));
    let bounds = spec.problem().unwrap();
    assert_eq!(bounds.control_bounds().unwrap().upper.as_slice(), &[50.0; 11]);
    // The resolved file records the numbers, and reads back as the same problem.
    let again = parse(&toml::to_string(&spec.resolved).unwrap()).unwrap().resolve(Overrides::default()).unwrap();
    assert_eq!(again.torque_limits, spec.torque_limits);
    let listed = parse(&format!("torque_limits = [{}]\n{FILE}", ["20"; 11].join(", "))).unwrap();
    assert_eq!(listed.resolve(Overrides::default()).unwrap().torque_limits, Some(vec![20.0; 11]));
}

#[test]
fn bad_torque_limits_are_one_line_errors_naming_the_field() {
    let ones = ["1"; 11].join(", ");
    let zero = format!("0, {}", ["1"; 10].join(", "));
    for (line, expect) in [
        ("torque_limits = [1, 2]".to_string(), "torque_limits"),
        ("torque_limits = \"none\"".to_string(), "give \"urdf\""),
        (format!("torque_limits = [{zero}]"), "must be > 0"),
        (format!("torque_limits = [{ones}]\nsolver = \"ilqr\""), "only \"hddp\""),
        (format!("torque_limits = [{ones}]\nsolver = \"poc\""), "only \"hddp\""),
    ] {
        let err = match parse(&format!("{line}\n{FILE}")) {
            Ok(f) => f.resolve(Overrides::default()).unwrap_err().to_string(),
            Err(e) => e.to_string(),
        };
        assert!(err.contains("torque_limits") && err.contains(expect), "{line}: {err}");
        assert!(!err.contains('\n'), "{err}");
    }
}

#[test]
fn limits_urdf_is_the_torque_limits_and_a_joint_limits_task_first() {
    // tests/reference/problems/test3_velocity.toml spells the physical limits out; the switch
    // must give the same problem, and its resolved file (which spells them out too) reads back.
    let explicit =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/reference/problems/test3_velocity.toml"))
            .unwrap();
    let (head, tasks) = explicit.split_once("[[tasks]]").unwrap();
    let (_, reaches) = tasks.split_once("[[tasks]]").unwrap();
    let switched = format!("{}\nlimits = \"urdf\"\n[[tasks]]{reaches}", head.replace("torque_limits = \"urdf\"", ""));
    assert!(!switched.contains("joint_limits") && !switched.contains("torque_limits"), "{switched}");
    let a = parse(&explicit).unwrap().resolve(Overrides::default()).unwrap();
    let b = parse(&switched).unwrap().resolve(Overrides::default()).unwrap();
    assert_eq!(b.torque_limits, Some(vec![50.0; 11]));
    assert_eq!(a.tasks, b.tasks);
    assert_eq!(a.resolved, b.resolved);
    let again = parse(&toml::to_string(&b.resolved).unwrap()).unwrap().resolve(Overrides::default()).unwrap();
    assert_eq!((again.tasks, again.torque_limits), (b.tasks, b.torque_limits));
}

#[test]
fn bad_limits_are_one_line_errors_naming_the_field() {
    for (line, expect) in [
        ("limits = \"physical\"", "'physical'; give \"urdf\""),
        ("limits = \"urdf\"\ntorque_limits = \"urdf\"", "give either limits or torque_limits"),
        ("limits = \"urdf\"\nsolver = \"ilqr\"", "only \"hddp\""),
    ] {
        let err = parse(&format!("{line}\n{FILE}")).unwrap().resolve(Overrides::default()).unwrap_err().to_string();
        assert!(err.starts_with("limits: ") && err.contains(expect), "{line}: {err}");
        assert!(!err.contains('\n'), "{err}");
    }
    let twice = format!("limits = \"urdf\"\n{FILE}\n[[tasks]]\nkind = \"joint_limits\"\n");
    let err = parse(&twice).unwrap().resolve(Overrides::default()).unwrap_err().to_string();
    assert!(err.starts_with("limits: ") && err.contains("is a joint_limits task too"), "{err}");
}

#[test]
fn a_joint_limits_task_on_top_keeps_test1_inside_the_urdf_position_limits() {
    // Unbounded, Test 1 bends both elbows past their URDF limits (by 0.3-0.4 rad); with the
    // hinge task first, every position along the solution stays within the limits up to the
    // task's tolerance (its cost below tol_abs: no coordinate more than 1e-4 rad outside).
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/test1.toml")).unwrap();
    let spec = parse(&text).unwrap().resolve(Overrides { max_iterations: Some(60), ..Overrides::default() }).unwrap();
    let model = spec.robot.native_model().unwrap();
    let nv = spec.robot.nv();
    let outside = |states: &[nalgebra::DVector<f64>]| -> f64 {
        let mut worst = 0.0f64;
        for x in states {
            for (j, joint) in model.joints().iter().enumerate() {
                let (l, u) = (joint.limits.lower, joint.limits.upper);
                worst = worst.max(x[j] - u).max(l - x[j]);
            }
        }
        worst
    };
    let free = spec.solve().unwrap();
    assert!(outside(&free.trajectory.states) > 0.1, "unbounded Test 1 stays inside the limits");
    let limited = parse(&text.replacen("[[tasks]]", "[[tasks]]\nkind = \"joint_limits\"\n\n[[tasks]]", 1))
        .unwrap()
        .resolve(Overrides { max_iterations: Some(60), ..Overrides::default() })
        .unwrap();
    assert_eq!(limited.tasks.len(), 4);
    let solution = limited.solve().unwrap();
    assert!(solution.costs[0] < limited.settings.tol_abs, "the limits task at {:e}", solution.costs[0]);
    let worst = outside(&solution.trajectory.states);
    assert!(worst <= 1e-4, "a joint {worst} rad outside its limits");
    assert_eq!(solution.trajectory.states[0].len(), 2 * nv);
    // Below it, the first reach still reaches its target (measured 3.9e-10 m^2).
    assert!(solution.costs[1] < limited.settings.tol_abs, "task 2 (l_wrist) at {:e}", solution.costs[1]);
}

#[test]
fn effort_limits_come_from_the_urdf_and_a_joint_without_one_is_named() {
    let model = robots::robot("coman").unwrap().native_model().unwrap();
    let bounds = ControlBounds::from_effort_limits(&model).unwrap();
    let efforts: Vec<f64> = model.joints().iter().map(|j| j.limits.effort).collect();
    assert_eq!(bounds.upper.as_slice(), &efforts[..]);
    assert!(bounds.lower.iter().zip(&efforts).all(|(l, e)| *l == -e));
    // The synthetic test robot has a joint whose URDF limit gives no effort.
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/synthetic.urdf")).unwrap();
    let model = hddp::Model::from_urdf_str(&text, &hddp::LoadOptions::default()).unwrap();
    let joint =
        model.joints().iter().find(|j| j.limits.effort.is_infinite()).expect("a joint without effort").name.clone();
    let err = ControlBounds::from_effort_limits(&model).unwrap_err().to_string();
    assert!(err.contains(&format!("joint '{joint}' no effort limit")), "{err}");
}

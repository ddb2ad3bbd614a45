//! Every generated robot against the native Rust model: values to 1e-12, derivatives against
//! central finite differences of the native dynamics and kinematics to 1e-6 (relative, see
//! `hddp::generated::check`), at 25 random states with non-zero velocities.

use hddp::generated::{self, check};

#[test]
fn every_generated_robot_matches_the_native_model() {
    let robots: Vec<_> = generated::robots().collect();
    assert!(robots.iter().any(|r| r.name() == "coman"), "generated/coman is part of the project");
    for robot in robots {
        let report = check::check_derivatives(robot, 25, 7).unwrap();
        for row in &report.rows {
            eprintln!("{:<40} {:>10.2e} (bound {:.0e}) vs {}", row.what, row.worst, row.bound, row.reference);
        }
        assert!(report.passed(), "{}: {:?}", robot.name(), report.rows.iter().filter(|r| !r.passed()).collect::<Vec<_>>());
        // step, derivatives (x_next, fx, fu), gravity; per frame: position, phi, phi_x, phi_xx.
        assert_eq!(report.rows.len(), 5 + 4 * robot.frame_names().count(), "one row per output");
    }
}

//! Armature (reflected rotor inertia) in the native model: it adds `armature_i` to `M_ii` in
//! CRBA and `armature_i a_i` to RNEA's torques, and ABA inverts that RNEA; on the synthetic
//! robot (every joint family, a prismatic joint included). The generated code with armature is
//! checked against Pinocchio (codegen/tests/test_symbolic.py) and against this model
//! (codegen/tests/test_new_robot.py, `--armature`).

use hddp::dynamics::{aba, crba, rnea};
use hddp::{LoadOptions, Model};
use std::path::Path;

fn synthetic() -> Model {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/synthetic.urdf");
    Model::from_urdf_file(path, &LoadOptions::default()).unwrap()
}

/// A deterministic, irregular vector of `n` values in [-1, 1].
fn values(n: usize, seed: f64) -> Vec<f64> {
    (0..n).map(|i| ((i as f64 + 1.0) * seed).sin()).collect()
}

#[test]
fn armature_adds_to_the_mass_matrix_diagonal_in_rnea_crba_and_aba() {
    let plain = synthetic();
    let n = plain.nv();
    let armature: Vec<f64> = (0..n).map(|i| 0.01 * (i + 1) as f64).collect();
    let with = synthetic().with_armature(&armature).unwrap();
    assert_eq!(with.armature(), armature.as_slice());
    let (mut dp, mut dw) = (plain.create_data(), with.create_data());
    for seed in [0.7, 1.9, 3.3] {
        let (q, v, a) = (values(n, seed), values(n, seed + 0.4), values(n, seed + 0.9));
        let m0 = crba(&plain, &mut dp, &q).unwrap().clone();
        let m1 = crba(&with, &mut dw, &q).unwrap().clone();
        for i in 0..n {
            for j in 0..n {
                let extra = if i == j { armature[i] } else { 0.0 };
                assert!((m1[(i, j)] - m0[(i, j)] - extra).abs() <= 1e-12, "M[{i},{j}]");
            }
        }
        let tau0 = rnea(&plain, &mut dp, &q, &v, &a).unwrap().clone();
        let tau1 = rnea(&with, &mut dw, &q, &v, &a).unwrap().clone();
        for i in 0..n {
            assert!((tau1[i] - tau0[i] - armature[i] * a[i]).abs() <= 1e-12, "tau[{i}]");
        }
        let back = aba(&with, &mut dw, &q, &v, tau1.as_slice()).unwrap();
        for i in 0..n {
            assert!((back[i] - a[i]).abs() <= 1e-10, "ABA inverts RNEA with armature: a[{i}] {} vs {}", back[i], a[i]);
        }
        // Without the armature in ABA the accelerations differ: the test can fail.
        let wrong = aba(&plain, &mut dp, &q, &v, tau1.as_slice()).unwrap();
        assert!((0..n).any(|i| (wrong[i] - a[i]).abs() > 1e-4), "armature changes the dynamics");
    }
}

#[test]
fn bad_armature_is_an_error_naming_it() {
    let n = synthetic().nv();
    for (case, armature) in [("short", vec![0.1; n - 1]), ("negative", vec![-0.1; n]), ("nan", vec![f64::NAN; n])] {
        let err = synthetic().with_armature(&armature).unwrap_err().to_string();
        assert!(err.contains("armature"), "{case}: {err}");
    }
}

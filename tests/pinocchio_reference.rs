//! The native dynamics against Pinocchio 4.1: reference values written by
//! `scripts/codegen fixtures` (and checked against Pinocchio by the Python tests).
//!
//! Tolerance: `max |ours - pinocchio| <= 1e-10 * max(1, max |pinocchio|)` per quantity.

use hddp::dynamics::{self, DiscreteDynamics, SemiImplicitEuler};
use hddp::{LoadOptions, Model};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

const TOL: f64 = 1e-10;

#[derive(Deserialize)]
struct Fixture {
    urdf: String,
    dt: f64,
    joint_names: Vec<String>,
    gravity: Vec<f64>,
    samples: Vec<Sample>,
}

#[derive(Deserialize)]
struct FrameRef {
    translation: Vec<f64>,
    rotation: Vec<Vec<f64>>,
    jacobian: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
struct Sample {
    q: Vec<f64>,
    v: Vec<f64>,
    tau: Vec<f64>,
    a: Vec<f64>,
    rnea: Vec<f64>,
    gravity: Vec<f64>,
    mass_matrix: Vec<Vec<f64>>,
    aba: Vec<f64>,
    frames: BTreeMap<String, FrameRef>,
    x_next: Vec<f64>,
}

fn load(name: &str) -> (Fixture, Model) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("tests/fixtures").join(format!("{name}.json"))).unwrap();
    let fixture: Fixture = serde_json::from_str(&text).unwrap();
    let model = Model::from_urdf_file(root.join(&fixture.urdf), &LoadOptions::default()).unwrap();
    (fixture, model)
}

/// Asserts the tolerance above, naming the quantity on failure.
fn assert_close(what: &str, ours: impl IntoIterator<Item = f64>, reference: impl IntoIterator<Item = f64>) {
    let ours: Vec<f64> = ours.into_iter().collect();
    let reference: Vec<f64> = reference.into_iter().collect();
    assert_eq!(ours.len(), reference.len(), "{what}: length");
    let scale = reference.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
    let err = ours.iter().zip(&reference).fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        err <= TOL * scale,
        "{what}: max error {err:e} > {:e}\nours {ours:?}\npinocchio {reference:?}",
        TOL * scale
    );
}

fn rows(m: &[Vec<f64>]) -> Vec<f64> {
    m.iter().flatten().copied().collect()
}

fn matrix_rows(m: &nalgebra::DMatrix<f64>) -> Vec<f64> {
    m.row_iter().flat_map(|r| r.iter().copied().collect::<Vec<_>>()).collect()
}

fn check_robot(name: &str) {
    let (fixture, model) = load(name);
    let names: Vec<&str> = model.joints().iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, fixture.joint_names, "{name}: joint order");
    assert_close("gravity vector", model.gravity().iter().copied(), fixture.gravity.iter().copied());
    let mut data = model.create_data();
    let euler = SemiImplicitEuler::new(model.clone(), fixture.dt).unwrap();
    let mut ws = euler.workspace().unwrap();
    for (k, s) in fixture.samples.iter().enumerate() {
        let tag = |q: &str| format!("{name} sample {k}: {q}");
        let tau = dynamics::rnea(&model, &mut data, &s.q, &s.v, &s.a).unwrap();
        assert_close(&tag("rnea"), tau.iter().copied(), s.rnea.iter().copied());
        let g = dynamics::gravity_torques(&model, &mut data, &s.q).unwrap();
        assert_close(&tag("gravity"), g.iter().copied(), s.gravity.iter().copied());
        let m = dynamics::crba(&model, &mut data, &s.q).unwrap();
        assert_close(&tag("crba"), matrix_rows(m), rows(&s.mass_matrix));
        let ddq = dynamics::aba(&model, &mut data, &s.q, &s.v, &s.tau).unwrap();
        assert_close(&tag("aba"), ddq.iter().copied(), s.aba.iter().copied());
        for (frame, r) in &s.frames {
            let id = model.frame_id(frame).unwrap();
            let placement = dynamics::frame_placement(&model, &mut data, &s.q, id).unwrap();
            assert_close(
                &tag(&format!("{frame} position")),
                placement.translation.iter().copied(),
                r.translation.iter().copied(),
            );
            assert_close(
                &tag(&format!("{frame} rotation")),
                matrix_rows(&nalgebra::DMatrix::from_column_slice(3, 3, placement.rotation.as_slice())),
                rows(&r.rotation),
            );
            let j = dynamics::frame_jacobian(&model, &mut data, &s.q, id).unwrap();
            assert_close(&tag(&format!("{frame} jacobian")), matrix_rows(j), rows(&r.jacobian));
        }
        let x: Vec<f64> = s.q.iter().chain(&s.v).copied().collect();
        let mut x_next = vec![0.0; x.len()];
        euler.step(&mut ws, &x, &s.tau, &mut x_next).unwrap();
        assert_close(&tag("euler step"), x_next, s.x_next.iter().copied());
    }
}

#[test]
fn coman_matches_pinocchio() {
    check_robot("coman");
}

#[test]
fn panda_matches_pinocchio() {
    check_robot("panda");
}

#[test]
fn synthetic_robot_with_every_joint_kind_matches_pinocchio() {
    check_robot("synthetic");
}

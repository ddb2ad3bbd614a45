//! URDF loading: joint locking and lumping, and a clear error for every kind of bad input.

use hddp::dynamics;
use hddp::{Error, LoadOptions, Model};
use std::path::{Path, PathBuf};

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn coman() -> Model {
    Model::from_urdf_file(repo("models/coman.urdf"), &LoadOptions::default()).unwrap()
}

const COMAN_UPPER_BODY: [&str; 11] =
    ["WaistLat", "WaistSag", "WaistYaw", "LShSag", "LShLat", "LShYaw", "LElbj", "RShSag", "RShLat", "RShYaw", "RElbj"];

#[test]
fn locking_the_reference_coman_gives_the_derived_model() {
    let reference = repo("../shared/models/coman/coman.urdf");
    if !reference.is_file() {
        eprintln!("skipped: {} is not beside this checkout", reference.display());
        return;
    }
    let locked = Model::from_urdf_file(&reference, &LoadOptions::default().keep_only(COMAN_UPPER_BODY)).unwrap();
    let derived = coman();
    assert_eq!(locked.nv(), 11);
    let (mut a, mut b) = (locked.create_data(), derived.create_data());
    let q: Vec<f64> = (0..11).map(|i| 0.1 * i as f64 - 0.4).collect();
    let v: Vec<f64> = (0..11).map(|i| 0.3 - 0.05 * i as f64).collect();
    let tau: Vec<f64> = (0..11).map(|i| (i as f64).sin()).collect();
    let (x, y) =
        (dynamics::aba(&locked, &mut a, &q, &v, &tau).unwrap(), dynamics::aba(&derived, &mut b, &q, &v, &tau).unwrap());
    assert!((x - y).amax() < 1e-10 * x.amax().max(1.0), "{x} vs {y}");
    for frame in ["l_wrist", "r_wrist", "torso", "l_sole"] {
        let pa = dynamics::frame_placement(&locked, &mut a, &q, locked.frame_id(frame).unwrap()).unwrap();
        let pb = dynamics::frame_placement(&derived, &mut b, &q, derived.frame_id(frame).unwrap()).unwrap();
        assert!((pa.translation - pb.translation).amax() < 1e-12, "{frame}");
    }
}

#[test]
fn a_locked_joint_behaves_as_a_joint_held_still() {
    // Arm torques of the Panda with its fingers locked at 2 cm equal those of the full model
    // with the fingers at 2 cm and not moving.
    let path = repo("models/panda.urdf");
    let full = Model::from_urdf_file(&path, &LoadOptions::default()).unwrap();
    let opts = LoadOptions::default().lock("panda_finger_joint1", 0.02).lock("panda_finger_joint2", 0.02);
    let arm = Model::from_urdf_file(&path, &opts).unwrap();
    assert_eq!((full.nv(), arm.nv()), (9, 7));
    let q: Vec<f64> = (0..7).map(|i| 0.2 * i as f64 - 0.5).collect();
    let v: Vec<f64> = (0..7).map(|i| 0.4 - 0.1 * i as f64).collect();
    let a: Vec<f64> = (0..7).map(|i| (i as f64).cos()).collect();
    let extend = |x: &[f64], finger: f64| x.iter().copied().chain([finger, finger]).collect::<Vec<_>>();
    let tau_full =
        dynamics::rnea(&full, &mut full.create_data(), &extend(&q, 0.02), &extend(&v, 0.0), &extend(&a, 0.0))
            .unwrap()
            .clone();
    let tau_arm = dynamics::rnea(&arm, &mut arm.create_data(), &q, &v, &a).unwrap().clone();
    assert!((tau_full.rows(0, 7) - &tau_arm).amax() < 1e-12, "{tau_full} vs {tau_arm}");
}

fn urdf_error(text: &str, options: &LoadOptions) -> String {
    match Model::from_urdf_str(text, options) {
        Ok(_) => panic!("accepted bad URDF:\n{text}"),
        Err(e) => e.to_string(),
    }
}

fn two_links(joint: &str) -> String {
    format!(
        r#"<robot name="t">
  <link name="a"/>
  <link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1"/></inertial></link>
  {joint}
</robot>"#
    )
}

#[test]
fn missing_file_names_the_path() {
    let e = Model::from_urdf_file("no/such/robot.urdf", &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, Error::Io { .. }));
    assert!(e.to_string().starts_with("no/such/robot.urdf:"), "{e}");
}

#[test]
fn malformed_xml_gives_the_line() {
    let e = urdf_error("<robot name=\"t\">\n  <link name=\"a\">\n</robot>", &LoadOptions::default());
    assert!(e.starts_with("<string>:3: not well-formed XML"), "{e}");
}

#[test]
fn structural_errors_are_named() {
    let cases = [
        ("<robt/>", "the root element is <robt>, expected <robot>"),
        ("<robot/>", "the robot has no <link>"),
        (r#"<robot><link name="a"/><link name="a"/></robot>"#, "two links are named 'a'"),
        (
            &two_links(r#"<joint name="j" type="revolute"><parent link="a"/><child link="c"/></joint>"#),
            "names child link 'c', which is not a <link>",
        ),
        (
            &two_links(r#"<joint name="j" type="screw"><parent link="a"/><child link="b"/></joint>"#),
            "unknown type 'screw'",
        ),
        (
            &two_links(r#"<joint name="j" type="revolute"><parent link="a"/></joint>"#),
            "joint 'j' has no <child link=...>",
        ),
        (
            &two_links(
                r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint><joint name="k" type="fixed"><parent link="b"/><child link="a"/></joint>"#,
            ),
            "the joints form a cycle",
        ),
        (r#"<robot><link name="a"/><link name="b"/></robot>"#, "several root links (a, b)"),
        (
            &two_links(
                r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 0"/></joint>"#,
            ),
            "axis [0.0, 0.0, 0.0] of length 0; write a unit vector",
        ),
        (
            &two_links(
                r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 2"/></joint>"#,
            ),
            "of length 2; write a unit vector",
        ),
        (
            &two_links(
                r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 nan 0"/></joint>"#,
            ),
            "must be finite",
        ),
        (
            &two_links(
                r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0"/></joint>"#,
            ),
            "has 2 numbers, expected 3",
        ),
        (
            r#"<robot><link name="a"><inertial><mass value="-1"/><inertia ixx="1" iyy="1" izz="1"/></inertial></link></robot>"#,
            "link 'a' has mass -1; a mass must be >= 0 kg",
        ),
    ];
    for (text, expected) in cases {
        let e = urdf_error(text, &LoadOptions::default());
        assert!(e.contains(expected), "expected '{expected}' in: {e}");
    }
}

#[test]
fn unsupported_joint_kinds_say_which_are_supported_and_can_be_locked() {
    let text = two_links(r#"<joint name="base" type="floating"><parent link="a"/><child link="b"/></joint>"#);
    let e = urdf_error(&text, &LoadOptions::default());
    assert!(e.contains("joint 'base' is floating, which is not supported: supported kinds are revolute, continuous, prismatic and fixed"), "{e}");
    let model = Model::from_urdf_str(&text, &LoadOptions::default().lock("base", 0.0)).unwrap();
    assert_eq!(model.nv(), 0);
    let e = urdf_error(&text, &LoadOptions::default().lock("base", 0.5));
    assert!(e.contains("can only be locked at its neutral position"), "{e}");
}

#[test]
fn unknown_joint_and_frame_names_list_the_alternatives() {
    let e = Model::from_urdf_file(repo("models/coman.urdf"), &LoadOptions::default().lock("LElbow", 0.0)).unwrap_err();
    assert!(e.to_string().contains("unknown joint 'LElbow' (the model has: WaistLat, WaistSag"), "{e}");
    let model = coman();
    let e = model.frame_id("l_wirst").unwrap_err().to_string();
    assert_eq!(e, "unknown frame 'l_wirst' (did you mean l_wrist?)");
    let e = model.frame_id("nothing_like_it_at_all").unwrap_err().to_string();
    assert!(e.contains("the model's links are: world"), "{e}");
    assert!(model.joint_index("RElbj").is_ok());
}

#[test]
fn bad_vectors_are_errors_not_panics_or_nan() {
    let model = coman();
    let mut data = model.create_data();
    let z = vec![0.0; 11];
    let e = dynamics::rnea(&model, &mut data, &z[..10], &z, &z).unwrap_err().to_string();
    assert_eq!(e, "q has length 10, expected 11");
    let mut bad = z.clone();
    bad[3] = f64::NAN;
    let e = dynamics::aba(&model, &mut data, &z, &z, &bad).unwrap_err().to_string();
    assert_eq!(e, "tau[3] is NaN: inputs must be finite");
    bad[3] = f64::INFINITY;
    let e = dynamics::crba(&model, &mut data, &bad).unwrap_err().to_string();
    assert_eq!(e, "q[3] is inf: inputs must be finite");
    let other = Model::from_urdf_file(repo("models/panda.urdf"), &LoadOptions::default()).unwrap();
    let e = dynamics::gravity_torques(&model, &mut other.create_data(), &z).unwrap_err().to_string();
    assert!(e.contains("created for another model"), "{e}");
}

#[test]
fn a_joint_moving_nothing_is_rejected_when_loading() {
    // (ABA's own check of a singular mass matrix is tested on a hand-built model in
    // tests/robustness_urdf.rs.)
    let text = r#"<robot><link name="a"/><link name="b"/>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint></robot>"#;
    let e = urdf_error(text, &LoadOptions::default());
    assert!(e.contains("revolute joint 'j' moves link 'b', but nothing it moves has mass"), "{e}");
}

#[test]
fn every_manifest_records_the_limits_of_its_model() {
    // generated/<robot>/manifest.json lists each joint's URDF limits (from Pinocchio, at
    // generation); the native model reads them from the lumped model.urdf: the two agree,
    // a limit the URDF does not give being null there and infinite here.
    let mut robots = 0;
    for robot in hddp::robots::all() {
        let text = std::fs::read_to_string(repo(&format!("generated/{}/manifest.json", robot.name()))).unwrap();
        let manifest: serde_json::Value = serde_json::from_str(&text).unwrap();
        let limits =
            manifest["limits"].as_array().unwrap_or_else(|| panic!("{}: no limits in the manifest", robot.name()));
        let model = robot.native_model().unwrap();
        assert_eq!(limits.len(), model.joints().len(), "{}", robot.name());
        for (entry, joint) in limits.iter().zip(model.joints()) {
            assert_eq!(entry["joint"].as_str(), Some(joint.name.as_str()));
            let l = &joint.limits;
            for (key, ours, infinite) in [
                ("effort", l.effort, f64::INFINITY),
                ("velocity", l.velocity, f64::INFINITY),
                ("lower", l.lower, f64::NEG_INFINITY),
                ("upper", l.upper, f64::INFINITY),
            ] {
                assert!(entry.get(key).is_some(), "{} {}: no {key} in the manifest", robot.name(), joint.name);
                let theirs = entry[key].as_f64().unwrap_or(infinite);
                assert_eq!(theirs, ours, "{} {}: {key}", robot.name(), joint.name);
            }
        }
        robots += 1;
    }
    assert!(robots >= 2);
}

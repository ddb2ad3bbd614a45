//! Bad URDFs: every kind gives one error naming the file, the line of the offending element,
//! what is wrong and how to fix it. Complements `tests/urdf_loading.rs` (malformed XML,
//! structure, axes, unsupported joints), with the physical checks of inertias and masses, the
//! load-time refusal of joints that move nothing, limits, duplicate names, and file/line
//! positions read from real files. See `docs/robustness.md`.

use hddp::dynamics;
use hddp::model::{Frame, FrameKind, Joint, JointKind, JointLimits};
use hddp::spatial::{Inertia, Se3};
use hddp::{Error, LoadOptions, Model};
use nalgebra::{Matrix3, Vector3};
use std::path::{Path, PathBuf};

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// `(line, message)` of the error loading `text`, which must be a URDF error.
fn urdf_error(text: &str) -> (u32, String) {
    match Model::from_urdf_source(text, "robot.urdf", &LoadOptions::default()) {
        Ok(_) => panic!("accepted bad URDF:\n{text}"),
        Err(Error::Urdf { origin, line, message }) => {
            assert_eq!(origin, "robot.urdf");
            (line.expect("URDF errors carry the line"), message)
        }
        Err(e) => panic!("not a URDF error: {e}"),
    }
}

/// The line (1-based) of the first line of `text` containing `needle`.
fn line_of(text: &str, needle: &str) -> u32 {
    text.lines().position(|l| l.contains(needle)).unwrap_or_else(|| panic!("'{needle}' not in the document")) as u32 + 1
}

/// A base link `a`, a body `b` with `inertial` (XML), and a revolute joint `j` between them.
fn one_joint(inertial: &str) -> String {
    format!(
        r#"<robot name="t">
  <link name="a"/>
  <link name="b">
    {inertial}
  </link>
  <joint name="j" type="revolute">
    <parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
  </joint>
</robot>
"#
    )
}

fn inertial(mass: &str, inertia: &str) -> String {
    format!(r#"<inertial><origin xyz="0.1 0 0"/><mass value="{mass}"/><inertia {inertia}/></inertial>"#)
}

const GOOD_INERTIA: &str = r#"ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02""#;

#[test]
fn the_project_urdfs_pass_every_check() {
    let mut files = vec!["models/coman.urdf", "models/panda.urdf", "tests/fixtures/synthetic.urdf"];
    let generated: Vec<String> = std::fs::read_dir(repo("generated"))
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path().join("model.urdf"))
        .filter(|p| p.is_file())
        .map(|p| p.strip_prefix(repo("")).unwrap().display().to_string())
        .collect();
    files.extend(generated.iter().map(String::as_str));
    for f in files {
        Model::from_urdf_file(repo(f), &LoadOptions::default()).unwrap_or_else(|e| panic!("{f}: {e}"));
    }
    let reference = repo("../shared/models/coman/coman.urdf");
    if reference.is_file() {
        let full = Model::from_urdf_file(&reference, &LoadOptions::default().lock("reference", 0.0)).unwrap();
        assert!(full.nv() > 11);
    }
    // The good variant of the documents below loads: the failures are caused by the one
    // change each makes.
    Model::from_urdf_str(&one_joint(&inertial("1", GOOD_INERTIA)), &LoadOptions::default()).unwrap();
}

#[test]
fn errors_read_from_a_file_name_the_file_and_the_line() {
    let dir = std::env::temp_dir().join(format!("hddp-robustness-urdf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad_mass.urdf");
    let text = one_joint(&inertial("-2", GOOD_INERTIA));
    std::fs::write(&path, &text).unwrap();
    let e = Model::from_urdf_file(&path, &LoadOptions::default()).unwrap_err().to_string();
    let expected =
        format!("{}:{}: link 'b' has mass -2; a mass must be >= 0 kg", path.display(), line_of(&text, "<mass"));
    assert_eq!(e, expected);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_massless_link_carrying_inertia_is_refused() {
    let text = one_joint(&inertial("0", GOOD_INERTIA));
    let (line, e) = urdf_error(&text);
    assert_eq!(line, line_of(&text, "<mass"));
    assert!(e.contains("link 'b' has mass 0 but a rotational inertia"), "{e}");
    assert!(e.contains("give its mass in kg, or remove its <inertial>"), "{e}");
}

#[test]
fn a_rotational_inertia_that_is_not_positive_semidefinite_is_refused() {
    for inertia in [
        r#"ixx="-0.01" iyy="0.02" izz="0.02""#,
        // Diagonal positive, but the product of inertia makes an eigenvalue negative.
        r#"ixx="0.01" ixy="0.05" iyy="0.01" izz="0.02""#,
    ] {
        let text = one_joint(&inertial("1", inertia));
        let (line, e) = urdf_error(&text);
        assert_eq!(line, line_of(&text, "<inertia "), "{e}");
        assert!(e.starts_with("link 'b' has a rotational inertia with principal moments"), "{e}");
        assert!(e.contains("one negative: an inertia must be positive semidefinite"), "{e}");
    }
}

#[test]
fn principal_moments_that_violate_the_triangle_inequality_are_refused() {
    let text = one_joint(&inertial("1", r#"ixx="0.01" iyy="0.01" izz="0.05""#));
    let (line, e) = urdf_error(&text);
    assert_eq!(line, line_of(&text, "<inertia "));
    assert!(
        e.contains(
            "link 'b' has principal moments of inertia [1e-2, 1e-2, 5e-2] kg m^2 that violate the triangle inequality"
        ),
        "{e}"
    );
    // On the boundary (a thin rod: Izz = 0, Ixx = Iyy) it is a physical body, and loads.
    Model::from_urdf_str(&one_joint(&inertial("1", r#"ixx="0.01" iyy="0.01" izz="0""#)), &LoadOptions::default())
        .unwrap();
}

#[test]
fn missing_inertial_parts_are_named() {
    let text = one_joint(r#"<inertial><inertia ixx="1" iyy="1" izz="1"/></inertial>"#);
    let (line, e) = urdf_error(&text);
    assert_eq!(line, line_of(&text, "<inertial>"));
    assert_eq!(e, "<inertial> of link 'b' has no <mass value=...>; add its mass in kg");

    let text = one_joint(r#"<inertial><mass value="1"/></inertial>"#);
    let (_, e) = urdf_error(&text);
    assert!(e.contains("<inertial> of link 'b' has no <inertia ixx=... .../>"), "{e}");

    let text = one_joint(r#"<inertial><mass/><inertia ixx="1" iyy="1" izz="1"/></inertial>"#);
    let (line, e) = urdf_error(&text);
    assert_eq!(line, line_of(&text, "<mass"));
    assert_eq!(e, "<mass> of link 'b' has no value attribute; write <mass value=\"...\"/> in kg");

    let text = one_joint(&inertial("heavy", GOOD_INERTIA));
    let (_, e) = urdf_error(&text);
    assert!(e.contains("<mass value=\"heavy\"> is not a list of numbers"), "{e}");
}

#[test]
fn a_joint_whose_subtree_has_no_mass_is_refused_at_load_time() {
    // No <inertial> at all on the moving body.
    let text = one_joint("");
    let (line, e) = urdf_error(&text);
    assert_eq!(line, line_of(&text, "<joint"));
    assert_eq!(
        e,
        "revolute joint 'j' moves link 'b', but nothing it moves has mass (the mass matrix would be singular); give link 'b' or a link below it an <inertial> with a mass, or make the joint fixed"
    );
    // A zero mass (and no inertia) is a massless link: the same refusal.
    let text = one_joint(r#"<inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0"/></inertial>"#);
    assert!(urdf_error(&text).1.contains("nothing it moves has mass"));
    // A massless link is fine when something below it, moved by the joint, has mass.
    let chain = r#"<robot name="t">
  <link name="a"/><link name="b"/>
  <link name="c"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"/></inertial></link>
  <joint name="j" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/></joint>
  <joint name="k" type="fixed"><parent link="b"/><child link="c"/></joint>
</robot>"#;
    Model::from_urdf_str(chain, &LoadOptions::default()).unwrap();
    // A massless middle link of a chain whose tip has mass loads as well.
    let middle = chain
        .replace(r#"type="fixed""#, r#"type="revolute""#)
        .replace(r#"<child link="c"/></joint>"#, r#"<child link="c"/><axis xyz="0 1 0"/></joint>"#);
    Model::from_urdf_str(&middle, &LoadOptions::default()).unwrap();
    // The massless tip of a chain is refused, naming its own joint.
    let tip = r#"<robot name="t">
  <link name="a"/>
  <link name="b"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"/></inertial></link>
  <link name="tip"/>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>
  <joint name="sensor" type="continuous"><parent link="b"/><child link="tip"/><axis xyz="0 0 1"/></joint>
</robot>"#;
    let (line, e) = urdf_error(tip);
    assert_eq!(line, line_of(tip, "name=\"sensor\""));
    assert!(e.starts_with("continuous joint 'sensor' moves link 'tip', but nothing it moves has mass"), "{e}");
    // Locking the joint (or making it fixed) is the fix the message offers.
    Model::from_urdf_str(tip, &LoadOptions::default().lock("sensor", 0.0)).unwrap();
}

#[test]
fn a_joint_spinning_a_point_mass_on_its_axis_is_refused() {
    let text =
        one_joint(r#"<inertial><origin xyz="0 0 0.3"/><mass value="2"/><inertia ixx="0" iyy="0" izz="0"/></inertial>"#);
    let (line, e) = urdf_error(&text);
    assert_eq!(line, line_of(&text, "<joint"));
    assert!(e.contains("revolute joint 'j' moves link 'b', which has no inertia along the joint's motion (a point mass on the joint axis"), "{e}");
    assert!(e.contains("give link 'b' its rotational <inertia>, or make the joint fixed"), "{e}");
    // Off the axis, the same point mass has inertia about it: fine.
    let text =
        one_joint(r#"<inertial><origin xyz="0.3 0 0"/><mass value="2"/><inertia ixx="0" iyy="0" izz="0"/></inertial>"#);
    Model::from_urdf_str(&text, &LoadOptions::default()).unwrap();
}

#[test]
fn aba_still_reports_a_singular_mass_matrix_of_a_hand_built_model() {
    // Models built in code skip the URDF checks; ABA keeps its run-time check.
    let joint = Joint {
        name: "j".into(),
        parent: None,
        placement: Se3::identity(),
        kind: JointKind::Revolute { axis: Vector3::z_axis() },
        inertia: Inertia { mass: 0.0, com: Vector3::zeros(), rotational: Matrix3::zeros() },
        limits: JointLimits::default(),
    };
    let frame = Frame { name: "j".into(), parent: Some(0), placement: Se3::identity(), kind: FrameKind::Joint };
    let model = Model::new("hand-built", vec![joint], vec![frame], Vector3::new(0.0, 0.0, -9.81)).unwrap();
    let e = dynamics::aba(&model, &mut model.create_data(), &[0.0], &[0.0], &[1.0]).unwrap_err().to_string();
    assert!(e.contains("joint 'j' moves a subtree with no inertia"), "{e}");
}

#[test]
fn duplicate_names_give_both_lines() {
    let text = r#"<robot name="t">
  <link name="a"/>
  <link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1"/></inertial></link>
  <link name="c"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1"/></inertial></link>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint>
  <joint name="j" type="revolute"><parent link="b"/><child link="c"/></joint>
</robot>"#;
    let (line, e) = urdf_error(text);
    assert_eq!(line, 6);
    assert_eq!(e, "two joints are named 'j' (lines 5 and 6); joint names must be unique: rename one");

    let text = "<robot name=\"t\">\n  <link name=\"a\"/>\n  <link name=\"a\"/>\n</robot>";
    let (line, e) = urdf_error(text);
    assert_eq!(line, 3);
    assert_eq!(e, "two links are named 'a' (lines 2 and 3); link names must be unique: rename one");
}

#[test]
fn a_cycle_names_a_link_on_it_and_the_fix() {
    let text = r#"<robot name="t">
  <link name="base"/>
  <link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1"/></inertial></link>
  <link name="c"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1"/></inertial></link>
  <joint name="j" type="revolute"><parent link="b"/><child link="c"/></joint>
  <joint name="k" type="revolute"><parent link="c"/><child link="b"/></joint>
</robot>"#;
    let (line, e) = urdf_error(text);
    assert_eq!(line, 3);
    assert_eq!(e, "link 'b' cannot be reached from the root link 'base': its joints form a cycle; a URDF must be a tree: remove a joint of the cycle");
}

#[test]
fn impossible_limits_are_refused() {
    let joint = |limit: &str| {
        format!(
            r#"<robot name="t">
  <link name="a"/>
  <link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1"/></inertial></link>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/>
    {limit}
  </joint>
</robot>"#
        )
    };
    let cases = [
        (
            r#"<limit lower="1" upper="-1" effort="5" velocity="2"/>"#,
            "joint 'j' has <limit lower=\"1\" upper=\"-1\">; lower must not exceed upper (swap them?)",
        ),
        (
            r#"<limit lower="-1" upper="1" effort="-5" velocity="2"/>"#,
            "joint 'j' has <limit effort=\"-5\">; the effort limit is a magnitude: write it >= 0",
        ),
        (
            r#"<limit lower="-1" upper="1" effort="5" velocity="-2"/>"#,
            "joint 'j' has <limit velocity=\"-2\">; the velocity limit is a magnitude: write it >= 0",
        ),
        (r#"<limit lower="-1" upper="1" effort="inf" velocity="2"/>"#, "<limit effort=\"inf\"> must be finite"),
    ];
    for (limit, expected) in cases {
        let text = joint(limit);
        let (line, e) = urdf_error(&text);
        assert_eq!(line, line_of(&text, "<limit"), "{e}");
        assert_eq!(e, expected);
    }
}

#[test]
fn non_unit_axes_are_refused_with_the_line_of_the_axis() {
    // (The messages themselves are in tests/urdf_loading.rs; here: the line.)
    for axis in ["0 0 0", "0 0 1.001", "1 1 0"] {
        let text = format!(
            "<robot name=\"t\">\n  <link name=\"a\"/>\n  <link name=\"b\"><inertial><mass value=\"1\"/><inertia ixx=\"1\" iyy=\"1\" izz=\"1\"/></inertial></link>\n  <joint name=\"j\" type=\"revolute\"><parent link=\"a\"/><child link=\"b\"/>\n    <axis xyz=\"{axis}\"/>\n  </joint>\n</robot>"
        );
        let (line, e) = urdf_error(&text);
        assert_eq!(line, 5, "{e}");
        assert!(e.contains("write a unit vector"), "{e}");
    }
    // Within the tolerance it is normalised.
    let text = two_link_axis("0 0 1.0000001");
    Model::from_urdf_str(&text, &LoadOptions::default()).unwrap();
}

fn two_link_axis(axis: &str) -> String {
    format!(
        r#"<robot name="t"><link name="a"/><link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1"/></inertial></link>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="{axis}"/></joint></robot>"#
    )
}

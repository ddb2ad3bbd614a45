//! `hddp view` and `hddp solve --html`: the motion page is one self-contained file (no
//! network), carries three.js's licence and the motion's data in the documented layout, is the
//! same page from either command, is written atomically, and bad solutions fail with one line.
//! (The page in a real browser: tests/viewer_browser.rs.)

#[path = "common/cli.rs"]
mod cli;

use cli::{error_line, hddp, listing, s, scratch, success};
use serde_json::Value;
use std::path::Path;

fn example(n: u8) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("examples/test{n}.toml"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The JSON inside the page's `<script id="hddp-data">`.
fn page_data(page: &str) -> Value {
    let start = page.find(r#"<script id="hddp-data" type="application/json">"#).expect("the data element");
    let rest = &page[start..];
    let json = &rest[rest.find('>').unwrap() + 1..rest.find("</script>").unwrap()];
    serde_json::from_str(json).expect("the page's data is JSON")
}

/// Solves Test 2 briefly with --out and --html (title fixed); returns the folder.
fn solved_test2(name: &str) -> std::path::PathBuf {
    let dir = scratch("cli_view", name);
    let problem = dir.join("test2.toml");
    std::fs::write(&problem, example(2)).unwrap();
    let (json, page) = (dir.join("s.json"), dir.join("page.html"));
    let args = ["solve", s(&problem), "--max-iterations", "4", "--out", s(&json), "--html", s(&page)];
    let out = success(&hddp(&args), "hddp solve --html");
    assert!(out.contains("page.html"), "{out}");
    dir
}

#[test]
fn the_page_is_self_contained_and_carries_the_motion() {
    let dir = solved_test2("self_contained");
    let page = std::fs::read_to_string(dir.join("page.html")).unwrap();
    // No network: nothing loaded from elsewhere (three.js's code names URLs only in comments
    // and strings, never as a source).
    for pattern in ["src=\"http", "src='http", "href=\"http", "from 'http", "from \"http", "import('http", "<link"] {
        assert!(!page.contains(pattern), "the page loads {pattern}...");
    }
    assert!(page.contains("Copyright © 2010-2024 three.js authors"), "three.js's licence travels with it");
    assert!(page.contains("data-engine") || page.contains("REVISION"), "three.js is inlined");
    assert!(!page.contains("{{"), "every slot of the template is filled");
    let data = page_data(&page);
    let solution: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    let n = 50;
    assert_eq!(data["format"], 1);
    assert_eq!(data["robot"], "coman");
    let points = data["points"].as_array().unwrap();
    let positions = data["positions"].as_array().unwrap();
    assert_eq!(positions.len(), n + 1, "one row per state");
    assert!(positions.iter().all(|r| r.as_array().unwrap().len() == 3 * points.len()), "a triple per point");
    assert!(points.iter().filter(|p| p["kind"] == "joint").count() == 11, "every joint of CoMan is drawn");
    // The reaches of Test 2, in priority order, drawn at their frames.
    let reaches = data["reaches"].as_array().unwrap();
    let frames: Vec<&str> = reaches.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(frames, ["l_wrist", "r_wrist", "torso"]);
    assert_eq!(reaches[2]["target"], serde_json::json!([0.15, 0.0, 0.25]));
    assert_eq!(reaches.iter().map(|r| r["priority"].as_u64().unwrap()).collect::<Vec<_>>(), [1, 2, 3]);
    // The last frame position of l_wrist is where the solution's final state puts it: 1 um rounding.
    let hddp_robot = hddp::robots::robot("coman").unwrap();
    let x_n: Vec<f64> = solution["states"][n].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let mut wrist =
        hddp::tasks::FrameReach::new(hddp_robot.frame("l_wrist").unwrap(), [0.0; 3], hddp::tasks::Timing::Final, 1.0)
            .unwrap();
    let p = wrist.position(&x_n[..11]).unwrap();
    let k = reaches[0]["point"].as_u64().unwrap() as usize;
    for a in 0..3 {
        let drawn = positions[n][3 * k + a].as_f64().unwrap();
        assert!((drawn - p[a]).abs() <= 1e-6, "axis {a}: drawn {drawn}, kinematics {}", p[a]);
    }
    // Costs per iteration, torques and velocities of the solution; URDF limits (CoMan: 50 N m).
    assert_eq!(data["history"].as_array().unwrap().len(), solution["log"].as_array().unwrap().len());
    assert_eq!(data["torques"].as_array().unwrap().len(), n);
    assert_eq!(data["velocities"].as_array().unwrap().len(), n + 1);
    assert!(data["limits"]["effort"].as_array().unwrap().iter().all(|l| l.as_f64() == Some(50.0)));
    assert_eq!(listing(&dir), ["page.html", "s.json", "test2.toml"], "no temporary file left");
}

#[test]
fn view_of_the_solution_file_is_the_same_page_as_solve_html() {
    let dir = solved_test2("same_page");
    let problem = dir.join("test2.toml");
    let title = format!("hddp: {}", problem.display());
    let again = dir.join("nested/again.html");
    success(&hddp(&["view", s(&dir.join("s.json")), "--out", s(&again), "--title", &title]), "hddp view");
    let a = std::fs::read(dir.join("page.html")).unwrap();
    let b = std::fs::read(&again).unwrap();
    assert!(a == b, "hddp view and hddp solve --html write the same page");
}

#[test]
fn bad_solutions_fail_with_one_line_and_write_nothing() {
    let dir = solved_test2("bad");
    let good: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    let mut cases: Vec<(&str, String, &str)> =
        vec![("not JSON", "{".into(), "not JSON"), ("not a solution", "{}".into(), "problem.robot")];
    let mut edit = |case: &'static str, f: &dyn Fn(&mut Value), words: &'static str| {
        let mut v = good.clone();
        f(&mut v);
        cases.push((case, v.to_string(), words));
    };
    edit("unknown robot", &|v| v["problem"]["robot"] = "comen".into(), "comen");
    edit("short state", &|v| v["states"][3] = serde_json::json!([0.0, 1.0]), "states[3]");
    edit(
        "a control too few",
        &|v| {
            v["controls"].as_array_mut().unwrap().pop();
        },
        "N + 1 states and N controls",
    );
    edit("non-numeric state", &|v| v["states"][0][0] = "x".into(), "states[0]");
    edit("bad target", &|v| v["problem"]["tasks"][0]["target"] = serde_json::json!([1.0]), "3 numbers");
    edit("unknown frame", &|v| v["problem"]["tasks"][1]["frame"] = "r_wristt".into(), "r_wristt");
    for (case, text, words) in cases {
        let file = dir.join("bad.json");
        std::fs::write(&file, text).unwrap();
        let out = dir.join("bad.html");
        let err = error_line(&hddp(&["view", s(&file), "--out", s(&out)]));
        assert!(err.contains(words), "{case}: {err}");
        assert!(!out.exists(), "{case}: no page written");
    }
    let err = error_line(&hddp(&["view", s(&dir.join("missing.json")), "--out", s(&dir.join("m.html"))]));
    assert!(err.contains("missing.json"), "{err}");
}

//! `hddp reproduce` on small cases: the JSON's structure and the invariants of the paper's
//! tables (strict priorities order the errors; the compatible test reaches task 1; HDDP and
//! dense POC agree on it), determinism, and the CSV and SVG outputs.

use serde_json::Value;
use std::path::Path;
use std::process::Command;

fn reproduce(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hddp")).arg("reproduce").args(args).output().expect("run hddp")
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("JSON written")).expect("valid JSON")
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number")).collect()
}

#[test]
fn compatible_test_reaches_task_one_with_hddp_and_poc() {
    let dir = tempdir("compatible");
    let out = dir.join("r.json");
    let o = reproduce(&[
        "--test",
        "3",
        "--table",
        "1",
        "--trials",
        "2",
        "--poc-trials",
        "1",
        "--max-iterations",
        "80",
        "--poc-max-iterations",
        "80",
        "--json",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = json(&out);
    assert_eq!(r["config"]["trials"], 2);
    let t = &r["table1"][0];
    assert_eq!(t["test"], 3);
    assert_eq!(t["offsets"].as_array().unwrap().len(), 2);
    let hddp = &t["hddp"];
    assert_eq!(hddp["runs"].as_array().unwrap().len(), 2);
    let tol = r["config"]["tol_abs"].as_f64().unwrap();
    for run in hddp["runs"].as_array().unwrap() {
        let e = numbers(&run["errors"]);
        assert_eq!(e.len(), 2);
        assert!(e[0] < tol, "task 1 of the compatible test: {e:?}");
        // The offsets are within [0, 5 cm]: the mean of the runs is what the table shows.
    }
    let mean = numbers(&hddp["mean_errors"]);
    let runs: Vec<Vec<f64>> = hddp["runs"].as_array().unwrap().iter().map(|r| numbers(&r["errors"])).collect();
    assert!((mean[0] - (runs[0][0] + runs[1][0]) / 2.0).abs() <= 1e-15 * mean[0].abs().max(1e-300));
    let poc = numbers(&t["poc"]["runs"][0]["errors"]);
    assert!(poc[0] < tol, "POC task 1 {poc:?}: HDDP and POC must agree that task 1 is reached");
    for off in t["offsets"].as_array().unwrap().iter().flat_map(|trial| trial.as_array().unwrap()) {
        assert!(numbers(off).iter().all(|x| (0.0..=0.05).contains(x)), "offset {off}");
    }
}

#[test]
fn conflicting_tests_order_the_errors_as_the_hierarchy_implies() {
    let dir = tempdir("conflicting");
    let out = dir.join("r.json");
    let o = reproduce(&[
        "--test",
        "1",
        "--test",
        "2",
        "--table",
        "1",
        "--trials",
        "1",
        "--poc-trials",
        "0",
        "--max-iterations",
        "300",
        "--json",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = json(&out);
    let tol = r["config"]["tol_abs"].as_f64().unwrap();
    for t in r["table1"].as_array().unwrap() {
        assert!(t["poc"].is_null());
        let e = numbers(&t["hddp"]["runs"][0]["errors"]);
        // The lower reaches conflict with task 1: they pay (centimetres), task 1 does not
        // (sub-millimetre; how far under the 1e-8 tolerance after a fixed number of
        // iterations depends on the path, which round-off changes between builds).
        assert!(e[0] < 1e-6, "test {}: task 1 {e:?}", t["test"]);
        assert!(e[1] > 1e3 * tol && e[1] > 1e3 * e[0], "test {}: task 2 {e:?}", t["test"]);
        assert!(e.iter().all(|x| x.is_finite()));
    }
}

#[test]
fn same_seed_same_numbers_and_every_output_is_written() {
    let dir = tempdir("outputs");
    let run = |name: &str| {
        let out = dir.join(name);
        let o = reproduce(&[
            "--test",
            "2",
            "--table",
            "1",
            "--table",
            "2",
            "--trials",
            "1",
            "--poc-trials",
            "0",
            "--max-iterations",
            "15",
            "--seed",
            "7",
            "--json",
            out.to_str().unwrap(),
            "--csv",
            dir.join("csv").to_str().unwrap(),
            "--plots",
            dir.join("plots").to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (json(&out), String::from_utf8_lossy(&o.stdout).into_owned())
    };
    let (a, stdout) = run("a.json");
    let (b, _) = run("b.json");
    assert_eq!(a["table1"][0]["offsets"], b["table1"][0]["offsets"]);
    assert_eq!(a["table1"][0]["hddp"]["runs"][0]["errors"], b["table1"][0]["hddp"]["runs"][0]["errors"]);
    let rows = |r: &Value| -> Vec<(Value, Value, Value)> {
        r["table2"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| (w["w"].clone(), w["weighted_hddp"]["errors"].clone(), w["weighted_ilqr"]["errors"].clone()))
            .collect()
    };
    assert_eq!(rows(&a), rows(&b), "Table II differs between two runs with the same seed");
    assert_eq!(rows(&a).len(), 6, "six weights");
    assert!(stdout.contains("Table I") && stdout.contains("Table II"), "{stdout}");
    for f in ["table1.csv", "table2.csv", "scaling.csv"] {
        assert!(std::fs::read_to_string(dir.join("csv").join(f)).unwrap().lines().count() >= 1, "{f}");
    }
    for f in ["convergence.svg", "table2_weights.svg", "paths.svg"] {
        let svg = std::fs::read_to_string(dir.join("plots").join(f)).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("polyline"), "{f} is not a drawn SVG");
    }
    // The motion page of the test's first trial (its content: tests/cli_view.rs).
    let page = std::fs::read_to_string(dir.join("plots/test2_motion.html")).unwrap();
    assert!(page.contains(r#"<script id="hddp-data""#) && page.contains("Test 2, trial 1"), "not a motion page");
}

#[test]
fn a_test_without_a_table_runs_table_one_alone() {
    let dir = tempdir("test-alone");
    let out = dir.join("r.json");
    let o = reproduce(&[
        "--test",
        "3",
        "--trials",
        "1",
        "--poc-trials",
        "0",
        "--max-iterations",
        "5",
        "--json",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = json(&out);
    assert_eq!(r["table1"].as_array().unwrap().len(), 1);
    assert!(r["table2"].as_array().unwrap().is_empty(), "--test alone must not run Table II");
    assert!(!String::from_utf8_lossy(&o.stdout).contains("Table II"));
}

#[test]
fn bad_arguments_are_clear_errors() {
    let o = reproduce(&["--trials", "0"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--trials"), "{}", String::from_utf8_lossy(&o.stderr));
    let o = reproduce(&["--test", "4"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("4"));
}

fn tempdir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("hddp-reproduce-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_physical_variant_keeps_torques_positions_and_speeds_within_the_urdf_limits() {
    let dir = tempdir("limits");
    let (out, plots) = (dir.join("r.json"), dir.join("plots"));
    std::fs::create_dir_all(&plots).unwrap();
    let o = reproduce(&[
        "--limits",
        "--test",
        "3",
        "--limits-horizon",
        "40",
        "--max-iterations",
        "20",
        "--json",
        out.to_str().unwrap(),
        "--plots",
        plots.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("Physical variant") && stdout.contains("Test 3"), "{stdout}");
    let r = json(&out);
    assert!(r["table1"].as_array().unwrap().is_empty(), "--limits alone runs the physical variant only");
    let l = &r["limits"][0];
    assert_eq!((l["test"].as_u64(), l["horizon"].as_u64()), (Some(3), Some(40)));
    assert_eq!(l["task_names"][0], "joint limits");
    assert!(l["max_torque"].as_f64().unwrap() <= l["torque_limit"].as_f64().unwrap());
    let tol = r["config"]["tol_abs"].as_f64().unwrap();
    assert!(numbers(&l["costs"])[0] <= tol, "the limits task above its tolerance: {l}");
    assert!(l["position_violation"].as_f64().unwrap() <= (tol).sqrt(), "{l}");
    assert_eq!(l["velocity_limits"], true, "--limits holds the velocity limits too");
    assert!(l["speed_violation"].as_f64().unwrap() <= (tol).sqrt(), "{l}");
    assert!(plots.join("test3_limits_motion.html").exists());
    // The torque figure: a legend entry and a line per joint.
    let svg = std::fs::read_to_string(plots.join("test3_limits_torques.svg")).unwrap();
    for joint in ["WaistLat", "LShSag", "LElbj", "RShYaw", "RElbj"] {
        assert!(svg.contains(&format!("\n{joint}\n")), "{joint} missing from the torque figure");
    }
    assert!(svg.contains("torque [N m]") && svg.matches("<polyline").count() >= 11, "one line per joint");
    // The position limits alone are a variant of --limits only.
    let alone = reproduce(&["--positions-only"]);
    assert!(!alone.status.success() && String::from_utf8_lossy(&alone.stderr).contains("--limits"));
}

#[test]
fn a_settings_file_reaches_every_solve_and_is_echoed() {
    // One Test 1 trial without the final pull (on by default) from --settings: the JSON records
    // the settings, and they change the solve (after at most 150 iterations the trial's effort
    // is 1.67 with the pull, thousands without) while task 1 stays met. A key that is not a
    // setting is refused by name.
    let dir = tempdir("settings");
    let file = dir.join("free.toml");
    std::fs::write(&file, "final_pull = false\n").unwrap();
    let run = |settings: Option<&Path>, out: &Path| {
        let mut args = vec!["--test", "1", "--trials", "1", "--poc-trials", "0", "--max-iterations", "150"];
        if let Some(s) = settings {
            args.extend(["--settings", s.to_str().unwrap()]);
        }
        args.extend(["--json", out.to_str().unwrap()]);
        let o = reproduce(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        json(out)
    };
    let pulled = run(None, &dir.join("pulled.json"));
    let free = run(Some(&file), &dir.join("free.json"));
    assert_eq!(pulled["config"]["settings"]["final_pull"], true);
    assert_eq!(free["config"]["settings"]["final_pull"], false);
    assert_eq!(free["config"]["settings"]["max_iterations"], 150);
    let effort = |r: &Value| *numbers(&r["table1"][0]["hddp"]["runs"][0]["costs"]).last().unwrap();
    assert!(
        effort(&pulled) < 0.1 * effort(&free),
        "effort {} with the pull, {} without",
        effort(&pulled),
        effort(&free)
    );
    let task1 = numbers(&pulled["table1"][0]["hddp"]["runs"][0]["errors"])[0];
    assert!(task1 < pulled["config"]["tol_abs"].as_f64().unwrap(), "task 1 at {task1:e}");
    std::fs::write(&file, "final_pull = false\nfinal_pul = true\n").unwrap();
    let o = reproduce(&["--test", "1", "--trials", "1", "--settings", file.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--settings") && err.contains("final_pul"), "{err}");
}

/// `--problems` writes Table I's trials and Table II's weighted costs as the problem files of
/// the committed references (`tests/reference/tables/`, made by `scripts/codegen reference`
/// from them), byte for byte, and `--references` compares each with the reference of its name.
#[test]
fn trial_problem_files_are_the_committed_references_problems_and_are_compared_with_them() {
    let dir = tempdir("problems");
    let out = dir.join("r.json");
    let committed = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/tables");
    let o = reproduce(&[
        "--test",
        "1",
        "--test",
        "2",
        "--test",
        "3",
        "--table",
        "1",
        "--table",
        "2",
        "--trials",
        "10",
        "--poc-trials",
        "0",
        "--max-iterations",
        "1",
        "--problems",
        dir.to_str().unwrap(),
        "--references",
        committed.to_str().unwrap(),
        "--json",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut files = 0;
    for entry in std::fs::read_dir(&committed).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let name = path.file_name().unwrap();
            let written = std::fs::read_to_string(dir.join(name)).expect("a trial's problem file written");
            assert_eq!(written, std::fs::read_to_string(&path).unwrap(), "{name:?} differs from the committed one");
            files += 1;
        }
    }
    assert_eq!(files, 32, "the committed problems: 10 trials per test, Table II at w = 10 and 100");
    let r = json(&out);
    let stdout = String::from_utf8_lossy(&o.stdout);
    for t in r["table1"].as_array().unwrap() {
        let n = t["test"].as_u64().unwrap();
        assert!(stdout.contains(&format!("Test {n}, HDDP against the reference solutions")), "{stdout}");
        let comparisons = t["references"].as_array().unwrap();
        assert_eq!(comparisons.len(), 10, "Test {n}");
        for (k, c) in comparisons.iter().enumerate() {
            assert_eq!(c["trial"], k);
            let reference = json(&committed.join(format!("test{n}_trial{k}.json")));
            let (want, hddp) = (numbers(&reference["costs"]), numbers(&t["hddp"]["runs"][k]["costs"]));
            assert_eq!(numbers(&c["reference_costs"]), want);
            assert_eq!(numbers(&c["hddp_costs"]), hddp);
            let tol = r["config"]["tol_abs"].as_f64().unwrap();
            for (j, rel) in c["relative"].as_array().unwrap().iter().enumerate() {
                match rel.as_f64() {
                    Some(rel) => assert_eq!(rel, (hddp[j] - want[j]) / want[j]),
                    None => {
                        assert!(want[j] <= 1.01 * reference["tol_abs"].as_f64().unwrap(), "{c}");
                        assert_eq!(c["met"][j].as_bool(), Some(hddp[j] <= 1.01 * tol), "{c}");
                    }
                }
            }
        }
    }
    // Table II: each weight against the reference of its weighted cost.
    assert!(stdout.contains("Table II against the reference solutions"), "{stdout}");
    // IPOPT solves the weighted costs up to w = 100 (docs/results.md, Table II).
    let rows = r["table2"].as_array().unwrap();
    assert_eq!(rows.iter().filter(|row| !row["reference"].is_null()).count(), 2);
    for row in rows.iter().filter(|row| row["w"].as_f64().unwrap() <= 100.0) {
        let w = row["w"].as_f64().unwrap();
        let f = &row["reference"];
        let reference = json(&committed.join(format!("table2_w{w:e}.json")));
        let cost: f64 = numbers(&reference["costs"]).iter().sum();
        assert_eq!(f["cost"].as_f64(), Some(cost), "w = {w}");
        for (method, key) in [("weighted_hddp", "hddp_relative"), ("weighted_ilqr", "ilqr_relative")] {
            let c = numbers(&row[method]["costs"])[0];
            assert_eq!(f[key].as_f64(), Some((c - cost) / cost), "w = {w}, {method}");
        }
        assert_eq!(numbers(&f["errors"]).len(), 3);
    }
    // A reference of another problem is refused, naming the file and what differs: another
    // test's, another seed's trial (the same tasks, other targets), another weight's.
    let wrong = tempdir("wrong-reference");
    std::fs::copy(committed.join("test1_trial0.json"), wrong.join("test2_trial0.json")).unwrap();
    std::fs::copy(committed.join("table2_w1e2.json"), wrong.join("table2_w1e1.json")).unwrap();
    let (wrong, committed) = (wrong.to_str().unwrap(), committed.to_str().unwrap());
    let quick = ["--poc-trials", "0", "--max-iterations", "1", "--references"];
    for (args, folder, file, what) in [
        (&["--test", "2", "--trials", "1"][..], wrong, "test2_trial0.json", "tasks where the problem has 4"),
        (&["--test", "3", "--trials", "1", "--seed", "7"][..], committed, "test3_trial0.json", "tasks[0].target"),
        (&["--table", "2"][..], wrong, "table2_w1e1.json", "tasks[0].weight"),
        (&["--test", "3", "--trials", "1"][..], "no-such-folder", "no-such-folder", "not a folder"),
    ] {
        let all: Vec<&str> = args.iter().chain(&quick).copied().chain([folder]).collect();
        let o = reproduce(&all);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{all:?} accepted a wrong reference");
        assert!(err.contains("--references") && err.contains(file) && err.contains(what), "{all:?}: {err}");
    }
}

//! `hddp solve PROBLEM.toml`: the example problem files solve and match the paper's tests as
//! the library builds them, the JSON output has the documented shapes, and bad problem files
//! fail with one line naming the field, without writing an output file.

use hddp::experiments::paper::{self, Ending};
use hddp::robots;
use hddp::solver::{Hddp, Settings};
use serde_json::Value;
use std::path::{Path, PathBuf};

#[path = "common/cli.rs"]
mod cli;

use cli::{error_line, hddp, s, text};

/// An empty scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    cli::scratch("cli_solve", name)
}

fn example(n: u8) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("examples/test{n}.toml"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Runs `hddp solve` on `problem` with `--out` and `extra` arguments; returns stdout and the JSON.
fn solve(dir: &Path, problem: &str, extra: &[&str]) -> (String, Value) {
    let (file, out) = (dir.join("problem.toml"), dir.join("solution.json"));
    std::fs::write(&file, problem).unwrap();
    let mut args = vec!["solve", s(&file), "--out", s(&out)];
    args.extend_from_slice(extra);
    let run = hddp(&args);
    assert!(run.status.success(), "hddp {args:?} failed:\n{}", text(&run.stderr));
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).expect("the output is JSON");
    (text(&run.stdout), json)
}

fn numbers(v: &Value, what: &str) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("{what} is not a list"))
        .iter()
        .map(|x| x.as_f64().unwrap_or_else(|| panic!("{what}: {x} is not a number")))
        .collect()
}

fn rows(v: &Value, count: usize, len: usize, what: &str) -> Vec<Vec<f64>> {
    let list = v.as_array().unwrap_or_else(|| panic!("{what} is not a list"));
    assert_eq!(list.len(), count, "{what}: count");
    list.iter()
        .enumerate()
        .map(|(i, r)| {
            let r = numbers(r, &format!("{what}[{i}]"));
            assert_eq!(r.len(), len, "{what}[{i}]: length");
            r
        })
        .collect()
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-300)
}

/// Checks the documented shapes and invariants of a solution file of a coman problem.
fn check_solution(json: &Value, horizon: usize, tasks: usize) {
    let robot = robots::robot("coman").unwrap();
    let (nx, nu) = (robot.nx(), robot.nv());
    let states = rows(&json["states"], horizon + 1, nx, "states");
    rows(&json["controls"], horizon, nu, "controls");
    let gains = json["gains"].as_array().expect("gains");
    assert_eq!(gains.len(), horizon, "one gain matrix per step");
    for (i, k) in gains.iter().enumerate() {
        rows(k, nu, nx, &format!("gains[{i}]"));
    }
    let x0 = numbers(&json["problem"]["x0"], "problem.x0");
    assert_eq!(states[0], x0, "the first state is x0");
    let costs = numbers(&json["costs"], "costs");
    assert_eq!(costs.len(), tasks);
    assert_eq!(json["task_names"].as_array().unwrap().len(), tasks);
    assert!(costs.iter().all(|c| c.is_finite() && *c >= 0.0), "{costs:?}");
    let log = json["log"].as_array().expect("log");
    assert_eq!(json["iterations"].as_u64().unwrap() as usize, log.len());
    assert!(json["solve_time_s"].as_f64().unwrap() > 0.0);
    let last = log.iter().rev().find(|e| e["accepted"].as_bool().unwrap()).expect("some iteration was accepted");
    // Unless the solve ended in the final pull, whose entries hold the costs of the tasks it
    // stands in for (flagged "pulled"); the solution's are the tasks' own: the entry's
    // "task_costs" (the pull was kept) or the costs from before the pull (undone).
    let logged = numbers(&last["costs"], "log costs");
    if !last["pulled"].as_bool().expect("log.pulled") {
        assert_eq!(logged, costs, "costs are those of the last accepted iteration");
    } else {
        let first = log.iter().position(|e| e["pulled"].as_bool().unwrap()).unwrap();
        let before = numbers(&log[first.checked_sub(1).expect("the first iteration is free")]["costs"], "log costs");
        let own = numbers(&last["task_costs"], "log task_costs");
        assert!(
            own == costs || before == costs,
            "pulled {logged:?} (own {own:?}), before {before:?}, solution {costs:?}"
        );
    }
    for e in log {
        for key in ["costs", "task_costs", "steps", "lambda", "mu", "predicted"] {
            assert_eq!(numbers(&e[key], key).len(), tasks, "log.{key}");
        }
        assert!(e["rollouts"].is_u64() && e["time_s"].as_f64().unwrap() >= 0.0);
        for key in ["linearize_s", "backward_s", "line_search_s"] {
            assert!(e["phases"][key].as_f64().unwrap() >= 0.0, "phases.{key}");
        }
    }
}

#[test]
fn examples_solve_as_the_papers_tests_with_the_documented_json() {
    let robot = robots::robot("coman").unwrap();
    let iterations = 8;
    for n in 1..=3u8 {
        let dir = scratch(&format!("example{n}"));
        let problem = format!("{}\n[settings]\nmax_iterations = {iterations}\n", example(n));
        let (stdout, json) = solve(&dir, &problem, &[]);
        assert_eq!(stdout.lines().count(), 1, "one summary line:\n{stdout}");
        assert!(
            stdout.contains(&format!("after {iterations} iterations")) && stdout.contains("final costs: reach l_wrist"),
            "{stdout}"
        );
        let test = paper::test(n).unwrap();
        let tasks = test.reaches.len() + 1;
        check_solution(&json, paper::HORIZON, tasks);
        assert_eq!(json["problem"]["settings"]["max_iterations"], iterations);
        assert_eq!(json["problem"]["dt"].as_f64().unwrap(), robot.dt());

        // The same problem built by the library: the same iterates.
        let hierarchy = paper::hierarchy(robot, &test, &[], Ending::Paper).unwrap();
        let settings = Settings::builder().max_iterations(iterations).build().unwrap();
        let reference = Hddp::new(paper::problem(robot, hierarchy).unwrap(), settings).unwrap().solve().unwrap();
        let names: Vec<&str> = json["task_names"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
        assert_eq!(names, reference.task_names, "test {n}");
        assert_eq!(json["status"].as_str().unwrap(), reference.status.to_string());
        let costs = numbers(&json["costs"], "costs");
        for (k, (a, b)) in costs.iter().zip(&reference.costs).enumerate() {
            assert!(close(*a, *b, 1e-12), "test {n} task {}: file {a:e}, library {b:e}", k + 1);
        }
        let last = numbers(&json["states"][paper::HORIZON], "x_N");
        for (a, b) in last.iter().zip(reference.trajectory.states[paper::HORIZON].iter()) {
            assert!(close(*a, *b, 1e-12) || (a - b).abs() < 1e-14, "test {n} x_N: {a} vs {b}");
        }
    }
}

#[test]
fn test3_reaches_its_compatible_targets_and_the_flag_overrides_the_limit() {
    let dir = scratch("test3_80");
    let (_, json) = solve(&dir, &example(3), &["--max-iterations", "80"]);
    check_solution(&json, paper::HORIZON, 3);
    assert_eq!(json["problem"]["settings"]["max_iterations"], 80);
    assert!(json["iterations"].as_u64().unwrap() <= 80);
    let costs = numbers(&json["costs"], "costs");
    assert!(costs[0] < 1e-8, "task 1 of test 3 cost {:e}", costs[0]);
    assert!(costs[1] < 1e-6, "task 2 of test 3 (compatible with task 1) cost {:e}", costs[1]);

    // Two linearization threads: the same solve, to the last bit, and recorded as asked.
    let (_, threaded) = solve(&dir, &example(3), &["--max-iterations", "80", "--threads", "2"]);
    assert_eq!(threaded["problem"]["settings"]["threads"], 2);
    assert_eq!(threaded["costs"], json["costs"]);
    assert_eq!(threaded["controls"], json["controls"]);
    let refused = hddp(&["solve", &example_path(3), "--threads", "0"]);
    assert!(!refused.status.success() && error_line(&refused).contains("--threads"), "{}", error_line(&refused));
}

fn example_path(n: u8) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("examples/test{n}.toml")).to_str().unwrap().to_owned()
}

#[test]
fn without_out_a_human_summary_and_with_verbose_a_line_per_iteration() {
    let dir = scratch("summary");
    let file = dir.join("problem.toml");
    std::fs::write(&file, example(2)).unwrap();
    let run = hddp(&["solve", s(&file), "--max-iterations", "3", "--verbose"]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    let out = text(&run.stdout);
    let first = out.lines().next().unwrap();
    assert!(first.starts_with(s(&file)) && first.contains("hddp iteration limit after 3 iterations in "), "{out}");
    for name in ["reach l_wrist", "reach r_wrist", "reach torso", "effort"] {
        assert!(first.contains(name) && out.lines().skip(1).any(|l| l.contains(name)), "{name}:\n{out}");
    }
    let table = text(&run.stderr);
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 4, "verbose: a header, then one line per iteration:\n{table}");
    for column in ["iter", "cost 1", "cost 4", "lambda 1", "mu 1", "step 4", "rollouts", "time"] {
        assert!(lines[0].contains(column), "header lacks '{column}':\n{table}");
    }
    assert!(lines[1..].iter().enumerate().all(|(i, l)| l.trim_start().starts_with(&(i + 1).to_string())), "{table}");
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "nothing written without --out");
}

#[test]
fn with_verbose_the_rounds_of_the_targets_descent_are_reported() {
    // Test 1 with the defaults: the pull converges, its target moves along the reaches' static
    // optima round by round, and the verbose log says so between the iterations' lines.
    let dir = scratch("descent");
    let file = dir.join("problem.toml");
    std::fs::write(&file, example(1)).unwrap();
    let run = hddp(&["solve", s(&file), "--verbose"]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    let log = text(&run.stderr);
    let rounds: Vec<&str> = log.lines().filter(|l| l.starts_with("target's descent, round ")).collect();
    assert!(rounds.len() >= 3 && rounds[0].starts_with("target's descent, round 1:"), "{log}");
    assert!(rounds.iter().all(|l| l.contains("predicted decrease")), "{log}");
    let over = log.lines().filter(|l| l.starts_with("target's descent over after ")).count();
    assert_eq!(over, 1, "{log}");
    assert!(text(&run.stdout).lines().next().unwrap().contains("hddp converged after"), "{}", text(&run.stdout));
}

#[test]
fn ilqr_sums_the_tasks_and_poc_has_no_feedback() {
    let dir = scratch("ilqr");
    let problem = example(3).replace("solver = \"hddp\"", "solver = \"ilqr\"");
    let (stdout, json) = solve(&dir, &problem, &["--max-iterations", "5"]);
    check_solution(&json, paper::HORIZON, 1);
    let terms = numbers(&json["terms"]["costs"], "terms");
    assert_eq!(terms.len(), 3);
    let total: f64 = terms.iter().sum();
    let cost = json["costs"][0].as_f64().unwrap();
    assert!(close(total, cost, 1e-9), "terms sum to {total:e}, the weighted cost is {cost:e}");
    assert!(stdout.contains("ilqr") && stdout.contains("weighted sum"), "{stdout}");

    let dir = scratch("poc");
    let problem = example(3).replace("solver = \"hddp\"", "solver = \"poc\"").replace("horizon = 50", "horizon = 10");
    let (_, json) = solve(&dir, &problem, &["--max-iterations", "2"]);
    check_solution(&json, 10, 3);
    let gains = json["gains"].as_array().unwrap();
    assert!(
        gains.iter().flat_map(|k| k.as_array().unwrap()).flat_map(|r| numbers(r, "gain row")).all(|g| g == 0.0),
        "POC is open loop"
    );
}

#[test]
fn bad_problem_files_fail_with_one_line_naming_the_field_and_write_nothing() {
    let good = example(3);
    let edit = |from: &str, to: &str| {
        assert!(good.contains(from), "{from}");
        good.replacen(from, to, 1)
    };
    let target2 = "target = [0.25, -0.20, 0.10]";
    let v_line = "    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,  # v";
    let cases: Vec<(&str, String, &str, &str)> = vec![
        // (case, file, field the error names, words it must contain)
        ("unknown robot", edit("robot = \"coman\"", "robot = \"comen\""), "robot", "coman"),
        ("missing robot", edit("robot = \"coman\"", ""), "robot", "missing"),
        (
            "unknown frame",
            edit("frame = \"l_wrist\"", "frame = \"l_wirst\""),
            "tasks[0].frame",
            "l_wrist, r_wrist, torso",
        ),
        ("unknown task kind", edit("kind = \"effort\"", "kind = \"efort\""), "tasks[2].kind", "final_velocity"),
        ("missing kind", edit("kind = \"effort\"", ""), "tasks[2].kind", "missing"),
        ("missing target", edit(target2, ""), "tasks[1].target", "missing"),
        ("target of length 2", edit(target2, "target = [0.25, -0.20]"), "tasks[1].target", "[x, y, z]"),
        ("target not a list", edit(target2, "target = 0.25"), "tasks[1].target", "sequence"),
        (
            "field of another kind",
            edit("kind = \"effort\"", "kind = \"effort\"\nframe = \"torso\""),
            "tasks[2].frame",
            "weight, reference",
        ),
        ("horizon = 0", edit("horizon = 50", "horizon = 0"), "horizon", "1..="),
        ("negative horizon", edit("horizon = 50", "horizon = -3"), "horizon", "-3"),
        ("missing horizon", edit("horizon = 50", ""), "horizon", "missing"),
        ("dt = 0", edit("dt = 0.005", "dt = 0.0"), "dt", "> 0"),
        ("dt < 0", edit("dt = 0.005", "dt = -0.005"), "dt", "> 0"),
        ("dt not matching", edit("dt = 0.005", "dt = 0.01"), "dt", "generated with dt = 0.005 s"),
        ("NaN in x0", edit(v_line, &v_line.replacen("0.0", "nan", 1)), "x0[11]", "finite"),
        ("x0 too short", edit(v_line, "    #"), "x0", "22"),
        (
            "initial controls too short",
            edit("initial_controls = \"gravity\"", "initial_controls = [1.0, 2.0]"),
            "initial_controls",
            "11",
        ),
        (
            "unknown initial controls",
            edit("initial_controls = \"gravity\"", "initial_controls = \"zero\""),
            "initial_controls",
            "gravity",
        ),
        ("weight = 0", edit("weight = 1e-3", "weight = 0"), "tasks[2].weight", "> 0"),
        ("negative weight", edit("weight = 1.0", "weight = -1.0"), "tasks[0].weight", "> 0"),
        ("unknown top-level field", format!("colour = \"blue\"\n{good}"), "colour", "unknown field"),
        ("unknown solver", edit("solver = \"hddp\"", "solver = \"ddp\""), "solver", "ilqr"),
        ("invalid TOML syntax", edit("horizon = 50", "horizon = = 50"), "line ", "invalid TOML"),
        (
            "max_iterations = 0",
            format!("{good}\n[settings]\nmax_iterations = 0\n"),
            "settings.max_iterations",
            "at least one",
        ),
        ("unknown setting", format!("{good}\n[settings]\ntolerance = 1e-3\n"), "settings.tolerance", "tol_abs"),
        ("NaN setting", format!("{good}\n[settings]\ntol_rel = nan\n"), "settings.tol_rel", "finite"),
        ("no task", good.split("[[tasks]]").next().unwrap().to_string(), "tasks", "at least one"),
    ];
    let dir = scratch("bad");
    let (file, out) = (dir.join("problem.toml"), dir.join("solution.json"));
    for (case, problem, field, words) in &cases {
        std::fs::write(&file, problem).unwrap();
        let err = error_line(&hddp(&["solve", s(&file), "--out", s(&out)]));
        let prefix = format!("error: invalid problem file {}: {field}", file.display());
        assert!(err.starts_with(&prefix), "{case}: expected the field {field}, got\n{err}");
        assert!(err.contains(words), "{case}: '{words}' missing from\n{err}");
        assert!(!out.exists(), "{case}: an output file was written");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "{case}: a stray file was written");
    }

    std::fs::write(&file, &good).unwrap();
    let err = error_line(&hddp(&["solve", s(&file), "--out", s(&out), "--max-iterations", "0"]));
    assert!(err.contains("--max-iterations: 0"), "{err}");
    let err = error_line(&hddp(&["solve", s(&file), "--out", s(&file)]));
    assert!(err.contains("--out") && err.contains("problem file itself"), "{err}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), good, "the problem file is untouched");
    let missing = dir.join("none.toml");
    let err = error_line(&hddp(&["solve", s(&missing), "--out", s(&out)]));
    assert!(err.contains(s(&missing)), "{err}");
    assert!(!out.exists());
}

#[test]
fn warm_start_reads_the_controls_of_a_solution_and_refuses_bad_files() {
    let dir = scratch("warm_start");
    let (_, first) = solve(&dir, &example(3), &["--max-iterations", "5"]);
    let saved = dir.join("first.json");
    std::fs::write(&saved, first.to_string()).unwrap();
    // A solution's own controls: the warm start begins where the first solve ended, so one
    // iteration from there keeps task 1 within its bound of that end, far below where one
    // iteration from the cold start leaves it.
    let (_, warm) = solve(&dir, &example(3), &["--max-iterations", "1", "--warm-start", s(&saved)]);
    let (_, cold) = solve(&dir, &example(3), &["--max-iterations", "1"]);
    let end = numbers(&first["costs"], "costs")[0];
    let (warm, cold) = (numbers(&warm["costs"], "costs")[0], numbers(&cold["costs"], "costs")[0]);
    assert!(
        warm <= end.max(1e-8) + 1e-8 && warm < cold,
        "task 1: first solve ended at {end:e}; warm {warm:e}, cold {cold:e}"
    );

    let file = dir.join("problem.toml");
    let cases = [
        ("not json", "not JSON"),
        ("{\"costs\": []}", "no \"controls\" list"),
        ("{\"controls\": [[1.0, \"x\"]]}", "controls[0] is not a list of numbers"),
        ("{\"controls\": [[1.0]]}", "initial controls"),
    ];
    for (content, message) in cases {
        let bad = dir.join("bad.json");
        std::fs::write(&bad, content).unwrap();
        let err = error_line(&hddp(&["solve", s(&file), "--warm-start", s(&bad)]));
        assert!(err.contains(message), "{content}: {err}");
    }
}

#[test]
fn torque_limits_clamp_the_initial_controls_with_a_warning_and_the_solution_reports_the_limits() {
    let dir = scratch("torque_limits");
    let file = dir.join("problem.toml");
    // Initial controls of 80 N m on the first joint, outside the URDF's 50 N m.
    let problem = example(2)
        .replace("solver = \"hddp\"", "solver = \"hddp\"\ntorque_limits = \"urdf\"")
        .replace("initial_controls = \"gravity\"", &format!("initial_controls = [80.0{}]", ", 0.0".repeat(10)));
    std::fs::write(&file, &problem).unwrap();
    let out = dir.join("solution.json");
    let run = hddp(&["solve", s(&file), "--max-iterations", "12", "--out", s(&out)]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    let err = text(&run.stderr);
    assert!(err.contains("warning: 50 initial control entries lie outside torque_limits; they are clamped"), "{err}");
    let stdout = text(&run.stdout);
    let line = stdout.lines().find(|l| l.contains("torque limits:")).expect("a torque limits line");
    assert!(line.contains("of 550 controls at a limit"), "{line}");
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let active: Vec<u64> = json["active_limits"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    assert_eq!(active.len(), 11);
    let controls = json["controls"].as_array().unwrap();
    let mut at_limit = 0;
    for u in controls {
        for v in u.as_array().unwrap() {
            let v = v.as_f64().unwrap();
            assert!(v.abs() <= 50.0, "a torque of {v} N m");
            at_limit += usize::from(v.abs() >= 50.0 * (1.0 - 1e-9));
        }
    }
    assert_eq!(active.iter().sum::<u64>() as usize, at_limit, "active_limits counts the controls at a limit");
    assert!(line.contains(&format!("{at_limit} of 550")), "{line}");
    assert_eq!(json["problem"]["torque_limits"].as_array().unwrap().len(), 11, "the resolved problem records them");
}

#[test]
fn limits_urdf_solves_with_every_limit_and_reports_the_joint_limits_in_use() {
    let dir = scratch("limits_urdf");
    let file = dir.join("problem.toml");
    std::fs::write(&file, example(3).replace("solver = \"hddp\"", "solver = \"hddp\"\nlimits = \"urdf\"")).unwrap();
    let out = dir.join("solution.json");
    let run = hddp(&["solve", s(&file), "--max-iterations", "15", "--out", s(&out)]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    let stdout = text(&run.stdout);
    assert!(stdout.contains("torque limits:"), "{stdout}");
    let line = stdout.lines().find(|l| l.contains("joint limits:")).expect("a joint limits line");
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(json["task_names"][0], "joint limits", "the limits come first");
    assert_eq!(json["problem"]["torque_limits"].as_array().unwrap().len(), 11);
    // The counts, recomputed from the states and the URDF's position and velocity limits.
    let model = hddp::robots::robot("coman").unwrap().native_model().unwrap();
    let nv = model.joints().len();
    let states: Vec<Vec<f64>> = json["states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect())
        .collect();
    let band = hddp::tasks::HOLD_ZONE;
    let (mut expected, mut outside) = (vec![0u64; 22], 0.0f64);
    for x in &states {
        for (j, joint) in model.joints().iter().enumerate() {
            let (lo, up) = (joint.limits.lower, joint.limits.upper);
            expected[j] += u64::from(x[j] > up - band || x[j] < lo + band);
            outside = outside.max(x[j] - up).max(lo - x[j]);
            let speed = joint.limits.velocity;
            expected[nv + j] += u64::from(x[nv + j].abs() > speed - band);
            outside = outside.max(x[nv + j].abs() - speed);
        }
    }
    let counts: Vec<u64> =
        json["active_joint_limits"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    assert_eq!(counts, expected);
    assert!(counts.iter().any(|&c| c > 0), "the elbows start at their limit");
    let violation = json["joint_limit_violation"].as_f64().unwrap();
    assert!((violation - outside.max(0.0)).abs() <= 1e-15, "{violation} vs {outside}");
    let held = expected.iter().filter(|&&c| c > 0).count();
    assert!(
        line.contains(&format!("joint limits: {held} of 22 bounded coordinates")) && line.contains("LElbj"),
        "{line}"
    );
}

//! The `hddp` binary's subcommands on the generated robots: `robots`, `check-derivatives`, `eval`
//! (JSON against the native model and the library's Jacobians, row-major), and their errors.

use hddp::dynamics::{DiscreteDynamics, SemiImplicitEuler, FD_STEP};
use hddp::robots::{self, Robot};
use nalgebra::DMatrix;
use serde_json::Value;
use std::process::{Command, Output};

fn hddp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hddp")).args(args).output().expect("run the hddp binary")
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The single line an invocation that must fail wrote to stderr.
fn error_line(out: &Output) -> String {
    assert!(!out.status.success(), "expected a failure, got stdout {}", stdout(out));
    let err = String::from_utf8_lossy(&out.stderr).trim().to_string();
    assert_eq!(err.lines().count(), 1, "one-line error expected, got:\n{err}");
    assert!(err.starts_with("error: "), "{err}");
    err
}

fn list(values: &[f64]) -> String {
    values.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")
}

/// A state with non-zero velocity and torques away from equilibrium: (q, v, u).
fn state(robot: Robot) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = robot.nv();
    let q = (0..n).map(|i| 0.4 * (1.3 * i as f64 + 0.5).sin()).collect();
    let v = (0..n).map(|i| 0.7 * (0.8 * i as f64 + 0.2).cos()).collect();
    let u = (0..n).map(|i| 2.0 * (2.1 * i as f64).sin()).collect();
    (q, v, u)
}

fn matrix(value: &Value, rows: usize, cols: usize, what: &str) -> DMatrix<f64> {
    let r = value.as_array().unwrap_or_else(|| panic!("{what} is not a list of rows"));
    assert_eq!(r.len(), rows, "{what}: rows");
    DMatrix::from_fn(rows, cols, |i, j| {
        let row = r[i].as_array().unwrap_or_else(|| panic!("{what}[{i}] is not a list"));
        assert_eq!(row.len(), cols, "{what}[{i}]: columns");
        row[j].as_f64().unwrap()
    })
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

#[test]
fn robots_lists_every_compiled_robot() {
    let out = hddp(&["robots"]);
    assert!(out.status.success());
    let text = stdout(&out);
    for r in robots::all() {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("{}:", r.name())))
            .unwrap_or_else(|| panic!("{} missing:\n{text}", r.name()));
        assert!(line.contains(&format!("nv = {}", r.nv())) && line.contains(&format!("dt = {} s", r.dt())), "{line}");
        assert!(text.contains(&r.joints().join(", ")), "{text}");
        assert!(text.contains(&r.frame_names().collect::<Vec<_>>().join(", ")), "{text}");
    }
}

#[test]
fn every_subcommand_has_help() {
    for (cmd, words) in
        [("robots", "List the generated robots"), ("check-derivatives", "--samples"), ("eval", "rows of fx")]
    {
        let out = hddp(&[cmd, "--help"]);
        assert!(out.status.success() && stdout(&out).contains(words), "{cmd} --help:\n{}", stdout(&out));
    }
}

#[test]
fn numeric_flags_take_negative_numbers_as_values() {
    // A comma list that starts with a minus sign, and space-separated negative numbers.
    let robot = robots::robot("coman").unwrap();
    let n = robot.nv();
    let q: Vec<f64> = (0..n).map(|i| -0.1 + 0.02 * i as f64).collect();
    let zeros = vec![0.0; n];
    let joined = hddp(&["eval", "--robot", "coman", "--q", &list(&q), "--v", &list(&zeros), "--u", &list(&zeros)]);
    assert!(joined.status.success(), "{}", String::from_utf8_lossy(&joined.stderr));
    let words: Vec<String> = q.iter().map(|x| x.to_string()).collect();
    let mut args = vec!["eval", "--robot", "coman", "--q"];
    args.extend(words.iter().map(String::as_str));
    let zero_list = list(&zeros);
    args.extend(["--v", &zero_list, "--u", &zero_list]);
    let spaced = hddp(&args);
    assert!(spaced.status.success(), "{}", String::from_utf8_lossy(&spaced.stderr));
    assert_eq!(stdout(&joined), stdout(&spaced), "both spellings give the same evaluation");
    let f: Value = serde_json::from_str(&stdout(&joined)).unwrap();
    assert!((f["f"][0].as_f64().unwrap() - q[0]).abs() < 1e-3, "q_0 = -0.1 was read: {}", f["f"][0]);
    // A negative value of a count is reported as an invalid value of that flag, not as an
    // unknown argument.
    let out = hddp(&["check-derivatives", "--robot", "coman", "--samples", "-3"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("invalid value '-3' for '--samples"), "{err}");
}

#[test]
fn eval_prints_the_generated_step_and_row_major_jacobians() {
    let robot = robots::robot("coman").unwrap();
    let (n, nx) = (robot.nv(), robot.nx());
    let (q, v, u) = state(robot);
    let out = hddp(&["eval", "--robot", "coman", "--q", &list(&q), "--v", &list(&v), "--u", &list(&u)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: Value = serde_json::from_str(&stdout(&out)).expect("eval prints JSON");
    let f: Vec<f64> = json["f"].as_array().expect("f is a list").iter().map(|y| y.as_f64().unwrap()).collect();
    let fx = matrix(&json["fx"], nx, nx, "fx");
    let fu = matrix(&json["fu"], nx, n, "fu");
    assert_eq!(f.len(), nx);

    let x: Vec<f64> = q.iter().chain(&v).copied().collect();
    let native = SemiImplicitEuler::new(robot.native_model().unwrap(), robot.dt()).unwrap();
    let mut nws = native.workspace().unwrap();
    let mut x_next = vec![0.0; nx];
    native.step(&mut nws, &x, &u, &mut x_next).unwrap();
    for (a, b) in f.iter().zip(&x_next) {
        assert!(close(*a, *b, 1e-12), "f: {a} vs native {b}");
    }

    let dynamics = robot.dynamics();
    let mut ws = dynamics.workspace().unwrap();
    let (mut gfx, mut gfu) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, n));
    dynamics.derivatives(&mut ws, &x, &u, &mut x_next, &mut gfx, &mut gfu).unwrap();
    for (a, b) in fx.iter().zip(gfx.iter()).chain(fu.iter().zip(gfu.iter())) {
        assert!(close(*a, *b, 1e-14), "{a} vs library {b}");
    }

    // The most asymmetric entry fx[r][c] = dx'_r / dx_c against a central difference in x_c.
    let (r, c) = (0..nx)
        .flat_map(|r| (0..nx).map(move |c| (r, c)))
        .max_by(|&(a, b), &(c, d)| (gfx[(a, b)] - gfx[(b, a)]).abs().total_cmp(&(gfx[(c, d)] - gfx[(d, c)]).abs()))
        .unwrap();
    let h = FD_STEP * x[c].abs().max(1.0);
    let (mut plus, mut minus) = (vec![0.0; nx], vec![0.0; nx]);
    let mut z = x.clone();
    z[c] = x[c] + h;
    native.step(&mut nws, &z, &u, &mut plus).unwrap();
    z[c] = x[c] - h;
    native.step(&mut nws, &z, &u, &mut minus).unwrap();
    let fd = (plus[r] - minus[r]) / (2.0 * h);
    assert!(!close(fx[(c, r)], fd, 1e-3), "entry ({r}, {c}) does not tell rows from columns");
    assert!(
        close(fx[(r, c)], fd, 1e-6),
        "fx[{r}][{c}] = {} but d x'_{r} / d x_{c} = {fd} by central differences",
        fx[(r, c)]
    );
}

#[test]
fn check_derivatives_passes_for_coman() {
    let out = hddp(&["check-derivatives", "--robot", "coman", "--samples", "5"]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    let robot = robots::robot("coman").unwrap();
    for f in robot.functions() {
        for o in f.outputs {
            // A row names one output, or several checked together (`f.h,h_aq`).
            let what = format!("{}.{}", f.symbol, o.name);
            let names = |w: &str| {
                w == what
                    || w.strip_prefix(&format!("{}.", f.symbol))
                        .is_some_and(|outs| outs.split(',').any(|x| x == o.name))
            };
            let line = text
                .lines()
                .find(|l| l.split_whitespace().next().is_some_and(names))
                .unwrap_or_else(|| panic!("no row {what}:\n{text}"));
            assert!(line.ends_with("PASS"), "{line}");
        }
    }
    assert!(!text.contains("FAIL"), "{text}");
}

#[test]
fn bad_inputs_are_one_line_errors_naming_the_problem() {
    let err = error_line(&hddp(&["check-derivatives", "--robot", "nosuch"]));
    assert!(err.contains("no generated robot 'nosuch'") && err.contains("coman"), "{err}");
    let err = error_line(&hddp(&["eval", "--robot", "nosuch", "--q", "0", "--v", "0", "--u", "0"]));
    assert!(err.contains("'nosuch'"), "{err}");

    let robot = robots::robot("panda").unwrap();
    let (q, v, u) = state(robot);
    let (q, mut v, u) = (list(&q), v.clone(), list(&u));
    let short = list(&u.split(',').skip(1).map(|s| s.parse().unwrap()).collect::<Vec<f64>>());
    let err = error_line(&hddp(&["eval", "--robot", "panda", "--q", &q, "--v", &list(&v), "--u", &short]));
    assert!(err.contains(&format!("--u has length {}, expected {}", robot.nv() - 1, robot.nv())), "{err}");
    v[2] = f64::NAN;
    let err = error_line(&hddp(&["eval", "--robot", "panda", "--q", &q, "--v", &list(&v), "--u", &u]));
    assert!(err.contains("--v[2] is NaN"), "{err}");
    let err = error_line(&hddp(&["eval", "--robot", "panda", "--q", &q.replacen(',', ",x,", 1), "--v", &q, "--u", &u]));
    assert!(err.contains("--q") && err.contains("'x' is not a number"), "{err}");
}

#[test]
fn a_closed_standard_output_ends_the_command_quietly() {
    // `hddp robots | head -0`: the reader is gone before the first line is written (the read
    // end of the pipe is closed before the command starts, so every write fails).
    let (reader, writer) = std::io::pipe().expect("a pipe");
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_hddp"))
        .arg("robots")
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .expect("run the hddp binary");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "a panic on a broken pipe: {err}");
    assert_eq!(out.status.code(), Some(141), "{err}");
}

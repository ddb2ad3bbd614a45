//! `hddp robots`, `hddp check-derivatives` and `hddp eval`: the generated robots compiled into
//! this build, their accuracy against the native model, and one evaluation of their dynamics.

use hddp::dynamics::DiscreteDynamics;
use hddp::error::check_vector;
use hddp::robots::{self, check};
use hddp::{Error, Result};
use nalgebra::DMatrix;

/// Lists every generated robot of this build.
pub fn robots() -> Result<()> {
    let mut any = false;
    for r in robots::all() {
        any = true;
        println!("{}: nv = {}, dt = {} s", r.name(), r.nv(), r.dt());
        println!("  joints: {}", r.joints().join(", "));
        println!("  task frames: {}", r.frame_names().collect::<Vec<_>>().join(", "));
        let armature = r.armature();
        if armature.iter().any(|&a| a != 0.0) {
            println!("  armature: {}", armature.iter().map(|a| format!("{a}")).collect::<Vec<_>>().join(", "));
        }
    }
    if !any {
        println!("no generated robots in this build (generate one with scripts/codegen generate, then rebuild)");
    }
    Ok(())
}

/// Arguments of `hddp check-derivatives`.
#[derive(clap::Args)]
pub struct CheckArgs {
    /// Generated robot to check (see `hddp robots`).
    #[arg(long)]
    robot: String,
    /// Number of random states.
    #[arg(long, default_value_t = 25, allow_negative_numbers = true)]
    samples: usize,
    /// Seed of the random states.
    #[arg(long, default_value_t = 7, allow_negative_numbers = true)]
    seed: u64,
}

/// Prints the worst error of every generated output; fails if any exceeds its bound.
pub fn check_derivatives(args: &CheckArgs) -> Result<()> {
    if args.samples == 0 {
        return Err(Error::invalid("--samples", "0; check at least one state"));
    }
    let robot = robots::robot(&args.robot)?;
    let report = check::check_derivatives(robot, args.samples, args.seed)?;
    println!(
        "{}: {} random states (seed {}); error = max |generated - reference| / max(1, max |reference|)",
        report.robot, report.samples, args.seed
    );
    println!("{:<44} {:>10} {:>8}  {:<34} result", "output", "worst", "bound", "compared with");
    for row in &report.rows {
        let result = if row.passed() { "PASS" } else { "FAIL" };
        println!("{:<44} {:>10.2e} {:>8.0e}  {:<34} {result}", row.what, row.worst, row.bound, row.reference);
    }
    let failed = report.rows.iter().filter(|r| !r.passed()).count();
    if failed > 0 {
        return Err(Error::Numerical {
            what: format!("robot '{}'", report.robot),
            message: format!(
                "{failed} of {} outputs exceed their bound; regenerate it with scripts/codegen generate",
                report.rows.len()
            ),
        });
    }
    Ok(())
}

/// Arguments of `hddp eval`.
#[derive(clap::Args)]
pub struct EvalArgs {
    /// Generated robot to evaluate (see `hddp robots`).
    #[arg(long)]
    robot: String,
    /// Joint positions, nv numbers separated by commas or spaces.
    #[arg(long, required = true, num_args = 1.., allow_negative_numbers = true)]
    q: Vec<String>,
    /// Joint velocities, nv numbers separated by commas or spaces.
    #[arg(long, required = true, num_args = 1.., allow_negative_numbers = true)]
    v: Vec<String>,
    /// Joint torques, nv numbers separated by commas or spaces.
    #[arg(long, required = true, num_args = 1.., allow_negative_numbers = true)]
    u: Vec<String>,
}

/// The numbers of `--name`, given as one or more comma or space separated lists, checked to be
/// `n` finite values.
fn parse_vector(name: &str, parts: &[String], n: usize) -> Result<Vec<f64>> {
    let what = format!("--{name}");
    let values = parts
        .iter()
        .flat_map(|p| p.split(|c: char| c == ',' || c.is_whitespace()))
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>().map_err(|_| Error::invalid(&what, format!("'{s}' is not a number"))))
        .collect::<Result<Vec<_>>>()?;
    check_vector(&what, &values, n)?;
    Ok(values)
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

/// Prints `{"f": x', "fx": df/dx, "fu": df/du}` of the generated dynamics at `x = (q, v)`, `u`
/// as JSON, matrices as lists of rows.
pub fn eval(args: &EvalArgs) -> Result<()> {
    let robot = robots::robot(&args.robot)?;
    let n = robot.nv();
    let q = parse_vector("q", &args.q, n)?;
    let v = parse_vector("v", &args.v, n)?;
    let u = parse_vector("u", &args.u, n)?;
    let x: Vec<f64> = q.into_iter().chain(v).collect();
    let dynamics = robot.dynamics();
    let mut ws = dynamics.workspace()?;
    let mut f = vec![0.0; 2 * n];
    let (mut fx, mut fu) = (DMatrix::zeros(2 * n, 2 * n), DMatrix::zeros(2 * n, n));
    dynamics.derivatives(&mut ws, &x, &u, &mut f, &mut fx, &mut fu)?;
    if !f.iter().chain(fx.iter()).chain(fu.iter()).all(|y| y.is_finite()) {
        return Err(Error::Numerical {
            what: format!("{}_step_derivatives", robot.name()),
            message: "a result is NaN or infinite at this state".into(),
        });
    }
    println!("{}", serde_json::json!({ "f": f, "fx": rows(&fx), "fu": rows(&fu) }));
    Ok(())
}

//! `hddp reproduce --references DIR`: Table I's trials and Table II's rows against independent
//! reference solutions of the same problems (`scripts/codegen reference` on the files that
//! `--problems` writes), each checked to be a solution of that very problem before it is used.

use super::experiments::{reach_errors, Run, WeightResult};
use hddp::experiments::paper::PaperTest;
use hddp::problem::file::ProblemFile;
use hddp::robots::Robot;
use hddp::{Error, Result};
use serde::Serialize;
use serde_json::Value;
use std::path::Path;

/// A task whose cost is at most `MET * tol_abs` counts as met: the cascade keeps each met task
/// at its `tol_abs` bound, and the solvers' final costs of a met task differ within it.
pub const MET: f64 = 1.01;

/// A reference solution, read and checked to solve a given problem.
pub struct Reference {
    file: String,
    json: Value,
    /// Its final cost of every task.
    costs: Vec<f64>,
    /// The `tol_abs` its hierarchy was solved with.
    tol_abs: f64,
}

/// The `--references` error about `file`.
fn error(file: &Path, what: String) -> Error {
    Error::invalid("--references", format!("{}: {what}", file.display()))
}

impl Reference {
    /// Reads `file` (`scripts/codegen reference`'s JSON) and checks that it solves `problem`:
    /// the same solver and, task by task, the same kind, frame, target, timing and weight (as
    /// written, so exactly: the reference echoes the problem file it read).
    pub fn read(file: &Path, problem: &ProblemFile) -> Result<Self> {
        let bad = |what: String| error(file, what);
        let text = std::fs::read_to_string(file).map_err(|e| bad(format!("cannot read it ({e})")))?;
        let json: Value = serde_json::from_str(&text).map_err(|e| bad(format!("not JSON ({e})")))?;
        let costs = json
            .get("costs")
            .and_then(|c| c.as_array())
            .and_then(|c| c.iter().map(|v| v.as_f64()).collect::<Option<Vec<_>>>())
            .ok_or_else(|| bad("no `costs` list of numbers (is it a `scripts/codegen reference` solution?)".into()))?;
        let tol_abs = json.get("tol_abs").and_then(Value::as_f64).ok_or_else(|| bad("no `tol_abs`".into()))?;
        let other = |what: String| bad(format!("{what}: the reference of another problem"));
        let solver = problem.solver.map(|s| s.name()).unwrap_or("hddp");
        if json["problem"]["solver"].as_str() != Some(solver) {
            return Err(other(format!("solver {} where the problem has \"{solver}\"", json["problem"]["solver"])));
        }
        let tasks = problem.tasks.as_deref().unwrap_or_default();
        let theirs = json["problem"]["tasks"].as_array().map_or(&[][..], Vec::as_slice);
        if theirs.len() != tasks.len() || costs.len() != tasks.len() {
            return Err(other(format!("{} tasks where the problem has {}", theirs.len(), tasks.len())));
        }
        for (k, (mine, theirs)) in tasks.iter().zip(theirs).enumerate() {
            let mine = serde_json::to_value(mine).map_err(|e| bad(e.to_string()))?;
            for (key, value) in mine.as_object().into_iter().flatten() {
                if theirs.get(key) != Some(value) {
                    return Err(other(format!("tasks[{k}].{key} is {} where the problem has {value}", theirs[key])));
                }
            }
        }
        Ok(Reference { file: file.display().to_string(), json, costs, tol_abs })
    }
}

/// One Table I trial of HDDP against the reference solution of the same problem.
#[derive(Clone, Debug, Serialize)]
pub struct ReferenceComparison {
    /// The trial (from 0).
    pub trial: usize,
    /// The reference file read.
    pub file: String,
    /// The reference's final cost of every task.
    pub reference_costs: Vec<f64>,
    /// HDDP's final cost of every task.
    pub hddp_costs: Vec<f64>,
    /// Per task: `(hddp - reference) / reference` where the reference leaves the task above
    /// [`MET`] times its `tol_abs`; `None` where it meets it (then [`Self::met`] tells about HDDP).
    pub relative: Vec<Option<f64>>,
    /// Per task the reference meets: whether HDDP meets it too (cost at most [`MET`] times
    /// HDDP's `tol_abs`).
    pub met: Vec<Option<bool>>,
}

impl ReferenceComparison {
    /// Trial `trial`'s HDDP `run` (solved with `tol_abs`) against `reference`.
    pub fn new(trial: usize, reference: &Reference, run: &Run, tol_abs: f64) -> Self {
        let (relative, met) = reference
            .costs
            .iter()
            .zip(&run.costs)
            .map(|(&r, &h)| match r <= MET * reference.tol_abs {
                true => (None, Some(h <= MET * tol_abs)),
                false => (Some((h - r) / r), None),
            })
            .unzip();
        ReferenceComparison {
            trial,
            file: reference.file.clone(),
            reference_costs: reference.costs.clone(),
            hddp_costs: run.costs.clone(),
            relative,
            met,
        }
    }
}

/// A Table II row's weighted cost against the reference solution of that cost (one NLP).
#[derive(Clone, Debug, Serialize)]
pub struct WeightedReference {
    /// The reference file read.
    pub file: String,
    /// The reference's weighted cost (the sum of its tasks' weighted costs).
    pub cost: f64,
    /// The reference's final squared error of each reach, m^2.
    pub errors: Vec<f64>,
    /// `(cost - reference) / reference` of weighted HDDP.
    pub hddp_relative: f64,
    /// `(cost - reference) / reference` of iLQR.
    pub ilqr_relative: f64,
}

impl WeightedReference {
    /// `row` (the weighted `test` at its nominal targets) against `reference`; the reference's
    /// reach errors are those of its final state, by the robot's own reach tasks.
    pub fn new(reference: &Reference, row: &WeightResult, test: &PaperTest, robot: Robot) -> Result<Self> {
        let x_n = reference.json["states"]
            .as_array()
            .and_then(|s| s.last())
            .and_then(|x| x.as_array())
            .and_then(|x| x.iter().map(Value::as_f64).collect::<Option<Vec<_>>>())
            .filter(|x| x.len() == robot.nx())
            .ok_or_else(|| error(Path::new(&reference.file), format!("no final state of {} numbers", robot.nx())))?;
        let errors = reach_errors(robot, test, &[], &x_n)?;
        let cost: f64 = reference.costs.iter().sum();
        let relative = |run: &Run| (run.costs[0] - cost) / cost;
        Ok(WeightedReference {
            file: reference.file.clone(),
            cost,
            errors,
            hddp_relative: relative(&row.weighted_hddp),
            ilqr_relative: relative(&row.weighted_ilqr),
        })
    }
}

//! What the motion viewer draws, computed from a solution: the robot's skeleton at every step
//! (from the native model's kinematics), the reach targets and frames, the costs per
//! iteration, and the torques and velocities beside the URDF's limits.
//!
//! The page reads it as JSON (`viewer/viewer.js`):
//! `{"format": 1, "title", "robot", "solver", "status", "iterations", "dt",
//! "tasks": [{"name", "priority", "cost", "reach"}], "reaches": [{"name", "priority",
//! "point", "target"}], "points": [{"name", "kind", "parent"}], "positions": [[x0, y0, z0,
//! x1, ...] x (N+1)], "history": [[cost of each task] x iterations], "joints", "torques":
//! [[nu] x N], "velocities": [[nv] x (N+1)], "limits": {"effort", "velocity"}}`. Positions
//! are world coordinates in m (z up), one triple per point; a point with a `parent` is drawn
//! as a segment from it; `kind` is "base" (the world origin), "joint" (a joint origin) or
//! "frame" (a link or task frame); a limit is `null` where the URDF gives none.

use hddp::dynamics::{forward_kinematics, update_frame_placements};
use hddp::model::{FrameKind, Model};
use hddp::robots::Robot;
use hddp::{Error, Result};
use serde::Serialize;
use serde_json::Value;

/// Frames nearer than this to the point they hang from are not drawn as points of their own (m).
const COINCIDENT: f64 = 5e-3;

/// A reaching target of the problem: the frame, its target, its rank (1 is the highest
/// priority; for a weighted sum, the order of its terms).
#[derive(Clone, Debug)]
pub struct Reach {
    pub frame: String,
    pub target: [f64; 3],
    pub priority: usize,
}

/// A solved problem, as the viewer needs it; states are `(q, v)`.
#[derive(Clone, Debug)]
pub struct Solved {
    pub title: String,
    pub robot: Robot,
    pub solver: String,
    pub status: String,
    pub iterations: usize,
    pub task_names: Vec<String>,
    pub costs: Vec<f64>,
    /// Which tasks (index into `task_names`) are reaches.
    pub reach_tasks: Vec<bool>,
    pub reaches: Vec<Reach>,
    pub states: Vec<Vec<f64>>,
    pub controls: Vec<Vec<f64>>,
    /// Every task's cost after each iteration.
    pub history: Vec<Vec<f64>>,
}

#[derive(Serialize)]
struct TaskData {
    name: String,
    priority: usize,
    cost: f64,
    reach: bool,
}

#[derive(Serialize)]
struct ReachData {
    name: String,
    priority: usize,
    point: usize,
    target: [f64; 3],
}

#[derive(Serialize)]
struct Point {
    name: String,
    kind: &'static str,
    parent: Option<usize>,
}

#[derive(Serialize)]
struct Limits {
    effort: Vec<Option<f64>>,
    velocity: Vec<Option<f64>>,
}

/// The viewer's data (the JSON layout of the module documentation).
#[derive(Serialize)]
pub struct Motion {
    format: u32,
    title: String,
    robot: String,
    solver: String,
    status: String,
    iterations: usize,
    dt: f64,
    tasks: Vec<TaskData>,
    reaches: Vec<ReachData>,
    points: Vec<Point>,
    positions: Vec<Vec<f64>>,
    history: Vec<Vec<f64>>,
    joints: Vec<String>,
    torques: Vec<Vec<f64>>,
    velocities: Vec<Vec<f64>>,
    limits: Limits,
}

/// Rounds to 1 um (or 1e-6 of the unit): the page needs no more, and the file stays small.
fn round(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

impl Motion {
    /// The page's title.
    pub fn title(&self) -> &str {
        &self.title
    }

    /// The data of `solved`; an error if its states or controls do not fit the robot.
    pub fn new(solved: &Solved) -> Result<Motion> {
        let robot = solved.robot;
        let (nv, nx) = (robot.nv(), robot.nx());
        let bad = |field: &str, message: String| Error::invalid(format!("field \"{field}\""), message);
        if solved.states.is_empty() || solved.controls.len() + 1 != solved.states.len() {
            return Err(bad(
                "states",
                format!(
                    "{} states and {} controls; a solution has N + 1 states and N controls, N >= 1",
                    solved.states.len(),
                    solved.controls.len()
                ),
            ));
        }
        for (what, rows, n) in [("states", &solved.states, nx), ("controls", &solved.controls, nv)] {
            if let Some((i, row)) =
                rows.iter().enumerate().find(|(_, r)| r.len() != n || r.iter().any(|v| !v.is_finite()))
            {
                return Err(bad(
                    what,
                    format!("{what}[{i}] has {} entries; {} needs {n} finite numbers", row.len(), robot.name()),
                ));
            }
        }
        let model = robot.native_model()?;
        let (mut points, mut frame_points, base) = skeleton(&model);
        let mut reaches = Vec::new();
        for r in &solved.reaches {
            let id = model.frame_id(&r.frame)?;
            let point = match frame_points.iter().find(|(f, _)| *f == id.0) {
                Some(&(_, p)) => p,
                None => {
                    let frame = model.frame(id);
                    points.push(Point {
                        name: frame.name.clone(),
                        kind: "frame",
                        parent: frame.parent.map(|j| j + base),
                    });
                    frame_points.push((id.0, points.len() - 1));
                    points.len() - 1
                }
            };
            reaches.push(ReachData { name: r.frame.clone(), priority: r.priority, point, target: r.target });
        }
        let mut data = model.create_data();
        let mut positions = Vec::with_capacity(solved.states.len());
        for x in &solved.states {
            forward_kinematics(&model, &mut data, &x[..nv])?;
            update_frame_placements(&model, &mut data);
            let mut row = Vec::with_capacity(3 * points.len());
            if base == 1 {
                row.extend([0.0; 3]);
            }
            for p in &data.placements {
                row.extend(p.translation.iter().map(|&v| round(v)));
            }
            for &(f, _) in &frame_points {
                row.extend(data.frame_placements[f].translation.iter().map(|&v| round(v)));
            }
            positions.push(row);
        }
        let limit = |v: f64| (v > 0.0 && v.is_finite()).then_some(v);
        let tasks = solved
            .task_names
            .iter()
            .enumerate()
            .map(|(k, name)| TaskData {
                name: name.clone(),
                priority: k + 1,
                cost: solved.costs.get(k).copied().unwrap_or(f64::NAN),
                reach: solved.reach_tasks.get(k).copied().unwrap_or(false),
            })
            .collect();
        Ok(Motion {
            format: 1,
            title: solved.title.clone(),
            robot: robot.name().to_string(),
            solver: solved.solver.clone(),
            status: solved.status.clone(),
            iterations: solved.iterations,
            dt: robot.dt(),
            tasks,
            reaches,
            points,
            positions,
            history: solved.history.clone(),
            joints: robot.joints().iter().map(|j| j.to_string()).collect(),
            torques: solved.controls.iter().map(|u| u.iter().map(|&v| round(v)).collect()).collect(),
            velocities: solved.states.iter().map(|x| x[nv..].iter().map(|&v| round(v)).collect()).collect(),
            limits: Limits {
                effort: model.joints().iter().map(|j| limit(j.limits.effort)).collect(),
                velocity: model.joints().iter().map(|j| limit(j.limits.velocity)).collect(),
            },
        })
    }
}

/// Whether the root joints hang from a point away from the world origin (then the world
/// origin is drawn as a base point, index 0).
fn has_base(model: &Model) -> bool {
    model.joints().iter().any(|j| j.parent.is_none() && j.placement.translation.norm() > COINCIDENT)
}

/// The drawn points of `model`: an optional base, every joint origin (in joint order), then
/// every link frame that hangs from a joint away from its origin; with `(frame index, point)`
/// of those frames, and the number of base points (0 or 1: joint `j` is point `j + base`).
fn skeleton(model: &Model) -> (Vec<Point>, Vec<(usize, usize)>, usize) {
    let base = usize::from(has_base(model));
    let mut points = Vec::new();
    if base == 1 {
        points.push(Point { name: "world".into(), kind: "base", parent: None });
    }
    for j in model.joints() {
        let parent = match j.parent {
            Some(p) => Some(p + base),
            None => (base == 1).then_some(0),
        };
        points.push(Point { name: j.name.clone(), kind: "joint", parent });
    }
    let mut frames = Vec::new();
    for (f, frame) in model.frames().iter().enumerate() {
        if let (FrameKind::Body, Some(j)) = (frame.kind, frame.parent) {
            if frame.placement.translation.norm() > COINCIDENT {
                points.push(Point { name: frame.name.clone(), kind: "frame", parent: Some(j + base) });
                frames.push((f, points.len() - 1));
            }
        }
    }
    (points, frames, base)
}

/// Reads a solution written by `hddp solve --out` (its problem, trajectory and log).
pub fn from_solution_json(json: &Value, title: String) -> Result<Solved> {
    let bad = |field: &str, message: &str| Error::invalid(format!("field \"{field}\""), message.to_string());
    let problem = &json["problem"];
    let robot_name = problem["robot"]
        .as_str()
        .ok_or_else(|| bad("problem.robot", "missing; is this a file written by hddp solve --out?"))?;
    let robot = hddp::robots::robot(robot_name)?;
    let numbers = |v: &Value, field: &str| -> Result<Vec<f64>> {
        v.as_array()
            .and_then(|a| a.iter().map(Value::as_f64).collect::<Option<Vec<f64>>>())
            .ok_or_else(|| bad(field, "must be a list of numbers"))
    };
    let rows = |field: &str| -> Result<Vec<Vec<f64>>> {
        json[field]
            .as_array()
            .ok_or_else(|| bad(field, "missing or not a list"))?
            .iter()
            .enumerate()
            .map(|(i, row)| numbers(row, &format!("{field}[{i}]")))
            .collect()
    };
    let strings = |v: &Value, field: &str| -> Result<Vec<String>> {
        v.as_array()
            .and_then(|a| a.iter().map(|s| s.as_str().map(String::from)).collect::<Option<Vec<_>>>())
            .ok_or_else(|| bad(field, "must be a list of strings"))
    };
    let task_names = strings(&json["task_names"], "task_names")?;
    let costs = numbers(&json["costs"], "costs")?;
    let specs = problem["tasks"].as_array().ok_or_else(|| bad("problem.tasks", "missing or not a list"))?;
    let reach_of = |t: &Value, priority: usize| -> Result<Option<Reach>> {
        if t["kind"].as_str() != Some("reach") {
            return Ok(None);
        }
        let frame = t["frame"].as_str().ok_or_else(|| bad("problem.tasks[].frame", "missing"))?.to_string();
        let target = numbers(&t["target"], "problem.tasks[].target")?;
        let target: [f64; 3] = target.try_into().map_err(|_| bad("problem.tasks[].target", "must have 3 numbers"))?;
        Ok(Some(Reach { frame, target, priority }))
    };
    let mut reaches = Vec::new();
    let mut reach_tasks = Vec::new();
    if specs.len() == task_names.len() {
        for (k, t) in specs.iter().enumerate() {
            let reach = reach_of(t, k + 1)?;
            reach_tasks.push(reach.is_some());
            reaches.extend(reach);
            // A weighted task of the hierarchy: its reaching terms, at its priority.
            for term in t["terms"].as_array().into_iter().flatten() {
                reaches.extend(reach_of(term, k + 1)?);
            }
        }
    } else {
        // One weighted cost (iLQR): its reaching terms, in order.
        let terms = specs.iter().flat_map(|t| t["terms"].as_array().cloned().unwrap_or_else(|| vec![t.clone()]));
        for (k, t) in terms.enumerate() {
            reaches.extend(reach_of(&t, k + 1)?);
        }
        reach_tasks = vec![false; task_names.len()];
    }
    let history = json["log"]
        .as_array()
        .ok_or_else(|| bad("log", "missing or not a list"))?
        .iter()
        .enumerate()
        .map(|(i, e)| numbers(&e["costs"], &format!("log[{i}].costs")))
        .collect::<Result<Vec<_>>>()?;
    Ok(Solved {
        title,
        robot,
        solver: problem["solver"].as_str().unwrap_or("hddp").to_string(),
        status: json["status"].as_str().unwrap_or("unknown").to_string(),
        iterations: json["iterations"].as_u64().unwrap_or(history.len() as u64) as usize,
        task_names,
        costs,
        reach_tasks,
        reaches,
        states: rows("states")?,
        controls: rows("controls")?,
        history,
    })
}

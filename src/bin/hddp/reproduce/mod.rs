//! `hddp reproduce`: the paper's section V on CoMan, our figures beside the paper's.
//!
//! Table I (HDDP against dense POC on Tests 1-3 over random target offsets), Table II (one
//! weighted cost, weighted HDDP and weighted iLQR, against strict HDDP), and the scaling of
//! the time per iteration with the horizon; with `--limits`, the physical variant of the tests
//! (the URDF's torque, joint position and velocity limits, a longer horizon). Same seed, same numbers
//! (times aside).

mod experiments;
mod paper_figures;
mod plots;
mod references;

use crate::output::write_atomic;
use crate::view::{motion::Reach, Solved};
use experiments::{Config, MethodResult, PhysicalResult, ScalingRow, TestResult, WeightResult};
use hddp::experiments::paper::{self, Ending};
use hddp::robots::{self, Robot};
use hddp::solver::Settings;
use hddp::{Error, Result};
use indicatif::{ProgressBar, ProgressStyle};
use references::{Reference, ReferenceComparison, WeightedReference};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Which hierarchy ending Table I uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EndingArg {
    /// The paper's: final reaching costs, then effort.
    Paper,
    /// A final-velocity task above the effort: the motion ends at rest.
    AtRest,
    /// Both, one after the other.
    Both,
}

#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// Run only these tests of Table I (1, 2, 3; repeatable). Default: all. Without --table,
    /// asking for tests runs Table I alone.
    #[arg(long = "test", value_parser = clap::value_parser!(u8).range(1..=3), allow_negative_numbers = true)]
    tests: Vec<u8>,
    /// Produce only these parts (1: Table I, HDDP vs POC; 2: Table II, weighted costs;
    /// 3: the scaling study alone; repeatable). Default: Tables I and II, or Table I alone
    /// when --test is given.
    #[arg(long = "table", value_parser = clap::value_parser!(u8).range(1..=3), allow_negative_numbers = true)]
    tables: Vec<u8>,
    /// Trials per test, each with target offsets drawn uniformly in [0, 5 cm] per axis.
    #[arg(long, default_value_t = 100, allow_negative_numbers = true)]
    trials: usize,
    /// Trials per test for dense POC (the first ones of the same sequence; POC is O(N^3)).
    #[arg(long, default_value_t = 5, allow_negative_numbers = true)]
    poc_trials: usize,
    /// Seed of the target offsets.
    #[arg(long, default_value_t = 2015, allow_negative_numbers = true)]
    seed: u64,
    /// Iteration limit of HDDP and the weighted solvers (the paper's HDDP needed ~400).
    #[arg(long, default_value_t = 500, allow_negative_numbers = true)]
    max_iterations: usize,
    /// Iteration limit of dense POC (the paper's needed 13-28).
    #[arg(long, default_value_t = 30, allow_negative_numbers = true)]
    poc_max_iterations: usize,
    /// How hierarchies end: the paper's effort task alone, or a rest task above it.
    #[arg(long, value_enum, default_value = "paper")]
    ending: EndingArg,
    /// Also measure the time per iteration against the horizon N (as `--table 3`).
    #[arg(long)]
    scaling: bool,
    /// Horizons of the scaling study (HDDP).
    #[arg(long, value_delimiter = ',', default_value = "25,50,100,200,400", allow_negative_numbers = true)]
    scaling_n: Vec<usize>,
    /// Largest horizon at which dense POC is timed in the scaling study (its memory and time
    /// grow as N^2 and N^3: about 25 s per iteration at N = 200 on a laptop-class core).
    #[arg(long, default_value_t = 200, allow_negative_numbers = true)]
    poc_max_n: usize,
    /// A short run that finishes in well under a minute: 5 trials (POC: 1), fewer
    /// iterations, a small scaling study.
    #[arg(long)]
    quick: bool,
    /// Write every figure (means and per-trial values, seed, settings) as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write table1.csv, table2.csv and scaling.csv into this folder.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write SVG figures, and a 3D motion page (HTML, as `hddp view`) of the first trial of each test, into this folder.
    #[arg(long)]
    plots: Option<PathBuf>,
    /// The physical variant of the tests (nominal targets): every torque bounded by the URDF's
    /// effort limit, the joint position and velocity limits as a first task (a problem file's
    /// `limits = "urdf"`), a horizon of --limits-horizon steps; alone unless --table or --test
    /// ask for more.
    #[arg(long)]
    limits: bool,
    /// With --limits: the joint position limits alone in the first task, the velocities free
    /// (faster to solve, but the motions exceed the URDF's velocity limits).
    #[arg(long, requires = "limits")]
    positions_only: bool,
    /// Horizon of the physical variant (steps of 5 ms).
    #[arg(long, default_value_t = paper::PHYSICAL_HORIZON, allow_negative_numbers = true)]
    limits_horizon: usize,
    /// Solver settings for every solve: a TOML file whose keys are those of a problem file's
    /// [settings] table (for instance `lock_final_state = true`); --max-iterations and
    /// --poc-max-iterations still set the iteration limits. Default: the library's settings.
    #[arg(long, value_name = "FILE.toml")]
    settings: Option<PathBuf>,
    /// Print a per-iteration table of every solve (to standard error).
    #[arg(long)]
    verbose: bool,
    /// Write each Table I trial as a problem file into this folder, `testN_trialK.toml`
    /// (`testN_at_rest_trialK.toml` for the at-rest ending), K from 0, and each Table II row
    /// as `table2_wW.toml`: the same problem for `hddp solve` and for other solvers, such as
    /// `scripts/codegen reference`.
    #[arg(long, value_name = "DIR")]
    problems: Option<PathBuf>,
    /// Compare each Table I HDDP trial and each Table II row with the reference solution
    /// `DIR/<name>.json` where there is one (`scripts/codegen reference` on the files of
    /// --problems): the final costs against the reference's, printed and written to --json.
    #[arg(long, value_name = "DIR")]
    references: Option<PathBuf>,
}

/// The settings of `--settings FILE` (the library's defaults without it), with the iteration
/// limit `max_iterations`.
fn settings_from(file: Option<&std::path::Path>, max_iterations: usize, verbose: bool) -> Result<Settings> {
    let mut settings = match file {
        None => Settings::default(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| Error::invalid("--settings", format!("cannot read {}: {e}", path.display())))?;
            toml::from_str::<Settings>(&text)
                .map_err(|e| Error::invalid("--settings", format!("{}: {}", path.display(), e.message().trim_end())))?
        }
    };
    settings.max_iterations = max_iterations;
    settings.verbose = verbose;
    settings.validate()?;
    Ok(settings)
}

/// Everything a run measured (the JSON document).
#[derive(serde::Serialize)]
struct Report {
    config: Config,
    table1: Vec<TestResult>,
    table2: Vec<WeightResult>,
    table2_strict_hddp: Option<Vec<f64>>,
    scaling: Vec<ScalingRow>,
    scaling_exponents: Option<(f64, Option<f64>)>,
    /// The physical variant (`--limits`), one solve per test.
    limits: Vec<PhysicalResult>,
}

/// What a run will do, from the arguments: every choice made once, before any solve.
struct Plan {
    args: Args,
    robot: Robot,
    settings: Settings,
    poc_settings: Settings,
    tests: Vec<u8>,
    tables: Vec<u8>,
    endings: Vec<Ending>,
    poc_trials: usize,
}

/// The weights of Table II.
const WEIGHTS: [f64; 6] = [1e1, 1e2, 1e3, 1e4, 1e5, 1e6];

impl Plan {
    fn new(args: &Args) -> Result<Self> {
        let mut a = args.clone();
        if a.quick {
            a.trials = a.trials.min(5);
            a.poc_trials = a.poc_trials.min(1);
            a.max_iterations = a.max_iterations.min(150);
            a.poc_max_iterations = a.poc_max_iterations.min(10);
            a.scaling_n = vec![25, 50, 100];
            a.poc_max_n = a.poc_max_n.min(50);
        }
        if a.trials == 0 {
            return Err(Error::invalid("--trials", "0; run at least one trial"));
        }
        let robot = robots::robot("coman")?;
        let settings = settings_from(a.settings.as_deref(), a.max_iterations, a.verbose)?;
        let poc_settings = settings_from(a.settings.as_deref(), a.poc_max_iterations, a.verbose)?;
        let tests: Vec<u8> = if a.tests.is_empty() { vec![1, 2, 3] } else { a.tests.clone() };
        let tables: Vec<u8> = match (a.tables.is_empty(), a.tests.is_empty()) {
            (false, _) => a.tables.clone(),
            (true, _) if a.limits => Vec::new(),
            (true, true) => vec![1, 2],
            (true, false) => vec![1],
        };
        if let Some(dir) = a.references.as_ref().filter(|d| !d.is_dir()) {
            return Err(Error::invalid("--references", format!("{} is not a folder", dir.display())));
        }
        if a.limits && a.limits_horizon == 0 {
            return Err(Error::invalid("--limits-horizon", "0; give at least one step"));
        }
        a.scaling |= tables.contains(&3);
        let endings = match a.ending {
            EndingArg::Paper => vec![Ending::Paper],
            EndingArg::AtRest => vec![Ending::AtRest],
            EndingArg::Both => vec![Ending::Paper, Ending::AtRest],
        };
        let poc_trials = a.poc_trials.min(a.trials);
        Ok(Plan { args: a, robot, settings, poc_settings, tests, tables, endings, poc_trials })
    }

    /// Number of solves, for the progress bar.
    fn solves(&self) -> usize {
        let mut n = 0;
        if self.tables.contains(&1) {
            n += self.endings.len() * self.tests.len() * (self.args.trials + self.poc_trials);
        }
        if self.tables.contains(&2) {
            n += 2 * WEIGHTS.len() + 1;
        }
        if self.args.scaling {
            n += self.args.scaling_n.len();
        }
        if self.args.limits {
            n += self.tests.len();
        }
        n
    }

    fn config(&self) -> Config {
        Config {
            seed: self.args.seed,
            trials: self.args.trials,
            poc_trials: self.poc_trials,
            max_iterations: self.args.max_iterations,
            poc_max_iterations: self.args.poc_max_iterations,
            tol_abs: self.settings.tol_abs,
            tol_rel: self.settings.tol_rel,
            settings: self.settings.clone(),
            horizon: paper::HORIZON,
            dt: self.robot.dt(),
        }
    }
}

/// What the figures need beyond the report: the iteration history of one Test 2 solve of
/// each method, and the task frames' paths of the HDDP one.
#[derive(Default)]
struct FigureData {
    hddp_history: Option<Vec<Vec<f64>>>,
    ilqr_history: Option<Vec<Vec<f64>>>,
    paths: Option<plots::Paths>,
    /// The first trial of each test (paper ending), for its motion page.
    motions: Vec<(u8, Solved)>,
    /// The physical variant of each test, for its motion page.
    limit_motions: Vec<(u8, Solved)>,
}

pub fn run(args: &Args) -> Result<()> {
    let plan = Plan::new(args)?;
    let bar = ProgressBar::new(plan.solves() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} solves, {elapsed} elapsed, ~{eta} left: {msg}")
            .expect("valid template"),
    );
    let mut report = Report {
        config: plan.config(),
        table1: Vec::new(),
        table2: Vec::new(),
        table2_strict_hddp: None,
        scaling: Vec::new(),
        scaling_exponents: None,
        limits: Vec::new(),
    };
    let mut figures = FigureData::default();
    if plan.tables.contains(&1) {
        table1(&plan, &bar, &mut report, &mut figures)?;
    }
    if plan.tables.contains(&2) {
        table2(&plan, &bar, &mut report, &mut figures)?;
    }
    if plan.args.scaling {
        scaling(&plan, &bar, &mut report)?;
    }
    if plan.args.limits {
        physical(&plan, &bar, &mut report, &mut figures)?;
    }
    bar.finish_and_clear();
    outputs(&plan.args, &report, &figures)
}

/// The physical variant of every test asked for, nominal targets, with the settings of every
/// solve (by default the library's: the floor on lambda that helps the unbounded Tests 1-2
/// keeps Test 3's second reach at 1.3e-2 m^2 here).
fn physical(plan: &Plan, bar: &ProgressBar, report: &mut Report, figures: &mut FigureData) -> Result<()> {
    let settings = &plan.settings;
    for &n in &plan.tests {
        bar.set_message(format!("limits: Test {n}, N = {}", plan.args.limits_horizon));
        let test = paper::test(n)?;
        let (result, solution) = experiments::physical_run(
            plan.robot,
            &test,
            plan.args.limits_horizon,
            !plan.args.positions_only,
            settings,
        )?;
        if plan.args.plots.is_some() {
            let mut solved = motion_of(plan.robot, &test, &[], &solution);
            solved.title = format!("hddp reproduce --limits: Test {n} ({}), N = {}", test.description, result.horizon);
            // The limits task is first: the reaches follow it.
            solved.reaches.iter_mut().for_each(|r| r.priority += 1);
            solved.reach_tasks = (0..solution.task_names.len()).map(|k| k >= 1 && k <= test.reaches.len()).collect();
            figures.limit_motions.push((n, solved));
        }
        report.limits.push(result);
        bar.inc(1);
    }
    Ok(())
}

/// Table I: HDDP and dense POC on every test and ending, over the seeded target offsets.
fn table1(plan: &Plan, bar: &ProgressBar, report: &mut Report, figures: &mut FigureData) -> Result<()> {
    let a = &plan.args;
    for &ending in &plan.endings {
        for &n in &plan.tests {
            let test = paper::test(n)?;
            let offsets = experiments::offsets(a.seed, n, a.trials, test.reaches.len());
            let references = trial_files(plan, &test, ending, &offsets)?;
            let mut hddp = Vec::new();
            for (t, off) in offsets.iter().enumerate() {
                bar.set_message(format!("Test {n} HDDP trial {}", t + 1));
                let (run, solution) = experiments::hddp_trial(plan.robot, &test, off, ending, &plan.settings)?;
                if t == 0 && ending == Ending::Paper && a.plots.is_some() {
                    figures.motions.push((n, motion_of(plan.robot, &test, off, &solution)));
                }
                if n == 2 && t == 0 && ending == Ending::Paper {
                    let frames: Vec<&str> = test.reaches.iter().map(|r| r.0).collect();
                    let path = experiments::frame_paths(plan.robot, &frames, &solution.trajectory.states)?;
                    figures.paths = Some(plots::Paths { paths: path, test: test.clone(), offsets: off.clone() });
                    figures.hddp_history = Some(
                        solution.log.iter().map(|e| e.task_costs[..test.reaches.len()].to_vec()).collect::<Vec<_>>(),
                    );
                }
                hddp.push(run);
                bar.inc(1);
            }
            let mut poc = Vec::new();
            for (t, off) in offsets.iter().take(plan.poc_trials).enumerate() {
                bar.set_message(format!("Test {n} POC trial {}", t + 1));
                poc.push(experiments::poc_trial(plan.robot, &test, off, ending, &plan.poc_settings)?);
                bar.inc(1);
            }
            report.table1.push(TestResult {
                test: n,
                description: test.description.to_string(),
                ending: ending_name(ending).to_string(),
                targets: test.reaches.iter().map(|(f, t)| (f.to_string(), *t)).collect(),
                offsets,
                references: references
                    .iter()
                    .zip(&hddp)
                    .enumerate()
                    .filter_map(|(t, (r, run))| {
                        r.as_ref().map(|r| ReferenceComparison::new(t, r, run, plan.settings.tol_abs))
                    })
                    .collect(),
                hddp: MethodResult::new("HDDP", hddp),
                poc: (!poc.is_empty()).then(|| MethodResult::new("POC", poc)),
            });
        }
    }
    Ok(())
}

/// The file name (without extension) of Table I's trial `t` of test `n` with `ending`.
fn trial_name(n: u8, ending: Ending, t: usize) -> String {
    match ending {
        Ending::Paper => format!("test{n}_trial{t}"),
        Ending::AtRest => format!("test{n}_at_rest_trial{t}"),
    }
}

/// The file name (without extension) of Table II's row with weight `w`.
fn weighted_name(w: f64) -> String {
    format!("table2_w{w:e}")
}

/// Each trial of `test` as a problem file: written to `--problems DIR`, and its reference
/// solution in `--references DIR`, where there is one, read and checked to be of that problem
/// (before the solves, so that a wrong one stops the run at once).
fn trial_files(
    plan: &Plan,
    test: &paper::PaperTest,
    ending: Ending,
    offsets: &[Vec<[f64; 3]>],
) -> Result<Vec<Option<Reference>>> {
    let a = &plan.args;
    if a.problems.is_none() && a.references.is_none() {
        return Ok(Vec::new());
    }
    let ending_arg = match ending {
        Ending::Paper => "",
        Ending::AtRest => " --ending at-rest",
    };
    let mut references = Vec::with_capacity(offsets.len());
    for (t, off) in offsets.iter().enumerate() {
        let (name, file) = (trial_name(test.number, ending, t), paper::problem_file(plan.robot, test, off, ending));
        if let Some(dir) = &a.problems {
            let header = format!(
                "# Table I, trial {t} of Test {n} (seed {seed}): {desc}, the nominal targets plus\n\
                 # the trial's offsets (hddp::experiments::paper).\n\
                 # Written by `hddp reproduce --table 1 --test {n}{ending_arg} --trials {trials} --seed {seed} --problems DIR`.\n\
                 # Solve it with `hddp solve FILE`, or with the reference cascade, `scripts/codegen reference FILE`.\n",
                n = test.number,
                desc = test.description,
                seed = a.seed,
                trials = a.trials,
            );
            write_problem(dir, &name, &header, &file)?;
        }
        references.push(reference_of(a.references.as_deref(), &name, &file)?);
    }
    Ok(references)
}

/// The reference solution `dir/name.json` of the problem `file`, if `dir` has one.
fn reference_of(dir: Option<&Path>, name: &str, file: &hddp::problem::file::ProblemFile) -> Result<Option<Reference>> {
    let Some(path) = dir.map(|d| d.join(format!("{name}.json"))).filter(|p| p.is_file()) else {
        return Ok(None);
    };
    Reference::read(&path, file).map(Some)
}

/// Writes `file` as `dir/name.toml` after the comment lines `header`.
fn write_problem(dir: &Path, name: &str, header: &str, file: &hddp::problem::file::ProblemFile) -> Result<()> {
    std::fs::create_dir_all(dir)
        .map_err(|e| Error::invalid("--problems", format!("cannot create {}: {e}", dir.display())))?;
    let body = toml::to_string(file).map_err(|e| Error::invalid("--problems", e.to_string()))?;
    write_atomic(&dir.join(format!("{name}.toml")), format!("{header}\n{body}").as_bytes())
}

/// Table II: Test 2 with one weighted cost, weighted HDDP and iLQR at every weight, beside
/// strict HDDP.
fn table2(plan: &Plan, bar: &ProgressBar, report: &mut Report, figures: &mut FigureData) -> Result<()> {
    let test = paper::test2();
    bar.set_message("Table II: strict HDDP at the nominal targets");
    let (strict, _) = experiments::hddp_trial(plan.robot, &test, &[], Ending::Paper, &plan.settings)?;
    report.table2_strict_hddp = Some(strict.errors.clone());
    bar.inc(1);
    for w in WEIGHTS {
        bar.set_message(format!("Table II: w = {w:e}"));
        let (name, file) = (weighted_name(w), paper::weighted_problem_file(plan.robot, &test, &[], w));
        if let Some(dir) = &plan.args.problems {
            let header = format!(
                "# Table II: Test 2 (nominal targets) with one weighted cost, w = {w:e}: w^3 g_1 + w^2 g_2 + w g_3\n\
                 # + g_e, the reaches both running and final (hddp::experiments::paper::weighted).\n\
                 # Written by `hddp reproduce --table 2 --problems DIR`. Solve it with `hddp solve FILE`, or\n\
                 # with the reference NLP, `scripts/codegen reference FILE`.\n"
            );
            write_problem(dir, &name, &header, &file)?;
        }
        let reference = reference_of(plan.args.references.as_deref(), &name, &file)?;
        let (mut row, _) = experiments::weighted_pair(plan.robot, &test, w, &plan.settings)?;
        if let Some(r) = &reference {
            row.reference = Some(WeightedReference::new(r, &row, &test, plan.robot)?);
        }
        report.table2.push(row);
        bar.inc(2);
    }
    if plan.args.plots.is_some() {
        bar.set_message("iLQR error history for the figure");
        figures.ilqr_history = Some(experiments::ilqr_error_history(plan.robot, &test, 1e3, &plan.settings)?);
    }
    Ok(())
}

/// The time per iteration against the horizon, and its log-log slopes.
fn scaling(plan: &Plan, bar: &ProgressBar, report: &mut Report) -> Result<()> {
    let test = paper::test2();
    for &n in &plan.args.scaling_n {
        bar.set_message(format!("scaling: N = {n}"));
        report.scaling.push(experiments::scaling_row(plan.robot, &test, n, n <= plan.args.poc_max_n)?);
        bar.inc(1);
    }
    let hddp: Vec<(f64, f64)> = report.scaling.iter().map(|r| (r.horizon as f64, r.hddp_backward_s)).collect();
    let poc: Vec<(f64, f64)> =
        report.scaling.iter().filter_map(|r| r.poc_backward_s.map(|t| (r.horizon as f64, t))).collect();
    if hddp.len() >= 2 {
        report.scaling_exponents =
            Some((experiments::loglog_slope(&hddp), (poc.len() >= 2).then(|| experiments::loglog_slope(&poc))));
    }
    Ok(())
}

/// The printed tables, and the JSON, CSV and SVG files asked for.
fn outputs(a: &Args, report: &Report, figures: &FigureData) -> Result<()> {
    print!("{}", render(report));
    if let Some(path) = &a.json {
        let text = serde_json::to_string_pretty(report).map_err(|e| Error::invalid("JSON", e.to_string()))?;
        write_atomic(path, text.as_bytes())?;
        println!("wrote {}", path.display());
    }
    if let Some(dir) = &a.csv {
        for (name, text) in csv_tables(report) {
            write_atomic(&dir.join(name), text.as_bytes())?;
        }
        println!("wrote table1.csv, table2.csv, scaling.csv in {}", dir.display());
    }
    if let Some(dir) = &a.plots {
        let written = plots::write_all(
            dir,
            report,
            figures.hddp_history.as_deref(),
            figures.ilqr_history.as_deref(),
            figures.paths.as_ref(),
        )?;
        let mut written = written;
        for (n, solved) in &figures.motions {
            let name = format!("test{n}_motion.html");
            crate::view::write(&dir.join(&name), solved)?;
            written.push(name);
        }
        // `--positions-only`'s figures apart from those of every limit.
        let variant = if report.limits.first().is_some_and(|l| l.velocity_limits) { "limits" } else { "positions" };
        for (n, solved) in &figures.limit_motions {
            let name = format!("test{n}_{variant}_motion.html");
            crate::view::write(&dir.join(&name), solved)?;
            written.push(name);
            let model = solved.robot.native_model()?;
            let joints: Vec<String> = model.joints().iter().map(|j| j.name.clone()).collect();
            let limits: Vec<f64> = model.joints().iter().map(|j| j.limits.effort).collect();
            let title = format!("Test {n} with the URDF's limits: torques (limits dashed)");
            let svg = plots::torques(&title, &joints, &solved.controls, &limits, solved.robot.dt())?;
            let name = format!("test{n}_{variant}_torques.svg");
            write_atomic(&dir.join(&name), svg.as_bytes())?;
            written.push(name);
        }
        if written.is_empty() {
            println!("no figure to draw: the figures need Table I (paper ending), Table II or --scaling");
        } else {
            println!("wrote {} in {}", written.join(", "), dir.display());
        }
    }
    Ok(())
}

/// The motion page's data of one HDDP trial of `test` with target `offsets`.
fn motion_of(robot: Robot, test: &paper::PaperTest, offsets: &[[f64; 3]], solution: &hddp::solver::Solution) -> Solved {
    let rows = |v: &[nalgebra::DVector<f64>]| v.iter().map(|x| x.as_slice().to_vec()).collect();
    let reaches = paper::trial_targets(test, offsets)
        .enumerate()
        .map(|(k, (frame, target))| Reach { frame: frame.to_string(), target, priority: k + 1 })
        .collect();
    Solved {
        title: format!("hddp reproduce: Test {}, trial 1 ({})", test.number, test.description),
        robot,
        solver: "hddp".to_string(),
        status: solution.status.to_string(),
        iterations: solution.iterations,
        task_names: solution.task_names.clone(),
        costs: solution.costs.clone(),
        reach_tasks: (0..solution.task_names.len()).map(|k| k < test.reaches.len()).collect(),
        reaches,
        states: rows(&solution.trajectory.states),
        controls: rows(&solution.trajectory.controls),
        history: solution.log.iter().map(|e| e.costs.clone()).collect(),
    }
}

fn ending_name(e: Ending) -> &'static str {
    match e {
        Ending::Paper => "paper",
        Ending::AtRest => "at-rest",
    }
}

fn errors_cell(errors: &[f64], width: usize) -> String {
    let mut cells: Vec<String> = errors.iter().map(|e| format!("{e:9.2e}")).collect();
    cells.resize(width, format!("{:>9}", "N.A."));
    cells.join(" ")
}

/// The trials of `t` against their references: each task's final cost relative to the
/// reference's ("met" where both meet it), then per task how many end within 1 % of it, and
/// how many more than 1 % above or below.
fn render_references(out: &mut String, t: &TestResult) {
    let label = format!("Test {}{}", t.test, if t.ending == "paper" { "" } else { " (rest)" });
    let _ = writeln!(
        out,
        "\n{label}, HDDP against the reference solutions: final cost of each task, (HDDP - reference) / reference;\n\
         \x20 met: both at most {MET} tol_abs; missed COST: the reference meets the task, HDDP ends at COST",
        MET = references::MET
    );
    let tasks = t.references[0].relative.len();
    for c in &t.references {
        let cells: Vec<String> = (0..tasks)
            .map(|k| match (c.relative[k], c.met[k]) {
                (Some(rel), _) => format!("{:>+12.3}%", 100.0 * rel),
                (None, Some(true)) => format!("{:>13}", "met"),
                _ => format!("{:>13}", format!("missed {:.1e}", c.hddp_costs[k])),
            })
            .collect();
        let _ = writeln!(out, "  trial {:<3} {}", c.trial, cells.join(" "));
    }
    let summary: Vec<String> = (0..tasks)
        .map(|k| {
            let rel: Vec<f64> = t.references.iter().filter_map(|c| c.relative[k]).collect();
            let met = t.references.iter().filter(|c| c.met[k] == Some(true)).count();
            let asked = t.references.iter().filter(|c| c.met[k].is_some()).count();
            let mut parts = Vec::new();
            if asked > 0 {
                parts.push(format!("met in {met} of {asked}"));
            }
            if !rel.is_empty() {
                let count = |f: &dyn Fn(f64) -> bool| rel.iter().filter(|&&r| f(r)).count();
                let within = count(&|r| r.abs() <= 0.01);
                let (above, below, odd) = (count(&|r| r > 0.01), count(&|r| r < -0.01), count(&|r| !r.is_finite()));
                parts.push(format!("within 1 % in {within} of {}, {above} above, {below} below", rel.len()));
                if odd > 0 {
                    parts.push(format!("{odd} not finite"));
                }
            }
            format!("task {}: {}", k + 1, parts.join(", "))
        })
        .collect();
    let _ = writeln!(out, "  {} trials: {}", t.references.len(), summary.join("; "));
}

fn render(r: &Report) -> String {
    let mut out = String::new();
    let c = &r.config;
    let _ = writeln!(
        out,
        "CoMan upper body, N = {}, dt = {} s, seed {}, tolerances {:e} abs / {:e} rel",
        c.horizon, c.dt, c.seed, c.tol_abs, c.tol_rel
    );
    if !r.table1.is_empty() {
        let _ = writeln!(out, "\nTable I: final squared errors [m^2] (means), iterations, time, largest final joint speed [rad/s]; paper figures in brackets");
        let _ = writeln!(
            out,
            "{:<14} {:<6} {:>9} {:>9} {:>9} {:>8} {:>10} {:>9}   paper: task 1..3, iterations, time",
            "test", "method", "task 1", "task 2", "task 3", "iter.", "time [s]", "|v_N| max"
        );
        for t in &r.table1 {
            let label = format!("Test {} {}", t.test, if t.ending == "paper" { "" } else { "(rest)" });
            for m in std::iter::once(&t.hddp).chain(&t.poc) {
                let paper = paper_figures::table1(t.test, &m.method)
                    .map(|(e, it, s)| {
                        format!(
                            "[{}, {it:.0}, {s:.0} s]",
                            e.iter().map(|x| format!("{x:.2e}")).collect::<Vec<_>>().join(", ")
                        )
                    })
                    .unwrap_or_default();
                let _ = writeln!(
                    out,
                    "{:<14} {:<6} {} {:>8.1} {:>10.3} {:>9.1}   {} ({} trials)",
                    label,
                    m.method,
                    errors_cell(&m.mean_errors, 3),
                    m.mean_iterations,
                    m.mean_time_s,
                    m.mean_final_joint_speed,
                    paper,
                    m.runs.len()
                );
            }
        }
        for t in r.table1.iter().filter(|t| !t.references.is_empty()) {
            render_references(&mut out, t);
        }
    }
    if !r.table2.is_empty() {
        let _ =
            writeln!(out, "\nTable II: Test 2 with one weighted cost w^3 g1 + w^2 g2 + w g3 + g_e, final errors [m^2]");
        let _ = writeln!(
            out,
            "{:<8} {:<14} {:>9} {:>9} {:>9} {:>6}   paper",
            "w", "method", "task 1", "task 2", "task 3", "iter."
        );
        for row in &r.table2 {
            let paper = paper_figures::TABLE2.iter().find(|p| p.0 == row.w);
            for (name, run, p) in [
                ("weighted HDDP", &row.weighted_hddp, paper.map(|p| p.1)),
                ("iLQR", &row.weighted_ilqr, paper.map(|p| p.2)),
            ] {
                let p = p.map(|p| format!("[{:.2e}, {:.2e}, {:.2e}]", p[0], p[1], p[2])).unwrap_or_default();
                let _ = writeln!(
                    out,
                    "{:<8.0e} {:<14} {} {:>6}   {p}",
                    row.w,
                    name,
                    errors_cell(&run.errors, 3),
                    run.iterations
                );
            }
        }
        if let Some(strict) = &r.table2_strict_hddp {
            let _ = writeln!(out, "{:<8} {:<14} {}", "strict", "HDDP", errors_cell(strict, 3));
        }
        if r.table2.iter().any(|row| row.reference.is_some()) {
            let _ = writeln!(
                out,
                "\nTable II against the reference solutions of the same weighted costs: (cost - reference) / reference"
            );
            let _ = writeln!(
                out,
                "{:<8} {:>12} {:>14} {:>10}   reference's final errors [m^2]",
                "w", "reference", "weighted HDDP", "iLQR"
            );
            for row in &r.table2 {
                if let Some(f) = &row.reference {
                    let _ = writeln!(
                        out,
                        "{:<8.0e} {:>12.6e} {:>+13.3}% {:>+9.3}%   {}",
                        row.w,
                        f.cost,
                        100.0 * f.hddp_relative,
                        100.0 * f.ilqr_relative,
                        errors_cell(&f.errors, 3)
                    );
                }
            }
        }
    }
    if !r.scaling.is_empty() {
        let _ = writeln!(out, "\nScaling (Test 2): time per iteration [ms] against the horizon N");
        let _ = writeln!(out, "{:>6} {:>12} {:>14} {:>12} {:>14}", "N", "HDDP", "HDDP backward", "POC", "POC backward");
        for s in &r.scaling {
            let ms = |t: Option<f64>| t.map(|t| format!("{:.3}", t * 1e3)).unwrap_or_else(|| "-".into());
            let _ = writeln!(
                out,
                "{:>6} {:>12.3} {:>14.3} {:>12} {:>14}",
                s.horizon,
                s.hddp_s * 1e3,
                s.hddp_backward_s * 1e3,
                ms(s.poc_s),
                ms(s.poc_backward_s)
            );
        }
        if let Some((h, p)) = r.scaling_exponents {
            let _ = writeln!(
                out,
                "backward pass grows as N^{h:.2} for HDDP{}",
                p.map(|p| format!(" and N^{p:.2} for dense POC")).unwrap_or_default()
            );
        }
    }
    if !r.limits.is_empty() {
        let _ = writeln!(
            out,
            "\nPhysical variant: |tau| <= the URDF's effort limits, joint position {} as task 1, nominal targets, default settings",
            if r.limits[0].velocity_limits { "and velocity limits" } else { "limits (--positions-only)" }
        );
        let _ = writeln!(
            out,
            "{:<7} {:>4} {:>16} {:>6} {:>8}  {:<44} {:>14} {:>9} {:>10} {:>12} {:>10}",
            "test",
            "N",
            "status",
            "iter.",
            "time [s]",
            "costs (limits, reaches.., effort)",
            "|tau| max",
            "at limit",
            "q outside",
            "|v| max",
            "v outside"
        );
        for l in &r.limits {
            let costs = l.costs.iter().map(|c| format!("{c:.2e}")).collect::<Vec<_>>().join(" ");
            let _ = writeln!(
                out,
                "{:<7} {:>4} {:>16} {:>6} {:>8.2}  {:<44} {:>7.1}/{:<4.0}N m {:>9} {:>8.1e} r {:>5.1}/{:<4.0}r/s {:>6.1e} r/s",
                format!("Test {}", l.test),
                l.horizon,
                l.status,
                l.iterations,
                l.time_s,
                costs,
                l.max_torque,
                l.torque_limit,
                l.at_limit,
                l.position_violation.max(0.0),
                l.max_speed,
                l.speed_limit,
                l.speed_violation.max(0.0)
            );
        }
    }
    out
}

fn csv_tables(r: &Report) -> Vec<(&'static str, String)> {
    let mut t1 = String::from("test,ending,method,trials,task1,task2,task3,mean_iterations,mean_time_s\n");
    for t in &r.table1 {
        for m in std::iter::once(&t.hddp).chain(&t.poc) {
            let e: Vec<String> =
                (0..3).map(|k| m.mean_errors.get(k).map(|x| format!("{x:e}")).unwrap_or_default()).collect();
            let _ = writeln!(
                t1,
                "{},{},{},{},{},{},{}",
                t.test,
                t.ending,
                m.method,
                m.runs.len(),
                e.join(","),
                m.mean_iterations,
                m.mean_time_s
            );
        }
    }
    let mut t2 = String::from("w,method,task1,task2,task3,iterations,time_s\n");
    for row in &r.table2 {
        for (name, run) in [("weighted HDDP", &row.weighted_hddp), ("iLQR", &row.weighted_ilqr)] {
            let e: Vec<String> = run.errors.iter().map(|x| format!("{x:e}")).collect();
            let _ = writeln!(t2, "{:e},{name},{},{},{}", row.w, e.join(","), run.iterations, run.time_s);
        }
    }
    let mut sc = String::from("horizon,hddp_s,hddp_backward_s,poc_s,poc_backward_s\n");
    for s in &r.scaling {
        let opt = |t: Option<f64>| t.map(|t| format!("{t:e}")).unwrap_or_default();
        let _ = writeln!(
            sc,
            "{},{:e},{:e},{},{}",
            s.horizon,
            s.hddp_s,
            s.hddp_backward_s,
            opt(s.poc_s),
            opt(s.poc_backward_s)
        );
    }
    vec![("table1.csv", t1), ("table2.csv", t2), ("scaling.csv", sc)]
}

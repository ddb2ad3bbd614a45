//! HDDP against the independent NLP cascade of `tests/reference/` (IPOPT on the same dynamics
//! and tasks, `scripts/codegen reference`): on the compatible Test 3 it converges, from the
//! paper's start, to the reference optimum; on every test the reference optimum is a fixed
//! point: warm-started there, HDDP keeps every higher task within its bound and the lowest
//! task within 1% of the reference after 100 iterations (it does not walk away from the
//! lexicographic optimum); Table I's Test 3 trials that Gauss-Newton's effort model left
//! "no progress" converge, and so do those whose met reaches' holds blocked every trial.

use hddp::problem::file::{parse, Overrides, ProblemSpec};
use hddp::solver::{Solution, COST_ROUNDOFF};
use serde_json::Value;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The problem file of a reference and the reference itself.
fn load(name: &str) -> (ProblemSpec, Value) {
    let reference: Value =
        serde_json::from_str(&std::fs::read_to_string(root().join(format!("tests/reference/{name}.json"))).unwrap())
            .unwrap();
    let path = root().join(reference["problem"]["path"].as_str().unwrap());
    let spec = parse(&std::fs::read_to_string(&path).unwrap()).unwrap().resolve(Overrides::default()).unwrap();
    (spec, reference)
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn controls(reference: &Value) -> Vec<Vec<f64>> {
    reference["controls"].as_array().unwrap().iter().map(numbers).collect()
}

/// Every higher task within the reference's stage optimum up to the solver's resolution: the
/// relative tolerance `tol_rel` of a task outside its absolute tolerance (its convergence test),
/// plus twice `tol_abs` (the line search's bound, [`hddp::solver::higher_bound`], lets a task
/// rise to its best cost so far plus `tol_abs`, from a start itself within `tol_abs` of the
/// optimum), and round-off that may creep by `COST_ROUNDOFF` per iteration; the lowest task
/// within `rel` of the reference's.
fn assert_at_reference(what: &str, solution: &Solution, spec: &ProblemSpec, reference: &Value, rel: f64) {
    assert_higher_at_reference(what, solution, spec, reference);
    let stages = reference["stages"].as_array().unwrap();
    let last = stages.len() - 1;
    let (ours, theirs) = (solution.costs[last], stages[last]["optimum"].as_f64().unwrap());
    assert!(
        (ours - theirs).abs() <= rel * theirs,
        "{what}: lowest task ({}) at {ours:e}, the reference's is {theirs:e} (more than {rel} apart)",
        solution.task_names[last]
    );
}

/// The higher tasks' part of [`assert_at_reference`].
fn assert_higher_at_reference(what: &str, solution: &Solution, spec: &ProblemSpec, reference: &Value) {
    let (tol_abs, tol_rel) = (spec.settings.tol_abs, spec.settings.tol_rel);
    assert_eq!(reference["tol_abs"].as_f64(), Some(tol_abs), "{what}: the reference's tol_abs");
    let stages = reference["stages"].as_array().unwrap();
    let last = stages.len() - 1;
    for (j, stage) in stages[..last].iter().enumerate() {
        let creep = (1.0 + COST_ROUNDOFF).powi(solution.iterations as i32);
        let optimum = stage["optimum"].as_f64().unwrap();
        let bound = (optimum * (1.0 + tol_rel) + 2.0 * tol_abs) * creep;
        assert!(
            solution.costs[j] <= bound,
            "{what}: task {} ({}) at {:e}, above the reference optimum's bound {bound:e}",
            j + 1,
            solution.task_names[j],
            solution.costs[j]
        );
    }
}

#[test]
fn the_rust_tasks_give_every_references_costs() {
    // reference.py defines every task kind again, in CasADi and numpy, and records the costs of
    // its controls re-simulated by Pinocchio. The same controls rolled out by the generated
    // dynamics and costed by the Rust tasks must give the same values: the two sides solve
    // the same problem (task definitions, timings, weights, joint limits, torque limits).
    let dir = root().join("tests/reference");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok()?.path().file_stem()?.to_str().map(str::to_owned))
        .filter(|n| dir.join(format!("{n}.json")).exists())
        .collect();
    names.sort();
    assert!(names.len() >= 10, "references: {names:?}");
    for name in &names {
        let (mut spec, reference) = load(name);
        spec.settings.max_iterations = 1;
        let solution = spec.solve_from(Some(controls(&reference))).unwrap();
        let ours = &solution.log[0].costs_before;
        let theirs = numbers(&reference["costs"]);
        assert_eq!(ours.len(), theirs.len(), "{name}: tasks");
        for (k, (a, b)) in ours.iter().zip(&theirs).enumerate() {
            assert!(
                (a - b).abs() <= 1e-9 * b.abs() + 1e-15,
                "{name}: task {} ({}): Rust {a:e}, reference {b:e}",
                k + 1,
                solution.task_names[k]
            );
        }
    }
}

#[test]
fn test3_converges_to_the_reference_optimum_from_the_papers_start() {
    let (spec, reference) = load("test3");
    let solution = spec.solve().unwrap();
    assert_eq!(solution.status.to_string(), "converged", "{:?}", solution.costs);
    assert!(solution.iterations <= 50, "{} iterations", solution.iterations);
    assert_at_reference("test 3 from gravity compensation", &solution, &spec, &reference, 0.01);
}

#[test]
fn with_met_reaches_the_efforts_curvature_converges_test3s_trials() {
    // Table I's Test 3 trials 4 and 7 (seed 2015, `tests/reference/tables/`) stopped "no
    // progress" with Gauss-Newton's effort model once the reaches were met (after 26 and 112
    // iterations); with the Lagrangian curvature, the reaches' own included, they converge.
    // Trial 4 ends at its reference; trial 7's effort is in another basin (docs/results.md), so
    // only its reaches are held to the reference.
    for (k, at_optimum) in [(4, true), (7, false)] {
        let (spec, reference) = load(&format!("tables/test3_trial{k}"));
        let solution = spec.solve().unwrap();
        let what = format!("Test 3, trial {k}");
        assert_eq!(solution.status.to_string(), "converged", "{what}: {:?}", solution.costs);
        assert!(solution.iterations <= 50, "{what}: {} iterations", solution.iterations);
        match at_optimum {
            true => assert_at_reference(&what, &solution, &spec, &reference, 0.01),
            false => assert_higher_at_reference(&what, &solution, &spec, &reference),
        }
    }
}

#[test]
fn table1s_trials_above_their_references_end_at_a_local_lexicographic_optimum() {
    // Table I's Test 3 trials 6, 7 and 9 end 18%, 8% and 19% above their references from the
    // paper's start (efforts 0.1522, 0.1835 and 0.1796 against 0.1291, 0.1692 and 0.1514);
    // Test 1's trials 1 and 8, 1.3% and 1.8% above (0.9830 and 1.2529 against 0.9704 and
    // 1.2310). The IPOPT cascade started from HDDP's solutions (`tests/reference/from_hddp/`,
    // the starts in `starts/`) ends at 0.1519, 0.1832, 0.1793, 0.9810 and 1.2515: HDDP stops
    // at the local lexicographic optimum
    // nearest it (0.1-0.2% above: the reaches at 1e-9 where the cascade spends their 1e-8
    // tolerance, or task 1 held at 0.98 of it), an optimum of the same hierarchy in a basin
    // other than the reference's, not short of one.
    for (test, k) in [(3, 6), (3, 7), (3, 9), (1, 1), (1, 8)] {
        let (spec, reference) = load(&format!("tables/test{test}_trial{k}"));
        let (_, local) = load(&format!("from_hddp/test{test}_trial{k}"));
        let solution = spec.solve().unwrap();
        let what = format!("Test {test}, trial {k}");
        assert_eq!(solution.status.to_string(), "converged", "{what}: {:?}", solution.costs);
        assert!(solution.iterations <= 50, "{what}: {} iterations", solution.iterations);
        assert_higher_at_reference(&what, &solution, &spec, &reference);
        let last = solution.costs.len() - 1;
        let (ours, theirs) = (solution.costs[last], local["costs"][last].as_f64().unwrap());
        assert!(ours <= 1.005 * theirs, "{what}: effort {ours}, the cascade's from HDDP's solution {theirs}");
        let cold = reference["costs"][last].as_f64().unwrap();
        assert!(
            theirs > 1.01 * cold,
            "{what}: the cascade from HDDP's solution at {theirs}, from the paper's start {cold}"
        );
    }
}

#[test]
fn a_hold_that_costs_the_effort_does_not_end_test3_without_progress() {
    // Table I's Test 3 trial 23 (`problems/test3_trial23.toml`) with the defaults, and with
    // the Euler-structured Q-functions (an opt-in setting: the same models, other round-off)
    // the nominal Test 3 and Table I's Test 3 trials 1 and 6, reach a point where a met reach
    // above its hold level pulls back to it and the effort pays at every step size: every
    // trial rejected. They ended "no progress" after 24, 25, 22 and 27 iterations at their
    // optimum; the convergence check with those reaches holding ends them "converged".
    for (name, euler) in
        [("test3_trial23", false), ("test3", true), ("tables/test3_trial1", true), ("tables/test3_trial6", true)]
    {
        let (mut spec, reference) = load(name);
        spec.settings.euler_structure = euler;
        let solution = spec.solve().unwrap();
        assert_eq!(solution.status.to_string(), "converged", "{name}: {:?}", solution.costs);
        assert!(solution.iterations <= 30, "{name}: {} iterations", solution.iterations);
        assert_at_reference(name, &solution, &spec, &reference, 0.01);
    }
}

#[test]
fn the_interpolated_start_meets_the_target_and_shortens_the_pull() {
    // Tests 1 and 2: the pull begins after the first iteration from a smooth motion to the
    // target's posture, met to round-off, and converges in no more iterations than from the
    // nominal (fewer on Test 1), with the same reaches and an effort within 2% of the
    // uninterpolated pull's.
    for name in ["test1", "test2"] {
        let (mut spec, reference) = load(name);
        spec.settings.pull_descent = false; // the start alone: the descent moves the target
        let interpolated = spec.solve().unwrap();
        spec.settings.pull_interpolated = false;
        let nominal = spec.solve().unwrap();
        for s in [&interpolated, &nominal] {
            assert_eq!(s.status.to_string(), "converged", "{name}: {:?}", s.costs);
        }
        // The reaches: the first at its tolerance, the others at the static optimum the
        // target holds, the same from both starts; the second at the reference's optimum.
        let reaches = spec.tasks.len() - 1;
        assert!(interpolated.costs[0] < spec.settings.tol_abs, "{name}: task 1 at {:e}", interpolated.costs[0]);
        for k in 1..reaches {
            let (a, b) = (interpolated.costs[k], nominal.costs[k]);
            assert!((a - b).abs() <= 1e-6 * b, "{name}: task {} at {a:e}, {b:e} from the nominal", k + 1);
        }
        let theirs = reference["stages"][1]["optimum"].as_f64().unwrap();
        assert!(
            (interpolated.costs[1] - theirs).abs() <= 1e-4 * theirs,
            "{name}: task 2 at {:e}",
            interpolated.costs[1]
        );
        let pulled = &interpolated.log[1];
        assert!(pulled.pulled, "{name}: the pull did not begin after the first iteration");
        assert!(
            pulled.costs_before[0] < 1e-20,
            "{name}: the target at {:e} when the pull began",
            pulled.costs_before[0]
        );
        // Test 1: 14 against 26; Test 2: 25 both (Table I's means: 14.7 and 14.8 against 32.5
        // and 37.8, docs/results.md).
        let fewer = if name == "test1" {
            interpolated.iterations < nominal.iterations
        } else {
            interpolated.iterations <= nominal.iterations
        };
        assert!(fewer, "{name}: {} iterations, {} from the nominal", interpolated.iterations, nominal.iterations);
        let (a, b) = (interpolated.costs[reaches], nominal.costs[reaches]);
        assert!((a - b).abs() <= 0.02 * b, "{name}: effort {a} against {b} from the nominal");
    }
}

#[test]
fn the_target_descent_ends_the_conflicting_tests_at_a_lexicographic_optimum() {
    // With the defaults: a converged pull moves its target along the reaches' static optima,
    // downhill for the effort, and pulls again (the target's descent, docs/hddp-derivation.md
    // 6.7). The independent check: the IPOPT cascade started from HDDP's solution
    // (`tests/reference/from_hddp/`, the starts in `starts/`) finds the local lexicographic
    // optimum nearest it. Measured: Test 1 converges after 47 iterations at effort 0.7497 (the
    // cascade from there: 0.7490; without the descent 0.8654; the reference from the paper's
    // start, in another basin of the right shoulder's yaw: 0.684), Test 2 after 49 at 0.7501
    // (the cascade: 0.7504, the reference from the paper's start: 0.7505; without: 0.8635).
    // The reaches are the pull's, as without the descent (Test 2's task 3 0.13% above the
    // references', which spend task 2's tolerance on it).
    for (name, task3, effort_ratio) in [("test1", None, 1.1), ("test2", Some(0.002), 1.01)] {
        let (mut spec, reference) = load(name);
        let (_, local) = load(&format!("from_hddp/{name}"));
        let solution = spec.solve().unwrap();
        assert!(solution.iterations <= 60, "{name}: {} iterations", solution.iterations);
        let rounds = solution.log.iter().map(|e| e.descent_round).max().unwrap_or(0);
        assert!(rounds >= 3, "{name}: {rounds} rounds of the descent");
        assert_pulled_at_reference(name, &solution, &spec, &reference, task3, effort_ratio);
        let last = solution.costs.len() - 1;
        let (ours, theirs) = (solution.costs[last], local["costs"][last].as_f64().unwrap());
        assert!(
            (ours - theirs).abs() <= 0.01 * theirs,
            "{name}: effort {ours}, the cascade's from HDDP's solution {theirs}"
        );
        spec.settings.pull_descent = false;
        let held = spec.solve().unwrap();
        assert!(
            solution.costs[last] < 0.9 * held.costs[last],
            "{name}: effort {} with the descent, {} without",
            solution.costs[last],
            held.costs[last]
        );
    }
}

#[test]
fn with_the_curvatures_weight_carried_test1s_trials_reach_their_references() {
    // Table I's Test 1 trials 6 and 9 (`tests/reference/tables/`): with the curvature's weight
    // reset to 1 at every linearization their pulled models were barely positive, the effort's
    // steps were cut to 1/256 for iterations on end, and the descent ended 2.9% and 2.8% above
    // the IPOPT references; with the weight carried between iterations (halved after a short
    // effort step, docs/hddp-derivation.md 6.8) both end within 0.25% of them.
    for name in ["tables/test1_trial6", "tables/test1_trial9"] {
        let (spec, reference) = load(name);
        let solution = spec.solve().unwrap();
        assert_eq!(solution.status, hddp::solver::Status::Converged, "{name}");
        assert_at_reference(name, &solution, &spec, &reference, 0.01);
    }
}

#[test]
fn a_solve_stopped_during_a_round_of_the_descent_returns_the_best_round() {
    // Test 1 stopped at the first iteration of the descent's second round, where the shifted
    // nominal's effort is well above the first round's: the solve returns the first round's
    // converged pull (its effort, reaches met), not the shifted nominal.
    let (mut spec, _) = load("test1");
    let full = spec.solve().unwrap();
    let start = full.log.iter().position(|e| e.descent_round == 2).expect("no second round");
    let last = full.costs.len() - 1;
    let best = full.log[start - 1].costs[last];
    assert!(full.log[start].costs_before[last] > best, "the shifted nominal is no worse");
    spec.settings.max_iterations = start + 1;
    let stopped = spec.solve().unwrap();
    assert_eq!(stopped.status, hddp::solver::Status::IterationLimit);
    assert!(stopped.costs[last] <= best, "effort {} after the stop, the best round's {best}", stopped.costs[last]);
    assert!(stopped.costs[0] < spec.settings.tol_abs, "task 1 at {:e}", stopped.costs[0]);
}

#[test]
fn the_reference_optimum_is_a_fixed_point_of_every_test() {
    for name in ["test1", "test2", "test3", "test1_limits", "test2_limits", "test3_limits"] {
        let (mut spec, reference) = load(name);
        spec.settings.max_iterations = 100;
        let solution = spec.solve_from(Some(controls(&reference))).unwrap();
        assert_at_reference(&format!("{name} warm-started at the reference"), &solution, &spec, &reference, 0.01);
    }
}

#[test]
fn test3_with_the_urdf_torque_limits_converges_to_the_same_optimum() {
    // The reference's torques stay far inside CoMan's 50 N m, so the bounded problem has the
    // same lexicographic optimum; the bounds bind on the way there.
    let (mut spec, reference) = load("test3");
    let limits: Vec<f64> = spec.robot.native_model().unwrap().joints().iter().map(|j| j.limits.effort).collect();
    let largest = reference["max_abs_tau"].as_f64().unwrap();
    assert!(limits.iter().all(|&l| l > 2.0 * largest), "the reference's torques ({largest} N m) near the limits");
    spec.torque_limits = Some(limits.clone());
    let solution = spec.solve().unwrap();
    assert_eq!(solution.status.to_string(), "converged", "{:?}", solution.costs);
    assert!(solution.iterations <= 50, "{} iterations", solution.iterations);
    for u in &solution.trajectory.controls {
        assert!(u.iter().zip(&limits).all(|(v, l)| v.abs() <= *l), "a torque beyond its limit: {u}");
    }
    assert_at_reference("test 3 with torque limits", &solution, &spec, &reference, 0.01);
}

/// The free HDDP of the measurements made before the final pull and the Lagrangian curvature
/// were the defaults (`docs/results.md`): both off.
fn unpulled(spec: &mut ProblemSpec) {
    spec.settings.final_pull = false;
    spec.settings.lagrangian_curvature = false;
}

/// The reference's controls with seeded uniform noise in `[-amplitude, amplitude]` N m.
fn perturbed(reference: &Value, amplitude: f64) -> Vec<Vec<f64>> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    controls(reference)
        .into_iter()
        .map(|u| u.into_iter().map(|v| v + rng.random_range(-amplitude..=amplitude)).collect())
        .collect()
}

#[test]
fn with_the_slack_test1_returns_to_the_references_higher_tasks_from_a_perturbed_start() {
    // Away from the optimum (0.1 N m of noise on every control) task 1 is far above its
    // tolerance. Held at a quarter of it, task 1 leaves task 2 short of the reference, which
    // uses task 1's whole tolerance; with the slack, task 1 moves onto its tolerance where task
    // 2 gains most, and task 2 returns to the reference's optimum. (The effort is not claimed:
    // it stays 10-30% above the reference's, docs/results.md.)
    let (mut spec, reference) = load("test1");
    unpulled(&mut spec);
    spec.settings.max_iterations = 100;
    spec.settings.lambda_min = 3e-3;
    let start = perturbed(&reference, 0.1);
    let optimum = reference["stages"][1]["optimum"].as_f64().unwrap();
    let (tol_abs, tol_rel) = (spec.settings.tol_abs, spec.settings.tol_rel);
    let bound = optimum * (1.0 + tol_rel) + 2.0 * tol_abs;
    let held = spec.solve_from(Some(start.clone())).unwrap();
    assert!(held.costs[1] > bound, "without the slack task 2 reached the reference ({:e})", held.costs[1]);
    spec.settings.use_slack = true;
    let slack = spec.solve_from(Some(start)).unwrap();
    assert!(slack.costs[0] <= tol_abs, "task 1 at {:e}", slack.costs[0]);
    assert!(slack.costs[1] <= bound, "task 2 at {:e}, the reference's bound {bound:e}", slack.costs[1]);
}

#[test]
fn a_released_floor_lets_test3_converge_to_the_reference() {
    // A floor on lambda held for the whole solve leaves Test 3's effort 80% above the optimum
    // after 300 iterations (docs/results.md); released once the reaches settle, it converges.
    let (mut spec, reference) = load("test3");
    unpulled(&mut spec);
    spec.settings.lambda_min = 3e-3;
    spec.settings.release_floor = true;
    spec.settings.max_iterations = 150;
    let solution = spec.solve().unwrap();
    assert_eq!(solution.status.to_string(), "converged", "{:?}", solution.costs);
    assert_at_reference("test 3 with a released floor", &solution, &spec, &reference, 0.01);
}

/// The best settings measured from the paper's start (docs/results.md): the released floor,
/// reaches that hold without pull and restorations just inside their bound.
fn best_settings(spec: &mut ProblemSpec) {
    spec.settings.lambda_min = 1e-2;
    spec.settings.release_floor = true;
    spec.settings.hold_level = 1.0;
    spec.settings.restore_level = 0.9;
}

#[test]
fn met_reaches_that_hold_without_pull_let_test2_reach_the_references_higher_tasks() {
    // The best settings measured from the paper's start (docs/results.md): the released floor,
    // a met reach not pulled deeper into its tolerance (its pull costs the next reach, through
    // its multiplier, what the line search then refuses) and restorations that put a broken
    // reach back just inside its bound. Test 2's reaches end at the reference's optimum within
    // the solver's resolution after 300 iterations (task 2 4.5e-7 under the bound), where with
    // the released floor alone task 2 stays 3e-6 above that bound; Test 3 still converges to the
    // reference. (The effort is not claimed: Test 2's ends tens of times the reference's.)
    let (mut spec, reference) = load("test2");
    unpulled(&mut spec);
    spec.settings.max_iterations = 300;
    spec.settings.lambda_min = 1e-2;
    spec.settings.release_floor = true;
    let floor = spec.solve().unwrap();
    let optimum = reference["stages"][1]["optimum"].as_f64().unwrap();
    let bound = optimum * (1.0 + spec.settings.tol_rel) + 2.0 * spec.settings.tol_abs;
    assert!(floor.costs[1] > bound, "with the floor alone task 2 reached the reference ({:e})", floor.costs[1]);
    best_settings(&mut spec);
    let held = spec.solve().unwrap();
    assert_higher_at_reference("test 2 held without pull", &held, &spec, &reference);
    let (mut spec, reference) = load("test3");
    unpulled(&mut spec);
    best_settings(&mut spec);
    spec.settings.max_iterations = 150;
    let solution = spec.solve().unwrap();
    assert_eq!(solution.status.to_string(), "converged", "{:?}", solution.costs);
    assert_at_reference("test 3 held without pull", &solution, &spec, &reference, 0.01);
}

#[test]
fn the_reference_solver_accepts_every_settings_key_of_hddp_solve() {
    // The Python loader refuses unknown [settings] keys; it must know each of the library's.
    let settings = serde_json::to_value(hddp::solver::Settings::default()).unwrap();
    let mut ours: Vec<String> = settings.as_object().unwrap().keys().cloned().collect();
    let source = std::fs::read_to_string(root().join("codegen/hddp_codegen/reference.py")).unwrap();
    let start = source.find("SETTINGS_KEYS = (").expect("SETTINGS_KEYS in reference.py");
    let tuple = &source[start..start + source[start..].find(')').unwrap()];
    let mut theirs: Vec<String> = tuple.split('"').skip(1).step_by(2).map(str::to_owned).collect();
    ours.sort();
    theirs.sort();
    assert_eq!(ours, theirs, "Settings fields against reference.py's SETTINGS_KEYS");
}

#[test]
fn test3_with_binding_torque_limits_reaches_the_bounded_reference() {
    // tests/reference/problems/test3_bounded.toml bounds the shoulders and elbows below the
    // torques of Test 3's unbounded optimum: the bounded reference's effort is 1% higher and
    // its torques sit on the bounds. With the defaults HDDP stops at a worse point (task 2 at
    // 2.9e-3 m^2, "converged" by the relative test, docs/results.md); with the release rule of
    // the bounded pass and the settings of the test above, it reaches the bounded optimum.
    let (mut spec, reference) = load("test3_bounded");
    unpulled(&mut spec);
    let limits = spec.torque_limits.clone().expect("the problem bounds its torques");
    let binding =
        controls(&reference).iter().flatten().zip(limits.iter().cycle()).filter(|(u, l)| u.abs() >= 0.999 * *l).count();
    assert!(binding > 0, "no torque of the reference at its bound");
    spec.settings.release_clamps = true;
    best_settings(&mut spec);
    spec.settings.max_iterations = 300;
    let solution = spec.solve().unwrap();
    assert_eq!(solution.status.to_string(), "converged", "{:?}", solution.costs);
    for u in &solution.trajectory.controls {
        assert!(u.iter().zip(&limits).all(|(v, l)| v.abs() <= *l), "a torque beyond its limit: {u}");
    }
    assert_at_reference("test 3 with binding torque limits", &solution, &spec, &reference, 0.02);
}

#[test]
fn the_final_state_lock_keeps_test3_bit_for_bit_and_the_references_fixed() {
    // Test 3's reaches are met when the lock would be set, so it is not: the solve is the same
    // bit for bit. Warm-started at the references of the conflicting tests, the lock keeps
    // them (the effort with the final state fixed cannot fall below the lexicographic optimum's).
    let (mut spec, _) = load("test3");
    unpulled(&mut spec);
    let free = spec.solve().unwrap();
    spec.settings.lock_final_state = true;
    let locked = spec.solve().unwrap();
    assert!(locked.log.iter().all(|e| !e.locked), "the lock was set on Test 3");
    assert_eq!((free.iterations, &free.costs), (locked.iterations, &locked.costs));
    assert_eq!(free.trajectory.controls, locked.trajectory.controls);
    for name in ["test1", "test2"] {
        let (mut spec, reference) = load(name);
        unpulled(&mut spec);
        spec.settings.max_iterations = 100;
        spec.settings.lock_final_state = true;
        let solution = spec.solve_from(Some(controls(&reference))).unwrap();
        assert!(solution.log.iter().any(|e| e.locked), "{name}: the lock was never set");
        assert_at_reference(&format!("{name} locked, from the reference"), &solution, &spec, &reference, 0.01);
    }
}

#[test]
fn the_final_state_lock_takes_the_conflicting_tests_effort_from_thousands_to_near_the_reference() {
    // From the paper's start with the best settings measured (docs/results.md), 500
    // iterations, the last 150 locked: without the lock the effort of Tests 1 and 2 ends at
    // 1.51 and 45.5, with it at 0.884 and 0.904 (references 0.684 and 0.750; IPOPT started
    // from the locked Test 1 finds the optimum of its basin at 0.749). While locked, the locked
    // reaches keep their costs (their final posture is held) and every accepted step lowers
    // the effort. Held here: task 1 met, task 2 within 1% of the reference (it ends 3e-4 and
    // 6e-5 above it), the effort within 1.4 times the reference's, and without the lock not.
    for name in ["test1", "test2"] {
        let (mut spec, reference) = load(name);
        unpulled(&mut spec);
        spec.settings.max_iterations = 500;
        best_settings(&mut spec);
        let free = spec.solve().unwrap();
        spec.settings.lock_final_state = true;
        let solution = spec.solve().unwrap();
        let last = solution.costs.len() - 1;
        let (tol_abs, tol_rel) = (spec.settings.tol_abs, spec.settings.tol_rel);
        assert!(solution.log.iter().any(|e| e.locked), "{name}: the lock was never set");
        for e in solution.log.iter().filter(|e| e.locked && e.accepted) {
            assert!(e.costs[last] < e.costs_before[last], "{name}: locked iteration {} raised the effort", e.iteration);
            for k in 0..last {
                let (before, after) = (e.costs_before[k], e.costs[k]);
                assert!(
                    after <= before.max(tol_abs) + tol_rel * before,
                    "{name}: locked iteration {} raised task {} from {before:e} to {after:e}",
                    e.iteration,
                    k + 1
                );
            }
        }
        let stages = reference["stages"].as_array().unwrap();
        assert!(solution.costs[0] <= tol_abs, "{name}: task 1 at {:e}", solution.costs[0]);
        let optimum = stages[1]["optimum"].as_f64().unwrap();
        assert!(
            (solution.costs[1] - optimum).abs() <= 0.01 * optimum,
            "{name}: task 2 at {:e}, the reference's {optimum:e}",
            solution.costs[1]
        );
        let effort = stages[last]["optimum"].as_f64().unwrap();
        assert!(
            solution.costs[last] <= 1.4 * effort,
            "{name}: effort {:e}, the reference's {effort:e}",
            solution.costs[last]
        );
        assert!(free.costs[last] > 1.4 * effort, "{name}: without the lock the effort reached {:e}", free.costs[last]);
    }
}

/// A pulled solve of a conflicting test against its reference: task 1 met, task 2 within
/// `tol_rel` (plus twice `tol_abs`) of the reference's stage optimum, task 3 (if `task3`) within
/// that fraction of the reference's, the effort within `effort_ratio` times the reference's.
/// Returns task 2's bound.
fn assert_pulled_at_reference(
    name: &str,
    solution: &Solution,
    spec: &ProblemSpec,
    reference: &Value,
    task3: Option<f64>,
    effort_ratio: f64,
) -> f64 {
    assert_eq!(solution.status, hddp::solver::Status::Converged, "{name}: {:?}", solution.status);
    let stages = reference["stages"].as_array().unwrap();
    let optimum = |k: usize| stages[k]["optimum"].as_f64().unwrap();
    let (tol_abs, tol_rel) = (spec.settings.tol_abs, spec.settings.tol_rel);
    assert!(solution.costs[0] < tol_abs, "{name}: task 1 at {:e}", solution.costs[0]);
    let bound = optimum(1) * (1.0 + tol_rel) + 2.0 * tol_abs;
    assert!(solution.costs[1] <= bound, "{name}: task 2 at {:e}, the reference's bound {bound:e}", solution.costs[1]);
    if let Some(rel) = task3 {
        let (ours, theirs) = (solution.costs[2], optimum(2));
        assert!((ours - theirs).abs() <= rel * theirs, "{name}: task 3 at {ours:e}, the reference's {theirs:e}");
    }
    let last = solution.costs.len() - 1;
    assert!(
        solution.costs[last] <= effort_ratio * optimum(last),
        "{name}: effort {:e}, the reference's {:e}",
        solution.costs[last],
        optimum(last)
    );
    bound
}

#[test]
fn the_final_pull_brings_the_conflicting_tests_reaches_to_the_references_optimum() {
    // With `final_pull` alone (no early start, no curvature), from the paper's start: once the reaches have
    // settled (iterations 22 and 32), their static lexicographic optimum is solved over the final
    // state and the solve goes on towards it. Measured: Test 1 converges after 66 iterations
    // with task 2 at 1.6369018e-2 (the reference's stage optimum 1.6368671e-2; the target keeps
    // task 1 at 0.98 of its tolerance, which costs task 2 2.1e-5, relative) and the effort
    // 0.871 (reference 0.684, the optimum of its basin 0.749); Test 2 after 270 with task 2
    // at 1.6369018e-2, task 3 at 3.84825e-2 (reference 3.84217e-2: the static optimum gives
    // task 3 only the directions task 2 leaves flat, not task 2's tolerance, which the
    // reference's cascade spends on it: IPOPT on the static problem gives 3.84217e-2 with task
    // 2 allowed 1e-8 above its optimum, 3.84825e-2 with 1e-12; docs/hddp-derivation.md 6.7)
    // and the effort 0.846 (0.750). Without the pull task 2 stays 6.8e-4 and 1.5e-3 above the
    // reference after 500 iterations.
    // The late pull: `pull_early` off (the early pull: the next test).
    for (name, effort_ratio, task3) in [("test1", 1.3, None), ("test2", 1.15, Some(0.002))] {
        let (mut spec, reference) = load(name);
        unpulled(&mut spec);
        spec.settings.max_iterations = 500;
        let free = spec.solve().unwrap();
        spec.settings.final_pull = true;
        spec.settings.pull_early = false;
        spec.settings.pull_interpolated = false; // as measured: from the nominal
        let solution = spec.solve().unwrap();
        let bound = assert_pulled_at_reference(name, &solution, &spec, &reference, task3, effort_ratio);
        let first = solution.log.iter().position(|e| e.pulled).expect("the pull never began");
        assert!(
            solution.costs[1] < solution.log[first - 1].costs[1],
            "{name}: task 2 at {:e}, before the pull {:e}",
            solution.costs[1],
            solution.log[first - 1].costs[1]
        );
        assert!(free.costs[1] > bound, "{name}: without the pull task 2 reached {:e}", free.costs[1]);
    }
}

#[test]
fn the_early_pull_converges_the_conflicting_tests_within_thirty_iterations() {
    // With `final_pull` and `lagrangian_curvature` (and `pull_early`, on by default): after the
    // first iteration the reaches' static optimum conflicts, so the pull begins at once and the
    // free iterations that dump the reaches on the last controls never run. Measured: Test 1
    // converges after 26 iterations (effort 0.865, reference 0.684), Test 2 after 25 (0.878,
    // reference 0.750), with the reaches where the late pull takes them (task 2 2.1e-5 above the
    // reference's stage optimum, relative, the price of task 1 at 0.98 of its tolerance; Test
    // 2's task 3 0.13% above the reference's). The late pull: 42 and 93 iterations; the
    // curvature weighted by DDP's value gradient, by central differences: 32 and 32.
    for (name, effort_ratio, task3) in [("test1", 1.3, None), ("test2", 1.2, Some(0.002))] {
        let (mut spec, reference) = load(name);
        spec.settings.max_iterations = 500;
        spec.settings.final_pull = true;
        spec.settings.lagrangian_curvature = true;
        spec.settings.pull_descent = false; // the pull's target alone
        let solution = spec.solve().unwrap();
        assert_pulled_at_reference(name, &solution, &spec, &reference, task3, effort_ratio);
        assert!(solution.iterations <= 30, "{name}: {} iterations", solution.iterations);
        assert!(!solution.log[0].pulled && solution.log[1].pulled, "{name}: the pull did not begin after iteration 1");
    }
}

#[test]
fn the_early_pull_ends_the_conflicting_tests_at_rest() {
    // The at-rest ending (a final-velocity task between the reaches and the effort): the pull's
    // target holds v_N = 0 with the reaches' static optimum, and its regularization follows its
    // step size (docs/hddp-derivation.md 6.7); with the halving schedule alone it crept at steps
    // of 1/128 to the iteration limit. Measured: Test 1 converges after 146 iterations, Test 2
    // after 81, at rest (final-velocity cost 5e-11 and 7e-14), task 2 0.31% and 0.02% above the
    // reference's stage optimum, efforts 4.1 and 2.4 times the reference's (1.77 and 2.21).
    for (name, effort_ratio) in [("test1_at_rest", 4.5), ("test2_at_rest", 3.0)] {
        let (mut spec, reference) = load(name);
        spec.settings.max_iterations = 500;
        spec.settings.final_pull = true;
        spec.settings.lagrangian_curvature = true;
        let solution = spec.solve().unwrap();
        assert_eq!(solution.status, hddp::solver::Status::Converged, "{name}: {:?}", solution.status);
        let stages = reference["stages"].as_array().unwrap();
        let optimum = |k: usize| stages[k]["optimum"].as_f64().unwrap();
        let tol_abs = spec.settings.tol_abs;
        let (last, rest) = (solution.costs.len() - 1, solution.costs.len() - 2);
        assert!(solution.costs[0] < tol_abs, "{name}: task 1 at {:e}", solution.costs[0]);
        for k in 1..rest {
            assert!(
                solution.costs[k] <= 1.005 * optimum(k),
                "{name}: task {} at {:e}, the reference's {:e}",
                k + 1,
                solution.costs[k],
                optimum(k)
            );
        }
        assert!(solution.costs[rest] < tol_abs, "{name}: final velocity cost {:e}", solution.costs[rest]);
        assert!(
            solution.costs[last] <= effort_ratio * optimum(last),
            "{name}: effort {:e}, the reference's {:e}",
            solution.costs[last],
            optimum(last)
        );
    }
}

#[test]
fn the_final_pull_keeps_test3_bit_for_bit_and_the_references_fixed() {
    // Test 3's reaches are met when they settle, so the pull does not begin: the same solve bit
    // for bit. Warm-started at the references of the conflicting tests (the pull begins after
    // the first iteration there: their static optimum conflicts), the pull keeps Test 1
    // there. Test 2 it does not keep: the reference's cascade lets task 3 spend task 2's
    // tolerance (task 2 ends 1e-8 above its stage optimum), the pull takes task 2 back to its
    // optimum (a decrease beyond tol_abs, which the solver counts as progress) and gives task 3
    // only the directions task 2 leaves flat: task 3 ends 0.16% above the reference's (held
    // here within 0.2%), every higher task within its bound.
    let (mut spec, _) = load("test3");
    unpulled(&mut spec);
    let free = spec.solve().unwrap();
    spec.settings.final_pull = true;
    let pulled = spec.solve().unwrap();
    assert!(pulled.log.iter().all(|e| !e.pulled), "the pull began on Test 3");
    assert_eq!((free.iterations, &free.costs), (pulled.iterations, &pulled.costs));
    assert_eq!(free.trajectory.controls, pulled.trajectory.controls);
    let (mut spec, reference) = load("test1");
    unpulled(&mut spec);
    spec.settings.max_iterations = 100;
    spec.settings.final_pull = true;
    let solution = spec.solve_from(Some(controls(&reference))).unwrap();
    assert_at_reference("test1 pulled, from the reference", &solution, &spec, &reference, 0.01);
    let (mut spec, reference) = load("test2");
    unpulled(&mut spec);
    spec.settings.max_iterations = 100;
    spec.settings.final_pull = true;
    let solution = spec.solve_from(Some(controls(&reference))).unwrap();
    let stages = reference["stages"].as_array().unwrap();
    let optimum = |k: usize| stages[k]["optimum"].as_f64().unwrap();
    let (tol_abs, tol_rel) = (spec.settings.tol_abs, spec.settings.tol_rel);
    assert!(solution.costs[0] < tol_abs, "test2 pulled: task 1 at {:e}", solution.costs[0]);
    let bound = optimum(1) * (1.0 + tol_rel) + 2.0 * tol_abs;
    assert!(solution.costs[1] <= bound, "test2 pulled: task 2 at {:e}, bound {bound:e}", solution.costs[1]);
    let (ours, theirs) = (solution.costs[2], optimum(2));
    assert!((ours - theirs).abs() <= 0.002 * theirs, "test2 pulled: task 3 at {ours:e}, the reference's {theirs:e}");
    assert!(
        solution.costs[3] <= 1.01 * optimum(3),
        "test2 pulled: effort {:e}, the reference's {:e}",
        solution.costs[3],
        optimum(3)
    );
}

#[test]
fn the_lowest_tasks_lagrangian_curvature_shortens_the_final_pull_to_the_same_optimum() {
    // With `final_pull` and `lagrangian_curvature`: once the pull's target is met, the effort
    // steps with the curvature of its Lagrangian (the target's multipliers, the dynamics' second
    // derivatives) instead of Gauss-Newton's, whose curvature along its step was 5 to 9 times
    // too low there (docs/hddp-derivation.md 6.8). Measured: Test 1 converges after 42
    // iterations instead of 66, Test 2 after 93 instead of 270, at the same costs (the late
    // pull, `pull_early` off; 50 and 133 with the first form of the curvature).
    for name in ["test1", "test2"] {
        let (mut spec, _) = load(name);
        unpulled(&mut spec);
        spec.settings.max_iterations = 500;
        spec.settings.final_pull = true;
        spec.settings.pull_early = false;
        spec.settings.pull_descent = false; // it needs the curvature's multipliers
        let pulled = spec.solve().unwrap();
        spec.settings.lagrangian_curvature = true;
        let curved = spec.solve().unwrap();
        assert_eq!(curved.status, hddp::solver::Status::Converged, "{name}: {:?}", curved.status);
        assert!(
            curved.iterations < pulled.iterations,
            "{name}: {} iterations with the curvature, {} without",
            curved.iterations,
            pulled.iterations
        );
        let with = curved.log.iter().filter(|e| e.curvature > 0.0).count();
        assert!(
            with > 0 && curved.log.iter().all(|e| e.curvature == 0.0 || e.pulled),
            "{name}: curvature in {with} iterations"
        );
        let last = curved.costs.len() - 1;
        let tol_abs = spec.settings.tol_abs;
        for k in 0..last {
            let (a, b) = (curved.costs[k], pulled.costs[k]);
            assert!((a - b).abs() <= tol_abs + 1e-4 * b, "{name}: task {} at {a:e} against {b:e}", k + 1);
        }
        let (a, b) = (curved.costs[last], pulled.costs[last]);
        assert!((a - b).abs() <= 1e-3 * b, "{name}: effort {a:e} against {b:e} without the curvature");
    }
}

#[test]
fn an_overshooting_restoration_is_retried_at_the_retry_level() {
    // Table I's Test 3 trial 40 (`problems/test3_trial40.toml`, seed 2015) without the retry
    // (`retry_level = 0`) takes 266 iterations: for 200 of them its joint trials break a met
    // reach's bound, the full restoration drives the reach to ~1e-15 and costs the effort more
    // than the step gained, and only tiny steps pass. Restored again at the retry level, such
    // a trial passes: the same optimum in 108 iterations.
    let path = root().join("tests/reference/problems/test3_trial40.toml");
    let mut spec = parse(&std::fs::read_to_string(path).unwrap()).unwrap().resolve(Overrides::default()).unwrap();
    let retried = spec.solve().unwrap();
    spec.settings.retry_level = 0.0;
    let plain = spec.solve().unwrap();
    for (what, s) in [("retried", &retried), ("plain", &plain)] {
        assert_eq!(s.status.to_string(), "converged", "{what}: {:?}", s.costs);
        assert!(s.costs[..2].iter().all(|&c| c <= 1e-8), "{what}: reaches {:?}", &s.costs[..2]);
    }
    assert!(
        2 * retried.iterations <= plain.iterations,
        "{} iterations with the retry, {} without",
        retried.iterations,
        plain.iterations
    );
    let (a, b) = (retried.costs[2], plain.costs[2]);
    assert!((a - b).abs() <= 1e-4 * b, "effort {a} with the retry, {b} without");
}

#[test]
fn under_joint_limits_on_top_the_physical_tests_converge_near_their_references() {
    // The physical Tests 1-3 (`problems/test{1,2,3}_limits.toml`: the URDF's position limits
    // as task 1, torque limits, N = 100). The reaches' static optimum alone puts two joints
    // 0.2-0.3 rad beyond their limits (the limits task at 0.14 there): a pull towards it stalled
    // with its target at 1.4e3, and Test 2 ran to the iteration limit at effort 13.6. With the
    // limits a constraint of the static problem (`Task::final_constraint`) the target lies on
    // the same reach optima within the limits and the pull begins after the first iteration;
    // held both ways in their band, the joints that reached it stayed there (efforts 1.6 times
    // the references' on Tests 1 and 2, 96 times on Test 3). Held one-sidedly, against the
    // tasks below pushing them out (`Task::hold_against`), all three converge within 0.8%, 3.3%
    // and 0.02% of the references' efforts; with the target's descent repairing a round whose
    // pull ended lower just above a reach's level (`FinalOptimum::repair`), Test 2 within 2.1%;
    // with a convergence verdict checked against the pushes its pass recorded, within 1.8%
    // (Test 1 0.76%, Test 3 0.02%): the 2%.
    for name in ["test1_limits", "test2_limits", "test3_limits"] {
        assert_physical_near_reference(name, name, name != "test3_limits", 150, Some(1.02), false);
    }
}

#[test]
fn under_velocity_limits_too_the_physical_tests_converge_with_the_reaches_at_their_optima() {
    // The physical Tests 1-3 with the URDF's velocity limits (4 rad/s) in the limits task too
    // (`problems/test{1,2,3}_velocity.toml`), where the position-limited optima move at up to
    // 12-34 rad/s. Before the pull's target lay within the limits, velocity limits stalled every
    // test (reaches at 5e-2 to 3e-1 m^2). Their references (`test{1,2,3}_velocity.json`, the
    // limits as hard state bounds: at least the hinge problem's optimum) have the reaches of
    // the position-limited tests and efforts 0.6448, 0.6453 and 0.2615. HDDP's efforts were
    // 5.7%, 8.4% and 12.8% above them while the target's descent could not move (its shifted
    // paths broke the velocity limits, and Test 3's moves pushed joints past their position
    // limits); with the shift within the velocity limits and the box pinned where the descent
    // pushes outwards, 0.7%, 5.9% and 0.7% (191, 222 and 337 iterations; Test 2 ends with the
    // left shoulder's yaw 1.5 rad from the reference's; docs/results.md, "Velocity limits").
    for (n, effort_factor) in [(1, 1.02), (2, 1.07), (3, 1.02)] {
        let name = format!("test{n}_velocity");
        assert_physical_near_reference(&name, &name, false, 400, Some(effort_factor), true);
    }
}

/// The physical test of `problem` (`tests/reference/problems/{problem}.toml`) from the paper's
/// start, against the IPOPT reference `tests/reference/{reference}.json`: converged within
/// `max_iterations` (`pulled_early`: the pull began after the first one), met tasks met, the unmet
/// reaches within 0.2% of the reference's stage optima, the effort at most `effort_factor` times
/// the reference's (unless `None`), every torque within its limit, every position (and with
/// `velocity` every velocity) within `sqrt(tol_abs)` of its limits.
fn assert_physical_near_reference(
    problem: &str,
    reference: &str,
    pulled_early: bool,
    max_iterations: usize,
    effort_factor: Option<f64>,
    velocity: bool,
) {
    let name = problem;
    let (_, reference) = load(reference);
    let path = root().join(format!("tests/reference/problems/{problem}.toml"));
    let spec = parse(&std::fs::read_to_string(path).unwrap()).unwrap().resolve(Overrides::default()).unwrap();
    let solution = spec.solve().unwrap();
    assert_eq!(solution.status.to_string(), "converged", "{name}: {:?}", solution.costs);
    assert!(solution.iterations <= max_iterations, "{name}: {} iterations", solution.iterations);
    if pulled_early {
        assert!(solution.log[1].pulled, "{name}: the pull did not begin after the first iteration");
    }
    // Met tasks met; the unmet reaches within 0.2% of the references' stage optima (the
    // static optimum gives the torso reach only what the right wrist's leaves flat,
    // `the_target_descent_ends_the_conflicting_tests_at_a_lexicographic_optimum`).
    let (tol_abs, stages) = (spec.settings.tol_abs, reference["stages"].as_array().unwrap());
    let last = solution.costs.len() - 1;
    for k in 0..last {
        let (ours, theirs) = (solution.costs[k], stages[k]["optimum"].as_f64().unwrap());
        let fine = if theirs < 1.01 * tol_abs { ours < tol_abs } else { (ours - theirs).abs() <= 2e-3 * theirs };
        assert!(fine, "{name}: task {} at {ours:e}, the reference's {theirs:e}", k + 1);
    }
    if let Some(factor) = effort_factor {
        let effort = reference["costs"][last].as_f64().unwrap();
        assert!(
            solution.costs[last] <= factor * effort,
            "{name}: effort {}, the reference's {effort}",
            solution.costs[last]
        );
    }
    let model = spec.robot.native_model().unwrap();
    let limits: Vec<f64> = model.joints().iter().map(|j| j.limits.effort).collect();
    for u in &solution.trajectory.controls {
        assert!(u.iter().zip(&limits).all(|(v, l)| v.abs() <= *l), "{name}: a torque beyond its limit: {u}");
    }
    // The limits task (weight 1) within tol_abs: no coordinate beyond its bound by more than
    // sqrt(tol_abs); the velocities too where the task holds them.
    let (beyond, nv) = (tol_abs.sqrt(), model.joints().len());
    for x in &solution.trajectory.states {
        for (k, j) in model.joints().iter().enumerate() {
            let (q, v) = (x[k], x[nv + k]);
            assert!(q <= j.limits.upper + beyond && q >= j.limits.lower - beyond, "{name}: {} at {q}", j.name);
            assert!(!velocity || v.abs() <= j.limits.velocity + beyond, "{name}: {} moving at {v}", j.name);
        }
    }
}

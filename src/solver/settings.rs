//! Solver settings, built with [`SettingsBuilder`] and validated once.

use super::backward::HOLD_LEVEL;
use crate::error::{Error, Result};

/// Settings shared by HDDP, weighted iLQR and dense POC.
///
/// Regularization is dimensionless: `lambda` scales the task's own curvature
/// (`V_xx + lambda * s I` with `s = tr(V_xx) / n`, section IV.A) and `mu` the mean retained
/// curvature of the damped pseudoinverse, so one schedule fits tasks of any unit or scale.
///
/// With serde, a missing field takes its default and an unknown field is an error, so a
/// settings table of a problem file is any subset of these fields (`verbose` excepted).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    /// Iteration limit.
    pub max_iterations: usize,
    /// Absolute cost tolerance per task (the paper: 1e-8 m^2).
    pub tol_abs: f64,
    /// Relative improvement tolerance per task (the paper: 1e-4).
    pub tol_rel: f64,
    /// Rank threshold: a curvature direction counts if it exceeds `rank_tol` times the task's
    /// largest `tr(Q_uu)` at this or later steps (relative, so tiny `dt^2`-scaled curvatures
    /// survive while round-off does not).
    pub rank_tol: f64,
    /// Initial Levenberg parameter lambda (state regularization). 1 by default: the first
    /// Gauss-Newton steps from a far-away start are large, and their regularization is then
    /// earned down by successful iterations (with 0, the first steps of the paper's tests
    /// drive the arm into a stretched posture the lower tasks never leave).
    pub lambda_init: f64,
    /// Smallest Levenberg parameter lambda the schedule may reach (0 by default: the
    /// regularization switches off below `reg_min`). A floor keeps every step a trust-region
    /// step: with lambda = 0 a final-time reach is corrected mostly by the last controls of
    /// the horizon (gains ~ 1/dt^2), which the conflicting tests pay with a large effort; a
    /// floor trades that for slower convergence (measured in `docs/results.md`).
    pub lambda_min: f64,
    /// Whether the floor `lambda_min` holds only until the tasks above the lowest have settled
    /// (below `tol_abs`, or changed by at most `tol_rel` in an iteration), after which lambda may
    /// fall to zero: the floor keeps the first, large steps from dumping a final-time reach on
    /// the last controls, and is then released so that a compatible hierarchy still converges
    /// (measured in `docs/results.md`). Off by default: the floor holds for the whole solve.
    pub release_floor: bool,
    /// Initial pseudoinverse damping mu.
    pub mu_init: f64,
    /// Smallest non-zero regularization; below it, it is switched off.
    pub reg_min: f64,
    /// Largest regularization; reaching it ends the solve with [`super::Status::NoProgress`]
    /// (or [`super::Status::Diverged`] when every last trial diverged).
    pub reg_max: f64,
    /// Base factor of the regularization schedule (Tassa et al. 2012).
    pub reg_factor: f64,
    /// Step sizes tried by the line search: `1, beta, beta^2, ...` down to `step_min`.
    pub step_beta: f64,
    /// Smallest step size tried.
    pub step_min: f64,
    /// Armijo fraction: accept when the actual decrease is at least this share of the predicted one.
    pub armijo: f64,
    /// A rollout whose state exceeds this magnitude counts as divergent and is rejected.
    pub state_bound: f64,
    /// How step sizes are chosen (see [`LineSearchKind`]; default `auto`).
    pub line_search: LineSearchKind,
    /// Restorations per line-search trial (0: none): a trial that breaks a higher task's
    /// bound is restored (a backward pass at the trial that pulls the higher tasks back, the
    /// lower ones holding) before it is judged (see `docs/hddp-derivation.md`). Each costs one
    /// linearization, one backward pass and one rollout.
    pub corrections: usize,
    /// Whether a task within `tol_abs` is a constraint to keep rather than an objective to
    /// chase: its own gradient is scaled so that its Gauss-Newton model aims at `hold_level`
    /// of the tolerance (below that, it takes no step of its own), while its null space and
    /// feedback stay for the tasks below. Without it, a satisfied task keeps driving its cost
    /// towards zero with the full gradient, which the lower tasks pay for.
    pub hold_satisfied: bool,
    /// With `hold_satisfied`: the fraction of `tol_abs` below which a satisfied task takes no
    /// step of its own (above it, its pull aims back at this level; `(0, 1]`, default 0.25).
    /// 1: a satisfied task never pulls itself deeper into its tolerance, so it charges the
    /// tasks below nothing for progress the hierarchy does not count (a change within the
    /// tolerance); only a restoration acts, once its bound is broken (`restore_level`).
    pub hold_level: f64,
    /// With `restore_level = l > 0`, a restoration aims each task it restores whose trial cost is
    /// below `1e3 tol_abs` at `l max(tol_abs, c*)`, `c*` the task's lowest cost so far: just
    /// inside the tolerance for a met task, a little below its best so far for one not yet met
    /// (`[0, 1)`; default 0: every restored task by its hold's pull, `hold_satisfied` or not).
    /// 0.9 corrects a broken tolerance with little change (a second-order correction, not a new
    /// solve of the task), which the tasks below pay for through the task's multiplier
    /// (`docs/hddp-derivation.md` 6.5).
    pub restore_level: f64,
    /// With `retry_level = l > 0`: when a joint trial, restored once (`corrections = 1`),
    /// still fails only because the lowest task lost more than the step gained (every higher
    /// task back within its bound: the restoration drove the met tasks far below their
    /// tolerance, which the lowest task pays for), the same trial is restored again, aiming
    /// the tasks near their tolerance at `l max(tol_abs, c*)` as `restore_level` does. The
    /// second restoration reuses the first one's linearization (the same trial). `[0, 1)`;
    /// default 0.25, the hold level; 0: off. Measured in `docs/results.md` (Test 3's
    /// iterations -22%, efforts and the other tests unchanged).
    pub retry_level: f64,
    /// Whether a task within `tol_abs` leaves the tasks below the slack of the cascade (3):
    /// once the higher tasks have settled, a satisfied final least-squares task (a reach) aims
    /// at a point on its tolerance instead of at zero, the point where the next such task gains
    /// most to first order (`docs/hddp-derivation.md` section 6.4). The lexicographic optimum
    /// with tolerances, which the IPOPT references compute, has its higher tasks there. Off by
    /// default: measured in `docs/results.md`.
    pub use_slack: bool,
    /// Whether the bounded backward pass frees a clamped control when, without its clamp, the
    /// task's step would keep it inside its box (projected Newton's release rule,
    /// `docs/hddp-derivation.md` 2.6). It makes the pass exact on linear-quadratic problems
    /// with bounds; off by default, because on CoMan it can cost the convergence (measured in
    /// `docs/results.md`). No effect without bounds.
    pub release_clamps: bool,
    /// Whether an unsatisfied task's range, which the tasks below must leave alone, also holds
    /// its gradient's part outside its curvature's range (`docs/hddp-derivation.md` 4.1). A
    /// direction whose curvature falls below `rank_tol` is otherwise handed down while it still
    /// carries gradient (a large residual along an arm's near-singular direction), and the
    /// lower tasks' steps along it raise the task at first order: measured on Test 2, task 3's
    /// step raised task 2 by 4.6e-9 per step. Off by default: it keeps the priorities better,
    /// and the effort pays for it (Test 2: 71.6 against 45.5, `docs/results.md`).
    pub gradient_in_range: bool,
    /// Whether the final-only tasks right above the lowest are locked for the last
    /// `lock_iterations` iterations (`docs/hddp-derivation.md` section 6.6): the backward pass
    /// then holds the final-state coordinates they depend on where the free iterations left
    /// them, instead of their own degenerate constraints, and the lowest task takes Newton
    /// steps to the trajectory of least cost that ends there. Every task's real cost is judged
    /// all along, so the locked phase never trades a higher task. Only if a locked task is
    /// outside `tol_abs` when the lock would be set (a met reach leaves the posture's other
    /// freedoms to the tasks below, which the lock would take). Off by default.
    pub lock_final_state: bool,
    /// With `lock_final_state`: the iterations of the locked phase at the end of the solve
    /// (default 150). The free phase runs for `max_iterations - lock_iterations` iterations
    /// and until the tasks above the lowest have settled (their change below `tol_rel` in an
    /// iteration), or until it stops without progress.
    pub lock_iterations: usize,
    /// Whether the final-only least-squares tasks right above the lowest (the reaches) are
    /// pulled to their static lexicographic optimum (`docs/hddp-derivation.md` section 6.7):
    /// that optimum is a prioritized inverse kinematics over the final state, solved by Newton
    /// steps with the tasks' exact Lagrangian curvature, and the solve goes on with one final
    /// target there standing in for them, a compatible hierarchy that HDDP solves in tens of
    /// iterations. It begins after the first iteration when that optimum conflicts
    /// (`pull_early`), else once the tasks above the lowest have settled with one of the
    /// pulled tasks outside `tol_abs`. Judged on the real costs when it ends: a pull that ends
    /// worse than where it began is undone. Only if every pulled task has a residual
    /// (`Task::final_residual`). On by default: without it the paper's conflicting tests end
    /// at the iteration limit with efforts a thousand times the optimum's (`docs/results.md`).
    pub final_pull: bool,
    /// With `final_pull`: whether the pull may begin after the first iteration, when the static
    /// optimum of the tasks it pulls, solved from the nominal's final state, leaves one of them
    /// outside `tol_abs` (they conflict) and no task sits above them (`docs/hddp-derivation.md`
    /// section 6.7). It skips the free iterations, whose first steps put the reaches on the last
    /// controls: with `lagrangian_curvature` Tests 1 and 2 converge in 26 and 25 iterations
    /// instead of 42 and 93, and 40 of Table I's first 40 trials instead of 22 (`docs/results.md`). The static optimum is
    /// then the one nearest the first iterate, which can be a worse local optimum than the free
    /// iterations reach (measured: a torso reach below two met wrist reaches ended at 3.3e-2
    /// m^2 against 8.5e-3). On by default; without it the pull begins only once the tasks
    /// above the lowest have settled.
    pub pull_early: bool,
    /// With `final_pull`: whether the pull begins from a smooth motion to the target's posture
    /// instead of the nominal: per joint the cubic of least squared acceleration from rest to
    /// the static optimum's posture, with a free final velocity, and the controls that realise
    /// it (`docs/hddp-derivation.md` section 6.7); the target is then met from the start, and
    /// the lowest task descends from there. Only for semi-implicit Euler dynamics, fully
    /// actuated, from rest, and a target that leaves the final velocities free (not the
    /// at-rest ending). On by default: Table I's Tests 1 and 2 converge in 14.7 and 14.8
    /// iterations on average instead of 32.5 and 37.8, largest 26 and 24 instead of 78 and 204,
    /// at efforts as close to the IPOPT references (`docs/results.md`).
    pub pull_interpolated: bool,
    /// With `final_pull`: whether a converged pull moves its target along the pulled tasks'
    /// static optima, downhill for the lowest task, and pulls again (`docs/hddp-derivation.md`
    /// section 6.7, the target's descent): the target of one pull is one final posture among
    /// many that are as good for the pulled tasks, and the lowest task's optimum depends on
    /// which. The gradient of the lowest task's optimal cost with respect to the target comes
    /// from its Lagrangian multipliers (`lagrangian_curvature`), each move is a trust-region
    /// step along the directions no pulled task pins, solved back onto the static optima, and
    /// the nominal follows by the smooth shift of `pull_interpolated` (under its conditions);
    /// a pull that ends no better is undone. On by default.
    pub pull_descent: bool,
    /// Whether the lowest task (the effort), once every task above it is within `tol_abs`,
    /// steps with the curvature of its Lagrangian instead of Gauss-Newton's: the multipliers
    /// of the final least-squares tasks above it and the dynamics' second derivatives weighted
    /// by the Lagrangian's adjoint, Newton's terms (`docs/hddp-derivation.md` section 6.8),
    /// exact where the dynamics have them ([`crate::dynamics::DiscreteDynamics::curvature`]: the
    /// generated robots), else by central differences of the exact Jacobians.
    /// Halved where it leaves the task's model indefinite, Gauss-Newton after four halvings;
    /// its weight is carried between iterations, halved after a short step of the task (6.8).
    /// With met reaches the constraints' own curvature joins it (`nu . d2r/dx_N2`, zero for the
    /// final pull's target); outside the pull only near the task's optimum. HDDP's pass only (iLQR and dense POC
    /// ignore it). On by default: it shortens the pulled phase of the paper's conflicting tests
    /// (Table I: 36 and 39 iterations on average instead of 75 and 96, `docs/results.md`); a
    /// linearization with it costs one generated RNEA Hessian per step (21 us on CoMan), or
    /// `2 (nx + nu)` more Jacobian evaluations per step without one.
    pub lagrangian_curvature: bool,
    /// Whether the backward passes use the semi-implicit Euler structure of the Jacobians where
    /// the dynamics declare it ([`crate::dynamics::DiscreteDynamics::semi_implicit_euler_dt`]:
    /// the generated robots and the native model), multiplying by the rows of the next
    /// velocity only: the same models (to round-off) for half the products of a Q-function.
    /// Off by default: the other round-off moves some of Table I's compatible Test 3 trials to
    /// other optima, some better and some worse (`docs/results.md`).
    pub euler_structure: bool,
    /// Threads of the linearization (the dynamics derivatives and the Lagrangian curvature of
    /// the horizon's steps, shared out step by step between the caller and the other threads;
    /// `1..=64`). Between linearizations the other threads watch for the next one for
    /// [`SPIN_BEFORE_PARKING`](super::SPIN_BEFORE_PARKING) before they sleep, so
    /// during a solve they keep their cores busy. One by default: a linearization of the
    /// paper's tests takes 0.5-2 ms, and on a machine shared with other work extra threads
    /// compete for its cores; the results are bitwise identical for any count, so asking for
    /// more is safe.
    pub threads: usize,
    /// Print one line per iteration to standard error (a run-time choice, not serialised).
    #[serde(skip)]
    pub verbose: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            max_iterations: 500,
            tol_abs: 1e-8,
            tol_rel: 1e-4,
            rank_tol: 1e-9,
            lambda_init: 1.0,
            lambda_min: 0.0,
            release_floor: false,
            mu_init: 0.0,
            reg_min: 1e-8,
            reg_max: 1e10,
            reg_factor: 2.0,
            step_beta: 0.5,
            step_min: 1.0 / 1024.0,
            armijo: 1e-4,
            state_bound: 1e8,
            line_search: LineSearchKind::Auto,
            corrections: 1,
            hold_satisfied: true,
            hold_level: HOLD_LEVEL,
            restore_level: 0.0,
            retry_level: HOLD_LEVEL,
            use_slack: false,
            release_clamps: false,
            gradient_in_range: false,
            lock_final_state: false,
            lock_iterations: 150,
            final_pull: true,
            pull_early: true,
            pull_interpolated: true,
            pull_descent: true,
            lagrangian_curvature: true,
            euler_structure: false,
            threads: 1,
            verbose: false,
        }
    }
}

impl Settings {
    /// A builder starting from the defaults.
    pub fn builder() -> SettingsBuilder {
        SettingsBuilder { settings: Settings::default() }
    }

    /// Checks every field; the error names the field and its valid range.
    pub fn validate(&self) -> Result<()> {
        let positive = |what: &str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(Error::invalid(what, format!("{v}; must be finite and > 0")))
            }
        };
        let nonneg = |what: &str, v: f64| {
            if v >= 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(Error::invalid(what, format!("{v}; must be finite and >= 0")))
            }
        };
        if self.max_iterations == 0 {
            return Err(Error::invalid("max_iterations", "0; allow at least one iteration"));
        }
        nonneg("tol_abs", self.tol_abs)?;
        nonneg("tol_rel", self.tol_rel)?;
        positive("rank_tol", self.rank_tol)?;
        if self.rank_tol >= 1.0 {
            return Err(Error::invalid("rank_tol", format!("{}; must be < 1", self.rank_tol)));
        }
        nonneg("lambda_init", self.lambda_init)?;
        nonneg("lambda_min", self.lambda_min)?;
        if self.lambda_min > self.reg_max {
            return Err(Error::invalid(
                "lambda_min",
                format!("{}; must not exceed reg_max ({})", self.lambda_min, self.reg_max),
            ));
        }
        nonneg("mu_init", self.mu_init)?;
        positive("reg_min", self.reg_min)?;
        positive("reg_max", self.reg_max)?;
        if self.reg_factor <= 1.0 || !self.reg_factor.is_finite() {
            return Err(Error::invalid("reg_factor", format!("{}; must be finite and > 1", self.reg_factor)));
        }
        if !(self.step_beta > 0.0 && self.step_beta < 1.0) {
            return Err(Error::invalid("step_beta", format!("{}; must be in (0, 1)", self.step_beta)));
        }
        if !(self.step_min > 0.0 && self.step_min <= 1.0) {
            return Err(Error::invalid("step_min", format!("{}; must be in (0, 1]", self.step_min)));
        }
        if !(self.armijo >= 0.0 && self.armijo < 1.0) {
            return Err(Error::invalid("armijo", format!("{}; must be in [0, 1)", self.armijo)));
        }
        if !(self.hold_level > 0.0 && self.hold_level <= 1.0) {
            return Err(Error::invalid("hold_level", format!("{}; must be in (0, 1]", self.hold_level)));
        }
        if !(self.restore_level >= 0.0 && self.restore_level < 1.0) {
            return Err(Error::invalid("restore_level", format!("{}; must be in [0, 1)", self.restore_level)));
        }
        if !(self.retry_level >= 0.0 && self.retry_level < 1.0) {
            return Err(Error::invalid("retry_level", format!("{}; must be in [0, 1)", self.retry_level)));
        }
        if !(1..=super::parallel::MAX_THREADS).contains(&self.threads) {
            return Err(Error::invalid(
                "threads",
                format!("{}; must be in 1..={}", self.threads, super::parallel::MAX_THREADS),
            ));
        }
        positive("state_bound", self.state_bound)
    }
}

/// How the line search chooses the step sizes (see [`Settings::line_search`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LineSearchKind {
    /// Sequential while a task above the lowest is still moving, joint once they have settled.
    #[default]
    Auto,
    /// Every task at one step size, judged lexicographically: the trial is the whole
    /// hierarchy's step, whose parts were computed to be taken together.
    Joint,
    /// Section IV.B of the paper: task 1's step size first, then task 2's, and so on.
    Sequential,
}

/// Builder of [`Settings`]: `Settings::builder().max_iterations(100).build()?`.
#[derive(Clone, Debug)]
pub struct SettingsBuilder {
    settings: Settings,
}

macro_rules! setters {
    ($($(#[$doc:meta])* $name:ident: $ty:ty),* $(,)?) => {
        impl SettingsBuilder {
            $($(#[$doc])* pub fn $name(mut self, value: $ty) -> Self {
                self.settings.$name = value;
                self
            })*
        }
    };
}

setters! {
    /// See [`Settings::max_iterations`].
    max_iterations: usize,
    /// See [`Settings::tol_abs`].
    tol_abs: f64,
    /// See [`Settings::tol_rel`].
    tol_rel: f64,
    /// See [`Settings::rank_tol`].
    rank_tol: f64,
    /// See [`Settings::lambda_init`].
    lambda_init: f64,
    /// See [`Settings::lambda_min`].
    lambda_min: f64,
    /// See [`Settings::release_floor`].
    release_floor: bool,
    /// See [`Settings::mu_init`].
    mu_init: f64,
    /// See [`Settings::reg_min`].
    reg_min: f64,
    /// See [`Settings::reg_max`].
    reg_max: f64,
    /// See [`Settings::reg_factor`].
    reg_factor: f64,
    /// See [`Settings::step_beta`].
    step_beta: f64,
    /// See [`Settings::step_min`].
    step_min: f64,
    /// See [`Settings::armijo`].
    armijo: f64,
    /// See [`Settings::state_bound`].
    state_bound: f64,
    /// See [`Settings::line_search`].
    line_search: LineSearchKind,
    /// See [`Settings::corrections`].
    corrections: usize,
    /// See [`Settings::hold_satisfied`].
    hold_satisfied: bool,
    /// See [`Settings::hold_level`].
    hold_level: f64,
    /// See [`Settings::restore_level`].
    restore_level: f64,
    /// See [`Settings::retry_level`].
    retry_level: f64,
    /// See [`Settings::use_slack`].
    use_slack: bool,
    /// See [`Settings::release_clamps`].
    release_clamps: bool,
    /// See [`Settings::gradient_in_range`].
    gradient_in_range: bool,
    /// See [`Settings::lock_final_state`].
    lock_final_state: bool,
    /// See [`Settings::lock_iterations`].
    lock_iterations: usize,
    /// See [`Settings::final_pull`].
    final_pull: bool,
    /// See [`Settings::pull_early`].
    pull_early: bool,
    /// See [`Settings::pull_interpolated`].
    pull_interpolated: bool,
    /// See [`Settings::pull_descent`].
    pull_descent: bool,
    /// See [`Settings::lagrangian_curvature`].
    lagrangian_curvature: bool,
    /// See [`Settings::euler_structure`].
    euler_structure: bool,
    /// See [`Settings::threads`].
    threads: usize,
    /// See [`Settings::verbose`].
    verbose: bool,
}

impl SettingsBuilder {
    /// The validated settings.
    pub fn build(self) -> Result<Settings> {
        self.settings.validate()?;
        Ok(self.settings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hold_and_restore_levels_outside_their_ranges_are_refused_by_name() {
        for bad in [0.0, -0.5, 1.5, f64::NAN] {
            let err = Settings::builder().hold_level(bad).build().unwrap_err().to_string();
            assert!(err.contains("hold_level") && err.contains("(0, 1]"), "{err}");
        }
        for bad in [1.0, -0.1, f64::INFINITY, f64::NAN] {
            let err = Settings::builder().restore_level(bad).build().unwrap_err().to_string();
            assert!(err.contains("restore_level") && err.contains("[0, 1)"), "{err}");
            let err = Settings::builder().retry_level(bad).build().unwrap_err().to_string();
            assert!(err.contains("retry_level") && err.contains("[0, 1)"), "{err}");
        }
        let ok = Settings::builder().hold_level(1.0).restore_level(0.9).build().unwrap();
        assert_eq!((ok.hold_level, ok.restore_level), (1.0, 0.9));
    }
}

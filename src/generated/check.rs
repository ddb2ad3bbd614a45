//! Accuracy of a generated robot against the native Rust model: generated values against
//! native ones, generated derivatives against central finite differences of the native
//! dynamics and kinematics, at random states.
//!
//! Error metric, per function and sample: `max |generated - reference| / max(1, max |reference|)`;
//! the report keeps the worst sample. Finite differences use [`FD_STEP`] (relative) on every
//! coordinate of `x = (q, v)` and `u`.

use super::GeneratedRobot;
use crate::dynamics::{self, DiscreteDynamics, SemiImplicitEuler, FD_STEP};
use crate::error::Result;
use crate::model::Model;
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// Bound on values computed twice by different code (generated vs native).
pub const VALUE_TOLERANCE: f64 = 1e-12;
/// Bound on derivatives compared with central finite differences.
pub const DERIVATIVE_TOLERANCE: f64 = 1e-6;

/// The worst error of one generated function output.
#[derive(Clone, Debug)]
pub struct CheckRow {
    /// Function and output, e.g. `coman_step_derivatives.fx`.
    pub what: String,
    /// What it was compared with.
    pub reference: &'static str,
    /// Worst error over the samples (metric of the module docs).
    pub worst: f64,
    /// The bound it must stay under.
    pub bound: f64,
}

impl CheckRow {
    /// Whether the worst error is within the bound.
    pub fn passed(&self) -> bool {
        self.worst <= self.bound
    }
}

/// Result of [`check_derivatives`].
#[derive(Clone, Debug)]
pub struct CheckReport {
    /// Robot name.
    pub robot: &'static str,
    /// Number of random states.
    pub samples: usize,
    /// One row per function output.
    pub rows: Vec<CheckRow>,
}

impl CheckReport {
    /// Whether every row passed.
    pub fn passed(&self) -> bool {
        self.rows.iter().all(CheckRow::passed)
    }
}

/// Relative error of `a` against the reference `b` (see the module docs).
pub fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
    a.iter().zip(b).fold(0.0_f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

/// A random state within the joint limits (`[-pi, pi]` where unbounded), `v` in [-2, 2],
/// and torques `u = g(q) + [-5, 5]`.
pub fn random_state(model: &Model, rng: &mut StdRng) -> Result<(Vec<f64>, Vec<f64>)> {
    let n = model.nv();
    let mut x = vec![0.0; 2 * n];
    for (i, j) in model.joints().iter().enumerate() {
        let lo = if j.limits.lower.is_finite() { j.limits.lower } else { -std::f64::consts::PI };
        let hi = if j.limits.upper.is_finite() { j.limits.upper } else { std::f64::consts::PI };
        x[i] = rng.random_range(lo..=hi);
        x[n + i] = rng.random_range(-2.0..=2.0);
    }
    let mut data = model.create_data();
    let g = dynamics::gravity_torques(model, &mut data, &x[..n])?;
    let u = g.iter().map(|g| g + rng.random_range(-5.0..=5.0)).collect();
    Ok((x, u))
}

struct Worst(Vec<CheckRow>);

impl Worst {
    fn record(&mut self, what: String, reference: &'static str, bound: f64, error: f64) {
        match self.0.iter_mut().find(|r| r.what == what) {
            Some(row) => row.worst = row.worst.max(error),
            None => self.0.push(CheckRow { what, reference, worst: error, bound }),
        }
    }
}

/// Checks every generated function of `robot` at `samples` random states drawn from `seed`.
pub fn check_derivatives(robot: GeneratedRobot, samples: usize, seed: u64) -> Result<CheckReport> {
    if samples == 0 {
        return Err(crate::Error::invalid("samples", "0; check at least one random state"));
    }
    let model = robot.native_model()?;
    let n = model.nv();
    let native = SemiImplicitEuler::new(model.clone(), robot.dt())?;
    let generated = robot.dynamics();
    let (mut nws, mut gws) = (native.workspace()?, generated.workspace()?);
    let mut gravity_ws = robot.gravity_workspace()?;
    let mut data = model.create_data();
    let frames: Vec<_> = robot.frame_names().map(|f| robot.frame(f)).collect::<Result<_>>()?;
    let mut frame_ws: Vec<_> = frames.iter().map(|f| f.workspace()).collect::<Result<_>>()?;
    let frame_ids: Vec<_> = frames.iter().map(|f| model.frame_id(f.name())).collect::<Result<_>>()?;
    let mut rng = StdRng::seed_from_u64(seed);
    let mut worst = Worst(Vec::new());
    let name = robot.name();
    let (mut xg, mut xn) = (vec![0.0; 2 * n], vec![0.0; 2 * n]);
    let (mut fxg, mut fug) = (DMatrix::zeros(2 * n, 2 * n), DMatrix::zeros(2 * n, n));
    let (mut fxn, mut fun) = (fxg.clone(), fug.clone());
    for _ in 0..samples {
        let (x, u) = random_state(&model, &mut rng)?;
        generated.step(&mut gws, &x, &u, &mut xg)?;
        native.step(&mut nws, &x, &u, &mut xn)?;
        worst.record(format!("{name}_step.x_next"), "native ABA step", VALUE_TOLERANCE, relative_error(&xg, &xn));
        generated.derivatives(&mut gws, &x, &u, &mut xg, &mut fxg, &mut fug)?;
        native.derivatives(&mut nws, &x, &u, &mut xn, &mut fxn, &mut fun)?;
        let d = format!("{name}_step_derivatives");
        worst.record(format!("{d}.x_next"), "native ABA step", VALUE_TOLERANCE, relative_error(&xg, &xn));
        worst.record(format!("{d}.fx"), "central FD of native step", DERIVATIVE_TOLERANCE, relative_error(fxg.as_slice(), fxn.as_slice()));
        worst.record(format!("{d}.fu"), "central FD of native step", DERIVATIVE_TOLERANCE, relative_error(fug.as_slice(), fun.as_slice()));
        let mut g = vec![0.0; n];
        robot.gravity(&mut gravity_ws, &x[..n], &mut g)?;
        let gn = dynamics::gravity_torques(&model, &mut data, &x[..n])?;
        worst.record(format!("{name}_gravity.g"), "native RNEA", VALUE_TOLERANCE, relative_error(&g, gn.as_slice()));
        for ((frame, ws), &id) in frames.iter().zip(&mut frame_ws).zip(&frame_ids) {
            let tag = format!("{name}_{}", frame.name());
            let mut h = [0.0; 3];
            frame.position(ws, &x[..n], &mut h)?;
            let hn = dynamics::frame_placement(&model, &mut data, &x[..n], id)?.translation;
            worst.record(format!("{tag}_position.h"), "native kinematics", VALUE_TOLERANCE, relative_error(&h, hn.as_slice()));
            let target: [f64; 3] = std::array::from_fn(|a| hn[a] + rng.random_range(-0.3..=0.3));
            let (mut grad, mut hess) = (vec![0.0; 2 * n], vec![0.0; 4 * n * n]);
            let phi = frame.reach(ws, &x, &target, &mut grad, &mut hess)?;
            let position = |data: &mut crate::model::Data, z: &[f64]| -> Result<DVector<f64>> {
                Ok(DVector::from_column_slice(dynamics::frame_placement(&model, data, &z[..n], id)?.translation.as_slice()))
            };
            let t = DVector::from_column_slice(&target);
            let phi_native = (position(&mut data, &x)? - &t).norm_squared();
            worst.record(format!("{tag}_reach.phi"), "native kinematics", VALUE_TOLERANCE, relative_error(&[phi], &[phi_native]));
            // Central differences of the native position give phi_x and J; phi_xx = 2 J^T J.
            let mut jac = DMatrix::zeros(3, 2 * n);
            let mut grad_fd = vec![0.0; 2 * n];
            let mut z = x.clone();
            for k in 0..2 * n {
                let step = FD_STEP * x[k].abs().max(1.0);
                z[k] = x[k] + step;
                let plus = position(&mut data, &z)?;
                z[k] = x[k] - step;
                let minus = position(&mut data, &z)?;
                z[k] = x[k];
                jac.set_column(k, &((&plus - &minus) / (2.0 * step)));
                grad_fd[k] = ((&plus - &t).norm_squared() - (&minus - &t).norm_squared()) / (2.0 * step);
            }
            let hess_fd = jac.transpose() * &jac * 2.0;
            worst.record(format!("{tag}_reach.phi_x"), "central FD of native kinematics", DERIVATIVE_TOLERANCE, relative_error(&grad, &grad_fd));
            worst.record(format!("{tag}_reach.phi_xx"), "2 J^T J, J by central FD", DERIVATIVE_TOLERANCE, relative_error(&hess, hess_fd.as_slice()));
        }
    }
    Ok(CheckReport { robot: name, samples, rows: worst.0 })
}

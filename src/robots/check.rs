//! Accuracy of a generated robot against the native Rust model: generated values against
//! native ones, generated derivatives against central finite differences of the native
//! dynamics and kinematics, at random states.
//!
//! Error metric, per function and sample: `max |generated - reference| / max(1, max |reference|)`;
//! the report keeps the worst sample. Finite differences use [`FD_STEP`] (relative) on every
//! coordinate of `x = (q, v)` and `u`; the RNEA Hessian is checked through the step's curvature
//! it gives ([`DiscreteDynamics::curvature`]), along random directions and costates, against
//! second differences of the native step.

use super::Robot;
use crate::dynamics::{self, DiscreteDynamics, FrameKinematics, SemiImplicitEuler, FD_STEP};
use crate::error::Result;
use crate::model::Model;
use nalgebra::{DMatrix, Matrix3xX};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// Bound on values computed twice by different code (generated vs native).
pub const VALUE_TOLERANCE: f64 = 1e-12;
/// Bound on derivatives compared with central finite differences.
pub const DERIVATIVE_TOLERANCE: f64 = 1e-6;
/// Bound on the step's curvature `d . (w . d2f/dz2) d` (from the generated RNEA Hessian)
/// against second differences `w . (f(z + t d) - 2 f(z) + f(z - t d)) / t^2` of the native
/// step, `t = SECOND_DIFFERENCE_STEP`: truncation `~t^2`, round-off `~1e-16 / t^2`.
pub const CURVATURE_TOLERANCE: f64 = 1e-4;
/// Step of those second differences (`d` has entries in [-1, 1]).
pub const SECOND_DIFFERENCE_STEP: f64 = 2e-4;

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
pub fn check_derivatives(robot: Robot, samples: usize, seed: u64) -> Result<CheckReport> {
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
    let mut frames: Vec<_> = robot.frame_names().map(|f| robot.frame(f)).collect::<Result<_>>()?;
    let frame_ids: Vec<_> = frames.iter().map(|f| model.frame_id(f.frame_name())).collect::<Result<_>>()?;
    let mut jac = Matrix3xX::zeros(n);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut worst = Worst(Vec::new());
    let name = robot.name();
    let (mut xg, mut xn) = (vec![0.0; 2 * n], vec![0.0; 2 * n]);
    let (mut fxg, mut fug) = (DMatrix::zeros(2 * n, 2 * n), DMatrix::zeros(2 * n, n));
    let (mut fxn, mut fun) = (fxg.clone(), fug.clone());
    let mut hessian = DMatrix::zeros(3 * n, 3 * n);
    for _ in 0..samples {
        let (x, u) = random_state(&model, &mut rng)?;
        generated.step(&mut gws, &x, &u, &mut xg)?;
        native.step(&mut nws, &x, &u, &mut xn)?;
        worst.record(format!("{name}_step.x_next"), "native ABA step", VALUE_TOLERANCE, relative_error(&xg, &xn));
        generated.derivatives(&mut gws, &x, &u, &mut xg, &mut fxg, &mut fug)?;
        native.derivatives(&mut nws, &x, &u, &mut xn, &mut fxn, &mut fun)?;
        let d = format!("{name}_step_derivatives");
        worst.record(format!("{d}.x_next"), "native ABA step", VALUE_TOLERANCE, relative_error(&xg, &xn));
        worst.record(
            format!("{d}.fx"),
            "central FD of native step",
            DERIVATIVE_TOLERANCE,
            relative_error(fxg.as_slice(), fxn.as_slice()),
        );
        worst.record(
            format!("{d}.fu"),
            "central FD of native step",
            DERIVATIVE_TOLERANCE,
            relative_error(fug.as_slice(), fun.as_slice()),
        );
        let w: Vec<f64> = (0..2 * n).map(|_| rng.random_range(-1.0..=1.0)).collect();
        if generated.curvature(&mut gws, &x, &u, &xg, &fxg, &fug, &w, &mut hessian)? {
            for _ in 0..4 {
                let dz: Vec<f64> = (0..3 * n).map(|_| rng.random_range(-1.0..=1.0)).collect();
                let mut along = |t: f64| -> Result<f64> {
                    let xs: Vec<f64> = (0..2 * n).map(|j| x[j] + t * dz[j]).collect();
                    let us: Vec<f64> = (0..n).map(|j| u[j] + t * dz[2 * n + j]).collect();
                    native.step(&mut nws, &xs, &us, &mut xn)?;
                    Ok(w.iter().zip(&xn).map(|(a, b)| a * b).sum())
                };
                let t = SECOND_DIFFERENCE_STEP;
                let second = (along(t)? - 2.0 * along(0.0)? + along(-t)?) / (t * t);
                let d = nalgebra::DVector::from_column_slice(&dz);
                let model = d.dot(&(&hessian * &d));
                worst.record(
                    format!("{name}_rnea_hessian.h,h_aq"),
                    "2nd differences of native step",
                    CURVATURE_TOLERANCE,
                    relative_error(&[model], &[second]),
                );
            }
        }
        let mut g = vec![0.0; n];
        robot.gravity(&mut gravity_ws, &x[..n], &mut g)?;
        let gn = dynamics::gravity_torques(&model, &mut data, &x[..n])?;
        worst.record(format!("{name}_gravity.g"), "native RNEA", VALUE_TOLERANCE, relative_error(&g, gn.as_slice()));
        for (frame, &id) in frames.iter_mut().zip(&frame_ids) {
            let tag = format!("{name}_{}", frame.frame_name());
            let q = &x[..n];
            let hn = dynamics::frame_placement(&model, &mut data, q, id)?.translation;
            let h = frame.position(q)?;
            worst.record(
                format!("{tag}_position.h"),
                "native kinematics",
                VALUE_TOLERANCE,
                relative_error(h.as_slice(), hn.as_slice()),
            );
            let h = frame.position_jacobian(q, &mut jac)?;
            worst.record(
                format!("{tag}_jacobian.h"),
                "native kinematics",
                VALUE_TOLERANCE,
                relative_error(h.as_slice(), hn.as_slice()),
            );
            // Central differences of the native position.
            let mut jac_fd = Matrix3xX::zeros(n);
            let mut z = q.to_vec();
            for k in 0..n {
                let step = FD_STEP * q[k].abs().max(1.0);
                z[k] = q[k] + step;
                let plus = dynamics::frame_placement(&model, &mut data, &z, id)?.translation;
                z[k] = q[k] - step;
                let minus = dynamics::frame_placement(&model, &mut data, &z, id)?.translation;
                z[k] = q[k];
                jac_fd.set_column(k, &((plus - minus) / (2.0 * step)));
            }
            worst.record(
                format!("{tag}_jacobian.J"),
                "central FD of native kinematics",
                DERIVATIVE_TOLERANCE,
                relative_error(jac.as_slice(), jac_fd.as_slice()),
            );
        }
    }
    Ok(CheckReport { robot: name, samples, rows: worst.0 })
}

//! Discrete-time dynamics `x' = f(x, u)`: the interface the solvers consume, and its native
//! implementation on a [`Model`].
//!
//! Convention (the crate's, see its top-level docs): the state is `x = (q, v)` (length `2 nv`), the control is the
//! joint torque `u = tau` (length `nv`), and one step of length `dt` is **semi-implicit Euler**:
//! `v' = v + dt * a(q, v, u)`, then `q' = q + dt * v'`, with `a` from ABA.

use crate::error::{check_vector, Error, Result};
use crate::model::{Data, Model};
use nalgebra::DMatrix;

/// A discrete-time system `x' = f(x, u)` with first derivatives.
///
/// Implementations keep their scratch memory in a [`DiscreteDynamics::Workspace`], so that
/// one immutable system can serve several threads, each with its own workspace (hence `Sync`
/// and a `Send` workspace: the multi-threaded linearization, [`crate::solver::Settings::threads`]).
pub trait DiscreteDynamics: Sync {
    /// Scratch memory for one caller.
    type Workspace: Send;

    /// State dimension.
    fn nx(&self) -> usize;

    /// Control dimension.
    fn nu(&self) -> usize;

    /// A fresh workspace.
    fn workspace(&self) -> Result<Self::Workspace>;

    /// Writes `f(x, u)` into `x_next`.
    fn step(&self, ws: &mut Self::Workspace, x: &[f64], u: &[f64], x_next: &mut [f64]) -> Result<()>;

    /// Writes `f(x, u)` into `x_next`, `df/dx` (nx x nx) into `fx` and `df/du` (nx x nu) into `fu`.
    fn derivatives(
        &self,
        ws: &mut Self::Workspace,
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
        fx: &mut DMatrix<f64>,
        fu: &mut DMatrix<f64>,
    ) -> Result<()>;

    /// The curvature of the step along a costate `w` of `x'`: writes the Hessian of
    /// `w . f(x, u)` over `z = (x, u)` (`nz x nz`, symmetric, `nz = nx + nu`) into `hessian`,
    /// given this step's `x_next`, `fx` and `fu` (from [`Self::derivatives`] at `(x, u)`).
    /// It is what the solver's Lagrangian curvature adds beyond Gauss-Newton
    /// ([`crate::solver::Settings::lagrangian_curvature`]). `Ok(false)`, nothing written, if the
    /// system has no exact second derivatives (the default): the solver then takes central
    /// differences of its Jacobians, `2 nz` calls of [`Self::derivatives`] per step.
    #[allow(clippy::too_many_arguments)]
    fn curvature(
        &self,
        _ws: &mut Self::Workspace,
        _x: &[f64],
        _u: &[f64],
        _x_next: &[f64],
        _fx: &DMatrix<f64>,
        _fu: &DMatrix<f64>,
        _w: &[f64],
        _hessian: &mut DMatrix<f64>,
    ) -> Result<bool> {
        Ok(false)
    }

    /// `Some(dt)` if the step is semi-implicit Euler over `x = (q, v)` with `nq = nv = nx / 2`:
    /// `v' = v + dt a(x, u)` and `q' = q + dt v'`, so that the first `nv` rows of `fx` are
    /// `[I, 0] + dt` times its last `nv` rows, and those of `fu` `dt` times its last rows.
    /// The backward passes then multiply by the velocity rows only
    /// ([`crate::solver::Settings::euler_structure`]); they never read the position rows. `None`
    /// (the default): dense products.
    fn semi_implicit_euler_dt(&self) -> Option<f64> {
        None
    }
}

/// Checks that `fx` is `nx x nx` and `fu` is `nx x nu`.
pub(crate) fn check_jacobian_shapes(fx: &DMatrix<f64>, fu: &DMatrix<f64>, nx: usize, nu: usize) -> Result<()> {
    if fx.shape() != (nx, nx) || fu.shape() != (nx, nu) {
        return Err(Error::invalid(
            "jacobian buffers",
            format!("fx is {:?} and fu {:?}; they must be {nx}x{nx} and {nx}x{nu}", fx.shape(), fu.shape()),
        ));
    }
    Ok(())
}

/// Relative step of the central finite differences of [`SemiImplicitEuler::derivatives`]:
/// `h = FD_STEP * max(1, |z|)`, near the optimum `eps^(1/3)` for central differences.
pub const FD_STEP: f64 = 6e-6;

/// The native rigid-body model integrated by semi-implicit Euler with step `dt`.
#[derive(Clone, Debug)]
pub struct SemiImplicitEuler {
    model: Model,
    dt: f64,
}

/// Workspace of [`SemiImplicitEuler`].
#[derive(Clone, Debug)]
pub struct EulerWorkspace {
    data: Data,
    z: Vec<f64>,
    plus: Vec<f64>,
    minus: Vec<f64>,
}

impl SemiImplicitEuler {
    /// Wraps `model` with time step `dt` (seconds, finite and positive).
    pub fn new(model: Model, dt: f64) -> Result<Self> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(Error::invalid("dt", format!("{dt} s; the time step must be finite and > 0")));
        }
        Ok(Self { model, dt })
    }

    /// The rigid-body model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The time step in seconds.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    fn step_data(&self, data: &mut Data, x: &[f64], u: &[f64], x_next: &mut [f64]) -> Result<()> {
        let n = self.model.nv();
        check_vector("x", x, 2 * n)?;
        check_vector("u", u, n)?;
        if x_next.len() != 2 * n {
            return Err(Error::Dimension { what: "x_next".into(), expected: 2 * n, got: x_next.len() });
        }
        let (q, v) = x.split_at(n);
        let a = super::aba(&self.model, data, q, v, u)?;
        for i in 0..n {
            let v_next = v[i] + self.dt * a[i];
            x_next[n + i] = v_next;
            x_next[i] = q[i] + self.dt * v_next;
        }
        Ok(())
    }
}

impl DiscreteDynamics for SemiImplicitEuler {
    type Workspace = EulerWorkspace;

    fn nx(&self) -> usize {
        2 * self.model.nv()
    }

    fn nu(&self) -> usize {
        self.model.nv()
    }

    fn workspace(&self) -> Result<EulerWorkspace> {
        let n = self.model.nv();
        Ok(EulerWorkspace {
            data: self.model.create_data(),
            z: vec![0.0; 3 * n],
            plus: vec![0.0; 2 * n],
            minus: vec![0.0; 2 * n],
        })
    }

    fn step(&self, ws: &mut EulerWorkspace, x: &[f64], u: &[f64], x_next: &mut [f64]) -> Result<()> {
        self.step_data(&mut ws.data, x, u, x_next)
    }

    fn semi_implicit_euler_dt(&self) -> Option<f64> {
        Some(self.dt)
    }

    /// Central finite differences of [`DiscreteDynamics::step`] with step [`FD_STEP`].
    fn derivatives(
        &self,
        ws: &mut EulerWorkspace,
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
        fx: &mut DMatrix<f64>,
        fu: &mut DMatrix<f64>,
    ) -> Result<()> {
        let (nx, nu) = (self.nx(), self.nu());
        check_jacobian_shapes(fx, fu, nx, nu)?;
        self.step_data(&mut ws.data, x, u, x_next)?;
        ws.z[..nx].copy_from_slice(x);
        ws.z[nx..].copy_from_slice(u);
        for k in 0..nx + nu {
            let z0 = ws.z[k];
            let h = FD_STEP * z0.abs().max(1.0);
            for (sign, out) in [(1.0, &mut ws.plus), (-1.0, &mut ws.minus)] {
                ws.z[k] = z0 + sign * h;
                let (xs, us) = ws.z.split_at(nx);
                self.step_data(&mut ws.data, xs, us, out)?;
            }
            ws.z[k] = z0;
            let mut col = if k < nx { fx.column_mut(k) } else { fu.column_mut(k - nx) };
            for r in 0..nx {
                col[r] = (ws.plus[r] - ws.minus[r]) / (2.0 * h);
            }
        }
        Ok(())
    }
}

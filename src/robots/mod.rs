//! The robots compiled into this build: one per `generated/<name>/` of the codegen stage
//! (compiled and registered by `build.rs`), with its dimensions, joint and frame names, and
//! safe wrappers over its generated functions: the discrete dynamics ([`RobotDynamics`], a
//! [`DiscreteDynamics`]), the gravity torques, and the position kinematics of its task frames
//! ([`RobotFrame`], a [`FrameKinematics`]). `check` compares them with the native model.
//!
//! A newly generated robot is available here by name after a rebuild, with no Rust edit:
//! ```no_run
//! let robot = hddp::robots::robot("coman")?;
//! println!("{} has {} joints", robot.name(), robot.nv());
//! # Ok::<(), hddp::Error>(())
//! ```

pub mod check;
mod ffi;

pub use ffi::{FunctionSpec, Shape, Workspace};

use crate::dynamics::{DiscreteDynamics, FrameKinematics};
use crate::error::{suggest, Error, Result};
use crate::model::{LoadOptions, Model};
use nalgebra::{DMatrix, Matrix3xX, Vector3};

/// A compiled robot: dimensions, task frames and its generated functions. A cheap handle
/// (`Copy`) on data of the build.
#[derive(Clone, Copy, Debug)]
pub struct Robot {
    spec: &'static ffi::RobotSpec,
}

/// Every robot compiled into this build, in name order.
pub fn all() -> impl Iterator<Item = Robot> {
    ffi::ROBOTS.iter().map(|spec| Robot { spec })
}

/// The compiled robot called `name`; the error lists the robots of this build.
pub fn robot(name: &str) -> Result<Robot> {
    all().find(|r| r.name() == name).ok_or_else(|| {
        let names: Vec<&str> = all().map(|r| r.name()).collect();
        let close = suggest(name, names.iter().copied());
        Error::invalid(
            "robot",
            format!(
                "no generated robot '{name}'{}; this build has: {} (generate one with scripts/codegen generate, then rebuild)",
                if close.is_empty() { String::new() } else { format!(" (did you mean {}?)", close.join(", ")) },
                if names.is_empty() { "none".to_string() } else { names.join(", ") }
            ),
        )
    })
}

impl Robot {
    /// Robot name.
    pub fn name(&self) -> &'static str {
        self.spec.name
    }

    /// Number of joints (`nq = nv = nu`).
    pub fn nv(&self) -> usize {
        self.spec.nv
    }

    /// State dimension `2 nv`.
    pub fn nx(&self) -> usize {
        2 * self.spec.nv
    }

    /// Time step of the generated discrete dynamics, s.
    pub fn dt(&self) -> f64 {
        self.spec.dt
    }

    /// Joint names in state order.
    pub fn joints(&self) -> &'static [&'static str] {
        self.spec.joints
    }

    /// Names of the task frames with generated position and Jacobian functions.
    pub fn frame_names(&self) -> impl Iterator<Item = &'static str> {
        self.spec.frames.iter().map(|f| f.name)
    }

    /// The manifest written by the codegen stage (JSON).
    pub fn manifest(&self) -> &'static str {
        self.spec.manifest
    }

    /// The native rigid-body model of the same (lumped) URDF, with the same armature, for
    /// cross-checks.
    pub fn native_model(&self) -> Result<Model> {
        let origin = format!("generated/{}/model.urdf", self.name());
        let model = Model::from_urdf_source(self.spec.model_urdf, &origin, &LoadOptions::default())?;
        if self.spec.armature.is_empty() {
            Ok(model)
        } else {
            model.with_armature(self.spec.armature)
        }
    }

    /// Reflected rotor inertia of each joint the code was generated with (`scripts/codegen
    /// generate --armature`; zeros if none), also in [`Robot::native_model`].
    pub fn armature(&self) -> Vec<f64> {
        if self.spec.armature.is_empty() {
            vec![0.0; self.nv()]
        } else {
            self.spec.armature.to_vec()
        }
    }

    /// The generated discrete dynamics, usable by the solvers.
    pub fn dynamics(&self) -> RobotDynamics {
        RobotDynamics { robot: *self }
    }

    /// The generated kinematics of task frame `name`, with its own workspaces.
    pub fn frame(&self, name: &str) -> Result<RobotFrame> {
        let spec = self.spec.frames.iter().find(|f| f.name == name).ok_or_else(|| {
            let names: Vec<&str> = self.frame_names().collect();
            Error::UnknownFrame {
                name: name.to_string(),
                hint: format!(
                    " (robot '{}' was generated with task frames: {}; add it with scripts/codegen generate --frames)",
                    self.name(),
                    names.join(", ")
                ),
            }
        })?;
        Ok(RobotFrame {
            spec,
            nq: self.nv(),
            position: spec.position.workspace()?,
            jacobian: spec.jacobian.workspace()?,
        })
    }

    /// Every generated function of this robot (for checks and listings).
    pub fn functions(&self) -> Vec<&'static FunctionSpec> {
        let mut all = vec![&self.spec.step, &self.spec.derivatives, &self.spec.curvature, &self.spec.gravity];
        for f in self.spec.frames {
            all.push(&f.position);
            all.push(&f.jacobian);
        }
        all
    }

    /// A workspace for [`Robot::gravity`].
    pub fn gravity_workspace(&self) -> Result<Workspace> {
        self.spec.gravity.workspace()
    }

    /// Gravity torques `g(q)` into `out` (length nv).
    pub fn gravity(&self, ws: &mut Workspace, q: &[f64], out: &mut [f64]) -> Result<()> {
        self.spec.gravity.call(ws, &[q], &mut [out])
    }

    /// The gravity compensation of state `x = (q, v)`: the torques that hold the robot still
    /// at `q`, the paper's initial controls. Allocates; for hot loops use [`Self::gravity`].
    pub fn gravity_compensation(&self, x: &[f64]) -> Result<Vec<f64>> {
        crate::error::check_vector("x", x, self.nx())?;
        let mut g = vec![0.0; self.nv()];
        self.gravity(&mut self.gravity_workspace()?, &x[..self.nv()], &mut g)?;
        Ok(g)
    }
}

/// The generated position kinematics of one task frame, with the work arrays of its two
/// functions (one value per thread).
#[derive(Debug)]
pub struct RobotFrame {
    spec: &'static ffi::FrameSpec,
    nq: usize,
    position: Workspace,
    jacobian: Workspace,
}

impl FrameKinematics for RobotFrame {
    fn frame_name(&self) -> &str {
        self.spec.name
    }

    fn nq(&self) -> usize {
        self.nq
    }

    /// The generated `<robot>_<frame>_position`.
    fn position(&mut self, q: &[f64]) -> Result<Vector3<f64>> {
        let mut h = Vector3::zeros();
        self.spec.position.call(&mut self.position, &[q], &mut [h.as_mut_slice()])?;
        Ok(h)
    }

    /// The generated `<robot>_<frame>_jacobian`.
    fn position_jacobian(&mut self, q: &[f64], jacobian: &mut Matrix3xX<f64>) -> Result<Vector3<f64>> {
        let mut h = Vector3::zeros();
        self.spec.jacobian.call(&mut self.jacobian, &[q], &mut [h.as_mut_slice(), jacobian.as_mut_slice()])?;
        Ok(h)
    }
}

/// The generated `x' = f(x, u)` and its Jacobians as a [`DiscreteDynamics`].
#[derive(Clone, Copy, Debug)]
pub struct RobotDynamics {
    robot: Robot,
}

/// Workspace of [`RobotDynamics`].
#[derive(Debug)]
pub struct DynamicsWorkspace {
    step: Workspace,
    derivatives: Workspace,
    curvature: Workspace,
    /// The curvature's `a`, `y` (nv each), `K` over `(q, v)` (2 nv x 2 nv), `K_aq` and
    /// `K_qa [A_q A_v M^-1]` (nv x 3 nv).
    accel: Vec<f64>,
    y: Vec<f64>,
    k: DMatrix<f64>,
    k_aq: DMatrix<f64>,
    g: DMatrix<f64>,
}

impl RobotDynamics {
    /// The robot these dynamics belong to.
    pub fn robot(&self) -> Robot {
        self.robot
    }
}

impl DiscreteDynamics for RobotDynamics {
    type Workspace = DynamicsWorkspace;

    fn nx(&self) -> usize {
        self.robot.nx()
    }

    fn nu(&self) -> usize {
        self.robot.nv()
    }

    /// Fails if the compiled code does not match its manifest.
    fn workspace(&self) -> Result<DynamicsWorkspace> {
        let n = self.robot.nv();
        Ok(DynamicsWorkspace {
            step: self.robot.spec.step.workspace()?,
            derivatives: self.robot.spec.derivatives.workspace()?,
            curvature: self.robot.spec.curvature.workspace()?,
            accel: vec![0.0; n],
            y: vec![0.0; n],
            k: DMatrix::zeros(2 * n, 2 * n),
            k_aq: DMatrix::zeros(n, n),
            g: DMatrix::zeros(n, 3 * n),
        })
    }

    fn step(&self, ws: &mut DynamicsWorkspace, x: &[f64], u: &[f64], x_next: &mut [f64]) -> Result<()> {
        self.robot.spec.step.call(&mut ws.step, &[x, u], &mut [x_next])
    }

    /// The generated step is semi-implicit Euler (codegen's `euler_jacobians`).
    fn semi_implicit_euler_dt(&self) -> Option<f64> {
        Some(self.robot.dt())
    }

    fn derivatives(
        &self,
        ws: &mut DynamicsWorkspace,
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
        fx: &mut DMatrix<f64>,
        fu: &mut DMatrix<f64>,
    ) -> Result<()> {
        crate::dynamics::check_jacobian_shapes(fx, fu, self.nx(), self.nu())?;
        self.robot.spec.derivatives.call(
            &mut ws.derivatives,
            &[x, u],
            &mut [x_next, fx.as_mut_slice(), fu.as_mut_slice()],
        )
    }

    /// Exact, from the generated RNEA Hessian (codegen's `derivatives.rnea_hessian`): with
    /// `c = dt w_q + w_v`, `y = M^-1 c`, `K` the Hessian of `y . RNEA(q, v, a)` over
    /// `p = (q, v, a)` and `D = dp/dz = [I 0 0; 0 I 0; A_q A_v M^-1]` (`A = da/d(q, v)`, read
    /// off `fx` and `fu`: `fx = [.; dt A_q, I + dt A_v]`, `fu = [.; dt M^-1]`), the Hessian is
    /// `-dt D^T K D`; `K_aa = K_va = 0`, so with `G = K_qa [A_q A_v M^-1]` its blocks are
    /// `qq: K_qq + G_q + G_q^T`, `qv: K_qv + G_v`, `qu: G_u`, `vv: K_vv`, `vu = uu = 0`.
    fn curvature(
        &self,
        ws: &mut DynamicsWorkspace,
        x: &[f64],
        u: &[f64],
        x_next: &[f64],
        fx: &DMatrix<f64>,
        fu: &DMatrix<f64>,
        w: &[f64],
        hessian: &mut DMatrix<f64>,
    ) -> Result<bool> {
        let (n, nx) = (self.nu(), self.nx());
        crate::dynamics::check_jacobian_shapes(fx, fu, nx, n)?;
        crate::error::check_vector("x", x, nx)?;
        crate::error::check_vector("u", u, n)?;
        crate::error::check_vector("x_next", x_next, nx)?;
        crate::error::check_vector("w", w, nx)?;
        if hessian.shape() != (nx + n, nx + n) {
            return Err(crate::error::Error::invalid(
                "curvature buffer",
                format!("it is {:?}; it must be {}x{}", hessian.shape(), nx + n, nx + n),
            ));
        }
        let dt = self.robot.dt();
        let (q, v) = x.split_at(n);
        for j in 0..n {
            ws.accel[j] = (x_next[n + j] - v[j]) / dt;
        }
        // y = M^-1 c with c = dt w_q + w_v and M^-1 = fu_v / dt.
        for r in 0..n {
            ws.y[r] = (0..n).map(|j| fu[(n + r, j)] * (dt * w[j] + w[n + j])).sum::<f64>() / dt;
        }
        let DynamicsWorkspace { curvature, accel, y, k, k_aq, g, .. } = ws;
        self.robot.spec.curvature.call(curvature, &[q, v, accel, y], &mut [k.as_mut_slice(), k_aq.as_mut_slice()])?;
        // G = K_aq^T [fx_v, fu_v] / dt - [0, K_aq^T / dt, 0]: K_qa A_q, K_qa A_v, K_qa M^-1.
        for col in 0..3 * n {
            for r in 0..n {
                let mut sum = 0.0;
                for j in 0..n {
                    let d = if col < nx { fx[(n + j, col)] } else { fu[(n + j, col - nx)] };
                    sum += k_aq[(j, r)] * d;
                }
                if (n..nx).contains(&col) {
                    sum -= k_aq[(col - n, r)];
                }
                g[(r, col)] = sum / dt;
            }
        }
        hessian.fill(0.0);
        let s = -dt;
        for c in 0..nx {
            for r in 0..nx {
                let mut h = k[(r, c)];
                if r < n && c < n {
                    h += g[(r, c)] + g[(c, r)];
                } else if r < n {
                    h += g[(r, c)];
                } else if c < n {
                    h += g[(c, r)];
                }
                hessian[(r, c)] = s * h;
            }
        }
        for j in 0..n {
            for r in 0..n {
                let h = s * g[(r, nx + j)];
                hessian[(r, nx + j)] = h;
                hessian[(nx + j, r)] = h;
            }
        }
        Ok(true)
    }
}

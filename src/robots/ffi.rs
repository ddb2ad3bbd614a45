//! The crate's only `unsafe` code: calls into the CasADi-generated C of `generated/`.
//!
//! Every call goes through [`FunctionSpec::call`], which checks the number and length of the
//! arguments against the function's manifest shapes, and a [`Workspace`] that was sized by the
//! same function, before handing raw pointers to C. Work arrays belong to the caller, so
//! evaluation is thread-safe (one workspace per thread).

use crate::error::{Error, Result};

type EvalFn = unsafe extern "C" fn(*const *const f64, *const *mut f64, *mut i64, *mut f64, i32) -> i32;
type WorkFn = unsafe extern "C" fn(*mut i64, *mut i64, *mut i64, *mut i64) -> i32;
type SparsityFn = unsafe extern "C" fn(i64) -> *const i64;

/// Shape of a dense function argument (column-major when a matrix).
#[derive(Debug)]
pub struct Shape {
    /// Argument name in the manifest.
    pub name: &'static str,
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
}

/// One generated C function and its manifest shapes.
pub struct FunctionSpec {
    /// C symbol.
    pub symbol: &'static str,
    eval: EvalFn,
    /// The same C compiled for AVX2 (x86-64 with a GCC-like compiler; `build.rs`), which gives
    /// the same results bit for bit: used on CPUs that have AVX2.
    eval_avx2: Option<EvalFn>,
    work: WorkFn,
    sparsity_in: SparsityFn,
    sparsity_out: SparsityFn,
    /// Inputs, in call order.
    pub inputs: &'static [Shape],
    /// Outputs, in call order.
    pub outputs: &'static [Shape],
}

impl std::fmt::Debug for FunctionSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FunctionSpec").field("symbol", &self.symbol).finish_non_exhaustive()
    }
}

/// A task frame of a generated robot and its two functions.
#[derive(Debug)]
pub struct FrameSpec {
    /// Frame name.
    pub name: &'static str,
    /// `h(q)`: the frame origin in the world, `(q) -> (h[3])`.
    pub position: FunctionSpec,
    /// `(q) -> (h[3], J[3 x nv])`, `J = dh/dq`.
    pub jacobian: FunctionSpec,
}

/// Everything `build.rs` knows about one generated robot.
#[derive(Debug)]
pub struct RobotSpec {
    /// Robot name (folder under `generated/`).
    pub name: &'static str,
    /// Number of joints.
    pub nv: usize,
    /// Time step of the discrete dynamics, s.
    pub dt: f64,
    /// Reflected rotor inertia of each joint (the manifest's `armature`); empty: none.
    pub armature: &'static [f64],
    /// Joint names in state order.
    pub joints: &'static [&'static str],
    /// Task frames.
    pub frames: &'static [FrameSpec],
    /// `x' = f(x, u)`.
    pub step: FunctionSpec,
    /// `(x', fx, fu)`.
    pub derivatives: FunctionSpec,
    /// `(q, v, a, y) -> (h, h_aq)`: RNEA's second derivatives weighted by `y`, from which
    /// [`crate::DiscreteDynamics::curvature`] assembles the step's (codegen's `rnea_hessian`).
    pub curvature: FunctionSpec,
    /// Gravity torques `g(q)`.
    pub gravity: FunctionSpec,
    /// The lumped model the code was generated from (for the native model).
    pub model_urdf: &'static str,
    /// The manifest, as written by the codegen stage.
    pub manifest: &'static str,
}

include!(concat!(env!("OUT_DIR"), "/generated_robots.rs"));

/// Whether the CPU has AVX2.
fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Scratch memory of one generated function, for one caller.
#[derive(Debug)]
pub struct Workspace {
    owner: &'static str,
    eval: EvalFn,
    arg: Vec<*const f64>,
    res: Vec<*mut f64>,
    iw: Vec<i64>,
    w: Vec<f64>,
}

// SAFETY: the pointer arrays are scratch: filled from borrowed slices at the start of each
// `call` and not dereferenced after it returns, so moving a workspace between threads is sound.
unsafe impl Send for Workspace {}

impl FunctionSpec {
    /// A workspace sized for this function, after checking that the compiled function's
    /// arguments are dense and match the manifest. Calls through it run the AVX2 build of
    /// the function where the CPU has AVX2 (the same results, faster), else the portable one.
    pub fn workspace(&'static self) -> Result<Workspace> {
        self.workspace_for(self.avx2().unwrap_or(self.eval))
    }

    /// The AVX2 build, where it was compiled and the CPU has AVX2.
    fn avx2(&self) -> Option<EvalFn> {
        self.eval_avx2.filter(|_| has_avx2())
    }

    /// A workspace whose calls always run the portable build of the function: for checking
    /// the AVX2 build against it.
    pub fn portable_workspace(&'static self) -> Result<Workspace> {
        self.workspace_for(self.eval)
    }

    /// Whether [`FunctionSpec::workspace`] calls a build of the function other than the
    /// portable one on this CPU.
    pub fn runs_avx2(&self) -> bool {
        self.avx2().is_some()
    }

    fn workspace_for(&'static self, eval: EvalFn) -> Result<Workspace> {
        let (mut n_arg, mut n_res, mut n_iw, mut n_w) = (0i64, 0i64, 0i64, 0i64);
        // SAFETY: the work function only writes the four sizes.
        let rc = unsafe { (self.work)(&mut n_arg, &mut n_res, &mut n_iw, &mut n_w) };
        if rc != 0 || n_arg < self.inputs.len() as i64 || n_res < self.outputs.len() as i64 || n_iw < 0 || n_w < 0 {
            return Err(self.mismatch("its work sizes are invalid"));
        }
        for (k, shape) in self.inputs.iter().enumerate() {
            self.check_dense(self.sparsity_in, k, shape)?;
        }
        for (k, shape) in self.outputs.iter().enumerate() {
            self.check_dense(self.sparsity_out, k, shape)?;
        }
        Ok(Workspace {
            owner: self.symbol,
            eval,
            arg: vec![std::ptr::null(); n_arg as usize],
            res: vec![std::ptr::null_mut(); n_res as usize],
            iw: vec![0; n_iw as usize],
            w: vec![0.0; n_w as usize],
        })
    }

    fn check_dense(&self, sparsity: SparsityFn, k: usize, shape: &Shape) -> Result<()> {
        // SAFETY: CasADi returns a static pattern `[rows, cols, 1]` when dense, else the
        // compressed-column `[rows, cols, colind[cols + 1], row[nnz]]` (colind[0] = 0).
        let dense = unsafe {
            let p = sparsity(k as i64);
            if p.is_null() {
                false
            } else {
                let (rows, cols) = (*p, *p.add(1));
                let full = *p.add(2) == 1 || *p.add(2 + cols as usize) == rows * cols;
                rows == shape.rows as i64 && cols == shape.cols as i64 && full
            }
        };
        if dense {
            Ok(())
        } else {
            Err(self.mismatch(&format!("argument '{}' is not dense {}x{}", shape.name, shape.rows, shape.cols)))
        }
    }

    fn mismatch(&self, what: &str) -> Error {
        Error::invalid(
            "generated code",
            format!(
                "function {}: {what}, unlike its manifest; regenerate the robot with scripts/codegen generate",
                self.symbol
            ),
        )
    }

    /// Evaluates the function: `inputs` and `outputs` in manifest order, each of length
    /// `rows * cols` (column-major). Inputs must be finite.
    pub fn call(&self, ws: &mut Workspace, inputs: &[&[f64]], outputs: &mut [&mut [f64]]) -> Result<()> {
        if !std::ptr::eq(ws.owner, self.symbol) {
            return Err(Error::invalid("workspace", format!("made for {}, used for {}", ws.owner, self.symbol)));
        }
        if inputs.len() != self.inputs.len() || outputs.len() != self.outputs.len() {
            return Err(Error::invalid(
                self.symbol,
                format!(
                    "takes {} inputs and {} outputs, got {} and {}",
                    self.inputs.len(),
                    self.outputs.len(),
                    inputs.len(),
                    outputs.len()
                ),
            ));
        }
        for (shape, x) in self.inputs.iter().zip(inputs) {
            crate::error::check_vector(shape.name, x, shape.rows * shape.cols)?;
        }
        for (shape, y) in self.outputs.iter().zip(outputs.iter()) {
            if y.len() != shape.rows * shape.cols {
                return Err(Error::Dimension {
                    what: shape.name.to_string(),
                    expected: shape.rows * shape.cols,
                    got: y.len(),
                });
            }
        }
        for (slot, x) in ws.arg.iter_mut().zip(inputs) {
            *slot = x.as_ptr();
        }
        for (slot, y) in ws.res.iter_mut().zip(outputs.iter_mut()) {
            *slot = y.as_mut_ptr();
        }
        // SAFETY: `ws` was sized by this function's work routine (owner checked above) and calls
        // one of its two builds, which share that routine; every argument pointer refers to a
        // live slice of the manifest's (dense) length.
        let rc = unsafe { (ws.eval)(ws.arg.as_ptr(), ws.res.as_ptr(), ws.iw.as_mut_ptr(), ws.w.as_mut_ptr(), 0) };
        ws.arg.fill(std::ptr::null());
        ws.res.fill(std::ptr::null_mut());
        if rc != 0 {
            return Err(Error::Numerical {
                what: self.symbol.to_string(),
                message: format!("generated code returned {rc}"),
            });
        }
        Ok(())
    }
}

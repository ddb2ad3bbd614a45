//! A linear (affine) discrete-time system `x' = A x + B u + c`: for tests, linearised models
//! and users' own plants.

use super::discrete::{check_jacobian_shapes, DiscreteDynamics};
use crate::error::{check_vector, Error, Result};
use nalgebra::{DMatrix, DVector};

/// `x' = A x + B u + c`.
#[derive(Clone, Debug)]
pub struct LinearSystem {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DVector<f64>,
}

impl LinearSystem {
    /// The system with matrices `a` (nx x nx), `b` (nx x nu) and offset `c` (nx).
    pub fn new(a: DMatrix<f64>, b: DMatrix<f64>, c: DVector<f64>) -> Result<Self> {
        let nx = a.nrows();
        if a.ncols() != nx || b.nrows() != nx || c.len() != nx {
            return Err(Error::invalid(
                "linear system",
                format!(
                    "A is {:?}, B {:?}, c {}; need A nx x nx, B nx x nu, c of length nx",
                    a.shape(),
                    b.shape(),
                    c.len()
                ),
            ));
        }
        for (what, m) in [("A", a.as_slice()), ("B", b.as_slice()), ("c", c.as_slice())] {
            crate::error::check_finite(what, m)?;
        }
        Ok(LinearSystem { a, b, c })
    }

    /// Semi-implicit Euler of `M qdd = u` (a robot without gravity or Coriolis terms) with step
    /// `dt`: `v' = v + dt M^-1 u`, `q' = q + dt v'`.
    pub fn double_integrator(mass_inverse: &DMatrix<f64>, dt: f64) -> Result<Self> {
        let n = mass_inverse.nrows();
        let mut a = DMatrix::identity(2 * n, 2 * n);
        a.view_mut((0, n), (n, n)).fill_diagonal(dt);
        let mut b = DMatrix::zeros(2 * n, n);
        b.view_mut((0, 0), (n, n)).copy_from(&(mass_inverse * (dt * dt)));
        b.view_mut((n, 0), (n, n)).copy_from(&(mass_inverse * dt));
        Self::new(a, b, DVector::zeros(2 * n))
    }

    /// `A`.
    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }

    /// `B`.
    pub fn b(&self) -> &DMatrix<f64> {
        &self.b
    }

    /// `c`.
    pub fn c(&self) -> &DVector<f64> {
        &self.c
    }
}

impl DiscreteDynamics for LinearSystem {
    type Workspace = ();

    fn nx(&self) -> usize {
        self.a.nrows()
    }

    fn nu(&self) -> usize {
        self.b.ncols()
    }

    fn workspace(&self) -> Result<()> {
        Ok(())
    }

    fn step(&self, _ws: &mut (), x: &[f64], u: &[f64], x_next: &mut [f64]) -> Result<()> {
        check_vector("x", x, self.nx())?;
        check_vector("u", u, self.nu())?;
        if x_next.len() != self.nx() {
            return Err(Error::Dimension { what: "x_next".into(), expected: self.nx(), got: x_next.len() });
        }
        for (r, out) in x_next.iter_mut().enumerate() {
            let ax: f64 = (0..x.len()).map(|c| self.a[(r, c)] * x[c]).sum();
            let bu: f64 = (0..u.len()).map(|c| self.b[(r, c)] * u[c]).sum();
            *out = ax + bu + self.c[r];
        }
        Ok(())
    }

    fn derivatives(
        &self,
        ws: &mut (),
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
        fx: &mut DMatrix<f64>,
        fu: &mut DMatrix<f64>,
    ) -> Result<()> {
        check_jacobian_shapes(fx, fu, self.nx(), self.nu())?;
        self.step(ws, x, u, x_next)?;
        fx.copy_from(&self.a);
        fu.copy_from(&self.b);
        Ok(())
    }
}

//! A linear least-squares task `phi = w |C x + D u - r|^2`: the building block of
//! linear-quadratic test problems, and of user tasks that are linear in the state.

use super::{check_weight, Quadratic, Task, Timing};
use crate::error::{check_vector, Error, Result};
use nalgebra::{DMatrix, DVector, DVectorView};

/// `phi(x, u) = w |C x + D u - r|^2` (for a final cost, `D` is ignored).
#[derive(Clone, Debug)]
pub struct LinearResidual {
    name: String,
    timing: Timing,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
    r: DVector<f64>,
    weight: f64,
    res: DVector<f64>,
}

impl LinearResidual {
    /// The task; `c` is rows x nx, `d` rows x nu, `r` has `rows` entries.
    pub fn new(
        name: impl Into<String>,
        timing: Timing,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
        r: DVector<f64>,
        weight: f64,
    ) -> Result<Self> {
        check_weight("residual weight", weight)?;
        if c.nrows() != r.len() || d.nrows() != r.len() {
            return Err(Error::invalid(
                "linear residual",
                format!("C has {} rows, D {}, r {}; they must agree", c.nrows(), d.nrows(), r.len()),
            ));
        }
        let res = DVector::zeros(r.len());
        Ok(LinearResidual { name: name.into(), timing, c, d, r, weight, res })
    }

    fn residual(&mut self, x: &[f64], u: Option<&[f64]>) -> Result<()> {
        check_vector("x", x, self.c.ncols())?;
        self.res.copy_from(&self.r);
        self.res.neg_mut();
        self.res.gemv(1.0, &self.c, &DVectorView::from_slice(x, x.len()), 1.0);
        if let Some(u) = u {
            check_vector("u", u, self.d.ncols())?;
            self.res.gemv(1.0, &self.d, &DVectorView::from_slice(u, u.len()), 1.0);
        }
        Ok(())
    }

    fn add(&mut self, x: &[f64], u: Option<&[f64]>, scale: f64, out: &mut Quadratic) -> Result<()> {
        self.residual(x, u)?;
        out.add_gauss_newton(2.0 * scale * self.weight, &self.res, &self.c, u.is_some().then_some(&self.d));
        Ok(())
    }
}

impl Task for LinearResidual {
    fn name(&self) -> &str {
        &self.name
    }

    fn timing(&self) -> Timing {
        self.timing
    }

    fn running_cost(&mut self, _i: usize, x: &[f64], u: &[f64]) -> Result<f64> {
        self.residual(x, Some(u))?;
        Ok(self.weight * self.res.norm_squared())
    }

    fn add_running_derivatives(
        &mut self,
        _i: usize,
        x: &[f64],
        u: &[f64],
        scale: f64,
        out: &mut Quadratic,
    ) -> Result<()> {
        self.add(x, Some(u), scale, out)
    }

    fn final_cost(&mut self, x: &[f64]) -> Result<f64> {
        self.residual(x, None)?;
        Ok(self.weight * self.res.norm_squared())
    }

    fn add_final_derivatives(&mut self, x: &[f64], scale: f64, out: &mut Quadratic) -> Result<()> {
        self.add(x, None, scale, out)
    }

    /// A final task's residual `sqrt(w) (C x - r)` (its cost `|r|^2`), for the solver's uses of
    /// final least-squares tasks; none for a running task.
    fn final_residual_len(&self) -> usize {
        if self.timing.final_() {
            self.r.len()
        } else {
            0
        }
    }

    fn final_residual(&mut self, x: &[f64], r: &mut DVector<f64>, jx: &mut DMatrix<f64>) -> Result<()> {
        self.residual(x, None)?;
        let s = self.weight.sqrt();
        r.copy_from(&self.res);
        *r *= s;
        jx.copy_from(&self.c);
        *jx *= s;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_final_linear_residual_squares_to_its_cost() {
        let c = DMatrix::from_row_slice(2, 3, &[1.0, -2.0, 0.5, 0.0, 3.0, 1.0]);
        let r0 = DVector::from_vec(vec![0.3, -0.7]);
        let mut task =
            LinearResidual::new("l", Timing::Final, c.clone(), DMatrix::zeros(2, 1), r0.clone(), 4.0).unwrap();
        assert_eq!(task.final_residual_len(), 2);
        let x = [0.2, -0.1, 0.9];
        let (mut r, mut jx) = (DVector::zeros(2), DMatrix::zeros(2, 3));
        task.final_residual(&x, &mut r, &mut jx).unwrap();
        let cost = task.final_cost(&x).unwrap();
        assert!((r.norm_squared() - cost).abs() <= 1e-14 * cost, "{} against {cost}", r.norm_squared());
        let expected = (&c * DVector::from_column_slice(&x) - &r0) * 2.0;
        assert!((&r - &expected).amax() <= 1e-15 && (&jx - &c * 2.0).amax() == 0.0, "{r} {jx}");
        let running = LinearResidual::new("l", Timing::Running, c, DMatrix::zeros(2, 1), r0, 1.0).unwrap();
        assert_eq!(running.final_residual_len(), 0, "a running task has no final residual");
    }
}

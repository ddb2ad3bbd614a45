//! Joint-space posture: `phi(x) = sum_j w_j (x_j - x_ref_j)^2` over chosen state coordinates.

use super::{Quadratic, Timing};
use crate::error::{check_vector, Error, Result};

/// Squared joint-space error of the state `x = (q, v)` to a reference, with one weight per
/// coordinate (zero to ignore one): a posture task on `q`, or, with weights on `v` only, a
/// "come to rest" task at the end of the horizon.
#[derive(Clone, Debug)]
pub struct StatePosture {
    name: String,
    timing: Timing,
    reference: Vec<f64>,
    weights: Vec<f64>,
}

impl StatePosture {
    /// A posture task; `reference` and `weights` have the state's length, weights `>= 0`.
    pub fn new(name: impl Into<String>, timing: Timing, reference: Vec<f64>, weights: Vec<f64>) -> Result<Self> {
        check_vector("posture reference", &reference, reference.len())?;
        check_vector("posture weights", &weights, reference.len())?;
        if let Some(j) = weights.iter().position(|w| *w < 0.0) {
            return Err(Error::invalid(
                "posture weights",
                format!("weights[{j}] = {}; weights must be >= 0", weights[j]),
            ));
        }
        if weights.iter().all(|w| *w == 0.0) {
            return Err(Error::invalid("posture weights", "all zero; give at least one positive weight"));
        }
        Ok(StatePosture { name: name.into(), timing, reference, weights })
    }

    /// Final velocity task: `w |v_N|^2` for a state of `nv` positions and `nv` velocities.
    pub fn final_velocity(nv: usize, weight: f64) -> Result<Self> {
        super::check_weight("final velocity weight", weight)?;
        let weights = (0..2 * nv).map(|k| if k < nv { 0.0 } else { weight }).collect();
        Self::new("final velocity", Timing::Final, vec![0.0; 2 * nv], weights)
    }

    /// Moves the task to a new `reference` with new `weights` (each of the state's length, the
    /// weights `>= 0`) without allocating.
    pub(crate) fn set_reference(&mut self, reference: &[f64], weights: &[f64]) {
        self.reference.copy_from_slice(reference);
        self.weights.copy_from_slice(weights);
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64> {
        check_vector("x", x, self.reference.len())?;
        Ok(x.iter().zip(&self.reference).zip(&self.weights).map(|((a, b), w)| w * (a - b) * (a - b)).sum())
    }

    fn add(&mut self, _step: Option<usize>, x: &[f64], scale: f64, out: &mut Quadratic) -> Result<()> {
        check_vector("x", x, self.reference.len())?;
        for (k, ((a, b), w)) in x.iter().zip(&self.reference).zip(&self.weights).enumerate() {
            out.x[k] += 2.0 * scale * w * (a - b);
            out.xx[(k, k)] += 2.0 * scale * w;
        }
        Ok(())
    }

    fn residual_len(&self) -> usize {
        self.reference.len()
    }

    /// `r_j = sqrt(w_j) (x_j - x_ref_j)`, so that the cost is `|r|^2`, and `dr/dx` (diagonal).
    fn residual(&mut self, x: &[f64], r: &mut nalgebra::DVector<f64>, jx: &mut nalgebra::DMatrix<f64>) -> Result<()> {
        check_vector("x", x, self.reference.len())?;
        jx.fill(0.0);
        for (k, ((a, b), w)) in x.iter().zip(&self.reference).zip(&self.weights).enumerate() {
            let s = w.sqrt();
            r[k] = s * (a - b);
            jx[(k, k)] = s;
        }
        Ok(())
    }
}

super::state_task!(StatePosture, residual);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::Task;
    use nalgebra::{DMatrix, DVector};

    #[test]
    fn the_posture_residual_squares_to_its_cost_and_its_jacobian_is_the_weights_roots() {
        let mut task = StatePosture::new("p", Timing::Final, vec![0.25, -0.5, 0.5], vec![4.0, 0.0, 9.0]).unwrap();
        let x = [0.75, 5.0, -0.5];
        let (mut r, mut jx) = (DVector::zeros(3), DMatrix::zeros(3, 3));
        assert_eq!(task.final_residual_len(), 3);
        task.final_residual(&x, &mut r, &mut jx).unwrap();
        assert_eq!(r.as_slice(), &[1.0, 0.0, -3.0]);
        assert_eq!(r.norm_squared(), task.final_cost(&x).unwrap());
        assert_eq!(jx, DMatrix::from_diagonal(&DVector::from_vec(vec![2.0, 0.0, 3.0])));
    }
}

//! Effort: `phi(x, u) = w |u - u_ref|^2` at every step.

use super::{check_weight, Quadratic, Task, Timing};
use crate::error::{check_vector, Result};

/// Squared torques (N^2 m^2), optionally about a reference `u_ref` such as the gravity
/// compensation of the initial posture. A running cost; the paper puts it at the bottom of
/// every hierarchy to remove the remaining redundancy.
#[derive(Clone, Debug)]
pub struct Effort {
    weight: f64,
    reference: Vec<f64>,
}

impl Effort {
    /// `w |u|^2` for `nu` controls.
    pub fn new(nu: usize, weight: f64) -> Result<Self> {
        check_weight("effort weight", weight)?;
        Ok(Effort { weight, reference: vec![0.0; nu] })
    }

    /// `w |u - u_ref|^2`.
    pub fn about(reference: Vec<f64>, weight: f64) -> Result<Self> {
        check_weight("effort weight", weight)?;
        check_vector("effort reference", &reference, reference.len())?;
        Ok(Effort { weight, reference })
    }
}

impl Task for Effort {
    fn name(&self) -> &str {
        "effort"
    }

    fn timing(&self) -> Timing {
        Timing::Running
    }

    fn running_cost(&mut self, _i: usize, _x: &[f64], u: &[f64]) -> Result<f64> {
        check_vector("u", u, self.reference.len())?;
        Ok(self.weight * u.iter().zip(&self.reference).map(|(a, b)| (a - b) * (a - b)).sum::<f64>())
    }

    fn add_running_derivatives(
        &mut self,
        _i: usize,
        _x: &[f64],
        u: &[f64],
        scale: f64,
        out: &mut Quadratic,
    ) -> Result<()> {
        check_vector("u", u, self.reference.len())?;
        let s = 2.0 * self.weight * scale;
        for (k, (a, b)) in u.iter().zip(&self.reference).enumerate() {
            out.u[k] += s * (a - b);
            out.uu[(k, k)] += s;
        }
        Ok(())
    }
}

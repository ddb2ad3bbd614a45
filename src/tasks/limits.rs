//! Joint limits as a task: `phi(x) = w sum_j (h_j(x_j))^2` with the hinge
//! `h(s) = max(0, s - (upper - margin)) + min(0, s - (lower + margin))`, over the positions
//! and, optionally, the velocities of the joints that have limits.
//!
//! The cost is zero inside the limits (less `margin`) and grows quadratically outside, so it
//! is C1: its gradient `2 w h` is continuous, and its Hessian `2 w [outside]` is exact wherever
//! it is defined; the model takes that curvature already within [`HOLD_ZONE`] of a bound. At the top of a hierarchy it is a constraint that holds
//! to `tol_abs` and costs the tasks below nothing while no limit is reached; the choice and
//! its mathematics are in `docs/hddp-derivation.md`, section 2.7.

use super::{check_weight, Quadratic, Timing};
use crate::error::{check_vector, Error, Result};
use crate::model::Model;

/// Width of the band inside each bound where the task's model already has its curvature
/// (rad or rad/s), though its cost and gradient are still zero there: a coordinate in the band
/// is in the task's range, so the tasks below cannot push it out of its limits in one step.
/// Without it, a coordinate just inside a bound is free for them, every step of theirs pushes
/// it out, the task's cost meets its tolerance, and the line search cuts their steps to 2^-8
/// (Test 1 with the task on top: the first reach at 0.27 m^2 after 300 iterations, against
/// 4e-10 after 60 with the band).
///
/// The hold is one-sided where the solver says which way the tasks below push
/// ([`crate::tasks::Task::set_push`]): a coordinate in the band that they would move inwards
/// is free. Held both ways, a joint that reached its band stayed there: the physical Test 2
/// ended at an effort of 0.676 against its reference's 0.4196, and with the reference's own
/// final posture as a target at 0.5605, from where IPOPT's cascade went on to 0.4196.
pub const HOLD_ZONE: f64 = 0.01;

/// Hinge penalty of the joints' position (and optionally velocity) limits.
#[derive(Clone, Debug)]
pub struct JointLimits {
    name: String,
    timing: Timing,
    weight: f64,
    /// Per state coordinate `(q, v)`: the bounds the hinge starts at (infinite: none).
    lower: Vec<f64>,
    upper: Vec<f64>,
    /// The push of the tasks below ([`Task::set_push`]): per running step, `nx` entries each (sized
    /// to the horizon by [`Task::clear_push`], grown by a push beyond it), and at the final
    /// state; 0: hold both ways.
    running_push: Vec<f64>,
    final_push: Vec<f64>,
}

impl JointLimits {
    /// The hinge of the bounds `lower <= x <= upper` on the state (`-inf`/`inf` where a
    /// coordinate is free), applied where `timing` says.
    pub fn new(timing: Timing, weight: f64, lower: Vec<f64>, upper: Vec<f64>) -> Result<Self> {
        check_weight("joint limits weight", weight)?;
        if lower.len() != upper.len() {
            return Err(Error::Dimension {
                what: "joint limits upper".into(),
                expected: lower.len(),
                got: upper.len(),
            });
        }
        for (j, (&l, &u)) in lower.iter().zip(&upper).enumerate() {
            if l.is_nan() || u.is_nan() || l > u {
                return Err(Error::invalid(
                    format!("joint limits of state coordinate {j}"),
                    format!("[{l}, {u}]; give lower <= upper (infinite for none)"),
                ));
            }
        }
        if lower.iter().chain(&upper).all(|b| b.is_infinite()) {
            return Err(Error::invalid("joint limits", "no coordinate has a finite limit"));
        }
        let final_push = vec![0.0; lower.len()];
        Ok(JointLimits {
            name: "joint limits".into(),
            timing,
            weight,
            lower,
            upper,
            running_push: Vec::new(),
            final_push,
        })
    }

    /// The URDF limits of `model`'s joints: positions, and velocities (`|v_j| <= velocity_j`)
    /// when `velocity`, each moved inwards by `margin` (rad, rad/s).
    pub fn from_model(model: &Model, timing: Timing, weight: f64, velocity: bool, margin: f64) -> Result<Self> {
        if !(margin >= 0.0 && margin.is_finite()) {
            return Err(Error::invalid("joint limits margin", format!("{margin}; must be finite and >= 0")));
        }
        let nv = model.nv();
        let (mut lower, mut upper) = (vec![f64::NEG_INFINITY; 2 * nv], vec![f64::INFINITY; 2 * nv]);
        for (j, joint) in model.joints().iter().enumerate() {
            let l = &joint.limits;
            if l.lower.is_finite() && l.upper.is_finite() {
                let m = margin.min(0.5 * (l.upper - l.lower));
                lower[j] = l.lower + m;
                upper[j] = l.upper - m;
            }
            if velocity && l.velocity.is_finite() && l.velocity > 0.0 {
                let m = margin.min(l.velocity);
                lower[nv + j] = -(l.velocity - m);
                upper[nv + j] = l.velocity - m;
            }
        }
        Self::new(timing, weight, lower, upper)
    }

    /// How many of `states` have each state coordinate within `band` of one of its bounds or
    /// beyond it (0 for a coordinate without bounds): where the limits are active along a
    /// trajectory (with `band` = [`HOLD_ZONE`], where the task holds the coordinate).
    pub fn near_bound_counts<S: AsRef<[f64]>>(&self, states: &[S], band: f64) -> Vec<usize> {
        let mut counts = vec![0; self.lower.len()];
        for x in states {
            for (k, (&s, c)) in x.as_ref().iter().zip(counts.iter_mut()).enumerate() {
                *c += usize::from(self.in_band(k, s, band));
            }
        }
        counts
    }

    /// How many state coordinates have a finite bound.
    pub fn bounded_coordinates(&self) -> usize {
        self.lower.iter().zip(&self.upper).filter(|(l, u)| l.is_finite() || u.is_finite()).count()
    }

    /// The farthest any coordinate of `states` lies outside its bounds (0 if none does).
    pub fn largest_violation<S: AsRef<[f64]>>(&self, states: &[S]) -> f64 {
        states
            .iter()
            .flat_map(|x| x.as_ref().iter().enumerate().map(|(k, &s)| self.hinge(k, s).abs()))
            .fold(0.0, f64::max)
    }

    /// Whether coordinate `k` at `s` is within `band` of one of its bounds, or beyond it.
    fn in_band(&self, k: usize, s: f64, band: f64) -> bool {
        s > self.upper[k] - band || s < self.lower[k] + band
    }

    /// How far `s` is outside `[lower, upper]` (signed), 0 inside.
    fn hinge(&self, k: usize, s: f64) -> f64 {
        (s - self.upper[k]).max(0.0) + (s - self.lower[k]).min(0.0)
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64> {
        check_vector("x", x, self.lower.len())?;
        Ok(self.weight * x.iter().enumerate().map(|(k, &s)| self.hinge(k, s).powi(2)).sum::<f64>())
    }

    /// Whether coordinate `k` at `s` is freed by `push`: inside its bounds, in the band of one,
    /// and pushed inwards (the tasks below would move it away from the nearer bound).
    fn freed(&self, k: usize, s: f64, push: &[f64]) -> bool {
        let p = push.get(k).copied().unwrap_or(0.0);
        let inwards = if s > self.upper[k] - HOLD_ZONE { p < 0.0 } else { p > 0.0 };
        self.hinge(k, s) == 0.0 && self.in_band(k, s, HOLD_ZONE) && inwards
    }

    /// The span of the push at `step` in `running_push` (`None`: the final push).
    fn push_span(&self, step: Option<usize>) -> Option<std::ops::Range<usize>> {
        let n = self.lower.len();
        step.map(|i| i * n..(i + 1) * n)
    }

    /// The push at `step` (empty: none yet).
    fn push(&self, step: Option<usize>) -> &[f64] {
        match self.push_span(step) {
            Some(span) => self.running_push.get(span).unwrap_or(&[]),
            None => &self.final_push,
        }
    }

    fn add(&mut self, step: Option<usize>, x: &[f64], scale: f64, out: &mut Quadratic) -> Result<()> {
        check_vector("x", x, self.lower.len())?;
        let push = self.push(step);
        for (k, &s) in x.iter().enumerate() {
            let h = self.hinge(k, s);
            if h != 0.0 || (self.in_band(k, s, HOLD_ZONE) && !self.freed(k, s, push)) {
                out.x[k] += 2.0 * scale * self.weight * h;
                out.xx[(k, k)] += 2.0 * scale * self.weight;
            }
        }
        Ok(())
    }
}

super::state_task!(JointLimits, {
    fn one_sided(&self) -> bool {
        true
    }

    fn set_push(&mut self, step: Option<usize>, push: &[f64]) {
        let n = self.lower.len().min(push.len());
        let slot = match self.push_span(step) {
            Some(span) => {
                if self.running_push.len() < span.end {
                    self.running_push.resize(span.end, 0.0);
                }
                &mut self.running_push[span]
            }
            None => &mut self.final_push[..],
        };
        slot[..n].copy_from_slice(&push[..n]);
    }

    fn clear_push(&mut self, horizon: usize) {
        self.running_push.clear();
        self.running_push.resize(horizon * self.lower.len(), 0.0);
        self.final_push.fill(0.0);
    }

    fn hold_against(&mut self, step: Option<usize>, x: &[f64], dx: &[f64]) -> bool {
        let mut held = false;
        for (k, (&s, &d)) in x.iter().zip(dx).enumerate() {
            if self.freed(k, s, self.push(step)) && (s + d > self.upper[k] || s + d < self.lower[k]) {
                match self.push_span(step) {
                    Some(span) => self.running_push[span.start + k] = 0.0,
                    None => self.final_push[k] = 0.0,
                }
                held = true;
            }
        }
        held
    }

    fn state_bounds(&self) -> Option<(&[f64], &[f64])> {
        Some((&self.lower, &self.upper))
    }

    fn final_constraint_len(&self) -> usize {
        if self.timing.final_() {
            self.lower.len()
        } else {
            0
        }
    }

    /// `r_k = sqrt(w) h_k(x_k)`, so that `|r|^2` is the final cost; its Jacobian is
    /// `sqrt(w)` on the coordinates outside their bounds, 0 inside: the static problem's steps
    /// are free inside the bounds, and its corrections take a coordinate that stepped out back
    /// onto its bound. (Pinned within [`HOLD_ZONE`] of a bound, as the task's model is, the
    /// static problem froze the joints that start near one: the physical Test 1's first reach
    /// stayed at 2.5e-8 and Test 3's second at 1.6e-5.)
    fn final_constraint(
        &mut self,
        x: &[f64],
        r: &mut nalgebra::DVector<f64>,
        jx: &mut nalgebra::DMatrix<f64>,
    ) -> Result<()> {
        check_vector("x", x, self.lower.len())?;
        let root = self.weight.sqrt();
        jx.fill(0.0);
        for (k, &s) in x.iter().enumerate() {
            let h = self.hinge(k, s);
            r[k] = root * h;
            if h != 0.0 {
                jx[(k, k)] = root;
            }
        }
        Ok(())
    }
});

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::Task;

    fn task() -> JointLimits {
        JointLimits::new(Timing::Both, 2.0, vec![-1.0, f64::NEG_INFINITY], vec![1.0, 0.5]).unwrap()
    }

    #[test]
    fn zero_inside_quadratic_outside_with_a_continuous_gradient() {
        let mut t = task();
        assert_eq!(t.final_cost(&[0.3, -7.0]).unwrap(), 0.0);
        assert!((t.final_cost(&[1.5, 0.0]).unwrap() - 2.0 * 0.25).abs() < 1e-15);
        assert!((t.final_cost(&[-1.5, 0.75]).unwrap() - 2.0 * (0.25 + 0.0625)).abs() < 1e-15);
        // Gradient against central differences, on both sides of each bound and across it.
        for x in [[0.9999, 0.2], [1.2, 0.6], [-1.3, 0.4999], [-0.2, 2.0]] {
            let mut q = Quadratic::zeros(2, 1);
            t.add_final_derivatives(&x, 1.0, &mut q).unwrap();
            for k in 0..2 {
                let h = 1e-7;
                let (mut p, mut m) = (x, x);
                p[k] += h;
                m[k] -= h;
                let fd = (t.final_cost(&p).unwrap() - t.final_cost(&m).unwrap()) / (2.0 * h);
                assert!((q.x[k] - fd).abs() < 1e-6, "x {x:?}, k {k}: {} vs {fd}", q.x[k]);
            }
        }
    }

    #[test]
    fn the_final_constraint_squares_to_the_final_cost_with_its_jacobian_outside_the_bounds() {
        let mut t = task();
        assert_eq!(t.final_constraint_len(), 2);
        let (mut r, mut j) = (nalgebra::DVector::zeros(2), nalgebra::DMatrix::zeros(2, 2));
        for x in [[0.3, -7.0], [1.5, 0.0], [-1.5, 0.75], [0.99, 0.49]] {
            t.final_constraint(&x, &mut r, &mut j).unwrap();
            assert!((r.norm_squared() - t.final_cost(&x).unwrap()).abs() < 1e-15, "x {x:?}");
            for k in 0..2 {
                // dr/dx by central differences, away from the kinks.
                let h = 1e-7;
                let (mut p, mut m) = (x, x);
                p[k] += h;
                m[k] -= h;
                let (mut rp, mut rm) = (r.clone(), r.clone());
                t.final_constraint(&p, &mut rp, &mut j.clone()).unwrap();
                t.final_constraint(&m, &mut rm, &mut j.clone()).unwrap();
                let fd = (rp[k] - rm[k]) / (2.0 * h);
                assert!((j[(k, k)] - fd).abs() < 1e-6, "x {x:?}, k {k}: {} vs {fd}", j[(k, k)]);
            }
            assert_eq!(j[(0, 1)], 0.0);
            assert_eq!(j[(1, 0)], 0.0);
        }
        // A running-only task has no final part to respect.
        let running = JointLimits::new(Timing::Running, 1.0, vec![-1.0], vec![1.0]).unwrap();
        assert_eq!(running.final_constraint_len(), 0);
    }

    /// The curvature `add` gives coordinate 0 at step 3 (running) and at the final state.
    fn curvatures(t: &mut JointLimits, x: [f64; 2]) -> (f64, f64) {
        let (mut running, mut final_) = (Quadratic::zeros(2, 1), Quadratic::zeros(2, 1));
        t.add_running_derivatives(3, &x, &[0.0], 1.0, &mut running).unwrap();
        t.add_final_derivatives(&x, 1.0, &mut final_).unwrap();
        (running.xx[(0, 0)], final_.xx[(0, 0)])
    }

    #[test]
    fn the_hold_frees_a_coordinate_pushed_inwards_and_holds_it_again_against_a_step_past_its_bound() {
        let mut t = task();
        let near_upper = [1.0 - HOLD_ZONE / 2.0, 0.0];
        // No push yet: held both ways in the band, free outside it.
        assert_eq!(curvatures(&mut t, near_upper), (4.0, 4.0));
        assert_eq!(curvatures(&mut t, [0.5, 0.0]), (0.0, 0.0));
        // Pushed down (inwards) at step 3 only: free there, held at the final state and at
        // the other bound's band, where down is outwards.
        t.set_push(Some(3), &[-1.0, 0.0]);
        assert_eq!(curvatures(&mut t, near_upper), (0.0, 4.0));
        assert_eq!(curvatures(&mut t, [-1.0 + HOLD_ZONE / 2.0, 0.0]).0, 4.0);
        // Pushed up (outwards): held.
        t.set_push(Some(3), &[1.0, 0.0]);
        assert_eq!(curvatures(&mut t, near_upper).0, 4.0);
        // Freed, then a step that stays inside keeps it free; one past the bound holds it.
        t.set_push(Some(3), &[-1.0, 0.0]);
        assert!(!t.hold_against(Some(3), &near_upper, &[HOLD_ZONE / 4.0, 0.0]));
        assert_eq!(curvatures(&mut t, near_upper).0, 0.0);
        assert!(t.hold_against(Some(3), &near_upper, &[HOLD_ZONE, 0.0]));
        assert_eq!(curvatures(&mut t, near_upper).0, 4.0);
        assert!(!t.hold_against(Some(3), &near_upper, &[HOLD_ZONE, 0.0]), "held already");
        // A step with no push recorded for it holds nothing; clear_push forgets every push.
        assert!(!t.hold_against(Some(40), &near_upper, &[1.0, 0.0]));
        t.set_push(None, &[-1.0, 0.0]);
        assert_eq!(curvatures(&mut t, near_upper).1, 0.0);
        t.clear_push(5);
        assert_eq!(curvatures(&mut t, near_upper), (4.0, 4.0));
    }

    #[test]
    fn bad_limits_are_errors_naming_them() {
        let err = JointLimits::new(Timing::Both, 1.0, vec![1.0], vec![0.0]).unwrap_err().to_string();
        assert!(err.contains("coordinate 0") && err.contains("lower <= upper"), "{err}");
        let err = JointLimits::new(Timing::Both, 1.0, vec![f64::NEG_INFINITY], vec![f64::INFINITY]).unwrap_err();
        assert!(err.to_string().contains("no coordinate"), "{err}");
        let err = JointLimits::new(Timing::Both, 0.0, vec![0.0], vec![1.0]).unwrap_err().to_string();
        assert!(err.contains("weight"), "{err}");
    }
}

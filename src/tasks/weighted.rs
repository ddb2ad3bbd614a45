//! A weighted sum of tasks as one task: the single cost of the weighted baselines
//! (the paper's Table II: `G = w^3 g_1 + w^2 g_2 + w g_3 + g_e`).

use super::{Quadratic, Task, Timing};
use crate::error::{Error, Result};

/// `sum_k w_k G_k` as one task.
pub struct WeightedSum {
    name: String,
    terms: Vec<(f64, Box<dyn Task>)>,
    timing: Timing,
}

impl WeightedSum {
    /// The sum of `terms` (weight, task); weights finite and `> 0`.
    pub fn new(name: impl Into<String>, terms: Vec<(f64, Box<dyn Task>)>) -> Result<Self> {
        if terms.is_empty() {
            return Err(Error::invalid("weighted sum", "needs at least one term"));
        }
        for (w, t) in &terms {
            super::check_weight(&format!("weight of '{}'", t.name()), *w)?;
        }
        let running = terms.iter().any(|(_, t)| t.timing().running());
        let fin = terms.iter().any(|(_, t)| t.timing().final_());
        let timing = match (running, fin) {
            (true, true) => Timing::Both,
            (true, false) => Timing::Running,
            _ => Timing::Final,
        };
        Ok(WeightedSum { name: name.into(), terms, timing })
    }

    /// The paper's weights of `k` tasks in priority order, `w^k, .., w` (the last task of
    /// [`Self::of_hierarchy`] has weight 1).
    pub fn hierarchy_weights(w: f64, k: usize) -> impl Iterator<Item = f64> {
        (0..k).map(move |j| w.powi((k - j) as i32))
    }

    /// `w^(K-k+1) G_k` for the tasks in priority order (`k = 1..K`), plus an unweighted
    /// `last` task (the effort): the paper's weighting of a hierarchy.
    pub fn of_hierarchy(w: f64, tasks: Vec<Box<dyn Task>>, last: Box<dyn Task>) -> Result<Self> {
        let weights = Self::hierarchy_weights(w, tasks.len());
        let mut terms: Vec<(f64, Box<dyn Task>)> = weights.zip(tasks).collect();
        terms.push((1.0, last));
        Self::new(format!("weighted (w = {w:e})"), terms)
    }
}

impl Task for WeightedSum {
    fn name(&self) -> &str {
        &self.name
    }

    fn timing(&self) -> Timing {
        self.timing
    }

    fn running_cost(&mut self, i: usize, x: &[f64], u: &[f64]) -> Result<f64> {
        let mut total = 0.0;
        for (w, t) in self.terms.iter_mut().filter(|(_, t)| t.timing().running()) {
            total += *w * t.running_cost(i, x, u)?;
        }
        Ok(total)
    }

    fn add_running_derivatives(
        &mut self,
        i: usize,
        x: &[f64],
        u: &[f64],
        scale: f64,
        out: &mut Quadratic,
    ) -> Result<()> {
        for (w, t) in self.terms.iter_mut().filter(|(_, t)| t.timing().running()) {
            t.add_running_derivatives(i, x, u, scale * *w, out)?;
        }
        Ok(())
    }

    fn final_cost(&mut self, x: &[f64]) -> Result<f64> {
        let mut total = 0.0;
        for (w, t) in self.terms.iter_mut().filter(|(_, t)| t.timing().final_()) {
            total += *w * t.final_cost(x)?;
        }
        Ok(total)
    }

    fn add_final_derivatives(&mut self, x: &[f64], scale: f64, out: &mut Quadratic) -> Result<()> {
        for (w, t) in self.terms.iter_mut().filter(|(_, t)| t.timing().final_()) {
            t.add_final_derivatives(x, scale * *w, out)?;
        }
        Ok(())
    }
}

//! Preconditioned L-BFGS as an argmin [`Solver`]: the two-loop recursion with the initial
//! inverse Hessian gamma P^-1 instead of gamma I (Nocedal & Wright, Numerical Optimization,
//! 2nd ed., algorithm 7.4; preconditioned form as in Packwood et al., J. Chem. Phys. 144
//! (2016) 164109), gamma = s.y / (y . P^-1 y) from the newest pair, and argmin's More-Thuente
//! line search. argmin's own `LBFGS` has no hook for H0; everything else (the `Executor`,
//! observers, termination reasons) stays argmin's.
//!
//! One application of P^-1 per iteration: P^-1 g at each iterate is kept, P^-1 y of a pair
//! is the difference of two of them, and the two-loop recursion's P^-1 q is P^-1 g minus
//! the stored P^-1 y of the pairs (q = g - sum alpha_i y_i, P^-1 linear). That halves the
//! solves of the direct form (one for d, one for gamma), which on the 34 nm 10-wall tube
//! were as costly as an energy evaluation.
//!
//! Pairs with s.y <= 0 (an inexact line search near the round-off floor can leave them) are
//! not stored, so every direction is one of descent; if round-off still makes d.g >= 0, the
//! history is cleared and the preconditioned gradient is used.

use std::collections::VecDeque;

use argmin::core::{
    CostFunction, Error, Executor, Gradient, IterState, Problem, Solver, State, TerminationReason,
    TerminationStatus, KV,
};
use argmin::solver::linesearch::{LineSearch, MoreThuenteLineSearch};

/// Something that applies an approximate inverse Hessian: z = P^-1 g.
pub trait Precondition {
    fn apply(&self, g: &[f64]) -> Vec<f64>;
}

impl Precondition for super::precond::ShellPreconditioner {
    fn apply(&self, g: &[f64]) -> Vec<f64> {
        super::precond::ShellPreconditioner::apply(self, g)
    }
}

type St = IterState<Vec<f64>, Vec<f64>, (), (), (), f64>;

pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Largest DOF change (A) of the first trial step along a direction; a longer direction is
/// tried at the step length that moves no DOF farther (past buckling P^-1 g can ask for
/// moves that break bonds at once, where the line search cannot backtrack).
pub const MAX_TRIAL_STEP_A: f64 = 0.3;

pub struct PreconLbfgs<'p> {
    linesearch: MoreThuenteLineSearch<Vec<f64>, Vec<f64>, f64>,
    precond: &'p dyn Precondition,
    memory: usize,
    s: VecDeque<Vec<f64>>,
    y: VecDeque<Vec<f64>>,
    /// P^-1 y of each stored pair.
    hy: VecDeque<Vec<f64>>,
    /// The newest pair (s, y) and P^-1 g at its start, waiting for P^-1 g at its end.
    pending: Option<(Vec<f64>, Vec<f64>, Vec<f64>)>,
    gamma: f64,
    tol_grad: f64,
}

impl<'p> PreconLbfgs<'p> {
    pub fn new(
        linesearch: MoreThuenteLineSearch<Vec<f64>, Vec<f64>, f64>,
        precond: &'p dyn Precondition,
        memory: usize,
        tol_grad: f64,
    ) -> Self {
        Self {
            linesearch,
            precond,
            memory: memory.max(1),
            s: VecDeque::new(),
            y: VecDeque::new(),
            hy: VecDeque::new(),
            pending: None,
            gamma: 1.0,
            tol_grad,
        }
    }

    /// Store the pending pair, now that P^-1 g at its end (`z`) is known: P^-1 y = z minus
    /// P^-1 g at its start; gamma from it.
    fn store_pending(&mut self, z: &[f64]) {
        let Some((s, y, z0)) = self.pending.take() else {
            return;
        };
        let hy: Vec<f64> = z.iter().zip(&z0).map(|(a, b)| a - b).collect();
        let yhy = dot(&y, &hy);
        if yhy > 0.0 {
            self.gamma = dot(&s, &y) / yhy;
        }
        if self.s.len() == self.memory {
            self.s.pop_front();
            self.y.pop_front();
            self.hy.pop_front();
        }
        self.s.push_back(s);
        self.y.push_back(y);
        self.hy.push_back(hy);
    }

    /// d = -H g by the two-loop recursion with H0 = gamma P^-1, given z = P^-1 g.
    fn direction(&self, g: &[f64], z: &[f64]) -> Vec<f64> {
        let m = self.s.len();
        let mut q = g.to_vec();
        let mut alpha = vec![0.0; m];
        let rho: Vec<f64> = (0..m).map(|i| 1.0 / dot(&self.y[i], &self.s[i])).collect();
        for i in (0..m).rev() {
            alpha[i] = rho[i] * dot(&self.s[i], &q);
            for (qk, yk) in q.iter_mut().zip(&self.y[i]) {
                *qk -= alpha[i] * yk;
            }
        }
        // gamma P^-1 q = gamma (P^-1 g - sum alpha_i P^-1 y_i).
        let mut r = z.to_vec();
        for (a, hy) in alpha.iter().zip(&self.hy) {
            for (rk, hk) in r.iter_mut().zip(hy) {
                *rk -= a * hk;
            }
        }
        for v in r.iter_mut() {
            *v *= self.gamma;
        }
        for i in 0..m {
            let beta = rho[i] * dot(&self.y[i], &r);
            for (rk, sk) in r.iter_mut().zip(&self.s[i]) {
                *rk += (alpha[i] - beta) * sk;
            }
        }
        r.iter().map(|v| -v).collect()
    }
}

impl<O> Solver<O, St> for PreconLbfgs<'_>
where
    O: CostFunction<Param = Vec<f64>, Output = f64>
        + Gradient<Param = Vec<f64>, Gradient = Vec<f64>>
        + Clone,
{
    fn name(&self) -> &str {
        "preconditioned L-BFGS"
    }

    fn init(&mut self, problem: &mut Problem<O>, mut state: St) -> Result<(St, Option<KV>), Error> {
        let param = state
            .take_param()
            .ok_or_else(|| Error::msg("preconditioned L-BFGS needs an initial parameter vector"))?;
        let cost = problem.cost(&param)?;
        let grad = problem.gradient(&param)?;
        Ok((state.param(param).cost(cost).gradient(grad), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        mut state: St,
    ) -> Result<(St, Option<KV>), Error> {
        let param = state
            .take_param()
            .ok_or_else(|| Error::msg("preconditioned L-BFGS: no parameter vector in the state"))?;
        let grad = state
            .take_gradient()
            .ok_or_else(|| Error::msg("preconditioned L-BFGS: no gradient in the state"))?;
        let cost = state.get_cost();
        let z = self.precond.apply(&grad);
        self.store_pending(&z);
        let mut d = self.direction(&grad, &z);
        if dot(&d, &grad) >= 0.0 {
            self.s.clear();
            self.y.clear();
            self.hy.clear();
            self.gamma = 1.0;
            d = self.direction(&grad, &z);
        }
        let dmax = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut alpha = if dmax > MAX_TRIAL_STEP_A {
            MAX_TRIAL_STEP_A / dmax
        } else {
            1.0
        };
        self.linesearch.search_direction(d);
        let inner = problem
            .take_problem()
            .ok_or_else(|| Error::msg("preconditioned L-BFGS: problem missing"))?;
        // A line search that fails (a trial state outside the material's domain is an error,
        // not a high cost) is tried again from a ten times shorter first step, twice.
        let mut attempt = 0;
        let mut result = loop {
            self.linesearch.initial_step_length(alpha)?;
            match Executor::new(inner.clone(), self.linesearch.clone())
                .configure(|c| c.param(param.clone()).gradient(grad.clone()).cost(cost))
                .ctrlc(false)
                .run()
            {
                Ok(r) => break r,
                Err(e) if attempt >= 2 => {
                    problem.problem = Some(inner);
                    return Ok((
                        state.param(param).gradient(grad).cost(cost).terminate_with(
                            TerminationReason::SolverExit(format!(
                                "Line search terminated with: '{e}'"
                            )),
                        ),
                        None,
                    ));
                }
                Err(_) => {
                    attempt += 1;
                    alpha *= 0.1;
                }
            }
        };
        let x1 = result
            .state
            .take_param()
            .ok_or_else(|| Error::msg("line search returned no parameter vector"))?;
        let c1 = result.state.get_cost();
        problem.problem = result.problem.take_problem();
        problem.consume_func_counts(result.problem);
        let g1 = problem.gradient(&x1)?;
        let s: Vec<f64> = x1.iter().zip(&param).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = g1.iter().zip(&grad).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &y);
        if sy > 0.0 && sy.is_finite() {
            self.pending = Some((s, y, z));
        }
        Ok((state.param(x1).cost(c1).gradient(g1), None))
    }

    fn terminate(&mut self, state: &St) -> TerminationStatus {
        let g = state
            .get_gradient()
            .map_or(f64::INFINITY, |g| dot(g, g).sqrt());
        if g < self.tol_grad {
            TerminationStatus::Terminated(TerminationReason::SolverConverged)
        } else {
            TerminationStatus::NotTerminated
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    struct Dense(DMatrix<f64>);

    impl Precondition for Dense {
        fn apply(&self, g: &[f64]) -> Vec<f64> {
            (&self.0 * DVector::from_column_slice(g))
                .as_slice()
                .to_vec()
        }
    }

    /// A reproducible pseudo-random sequence in [-1, 1) (the imperfections' generator).
    fn sequence(seed: u64, n: usize) -> Vec<f64> {
        let mut rng = crate::shell::loading::SplitMix::new(seed);
        (0..n).map(|_| rng.next_symmetric()).collect()
    }

    fn spd(seed: u64, n: usize) -> DMatrix<f64> {
        let b = DMatrix::from_column_slice(n, n, &sequence(seed, n * n));
        &b * b.transpose() + DMatrix::identity(n, n) * 0.5
    }

    /// The textbook two-loop recursion, applying P^-1 to q itself and gamma from the newest
    /// pair's P^-1 y (Nocedal & Wright, algorithm 7.4, H0 = gamma P^-1).
    fn textbook(pairs: &[(Vec<f64>, Vec<f64>)], g: &[f64], p: &Dense) -> Vec<f64> {
        let m = pairs.len();
        let mut q = g.to_vec();
        let mut alpha = vec![0.0; m];
        for i in (0..m).rev() {
            let (s, y) = &pairs[i];
            alpha[i] = dot(s, &q) / dot(y, s);
            for (qk, yk) in q.iter_mut().zip(y) {
                *qk -= alpha[i] * yk;
            }
        }
        let gamma = pairs
            .last()
            .map_or(1.0, |(s, y)| dot(s, y) / dot(y, &p.apply(y)));
        let mut r: Vec<f64> = p.apply(&q).iter().map(|v| gamma * v).collect();
        for (i, (s, y)) in pairs.iter().enumerate() {
            let beta = dot(y, &r) / dot(y, s);
            for (rk, sk) in r.iter_mut().zip(s) {
                *rk += (alpha[i] - beta) * sk;
            }
        }
        r.iter().map(|v| -v).collect()
    }

    /// With one application of P^-1 per iterate (P^-1 y as a difference of two, P^-1 q as
    /// P^-1 g less the stored P^-1 y), the directions are the textbook recursion's, also
    /// once the memory is full and the oldest pairs drop out.
    #[test]
    fn one_solve_per_iteration_gives_the_textbook_directions() {
        let n = 12;
        let p = Dense(spd(1, n));
        let hessian = spd(2, n);
        let memory = 4;
        let mut lbfgs = PreconLbfgs::new(MoreThuenteLineSearch::new(), &p, memory, 0.0);
        let mut pairs: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
        let mut g = sequence(3, n);
        for k in 0..10 {
            let z = p.apply(&g);
            lbfgs.store_pending(&z);
            let d = lbfgs.direction(&g, &z);
            let from = pairs.len().saturating_sub(memory);
            let want = textbook(&pairs[from..], &g, &p);
            let err = d
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(
                err < 1e-10 * scale,
                "iteration {k}: {err:e} against {scale:e}"
            );
            assert!(dot(&d, &g) < 0.0, "iteration {k}: not a descent direction");
            // A step and the gradient change of the quadratic with this Hessian.
            let s = sequence(10 + k as u64, n);
            let y = (&hessian * DVector::from_column_slice(&s))
                .as_slice()
                .to_vec();
            lbfgs.pending = Some((s.clone(), y.clone(), z));
            g = g.iter().zip(&y).map(|(a, b)| a + b).collect();
            pairs.push((s, y));
        }
        assert_eq!(lbfgs.s.len(), memory);
    }
}

//! Preconditioned L-BFGS as an argmin [`Solver`]: the two-loop recursion with the initial
//! inverse Hessian gamma P^-1 instead of gamma I (Nocedal & Wright, Numerical Optimization,
//! 2nd ed., algorithm 7.4; preconditioned form as in Packwood et al., J. Chem. Phys. 144
//! (2016) 164109), gamma = s.y / (y . P^-1 y) from the newest pair, and argmin's More-Thuente
//! line search. argmin's own `LBFGS` has no hook for H0; everything else (the `Executor`,
//! observers, termination reasons) stays argmin's.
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
            gamma: 1.0,
            tol_grad,
        }
    }

    /// d = -H g by the two-loop recursion with H0 = gamma P^-1.
    fn direction(&self, g: &[f64]) -> Vec<f64> {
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
        let mut r = self.precond.apply(&q);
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
        let mut d = self.direction(&grad);
        if dot(&d, &grad) >= 0.0 {
            self.s.clear();
            self.y.clear();
            self.gamma = 1.0;
            d = self.direction(&grad);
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
            let hy = self.precond.apply(&y);
            let yhy = dot(&y, &hy);
            if yhy > 0.0 {
                self.gamma = sy / yhy;
            }
            if self.s.len() == self.memory {
                self.s.pop_front();
                self.y.pop_front();
            }
            self.s.push_back(s);
            self.y.push_back(y);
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

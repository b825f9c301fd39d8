//! Energy minimisation of a wall over its DOFs with argmin's L-BFGS and a More-Thuente line
//! search.
//!
//! The adapter computes energy and gradient in one element pass and caches the last
//! (parameters, energy, gradient): argmin's line search asks for the cost and then the
//! gradient at the same point, which would otherwise cost two passes.
//!
//! Scaling: L-BFGS's first step is the raw negative gradient (unit initial inverse Hessian),
//! whose length in A is arbitrary. The adapter works in scaled parameters p = sigma x with
//! sigma^2 = max |dE/dx| / first_step, so the first step moves no DOF farther than
//! `first_step_a`; afterwards L-BFGS rescales itself (gamma = s.y / y.y) and the scaling no
//! longer matters.

use std::cell::RefCell;

use argmin::core::{CostFunction, Executor, Gradient, State, TerminationReason};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;

use super::wall::{compute_wall_energy_gradient_into, ShellError, Wall};
use crate::math::Vec2;

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RelaxOptions {
    pub max_iterations: u64,
    /// Converged when the Euclidean norm of the gradient over the free DOFs is below this
    /// (eV/A).
    pub gradient_tolerance_ev_per_a: f64,
    /// L-BFGS history length.
    pub memory: usize,
    /// Largest DOF change of the first step (A).
    pub first_step_a: f64,
}

impl Default for RelaxOptions {
    fn default() -> Self {
        Self {
            max_iterations: 2000,
            gradient_tolerance_ev_per_a: 1e-8,
            memory: 12,
            first_step_a: 0.02,
        }
    }
}

/// Why the minimiser stopped.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Termination {
    /// Gradient norm below the tolerance.
    Converged,
    /// The iteration cap was reached first.
    MaxIterations,
    /// The line search could not make progress (typically at the round-off floor of the
    /// energy, or when a trial step left the material's domain); the message is argmin's.
    LineSearchFailed(String),
    /// Any other argmin termination.
    Other(String),
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RelaxReport {
    pub energy_ev: f64,
    /// Gradient norm over the free DOFs at the returned state (eV/A).
    pub gradient_norm_ev_per_a: f64,
    pub iterations: u64,
    /// Energy-and-gradient passes over the wall (cache hits not counted).
    pub evaluations: usize,
    pub termination: Termination,
}

#[derive(Debug, thiserror::Error)]
pub enum RelaxError {
    #[error(transparent)]
    Shell(#[from] ShellError),
    #[error("the fixed-DOF mask has {got} entries, the wall has {expected} DOFs")]
    MaskLength { expected: usize, got: usize },
    #[error("minimiser failed: {0}")]
    Solver(String),
}

struct Cached {
    param: Vec<f64>,
    energy: f64,
    grad: Vec<f64>,
}

struct State_ {
    eta: Vec<Vec2>,
    cache: Option<Cached>,
    evaluations: usize,
    x: Vec<f64>,
}

/// The wall as an argmin problem in scaled parameters p = sigma x.
struct WallProblem<'a> {
    wall: &'a Wall,
    sigma: f64,
    fixed: Option<&'a [bool]>,
    state: RefCell<State_>,
}

impl WallProblem<'_> {
    /// Energy and gradient with respect to x (fixed DOFs zeroed), cached by p.
    fn evaluate(&self, p: &[f64]) -> Result<(f64, Vec<f64>), ShellError> {
        let mut st = self.state.borrow_mut();
        if let Some(c) = &st.cache {
            if c.param == p {
                return Ok((c.energy, c.grad.clone()));
            }
        }
        let State_ { eta, x, .. } = &mut *st;
        for (x, p) in x.iter_mut().zip(p) {
            *x = p / self.sigma;
        }
        let mut grad = vec![0.0; p.len()];
        let energy = compute_wall_energy_gradient_into(self.wall, x, eta, &mut grad)?;
        if let Some(fixed) = self.fixed {
            for (g, &f) in grad.iter_mut().zip(fixed) {
                if f {
                    *g = 0.0;
                }
            }
        }
        st.evaluations += 1;
        st.cache = Some(Cached {
            param: p.to_vec(),
            energy,
            grad: grad.clone(),
        });
        Ok((energy, grad))
    }
}

impl CostFunction for WallProblem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        Ok(self.evaluate(p)?.0)
    }
}

impl Gradient for WallProblem<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, p: &Vec<f64>) -> Result<Vec<f64>, argmin::core::Error> {
        let (_, g) = self.evaluate(p)?;
        Ok(g.into_iter().map(|g| g / self.sigma).collect())
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Minimise the wall energy over `dofs` (updated in place), keeping the DOFs with
/// `fixed[i] == true` at their values. `eta` is the per-quadrature-point warm start.
pub fn relax_wall(
    wall: &Wall,
    dofs: &mut [f64],
    eta: &mut Vec<Vec2>,
    fixed: Option<&[bool]>,
    options: &RelaxOptions,
) -> Result<RelaxReport, RelaxError> {
    if let Some(f) = fixed {
        if f.len() != wall.dof_count() {
            return Err(RelaxError::MaskLength {
                expected: wall.dof_count(),
                got: f.len(),
            });
        }
    }
    let tol = options.gradient_tolerance_ev_per_a;
    let mut problem = WallProblem {
        wall,
        sigma: 1.0,
        fixed,
        state: RefCell::new(State_ {
            eta: std::mem::take(eta),
            cache: None,
            evaluations: 0,
            x: vec![0.0; dofs.len()],
        }),
    };
    let (e0, g0) = problem.evaluate(dofs)?;
    let g0_norm = norm(&g0);
    if g0_norm < tol {
        *eta = problem.state.into_inner().eta;
        return Ok(RelaxReport {
            energy_ev: e0,
            gradient_norm_ev_per_a: g0_norm,
            iterations: 0,
            evaluations: 1,
            termination: Termination::Converged,
        });
    }
    let gmax = g0.iter().fold(0.0f64, |m, g| m.max(g.abs()));
    problem.sigma = (gmax / options.first_step_a).sqrt();
    let sigma = problem.sigma;
    problem.state.get_mut().cache = None;
    let p0: Vec<f64> = dofs.iter().map(|x| x * sigma).collect();

    let linesearch = MoreThuenteLineSearch::new();
    let solver = LBFGS::new(linesearch, options.memory)
        .with_tolerance_grad(tol / sigma)
        .and_then(|s| s.with_tolerance_cost(0.0))
        .map_err(|e| RelaxError::Solver(e.to_string()))?;
    let mut result = Executor::new(problem, solver)
        .configure(|s| s.param(p0).max_iters(options.max_iterations))
        .run()
        .map_err(|e| RelaxError::Solver(e.to_string()))?;
    let problem = result
        .problem
        .take_problem()
        .ok_or_else(|| RelaxError::Solver("argmin kept the problem".into()))?;
    let state = result.state();
    let iterations = state.get_iter();
    let reason = state.get_termination_reason().cloned();
    let best = state
        .get_best_param()
        .cloned()
        .ok_or_else(|| RelaxError::Solver("argmin returned no parameter vector".into()))?;
    for (x, p) in dofs.iter_mut().zip(&best) {
        *x = p / sigma;
    }
    // One more pass at the returned state: exact energy and gradient for the report.
    let (energy, grad) = problem.evaluate(&best)?;
    let gradient_norm = norm(&grad);
    let st = problem.state.into_inner();
    *eta = st.eta;
    let termination = match reason {
        Some(TerminationReason::SolverConverged) if gradient_norm < tol => Termination::Converged,
        Some(TerminationReason::MaxItersReached) => Termination::MaxIterations,
        Some(TerminationReason::SolverExit(msg)) => Termination::LineSearchFailed(msg),
        Some(other) => Termination::Other(other.text().to_string()),
        None => Termination::Other("not terminated".into()),
    };
    Ok(RelaxReport {
        energy_ev: energy,
        gradient_norm_ev_per_a: gradient_norm,
        iterations,
        evaluations: st.evaluations,
        termination,
    })
}

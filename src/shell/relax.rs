//! Energy minimisation of a wall over its DOFs with argmin's L-BFGS and a More-Thuente line
//! search.
//!
//! The adapter computes energy and gradient in one element pass and caches the last
//! (parameters, energy, gradient): argmin's line search asks for the cost and then the
//! gradient at the same point, which would otherwise cost two passes.
//!
//! Scaling: L-BFGS's first step is the raw negative gradient (unit initial inverse Hessian),
//! whose length in A is arbitrary. The adapter works in scaled parameters p = sigma x with
//! sigma^2 = max |dE/dx| / first_step, so the first trial step moves no DOF farther than
//! `first_step_a`; afterwards L-BFGS rescales itself (gamma = s.y / y.y) and the scaling no
//! longer matters.

use std::cell::RefCell;

use argmin::core::{CostFunction, Executor, Gradient, State, TerminationReason};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;

use super::escape::{escape, EscapeOptions};
use super::plbfgs::{PreconLbfgs, Precondition};
use super::wall::{compute_wall_energy_gradient_into, ShellError, Wall};
use crate::material::ShiftGuess;

/// A discrete energy over a DOF vector: what the minimiser needs. Implementors own their
/// warm-start state (sublattice shifts, pair lists), hence `&mut self`.
pub trait Objective {
    type Error: std::error::Error + Send + Sync + 'static;
    fn dof_count(&self) -> usize;
    /// The energy (eV) at `x`; `grad` is OVERWRITTEN with dE/dx (eV/A).
    fn energy_gradient(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, Self::Error>;
    /// An approximate inverse Hessian at `x` over the DOFs not `fixed`, if the objective has
    /// one ([`PreconditionerKind::Shell`]); `None` means plain L-BFGS.
    /// `stress` is the share of the initial-stress stiffness to include
    /// ([`RelaxOptions::preconditioner_stress`]).
    fn preconditioner(
        &mut self,
        _x: &[f64],
        _fixed: Option<&[bool]>,
        _stress: f64,
    ) -> Option<Result<std::sync::Arc<dyn Precondition>, String>> {
        None
    }
    /// Forget a cached preconditioner, so that the next [`Self::preconditioner`] builds one.
    fn drop_preconditioner(&mut self) {}
}

/// Which initial inverse Hessian L-BFGS starts from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PreconditionerKind {
    /// gamma I (argmin's L-BFGS), with the first step scaled to `first_step_a`.
    #[default]
    None,
    /// gamma P^-1, P the linear shell + vdW spring stiffness ([`super::precond`]), taken from
    /// the objective (which may reuse one built before) and rebuilt every
    /// `refresh_preconditioner_after` iterations.
    Shell,
}

/// One wall on its own, with its shift buffer.
pub struct WallObjective<'a> {
    pub wall: &'a Wall,
    pub eta: Vec<ShiftGuess>,
}

impl Objective for WallObjective<'_> {
    type Error = ShellError;
    fn dof_count(&self) -> usize {
        self.wall.dof_count()
    }
    fn energy_gradient(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, ShellError> {
        grad.fill(0.0);
        compute_wall_energy_gradient_into(self.wall, x, &mut self.eta, grad)
    }
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RelaxOptions {
    pub max_iterations: u64,
    /// Converged when the root mean square of the gradient over the free DOFs,
    /// |dE/dx| / sqrt(free DOFs), is below this (eV/A). RMS rather than the Euclidean norm
    /// so that one value serves every mesh size.
    ///
    /// The floor: W carries a relative round-off of ~1e-15 that is coherent over the nearly
    /// equal quadrature points, so E is only known to ~1e-15 |E|, and an energy-based line
    /// search stalls once the predicted decrease |g|^2 / k drops below that. On a (5,5) wall
    /// with 64 columns (E = -290 eV) this is |g|_rms ~ 5e-9 eV/A; the energy error left at
    /// such a gradient (|g|^2 / k) is far below any discretisation error.
    pub gradient_rms_tolerance_ev_per_a: f64,
    /// L-BFGS history length.
    pub memory: usize,
    /// Largest DOF change of the first step (A).
    pub first_step_a: f64,
    /// Relative width of the More-Thuente uncertainty interval at which the line search
    /// stops.
    pub line_search_width_tolerance: f64,
    /// L-BFGS restarts allowed after line-search failures (see [`relax_wall`]).
    pub max_restarts: usize,
    #[serde(default)]
    pub preconditioner: PreconditionerKind,
    /// With a preconditioner: rebuild it at the current point after this many iterations
    /// of one minimisation (a preconditioned step before buckling takes 2-10).
    #[serde(default = "default_refresh")]
    pub refresh_preconditioner_after: u64,
    /// With a preconditioner: the share (0 to 1) of the membrane's initial-stress stiffness
    /// in P ([`super::precond::ShellPreconditioner::with_stress`]).
    #[serde(default)]
    pub preconditioner_stress: f64,
    /// With a preconditioner: at each rebuild during a long minimisation (and, with
    /// [`EscapeOptions::at_convergence`], at every converged equilibrium), look for a mode of
    /// negative curvature and follow it downhill ([`super::escape`]); `None` never looks.
    #[serde(default)]
    pub escape: Option<EscapeOptions>,
}

fn default_refresh() -> u64 {
    40
}

impl Default for RelaxOptions {
    fn default() -> Self {
        Self {
            max_iterations: 2000,
            gradient_rms_tolerance_ev_per_a: 1e-7,
            memory: 12,
            first_step_a: 0.02,
            line_search_width_tolerance: 0.1,
            max_restarts: 3,
            preconditioner: PreconditionerKind::None,
            refresh_preconditioner_after: default_refresh(),
            preconditioner_stress: 0.0,
            escape: None,
        }
    }
}

/// Why the minimiser stopped.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Termination {
    /// RMS gradient below the tolerance.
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
    /// RMS of the gradient over the free DOFs at the returned state (eV/A).
    pub gradient_rms_ev_per_a: f64,
    pub free_dofs: usize,
    /// L-BFGS iterations over all restarts.
    pub iterations: u64,
    pub restarts: usize,
    /// Energy-and-gradient passes over the wall (cache hits not counted).
    pub evaluations: usize,
    pub termination: Termination,
    /// Wall time spent assembling and factoring the preconditioner (s).
    pub preconditioner_seconds: f64,
    /// Times the preconditioner was rebuilt during this minimisation.
    pub preconditioner_rebuilds: usize,
    /// Steps taken along a mode of negative curvature ([`RelaxOptions::escape`]).
    pub escapes: usize,
    /// The lowest value of P^-1 H found by the last search, if any ran (negative: unstable;
    /// with [`EscapeOptions::at_convergence`] the returned equilibrium's).
    pub lowest_curvature: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum RelaxError {
    #[error(transparent)]
    Model(Box<dyn std::error::Error + Send + Sync>),
    #[error("the energy is {energy} at the start of the minimisation (non-finite): the state is outside the model's domain")]
    NonFinite { energy: f64 },
    #[error("the fixed-DOF mask has {got} entries, the model has {expected} DOFs")]
    MaskLength { expected: usize, got: usize },
    #[error("the DOF vector has {got} entries, the model has {expected}")]
    DofLength { expected: usize, got: usize },
    #[error("minimiser failed: {0}")]
    Solver(String),
}

struct Cached {
    x: Vec<f64>,
    energy: f64,
    grad: Vec<f64>,
}

struct AdapterState<'o, O> {
    objective: &'o mut O,
    cache: Option<Cached>,
    evaluations: usize,
    scratch: Vec<f64>,
    /// The DOFs on entry: fixed DOFs are taken from here, never through p / sigma (which
    /// would round them).
    anchor: Vec<f64>,
}

/// The objective as an argmin problem in scaled parameters p = sigma x. The mutable state
/// lives outside: argmin's L-BFGS drops the problem when a line search fails, and a copy is
/// cheap (a retry of a failed line search starts from one).
struct Problem<'a, 'o, O> {
    sigma: f64,
    fixed: Option<&'a [bool]>,
    state: &'a RefCell<AdapterState<'o, O>>,
}

impl<O> Clone for Problem<'_, '_, O> {
    fn clone(&self) -> Self {
        Self {
            sigma: self.sigma,
            fixed: self.fixed,
            state: self.state,
        }
    }
}

impl<O: Objective> Problem<'_, '_, O> {
    /// Energy and gradient with respect to x = p / sigma (fixed DOFs zeroed), cached by x.
    /// A non-finite energy or gradient is an error (argmin would otherwise carry NaN on).
    fn evaluate(&self, p: &[f64]) -> Result<(f64, Vec<f64>), O::Error> {
        let mut st = self.state.borrow_mut();
        let AdapterState {
            objective,
            cache,
            evaluations,
            scratch,
            anchor,
        } = &mut *st;
        unscale(p, self.sigma, self.fixed, anchor, scratch);
        if let Some(c) = cache {
            if c.x == *scratch {
                return Ok((c.energy, c.grad.clone()));
            }
        }
        let mut grad = vec![0.0; p.len()];
        let mut energy = objective.energy_gradient(scratch, &mut grad)?;
        if !grad.iter().all(|g| g.is_finite()) {
            energy = f64::NAN;
        }
        if let Some(fixed) = self.fixed {
            for (g, &f) in grad.iter_mut().zip(fixed) {
                if f {
                    *g = 0.0;
                }
            }
        }
        *evaluations += 1;
        *cache = Some(Cached {
            x: scratch.clone(),
            energy,
            grad: grad.clone(),
        });
        Ok((energy, grad))
    }
}

impl<O: Objective> CostFunction for Problem<'_, '_, O> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        // A NaN energy is reported as +inf. argmin's More-Thuente does not backtrack on it:
        // it stops with an error, `minimize` restarts from the last accepted point (or
        // reports the stop), and the load stepping halves the increment. No NaN reaches the
        // returned DOFs: the last accepted iterate is used.
        let e = self.evaluate(p)?.0;
        Ok(if e.is_finite() { e } else { f64::INFINITY })
    }
}

impl<O: Objective> Gradient for Problem<'_, '_, O> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, p: &Vec<f64>) -> Result<Vec<f64>, argmin::core::Error> {
        let (_, g) = self.evaluate(p)?;
        Ok(g.into_iter().map(|g| g / self.sigma).collect())
    }
}

/// x = p / sigma on the free DOFs, the anchor on the fixed ones.
fn unscale(p: &[f64], sigma: f64, fixed: Option<&[bool]>, anchor: &[f64], x: &mut [f64]) {
    for (i, (x, p)) in x.iter_mut().zip(p).enumerate() {
        *x = match fixed {
            Some(f) if f[i] => anchor[i],
            _ => p / sigma,
        };
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Minimise the energy of one wall over `dofs` (updated in place), keeping the DOFs with
/// `fixed[i] == true` at their values. `eta` is the per-quadrature-point warm start.
pub fn relax_wall(
    wall: &Wall,
    dofs: &mut [f64],
    eta: &mut Vec<ShiftGuess>,
    fixed: Option<&[bool]>,
    options: &RelaxOptions,
) -> Result<RelaxReport, RelaxError> {
    let mut objective = WallObjective {
        wall,
        eta: std::mem::take(eta),
    };
    let report = minimize(&mut objective, dofs, fixed, options);
    *eta = objective.eta;
    report
}

/// The unstable-mode searches of one minimisation ([`RelaxOptions::escape`]).
#[derive(Default)]
struct Searches {
    done: usize,
    escapes: usize,
    lowest: Option<f64>,
}

impl Searches {
    /// One search at `dofs` ([`super::escape::escape`]) if the budget allows, its evaluations
    /// counted with the minimisation's; `dofs` moves along the mode if one lowered the
    /// energy, and then `true`. The cached energy and gradient at the old `dofs` stay valid
    /// (the probes move only the objective's warm start), so a search that takes no step
    /// costs no re-evaluation there.
    fn run<O: Objective>(
        &mut self,
        cell: &RefCell<AdapterState<'_, O>>,
        dofs: &mut [f64],
        fixed: Option<&[bool]>,
        precond: &dyn Precondition,
        options: &EscapeOptions,
    ) -> Result<bool, RelaxError> {
        if self.done >= options.max_searches {
            return Ok(false);
        }
        self.done += 1;
        let (e0, g0) = Problem {
            sigma: 1.0,
            fixed,
            state: cell,
        }
        .evaluate(dofs)
        .map_err(|e| RelaxError::Model(Box::new(e)))?;
        let mut st = cell.borrow_mut();
        let AdapterState {
            objective,
            evaluations,
            ..
        } = &mut *st;
        let found = escape(&mut **objective, dofs, e0, &g0, fixed, precond, options);
        *evaluations += found.evaluations;
        self.lowest = found.lowest.is_finite().then_some(found.lowest);
        Ok(match found.step {
            Some(step) => {
                dofs.copy_from_slice(&step.x);
                self.escapes += 1;
                true
            }
            None => false,
        })
    }
}

/// Minimise `objective` over `dofs` (updated in place), keeping the DOFs with
/// `fixed[i] == true` at their values.
///
/// argmin's L-BFGS keeps every curvature pair, also those with s.y <= 0 that an inexact
/// line search can leave near the round-off floor; the next direction may then not descend
/// and the line search stops. Such a stop restarts L-BFGS from the current point with an
/// empty history (at most `max_restarts` times, and only while the gradient keeps falling);
/// the report records the restarts and the final reason.
pub fn minimize<O: Objective>(
    objective: &mut O,
    dofs: &mut [f64],
    fixed: Option<&[bool]>,
    options: &RelaxOptions,
) -> Result<RelaxReport, RelaxError> {
    let n = objective.dof_count();
    if dofs.len() != n {
        return Err(RelaxError::DofLength {
            expected: n,
            got: dofs.len(),
        });
    }
    if let Some(f) = fixed {
        if f.len() != n {
            return Err(RelaxError::MaskLength {
                expected: n,
                got: f.len(),
            });
        }
    }
    let free_dofs = fixed.map_or(dofs.len(), |f| f.iter().filter(|&&f| !f).count());
    // Euclidean tolerance, as argmin's L-BFGS tests it.
    let tol = options.gradient_rms_tolerance_ev_per_a * (free_dofs.max(1) as f64).sqrt();
    let mut pc_start = std::time::Instant::now();
    let mut precond = match options.preconditioner {
        PreconditionerKind::None => None,
        PreconditionerKind::Shell => {
            match objective.preconditioner(dofs, fixed, options.preconditioner_stress) {
                Some(p) => Some(p.map_err(RelaxError::Solver)?),
                None => None,
            }
        }
    };
    let mut preconditioner_seconds = pc_start.elapsed().as_secs_f64();
    let mut rebuilds = 0;
    let mut searches = Searches::default();
    let cell = RefCell::new(AdapterState {
        objective,
        cache: None,
        evaluations: 0,
        scratch: vec![0.0; dofs.len()],
        anchor: dofs.to_vec(),
    });
    let problem = |sigma| Problem {
        sigma,
        fixed,
        state: &cell,
    };
    let mut iterations = 0;
    let mut restarts = 0;
    let mut last_stop = None;
    let mut previous_norm = f64::INFINITY;
    let (energy, gradient_norm, termination) = loop {
        let (energy, g) = problem(1.0)
            .evaluate(dofs)
            .map_err(|e| RelaxError::Model(Box::new(e)))?;
        if !energy.is_finite() {
            return Err(RelaxError::NonFinite { energy });
        }
        let gradient_norm = norm(&g);
        let stop = if gradient_norm < tol {
            // A stability check of the equilibrium ([`EscapeOptions::at_convergence`]): a
            // saddle is left along its unstable mode and the minimisation goes on.
            if let (Some(esc), Some(pc)) = (&options.escape, &precond) {
                if esc.at_convergence && searches.run(&cell, dofs, fixed, pc.as_ref(), esc)? {
                    last_stop = None;
                    continue;
                }
            }
            Some(Termination::Converged)
        } else if iterations >= options.max_iterations {
            Some(Termination::MaxIterations)
        } else if let Some(last) = &last_stop {
            // Restart only while it pays off.
            (restarts >= options.max_restarts || gradient_norm >= previous_norm).then(|| match last
            {
                Termination::Converged => {
                    Termination::Other("argmin converged above the tolerance".into())
                }
                other => other.clone(),
            })
        } else {
            None
        };
        if let Some(stop) = stop {
            break (energy, gradient_norm, stop);
        }
        if last_stop.is_some() {
            restarts += 1;
        }
        previous_norm = gradient_norm;
        let gmax = g.iter().fold(0.0f64, |m, g| m.max(g.abs()));
        // With a preconditioner its inverse sets the step length; without one, the first
        // step is scaled to move no DOF farther than first_step_a.
        let sigma = if precond.is_some() {
            1.0
        } else {
            (gmax / options.first_step_a).sqrt()
        };
        let p0: Vec<f64> = dofs.iter().map(|x| x * sigma).collect();
        // The width tolerance of L-BFGS-B's dcsrch (0.1, Zhu et al. 1997) rather than argmin's
        // 1e-10: an uncertainty interval that fine only buys evaluations at the noise floor.
        let linesearch = MoreThuenteLineSearch::new()
            .with_width_tolerance(options.line_search_width_tolerance)
            .map_err(|e| RelaxError::Solver(e.to_string()))?;
        // A preconditioned run goes in chunks: a minimisation still running after
        // `refresh_preconditioner_after` iterations has left the geometry P was built for
        // (buckling), so P is rebuilt where it stands and L-BFGS restarts from there.
        let max_iters = match &precond {
            Some(_) => {
                (options.max_iterations - iterations).min(options.refresh_preconditioner_after)
            }
            None => options.max_iterations - iterations,
        };
        let state = match &precond {
            Some(pc) => {
                let solver = PreconLbfgs::new(linesearch, pc.as_ref(), options.memory, tol);
                Executor::new(problem(sigma), solver)
                    .configure(|s| s.param(p0).max_iters(max_iters))
                    .run()
                    .map_err(|e| RelaxError::Solver(e.to_string()))?
                    .state
            }
            None => {
                let solver = LBFGS::new(linesearch, options.memory)
                    .with_tolerance_grad(tol / sigma)
                    .and_then(|s| s.with_tolerance_cost(0.0))
                    .map_err(|e| RelaxError::Solver(e.to_string()))?;
                Executor::new(problem(sigma), solver)
                    .configure(|s| s.param(p0).max_iters(max_iters))
                    .run()
                    .map_err(|e| RelaxError::Solver(e.to_string()))?
                    .state
            }
        };
        let state = &state;
        iterations += state.get_iter();
        // The last iterate; after a failed line search argmin has dropped it, and the best
        // (lowest-energy) iterate is the last accepted one.
        let p = state
            .get_param()
            .or(state.get_best_param())
            .ok_or_else(|| RelaxError::Solver("argmin returned no parameter vector".into()))?;
        unscale(p, sigma, fixed, &cell.borrow().anchor, dofs);
        if precond.is_some()
            && state.get_termination_reason() == Some(&TerminationReason::MaxItersReached)
            && iterations < options.max_iterations
        {
            pc_start = std::time::Instant::now();
            let mut st = cell.borrow_mut();
            st.objective.drop_preconditioner();
            if let Some(p) = st
                .objective
                .preconditioner(dofs, fixed, options.preconditioner_stress)
            {
                precond = Some(p.map_err(RelaxError::Solver)?);
            }
            preconditioner_seconds += pc_start.elapsed().as_secs_f64();
            rebuilds += 1;
            last_stop = None;
            drop(st);
            if let (Some(esc), Some(pc)) = (&options.escape, &precond) {
                searches.run(&cell, dofs, fixed, pc.as_ref(), esc)?;
            }
            continue;
        }
        last_stop = match state.get_termination_reason() {
            Some(TerminationReason::SolverConverged) => Some(Termination::Converged),
            Some(TerminationReason::MaxItersReached) => Some(Termination::MaxIterations),
            Some(TerminationReason::SolverExit(msg)) => {
                Some(Termination::LineSearchFailed(msg.clone()))
            }
            Some(other) => Some(Termination::Other(other.text().to_string())),
            None => Some(Termination::Other("not terminated".into())),
        };
    };
    let st = cell.into_inner();
    Ok(RelaxReport {
        energy_ev: energy,
        gradient_rms_ev_per_a: gradient_norm / (free_dofs.max(1) as f64).sqrt(),
        free_dofs,
        iterations,
        restarts,
        evaluations: st.evaluations,
        termination,
        preconditioner_seconds,
        preconditioner_rebuilds: rebuilds,
        escapes: searches.escapes,
        lowest_curvature: searches.lowest,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::lattice::{Chirality, ReferenceLattice};
    use crate::material::EnergyDensity;
    use crate::potential::{default_rebo_path, Cutoff, Rebo};
    use crate::shell::wall::{AxialEnds, WallMesh};

    /// A (5,5) cell: 6 columns, one periodic axial span of 2.5 A.
    pub(crate) fn small_wall() -> Wall {
        let rebo = Rebo::load(&default_rebo_path().unwrap(), Cutoff::MtbG2).unwrap();
        let ed = EnergyDensity::new(rebo, ReferenceLattice::new(1.4204, Chirality::new(5, 5)));
        let mesh = WallMesh {
            columns: 6,
            axial_spans: 1,
            ends: AxialEnds::Periodic,
            length_a: 2.5,
            quadrature: [2, 1],
            grading: None,
        };
        Wall::new(ed, mesh).unwrap()
    }

    #[test]
    fn cost_then_gradient_at_one_point_is_one_pass() {
        let wall = small_wall();
        let x = wall.cylinder(3.4, 1.0);
        let mut objective = WallObjective {
            wall: &wall,
            eta: wall.initial_shifts(),
        };
        let cell = RefCell::new(AdapterState {
            objective: &mut objective,
            cache: None,
            evaluations: 0,
            scratch: vec![0.0; x.len()],
            anchor: x.clone(),
        });
        let problem = Problem {
            sigma: 2.0,
            fixed: None,
            state: &cell,
        };
        let p: Vec<f64> = x.iter().map(|v| v * 2.0).collect();
        let e = problem.cost(&p).unwrap();
        let g = problem.gradient(&p).unwrap();
        assert_eq!(cell.borrow().evaluations, 1);
        // The gradient is with respect to p = 2 x.
        let mut eta = wall.initial_shifts();
        let mut gx = vec![0.0; x.len()];
        let ex = compute_wall_energy_gradient_into(&wall, &x, &mut eta, &mut gx).unwrap();
        assert!((e - ex).abs() < 1e-12 * ex.abs());
        for (a, b) in g.iter().zip(&gx) {
            assert!((a - b / 2.0).abs() < 1e-12);
        }
        let mut q = p.clone();
        q[0] += 1e-3;
        problem.gradient(&q).unwrap();
        problem.cost(&q).unwrap();
        assert_eq!(cell.borrow().evaluations, 2);
    }
}

//! Escape from an unstable equilibrium: the lowest curvature mode of the preconditioned
//! Hessian by Lanczos with finite-difference Hessian-vector products, and a step along it.
//!
//! Why: at a bifurcation the start of a load step sits near a saddle of the energy. Curvature
//! pairs with s.y <= 0 are not stored by L-BFGS ([`super::plbfgs`]), so it never models the
//! negative curvature; the buckling mode then grows from the imperfection by a small factor
//! per iteration, and the descent was thought to be why it takes hundreds to thousands of
//! iterations (the four-point bending scene's bifurcation step: 1,340 iterations; 162 once
//! the rollers' contact was in the preconditioner, [`super::precond`]). A direction of negative curvature,
//! followed until the energy rises, is meant to skip that growth (Nocedal & Wright,
//! Numerical Optimization, 2nd ed., section 4.3 and 7.1 on negative-curvature directions; the
//! dimer and Lanczos methods of saddle searches use the same lowest mode). Measured, the
//! searches at rebuilds do not shorten the DWCNT's post-buckling steps (README, "Unstable
//! modes"); the search at every converged equilibrium (`at_convergence`) is a stability
//! check that makes the critical load independent of the imperfection (tests/stability.rs).
//!
//! The eigenproblem is H v = theta P v with P the shell preconditioner, i.e. the spectrum of
//! M H with M = P^-1 (projected on the complement of the rigid-body motions, as
//! [`super::plbfgs::Precondition`] applies it). Lanczos runs on dual vectors p with the inner
//! product p^T M p, for which the operator p -> H M p is self-adjoint; the displacement
//! vectors q = M p come out of the same recursion, so no product with P itself is needed:
//!   q_j = M p_j,  r = H q_j,  alpha_j = q_j . r,  r -= alpha_j p_j + beta_{j-1} p_{j-1}
//!   (and against every earlier p_i: full reorthogonalisation),  z = M r,
//!   beta_j = sqrt(r . z),  p_{j+1} = r / beta_j,  q_{j+1} = z / beta_j.
//! The Ritz pair of the tridiagonal (alpha, beta) with the lowest value gives theta_min and the
//! mode v = sum_j y_j q_j. H q is the central difference of the gradient, two evaluations.

use super::plbfgs::{dot, Precondition};
use super::relax::Objective;

/// When and how a minimisation looks for an unstable mode.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EscapeOptions {
    /// Lanczos steps (each two gradient evaluations).
    #[serde(default = "default_lanczos_steps")]
    pub lanczos_steps: usize,
    /// Largest DOF change of the finite-difference probe of H q (A).
    #[serde(default = "default_probe_a")]
    pub probe_a: f64,
    /// A mode is unstable if its value theta (of P^-1 H, dimensionless; about 1 on the stiff
    /// modes that P models) is below minus this.
    #[serde(default = "default_threshold")]
    pub threshold: f64,
    /// Largest DOF change of the first trial step along the mode (A); the step is doubled
    /// while the energy falls, up to `max_step_a`.
    #[serde(default = "default_first_step_a")]
    pub first_step_a: f64,
    #[serde(default = "default_max_step_a")]
    pub max_step_a: f64,
    /// Searches allowed per minimisation.
    #[serde(default = "default_max_searches")]
    pub max_searches: usize,
    /// Unstable Ritz pairs tried per search, lowest first, until one lowers the energy (the
    /// lowest can be a kink of the energy rather than a smooth unstable mode: its curvature
    /// at the probe's scale is large and negative, but the energy rises one step along it).
    #[serde(default = "default_modes_tried")]
    pub modes_tried: usize,
    /// Also search at every converged equilibrium (a stability check; a saddle is left along
    /// its unstable mode and the minimisation goes on), not only at the rebuilds of a long
    /// minimisation. The first load step that escapes at convergence then marks the
    /// critical load, whatever the imperfection (searches at rebuilds count against
    /// `max_searches` too).
    #[serde(default)]
    pub at_convergence: bool,
}

fn default_lanczos_steps() -> usize {
    16
}
fn default_probe_a() -> f64 {
    1e-3
}
fn default_threshold() -> f64 {
    1e-3
}
fn default_first_step_a() -> f64 {
    0.05
}
fn default_max_step_a() -> f64 {
    1.6
}
fn default_max_searches() -> usize {
    2
}
fn default_modes_tried() -> usize {
    3
}

impl Default for EscapeOptions {
    fn default() -> Self {
        Self {
            lanczos_steps: default_lanczos_steps(),
            probe_a: default_probe_a(),
            threshold: default_threshold(),
            first_step_a: default_first_step_a(),
            max_step_a: default_max_step_a(),
            max_searches: default_max_searches(),
            modes_tried: default_modes_tried(),
            at_convergence: false,
        }
    }
}

impl EscapeOptions {
    /// The first field that is not physical, with what it should be.
    pub fn check(&self) -> Result<(), (&'static str, String, &'static str)> {
        if self.modes_tried == 0 {
            return Err((
                "modes_tried",
                "0".into(),
                "try at least 1 mode per search (3 is the default)",
            ));
        }
        if self.lanczos_steps < 2 {
            return Err((
                "lanczos_steps",
                self.lanczos_steps.to_string(),
                "at least 2 Lanczos steps (16 is the default)",
            ));
        }
        let positive = [
            ("probe_a", self.probe_a, "a probe step in A, e.g. 1e-3"),
            ("threshold", self.threshold, "a positive margin, e.g. 1e-3"),
            (
                "first_step_a",
                self.first_step_a,
                "a first step in A, e.g. 0.05",
            ),
            (
                "max_step_a",
                self.max_step_a,
                "a largest step in A, e.g. 1.6",
            ),
        ];
        for (field, v, fix) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err((field, format!("{v}"), fix));
            }
        }
        if self.max_step_a < self.first_step_a {
            return Err((
                "max_step_a",
                format!("{}", self.max_step_a),
                "at least first_step_a",
            ));
        }
        Ok(())
    }
}

/// One Ritz pair of P^-1 H.
#[derive(Debug, Clone)]
pub struct RitzPair {
    /// theta (dimensionless).
    pub value: f64,
    /// The mode v (displacements; zero on fixed DOFs), scaled to a largest entry of 1.
    pub direction: Vec<f64>,
}

/// The lowest Ritz pairs at a point, lowest first, and what they cost.
#[derive(Debug, Clone)]
pub struct LowModes {
    pub pairs: Vec<RitzPair>,
    /// Gradient evaluations spent.
    pub evaluations: usize,
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

fn zero_fixed(v: &mut [f64], fixed: Option<&[bool]>) {
    if let Some(f) = fixed {
        for (x, &f) in v.iter_mut().zip(f) {
            if f {
                *x = 0.0;
            }
        }
    }
}

/// A deterministic, well-spread start component (xorshift), so that a start gradient
/// orthogonal to the unstable mode (a perfectly symmetric state) still finds it.
fn spread(n: usize) -> Vec<f64> {
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        })
        .collect()
}

/// H q by central differences of the gradient at x +- eps q, eps = probe / max|q|.
fn hessian_times<O: Objective>(
    objective: &mut O,
    x: &[f64],
    q: &[f64],
    fixed: Option<&[bool]>,
    probe_a: f64,
) -> Result<Vec<f64>, O::Error> {
    let eps = probe_a / max_abs(q).max(f64::MIN_POSITIVE);
    let n = x.len();
    let mut xp = vec![0.0; n];
    let mut gp = vec![0.0; n];
    let mut gm = vec![0.0; n];
    for (o, (a, b)) in xp.iter_mut().zip(x.iter().zip(q)) {
        *o = a + eps * b;
    }
    objective.energy_gradient(&xp, &mut gp)?;
    for (o, (a, b)) in xp.iter_mut().zip(x.iter().zip(q)) {
        *o = a - eps * b;
    }
    objective.energy_gradient(&xp, &mut gm)?;
    let mut hq: Vec<f64> = gp
        .iter()
        .zip(&gm)
        .map(|(p, m)| (p - m) / (2.0 * eps))
        .collect();
    zero_fixed(&mut hq, fixed);
    Ok(hq)
}

/// The `count` lowest modes of P^-1 H at `x` (gradient `g`, zero on the fixed DOFs) by
/// `steps` Lanczos steps; see the module documentation.
#[allow(clippy::too_many_arguments)]
pub fn lowest_modes<O: Objective>(
    objective: &mut O,
    x: &[f64],
    g: &[f64],
    fixed: Option<&[bool]>,
    precond: &dyn Precondition,
    steps: usize,
    probe_a: f64,
    count: usize,
) -> LowModes {
    let n = x.len();
    // Start: the gradient's direction plus an equal share of spread, both unit length.
    let mut w = spread(n);
    zero_fixed(&mut w, fixed);
    let wn = dot(&w, &w).sqrt().max(f64::MIN_POSITIVE);
    let gn = dot(g, g).sqrt();
    for (wi, gi) in w.iter_mut().zip(g) {
        *wi /= wn;
        if gn > 0.0 {
            *wi += gi / gn;
        }
    }
    let mut z = precond.apply(&w);
    let mut beta = dot(&w, &z).max(0.0).sqrt();
    let mut p_vecs: Vec<Vec<f64>> = Vec::new();
    let mut q_vecs: Vec<Vec<f64>> = Vec::new();
    let mut alphas = Vec::new();
    let mut betas = Vec::new();
    let mut r = w;
    let mut evaluations = 0;
    for _ in 0..steps {
        if !(beta > 0.0 && beta.is_finite()) {
            break;
        }
        let p: Vec<f64> = r.iter().map(|v| v / beta).collect();
        let q: Vec<f64> = z.iter().map(|v| v / beta).collect();
        if !alphas.is_empty() {
            betas.push(beta);
        }
        // A probe outside the model's domain (an error or a non-finite gradient) ends the
        // Krylov space where it stands.
        evaluations += 2;
        let mut hq = match hessian_times(objective, x, &q, fixed, probe_a) {
            Ok(hq) if hq.iter().all(|v| v.is_finite()) => hq,
            _ => break,
        };
        let alpha = dot(&q, &hq);
        alphas.push(alpha);
        p_vecs.push(p);
        q_vecs.push(q);
        // Full reorthogonalisation (twice is enough) in the M inner product: <p_i, r>_M = q_i . r.
        for _ in 0..2 {
            for (pi, qi) in p_vecs.iter().zip(&q_vecs) {
                let c = dot(qi, &hq);
                for (h, pv) in hq.iter_mut().zip(pi) {
                    *h -= c * pv;
                }
            }
        }
        r = hq;
        z = precond.apply(&r);
        beta = dot(&r, &z).max(0.0).sqrt();
        // A breakdown relative to the operator's scale: the Krylov space is invariant.
        if beta <= 1e-12 * alphas.iter().fold(0.0f64, |m, a| m.max(a.abs())) {
            beta = 0.0;
        }
    }
    let k = alphas.len();
    if k == 0 {
        return LowModes {
            pairs: Vec::new(),
            evaluations,
        };
    }
    let t = nalgebra::DMatrix::from_fn(k, k, |i, j| {
        if i == j {
            alphas[i]
        } else if i + 1 == j {
            betas[i]
        } else if j + 1 == i {
            betas[j]
        } else {
            0.0
        }
    });
    let eig = nalgebra::SymmetricEigen::new(t);
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let pairs = order
        .into_iter()
        .take(count.max(1))
        .map(|i| {
            let y = eig.eigenvectors.column(i);
            let mut direction = vec![0.0; n];
            for (j, qj) in q_vecs.iter().enumerate() {
                for (d, qv) in direction.iter_mut().zip(qj) {
                    *d += y[j] * qv;
                }
            }
            let scale = max_abs(&direction).max(f64::MIN_POSITIVE);
            for d in direction.iter_mut() {
                *d /= scale;
            }
            RitzPair {
                value: eig.eigenvalues[i],
                direction,
            }
        })
        .collect();
    LowModes { pairs, evaluations }
}

/// The state reached by following a mode.
#[derive(Debug, Clone)]
pub struct ModeStep {
    pub x: Vec<f64>,
    pub energy: f64,
}

/// Follow `direction` (largest entry 1) from `x` (energy `e0`, gradient `g`) downhill: the
/// sign that descends along g (either if g . v = 0), steps of first_step_a doubled while the
/// energy falls, up to max_step_a; the lowest state met, or `None` if none is below e0, and
/// the evaluations spent. A trial outside the model's domain (an error or a non-finite
/// energy) ends the search.
pub fn follow_mode<O: Objective>(
    objective: &mut O,
    x: &[f64],
    e0: f64,
    g: &[f64],
    direction: &[f64],
    options: &EscapeOptions,
) -> (Option<ModeStep>, usize) {
    let sign = if dot(g, direction) > 0.0 { -1.0 } else { 1.0 };
    let n = x.len();
    let mut grad = vec![0.0; n];
    let mut trial = vec![0.0; n];
    let mut best: Option<ModeStep> = None;
    let mut step = options.first_step_a;
    let mut evaluations = 0;
    let mut last = e0;
    while step <= options.max_step_a * (1.0 + 1e-12) {
        for (t, (a, d)) in trial.iter_mut().zip(x.iter().zip(direction)) {
            *t = a + sign * step * d;
        }
        evaluations += 1;
        let e = match objective.energy_gradient(&trial, &mut grad) {
            Ok(e) if e.is_finite() => e,
            _ => break,
        };
        if e >= last {
            break;
        }
        last = e;
        best = Some(ModeStep {
            x: trial.clone(),
            energy: e,
        });
        step *= 2.0;
    }
    (best, evaluations)
}

/// What one search found and did.
#[derive(Debug, Clone)]
pub struct Escape {
    /// The lowest Ritz value met.
    pub lowest: f64,
    /// The state reached along the first unstable mode that lowered the energy, if any.
    pub step: Option<ModeStep>,
    pub evaluations: usize,
}

/// One search at `x` (energy `e0`, gradient `g`, zero on the fixed DOFs): the lowest
/// `options.modes_tried` Ritz pairs, then each one below -threshold followed downhill in
/// turn until one lowers the energy. A search never fails: a probe outside the model's
/// domain shortens the Lanczos run or ends the walk along a mode.
pub fn escape<O: Objective>(
    objective: &mut O,
    x: &[f64],
    e0: f64,
    g: &[f64],
    fixed: Option<&[bool]>,
    precond: &dyn Precondition,
    options: &EscapeOptions,
) -> Escape {
    let modes = lowest_modes(
        objective,
        x,
        g,
        fixed,
        precond,
        options.lanczos_steps,
        options.probe_a,
        options.modes_tried,
    );
    let mut evaluations = modes.evaluations;
    let lowest = modes.pairs.first().map_or(f64::NAN, |p| p.value);
    for pair in modes.pairs.iter().filter(|p| p.value < -options.threshold) {
        let (step, spent) = follow_mode(objective, x, e0, g, &pair.direction, options);
        evaluations += spent;
        if step.is_some() {
            return Escape {
                lowest,
                step,
                evaluations,
            };
        }
    }
    Escape {
        lowest,
        step: None,
        evaluations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// E = sum_i k_i x_i^2 / 2 + c (x_0^4 / 4): a saddle at 0 when k_0 < 0, minima at
    /// x_0 = +- sqrt(-k_0 / c).
    struct Quartic {
        k: Vec<f64>,
        c: f64,
    }

    impl Objective for Quartic {
        type Error = std::convert::Infallible;
        fn dof_count(&self) -> usize {
            self.k.len()
        }
        fn energy_gradient(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, Self::Error> {
            let mut e = 0.0;
            for (i, (&xi, &ki)) in x.iter().zip(&self.k).enumerate() {
                e += 0.5 * ki * xi * xi;
                grad[i] = ki * xi;
            }
            e += self.c * x[0].powi(4) / 4.0;
            grad[0] += self.c * x[0].powi(3);
            Ok(e)
        }
    }

    struct Diagonal(Vec<f64>);
    impl Precondition for Diagonal {
        fn apply(&self, g: &[f64]) -> Vec<f64> {
            g.iter().zip(&self.0).map(|(g, p)| g / p).collect()
        }
    }

    #[test]
    fn lanczos_finds_the_lowest_generalised_eigenvalue() {
        // H = diag(k), P = diag(p): the eigenvalues of P^-1 H are k_i / p_i.
        let n = 40;
        let k: Vec<f64> = (0..n).map(|i| 1.0 + i as f64 * 3.0).collect();
        let p: Vec<f64> = (0..n).map(|i| 0.5 + (i % 7) as f64).collect();
        let mut k_saddle = k.clone();
        k_saddle[17] = -0.3;
        let mut obj = Quartic {
            k: k_saddle.clone(),
            c: 0.0,
        };
        let x = vec![0.0; n];
        let g = vec![0.0; n];
        let modes = lowest_modes(&mut obj, &x, &g, None, &Diagonal(p.clone()), 30, 1e-3, 2);
        assert_eq!(modes.evaluations, 60);
        let mode = &modes.pairs[0];
        let exact = -0.3 / p[17];
        assert!(
            (mode.value - exact).abs() < 1e-8,
            "{} vs {exact}",
            mode.value
        );
        // The second lowest: 1 / 0.5 (i = 0) against 4 / 1.5 (i = 1) and the others.
        let second = (0..n)
            .filter(|&i| i != 17)
            .map(|i| k[i] / p[i])
            .fold(f64::INFINITY, f64::min);
        assert!((modes.pairs[1].value - second).abs() < 1e-6, "{modes:?}");
        // The mode is the 18th unit vector (a Ritz vector converges as the square root of its
        // value: 1e-8 in the value, ~1e-4 in the vector).
        for (i, d) in mode.direction.iter().enumerate() {
            let want = if i == 17 { 1.0 } else { 0.0 };
            assert!((d.abs() - want).abs() < 1e-4, "entry {i}: {d}");
        }
    }

    #[test]
    fn fixed_dofs_stay_out_of_the_mode() {
        let n = 12;
        let mut k: Vec<f64> = (0..n).map(|i| 2.0 + i as f64).collect();
        k[3] = -5.0; // unstable but held
        k[8] = -1.0;
        let mut fixed = vec![false; n];
        fixed[3] = true;
        struct Masked(Vec<bool>);
        impl Precondition for Masked {
            fn apply(&self, g: &[f64]) -> Vec<f64> {
                g.iter()
                    .zip(&self.0)
                    .map(|(g, &f)| if f { 0.0 } else { *g })
                    .collect()
            }
        }
        let mut obj = Quartic { k, c: 0.0 };
        let x = vec![0.0; n];
        let mode = lowest_modes(
            &mut obj,
            &x,
            &vec![0.0; n],
            Some(&fixed),
            &Masked(fixed.clone()),
            n,
            1e-3,
            1,
        )
        .pairs
        .remove(0);
        assert!((mode.value + 1.0).abs() < 1e-8, "{}", mode.value);
        assert_eq!(mode.direction[3], 0.0);
        assert!((mode.direction[8].abs() - 1.0).abs() < 1e-8);
    }

    #[test]
    fn following_the_mode_reaches_the_well() {
        // Saddle at 0 along x_0 (k_0 = -1, c = 1): wells at x_0 = +-1, depth 1/4.
        let mut obj = Quartic {
            k: vec![-1.0, 2.0, 3.0],
            c: 1.0,
        };
        let x = vec![1e-4, 0.0, 0.0];
        let mut g = vec![0.0; 3];
        let e0 = obj.energy_gradient(&x, &mut g).unwrap();
        let mode = lowest_modes(&mut obj, &x, &g, None, &Diagonal(vec![1.0; 3]), 3, 1e-4, 1)
            .pairs
            .remove(0);
        assert!((mode.value + 1.0).abs() < 1e-6, "{}", mode.value);
        let (step, evaluations) = follow_mode(
            &mut obj,
            &x,
            e0,
            &g,
            &mode.direction,
            &EscapeOptions::default(),
        );
        let step = step.expect("the energy falls along the mode");
        // Steps 0.05, 0.1, ..., 0.8 fall, 1.6 rises: 0.8 + 1e-4 from the saddle, on the side
        // the gradient points away from.
        assert!((step.x[0] - 0.8001).abs() < 1e-9, "{:?}", step.x);
        assert!(step.energy < e0 - 0.2);
        assert_eq!(evaluations, 6);
        // At a minimum there is nothing to follow.
        let xm = vec![1.0, 0.0, 0.0];
        let em = obj.energy_gradient(&xm, &mut g).unwrap();
        let mode = lowest_modes(&mut obj, &xm, &g, None, &Diagonal(vec![1.0; 3]), 3, 1e-4, 1)
            .pairs
            .remove(0);
        assert!(mode.value > 1.9, "{}", mode.value);
        assert!(follow_mode(
            &mut obj,
            &xm,
            em,
            &g,
            &mode.direction,
            &EscapeOptions::default()
        )
        .0
        .is_none());
    }

    /// On a real wall (a compressed (5,5) cell), the Lanczos value is the lowest eigenvalue of
    /// the Hessian assembled column by column from the same central differences (an
    /// independent dense reference), and the energy's own second difference along the mode
    /// gives it back.
    #[test]
    fn on_a_compressed_wall_the_value_is_the_lowest_eigenvalue() {
        use crate::shell::relax::WallObjective;
        let wall = crate::shell::relax::tests::small_wall();
        let mut x = wall.cylinder(3.4, 0.97);
        // A small non-symmetric perturbation, so that no eigenvalue is degenerate by symmetry.
        for (k, v) in x.iter_mut().enumerate() {
            *v += 1e-3 * ((k * 7 % 11) as f64 - 5.0) / 5.0;
        }
        let mut obj = WallObjective {
            wall: &wall,
            eta: wall.initial_shifts(),
        };
        let n = x.len();
        let mut g = vec![0.0; n];
        let e0 = obj.energy_gradient(&x, &mut g).unwrap();
        let identity = Diagonal(vec![1.0; n]);
        let mode = lowest_modes(&mut obj, &x, &g, None, &identity, n, 1e-4, 1)
            .pairs
            .remove(0);
        // Dense reference: H e_i by the same central difference, symmetrised.
        let mut h = nalgebra::DMatrix::zeros(n, n);
        for i in 0..n {
            let mut e = vec![0.0; n];
            e[i] = 1.0;
            let col = hessian_times(&mut obj, &x, &e, None, 1e-4).unwrap();
            for (j, c) in col.iter().enumerate() {
                h[(j, i)] = *c;
            }
        }
        let h = (&h + h.transpose()) * 0.5;
        let scale = h.diagonal().iter().fold(0.0f64, |m, d| m.max(d.abs()));
        let lowest = nalgebra::SymmetricEigen::new(h)
            .eigenvalues
            .iter()
            .fold(f64::INFINITY, |m, &v| m.min(v));
        assert!(
            (mode.value - lowest).abs() < 1e-6 * scale,
            "Lanczos {} vs dense {lowest} (diagonal scale {scale})",
            mode.value
        );
        // v^T H v / v^T v from energies only.
        let v = &mode.direction;
        let t = 1e-3;
        let shifted = |obj: &mut WallObjective, sign: f64| {
            let xs: Vec<f64> = x.iter().zip(v).map(|(a, d)| a + sign * t * d).collect();
            let mut gs = vec![0.0; n];
            obj.energy_gradient(&xs, &mut gs).unwrap()
        };
        let (ep, em) = (shifted(&mut obj, 1.0), shifted(&mut obj, -1.0));
        let curvature = (ep + em - 2.0 * e0) / (t * t) / dot(v, v);
        assert!(
            (curvature - mode.value).abs() < 1e-4 * scale,
            "energy curvature {curvature} vs {}",
            mode.value
        );
    }

    /// The lowest mode a narrow well (whose energy rises one first step along it), the next a
    /// wide one: the search skips the first and takes the second.
    #[test]
    fn a_mode_whose_energy_rises_at_once_is_skipped() {
        struct TwoWells;
        impl Objective for TwoWells {
            type Error = std::convert::Infallible;
            fn dof_count(&self) -> usize {
                3
            }
            fn energy_gradient(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, Self::Error> {
                // x0: -25 x^2 + 1e6 x^4 (wells at +-0.0035); x1: -x^2/2 + x^4/4; x2: x^2.
                g[0] = -50.0 * x[0] + 4e6 * x[0].powi(3);
                g[1] = -x[1] + x[1].powi(3);
                g[2] = 2.0 * x[2];
                Ok(-25.0 * x[0].powi(2)
                    + 1e6 * x[0].powi(4)
                    + (-0.5 * x[1].powi(2) + 0.25 * x[1].powi(4))
                    + x[2].powi(2))
            }
        }
        let mut obj = TwoWells;
        let x = vec![1e-5, 1e-4, 0.0];
        let mut g = vec![0.0; 3];
        let e0 = obj.energy_gradient(&x, &mut g).unwrap();
        let options = EscapeOptions {
            lanczos_steps: 3,
            probe_a: 1e-5,
            ..EscapeOptions::default()
        };
        let found = escape(
            &mut obj,
            &x,
            e0,
            &g,
            None,
            &Diagonal(vec![1.0; 3]),
            &options,
        );
        assert!((found.lowest + 50.0).abs() < 1e-2, "{found:?}");
        let step = found.step.expect("the wide well is found");
        assert!((step.x[1] - 0.8001).abs() < 1e-9, "{:?}", step.x);
        assert!(step.x[0].abs() < 1e-4, "{:?}", step.x);
        // Lanczos 6, one trial along the narrow well, six along the wide one.
        assert_eq!(found.evaluations, 6 + 1 + 6);
        // With one mode tried, nothing lowers the energy.
        let one = EscapeOptions {
            modes_tried: 1,
            ..options
        };
        let found = escape(&mut obj, &x, e0, &g, None, &Diagonal(vec![1.0; 3]), &one);
        assert!(found.step.is_none());
    }

    /// Through [`crate::shell::relax::minimize`]: started exactly on the saddle (zero
    /// gradient) L-BFGS stops there at once; with the stability check at convergence it
    /// leaves along the unstable mode and ends in a well, and the report says so.
    #[test]
    fn a_minimisation_started_on_a_saddle_ends_in_a_well_with_the_check() {
        use crate::shell::relax::{minimize, PreconditionerKind, RelaxOptions, Termination};
        struct Saddle(Quartic);
        impl Objective for Saddle {
            type Error = std::convert::Infallible;
            fn dof_count(&self) -> usize {
                self.0.dof_count()
            }
            fn energy_gradient(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, Self::Error> {
                self.0.energy_gradient(x, g)
            }
            fn preconditioner(
                &mut self,
                _x: &[f64],
                _fixed: Option<&[bool]>,
                _stress: f64,
            ) -> Option<Result<std::sync::Arc<dyn Precondition>, String>> {
                Some(Ok(std::sync::Arc::new(Diagonal(vec![1.0, 2.0, 3.0]))))
            }
        }
        let run = |check: bool| {
            let mut obj = Saddle(Quartic {
                k: vec![-1.0, 2.0, 3.0],
                c: 1.0,
            });
            let mut x = vec![0.0, 0.3, -0.2];
            // The x1, x2 parts relax; x0 sits on the saddle with zero force.
            let options = RelaxOptions {
                preconditioner: PreconditionerKind::Shell,
                gradient_rms_tolerance_ev_per_a: 1e-9,
                escape: Some(EscapeOptions {
                    lanczos_steps: 3,
                    probe_a: 1e-4,
                    at_convergence: check,
                    ..EscapeOptions::default()
                }),
                ..RelaxOptions::default()
            };
            let report = minimize(&mut obj, &mut x, None, &options).unwrap();
            (x, report)
        };
        let (x, report) = run(false);
        assert_eq!(report.termination, Termination::Converged);
        assert_eq!(x[0], 0.0);
        assert_eq!(report.escapes, 0);
        assert!(report.lowest_curvature.is_none());
        let (x, report) = run(true);
        assert_eq!(report.termination, Termination::Converged);
        assert!((x[0].abs() - 1.0).abs() < 1e-6, "{x:?}");
        assert!((report.energy_ev + 0.25).abs() < 1e-9, "{report:?}");
        assert_eq!(report.escapes, 1);
        // The second search, at the well: stable, theta = min(2 / 1, 2 / 2, 3 / 3) = 1.
        let theta = report.lowest_curvature.unwrap();
        assert!((theta - 1.0).abs() < 1e-6, "{theta}");
    }
}

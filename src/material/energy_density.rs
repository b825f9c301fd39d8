//! The wall energy density W(C, K) = min over eta of E_site(C, K, eta) / Omega_0.
//!
//! E_site is the REBO-II energy of a sublattice-A atom whose neighbourhood is built by the
//! exponential Cauchy-Born map from the same base atom: the three neighbours at a(A_m + eta),
//! the six second neighbours at a(A_m - A_n), m != n (never sums of separate chords).
//! Omega_0 = (3 sqrt 3 / 4) a0^2 is the reference area per atom, so W is per reference area
//! (eV/A^2). Both sublattices give the same site energy by symmetry (a half-turn about the
//! normal maps one onto the other).
//!
//! Derivatives come from forward-mode automatic differentiation (num-dual) over the eight
//! inputs (C_xx, C_yy, C_xy, K_xx, K_yy, K_xy, eta_1, eta_2). At the relaxed shift the
//! envelope theorem gives S = 2 dW/dC and M = dW/dK directly; the tangent needs the Schur
//! complement of the shift block.

use nalgebra::{SMatrix, SVector};
use num_dual::{gradient, hessian, DualNum};

use crate::lattice::{LocalFrame, MetricError, ReferenceLattice};
use crate::math::{GVec3, Sym2, Vec2};
use crate::potential::rebo::others;
use crate::potential::{Rebo, TopologyError};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MaterialError {
    #[error(transparent)]
    Topology(#[from] TopologyError),
    #[error(transparent)]
    Metric(#[from] MetricError),
    #[error("inner relaxation of the sublattice shift did not converge in {iterations} Newton steps (|dW/deta| = {residual:.3e} eV/A^3) at C = {c:?}, K = {k:?}")]
    InnerRelaxation {
        iterations: usize,
        residual: f64,
        c: Sym2,
        k: Sym2,
    },
    #[error("non-finite energy density at C = {c:?}, K = {k:?}, eta = {eta:?}")]
    NotFinite { c: Sym2, k: Sym2, eta: [f64; 2] },
}

/// W, its derivatives and the relaxed shift at one (C, K).
#[derive(Debug, Clone, Copy)]
pub struct Evaluation {
    /// W (eV/A^2 of reference area).
    pub w: f64,
    /// S = 2 dW/dC (second Piola-Kirchhoff membrane stress, eV/A^2).
    pub s: Sym2,
    /// M = dW/dK (bending moment per reference length, eV/A).
    pub m: Sym2,
    /// The sublattice shift used (A, reference coordinates).
    pub eta: Vec2,
    /// dW/deta at `eta` (eV/A^3): zero up to the relaxation tolerance when relaxed.
    pub w_eta: Vec2,
    /// Newton steps the inner relaxation took (0 for a frozen shift or a warm start that
    /// was already converged).
    pub newton_steps: usize,
}

/// The warm start of the inner shift at one material point, kept between evaluations: the
/// last relaxed shift and the inverse shift Hessian its chord iteration used. Reusing the
/// Hessian skips its two finite-difference evaluations after small changes of (C, K); a
/// stale one that no longer contracts is replaced.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ShiftGuess {
    pub eta: Vec2,
    h_inv: Option<nalgebra::Matrix2<f64>>,
}

impl ShiftGuess {
    pub fn new(eta: Vec2) -> Self {
        Self { eta, h_inv: None }
    }
}

impl Evaluation {
    /// dW with respect to the eight variables (C_xx, C_yy, C_xy, K_xx, K_yy, K_xy, eta_1,
    /// eta_2), each off-diagonal component a single variable standing for both entries.
    pub fn gradient(&self) -> [f64; 8] {
        [
            0.5 * self.s.xx,
            0.5 * self.s.yy,
            self.s.xy,
            self.m.xx,
            self.m.yy,
            2.0 * self.m.xy,
            self.w_eta.x,
            self.w_eta.y,
        ]
    }
}

/// The material tangent with the inner shift relaxed: d^2 W / d(C, K)^2 as a 6x6 matrix over
/// (C_xx, C_yy, C_xy, K_xx, K_yy, K_xy), derivatives with respect to these components
/// (the off-diagonal component counted once).
pub type Tangent = SMatrix<f64, 6, 6>;

/// The deformed neighbourhood of a base atom: its three neighbours and, for each, that
/// neighbour's two other neighbours (positions relative to the base atom).
pub type Neighbourhood<S> = ([GVec3<S>; 3], [[GVec3<S>; 2]; 3]);

/// Default Newton tolerance on |dW/deta| (eV/A^3); W changes by O(residual^2) below it, S and
/// M by O(residual).
pub const SHIFT_TOL: f64 = 1e-11;
/// The looser tolerance the shell solver uses ([`EnergyDensity::with_shift_tolerance`]): W
/// errs by ~1e-19 eV/A^2 and S, M by ~1e-9 relative, far below the solver's gradient
/// tolerance, and it saves one chord step at most points after each load increment (about
/// 30 % of the intra-wall time). The material's own tests keep [`SHIFT_TOL`]: moduli by
/// stress differences at strain steps of 1e-5 need it.
pub const SHELL_SHIFT_TOL: f64 = 1e-9;
const MAX_NEWTON: usize = 50;

/// The energy density of one wall: REBO-II on a graphene lattice of given orientation.
#[derive(Debug, Clone)]
pub struct EnergyDensity {
    pub rebo: Rebo,
    pub lattice: ReferenceLattice,
    /// Bond vectors A_m and second-neighbour vectors A_m - A_n (n in others(m)).
    bonds: [Vec2; 3],
    second: [[Vec2; 2]; 3],
    shift_tol: f64,
}

impl EnergyDensity {
    /// The same density with Newton tolerance `tol` on |dW/deta| (eV/A^3).
    pub fn with_shift_tolerance(mut self, tol: f64) -> Self {
        self.shift_tol = tol;
        self
    }

    pub fn shift_tolerance(&self) -> f64 {
        self.shift_tol
    }

    pub fn new(rebo: Rebo, lattice: ReferenceLattice) -> Self {
        let bonds = lattice.bonds;
        let second = std::array::from_fn(|m| {
            let (a, b) = others(m);
            [bonds[m] - bonds[a], bonds[m] - bonds[b]]
        });
        Self {
            shift_tol: SHIFT_TOL,
            rebo,
            lattice,
            bonds,
            second,
        }
    }

    /// The deformed neighbourhood of the base atom (positions relative to it).
    pub fn neighbourhood<S: DualNum<f64> + Copy>(
        &self,
        c: [S; 3],
        k: [S; 3],
        eta: [S; 2],
    ) -> Result<Neighbourhood<S>, MetricError> {
        let frame = LocalFrame::new(c, k)?;
        Ok((self.first_chords(&frame, eta), self.second_chords(&frame)))
    }

    /// The three bonds of the base atom in `frame`, at the sublattice shift `eta`.
    fn first_chords<S: DualNum<f64> + Copy>(
        &self,
        frame: &LocalFrame<S>,
        eta: [S; 2],
    ) -> [GVec3<S>; 3] {
        std::array::from_fn(|m| frame.map(self.bonds[m], eta))
    }

    /// The six second-neighbour chords in `frame` (mapped at zero shift: they join atoms of
    /// one sublattice).
    fn second_chords<S: DualNum<f64> + Copy>(&self, frame: &LocalFrame<S>) -> [[GVec3<S>; 2]; 3] {
        let zero = [S::zero(); 2];
        std::array::from_fn(|m| {
            [
                frame.map(self.second[m][0], zero),
                frame.map(self.second[m][1], zero),
            ]
        })
    }

    /// Site energy per atom (eV) at a given shift.
    pub fn site_energy<S: DualNum<f64> + Copy>(
        &self,
        c: [S; 3],
        k: [S; 3],
        eta: [S; 2],
    ) -> Result<S, MaterialError> {
        let (first, second) = self.neighbourhood(c, k, eta)?;
        Ok(self.rebo.site_energy(&first, &second)?)
    }

    /// W(C, K; eta) at a given shift (eV/A^2), generic for automatic differentiation.
    pub fn w_at<S: DualNum<f64> + Copy>(
        &self,
        c: [S; 3],
        k: [S; 3],
        eta: [S; 2],
    ) -> Result<S, MaterialError> {
        Ok(self.site_energy(c, k, eta)? / self.lattice.area_per_atom())
    }

    /// W and all its first derivatives at a fixed shift.
    ///
    /// Fully bonded sites (the common case) take the fast route: the neighbourhood is mapped
    /// with forward-mode duals over the eight inputs, and the site energy is differentiated
    /// in reverse mode with respect to the nine neighbour vectors
    /// ([`Rebo::site_energy_gradient`]); the two are contracted. Otherwise forward-mode AD
    /// runs through everything.
    pub fn evaluate_at_shift(
        &self,
        c: Sym2,
        k: Sym2,
        eta: Vec2,
    ) -> Result<Evaluation, MaterialError> {
        let frame = self.dual_frame(c, k)?;
        self.evaluate_in(&frame, c, k, eta)
    }

    /// [`Self::evaluate_at_shift`] with the (C, K) part of the neighbourhood computed once
    /// ([`Self::dual_frame`]): the inner relaxation calls it at one (C, K) and several shifts.
    fn evaluate_in(
        &self,
        frame: &DualFrame,
        c: Sym2,
        k: Sym2,
        eta: Vec2,
    ) -> Result<Evaluation, MaterialError> {
        let (w, g) = match self.gradient_fast(frame, eta)? {
            Some(wg) => wg,
            None => {
                let (w, g) = gradient(
                    |x| self.w_at([x[0], x[1], x[2]], [x[3], x[4], x[5]], [x[6], x[7]]),
                    &variables(c, k, eta),
                )?;
                (w, g.into())
            }
        };
        if !w.is_finite() || g.iter().any(|v| !v.is_finite()) {
            return Err(MaterialError::NotFinite {
                c,
                k,
                eta: [eta.x, eta.y],
            });
        }
        Ok(Evaluation {
            w,
            // S_ab = 2 dW/dC_ab; the xy variable stands for both C_12 and C_21.
            s: Sym2::new(2.0 * g[0], 2.0 * g[1], g[2]),
            // M_ab = dW/dK_ab; likewise for K_xy.
            m: Sym2::new(g[3], g[4], 0.5 * g[5]),
            eta,
            w_eta: Vec2::new(g[6], g[7]),
            newton_steps: 0,
        })
    }

    /// The shift-independent part of the neighbourhood at (C, K), in forward-mode duals over
    /// the eight inputs: the local frame and the six second-neighbour chords (which are
    /// mapped at zero shift).
    fn dual_frame(&self, c: Sym2, k: Sym2) -> Result<DualFrame, MaterialError> {
        let x = [c.xx, c.yy, c.xy, k.xx, k.yy, k.xy];
        let v: [D8; 6] = std::array::from_fn(|i| dual_variable(x[i], i));
        let frame = LocalFrame::new([v[0], v[1], v[2]], [v[3], v[4], v[5]])?;
        let second = self.second_chords(&frame);
        let second_re = second.map(|pair| pair.map(|p| dual_re(&p)));
        Ok(DualFrame {
            frame,
            second,
            second_re,
        })
    }

    /// W and dW/d(C, K, eta) by forward-mode kinematics and the reverse-mode site energy;
    /// `None` if the site is not fully bonded.
    fn gradient_fast(
        &self,
        f: &DualFrame,
        eta: Vec2,
    ) -> Result<Option<(f64, [f64; 8])>, MaterialError> {
        let shift = [dual_variable(eta.x, 6), dual_variable(eta.y, 7)];
        let first = self.first_chords(&f.frame, shift);
        let f_re: [GVec3<f64>; 3] = first.map(|p| dual_re(&p));
        let Some(sg) = self.rebo.site_energy_gradient(&f_re, &f.second_re)? else {
            return Ok(None);
        };
        let mut g = [0.0; 8];
        let mut add = |p: &GVec3<D8>, bar: &crate::math::Vec3| {
            for (comp, b) in [(&p.x, bar.x), (&p.y, bar.y), (&p.z, bar.z)] {
                let d = comp
                    .eps
                    .unwrap_generic(nalgebra::Const::<8>, nalgebra::Const::<1>);
                for (gi, di) in g.iter_mut().zip(d.iter()) {
                    *gi += b * di;
                }
            }
        };
        for ((p, bar), (pair, bars)) in first
            .iter()
            .zip(&sg.first)
            .zip(f.second.iter().zip(&sg.second))
        {
            add(p, bar);
            add(&pair[0], &bars[0]);
            add(&pair[1], &bars[1]);
        }
        let area = self.lattice.area_per_atom();
        Ok(Some((sg.energy / area, g.map(|v| v / area))))
    }

    /// Relax the shift by Newton's method from `eta0` (warm start) at fixed (C, K).
    pub fn relax_shift(
        &self,
        c: Sym2,
        k: Sym2,
        eta0: Vec2,
    ) -> Result<(Vec2, usize), MaterialError> {
        let cc = c.as_array();
        let kk = k.as_array();
        let mut eta = eta0;
        let mut last_residual = f64::INFINITY;
        for step in 0..MAX_NEWTON {
            let (w, g, h) = hessian(
                |e| {
                    let cs = cc.map(|v| v.into());
                    let ks = kk.map(|v| v.into());
                    self.w_at(cs, ks, [e[0], e[1]])
                },
                &SVector::<f64, 2>::from([eta.x, eta.y]),
            )?;
            let residual = g.norm();
            last_residual = residual;
            if !w.is_finite() || !residual.is_finite() {
                return Err(MaterialError::NotFinite {
                    c,
                    k,
                    eta: [eta.x, eta.y],
                });
            }
            if residual < self.shift_tol {
                return Ok((eta, step));
            }
            // Newton step; if the shift Hessian is not positive definite, a gradient step.
            let det = h[(0, 0)] * h[(1, 1)] - h[(0, 1)] * h[(1, 0)];
            let dir = if h[(0, 0)] > 0.0 && det > 0.0 {
                let inv =
                    nalgebra::Matrix2::new(h[(1, 1)], -h[(0, 1)], -h[(1, 0)], h[(0, 0)]) / det;
                -(inv * g)
            } else {
                -g / (h.norm().max(1.0))
            };
            // Backtrack on W to keep the step safe far from the minimum.
            let mut t = 1.0;
            let mut accepted = false;
            for _ in 0..30 {
                let trial = eta + Vec2::new(dir[0], dir[1]) * t;
                match self.w_at(cc, kk, [trial.x, trial.y]) {
                    Ok(wt)
                        if wt.is_finite() && wt <= w + 1e-4 * t * g.dot(&dir) + 1e-15 * w.abs() =>
                    {
                        eta = trial;
                        accepted = true;
                        break;
                    }
                    _ => t *= 0.5,
                }
            }
            if !accepted {
                break;
            }
        }
        Err(MaterialError::InnerRelaxation {
            iterations: MAX_NEWTON,
            residual: last_residual,
            c,
            k,
        })
    }

    /// W, S and M with the shift relaxed, warm-started from `eta_guess` (updated in place).
    ///
    /// A warm start that is already relaxed costs one gradient evaluation. Otherwise the
    /// shift Hessian is computed once at the guess and chord-Newton steps (each one gradient
    /// evaluation, which also yields S and M) follow; if they stop contracting, full Newton
    /// with backtracking takes over.
    pub fn evaluate(
        &self,
        c: Sym2,
        k: Sym2,
        eta_guess: &mut Vec2,
    ) -> Result<Evaluation, MaterialError> {
        let mut guess = ShiftGuess::new(*eta_guess);
        let e = self.evaluate_warm(c, k, &mut guess)?;
        *eta_guess = guess.eta;
        Ok(e)
    }

    /// [`EnergyDensity::evaluate`] with a warm start that also carries the chord Hessian.
    pub fn evaluate_warm(
        &self,
        c: Sym2,
        k: Sym2,
        guess: &mut ShiftGuess,
    ) -> Result<Evaluation, MaterialError> {
        let frame = self.dual_frame(c, k)?;
        let mut e = self.evaluate_in(&frame, c, k, guess.eta)?;
        if e.w_eta.norm() < self.shift_tol {
            return Ok(e);
        }
        let mut steps = 0;
        // First the cached Hessian (if any), then a fresh one if the cached one stalls.
        for fresh in [false, true] {
            let h_inv = match (fresh, guess.h_inv) {
                (false, Some(h)) => h,
                (false, None) => continue,
                (true, _) => {
                    let Some(h) = self.shift_hessian_fd(&frame, c, k, &e)?.and_then(|h| {
                        (h[(0, 0)] > 0.0 && h.determinant() > 0.0)
                            .then(|| h.try_inverse())
                            .flatten()
                    }) else {
                        break;
                    };
                    guess.h_inv = Some(h);
                    h
                }
            };
            let mut h_inv = h_inv;
            for _ in 0..12 {
                let previous = e.w_eta.norm();
                let step = -(h_inv * e.w_eta);
                // A trial outside the potential's domain ends the chord iteration (the
                // damped Newton fallback below copes), it is not an error.
                let Ok(next) = self.evaluate_in(&frame, c, k, e.eta + step) else {
                    break;
                };
                if next.w_eta.norm() >= 0.5 * previous {
                    break;
                }
                // "Good" Broyden update of the inverse Hessian from this step: superlinear
                // convergence without new Hessians, and a better cached start next time.
                let y = next.w_eta - e.w_eta;
                let hy = h_inv * y;
                let denom = step.dot(&hy);
                if denom.abs() > 1e-12 * step.norm() * hy.norm() {
                    let updated = h_inv + (step - hy) * (step.transpose() * h_inv) / denom;
                    // Keep the inverse positive definite (a minimum, not a saddle).
                    if updated[(0, 0)] > 0.0 && updated.determinant() > 0.0 {
                        h_inv = updated;
                    }
                }
                e = next;
                steps += 1;
                if e.w_eta.norm() < self.shift_tol {
                    e.newton_steps = steps;
                    guess.eta = e.eta;
                    guess.h_inv = Some(h_inv);
                    return Ok(e);
                }
            }
        }
        let (eta, steps) = self.relax_shift(c, k, e.eta)?;
        guess.eta = eta;
        guess.h_inv = None;
        let mut e = self.evaluate_in(&frame, c, k, eta)?;
        e.newton_steps = steps;
        Ok(e)
    }

    /// d^2 W / d eta^2 at fixed (C, K) by forward differences of the exact dW/deta of `e`
    /// (two gradient evaluations, cheaper than second-order AD); only the chord-Newton
    /// iteration uses it, so its O(h) error slows convergence slightly and never changes the
    /// converged shift. `None` if it is not finite.
    fn shift_hessian_fd(
        &self,
        frame: &DualFrame,
        c: Sym2,
        k: Sym2,
        e: &Evaluation,
    ) -> Result<Option<nalgebra::Matrix2<f64>>, MaterialError> {
        const H: f64 = 1e-6;
        let gx = self
            .evaluate_in(frame, c, k, e.eta + Vec2::new(H, 0.0))?
            .w_eta;
        let gy = self
            .evaluate_in(frame, c, k, e.eta + Vec2::new(0.0, H))?
            .w_eta;
        let hxx = (gx.x - e.w_eta.x) / H;
        let hyy = (gy.y - e.w_eta.y) / H;
        let hxy = 0.5 * ((gx.y - e.w_eta.y) + (gy.x - e.w_eta.x)) / H;
        let h = nalgebra::Matrix2::new(hxx, hxy, hxy, hyy);
        Ok(h.iter().all(|v| v.is_finite()).then_some(h))
    }

    /// d^2 W over the eight variables of [`Evaluation::gradient`] at a fixed shift.
    pub fn hessian_at_shift(
        &self,
        c: Sym2,
        k: Sym2,
        eta: Vec2,
    ) -> Result<SMatrix<f64, 8, 8>, MaterialError> {
        let (_, _, h) = hessian(
            |x| self.w_at([x[0], x[1], x[2]], [x[3], x[4], x[5]], [x[6], x[7]]),
            &variables(c, k, eta),
        )?;
        Ok(h)
    }

    /// The material tangent with the shift relaxed at `eta` (which must be relaxed):
    /// H_xx - H_xe H_ee^-1 H_ex over x = (C, K), e = eta.
    pub fn tangent(&self, c: Sym2, k: Sym2, eta: Vec2) -> Result<Tangent, MaterialError> {
        let h = self.hessian_at_shift(c, k, eta)?;
        let hxx: SMatrix<f64, 6, 6> = h.fixed_view::<6, 6>(0, 0).into_owned();
        let hxe: SMatrix<f64, 6, 2> = h.fixed_view::<6, 2>(0, 6).into_owned();
        let hee: SMatrix<f64, 2, 2> = h.fixed_view::<2, 2>(6, 6).into_owned();
        let inv = hee.try_inverse().ok_or(MaterialError::InnerRelaxation {
            iterations: 0,
            residual: f64::NAN,
            c,
            k,
        })?;
        Ok(hxx - hxe * inv * hxe.transpose())
    }
}

/// Forward-mode duals over the eight inputs (C_xx, C_yy, C_xy, K_xx, K_yy, K_xy, eta_1,
/// eta_2).
type D8 = num_dual::DualSVec64<8>;

/// See [`EnergyDensity::dual_frame`].
struct DualFrame {
    frame: LocalFrame<D8>,
    second: [[GVec3<D8>; 2]; 3],
    second_re: [[GVec3<f64>; 2]; 3],
}

/// Input `i` of the eight as a dual with unit derivative `i`.
fn dual_variable(x: f64, i: usize) -> D8 {
    let mut d = D8::from_re(x);
    d.eps = num_dual::Derivative::derivative_generic(nalgebra::Const::<8>, nalgebra::Const::<1>, i);
    d
}

fn dual_re(p: &GVec3<D8>) -> GVec3<f64> {
    GVec3::new(p.x.re, p.y.re, p.z.re)
}

/// The eight variables (C_xx, C_yy, C_xy, K_xx, K_yy, K_xy, eta_1, eta_2) as one vector.
fn variables(c: Sym2, k: Sym2, eta: Vec2) -> SVector<f64, 8> {
    SVector::<f64, 8>::from([c.xx, c.yy, c.xy, k.xx, k.yy, k.xy, eta.x, eta.y])
}

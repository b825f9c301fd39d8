//! Rigid rollers: infinitely long, rigid, homogenised carbon cylinders (the rigid (10,10)
//! tubes of the paper's four-point bending) that touch the walls through the same tapered
//! Lennard-Jones law and the same homogenisation as the walls among themselves.
//!
//! A wall atom at distance d from a roller's axis, that is at gap h = d - R outside a
//! cylinder of radius R and areal density rho_c, has the energy rho_c Phi_R(h), Phi_R the
//! curved-sheet kernel of the local vdW model ([`CylinderPotential`], the tapered law
//! integrated over the whole cylinder surface). The wall's atoms are its reference lattice
//! carried along, so the contact energy is the single integral over the wall's reference
//! surface
//!   E = sum_walls sum_p (w_p / A_atom) rho_c Phi_R(h(x_p)),
//! w_p the reference-area weight of quadrature point p and A_atom the wall's reference area
//! per atom. The rigid roller needs no symmetrisation: its side of the double integral is
//! exact in Phi_R. Only the walls' intra-wall quadrature points sample it, as the local vdW
//! model does; [`RollerSet::energy`] converges with the mesh (tests).
//!
//! A roller is a line c(lambda) + t a (a unit, t real), its point moving with the load
//! parameter as c(lambda) = c_0 + lambda v. With u = the unit vector from the axis to x
//! (perpendicular to a), dh/dx = u and dh/dc = -u, so
//!   dE/dx_p = (w_p / A_atom) rho_c Phi_R'(h) u,
//!   dE/dlambda = -sum_p (w_p / A_atom) rho_c Phi_R'(h) u . v,
//! and the force on the roller is F = -dE/dc = sum_p (w_p / A_atom) rho_c Phi_R'(h) u.
//! Points beyond the cutoff cost one distance each.

use super::vdw::{LennardJones, VdwError};
use super::vdw_local::CylinderPotential;
use super::wall::{Wall, NODES};
use crate::math::Vec3;

/// One rigid roller.
#[derive(Debug, Clone, PartialEq)]
pub struct Roller {
    /// A point of the axis at load 0 (A).
    pub point: Vec3,
    /// Unit direction of the axis.
    pub direction: Vec3,
    /// Displacement of the axis per unit load parameter (A per load unit).
    pub rate: Vec3,
}

impl Roller {
    /// The axis point at load `lambda`.
    pub fn point_at(&self, lambda: f64) -> Vec3 {
        self.point + self.rate * lambda
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ContactError {
    #[error("roller {index}: {message}")]
    Roller { index: usize, message: String },
    #[error("roller kernel: {0}")]
    Kernel(#[from] VdwError),
}

/// The rollers of a scene: all of one radius and lattice.
#[derive(Debug, Clone)]
pub struct RollerSet {
    rollers: Vec<Roller>,
    radius_a: f64,
    /// Atoms per A^2 of the roller's surface.
    density: f64,
    kernel: CylinderPotential,
    r_cut: f64,
}

/// The normal stiffness of the contact at one wall point: energy k (u . dx)^2 / 2 for a
/// small move dx of the point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSpring {
    pub wall: usize,
    pub element: usize,
    /// The basis values of the element's control points at the point.
    pub values: [f64; NODES],
    /// Unit vector from the roller's axis to the point.
    pub u: Vec3,
    /// (w_p / A_atom) rho_c Phi_R''(h), eV/A^2.
    pub k: f64,
}

/// What one evaluation of the rollers gives.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ContactForces {
    pub energy: f64,
    /// Force of the walls on each roller (eV/A).
    pub on_rollers: Vec<Vec3>,
    /// dE/dlambda (eV per load unit).
    pub load_derivative: f64,
}

impl RollerSet {
    /// Rollers of radius `radius_a` whose surface has `area_per_atom` A^2 per atom,
    /// interacting through `lj`.
    pub fn new(
        rollers: Vec<Roller>,
        radius_a: f64,
        area_per_atom: f64,
        lj: LennardJones,
    ) -> Result<Self, ContactError> {
        if !(radius_a.is_finite()
            && radius_a > 0.0
            && area_per_atom.is_finite()
            && area_per_atom > 0.0)
        {
            return Err(ContactError::Roller {
                index: 0,
                message: format!(
                    "radius {radius_a} A and area per atom {area_per_atom} A^2 must be positive"
                ),
            });
        }
        Self {
            rollers: Vec::new(),
            radius_a,
            density: 1.0 / area_per_atom,
            kernel: CylinderPotential::new(lj, radius_a, false)?,
            r_cut: lj.r_cut,
        }
        .with_rollers(rollers)
    }

    /// The same rollers' kind (radius, lattice, law, and its tabulated kernel) at the
    /// positions `rollers` instead.
    pub fn with_rollers(mut self, rollers: Vec<Roller>) -> Result<Self, ContactError> {
        for (index, r) in rollers.iter().enumerate() {
            let bad = |message: &str| {
                Err(ContactError::Roller {
                    index,
                    message: message.into(),
                })
            };
            if !(r.point.iter().chain(r.rate.iter()).all(|v| v.is_finite())) {
                return bad("point and rate must be finite");
            }
            if (r.direction.norm() - 1.0).abs() > 1e-12 {
                return bad("direction must be a unit vector");
            }
        }
        self.rollers = rollers;
        Ok(self)
    }

    pub fn rollers(&self) -> &[Roller] {
        &self.rollers
    }
    pub fn radius_a(&self) -> f64 {
        self.radius_a
    }

    /// The gap at which the point-roller kernel vanishes (A): where a roller laid across a
    /// wall rests (crossed surfaces touch in a patch whose gap grows quadratically, so the
    /// contact energy is stationary where Phi_R of the contact gap is zero, the Derjaguin
    /// approximation; tests/shell_contact.rs checks it on a (10,10) wall to 0.02 A).
    pub fn rest_gap(&self) -> f64 {
        let (mut lo, mut hi) = (1.0, self.r_cut);
        if self.kernel.eval(lo).0 <= 0.0 {
            return lo;
        }
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.kernel.eval(mid).0 > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }

    /// (h, u) of point `x` against roller axis (c, a): gap and unit vector axis -> x.
    fn gap(&self, x: Vec3, c: Vec3, a: Vec3) -> Option<(f64, Vec3)> {
        let r = x - c;
        let perp = r - a * r.dot(&a);
        let d = perp.norm();
        let h = d - self.radius_a;
        (h < self.r_cut && d > 0.0).then(|| (h, perp / d))
    }

    /// The normal stiffness of the contact at every wall point within the rollers' cutoff
    /// at load `lambda`, for a preconditioner: `spring` is called with each
    /// [`ContactSpring`] of k > 0 (points where the kernel is concave are skipped; the
    /// curvature of the distance across u is dropped). Phi_R'' is a central
    /// difference of the tabulated Phi_R' over 0.01 A, ample for a preconditioner.
    pub fn normal_springs(
        &self,
        walls: &[Wall],
        locals: &[Vec<f64>],
        lambda: f64,
        spring: &mut dyn FnMut(&ContactSpring),
    ) {
        const DH: f64 = 5e-3;
        let axes: Vec<(Vec3, Vec3)> = self
            .rollers
            .iter()
            .map(|r| (r.point_at(lambda), r.direction))
            .collect();
        for (w, wall) in walls.iter().enumerate() {
            let per_area = self.density / wall.density().lattice.area_per_atom();
            for e in 0..wall.elements().len() {
                let xe = wall.gather(e, &locals[w]);
                for qp in wall.element_points(e) {
                    let x: Vec3 = (0..NODES).map(|k| xe[k] * qp.value[k]).sum();
                    for &(c, a) in &axes {
                        let Some((h, u)) = self.gap(x, c, a) else {
                            continue;
                        };
                        let curvature =
                            (self.kernel.eval(h + DH).1 - self.kernel.eval(h - DH).1) / (2.0 * DH);
                        let k = per_area * qp.weight * curvature;
                        if k > 0.0 && k.is_finite() {
                            spring(&ContactSpring {
                                wall: w,
                                element: e,
                                values: qp.value,
                                u,
                                k,
                            });
                        }
                    }
                }
            }
        }
    }

    /// Energy, and (if `grads`) the wall gradients added into `grads[w]` (wall-local
    /// DOFs), the forces on the rollers and dE/dlambda, at load `lambda`. `locals[w]` are
    /// the wall-local DOFs of `walls[w]`.
    pub fn evaluate(
        &self,
        walls: &[Wall],
        locals: &[Vec<f64>],
        lambda: f64,
        mut grads: Option<&mut [Vec<f64>]>,
    ) -> ContactForces {
        let axes: Vec<(Vec3, Vec3, Vec3)> = self
            .rollers
            .iter()
            .map(|r| (r.point_at(lambda), r.direction, r.rate))
            .collect();
        let mut out = ContactForces {
            energy: 0.0,
            on_rollers: vec![Vec3::zeros(); self.rollers.len()],
            load_derivative: 0.0,
        };
        for (w, wall) in walls.iter().enumerate() {
            let per_area = self.density / wall.density().lattice.area_per_atom();
            for e in 0..wall.elements().len() {
                let xe = wall.gather(e, &locals[w]);
                let mut local = [Vec3::zeros(); NODES];
                let mut touched = false;
                for qp in wall.element_points(e) {
                    let x: Vec3 = (0..NODES).map(|k| xe[k] * qp.value[k]).sum();
                    for (i, &(c, a, v)) in axes.iter().enumerate() {
                        let Some((h, u)) = self.gap(x, c, a) else {
                            continue;
                        };
                        let (phi, dphi) = self.kernel.eval(h);
                        let k = per_area * qp.weight;
                        out.energy += k * phi;
                        let f = u * (k * dphi);
                        out.on_rollers[i] += f;
                        out.load_derivative -= f.dot(&v);
                        if grads.is_some() {
                            touched = true;
                            for (l, n) in local.iter_mut().zip(&qp.value) {
                                *l += f * *n;
                            }
                        }
                    }
                }
                if touched {
                    if let Some(g) = grads.as_deref_mut() {
                        wall.scatter_add(e, &local, &mut g[w]);
                    }
                }
            }
        }
        out
    }
}

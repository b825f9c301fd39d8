//! Relaxed periodic single-wall tubes as homogeneous states of the energy density.
//!
//! The (n, m) wall is the reference sheet with X1 along C_h, rolled up: with circumferential
//! stretch l1 and axial stretch l2 the radius is R = l1 |C_h| / (2 pi), the metric is
//! C = diag(l1^2, l2^2) and the curvature K = diag(l1^2 / R, 0) = diag(2 pi l1 / |C_h|, 0).
//! The exponential Cauchy-Born map is exact on a cylinder, so minimising W over (l1, l2) and
//! the shift reproduces a relaxed periodic atomistic tube (the periodic box forbids twist, so
//! C_xy = 0). Newton's method on (l1, l2) uses the relaxed material tangent.

use super::energy_density::{EnergyDensity, MaterialError};
use crate::lattice::{Chirality, ReferenceLattice};
use crate::math::{Sym2, Vec2};
use crate::potential::Rebo;

#[derive(Debug, Clone, serde::Serialize)]
pub struct RelaxedTube {
    pub chirality: [u32; 2],
    pub energy_per_atom_ev: f64,
    pub radius_a: f64,
    /// Radius of the unstretched roll-up, |C_h| / (2 pi) with the flat-sheet bond length.
    pub ideal_radius_a: f64,
    pub axial_stretch: f64,
    pub circumferential_stretch: f64,
    /// Axial length of one translational period of the relaxed tube.
    pub axial_period_a: f64,
    pub atoms_per_period: u64,
    pub inner_shift_a: [f64; 2],
    /// Strain energy relative to the flat sheet (eV/atom).
    pub curvature_energy_per_atom_ev: f64,
    pub newton_steps: usize,
}

/// Relax the (n, m) tube made of a sheet with reference bond length `a0`.
pub fn relax_tube(
    rebo: &Rebo,
    a0: f64,
    chirality: Chirality,
) -> Result<RelaxedTube, MaterialError> {
    relax_cylinder(rebo, a0, chirality, None)
}

/// The homogeneous tube at a prescribed axial stretch (of the reference sheet), relaxed in
/// radius and inner shift: the exact reference for uniform axial loading (a periodic cell
/// of any length). Energy minimised over the circumferential stretch only.
pub fn axially_stretched_tube(
    rebo: &Rebo,
    a0: f64,
    chirality: Chirality,
    axial_stretch: f64,
) -> Result<RelaxedTube, MaterialError> {
    relax_cylinder(rebo, a0, chirality, Some(axial_stretch))
}

fn relax_cylinder(
    rebo: &Rebo,
    a0: f64,
    chirality: Chirality,
    axial: Option<f64>,
) -> Result<RelaxedTube, MaterialError> {
    let lattice = ReferenceLattice::new(a0, chirality);
    let ed = EnergyDensity::new(rebo.clone(), lattice.clone());
    let kappa0 = 2.0 * std::f64::consts::PI / lattice.circumference();
    let state = |l: Vec2| {
        (
            Sym2::new(l.x * l.x, l.y * l.y, 0.0),
            Sym2::new(kappa0 * l.x, 0.0, 0.0),
        )
    };
    let mut l = Vec2::new(1.0, axial.unwrap_or(1.0));
    let mut eta = Vec2::zeros();
    let mut steps = 0;
    let mut converged = false;
    for _ in 0..100 {
        let (c, k) = state(l);
        let e = ed.evaluate(c, k, &mut eta)?;
        let mut g = Vec2::new(e.s.xx * l.x + e.m.xx * kappa0, e.s.yy * l.y);
        if axial.is_some() {
            g.y = 0.0;
        }
        if g.norm() < 1e-13 {
            converged = true;
            break;
        }
        let t = ed.tangent(c, k, eta)?;
        // dx/dl over x = (Cxx, Cyy, Cxy, Kxx, Kyy, Kxy).
        let mut j = nalgebra::SMatrix::<f64, 6, 2>::zeros();
        j[(0, 0)] = 2.0 * l.x;
        j[(3, 0)] = kappa0;
        j[(1, 1)] = 2.0 * l.y;
        let mut h = j.transpose() * t * j + nalgebra::Matrix2::new(e.s.xx, 0.0, 0.0, e.s.yy);
        if axial.is_some() {
            // Only the radius moves: decouple l.y.
            h[(0, 1)] = 0.0;
            h[(1, 0)] = 0.0;
            h[(1, 1)] = 1.0;
        }
        let step = h
            .try_inverse()
            .map(|hi| -(hi * g))
            .unwrap_or_else(|| -g * 1e-3);
        // Keep steps small far from the minimum (stretches near 1).
        let scale = (0.02 / step.amax()).min(1.0);
        l += step * scale;
        steps += 1;
    }
    if !converged {
        return Err(MaterialError::InnerRelaxation {
            iterations: steps,
            residual: f64::NAN,
            c: state(l).0,
            k: state(l).1,
        });
    }
    let (c, k) = state(l);
    let e = ed.evaluate(c, k, &mut eta)?;
    let flat = ed.evaluate(Sym2::identity(), Sym2::zero(), &mut Vec2::zeros())?;
    let area = lattice.area_per_atom();
    let ideal_radius = lattice.circumference() / (2.0 * std::f64::consts::PI);
    Ok(RelaxedTube {
        chirality: [chirality.n, chirality.m],
        energy_per_atom_ev: e.w * area,
        radius_a: l.x * ideal_radius,
        ideal_radius_a: ideal_radius,
        axial_stretch: l.y,
        circumferential_stretch: l.x,
        axial_period_a: l.y * lattice.axial_period(),
        atoms_per_period: lattice.atoms_per_period(),
        inner_shift_a: [eta.x, eta.y],
        curvature_energy_per_atom_ev: (e.w - flat.w) * area,
        newton_steps: steps,
    })
}

/// Metric and curvature of the (n, m) wall rolled into a helical surface: circumferential
/// stretch `l1`, axial stretch `l2`, twist `tau` per deformed length (rad/A), circumference
/// `|C_h|` of the reference sheet. With R = l1 |C_h| / (2 pi) and x = (R cos psi, R sin psi,
/// l2 X2), psi = 2 pi X1 / |C_h| + tau l2 X2: C = [[l1^2, l1 l2 R tau], [., l2^2 (1 + R^2
/// tau^2)]], K = [[l1^2 / R, l1 l2 tau], [., R l2^2 tau^2]]. The exponential Cauchy-Born map
/// is exact on this surface as on the plain cylinder (tau = 0).
pub fn helical_state(l1: f64, l2: f64, tau: f64, circumference: f64) -> (Sym2, Sym2) {
    let r = l1 * circumference / (2.0 * std::f64::consts::PI);
    (
        Sym2::new(
            l1 * l1,
            l2 * l2 * (1.0 + r * r * tau * tau),
            l1 * l2 * r * tau,
        ),
        Sym2::new(l1 * l1 / r, r * l2 * l2 * tau * tau, l1 * l2 * tau),
    )
}

/// A homogeneous twisted tube ([`twisted_tube`]).
#[derive(Debug, Clone, serde::Serialize)]
pub struct TwistedTube {
    pub energy_per_atom_ev: f64,
    pub radius_a: f64,
    pub circumferential_stretch: f64,
    pub inner_shift_a: [f64; 2],
}

/// The homogeneous (n, m) tube at a prescribed axial stretch (of the reference sheet) and
/// twist per deformed length `twist` (rad/A), relaxed in radius (golden section on the
/// circumferential stretch, to 1e-12) and inner shift: the exact reference for uniform
/// torsion at fixed length (a periodic twisted armchair tube in LAMMPS).
pub fn twisted_tube(
    rebo: &Rebo,
    a0: f64,
    chirality: Chirality,
    axial_stretch: f64,
    twist: f64,
) -> Result<TwistedTube, MaterialError> {
    let start = axially_stretched_tube(rebo, a0, chirality, axial_stretch)?;
    let lattice = ReferenceLattice::new(a0, chirality);
    let ed = EnergyDensity::new(rebo.clone(), lattice.clone());
    let circumference = lattice.circumference();
    let mut eta = Vec2::new(start.inner_shift_a[0], start.inner_shift_a[1]);
    let mut w = |l1: f64| -> Result<f64, MaterialError> {
        let (c, k) = helical_state(l1, axial_stretch, twist, circumference);
        Ok(ed.evaluate(c, k, &mut eta)?.w)
    };
    // Golden section on l1 within 2 % of the untwisted radius.
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let l0 = start.circumferential_stretch;
    let (mut a, mut b) = (l0 * 0.98, l0 * 1.02);
    let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
    let (mut f1, mut f2) = (w(x1)?, w(x2)?);
    while b - a > 1e-12 {
        if f1 < f2 {
            b = x2;
            (x2, f2) = (x1, f1);
            x1 = b - g * (b - a);
            f1 = w(x1)?;
        } else {
            a = x1;
            (x1, f1) = (x2, f2);
            x2 = a + g * (b - a);
            f2 = w(x2)?;
        }
    }
    let l1 = 0.5 * (a + b);
    let e = w(l1)?;
    Ok(TwistedTube {
        energy_per_atom_ev: e * lattice.area_per_atom(),
        radius_a: l1 * circumference / (2.0 * std::f64::consts::PI),
        circumferential_stretch: l1,
        inner_shift_a: [eta.x, eta.y],
    })
}

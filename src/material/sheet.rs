//! Homogeneously deformed flat sheets: the relaxed reference bond length, energies under
//! finite in-plane strain, and small-strain moduli.
//!
//! Strain convention (shared with the LAMMPS fixtures): the deformation gradient
//! F = [[1 + exx, gxy], [0, 1 + eyy]] acts on reference coordinates with x along zigzag and
//! y along armchair (chirality frame (1, 0)); C = F^T F.

use num_dual::second_derivative;

use super::energy_density::{EnergyDensity, Evaluation, MaterialError};
use crate::lattice::{Chirality, ReferenceLattice};
use crate::math::{Mat2, Sym2, Vec2};
use crate::potential::Rebo;
use crate::units::N_PER_M_PER_EV_PER_A2;

/// Bond length (A) of the relaxed flat sheet: the stationary point of the site energy under
/// isotropic stretch (the shift is zero there by symmetry).
pub fn relaxed_bond_length(rebo: &Rebo) -> Result<f64, MaterialError> {
    let guess = 1.42;
    let ed = EnergyDensity::new(
        rebo.clone(),
        ReferenceLattice::new(guess, Chirality::ZIGZAG_FRAME),
    );
    let f = |lam: num_dual::Dual2_64| {
        let c2 = lam * lam;
        ed.site_energy([c2, c2, c2 * 0.0], [c2 * 0.0; 3], [c2 * 0.0; 2])
    };
    let mut lam = 1.0;
    for _ in 0..50 {
        let (_, d1, d2) = second_derivative(f, lam)?;
        let step = d1 / d2;
        lam -= step;
        if step.abs() < 1e-15 {
            return Ok(guess * lam);
        }
    }
    Ok(guess * lam)
}

/// The deformation gradient of the strain convention.
pub fn deformation_gradient(exx: f64, eyy: f64, gxy: f64) -> Mat2 {
    Mat2::new(1.0 + exx, gxy, 0.0, 1.0 + eyy)
}

pub fn metric(f: &Mat2) -> Sym2 {
    Sym2::from_mat(&(f.transpose() * f))
}

/// A flat sheet in the fixture frame with its relaxed reference bond length.
pub struct Sheet {
    pub ed: EnergyDensity,
}

/// One homogeneous state of the sheet.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SheetState {
    pub energy_per_atom_ev: f64,
    pub inner_shift_a: [f64; 2],
    /// Cauchy (true) membrane stress (N/m), components xx, yy, xy.
    pub stress_n_per_m: [f64; 3],
    /// Second Piola-Kirchhoff membrane stress (N/m), per reference length.
    pub pk2_stress_n_per_m: [f64; 3],
}

impl Sheet {
    pub fn new(rebo: Rebo) -> Result<Self, MaterialError> {
        let a0 = relaxed_bond_length(&rebo)?;
        Ok(Self::with_bond_length(rebo, a0))
    }

    pub fn with_bond_length(rebo: Rebo, a0: f64) -> Self {
        Self {
            ed: EnergyDensity::new(rebo, ReferenceLattice::new(a0, Chirality::ZIGZAG_FRAME)),
        }
    }

    pub fn a0(&self) -> f64 {
        self.ed.lattice.a0
    }

    /// The evaluation at strain (exx, eyy, gxy), shift relaxed or frozen at zero.
    pub fn evaluate(
        &self,
        strain: [f64; 3],
        relax: bool,
    ) -> Result<(Mat2, Evaluation), MaterialError> {
        let f = deformation_gradient(strain[0], strain[1], strain[2]);
        let c = metric(&f);
        let e = if relax {
            let mut eta = Vec2::zeros();
            self.ed.evaluate(c, Sym2::zero(), &mut eta)?
        } else {
            self.ed.evaluate_at_shift(c, Sym2::zero(), Vec2::zeros())?
        };
        Ok((f, e))
    }

    pub fn state(&self, strain: [f64; 3], relax: bool) -> Result<SheetState, MaterialError> {
        let (f, e) = self.evaluate(strain, relax)?;
        let s = e.s.to_mat();
        let sigma = f * s * f.transpose() / f.determinant();
        let conv = |m: Mat2| {
            [
                m[(0, 0)] * N_PER_M_PER_EV_PER_A2,
                m[(1, 1)] * N_PER_M_PER_EV_PER_A2,
                m[(0, 1)] * N_PER_M_PER_EV_PER_A2,
            ]
        };
        Ok(SheetState {
            energy_per_atom_ev: e.w * self.ed.lattice.area_per_atom(),
            inner_shift_a: [e.eta.x, e.eta.y],
            stress_n_per_m: conv(sigma),
            pk2_stress_n_per_m: conv(s),
        })
    }
}

/// Small-strain 2D moduli of the sheet at zero strain (N/m).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Moduli {
    pub c11_n_per_m: f64,
    pub c12_n_per_m: f64,
    pub c22_n_per_m: f64,
    pub c66_n_per_m: f64,
    pub young_2d_n_per_m: f64,
    pub poisson: f64,
    pub relaxed_shift: bool,
}

impl Sheet {
    /// Moduli from the exact second derivatives of W in the Green strain E = (C - I)/2
    /// (d^2W/dE^2 = 4 d^2W/dC^2), with the shift relaxed (Schur complement) or frozen.
    pub fn moduli(&self, relax: bool) -> Result<Moduli, MaterialError> {
        let c = Sym2::identity();
        let k = Sym2::zero();
        let eta = Vec2::zeros();
        let h = if relax {
            self.ed.tangent(c, k, eta)?
        } else {
            self.ed
                .hessian_at_shift(c, k, eta)?
                .fixed_view::<6, 6>(0, 0)
                .into_owned()
        };
        let conv = 4.0 * N_PER_M_PER_EV_PER_A2;
        let c11 = h[(0, 0)] * conv;
        let c22 = h[(1, 1)] * conv;
        let c12 = h[(0, 1)] * conv;
        // C_xy variable = C_12 = C_21 = 2 E_12 = gamma: d^2W/dgamma^2 = h_xy,xy, c66 = that.
        let c66 = h[(2, 2)] * N_PER_M_PER_EV_PER_A2;
        Ok(Moduli {
            c11_n_per_m: c11,
            c12_n_per_m: c12,
            c22_n_per_m: c22,
            c66_n_per_m: c66,
            young_2d_n_per_m: (c11 * c11 - c12 * c12) / c11,
            poisson: c12 / c11,
            relaxed_shift: relax,
        })
    }
}

impl Sheet {
    /// Bending rigidity D = d^2 W / d kappa^2 (eV) of the flat sheet under cylindrical
    /// bending, shift relaxed. At kappa = 0 the state is umbilic, so the relaxed tangent is
    /// taken at kappa = h and 2h and Richardson-extrapolated (D(kappa) = D + O(kappa^2)).
    pub fn bending_rigidity(&self) -> Result<f64, MaterialError> {
        let d_at = |kappa: f64| -> Result<f64, MaterialError> {
            let c = Sym2::identity();
            let k = Sym2::new(kappa, 0.0, 0.0);
            let mut eta = Vec2::zeros();
            self.ed.evaluate(c, k, &mut eta)?;
            Ok(self.ed.tangent(c, k, eta)?[(3, 3)])
        };
        let h = 1e-3;
        let (d1, d2) = (d_at(h)?, d_at(2.0 * h)?);
        Ok((4.0 * d1 - d2) / 3.0)
    }
}

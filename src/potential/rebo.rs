//! REBO-II (Brenner et al., J. Phys.: Condens. Matter 14, 783 (2002)) for pure carbon, as
//! LAMMPS's `pair_style rebo` evaluates it, restricted to a three-coordinated lattice site.
//!
//! Bond energy of the pair ij (LAMMPS sums it once per pair):
//!   E_ij = w(r) [ (1 + Q/r) A exp(-alpha r) ] - b_ij w(r) sum_n B_n exp(-beta_n r),
//!   b_ij = (p_ij + p_ji) / 2 + pi^rc(N_ij, N_ji, N_conj) + T(N_ij, N_ji, N_conj) sum_kl
//!          (1 - cos^2 omega_kijl) w_ik w_jl,
//!   p_ij = [1 + sum_k w_ik g(cos theta_jik) + P_CC(N_ij, 0)]^(-1/2).
//! For pure carbon the angle spline is its low-coordination branch gC1 (N_ij <= 2 < NCmin),
//! the lambda term vanishes (rho_CC = 0) and P_CC(N, 0) = 0 for all N.
//!
//! LAMMPS does not use the P, pi^rc and T tables stored in CH.rebo: it rebuilds them from
//! knot constants in its source (`PairAIREBO::spline_init`, with `PairREBO::spline_init`
//! overriding P). Because LAMMPS is the atomistic reference of cntqc, those knot values are
//! stated here: with them P_CC(2,0) = 0 (the file's table gives the AIREBO value -0.0276),
//! pi^rc(2,2,9) = 0 and T(2,2,9) = -0.0040480 (half of the value printed in Brenner 2002,
//! because LAMMPS halves the dihedral split differently). Between knots both use the tricubic
//! with zero cross derivatives ([`TricubicKnots`]). They matter only when a bond enters the
//! switching zone of the stock cutoff (1.7-2.0 A), where N_ij and N_conj leave (2, 2, 9).

use std::path::{Path, PathBuf};

use num_dual::DualNum;

use super::rebo_file::{QuinticSpline, ReboFile, ReboFileError};
use super::splines::{quintic, switch, TricubicKnots};
use crate::math::GVec3;

/// C-C cutoff treatment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Cutoff {
    /// MTB-G2: switching function removed, rcmin_CC raised to rcmax_CC = 2.0 A (a step).
    MtbG2,
    /// Stock REBO-II: cosine switch between rcmin_CC = 1.7 A and rcmax_CC = 2.0 A.
    Stock,
}

impl Cutoff {
    pub fn name(self) -> &'static str {
        match self {
            Cutoff::MtbG2 => "mtb-g2",
            Cutoff::Stock => "stock",
        }
    }
}

impl std::str::FromStr for Cutoff {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "mtb-g2" => Ok(Cutoff::MtbG2),
            "stock" => Ok(Cutoff::Stock),
            _ => Err(format!("unknown cutoff `{s}`: use `mtb-g2` or `stock`")),
        }
    }
}

/// The lattice no longer has the three-neighbour topology the closed form assumes.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TopologyError {
    #[error("a bond of length {length_a:.4} A reached the C-C cutoff {cutoff_a} A: the bond is broken and the three-neighbour lattice energy no longer applies")]
    BondBroken { length_a: f64, cutoff_a: f64 },
    #[error("a second neighbour at {distance_a:.4} A entered the C-C cutoff {cutoff_a} A (strong compression): the three-neighbour lattice energy no longer applies")]
    SecondNeighbourInCutoff { distance_a: f64, cutoff_a: f64 },
    #[error("a bond angle reached {angle_deg:.2} degrees, beyond REBO's near-linear angle switch")]
    NearlyLinearAngle { angle_deg: f64 },
}

/// REBO-II carbon parameters (eV, A) and the splines LAMMPS evaluates.
#[derive(Debug, Clone)]
pub struct Rebo {
    pub cutoff: Cutoff,
    pub source: PathBuf,
    /// Q_CC (A).
    pub q: f64,
    /// alpha_CC (1/A).
    pub alpha: f64,
    /// A_CC (eV).
    pub a: f64,
    /// B_CC1..3 (eV).
    pub b: [f64; 3],
    /// beta_CC1..3 (1/A).
    pub beta: [f64; 3],
    /// Bond switching range (A): rcmin_CC (raised to rcmax for MTB-G2) and rcmax_CC.
    pub rcmin: f64,
    pub rcmax: f64,
    /// Coordination switching range of the conjugation term (Nmin, Nmax).
    pub nmin: f64,
    pub nmax: f64,
    /// Lower end of the gC1/gC2 blend.
    pub ncmin: f64,
    /// Angle spline, low-coordination branch gC1 (x = cos theta).
    pub g: QuinticSpline,
    pub pi_cc: Box<TricubicKnots<5, 5, 10>>,
    pub t_cc: Box<TricubicKnots<5, 5, 10>>,
}

/// Near-linear angle switch of the dihedral term (LAMMPS: thmin = -1, thmax = -0.995).
const COS_NEAR_LINEAR: f64 = -0.995;

impl Rebo {
    pub fn load(path: &Path, cutoff: Cutoff) -> Result<Self, ReboFileError> {
        Ok(Self::from_file(&ReboFile::read(path)?, cutoff))
    }

    pub fn from_file(f: &ReboFile, cutoff: Cutoff) -> Self {
        let s = |n: &str| f.scalar(n);
        let rcmax = s("rcmax_CC");
        let rcmin = match cutoff {
            Cutoff::MtbG2 => rcmax,
            Cutoff::Stock => s("rcmin_CC"),
        };
        Self {
            cutoff,
            source: f.path.clone(),
            q: s("Q_CC"),
            alpha: s("alpha_CC"),
            a: s("A_CC"),
            b: [s("BIJc_CC1"), s("BIJc_CC2"), s("BIJc_CC3")],
            beta: [s("Beta_CC1"), s("Beta_CC2"), s("Beta_CC3")],
            rcmin,
            rcmax,
            nmin: s("Nmin"),
            nmax: s("Nmax"),
            ncmin: s("NCmin"),
            g: f.g_c1.clone(),
            pi_cc: Box::new(lammps_pi_cc_knots()),
            t_cc: Box::new(lammps_t_cc_knots()),
        }
    }

    /// Bond weight w(r) (the cutoff function f_c).
    pub fn weight<S: DualNum<f64> + Copy>(&self, r: S) -> S {
        if self.rcmin >= self.rcmax {
            if r.re() < self.rcmax {
                S::one()
            } else {
                S::zero()
            }
        } else {
            switch(r, self.rcmin, self.rcmax)
        }
    }

    /// Repulsive pair term without the weight: (1 + Q/r) A exp(-alpha r).
    pub fn repulsive<S: DualNum<f64> + Copy>(&self, r: S) -> S {
        (r.recip() * self.q + 1.0) * (r * (-self.alpha)).exp() * self.a
    }

    /// Attractive pair term without the weight: sum_n B_n exp(-beta_n r).
    pub fn attractive<S: DualNum<f64> + Copy>(&self, r: S) -> S {
        (0..3)
            .map(|n| (r * (-self.beta[n])).exp() * self.b[n])
            .fold(S::zero(), |a, b| a + b)
    }

    /// The angle function g(cos theta) on the carbon low-coordination branch.
    pub fn angle<S: DualNum<f64> + Copy>(&self, cos: S) -> S {
        quintic(&self.g, cos)
    }

    /// Energy of one lattice site (half the sum of its three bond energies, eV) for a
    /// three-coordinated carbon lattice. `first[m]` is the m-th neighbour j_m of the site i,
    /// `second[m]` the two other neighbours of j_m; all positions relative to i.
    ///
    /// Every atom of the homogeneous lattice is taken to have the same three bond weights as
    /// the site, which is exact for a homogeneously deformed lattice.
    pub fn site_energy<S: DualNum<f64> + Copy>(
        &self,
        first: &[GVec3<S>; 3],
        second: &[[GVec3<S>; 2]; 3],
    ) -> Result<S, TopologyError> {
        self.check_topology(first, second)?;
        let r: [S; 3] = [first[0].norm(), first[1].norm(), first[2].norm()];
        let rjl_all: [[GVec3<S>; 2]; 3] =
            std::array::from_fn(|m| [second[m][0].sub(&first[m]), second[m][1].sub(&first[m])]);
        let djl_all: [[S; 2]; 3] =
            std::array::from_fn(|m| [rjl_all[m][0].norm(), rjl_all[m][1].norm()]);
        // Fully bonded: every bond below rcmin, so every weight is 1 with zero derivative,
        // N_ij = N_ji = 2 and N_conj = 9 exactly, and pi^rc and T are the knot constants.
        let fully_bonded = r.iter().all(|v| v.re() < self.rcmin)
            && djl_all.iter().flatten().all(|v| v.re() < self.rcmin);
        let w: [S; 3] = if fully_bonded {
            [S::one(); 3]
        } else {
            [self.weight(r[0]), self.weight(r[1]), self.weight(r[2])]
        };
        let n_total = w[0] + w[1] + w[2];
        let mut e = S::zero();
        for m in 0..3 {
            let (k1, k2) = others(m);
            let rij = first[m];
            let rji = rij.neg();
            // Neighbours k of i (other than j) and l of j (other than i), as bond vectors.
            let rik = [first[k1], first[k2]];
            let rjl = rjl_all[m];
            let dik = [r[k1], r[k2]];
            let djl = djl_all[m];
            let wik = [w[k1], w[k2]];
            let wjl = if fully_bonded {
                [S::one(); 2]
            } else {
                [self.weight(djl[0]), self.weight(djl[1])]
            };
            let cos_jik = [
                rij.dot(&rik[0]) / (r[m] * dik[0]),
                rij.dot(&rik[1]) / (r[m] * dik[1]),
            ];
            let cos_ijl = [
                rji.dot(&rjl[0]) / (r[m] * djl[0]),
                rji.dot(&rjl[1]) / (r[m] * djl[1]),
            ];
            let sum_ij = wik[0] * self.angle(cos_jik[0]) + wik[1] * self.angle(cos_jik[1]);
            let sum_ji = wjl[0] * self.angle(cos_ijl[0]) + wjl[1] * self.angle(cos_ijl[1]);
            let p_ij = (sum_ij + 1.0).sqrt().recip();
            let p_ji = (sum_ji + 1.0).sqrt().recip();
            let (pi_rc, t) = if fully_bonded {
                (
                    S::from(self.pi_cc.f[2][2][9]),
                    S::from(self.t_cc.f[2][2][9]),
                )
            } else {
                // Coordinations excluding the partner; the conjugation number.
                let n_ij = wik[0] + wik[1];
                let n_ji = wjl[0] + wjl[1];
                let conj = |wa: &[S; 2]| -> S {
                    // N_ki = N_k - w_ik with N_k = n_total (homogeneous lattice).
                    wa.iter()
                        .map(|&wk| wk * switch(n_total - wk, self.nmin, self.nmax))
                        .fold(S::zero(), |a, b| a + b)
                };
                let ci = conj(&wik);
                let cj = conj(&wjl);
                let n_conj = ci * ci + cj * cj + 1.0;
                (
                    self.pi_cc.eval(n_ij, n_ji, n_conj),
                    self.t_cc.eval(n_ij, n_ji, n_conj),
                )
            };
            let mut dihedral = S::zero();
            if t.re() != 0.0 {
                for a in 0..2 {
                    let c1 = rji.cross(&rik[a]);
                    for b in 0..2 {
                        let c2 = rij.cross(&rjl[b]);
                        let cw = c1.dot(&c2) / (c1.norm() * c2.norm());
                        dihedral += (-(cw * cw) + 1.0) * wik[a] * wjl[b];
                    }
                }
            }
            let b_ij = (p_ij + p_ji) * 0.5 + pi_rc + t * dihedral;
            e += w[m] * (self.repulsive(r[m]) - b_ij * self.attractive(r[m]));
        }
        Ok(e * 0.5)
    }

    fn check_topology<S: DualNum<f64> + Copy>(
        &self,
        first: &[GVec3<S>; 3],
        second: &[[GVec3<S>; 2]; 3],
    ) -> Result<(), TopologyError> {
        let rc = self.rcmax;
        let f: Vec<_> = first.iter().map(|v| v.re()).collect();
        for m in 0..3 {
            let r = f[m].norm();
            if r >= rc {
                return Err(TopologyError::BondBroken {
                    length_a: r,
                    cutoff_a: rc,
                });
            }
            let (k1, _) = others(m);
            let d = (f[m] - f[k1]).norm();
            if d < rc {
                return Err(TopologyError::SecondNeighbourInCutoff {
                    distance_a: d,
                    cutoff_a: rc,
                });
            }
            for s in &second[m] {
                let s = s.re();
                if s.norm() < rc {
                    return Err(TopologyError::SecondNeighbourInCutoff {
                        distance_a: s.norm(),
                        cutoff_a: rc,
                    });
                }
                let b = (s - f[m]).norm();
                if b >= rc {
                    return Err(TopologyError::BondBroken {
                        length_a: b,
                        cutoff_a: rc,
                    });
                }
                let cos = (-f[m]).dot(&(s - f[m])) / (r * b);
                if cos <= COS_NEAR_LINEAR {
                    return Err(TopologyError::NearlyLinearAngle {
                        angle_deg: cos.acos().to_degrees(),
                    });
                }
            }
            let cos = f[m].dot(&f[k1]) / (r * f[k1].norm());
            if cos <= COS_NEAR_LINEAR {
                return Err(TopologyError::NearlyLinearAngle {
                    angle_deg: cos.acos().to_degrees(),
                });
            }
        }
        Ok(())
    }
}

/// The two indices of {0, 1, 2} other than m.
pub const fn others(m: usize) -> (usize, usize) {
    match m {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    }
}

/// Knot data of pi^rc_CC(N_ij, N_ji, N_conj) as LAMMPS's `PairAIREBO::spline_init` sets them
/// (values from Brenner et al. 2002, Table 8, with LAMMPS's extension of the top end).
#[allow(clippy::needless_range_loop)] // index loops mirror the knot table
pub fn lammps_pi_cc_knots() -> TricubicKnots<5, 5, 10> {
    let mut k = TricubicKnots::<5, 5, 10>::zeros();
    let f = &mut k.f;
    f[0][0][3..10].fill(0.0049586079);
    f[1][0][1] = 0.021693495;
    f[1][0][2..10].fill(0.0049586079);
    f[1][1][1] = 0.05250;
    f[1][1][2] = -0.002088750;
    f[1][1][3..10].fill(-0.00804280);
    f[2][0][1] = 0.024698831850;
    f[2][0][2] = -0.00597133450;
    f[2][0][3..10].fill(0.0049586079);
    f[2][1][1] = 0.00482478490;
    f[2][1][2] = 0.0150;
    f[2][1][3] = -0.010;
    f[2][1][4] = -0.01168893870;
    f[2][1][5] = -0.013377877400;
    f[2][1][6..10].fill(-0.015066816000);
    let f222 = [
        0.0472247850,
        0.0110,
        0.0198529350,
        0.01654411250,
        0.013235290,
        0.00992646749999,
        0.006617644999,
        0.00330882250,
    ];
    f[2][2][1..9].copy_from_slice(&f222);
    f[3][0][1] = -0.05989946750;
    f[3][0][2] = -0.05989946750;
    f[3][0][3..10].fill(0.0049586079);
    f[3][1][2..10].fill(-0.0624183760);
    f[3][2][1..10].fill(-0.02235469150);
    // Flat top end in N_ij, then symmetry f(i, j) = f(j, i), as LAMMPS does.
    for j in 0..4 {
        for c in 1..10 {
            f[4][j][c] = f[3][j][c];
        }
    }
    for i in 0..4 {
        for j in i + 1..5 {
            for c in 1..10 {
                f[i][j][c] = f[j][i][c];
            }
        }
    }
    for c in 1..10 {
        f[4][4][c] = f[3][4][c];
    }
    let fx = &mut k.fx;
    fx[2][1][1] = -0.026250;
    fx[2][1][5..10].fill(-0.0271880);
    fx[1][3][2] = 0.0187723882;
    fx[2][3][2..10].fill(0.031209);
    let fy = &mut k.fy;
    fy[1][2][1] = -0.026250;
    fy[1][2][5..10].fill(-0.0271880);
    fy[3][1][2] = 0.0187723882;
    fy[3][2][2..10].fill(0.031209);
    let fz = &mut k.fz;
    fz[1][1][2] = -0.0302715;
    fz[2][1][4] = -0.0100220;
    fz[1][2][4] = -0.0100220;
    fz[2][1][5] = -0.0100220;
    fz[1][2][5] = -0.0100220;
    fz[2][2][4..9].fill(-0.0033090);
    k
}

/// Knot data of the dihedral prefactor T_CC(N_ij, N_ji, N_conj) as LAMMPS sets them.
pub fn lammps_t_cc_knots() -> TricubicKnots<5, 5, 10> {
    let mut k = TricubicKnots::<5, 5, 10>::zeros();
    k.f[2][2][1] = -0.035140;
    k.f[2][2][2..10].fill(-0.0040480);
    k
}

/// Reverse-mode (adjoint) gradient of [`Rebo::site_energy`] for a fully bonded site, the
/// common case (every bond below rcmin, so the weights are 1 and pi^rc and T are constants).
/// Returns `None` when some bond is in the switching zone; the caller then differentiates
/// the general expression by forward-mode AD. Tested against that AD result.
pub struct SiteGradient {
    pub energy: f64,
    pub first: [crate::math::Vec3; 3],
    pub second: [[crate::math::Vec3; 2]; 3],
}

impl Rebo {
    pub fn site_energy_gradient(
        &self,
        first: &[GVec3<f64>; 3],
        second: &[[GVec3<f64>; 2]; 3],
    ) -> Result<Option<SiteGradient>, TopologyError> {
        use crate::math::Vec3;
        use num_dual::Dual64;
        self.check_topology(first, second)?;
        let n: [Vec3; 3] = std::array::from_fn(|m| first[m].re());
        let s: [[Vec3; 2]; 3] = std::array::from_fn(|m| [second[m][0].re(), second[m][1].re()]);
        let r: [f64; 3] = std::array::from_fn(|m| n[m].norm());
        let rjl: [[Vec3; 2]; 3] = std::array::from_fn(|m| [s[m][0] - n[m], s[m][1] - n[m]]);
        let djl: [[f64; 2]; 3] = std::array::from_fn(|m| [rjl[m][0].norm(), rjl[m][1].norm()]);
        if r.iter()
            .chain(djl.iter().flatten())
            .any(|&v| v >= self.rcmin)
        {
            return Ok(None);
        }
        let pi_rc = self.pi_cc.f[2][2][9];
        let t = self.t_cc.f[2][2][9];
        let g = |c: f64| {
            let v = self.angle(Dual64::new(c, 1.0));
            (v.re, v.eps)
        };
        // cos(u, v) and its gradients in u and v.
        let cosine = |u: &Vec3, v: &Vec3| {
            let (lu, lv) = (u.norm(), v.norm());
            let c = u.dot(v) / (lu * lv);
            (
                c,
                v / (lu * lv) - u * (c / (lu * lu)),
                u / (lu * lv) - v * (c / (lv * lv)),
            )
        };
        let mut gn = [Vec3::zeros(); 3];
        let mut gs = [[Vec3::zeros(); 2]; 3];
        let mut energy = 0.0;
        for m in 0..3 {
            let (k1, k2) = others(m);
            let rij = n[m];
            let rik = [n[k1], n[k2]];
            let ks = [k1, k2];
            let vr = self.repulsive(Dual64::new(r[m], 1.0));
            let va = self.attractive(Dual64::new(r[m], 1.0));
            // Angles at i (j-i-k) and at j (i-j-l).
            let ci: [(f64, Vec3, Vec3); 2] = std::array::from_fn(|a| cosine(&rij, &rik[a]));
            let cj: [(f64, Vec3, Vec3); 2] = std::array::from_fn(|b| cosine(&(-rij), &rjl[m][b]));
            let gi: [(f64, f64); 2] = std::array::from_fn(|a| g(ci[a].0));
            let gj: [(f64, f64); 2] = std::array::from_fn(|b| g(cj[b].0));
            let sij = 1.0 + gi[0].0 + gi[1].0;
            let sji = 1.0 + gj[0].0 + gj[1].0;
            let (pij, pji) = (sij.sqrt().recip(), sji.sqrt().recip());
            // Dihedrals: A_a = r_ji x r_ik, B_b = r_ij x r_jl.
            let aa: [Vec3; 2] = std::array::from_fn(|a| (-rij).cross(&rik[a]));
            let bb: [Vec3; 2] = std::array::from_fn(|b| rij.cross(&rjl[m][b]));
            let mut dih = 0.0;
            let mut cw = [[(0.0, Vec3::zeros(), Vec3::zeros()); 2]; 2];
            for a in 0..2 {
                for b in 0..2 {
                    cw[a][b] = cosine(&aa[a], &bb[b]);
                    dih += 1.0 - cw[a][b].0 * cw[a][b].0;
                }
            }
            let bij = 0.5 * (pij + pji) + pi_rc + t * dih;
            energy += 0.5 * (vr.re - bij * va.re);
            // Adjoints (dE/d.), with the factor 1/2 of the site energy.
            let e_bar = 0.5;
            let r_bar = e_bar * (vr.eps - bij * va.eps);
            let b_bar = -e_bar * va.re;
            let sij_bar = 0.5 * b_bar * (-0.5) * pij / sij;
            let sji_bar = 0.5 * b_bar * (-0.5) * pji / sji;
            let mut g_rij = rij * (r_bar / r[m]);
            for a in 0..2 {
                let c_bar = sij_bar * gi[a].1;
                g_rij += ci[a].1 * c_bar;
                gn[ks[a]] += ci[a].2 * c_bar;
            }
            let mut g_rjl = [Vec3::zeros(); 2];
            for b in 0..2 {
                let c_bar = sji_bar * gj[b].1;
                g_rij -= cj[b].1 * c_bar;
                g_rjl[b] += cj[b].2 * c_bar;
            }
            let d_bar = b_bar * t;
            for a in 0..2 {
                for b in 0..2 {
                    let w_bar = d_bar * (-2.0 * cw[a][b].0);
                    let a_bar = cw[a][b].1 * w_bar;
                    let bb_bar = cw[a][b].2 * w_bar;
                    // A = -(r_ij x r_ik); B = r_ij x r_jl.
                    g_rij += a_bar.cross(&rik[a]);
                    gn[ks[a]] += rij.cross(&a_bar);
                    g_rij += rjl[m][b].cross(&bb_bar);
                    g_rjl[b] += bb_bar.cross(&rij);
                }
            }
            for b in 0..2 {
                gs[m][b] += g_rjl[b];
                g_rij -= g_rjl[b];
            }
            gn[m] += g_rij;
        }
        Ok(Some(SiteGradient {
            energy,
            first: gn,
            second: gs,
        }))
    }
}

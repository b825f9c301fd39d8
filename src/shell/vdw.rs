//! Homogenised inter-wall van der Waals energy (PHYSICS.md sections 2 and 4).
//!
//! Law: Lennard-Jones V(r) = C12 / r^12 - C6 / r^6 (Girifalco et al. 2000: C6 = 15.2 eV A^6,
//! C12 = 24.1e3 eV A^12), smoothly switched off by the quintic S(t) = 1 - 10 t^3 + 15 t^4 -
//! 6 t^5, t = (r - r_on) / (r_cut - r_on): V_s = S V on [r_on, r_cut], V below r_on, 0 above
//! r_cut. S has zero first and second derivatives at both ends, so V_s is C2 everywhere.
//! Defaults r_on = 8 A, r_cut = 10 A: at 8 A the bare law is -5.8e-5 eV, 2.4 % of the well
//! depth; the flat-sheet binding at 3.4148 A is -0.014816 eV/A^2 against -0.015356 untapered
//! (96.5 %): the cutoff is a speed/accuracy choice, configurable, to be fixed by a study.
//!
//! Energy between walls A and B, each point carrying rho w_p atoms (w_p the reference-area
//! quadrature weight, rho = 1 / area per atom of that wall's lattice):
//!   E = sum_{p in A} sum_{q in B} (rho_A w_p) (rho_B w_q) V_s(|x_p - x_q|),
//! x_p = sum_I N_I(p) X_I. The gradient is chained to the control points through the
//! stored basis values (and to the period vector T of periodic walls by [`Wall::scatter_add`]).
//! Periodic walls interact with the periodic images of the other wall (see [`VdwPair`]).
//!
//! Neighbour search: a uniform grid (cell size r_cut + skin) over the points of B; the pair
//! list (CSR, for each point of A the points of B closer than r_cut + skin) is kept in a
//! [`VdwPair`] and rebuilt only when some quadrature point has moved more than skin / 2 since
//! the last build: then no pair can have crossed into r_cut unseen.

use rayon::prelude::*;

use super::wall::{Sampling, ShellError, Wall};
use crate::math::Vec3;

/// Girifalco et al. (2000) C6 (eV A^6).
pub const GIRIFALCO_C6: f64 = 15.2;
/// Girifalco et al. (2000) C12 (eV A^12).
pub const GIRIFALCO_C12: f64 = 24.1e3;
/// Default start of the taper (A).
pub const DEFAULT_R_ON: f64 = 8.0;
/// Default cutoff (A).
pub const DEFAULT_R_CUT: f64 = 10.0;
/// Default pair-list skin (A).
pub const DEFAULT_SKIN: f64 = 1.0;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VdwError {
    #[error("{name} = {value} must be positive and finite")]
    NonPositive { name: &'static str, value: f64 },
    #[error("taper start r_on = {r_on} A must lie below the cutoff r_cut = {r_cut} A")]
    TaperOrder { r_on: f64, r_cut: f64 },
    #[error("{what} has {got} entries, the wall needs {expected}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("the axial period |T| = {0} A of a periodic wall must be positive")]
    Period(f64),
    #[error("vdW between an open and a periodic wall: give both walls the same axial ends")]
    MixedEnds,
    #[error(transparent)]
    Shell(#[from] ShellError),
}

/// Lennard-Jones law with a C2 quintic taper between `r_on` and `r_cut`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LennardJones {
    /// eV A^6.
    pub c6: f64,
    /// eV A^12.
    pub c12: f64,
    /// A.
    pub r_on: f64,
    /// A.
    pub r_cut: f64,
}

impl Default for LennardJones {
    fn default() -> Self {
        Self {
            c6: GIRIFALCO_C6,
            c12: GIRIFALCO_C12,
            r_on: DEFAULT_R_ON,
            r_cut: DEFAULT_R_CUT,
        }
    }
}

fn positive(name: &'static str, value: f64) -> Result<(), VdwError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(VdwError::NonPositive { name, value })
    }
}

impl LennardJones {
    pub fn new(c6: f64, c12: f64, r_on: f64, r_cut: f64) -> Result<Self, VdwError> {
        let lj = Self {
            c6,
            c12,
            r_on,
            r_cut,
        };
        lj.validate()?;
        Ok(lj)
    }

    /// The PHYSICS.md form V = (eta / r0^6) [lambda^6 (r0/r)^12 / 2 - (r0/r)^6], lambda = 2.7,
    /// r0 = 1.42 A: C6 = eta, C12 = eta (lambda r0)^6 / 2 (eta = 15.2 gives C12 = 24.1e3).
    pub fn from_eta(eta: f64, r_on: f64, r_cut: f64) -> Result<Self, VdwError> {
        let lr0: f64 = 2.7 * 1.42;
        Self::new(eta, 0.5 * eta * lr0.powi(6), r_on, r_cut)
    }

    pub fn validate(&self) -> Result<(), VdwError> {
        positive("c6", self.c6)?;
        positive("c12", self.c12)?;
        positive("r_on", self.r_on)?;
        positive("r_cut", self.r_cut)?;
        if self.r_on >= self.r_cut {
            return Err(VdwError::TaperOrder {
                r_on: self.r_on,
                r_cut: self.r_cut,
            });
        }
        Ok(())
    }

    /// Minimum of the untapered law, (2 C12 / C6)^(1/6).
    pub fn r_min(&self) -> f64 {
        (2.0 * self.c12 / self.c6).powf(1.0 / 6.0)
    }

    /// Untapered (V, dV/dr).
    #[inline]
    pub fn bare(&self, r: f64) -> (f64, f64) {
        let i2 = 1.0 / (r * r);
        let i6 = i2 * i2 * i2;
        let a = self.c12 * i6 * i6;
        let b = self.c6 * i6;
        (a - b, (6.0 * b - 12.0 * a) / r)
    }

    /// The switch S(r) and dS/dr.
    #[inline]
    pub fn switch(&self, r: f64) -> (f64, f64) {
        if r <= self.r_on {
            (1.0, 0.0)
        } else if r >= self.r_cut {
            (0.0, 0.0)
        } else {
            let w = self.r_cut - self.r_on;
            let t = (r - self.r_on) / w;
            let t2 = t * t;
            let s = 1.0 - t2 * t * (10.0 - 15.0 * t + 6.0 * t2);
            let ds = -30.0 * t2 * (1.0 - t) * (1.0 - t) / w;
            (s, ds)
        }
    }

    /// Tapered (V_s, (dV_s/dr) / r) from r^2: the pair-loop form (no square root below r_on).
    #[inline]
    pub fn eval_sq(&self, r2: f64) -> (f64, f64) {
        if r2 >= self.r_cut * self.r_cut {
            return (0.0, 0.0);
        }
        let i2 = 1.0 / r2;
        let i6 = i2 * i2 * i2;
        let a = self.c12 * i6 * i6;
        let b = self.c6 * i6;
        let (v, dv_r) = (a - b, (6.0 * b - 12.0 * a) * i2);
        if r2 <= self.r_on * self.r_on {
            return (v, dv_r);
        }
        let r = r2.sqrt();
        let (s, ds) = self.switch(r);
        (s * v, s * dv_r + ds * v / r)
    }

    /// Tapered (V_s, dV_s/dr); zero at and beyond r_cut.
    #[inline]
    pub fn eval(&self, r: f64) -> (f64, f64) {
        if r >= self.r_cut {
            return (0.0, 0.0);
        }
        let (v, dv) = self.bare(r);
        if r <= self.r_on {
            return (v, dv);
        }
        let (s, ds) = self.switch(r);
        (s * v, s * dv + ds * v)
    }
}

/// A pair list built at some positions.
#[derive(Debug, Clone)]
struct PairList {
    /// CSR over the points of A: neighbours of p are `nbr[start[p]..start[p + 1]]`.
    start: Vec<usize>,
    nbr: Vec<u32>,
    ref_a: Vec<Vec3>,
    ref_b: Vec<Vec3>,
}

/// The vdW interaction of one ordered pair of walls (A, B), with its cached pair list.
/// Use one `VdwPair` per wall pair; a change in the number of points forces a rebuild.
///
/// Sample points: by default the walls' own (intra-wall) quadrature points; with
/// [`VdwPair::with_quadrature`] a separate Gauss rule per span, built once per wall.
///
/// Periodic walls (both must then be periodic with the same axial period): every point of A
/// in the reference period interacts with all images x_q + k T of B within the cutoff,
/// |k| <= ceil((r_cut + skin) / |T|), so the energy is that of one period of the infinite
/// pair, and dE/dT collects sum_k k dE/dx_(q,k).
#[derive(Debug, Clone)]
pub struct VdwPair {
    lj: LennardJones,
    skin: f64,
    orders: Option<[usize; 2]>,
    spacing: Option<f64>,
    samplings: Option<[Sampling; 2]>,
    list: Option<PairList>,
    builds: usize,
}

impl VdwPair {
    pub fn new(lj: LennardJones, skin: f64) -> Result<Self, VdwError> {
        lj.validate()?;
        positive("skin", skin)?;
        Ok(Self {
            lj,
            skin,
            orders: None,
            spacing: None,
            samplings: None,
            list: None,
            builds: 0,
        })
    }

    /// Sample both walls with `orders` = [around, along] Gauss points per span (1..=16 each).
    pub fn with_quadrature(mut self, orders: [usize; 2]) -> Self {
        self.orders = Some(orders);
        self.spacing = None;
        self.samplings = None;
        self
    }

    /// Sample each wall with as many Gauss points per span as keep them at most `spacing`
    /// (A) apart in each direction of the reference sheet: the sample density of the vdW
    /// integral then no longer depends on the span length of the mesh.
    pub fn with_sample_spacing(mut self, spacing: f64) -> Self {
        self.spacing = Some(spacing);
        self.orders = None;
        self.samplings = None;
        self
    }

    /// The Gauss orders used on wall `w`.
    pub fn orders_for(&self, w: &Wall) -> [usize; 2] {
        match (self.spacing, self.orders) {
            (Some(s), _) => w
                .spacing()
                .map(|h| ((h / s).ceil() as usize).clamp(1, super::quadrature::MAX_ORDER)),
            (None, Some(o)) => o,
            (None, None) => w.mesh().quadrature,
        }
    }

    pub fn law(&self) -> &LennardJones {
        &self.lj
    }
    pub fn skin(&self) -> f64 {
        self.skin
    }
    /// How many times the pair list has been built.
    pub fn builds(&self) -> usize {
        self.builds
    }
    /// Pairs in the current list (0 before the first evaluation).
    pub fn pairs(&self) -> usize {
        self.list.as_ref().map_or(0, |l| l.nbr.len())
    }
    /// Drop the pair list (the next evaluation rebuilds it).
    pub fn invalidate(&mut self) {
        self.list = None;
    }

    fn needs_rebuild(&self, xa: &[Vec3], xb: &[Vec3]) -> bool {
        let Some(l) = &self.list else { return true };
        if l.ref_a.len() != xa.len() || l.ref_b.len() != xb.len() {
            return true;
        }
        let lim = 0.25 * self.skin * self.skin;
        let moved = |now: &[Vec3], then: &[Vec3]| {
            now.par_iter()
                .zip(then)
                .any(|(x, y)| (x - y).norm_squared() > lim)
        };
        moved(xa, &l.ref_a) || moved(xb, &l.ref_b)
    }

    fn update(&mut self, xa: &[Vec3], xb: &[Vec3]) {
        if self.needs_rebuild(xa, xb) {
            self.list = Some(build_pairs(xa, xb, self.lj.r_cut + self.skin));
            self.builds += 1;
        }
    }

    fn ensure_samplings(&mut self, a: &Wall, b: &Wall) -> Result<(), VdwError> {
        let fits = |s: &Sampling, w: &Wall| {
            s.value.len() == w.elements().len() * s.points_per_element
                && s.orders == self.orders_for(w)
        };
        match &self.samplings {
            Some([sa, sb]) if fits(sa, a) && fits(sb, b) => {}
            _ => {
                self.samplings = Some([
                    a.sampling(self.orders_for(a))?,
                    b.sampling(self.orders_for(b))?,
                ]);
            }
        }
        Ok(())
    }

    /// The sample points of both walls at their DOFs (B with its periodic images), with the
    /// pair list brought up to date.
    fn prepare(&mut self, a: &Wall, da: &[f64], b: &Wall, db: &[f64]) -> Result<Points, VdwError> {
        self.ensure_samplings(a, b)?;
        let [sa, sb] = self.samplings.as_ref().expect("samplings built");
        let xa = a.sample_positions(sa, da)?;
        let xb = b.sample_positions(sb, db)?;
        let images = match (a.period(da), b.period(db)) {
            (None, None) => 0,
            (Some(_), Some(t)) => {
                let len = t.norm();
                if !(len.is_finite() && len > 0.0) {
                    return Err(VdwError::Period(len));
                }
                ((self.lj.r_cut + self.skin) / len).ceil() as i32
            }
            _ => return Err(VdwError::MixedEnds),
        };
        let t = b.period(db).unwrap_or_else(Vec3::zeros);
        let rho_a = 1.0 / a.density().lattice.area_per_atom();
        let rho_b = 1.0 / b.density().lattice.area_per_atom();
        let mut xb_all = Vec::with_capacity(xb.len() * (2 * images as usize + 1));
        for k in -images..=images {
            xb_all.extend(xb.iter().map(|x| x + t * k as f64));
        }
        let wa = sa.weight.iter().map(|w| rho_a * w).collect();
        let wb: Vec<f64> = sb.weight.iter().map(|w| rho_b * w).collect();
        self.update(&xa, &xb_all);
        let nb = xb.len();
        Ok(Points {
            wa,
            pb: xb_all
                .iter()
                .enumerate()
                .map(|(i, x)| [x.x, x.y, x.z, wb[i % nb]])
                .collect(),
            xa,
            nb,
            images,
        })
    }

    /// E between the walls at DOFs `da` (wall `a`) and `db` (wall `b`).
    pub fn energy(&mut self, a: &Wall, da: &[f64], b: &Wall, db: &[f64]) -> Result<f64, VdwError> {
        let Points { xa, wa, pb, .. } = self.prepare(a, da, b, db)?;
        let l = self.list.as_ref().expect("pair list built");
        let lj = self.lj;
        let e = (0..xa.len())
            .into_par_iter()
            .with_min_len(64)
            .map(|p| {
                let x = xa[p];
                let mut e = 0.0;
                for &q in &l.nbr[l.start[p]..l.start[p + 1]] {
                    let b = &pb[q as usize];
                    let (dx, dy, dz) = (x.x - b[0], x.y - b[1], x.z - b[2]);
                    e += b[3] * lj.eval_sq(dx * dx + dy * dy + dz * dz).0;
                }
                wa[p] * e
            })
            .sum();
        Ok(e)
    }

    /// E, with dE/d(DOFs of a) added into `ga` and dE/d(DOFs of b) into `gb`.
    pub fn energy_gradient_into(
        &mut self,
        a: &Wall,
        da: &[f64],
        b: &Wall,
        db: &[f64],
        ga: &mut [f64],
        gb: &mut [f64],
    ) -> Result<f64, VdwError> {
        check_gradient_lengths(a, ga, b, gb)?;
        let Points {
            xa,
            wa,
            pb,
            nb,
            images,
        } = self.prepare(a, da, b, db)?;
        let l = self.list.as_ref().expect("pair list built");
        let lj = self.lj;
        let nb_all = pb.len();
        let rc2 = lj.r_cut * lj.r_cut;
        let mut fa = vec![Vec3::zeros(); xa.len()];
        let (e, fb_all) = fa
            .par_iter_mut()
            .enumerate()
            .with_min_len(256)
            .fold(
                || (0.0, vec![Vec3::zeros(); nb_all]),
                |(mut e, mut fb), (p, fp)| {
                    let x = xa[p];
                    let mut ep = 0.0;
                    let mut gp = [0.0; 3];
                    for &q in &l.nbr[l.start[p]..l.start[p + 1]] {
                        let q = q as usize;
                        let b = &pb[q];
                        let d = [x.x - b[0], x.y - b[1], x.z - b[2]];
                        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                        if r2 >= rc2 {
                            continue;
                        }
                        let (v, dv_r) = lj.eval_sq(r2);
                        ep += b[3] * v;
                        let c = b[3] * dv_r;
                        let f = [c * d[0], c * d[1], c * d[2]];
                        gp[0] += f[0];
                        gp[1] += f[1];
                        gp[2] += f[2];
                        let g = &mut fb[q];
                        g.x -= wa[p] * f[0];
                        g.y -= wa[p] * f[1];
                        g.z -= wa[p] * f[2];
                    }
                    *fp = Vec3::new(gp[0], gp[1], gp[2]) * wa[p];
                    e += wa[p] * ep;
                    (e, fb)
                },
            )
            .reduce(
                || (0.0, vec![Vec3::zeros(); nb_all]),
                |(e1, mut f1), (e2, f2)| {
                    for (x, y) in f1.iter_mut().zip(&f2) {
                        *x += y;
                    }
                    (e1 + e2, f1)
                },
            );
        // Fold the images back onto their points; image k moves with k T.
        let mut fb = vec![Vec3::zeros(); nb];
        let mut gt = Vec3::zeros();
        for (i, f) in fb_all.iter().enumerate() {
            fb[i % nb] += f;
            gt += f * ((i / nb) as i32 - images) as f64;
        }
        let [sa, sb] = self.samplings.as_ref().expect("samplings built");
        a.sample_scatter_add(sa, &fa, ga);
        b.sample_scatter_add(sb, &fb, gb);
        if let Some(t) = b.period_offset() {
            for d in 0..3 {
                gb[t + d] += gt[d];
            }
        }
        Ok(e)
    }
}

/// The gradient buffers of a wall pair must match the walls' DOF counts.
pub(crate) fn check_gradient_lengths(
    a: &Wall,
    ga: &[f64],
    b: &Wall,
    gb: &[f64],
) -> Result<(), VdwError> {
    for (w, g, what) in [(a, ga, "gradient of wall A"), (b, gb, "gradient of wall B")] {
        if g.len() != w.dof_count() {
            return Err(VdwError::Length {
                what,
                expected: w.dof_count(),
                got: g.len(),
            });
        }
    }
    Ok(())
}

/// What both kernels need of the two walls at given DOFs.
struct Points {
    /// Sample-point positions of wall A.
    xa: Vec<Vec3>,
    /// Atom weights rho w_p of wall A's points.
    wa: Vec<f64>,
    /// Wall B's points and their images (image-major, k = -images..=images), packed as
    /// (x, y, z, rho w_q).
    pb: Vec<[f64; 4]>,
    /// Points of B per image.
    nb: usize,
    images: i32,
}

/// Pairs (p in A, q in B) with |x_p - x_q| < cut, by a uniform grid of cell size `cut` over B.
fn build_pairs(xa: &[Vec3], xb: &[Vec3], cut: f64) -> PairList {
    let mut lo = Vec3::repeat(f64::INFINITY);
    let mut hi = Vec3::repeat(f64::NEG_INFINITY);
    for x in xb {
        lo = lo.inf(x);
        hi = hi.sup(x);
    }
    let dims: [usize; 3] = if xb.is_empty() {
        [1; 3]
    } else {
        std::array::from_fn(|d| ((hi[d] - lo[d]) / cut).floor() as usize + 1)
    };
    let cell_of =
        |x: &Vec3| -> [i64; 3] { std::array::from_fn(|d| ((x[d] - lo[d]) / cut).floor() as i64) };
    let flat = |c: [usize; 3]| (c[2] * dims[1] + c[1]) * dims[0] + c[0];
    let ncell = dims[0] * dims[1] * dims[2];
    // Counting sort of B into cells.
    let mut count = vec![0usize; ncell + 1];
    let cells_b: Vec<usize> = xb
        .iter()
        .map(|x| {
            let c = cell_of(x);
            flat(std::array::from_fn(|d| {
                (c[d].max(0) as usize).min(dims[d] - 1)
            }))
        })
        .collect();
    for &c in &cells_b {
        count[c + 1] += 1;
    }
    for i in 0..ncell {
        count[i + 1] += count[i];
    }
    let mut fill = count.clone();
    let mut sorted = vec![0u32; xb.len()];
    for (q, &c) in cells_b.iter().enumerate() {
        sorted[fill[c]] = q as u32;
        fill[c] += 1;
    }
    let cut2 = cut * cut;
    let lists: Vec<Vec<u32>> = xa
        .par_iter()
        .map(|x| {
            let c = cell_of(x);
            let mut out = Vec::new();
            for dz in -1..=1i64 {
                for dy in -1..=1i64 {
                    for dx in -1..=1i64 {
                        let n = [c[0] + dx, c[1] + dy, c[2] + dz];
                        if (0..3).any(|d| n[d] < 0 || n[d] >= dims[d] as i64) {
                            continue;
                        }
                        let k = flat(std::array::from_fn(|d| n[d] as usize));
                        for &q in &sorted[count[k]..count[k + 1]] {
                            if (x - xb[q as usize]).norm_squared() < cut2 {
                                out.push(q);
                            }
                        }
                    }
                }
            }
            out.sort_unstable();
            out
        })
        .collect();
    let mut start = Vec::with_capacity(xa.len() + 1);
    start.push(0);
    for l in &lists {
        start.push(start.last().unwrap() + l.len());
    }
    PairList {
        start,
        nbr: lists.concat(),
        ref_a: xa.to_vec(),
        ref_b: xb.to_vec(),
    }
}

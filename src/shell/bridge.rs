//! Homogenised covalent bridges between two walls (PHYSICS.md section 4).
//!
//! E_bg = integral over the MASTER wall's reference area of (rho / s_0) V_bg(phi(X), phi(X')),
//! rho the bridges per reference graphene cell (area s_0, two atoms) of the master wall and X'
//! the material point of the SLAVE wall facing X. cntqc takes the OUTER wall of a pair as the
//! master (every point of it faces the inner wall; the atomistic builder counts bridges per
//! outer-wall cell in the same way). X' has the same fractional parameters as X: the same
//! angle around (all walls put control column 0 at angle 0) and the same axial position (all
//! walls have the same reference length).
//!
//! V_bg = k_r / 2 (r - r_0)^2 + k_theta / 2 theta^2 ([`BridgeLaw`], theta_0 = 0), r = |r|,
//! r = phi(X') - phi(X), theta the angle between r and the master wall's CURRENT unit normal
//! (oriented towards the slave). In the reference tube that normal is the radial direction
//! of the paper's law; measuring from the current normal keeps the law frame-indifferent, so
//! a rigid rotation (a twisted tube's end, a bent tube's arm) costs no bridge energy.
//!
//! Breaking is irreversible and is state ([`BridgeTerm::alive`], one flag per quadrature
//! point): within one minimisation the law is the smooth quadratic, also beyond r_cut, and
//! [`BridgeTerm::update`] (called between minimisations, never inside a line search) removes
//! the points whose bridge is longer than r_cut; the caller re-solves the step when any broke.
//!
//! Quadrature: Gauss-Legendre per knot span of the master wall, `orders` = [around, along]
//! (the paper used 2 points; `tests/shell_bridge.rs` has the convergence study).

use std::sync::Arc;

use super::vdw_local::surface_point;
use super::wall::{QuadraturePoint, ShellError, Wall, NODES};
use crate::calibration::law::BridgeLaw;
use crate::calibration::BridgeType;
use crate::math::Vec3;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BridgeError {
    #[error("bridge law: {field} = {value} {message}")]
    Law {
        field: &'static str,
        value: f64,
        message: &'static str,
    },
    #[error("bridge density {0} is outside [0, 1/3): it counts bridges per reference cell of the master wall, and the sp2 weakening 1 - 3 rho must stay positive")]
    Density(f64),
    #[error("the master (outer) wall must be larger than the slave (inner) wall: reference radii {outer} A and {inner} A")]
    Order { inner: f64, outer: f64 },
    #[error(transparent)]
    Shell(#[from] ShellError),
    #[error("{what} has {got} entries, the wall needs {expected}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("non-finite bridge vector at master point {point} (NaN or infinite coordinates): the solver diverged")]
    NonFinite { point: usize },
    #[error("degenerate master surface at point {point} (x_,1 x x_,2 = 0)")]
    Degenerate { point: usize },
    #[error("bridge site {site}: angle {phi} rad, axial position {z} A must be finite and the position within the wall's reference length 0..{length} A")]
    Site {
        site: usize,
        phi: f64,
        z: f64,
        length: f64,
    },
}

/// Check a bridge law for physical parameters.
pub fn check_law(law: &BridgeLaw) -> Result<(), BridgeError> {
    let bad = |field, value, message| {
        Err(BridgeError::Law {
            field,
            value,
            message,
        })
    };
    if !(law.r0_a.is_finite() && law.r0_a > 0.0) {
        return bad("r0_a", law.r0_a, "must be a positive length (A)");
    }
    if !(law.k_r_ev_per_a2.is_finite() && law.k_r_ev_per_a2 >= 0.0) {
        return bad("k_r_ev_per_a2", law.k_r_ev_per_a2, "must be >= 0 (eV/A^2)");
    }
    if !(law.k_theta_ev_per_rad2.is_finite() && law.k_theta_ev_per_rad2 >= 0.0) {
        return bad(
            "k_theta_ev_per_rad2",
            law.k_theta_ev_per_rad2,
            "must be >= 0 (eV/rad^2)",
        );
    }
    if !(law.r_cut_a.is_finite() && law.r_cut_a > law.r0_a) {
        return bad("r_cut_a", law.r_cut_a, "must be finite and exceed r0_a");
    }
    Ok(())
}

/// The slave wall's basis at the point facing one master point (fixed: a material point).
#[derive(Debug, Clone)]
struct Facing {
    nodes: [usize; NODES],
    wraps: [i32; NODES],
    value: [f64; NODES],
}

/// The immutable part of the bridge term of one wall pair: the law, the density, and per
/// master quadrature point its basis data, its weight and the facing slave basis.
#[derive(Debug)]
pub struct BridgeGeometry {
    law: BridgeLaw,
    density: f64,
    /// Gauss points per master span, or `None` for bridges at discrete sites.
    orders: Option<[usize; 2]>,
    /// Master points in element order, with their element.
    master: Vec<QuadraturePoint>,
    element: Vec<usize>,
    /// Bridges each master point stands for: (rho / s_0) times its reference area, or 1 for
    /// a discrete site.
    weight: Vec<f64>,
    facing: Vec<Facing>,
    /// +1 when the master's x_,1 x x_,2 points towards the slave (inward), -1 otherwise.
    sigma: f64,
}

impl BridgeGeometry {
    /// Bridges of `law` at `density` (per master reference cell) between `inner` (slave) and
    /// `outer` (master), sampled by `orders` Gauss points per master span.
    pub fn new(
        law: BridgeLaw,
        density: f64,
        inner: &Wall,
        outer: &Wall,
        orders: [usize; 2],
    ) -> Result<Self, BridgeError> {
        if !(density.is_finite() && (0.0..1.0 / 3.0).contains(&density)) {
            return Err(BridgeError::Density(density));
        }
        let master = outer.quadrature_points(orders)?;
        let q = orders[0] * orders[1];
        let element = (0..master.len()).map(|p| p / q).collect();
        let cell_area = 2.0 * outer.density().lattice.area_per_atom();
        let weight = master
            .iter()
            .map(|q| density / cell_area * q.weight)
            .collect();
        Self::build(
            law,
            density,
            Some(orders),
            inner,
            outer,
            master,
            element,
            weight,
        )
    }

    /// Discrete bridges of `law`, one at each of `sites` = (angle around in rad, reference
    /// axial position X2 in A) of the master (`outer`) wall, each joining that material point
    /// to the facing one of `inner`: the atomistic bridges themselves rather than their
    /// density (a short tube with a few bridges, where they act as local defects).
    pub fn at_sites(
        law: BridgeLaw,
        inner: &Wall,
        outer: &Wall,
        sites: &[[f64; 2]],
    ) -> Result<Self, BridgeError> {
        let length = outer.mesh().length_a;
        let mut placed = Vec::with_capacity(sites.len());
        for (k, &[phi, z]) in sites.iter().enumerate() {
            if !(phi.is_finite() && z.is_finite() && (0.0..=length).contains(&z)) {
                return Err(BridgeError::Site {
                    site: k,
                    phi,
                    z,
                    length,
                });
            }
            let theta = [
                phi.rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU
                    * outer.mesh().columns as f64,
                outer.axial_parameter(z),
            ];
            placed.push(outer.point_at(theta));
        }
        placed.sort_by_key(|(e, _)| *e);
        let (element, master): (Vec<usize>, Vec<QuadraturePoint>) = placed.into_iter().unzip();
        let weight = vec![1.0; master.len()];
        let cells = outer.atoms() / 2.0;
        let density = master.len() as f64 / cells;
        Self::build(law, density, None, inner, outer, master, element, weight)
    }

    #[allow(clippy::too_many_arguments)]
    fn build(
        law: BridgeLaw,
        density: f64,
        orders: Option<[usize; 2]>,
        inner: &Wall,
        outer: &Wall,
        master: Vec<QuadraturePoint>,
        element: Vec<usize>,
        weight: Vec<f64>,
    ) -> Result<Self, BridgeError> {
        check_law(&law)?;
        let (ri, ro) = (inner.reference_radius(), outer.reference_radius());
        if ro <= ri {
            return Err(BridgeError::Order {
                inner: ri,
                outer: ro,
            });
        }
        // The facing point: the same fraction of the parameter range in both directions.
        let scale = [
            inner.mesh().columns as f64 / outer.mesh().columns as f64,
            inner.mesh().axial_spans as f64 / outer.mesh().axial_spans as f64,
        ];
        let zeros = vec![0.0; inner.dof_count()];
        let facing = master
            .iter()
            .map(|q| {
                let p = surface_point(
                    inner,
                    &zeros,
                    Vec3::zeros(),
                    [q.theta[0] * scale[0], q.theta[1] * scale[1]],
                );
                Facing {
                    nodes: p.nodes,
                    wraps: p.wraps,
                    value: p.value,
                }
            })
            .collect();
        // Orientation of the master normal on the reference cylinder.
        let cyl = outer.cylinder(ro, 1.0);
        let k = outer.kinematics(&cyl)?;
        let q = &k[0];
        let radial = Vec3::new(q.position.x, q.position.y, 0.0);
        let sigma = if q.normal.dot(&radial) > 0.0 {
            -1.0
        } else {
            1.0
        };
        Ok(Self {
            law,
            density,
            orders,
            master,
            element,
            weight,
            facing,
            sigma,
        })
    }

    pub fn law(&self) -> &BridgeLaw {
        &self.law
    }
    /// Bridges per reference cell of the master wall.
    pub fn density(&self) -> f64 {
        self.density
    }
    /// Gauss points per master span (`None`: discrete sites).
    pub fn orders(&self) -> Option<[usize; 2]> {
        self.orders
    }
    /// Master quadrature points (one potential bridge site each).
    pub fn points(&self) -> usize {
        self.master.len()
    }
    /// The number of bridges the term stands for: rho times the master's reference cells.
    pub fn bridges(&self) -> f64 {
        self.weight.iter().sum()
    }
}

/// The linearised stiffness of one master point's bridges, for a preconditioner: the
/// master element and basis values, the facing slave nodes and basis values, and the
/// stiffnesses along the bridge (radial, k_r times the bridges the point stands for) and
/// across it (k_theta / r_0^2 times the same, from theta ~ s / r_0).
pub struct BridgeSpring<'a> {
    pub element: usize,
    pub master: &'a QuadraturePoint,
    pub slave_nodes: [usize; NODES],
    pub slave_value: [f64; NODES],
    pub radial: f64,
    pub tangential: f64,
}

impl BridgeGeometry {
    /// Every master point's [`BridgeSpring`] (broken or not: a preconditioner needs no
    /// precision).
    pub fn springs(&self) -> impl Iterator<Item = BridgeSpring<'_>> {
        let (kr, kt, r0) = (
            self.law.k_r_ev_per_a2,
            self.law.k_theta_ev_per_rad2,
            self.law.r0_a,
        );
        (0..self.master.len()).map(move |p| BridgeSpring {
            element: self.element[p],
            master: &self.master[p],
            slave_nodes: self.facing[p].nodes,
            slave_value: self.facing[p].value,
            radial: kr * self.weight[p],
            tangential: kt / (r0 * r0) * self.weight[p],
        })
    }
}

/// One bridge sample evaluated: energy density factor and derivatives.
struct Sample {
    energy: f64,
    /// dV/dr (vector).
    g_r: Vec3,
    /// dV/dm, m = x_,1 x x_,2 (vector), through the normal n = m / |m|.
    g_m: Vec3,
}

/// V_bg and its derivatives for the bridge vector `r` and the master's unnormalised normal
/// `m`; `sigma` orients m towards the slave.
fn sample(law: &BridgeLaw, r: Vec3, m: Vec3, sigma: f64) -> Option<Sample> {
    let ml = m.norm();
    let rl = r.norm();
    if ml.is_nan() || rl.is_nan() || ml <= 0.0 || rl <= 0.0 {
        return None;
    }
    let n = m / ml;
    let rn = r.dot(&n);
    let c = sigma * rn;
    let r_perp = r - n * rn;
    let s = r_perp.norm();
    let theta = s.atan2(c);
    // theta / s, finite as s -> 0 (theta = atan2(s, c) ~ s / c).
    let f = if s > 1e-12 * rl {
        theta / s
    } else {
        1.0 / c.max(1e-300)
    };
    let rho2 = rl * rl;
    let (kr, kt) = (law.k_r_ev_per_a2, law.k_theta_ev_per_rad2);
    let dr = rl - law.r0_a;
    let energy = 0.5 * kr * dr * dr + 0.5 * kt * theta * theta;
    // theta d(theta) = (c f / rho^2) [r_perp . dr - rn r_perp . dn]
    //                - (theta s sigma / rho^2) [n . dr + r_perp . dn]   (dn is normal to n).
    let a = c * f / rho2;
    let b = theta * s * sigma / rho2;
    let g_r = r * (kr * dr / rl) + (r_perp * a - n * b) * kt;
    let g_n = r_perp * (-(a * rn + b) * kt);
    // dn = (I - n n^T) dm / |m|.
    let g_m = (g_n - n * g_n.dot(&n)) / ml;
    Some(Sample { energy, g_r, g_m })
}

/// One master point as [`BridgeTerm::for_each_point`] hands it out.
struct Visit<'a> {
    point: usize,
    element: usize,
    qp: &'a QuadraturePoint,
    /// Master position and tangents x_,1, x_,2.
    x: Vec3,
    a1: Vec3,
    a2: Vec3,
    /// The facing slave point.
    xs: Vec3,
}

/// The bridge term of one wall pair with its state: which bridges still hold.
#[derive(Debug, Clone)]
pub struct BridgeTerm {
    geometry: Arc<BridgeGeometry>,
    alive: Vec<bool>,
}

impl BridgeTerm {
    pub fn new(geometry: Arc<BridgeGeometry>) -> Self {
        let alive = vec![true; geometry.points()];
        Self { geometry, alive }
    }
    pub fn geometry(&self) -> &BridgeGeometry {
        &self.geometry
    }
    /// Per master quadrature point: does its bridge hold?
    pub fn alive(&self) -> &[bool] {
        &self.alive
    }
    /// Put back the flags of an earlier [`Self::alive`] (a failed load-step attempt is
    /// undone; breaking is irreversible only along accepted states).
    pub(crate) fn restore_alive(&mut self, alive: &[bool]) {
        self.alive.copy_from_slice(alive);
    }
    /// Bridges still holding (rho times the master area of the unbroken points).
    pub fn bridges_alive(&self) -> f64 {
        self.geometry
            .weight
            .iter()
            .zip(&self.alive)
            .filter(|(_, &a)| a)
            .map(|(w, _)| w)
            .sum()
    }

    fn check(&self, inner: &Wall, di: &[f64], outer: &Wall, dm: &[f64]) -> Result<(), BridgeError> {
        check_lengths(
            ["the inner DOF vector", "the outer DOF vector"],
            inner,
            di,
            outer,
            dm,
        )
    }

    /// Visit every unbroken master point, element by element.
    fn for_each_point(
        &self,
        inner: &Wall,
        di: &[f64],
        outer: &Wall,
        dm: &[f64],
        mut visit: impl FnMut(&Visit),
    ) {
        let g = &*self.geometry;
        let ti = inner.period(di).unwrap_or_else(Vec3::zeros);
        let mut gathered = (usize::MAX, [Vec3::zeros(); NODES]);
        for p in 0..g.master.len() {
            if !self.alive[p] {
                continue;
            }
            let e = g.element[p];
            if gathered.0 != e {
                gathered = (e, outer.gather(e, dm));
            }
            let xe = &gathered.1;
            let qp = &g.master[p];
            let (mut x, mut a1, mut a2) = (Vec3::zeros(), Vec3::zeros(), Vec3::zeros());
            for ((xk, v), g) in xe.iter().zip(&qp.value).zip(&qp.grad) {
                x += xk * *v;
                a1 += xk * g[0];
                a2 += xk * g[1];
            }
            let f = &g.facing[p];
            let mut xs = Vec3::zeros();
            for k in 0..NODES {
                let i = 3 * f.nodes[k];
                let y = Vec3::new(di[i], di[i + 1], di[i + 2]) + ti * f.wraps[k] as f64;
                xs += y * f.value[k];
            }
            visit(&Visit {
                point: p,
                element: e,
                qp,
                x,
                a1,
                a2,
                xs,
            });
        }
    }

    /// E_bg (eV) at the DOFs of the inner (slave) and outer (master) walls.
    pub fn energy(
        &self,
        inner: &Wall,
        di: &[f64],
        outer: &Wall,
        dm: &[f64],
    ) -> Result<f64, BridgeError> {
        self.check(inner, di, outer, dm)?;
        let g = &*self.geometry;
        let mut energy = 0.0;
        let mut failure = None;
        self.for_each_point(inner, di, outer, dm, |v| {
            match sample(&g.law, v.xs - v.x, v.a1.cross(&v.a2), g.sigma) {
                Some(s) if s.energy.is_finite() => energy += g.weight[v.point] * s.energy,
                _ => {
                    failure.get_or_insert(v.point);
                }
            }
        });
        match failure {
            Some(p) => Err(point_error(p, di, dm)),
            None => Ok(energy),
        }
    }

    /// E_bg (eV); its gradient is ADDED to `gi` (inner wall DOFs) and `gm` (outer wall DOFs).
    pub fn energy_gradient_into(
        &self,
        inner: &Wall,
        di: &[f64],
        outer: &Wall,
        dm: &[f64],
        gi: &mut [f64],
        gm: &mut [f64],
    ) -> Result<f64, BridgeError> {
        self.check(inner, di, outer, dm)?;
        check_lengths(
            ["the inner gradient", "the outer gradient"],
            inner,
            gi,
            outer,
            gm,
        )?;
        let g = &*self.geometry;
        let mut energy = 0.0;
        let mut failure = None;
        let mut local = [Vec3::zeros(); NODES];
        let mut current = usize::MAX;
        let flush = |e: usize, local: &mut [Vec3; NODES], gm: &mut [f64]| {
            if e != usize::MAX {
                outer.scatter_add(e, local, gm);
                *local = [Vec3::zeros(); NODES];
            }
        };
        self.for_each_point(inner, di, outer, dm, |v| {
            let (p, qp, a1, a2) = (v.point, v.qp, v.a1, v.a2);
            if v.element != current {
                flush(current, &mut local, gm);
                current = v.element;
            }
            let Some(s) =
                sample(&g.law, v.xs - v.x, a1.cross(&a2), g.sigma).filter(|s| s.energy.is_finite())
            else {
                failure.get_or_insert(p);
                return;
            };
            let w = g.weight[p];
            energy += w * s.energy;
            let (gr, gmv) = (s.g_r * w, s.g_m * w);
            let (c1, c2) = (a2.cross(&gmv), gmv.cross(&a1));
            for ((l, g), v) in local.iter_mut().zip(&qp.grad).zip(&qp.value) {
                *l += c1 * g[0] + c2 * g[1] - gr * *v;
            }
            let f = &g.facing[p];
            inner.scatter_point_add(&f.nodes, &f.wraps, &f.value, gr, gi);
        });
        flush(current, &mut local, gm);
        match failure {
            Some(p) => Err(point_error(p, di, dm)),
            None => Ok(energy),
        }
    }

    /// Break the bridges longer than r_cut (irreversibly); returns how many master points
    /// broke. Call between minimisations only.
    pub fn update(
        &mut self,
        inner: &Wall,
        di: &[f64],
        outer: &Wall,
        dm: &[f64],
    ) -> Result<usize, BridgeError> {
        self.check(inner, di, outer, dm)?;
        let cut = self.geometry.law.r_cut_a;
        let mut broken = Vec::new();
        self.for_each_point(inner, di, outer, dm, |v| {
            if (v.xs - v.x).norm() > cut {
                broken.push(v.point);
            }
        });
        for &p in &broken {
            self.alive[p] = false;
        }
        Ok(broken.len())
    }
}

/// Both walls' vectors (DOFs or gradients, named by `what`) have the walls' DOF counts.
fn check_lengths(
    what: [&'static str; 2],
    inner: &Wall,
    di: &[f64],
    outer: &Wall,
    dm: &[f64],
) -> Result<(), BridgeError> {
    for (what, w, d) in [(what[0], inner, di), (what[1], outer, dm)] {
        if d.len() != w.dof_count() {
            return Err(BridgeError::Length {
                what,
                expected: w.dof_count(),
                got: d.len(),
            });
        }
    }
    Ok(())
}

/// Why master point `point` could not be evaluated.
fn point_error(point: usize, di: &[f64], dm: &[f64]) -> BridgeError {
    if di.iter().chain(dm).all(|v| v.is_finite()) {
        BridgeError::Degenerate { point }
    } else {
        BridgeError::NonFinite { point }
    }
}

/// The bridges of a tube: one type and law at one density between the listed wall pairs.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BridgeSettings {
    pub kind: BridgeType,
    pub law: BridgeLaw,
    /// Bridges per reference cell of each pair's master (outer) wall.
    pub density: f64,
    /// (inner, outer) wall index pairs.
    pub pairs: Vec<(usize, usize)>,
    /// Gauss points per master span [around, along].
    pub quadrature: [usize; 2],
    /// Discrete bridges at these (angle rad, reference axial position A) points of the
    /// master wall instead of the density field (one bridged pair only; `density` is then
    /// the equivalent N / cells of the master, recorded).
    pub sites: Option<Vec<[f64; 2]>>,
    /// Where the law came from: `calibrated`, `paper`, `plain_curvature` or a file path.
    pub params: String,
    /// The parameter file read, and its sha256 (none for the paper preset).
    pub params_file: Option<String>,
    pub params_sha256: Option<String>,
}

impl BridgeSettings {
    /// The intra-wall energy factor of each of `walls` walls: sp2 bridges remove one atom
    /// from each wall they join (a vacancy), which the paper models by scaling the wall's
    /// energy by 1 - 3 rho; a wall joined on both sides gets both factors. 1 for sp3.
    pub fn wall_scales(&self, walls: usize) -> Vec<f64> {
        let mut s = vec![1.0; walls];
        if self.kind != BridgeType::Sp3 {
            for &(a, b) in &self.pairs {
                s[a] *= 1.0 - 3.0 * self.density;
                s[b] *= 1.0 - 3.0 * self.density;
            }
        }
        s
    }
}

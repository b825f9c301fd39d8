//! The local (single-integral) vdW model between two walls: each point of one wall interacts
//! with the other wall as with a sheet at the local gap, symmetrised over both walls; the
//! sheet carries the other wall's reference curvature ([`CylinderPotential`]), the flat sheet
//! ([`SheetPotential`]) being its limit.
//!
//! The exact homogenised energy ([`super::vdw`]) is a double integral whose kernel varies on
//! the 1-2 A scale of the Lennard-Jones well, so it needs sample points about 1 A apart and a
//! pair list of ~10^2 neighbours per point. For nearly parallel walls the inner integral is
//! almost that of an infinite flat sheet at the local gap h, which has a closed form: an atom
//! at distance h from a sheet of areal density sigma has the energy sigma Phi(h),
//!   Phi(h) = 2 pi int_h^inf V_s(r) r dr
//! (V_s the tapered law; PHYSICS.md section 5: 2 pi rho^2 [C12/(10 h^10) - C6/(4 h^4)] per
//! area of two sheets without the taper). Here
//!   E_AB = 1/2 sum_{p in A} rho_A w_p (rho_B / j_p) Phi(h_p)
//!        + 1/2 sum_{q in B} rho_B w_q (rho_A / j_q) Phi(h_q),
//! w the reference-area weight of a quadrature point, rho = 1 / (area per atom) of the
//! reference lattice, j = deformed / reference area at the point (the facing wall's atom
//! density per deformed area is taken as rho / j of the point itself: both walls of a tube
//! stretch alike) and h_p = min over the other wall's surface of |x_p - y|, found by Newton
//! on the B-spline surface from the last evaluation's foot point. Summing both one-sided
//! integrals and halving cancels the leading curvature error (the inner wall sees a sheet
//! that is too small, the outer one too large): within 0.1-1 % of the double integral for
//! coaxial walls (tests/shell_vdw_local.rs measures it on relaxed, compressed, buckled and
//! rippled states). It degrades where the gap changes over a lateral distance comparable
//! to the gap (sharp kinks, walls peeling apart); use the exact model there.
//!
//! Gradient: at the foot point the distance is stationary in the foot parameters, so
//! dh/dx_p = u and dh/dy = -u, u = (x_p - y) / h (envelope theorem; also with the foot on the
//! open end of the other wall, where the active bound stays fixed); j = |x_,1 x x_,2| gives
//! dj/dx_,1 = x_,2 x n and dj/dx_,2 = n x x_,1.
//!
//! Cost: one projection (two or three Newton steps) and one Phi per quadrature point,
//! linear in the number of points and independent of the cutoff; the wall's own (intra-wall)
//! quadrature points are the sample points, as the integrand is smooth on the mesh scale.

use rayon::prelude::*;

use super::quadrature::{gauss_legendre, Rule1};
use super::vdw::{LennardJones, VdwError};
use super::wall::{AxialEnds, QuadraturePoint, Wall, NODES};
use crate::math::Vec3;

/// Phi(h) = 2 pi int_h^inf V_s(r) r dr for a tapered Lennard-Jones law (eV A^2 per atom pair
/// density, i.e. the energy of one atom facing a sheet of one atom per A^2).
#[derive(Debug, Clone)]
pub struct SheetPotential {
    lj: LennardJones,
    /// int_{r_on}^{r_cut} V_s(r) r dr.
    tail: f64,
    rule: Rule1,
}

impl SheetPotential {
    pub fn new(lj: LennardJones) -> Result<Self, VdwError> {
        lj.validate()?;
        let rule = gauss_legendre(16).expect("16-point rule");
        let mut p = Self {
            lj,
            tail: 0.0,
            rule,
        };
        p.tail = p.taper_integral(lj.r_on);
        Ok(p)
    }

    pub fn law(&self) -> &LennardJones {
        &self.lj
    }

    /// int_a^{r_cut} V_s(r) r dr for a in [r_on, r_cut], by the 16-point rule on two halves
    /// (the integrand is a smooth polynomial-times-power; exact to round-off).
    fn taper_integral(&self, a: f64) -> f64 {
        let b = self.lj.r_cut;
        if a >= b {
            return 0.0;
        }
        let mid = 0.5 * (a + b);
        [(a, mid), (mid, b)]
            .iter()
            .map(|&(lo, hi)| {
                let w = hi - lo;
                self.rule
                    .points
                    .iter()
                    .zip(&self.rule.weights)
                    .map(|(&t, &wt)| {
                        let r = lo + w * t;
                        wt * w * self.lj.eval(r).0 * r
                    })
                    .sum::<f64>()
            })
            .sum()
    }

    /// (Phi, dPhi/dh, d^2Phi/dh^2) at gap h (A); zero at and beyond r_cut.
    pub fn eval(&self, h: f64) -> (f64, f64, f64) {
        let lj = &self.lj;
        if h >= lj.r_cut {
            return (0.0, 0.0, 0.0);
        }
        let two_pi = 2.0 * std::f64::consts::PI;
        let (v, dv) = lj.eval(h);
        let integral = if h <= lj.r_on {
            let (i4, i4on) = (h.powi(-4), lj.r_on.powi(-4));
            lj.c12 / 10.0 * (i4 * i4 * h.powi(-2) - i4on * i4on * lj.r_on.powi(-2))
                - lj.c6 / 4.0 * (i4 - i4on)
                + self.tail
        } else {
            self.taper_integral(h)
        };
        (two_pi * integral, -two_pi * v * h, -two_pi * (dv * h + v))
    }
}

/// The energy of one atom at distance h from a cylinder of radius R carrying one atom per
/// A^2, on its concave (inside) or convex (outside) side: Phi_R(h) = int V_s(|x - y|) dA_y,
/// tabulated once per wall pair and side and interpolated by cubic Hermite polynomials (value
/// and derivative at the knots, so the interpolant's derivative is the gradient used).
///
/// This is the flat-sheet potential with the other wall's reference curvature: on coaxial
/// cylinders it is the exact inner integral, so the local model then only errs through the
/// deformation of the walls (the flat form errs by about 2 % on (5,5)/(10,10) with the 10 A
/// cutoff, tests/shell_vdw_local.rs). Below `H_MIN` (never reached by walls that do not
/// interpenetrate) the flat sheet, shifted to join continuously, takes over.
#[derive(Debug, Clone)]
pub struct CylinderPotential {
    radius: f64,
    inside: bool,
    h0: f64,
    dh: f64,
    /// (Phi, dPhi/dh) at h0 + i dh.
    knots: Vec<(f64, f64)>,
    flat: SheetPotential,
    flat_shift: f64,
}

/// Smallest tabulated gap (A).
const H_MIN: f64 = 1.0;
/// Knot spacing (A).
const H_STEP: f64 = 0.01;

impl CylinderPotential {
    pub fn new(lj: LennardJones, radius: f64, inside: bool) -> Result<Self, VdwError> {
        let flat = SheetPotential::new(lj)?;
        if !(radius.is_finite() && radius > 0.0) {
            return Err(VdwError::NonPositive {
                name: "cylinder radius",
                value: radius,
            });
        }
        let n = ((lj.r_cut - H_MIN) / H_STEP).ceil() as usize + 1;
        let rule_phi = gauss_legendre(16).expect("16-point rule");
        let rule_z = gauss_legendre(16).expect("16-point rule");
        let knots: Vec<(f64, f64)> = (0..n)
            .into_par_iter()
            .map(|i| {
                let h = H_MIN + i as f64 * H_STEP;
                cylinder_integral(&lj, radius, inside, h, &rule_phi, &rule_z)
            })
            .collect();
        let mut p = Self {
            radius,
            inside,
            h0: H_MIN,
            dh: H_STEP,
            knots,
            flat,
            flat_shift: 0.0,
        };
        p.flat_shift = p.knots[0].0 - p.flat.eval(H_MIN).0;
        Ok(p)
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }
    pub fn inside(&self) -> bool {
        self.inside
    }

    /// (Phi_R, dPhi_R/dh) at gap h.
    pub fn eval(&self, h: f64) -> (f64, f64) {
        if h < self.h0 {
            let (v, d, _) = self.flat.eval(h);
            return (v + self.flat_shift, d);
        }
        let x = (h - self.h0) / self.dh;
        let i = x.floor() as usize;
        if i + 1 >= self.knots.len() {
            return (0.0, 0.0);
        }
        let t = x - i as f64;
        let (p0, m0) = self.knots[i];
        let (p1, m1) = self.knots[i + 1];
        let (m0, m1) = (m0 * self.dh, m1 * self.dh);
        let t2 = t * t;
        let t3 = t2 * t;
        let v = (2.0 * t3 - 3.0 * t2 + 1.0) * p0
            + (t3 - 2.0 * t2 + t) * m0
            + (-2.0 * t3 + 3.0 * t2) * p1
            + (t3 - t2) * m1;
        let dv = (6.0 * t2 - 6.0 * t) * p0
            + (3.0 * t2 - 4.0 * t + 1.0) * m0
            + (-6.0 * t2 + 6.0 * t) * p1
            + (3.0 * t2 - 2.0 * t) * m1;
        (v, dv / self.dh)
    }
}

/// (Phi_R(h), dPhi_R/dh): the atom at distance rho = R -+ h from the axis, the cylinder
/// points (R cos phi, R sin phi, z). Over the angles where the cylinder comes within r_cut,
/// split at the nearest point, and over z in [0, sqrt(r_cut^2 - d^2)] (even in z), with
/// composite 16-point Gauss rules refined where the kernel is narrow.
fn cylinder_integral(
    lj: &LennardJones,
    radius: f64,
    inside: bool,
    h: f64,
    rule_phi: &Rule1,
    rule_z: &Rule1,
) -> (f64, f64) {
    let rc = lj.r_cut;
    let rho = if inside { radius - h } else { radius + h };
    if rho < 0.0 {
        return (0.0, 0.0);
    }
    // cos(phi_max) from rho^2 + R^2 - 2 rho R cos phi = rc^2.
    let c = ((rho * rho + radius * radius - rc * rc) / (2.0 * rho * radius.max(1e-300)))
        .clamp(-1.0, 1.0);
    let phi_max = c.acos();
    // Angular panels: finer near phi = 0 where the kernel peaks (width ~ h / R).
    let panels_phi = 12;
    let panels_z = 8;
    let mut e = 0.0;
    let mut de = 0.0;
    // Geometric panel edges in phi: phi_max * (k / panels)^2.
    for k in 0..panels_phi {
        let a = phi_max * (k as f64 / panels_phi as f64).powi(2);
        let b = phi_max * ((k + 1) as f64 / panels_phi as f64).powi(2);
        for (&tp, &wp) in rule_phi.points.iter().zip(&rule_phi.weights) {
            let phi = a + (b - a) * tp;
            let wphi = wp * (b - a) * 2.0 * radius; // both signs of phi
            let d2 = rho * rho + radius * radius - 2.0 * rho * radius * phi.cos();
            // d(d2)/dh: rho = R -+ h.
            let dd2 = (2.0 * rho - 2.0 * radius * phi.cos()) * if inside { -1.0 } else { 1.0 };
            let zmax2 = rc * rc - d2;
            if zmax2 <= 0.0 {
                continue;
            }
            let zmax = zmax2.sqrt();
            for kz in 0..panels_z {
                let za = zmax * (kz as f64 / panels_z as f64).powi(2);
                let zb = zmax * ((kz + 1) as f64 / panels_z as f64).powi(2);
                for (&tz, &wz) in rule_z.points.iter().zip(&rule_z.weights) {
                    let z = za + (zb - za) * tz;
                    let w = wphi * wz * (zb - za) * 2.0; // both signs of z
                    let r2 = d2 + z * z;
                    let (v, dv_r) = lj.eval_sq(r2);
                    e += w * v;
                    // dV/dh = (dV/dr / r) * (1/2) d(r^2)/dh.
                    de += w * dv_r * 0.5 * dd2;
                }
            }
        }
    }
    (e, de)
}

/// A point of a wall's surface with the basis behind it: what a projection returns.
#[derive(Debug, Clone, Copy)]
pub struct SurfacePoint {
    /// Parameter coordinates (theta1 around, theta2 along; theta2 unwrapped for periodic
    /// walls).
    pub theta: [f64; 2],
    pub position: Vec3,
    /// dx/dtheta_a.
    pub tangents: [Vec3; 2],
    /// d^2x/dtheta1^2, d^2x/dtheta2^2, d^2x/dtheta1 dtheta2.
    pub second: [Vec3; 3],
    pub nodes: [usize; NODES],
    /// Periods of T added to each node (periodic walls).
    pub wraps: [i32; NODES],
    pub value: [f64; NODES],
}

/// The surface of `wall` at parameter `theta` (see [`SurfacePoint`]); `t` the period vector
/// of a periodic wall (zero otherwise).
pub fn surface_point(wall: &Wall, dofs: &[f64], t: Vec3, theta: [f64; 2]) -> SurfacePoint {
    let [b1, b2] = wall.bases();
    let spans2 = wall.mesh().axial_spans as f64;
    let (theta2, shift) = match wall.mesh().ends {
        AxialEnds::Open => (theta[1].clamp(0.0, spans2), 0),
        AxialEnds::Periodic => {
            let k = (theta[1] / spans2).floor();
            (theta[1] - k * spans2, k as i32)
        }
    };
    let s1 = b1.eval(theta[0]);
    let s2 = b2.eval(theta2);
    let n1 = wall.mesh().columns;
    let mut p = SurfacePoint {
        theta: [theta[0], theta2 + shift as f64 * spans2],
        position: Vec3::zeros(),
        tangents: [Vec3::zeros(); 2],
        second: [Vec3::zeros(); 3],
        nodes: [0; NODES],
        wraps: [0; NODES],
        value: [0.0; NODES],
    };
    for b in 0..4 {
        for a in 0..4 {
            let k = a + 4 * b;
            let node = s2.index[b] * n1 + s1.index[a];
            let wrap = s2.wrap[b] + shift;
            let i = 3 * node;
            let x = Vec3::new(dofs[i], dofs[i + 1], dofs[i + 2]) + t * wrap as f64;
            let v = s1.value[a] * s2.value[b];
            p.position += x * v;
            p.tangents[0] += x * (s1.d1[a] * s2.value[b]);
            p.tangents[1] += x * (s1.value[a] * s2.d1[b]);
            p.second[0] += x * (s1.d2[a] * s2.value[b]);
            p.second[1] += x * (s1.value[a] * s2.d2[b]);
            p.second[2] += x * (s1.d1[a] * s2.d1[b]);
            p.nodes[k] = node;
            p.wraps[k] = wrap;
            p.value[k] = v;
        }
    }
    p
}

/// Newton steps allowed for one projection.
const MAX_PROJECTION_STEPS: usize = 40;
/// Converged when the next Newton step is below this (in spans): the foot is then known to
/// about the step (Newton converges quadratically), and that step is not taken, which saves
/// one surface evaluation per point (the distance is stationary in the foot, so its error is
/// of the order of the step squared; the direction's, and so the force's, of the step).
const PROJECTION_TOL: f64 = 1e-10;

/// The foot point on `wall` nearest to `x`, by Newton on |y(theta) - x|^2 / 2 from `guess`
/// (Gauss-Newton where the Hessian is not positive definite; steps capped at one span; the
/// axial parameter of an open wall held inside [0, spans]).
pub fn project(wall: &Wall, dofs: &[f64], t: Vec3, x: &Vec3, guess: [f64; 2]) -> SurfacePoint {
    let open = wall.mesh().ends == AxialEnds::Open;
    let spans2 = wall.mesh().axial_spans as f64;
    let mut theta = guess;
    if open {
        theta[1] = theta[1].clamp(0.0, spans2);
    }
    let mut p = surface_point(wall, dofs, t, theta);
    for _ in 0..MAX_PROJECTION_STEPS {
        let r = p.position - x;
        let [y1, y2] = p.tangents;
        let g = [r.dot(&y1), r.dot(&y2)];
        let jtj = [y1.dot(&y1), y2.dot(&y2), y1.dot(&y2)];
        let full = [
            jtj[0] + r.dot(&p.second[0]),
            jtj[1] + r.dot(&p.second[1]),
            jtj[2] + r.dot(&p.second[2]),
        ];
        let solve = |h: [f64; 3]| -> Option<[f64; 2]> {
            let det = h[0] * h[1] - h[2] * h[2];
            (h[0] > 0.0 && det > 0.0 && det.is_finite()).then(|| {
                [
                    -(h[1] * g[0] - h[2] * g[1]) / det,
                    -(h[0] * g[1] - h[2] * g[0]) / det,
                ]
            })
        };
        let Some(mut d) = solve(full).or_else(|| solve(jtj)) else {
            break;
        };
        let big = d[0].abs().max(d[1].abs());
        if big > 1.0 {
            d = [d[0] / big, d[1] / big];
        }
        let mut next = [theta[0] + d[0], theta[1] + d[1]];
        if open {
            next[1] = next[1].clamp(0.0, spans2);
        }
        let step = (next[0] - theta[0]).abs().max((next[1] - theta[1]).abs());
        if step < PROJECTION_TOL {
            break;
        }
        theta = next;
        p = surface_point(wall, dofs, t, theta);
    }
    p
}

/// The local vdW interaction of one wall pair (A, B), with the foot points of the last
/// evaluation as warm starts.
#[derive(Debug, Clone)]
pub struct LocalVdwPair {
    /// A's points against B's cylinder, B's points against A's (shared by every state of a
    /// tube).
    kernels: std::sync::Arc<[CylinderPotential; 2]>,
    /// Foot parameters on B of A's quadrature points, and on A of B's.
    feet: [Vec<[f64; 2]>; 2],
}

/// One element's share of one side: its energy and dE/d(its 16 nodes), summed over its
/// quadrature points.
struct ElementTerm {
    energy: f64,
    own: [Vec3; NODES],
}

/// One point's pull on the other wall: the foot's nodes, periodic images and basis values,
/// and the force there (`active` false where the point is beyond the cutoff).
#[derive(Clone, Copy)]
struct FootTerm {
    active: bool,
    nodes: [usize; NODES],
    wraps: [i32; NODES],
    value: [f64; NODES],
    force: Vec3,
}

impl FootTerm {
    const NONE: Self = Self {
        active: false,
        nodes: [0; NODES],
        wraps: [0; NODES],
        value: [0.0; NODES],
        force: Vec3::new(0.0, 0.0, 0.0),
    };
}

impl LocalVdwPair {
    /// The kernels of a pair with reference radii [R_A, R_B]: A's points see B's cylinder,
    /// B's points A's.
    pub fn kernels(lj: LennardJones, radii: [f64; 2]) -> Result<[CylinderPotential; 2], VdwError> {
        let [ra, rb] = radii;
        Ok([
            CylinderPotential::new(lj, rb, rb > ra)?,
            CylinderPotential::new(lj, ra, ra > rb)?,
        ])
    }

    /// A pair with kernels built before (see [`Self::kernels`]).
    pub fn with_kernels(kernels: std::sync::Arc<[CylinderPotential; 2]>) -> Self {
        Self {
            kernels,
            feet: [Vec::new(), Vec::new()],
        }
    }

    /// Quadrature points of both walls (the samples of this model).
    pub fn points(&self) -> usize {
        self.feet[0].len() + self.feet[1].len()
    }

    /// Foot-point guesses for `own` points projected onto `other`: the point with the same
    /// fractional parameters (coaxial walls built alike start facing each other).
    fn initial_feet(own: &Wall, other: &Wall) -> Vec<[f64; 2]> {
        let f1 = other.mesh().columns as f64 / own.mesh().columns as f64;
        let f2 = other.mesh().axial_spans as f64 / own.mesh().axial_spans as f64;
        own.points()
            .iter()
            .map(|qp| [qp.theta[0] * f1, qp.theta[1] * f2])
            .collect()
    }

    /// One side: sum over `own`'s points against `other`; returns the energy and, when
    /// `with_gradient`, the per-element terms and the per-point foot terms (written in
    /// place, in point order, so that no per-point record is collected and moved).
    #[allow(clippy::too_many_arguments)]
    fn side(
        kernel: &CylinderPotential,
        own: &Wall,
        d_own: &[f64],
        other: &Wall,
        d_other: &[f64],
        feet: &mut [[f64; 2]],
        with_gradient: bool,
    ) -> Result<(f64, Vec<ElementTerm>, Vec<FootTerm>), VdwError> {
        let rho2 =
            1.0 / (own.density().lattice.area_per_atom() * other.density().lattice.area_per_atom());
        let t_own = own.period(d_own).unwrap_or_else(Vec3::zeros);
        let t_other = other.period(d_other).unwrap_or_else(Vec3::zeros);
        let ppe = own.points_per_element();
        let cut = kernel.flat.law().r_cut;
        let mut pulls = vec![FootTerm::NONE; if with_gradient { feet.len() } else { 0 }];
        let point = |qp: &QuadraturePoint,
                     xe: &[Vec3; NODES],
                     foot: &mut [f64; 2],
                     own_grad: &mut [Vec3; NODES],
                     pull: Option<&mut FootTerm>|
         -> f64 {
            let mut x = Vec3::zeros();
            let mut x1 = Vec3::zeros();
            let mut x2 = Vec3::zeros();
            for ((xk, v), g) in xe.iter().zip(&qp.value).zip(&qp.grad) {
                x += xk * *v;
                x1 += xk * g[0];
                x2 += xk * g[1];
            }
            let cross = x1.cross(&x2);
            let j = cross.norm();
            let fp = project(other, d_other, t_other, &x, *foot);
            *foot = fp.theta;
            let d = x - fp.position;
            let h = d.norm();
            if !(j > 0.0 && j.is_finite() && h.is_finite()) || h >= cut {
                return 0.0;
            }
            let (phi, dphi) = kernel.eval(h);
            let c = 0.5 * rho2 * qp.weight;
            let energy = c * phi / j;
            let Some(pull) = pull else {
                return energy;
            };
            let n = cross / j;
            let u = if h > 0.0 { d / h } else { n };
            let fx = u * (c * dphi / j);
            let de_dj = -c * phi / (j * j);
            let g1 = x2.cross(&n) * de_dj;
            let g2 = n.cross(&x1) * de_dj;
            for (k, g) in own_grad.iter_mut().enumerate() {
                *g += fx * qp.value[k] + g1 * qp.grad[k][0] + g2 * qp.grad[k][1];
            }
            *pull = FootTerm {
                active: true,
                nodes: fp.nodes,
                wraps: fp.wraps,
                value: fp.value,
                force: -fx,
            };
            energy
        };
        let element = |e: usize, feet: &mut [[f64; 2]], pulls: Option<&mut [FootTerm]>| {
            let el = &own.elements()[e];
            let xe: [Vec3; NODES] = std::array::from_fn(|k| {
                let i = 3 * el.nodes[k];
                Vec3::new(d_own[i], d_own[i + 1], d_own[i + 2]) + t_own * el.wraps[k] as f64
            });
            let mut term = ElementTerm {
                energy: 0.0,
                own: [Vec3::zeros(); NODES],
            };
            let mut pulls = pulls;
            for (q, (qp, foot)) in own.element_points(e).iter().zip(feet).enumerate() {
                let pull = pulls.as_deref_mut().map(|p| &mut p[q]);
                term.energy += point(qp, &xe, foot, &mut term.own, pull);
            }
            term
        };
        let terms: Vec<ElementTerm> = if with_gradient {
            feet.par_chunks_mut(ppe)
                .zip(pulls.par_chunks_mut(ppe))
                .enumerate()
                .map(|(e, (feet, pulls))| element(e, feet, Some(pulls)))
                .collect()
        } else {
            feet.par_chunks_mut(ppe)
                .enumerate()
                .map(|(e, feet)| element(e, feet, None))
                .collect()
        };
        // Summed in element order: independent of the thread count.
        let energy = terms.iter().map(|t| t.energy).sum();
        Ok((energy, terms, pulls))
    }

    fn ensure_feet(&mut self, a: &Wall, b: &Wall) {
        if self.feet[0].len() != a.points().len() || self.feet[1].len() != b.points().len() {
            self.feet = [Self::initial_feet(a, b), Self::initial_feet(b, a)];
        }
    }

    fn check(a: &Wall, b: &Wall) -> Result<(), VdwError> {
        if a.mesh().ends != b.mesh().ends {
            return Err(VdwError::MixedEnds);
        }
        Ok(())
    }

    /// E between the walls at DOFs `da` (wall `a`) and `db` (wall `b`).
    pub fn energy(&mut self, a: &Wall, da: &[f64], b: &Wall, db: &[f64]) -> Result<f64, VdwError> {
        Self::check(a, b)?;
        self.ensure_feet(a, b);
        let [fa, fb] = &mut self.feet;
        let [ka, kb] = &*self.kernels;
        let (ea, ..) = Self::side(ka, a, da, b, db, fa, false)?;
        let (eb, ..) = Self::side(kb, b, db, a, da, fb, false)?;
        Ok(ea + eb)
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
        Self::check(a, b)?;
        super::vdw::check_gradient_lengths(a, ga, b, gb)?;
        self.ensure_feet(a, b);
        let [fa, fb] = &mut self.feet;
        let [ka, kb] = &*self.kernels;
        let (ea, ta, pa) = Self::side(ka, a, da, b, db, fa, true)?;
        let (eb, tb, pb) = Self::side(kb, b, db, a, da, fb, true)?;
        scatter_side(a, ga, b, gb, &ta, &pa);
        scatter_side(b, gb, a, ga, &tb, &pb);
        Ok(ea + eb)
    }
}

/// Add one side's terms into the gradients of its own wall (per element) and of the other
/// (per point, at its foot).
fn scatter_side(
    own: &Wall,
    g_own: &mut [f64],
    other: &Wall,
    g_other: &mut [f64],
    terms: &[ElementTerm],
    pulls: &[FootTerm],
) {
    for (e, t) in terms.iter().enumerate() {
        own.scatter_add(e, &t.own, g_own);
    }
    for t in pulls.iter().filter(|t| t.active) {
        other.scatter_point_add(&t.nodes, &t.wraps, &t.value, t.force, g_other);
    }
}

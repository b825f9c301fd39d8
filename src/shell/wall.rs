//! One wall as a tensor-product cubic B-spline surface x(theta) over the flat reference
//! sheet, its energy E = integral of W(C, K) over the reference area, and the exact gradient
//! with respect to the control points.
//!
//! Reference coordinates X = (X1, X2) = (theta1 h1, theta2 h2): X1 along the chiral vector
//! (periodic, h1 = |C_h| / n1 with n1 control columns), X2 along the axis (h2 = L / spans).
//! F0 = d theta / d X = diag(1/h1, 1/h2) is folded into the stored basis derivatives, so
//! with x_,a = dx/dX_a directly:
//!   C_ab = x_,a . x_,b                   (surface metric, = F0^T [a] F0),
//!   K_ab = n . x_,ab,  n = x_,1 x x_,2 / |x_,1 x x_,2|   (curvature, = F0^T [b] F0).
//! With X1 counter-clockwise around the axis and X2 along +z this n is the outward normal
//! and K_11 < 0 on a tube; W is even in K, only consistency matters.
//!
//! Gradient (Kirchhoff-Love, e.g. Kiendl et al., CMAME 198 (2009) 3902): with S = 2 dW/dC,
//! M = dW/dK and j = |x_,1 x x_,2|, the variation of control point I contributes
//!   dE/dx_I = sum_qp w [ N_I,1 (t_1 + x_,2 x p) + N_I,2 (t_2 + p x x_,1) + (M : N_I,ab) n ],
//!   t_a = S_ab x_,b,  p = (v - (v . n) n) / j,  v = M_ab x_,ab,
//! the p terms being the derivative of the unit normal inside b_ab.
//!
//! Data layout: the [`Wall`] is immutable after set-up and holds, per quadrature point, the
//! 16 basis values and X-derivatives and the weight (Gauss weight times h1 h2); the 16
//! control-point indices are stored once per element (all its points share them). The one
//! piece of per-point state, the warm-start sublattice shift eta, lives in a caller-owned
//! buffer ([`Wall::initial_shifts`]) so that several solvers or load steps can share a wall.

use rayon::prelude::*;

use super::bspline::{BasisError, CubicBasis, SpanBasis};
use super::quadrature::{gauss_legendre, QuadratureError};
use crate::material::{EnergyDensity, MaterialError, ShiftGuess};
use crate::math::{Sym2, Vec3};

/// Control points per element (knot span): 4 x 4.
pub const NODES: usize = 16;

/// The axial end treatment of a wall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum AxialEnds {
    /// Open (clamped) basis along the axis: the first and last control rows are the edges
    /// of the tube (free unless the solver holds them).
    Open,
    /// Periodic along the axis up to a translation: x(theta1, theta2 + spans) = x + T, the
    /// deformed image T of the reference period L being three extra DOFs. This is the
    /// continuum analogue of a periodic atomistic cell (no edges, no net twist).
    Periodic,
}

/// The discretisation of one wall.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WallMesh {
    /// Control columns around the circumference, n1 (= knot spans around).
    pub columns: usize,
    /// Knot spans along the axis.
    pub axial_spans: usize,
    pub ends: AxialEnds,
    /// Reference length L of the wall along X2 (A).
    pub length_a: f64,
    /// Gauss-Legendre points per span, [around, along] (1..=4 each).
    pub quadrature: [usize; 2],
    /// Finer knot spans at both edges of an open wall (`None`: uniform spans L / spans).
    #[serde(default)]
    pub grading: Option<AxialGrading>,
}

/// Axial grading of an open wall: the reference axial coordinate X2 = Z(theta2) is a cubic
/// B-spline on the wall's own axial basis whose control values sample the smooth map
///   G(theta) = h theta - (h - h_e) w [tanh(theta / w) - tanh((m - theta) / w) + tanh(m / w)],
/// so that the spans are h_e long at both edges (G' = h_e there, up to sech^2(m / w)) and
/// grow to h in the middle over about w spans; m is the number of spans and h follows from
/// G(m) = L. The reference cylinder is then represented exactly (its axial coordinate is the
/// spline Z itself) and a clamped edge's boundary layer, which a uniform coarse mesh smears
/// over one span, is resolved where it lives.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AxialGrading {
    /// Knot span at the edges, h_e (A).
    pub end_span_a: f64,
    /// Width w of the graded zone in knot spans.
    pub zone_spans: f64,
}

impl AxialGrading {
    /// The grading whose spans grow from `end_span_a` at an edge to within a tenth of the
    /// refinement (h - h_e) of the mid span `span_a` at the distance `end_zone_a` from it
    /// (sech^2(theta / w) = 0.1 at theta = 1.818 w).
    pub fn from_lengths(span_a: f64, end_span_a: f64, end_zone_a: f64) -> Self {
        let x = (1.0 / 0.1f64.sqrt()).acosh();
        let delta = span_a - end_span_a;
        let zone_spans = end_zone_a / (x * span_a - delta * x.tanh());
        Self {
            end_span_a,
            zone_spans,
        }
    }

    /// Knot spans of a wall of length `length_a` whose mid spans are about `span_a`.
    pub fn spans(&self, length_a: f64, span_a: f64) -> usize {
        let delta = (span_a - self.end_span_a).max(0.0);
        ((length_a + 2.0 * delta * self.zone_spans) / span_a)
            .round()
            .max(1.0) as usize
    }

    /// Whether `spans` graded spans fit in `length_a` (the error says why not).
    pub fn check(&self, spans: usize, length_a: f64) -> Result<(), ShellError> {
        self.map(spans, length_a).map(|_| ())
    }

    /// The mid span h of `spans` spans over `length_a`, and the map G at theta.
    fn map(&self, spans: usize, length_a: f64) -> Result<(f64, impl Fn(f64) -> f64), ShellError> {
        let (m, w, he) = (spans as f64, self.zone_spans, self.end_span_a);
        if !(he.is_finite() && he > 0.0 && w.is_finite() && w > 0.0) {
            return Err(ShellError::Mesh(format!(
                "axial grading needs a positive end span and zone (got {he} A, {w} spans)"
            )));
        }
        if m < 4.0 * w {
            return Err(ShellError::Mesh(format!(
                "the graded end zones ({w:.2} spans each) do not fit in {spans} spans; \
                 shorten the end zone or refine the mid spans"
            )));
        }
        let t = (m / w).tanh();
        let h = (length_a - 2.0 * he * w * t) / (m - 2.0 * w * t);
        if h.is_nan() || h <= he {
            return Err(ShellError::Mesh(format!(
                "end spans of {he} A are not finer than the mid spans ({h:.3} A) of \
                 {spans} spans over {length_a} A; use a smaller end span"
            )));
        }
        let delta = h - he;
        Ok((h, move |theta: f64| {
            h * theta - delta * w * ((theta / w).tanh() - ((m - theta) / w).tanh() + t)
        }))
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShellError {
    #[error(transparent)]
    Basis(#[from] BasisError),
    #[error(transparent)]
    Quadrature(#[from] QuadratureError),
    #[error("invalid wall mesh: {0}")]
    Mesh(String),
    #[error("{what} has {got} entries, the wall needs {expected}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("non-finite control point (NaN or infinite coordinate) in element {element}: the solver diverged or the input DOFs are corrupt")]
    NonFinite { element: usize },
    #[error("degenerate surface (x_,1 x x_,2 = 0) at element {element}, quadrature point {point}")]
    Degenerate { element: usize, point: usize },
    #[error("material failure at element {element}, quadrature point {point}: {source}")]
    Material {
        element: usize,
        point: usize,
        #[source]
        source: MaterialError,
    },
}

/// Everything a quadrature point needs from the discretisation, computed once.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadraturePoint {
    /// Parameter coordinates (theta1, theta2).
    pub theta: [f64; 2],
    /// Gauss weight times the reference area of the span, h1 h2 (A^2).
    pub weight: f64,
    /// N_k for the element's 16 control points (k = a + 4 b, a around, b along).
    pub value: [f64; NODES],
    /// dN_k/dX_a (1/A).
    pub grad: [[f64; 2]; NODES],
    /// d^2 N_k / dX1^2, d^2 N_k / dX2^2, d^2 N_k / dX1 dX2 (1/A^2).
    pub hess: [[f64; 3]; NODES],
}

/// One knot span: its 16 control points (shared by all its quadrature points).
#[derive(Debug, Clone, PartialEq)]
pub struct Element {
    pub spans: [usize; 2],
    /// Control-point index of local node k = a + 4 b.
    pub nodes: [usize; NODES],
    /// Axial periods to add (x_k = x[nodes[k]] + wraps[k] T); zero for open walls.
    pub wraps: [i32; NODES],
}

/// Geometry of the surface at a quadrature point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointKinematics {
    pub position: Vec3,
    /// x_,1 and x_,2 (per reference length).
    pub tangents: [Vec3; 2],
    /// x_,11, x_,22, x_,12.
    pub second: [Vec3; 3],
    /// Unit normal x_,1 x x_,2 / j.
    pub normal: Vec3,
    /// j = |x_,1 x x_,2|: deformed area per reference area.
    pub area_ratio: f64,
    pub c: Sym2,
    pub k: Sym2,
}

/// A discretised wall: material, mesh, and the per-quadrature-point data.
#[derive(Debug, Clone)]
pub struct Wall {
    density: EnergyDensity,
    mesh: WallMesh,
    bases: [CubicBasis; 2],
    spacing: [f64; 2],
    /// Control values z_j of the reference axial map X2 = Z(theta2) = sum_j N_j z_j.
    axial: AxialMap,
    elements: Vec<Element>,
    points: Vec<QuadraturePoint>,
    points_per_element: usize,
}

impl Wall {
    pub fn new(density: EnergyDensity, mesh: WallMesh) -> Result<Self, ShellError> {
        if mesh.columns < 3 {
            return Err(ShellError::Mesh(format!(
                "{} control columns around the circumference; a closed wall needs at least 3",
                mesh.columns
            )));
        }
        if !(mesh.length_a.is_finite() && mesh.length_a > 0.0) {
            return Err(ShellError::Mesh(format!(
                "length {} A must be positive",
                mesh.length_a
            )));
        }
        let around = CubicBasis::periodic(mesh.columns)?;
        let along = match mesh.ends {
            AxialEnds::Open => CubicBasis::open(mesh.axial_spans)?,
            AxialEnds::Periodic => CubicBasis::periodic(mesh.axial_spans)?,
        };
        let axial = AxialMap::new(&mesh, &along)?;
        let spacing = [
            density.lattice.circumference() / mesh.columns as f64,
            axial.largest_span(&along),
        ];
        let rules = [
            gauss_legendre(mesh.quadrature[0])?,
            gauss_legendre(mesh.quadrature[1])?,
        ];
        let points_per_element = rules[0].len() * rules[1].len();
        let n1 = mesh.columns;
        let mut elements = Vec::with_capacity(n1 * mesh.axial_spans);
        let mut points = Vec::with_capacity(elements.capacity() * points_per_element);
        for s2 in 0..mesh.axial_spans {
            for s1 in 0..n1 {
                let mut nodes = [0; NODES];
                let mut wraps = [0; NODES];
                let b1 = around.eval_span(s1, 0.5);
                let b2 = along.eval_span(s2, 0.5);
                for b in 0..4 {
                    for a in 0..4 {
                        nodes[a + 4 * b] = b2.index[b] * n1 + b1.index[a];
                        wraps[a + 4 * b] = b2.wrap[b];
                    }
                }
                elements.push(Element {
                    spans: [s1, s2],
                    nodes,
                    wraps,
                });
                for (&t2, &w2) in rules[1].points.iter().zip(&rules[1].weights) {
                    let b2 = along.eval_span(s2, t2);
                    let z = axial.derivatives(&b2);
                    for (&t1, &w1) in rules[0].points.iter().zip(&rules[0].weights) {
                        let b1 = around.eval_span(s1, t1);
                        points.push(tensor_point(
                            &b1,
                            &b2,
                            [s1 as f64 + t1, s2 as f64 + t2],
                            w1 * w2,
                            spacing[0],
                            z,
                        ));
                    }
                }
            }
        }
        Ok(Self {
            density,
            mesh,
            bases: [around, along],
            spacing,
            axial,
            elements,
            points,
            points_per_element,
        })
    }

    pub fn density(&self) -> &EnergyDensity {
        &self.density
    }
    pub fn mesh(&self) -> &WallMesh {
        &self.mesh
    }
    pub fn bases(&self) -> &[CubicBasis; 2] {
        &self.bases
    }
    /// Reference size of a knot span, (h1, h2) (A); on a graded wall h2 is the largest
    /// axial span.
    pub fn spacing(&self) -> [f64; 2] {
        self.spacing
    }
    /// The reference axial coordinate X2 = Z(theta2) (A).
    pub fn axial_position(&self, theta2: f64) -> f64 {
        match &self.axial {
            AxialMap::Uniform(h) => h * theta2,
            AxialMap::Spline(z) => {
                let b = self.bases[1].eval(theta2);
                (0..4).map(|r| b.value[r] * z[b.index[r]]).sum()
            }
        }
    }
    /// The control row at the fraction `f` of the length: on a uniform wall the row
    /// round((rows - 1) f), on a graded one the row whose reference axial position (its
    /// control value) is nearest f L.
    pub fn row_at(&self, f: f64) -> usize {
        match &self.axial {
            AxialMap::Uniform(_) => ((self.rows() - 1) as f64 * f).round() as usize,
            AxialMap::Spline(z) => {
                let target = f * self.mesh.length_a;
                (0..z.len())
                    .min_by(|&a, &b| (z[a] - target).abs().total_cmp(&(z[b] - target).abs()))
                    .expect("a wall has rows")
            }
        }
    }
    /// The axial parameter theta2 of the reference axial coordinate `z` (A), the inverse of
    /// [`Self::axial_position`] (clamped to the wall).
    pub fn axial_parameter(&self, z: f64) -> f64 {
        let m = self.mesh.axial_spans as f64;
        match &self.axial {
            AxialMap::Uniform(_) => z / self.mesh.length_a * m,
            AxialMap::Spline(_) => {
                // Z is strictly increasing: bisection to round-off.
                let (mut lo, mut hi) = (0.0, m);
                for _ in 0..100 {
                    let mid = 0.5 * (lo + hi);
                    if self.axial_position(mid) < z {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                0.5 * (lo + hi)
            }
        }
    }
    pub fn elements(&self) -> &[Element] {
        &self.elements
    }
    /// All quadrature points; element e owns `points_per_element` consecutive ones.
    pub fn points(&self) -> &[QuadraturePoint] {
        &self.points
    }
    pub fn points_per_element(&self) -> usize {
        self.points_per_element
    }
    pub fn element_points(&self, e: usize) -> &[QuadraturePoint] {
        let q = self.points_per_element;
        &self.points[e * q..(e + 1) * q]
    }
    /// Control rows along the axis.
    pub fn rows(&self) -> usize {
        self.bases[1].functions()
    }
    pub fn control_points(&self) -> usize {
        self.mesh.columns * self.rows()
    }
    /// Index of control point (column i around, row j along).
    pub fn control_index(&self, i: usize, j: usize) -> usize {
        j * self.mesh.columns + i
    }
    /// Length of the DOF vector: 3 per control point, then T (3) for a periodic wall.
    pub fn dof_count(&self) -> usize {
        3 * self.control_points()
            + match self.mesh.ends {
                AxialEnds::Open => 0,
                AxialEnds::Periodic => 3,
            }
    }
    /// Offset of the period vector T in the DOF vector (periodic walls).
    pub fn period_offset(&self) -> Option<usize> {
        (self.mesh.ends == AxialEnds::Periodic).then(|| 3 * self.control_points())
    }
    /// Radius of the unstrained rolled-up sheet, |C_h| / (2 pi) (A).
    pub fn reference_radius(&self) -> f64 {
        self.density.lattice.circumference() / std::f64::consts::TAU
    }
    /// Reference area |C_h| L (A^2).
    pub fn reference_area(&self) -> f64 {
        self.density.lattice.circumference() * self.mesh.length_a
    }
    /// Number of atoms the wall stands for: reference area / area per atom.
    pub fn atoms(&self) -> f64 {
        self.reference_area() / self.density.lattice.area_per_atom()
    }
    /// Warm-start shifts, one per quadrature point.
    pub fn initial_shifts(&self) -> Vec<ShiftGuess> {
        vec![ShiftGuess::default(); self.points.len()]
    }

    /// DOFs of a surface near the cylinder of radius `radius` about the z axis, axially
    /// stretched by `axial_stretch` (z = axial_stretch X2).
    ///
    /// Around: a periodic cubic B-spline cannot be a circle. The control points sit on a
    /// regular n1-gon of radius rho = radius * 3 / (2 + cos(2 pi / n1)), so the surface
    /// passes through the circle at the knots ((P_{i-1} + 4 P_i + P_{i+1}) / 6 there) and
    /// dips between them by a relative O(n1^-4) (1.2e-3 at n1 = 8, 6e-5 at 16). Along: control rows
    /// at the Greville abscissae, which make z exactly linear in X2.
    pub fn cylinder(&self, radius: f64, axial_stretch: f64) -> Vec<f64> {
        let n1 = self.mesh.columns;
        let dphi = 2.0 * std::f64::consts::PI / n1 as f64;
        let rho = radius * 3.0 / (2.0 + dphi.cos());
        let mut dofs = vec![0.0; self.dof_count()];
        for j in 0..self.rows() {
            let z = axial_stretch * self.axial.control(j, &self.bases[1]);
            for i in 0..n1 {
                let phi = dphi * i as f64;
                let k = 3 * self.control_index(i, j);
                dofs[k..k + 3].copy_from_slice(&[rho * phi.cos(), rho * phi.sin(), z]);
            }
        }
        if let Some(t) = self.period_offset() {
            dofs[t + 2] = axial_stretch * self.mesh.length_a;
        }
        dofs
    }

    fn check_dofs(&self, dofs: &[f64]) -> Result<(), ShellError> {
        if dofs.len() != self.dof_count() {
            return Err(ShellError::Length {
                what: "the DOF vector",
                expected: self.dof_count(),
                got: dofs.len(),
            });
        }
        Ok(())
    }

    fn check_shifts(&self, eta: &[ShiftGuess]) -> Result<(), ShellError> {
        if eta.len() != self.points.len() {
            return Err(ShellError::Length {
                what: "the shift buffer",
                expected: self.points.len(),
                got: eta.len(),
            });
        }
        Ok(())
    }

    /// The period vector T of a periodic wall.
    pub fn period(&self, dofs: &[f64]) -> Option<Vec3> {
        self.period_offset()
            .map(|t| Vec3::new(dofs[t], dofs[t + 1], dofs[t + 2]))
    }

    /// The 16 control points of element `e` (periodic images already translated by T).
    pub fn gather(&self, e: usize, dofs: &[f64]) -> [Vec3; NODES] {
        let el = &self.elements[e];
        let t = self.period(dofs).unwrap_or_else(Vec3::zeros);
        std::array::from_fn(|k| {
            let i = 3 * el.nodes[k];
            Vec3::new(dofs[i], dofs[i + 1], dofs[i + 2]) + t * el.wraps[k] as f64
        })
    }

    /// Add an element's nodal gradient into the global one (chain rule through T).
    pub fn scatter_add(&self, e: usize, local: &[Vec3; NODES], grad: &mut [f64]) {
        let el = &self.elements[e];
        self.scatter_nodes(&el.nodes, &el.wraps, local, grad);
    }

    /// Add a force `f` acting at the surface point with basis values `value` on control
    /// points `nodes` (periodic images `wraps`) into the DOF gradient: f N_k at each node.
    pub fn scatter_point_add(
        &self,
        nodes: &[usize; NODES],
        wraps: &[i32; NODES],
        value: &[f64; NODES],
        f: Vec3,
        grad: &mut [f64],
    ) {
        let local: [Vec3; NODES] = std::array::from_fn(|k| f * value[k]);
        self.scatter_nodes(nodes, wraps, &local, grad);
    }

    /// Add nodal gradients `local` of control points `nodes` (periodic images `wraps`) into
    /// the global one (chain rule through T).
    fn scatter_nodes(
        &self,
        nodes: &[usize; NODES],
        wraps: &[i32; NODES],
        local: &[Vec3; NODES],
        grad: &mut [f64],
    ) {
        let t = self.period_offset();
        for ((g, &node), &w) in local.iter().zip(nodes).zip(wraps) {
            let i = 3 * node;
            for d in 0..3 {
                grad[i + d] += g[d];
            }
            if let Some(t) = t {
                if w != 0 {
                    for d in 0..3 {
                        grad[t + d] += w as f64 * g[d];
                    }
                }
            }
        }
    }

    /// Surface positions at all quadrature points.
    pub fn positions(&self, dofs: &[f64]) -> Result<Vec<Vec3>, ShellError> {
        self.check_dofs(dofs)?;
        let mut out = Vec::with_capacity(self.points.len());
        for e in 0..self.elements.len() {
            let xe = self.gather(e, dofs);
            for qp in self.element_points(e) {
                out.push((0..NODES).map(|k| xe[k] * qp.value[k]).sum());
            }
        }
        Ok(out)
    }

    /// Kinematics at all quadrature points (element-major).
    pub fn kinematics(&self, dofs: &[f64]) -> Result<Vec<PointKinematics>, ShellError> {
        self.check_dofs(dofs)?;
        let mut out = Vec::with_capacity(self.points.len());
        for e in 0..self.elements.len() {
            let xe = self.gather(e, dofs);
            for (q, qp) in self.element_points(e).iter().enumerate() {
                out.push(element_point_kinematics(e, q, qp, &xe)?);
            }
        }
        Ok(out)
    }
}

impl Wall {
    /// Surface points on a regular grid for visualisation and morphology: `per_span` samples
    /// per knot span in both directions; around the circumference periodic (no repeated
    /// column), along the axis including both edges of an open wall, equally spaced in the
    /// reference axial coordinate (on a graded wall too, so that an axial Fourier analysis
    /// sees even samples). Returns the points (column-fastest) and the grid size [around,
    /// along].
    pub fn surface_grid(
        &self,
        dofs: &[f64],
        per_span: usize,
    ) -> Result<(Vec<Vec3>, [usize; 2]), ShellError> {
        self.check_dofs(dofs)?;
        let per = per_span.max(1);
        let na = self.mesh.columns * per;
        let spans = self.mesh.axial_spans;
        let nb = match self.mesh.ends {
            AxialEnds::Open => spans * per + 1,
            AxialEnds::Periodic => spans * per,
        };
        let t = self.period(dofs).unwrap_or_else(Vec3::zeros);
        let n1 = self.mesh.columns;
        let mut out = Vec::with_capacity(na * nb);
        let last = (nb - 1).max(1) as f64;
        for jb in 0..nb {
            let theta2 = match self.axial {
                AxialMap::Uniform(_) => jb as f64 / per as f64,
                AxialMap::Spline(_) => self.axial_parameter(self.mesh.length_a * jb as f64 / last),
            };
            let b2 = self.bases[1].eval(theta2);
            for ia in 0..na {
                let b1 = self.bases[0].eval(ia as f64 / per as f64);
                let mut x = Vec3::zeros();
                for b in 0..4 {
                    for a in 0..4 {
                        let i = 3 * (b2.index[b] * n1 + b1.index[a]);
                        let p =
                            Vec3::new(dofs[i], dofs[i + 1], dofs[i + 2]) + t * b2.wrap[b] as f64;
                        x += p * (b1.value[a] * b2.value[b]);
                    }
                }
                out.push(x);
            }
        }
        Ok((out, [na, nb]))
    }
}

/// A second set of surface sample points on a wall, for terms integrated with their own
/// quadrature (the vdW double integral): per point the 16 basis values and the Gauss weight
/// times the span area, element-major, `points_per_element` consecutive points per element.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampling {
    pub orders: [usize; 2],
    pub points_per_element: usize,
    pub value: Vec<[f64; NODES]>,
    /// Reference area carried by each point (A^2).
    pub weight: Vec<f64>,
}

impl Wall {
    /// Gauss-Legendre sample points of `orders` = [around, along] points per span.
    pub fn sampling(&self, orders: [usize; 2]) -> Result<Sampling, ShellError> {
        let points = self.quadrature_points(orders)?;
        Ok(Sampling {
            orders,
            points_per_element: orders[0] * orders[1],
            value: points.iter().map(|q| q.value).collect(),
            weight: points.iter().map(|q| q.weight).collect(),
        })
    }

    /// Gauss-Legendre points of `orders` = [around, along] per span with their full basis
    /// data (values, first and second derivatives), element-major: element e owns the
    /// `orders[0] * orders[1]` consecutive points from `e * orders[0] * orders[1]` (for terms
    /// that need the surface normal at their own quadrature, such as the bridges).
    pub fn quadrature_points(
        &self,
        orders: [usize; 2],
    ) -> Result<Vec<QuadraturePoint>, ShellError> {
        let rules = [gauss_legendre(orders[0])?, gauss_legendre(orders[1])?];
        let mut out = Vec::with_capacity(self.elements.len() * rules[0].len() * rules[1].len());
        for el in &self.elements {
            let [s1, s2] = el.spans;
            for (&t2, &w2) in rules[1].points.iter().zip(&rules[1].weights) {
                let b2 = self.bases[1].eval_span(s2, t2);
                let z = self.axial.derivatives(&b2);
                for (&t1, &w1) in rules[0].points.iter().zip(&rules[0].weights) {
                    let b1 = self.bases[0].eval_span(s1, t1);
                    out.push(tensor_point(
                        &b1,
                        &b2,
                        [s1 as f64 + t1, s2 as f64 + t2],
                        w1 * w2,
                        self.spacing[0],
                        z,
                    ));
                }
            }
        }
        Ok(out)
    }

    /// The element holding parameter `theta` (around wrapped, along clamped to the wall) and
    /// the basis data there, with unit weight (a point, not a quadrature point).
    pub fn point_at(&self, theta: [f64; 2]) -> (usize, QuadraturePoint) {
        let [b1, b2] = &self.bases;
        let (s1, s2) = (b1.span_of(theta[0]), b2.span_of(theta[1]));
        let t1 = theta[0].rem_euclid(self.mesh.columns as f64) - s1 as f64;
        let t2 = match self.mesh.ends {
            AxialEnds::Open => theta[1].clamp(0.0, self.mesh.axial_spans as f64),
            AxialEnds::Periodic => theta[1].rem_euclid(self.mesh.axial_spans as f64),
        } - s2 as f64;
        let along = b2.eval_span(s2, t2);
        let mut qp = tensor_point(
            &b1.eval_span(s1, t1),
            &along,
            [s1 as f64 + t1, s2 as f64 + t2],
            1.0,
            self.spacing[0],
            self.axial.derivatives(&along),
        );
        qp.weight = 1.0;
        (s2 * self.mesh.columns + s1, qp)
    }

    /// Surface positions at the points of `sampling` (from [`Wall::sampling`] of this wall).
    pub fn sample_positions(
        &self,
        sampling: &Sampling,
        dofs: &[f64],
    ) -> Result<Vec<Vec3>, ShellError> {
        self.check_dofs(dofs)?;
        let q = sampling.points_per_element;
        let mut out = Vec::with_capacity(sampling.value.len());
        for e in 0..self.elements.len() {
            let xe = self.gather(e, dofs);
            for v in &sampling.value[e * q..(e + 1) * q] {
                out.push((0..NODES).map(|k| xe[k] * v[k]).sum());
            }
        }
        Ok(out)
    }

    /// Add sum_p N_I(p) f_p (f_p = dE/dx_p at the sample points) into the DOF gradient.
    pub fn sample_scatter_add(&self, sampling: &Sampling, f: &[Vec3], grad: &mut [f64]) {
        let q = sampling.points_per_element;
        for e in 0..self.elements.len() {
            let mut local = [Vec3::zeros(); NODES];
            for (v, fp) in sampling.value[e * q..(e + 1) * q]
                .iter()
                .zip(&f[e * q..(e + 1) * q])
            {
                for (l, &n) in local.iter_mut().zip(v) {
                    *l += fp * n;
                }
            }
            self.scatter_add(e, &local, grad);
        }
    }
}

/// The reference axial coordinate of a wall as a function of its axial parameter.
#[derive(Debug, Clone, PartialEq)]
enum AxialMap {
    /// X2 = h2 theta2.
    Uniform(f64),
    /// X2 = sum_j N_j(theta2) z_j (an [`AxialGrading`]).
    Spline(Vec<f64>),
}

impl AxialMap {
    fn new(mesh: &WallMesh, along: &CubicBasis) -> Result<Self, ShellError> {
        let Some(grading) = mesh.grading else {
            return Ok(Self::Uniform(mesh.length_a / mesh.axial_spans as f64));
        };
        if mesh.ends != AxialEnds::Open {
            return Err(ShellError::Mesh(
                "axial grading refines the edges of an open wall; a periodic wall has none".into(),
            ));
        }
        let (_, g) = grading.map(mesh.axial_spans, mesh.length_a)?;
        let z: Vec<f64> = (0..along.functions())
            .map(|j| g(along.greville(j)))
            .collect();
        // Increasing control values give Z' > 0 (variation diminishing).
        if let Some(j) = z.windows(2).position(|p| p[1].is_nan() || p[1] <= p[0]) {
            return Err(ShellError::Mesh(format!(
                "axial grading folds over between control rows {j} and {}; use a wider zone \
                 or a larger end span",
                j + 1
            )));
        }
        Ok(Self::Spline(z))
    }

    /// (Z', Z'') at the point of `b` (d/dtheta2).
    fn derivatives(&self, b: &SpanBasis) -> [f64; 2] {
        match self {
            Self::Uniform(h) => [*h, 0.0],
            Self::Spline(z) => {
                let (mut d1, mut d2) = (0.0, 0.0);
                for r in 0..4 {
                    d1 += b.d1[r] * z[b.index[r]];
                    d2 += b.d2[r] * z[b.index[r]];
                }
                [d1, d2]
            }
        }
    }

    /// Control value z_j of row j (on a uniform wall h2 times its Greville abscissa, which
    /// makes Z linear).
    fn control(&self, j: usize, along: &CubicBasis) -> f64 {
        match self {
            Self::Uniform(h) => h * along.greville(j),
            Self::Spline(z) => z[j],
        }
    }

    /// The longest knot span (A).
    fn largest_span(&self, along: &CubicBasis) -> f64 {
        match self {
            Self::Uniform(h) => *h,
            Self::Spline(z) => {
                let at = |s: usize, t: f64| {
                    let b = along.eval_span(s, t);
                    (0..4).map(|r| b.value[r] * z[b.index[r]]).sum::<f64>()
                };
                (0..along.spans())
                    .map(|s| at(s, 1.0) - at(s, 0.0))
                    .fold(0.0, f64::max)
            }
        }
    }
}

/// The basis data of one point: `h1` the span around, `z` = (Z', Z'') the axial map's
/// derivatives there (Z' = h2, Z'' = 0 on a uniform wall), so that d/dX2 = (1/Z') d/dtheta2
/// and d^2/dX2^2 = (d^2/dtheta2^2 - (Z''/Z') d/dtheta2) / Z'^2.
fn tensor_point(
    b1: &SpanBasis,
    b2: &SpanBasis,
    theta: [f64; 2],
    gauss_weight: f64,
    h1: f64,
    z: [f64; 2],
) -> QuadraturePoint {
    let [h2, z2] = z;
    let mut value = [0.0; NODES];
    let mut grad = [[0.0; 2]; NODES];
    let mut hess = [[0.0; 3]; NODES];
    for b in 0..4 {
        // Exactly b2.d2 on a uniform wall (z2 = 0).
        let d22 = b2.d2[b] - b2.d1[b] * (z2 / h2);
        for a in 0..4 {
            let k = a + 4 * b;
            value[k] = b1.value[a] * b2.value[b];
            grad[k] = [b1.d1[a] * b2.value[b] / h1, b1.value[a] * b2.d1[b] / h2];
            hess[k] = [
                b1.d2[a] * b2.value[b] / (h1 * h1),
                b1.value[a] * d22 / (h2 * h2),
                b1.d1[a] * b2.d1[b] / (h1 * h2),
            ];
        }
    }
    QuadraturePoint {
        theta,
        weight: gauss_weight * h1 * h2,
        value,
        grad,
        hess,
    }
}

/// Surface geometry at one quadrature point; `None` where the tangents are parallel.
pub fn point_kinematics(qp: &QuadraturePoint, xe: &[Vec3; NODES]) -> Option<PointKinematics> {
    let mut position = Vec3::zeros();
    let mut tangents = [Vec3::zeros(); 2];
    let mut second = [Vec3::zeros(); 3];
    for (k, x) in xe.iter().enumerate() {
        position += x * qp.value[k];
        tangents[0] += x * qp.grad[k][0];
        tangents[1] += x * qp.grad[k][1];
        for (s, &h) in second.iter_mut().zip(&qp.hess[k]) {
            *s += x * h;
        }
    }
    let cross = tangents[0].cross(&tangents[1]);
    let area_ratio = cross.norm();
    if !(area_ratio > 0.0 && area_ratio.is_finite()) {
        return None;
    }
    let normal = cross / area_ratio;
    let c = Sym2::new(
        tangents[0].dot(&tangents[0]),
        tangents[1].dot(&tangents[1]),
        tangents[0].dot(&tangents[1]),
    );
    let k = Sym2::new(
        normal.dot(&second[0]),
        normal.dot(&second[1]),
        normal.dot(&second[2]),
    );
    Some(PointKinematics {
        position,
        tangents,
        second,
        normal,
        area_ratio,
        c,
        k,
    })
}

fn check_finite(e: usize, xe: &[Vec3; NODES]) -> Result<(), ShellError> {
    if xe.iter().all(|x| x.iter().all(|v| v.is_finite())) {
        Ok(())
    } else {
        Err(ShellError::NonFinite { element: e })
    }
}

/// [`point_kinematics`] with the degenerate case as an error naming the element and point.
fn element_point_kinematics(
    e: usize,
    q: usize,
    qp: &QuadraturePoint,
    xe: &[Vec3; NODES],
) -> Result<PointKinematics, ShellError> {
    point_kinematics(qp, xe).ok_or(ShellError::Degenerate {
        element: e,
        point: q,
    })
}

fn evaluate_point(
    wall: &Wall,
    e: usize,
    q: usize,
    geo: &PointKinematics,
    eta: &mut ShiftGuess,
) -> Result<crate::material::Evaluation, ShellError> {
    wall.density
        .evaluate_warm(geo.c, geo.k, eta)
        .map_err(|source| ShellError::Material {
            element: e,
            point: q,
            source,
        })
}

/// Energy of element `e` (eV) at control points `xe`; `eta` holds its quadrature points'
/// warm-start shifts and is updated.
pub fn compute_element_energy(
    wall: &Wall,
    e: usize,
    xe: &[Vec3; NODES],
    eta: &mut [ShiftGuess],
) -> Result<f64, ShellError> {
    check_finite(e, xe)?;
    let mut energy = 0.0;
    for (q, (qp, eta)) in wall.element_points(e).iter().zip(eta).enumerate() {
        let geo = element_point_kinematics(e, q, qp, xe)?;
        energy += qp.weight * evaluate_point(wall, e, q, &geo, eta)?.w;
    }
    Ok(energy)
}

/// Energy of element `e` (returned) and its gradient with respect to the 16 control points,
/// ADDED into `grad` (which may hold other contributions).
pub fn compute_element_energy_gradient_into(
    wall: &Wall,
    e: usize,
    xe: &[Vec3; NODES],
    eta: &mut [ShiftGuess],
    grad: &mut [Vec3; NODES],
) -> Result<f64, ShellError> {
    check_finite(e, xe)?;
    let mut energy = 0.0;
    for (q, (qp, eta)) in wall.element_points(e).iter().zip(eta).enumerate() {
        let geo = element_point_kinematics(e, q, qp, xe)?;
        let ev = evaluate_point(wall, e, q, &geo, eta)?;
        let w = qp.weight;
        energy += w * ev.w;
        let (s, m) = (ev.s, ev.m);
        let [x1, x2] = geo.tangents;
        let n = geo.normal;
        // Membrane: (S/2) : dC/dx_I = N_I,a S_ab x_,b.
        let t1 = x1 * s.xx + x2 * s.xy;
        let t2 = x1 * s.xy + x2 * s.yy;
        // Bending through the unit normal: v . dn with dn = (I - n n) d(x_,1 x x_,2) / j.
        let v = geo.second[0] * m.xx + geo.second[1] * m.yy + geo.second[2] * (2.0 * m.xy);
        let p = (v - n * v.dot(&n)) / geo.area_ratio;
        let f1 = (t1 + x2.cross(&p)) * w;
        let f2 = (t2 + p.cross(&x1)) * w;
        let nw = n * w;
        for ((g, &[g1, g2]), &[h11, h22, h12]) in grad.iter_mut().zip(&qp.grad).zip(&qp.hess) {
            let mn = m.xx * h11 + m.yy * h22 + 2.0 * m.xy * h12;
            *g += f1 * g1 + f2 * g2 + nw * mn;
        }
    }
    Ok(energy)
}

/// Wall energy (eV) at `dofs`; `eta` (one shift per quadrature point, see
/// [`Wall::initial_shifts`]) is the warm start and is updated.
pub fn compute_wall_energy(
    wall: &Wall,
    dofs: &[f64],
    eta: &mut [ShiftGuess],
) -> Result<f64, ShellError> {
    wall.check_dofs(dofs)?;
    wall.check_shifts(eta)?;
    let energies: Vec<f64> = eta
        .par_chunks_mut(wall.points_per_element)
        .enumerate()
        .map(|(e, eta)| compute_element_energy(wall, e, &wall.gather(e, dofs), eta))
        .collect::<Result<_, _>>()?;
    // Summed in element order: the result does not depend on the thread count.
    Ok(energies.iter().sum())
}

/// Wall energy (returned, eV) and its gradient with respect to the DOFs (eV/A), ADDED into
/// `grad` (length [`Wall::dof_count`]; it may hold other contributions, e.g. vdW).
///
/// Elements are evaluated in parallel; the scatter and the energy sum run in element order,
/// so results are bitwise independent of the thread count.
pub fn compute_wall_energy_gradient_into(
    wall: &Wall,
    dofs: &[f64],
    eta: &mut [ShiftGuess],
    grad: &mut [f64],
) -> Result<f64, ShellError> {
    wall.check_dofs(dofs)?;
    wall.check_shifts(eta)?;
    if grad.len() != wall.dof_count() {
        return Err(ShellError::Length {
            what: "the gradient buffer",
            expected: wall.dof_count(),
            got: grad.len(),
        });
    }
    let locals: Vec<(f64, [Vec3; NODES])> = eta
        .par_chunks_mut(wall.points_per_element)
        .enumerate()
        .map(|(e, eta)| {
            let mut local = [Vec3::zeros(); NODES];
            let energy = compute_element_energy_gradient_into(
                wall,
                e,
                &wall.gather(e, dofs),
                eta,
                &mut local,
            )?;
            Ok::<_, ShellError>((energy, local))
        })
        .collect::<Result<_, _>>()?;
    let mut energy = 0.0;
    for (e, (en, local)) in locals.iter().enumerate() {
        energy += en;
        wall.scatter_add(e, local, grad);
    }
    Ok(energy)
}

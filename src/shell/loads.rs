//! Loads on an open tube held by its end rows: which DOFs a load holds, how it imposes and
//! predicts a load step, and its generalised force and displacement.
//!
//! Every load holds the first and last `rows` control rows of every wall (all three
//! coordinates; two rows fix position and slope, a clamped edge; PHYSICS.md section 4) and
//! moves these two grips rigidly as functions of one load parameter lambda (the `load` of a
//! step record). L0 is the relaxed grip-to-grip extent: from the lowest bottom edge row to
//! the highest top edge row over the walls, as the atomistic reference's max z - min z.
//!
//! | kind | lambda | grips | generalised force |
//! |---|---|---|---|
//! | compression | axial strain Delta / L0 | top translated by -lambda L0 e_z | axial force F (eV/A) |
//! | torsion | twist per length (rad/A) | top turned about the axis by lambda L0 | torque T (eV/rad) |
//! | bending | curvature of the axis (1/A) | each end turned by lambda s_end about e_y and carried along the arc of the axis | moment M (eV/rad) |
//! | four-point bending | deflection of the loading rollers (A) | none: rigid rollers ([`super::contact`]) press the free tube | moment M = P a / 2 between the loading rollers (eV) |
//!
//! The generalised force is in every case (dE/dlambda) / L0 at fixed free DOFs, the work
//! conjugate of the end displacement Delta = lambda L0, end rotation phi = lambda L0 or
//! relative end rotation theta = lambda L0; at an equilibrium it is the derivative of the
//! minimised energy along the load path. Its slope against lambda is the rigidity: EA
//! (eV/A), GJ (eV A) and EI (eV A).
//!
//! Bending keeps the axis (x = y = 0) inextensible: the cross-section at height z (distance
//! s = z - z_m from the middle of the grips) is turned by alpha = lambda s about the centre of
//! curvature (1/lambda, ., z_m), so the axis becomes a circular arc of its own length in the
//! x-z plane. The formulas are written in forms that stay exact as lambda -> 0.
//!
//! Four-point bending (the paper's mode, PHYSICS.md section 6) holds no rows: two support
//! rollers below the tube, `support_span` apart, stay put, and two loading rollers above
//! it, `load_span` apart, move down (-e_x) by lambda; all four lie across the tube (axes
//! along e_y) and touch it through the homogenised Lennard-Jones law
//! ([`four_point_rollers`]). P = dE/dlambda is the total force on the loading rollers and
//! M = P a / 2, a = (support_span - load_span) / 2, the constant moment between them; the
//! curvature of that central span is measured from the wall rows' centroids
//! ([`Load::mid_load`]), and the rigidity EI is dM/d(that curvature). The tube's free rigid
//! motions that the rollers do not resist are removed by symmetry conditions: every wall's
//! control point on the loaded side (+x) of its middle row keeps y and z (the bending plane
//! y = 0 and the mid-plane are planes of symmetry), and the outer wall's at its second row
//! keeps y (no turn about e_x).

use super::contact::{ContactError, ContactForces, Roller, RollerSet};
use super::tube::Tube;
use super::vdw::LennardJones;
use super::wall::AxialEnds;
use crate::math::{Mat3, Vec3};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GripError {
    #[error("loading needs open walls (axial ends \"Open\"); this tube is periodic")]
    NotOpen,
    #[error("clamping {rows} rows at each end leaves no free row on wall {wall} ({total} rows); use fewer clamped rows or more axial spans")]
    TooFewRows {
        wall: usize,
        rows: usize,
        total: usize,
    },
    #[error("clamped rows must be at least 1")]
    NoClamp,
    #[error(
        "four-point bending needs the tube's rollers (Tube::with_rollers, four_point_rollers)"
    )]
    NoRollers,
    #[error("four-point bending: {0}")]
    Rollers(String),
}

impl From<ContactError> for GripError {
    fn from(e: ContactError) -> Self {
        Self::Rollers(e.to_string())
    }
}

/// What a load does to the grips.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoadKind {
    Compression,
    Torsion,
    Bending,
    FourPointBending,
}

impl LoadKind {
    /// The scene's `loading.kind` identifier.
    pub fn id(self) -> &'static str {
        match self {
            Self::Compression => "compression",
            Self::Torsion => "torsion",
            Self::Bending => "bending",
            Self::FourPointBending => "four_point_bending",
        }
    }
    /// Whether rigidities and critical loads are fitted against the middle-span load
    /// ([`Load::mid_load`], the curvature between the loading rollers) instead of the
    /// load parameter (the rollers' deflection).
    pub fn fits_mid_load(self) -> bool {
        matches!(self, Self::FourPointBending)
    }
    /// Name and unit of the load parameter, for tables and plots.
    pub fn load_label(self) -> &'static str {
        match self {
            Self::Compression => "axial strain",
            Self::Torsion => "twist per length (rad/A)",
            Self::Bending => "curvature (1/A)",
            Self::FourPointBending => "deflection of the loading rollers (A)",
        }
    }
    /// Name and unit of the generalised force.
    pub fn reaction_label(self) -> &'static str {
        match self {
            Self::Compression => "axial force (eV/A)",
            Self::Torsion => "torque (eV/rad)",
            Self::Bending => "bending moment (eV/rad)",
            Self::FourPointBending => "bending moment between the loading rollers (eV)",
        }
    }
    /// Unit of the generalised force and of the rigidity (its slope against the load).
    pub fn reaction_unit(self) -> &'static str {
        match self {
            Self::Compression => "eV/A",
            Self::Torsion | Self::Bending | Self::FourPointBending => "eV",
        }
    }
    pub fn rigidity_unit(self) -> &'static str {
        match self {
            Self::Compression => "eV/A",
            Self::Torsion | Self::Bending | Self::FourPointBending => "eV*A",
        }
    }
    /// The load parameter described in full, for provenance.
    pub fn load_description(self) -> &'static str {
        match self {
            Self::Compression => "axial strain Delta / L0 (compression positive)",
            Self::Torsion => "twist per length (rad/A) of the top grip against the bottom",
            Self::Bending => "curvature of the axis (1/A), ends turned by +-curvature L0 / 2",
            Self::FourPointBending => "deflection (A) of the two loading rollers towards the tube (-x), the support rollers held; fits against the curvature of the span between the loading rollers (1/A, load_mid)",
        }
    }
    /// The generalised force described in full, for provenance.
    pub fn reaction_description(self) -> &'static str {
        match self {
            Self::Compression => "eV/A (axial force on the moving grip, positive in compression)",
            Self::Torsion => "eV/rad (torque on the turned grip, along the twist)",
            Self::Bending => "eV/rad (bending moment, dE/d(relative end rotation))",
            Self::FourPointBending => "eV (bending moment P a / 2 between the loading rollers; P = dE/d(deflection), the total force on them, a = (support span - load span) / 2)",
        }
    }
}

/// A rigid motion x = a + R (X - o) of a grip's reference positions X, with its rate of
/// change along the load parameter: dx/dlambda = da + dR (X - o).
#[derive(Debug, Clone, Copy)]
struct Motion {
    origin: Vec3,
    a: Vec3,
    r: Mat3,
    da: Vec3,
    dr: Mat3,
}

impl Motion {
    fn still(origin: Vec3) -> Self {
        Self {
            origin,
            a: origin,
            r: Mat3::identity(),
            da: Vec3::zeros(),
            dr: Mat3::zeros(),
        }
    }
    fn place(&self, x: Vec3) -> Vec3 {
        self.a + self.r * (x - self.origin)
    }
    fn velocity(&self, x: Vec3) -> Vec3 {
        self.da + self.dr * (x - self.origin)
    }
}

/// (1 - cos a) / a, exact at a -> 0.
fn one_minus_cos_over(a: f64) -> f64 {
    if a.abs() < 1e-4 {
        a / 2.0 - a * a * a / 24.0
    } else {
        2.0 * (a / 2.0).sin().powi(2) / a
    }
}
/// d/da of [`one_minus_cos_over`].
fn one_minus_cos_over_d(a: f64) -> f64 {
    if a.abs() < 1e-4 {
        0.5 - a * a / 8.0
    } else {
        a.sin() / a - 2.0 * (a / 2.0).sin().powi(2) / (a * a)
    }
}
/// sin a / a.
fn sinc(a: f64) -> f64 {
    if a.abs() < 1e-4 {
        1.0 - a * a / 6.0
    } else {
        a.sin() / a
    }
}
/// d/da of [`sinc`].
fn sinc_d(a: f64) -> f64 {
    if a.abs() < 1e-4 {
        -a / 3.0 + a * a * a / 30.0
    } else {
        a.cos() / a - a.sin() / (a * a)
    }
}
/// atan t / t.
fn atanc(t: f64) -> f64 {
    if t.abs() < 1e-4 {
        1.0 - t * t / 3.0
    } else {
        t.atan() / t
    }
}

/// Rotation by `a` about e_y that turns e_z into (sin a, 0, cos a) (the axis tangent of the
/// bent tube at alpha = a), and its derivative.
fn turn_y(a: f64) -> (Mat3, Mat3) {
    let (s, c) = a.sin_cos();
    (
        Mat3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
        Mat3::new(-s, 0.0, c, 0.0, 0.0, 0.0, -c, 0.0, -s),
    )
}
/// Rotation by `a` about e_z, and its derivative.
fn turn_z(a: f64) -> (Mat3, Mat3) {
    let (s, c) = a.sin_cos();
    (
        Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
        Mat3::new(-s, -c, 0.0, c, -s, 0.0, 0.0, 0.0, 0.0),
    )
}

/// The bending map of a point at height s above the middle of the grips (z = z_m + s):
/// turned by alpha = kappa s about the centre of curvature.
fn bend(p: Vec3, z_m: f64, kappa: f64) -> Vec3 {
    let s = p.z - z_m;
    let a = kappa * s;
    Vec3::new(
        p.x * a.cos() + s * one_minus_cos_over(a),
        p.y,
        z_m + s * sinc(a) - p.x * a.sin(),
    )
}

/// The inverse of [`bend`] (needs 1 - kappa x > 0, i.e. the point on the near side of the
/// centre of curvature).
fn unbend(p: Vec3, z_m: f64, kappa: f64) -> Vec3 {
    let q = 1.0 - kappa * p.x;
    let s = p.z - z_m;
    let t = kappa * s / q;
    let root = (1.0 + t * t).sqrt();
    Vec3::new(
        p.x - kappa * s * s / (q * (root + 1.0)),
        p.y,
        z_m + s / q * atanc(t),
    )
}

/// The grips of a load (the clamped end rows of every wall) and how the load moves them.
#[derive(Debug, Clone)]
pub struct Load {
    pub kind: LoadKind,
    /// Rows held at each end.
    pub rows: usize,
    fixed: Vec<bool>,
    /// First global DOF (x) of every node of the bottom and top grips, and its relaxed
    /// position.
    grip_nodes: [Vec<usize>; 2],
    grip_ref: [Vec<Vec3>; 2],
    /// z of the lowest bottom edge row and of the highest top edge row (A).
    z_bottom: f64,
    z_top: f64,
    /// First global DOF of the nodes of the quarter and three-quarter rows of every wall,
    /// their relaxed positions, and the mean axial distance of the two sets.
    quarter_nodes: [Vec<usize>; 2],
    quarter_ref: [Vec<Vec3>; 2],
    mid_length: f64,
    /// The geometry of four-point bending (`None` for the grip loads).
    four_point: Option<FourPoint>,
}

/// What four-point bending needs beyond the generic load.
#[derive(Debug, Clone)]
struct FourPoint {
    /// a = (support span - load span) / 2 (A): the lever of each loading roller's force
    /// about the nearer support.
    lever: f64,
    z_mid: f64,
    half_support: f64,
    half_load: f64,
    /// Indices of the support (held) rollers in the tube's set.
    support: Vec<usize>,
    /// First DOF of the nodes of each control row (per wall) within the central 80 % of
    /// the span between the loading rollers.
    central_rows: Vec<Vec<usize>>,
}

/// The deflection shape of a simply supported Euler-Bernoulli beam under two equal loads,
/// at distance `zeta` from the middle: 1 under the loads, 0 at the supports (half spans
/// `b` and `c`, lever a = b - c), continued linearly beyond the supports.
fn four_point_shape(zeta: f64, b: f64, c: f64) -> f64 {
    let span = 2.0 * b;
    let a = b - c;
    let x = b - zeta.abs();
    let w = if x < 0.0 {
        x * (3.0 * a * span - 3.0 * a * a)
    } else if x <= a {
        x * (3.0 * a * span - 3.0 * a * a - x * x)
    } else {
        a * (3.0 * span * x - 3.0 * x * x - a * a)
    };
    w / (a * a * (3.0 * span - 4.0 * a))
}

/// The four rollers of four-point bending around the relaxed tube `dofs`: support rollers
/// `support_span_a` apart below it (-x), loading rollers `load_span_a` apart above it,
/// centred on the outer wall's middle, axes along e_y, each at the rest gap of the
/// roller-wall contact ([`RollerSet::rest_gap`]) from the outer wall; the loading rollers
/// move by -e_x per unit load.
pub fn four_point_rollers(
    tube: &Tube,
    dofs: &[f64],
    support_span_a: f64,
    load_span_a: f64,
    radius_a: f64,
    area_per_atom: f64,
    lj: LennardJones,
) -> Result<RollerSet, GripError> {
    let outer = tube.walls().len() - 1;
    let x = tube.walls()[outer]
        .positions(&tube.wall_dofs(outer, dofs))
        .map_err(|e| GripError::Rollers(e.to_string()))?;
    let (mut zmin, mut zmax, mut top, mut bottom) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
    );
    for p in &x {
        zmin = zmin.min(p.z);
        zmax = zmax.max(p.z);
        top = top.max(p.x);
        bottom = bottom.min(p.x);
    }
    if !(load_span_a > 0.0 && support_span_a > load_span_a && support_span_a < zmax - zmin) {
        return Err(GripError::Rollers(format!(
            "the spans must satisfy 0 < load span ({load_span_a} A) < support span ({support_span_a} A) < the outer wall's length ({:.1} A)",
            zmax - zmin
        )));
    }
    let z_mid = 0.5 * (zmin + zmax);
    // The kernel is tabulated once: first for the rest gap, then for the rollers placed.
    let set = RollerSet::new(Vec::new(), radius_a, area_per_atom, lj)?;
    let gap = set.rest_gap();
    let roller = |x: f64, z: f64, moving: bool| Roller {
        point: Vec3::new(x, 0.0, z),
        direction: Vec3::new(0.0, 1.0, 0.0),
        rate: if moving {
            Vec3::new(-1.0, 0.0, 0.0)
        } else {
            Vec3::zeros()
        },
    };
    let up = top + radius_a + gap;
    let down = bottom - radius_a - gap;
    let rollers = vec![
        roller(down, z_mid - 0.5 * support_span_a, false),
        roller(down, z_mid + 0.5 * support_span_a, false),
        roller(up, z_mid - 0.5 * load_span_a, true),
        roller(up, z_mid + 0.5 * load_span_a, true),
    ];
    Ok(set.with_rollers(rollers)?)
}

fn at(dofs: &[f64], k: usize) -> Vec3 {
    Vec3::new(dofs[k], dofs[k + 1], dofs[k + 2])
}

/// First global DOF of every node of control row `j` of wall `w`.
fn row_nodes(tube: &Tube, w: usize, j: usize) -> Vec<usize> {
    (0..tube.walls()[w].mesh().columns)
        .map(|i| tube.dof_index(w, i, j, 0))
        .collect()
}

/// Mean z of `nodes` (first DOFs) at `dofs`.
fn mean_z(dofs: &[f64], nodes: &[usize]) -> f64 {
    nodes.iter().map(|&k| dofs[k + 2]).sum::<f64>() / nodes.len() as f64
}

/// z of the lowest bottom edge row and of the highest top edge row over the walls (each edge
/// row's mean z): L0 is the grip-to-grip extent of the tube, as in the atomistic reference
/// (max z - min z of all atoms), not the length of one wall (the walls of a relaxed tube
/// end up to a few tenths of an A apart).
fn grip_extent(tube: &Tube, dofs: &[f64]) -> (f64, f64) {
    let walls = tube.walls();
    let bottom = (0..walls.len())
        .map(|w| mean_z(dofs, &row_nodes(tube, w, 0)))
        .fold(f64::INFINITY, f64::min);
    let top = (0..walls.len())
        .map(|w| mean_z(dofs, &row_nodes(tube, w, walls[w].rows() - 1)))
        .fold(f64::NEG_INFINITY, f64::max);
    (bottom, top)
}

impl Load {
    /// Hold `rows` end rows of every wall of `tube` at the relaxed state `dofs` under a load
    /// of kind `kind`.
    pub fn new(kind: LoadKind, tube: &Tube, dofs: &[f64], rows: usize) -> Result<Self, GripError> {
        if kind == LoadKind::FourPointBending {
            return Self::four_point(tube, dofs);
        }
        if rows == 0 {
            return Err(GripError::NoClamp);
        }
        let mut fixed = vec![false; tube.dof_count()];
        let mut grip_nodes = [Vec::new(), Vec::new()];
        for (w, wall) in tube.walls().iter().enumerate() {
            if wall.mesh().ends != AxialEnds::Open {
                return Err(GripError::NotOpen);
            }
            let total = wall.rows();
            if 2 * rows >= total {
                return Err(GripError::TooFewRows {
                    wall: w,
                    rows,
                    total,
                });
            }
            for j in (0..rows).chain(total - rows..total) {
                for i in 0..wall.mesh().columns {
                    let k = tube.dof_index(w, i, j, 0);
                    fixed[k..k + 3].iter_mut().for_each(|f| *f = true);
                    grip_nodes[usize::from(j >= total - rows)].push(k);
                }
            }
        }
        let row_nodes = |w: usize, j: usize| row_nodes(tube, w, j);
        let mean_z = |nodes: &[usize]| mean_z(dofs, nodes);
        let walls = tube.walls();
        let (z_bottom, z_top) = grip_extent(tube, dofs);
        let quarter = |f: f64| -> Vec<usize> {
            (0..walls.len())
                .flat_map(|w| row_nodes(w, walls[w].row_at(f)))
                .collect()
        };
        let quarter_nodes = [quarter(0.25), quarter(0.75)];
        // The middle half must lie between the clamps; on very short meshes it does not.
        let free_quarters = quarter_nodes.iter().flatten().all(|&k| !fixed[k]);
        let mid_length = if free_quarters {
            mean_z(&quarter_nodes[1]) - mean_z(&quarter_nodes[0])
        } else {
            f64::NAN
        };
        let positions = |nodes: &[usize]| nodes.iter().map(|&k| at(dofs, k)).collect();
        Ok(Self {
            kind,
            rows,
            fixed,
            grip_ref: [positions(&grip_nodes[0]), positions(&grip_nodes[1])],
            grip_nodes,
            z_bottom,
            z_top,
            quarter_ref: [positions(&quarter_nodes[0]), positions(&quarter_nodes[1])],
            quarter_nodes,
            mid_length,
            four_point: None,
        })
    }

    /// Four-point bending of the free tube by its rollers (module docs).
    fn four_point(tube: &Tube, dofs: &[f64]) -> Result<Self, GripError> {
        let rollers = tube.rollers().ok_or(GripError::NoRollers)?;
        let walls = tube.walls();
        if walls.iter().any(|w| w.mesh().ends != AxialEnds::Open) {
            return Err(GripError::NotOpen);
        }
        let (loading, support): (Vec<usize>, Vec<usize>) =
            (0..rollers.rollers().len()).partition(|&i| rollers.rollers()[i].rate.norm() > 0.0);
        if loading.len() != 2 || support.len() != 2 {
            return Err(GripError::Rollers(format!(
                "needs two loading and two support rollers, has {} and {}",
                loading.len(),
                support.len()
            )));
        }
        let z = |i: usize| rollers.rollers()[i].point.z;
        let half = |p: &[usize]| 0.5 * (z(p[1]) - z(p[0])).abs();
        let (half_support, half_load) = (half(&support), half(&loading));
        let z_mid = 0.25 * (z(0) + z(1) + z(2) + z(3));
        let row_nodes = |w: usize, j: usize| row_nodes(tube, w, j);
        let mean_z = |nodes: &[usize]| mean_z(dofs, nodes);
        let mut fixed = vec![false; tube.dof_count()];
        // The node of row j of wall w furthest along +x.
        let top = |w: usize, j: usize| -> usize {
            row_nodes(w, j)
                .into_iter()
                .max_by(|&a, &b| dofs[a].total_cmp(&dofs[b]))
                .expect("a row has nodes")
        };
        let mut central_rows = Vec::new();
        for (w, wall) in walls.iter().enumerate() {
            let k = top(w, (wall.rows() - 1) / 2);
            fixed[k + 1] = true;
            fixed[k + 2] = true;
            for j in 0..wall.rows() {
                let nodes = row_nodes(w, j);
                if (mean_z(&nodes) - z_mid).abs() <= 0.8 * half_load {
                    central_rows.push(nodes);
                }
            }
        }
        let outer = walls.len() - 1;
        fixed[top(outer, 1) + 1] = true;
        if central_rows.len() < 3 {
            return Err(GripError::Rollers(format!(
                "only {} control rows lie between the loading rollers; refine the mesh",
                central_rows.len()
            )));
        }
        let (z_bottom, z_top) = grip_extent(tube, dofs);
        Ok(Self {
            kind: LoadKind::FourPointBending,
            rows: 0,
            fixed,
            grip_nodes: [Vec::new(), Vec::new()],
            grip_ref: [Vec::new(), Vec::new()],
            z_bottom,
            z_top,
            quarter_nodes: [Vec::new(), Vec::new()],
            quarter_ref: [Vec::new(), Vec::new()],
            mid_length: f64::NAN,
            four_point: Some(FourPoint {
                lever: half_support - half_load,
                z_mid,
                half_support,
                half_load,
                support,
                central_rows,
            }),
        })
    }

    /// The generalised force and its bottom-grip (support-roller) measurement at load
    /// `lambda`: [`Self::reaction`] and [`Self::reaction_bottom`] for the grip loads; for
    /// four-point bending the moment P a / 2 from the loading rollers (P = dE/dlambda) and
    /// from the support rollers (the force pressing them down), which agree at an
    /// equilibrium. `contact` is the tube's roller evaluation at the same state.
    pub fn reactions(
        &self,
        grad: &[f64],
        lambda: f64,
        contact: Option<&ContactForces>,
    ) -> [f64; 2] {
        match (&self.four_point, contact) {
            (Some(fp), Some(c)) => {
                let down: f64 = fp.support.iter().map(|&i| -c.on_rollers[i].x).sum();
                [c.load_derivative * fp.lever / 2.0, down * fp.lever / 2.0]
            }
            (Some(_), None) => [f64::NAN, f64::NAN],
            (None, _) => [
                self.reaction(grad, lambda),
                self.reaction_bottom(grad, lambda),
            ],
        }
    }

    /// The held DOFs.
    pub fn fixed(&self) -> &[bool] {
        &self.fixed
    }
    /// Relaxed grip-to-grip extent L0 (A).
    pub fn length_a(&self) -> f64 {
        self.z_top - self.z_bottom
    }
    /// Height of the middle of the grips, the centre of the bending map (A).
    fn z_mid(&self) -> f64 {
        0.5 * (self.z_bottom + self.z_top)
    }

    /// The rigid motion of grip `end` (0 bottom, 1 top) at load `lambda`.
    fn motion(&self, end: usize, lambda: f64) -> Motion {
        let l0 = self.length_a();
        match self.kind {
            LoadKind::Compression if end == 1 => Motion {
                da: Vec3::new(0.0, 0.0, -l0),
                a: Vec3::new(0.0, 0.0, -lambda * l0),
                ..Motion::still(Vec3::zeros())
            },
            LoadKind::Torsion if end == 1 => {
                let (r, dr) = turn_z(lambda * l0);
                Motion {
                    r,
                    dr: dr * l0,
                    ..Motion::still(Vec3::zeros())
                }
            }
            LoadKind::Compression | LoadKind::Torsion | LoadKind::FourPointBending => {
                Motion::still(Vec3::zeros())
            }
            LoadKind::Bending => {
                // The edge of the grip (its end of L0) on the axis, carried along the arc;
                // the grip turned with the arc's tangent there.
                let z_m = self.z_mid();
                let s = if end == 1 { self.z_top } else { self.z_bottom } - z_m;
                let a = lambda * s;
                let (r, dr) = turn_y(a);
                let origin = Vec3::new(0.0, 0.0, z_m + s);
                Motion {
                    origin,
                    a: bend(origin, z_m, lambda),
                    r,
                    da: Vec3::new(s * s * one_minus_cos_over_d(a), 0.0, s * s * sinc_d(a)),
                    dr: dr * s,
                }
            }
        }
    }

    /// Map `dofs` (at load `from`) affinely to load `to`, so that only the non-affine part is
    /// left to the minimiser: compression scales the free z about the bottom edge by
    /// (1 - to) / (1 - from), torsion turns every free node by (to - from) (z - z_bottom)
    /// about the axis, bending un-bends by `from` and bends by `to`; the grips are then
    /// placed at `to`.
    pub fn predict(&self, dofs: &mut [f64], from: f64, to: f64) {
        let z_m = self.z_mid();
        for k in (0..dofs.len() / 3).map(|n| 3 * n) {
            if self.fixed[k] {
                continue;
            }
            let p = at(dofs, k);
            let q = match self.kind {
                LoadKind::Compression => Vec3::new(
                    p.x,
                    p.y,
                    self.z_bottom + (p.z - self.z_bottom) * (1.0 - to) / (1.0 - from),
                ),
                LoadKind::Torsion => turn_z((to - from) * (p.z - self.z_bottom)).0 * p,
                LoadKind::Bending => bend(unbend(p, z_m, from), z_m, to),
                LoadKind::FourPointBending => {
                    let fp = self.four_point.as_ref().expect("four-point geometry");
                    let f = four_point_shape(p.z - fp.z_mid, fp.half_support, fp.half_load);
                    Vec3::new(p.x - (to - from) * f, p.y, p.z)
                }
            };
            dofs[k..k + 3].copy_from_slice(q.as_slice());
        }
        self.place_grips(dofs, to);
    }

    /// Hold the grips at load `lambda`: each at the rigid motion of its relaxed position.
    pub fn place_grips(&self, dofs: &mut [f64], lambda: f64) {
        for end in 0..2 {
            let m = self.motion(end, lambda);
            for (&k, &x) in self.grip_nodes[end].iter().zip(&self.grip_ref[end]) {
                dofs[k..k + 3].copy_from_slice(m.place(x).as_slice());
            }
        }
    }

    /// Sum over the nodes of grip `end` of grad . v, v the velocity of `motion`.
    fn power(&self, end: usize, motion: &Motion, grad: &[f64]) -> f64 {
        self.grip_nodes[end]
            .iter()
            .zip(&self.grip_ref[end])
            .map(|(&k, &x)| at(grad, k).dot(&motion.velocity(x)))
            .sum()
    }

    /// The generalised force at load `lambda` from the energy gradient `grad`:
    /// (dE/dlambda) / L0 through the grips' motion (see the module table; positive in
    /// compression, along the twist, along the bend).
    pub fn reaction(&self, grad: &[f64], lambda: f64) -> f64 {
        let total: f64 = (0..2)
            .map(|end| self.power(end, &self.motion(end, lambda), grad))
            .sum();
        total / self.length_a()
    }

    /// The same force measured at the bottom grip alone: compression and torsion move only
    /// the top grip, so this is the reaction the bottom grip would feel moved the opposite
    /// way (+L0 e_z per unit strain, turned by -L0 per unit twist); bending moves both
    /// grips, and this is twice the bottom grip's share. At an equilibrium it equals
    /// [`Self::reaction`] up to the residual forces on the free DOFs (the energy is
    /// invariant under rigid motions).
    pub fn reaction_bottom(&self, grad: &[f64], lambda: f64) -> f64 {
        let l0 = self.length_a();
        let opposite = match self.kind {
            LoadKind::Compression => Motion {
                da: Vec3::new(0.0, 0.0, l0),
                ..Motion::still(Vec3::zeros())
            },
            LoadKind::Torsion => Motion {
                dr: turn_z(0.0).1 * -l0,
                ..Motion::still(Vec3::zeros())
            },
            LoadKind::Bending => {
                let m = self.motion(0, lambda);
                Motion {
                    da: m.da * 2.0,
                    dr: m.dr * 2.0,
                    ..m
                }
            }
            LoadKind::FourPointBending => Motion::still(Vec3::zeros()),
        };
        self.power(0, &opposite, grad) / l0
    }

    /// The load measured on the middle half of the tube (between the control rows at a
    /// quarter and three quarters of the length, all walls together), an extensometer that
    /// the end zones (clamped rows, boundary layers) do not reach: the compressive strain,
    /// the twist per length, or the curvature (relative rotation of the two sections about
    /// e_y over their relaxed distance). NaN when the quarter rows are clamped (fewer than
    /// about 9 control rows).
    pub fn mid_load(&self, dofs: &[f64]) -> f64 {
        if let Some(fp) = &self.four_point {
            // Four-point bending: the curvature 2 c of the least-squares parabola
            // x = a + b s + c s^2 through the centroids of the central rows (s = z - z_mid),
            // positive when the middle sags towards the supports.
            let pts: Vec<(f64, f64)> = fp
                .central_rows
                .iter()
                .map(|row| {
                    let c = row.iter().map(|&k| at(dofs, k)).sum::<Vec3>() / row.len() as f64;
                    (c.z - fp.z_mid, c.x)
                })
                .collect();
            return 2.0 * quadratic_fit(&pts)[2];
        }
        if self.mid_length.is_nan() {
            return f64::NAN;
        }
        let current = |s: usize| -> Vec<Vec3> {
            self.quarter_nodes[s].iter().map(|&k| at(dofs, k)).collect()
        };
        match self.kind {
            LoadKind::Compression => {
                let mean_z = |p: &[Vec3]| p.iter().map(|v| v.z).sum::<f64>() / p.len() as f64;
                1.0 - (mean_z(&current(1)) - mean_z(&current(0))) / self.mid_length
            }
            LoadKind::Torsion => {
                let turn = |s: usize| section_rotation(&self.quarter_ref[s], &current(s), [0, 1]);
                (turn(1) - turn(0)) / self.mid_length
            }
            LoadKind::Bending => {
                // e_y rotation turning e_z towards e_x, as in the bending map.
                let turn = |s: usize| section_rotation(&self.quarter_ref[s], &current(s), [2, 0]);
                (turn(1) - turn(0)) / self.mid_length
            }
            LoadKind::FourPointBending => unreachable!("measured above"),
        }
    }
}

/// Least-squares [a, b, c] of y = a + b x + c x^2 through `pts` (NaN below three points).
fn quadratic_fit(pts: &[(f64, f64)]) -> [f64; 3] {
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut r = nalgebra::Vector3::<f64>::zeros();
    for &(x, y) in pts {
        let v = nalgebra::Vector3::new(1.0, x, x * x);
        m += v * v.transpose();
        r += v * y;
    }
    match m.lu().solve(&r) {
        Some(s) if pts.len() >= 3 => [s[0], s[1], s[2]],
        _ => [f64::NAN; 3],
    }
}

/// The least-squares rotation angle in the plane of coordinates `plane` = [i, j] (positive
/// from axis i towards axis j) that maps the centred reference points onto the centred
/// current ones (2-D Procrustes).
fn section_rotation(reference: &[Vec3], current: &[Vec3], [i, j]: [usize; 2]) -> f64 {
    let centre = |p: &[Vec3]| p.iter().sum::<Vec3>() / p.len() as f64;
    let (c0, c1) = (centre(reference), centre(current));
    let (mut dot, mut cross) = (0.0, 0.0);
    for (r, c) in reference.iter().zip(current) {
        let (u, v) = (r - c0, c - c1);
        dot += u[i] * v[i] + u[j] * v[j];
        cross += u[i] * v[j] - u[j] * v[i];
    }
    cross.atan2(dot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_branches_join_the_closed_forms_at_the_switch() {
        // Either side of |a| = 1e-4 the two branches agree, and both match the naive
        // closed forms a little further out (where these lose no digits yet).
        type Scalar = dyn Fn(f64) -> f64;
        let fs: [(&Scalar, &Scalar); 5] = [
            (&one_minus_cos_over, &|a: f64| (1.0 - a.cos()) / a),
            (&one_minus_cos_over_d, &|a: f64| {
                a.sin() / a - (1.0 - a.cos()) / (a * a)
            }),
            (&sinc, &|a: f64| a.sin() / a),
            (&sinc_d, &|a: f64| (a * a.cos() - a.sin()) / (a * a)),
            (&atanc, &|a: f64| a.atan() / a),
        ];
        for (f, naive) in fs {
            for a in [1e-4f64, -1e-4] {
                let (below, above) = (f(a * (1.0 - 1e-9)), f(a * (1.0 + 1e-9)));
                assert!((below - above).abs() < 1e-12, "{below} vs {above}");
                let out = 0.3 * a.signum();
                assert!(
                    (f(out) - naive(out)).abs() < 1e-14,
                    "{} vs {}",
                    f(out),
                    naive(out)
                );
            }
        }
    }

    #[test]
    fn unbend_inverts_bend() {
        for kappa in [0.0, 1e-9, 1e-5, 3e-3, -2e-3] {
            for p in [
                Vec3::new(3.0, -2.0, 40.0),
                Vec3::new(-20.0, 5.0, -150.0),
                Vec3::new(0.0, 0.0, 0.0),
            ] {
                let back = unbend(bend(p, 12.0, kappa), 12.0, kappa);
                assert!(
                    (back - p).norm() < 1e-10,
                    "kappa {kappa}: {p:?} -> {back:?}"
                );
            }
        }
    }

    #[test]
    fn bending_keeps_the_axis_length_and_turns_sections_with_it() {
        // Points on the axis stay at their arc length from the middle; a section's normal
        // is the arc's tangent.
        let (z_m, kappa) = (50.0, 4e-3);
        let h = 1e-5;
        for s in [-80.0, 10.0, 60.0] {
            let p = |ds: f64| bend(Vec3::new(0.0, 0.0, z_m + s + ds), z_m, kappa);
            let tangent = (p(h) - p(-h)) / (2.0 * h);
            assert!((tangent.norm() - 1.0).abs() < 1e-9);
            let radial = (bend(Vec3::new(h, 0.0, z_m + s), z_m, kappa) - p(0.0)) / h;
            assert!(radial.dot(&tangent).abs() < 1e-9);
            let (r, _) = turn_y(kappa * s);
            assert!((r * Vec3::z() - tangent).norm() < 1e-9);
        }
    }
}

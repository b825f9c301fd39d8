//! A fixed sparse preconditioner for the tube's energy: the stiffness of a linear isotropic
//! Kirchhoff-Love shell on the current geometry for every wall, plus radial springs between
//! facing points of wall pairs (the vdW curvature), factored once by sparse Cholesky (faer).
//!
//! Why: the bending operator of a shell is of fourth order, so the condition number of the
//! discrete Hessian grows like (L/h)^4 and plain L-BFGS needs very many iterations, above all
//! near buckling (PERFORMANCE.md). With P close to the Hessian, L-BFGS started from H0 = P^-1
//! (Packwood et al., J. Chem. Phys. 144 (2016) 164109; ASE's PreconLBFGS) only has to learn
//! the difference.
//!
//! The operator, per quadrature point of weight w (reference area), with the current
//! tangents x_,a and normal n:
//!   membrane: w eps^T A eps, eps = (x_,1 . dx_,1, x_,2 . dx_,2, x_,1 . dx_,2 + x_,2 . dx_,1),
//!     A = Y / (1 - nu^2) [[1, nu, 0], [nu, 1, 0], [0, 0, (1 - nu) / 2]];
//!   bending: w D (k11^2 + k22^2 + 2 nu k11 k22 + 2 (1 - nu) k12^2), k_ab = n . dx_,ab
//!     (the variation of the normal dropped: a preconditioner, not the tangent);
//!   vdW: k (n . (dx_p - dy_q))^2, k = rho_A rho_B Phi''(gap) w, y_q the point of the other
//!     wall with the same fractional parameters;
//!   bridges: per master point standing for N bridges, N k_r (n . (dx_p - dy_q))^2 plus
//!     N k_theta / r_0^2 |(I - n n^T)(dx_p - dy_q)|^2, y_q the facing slave point;
//!   rigid rollers (four-point bending), at the load the factor is built for: per wall point
//!     in reach, k (u . dx_p)^2 with u the unit vector from the roller's axis and
//!     k = (w / A_atom) rho_c Phi_R''(h) where positive ([`super::contact::RollerSet::normal_springs`]).
//!     Without it nothing in P resists the tube's motion against the rollers (a free tube has
//!     only the rollers to hold it), and P^-1 g moves the tube as a rigid body where the
//!     contact should stop it: the four-point steps took 1.3-8.7 times the evaluations (the
//!     bifurcation step of the 108 nm scene 8.7, README).
//! Y, nu and D are REBO-II's flat-sheet values measured by the constitutive core (README:
//! Y_s t = 242.9 N/m, nu = 0.397, D = 1.402 eV); precision is not needed here. Fixed DOFs are
//! left out of the system; a small multiple of the mean diagonal is added so that rigid-body
//! modes (free relaxation) keep P positive definite.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, LltRef, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use faer::{Par, Side};

use super::tube::Tube;
use super::vdw_local::{surface_point, SheetPotential};
use super::wall::{point_kinematics, NODES};
use crate::math::{Mat3, Vec3};

/// REBO-II flat sheet, 242.9 N/m in eV/A^2.
pub const YOUNG_2D_EV_PER_A2: f64 = 15.161;
pub const POISSON: f64 = 0.397;
pub const BENDING_RIGIDITY_EV: f64 = 1.402;
/// Regularisation, relative to the mean diagonal.
const REGULARISATION: f64 = 1e-6;

#[derive(Debug, thiserror::Error)]
pub enum PreconditionerError {
    #[error("the shell preconditioner is not positive definite ({0}); run without it (solver.preconditioner = \"none\")")]
    Factorisation(String),
    #[error("the shell preconditioner could not be built: {0}")]
    Build(String),
}

/// The factored preconditioner over the free DOFs of a tube.
pub struct ShellPreconditioner {
    /// The global index of each free DOF.
    free: Vec<usize>,
    symbolic: std::sync::Arc<SymbolicCholesky<usize>>,
    /// A hash of the free DOFs and the pattern of the assembled matrix, which the symbolic
    /// factorisation belongs to.
    pattern: u64,
    /// The node pattern of the assembled operator, which rebuilds reuse.
    node_pattern: std::sync::Arc<NodePattern>,
    ordering: Ordering,
    /// The Cholesky factor L, computed in double precision and kept in single: the solve
    /// reads L once forwards and once backwards and is bound by memory traffic, so halving
    /// the bytes makes it twice as fast on the 34 nm 10-wall tube (0.077 -> 0.039 s per
    /// solve, 7.5e7 nonzeros), while P^-1 g moves by about 1e-6 of its norm (the
    /// double-precision solve beside it over that scene to 2.5 %: median 9e-7, 90 % below
    /// 1.7e-6, at most 2.3e-3 in the free relaxation), far below what a preconditioner
    /// needs. The factorisation itself stays in double precision: done in single, L's
    /// entries moved by 16-33 % (cancellation in the trailing pivots), and so would P.
    values: Vec<f32>,
    /// With no DOF held: an orthonormal basis of the rigid-body motions at the build point
    /// (three translations, three infinitesimal rotations, the period rotating with the
    /// nodes), projected out of P^-1 g. P is only regularised along them, so its inverse
    /// amplifies there the round-off of the solve (by the inverse of the regularisation);
    /// the energy does not change along them, so the projection loses nothing.
    rigid: Vec<Vec<f64>>,
    /// The share of the initial-stress stiffness in P (0: none).
    stress: f64,
    /// The regularisation on the diagonal.
    shift: f64,
}

/// What a rebuild takes over from the factor it replaces.
struct Reuse {
    pattern: u64,
    symbolic: std::sync::Arc<SymbolicCholesky<usize>>,
    ordering: Ordering,
    node_pattern: std::sync::Arc<NodePattern>,
}

/// The fill-reducing ordering the factorisation uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ordering {
    /// Approximate minimum degree (faer's).
    Amd,
    /// Free DOFs sorted along the axis (a band).
    AxialBand,
}

impl std::fmt::Debug for ShellPreconditioner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShellPreconditioner")
            .field("free_dofs", &self.free.len())
            .finish()
    }
}

/// What [`ShellPreconditioner::assemble`] returns.
struct Assembled {
    blocks: NodeBlocks,
    geometric: Option<NodeBlocks>,
    /// Fractional axial position of every node, for the fill-reducing ordering.
    axial: Vec<f64>,
    /// Seconds spent on the springs and (if not reused) the pattern.
    pattern_s: f64,
}

type Block = [[f64; 3]; 3];

/// One spring k (d . (dx_p - dy_q))^2 between a point p of one wall and a point q of
/// another: a vdW spring per quadrature point, or one of a bridge's three. Nodes, basis
/// values and k do not depend on the geometry, the direction d does (None where the surface
/// is degenerate: the spring is then left out of P, though not out of its pattern).
struct Spring {
    own: [usize; NODES],
    own_value: [f64; NODES],
    other: [usize; NODES],
    other_value: [f64; NODES],
    k: f64,
    direction: Option<Vec3>,
}

/// P's sparsity over the nodes (control points): for each node its sorted neighbour nodes.
/// It depends on the tube only (its meshes, vdW pairs and bridge pairs), not on the
/// geometry, so a factor and its rebuilds share one (on the 34 nm 10-wall tube it took 0.4 s
/// of a 3 s build, on one thread).
struct NodePattern {
    start: Vec<usize>,
    nbr: Vec<usize>,
    /// What it was built from ([`NodePattern::key`]): a reused pattern must match it.
    key: u64,
}

impl NodePattern {
    /// The couplings of every element within its wall and of every spring.
    fn new(tube: &Tube, springs: &[Spring]) -> Self {
        use rayon::prelude::*;
        let nodes = node_count(tube);
        let mut adjacency: Vec<Vec<usize>> = vec![Vec::new(); nodes];
        for (w, wall) in tube.walls().iter().enumerate() {
            for el in wall.elements() {
                for &a in &el.nodes {
                    adjacency[node_of(tube, w, a)]
                        .extend(el.nodes.iter().map(|&b| node_of(tube, w, b)));
                }
            }
        }
        // Springs come in runs with the same own nodes (the quadrature points of one
        // element): their other nodes are merged first, which keeps the rows short.
        let mut feet: Vec<usize> = Vec::new();
        for (k, s) in springs.iter().enumerate() {
            feet.extend_from_slice(&s.other);
            if springs.get(k + 1).is_some_and(|t| t.own == s.own) {
                continue;
            }
            feet.sort_unstable();
            feet.dedup();
            for &i in &s.own {
                adjacency[i].extend_from_slice(&feet);
            }
            for &j in &feet {
                adjacency[j].extend_from_slice(&s.own);
            }
            feet.clear();
        }
        adjacency.par_iter_mut().for_each(|a| {
            a.sort_unstable();
            a.dedup();
        });
        let mut start = Vec::with_capacity(nodes + 1);
        start.push(0);
        let mut nbr = Vec::with_capacity(adjacency.iter().map(Vec::len).sum());
        for a in adjacency {
            nbr.extend_from_slice(&a);
            start.push(nbr.len());
        }
        Self {
            start,
            nbr,
            key: Self::key(tube, springs),
        }
    }

    /// A hash of what the pattern is made of: every wall's element nodes and every spring's
    /// nodes (a few milliseconds on the 34 nm tube, against 0.4 s for the pattern).
    fn key(tube: &Tube, springs: &[Spring]) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        node_count(tube).hash(&mut h);
        for wall in tube.walls() {
            for el in wall.elements() {
                el.nodes.hash(&mut h);
            }
        }
        for s in springs {
            (s.own, s.other).hash(&mut h);
        }
        h.finish()
    }

    fn position(&self, i: usize, j: usize) -> usize {
        let row = &self.nbr[self.start[i]..self.start[i + 1]];
        self.start[i] + row.binary_search(&j).expect("node pair in the pattern")
    }
}

/// Node-level sparse accumulation: one 3x3 block per entry of a [`NodePattern`].
struct NodeBlocks {
    pattern: std::sync::Arc<NodePattern>,
    blocks: Vec<Block>,
}

impl NodeBlocks {
    /// Every block zero.
    fn zeros(pattern: std::sync::Arc<NodePattern>) -> Self {
        let blocks = vec![[[0.0; 3]; 3]; pattern.nbr.len()];
        Self { pattern, blocks }
    }

    /// The rows bounds[k]..bounds[k + 1] as separate views (bounds ascending, from 0 to the
    /// number of nodes), to add into from one thread each.
    fn rows_mut(&mut self, bounds: &[usize]) -> Vec<RowBlocks<'_>> {
        let pattern = self.pattern.as_ref();
        let mut rest = self.blocks.as_mut_slice();
        let mut views = Vec::with_capacity(bounds.len().saturating_sub(1));
        for w in bounds.windows(2) {
            let (base, end) = (pattern.start[w[0]], pattern.start[w[1]]);
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(end - base);
            rest = tail;
            views.push(RowBlocks {
                pattern,
                rows: w[0]..w[1],
                base,
                blocks: head,
            });
        }
        views
    }

    /// All rows as one view.
    fn all_rows(&mut self) -> RowBlocks<'_> {
        let nodes = self.pattern.start.len() - 1;
        self.rows_mut(&[0, nodes]).pop().expect("one view")
    }

    /// B u over the node blocks (u a DOF vector; entries past the nodes ignored and zero in
    /// the result).
    fn product(&self, u: &[f64]) -> Vec<f64> {
        let p = self.pattern.as_ref();
        let mut out = vec![0.0; u.len()];
        for i in 0..p.start.len() - 1 {
            for k in p.start[i]..p.start[i + 1] {
                let j = p.nbr[k];
                let b = &self.blocks[k];
                for r in 0..3 {
                    for c in 0..3 {
                        out[3 * i + r] += b[r][c] * u[3 * j + c];
                    }
                }
            }
        }
        out
    }

    /// self + s other, on the same pattern.
    fn plus_scaled(&self, other: &Self, s: f64) -> Self {
        let blocks = self
            .blocks
            .iter()
            .zip(&other.blocks)
            .map(|(a, b)| std::array::from_fn(|r| std::array::from_fn(|c| a[r][c] + s * b[r][c])))
            .collect();
        Self {
            pattern: self.pattern.clone(),
            blocks,
        }
    }

    /// The block of node pair (i, j).
    fn block(&self, i: usize, j: usize) -> &Block {
        &self.blocks[self.pattern.position(i, j)]
    }
}

/// The blocks of the rows `rows` of a [`NodeBlocks`], to add into.
struct RowBlocks<'a> {
    pattern: &'a NodePattern,
    rows: std::ops::Range<usize>,
    /// Index of the first of `blocks` in the whole.
    base: usize,
    blocks: &'a mut [Block],
}

impl RowBlocks<'_> {
    fn slot(&mut self, i: usize, j: usize) -> &mut Block {
        debug_assert!(self.rows.contains(&i), "row {i} outside {:?}", self.rows);
        &mut self.blocks[self.pattern.position(i, j) - self.base]
    }

    /// Adds s u v^T to block (i, j).
    fn add(&mut self, i: usize, j: usize, s: f64, u: &Vec3, v: &Vec3) {
        let b = self.slot(i, j);
        for (r, br) in b.iter_mut().enumerate() {
            for (c, bc) in br.iter_mut().enumerate() {
                *bc += s * u[r] * v[c];
            }
        }
    }

    /// Adds m to block (i, j).
    fn add_block(&mut self, i: usize, j: usize, m: &Mat3) {
        let b = self.slot(i, j);
        for (r, br) in b.iter_mut().enumerate() {
            for (c, bc) in br.iter_mut().enumerate() {
                *bc += m[(r, c)];
            }
        }
    }
}

/// Control points of the tube (a periodic tube's period vector, its last 3 DOFs, is none).
fn node_count(tube: &Tube) -> usize {
    tube.period_offset().unwrap_or(tube.dof_count()) / 3
}

/// The global node of control point `local` of wall `w`.
fn node_of(tube: &Tube, w: usize, local: usize) -> usize {
    tube.offset(w) / 3 + local
}

impl ShellPreconditioner {
    /// Assemble and factor P at the DOFs `x`, `fixed` DOFs left out.
    pub fn new(
        tube: &Tube,
        x: &[f64],
        fixed: Option<&[bool]>,
    ) -> Result<Self, PreconditionerError> {
        Self::build(tube, x, fixed, 0.0, 0.0, None)
    }

    /// [`Self::new`] with the initial-stress (geometric) stiffness of the membrane stress
    /// at `x` added, scaled by `stress` (0: none, 1: all of it); see [`Self::build`].
    pub fn with_stress(
        tube: &Tube,
        x: &[f64],
        fixed: Option<&[bool]>,
        stress: f64,
    ) -> Result<Self, PreconditionerError> {
        Self::build(tube, x, fixed, stress, 0.0, None)
    }

    /// [`Self::with_stress`] with the tube's rigid rollers (if any) at load `body_load`: the
    /// normal stiffness of their contact is part of P.
    pub fn at_load(
        tube: &Tube,
        x: &[f64],
        fixed: Option<&[bool]>,
        stress: f64,
        body_load: f64,
    ) -> Result<Self, PreconditionerError> {
        Self::build(tube, x, fixed, stress, body_load, None)
    }

    /// P assembled and factored again at `x` (rollers, if any, at `body_load`), for the same
    /// tube, reusing this one's node pattern and, if the fixed DOFs are the same, its
    /// symbolic factorisation (ordering and pattern; the pattern depends on the tube and the
    /// fixed DOFs only, not on the geometry).
    pub fn rebuild(
        &self,
        tube: &Tube,
        x: &[f64],
        fixed: Option<&[bool]>,
        stress: f64,
        body_load: f64,
    ) -> Result<Self, PreconditionerError> {
        Self::build(
            tube,
            x,
            fixed,
            stress,
            body_load,
            Some(Reuse {
                pattern: self.pattern,
                symbolic: self.symbolic.clone(),
                ordering: self.ordering,
                node_pattern: self.node_pattern.clone(),
            }),
        )
    }

    /// The share of the initial-stress stiffness this factor carries (the requested one,
    /// or less when that was not positive definite).
    pub fn stress_share(&self) -> f64 {
        self.stress
    }

    /// Assemble and factor P. With `stress` > 0 the membrane's initial-stress stiffness
    /// stress * w S_ab (dx_,a . dx_,b) is added, S = A (C - I) / 2 the linear-elastic
    /// membrane stress at `x`: under compression it softens P along the buckling modes as
    /// it softens the true Hessian, so L-BFGS no longer has to learn them. Past a
    /// bifurcation it can make P indefinite; then the share is halved once and, if that
    /// fails too, dropped (the factor records which share it carries).
    fn build(
        tube: &Tube,
        x: &[f64],
        fixed: Option<&[bool]>,
        stress: f64,
        body_load: f64,
        reuse: Option<Reuse>,
    ) -> Result<Self, PreconditionerError> {
        if !(stress.is_finite() && (0.0..=1.0).contains(&stress)) {
            return Err(PreconditionerError::Build(format!(
                "the initial-stress share {stress} must lie in [0, 1]"
            )));
        }
        let t0 = std::time::Instant::now();
        let (n, nodes) = (tube.dof_count(), node_count(tube));
        let Assembled {
            blocks,
            geometric,
            axial,
            pattern_s: t1,
        } = Self::assemble(
            tube,
            x,
            stress > 0.0,
            body_load,
            reuse.as_ref().map(|r| r.node_pattern.clone()),
        )?;
        let t2 = t0.elapsed().as_secs_f64();
        // The requested share of the initial-stress stiffness, then half of it, then none.
        let shares: &[f64] = if geometric.is_some() {
            &[1.0, 0.5, 0.0]
        } else {
            &[0.0]
        };
        let mut r = Err(PreconditionerError::Build("no factorisation tried".into()));
        for &share in shares {
            let combined;
            let m = match (&geometric, share > 0.0) {
                (Some(g), true) => {
                    combined = blocks.plus_scaled(g, share * stress);
                    &combined
                }
                _ => &blocks,
            };
            r = Self::factor(m, n, nodes, fixed, &axial, reuse.as_ref()).map(|mut p| {
                p.stress = share * stress;
                p
            });
            match &r {
                Ok(_) => break,
                Err(e) if std::env::var_os("CNTQC_PROFILE").is_some() => {
                    eprintln!("preconditioner: initial-stress share {share} not usable: {e}");
                }
                Err(_) => {}
            }
        }
        let r = r.map(|mut p| {
            if !fixed.is_some_and(|f| f.iter().any(|&h| h)) {
                p.rigid = rigid_modes(x, nodes);
            }
            p
        });
        if std::env::var_os("CNTQC_PROFILE").is_some() {
            eprintln!(
                "preconditioner: pattern {t1:.3} s, assembly {:.3} s, factor {:.3} s, {} node blocks",
                t2 - t1,
                t0.elapsed().as_secs_f64() - t2,
                blocks.pattern.nbr.len()
            );
        }
        r
    }

    /// The quadratic form u^T B u of the assembled operator at `x` (no DOF held, no
    /// regularisation): the shell and vdW-spring stiffness, the rollers' contact at
    /// `body_load` (if the tube has rollers), plus `stress` times the initial-stress
    /// stiffness. For tests and diagnostics.
    pub fn quadratic_form(
        tube: &Tube,
        x: &[f64],
        stress: f64,
        body_load: f64,
        u: &[f64],
    ) -> Result<f64, PreconditionerError> {
        let bu = Self::operator_product(tube, x, stress, body_load, u)?;
        Ok(u.iter().zip(&bu).map(|(a, b)| a * b).sum())
    }

    /// B u of the assembled operator of [`Self::quadratic_form`] (entries of the period
    /// vector, if any, zero). For tests and diagnostics.
    pub fn operator_product(
        tube: &Tube,
        x: &[f64],
        stress: f64,
        body_load: f64,
        u: &[f64],
    ) -> Result<Vec<f64>, PreconditionerError> {
        let a = Self::assemble(tube, x, stress != 0.0, body_load, None)?;
        let mut out = a.blocks.product(u);
        if let Some(g) = &a.geometric {
            for (o, v) in out.iter_mut().zip(g.product(u)) {
                *o += stress * v;
            }
        }
        Ok(out)
    }

    /// The shift added to P's diagonal (eV/A^2; 1e-6 of the mean diagonal).
    pub fn regularisation(&self) -> f64 {
        self.shift
    }

    /// The operator's blocks at `x`: shell stiffness and vdW springs, and (if `with_stress`)
    /// the initial-stress stiffness of unit share on the same pattern (`pattern`: the
    /// tube's, if already known). The shell part is assembled wall by wall and the springs
    /// by ranges of rows, in parallel; every block sums its terms in the same order on any
    /// number of threads, so P does not depend on it.
    fn assemble(
        tube: &Tube,
        x: &[f64],
        with_stress: bool,
        body_load: f64,
        pattern: Option<std::sync::Arc<NodePattern>>,
    ) -> Result<Assembled, PreconditionerError> {
        use rayon::prelude::*;
        let t0 = std::time::Instant::now();
        let nodes = node_count(tube);
        let walls = tube.walls();
        let wall_dofs: Vec<Vec<f64>> = (0..walls.len()).map(|i| tube.wall_dofs(i, x)).collect();
        let springs = Self::springs(tube, &wall_dofs)?;
        let pattern = pattern
            .filter(|p| p.key == NodePattern::key(tube, &springs))
            .unwrap_or_else(|| std::sync::Arc::new(NodePattern::new(tube, &springs)));
        let mut blocks = NodeBlocks::zeros(pattern.clone());
        let mut geometric = with_stress.then(|| NodeBlocks::zeros(pattern));
        // Fractional axial position of every node, for the fill-reducing ordering.
        let mut axial = vec![0.0; nodes];
        for (w, wall) in walls.iter().enumerate() {
            let (cols, rows) = (wall.mesh().columns, wall.rows());
            for j in 0..rows {
                for i in 0..cols {
                    axial[node_of(tube, w, wall.control_index(i, j))] =
                        (j as f64 + 0.5) / rows as f64;
                }
            }
        }
        let t1 = t0.elapsed().as_secs_f64();
        // Shell stiffness, each wall into its own rows.
        let wall_rows: Vec<usize> = (0..walls.len())
            .map(|w| node_of(tube, w, 0))
            .chain([nodes])
            .collect();
        let views = blocks.rows_mut(&wall_rows);
        let geo_views: Vec<Option<RowBlocks<'_>>> = match geometric.as_mut() {
            Some(g) => g.rows_mut(&wall_rows).into_iter().map(Some).collect(),
            None => (0..walls.len()).map(|_| None).collect(),
        };
        views
            .into_par_iter()
            .zip(geo_views)
            .enumerate()
            .try_for_each(|(w, (mut view, mut geo))| {
                shell_stiffness(tube, w, &wall_dofs[w], &mut view, geo.as_mut())
            })?;
        // Roller contact: k (u . dx_p)^2 per wall point in reach, u from the roller's axis.
        if let Some(rollers) = tube.rollers() {
            let mut all = blocks.all_rows();
            rollers.normal_springs(walls, &wall_dofs, body_load, &mut |s| {
                let el = walls[s.wall].elements()[s.element].nodes;
                for (a, &va) in el.iter().zip(&s.values) {
                    for (b, &vb) in el.iter().zip(&s.values) {
                        let (i, j) = (node_of(tube, s.wall, *a), node_of(tube, s.wall, *b));
                        all.add(i, j, s.k * va * vb, &s.u, &s.u);
                    }
                }
            });
        }
        // vdW and bridge springs k (d . (dx_p - dy_q))^2 along their direction d, each range
        // of rows taking the terms of its rows from every spring in turn.
        let threads = rayon::current_num_threads().max(1);
        let bounds: Vec<usize> = (0..=threads).map(|t| t * nodes / threads).collect();
        blocks
            .rows_mut(&bounds)
            .into_par_iter()
            .for_each(|mut view| {
                for s in &springs {
                    let Some(d) = s.direction else {
                        continue;
                    };
                    let both = |i: usize| -> (usize, f64) {
                        if i < NODES {
                            (s.own[i], s.own_value[i])
                        } else {
                            (s.other[i - NODES], -s.other_value[i - NODES])
                        }
                    };
                    for i in 0..2 * NODES {
                        let (ni, vi) = both(i);
                        if !view.rows.contains(&ni) {
                            continue;
                        }
                        for j in 0..2 * NODES {
                            let (nj, vj) = both(j);
                            view.add(ni, nj, s.k * vi * vj, &d, &d);
                        }
                    }
                }
            });
        Ok(Assembled {
            blocks,
            geometric,
            axial,
            pattern_s: t1,
        })
    }

    /// The vdW springs (one per quadrature point of the inner wall of each pair within
    /// reach, to the point of the other wall with the same fractional parameters) and the
    /// bridge springs (along the master's normal, k_r, and across it, k_theta / r_0^2,
    /// between each master point and its facing slave point).
    fn springs(tube: &Tube, wall_dofs: &[Vec<f64>]) -> Result<Vec<Spring>, PreconditionerError> {
        let sheet = tube
            .vdw()
            .map(|v| SheetPotential::new(v.law))
            .transpose()
            .map_err(|e| PreconditionerError::Build(e.to_string()))?;
        let walls = tube.walls();
        let radius = |w: usize| walls[w].reference_radius();
        let mut springs: Vec<Spring> = Vec::new();
        if let Some(sheet) = &sheet {
            for &(a, b) in tube.vdw_pairs() {
                let gap = radius(b) - radius(a);
                let curvature = sheet.eval(gap).2;
                if curvature <= 0.0 {
                    continue;
                }
                let (wa, wb) = (&walls[a], &walls[b]);
                let rho2 = 1.0
                    / (wa.density().lattice.area_per_atom() * wb.density().lattice.area_per_atom());
                let f1 = wb.mesh().columns as f64 / wa.mesh().columns as f64;
                let f2 = wb.mesh().axial_spans as f64 / wa.mesh().axial_spans as f64;
                let tb = wb.period(&wall_dofs[b]).unwrap_or_else(Vec3::zeros);
                for (e, el) in wa.elements().iter().enumerate() {
                    let own = el.nodes.map(|i| node_of(tube, a, i));
                    let xe = wa.gather(e, &wall_dofs[a]);
                    for qp in wa.element_points(e) {
                        let foot = surface_point(
                            wb,
                            &wall_dofs[b],
                            tb,
                            [qp.theta[0] * f1, qp.theta[1] * f2],
                        );
                        springs.push(Spring {
                            own,
                            own_value: qp.value,
                            other: foot.nodes.map(|j| node_of(tube, b, j)),
                            other_value: foot.value,
                            k: rho2 * curvature * qp.weight,
                            direction: point_kinematics(qp, &xe).map(|geo| geo.normal),
                        });
                    }
                }
            }
        }
        for ((inner, outer), geometry) in tube.bridge_pairs() {
            let wo = &walls[*outer];
            for b in geometry.springs() {
                let own = wo.elements()[b.element]
                    .nodes
                    .map(|i| node_of(tube, *outer, i));
                let xe = wo.gather(b.element, &wall_dofs[*outer]);
                let frame = point_kinematics(b.master, &xe).map(|geo| {
                    let t1 = geo.tangents[0].normalize();
                    [geo.normal, t1, geo.normal.cross(&t1)]
                });
                let other = b.slave_nodes.map(|j| node_of(tube, *inner, j));
                for (d, k) in [b.radial, b.tangential, b.tangential]
                    .into_iter()
                    .enumerate()
                {
                    if k > 0.0 {
                        springs.push(Spring {
                            own,
                            own_value: b.master.value,
                            other,
                            other_value: b.slave_value,
                            k,
                            direction: frame.map(|f| f[d]),
                        });
                    }
                }
            }
        }
        Ok(springs)
    }

    fn factor(
        blocks: &NodeBlocks,
        n: usize,
        nodes: usize,
        fixed: Option<&[bool]>,
        axial: &[f64],
        reuse: Option<&Reuse>,
    ) -> Result<Self, PreconditionerError> {
        let is_fixed = |i: usize| fixed.is_some_and(|f| f[i]);
        let mut free_index = vec![usize::MAX; n];
        let mut free = Vec::new();
        for (i, slot) in free_index.iter_mut().enumerate() {
            if !is_fixed(i) {
                *slot = free.len();
                free.push(i);
            }
        }
        // Mean diagonal of the free DOFs, for the regularisation.
        let mut diag_sum = 0.0;
        for node in 0..nodes {
            let b = blocks.block(node, node);
            for (d, row) in b.iter().enumerate() {
                if !is_fixed(3 * node + d) {
                    diag_sum += row[d];
                }
            }
        }
        let shift = REGULARISATION * diag_sum / free.len().max(1) as f64 + f64::MIN_POSITIVE;
        // Lower triangle, column by column, free DOFs only (the free index is monotone, so
        // rows stay sorted).
        let mut col_ptr = Vec::with_capacity(free.len() + 1);
        let mut row_idx = Vec::new();
        let mut values = Vec::new();
        col_ptr.push(0);
        for &c in &free {
            let (node, dc) = (c / 3, c % 3);
            if c >= 3 * nodes {
                // A period DOF: the mean diagonal (not coupled here).
                row_idx.push(free_index[c]);
                values.push(diag_sum / free.len().max(1) as f64);
                col_ptr.push(row_idx.len());
                continue;
            }
            let p = blocks.pattern.as_ref();
            for k in p.start[node]..p.start[node + 1] {
                let other = p.nbr[k];
                for dr in 0..3 {
                    let r = 3 * other + dr;
                    if r < c || is_fixed(r) {
                        continue;
                    }
                    // K[r, c] = block(other, node)[dr][dc] = block(node, other)[dc][dr].
                    let mut v = blocks.blocks[k][dc][dr];
                    if r == c {
                        v += shift;
                    }
                    row_idx.push(free_index[r]);
                    values.push(v);
                }
            }
            col_ptr.push(row_idx.len());
        }
        let m = free.len();
        let pattern = {
            use std::hash::{Hash, Hasher};
            let mut h = std::collections::hash_map::DefaultHasher::new();
            (&free, &col_ptr, &row_idx).hash(&mut h);
            h.finish()
        };
        let symbolic = SymbolicSparseColMat::new_checked(m, m, col_ptr, None, row_idx);
        let mat = SparseColMat::new(symbolic, values);
        let tf = std::time::Instant::now();
        let (symbolic, ordering) = match reuse {
            Some(r) if r.pattern == pattern => (r.symbolic.clone(), r.ordering),
            _ => {
                let (sym, ordering) = Self::order(&mat, &free, axial)?;
                (std::sync::Arc::new(sym), ordering)
            }
        };
        let sym = symbolic.as_ref();
        let ts = tf.elapsed().as_secs_f64();
        let mut lvals = vec![0.0; sym.len_val()];
        let par = faer::get_global_parallelism();
        let mut mem =
            MemBuffer::try_new(sym.factorize_numeric_llt_scratch::<f64>(par, Default::default()))
                .map_err(|e| PreconditionerError::Factorisation(format!("{e:?}")))?;
        sym.factorize_numeric_llt(
            &mut lvals,
            mat.as_ref(),
            Side::Lower,
            Default::default(),
            par,
            MemStack::new(&mut mem),
            Default::default(),
        )
        .map_err(|e| PreconditionerError::Factorisation(format!("{e:?}")))?;
        if std::env::var_os("CNTQC_PROFILE").is_some() {
            eprintln!(
                "factor: symbolic {ts:.3} s, numeric {:.3} s, L nnz {}, A nnz {}",
                tf.elapsed().as_secs_f64() - ts,
                sym.len_val(),
                mat.compute_nnz()
            );
        }
        Ok(Self {
            free,
            symbolic,
            pattern,
            node_pattern: blocks.pattern.clone(),
            ordering,
            values: lvals.iter().map(|&v| v as f32).collect(),
            rigid: Vec::new(),
            stress: 0.0,
            shift,
        })
    }

    /// The symbolic factorisation under the better of two fill-reducing orderings, AMD and
    /// the axial band (fewer nonzeros in the factor; each costs a symbolic analysis only).
    fn order(
        mat: &SparseColMat<usize, f64>,
        free: &[usize],
        axial: &[f64],
    ) -> Result<(SymbolicCholesky<usize>, Ordering), PreconditionerError> {
        let err = |e: faer::sparse::FaerError| PreconditionerError::Factorisation(format!("{e:?}"));
        let amd = factorize_symbolic_cholesky(
            mat.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .map_err(err)?;
        let (fwd, inv) = axial_order(free, axial);
        let band = factorize_symbolic_cholesky(
            mat.symbolic(),
            Side::Lower,
            SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(&fwd, &inv, free.len())),
            Default::default(),
        )
        .map_err(err)?;
        if std::env::var_os("CNTQC_PROFILE").is_some() {
            eprintln!(
                "ordering: AMD {} nonzeros in L, axial band {}",
                amd.len_val(),
                band.len_val()
            );
        }
        Ok(if band.len_val() < amd.len_val() {
            (band, Ordering::AxialBand)
        } else {
            (amd, Ordering::Amd)
        })
    }

    /// The fill-reducing ordering chosen for this tube and mask.
    pub fn ordering(&self) -> Ordering {
        self.ordering
    }

    /// Nonzeros of the Cholesky factor L.
    pub fn factor_nonzeros(&self) -> usize {
        self.values.len()
    }

    /// Whether `other` shares this one's symbolic factorisation (a [`Self::rebuild`]).
    pub fn shares_symbolic(&self, other: &Self) -> bool {
        std::sync::Arc::ptr_eq(&self.symbolic, &other.symbolic)
    }

    /// Free DOFs of the system.
    pub fn free_dofs(&self) -> usize {
        self.free.len()
    }

    /// P^-1 g on the free DOFs (fixed DOFs of the result are zero; with none held, the
    /// rigid-body motions projected out on both sides).
    pub fn apply(&self, g: &[f64]) -> Vec<f64> {
        let project = |v: &mut [f64]| {
            for q in &self.rigid {
                let c: f64 = q.iter().zip(v.iter()).map(|(a, b)| a * b).sum();
                for (o, qi) in v.iter_mut().zip(q) {
                    *o -= c * qi;
                }
            }
        };
        let mut g = g.to_vec();
        project(&mut g);
        // In single precision (see `values`), on g scaled to unit maximum so that neither
        // tiny nor huge gradients leave f32's range.
        let scale = self.free.iter().fold(0.0f64, |m, &k| m.max(g[k].abs()));
        let mut out = vec![0.0; g.len()];
        if scale == 0.0 || !scale.is_finite() {
            if !scale.is_finite() {
                out.fill(f64::NAN);
            }
            return out;
        }
        let mut rhs =
            faer::Mat::<f32>::from_fn(self.free.len(), 1, |i, _| (g[self.free[i]] / scale) as f32);
        let par = Par::Seq;
        let mut mem = MemBuffer::new(self.symbolic.solve_in_place_scratch::<f32>(1, par));
        LltRef::new(&self.symbolic, &self.values).solve_in_place_with_conj(
            faer::Conj::No,
            rhs.as_mut(),
            par,
            MemStack::new(&mut mem),
        );
        for (i, &k) in self.free.iter().enumerate() {
            out[k] = scale * rhs[(i, 0)] as f64;
        }
        // Q P^-1 Q: symmetric, as the two-loop recursion needs.
        project(&mut out);
        out
    }
}

/// The linear shell stiffness of wall `w` (DOFs `dofs`) into its rows `view`, and (if
/// `geometric`) the initial-stress stiffness of unit share into the same rows of that one.
fn shell_stiffness(
    tube: &Tube,
    w: usize,
    dofs: &[f64],
    view: &mut RowBlocks<'_>,
    mut geometric: Option<&mut RowBlocks<'_>>,
) -> Result<(), PreconditionerError> {
    let wall = &tube.walls()[w];
    let ym = YOUNG_2D_EV_PER_A2 / (1.0 - POISSON * POISSON);
    let a_mat = [
        [ym, ym * POISSON, 0.0],
        [ym * POISSON, ym, 0.0],
        [0.0, 0.0, ym * 0.5 * (1.0 - POISSON)],
    ];
    let d = BENDING_RIGIDITY_EV;
    let d_mat = [
        [d, d * POISSON, 0.0],
        [d * POISSON, d, 0.0],
        [0.0, 0.0, d * 0.5 * (1.0 - POISSON)],
    ];
    for (e, el) in wall.elements().iter().enumerate() {
        let xe = wall.gather(e, dofs);
        // Element blocks summed over its quadrature points, then added once.
        let mut local = [[Mat3::zeros(); NODES]; NODES];
        // Initial-stress coefficients (times the 3 x 3 identity).
        let mut geo_local = geometric.as_ref().map(|_| [[0.0f64; NODES]; NODES]);
        for qp in wall.element_points(e) {
            let Some(geo) = point_kinematics(qp, &xe) else {
                return Err(PreconditionerError::Build(format!(
                    "degenerate surface on wall {w}, element {e}"
                )));
            };
            let [x1, x2] = geo.tangents;
            let nn = geo.normal * geo.normal.transpose();
            // Membrane rows m_i(k) (3-vectors), A m(k), and bending coefficients.
            let m: [[Vec3; 3]; NODES] = std::array::from_fn(|k| {
                let [g1, g2] = qp.grad[k];
                [x1 * g1, x2 * g2, x1 * g2 + x2 * g1]
            });
            let am: [[Vec3; 3]; NODES] = std::array::from_fn(|k| {
                std::array::from_fn(|i| {
                    m[k][0] * a_mat[i][0] + m[k][1] * a_mat[i][1] + m[k][2] * a_mat[i][2]
                })
            });
            let beta: [[f64; 3]; NODES] = std::array::from_fn(|k| {
                let [h11, h22, h12] = qp.hess[k];
                [h11, h22, 2.0 * h12]
            });
            let dbeta: [[f64; 3]; NODES] = std::array::from_fn(|k| {
                std::array::from_fn(|i| (0..3).map(|j| d_mat[i][j] * beta[k][j]).sum::<f64>())
            });
            let wq = qp.weight;
            if let Some(g) = geo_local.as_mut() {
                // S = A (C - I) / 2 (Voigt, engineering shear C_12).
                let e = [
                    0.5 * (x1.dot(&x1) - 1.0),
                    0.5 * (x2.dot(&x2) - 1.0),
                    x1.dot(&x2),
                ];
                let sv: [f64; 3] = std::array::from_fn(|i| {
                    a_mat[i][0] * e[0] + a_mat[i][1] * e[1] + a_mat[i][2] * e[2]
                });
                for (row, &[ga1, ga2]) in g.iter_mut().zip(&qp.grad) {
                    for (v, &[gb1, gb2]) in row.iter_mut().zip(&qp.grad) {
                        *v += wq
                            * (sv[0] * ga1 * gb1
                                + sv[1] * ga2 * gb2
                                + sv[2] * (ga1 * gb2 + ga2 * gb1));
                    }
                }
            }
            for a in 0..NODES {
                for b in 0..NODES {
                    let mut blk = nn * (wq * (0..3).map(|i| beta[a][i] * dbeta[b][i]).sum::<f64>());
                    for i in 0..3 {
                        blk += (m[a][i] * am[b][i].transpose()) * wq;
                    }
                    local[a][b] += blk;
                }
            }
        }
        for (row, &na) in local.iter().zip(&el.nodes) {
            for (blk, &nb) in row.iter().zip(&el.nodes) {
                view.add_block(node_of(tube, w, na), node_of(tube, w, nb), blk);
            }
        }
        if let (Some(g), Some(gl)) = (geometric.as_mut(), geo_local.as_ref()) {
            for (row, &na) in gl.iter().zip(&el.nodes) {
                for (&v, &nb) in row.iter().zip(&el.nodes) {
                    g.add_block(
                        node_of(tube, w, na),
                        node_of(tube, w, nb),
                        &(Mat3::identity() * v),
                    );
                }
            }
        }
    }
    Ok(())
}

/// Orthonormal rigid-body motions of the DOFs `x` (`nodes` control points, then possibly
/// a period vector): translations along x, y, z (the period unchanged) and rotations about
/// the three axes through the centroid (the period rotating too), by modified Gram-Schmidt.
fn rigid_modes(x: &[f64], nodes: usize) -> Vec<Vec<f64>> {
    let n = x.len();
    let mut centroid = [0.0; 3];
    for node in 0..nodes {
        for d in 0..3 {
            centroid[d] += x[3 * node + d] / nodes as f64;
        }
    }
    let mut modes: Vec<Vec<f64>> = Vec::with_capacity(6);
    for d in 0..3 {
        let mut t = vec![0.0; n];
        for node in 0..nodes {
            t[3 * node + d] = 1.0;
        }
        modes.push(t);
    }
    for axis in 0..3 {
        let (i, j) = ((axis + 1) % 3, (axis + 2) % 3);
        let mut r = vec![0.0; n];
        // e_axis x p: component i gets -p_j, component j gets p_i.
        for node in 0..nodes {
            let p = |d: usize| x[3 * node + d] - centroid[d];
            r[3 * node + i] = -p(j);
            r[3 * node + j] = p(i);
        }
        if n > 3 * nodes {
            let t = |d: usize| x[3 * nodes + d];
            r[3 * nodes + i] = -t(j);
            r[3 * nodes + j] = t(i);
        }
        modes.push(r);
    }
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(6);
    for mut v in modes {
        for q in &basis {
            let c: f64 = q.iter().zip(&v).map(|(a, b)| a * b).sum();
            for (vi, qi) in v.iter_mut().zip(q) {
                *vi -= c * qi;
            }
        }
        let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        if norm > 1e-9 * (n as f64).sqrt() {
            v.iter_mut().for_each(|a| *a /= norm);
            basis.push(v);
        }
    }
    basis
}

/// The band ordering of the free DOFs: sorted by their node's axial position (ties by
/// index: wall, then column). A tube is long and thin and its couplings reach three rows
/// along the axis, so this gives a band about three rows of every wall wide, whose fill
/// grows linearly with the length; AMD does better on short tubes (the cross-section is
/// then the long direction). Returns (forward, inverse): forward[new] = old.
fn axial_order(free: &[usize], axial: &[f64]) -> (Vec<usize>, Vec<usize>) {
    let mut fwd: Vec<usize> = (0..free.len()).collect();
    fwd.sort_by(|&a, &b| {
        axial[free[a] / 3]
            .total_cmp(&axial[free[b] / 3])
            .then(free[a].cmp(&free[b]))
    });
    let mut inv = vec![0usize; fwd.len()];
    for (new, &old) in fwd.iter().enumerate() {
        inv[old] = new;
    }
    (fwd, inv)
}

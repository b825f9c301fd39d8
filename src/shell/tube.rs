//! A multi-walled tube: coaxial walls with one global DOF vector, the intra-wall energy of
//! each wall and the homogenised vdW energy of the chosen wall pairs.
//!
//! Global DOF layout: the control points of wall 0, then wall 1, ... (3 per point), then, for
//! periodic tubes, ONE axial period vector T (3) shared by all walls: the walls of a periodic
//! cell must repeat together, or the vdW images would not be those of one crystal.
//!
//! The energy is a list of terms, each with its energy, gradient and share of the split
//! (PHYSICS.md section 6): the intra-wall energy of every wall (scaled by the wall's factor,
//! 1 unless sp2 vacancies weaken it), and the inter-wall [`PairTerm`]s a scene asks for: vdW
//! between the chosen wall pairs, bridges between the bridged ones. A term the scene does
//! not need is never built (no bridge pass without bridges, no vdW pass for pairs beyond
//! the cutoff). State that changes between minimisations (broken bridges) is updated by
//! [`Tube::update_terms`], never inside a line search.

use super::bridge::{BridgeError, BridgeGeometry, BridgeSettings, BridgeTerm};
use super::contact::{ContactForces, RollerSet};
use super::precond::ShellPreconditioner;
use super::vdw::{LennardJones, VdwError, VdwPair};
use super::vdw_local::{CylinderPotential, LocalVdwPair};
use super::wall::{
    compute_wall_energy, compute_wall_energy_gradient_into, AxialEnds, ShellError, Wall,
};
use crate::material::ShiftGuess;
use crate::math::Vec3;

/// Which wall pairs interact through vdW.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallPairs {
    /// Neighbouring walls only, (i, i + 1).
    Adjacent,
    /// Every pair i < j.
    All,
    /// No vdW.
    None,
}

impl WallPairs {
    pub fn pairs(&self, walls: usize) -> Vec<(usize, usize)> {
        match self {
            Self::Adjacent => (1..walls).map(|i| (i - 1, i)).collect(),
            Self::All => (0..walls)
                .flat_map(|i| (i + 1..walls).map(move |j| (i, j)))
                .collect(),
            Self::None => Vec::new(),
        }
    }
}

/// How the vdW energy between two walls is integrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VdwModel {
    /// The homogenised double integral over both walls ([`super::vdw`]): the reference.
    Exact,
    /// Each point against the facing wall as a sheet of that wall's reference curvature at
    /// the local gap, symmetrised ([`super::vdw_local`]): linear in the number of points.
    Local,
}

/// The vdW set-up of a tube.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VdwSettings {
    pub law: LennardJones,
    pub pairs: WallPairs,
    pub model: VdwModel,
    /// Gauss points per span [around, along] for the vdW sample points (exact model).
    pub quadrature: [usize; 2],
    /// If set, the exact model's Gauss points per span are chosen per wall so that they are
    /// at most this far apart (A) in each direction, whatever the span length; `quadrature`
    /// is then ignored.
    pub sample_spacing_a: Option<f64>,
    /// Pair-list skin (A).
    pub skin_a: f64,
}

/// The vdW term of one wall pair in the chosen model, with its state (one per wall pair:
/// the size difference of the variants does not matter).
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum VdwTerm {
    Exact(VdwPair),
    Local(LocalVdwPair),
}

impl VdwTerm {
    fn energy(&mut self, a: &Wall, da: &[f64], b: &Wall, db: &[f64]) -> Result<f64, VdwError> {
        match self {
            Self::Exact(p) => p.energy(a, da, b, db),
            Self::Local(p) => p.energy(a, da, b, db),
        }
    }
    fn energy_gradient_into(
        &mut self,
        a: &Wall,
        da: &[f64],
        b: &Wall,
        db: &[f64],
        ga: &mut [f64],
        gb: &mut [f64],
    ) -> Result<f64, VdwError> {
        match self {
            Self::Exact(p) => p.energy_gradient_into(a, da, b, db, ga, gb),
            Self::Local(p) => p.energy_gradient_into(a, da, b, db, ga, gb),
        }
    }
    /// Pair-list builds (exact model; 0 for the local one, which has no lists).
    pub fn builds(&self) -> usize {
        match self {
            Self::Exact(p) => p.builds(),
            Self::Local(_) => 0,
        }
    }
    /// Point pairs in the current list (exact) or projected points (local).
    pub fn pairs(&self) -> usize {
        match self {
            Self::Exact(p) => p.pairs(),
            Self::Local(p) => p.points(),
        }
    }
}

/// An energy term between two walls, with its mutable state (one per wall pair: the size
/// difference of the variants does not matter).
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum PairTerm {
    Vdw(VdwTerm),
    Bridge(BridgeTerm),
}

impl PairTerm {
    /// The share of the energy split this term adds to.
    fn share<'p>(&self, parts: &'p mut EnergyParts) -> &'p mut f64 {
        match self {
            Self::Vdw(_) => &mut parts.vdw_ev,
            Self::Bridge(_) => &mut parts.bridge_ev,
        }
    }
    fn energy(
        &mut self,
        (a, b): (usize, usize),
        wa: &Wall,
        da: &[f64],
        wb: &Wall,
        db: &[f64],
    ) -> Result<f64, TubeError> {
        match self {
            Self::Vdw(t) => {
                t.energy(wa, da, wb, db)
                    .map_err(|source| TubeError::Vdw { a, b, source })
            }
            Self::Bridge(t) => t
                .energy(wa, da, wb, db)
                .map_err(|source| TubeError::Bridge { a, b, source }),
        }
    }
    #[allow(clippy::too_many_arguments)]
    fn energy_gradient_into(
        &mut self,
        (a, b): (usize, usize),
        wa: &Wall,
        da: &[f64],
        wb: &Wall,
        db: &[f64],
        ga: &mut [f64],
        gb: &mut [f64],
    ) -> Result<f64, TubeError> {
        match self {
            Self::Vdw(t) => t
                .energy_gradient_into(wa, da, wb, db, ga, gb)
                .map_err(|source| TubeError::Vdw { a, b, source }),
            Self::Bridge(t) => t
                .energy_gradient_into(wa, da, wb, db, ga, gb)
                .map_err(|source| TubeError::Bridge { a, b, source }),
        }
    }
    /// Update the state that may change between minimisations; returns how many of the
    /// term's items changed (bridge points that broke).
    fn update(
        &mut self,
        (a, b): (usize, usize),
        wa: &Wall,
        da: &[f64],
        wb: &Wall,
        db: &[f64],
    ) -> Result<usize, TubeError> {
        match self {
            Self::Vdw(_) => Ok(0),
            Self::Bridge(t) => t
                .update(wa, da, wb, db)
                .map_err(|source| TubeError::Bridge { a, b, source }),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TubeError {
    #[error("a tube needs at least one wall")]
    NoWalls,
    #[error("wall {wall}: {what} differs from wall 0 ({detail}); all walls of a tube share it")]
    Mismatch {
        wall: usize,
        what: &'static str,
        detail: String,
    },
    #[error("the DOF vector has {got} entries, the tube has {expected}")]
    Length { expected: usize, got: usize },
    #[error("wall {wall}: {source}")]
    Wall {
        wall: usize,
        #[source]
        source: ShellError,
    },
    #[error("vdW between walls {a} and {b}: {source}")]
    Vdw {
        a: usize,
        b: usize,
        #[source]
        source: VdwError,
    },
    #[error("bridges between walls {a} and {b}: {source}")]
    Bridge {
        a: usize,
        b: usize,
        #[source]
        source: BridgeError,
    },
    #[error("bridge pair ({a}, {b}): {message}")]
    BridgePair { a: usize, b: usize, message: String },
}

/// The energy of a tube state, split by term (eV).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct EnergyParts {
    pub intrawall_ev: f64,
    pub vdw_ev: f64,
    pub bridge_ev: f64,
    /// Walls against rigid rollers ([`super::contact`]).
    pub contact_ev: f64,
}

impl EnergyParts {
    pub fn total(&self) -> f64 {
        self.intrawall_ev + self.vdw_ev + self.bridge_ev + self.contact_ev
    }
}

impl std::ops::Sub for EnergyParts {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self {
            intrawall_ev: self.intrawall_ev - o.intrawall_ev,
            vdw_ev: self.vdw_ev - o.vdw_ev,
            bridge_ev: self.bridge_ev - o.bridge_ev,
            contact_ev: self.contact_ev - o.contact_ev,
        }
    }
}

/// Energy-and-gradient evaluations of any tube in this process so far: read by progress
/// displays (a long relaxation reports nothing else until it ends).
static EVALUATIONS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// See [`EVALUATIONS`].
pub fn evaluation_count() -> usize {
    EVALUATIONS.load(std::sync::atomic::Ordering::Relaxed)
}

thread_local! {
    /// Evaluations attempted (failed ones included) from this thread: the stress suite runs
    /// one case per thread and charges each its own.
    static THREAD_EVALUATIONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// Energy-and-gradient evaluations attempted from this thread so far.
pub fn thread_evaluation_count() -> usize {
    THREAD_EVALUATIONS.with(std::cell::Cell::get)
}

/// The immutable discretisation of a tube.
#[derive(Debug, Clone)]
pub struct Tube {
    walls: Vec<Wall>,
    /// Offset of each wall's control points in the global DOF vector.
    offsets: Vec<usize>,
    period: Option<usize>,
    dof_count: usize,
    pairs: Vec<(usize, usize)>,
    vdw: Option<VdwSettings>,
    /// The curved-sheet kernels of the local vdW model, one per pair (built once: the
    /// tables take a fraction of a second each).
    kernels: Vec<std::sync::Arc<[CylinderPotential; 2]>>,
    /// The bridged pairs (inner, outer) with their fixed sampling, if the tube has bridges.
    bridges: Vec<((usize, usize), std::sync::Arc<BridgeGeometry>)>,
    bridge_settings: Option<BridgeSettings>,
    /// Intra-wall energy factor per wall (1 - 3 rho per sp2-bridged side, else 1): part of
    /// the wall's description, so that every fresh state sees it.
    wall_scales: Vec<f64>,
    /// Rigid rollers touching the walls, moved by the state's `body_load`.
    rollers: Option<std::sync::Arc<RollerSet>>,
}

impl Tube {
    pub fn new(walls: Vec<Wall>, vdw: Option<VdwSettings>) -> Result<Self, TubeError> {
        let first = walls.first().ok_or(TubeError::NoWalls)?;
        let (ends, length) = (first.mesh().ends, first.mesh().length_a);
        for (i, w) in walls.iter().enumerate() {
            if w.mesh().ends != ends {
                return Err(TubeError::Mismatch {
                    wall: i,
                    what: "the axial end treatment",
                    detail: format!("{:?} vs {:?}", w.mesh().ends, ends),
                });
            }
            if (w.mesh().length_a - length).abs() > 1e-12 * length {
                return Err(TubeError::Mismatch {
                    wall: i,
                    what: "the reference length",
                    detail: format!("{} A vs {} A", w.mesh().length_a, length),
                });
            }
        }
        let mut offsets = Vec::with_capacity(walls.len());
        let mut n = 0;
        for w in &walls {
            offsets.push(n);
            n += 3 * w.control_points();
        }
        let period = (ends == AxialEnds::Periodic).then_some(n);
        let dof_count = n + if period.is_some() { 3 } else { 0 };
        // Walls whose reference radii differ by more than the cutoff never interact (the
        // walls between them keep them apart): such pairs are not assembled at all.
        let radii: Vec<f64> = walls.iter().map(Wall::reference_radius).collect();
        let pairs = vdw.as_ref().map_or_else(Vec::new, |v| {
            v.pairs
                .pairs(walls.len())
                .into_iter()
                .filter(|&(a, b)| (radii[b] - radii[a]).abs() < v.law.r_cut)
                .collect()
        });
        let kernels = match &vdw {
            Some(v) if v.model == VdwModel::Local => pairs
                .iter()
                .map(|&(a, b)| {
                    LocalVdwPair::kernels(v.law, [radii[a], radii[b]])
                        .map(std::sync::Arc::new)
                        .map_err(|source| TubeError::Vdw { a, b, source })
                })
                .collect::<Result<_, _>>()?,
            _ => Vec::new(),
        };
        let wall_scales = vec![1.0; walls.len()];
        Ok(Self {
            walls,
            offsets,
            period,
            dof_count,
            pairs,
            vdw,
            kernels,
            bridges: Vec::new(),
            bridge_settings: None,
            wall_scales,
            rollers: None,
        })
    }

    /// The same tube touched by rigid rollers (their axes at the state's `body_load`).
    pub fn with_rollers(mut self, rollers: RollerSet) -> Self {
        self.rollers = Some(std::sync::Arc::new(rollers));
        self
    }

    pub fn rollers(&self) -> Option<&RollerSet> {
        self.rollers.as_deref()
    }

    /// The rollers' energy, forces and dE/d(body load) at `dofs` (`None` without rollers).
    pub fn contact(&self, dofs: &[f64], state: &TubeState) -> Option<ContactForces> {
        let set = self.rollers.as_ref()?;
        let locals = self.wall_locals(dofs);
        Some(set.evaluate(&self.walls, &locals, state.body_load, None))
    }

    /// The same tube with bridges: `settings.pairs` lists (inner, outer) wall indices, each
    /// outer wall the master of its pair. At zero density no bridge term is built, but an
    /// sp2 type still records its (trivial) wall factors.
    pub fn with_bridges(mut self, settings: BridgeSettings) -> Result<Self, TubeError> {
        let n = self.walls.len();
        for &(a, b) in &settings.pairs {
            if a >= n || b >= n || a == b {
                return Err(TubeError::BridgePair {
                    a,
                    b,
                    message: format!("the tube has walls 0..{n}; name two different walls"),
                });
            }
        }
        if settings.sites.is_some() && settings.pairs.len() != 1 {
            let (a, b) = settings.pairs.first().copied().unwrap_or((0, 0));
            return Err(TubeError::BridgePair {
                a,
                b,
                message: format!(
                    "bridge sites need exactly one bridged pair, the settings name {}",
                    settings.pairs.len()
                ),
            });
        }
        self.bridges = if settings.density > 0.0 || settings.sites.is_some() {
            settings
                .pairs
                .iter()
                .map(|&(a, b)| {
                    let (inner, outer) =
                        if self.walls[a].reference_radius() < self.walls[b].reference_radius() {
                            (a, b)
                        } else {
                            (b, a)
                        };
                    match &settings.sites {
                        Some(sites) => BridgeGeometry::at_sites(
                            settings.law,
                            &self.walls[inner],
                            &self.walls[outer],
                            sites,
                        ),
                        None => BridgeGeometry::new(
                            settings.law,
                            settings.density,
                            &self.walls[inner],
                            &self.walls[outer],
                            settings.quadrature,
                        ),
                    }
                    .map(|g| ((inner, outer), std::sync::Arc::new(g)))
                    .map_err(|source| TubeError::Bridge { a, b, source })
                })
                .collect::<Result<_, _>>()?
        } else {
            Vec::new()
        };
        self.wall_scales = settings.wall_scales(n);
        self.bridge_settings = Some(settings);
        Ok(self)
    }

    pub fn bridge_settings(&self) -> Option<&BridgeSettings> {
        self.bridge_settings.as_ref()
    }
    /// The bridged pairs (inner, outer) and their sampling.
    pub fn bridge_pairs(&self) -> &[((usize, usize), std::sync::Arc<BridgeGeometry>)] {
        &self.bridges
    }
    /// Intra-wall energy factor of each wall (see [`BridgeSettings::wall_scales`]).
    pub fn wall_scales(&self) -> &[f64] {
        &self.wall_scales
    }

    pub fn walls(&self) -> &[Wall] {
        &self.walls
    }
    pub fn dof_count(&self) -> usize {
        self.dof_count
    }
    /// Offset of wall `i`'s control points in the global DOF vector.
    pub fn offset(&self, i: usize) -> usize {
        self.offsets[i]
    }
    /// Offset of the shared period vector T (periodic tubes).
    pub fn period_offset(&self) -> Option<usize> {
        self.period
    }
    /// The interacting wall pairs (i < j): those of the scene's choice whose reference radii
    /// differ by less than the vdW cutoff.
    pub fn vdw_pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }
    pub fn vdw(&self) -> Option<&VdwSettings> {
        self.vdw.as_ref()
    }

    /// Global DOF index of coordinate `d` of control point (column `i`, row `j`) of `wall`.
    pub fn dof_index(&self, wall: usize, i: usize, j: usize, d: usize) -> usize {
        self.offsets[wall] + 3 * self.walls[wall].control_index(i, j) + d
    }

    /// Wall `i`'s own DOF vector (its control points, then T) cut from the global one.
    pub fn wall_dofs(&self, i: usize, dofs: &[f64]) -> Vec<f64> {
        let w = &self.walls[i];
        let o = self.offsets[i];
        let mut out = dofs[o..o + 3 * w.control_points()].to_vec();
        if let Some(t) = self.period {
            out.extend_from_slice(&dofs[t..t + 3]);
        }
        out
    }

    /// Add a wall's DOF gradient into the global one.
    fn add_wall_gradient(&self, i: usize, local: &[f64], grad: &mut [f64]) {
        let n = 3 * self.walls[i].control_points();
        let o = self.offsets[i];
        for (g, l) in grad[o..o + n].iter_mut().zip(&local[..n]) {
            *g += l;
        }
        if let Some(t) = self.period {
            for d in 0..3 {
                grad[t + d] += local[n + d];
            }
        }
    }

    /// The global DOFs of coaxial cylinders of the given radii (see [`Wall::cylinder`]), all
    /// with the same axial stretch.
    pub fn cylinders(&self, radii: &[f64], axial_stretch: f64) -> Vec<f64> {
        let mut dofs = vec![0.0; self.dof_count];
        for (i, (w, &r)) in self.walls.iter().zip(radii).enumerate() {
            let x = w.cylinder(r, axial_stretch);
            let n = 3 * w.control_points();
            dofs[self.offsets[i]..self.offsets[i] + n].copy_from_slice(&x[..n]);
            if let Some(t) = self.period {
                dofs[t..t + 3].copy_from_slice(&x[n..n + 3]);
            }
        }
        dofs
    }

    /// Fresh mutable state: warm-start shifts, empty pair lists, every bridge holding.
    pub fn state(&self) -> Result<TubeState, TubeError> {
        let vdw: Vec<VdwTerm> = match &self.vdw {
            None => Vec::new(),
            Some(v) => self
                .pairs
                .iter()
                .enumerate()
                .map(|(k, &(a, b))| {
                    match v.model {
                        VdwModel::Exact => VdwPair::new(v.law, v.skin_a).map(|p| {
                            VdwTerm::Exact(match v.sample_spacing_a {
                                Some(s) => p.with_sample_spacing(s),
                                None => p.with_quadrature(v.quadrature),
                            })
                        }),
                        VdwModel::Local => Ok(VdwTerm::Local(LocalVdwPair::with_kernels(
                            self.kernels[k].clone(),
                        ))),
                    }
                    .map_err(|source| TubeError::Vdw { a, b, source })
                })
                .collect::<Result<_, _>>()?,
        };
        let terms = self
            .pairs
            .iter()
            .zip(vdw)
            .map(|(&w, t)| (w, PairTerm::Vdw(t)))
            .chain(
                self.bridges
                    .iter()
                    .map(|(w, g)| (*w, PairTerm::Bridge(BridgeTerm::new(g.clone())))),
            )
            .collect();
        Ok(TubeState {
            eta: self.walls.iter().map(Wall::initial_shifts).collect(),
            terms,
            preconditioner: None,
            body_load: 0.0,
        })
    }

    fn check(&self, dofs: &[f64]) -> Result<(), TubeError> {
        if dofs.len() != self.dof_count {
            return Err(TubeError::Length {
                expected: self.dof_count,
                got: dofs.len(),
            });
        }
        Ok(())
    }

    /// The energy at `dofs`, split by term.
    pub fn energy(&self, dofs: &[f64], state: &mut TubeState) -> Result<EnergyParts, TubeError> {
        self.check(dofs)?;
        let locals = self.wall_locals(dofs);
        let mut parts = EnergyParts::default();
        for (i, w) in self.walls.iter().enumerate() {
            let e = compute_wall_energy(w, &locals[i], &mut state.eta[i])
                .map_err(|source| TubeError::Wall { wall: i, source })?;
            parts.intrawall_ev += self.wall_scales[i] * e;
        }
        for ((a, b), term) in &mut state.terms {
            let (a, b) = (*a, *b);
            let e = term.energy(
                (a, b),
                &self.walls[a],
                &locals[a],
                &self.walls[b],
                &locals[b],
            )?;
            *term.share(&mut parts) += e;
        }
        if let Some(set) = &self.rollers {
            parts.contact_ev = set
                .evaluate(&self.walls, &locals, state.body_load, None)
                .energy;
        }
        Ok(parts)
    }

    /// The energy at `dofs`, split by term; `grad` is OVERWRITTEN with the total gradient.
    pub fn energy_gradient(
        &self,
        dofs: &[f64],
        state: &mut TubeState,
        grad: &mut [f64],
    ) -> Result<EnergyParts, TubeError> {
        self.check(dofs)?;
        if grad.len() != self.dof_count {
            return Err(TubeError::Length {
                expected: self.dof_count,
                got: grad.len(),
            });
        }
        // Counted before the terms run: an evaluation that fails costs time too.
        THREAD_EVALUATIONS.with(|c| c.set(c.get() + 1));
        let locals = self.wall_locals(dofs);
        let mut wall_grads: Vec<Vec<f64>> = locals.iter().map(|x| vec![0.0; x.len()]).collect();
        let mut parts = EnergyParts::default();
        for (i, w) in self.walls.iter().enumerate() {
            let mut g = vec![0.0; locals[i].len()];
            let e = compute_wall_energy_gradient_into(w, &locals[i], &mut state.eta[i], &mut g)
                .map_err(|source| TubeError::Wall { wall: i, source })?;
            let s = self.wall_scales[i];
            parts.intrawall_ev += s * e;
            for (a, b) in wall_grads[i].iter_mut().zip(&g) {
                *a += s * b;
            }
        }
        for ((a, b), term) in &mut state.terms {
            let (a, b) = (*a, *b);
            let (ga, gb) = pair_mut(&mut wall_grads, a, b);
            let e = term.energy_gradient_into(
                (a, b),
                &self.walls[a],
                &locals[a],
                &self.walls[b],
                &locals[b],
                ga,
                gb,
            )?;
            *term.share(&mut parts) += e;
        }
        if let Some(set) = &self.rollers {
            parts.contact_ev = set
                .evaluate(&self.walls, &locals, state.body_load, Some(&mut wall_grads))
                .energy;
        }
        grad.fill(0.0);
        for (i, g) in wall_grads.iter().enumerate() {
            self.add_wall_gradient(i, g, grad);
        }
        EVALUATIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Ok(parts)
    }

    /// Update the state of the terms that change between minimisations (bridges longer than
    /// r_cut break, irreversibly) at the equilibrium `dofs`; returns how many items changed
    /// (0: the equilibrium stands; otherwise re-solve it with the new state).
    pub fn update_terms(&self, dofs: &[f64], state: &mut TubeState) -> Result<usize, TubeError> {
        self.check(dofs)?;
        let locals = self.wall_locals(dofs);
        let mut changed = 0;
        for ((a, b), term) in &mut state.terms {
            let (a, b) = (*a, *b);
            changed += term.update(
                (a, b),
                &self.walls[a],
                &locals[a],
                &self.walls[b],
                &locals[b],
            )?;
        }
        Ok(changed)
    }

    /// Every wall's own DOF vector ([`Tube::wall_dofs`]), once per evaluation.
    fn wall_locals(&self, dofs: &[f64]) -> Vec<Vec<f64>> {
        (0..self.walls.len())
            .map(|i| self.wall_dofs(i, dofs))
            .collect()
    }

    /// Mean distance of each wall's quadrature points from the z axis through the wall's
    /// point centroid (A).
    pub fn mean_radii(&self, dofs: &[f64]) -> Result<Vec<f64>, TubeError> {
        (0..self.walls.len())
            .map(|i| {
                let x = self.walls[i]
                    .positions(&self.wall_dofs(i, dofs))
                    .map_err(|source| TubeError::Wall { wall: i, source })?;
                Ok(radii_about_centroid(&x).iter().sum::<f64>() / x.len() as f64)
            })
            .collect()
    }
}

/// Distance of each point from the z-parallel axis through the points' centroid (A).
pub fn radii_about_centroid(points: &[Vec3]) -> Vec<f64> {
    let c = points.iter().fold(Vec3::zeros(), |a, p| a + p) / points.len() as f64;
    points
        .iter()
        .map(|p| ((p.x - c.x).powi(2) + (p.y - c.y).powi(2)).sqrt())
        .collect()
}

/// Two distinct elements of `v`, mutably, in the order asked.
fn pair_mut<T>(v: &mut [T], a: usize, b: usize) -> (&mut T, &mut T) {
    assert_ne!(a, b);
    if a < b {
        let (lo, hi) = v.split_at_mut(b);
        (&mut lo[a], &mut hi[0])
    } else {
        let (lo, hi) = v.split_at_mut(a);
        (&mut hi[0], &mut lo[b])
    }
}

/// The mutable companion of a [`Tube`]: per-wall shift warm starts and the state of each
/// inter-wall term (vdW pair lists, which bridges hold), with the walls it joins.
#[derive(Debug, Clone, Default)]
pub struct TubeState {
    pub eta: Vec<Vec<ShiftGuess>>,
    pub terms: Vec<((usize, usize), PairTerm)>,
    /// The factored preconditioner and the fixed-DOF mask it was built for: reused by later
    /// minimisations with the same mask until the load stepping drops it (it stops helping
    /// once the geometry has moved far from where it was built). Shared, never copied.
    pub preconditioner: Option<PreconditionerCache>,
    /// The load parameter that places the tube's rigid rollers ([`super::contact`]): set
    /// between minimisations by the load stepping, never inside one.
    pub body_load: f64,
}

/// The last factored preconditioner, the fixed-DOF mask it was built for, and whether it
/// still stands for the current geometry. A stale one is factored again at the new geometry
/// from its symbolic factorisation (ordering and pattern are those of the tube and the mask).
#[derive(Debug, Clone)]
pub struct PreconditionerCache {
    pub factor: std::sync::Arc<ShellPreconditioner>,
    pub mask: Vec<bool>,
    pub current: bool,
    /// The rollers' load it was built at (P holds their contact; a tube without rollers
    /// ignores it).
    pub body_load: f64,
}

impl TubeState {
    fn vdw_terms(&self) -> impl Iterator<Item = &VdwTerm> {
        self.terms.iter().filter_map(|(_, t)| match t {
            PairTerm::Vdw(v) => Some(v),
            PairTerm::Bridge(_) => None,
        })
    }
    /// The bridge terms with their (inner, outer) walls.
    pub fn bridge_terms(&self) -> impl Iterator<Item = (&(usize, usize), &BridgeTerm)> {
        self.terms.iter().filter_map(|(w, t)| match t {
            PairTerm::Bridge(b) => Some((w, b)),
            PairTerm::Vdw(_) => None,
        })
    }
    /// Pair-list builds so far, summed over the wall pairs.
    pub fn list_builds(&self) -> usize {
        self.vdw_terms().map(VdwTerm::builds).sum()
    }
    /// Pairs in the current lists.
    pub fn list_pairs(&self) -> usize {
        self.vdw_terms().map(VdwTerm::pairs).sum()
    }
    /// Mark the preconditioner as no longer matching the geometry: the next minimisation
    /// factors it again (from the same symbolic factorisation when the mask is the same).
    pub fn invalidate_preconditioner(&mut self) {
        if let Some(c) = &mut self.preconditioner {
            c.current = false;
        }
    }
    /// Bridges still holding, summed over the bridged pairs (0 without bridges).
    pub fn bridges_alive(&self) -> f64 {
        self.bridge_terms().map(|(_, b)| b.bridges_alive()).sum()
    }
    /// What a failed minimisation must not leave behind: the shift warm starts, which
    /// bridges hold, and the preconditioner (a handle; one rebuilt at a failed attempt's
    /// geometry is dropped). The vdW pair lists and projections are caches, checked against
    /// the geometry at every evaluation, and are not copied.
    pub fn snapshot(&self) -> StateSnapshot {
        StateSnapshot {
            preconditioner: self.preconditioner.clone(),
            eta: self.eta.clone(),
            alive: self
                .bridge_terms()
                .map(|(_, b)| b.alive().to_vec())
                .collect(),
        }
    }
    /// Return to `snapshot` (taken from this state).
    pub fn restore(&mut self, snapshot: &StateSnapshot) {
        self.preconditioner.clone_from(&snapshot.preconditioner);
        self.eta.clone_from(&snapshot.eta);
        let bridges = self.terms.iter_mut().filter_map(|(_, t)| match t {
            PairTerm::Bridge(b) => Some(b),
            PairTerm::Vdw(_) => None,
        });
        for (b, alive) in bridges.zip(&snapshot.alive) {
            b.restore_alive(alive);
        }
    }
}

/// See [`TubeState::snapshot`].
#[derive(Debug, Clone)]
pub struct StateSnapshot {
    preconditioner: Option<PreconditionerCache>,
    eta: Vec<Vec<ShiftGuess>>,
    alive: Vec<Vec<bool>>,
}

/// A tube with its state as a minimiser [`super::relax::Objective`]; the split of the last
/// evaluated energy is kept.
pub struct TubeObjective<'a> {
    pub tube: &'a Tube,
    pub state: TubeState,
    pub last: EnergyParts,
    pub evaluations: usize,
}

impl<'a> TubeObjective<'a> {
    pub fn new(tube: &'a Tube, state: TubeState) -> Self {
        Self {
            tube,
            state,
            last: EnergyParts::default(),
            evaluations: 0,
        }
    }
}

impl super::relax::Objective for TubeObjective<'_> {
    type Error = TubeError;
    fn dof_count(&self) -> usize {
        self.tube.dof_count()
    }
    fn energy_gradient(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, TubeError> {
        self.last = self.tube.energy_gradient(x, &mut self.state, grad)?;
        self.evaluations += 1;
        Ok(self.last.total())
    }
    fn drop_preconditioner(&mut self) {
        self.state.invalidate_preconditioner();
    }
    fn preconditioner(
        &mut self,
        x: &[f64],
        fixed: Option<&[bool]>,
        stress: f64,
    ) -> Option<Result<std::sync::Arc<dyn super::plbfgs::Precondition>, String>> {
        let mask = fixed.map_or_else(|| vec![false; x.len()], <[bool]>::to_vec);
        // With rollers, P holds their contact at one load: a factor built at another is stale.
        let same_load = |c: &PreconditionerCache| {
            self.tube.rollers().is_none() || c.body_load == self.state.body_load
        };
        let stale = match &self.state.preconditioner {
            Some(c) if c.mask == mask && c.current && same_load(c) => {
                return Some(Ok(c.factor.clone()));
            }
            // Another load or geometry, or other fixed DOFs (the pattern is kept, the
            // symbolic factorisation only for the same ones).
            Some(c) => Some(c.factor.clone()),
            None => None,
        };
        let built = match stale {
            Some(old) => old.rebuild(self.tube, x, fixed, stress, self.state.body_load),
            None => ShellPreconditioner::at_load(self.tube, x, fixed, stress, self.state.body_load),
        };
        Some(
            built
                .map(|p| {
                    let p = std::sync::Arc::new(p);
                    self.state.preconditioner = Some(PreconditionerCache {
                        factor: p.clone(),
                        mask,
                        current: true,
                        body_load: self.state.body_load,
                    });
                    p as std::sync::Arc<dyn super::plbfgs::Precondition>
                })
                .map_err(|e| e.to_string()),
        )
    }
}

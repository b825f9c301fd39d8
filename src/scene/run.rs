//! Running a scene: build the tube, relax it with free ends, seed the imperfection, step the
//! load, and summarise (rigidities against the exact tubes, critical load, timings). No
//! output files here: [`crate::output`] writes them from the returned [`SceneResult`].

use std::path::Path;
use std::time::Instant;

use super::audit::{AuditRun, AuditValue, VdwAudit};
use super::fits::{first_drop, initial_rigidity, two_segments, TwoSegments};
use super::{LoadingSpec, Scene, SceneError};
use crate::lattice::{Chirality, ReferenceLattice};
use crate::material::sheet::{relaxed_bond_length, Sheet};
use crate::material::tube::{axially_stretched_tube, helical_state, relax_tube, RelaxedTube};
use crate::material::EnergyDensity;
use crate::material::MaterialError;
use crate::math::Vec2;
use crate::morphology::{analyse, AxialWindow, Criteria, Morphology, Phase};
use crate::potential::Rebo;
use crate::shell::loading::{relax_free, step_load, LoadError, LoadRun, StepRecord};
use crate::shell::loads::{four_point_rollers, LoadKind};
use crate::shell::precond::BENDING_RIGIDITY_EV;
use crate::shell::{RelaxReport, Tube};
use crate::units::N_PER_M_PER_EV_PER_A2;

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The message carries the material error itself (not as a `source`, which would print
    /// it twice).
    #[error("material: {0}")]
    Material(MaterialError),
    #[error("initial relaxation: {0}")]
    Relax(LoadError),
    #[error("load stepping: {0}")]
    Load(LoadError),
    #[error("morphology: {0}")]
    Morphology(crate::shell::ShellError),
    #[error("vdW audit: {0}")]
    Audit(#[from] super::audit::AuditError),
    #[error("the initial free relaxation did not converge ({0}); loosen solver.relax_tolerance_ev_per_a or raise solver.max_iterations")]
    NotRelaxed(String),
}

impl From<MaterialError> for RunError {
    fn from(e: MaterialError) -> Self {
        Self::Material(e)
    }
}

/// What the caller is told while a scene runs.
pub enum Progress<'a> {
    Built {
        tube: &'a Tube,
    },
    Relaxed {
        report: &'a RelaxReport,
        seconds: f64,
    },
    Step {
        record: &'a StepRecord,
        dofs: &'a [f64],
        targets: usize,
        morphology: &'a Morphology,
        /// The state's audit ([`super::audit`]); `None` without one.
        audit: Option<AuditValue>,
    },
}

/// Per-wall reference numbers from the exact homogeneous tube.
#[derive(Debug, Clone, serde::Serialize)]
pub struct WallReference {
    pub chirality: [u32; 2],
    /// Relaxed radius of the exact isolated tube (A).
    pub radius_a: f64,
    pub axial_stretch: f64,
    /// Small-strain axial stiffness of the exact tube, d^2E/d(strain)^2 / L (eV/A).
    pub stiffness_ev_per_a: f64,
    /// 2 pi R Y_s t with the flat-sheet Y_s t (eV/A).
    pub flat_formula_ev_per_a: f64,
    /// Torsional rigidity GJ of the exact tube, d^2(E/L)/d(twist per length)^2 at fixed
    /// length (eV A; [`exact_tube_torsion`]).
    pub torsional_rigidity_ev_a: f64,
    /// 2 pi G_s t R^3, G_s t = Y_s t / (2 (1 + nu)) of the flat sheet (eV A).
    pub torsion_flat_formula_ev_a: f64,
    /// Bending rigidity EI of the wall as a thin ring: the exact tube's axial stiffness
    /// times R^2 / 2, plus pi R D for the wall's own bending (D the flat sheet's) (eV A).
    pub bending_rigidity_ev_a: f64,
    /// pi Y_s t R^3 of the flat sheet (eV A).
    pub bending_flat_formula_ev_a: f64,
}

impl WallReference {
    /// The exact-tube rigidity of this wall for a load of kind `kind`, and the flat-sheet
    /// formula's (PHYSICS.md section 7).
    pub fn rigidity(&self, kind: LoadKind) -> (f64, f64) {
        match kind {
            LoadKind::Compression => (self.stiffness_ev_per_a, self.flat_formula_ev_per_a),
            LoadKind::Torsion => (self.torsional_rigidity_ev_a, self.torsion_flat_formula_ev_a),
            LoadKind::Bending | LoadKind::FourPointBending => {
                (self.bending_rigidity_ev_a, self.bending_flat_formula_ev_a)
            }
        }
    }
}

/// Units of a summary's load, reaction and rigidity fields.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SummaryUnits {
    pub load: &'static str,
    pub reaction: &'static str,
    pub rigidity: &'static str,
}

/// Measured summary of a load-stepping run. Loads, reactions and rigidities are in the
/// units of the load kind ([`crate::shell::loads`], `units`): strain, eV/A and eV/A for
/// compression; rad/A, eV/rad and eV A for torsion; 1/A, eV/rad and eV A for bending.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub load_kind: LoadKind,
    pub units: SummaryUnits,
    /// dF/dlambda at zero load from a quadratic fit of the reaction over the loads up to
    /// [`initial_window`]; `None` without such steps.
    pub initial_rigidity: Option<f64>,
    /// The same against the middle-half load ([`StepRecord::mid_load`]): the rigidity of
    /// the tube itself, without the end zones.
    pub mid_rigidity: Option<f64>,
    /// Sum over the walls of the exact-tube rigidities ([`WallReference::rigidity`]).
    pub exact_rigidity: f64,
    /// The flat-sheet formula summed over the walls (PHYSICS.md section 7).
    pub flat_formula_rigidity: f64,
    /// Load of the last state before the first drop of the reaction by more than 5 %.
    pub buckling_load: Option<f64>,
    /// Pre- and post-buckling rigidities and the critical load from the continuous
    /// two-segment fit of the reaction ([`two_segments`], at least 10 % softening).
    pub rigidity_pre: Option<f64>,
    pub rigidity_post: Option<f64>,
    pub critical_load: Option<f64>,
    pub critical_reaction: Option<f64>,
    pub two_segment_fit: Option<TwoSegments>,
    /// The phase of every recorded state ([`crate::morphology`]: I uniform, II rippling,
    /// III Yoshimura), and the criteria used.
    pub phases: Vec<&'static str>,
    pub phase_criteria: Criteria,
    /// The first load at which the tube is no longer in phase I.
    pub first_rippled_load: Option<f64>,
    pub young_2d_n_per_m: f64,
    pub walls: Vec<WallReference>,
    pub relaxed_mean_radii_a: Vec<f64>,
    pub relaxed_length_a: f64,
    pub relax_seconds: f64,
    pub relax_iterations: u64,
    /// Mean wall time of one energy-and-gradient evaluation at the relaxed state (s).
    pub seconds_per_evaluation: f64,
    pub seconds_per_step: f64,
    pub total_seconds: f64,
    pub dofs: usize,
    pub intrawall_points: usize,
    /// Pairs in the vdW lists in use at the relaxed state (built within the skin).
    pub vdw_pairs: usize,
}

pub struct SceneResult {
    pub tube: Tube,
    pub a0: f64,
    pub relax: RelaxReport,
    pub relaxed_dofs: Vec<f64>,
    pub run: LoadRun,
    /// The morphology of every recorded state, in the order of `run.records`.
    pub morphology: Vec<Morphology>,
    /// The audit of every recorded state ([`super::audit`]), in the order of
    /// `run.records`, and its problems; `None` without an audit.
    pub audit: Option<AuditRun>,
    pub summary: Summary,
}

/// The exact tube's reference numbers for each wall.
pub fn wall_references(
    rebo: &Rebo,
    a0: f64,
    walls: &[[u32; 2]],
) -> Result<(f64, Vec<WallReference>), MaterialError> {
    let moduli = Sheet::with_bond_length(rebo.clone(), a0).moduli(true)?;
    let yt = moduli.young_2d_n_per_m;
    let yt_ev = yt / N_PER_M_PER_EV_PER_A2;
    let pi = std::f64::consts::PI;
    let gt_ev = yt_ev / (2.0 * (1.0 + moduli.poisson));
    let refs = walls
        .iter()
        .map(|&[n, m]| {
            let chir = Chirality::new(n, m);
            let t = relax_tube(rebo, a0, chir)?;
            let stiffness = exact_tube_stiffness(rebo, a0, chir, &t, EXACT_STIFFNESS_STEP)?;
            let r = t.radius_a;
            Ok(WallReference {
                chirality: [n, m],
                radius_a: r,
                axial_stretch: t.axial_stretch,
                stiffness_ev_per_a: stiffness,
                flat_formula_ev_per_a: 2.0 * pi * yt_ev * r,
                torsional_rigidity_ev_a: exact_tube_torsion(rebo, a0, chir, &t, EXACT_SHEAR_STEP)?,
                torsion_flat_formula_ev_a: 2.0 * pi * gt_ev * r.powi(3),
                bending_rigidity_ev_a: stiffness * r * r / 2.0 + pi * r * BENDING_RIGIDITY_EV,
                bending_flat_formula_ev_a: pi * yt_ev * r.powi(3),
            })
        })
        .collect::<Result<Vec<_>, MaterialError>>()?;
    Ok((yt, refs))
}

/// Strain step of the central difference in [`exact_tube_stiffness`]. From a step study
/// (`tests/exact_tube_step.rs`): the (5,5) tube's second difference is not O(h^2) clean, it
/// drifts by 0.17 % from h = 1e-3 to 5e-4 and by 0.02 % from 2.5e-4 to 1.25e-4, and halving
/// 1.25e-4 once more moves it by 9e-6 ((10,10): 1.2e-7). The step used before, 5e-4, put
/// the (5,5) value 1e-3 high.
pub const EXACT_STIFFNESS_STEP: f64 = 1.25e-4;

/// Small-strain axial stiffness of the exact (homogeneous, radius-relaxed) (n, m) tube,
/// d^2E/d(strain)^2 / L (eV/A), by a central difference of step `h` in strain about the
/// relaxed tube `t` ([`relax_tube`] of the same tube).
pub fn exact_tube_stiffness(
    rebo: &Rebo,
    a0: f64,
    chir: Chirality,
    t: &RelaxedTube,
    h: f64,
) -> Result<f64, MaterialError> {
    let lattice = ReferenceLattice::new(a0, chir);
    let e = |s: f64| {
        axially_stretched_tube(rebo, a0, chir, t.axial_stretch * (1.0 + s))
            .map(|t| t.energy_per_atom_ev)
    };
    let d2 = (e(h)? + e(-h)? - 2.0 * t.energy_per_atom_ev) / (h * h);
    // Atoms per deformed length: circumference / (area per atom * axial stretch).
    let atoms_per_a = lattice.circumference() / (lattice.area_per_atom() * t.axial_stretch);
    Ok(d2 * atoms_per_a)
}

/// Shear-strain step R h of the central difference in [`exact_tube_torsion`]. REBO-II's
/// angle spline is only C2 at 120 degrees, so the second difference carries an O(h) term:
/// on the (40,40) tube it moves by 1.7e-3 from R h = 1e-4 to 1e-3, and by less than 2e-4
/// from 1e-4 to 5e-5 (`tests/loads.rs`).
pub const EXACT_SHEAR_STEP: f64 = 1e-4;

pub fn exact_tube_torsion(
    rebo: &Rebo,
    a0: f64,
    chir: Chirality,
    t: &RelaxedTube,
    shear_step: f64,
) -> Result<f64, MaterialError> {
    let lattice = ReferenceLattice::new(a0, chir);
    let ed = EnergyDensity::new(rebo.clone(), lattice.clone());
    let (l1, l2) = (t.circumferential_stretch, t.axial_stretch);
    let h = shear_step / t.radius_a;
    let mut eta = Vec2::new(t.inner_shift_a[0], t.inner_shift_a[1]);
    // Energy per deformed length: W per reference area times |C_h| / l2.
    let mut e = |tau: f64| -> Result<f64, MaterialError> {
        let (c, k) = helical_state(l1, l2, tau, lattice.circumference());
        Ok(ed.evaluate(c, k, &mut eta)?.w * lattice.circumference() / l2)
    };
    let e0 = e(0.0)?;
    Ok((e(h)? + e(-h)? - 2.0 * e0) / (h * h))
}

/// The loads up to which [`Summary::initial_rigidity`] fits the reaction: 1 % strain in
/// compression (as the atomistic references); in torsion and bending the first 30 % of the
/// pre-buckling branch (up to the critical load of the two-segment fit, the whole path
/// without one), at least the first two steps. REBO-II's shear response stiffens at once
/// (its angle spline is only C2 at 120 degrees, so the energy carries a |gamma|^3 term):
/// on the 34 nm 10-wall tube the torque's increments grow by 37 % up to 1e-3 rad/A, and a
/// quadratic fit through the origin over the whole branch puts GJ 4.6 % high, over its
/// first 30 % 0.6 % high (against the exact tubes).
pub fn initial_window(kind: LoadKind, targets: &[f64], fit: Option<&TwoSegments>) -> f64 {
    match kind {
        LoadKind::Compression => 0.01,
        LoadKind::Torsion | LoadKind::Bending | LoadKind::FourPointBending => {
            let end = fit.map_or(targets.last().copied().unwrap_or(0.0), |f| f.critical_load);
            (0.3 * end).max(targets.get(1).copied().unwrap_or(0.0))
        }
    }
}

/// The walls of `tube` as coaxial cylinders at their exact-tube radii, with one common axial
/// stretch (the mean of the walls'): with each wall at its own relaxed length the ends start
/// misaligned and the free relaxation spends hundreds of iterations on the soft relative
/// sliding of the walls (DWCNT: 133 instead of 52 iterations; 10 walls: minutes).
pub fn reference_cylinders(tube: &Tube, walls: &[WallReference]) -> Vec<f64> {
    let radii: Vec<f64> = walls.iter().map(|w| w.radius_a).collect();
    let stretch = walls.iter().map(|w| w.axial_stretch).sum::<f64>() / walls.len() as f64;
    tube.cylinders(&radii, stretch)
}

/// Softening that [`two_segments`] must find for a critical load to be reported: the
/// post-buckling rigidity at most 90 % of the pre-buckling one.
pub const MIN_SOFTENING: f64 = 0.1;

/// Run `scene` (read from `path`, named in errors) with the potential `rebo`.
pub fn run_scene(
    scene: &Scene,
    path: &Path,
    rebo: &Rebo,
    observe: &mut dyn FnMut(Progress),
) -> Result<SceneResult, RunError> {
    let started = Instant::now();
    let a0 = relaxed_bond_length(rebo)?;
    let tube = scene.build(rebo, a0, path)?;
    observe(Progress::Built { tube: &tube });
    let (yt, walls) = wall_references(rebo, a0, &scene.walls)?;
    let mut dofs = reference_cylinders(&tube, &walls);
    let mut state = tube.state().map_err(|e| RunError::Relax(e.into()))?;
    let t0 = Instant::now();
    let relax = relax_free(&tube, &mut state, &mut dofs, &scene.relax_options())
        .map_err(RunError::Relax)?;
    let relax_seconds = t0.elapsed().as_secs_f64();
    observe(Progress::Relaxed {
        report: &relax,
        seconds: relax_seconds,
    });
    if relax.termination != crate::shell::Termination::Converged {
        return Err(RunError::NotRelaxed(format!(
            "{:?}, RMS gradient {:.2e} eV/A after {} iterations",
            relax.termination, relax.gradient_rms_ev_per_a, relax.iterations
        )));
    }
    let relaxed_mean_radii_a = tube
        .mean_radii(&dofs)
        .map_err(|e| RunError::Relax(e.into()))?;
    // Cost of one evaluation at the relaxed state, warm (pair lists built, shifts relaxed).
    let mut grad = vec![0.0; dofs.len()];
    let reps = 3;
    let t1 = Instant::now();
    for _ in 0..reps {
        tube.energy_gradient(&dofs, &mut state, &mut grad)
            .map_err(|e| RunError::Relax(e.into()))?;
    }
    let seconds_per_evaluation = t1.elapsed().as_secs_f64() / reps as f64;
    let vdw_pairs = state.list_pairs();
    let relaxed_dofs = dofs.clone();
    // The audit evaluates the relaxed state first: its energy is the audit's zero.
    let mut audit = VdwAudit::new(scene, path, rebo, a0, &dofs)?;
    // Four-point bending: the rollers are laid around the relaxed tube.
    let tube = match &scene.loading {
        LoadingSpec::FourPointBending {
            support_span_a,
            load_span_a,
            roller: [n, m],
            ..
        } => {
            let lattice = ReferenceLattice::new(a0, Chirality::new(*n, *m));
            let law = tube.vdw().map(|v| v.law).unwrap_or_default();
            let rollers = four_point_rollers(
                &tube,
                &dofs,
                *support_span_a,
                *load_span_a,
                lattice.circumference() / std::f64::consts::TAU,
                lattice.area_per_atom(),
                law,
            )
            .map_err(|e| RunError::Load(e.into()))?;
            tube.with_rollers(rollers)
        }
        _ => tube,
    };

    let loads = scene.loads();
    let targets = loads.len();
    let criteria = Criteria::default();
    let mut morphology = Vec::with_capacity(targets + 1);
    let kind = scene.loading.kind();
    // Four-point bending: the central span between the loading rollers (the part in
    // constant moment, without the rollers' dents), as for the curvature.
    let window = match &scene.loading {
        LoadingSpec::FourPointBending { load_span_a, .. } => {
            AxialWindow::Middle(0.8 * load_span_a / scene.length_a)
        }
        _ => AxialWindow::WithoutEnds(scene.boundary.clamped_rows),
    };
    let run = step_load(
        &tube,
        state,
        dofs,
        kind,
        scene.boundary.clamped_rows,
        &loads,
        &scene.step_options(),
        &mut |record, dofs| {
            let m = analyse(
                &tube,
                dofs,
                scene.output.samples_per_span,
                window,
                &criteria,
            );
            let audit = audit.as_mut().map(|a| a.evaluate(dofs, record.load));
            if let Ok(m) = &m {
                observe(Progress::Step {
                    record,
                    dofs,
                    targets,
                    morphology: m,
                    audit,
                });
            }
            morphology.push(m);
        },
    )
    .map_err(RunError::Load)?;
    let morphology = morphology
        .into_iter()
        .collect::<Result<Vec<Morphology>, _>>()
        .map_err(RunError::Morphology)?;
    let audit = audit.map(VdwAudit::finish);
    let steps = &run.records[1..];
    let seconds_per_step = if steps.is_empty() {
        0.0
    } else {
        steps.iter().map(|r| r.wall_time_s).sum::<f64>() / steps.len() as f64
    };
    // Four-point bending fits against the measured curvature of the central span.
    let records: Vec<StepRecord> = if kind.fits_mid_load() {
        run.records
            .iter()
            .map(|r| StepRecord {
                load: r.mid_load,
                ..r.clone()
            })
            .collect()
    } else {
        run.records.clone()
    };
    let fit_loads: Vec<f64> = records[1..].iter().map(|r| r.load).collect();
    let fit = two_segments(&records, MIN_SOFTENING);
    let window = initial_window(kind, &fit_loads, fit.as_ref());
    let summary = Summary {
        load_kind: kind,
        units: SummaryUnits {
            load: kind.load_label(),
            reaction: kind.reaction_unit(),
            rigidity: kind.rigidity_unit(),
        },
        initial_rigidity: initial_rigidity(&records, window, |r| r.load),
        mid_rigidity: initial_rigidity(&records, window, |r| r.mid_load),
        exact_rigidity: walls.iter().map(|w| w.rigidity(kind).0).sum(),
        flat_formula_rigidity: walls.iter().map(|w| w.rigidity(kind).1).sum(),
        buckling_load: first_drop(&records),
        rigidity_pre: fit.map(|f| f.rigidity_pre),
        rigidity_post: fit.map(|f| f.rigidity_post),
        critical_load: fit.map(|f| f.critical_load),
        critical_reaction: fit.map(|f| f.critical_reaction),
        two_segment_fit: fit,
        phases: morphology.iter().map(|m| m.phase.roman()).collect(),
        phase_criteria: criteria,
        first_rippled_load: records
            .iter()
            .zip(&morphology)
            .find(|(r, m)| r.converged && m.phase != Phase::Uniform)
            .map(|(r, _)| r.load),
        young_2d_n_per_m: yt,
        walls,
        relaxed_mean_radii_a,
        relaxed_length_a: run.length_a,
        relax_seconds,
        relax_iterations: relax.iterations,
        seconds_per_evaluation,
        seconds_per_step,
        total_seconds: started.elapsed().as_secs_f64(),
        dofs: tube.dof_count(),
        intrawall_points: tube.walls().iter().map(|w| w.points().len()).sum(),
        vdw_pairs,
    };
    Ok(SceneResult {
        tube,
        a0,
        relax,
        relaxed_dofs,
        run,
        morphology,
        audit,
        summary,
    })
}

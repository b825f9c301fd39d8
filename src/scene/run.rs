//! Running a scene: build the tube, relax it with free ends, seed the imperfection, step the
//! load, and summarise (pre-buckling stiffness, buckling strain, timings). No output files
//! here: [`crate::output`] writes them from the returned [`SceneResult`].

use std::path::Path;
use std::time::Instant;

use super::{LoadingSpec, Scene, SceneError};
use crate::lattice::{Chirality, ReferenceLattice};
use crate::material::sheet::{relaxed_bond_length, Sheet};
use crate::material::tube::{axially_stretched_tube, relax_tube, RelaxedTube};
use crate::material::MaterialError;
use crate::potential::Rebo;
use crate::shell::loading::{compress, relax_free, CompressionRun, LoadError, StepRecord};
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
}

/// Measured summary of a compression run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    /// dF/d(strain) at zero strain from a quadratic fit of the reaction over strains <= 1 %
    /// (eV/A); `None` with fewer than two such steps.
    pub initial_stiffness_ev_per_a: Option<f64>,
    /// The same with the strain of the middle half ([`StepRecord::mid_strain`]): the
    /// stiffness of the tube itself, without the end zones.
    pub mid_stiffness_ev_per_a: Option<f64>,
    /// Sum over the walls of the exact tube stiffness (eV/A).
    pub exact_stiffness_ev_per_a: f64,
    /// 2 pi Y_s t sum R_i (PHYSICS.md section 7) (eV/A).
    pub flat_formula_ev_per_a: f64,
    /// Strain of the last state before the first drop of the reaction by more than 5 %.
    pub buckling_strain: Option<f64>,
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
    pub run: CompressionRun,
    pub summary: Summary,
}

/// The exact tube's reference numbers for each wall.
pub fn wall_references(
    rebo: &Rebo,
    a0: f64,
    walls: &[[u32; 2]],
) -> Result<(f64, Vec<WallReference>), MaterialError> {
    let yt = Sheet::with_bond_length(rebo.clone(), a0)
        .moduli(true)?
        .young_2d_n_per_m;
    let yt_ev = yt / N_PER_M_PER_EV_PER_A2;
    let refs = walls
        .iter()
        .map(|&[n, m]| {
            let chir = Chirality::new(n, m);
            let t = relax_tube(rebo, a0, chir)?;
            Ok(WallReference {
                chirality: [n, m],
                radius_a: t.radius_a,
                axial_stretch: t.axial_stretch,
                stiffness_ev_per_a: exact_tube_stiffness(rebo, a0, chir, &t, EXACT_STIFFNESS_STEP)?,
                flat_formula_ev_per_a: 2.0 * std::f64::consts::PI * yt_ev * t.radius_a,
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

/// dF/d(strain) at 0 by least squares F = k e + b e^2 over the states with
/// 0 < load <= e_max, the strain e taken from `strain` (the load, or the mid-section strain).
pub fn initial_stiffness(
    records: &[StepRecord],
    e_max: f64,
    strain: fn(&StepRecord) -> f64,
) -> Option<f64> {
    let pts: Vec<(f64, f64)> = records
        .iter()
        .filter(|r| {
            r.load > 0.0 && r.load <= e_max * (1.0 + 1e-12) && r.converged && strain(r).is_finite()
        })
        .map(|r| (strain(r), r.reaction_ev_per_a))
        .collect();
    match pts.len() {
        0 => None,
        1 => Some(pts[0].1 / pts[0].0),
        _ => {
            let (mut s22, mut s23, mut s33, mut s2f, mut s3f) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for (e, f) in pts {
                s22 += e * e;
                s23 += e * e * e;
                s33 += e * e * e * e;
                s2f += e * f;
                s3f += e * e * f;
            }
            let det = s22 * s33 - s23 * s23;
            Some((s2f * s33 - s3f * s23) / det)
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

/// Strain of the last state before the reaction first drops by more than 5 % (converged
/// states only).
pub fn buckling_strain(records: &[StepRecord]) -> Option<f64> {
    let converged: Vec<&StepRecord> = records.iter().filter(|r| r.converged).collect();
    converged
        .windows(2)
        .find(|w| {
            w[0].reaction_ev_per_a > 0.0 && w[1].reaction_ev_per_a < 0.95 * w[0].reaction_ev_per_a
        })
        .map(|w| w[0].load)
}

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

    let strains = scene.strains();
    let targets = strains.len();
    let run = match &scene.loading {
        LoadingSpec::Compression { .. } => compress(
            &tube,
            state,
            dofs,
            scene.boundary.clamped_rows,
            &strains,
            &scene.step_options(),
            &mut |record, dofs| {
                observe(Progress::Step {
                    record,
                    dofs,
                    targets,
                })
            },
        )
        .map_err(RunError::Load)?,
    };
    let steps = &run.records[1..];
    let seconds_per_step = if steps.is_empty() {
        0.0
    } else {
        steps.iter().map(|r| r.wall_time_s).sum::<f64>() / steps.len() as f64
    };
    let summary = Summary {
        initial_stiffness_ev_per_a: initial_stiffness(&run.records, 0.01, |r| r.load),
        mid_stiffness_ev_per_a: initial_stiffness(&run.records, 0.01, |r| r.mid_strain),
        exact_stiffness_ev_per_a: walls.iter().map(|w| w.stiffness_ev_per_a).sum(),
        flat_formula_ev_per_a: walls.iter().map(|w| w.flat_formula_ev_per_a).sum(),
        buckling_strain: buckling_strain(&run.records),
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
        summary,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shell::{EnergyParts, Termination};

    fn record(load: f64, reaction: f64, converged: bool) -> StepRecord {
        StepRecord {
            step: 0,
            target_step: 0,
            load,
            energy: EnergyParts::default(),
            reaction_ev_per_a: reaction,
            reaction_bottom_ev_per_a: reaction,
            mid_strain: load,
            iterations: 0,
            evaluations: 0,
            restarts: 0,
            converged,
            termination: if converged {
                Termination::Converged
            } else {
                Termination::MaxIterations
            },
            gradient_rms_ev_per_a: 0.0,
            halvings: 0,
            wall_time_s: 0.0,
            preconditioner_s: 0.0,
            bridges_alive: 0.0,
            resolves: 0,
        }
    }

    #[test]
    fn buckling_strain_ignores_unconverged_states() {
        // A failed run's unconverged last record with a low reaction is no buckling.
        let failed = [
            record(0.0, 0.0, true),
            record(0.01, 10.0, true),
            record(0.02, 20.0, true),
            record(0.03, 5.0, false),
        ];
        assert_eq!(buckling_strain(&failed), None);
        // An unconverged state between two converged ones is skipped, not compared.
        let skipped = [
            record(0.01, 10.0, true),
            record(0.02, 1.0, false),
            record(0.03, 30.0, true),
            record(0.04, 12.0, true),
        ];
        assert_eq!(buckling_strain(&skipped), Some(0.03));
    }
}

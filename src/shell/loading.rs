//! Load stepping: axial compression of an open tube by its clamped end rows.
//!
//! Boundary conditions act on the end rows of the discretisation (PHYSICS.md section 4):
//! the first and last `rows` control rows of every wall are held (all three coordinates; two
//! rows fix position and slope, i.e. a clamped edge). The bottom rows stay where the
//! free-ended relaxation left them; the top rows of all walls move together along -z by
//! Delta = strain L0, L0 the relaxed grip-to-grip extent (lowest bottom edge row to highest
//! top edge row over the walls, as the atomistic reference's max z - min z; a rigid grip).
//!
//! Each step starts from the previous equilibrium mapped affinely to the new length (a
//! predictor that leaves only the non-affine part to the minimiser) and is minimised by
//! [`minimize`]. A step that does not converge is retried from the last equilibrium with half
//! the strain increment (kept until the scene step's target is reached), down to
//! 1 / 2^max_halvings of the scene step; a failure at that size stops the run.
//!
//! After a converged minimisation the terms whose state changes between solves are updated
//! (bridges longer than r_cut break, irreversibly) and the step is re-solved from that
//! equilibrium until nothing changes ([`solve_with_updates`]).
//!
//! Reported per step: the energy split (relative to the relaxed unloaded state), the axial
//! reaction F = -sum over the top clamped rows of dE/dz (eV/A, positive in compression,
//! = dE/dDelta), iterations, evaluations and the termination reason.

use std::time::Instant;

use super::relax::{minimize, RelaxOptions, RelaxReport, Termination};
use super::tube::{EnergyParts, Tube, TubeError, TubeObjective, TubeState};
use super::wall::AxialEnds;

#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error(transparent)]
    Tube(#[from] TubeError),
    #[error(transparent)]
    Relax(#[from] super::relax::RelaxError),
    #[error("compression needs open walls (axial ends \"Open\"); this tube is periodic")]
    NotOpen,
    #[error("clamping {rows} rows at each end leaves no free row on wall {wall} ({total} rows); use fewer clamped rows or more axial spans")]
    TooFewRows {
        wall: usize,
        rows: usize,
        total: usize,
    },
    #[error("clamped rows must be at least 1")]
    NoClamp,
}

/// Options of a load-stepping run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepOptions {
    pub relax: RelaxOptions,
    /// Halvings of the strain increment allowed for one scene step.
    pub max_halvings: usize,
    /// Seeded imperfection added at the start of every step.
    pub imperfection: Option<Imperfection>,
    /// A step that needs more L-BFGS iterations than this drops the preconditioner, which
    /// the next step rebuilds at its own start (a preconditioned step before buckling takes
    /// 5-8 iterations).
    #[serde(default = "default_refresh")]
    pub refresh_preconditioner_after: u64,
    /// How a step's start is predicted from the accepted states before it.
    #[serde(default)]
    pub predictor: Predictor,
}

fn default_refresh() -> u64 {
    20
}

/// The start of a load step's minimisation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Predictor {
    /// The last equilibrium mapped affinely to the new strain ([`Compression::predict`]).
    #[default]
    Affine,
    /// The secant through the last two equilibria, x_n + f (x_n - x_{n-1}) with f the ratio
    /// of the increments, which carries on the growth of a buckle; kept only if its energy is
    /// below the affine start's (one more evaluation per step), so that a step after a snap
    /// to another branch does not extrapolate the jump.
    Secant,
}

impl Default for StepOptions {
    fn default() -> Self {
        Self {
            relax: RelaxOptions::default(),
            max_halvings: 4,
            imperfection: None,
            refresh_preconditioner_after: default_refresh(),
            predictor: Predictor::Affine,
        }
    }
}

/// One accepted (or, for the last one of a failed run, attempted) equilibrium.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StepRecord {
    /// Running index of recorded states, 0 = the relaxed unloaded tube.
    pub step: usize,
    /// The scene step this state belongs to (halved sub-steps share the target).
    pub target_step: usize,
    /// Axial strain Delta / L0 (compression positive).
    pub load: f64,
    /// Energy split relative to the relaxed unloaded state (eV).
    pub energy: EnergyParts,
    /// Axial reaction on the moving grip (eV/A, positive in compression).
    pub reaction_ev_per_a: f64,
    /// Axial reaction on the fixed grip (eV/A, positive in compression): equal to the
    /// moving grip's at an equilibrium, up to the residual forces on the free DOFs.
    pub reaction_bottom_ev_per_a: f64,
    /// Compressive strain of the middle half of the tube (between the control rows at a
    /// quarter and three quarters of the length, averaged over the walls): an extensometer
    /// that the end zones (clamped rows, boundary layers) do not reach.
    pub mid_strain: f64,
    pub iterations: u64,
    /// Energy-and-gradient passes spent on this state: its minimisation, the predictor's
    /// and the measurement's, and those of the failed attempts (halvings) before it.
    pub evaluations: usize,
    pub restarts: usize,
    pub converged: bool,
    pub termination: Termination,
    pub gradient_rms_ev_per_a: f64,
    /// Halvings of the increment that led to this state.
    pub halvings: usize,
    pub wall_time_s: f64,
    /// Of which assembling and factoring the preconditioner (s).
    pub preconditioner_s: f64,
    /// Bridges still holding at this state (0 without bridges).
    pub bridges_alive: f64,
    /// Re-solves of this state after bridges broke.
    pub resolves: usize,
}

/// The clamp of a compression run: masks and the reference grip positions.
#[derive(Debug, Clone)]
pub struct Compression {
    /// Rows held at each end.
    pub rows: usize,
    fixed: Vec<bool>,
    /// Global z DOF indices of the top clamped rows, and their relaxed values.
    top_z: Vec<usize>,
    top_ref: Vec<f64>,
    /// Global z DOF indices of the bottom clamped rows.
    bottom_z: Vec<usize>,
    /// z of the lowest bottom edge row and the relaxed length L0, from it to the highest top
    /// edge row over the walls (A).
    z_bottom: f64,
    length: f64,
    /// Global z DOF indices of the quarter and three-quarter rows of every wall, and their
    /// mean distance at the relaxed state.
    quarter_rows: [Vec<usize>; 2],
    mid_length: f64,
}

impl Compression {
    /// Clamp `rows` end rows of every wall of `tube` at the relaxed state `dofs`.
    pub fn new(tube: &Tube, dofs: &[f64], rows: usize) -> Result<Self, LoadError> {
        if rows == 0 {
            return Err(LoadError::NoClamp);
        }
        let mut fixed = vec![false; tube.dof_count()];
        let mut top_z = Vec::new();
        let mut bottom_z = Vec::new();
        for (w, wall) in tube.walls().iter().enumerate() {
            if wall.mesh().ends != AxialEnds::Open {
                return Err(LoadError::NotOpen);
            }
            let total = wall.rows();
            if 2 * rows >= total {
                return Err(LoadError::TooFewRows {
                    wall: w,
                    rows,
                    total,
                });
            }
            for j in (0..rows).chain(total - rows..total) {
                for i in 0..wall.mesh().columns {
                    for d in 0..3 {
                        fixed[tube.dof_index(w, i, j, d)] = true;
                    }
                    if j >= total - rows {
                        top_z.push(tube.dof_index(w, i, j, 2));
                    } else {
                        bottom_z.push(tube.dof_index(w, i, j, 2));
                    }
                }
            }
        }
        // L0 is the grip-to-grip extent of the tube, as in the atomistic reference (max z -
        // min z of all atoms): from the lowest bottom edge row to the highest top edge row
        // over the walls (each edge row's mean z), not the length of one wall (the walls of
        // a relaxed tube end up to a few tenths of an A apart).
        let edge = |w: usize, top: bool| -> f64 {
            let wall = &tube.walls()[w];
            let j = if top { wall.rows() - 1 } else { 0 };
            let idx: Vec<usize> = (0..wall.mesh().columns)
                .map(|i| tube.dof_index(w, i, j, 2))
                .collect();
            mean_at(&idx, dofs)
        };
        let walls = tube.walls().len();
        let z_bottom = (0..walls)
            .map(|w| edge(w, false))
            .fold(f64::INFINITY, f64::min);
        let z_top = (0..walls)
            .map(|w| edge(w, true))
            .fold(f64::NEG_INFINITY, f64::max);
        let length = z_top - z_bottom;
        let top_ref = top_z.iter().map(|&i| dofs[i]).collect();
        let quarter = |f: f64| -> Vec<usize> {
            tube.walls()
                .iter()
                .enumerate()
                .flat_map(|(w, wall)| {
                    let j = ((wall.rows() - 1) as f64 * f).round() as usize;
                    (0..wall.mesh().columns).map(move |i| tube.dof_index(w, i, j, 2))
                })
                .collect()
        };
        let quarter_rows = [quarter(0.25), quarter(0.75)];
        // The middle half must lie between the clamps; on very short meshes it does not.
        let free_quarters = quarter_rows.iter().flatten().all(|&k| !fixed[k]);
        let mid_length = if free_quarters {
            mean_at(&quarter_rows[1], dofs) - mean_at(&quarter_rows[0], dofs)
        } else {
            f64::NAN
        };
        Ok(Self {
            quarter_rows,
            mid_length,
            rows,
            fixed,
            top_z,
            bottom_z,
            top_ref,
            z_bottom,
            length,
        })
    }

    pub fn fixed(&self) -> &[bool] {
        &self.fixed
    }
    /// Relaxed grip-to-grip extent L0 over the walls (A).
    pub fn length_a(&self) -> f64 {
        self.length
    }

    /// Map `dofs` (at strain `from`) to strain `to`: the free z are scaled about the bottom
    /// edge by (1 - to) / (1 - from), the top grip is translated rigidly to its relaxed
    /// position minus `to` L0, the bottom grip stays.
    pub fn predict(&self, dofs: &mut [f64], from: f64, to: f64) {
        let f = (1.0 - to) / (1.0 - from);
        for (k, z) in dofs.iter_mut().enumerate().skip(2).step_by(3) {
            if !self.fixed[k] {
                *z = self.z_bottom + (*z - self.z_bottom) * f;
            }
        }
        self.place_grips(dofs, to);
    }

    /// Compressive strain of the middle half (see [`StepRecord::mid_strain`]); NaN when the
    /// quarter rows are clamped (fewer than about 9 control rows).
    pub fn mid_strain(&self, dofs: &[f64]) -> f64 {
        1.0 - (mean_at(&self.quarter_rows[1], dofs) - mean_at(&self.quarter_rows[0], dofs))
            / self.mid_length
    }

    /// Hold the grips at strain `to`: the top rows at their relaxed positions minus `to` L0
    /// (the bottom rows are never moved).
    pub fn place_grips(&self, dofs: &mut [f64], to: f64) {
        for (&i, &z) in self.top_z.iter().zip(&self.top_ref) {
            dofs[i] = z - to * self.length;
        }
    }

    /// Axial reaction F = -sum dE/dz over the top clamped rows (eV/A).
    pub fn reaction(&self, grad: &[f64]) -> f64 {
        -self.top_z.iter().map(|&i| grad[i]).sum::<f64>()
    }

    /// The same at the bottom grip, +sum dE/dz over the bottom clamped rows (eV/A, positive
    /// in compression): at an equilibrium it balances [`Self::reaction`] up to the residual
    /// forces on the free DOFs (the energy is invariant under axial translation).
    pub fn reaction_bottom(&self, grad: &[f64]) -> f64 {
        self.bottom_z.iter().map(|&i| grad[i]).sum::<f64>()
    }
}

/// Mean of `x` over the indices `idx`.
fn mean_at(idx: &[usize], x: &[f64]) -> f64 {
    idx.iter().map(|&i| x[i]).sum::<f64>() / idx.len() as f64
}

/// Re-solves allowed for one equilibrium whose term state keeps changing (bridges breaking
/// in a cascade); beyond it the step counts as not converged (and is retried smaller).
pub const MAX_RESOLVES: usize = 50;

/// Minimise, then update the state that changes between minimisations (bridges longer
/// than r_cut break) and re-solve from the equilibrium until nothing changes. Returns the
/// last report (iterations, evaluations and preconditioner time summed over the solves;
/// `Other("...")` if the state still changed after [`MAX_RESOLVES`] re-solves) and the
/// number of re-solves.
pub fn solve_with_updates(
    obj: &mut TubeObjective,
    dofs: &mut [f64],
    fixed: Option<&[bool]>,
    options: &RelaxOptions,
) -> Result<(RelaxReport, usize), LoadError> {
    let mut report = minimize(obj, dofs, fixed, options)?;
    let mut resolves = 0;
    while report.termination == Termination::Converged {
        let changed = obj.tube.update_terms(dofs, &mut obj.state)?;
        if changed == 0 {
            break;
        }
        if resolves == MAX_RESOLVES {
            report.termination = Termination::Other(format!(
                "the term state still changed ({changed} bridge points broke) after {MAX_RESOLVES} re-solves"
            ));
            break;
        }
        resolves += 1;
        let next = minimize(obj, dofs, fixed, options)?;
        report = RelaxReport {
            iterations: report.iterations + next.iterations,
            restarts: report.restarts + next.restarts,
            evaluations: report.evaluations + next.evaluations,
            preconditioner_seconds: report.preconditioner_seconds + next.preconditioner_seconds,
            preconditioner_rebuilds: report.preconditioner_rebuilds + next.preconditioner_rebuilds,
            ..next
        };
    }
    Ok((report, resolves))
}

/// Relax a tube without constraints (free ends or periodic cell), re-solved while bridges
/// break; returns the report.
pub fn relax_free(
    tube: &Tube,
    state: &mut TubeState,
    dofs: &mut [f64],
    options: &RelaxOptions,
) -> Result<RelaxReport, LoadError> {
    let mut obj = TubeObjective::new(tube, std::mem::take(state));
    let outcome = solve_with_updates(&mut obj, dofs, None, options);
    *state = obj.state;
    Ok(outcome?.0)
}

/// Deterministic pseudo-random numbers (splitmix64), uniform in [-1, 1).
pub struct SplitMix(u64);

impl SplitMix {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next_symmetric(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// The shape of a seeded imperfection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImperfectionShape {
    /// Every control point moved radially by amplitude * xi, xi uniform in [-1, 1): seeds
    /// every mode (shell buckling, rippling).
    Random,
    /// The first clamped-clamped Euler mode: every control point moved along x by
    /// amplitude * (1 - cos(2 pi s)) / 2, s = row / (rows - 1): seeds global buckling.
    Euler,
}

/// A seeded imperfection, added to the start of every load step's minimisation (after the
/// predictor, free DOFs only). A stable equilibrium removes it again; past a bifurcation it
/// lets the minimiser leave the unstable symmetric branch, which an exactly symmetric start
/// would follow (the gradient along the unstable mode stays zero). `seed` + step index make
/// the random pattern of each step; the same seed gives the same run.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Imperfection {
    pub amplitude_a: f64,
    pub shape: ImperfectionShape,
    pub seed: u64,
}

/// Add `imp` to `dofs` (skipping `fixed` DOFs); `step` varies the random pattern.
pub fn seed_imperfection(
    tube: &Tube,
    dofs: &mut [f64],
    imp: &Imperfection,
    fixed: Option<&[bool]>,
    step: u64,
) {
    let mut rng = SplitMix::new(imp.seed.wrapping_mul(0x9E37_79B9).wrapping_add(step));
    let free = |k: usize| fixed.is_none_or(|f| !f[k]);
    for (w, wall) in tube.walls().iter().enumerate() {
        let rows = wall.rows();
        for j in 0..rows {
            for i in 0..wall.mesh().columns {
                let k = tube.dof_index(w, i, j, 0);
                match imp.shape {
                    ImperfectionShape::Random => {
                        let (x, y) = (dofs[k], dofs[k + 1]);
                        let r = (x * x + y * y).sqrt();
                        let a = imp.amplitude_a * rng.next_symmetric();
                        if r > 0.0 && free(k) && free(k + 1) {
                            dofs[k] += a * x / r;
                            dofs[k + 1] += a * y / r;
                        }
                    }
                    ImperfectionShape::Euler => {
                        let s = j as f64 / (rows - 1).max(1) as f64;
                        if free(k) {
                            dofs[k] += imp.amplitude_a
                                * 0.5
                                * (1.0 - (2.0 * std::f64::consts::PI * s).cos());
                        }
                    }
                }
            }
        }
    }
}

/// Evaluate the energy split and the reactions (top, bottom) at an equilibrium.
fn measure(
    tube: &Tube,
    state: &mut TubeState,
    dofs: &[f64],
    clamp: &Compression,
) -> Result<(EnergyParts, [f64; 2]), LoadError> {
    let mut grad = vec![0.0; dofs.len()];
    let parts = tube.energy_gradient(dofs, state, &mut grad)?;
    Ok((parts, [clamp.reaction(&grad), clamp.reaction_bottom(&grad)]))
}

/// What a compression run returns: the records, and whether it completed every scene step.
#[derive(Debug, Clone)]
pub struct CompressionRun {
    pub records: Vec<StepRecord>,
    pub reference: EnergyParts,
    pub length_a: f64,
    /// `None` if every scene step was reached; otherwise why the run stopped.
    pub stopped: Option<String>,
}

/// Compress `tube` from the relaxed state `dofs` through the target strains `strains`
/// (increasing, > 0), clamping `rows` end rows, with the optional seeded imperfection of
/// `options` at every step. `observe` is called after every recorded
/// state with the record and the DOFs (for morphology output and progress).
pub fn compress(
    tube: &Tube,
    mut state: TubeState,
    mut dofs: Vec<f64>,
    rows: usize,
    strains: &[f64],
    options: &StepOptions,
    observe: &mut dyn FnMut(&StepRecord, &[f64]),
) -> Result<CompressionRun, LoadError> {
    let clamp = Compression::new(tube, &dofs, rows)?;
    let (reference, [reaction0, bottom0]) = measure(tube, &mut state, &dofs, &clamp)?;
    let mut records = Vec::with_capacity(strains.len() + 1);
    let first = StepRecord {
        step: 0,
        target_step: 0,
        load: 0.0,
        energy: EnergyParts::default(),
        reaction_ev_per_a: reaction0,
        reaction_bottom_ev_per_a: bottom0,
        mid_strain: 0.0,
        iterations: 0,
        evaluations: 1,
        restarts: 0,
        converged: true,
        termination: Termination::Converged,
        gradient_rms_ev_per_a: 0.0,
        halvings: 0,
        wall_time_s: 0.0,
        preconditioner_s: 0.0,
        bridges_alive: state.bridges_alive(),
        resolves: 0,
    };
    observe(&first, &dofs);
    records.push(first);
    let mut strain = 0.0;
    // The accepted state before `dofs`, with its strain (for the secant predictor).
    let mut previous: Option<(f64, Vec<f64>)> = None;
    let mut stopped = None;
    'targets: for (t, &target) in strains.iter().enumerate() {
        // The increment is halved on each failure and then kept until the target is
        // reached: at most 2^max_halvings sub-steps per scene step, never a creeping
        // sequence of ever smaller ones.
        let full = target - strain;
        let mut halvings = 0;
        // Evaluations of the failed attempts, charged to the state that follows them.
        let mut spent = 0;
        while strain < target {
            let increment = full / f64::powi(2.0, halvings as i32);
            let next = if target - (strain + increment) <= 1e-9 * full {
                target
            } else {
                strain + increment
            };
            let start = Instant::now();
            let mut trial = dofs.clone();
            clamp.predict(&mut trial, strain, next);
            let mut predictor_evaluations = 0;
            if let (Predictor::Secant, Some((s_prev, x_prev))) = (options.predictor, &previous) {
                let f = (next - strain) / (strain - s_prev);
                let mut secant: Vec<f64> = dofs
                    .iter()
                    .zip(x_prev)
                    .map(|(x, p)| x + f * (x - p))
                    .collect();
                clamp.place_grips(&mut secant, next);
                let affine_energy = tube.energy(&trial, &mut state);
                let secant_energy = tube.energy(&secant, &mut state);
                predictor_evaluations = 2;
                if let (Ok(a), Ok(b)) = (affine_energy, secant_energy) {
                    if b.total() < a.total() {
                        trial = secant;
                    }
                }
            }
            if let Some(imp) = &options.imperfection {
                seed_imperfection(
                    tube,
                    &mut trial,
                    imp,
                    Some(clamp.fixed()),
                    (records.len() * 64 + halvings) as u64,
                );
            }
            // The attempt works on the state itself; a failed one is undone from a snapshot
            // of the shifts and bridges (the pair lists are caches and are not copied).
            let snapshot = state.snapshot();
            let mut obj = TubeObjective::new(tube, std::mem::take(&mut state));
            let outcome =
                solve_with_updates(&mut obj, &mut trial, Some(clamp.fixed()), &options.relax);
            state = obj.state;
            let evaluations = obj.evaluations + predictor_evaluations;
            let converged =
                matches!(&outcome, Ok((r, _)) if r.termination == Termination::Converged);
            if !converged && halvings < options.max_halvings {
                state.restore(&snapshot);
                spent += evaluations;
                halvings += 1;
                continue;
            }
            let (report, resolves) = match outcome {
                Ok(r) => r,
                Err(e) => {
                    stopped = Some(format!(
                        "step {} (strain {next:.5}): {e} after {halvings} halvings",
                        t + 1
                    ));
                    break 'targets;
                }
            };
            let (parts, [reaction, bottom]) = measure(tube, &mut state, &trial, &clamp)?;
            let record = StepRecord {
                step: records.len(),
                target_step: t + 1,
                load: next,
                energy: parts - reference,
                reaction_ev_per_a: reaction,
                reaction_bottom_ev_per_a: bottom,
                mid_strain: clamp.mid_strain(&trial),
                iterations: report.iterations,
                evaluations: spent + evaluations + 1,
                restarts: report.restarts,
                converged,
                termination: report.termination.clone(),
                gradient_rms_ev_per_a: report.gradient_rms_ev_per_a,
                halvings,
                wall_time_s: start.elapsed().as_secs_f64(),
                preconditioner_s: report.preconditioner_seconds,
                bridges_alive: state.bridges_alive(),
                resolves,
            };
            observe(&record, &trial);
            records.push(record);
            if !converged {
                stopped = Some(format!(
                    "step {} (strain {next:.5}) did not converge after {halvings} halvings: {:?}",
                    t + 1,
                    report.termination
                ));
                break 'targets;
            }
            previous = Some((strain, std::mem::replace(&mut dofs, trial)));
            spent = 0;
            // A preconditioner that let a step take many iterations no longer matches the
            // geometry (buckling, large rotations): build a fresh one for the next step.
            if report.iterations > options.refresh_preconditioner_after {
                state.invalidate_preconditioner();
            }
            strain = next;
        }
    }
    Ok(CompressionRun {
        records,
        reference,
        length_a: clamp.length_a(),
        stopped,
    })
}

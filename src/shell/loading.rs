//! Load stepping: one stepper for every load of [`super::loads`] (compression, torsion,
//! bending), which says which DOFs are held and how the grips move.
//!
//! Each step starts from the previous equilibrium mapped affinely to the new load
//! ([`Load::predict`], a predictor that leaves only the non-affine part to the minimiser) and
//! is minimised by [`minimize`]. A step that does not converge is retried from the last
//! equilibrium with half the load increment (kept until the scene step's target is
//! reached), down to 1 / 2^max_halvings of the scene step; a failure at that size stops the
//! run.
//!
//! After a converged minimisation the terms whose state changes between solves are updated
//! (bridges longer than r_cut break, irreversibly) and the step is re-solved from that
//! equilibrium until nothing changes ([`solve_with_updates`]).
//!
//! Reported per step: the energy split (relative to the relaxed unloaded state), the
//! generalised force on the grips ([`Load::reaction`]: axial force in eV/A, torque or moment
//! in eV/rad), iterations, evaluations and the termination reason.

use std::time::Instant;

use super::loads::{GripError, Load, LoadKind};
use super::relax::{minimize, RelaxOptions, RelaxReport, Termination};
use super::tube::{EnergyParts, Tube, TubeError, TubeObjective, TubeState};

#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error(transparent)]
    Tube(#[from] TubeError),
    #[error(transparent)]
    Relax(#[from] super::relax::RelaxError),
    #[error(transparent)]
    Grip(#[from] GripError),
}

/// Options of a load-stepping run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepOptions {
    pub relax: RelaxOptions,
    /// Halvings of the load increment allowed for one scene step.
    pub max_halvings: usize,
    /// Seeded imperfection added at the start of every step.
    pub imperfection: Option<Imperfection>,
    /// A step that needs more L-BFGS iterations than this drops the preconditioner, which
    /// the next step rebuilds at its own start (a preconditioned compression step before
    /// buckling takes 2-11 iterations, README).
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
    /// The last equilibrium mapped affinely to the new load ([`Load::predict`]).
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
    /// The load parameter ([`super::loads`]): axial strain Delta / L0 (compression
    /// positive), twist per length (rad/A) or curvature (1/A).
    pub load: f64,
    /// Energy split relative to the relaxed unloaded state (eV).
    pub energy: EnergyParts,
    /// Generalised force on the grips ([`Load::reaction`]): axial force (eV/A, positive in
    /// compression), torque or bending moment (eV/rad).
    pub reaction: f64,
    /// The same measured at the bottom grip ([`Load::reaction_bottom`]): equal to
    /// `reaction` at an equilibrium, up to the residual forces on the free DOFs.
    pub reaction_bottom: f64,
    /// The load measured on the middle half of the tube ([`Load::mid_load`]): an
    /// extensometer that the end zones (clamped rows, boundary layers) do not reach.
    pub mid_load: f64,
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
    /// Steps along a mode of negative curvature in its minimisation ([`RelaxOptions::escape`]).
    pub escapes: usize,
    /// The lowest value of P^-1 H of the last such search (NaN if none ran; negative:
    /// unstable; with `escape.at_convergence` that of this equilibrium).
    pub lowest_curvature: f64,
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
            escapes: report.escapes + next.escapes,
            lowest_curvature: next.lowest_curvature.or(report.lowest_curvature),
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

/// Evaluate the energy split and the reactions (all grips, bottom grip) at an equilibrium
/// at load `lambda`.
fn measure(
    tube: &Tube,
    state: &mut TubeState,
    dofs: &[f64],
    load: &Load,
    lambda: f64,
) -> Result<(EnergyParts, [f64; 2]), LoadError> {
    let mut grad = vec![0.0; dofs.len()];
    state.body_load = lambda;
    let parts = tube.energy_gradient(dofs, state, &mut grad)?;
    let contact = tube.contact(dofs, state);
    Ok((parts, load.reactions(&grad, lambda, contact.as_ref())))
}

/// What a load-stepping run returns: the records, and whether it completed every scene
/// step.
#[derive(Debug, Clone)]
pub struct LoadRun {
    pub kind: LoadKind,
    pub records: Vec<StepRecord>,
    pub reference: EnergyParts,
    pub length_a: f64,
    /// `None` if every scene step was reached; otherwise why the run stopped.
    pub stopped: Option<String>,
}

/// Step `tube` from the relaxed state `dofs` through the target loads `targets`
/// (increasing, > 0) of a load of kind `kind` holding `rows` end rows, with the optional
/// seeded imperfection of `options` at every step. `observe` is called after every
/// recorded state with the record and the DOFs (for morphology output and progress).
#[allow(clippy::too_many_arguments)]
pub fn step_load(
    tube: &Tube,
    mut state: TubeState,
    mut dofs: Vec<f64>,
    kind: LoadKind,
    rows: usize,
    targets: &[f64],
    options: &StepOptions,
    observe: &mut dyn FnMut(&StepRecord, &[f64]),
) -> Result<LoadRun, LoadError> {
    let load = Load::new(kind, tube, &dofs, rows)?;
    let (reference, [reaction0, bottom0]) = measure(tube, &mut state, &dofs, &load, 0.0)?;
    let mut records = Vec::with_capacity(targets.len() + 1);
    let first = StepRecord {
        step: 0,
        target_step: 0,
        load: 0.0,
        energy: EnergyParts::default(),
        reaction: reaction0,
        reaction_bottom: bottom0,
        mid_load: 0.0,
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
        escapes: 0,
        lowest_curvature: f64::NAN,
    };
    observe(&first, &dofs);
    records.push(first);
    let mut lambda = 0.0;
    // The accepted state before `dofs`, with its load (for the secant predictor).
    let mut previous: Option<(f64, Vec<f64>)> = None;
    let mut stopped = None;
    'targets: for (t, &target) in targets.iter().enumerate() {
        // The increment is halved on each failure and then kept until the target is
        // reached: at most 2^max_halvings sub-steps per scene step, never a creeping
        // sequence of ever smaller ones.
        let full = target - lambda;
        let mut halvings = 0;
        // Evaluations of the failed attempts, charged to the state that follows them.
        let mut spent = 0;
        while lambda < target {
            let increment = full / f64::powi(2.0, halvings as i32);
            let next = if target - (lambda + increment) <= 1e-9 * full {
                target
            } else {
                lambda + increment
            };
            let start = Instant::now();
            // The rigid rollers (if any) stand at the trial load for the whole attempt.
            state.body_load = next;
            let mut trial = dofs.clone();
            load.predict(&mut trial, lambda, next);
            let mut predictor_evaluations = 0;
            if let (Predictor::Secant, Some((l_prev, x_prev))) = (options.predictor, &previous) {
                let f = (next - lambda) / (lambda - l_prev);
                let mut secant: Vec<f64> = dofs
                    .iter()
                    .zip(x_prev)
                    .map(|(x, p)| x + f * (x - p))
                    .collect();
                load.place_grips(&mut secant, next);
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
                    Some(load.fixed()),
                    (records.len() * 64 + halvings) as u64,
                );
            }
            // The attempt works on the state itself; a failed one is undone from a snapshot
            // of the shifts and bridges (the pair lists are caches and are not copied).
            let snapshot = state.snapshot();
            let mut obj = TubeObjective::new(tube, std::mem::take(&mut state));
            let outcome =
                solve_with_updates(&mut obj, &mut trial, Some(load.fixed()), &options.relax);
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
                        "step {} (load {next:.5e}): {e} after {halvings} halvings",
                        t + 1
                    ));
                    break 'targets;
                }
            };
            let (parts, [reaction, bottom]) = measure(tube, &mut state, &trial, &load, next)?;
            let record = StepRecord {
                step: records.len(),
                target_step: t + 1,
                load: next,
                energy: parts - reference,
                reaction,
                reaction_bottom: bottom,
                mid_load: load.mid_load(&trial),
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
                escapes: report.escapes,
                lowest_curvature: report.lowest_curvature.unwrap_or(f64::NAN),
            };
            observe(&record, &trial);
            records.push(record);
            if !converged {
                stopped = Some(format!(
                    "step {} (load {next:.5e}) did not converge after {halvings} halvings: {:?}",
                    t + 1,
                    report.termination
                ));
                break 'targets;
            }
            previous = Some((lambda, std::mem::replace(&mut dofs, trial)));
            spent = 0;
            // A preconditioner that let a step take many iterations no longer matches the
            // geometry (buckling, large rotations): build a fresh one for the next step.
            if report.iterations > options.refresh_preconditioner_after {
                state.invalidate_preconditioner();
            }
            lambda = next;
        }
    }
    Ok(LoadRun {
        kind,
        records,
        reference,
        length_a: load.length_a(),
        stopped,
    })
}

//! The stress suite (`cntqc stress`, `make stress`): seeded, randomised solves over the
//! whole scene path, each classified by how it ended.
//!
//! Every case ([`cases`]) is a small scene (one to three walls, 12-40 A) plus an action:
//! relax from a perturbed start, compress, hold the ends twisted, stretched or with the
//! inner wall slid (bridges break), relax a near-degenerate mesh, or parse a malformed
//! scene. A case must end in one of the typed outcomes of [`Outcome`]; the suite counts
//! the ones that do not (a panic, a non-finite number in a result, a run over the time
//! bound, an accepted malformed scene, an error without a message) as unexplained. A
//! watchdog ends the process, naming the case, if a case runs far past the bound (a hang).
//!
//! Replay: case `I` of seed `S` is generated from (S, I) alone: `cntqc stress --seed S
//! --only I`.

pub mod cases;
pub mod mutate;

use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::material::sheet::relaxed_bond_length;
use crate::potential::{default_rebo_path, Cutoff, Rebo};
use crate::scene::audit::VdwAudit;
use crate::scene::run::{reference_cylinders, wall_references, WallReference};
use crate::scene::{Scene, SceneError};
use crate::shell::loading::{relax_free, solve_with_updates, step_load, LoadError};
use crate::shell::loads::{Load, LoadKind};
use crate::shell::relax::RelaxError;
use crate::shell::{RelaxReport, Termination, Tube, TubeObjective};
pub use cases::{case, Action, Case, Family};

/// How a case ended. All but [`Outcome::Unexplained`] are explained terminations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Every minimisation of the case converged (every load step reached).
    Converged,
    /// A minimisation hit its iteration cap.
    MaxIterations,
    /// The line search could not make progress (argmin's message kept).
    LineSearchFailed,
    /// A load step did not converge after the allowed halvings; the run stopped there with
    /// its message.
    StepFailed,
    /// The state left the model's domain (an element, a bridge or the lattice energy
    /// refused it, with its message): a trial step into it is an error, not a number.
    OutsideDomain,
    /// The scene was refused at load or build with a message naming the file and field.
    Rejected,
    /// None of the above: a panic, NaN or infinity in a result, over the time bound per
    /// evaluation, an accepted malformed scene, or an error without a message.
    Unexplained,
}

impl Outcome {
    pub const ALL: [Outcome; 7] = [
        Self::Converged,
        Self::MaxIterations,
        Self::LineSearchFailed,
        Self::StepFailed,
        Self::OutsideDomain,
        Self::Rejected,
        Self::Unexplained,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Self::Converged => "converged",
            Self::MaxIterations => "max_iterations",
            Self::LineSearchFailed => "line_search_failed",
            Self::StepFailed => "step_failed",
            Self::OutsideDomain => "outside_domain",
            Self::Rejected => "rejected",
            Self::Unexplained => "unexplained",
        }
    }
}

/// The result of one case.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CaseRecord {
    pub index: usize,
    pub family: Family,
    pub outcome: Outcome,
    /// The termination's message (argmin's, the model's, the scene check's).
    pub detail: String,
    pub seconds: f64,
    pub dofs: usize,
    /// Energy-and-gradient evaluations of the case (all of them, counted on its thread).
    pub evaluations: usize,
    pub iterations: u64,
    /// Bridge quadrature points that broke (0 without bridges).
    pub bridges_broken: f64,
}

/// Time a case may take besides its evaluations: parsing, building the tube (the local vdW
/// kernels of a pair take about 0.3 s), the preconditioner's factorisations (s).
pub const SET_UP_ALLOWANCE_S: f64 = 5.0;

/// Suite settings.
#[derive(Debug, Clone)]
pub struct SuiteOptions {
    pub seed: u64,
    /// Cases 0..cases, or exactly these.
    pub cases: usize,
    pub only: Option<Vec<usize>>,
    /// A case whose wall time per energy-and-gradient evaluation exceeds this (s, per 1,000
    /// DOFs beyond the first 1,000), after [`SET_UP_ALLOWANCE_S`], is unexplained: the
    /// iteration caps bound the evaluations, so this bounds the time (a loop inside an
    /// evaluation that does not end shows here, or at the watchdog).
    pub seconds_per_evaluation_bound: f64,
    /// A case running this long ends the process with its replay command (a hang).
    pub hang_s: f64,
}

impl Default for SuiteOptions {
    fn default() -> Self {
        Self {
            seed: 2026,
            cases: 1250,
            only: None,
            seconds_per_evaluation_bound: 0.25,
            hang_s: 900.0,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum StressError {
    #[error("stress suite: setting up REBO-II and the exact tubes: {0}")]
    Potential(String),
}

/// The exact-tube references of a wall list under a cutoff.
type ReferenceCache = HashMap<(Cutoff, Vec<[u32; 2]>), Arc<Vec<WallReference>>>;

/// Potentials and exact-tube references shared by all cases (built once).
struct Shared {
    rebo: HashMap<Cutoff, (Rebo, f64)>,
    references: Mutex<ReferenceCache>,
}

impl Shared {
    fn new() -> Result<Self, StressError> {
        let path = default_rebo_path().map_err(|e| StressError::Potential(e.to_string()))?;
        let mut rebo = HashMap::new();
        for cutoff in [Cutoff::MtbG2, Cutoff::Stock] {
            let r = Rebo::load(&path, cutoff).map_err(|e| StressError::Potential(e.to_string()))?;
            let a0 = relaxed_bond_length(&r).map_err(|e| StressError::Potential(e.to_string()))?;
            rebo.insert(cutoff, (r, a0));
        }
        let shared = Self {
            rebo,
            references: Mutex::new(HashMap::new()),
        };
        // The exact-tube references of the generated tubes, computed once up front so that
        // no case's time includes them.
        for walls in cases::WALL_SETS {
            for cutoff in [Cutoff::MtbG2, Cutoff::Stock] {
                shared
                    .references(cutoff, walls)
                    .map_err(StressError::Potential)?;
            }
        }
        Ok(shared)
    }

    fn references(
        &self,
        cutoff: Cutoff,
        walls: &[[u32; 2]],
    ) -> Result<Arc<Vec<WallReference>>, String> {
        let key = (cutoff, walls.to_vec());
        if let Some(r) = self.references.lock().expect("not poisoned").get(&key) {
            return Ok(r.clone());
        }
        let (rebo, a0) = &self.rebo[&cutoff];
        let (_, refs) = wall_references(rebo, *a0, walls).map_err(|e| e.to_string())?;
        let refs = Arc::new(refs);
        self.references
            .lock()
            .expect("not poisoned")
            .insert(key, refs.clone());
        Ok(refs)
    }
}

/// Run the suite; `progress` is called after every case with (done, total, record).
pub fn run_suite(
    options: &SuiteOptions,
    progress: &(dyn Fn(usize, usize, &CaseRecord) + Sync),
) -> Result<Vec<CaseRecord>, StressError> {
    let shared = Shared::new()?;
    let indices: Vec<usize> = match &options.only {
        Some(v) => v.clone(),
        None => (0..options.cases).collect(),
    };
    let running: Arc<Mutex<HashMap<usize, Instant>>> = Arc::default();
    let finished = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let watchdog = {
        let running = running.clone();
        let finished = finished.clone();
        let (seed, hang) = (options.seed, options.hang_s);
        std::thread::spawn(move || {
            while !finished.load(std::sync::atomic::Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(200));
                let stuck = running
                    .lock()
                    .expect("not poisoned")
                    .iter()
                    .find(|(_, t)| t.elapsed().as_secs_f64() > hang)
                    .map(|(&i, _)| i);
                if let Some(i) = stuck {
                    eprintln!(
                        "stress: case {i} has run for more than {hang} s (a hang); replay: cntqc stress --seed {seed} --only {i}"
                    );
                    std::process::exit(3);
                }
            }
        })
    };
    let done = std::sync::atomic::AtomicUsize::new(0);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let total = indices.len();
    let workers = rayon::current_num_threads();
    // One case per worker thread, each inside its own one-thread rayon pool: the small tubes
    // gain little from threads inside an evaluation, and with a shared pool a case waiting
    // on its own parallel loop could steal and run another case, whose time would then be
    // counted as its own.
    let records: Mutex<Vec<CaseRecord>> = Mutex::new(Vec::with_capacity(total));
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(1)
                    .build()
                    .expect("a one-thread pool");
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&i) = indices.get(k) else { break };
                    running
                        .lock()
                        .expect("not poisoned")
                        .insert(i, Instant::now());
                    let record = pool.install(|| {
                        run_case(
                            &shared,
                            &case(options.seed, i),
                            options.seconds_per_evaluation_bound,
                        )
                    });
                    running.lock().expect("not poisoned").remove(&i);
                    let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                    progress(n, total, &record);
                    records.lock().expect("not poisoned").push(record);
                }
            });
        }
    });
    let mut records = records.into_inner().expect("not poisoned");
    records.sort_by_key(|r| r.index);
    finished.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = watchdog.join();
    Ok(records)
}

/// Run one case, catching panics, and classify it.
pub fn run_case_alone(c: &Case) -> Result<CaseRecord, StressError> {
    Ok(run_case(
        &Shared::new()?,
        c,
        SuiteOptions::default().seconds_per_evaluation_bound,
    ))
}

fn run_case(shared: &Shared, c: &Case, seconds_per_evaluation_bound: f64) -> CaseRecord {
    let start = Instant::now();
    let mut record = CaseRecord {
        index: c.index,
        family: c.family,
        outcome: Outcome::Unexplained,
        detail: String::new(),
        seconds: 0.0,
        dofs: 0,
        evaluations: 0,
        iterations: 0,
        bridges_broken: 0.0,
    };
    let evaluations0 = crate::shell::tube::thread_evaluation_count();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        execute(shared, c, &mut record)
    }));
    // Every evaluation of the case, failed attempts and errors included (the case ran on
    // this thread alone; the counts in the reports miss the attempts that ended in errors).
    record.evaluations = crate::shell::tube::thread_evaluation_count() - evaluations0;
    let (outcome, detail) = match result {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            (Outcome::Unexplained, format!("panic: {msg}"))
        }
    };
    record.seconds = start.elapsed().as_secs_f64();
    record.outcome = outcome;
    record.detail = detail;
    if record.outcome != Outcome::Unexplained && record.detail.trim().is_empty() {
        record.outcome = Outcome::Unexplained;
        record.detail = "an outcome without a message".into();
    }
    // An evaluation costs about 5 us per DOF on these tubes (up to about 70 us with the exact
    // vdW on 0.3 A spans, whose pairs grow with the point density): the bound per
    // evaluation is for 1,000 DOFs and grows linearly beyond.
    let per_evaluation = seconds_per_evaluation_bound * (record.dofs as f64 / 1000.0).max(1.0);
    let bound = SET_UP_ALLOWANCE_S + per_evaluation * record.evaluations as f64;
    if record.outcome != Outcome::Unexplained && record.seconds > bound {
        record.detail = format!(
            "took {:.1} s for {} evaluations of {} DOFs, over the bound of {SET_UP_ALLOWANCE_S} s + {per_evaluation:.2} s per evaluation ({})",
            record.seconds, record.evaluations, record.dofs, record.detail
        );
        record.outcome = Outcome::Unexplained;
    }
    record
}

/// The outcome of a finished minimisation: a non-finite energy, gradient or DOF is
/// unexplained whatever the termination says.
pub fn classify(report: &RelaxReport, dofs: &[f64]) -> (Outcome, String) {
    if !report.energy_ev.is_finite()
        || !report.gradient_rms_ev_per_a.is_finite()
        || !dofs.iter().all(|x| x.is_finite())
    {
        return (
            Outcome::Unexplained,
            format!(
                "non-finite result: energy {}, RMS gradient {}",
                report.energy_ev, report.gradient_rms_ev_per_a
            ),
        );
    }
    let rms = report.gradient_rms_ev_per_a;
    match &report.termination {
        Termination::Converged => (Outcome::Converged, format!("RMS gradient {rms:.2e} eV/A")),
        Termination::MaxIterations => (
            Outcome::MaxIterations,
            format!(
                "{} iterations, RMS gradient {rms:.2e} eV/A",
                report.iterations
            ),
        ),
        Termination::LineSearchFailed(m) => (
            Outcome::LineSearchFailed,
            format!("{m} (RMS gradient {rms:.2e} eV/A)"),
        ),
        Termination::Other(m) => (
            Outcome::LineSearchFailed,
            format!("{m} (RMS gradient {rms:.2e} eV/A)"),
        ),
    }
}

/// The outcome of a minimisation that returned an error.
fn classify_error(e: &LoadError) -> (Outcome, String) {
    let msg = e.to_string();
    match e {
        LoadError::Relax(RelaxError::MaskLength { .. } | RelaxError::DofLength { .. })
        | LoadError::Grip(_) => (Outcome::Unexplained, format!("set-up error: {msg}")),
        _ => (Outcome::OutsideDomain, msg),
    }
}

fn execute(shared: &Shared, c: &Case, record: &mut CaseRecord) -> (Outcome, String) {
    let path = Path::new("stress-case.json");
    let scene = match Scene::parse(&c.scene_text, path) {
        Ok(s) => s,
        Err(e) => return rejected(c, &e),
    };
    let cutoff: Cutoff = scene.potential.cutoff.into();
    let (rebo, a0) = &shared.rebo[&cutoff];
    let tube = match scene.build(rebo, *a0, path) {
        Ok(t) => t,
        Err(e) => return rejected(c, &e),
    };
    if let Action::Parse { mutation } = &c.action {
        return (
            Outcome::Unexplained,
            format!("a malformed scene was accepted and built ({mutation})"),
        );
    }
    record.dofs = tube.dof_count();
    let refs = match shared.references(cutoff, &scene.walls) {
        Ok(r) => r,
        Err(e) => return (Outcome::OutsideDomain, format!("exact-tube reference: {e}")),
    };
    let mut dofs = reference_cylinders(&tube, &refs);
    let mut state = match tube.state() {
        Ok(s) => s,
        Err(e) => return (Outcome::OutsideDomain, e.to_string()),
    };
    let alive0 = state.bridges_alive();
    if let Action::Relax { noise_a, collapse } = &c.action {
        perturb(&tube, &mut dofs, *noise_a, *collapse, c.index as u64);
    }
    let relax = relax_free(&tube, &mut state, &mut dofs, &scene.relax_options());
    let report = match relax {
        Ok(r) => r,
        Err(e) => return classify_error(&e),
    };
    record.iterations += report.iterations;
    let relaxed = classify(&report, &dofs);
    if relaxed.0 != Outcome::Converged || matches!(c.action, Action::Relax { .. }) {
        record.bridges_broken = alive0 - state.bridges_alive();
        return relaxed;
    }
    match &c.action {
        Action::Compress => {
            let mut finite = true;
            // The vdW audit, if the scene asks for one (a measurement: its problems are
            // named in the detail, never the case's outcome; a NaN without one is a defect).
            let mut audit = match VdwAudit::new(&scene, path, rebo, *a0, &dofs) {
                Ok(a) => a,
                Err(e) => return (Outcome::OutsideDomain, format!("vdW audit set-up: {e}")),
            };
            let run = step_load(
                &tube,
                state,
                dofs,
                scene.loading.kind(),
                scene.boundary.clamped_rows,
                &scene.loads(),
                &scene.step_options(),
                &mut |r, x| {
                    finite &= r.energy.total().is_finite()
                        && r.reaction.is_finite()
                        && x.iter().all(|v| v.is_finite());
                    if let Some(a) = audit.as_mut() {
                        a.evaluate(x, r.load);
                    }
                },
            );
            let run = match run {
                Ok(r) => r,
                Err(e) => return classify_error(&e),
            };
            let audit = audit.map(VdwAudit::finish);
            if let Some(a) = &audit {
                let unexplained = a
                    .values
                    .iter()
                    .filter(|v| {
                        !v.vdw_ev.is_finite() || v.relaxed_ev.is_some_and(|e| !e.is_finite())
                    })
                    .count();
                if unexplained > a.problems.len() {
                    return (
                        Outcome::Unexplained,
                        format!(
                            "{unexplained} audited states are NaN, {} problems named",
                            a.problems.len()
                        ),
                    );
                }
            }
            let audit_note = match &audit {
                Some(a) if !a.problems.is_empty() => format!("; audit: {}", a.problems.join("; ")),
                Some(a) => format!("; audit: {} states", a.values.len()),
                None => String::new(),
            };
            record.iterations += run.records.iter().map(|r| r.iterations).sum::<u64>();
            record.bridges_broken = alive0 - run.records.last().map_or(alive0, |r| r.bridges_alive);
            if !finite {
                return (
                    Outcome::Unexplained,
                    "a recorded step carries a non-finite energy, reaction or DOF".into(),
                );
            }
            match run.stopped {
                None => (
                    Outcome::Converged,
                    format!("{} load steps{audit_note}", run.records.len() - 1),
                ),
                Some(m) => (Outcome::StepFailed, format!("{m}{audit_note}")),
            }
        }
        Action::Hold {
            twist_rad,
            stretch,
            slide_a,
        } => {
            let clamp = match Load::new(
                LoadKind::Compression,
                &tube,
                &dofs,
                scene.boundary.clamped_rows,
            ) {
                Ok(c) => c,
                Err(e) => return classify_error(&LoadError::from(e)),
            };
            hold_map(&tube, &mut dofs, *twist_rad, *stretch, *slide_a);
            let mut obj = TubeObjective::new(&tube, state);
            let out = solve_with_updates(
                &mut obj,
                &mut dofs,
                Some(clamp.fixed()),
                &scene.step_options().relax,
            );
            record.bridges_broken = alive0 - obj.state.bridges_alive();
            match out {
                Ok((r, resolves)) => {
                    record.iterations += r.iterations;
                    let (o, d) = classify(&r, &dofs);
                    (o, format!("{d}; {resolves} re-solves"))
                }
                Err(e) => classify_error(&e),
            }
        }
        Action::Relax { .. } | Action::Parse { .. } => unreachable!("handled above"),
    }
}

/// A refused scene: explained if the message names the scene file.
fn rejected(c: &Case, e: &SceneError) -> (Outcome, String) {
    let msg = e.to_string();
    if !msg.contains("stress-case.json") {
        return (
            Outcome::Unexplained,
            format!("an error that does not name the scene file: {msg}"),
        );
    }
    match &c.action {
        Action::Parse { mutation } => (Outcome::Rejected, format!("{mutation} -> {msg}")),
        _ => (Outcome::Rejected, msg),
    }
}

/// Uniform noise of amplitude `noise_a` on every DOF and the optional collapse of one
/// control point towards its neighbour around the wall.
fn perturb(
    tube: &Tube,
    dofs: &mut [f64],
    noise_a: f64,
    collapse: Option<(usize, usize, usize, f64)>,
    seed: u64,
) {
    let mut rng = crate::shell::loading::SplitMix::new(seed ^ 0x5EED);
    for x in dofs.iter_mut() {
        *x += noise_a * rng.next_symmetric();
    }
    if let Some((w, i, j, f)) = collapse {
        let wall = &tube.walls()[w % tube.walls().len()];
        let columns = wall.mesh().columns;
        let (i, j) = (i % columns, j % wall.rows());
        let w = w % tube.walls().len();
        for d in 0..3 {
            let a = tube.dof_index(w, i, j, d);
            let b = tube.dof_index(w, (i + 1) % columns, j, d);
            dofs[a] = dofs[b] + f * (dofs[a] - dofs[b]);
        }
    }
}

/// The held-end map of [`Action::Hold`], applied to every DOF (the held rows take their
/// prescribed positions from it): rotation by `twist` s, z scaled by 1 + `stretch` about
/// the bottom, s the axial fraction from the bottom, and wall 0 slid rigidly by `slide`
/// along z (every bridge sheared by it, the inner wall itself not strained).
fn hold_map(tube: &Tube, dofs: &mut [f64], twist: f64, stretch: f64, slide: f64) {
    let zs = dofs.iter().skip(2).step_by(3);
    let (lo, hi) = zs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &z| {
        (a.min(z), b.max(z))
    });
    let length = (hi - lo).max(1e-12);
    let inner_end = tube.offset(0) + tube.walls()[0].dof_count();
    for k in (0..dofs.len() / 3).map(|p| 3 * p) {
        let (x, y, z) = (dofs[k], dofs[k + 1], dofs[k + 2]);
        let s = (z - lo) / length;
        let (sin, cos) = (twist * s).sin_cos();
        dofs[k] = cos * x - sin * y;
        dofs[k + 1] = sin * x + cos * y;
        dofs[k + 2] = lo + (z - lo) * (1.0 + stretch);
        if k < inner_end && k >= tube.offset(0) {
            dofs[k + 2] += slide;
        }
    }
}

/// Counts per family and outcome, with the worst times.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FamilySummary {
    pub family: Family,
    pub cases: usize,
    pub outcomes: Vec<(Outcome, usize)>,
    pub median_seconds: f64,
    pub worst_seconds: f64,
    pub worst_case: usize,
    pub max_evaluations: usize,
}

/// The summary table of a suite's records, one row per family present.
pub fn summarise(records: &[CaseRecord]) -> Vec<FamilySummary> {
    Family::ALL
        .iter()
        .filter_map(|&f| {
            let rs: Vec<&CaseRecord> = records.iter().filter(|r| r.family == f).collect();
            if rs.is_empty() {
                return None;
            }
            let mut times: Vec<f64> = rs.iter().map(|r| r.seconds).collect();
            times.sort_by(f64::total_cmp);
            let worst = rs
                .iter()
                .max_by(|a, b| a.seconds.total_cmp(&b.seconds))
                .expect("not empty");
            Some(FamilySummary {
                family: f,
                cases: rs.len(),
                outcomes: Outcome::ALL
                    .iter()
                    .map(|&o| (o, rs.iter().filter(|r| r.outcome == o).count()))
                    .collect(),
                median_seconds: times[times.len() / 2],
                worst_seconds: worst.seconds,
                worst_case: worst.index,
                max_evaluations: rs.iter().map(|r| r.evaluations).max().unwrap_or(0),
            })
        })
        .collect()
}

//! Fitting the bridge law ([`super::law`]) to the stage-one pulling and shearing curves.
//!
//! # The convention (the paper's, the default and only fitted form)
//!
//! Let d be the material gap (`gap_a` of the records), s the pulling separation and
//! ΔE(s) = E(s) - E(0) the atomistic pulling energy above the relaxed state (increment 0).
//!
//! * **Pre-strain energy.** E_pre = `e_walls_frozen_ev` - `e_relaxed_ev` of the pulling
//!   record: the energy of the bridged tube with the walls undeformed by the bridge (each wall
//!   first relaxed on its own, with no interaction across walls; then only the bridge atoms
//!   and the wall atoms within 3 A of them relaxed, see calibration/RECORDS.md), minus the
//!   energy of the fully relaxed tube. It is the energy the walls release when they may
//!   deform around the bridge, the atomistic counterpart of the continuum reference state
//!   (walls undeformed, gap d). It must be positive.
//! * **r_0 and k_r** are the least-squares solution of the pulling curve under the exact
//!   constraint that the reference state carries E_pre:
//!
//!   ```text
//!   E_pre = k_r / 2 (d - r_0)^2,  r_0 < d        =>  k_r(r_0) = 2 E_pre / (d - r_0)^2
//!   ΔE(s) ≈ k_r / 2 [(d + s - r_0)^2 - (d - r_0)^2] = E_pre (2 s / a + s^2 / a^2),  a = d - r_0
//!   r_0 = argmin over 0 < r_0 < d of  sum_i [ΔE(s_i) - k_r(r_0) / 2 ((d + s_i - r_0)^2 - (d - r_0)^2)]^2
//!   ```
//!
//!   over the converged increments with s > 0 before the break. The one-dimensional problem
//!   is bracketed on a logarithmic grid of a = d - r_0 in [1e-4 d, d], minimised with argmin's
//!   Brent method inside the best bracket, and refined by Gauss-Newton steps to machine
//!   precision (Brent alone stops at about sqrt(machine epsilon) relative in r_0).
//! * **Standard errors** from the Jacobian and the residual variance, treating E_pre as exact:
//!   var(r_0) = [S / (n - 1)] / sum_i J_i^2 with J_i = dΔE_model(s_i)/dr_0 =
//!   E_pre (2 s_i / a^2 + 2 s_i^2 / a^3), and se(k_r) = |dk_r/dr_0| se(r_0) = 4 E_pre / a^3 se(r_0).
//! * **The alternative ("plain curvature")** k_r^plain = d^2 ΔE / ds^2 at s = 0, from a
//!   quadratic c_0 + c_1 s + c_2 s^2 fitted to the first [`FitOptions::curvature_points`]
//!   included increments (k_r^plain = 2 c_2). PHYSICS.md: it is about three times the
//!   pre-stretched k_r on real curves, because the atomistic curve has zero slope at s = 0
//!   while the pre-stretched law has slope k_r (d - r_0). Reported, never used.
//! * **k_theta** from shearing: r = sqrt(d^2 + u^2), theta = atan(u / d); with the fitted k_r,
//!   r_0 subtract the radial part, y(u) = ΔE(u) - k_r / 2 [(r - r_0)^2 - (d - r_0)^2], and fit
//!   y = k_theta / 2 theta^2 by linear least squares (closed form); its standard error is
//!   conditional on k_r and r_0.
//! * **r_cut** = d + s*, where s* is the midpoint of the increment over which the pulling force
//!   drops at the break of the bridge bond: among the large force drops (the force falls below
//!   [`FORCE_DROP_RATIO`] of its previous value, by at least [`LARGE_DROP_FRACTION`] of the peak
//!   force), the first one at which `bridge_bond_max_a` jumps (by at least [`BOND_JUMP_A`], or
//!   across the REBO C-C cutoff [`REBO_CC_CUTOFF_A`]). An sp2 bridge may tear a wall bond first;
//!   that earlier drop is reported but does not define r_cut. Its resolution is half the
//!   increment.
//!
//! Only converged increments (`converged == true`) before the fit end enter the fits: the fit
//! end is the first increment flagged `broken`, the first large force drop, or the first
//! energy decrease of more than [`ENERGY_DROP_EV`] (a slip under monotonic loading, as in the
//! sp2-perpendicular shear), whichever comes first. Excluded increments are counted and
//! reported.

use super::law::{BridgeLaw, ShearGeometry};
use super::records::{self, Increment, Record, RecordsError};
use super::{BridgeType, Mode, RERUN_STAGE_ONE};
use argmin::core::{CostFunction, Executor, State, TerminationReason};
use argmin::solver::brent::BrentOpt;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A force drop: the force falls below this fraction of its value one increment earlier.
/// The same criterion as the `force_drops` of the records metadata.
pub const FORCE_DROP_RATIO: f64 = 0.5;
/// ... and falls by at least this fraction of the largest force of the curve, so that noise
/// around zero force at small displacements is not taken for a break.
pub const LARGE_DROP_FRACTION: f64 = 0.1;
/// The bridge bond broke in an increment when `bridge_bond_max_a` grew by at least this much.
pub const BOND_JUMP_A: f64 = 0.3;
/// REBO-II carbon-carbon interaction cutoff (rcmax_CC, both MTB-G2 and stock): a bond longer
/// than this no longer exists.
pub const REBO_CC_CUTOFF_A: f64 = 2.0;
/// Fewest pulling points with s > 0 (one parameter, and a residual variance to estimate).
pub const MIN_PULL_POINTS: usize = 3;
/// Fewest shearing points with u > 0.
pub const MIN_SHEAR_POINTS: usize = 2;

/// Options of a fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Increments (the first included ones, increment 0 among them) of the quadratic that gives
    /// the plain-curvature k_r. At least 3.
    pub curvature_points: usize,
    /// Iteration cap of the Brent minimisation over r_0.
    pub max_brent_iterations: u64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            curvature_points: 5,
            max_brent_iterations: 500,
        }
    }
}

/// One point of a loading curve: displacement and energy above increment 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    pub increment: usize,
    pub displacement_a: f64,
    pub energy_ev: f64,
}

/// Why a fit window ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitEndReason {
    /// The first increment flagged `broken`.
    BreakFlag,
    /// The first large force drop (before any `broken` flag).
    ForceDrop,
    /// The first increment whose energy falls below the previous one by more than
    /// [`ENERGY_DROP_EV`]: under monotonic loading an irreversible event (a slip or a bond
    /// rearrangement of the bridge) that need not show as a force drop.
    EnergyDrop,
    /// No break: every increment of the record is eligible.
    EndOfRecord,
}

/// Which increments of a record enter its fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Included points in increment order, increment 0 (energy 0) first.
    pub points: Vec<CurvePoint>,
    /// Increments before the fit end left out because `converged == false`.
    pub n_excluded_unconverged: usize,
    /// Increments at or after the fit end.
    pub n_excluded_after_end: usize,
    /// First increment not eligible (None: the whole record is).
    pub end_increment: Option<usize>,
    pub end_reason: FitEndReason,
}

impl Selection {
    /// The included points with a positive displacement (the data of the fits; increment 0
    /// is the reference and carries no information about the law).
    pub fn loaded(&self) -> impl Iterator<Item = &CurvePoint> {
        self.points.iter().filter(|p| p.displacement_a > 0.0)
    }

    pub fn is_included(&self, increment: usize) -> bool {
        self.points.iter().any(|p| p.increment == increment)
    }
}

/// A large force drop between increments `increment - 1` and `increment`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceDrop {
    /// First increment with the dropped force.
    pub increment: usize,
    pub displacement_a: f64,
    pub displacement_before_a: f64,
    pub force_before_ev_per_a: f64,
    pub force_after_ev_per_a: f64,
    pub bridge_bond_max_before_a: f64,
    pub bridge_bond_max_after_a: f64,
    /// Whether the bridge bond broke in this increment (`bridge_bond_max_a` jumped).
    pub bridge_bond_broke: bool,
}

impl ForceDrop {
    /// Midpoint of the increment over which the force dropped.
    pub fn midpoint_a(&self) -> f64 {
        0.5 * (self.displacement_before_a + self.displacement_a)
    }
}

/// The large force drops of a curve, in order (criterion: see the module documentation).
pub fn force_drops(increments: &[Increment]) -> Vec<ForceDrop> {
    let peak = increments
        .iter()
        .map(|i| i.force_ev_per_a.abs())
        .fold(0.0, f64::max);
    increments
        .windows(2)
        .filter_map(|w| {
            let (before, after) = (&w[0], &w[1]);
            let (f0, f1) = (before.force_ev_per_a, after.force_ev_per_a);
            let large =
                f0 > 0.0 && f1 < FORCE_DROP_RATIO * f0 && f0 - f1 >= LARGE_DROP_FRACTION * peak;
            large.then(|| {
                let (b0, b1) = (before.bridge_bond_max_a, after.bridge_bond_max_a);
                ForceDrop {
                    increment: after.increment,
                    displacement_a: after.displacement_a,
                    displacement_before_a: before.displacement_a,
                    force_before_ev_per_a: f0,
                    force_after_ev_per_a: f1,
                    bridge_bond_max_before_a: b0,
                    bridge_bond_max_after_a: b1,
                    bridge_bond_broke: b1 - b0 >= BOND_JUMP_A
                        || (b0 < REBO_CC_CUTOFF_A && b1 >= REBO_CC_CUTOFF_A),
                }
            })
        })
        .collect()
}

/// Problems of one curve's fit; [`FitError::Curve`] adds the file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CurveFitError {
    #[error("increment 0 (the relaxed reference) did not converge, so E(0) is unknown. Fix: {RERUN_STAGE_ONE} with a higher iteration cap for the initial relaxation")]
    ReferenceNotConverged,
    #[error("only {n} usable {mode} increment(s) with displacement > 0 ({excluded_unconverged} excluded as unconverged, {excluded_after_end} at or after the break); the fit needs at least {needed}. Fix: {RERUN_STAGE_ONE} with smaller increments before the break or a higher iteration cap")]
    TooFewPoints {
        mode: Mode,
        n: usize,
        needed: usize,
        excluded_unconverged: usize,
        excluded_after_end: usize,
    },
    #[error("the plain-curvature fit needs {needed} included increments from increment 0 on, found {n}. Fix: pass a smaller `--curvature-points` (at least 3), or {RERUN_STAGE_ONE} with smaller increments")]
    TooFewCurvaturePoints { n: usize, needed: usize },
    #[error("the pulling force never drops by more than half (no break), so r_cut is undefined. Fix: {RERUN_STAGE_ONE} pulling further, until the bridge breaks")]
    NoForceDrop,
    #[error("the pulling force drops at s = {drops:?} A, but `bridge_bond_max_a` does not jump (by {BOND_JUMP_A} A or across {REBO_CC_CUTOFF_A} A) at any of them, so no drop is the break of the bridge bond and r_cut is undefined. Fix: {RERUN_STAGE_ONE} pulling until the bridge bond breaks, and check that `bridge_bond_max_a` measures the bridge's inter-wall bonds")]
    NoBridgeBondBreak { drops: Vec<f64> },
    #[error("the best r_0 lies at the edge of the physical range ({edge}) for E_pre = {e_pre_ev} eV: the pulling curve and the pre-strain energy are incompatible under the paper's convention. Fix: check `e_walls_frozen_ev` and `e_relaxed_ev` of the pulling record and the plot of the pulling curve")]
    R0AtBound { edge: &'static str, e_pre_ev: f64 },
    #[error("the argmin Brent minimisation over r_0 failed: {message}")]
    Solver { message: String },
    #[error("the argmin Brent minimisation over r_0 stopped without converging ({reason}). Fix: raise the iteration cap (FitOptions::max_brent_iterations)")]
    NotConverged { reason: String },
    #[error("the fitted k_theta = {k_theta_ev_per_rad2} eV/rad^2 is not positive: the radial part of the law alone exceeds the shearing energy. Fix: check the shearing record (its plot) and the pulling fit it depends on")]
    NonPositiveKTheta { k_theta_ev_per_rad2: f64 },
    #[error("the {what} is degenerate (singular normal equations). Fix: {RERUN_STAGE_ONE}; the increments must have distinct displacements")]
    Degenerate { what: &'static str },
}

/// Problems of one bridge type's fit. Each names the file(s) and says how to fix it.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error(transparent)]
    Records(#[from] RecordsError),
    #[error("{}: {cause}", path.display())]
    Curve { path: PathBuf, cause: CurveFitError },
    #[error("{} and {}: `{field}` differs ({pull} vs {shear}); pulling and shearing must be run on the same built tube with the same potential. Fix: {RERUN_STAGE_ONE} for this bridge type", pull_path.display(), shear_path.display())]
    Mismatch {
        pull_path: PathBuf,
        shear_path: PathBuf,
        field: &'static str,
        pull: String,
        shear: String,
    },
    #[error("{}: the pre-strain energy E_pre = e_walls_frozen_ev - e_relaxed_ev = {e_walls_frozen_ev} - {e_relaxed_ev} = {e_pre_ev} eV is not positive; the walls-frozen state must lie above the relaxed one. Fix: {RERUN_STAGE_ONE}; check the walls-frozen relaxation", path.display())]
    NonPositivePreStrain {
        path: PathBuf,
        e_walls_frozen_ev: f64,
        e_relaxed_ev: f64,
        e_pre_ev: f64,
    },
}

/// Every bridge type of a records directory, fitted; or why not.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error(transparent)]
    Records(#[from] RecordsError),
    #[error("{} of {total} bridge type(s) could not be fitted:{}", failures.len(), failures.iter().map(|(b, e)| format!("\n  {b}: {e}")).collect::<String>())]
    Failed {
        total: usize,
        failures: Vec<(BridgeType, FitError)>,
    },
}

/// How the Gauss-Newton refinement after Brent stopped (each is a normal ending).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefinementStop {
    /// The step fell below 1e-15 of the gap.
    StepTolerance,
    /// A step would not lower the residual sum: already at the minimum to round-off.
    NoFurtherDecrease,
    /// A step would leave 0 < r_0 < d.
    Bounds,
    /// The iteration cap of the refinement.
    MaxIterations,
}

/// The pulling fit under the paper's convention.
#[derive(Debug, Clone, PartialEq)]
pub struct PullFit {
    pub r0_a: f64,
    pub r0_std_err_a: f64,
    pub k_r_ev_per_a2: f64,
    pub k_r_std_err_ev_per_a2: f64,
    pub n_points: usize,
    pub rms_residual_ev: f64,
    pub max_abs_residual_ev: f64,
    pub s_max_a: f64,
    pub brent_iterations: u64,
    pub refinement_iterations: u32,
    pub refinement_stop: RefinementStop,
}

/// The quadratic about s = 0 that gives the plain-curvature k_r.
#[derive(Debug, Clone, PartialEq)]
pub struct PlainCurvature {
    pub k_r_ev_per_a2: f64,
    /// None when the quadratic goes through exactly three points (no residual variance).
    pub k_r_std_err_ev_per_a2: Option<f64>,
    /// Fitted slope at s = 0 (eV/A): near zero for a relaxed structure.
    pub slope_ev_per_a: f64,
    pub n_points: usize,
    pub s_max_a: f64,
    pub rms_residual_ev: f64,
}

/// The shearing fit of k_theta.
#[derive(Debug, Clone, PartialEq)]
pub struct ShearFit {
    pub k_theta_ev_per_rad2: f64,
    pub k_theta_std_err_ev_per_rad2: f64,
    pub n_points: usize,
    pub rms_residual_ev: f64,
    pub max_abs_residual_ev: f64,
    pub u_max_a: f64,
    pub theta_max_rad: f64,
}

/// r_cut and how it was found.
#[derive(Debug, Clone, PartialEq)]
pub struct CutoffFit {
    pub r_cut_a: f64,
    /// Half the increment over which the bridge bond broke.
    pub r_cut_resolution_a: f64,
    /// Index into the pulling force drops of the drop that defines r_cut.
    pub defining_drop: usize,
    /// Human-readable account of the drops and which one defines r_cut.
    pub note: String,
}

/// One bridge type, fitted, with the records it came from (for plots and provenance).
#[derive(Debug, Clone)]
pub struct BridgeFit {
    pub bridge: BridgeType,
    pub pull: Record,
    pub shear: Record,
    pub gap_a: f64,
    pub e_pre_ev: f64,
    pub pull_selection: Selection,
    pub shear_selection: Selection,
    pub pull_drops: Vec<ForceDrop>,
    pub shear_drops: Vec<ForceDrop>,
    pub pull_fit: PullFit,
    pub plain_curvature: PlainCurvature,
    pub shear_fit: ShearFit,
    pub cutoff: CutoffFit,
    /// Non-fatal inconsistencies worth a look.
    pub warnings: Vec<String>,
}

impl BridgeFit {
    /// The fitted law.
    pub fn law(&self) -> BridgeLaw {
        BridgeLaw {
            r0_a: self.pull_fit.r0_a,
            k_r_ev_per_a2: self.pull_fit.k_r_ev_per_a2,
            k_theta_ev_per_rad2: self.shear_fit.k_theta_ev_per_rad2,
            r_cut_a: self.cutoff.r_cut_a,
        }
    }
}

/// All bridge types found in a records directory, fitted.
#[derive(Debug, Clone)]
pub struct Calibration {
    pub records_dir: PathBuf,
    pub bridges: Vec<BridgeFit>,
    /// Files that look like records of an unknown bridge type (not fitted).
    pub ignored_files: Vec<String>,
}

/// Fit every bridge type found in `dir`. All or nothing: if any bridge type fails, the error
/// lists every failure and no fit is returned.
pub fn fit_directory(dir: &Path, options: &FitOptions) -> Result<Calibration, CalibrationError> {
    let (bridges, ignored_files) = records::discover(dir)?;
    let total = bridges.len();
    let mut fits = Vec::with_capacity(total);
    let mut failures = Vec::new();
    for bridge in bridges {
        let fitted = records::read_bridge(dir, bridge)
            .map_err(FitError::from)
            .and_then(|(pull, shear)| fit_bridge(pull, shear, options));
        match fitted {
            Ok(f) => fits.push(f),
            Err(e) => failures.push((bridge, e)),
        }
    }
    if !failures.is_empty() {
        return Err(CalibrationError::Failed { total, failures });
    }
    Ok(Calibration {
        records_dir: dir.to_owned(),
        bridges: fits,
        ignored_files,
    })
}

/// Largest accepted difference between the gaps of the pulling and shearing records (A).
pub const GAP_TOLERANCE_A: f64 = 1e-6;

/// Fit one bridge type from its pulling and shearing records.
pub fn fit_bridge(
    pull: Record,
    shear: Record,
    options: &FitOptions,
) -> Result<BridgeFit, FitError> {
    let (pm, sm) = (&pull.meta, &shear.meta);
    let mismatch = |field, p: String, s: String| FitError::Mismatch {
        pull_path: pull.json_path.clone(),
        shear_path: shear.json_path.clone(),
        field,
        pull: p,
        shear: s,
    };
    if (pm.gap_a - sm.gap_a).abs() > GAP_TOLERANCE_A {
        return Err(mismatch(
            "gap_a",
            pm.gap_a.to_string(),
            sm.gap_a.to_string(),
        ));
    }
    if pm.cutoff != sm.cutoff {
        return Err(mismatch("cutoff", pm.cutoff.clone(), sm.cutoff.clone()));
    }
    if pm.chiralities != sm.chiralities {
        return Err(mismatch(
            "chiralities",
            format!("{:?}", pm.chiralities),
            format!("{:?}", sm.chiralities),
        ));
    }
    if pm.provenance.potential_sha256 != sm.provenance.potential_sha256 {
        return Err(mismatch(
            "potential_sha256",
            pm.provenance.potential_sha256.clone(),
            sm.provenance.potential_sha256.clone(),
        ));
    }
    let gap_a = pm.gap_a;
    let e_pre_ev = pm.e_walls_frozen_ev - pm.e_relaxed_ev;
    if e_pre_ev.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return Err(FitError::NonPositivePreStrain {
            path: pull.json_path.clone(),
            e_walls_frozen_ev: pm.e_walls_frozen_ev,
            e_relaxed_ev: pm.e_relaxed_ev,
            e_pre_ev,
        });
    }
    let mut warnings = Vec::new();
    let e_pre_shear = sm.e_walls_frozen_ev - sm.e_relaxed_ev;
    if (e_pre_shear - e_pre_ev).abs() > records::E_RELAXED_TOLERANCE_EV {
        warnings.push(format!(
            "E_pre differs between the records: {e_pre_ev} eV ({}, used) vs {e_pre_shear} eV ({})",
            pull.json_path.display(),
            shear.json_path.display()
        ));
    }

    let in_pull = |cause| FitError::Curve {
        path: pull.csv_path.clone(),
        cause,
    };
    let in_shear = |cause| FitError::Curve {
        path: shear.csv_path.clone(),
        cause,
    };
    let pull_drops = force_drops(&pull.increments);
    let shear_drops = force_drops(&shear.increments);
    check_reported_drops(&pull, &pull_drops, &mut warnings);
    check_reported_drops(&shear, &shear_drops, &mut warnings);

    let pull_selection = select(&pull, &pull_drops).map_err(in_pull)?;
    let shear_selection = select(&shear, &shear_drops).map_err(in_shear)?;
    let pull_fit = fit_pull(&pull_selection, gap_a, e_pre_ev, options).map_err(in_pull)?;
    let plain_curvature =
        fit_plain_curvature(&pull_selection.points, options.curvature_points).map_err(in_pull)?;
    let cutoff = cutoff_from_drops(gap_a, &pull_drops).map_err(in_pull)?;
    let radial = BridgeLaw {
        r0_a: pull_fit.r0_a,
        k_r_ev_per_a2: pull_fit.k_r_ev_per_a2,
        k_theta_ev_per_rad2: 0.0,
        r_cut_a: cutoff.r_cut_a,
    };
    let shear_fit = fit_shear(&shear_selection, gap_a, &radial).map_err(in_shear)?;
    if let Some(p) = shear_selection
        .loaded()
        .find(|p| gap_a.hypot(p.displacement_a) > cutoff.r_cut_a)
    {
        warnings.push(format!(
            "shearing increment {} (u = {} A) has r = sqrt(d^2 + u^2) beyond r_cut = {} A, where the law has no bridge",
            p.increment, p.displacement_a, cutoff.r_cut_a
        ));
    }
    Ok(BridgeFit {
        bridge: pm.bridge,
        gap_a,
        e_pre_ev,
        pull_selection,
        shear_selection,
        pull_drops,
        shear_drops,
        pull_fit,
        plain_curvature,
        shear_fit,
        cutoff,
        warnings,
        pull,
        shear,
    })
}

/// Compare the `force_drops` stage one reported with the large drops found here; a reported
/// drop may name either end of its increment.
fn check_reported_drops(record: &Record, found: &[ForceDrop], warnings: &mut Vec<String>) {
    // Stage one may round displacements differently in the CSV and the JSON.
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6;
    let matched = |s: f64| {
        found
            .iter()
            .any(|d| close(s, d.displacement_a) || close(s, d.displacement_before_a))
    };
    let reported = &record.meta.force_drops;
    let unmatched: Vec<f64> = reported.iter().copied().filter(|&s| !matched(s)).collect();
    let missing: Vec<f64> = found
        .iter()
        .filter(|d| {
            !reported
                .iter()
                .any(|&s| close(s, d.displacement_a) || close(s, d.displacement_before_a))
        })
        .map(|d| d.displacement_a)
        .collect();
    if !unmatched.is_empty() || !missing.is_empty() {
        warnings.push(format!(
            "{}: `force_drops` {:?} A differs from the large force drops found in {} at s = {:?} A (the latter are used)",
            record.json_path.display(),
            reported,
            record.csv_path.display(),
            found.iter().map(|d| d.displacement_a).collect::<Vec<_>>()
        ));
    }
}

/// An energy decrease larger than this between consecutive increments (eV) ends a fit
/// window ([`FitEndReason::EnergyDrop`]).
pub const ENERGY_DROP_EV: f64 = 0.05;

/// The increments of a record that enter its fit (see the module documentation).
pub fn select(record: &Record, drops: &[ForceDrop]) -> Result<Selection, CurveFitError> {
    let rows = &record.increments;
    if !rows[0].converged {
        return Err(CurveFitError::ReferenceNotConverged);
    }
    let first_drop = drops.first().map(|d| d.increment);
    let (mut end_increment, mut end_reason) = match (record.meta.break_increment, first_drop) {
        (Some(b), Some(d)) if d < b => (Some(d), FitEndReason::ForceDrop),
        (Some(b), _) => (Some(b), FitEndReason::BreakFlag),
        (None, Some(d)) => (Some(d), FitEndReason::ForceDrop),
        (None, None) => (None, FitEndReason::EndOfRecord),
    };
    // Between converged increments only: an unconverged one carries no reliable energy.
    let converged: Vec<_> = rows.iter().filter(|r| r.converged).collect();
    let energy_drop = converged
        .windows(2)
        .find(|w| w[1].energy_ev < w[0].energy_ev - ENERGY_DROP_EV)
        .map(|w| w[1].increment);
    if let Some(e) = energy_drop {
        if end_increment.is_none_or(|b| e < b) {
            end_increment = Some(e);
            end_reason = FitEndReason::EnergyDrop;
        }
    }
    let end = end_increment.unwrap_or(rows.len()).min(rows.len());
    let e0 = rows[0].energy_ev;
    let points = rows[..end]
        .iter()
        .filter(|r| r.converged)
        .map(|r| CurvePoint {
            increment: r.increment,
            displacement_a: r.displacement_a,
            energy_ev: r.energy_ev - e0,
        })
        .collect::<Vec<_>>();
    Ok(Selection {
        n_excluded_unconverged: end - points.len(),
        n_excluded_after_end: rows.len() - end,
        points,
        end_increment,
        end_reason,
    })
}

/// The pulling energy model of the paper's convention at given r_0, with k_r from the
/// pre-strain constraint.
#[derive(Clone)]
struct PullObjective {
    s: Vec<f64>,
    energy: Vec<f64>,
    gap_a: f64,
    e_pre_ev: f64,
}

impl PullObjective {
    /// k_r(r_0) = 2 E_pre / (d - r_0)^2.
    fn k_r(&self, r0: f64) -> f64 {
        let a = self.gap_a - r0;
        2.0 * self.e_pre_ev / (a * a)
    }

    /// ΔE_model(s) = E_pre (2 s / a + s^2 / a^2) and its derivative in r_0.
    fn model(&self, r0: f64, s: f64) -> (f64, f64) {
        let a = self.gap_a - r0;
        let (x, y) = (s / a, s * s / (a * a));
        (
            self.e_pre_ev * (2.0 * x + y),
            self.e_pre_ev * (2.0 * x + 2.0 * y) / a,
        )
    }

    fn residuals(&self, r0: f64) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.s.iter().zip(&self.energy).map(move |(&s, &e)| {
            let (m, j) = self.model(r0, s);
            (e - m, j)
        })
    }

    fn sum_sq(&self, r0: f64) -> f64 {
        self.residuals(r0).map(|(r, _)| r * r).sum()
    }
}

impl CostFunction for PullObjective {
    type Param = f64;
    type Output = f64;

    fn cost(&self, r0: &f64) -> Result<f64, argmin::core::Error> {
        Ok(self.sum_sq(*r0))
    }
}

/// Points of the bracketing grid over a = d - r_0.
const GRID_POINTS: usize = 400;

/// r_0 and k_r from the pulling curve under the paper's convention (module documentation).
pub fn fit_pull(
    selection: &Selection,
    gap_a: f64,
    e_pre_ev: f64,
    options: &FitOptions,
) -> Result<PullFit, CurveFitError> {
    let loaded: Vec<&CurvePoint> = selection.loaded().collect();
    if loaded.len() < MIN_PULL_POINTS {
        return Err(CurveFitError::TooFewPoints {
            mode: Mode::Pull,
            n: loaded.len(),
            needed: MIN_PULL_POINTS,
            excluded_unconverged: selection.n_excluded_unconverged,
            excluded_after_end: selection.n_excluded_after_end,
        });
    }
    let objective = PullObjective {
        s: loaded.iter().map(|p| p.displacement_a).collect(),
        energy: loaded.iter().map(|p| p.energy_ev).collect(),
        gap_a,
        e_pre_ev,
    };

    // Bracket: a log-spaced grid of a = d - r_0 over [1e-4 d, d], i.e. r_0 from ~d down to 0.
    let r0_at = |k: usize| {
        let t = k as f64 / (GRID_POINTS - 1) as f64;
        gap_a - gap_a * 10f64.powf(-4.0 + 4.0 * t)
    };
    let best = (0..GRID_POINTS)
        .map(|k| (k, objective.sum_sq(r0_at(k))))
        .min_by(|x, y| x.1.total_cmp(&y.1))
        .map(|(k, _)| k)
        .expect("grid is not empty");
    if best == 0 {
        return Err(CurveFitError::R0AtBound {
            edge: "r_0 -> d: the pulling energy rises faster than E_pre allows",
            e_pre_ev,
        });
    }
    if best == GRID_POINTS - 1 {
        return Err(CurveFitError::R0AtBound {
            edge: "r_0 -> 0: the pulling energy rises too slowly for E_pre",
            e_pre_ev,
        });
    }
    let (lo, hi) = (r0_at(best + 1), r0_at(best - 1));

    let solver = BrentOpt::new(lo, hi).set_tolerance(f64::EPSILON.sqrt(), 1e-14);
    let result = Executor::new(objective.clone(), solver)
        .configure(|state| state.max_iters(options.max_brent_iterations))
        .run()
        .map_err(|e| CurveFitError::Solver {
            message: e.to_string(),
        })?;
    let state = result.state();
    match state.get_termination_reason() {
        Some(TerminationReason::SolverConverged) => {}
        other => {
            return Err(CurveFitError::NotConverged {
                reason: other.map_or("not terminated".to_owned(), |r| r.text().to_owned()),
            })
        }
    }
    let brent_iterations = state.get_iter();
    let mut r0 = *state
        .get_best_param()
        .ok_or_else(|| CurveFitError::Solver {
            message: "no best parameter".to_owned(),
        })?;

    // Gauss-Newton refinement of the one-parameter least-squares problem.
    const MAX_REFINEMENT: u32 = 50;
    let mut sum_sq = objective.sum_sq(r0);
    let mut refinement_stop = RefinementStop::MaxIterations;
    let mut refinement_iterations = 0;
    for _ in 0..MAX_REFINEMENT {
        let (rj, jj) = objective
            .residuals(r0)
            .fold((0.0, 0.0), |(rj, jj), (r, j)| (rj + r * j, jj + j * j));
        let step = rj / jj;
        let candidate = r0 + step;
        if !(candidate > 0.0 && candidate < gap_a) {
            refinement_stop = RefinementStop::Bounds;
            break;
        }
        let candidate_sum_sq = objective.sum_sq(candidate);
        if candidate_sum_sq > sum_sq {
            refinement_stop = RefinementStop::NoFurtherDecrease;
            break;
        }
        r0 = candidate;
        sum_sq = candidate_sum_sq;
        refinement_iterations += 1;
        if step.abs() <= 1e-15 * gap_a {
            refinement_stop = RefinementStop::StepTolerance;
            break;
        }
    }

    let n = objective.s.len();
    let jj: f64 = objective.residuals(r0).map(|(_, j)| j * j).sum();
    let max_abs_residual_ev = objective
        .residuals(r0)
        .map(|(r, _)| r.abs())
        .fold(0.0, f64::max);
    let variance = sum_sq / (n - 1) as f64;
    let r0_std_err_a = (variance / jj).sqrt();
    let a = gap_a - r0;
    Ok(PullFit {
        r0_a: r0,
        r0_std_err_a,
        k_r_ev_per_a2: objective.k_r(r0),
        k_r_std_err_ev_per_a2: 4.0 * e_pre_ev / (a * a * a) * r0_std_err_a,
        n_points: n,
        rms_residual_ev: (sum_sq / n as f64).sqrt(),
        max_abs_residual_ev,
        s_max_a: objective.s.iter().copied().fold(0.0, f64::max),
        brent_iterations,
        refinement_iterations,
        refinement_stop,
    })
}

/// The plain-curvature k_r: a quadratic through the first `n` included points (increment 0
/// among them) by least squares, k_r^plain = 2 c_2.
pub fn fit_plain_curvature(
    points: &[CurvePoint],
    n: usize,
) -> Result<PlainCurvature, CurveFitError> {
    let needed = n.max(3);
    if points.len() < needed || points.first().map(|p| p.increment) != Some(0) {
        return Err(CurveFitError::TooFewCurvaturePoints {
            n: points.len(),
            needed,
        });
    }
    let points = &points[..needed];
    // Scale s to [0, 1] for conditioning: y = b_0 + b_1 t + b_2 t^2, t = s / s_max.
    let s_max = points.iter().map(|p| p.displacement_a).fold(0.0, f64::max);
    let mut normal = nalgebra::Matrix3::<f64>::zeros();
    let mut rhs = nalgebra::Vector3::<f64>::zeros();
    for p in points {
        let t = p.displacement_a / s_max;
        let basis = nalgebra::Vector3::new(1.0, t, t * t);
        normal += basis * basis.transpose();
        rhs += basis * p.energy_ev;
    }
    let inverse = normal.try_inverse().ok_or(CurveFitError::Degenerate {
        what: "plain-curvature quadratic",
    })?;
    let b = inverse * rhs;
    let sum_sq: f64 = points
        .iter()
        .map(|p| {
            let t = p.displacement_a / s_max;
            let r = p.energy_ev - (b[0] + b[1] * t + b[2] * t * t);
            r * r
        })
        .sum();
    let dof = needed - 3;
    let k_r_std_err_ev_per_a2 =
        (dof > 0).then(|| 2.0 * (sum_sq / dof as f64 * inverse[(2, 2)]).sqrt() / (s_max * s_max));
    Ok(PlainCurvature {
        k_r_ev_per_a2: 2.0 * b[2] / (s_max * s_max),
        k_r_std_err_ev_per_a2,
        slope_ev_per_a: b[1] / s_max,
        n_points: needed,
        s_max_a: s_max,
        rms_residual_ev: (sum_sq / needed as f64).sqrt(),
    })
}

/// k_theta from the shearing curve, with the radial part of `radial` (its k_r, r_0)
/// subtracted (module documentation).
pub fn fit_shear(
    selection: &Selection,
    gap_a: f64,
    radial: &BridgeLaw,
) -> Result<ShearFit, CurveFitError> {
    let loaded: Vec<&CurvePoint> = selection.loaded().collect();
    if loaded.len() < MIN_SHEAR_POINTS {
        return Err(CurveFitError::TooFewPoints {
            mode: Mode::Shear,
            n: loaded.len(),
            needed: MIN_SHEAR_POINTS,
            excluded_unconverged: selection.n_excluded_unconverged,
            excluded_after_end: selection.n_excluded_after_end,
        });
    }
    // y_i = ΔE(u_i) - [V_r(r_i) - V_r(d)] against the basis b_i = theta_i^2 / 2.
    let data: Vec<(f64, f64)> = loaded
        .iter()
        .map(|p| {
            let theta = ShearGeometry::new(gap_a, p.displacement_a).theta.value;
            let y = p.energy_ev - radial.shear_radial_energy(gap_a, p.displacement_a).value;
            (0.5 * theta * theta, y)
        })
        .collect();
    let bb: f64 = data.iter().map(|(b, _)| b * b).sum();
    if bb <= 0.0 {
        return Err(CurveFitError::Degenerate {
            what: "shearing fit",
        });
    }
    let k = data.iter().map(|(b, y)| b * y).sum::<f64>() / bb;
    if k <= 0.0 {
        return Err(CurveFitError::NonPositiveKTheta {
            k_theta_ev_per_rad2: k,
        });
    }
    let residuals = data.iter().map(|(b, y)| y - k * b);
    let sum_sq: f64 = residuals.clone().map(|r| r * r).sum();
    let n = data.len();
    let u_max_a = loaded.iter().map(|p| p.displacement_a).fold(0.0, f64::max);
    Ok(ShearFit {
        k_theta_ev_per_rad2: k,
        k_theta_std_err_ev_per_rad2: (sum_sq / (n - 1) as f64 / bb).sqrt(),
        n_points: n,
        rms_residual_ev: (sum_sq / n as f64).sqrt(),
        max_abs_residual_ev: residuals.map(f64::abs).fold(0.0, f64::max),
        u_max_a,
        theta_max_rad: u_max_a.atan2(gap_a),
    })
}

/// r_cut from the pulling force drops (module documentation).
pub fn cutoff_from_drops(gap_a: f64, drops: &[ForceDrop]) -> Result<CutoffFit, CurveFitError> {
    if drops.is_empty() {
        return Err(CurveFitError::NoForceDrop);
    }
    let k = drops
        .iter()
        .position(|d| d.bridge_bond_broke)
        .ok_or_else(|| CurveFitError::NoBridgeBondBreak {
            drops: drops.iter().map(|d| d.displacement_a).collect(),
        })?;
    let d = &drops[k];
    let describe = |d: &ForceDrop| {
        format!(
            "s = {}..{} A (increments {}..{}), force {:.4} -> {:.4} eV/A, bridge_bond_max_a {:.3} -> {:.3} A",
            d.displacement_before_a,
            d.displacement_a,
            d.increment - 1,
            d.increment,
            d.force_before_ev_per_a,
            d.force_after_ev_per_a,
            d.bridge_bond_max_before_a,
            d.bridge_bond_max_after_a
        )
    };
    let mut note = format!(
        "r_cut = d + midpoint of force drop {} of {} ({}), the first drop at which the bridge bond breaks",
        k + 1,
        drops.len(),
        describe(d)
    );
    for (i, other) in drops.iter().enumerate().filter(|(i, _)| *i != k) {
        let what = if other.bridge_bond_broke {
            "a later drop after the bridge bond broke"
        } else {
            "the bridge bond holds (a wall bond tears)"
        };
        note.push_str(&format!(
            "; drop {} of {}: {} ({what})",
            i + 1,
            drops.len(),
            describe(other)
        ));
    }
    Ok(CutoffFit {
        r_cut_a: gap_a + d.midpoint_a(),
        r_cut_resolution_a: 0.5 * (d.displacement_a - d.displacement_before_a),
        defining_drop: k,
        note,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const GAP: f64 = 3.39;

    fn selection(points: Vec<CurvePoint>) -> Selection {
        Selection {
            points,
            n_excluded_unconverged: 0,
            n_excluded_after_end: 0,
            end_increment: None,
            end_reason: FitEndReason::EndOfRecord,
        }
    }

    fn curve(f: impl Fn(f64) -> f64, step: f64, n: usize) -> Vec<CurvePoint> {
        (0..n)
            .map(|i| CurvePoint {
                increment: i,
                displacement_a: step * i as f64,
                energy_ev: f(step * i as f64),
            })
            .collect()
    }

    #[test]
    fn recovers_r0_and_k_r_from_an_exact_curve() {
        let law = BridgeLaw {
            r0_a: 2.83,
            k_r_ev_per_a2: 2.9,
            k_theta_ev_per_rad2: 0.0,
            r_cut_a: 5.0,
        };
        let e_pre = law.pre_strain_energy(GAP);
        let sel = selection(curve(|s| law.pull_energy(GAP, s).value, 0.05, 30));
        let fit = fit_pull(&sel, GAP, e_pre, &FitOptions::default()).unwrap();
        assert!((fit.r0_a / 2.83 - 1.0).abs() < 1e-9, "{fit:?}");
        assert!((fit.k_r_ev_per_a2 / 2.9 - 1.0).abs() < 1e-9, "{fit:?}");
        assert!(fit.rms_residual_ev < 1e-12);
        assert_eq!(fit.n_points, 29);
    }

    #[test]
    fn plain_curvature_of_a_parabola() {
        let pts = curve(|s| 0.01 * s + 0.5 * 7.5 * s * s, 0.05, 8);
        let pc = fit_plain_curvature(&pts, 5).unwrap();
        assert!((pc.k_r_ev_per_a2 / 7.5 - 1.0).abs() < 1e-10);
        assert!((pc.slope_ev_per_a - 0.01).abs() < 1e-10);
        assert_eq!(pc.n_points, 5);
        assert!(fit_plain_curvature(&pts, 3)
            .unwrap()
            .k_r_std_err_ev_per_a2
            .is_none());
        assert!(matches!(
            fit_plain_curvature(&pts[..4], 5),
            Err(CurveFitError::TooFewCurvaturePoints { n: 4, needed: 5 })
        ));
    }

    #[test]
    fn plain_curvature_exceeds_the_pre_stretched_k_r_on_a_zero_slope_curve() {
        // A Morse-like curve starts with zero slope like an atomistic one; the pre-stretched
        // law starts with slope k_r (d - r_0), so its k_r is smaller than the curvature at
        // s = 0 (the factor-3 trap of PHYSICS.md section 3).
        let (depth, a) = (6.0, 1.1);
        let pts = curve(|s| depth * (1.0 - (-a * s).exp()).powi(2), 0.05, 36);
        let pull = fit_pull(&selection(pts.clone()), GAP, 0.45, &FitOptions::default()).unwrap();
        let plain = fit_plain_curvature(&pts, 5).unwrap();
        // The quadratic over s <= 0.2 A sees the cubic term: below 2 depth a^2, still large.
        assert!(plain.k_r_ev_per_a2 > 0.6 * 2.0 * depth * a * a, "{plain:?}");
        assert!(
            plain.k_r_ev_per_a2 > 2.0 * pull.k_r_ev_per_a2,
            "{plain:?} {pull:?}"
        );
    }

    #[test]
    fn pulling_curve_inconsistent_with_e_pre_is_an_error() {
        // A stiff curve with a tiny E_pre forces r_0 towards d.
        let sel = selection(curve(|s| 50.0 * s * s, 0.05, 10));
        let e = fit_pull(&sel, GAP, 1e-9, &FitOptions::default()).unwrap_err();
        assert!(matches!(e, CurveFitError::R0AtBound { .. }), "{e}");
    }

    #[test]
    fn too_few_points() {
        let sel = selection(curve(|s| s * s, 0.05, 3));
        let e = fit_pull(&sel, GAP, 0.5, &FitOptions::default()).unwrap_err();
        assert!(matches!(
            e,
            CurveFitError::TooFewPoints {
                n: 2,
                needed: 3,
                ..
            }
        ));
        assert!(e.to_string().contains("at least 3"));
    }

    #[test]
    fn cutoff_prefers_the_bridge_bond_drop() {
        let drop = |inc: usize, s: f64, broke| ForceDrop {
            increment: inc,
            displacement_a: s,
            displacement_before_a: s - 0.02,
            force_before_ev_per_a: 4.0,
            force_after_ev_per_a: 1.0,
            bridge_bond_max_before_a: 1.8,
            bridge_bond_max_after_a: if broke { 3.1 } else { 1.75 },
            bridge_bond_broke: broke,
        };
        let c = cutoff_from_drops(GAP, &[drop(40, 1.5, false), drop(60, 2.0, true)]).unwrap();
        assert_eq!(c.defining_drop, 1);
        assert!((c.r_cut_a - (GAP + 1.99)).abs() < 1e-12);
        assert!((c.r_cut_resolution_a - 0.01).abs() < 1e-12);
        assert!(c.note.contains("wall bond"), "{}", c.note);
        assert!(matches!(
            cutoff_from_drops(GAP, &[drop(40, 1.5, false)]),
            Err(CurveFitError::NoBridgeBondBreak { .. })
        ));
        assert_eq!(cutoff_from_drops(GAP, &[]), Err(CurveFitError::NoForceDrop));
    }
}

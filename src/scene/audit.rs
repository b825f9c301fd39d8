//! The vdW audit of a run ([`super::VdwSpec::audit`]): every recorded state evaluated a
//! second time in another vdW model (as a rule the exact double integral behind a run in the
//! local model), so that a cheap run reports its model error along its own path.
//!
//! Two numbers per state:
//! - `vdw_ev`: the audit model's vdW energy of the run's state, relative to the run's
//!   relaxed state. One evaluation. Because the two models' relaxed states differ a little
//!   (the gap, the free length), the audit model sees the run's relaxed state slightly
//!   pre-stressed, and this difference carries a term linear in the load: on the 6 nm
//!   10-wall piece about 1.1 % of the energy at 1 % strain, 0.5 % at 2 % (`README.md`).
//! - `relaxed_ev` (with `relax`): the audit model's energy minimised from the run's state,
//!   on the run's branch, relative to the audit model's own free relaxation, with the grips
//!   at the same load measured from the audit model's own relaxed length: what a run in the
//!   audit model would record at that load if it took the run's branch. The state handed to
//!   it is the audit's relaxed state plus the run's displacement from its relaxed state.
//!   With bridges, the audit's bridges break by the same law along its own minimisations, so
//!   where they break differently from the run's the audited branch is the audit's own.
//!
//! What fails in an audit (an evaluation, a minimisation that does not converge) is NaN in
//! its value and a line in [`AuditRun::problems`]; it never stops the run.

use std::path::Path;

use super::{Scene, SceneError};
use crate::potential::Rebo;
use crate::shell::loading::{relax_free, solve_with_updates, LoadError};
use crate::shell::loads::Load;
use crate::shell::tube::{EnergyParts, TubeError};
use crate::shell::{RelaxOptions, Termination, Tube, TubeObjective, TubeState};

/// Why an audit could not be set up or an audited state could not be evaluated.
#[derive(Debug, thiserror::Error)]
pub enum AuditError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error("{0}")]
    Failed(String),
}

/// The audit of one recorded state.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AuditValue {
    /// The audit model's vdW energy of the run's state, relative to the run's relaxed
    /// state (eV).
    pub vdw_ev: f64,
    /// The audit model's total energy minimised from the run's state, relative to its own
    /// relaxed state (eV); `None` without `relax` (NaN if that minimisation did not
    /// converge).
    pub relaxed_ev: Option<f64>,
    /// Energy evaluations the audit spent on this state (failed attempts included).
    pub evaluations: usize,
}

impl AuditValue {
    /// Relative to the run's energy `e` of the same state (`e.total()` != 0): how far the
    /// total moves if its vdW energy were the audit model's, and (with `relax`) how far the
    /// audit model's minimised energy lies from it.
    pub fn deviations(&self, e: &EnergyParts) -> (f64, Option<f64>) {
        let total = e.total();
        (
            (self.vdw_ev - e.vdw_ev) / total,
            self.relaxed_ev.map(|r| r / total - 1.0),
        )
    }
}

/// What the relaxed audit keeps between states.
struct Relaxed {
    load: Load,
    options: RelaxOptions,
    /// The run's relaxed state and the audit model's.
    run_zero: Vec<f64>,
    zero: Vec<f64>,
    /// The audit model's total energy at its relaxed state (eV).
    zero_ev: f64,
}

/// The audit of a whole run: one value per recorded state, and what went wrong on the way.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AuditRun {
    pub values: Vec<AuditValue>,
    /// One line per state whose audit failed (its values NaN) or whose minimisation did not
    /// converge (`relaxed_ev` NaN), naming the load. An audit is a measurement: its problems
    /// never stop the run.
    pub problems: Vec<String>,
}

/// The audit model's tube and state along a run.
pub struct VdwAudit {
    tube: Tube,
    state: TubeState,
    /// Its vdW energy at the run's relaxed state (eV).
    zero_vdw_ev: f64,
    relaxed: Option<Relaxed>,
    run: AuditRun,
}

impl VdwAudit {
    /// The audit of `scene` for a run whose relaxed state is `relaxed` (`None` without an
    /// audit). With `relax`, the audit model is relaxed freely from it first.
    pub fn new(
        scene: &Scene,
        path: &Path,
        rebo: &Rebo,
        a0: f64,
        relaxed: &[f64],
    ) -> Result<Option<Self>, AuditError> {
        let Some(spec) = scene.vdw.as_ref().and_then(|v| v.audit.clone()) else {
            return Ok(None);
        };
        let tube = scene.build_audit(&spec, rebo, a0, path)?;
        let err = |e: TubeError| AuditError::Failed(e.to_string());
        let mut state = tube.state().map_err(err)?;
        let zero_vdw_ev = tube.energy(relaxed, &mut state).map_err(err)?.vdw_ev;
        let relaxed = if spec.relax {
            let relax_err = |e: LoadError| AuditError::Failed(format!("free relaxation: {e}"));
            let mut zero = relaxed.to_vec();
            let report = relax_free(&tube, &mut state, &mut zero, &scene.relax_options())
                .map_err(relax_err)?;
            if report.termination != Termination::Converged {
                return Err(AuditError::Failed(format!(
                    "the audit model's free relaxation did not converge: {:?}",
                    report.termination
                )));
            }
            let zero_ev = report.energy_ev;
            let load = Load::new(
                scene.loading.kind(),
                &tube,
                &zero,
                scene.boundary.clamped_rows,
            )
            .map_err(|e| AuditError::Failed(e.to_string()))?;
            let mut options = scene.step_options().relax;
            options.escape = None;
            if let Some(tol) = spec.gradient_rms_tolerance_ev_per_a {
                options.gradient_rms_tolerance_ev_per_a = tol;
            }
            Some(Relaxed {
                load,
                options,
                run_zero: relaxed.to_vec(),
                zero,
                zero_ev,
            })
        } else {
            None
        };
        Ok(Some(Self {
            tube,
            state,
            zero_vdw_ev,
            relaxed,
            run: AuditRun {
                values: Vec::new(),
                problems: Vec::new(),
            },
        }))
    }

    /// Audit the recorded state `dofs` at load `load`; the value is also kept. What fails is
    /// NaN in the value and a line in [`AuditRun::problems`].
    pub fn evaluate(&mut self, dofs: &[f64], load: f64) -> AuditValue {
        let mut problem = |what: String| self.run.problems.push(format!("load {load:.5e}: {what}"));
        let vdw_ev = match self.tube.energy(dofs, &mut self.state) {
            Ok(e) => e.vdw_ev - self.zero_vdw_ev,
            Err(e) => {
                problem(format!("the vdW energy of the state: {e}"));
                f64::NAN
            }
        };
        let mut value = AuditValue {
            vdw_ev,
            relaxed_ev: None,
            evaluations: 1,
        };
        if let Some(r) = &self.relaxed {
            // The run's displacement from its relaxed state, applied to the audit's relaxed
            // state, with the grips at the load of the audit's own relaxed length.
            let mut x: Vec<f64> = dofs
                .iter()
                .zip(&r.run_zero)
                .zip(&r.zero)
                .map(|((d, d0), z)| z + (d - d0))
                .collect();
            r.load.place_grips(&mut x, load);
            let mut obj = TubeObjective::new(&self.tube, std::mem::take(&mut self.state));
            let outcome = solve_with_updates(&mut obj, &mut x, Some(r.load.fixed()), &r.options);
            value.evaluations += obj.evaluations;
            self.state = obj.state;
            let iterations = outcome.as_ref().map_or(0, |(report, _)| report.iterations);
            value.relaxed_ev = Some(match outcome {
                Ok((report, _)) if report.termination == Termination::Converged => {
                    report.energy_ev - r.zero_ev
                }
                Ok((report, _)) => {
                    problem(format!(
                        "the minimisation did not converge: {:?} after {} iterations",
                        report.termination, report.iterations
                    ));
                    f64::NAN
                }
                Err(e) => {
                    problem(format!("the minimisation failed: {e}"));
                    f64::NAN
                }
            });
            // As between load steps: a factor that let a minimisation run long (buckling)
            // no longer matches the geometry.
            if iterations > r.options.refresh_preconditioner_after {
                self.state.invalidate_preconditioner();
            }
        }
        self.run.values.push(value);
        value
    }

    /// The values of every audited state and the problems met.
    pub fn finish(self) -> AuditRun {
        self.run
    }
}

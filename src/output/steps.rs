//! The load-step table of a run (`steps.csv`, `steps.parquet`): one row per recorded
//! equilibrium. Units are in the column names (eV, eV/A, s) except `load` (the scene's load
//! parameter: axial strain, twist per length in rad/A or curvature in 1/A), `load_mid` (the
//! same on the middle half) and `reaction` (the generalised force: axial force on the moving
//! grip in eV/A, positive in compression; torque or bending moment in eV/rad), whose names
//! stay the same for every load ([`crate::shell::loads`]); the next column repeats the
//! reaction in the paper's units (`reaction_nn`, or `torque_nn_nm` / `moment_nn_nm`), the
//! only conversion, made here at export.

use std::path::Path;

use polars::prelude::*;

use super::OutputError;
use crate::morphology::{Morphology, WallMorphology};
use crate::scene::audit::AuditValue;
use crate::shell::loading::StepRecord;
use crate::shell::loads::LoadKind;
use crate::units::{NN_NM_PER_EV, NN_PER_EV_PER_A};

/// The records as a DataFrame (energies relative to the relaxed unloaded state). With a
/// vdW audit (one value per record, [`crate::scene::audit`]), `energy_vdw_audit_ev` follows
/// `energy_vdw_ev`, then `energy_audit_relaxed_ev` if the audit relaxes, and
/// `audit_evaluations` comes last.
pub fn frame(
    kind: LoadKind,
    records: &[StepRecord],
    morphology: &[Morphology],
    audit: Option<&[AuditValue]>,
) -> Result<DataFrame, OutputError> {
    let (si_name, si_factor) = match kind {
        LoadKind::Compression => ("reaction_nn", NN_PER_EV_PER_A),
        LoadKind::Torsion => ("torque_nn_nm", NN_NM_PER_EV),
        LoadKind::Bending | LoadKind::FourPointBending => ("moment_nn_nm", NN_NM_PER_EV),
    };
    let col_f = |name: &str, f: &dyn Fn(&StepRecord) -> f64| {
        Column::new(name.into(), records.iter().map(f).collect::<Vec<f64>>())
    };
    let col_u = |name: &str, f: &dyn Fn(&StepRecord) -> u64| {
        Column::new(name.into(), records.iter().map(f).collect::<Vec<u64>>())
    };
    let mut columns = vec![
        col_u("step", &|r| r.step as u64),
        col_u("target_step", &|r| r.target_step as u64),
        col_f("load", &|r| r.load),
        col_f("energy_ev", &|r| r.energy.total()),
        col_f("energy_intrawall_ev", &|r| r.energy.intrawall_ev),
        col_f("energy_vdw_ev", &|r| r.energy.vdw_ev),
        col_f("energy_bridge_ev", &|r| r.energy.bridge_ev),
        col_f("energy_contact_ev", &|r| r.energy.contact_ev),
        col_f("reaction", &|r| r.reaction),
        col_f(si_name, &|r| r.reaction * si_factor),
        col_f("reaction_bottom", &|r| r.reaction_bottom),
        col_f("load_mid", &|r| r.mid_load),
        col_u("iterations", &|r| r.iterations),
        col_u("evaluations", &|r| r.evaluations as u64),
        col_u("restarts", &|r| r.restarts as u64),
        Column::new(
            "converged".into(),
            records.iter().map(|r| r.converged).collect::<Vec<bool>>(),
        ),
        Column::new(
            "termination".into(),
            records
                .iter()
                .map(|r| format!("{:?}", r.termination))
                .collect::<Vec<String>>(),
        ),
        col_f("gradient_rms_ev_per_a", &|r| r.gradient_rms_ev_per_a),
        col_u("halvings", &|r| r.halvings as u64),
        col_f("wall_time_s", &|r| r.wall_time_s),
        col_f("preconditioner_s", &|r| r.preconditioner_s),
        col_f("bridges_alive", &|r| r.bridges_alive),
        col_u("resolves", &|r| r.resolves as u64),
        col_u("escapes", &|r| r.escapes as u64),
        col_f("lowest_curvature", &|r| r.lowest_curvature),
        Column::new(
            "phase".into(),
            morphology
                .iter()
                .map(|m| m.phase.roman())
                .collect::<Vec<&str>>(),
        ),
        Column::new(
            "ripple_amplitude_max_a".into(),
            morphology
                .iter()
                .map(Morphology::max_ripple_a)
                .collect::<Vec<f64>>(),
        ),
    ];
    if let Some(audit) = audit {
        let at = 1 + columns
            .iter()
            .position(|c| c.name() == "energy_vdw_ev")
            .expect("the frame has energy_vdw_ev");
        let values = |f: &dyn Fn(&AuditValue) -> f64| audit.iter().map(f).collect::<Vec<f64>>();
        columns.insert(
            at,
            Column::new("energy_vdw_audit_ev".into(), values(&|a| a.vdw_ev)),
        );
        if audit.iter().any(|a| a.relaxed_ev.is_some()) {
            columns.insert(
                at + 1,
                Column::new(
                    "energy_audit_relaxed_ev".into(),
                    values(&|a| a.relaxed_ev.unwrap_or(f64::NAN)),
                ),
            );
        }
        columns.push(Column::new(
            "audit_evaluations".into(),
            audit
                .iter()
                .map(|a| a.evaluations as u64)
                .collect::<Vec<u64>>(),
        ));
    }
    Ok(DataFrame::new(records.len(), columns)?)
}

/// The per-wall morphology of every recorded state, one row per (state, wall): `step`,
/// `load`, `wall` (0 = innermost), `amplitude_a`, `rms_deviation_a`, `smooth_amplitude_a`,
/// `periodic_amplitude_a`, `wave_number`, `axial_wavelength_a` (empty when the pattern is
/// uniform along the axis), `helicity`
/// ([`crate::morphology`]).
pub fn morphology_frame(
    records: &[StepRecord],
    morphology: &[Morphology],
) -> Result<DataFrame, OutputError> {
    type Row<'a> = (&'a StepRecord, &'a WallMorphology);
    let rows: Vec<Row> = records
        .iter()
        .zip(morphology)
        .flat_map(|(r, m)| m.walls.iter().map(move |w| (r, w)))
        .collect();
    let col_f = |name: &str, f: &dyn Fn(&Row) -> f64| {
        Column::new(name.into(), rows.iter().map(f).collect::<Vec<f64>>())
    };
    let col_u = |name: &str, f: &dyn Fn(&Row) -> u64| {
        Column::new(name.into(), rows.iter().map(f).collect::<Vec<u64>>())
    };
    let df = DataFrame::new(
        rows.len(),
        vec![
            col_u("step", &|(r, _)| r.step as u64),
            col_f("load", &|(r, _)| r.load),
            col_u("wall", &|(_, w)| w.wall as u64),
            col_f("amplitude_a", &|(_, w)| w.amplitude_a),
            col_f("rms_deviation_a", &|(_, w)| w.rms_deviation_a),
            col_f("smooth_amplitude_a", &|(_, w)| w.smooth_amplitude_a),
            col_f("periodic_amplitude_a", &|(_, w)| w.periodic_amplitude_a),
            col_u("wave_number", &|(_, w)| w.wave_number as u64),
            Column::new(
                "axial_wavelength_a".into(),
                rows.iter()
                    .map(|(_, w)| w.axial_wavelength_a)
                    .collect::<Vec<Option<f64>>>(),
            ),
            col_f("helicity", &|(_, w)| w.helicity),
        ],
    )?;
    Ok(df)
}

/// Write `steps.csv`, `steps.parquet`, `morphology.csv` and `morphology.parquet` into
/// `dir`.
pub fn write(
    dir: &Path,
    kind: LoadKind,
    records: &[StepRecord],
    morphology: &[Morphology],
    audit: Option<&[AuditValue]>,
) -> Result<(), OutputError> {
    // Each file is written beside its final name and renamed into place, so that a run
    // stopped while it rewrites its tables (they are rewritten after every step) leaves the
    // previous complete table, never a truncated one.
    let write_err = |path: &Path, cause| OutputError::Write {
        path: path.to_path_buf(),
        cause,
    };
    for (stem, mut df) in [
        ("steps", frame(kind, records, morphology, audit)?),
        ("morphology", morphology_frame(records, morphology)?),
    ] {
        for ext in ["csv", "parquet"] {
            let path = dir.join(format!("{stem}.{ext}"));
            let tmp = dir.join(format!(".{stem}.{ext}.tmp"));
            let file = std::fs::File::create(&tmp).map_err(|e| write_err(&tmp, e))?;
            if ext == "csv" {
                CsvWriter::new(file)
                    .include_header(true)
                    .with_float_precision(Some(10))
                    .finish(&mut df)?;
            } else {
                ParquetWriter::new(file).finish(&mut df)?;
            }
            std::fs::rename(&tmp, &path).map_err(|e| write_err(&path, e))?;
        }
    }
    Ok(())
}

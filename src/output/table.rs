//! The calibrated bridge parameters in the paper's units beside the published Table 1.
//!
//! One row per calibrated bridge type; column names carry their unit. Conversions from the
//! internal eV / A / rad happen here and only here, with the constants of [`crate::units`].
//! `*_rel_diff` = fit / Table 1 - 1.

use crate::calibration::params::{BridgeParams, BridgeParamsFile};
use crate::calibration::table1::{self, Table1Row};
use crate::calibration::BridgeType;
use crate::units::{AJ_PER_EV, AJ_PER_NM2_PER_EV_PER_A2, AJ_PER_RAD2_PER_EV_PER_RAD2, NM_PER_A};
use polars::prelude::*;

/// The comparison and what it was made from.
#[derive(Debug, Clone)]
pub struct ComparisonTable {
    pub frame: DataFrame,
    pub caption: String,
    pub params_file: String,
    pub date_of_fit: String,
    pub cntqc_version: String,
}

/// The calibrated law of one bridge type in the paper's units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperUnits {
    pub r0_nm: f64,
    pub r0_std_err_nm: f64,
    pub k_r_aj_per_nm2: f64,
    pub k_r_std_err_aj_per_nm2: f64,
    pub k_r_plain_aj_per_nm2: f64,
    pub k_theta_aj_per_rad2: f64,
    pub k_theta_std_err_aj_per_rad2: f64,
    pub r_cut_nm: f64,
    pub r_cut_resolution_nm: f64,
}

impl PaperUnits {
    pub fn of(p: &BridgeParams) -> Self {
        Self {
            r0_nm: p.r0_a * NM_PER_A,
            r0_std_err_nm: p.r0_std_err_a * NM_PER_A,
            k_r_aj_per_nm2: p.k_r_ev_per_a2 * AJ_PER_NM2_PER_EV_PER_A2,
            k_r_std_err_aj_per_nm2: p.k_r_std_err_ev_per_a2 * AJ_PER_NM2_PER_EV_PER_A2,
            k_r_plain_aj_per_nm2: p.plain_curvature.k_r_ev_per_a2 * AJ_PER_NM2_PER_EV_PER_A2,
            k_theta_aj_per_rad2: p.k_theta_ev_per_rad2 * AJ_PER_RAD2_PER_EV_PER_RAD2,
            k_theta_std_err_aj_per_rad2: p.k_theta_std_err_ev_per_rad2
                * AJ_PER_RAD2_PER_EV_PER_RAD2,
            r_cut_nm: p.r_cut_a * NM_PER_A,
            r_cut_resolution_nm: p.r_cut_resolution_a * NM_PER_A,
        }
    }
}

/// fit / reference - 1.
pub fn rel_diff(fit: f64, reference: f64) -> f64 {
    fit / reference - 1.0
}

/// The column names, in order.
pub const COLUMNS: [&str; 22] = [
    "bridge",
    "table1_row",
    "cutoff",
    "r0_nm",
    "r0_std_err_nm",
    "r0_table1_nm",
    "r0_rel_diff",
    "k_r_aj_per_nm2",
    "k_r_std_err_aj_per_nm2",
    "k_r_table1_aj_per_nm2",
    "k_r_rel_diff",
    "k_r_plain_aj_per_nm2",
    "k_r_plain_over_k_r",
    "k_theta_aj_per_rad2",
    "k_theta_std_err_aj_per_rad2",
    "k_theta_table1_aj_per_rad2",
    "k_theta_rel_diff",
    "r_cut_nm",
    "r_cut_resolution_nm",
    "r_cut_table1_nm",
    "r_cut_rel_diff",
    "pull_rms_residual_aj",
];

/// One row before it becomes columns.
struct Row<'a> {
    bridge: BridgeType,
    params: &'a BridgeParams,
    fit: PaperUnits,
    paper: Table1Row,
    label: &'static str,
}

/// Build the comparison of `params` (read from `params_file`) with Table 1.
pub fn comparison(
    params: &BridgeParamsFile,
    params_file: &str,
) -> Result<ComparisonTable, PolarsError> {
    let rows: Vec<Row> = params
        .bridges
        .iter()
        .map(|(&bridge, p)| {
            let (paper, label) = table1::reference_for(bridge);
            Row {
                bridge,
                params: p,
                fit: PaperUnits::of(p),
                paper,
                label,
            }
        })
        .collect();
    let text = |name: &str, f: fn(&Row) -> String| {
        Column::new(name.into(), rows.iter().map(f).collect::<Vec<_>>())
    };
    let num = |name: &str, f: fn(&Row) -> f64| {
        Column::new(name.into(), rows.iter().map(f).collect::<Vec<_>>())
    };
    let [c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11, c12, c13, c14, c15, c16, c17, c18, c19, c20, c21] =
        COLUMNS;
    let columns = vec![
        text(c0, |r| r.bridge.id().to_owned()),
        text(c1, |r| r.label.to_owned()),
        text(c2, |r| r.params.cutoff.clone()),
        num(c3, |r| r.fit.r0_nm),
        num(c4, |r| r.fit.r0_std_err_nm),
        num(c5, |r| r.paper.r0_nm),
        num(c6, |r| rel_diff(r.fit.r0_nm, r.paper.r0_nm)),
        num(c7, |r| r.fit.k_r_aj_per_nm2),
        num(c8, |r| r.fit.k_r_std_err_aj_per_nm2),
        num(c9, |r| r.paper.k_r_aj_per_nm2),
        num(c10, |r| {
            rel_diff(r.fit.k_r_aj_per_nm2, r.paper.k_r_aj_per_nm2)
        }),
        num(c11, |r| r.fit.k_r_plain_aj_per_nm2),
        num(c12, |r| r.fit.k_r_plain_aj_per_nm2 / r.fit.k_r_aj_per_nm2),
        num(c13, |r| r.fit.k_theta_aj_per_rad2),
        num(c14, |r| r.fit.k_theta_std_err_aj_per_rad2),
        num(c15, |r| r.paper.k_theta_aj_per_rad2),
        num(c16, |r| {
            rel_diff(r.fit.k_theta_aj_per_rad2, r.paper.k_theta_aj_per_rad2)
        }),
        num(c17, |r| r.fit.r_cut_nm),
        num(c18, |r| r.fit.r_cut_resolution_nm),
        num(c19, |r| r.paper.r_cut_nm),
        num(c20, |r| rel_diff(r.fit.r_cut_nm, r.paper.r_cut_nm)),
        num(c21, |r| r.params.pull_fit.rms_residual_ev * AJ_PER_EV),
    ];
    let frame = DataFrame::new(rows.len(), columns)?;
    Ok(ComparisonTable {
        frame,
        caption: format!(
            "Calibrated bridge laws (cntqc fit of {}, convention: r_0 from the pre-strain energy) beside Table 1 of the paper. \
             r in nm, k_r in aJ/nm^2, k_theta in aJ/rad^2; *_rel_diff = fit / Table 1 - 1; k_r_plain is the plain curvature of the pulling energy at s = 0. \
             The paper's sp2 row is its parallel orientation; sp2_perpendicular is compared with it too.",
            params.records_dir
        ),
        params_file: params_file.to_owned(),
        date_of_fit: params.date_of_fit.clone(),
        cntqc_version: params.cntqc_version.clone(),
    })
}

/// A table cell as the renderers see it.
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    Text(String),
    Number(f64),
    Null,
}

/// The cells of row `i`, in column order.
pub fn row_cells(frame: &DataFrame, i: usize) -> Result<Vec<Cell>, PolarsError> {
    frame
        .columns()
        .iter()
        .map(|c| {
            Ok(match c.get(i)? {
                AnyValue::Null => Cell::Null,
                AnyValue::Float64(x) => Cell::Number(x),
                AnyValue::String(s) => Cell::Text(s.to_owned()),
                AnyValue::StringOwned(s) => Cell::Text(s.to_string()),
                other => Cell::Text(other.to_string()),
            })
        })
        .collect()
}

/// The column names of `frame`.
pub fn column_names(frame: &DataFrame) -> Vec<String> {
    frame
        .get_column_names()
        .into_iter()
        .map(|n| n.to_string())
        .collect()
}

/// `x` with `digits` significant digits, fixed-point where that reads well.
pub fn significant(x: f64, digits: usize) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let exponent = x.abs().log10().floor() as i32;
    if !(-4..6).contains(&exponent) {
        return format!("{:.*e}", digits.saturating_sub(1), x);
    }
    let decimals = (digits as i32 - 1 - exponent).max(0) as usize;
    format!("{x:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn significant_digits() {
        assert_eq!(significant(43.3123, 4), "43.31");
        assert_eq!(significant(0.0281234, 3), "0.0281");
        assert_eq!(significant(-0.5, 3), "-0.500");
        assert_eq!(significant(1.5e-7, 3), "1.50e-7");
        assert_eq!(significant(0.0, 3), "0");
    }
}

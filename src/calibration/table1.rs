//! The published bridge-law preset: Table 1 of the seed paper (the multiscale study of
//! covalently bridged MWCNTs that cntqc reproduces), as transcribed in PHYSICS.md section 3.
//!
//! These are the paper's numbers in the paper's units (nm, aJ, rad). A fit is compared against
//! them, never copied into them. The paper calibrates the sp2 bridge in the orientation with
//! the vacancies parallel to the axis (`sp2_parallel`) and reports the perpendicular one as
//! similar; cntqc compares `sp2_perpendicular` against the same row, labelled as such.

use super::BridgeType;

/// One row of Table 1, in the paper's units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table1Row {
    /// Row label as printed in the paper.
    pub label: &'static str,
    pub r0_nm: f64,
    pub theta0_rad: f64,
    pub k_r_aj_per_nm2: f64,
    pub k_theta_aj_per_rad2: f64,
    pub r_cut_nm: f64,
}

impl Table1Row {
    /// The row as a bridge law in cntqc's units (A, eV, rad).
    pub fn law(&self) -> super::law::BridgeLaw {
        use crate::units::{AJ_PER_EV, AJ_PER_NM2_PER_EV_PER_A2, NM_PER_A};
        super::law::BridgeLaw {
            r0_a: self.r0_nm / NM_PER_A,
            k_r_ev_per_a2: self.k_r_aj_per_nm2 / AJ_PER_NM2_PER_EV_PER_A2,
            k_theta_ev_per_rad2: self.k_theta_aj_per_rad2 / AJ_PER_EV,
            r_cut_a: self.r_cut_nm / NM_PER_A,
        }
    }
}

/// Table 1, row sp3.
pub const SP3: Table1Row = Table1Row {
    label: "sp3",
    r0_nm: 0.28,
    theta0_rad: 0.0,
    k_r_aj_per_nm2: 43.31,
    k_theta_aj_per_rad2: 2.20,
    r_cut_nm: 0.52,
};

/// Table 1, row sp2 (calibrated by the paper in the parallel orientation).
pub const SP2: Table1Row = Table1Row {
    label: "sp2",
    r0_nm: 0.28,
    theta0_rad: 0.0,
    k_r_aj_per_nm2: 34.60,
    k_theta_aj_per_rad2: 2.54,
    r_cut_nm: 0.57,
};

/// The Table 1 row a calibrated bridge type is compared with, and how that comparison is
/// labelled (the perpendicular sp2 bridge is compared with the paper's parallel one).
pub const fn reference_for(bridge: BridgeType) -> (Table1Row, &'static str) {
    match bridge {
        BridgeType::Sp3 => (SP3, "sp3"),
        BridgeType::Sp2Parallel => (SP2, "sp2 (parallel; as calibrated in the paper)"),
        BridgeType::Sp2Perpendicular => (SP2, "sp2 (paper's parallel row; this is perpendicular)"),
    }
}

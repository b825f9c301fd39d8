//! Bridge-law calibration (stage two): records from LAMMPS, argmin fits, parameter file.
//!
//! Data flows one way: [`records`] (strict reader of the stage-one CSV + JSON records, the
//! contract in `calibration/RECORDS.md`) -> [`fit`] (the bridge law of [`law`] fitted to the
//! pulling and shearing curves) -> [`params`] (the `bridge_params.json` schema). The published
//! Table 1 preset that fits are compared against lives in [`table1`].
//!
//! No polars and no clap here; units are eV, Angstrom and radians throughout.

pub mod fit;
pub mod law;
pub mod params;
pub mod records;
pub mod table1;

use serde::{Deserialize, Serialize};
use std::fmt;

/// The bridge types stage one builds (PHYSICS.md section 3, Fig. 2 of the paper).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BridgeType {
    /// Interstitial carbon, two bonds to each wall.
    Sp3,
    /// Facing vacancies oriented parallel to the axis: the orientation the paper calibrates.
    Sp2Parallel,
    /// Facing vacancies oriented perpendicular to the axis.
    Sp2Perpendicular,
}

impl BridgeType {
    pub const ALL: [BridgeType; 3] = [Self::Sp3, Self::Sp2Parallel, Self::Sp2Perpendicular];

    /// The identifier used in record file names and in `bridge_params.json`.
    pub const fn id(self) -> &'static str {
        match self {
            Self::Sp3 => "sp3",
            Self::Sp2Parallel => "sp2_parallel",
            Self::Sp2Perpendicular => "sp2_perpendicular",
        }
    }

    pub fn from_id(id: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.id() == id)
    }
}

impl fmt::Display for BridgeType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.id())
    }
}

/// The two loadings of stage one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Normal pulling: `displacement_a` is the separation s added to the wall gap.
    Pull,
    /// Shearing: `displacement_a` is the relative axial displacement u of the two walls.
    Shear,
}

impl Mode {
    pub const ALL: [Mode; 2] = [Self::Pull, Self::Shear];

    pub const fn id(self) -> &'static str {
        match self {
            Self::Pull => "pull",
            Self::Shear => "shear",
        }
    }

    pub fn from_id(id: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.id() == id)
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.id())
    }
}

/// How to regenerate records, quoted by every error that asks for new records.
pub(crate) const RERUN_STAGE_ONE: &str =
    "rerun stage one (`make calibrate`, i.e. `python -m cntqc_calib run`)";

//! `bridge_params.json`: the fitted bridge laws, in eV, Angstrom and radians, with the fit
//! diagnostics and the provenance of the records they came from.
//!
//! Strict on load (unknown fields, a wrong schema version, non-finite or unphysical values are
//! errors that name the file and field); written via a temporary file in the same directory
//! and a rename, so a `bridge_params.json` that exists is always complete.

use super::fit::{BridgeFit, Calibration, FitEndReason, ForceDrop, RefinementStop, Selection};
use super::law::BridgeLaw;
use super::records::{Record, RunProvenance};
use super::BridgeType;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The value of the `schema` field.
pub const SCHEMA: &str = "cntqc/bridge_params";
/// The schema version this build reads and writes.
pub const SCHEMA_VERSION: u32 = 1;
/// The value of the `convention` field: how r_0 and k_r are defined.
pub const CONVENTION: &str = "paper: E_pre = e_walls_frozen_ev - e_relaxed_ev (pulling record) = k_r/2 (gap_a - r0_a)^2 with r0_a < gap_a; \
E(s) - E(0) fitted by k_r/2 [(gap_a + s - r0_a)^2 - (gap_a - r0_a)^2] (least squares in r0_a, k_r from the E_pre constraint) over converged increments before the break; \
k_theta from shearing with r = sqrt(gap_a^2 + u^2), theta = atan(u/gap_a) after subtracting the radial part; \
r_cut_a = gap_a + midpoint of the pulling increment over which the force drops as the bridge bond breaks; \
plain_curvature: d^2 E/ds^2 at s = 0 (reported, not used)";

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeParamsFile {
    pub schema: String,
    pub schema_version: u32,
    pub units: Units,
    pub convention: String,
    pub cntqc_version: String,
    /// When the fit ran (ISO 8601 UTC).
    pub date_of_fit: String,
    pub records_dir: String,
    pub bridges: BTreeMap<BridgeType, BridgeParams>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Units {
    pub length: String,
    pub energy: String,
    pub angle: String,
}

impl Default for Units {
    fn default() -> Self {
        Self {
            length: "A".to_owned(),
            energy: "eV".to_owned(),
            angle: "rad".to_owned(),
        }
    }
}

/// One bridge type's law and how it was obtained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeParams {
    pub r0_a: f64,
    pub r0_std_err_a: f64,
    pub k_r_ev_per_a2: f64,
    pub k_r_std_err_ev_per_a2: f64,
    pub theta0_rad: f64,
    pub k_theta_ev_per_rad2: f64,
    pub k_theta_std_err_ev_per_rad2: f64,
    pub r_cut_a: f64,
    /// Half the pulling increment over which the bridge bond broke.
    pub r_cut_resolution_a: f64,
    /// Material gap d of the records.
    pub gap_a: f64,
    /// Pre-strain energy E_pre = e_walls_frozen_ev - e_relaxed_ev.
    pub e_pre_ev: f64,
    /// `mtb-g2` or `stock`.
    pub cutoff: String,
    pub plain_curvature: PlainCurvatureReport,
    pub pull_fit: PullFitReport,
    pub shear_fit: ShearFitReport,
    pub pull_force_drops: Vec<ForceDropReport>,
    /// Which force drop defines r_cut, and what the others were.
    pub r_cut_note: String,
    pub warnings: Vec<String>,
    pub provenance: BridgeProvenance,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlainCurvatureReport {
    pub k_r_ev_per_a2: f64,
    pub k_r_std_err_ev_per_a2: Option<f64>,
    pub slope_ev_per_a: f64,
    pub n_points: usize,
    pub s_max_a: f64,
    pub rms_residual_ev: f64,
}

/// Which increments entered a fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelectionReport {
    /// Points with displacement > 0 in the fit.
    pub n_points: usize,
    pub n_excluded_unconverged: usize,
    pub n_excluded_after_break: usize,
    pub fit_end_increment: Option<usize>,
    pub fit_end_reason: FitEndReason,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PullFitReport {
    pub selection: SelectionReport,
    pub s_max_a: f64,
    pub rms_residual_ev: f64,
    pub max_abs_residual_ev: f64,
    pub brent_iterations: u64,
    pub refinement_iterations: u32,
    pub refinement_stop: RefinementStop,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShearFitReport {
    pub selection: SelectionReport,
    pub u_max_a: f64,
    pub theta_max_rad: f64,
    pub rms_residual_ev: f64,
    pub max_abs_residual_ev: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceDropReport {
    /// First increment with the dropped force.
    pub increment: usize,
    pub displacement_a: f64,
    pub displacement_before_a: f64,
    pub force_before_ev_per_a: f64,
    pub force_after_ev_per_a: f64,
    pub bridge_bond_max_before_a: f64,
    pub bridge_bond_max_after_a: f64,
    pub bridge_bond_broke: bool,
    pub defines_r_cut: bool,
}

impl ForceDropReport {
    fn of(d: &ForceDrop, defines_r_cut: bool) -> Self {
        Self {
            increment: d.increment,
            displacement_a: d.displacement_a,
            displacement_before_a: d.displacement_before_a,
            force_before_ev_per_a: d.force_before_ev_per_a,
            force_after_ev_per_a: d.force_after_ev_per_a,
            bridge_bond_max_before_a: d.bridge_bond_max_before_a,
            bridge_bond_max_after_a: d.bridge_bond_max_after_a,
            bridge_bond_broke: d.bridge_bond_broke,
            defines_r_cut,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeProvenance {
    pub pull: RecordProvenance,
    pub shear: RecordProvenance,
}

/// Where one record came from: its files (with their sha256) and the run metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordProvenance {
    pub csv_file: String,
    pub csv_sha256: String,
    pub json_file: String,
    pub json_sha256: String,
    pub chiralities: Vec<[u32; 2]>,
    pub length_a: f64,
    pub n_atoms: u64,
    /// The run metadata of stage one, verbatim.
    pub run: RunProvenance,
}

impl RecordProvenance {
    fn of(record: &Record) -> Self {
        Self {
            csv_file: record.csv_path.display().to_string(),
            csv_sha256: record.csv_sha256.clone(),
            json_file: record.json_path.display().to_string(),
            json_sha256: record.json_sha256.clone(),
            chiralities: record.meta.chiralities.clone(),
            length_a: record.meta.length_a,
            n_atoms: record.meta.n_atoms,
            run: record.meta.provenance.clone(),
        }
    }
}

impl SelectionReport {
    fn of(s: &Selection) -> Self {
        Self {
            n_points: s.loaded().count(),
            n_excluded_unconverged: s.n_excluded_unconverged,
            n_excluded_after_break: s.n_excluded_after_end,
            fit_end_increment: s.end_increment,
            fit_end_reason: s.end_reason,
        }
    }
}

impl BridgeParams {
    pub fn from_fit(f: &BridgeFit) -> Self {
        let (p, c, s) = (&f.pull_fit, &f.plain_curvature, &f.shear_fit);
        Self {
            r0_a: p.r0_a,
            r0_std_err_a: p.r0_std_err_a,
            k_r_ev_per_a2: p.k_r_ev_per_a2,
            k_r_std_err_ev_per_a2: p.k_r_std_err_ev_per_a2,
            theta0_rad: 0.0,
            k_theta_ev_per_rad2: s.k_theta_ev_per_rad2,
            k_theta_std_err_ev_per_rad2: s.k_theta_std_err_ev_per_rad2,
            r_cut_a: f.cutoff.r_cut_a,
            r_cut_resolution_a: f.cutoff.r_cut_resolution_a,
            gap_a: f.gap_a,
            e_pre_ev: f.e_pre_ev,
            cutoff: f.pull.meta.cutoff.clone(),
            plain_curvature: PlainCurvatureReport {
                k_r_ev_per_a2: c.k_r_ev_per_a2,
                k_r_std_err_ev_per_a2: c.k_r_std_err_ev_per_a2,
                slope_ev_per_a: c.slope_ev_per_a,
                n_points: c.n_points,
                s_max_a: c.s_max_a,
                rms_residual_ev: c.rms_residual_ev,
            },
            pull_fit: PullFitReport {
                selection: SelectionReport::of(&f.pull_selection),
                s_max_a: p.s_max_a,
                rms_residual_ev: p.rms_residual_ev,
                max_abs_residual_ev: p.max_abs_residual_ev,
                brent_iterations: p.brent_iterations,
                refinement_iterations: p.refinement_iterations,
                refinement_stop: p.refinement_stop,
            },
            shear_fit: ShearFitReport {
                selection: SelectionReport::of(&f.shear_selection),
                u_max_a: s.u_max_a,
                theta_max_rad: s.theta_max_rad,
                rms_residual_ev: s.rms_residual_ev,
                max_abs_residual_ev: s.max_abs_residual_ev,
            },
            pull_force_drops: f
                .pull_drops
                .iter()
                .enumerate()
                .map(|(i, d)| ForceDropReport::of(d, i == f.cutoff.defining_drop))
                .collect(),
            r_cut_note: f.cutoff.note.clone(),
            warnings: f.warnings.clone(),
            provenance: BridgeProvenance {
                pull: RecordProvenance::of(&f.pull),
                shear: RecordProvenance::of(&f.shear),
            },
        }
    }

    /// The law these parameters define.
    pub fn law(&self) -> BridgeLaw {
        BridgeLaw {
            r0_a: self.r0_a,
            k_r_ev_per_a2: self.k_r_ev_per_a2,
            k_theta_ev_per_rad2: self.k_theta_ev_per_rad2,
            r_cut_a: self.r_cut_a,
        }
    }
}

impl BridgeParamsFile {
    /// The parameter file of a calibration, dated `date_of_fit` (ISO 8601 UTC).
    pub fn from_calibration(calibration: &Calibration, date_of_fit: String) -> Self {
        Self {
            schema: SCHEMA.to_owned(),
            schema_version: SCHEMA_VERSION,
            units: Units::default(),
            convention: CONVENTION.to_owned(),
            cntqc_version: env!("CARGO_PKG_VERSION").to_owned(),
            date_of_fit,
            records_dir: calibration.records_dir.display().to_string(),
            bridges: calibration
                .bridges
                .iter()
                .map(|f| (f.bridge, BridgeParams::from_fit(f)))
                .collect(),
        }
    }

    /// Read and check a parameter file.
    pub fn load(path: &Path) -> Result<Self, ParamsError> {
        Self::load_with_sha256(path).map(|(file, _)| file)
    }

    /// Read and check a parameter file; also the sha256 of the bytes read (for provenance:
    /// the file is read once).
    pub fn load_with_sha256(path: &Path) -> Result<(Self, String), ParamsError> {
        let text = std::fs::read_to_string(path).map_err(|cause| ParamsError::Io {
            path: path.to_owned(),
            cause,
        })?;
        let sha = super::records::sha256_hex(text.as_bytes());
        Self::parse(&text, path).map(|file| (file, sha))
    }

    /// Parse and check parameter-file text; `path` names it in errors.
    fn parse(text: &str, path: &Path) -> Result<Self, ParamsError> {
        let file: Self = serde_json::from_str(text).map_err(|e| ParamsError::Json {
            path: path.to_owned(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        })?;
        file.validate()
            .map_err(|(field, problem)| ParamsError::Invalid {
                path: path.to_owned(),
                field,
                problem,
            })?;
        Ok(file)
    }

    /// Schema, version, units, and every law finite and physical.
    fn validate(&self) -> Result<(), (String, String)> {
        if self.schema != SCHEMA {
            return Err((
                "schema".into(),
                format!("is `{}`, expected `{SCHEMA}`", self.schema),
            ));
        }
        if self.schema_version != SCHEMA_VERSION {
            return Err((
                "schema_version".into(),
                format!(
                    "is {}, this cntqc reads version {SCHEMA_VERSION}",
                    self.schema_version
                ),
            ));
        }
        if self.units != Units::default() {
            return Err((
                "units".into(),
                "must be {\"length\": \"A\", \"energy\": \"eV\", \"angle\": \"rad\"}".into(),
            ));
        }
        if self.bridges.is_empty() {
            return Err(("bridges".into(), "is empty".into()));
        }
        for (bridge, p) in &self.bridges {
            let field = |name: &str| format!("bridges.{bridge}.{name}");
            for (name, value) in [
                ("r0_a", p.r0_a),
                ("r0_std_err_a", p.r0_std_err_a),
                ("k_r_ev_per_a2", p.k_r_ev_per_a2),
                ("k_r_std_err_ev_per_a2", p.k_r_std_err_ev_per_a2),
                ("theta0_rad", p.theta0_rad),
                ("k_theta_ev_per_rad2", p.k_theta_ev_per_rad2),
                ("k_theta_std_err_ev_per_rad2", p.k_theta_std_err_ev_per_rad2),
                ("r_cut_a", p.r_cut_a),
                ("gap_a", p.gap_a),
                ("e_pre_ev", p.e_pre_ev),
                (
                    "plain_curvature.k_r_ev_per_a2",
                    p.plain_curvature.k_r_ev_per_a2,
                ),
            ] {
                if !value.is_finite() {
                    return Err((field(name), format!("{value} is not finite")));
                }
            }
            for (name, value) in [
                ("k_r_ev_per_a2", p.k_r_ev_per_a2),
                ("k_theta_ev_per_rad2", p.k_theta_ev_per_rad2),
                ("gap_a", p.gap_a),
                ("e_pre_ev", p.e_pre_ev),
            ] {
                if value <= 0.0 {
                    return Err((field(name), format!("{value} is not positive")));
                }
            }
            if !(p.r0_a > 0.0 && p.r0_a < p.gap_a) {
                return Err((
                    field("r0_a"),
                    format!("{} must lie in (0, gap_a = {})", p.r0_a, p.gap_a),
                ));
            }
            if p.r_cut_a <= p.gap_a {
                return Err((
                    field("r_cut_a"),
                    format!("{} must exceed gap_a = {}", p.r_cut_a, p.gap_a),
                ));
            }
            if p.theta0_rad != 0.0 {
                return Err((
                    field("theta0_rad"),
                    "must be 0 (theta_0 = 0 for every bridge type)".into(),
                ));
            }
        }
        Ok(())
    }

    /// Write to `path` atomically: a temporary file in the same directory, flushed to disk,
    /// then renamed over `path`. On error nothing is left behind.
    pub fn write_atomic(&self, path: &Path) -> Result<(), ParamsError> {
        let text = serde_json::to_string_pretty(self).expect("parameters serialise") + "\n";
        write_file_atomic(path, text.as_bytes())
    }
}

/// Write `bytes` to `path` via a temporary sibling file and a rename.
pub fn write_file_atomic(path: &Path, bytes: &[u8]) -> Result<(), ParamsError> {
    let io = |cause| ParamsError::Write {
        path: path.to_owned(),
        cause,
    };
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(io)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "bridge_params.json".to_owned());
    let tmp = dir.join(format!(".{name}.tmp.{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    #[error("{}: cannot read ({cause}). Fix: run `cntqc fit` to create it, or pass `--params FILE`", path.display())]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("{}:{line}:{column}: not a valid bridge parameter file ({message}). Fix: regenerate it with `cntqc fit`; the file is written by cntqc and not meant to be edited", path.display())]
    Json {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{}: field `{field}` {problem}. Fix: regenerate it with `cntqc fit`", path.display())]
    Invalid {
        path: PathBuf,
        field: String,
        problem: String,
    },
    #[error("{}: cannot write ({cause}); nothing was written. Fix: check that the directory is writable, or pass `--out FILE`", path.display())]
    Write {
        path: PathBuf,
        cause: std::io::Error,
    },
}

/// The current time as ISO 8601 UTC (`YYYY-MM-DDThh:mm:ssZ`), or `SOURCE_DATE_EPOCH` (seconds)
/// when that is set, for reproducible files.
pub fn now_iso8601_utc() -> String {
    let secs = std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|s| s.trim().parse::<i64>().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs() as i64)
        });
    iso8601_utc(secs)
}

/// Seconds since the Unix epoch as ISO 8601 UTC (proleptic Gregorian; Howard Hinnant's
/// `civil_from_days`).
pub fn iso8601_utc(secs: i64) -> String {
    let days = secs.div_euclid(86_400);
    let rem = secs.rem_euclid(86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_atomic_write_leaves_nothing_behind() {
        let dir = std::env::temp_dir().join(format!("cntqc-params-{}", std::process::id()));
        let target = dir.join("bridge_params.json");
        // A directory where the file should go: the rename fails.
        std::fs::create_dir_all(target.join("occupied")).unwrap();
        let e = write_file_atomic(&target, b"{}").unwrap_err();
        assert!(e.to_string().contains("nothing was written"), "{e}");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("bridge_params.json")]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn iso_dates() {
        assert_eq!(iso8601_utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(iso8601_utc(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(iso8601_utc(1_700_000_000), "2023-11-14T22:13:20Z");
    }
}

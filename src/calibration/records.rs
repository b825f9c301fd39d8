//! Strict reader of the stage-one calibration records (`calibration/RECORDS.md`, the contract).
//!
//! Per bridge type and mode two files: `<bridge>_<mode>.csv` (one row per load increment) and
//! `<bridge>_<mode>.json` (metadata of the same run). The CSV format is fixed, so it is parsed
//! by hand: a header naming every required column (in any order; extra columns are ignored),
//! then one comma-separated row per increment, every line ending in a newline (stage one writes
//! via a temporary file and a rename, so a file without a final newline is truncated).
//! Every problem is a [`RecordsError`] naming the file, line and column, and saying how to fix
//! it.

use super::{BridgeType, Mode, RERUN_STAGE_ONE};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The required CSV columns, in the order RECORDS.md lists them.
pub const COLUMNS: [&str; 9] = [
    "increment",
    "displacement_a",
    "energy_ev",
    "force_ev_per_a",
    "bridge_bond_max_a",
    "bridge_bond_min_a",
    "iterations",
    "converged",
    "broken",
];

/// One load increment (one CSV row). Increment 0 is the relaxed, unloaded structure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Increment {
    pub increment: usize,
    /// Pull: separation s added to the wall gap; shear: relative axial displacement u (A).
    pub displacement_a: f64,
    /// Total potential energy of the relaxed system (eV).
    pub energy_ev: f64,
    /// Generalised force conjugate to the displacement, positive resisting it (eV/A).
    pub force_ev_per_a: f64,
    pub bridge_bond_max_a: f64,
    pub bridge_bond_min_a: f64,
    pub iterations: u64,
    /// The minimiser met its force tolerance (false: it hit the iteration cap).
    pub converged: bool,
    /// True from the increment at which the runner detected the break on.
    pub broken: bool,
}

/// Provenance of one stage-one run, copied verbatim from its metadata into the parameter file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunProvenance {
    pub lammps_version: String,
    pub potential_file: String,
    pub potential_sha256: String,
    pub potential_source_sha256: String,
    pub ase_version: String,
    pub input_hash: String,
    pub git_revision: String,
    /// When stage one ran (ISO 8601 UTC).
    pub date: String,
}

/// `<bridge>_<mode>.json`: the metadata of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct Metadata {
    pub bridge: BridgeType,
    pub mode: Mode,
    /// `mtb-g2` or `stock`: which REBO-II cutoff treatment the run used.
    pub cutoff: String,
    /// Material inter-wall gap d = R_outer - R_inner of the built tube (A).
    pub gap_a: f64,
    pub length_a: f64,
    pub chiralities: Vec<[u32; 2]>,
    pub n_atoms: u64,
    /// Energy of increment 0 (eV).
    pub e_relaxed_ev: f64,
    /// The same atoms with every wall atom held at its built position, only the bridge atoms
    /// and those within 3 A of them relaxed (eV).
    pub e_walls_frozen_ev: f64,
    /// First increment flagged `broken`, if any.
    pub break_increment: Option<usize>,
    /// Displacements at which the force fell by more than half in one increment (A).
    pub force_drops: Vec<f64>,
    pub provenance: RunProvenance,
}

/// One run: its CSV rows, its metadata, and where they came from.
#[derive(Debug, Clone)]
pub struct Record {
    pub csv_path: PathBuf,
    pub json_path: PathBuf,
    pub csv_sha256: String,
    pub json_sha256: String,
    pub increments: Vec<Increment>,
    pub meta: Metadata,
}

/// Everything that can be wrong with the records. Each message names the file (and line and
/// column where there is one) and says how to fix it.
#[derive(Debug, thiserror::Error)]
pub enum RecordsError {
    #[error("records directory {} does not exist or is not readable ({cause}). Fix: {RERUN_STAGE_ONE}, or pass `--records DIR`", dir.display())]
    NoDirectory { dir: PathBuf, cause: std::io::Error },
    #[error("no calibration records (`<bridge>_<pull|shear>.csv` + `.json` for bridge types {}) in {}. Fix: {RERUN_STAGE_ONE}, or pass `--records DIR`", known_ids(), dir.display())]
    NoRecords { dir: PathBuf },
    #[error("{}: missing, but {} exists for the same bridge type. Fix: {RERUN_STAGE_ONE} for bridge `{bridge}` (it writes both modes, CSV and JSON)", path.display(), present.display())]
    MissingFile {
        path: PathBuf,
        present: PathBuf,
        bridge: BridgeType,
    },
    #[error("{}: cannot read ({cause}). Fix: check the file's permissions, or {RERUN_STAGE_ONE}", path.display())]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("{}: not valid UTF-8 text. Fix: {RERUN_STAGE_ONE}", path.display())]
    NotText { path: PathBuf },
    #[error("{}: empty file. Fix: {RERUN_STAGE_ONE}", path.display())]
    Empty { path: PathBuf },
    #[error("{}:{line}: truncated file ({detail}). Fix: {RERUN_STAGE_ONE}; records are written via a temporary file and a rename, so a truncated file means it was copied or edited", path.display())]
    Truncated {
        path: PathBuf,
        line: usize,
        detail: String,
    },
    #[error("{}:1: missing column `{column}` (header has: {}). Fix: the header must name every column of calibration/RECORDS.md ({}); {RERUN_STAGE_ONE}", path.display(), found.join(", "), COLUMNS.join(", "))]
    MissingColumn {
        path: PathBuf,
        column: &'static str,
        found: Vec<String>,
    },
    #[error("{}:1: column `{column}` appears twice in the header. Fix: {RERUN_STAGE_ONE}", path.display())]
    DuplicateColumn { path: PathBuf, column: String },
    #[error("{}: header only, no increments. Fix: {RERUN_STAGE_ONE}", path.display())]
    NoRows { path: PathBuf },
    #[error("{}:{line}: {found} fields, the header has {expected}. Fix: {RERUN_STAGE_ONE}", path.display())]
    FieldCount {
        path: PathBuf,
        line: usize,
        expected: usize,
        found: usize,
    },
    #[error("{}:{line}: column `{column}`: `{value}` is {problem}. Fix: {RERUN_STAGE_ONE}; every field of a record must be {expected}", path.display())]
    BadField {
        path: PathBuf,
        line: usize,
        column: &'static str,
        value: String,
        problem: &'static str,
        expected: &'static str,
    },
    #[error("{}:{line}: column `{column}`: {problem}. Fix: {RERUN_STAGE_ONE}", path.display())]
    Inconsistent {
        path: PathBuf,
        line: usize,
        column: &'static str,
        problem: String,
    },
    #[error("{}:{line}:{column}: malformed JSON ({message}) at `{line_text}`. Fix: {RERUN_STAGE_ONE}; note that JSON has no NaN or Infinity, stage one must write finite numbers or null", path.display())]
    Json {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
        line_text: String,
    },
    #[error("{}: field `{field}`: {problem}. Fix: {RERUN_STAGE_ONE}; the fields are listed in calibration/RECORDS.md", path.display())]
    JsonField {
        path: PathBuf,
        field: &'static str,
        problem: String,
    },
}

fn known_ids() -> String {
    BridgeType::ALL.map(BridgeType::id).join(", ")
}

/// The file stem of the records of one bridge type and mode: `<bridge>_<mode>`.
pub fn stem(bridge: BridgeType, mode: Mode) -> String {
    format!("{}_{}", bridge.id(), mode.id())
}

/// Bridge types with at least one record file in `dir`, and the names of `*_pull.*` /
/// `*_shear.*` files whose bridge type is unknown (returned so the caller can mention them).
pub fn discover(dir: &Path) -> Result<(Vec<BridgeType>, Vec<String>), RecordsError> {
    let entries = std::fs::read_dir(dir).map_err(|cause| RecordsError::NoDirectory {
        dir: dir.to_owned(),
        cause,
    })?;
    let mut found = Vec::new();
    let mut unknown = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|cause| RecordsError::NoDirectory {
            dir: dir.to_owned(),
            cause,
        })?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(stem) = name
            .strip_suffix(".csv")
            .or_else(|| name.strip_suffix(".json"))
        else {
            continue;
        };
        let Some((bridge, _mode)) = Mode::ALL
            .iter()
            .find_map(|m| stem.strip_suffix(&format!("_{}", m.id())).map(|b| (b, *m)))
        else {
            continue;
        };
        match BridgeType::from_id(bridge) {
            Some(b) if !found.contains(&b) => found.push(b),
            Some(_) => {}
            None if !bridge.starts_with('.') => unknown.push(name),
            None => {}
        }
    }
    if found.is_empty() {
        return Err(RecordsError::NoRecords {
            dir: dir.to_owned(),
        });
    }
    found.sort();
    unknown.sort();
    Ok((found, unknown))
}

/// Both records (pull, shear) of one bridge type, requiring all four files.
pub fn read_bridge(dir: &Path, bridge: BridgeType) -> Result<(Record, Record), RecordsError> {
    let paths: Vec<PathBuf> = Mode::ALL
        .iter()
        .flat_map(|&m| ["csv", "json"].map(|ext| dir.join(format!("{}.{ext}", stem(bridge, m)))))
        .collect();
    if let Some(present) = paths.iter().find(|p| p.exists()) {
        if let Some(missing) = paths.iter().find(|p| !p.exists()) {
            return Err(RecordsError::MissingFile {
                path: missing.clone(),
                present: present.clone(),
                bridge,
            });
        }
    }
    Ok((
        read_record(dir, bridge, Mode::Pull)?,
        read_record(dir, bridge, Mode::Shear)?,
    ))
}

/// One record: `<dir>/<bridge>_<mode>.csv` and `.json`, each checked on its own and against
/// each other (file name vs `bridge`/`mode`, `e_relaxed_ev` vs increment 0, the `broken` flags
/// vs `break_increment`).
pub fn read_record(dir: &Path, bridge: BridgeType, mode: Mode) -> Result<Record, RecordsError> {
    let stem = stem(bridge, mode);
    let csv_path = dir.join(format!("{stem}.csv"));
    let json_path = dir.join(format!("{stem}.json"));
    let csv_bytes = read_bytes(&csv_path)?;
    let json_bytes = read_bytes(&json_path)?;
    let increments = parse_csv(&csv_path, &csv_bytes)?;
    let meta = parse_metadata(&json_path, &json_bytes)?;
    if meta.bridge != bridge || meta.mode != mode {
        return Err(RecordsError::JsonField {
            path: json_path,
            field: if meta.bridge != bridge {
                "bridge"
            } else {
                "mode"
            },
            problem: format!(
                "says `{}` / `{}` but the file name says `{bridge}` / `{mode}`",
                meta.bridge, meta.mode
            ),
        });
    }
    check_against_metadata(&csv_path, &json_path, &increments, &meta)?;
    Ok(Record {
        csv_sha256: sha256_hex(&csv_bytes),
        json_sha256: sha256_hex(&json_bytes),
        csv_path,
        json_path,
        increments,
        meta,
    })
}

/// Largest accepted difference between `e_relaxed_ev` and the energy of increment 0 (eV):
/// the two come from the same relaxed structure, so they differ by output rounding only.
pub const E_RELAXED_TOLERANCE_EV: f64 = 1e-3;

fn check_against_metadata(
    csv_path: &Path,
    json_path: &Path,
    increments: &[Increment],
    meta: &Metadata,
) -> Result<(), RecordsError> {
    let e0 = increments[0].energy_ev;
    if (e0 - meta.e_relaxed_ev).abs() > E_RELAXED_TOLERANCE_EV {
        return Err(RecordsError::JsonField {
            path: json_path.to_owned(),
            field: "e_relaxed_ev",
            problem: format!(
                "{} eV, but increment 0 of {} has energy_ev {e0} eV (must agree within {E_RELAXED_TOLERANCE_EV} eV)",
                meta.e_relaxed_ev,
                csv_path.display()
            ),
        });
    }
    let first_broken = increments.iter().position(|i| i.broken);
    if first_broken != meta.break_increment {
        let show = |x: Option<usize>| x.map_or("null".to_owned(), |i| i.to_string());
        return Err(RecordsError::JsonField {
            path: json_path.to_owned(),
            field: "break_increment",
            problem: format!(
                "{}, but the first row of {} flagged `broken` is increment {}",
                show(meta.break_increment),
                csv_path.display(),
                show(first_broken)
            ),
        });
    }
    Ok(())
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, RecordsError> {
    std::fs::read(path).map_err(|cause| RecordsError::Io {
        path: path.to_owned(),
        cause,
    })
}

/// Lower-case hex sha256 of `bytes` (provenance hashes).
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Parse the text of a records CSV; `path` is only used in error messages.
pub fn parse_csv(path: &Path, bytes: &[u8]) -> Result<Vec<Increment>, RecordsError> {
    let text = std::str::from_utf8(bytes).map_err(|_| RecordsError::NotText {
        path: path.to_owned(),
    })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    if text.trim().is_empty() {
        return Err(RecordsError::Empty {
            path: path.to_owned(),
        });
    }
    let lines: Vec<&str> = text.split('\n').collect();
    // `text` ends with '\n' exactly when the last piece is empty.
    let (last, body) = lines.split_last().expect("split yields at least one piece");
    if !last.is_empty() {
        return Err(RecordsError::Truncated {
            path: path.to_owned(),
            line: lines.len(),
            detail: "the last line does not end with a newline".to_owned(),
        });
    }
    let lines: Vec<&str> = body
        .iter()
        .map(|l| l.strip_suffix('\r').unwrap_or(l))
        .collect();

    let header: Vec<String> = lines[0].split(',').map(|h| h.trim().to_owned()).collect();
    for (i, h) in header.iter().enumerate() {
        if header[..i].contains(h) {
            return Err(RecordsError::DuplicateColumn {
                path: path.to_owned(),
                column: h.clone(),
            });
        }
    }
    let mut index = [0usize; COLUMNS.len()];
    for (slot, column) in index.iter_mut().zip(COLUMNS) {
        *slot =
            header
                .iter()
                .position(|h| h == column)
                .ok_or_else(|| RecordsError::MissingColumn {
                    path: path.to_owned(),
                    column,
                    found: header.clone(),
                })?;
    }
    if lines.len() < 2 {
        return Err(RecordsError::NoRows {
            path: path.to_owned(),
        });
    }

    let mut rows = Vec::with_capacity(lines.len() - 1);
    for (k, line_text) in lines.iter().enumerate().skip(1) {
        let line = k + 1;
        let fields: Vec<&str> = line_text.split(',').map(str::trim).collect();
        if fields.len() != header.len() {
            if k + 1 == lines.len() && fields.len() < header.len() {
                return Err(RecordsError::Truncated {
                    path: path.to_owned(),
                    line,
                    detail: format!(
                        "the last row has {} of {} fields",
                        fields.len(),
                        header.len()
                    ),
                });
            }
            return Err(RecordsError::FieldCount {
                path: path.to_owned(),
                line,
                expected: header.len(),
                found: fields.len(),
            });
        }
        let cell = |c: usize| Cell {
            path,
            line,
            column: COLUMNS[c],
            value: fields[index[c]],
        };
        rows.push(Increment {
            increment: cell(0).integer()? as usize,
            displacement_a: cell(1).real()?,
            energy_ev: cell(2).real()?,
            force_ev_per_a: cell(3).real()?,
            bridge_bond_max_a: cell(4).real()?,
            bridge_bond_min_a: cell(5).real()?,
            iterations: cell(6).integer()?,
            converged: cell(7).boolean()?,
            broken: cell(8).boolean()?,
        });
    }
    check_sequence(path, &rows)?;
    Ok(rows)
}

/// Increments numbered 0, 1, 2, ...; displacement 0 at increment 0 and strictly increasing;
/// `broken` never switching back to false.
fn check_sequence(path: &Path, rows: &[Increment]) -> Result<(), RecordsError> {
    let inconsistent = |k: usize, column, problem: String| RecordsError::Inconsistent {
        path: path.to_owned(),
        line: k + 2,
        column,
        problem,
    };
    for (k, row) in rows.iter().enumerate() {
        if row.increment != k {
            return Err(inconsistent(
                k,
                "increment",
                format!(
                    "is {}, expected {k} (increments count 0, 1, 2, ...)",
                    row.increment
                ),
            ));
        }
        if k == 0 && row.displacement_a != 0.0 {
            return Err(inconsistent(
                k,
                "displacement_a",
                format!(
                    "is {} at increment 0, the relaxed unloaded structure (expected 0)",
                    row.displacement_a
                ),
            ));
        }
        if k > 0 {
            let prev = &rows[k - 1];
            if row.displacement_a <= prev.displacement_a {
                return Err(inconsistent(
                    k,
                    "displacement_a",
                    format!(
                        "{} does not exceed the previous increment's {} (load increments must increase)",
                        row.displacement_a, prev.displacement_a
                    ),
                ));
            }
            if prev.broken && !row.broken {
                return Err(inconsistent(
                    k,
                    "broken",
                    "is false after an increment flagged broken (the flag stays true from the break on)"
                        .to_owned(),
                ));
            }
        }
    }
    Ok(())
}

struct Cell<'a> {
    path: &'a Path,
    line: usize,
    column: &'static str,
    value: &'a str,
}

impl Cell<'_> {
    fn bad(&self, problem: &'static str, expected: &'static str) -> RecordsError {
        RecordsError::BadField {
            path: self.path.to_owned(),
            line: self.line,
            column: self.column,
            value: self.value.to_owned(),
            problem,
            expected,
        }
    }

    fn real(&self) -> Result<f64, RecordsError> {
        const EXPECTED: &str = "a finite decimal number";
        if self.value.is_empty() {
            return Err(self.bad("empty", EXPECTED));
        }
        let x: f64 = self
            .value
            .parse()
            .map_err(|_| self.bad("not a number", EXPECTED))?;
        if !x.is_finite() {
            return Err(self.bad("not finite (NaN or infinite)", EXPECTED));
        }
        Ok(x)
    }

    fn integer(&self) -> Result<u64, RecordsError> {
        const EXPECTED: &str = "a non-negative integer";
        if self.value.is_empty() {
            return Err(self.bad("empty", EXPECTED));
        }
        self.value
            .parse()
            .map_err(|_| self.bad("not a non-negative integer", EXPECTED))
    }

    fn boolean(&self) -> Result<bool, RecordsError> {
        const EXPECTED: &str = "`true` or `false`";
        // Python's str(bool) capitalises; accept any case of the two words, nothing else.
        match self.value.to_ascii_lowercase().as_str() {
            "true" => Ok(true),
            "false" => Ok(false),
            "" => Err(self.bad("empty", EXPECTED)),
            _ => Err(self.bad("not a boolean", EXPECTED)),
        }
    }
}

/// Parse the text of a records JSON; `path` is only used in error messages.
pub fn parse_metadata(path: &Path, bytes: &[u8]) -> Result<Metadata, RecordsError> {
    let text = std::str::from_utf8(bytes).map_err(|_| RecordsError::NotText {
        path: path.to_owned(),
    })?;
    if text.trim().is_empty() {
        return Err(RecordsError::Empty {
            path: path.to_owned(),
        });
    }
    let value: Value = serde_json::from_str(text).map_err(|e| RecordsError::Json {
        path: path.to_owned(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
        line_text: text
            .lines()
            .nth(e.line().saturating_sub(1))
            .unwrap_or("")
            .trim()
            .to_owned(),
    })?;
    let Value::Object(map) = value else {
        return Err(RecordsError::Json {
            path: path.to_owned(),
            line: 1,
            column: 1,
            message: "the top level must be an object".to_owned(),
            line_text: text.lines().next().unwrap_or("").trim().to_owned(),
        });
    };
    let f = Fields { path, map: &map };
    let bridge_id = f.string("bridge")?;
    let bridge = BridgeType::from_id(&bridge_id).ok_or_else(|| {
        f.error(
            "bridge",
            format!(
                "`{bridge_id}` is not a bridge type (expected one of {})",
                known_ids()
            ),
        )
    })?;
    let mode_id = f.string("mode")?;
    let mode = Mode::from_id(&mode_id).ok_or_else(|| {
        f.error(
            "mode",
            format!("`{mode_id}` is not a mode (expected `pull` or `shear`)"),
        )
    })?;
    let cutoff = f.string("cutoff")?;
    if cutoff != "mtb-g2" && cutoff != "stock" {
        return Err(f.error(
            "cutoff",
            format!("`{cutoff}` is not a cutoff treatment (expected `mtb-g2` or `stock`)"),
        ));
    }
    let gap_a = f.real("gap_a")?;
    if gap_a <= 0.0 {
        return Err(f.error("gap_a", format!("{gap_a} A is not a positive gap")));
    }
    let break_increment = match f.get("break_increment")? {
        Value::Null => None,
        v => Some(f.as_integer("break_increment", v)? as usize),
    };
    let force_drops = match f.get("force_drops")? {
        Value::Array(items) => items
            .iter()
            .map(|v| f.as_real("force_drops", v))
            .collect::<Result<_, _>>()?,
        _ => return Err(f.error("force_drops", "must be a list of numbers".to_owned())),
    };
    let chiralities = match f.get("chiralities")? {
        Value::Array(items) if !items.is_empty() => items
            .iter()
            .map(|v| match v {
                Value::Array(nm) if nm.len() == 2 => {
                    let n = f.as_integer("chiralities", &nm[0])?;
                    let m = f.as_integer("chiralities", &nm[1])?;
                    match (u32::try_from(n), u32::try_from(m)) {
                        (Ok(n), Ok(m)) => Ok([n, m]),
                        _ => Err(f.error("chiralities", "index out of range".to_owned())),
                    }
                }
                _ => Err(f.error(
                    "chiralities",
                    "must be a list of [n, m] pairs, e.g. [[5,5],[10,10]]".to_owned(),
                )),
            })
            .collect::<Result<_, _>>()?,
        _ => {
            return Err(f.error(
                "chiralities",
                "must be a non-empty list of [n, m] pairs, e.g. [[5,5],[10,10]]".to_owned(),
            ))
        }
    };
    Ok(Metadata {
        bridge,
        mode,
        cutoff,
        gap_a,
        length_a: f.real("length_a")?,
        chiralities,
        n_atoms: f.integer("n_atoms")?,
        e_relaxed_ev: f.real("e_relaxed_ev")?,
        e_walls_frozen_ev: f.real("e_walls_frozen_ev")?,
        break_increment,
        force_drops,
        provenance: RunProvenance {
            lammps_version: f.string("lammps_version")?,
            potential_file: f.string("potential_file")?,
            potential_sha256: f.string("potential_sha256")?,
            potential_source_sha256: f.string("potential_source_sha256")?,
            ase_version: f.string("ase_version")?,
            input_hash: f.string("input_hash")?,
            git_revision: f.string("git_revision")?,
            date: f.string("date")?,
        },
    })
}

/// Typed access to the fields of a metadata object, with errors naming the field.
struct Fields<'a> {
    path: &'a Path,
    map: &'a serde_json::Map<String, Value>,
}

impl Fields<'_> {
    fn error(&self, field: &'static str, problem: String) -> RecordsError {
        RecordsError::JsonField {
            path: self.path.to_owned(),
            field,
            problem,
        }
    }

    fn get(&self, field: &'static str) -> Result<&Value, RecordsError> {
        self.map
            .get(field)
            .ok_or_else(|| self.error(field, "missing".to_owned()))
    }

    fn string(&self, field: &'static str) -> Result<String, RecordsError> {
        match self.get(field)? {
            Value::String(s) => Ok(s.clone()),
            v => Err(self.error(field, format!("must be a string, found `{v}`"))),
        }
    }

    fn as_real(&self, field: &'static str, v: &Value) -> Result<f64, RecordsError> {
        match v.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            _ => Err(self.error(field, format!("must be a finite number, found `{v}`"))),
        }
    }

    fn real(&self, field: &'static str) -> Result<f64, RecordsError> {
        self.as_real(field, self.get(field)?)
    }

    fn as_integer(&self, field: &'static str, v: &Value) -> Result<u64, RecordsError> {
        v.as_u64().ok_or_else(|| {
            self.error(
                field,
                format!("must be a non-negative integer, found `{v}`"),
            )
        })
    }

    fn integer(&self, field: &'static str) -> Result<u64, RecordsError> {
        self.as_integer(field, self.get(field)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "increment,displacement_a,energy_ev,force_ev_per_a,bridge_bond_max_a,bridge_bond_min_a,iterations,converged,broken\n";

    fn csv(rows: &[&str]) -> String {
        let mut s = HEADER.to_owned();
        for r in rows {
            s.push_str(r);
            s.push('\n');
        }
        s
    }

    fn parse(text: &str) -> Result<Vec<Increment>, RecordsError> {
        parse_csv(Path::new("r/sp3_pull.csv"), text.as_bytes())
    }

    #[test]
    fn reads_a_good_file_with_crlf_and_python_booleans() {
        let text = csv(&[
            "0,0.0,-100.0,0.0,1.6,1.5,10,true,false",
            "1,0.05,-99.9,2.0,1.62,1.5,12,True,False",
        ])
        .replace('\n', "\r\n");
        let rows = parse(&text).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[1].displacement_a, 0.05);
        assert!(rows[1].converged && !rows[1].broken);
    }

    #[test]
    fn columns_in_any_order_extra_columns_ignored() {
        let text = "energy_ev,increment,extra,displacement_a,force_ev_per_a,bridge_bond_max_a,bridge_bond_min_a,iterations,converged,broken\n\
                    -5.5,0,x,0,0,1.6,1.5,3,true,false\n";
        let rows = parse(text).unwrap();
        assert_eq!(rows[0].energy_ev, -5.5);
    }

    #[test]
    fn errors_name_file_line_and_column() {
        let e = parse(&csv(&["0,0.0,nan,0.0,1.6,1.5,10,true,false"])).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(
            e,
            RecordsError::BadField {
                line: 2,
                column: "energy_ev",
                ..
            }
        ));
        assert!(
            msg.contains("r/sp3_pull.csv:2") && msg.contains("energy_ev"),
            "{msg}"
        );

        let e = parse(&csv(&["0,0.0,abc,0.0,1.6,1.5,10,true,false"])).unwrap_err();
        assert!(e.to_string().contains("not a number"), "{e}");
        let e = parse(&csv(&["0,0.0,-1,0.0,1.6,1.5,10,yes,false"])).unwrap_err();
        assert!(matches!(
            e,
            RecordsError::BadField {
                column: "converged",
                ..
            }
        ));
        let e = parse(&csv(&["0,0.0,-1,0.0,1.6,1.5,1.5,true,false"])).unwrap_err();
        assert!(matches!(
            e,
            RecordsError::BadField {
                column: "iterations",
                ..
            }
        ));
        let e = parse(&csv(&["0,0.0,-1,0.0,1.6,1.5,,true,false"])).unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
    }

    #[test]
    fn truncation_is_detected() {
        let full = csv(&[
            "0,0.0,-100.0,0.0,1.6,1.5,10,true,false",
            "1,0.05,-99.9,2.0,1.62,1.5,12,true,false",
        ]);
        let cut = &full[..full.len() - 8];
        let e = parse(cut).unwrap_err();
        assert!(matches!(e, RecordsError::Truncated { line: 3, .. }), "{e}");
        let e = parse(&full[..full.len() - 1]).unwrap_err();
        assert!(matches!(e, RecordsError::Truncated { .. }), "{e}");
        assert!(matches!(parse(""), Err(RecordsError::Empty { .. })));
        assert!(matches!(parse(HEADER), Err(RecordsError::NoRows { .. })));
    }

    #[test]
    fn missing_and_duplicate_columns() {
        let text = HEADER.replace("force_ev_per_a,", "") + "0,0,-1,1.6,1.5,3,true,false\n";
        let e = parse(&text).unwrap_err();
        assert!(matches!(
            e,
            RecordsError::MissingColumn {
                column: "force_ev_per_a",
                ..
            }
        ));
        assert!(e.to_string().contains("force_ev_per_a"));
        let text = HEADER.replace("broken", "broken,energy_ev");
        let e = parse(&text).unwrap_err();
        assert!(matches!(e, RecordsError::DuplicateColumn { .. }));
    }

    #[test]
    fn sequence_checks() {
        let e = parse(&csv(&[
            "0,0.0,-100.0,0.0,1.6,1.5,10,true,false",
            "2,0.05,-99.9,2.0,1.62,1.5,12,true,false",
        ]))
        .unwrap_err();
        assert!(matches!(
            e,
            RecordsError::Inconsistent {
                line: 3,
                column: "increment",
                ..
            }
        ));
        let e = parse(&csv(&[
            "0,0.0,-100.0,0.0,1.6,1.5,10,true,false",
            "1,0.0,-99.9,2.0,1.62,1.5,12,true,false",
        ]))
        .unwrap_err();
        assert!(matches!(
            e,
            RecordsError::Inconsistent {
                column: "displacement_a",
                ..
            }
        ));
        let e = parse(&csv(&[
            "0,0.0,-100.0,0.0,1.6,1.5,10,true,true",
            "1,0.1,-99.9,2.0,1.62,1.5,12,true,false",
        ]))
        .unwrap_err();
        assert!(matches!(
            e,
            RecordsError::Inconsistent {
                column: "broken",
                ..
            }
        ));
    }

    #[test]
    fn json_syntax_error_shows_the_line() {
        let text = "{\n  \"bridge\": \"sp3\",\n  \"gap_a\": NaN\n}\n";
        let e = parse_metadata(Path::new("r/sp3_pull.json"), text.as_bytes()).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, RecordsError::Json { line: 3, .. }), "{msg}");
        assert!(
            msg.contains("gap_a") && msg.contains("r/sp3_pull.json:3"),
            "{msg}"
        );
    }
}

//! The sweep file: which base scenes (one per load) and which bridge types and densities
//! to cross. Parsed strictly; every error names the file and the field.
//!
//! ```json
//! {
//!   "name": "reduced",
//!   "description": "sp3 at 0, 2 and 4 % under torsion and compression",
//!   "loads": [
//!     {"name": "torsion", "scene": "../scenes/mwcnt10_torsion.json"},
//!     {"name": "compression", "scene": "../scenes/mwcnt10_compression.json",
//!      "patch": {"loading": {"max_strain": 0.035, "steps": 14}}}
//!   ],
//!   "bridge_types": ["sp3"],
//!   "densities": [0.0, 0.02, 0.04],
//!   "params": "calibrated",
//!   "seeds": [1, 2, 3],
//!   "slurm": {"time": "04:00:00", "cpus_per_task": 2, "mem": "8G"}
//! }
//! ```
//!
//! Scene paths are relative to the sweep file. `patch` is a JSON merge patch (RFC 7386)
//! applied to the base scene: objects merge key by key, `null` removes a key, anything
//! else replaces. A density of 0 is the non-bridged tube (one case per load, whatever the
//! bridge types); every other density is crossed with every bridge type.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde_json::Value;

use crate::calibration::BridgeType;

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("cannot read {}: {cause}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        cause: std::io::Error,
    },
    #[error("sweep {}: field `{field}`: {message}", path.display())]
    Field {
        path: PathBuf,
        field: String,
        message: String,
    },
    #[error("cannot write {}: {cause}. Fix: choose a writable --out directory", path.display())]
    Write {
        path: PathBuf,
        #[source]
        cause: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Plan { path: PathBuf, message: String },
}

/// One load of the sweep: a base scene and an optional merge patch.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadEntry {
    /// Short identifier used in case names (`torsion`, `compression_4pct`, ...).
    pub name: String,
    /// Base scene file, relative to the sweep file.
    pub scene: PathBuf,
    /// JSON merge patch applied to the base scene (RFC 7386).
    #[serde(default)]
    pub patch: Option<Value>,
}

/// Resources of one Slurm array task.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmSpec {
    #[serde(default = "default_time")]
    pub time: String,
    #[serde(default = "default_cpus")]
    pub cpus_per_task: usize,
    #[serde(default = "default_mem")]
    pub mem: String,
    #[serde(default)]
    pub partition: Option<String>,
}

fn default_time() -> String {
    "04:00:00".into()
}
fn default_cpus() -> usize {
    2
}
fn default_mem() -> String {
    "8G".into()
}

impl Default for SlurmSpec {
    fn default() -> Self {
        Self {
            time: default_time(),
            cpus_per_task: default_cpus(),
            mem: default_mem(),
            partition: None,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// The sweep's name: its default directory is `sweeps/<name>`.
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub loads: Vec<LoadEntry>,
    #[serde(default)]
    pub bridge_types: Vec<BridgeType>,
    /// Bridges per reference cell of each pair's master wall (0.02 = 2 %).
    pub densities: Vec<f64>,
    /// The bridge law of every bridged case (`calibrated`, `paper`, `plain_curvature` or a
    /// parameter file relative to the sweep file).
    #[serde(default = "default_params")]
    pub params: String,
    /// Imperfection seeds: every case once per seed (named `<case>_seed<n>`, the base
    /// scene's `imperfection.seed` replaced), for post-buckling ensembles; empty: the base
    /// scene's own seed.
    #[serde(default)]
    pub seeds: Vec<u64>,
    #[serde(default)]
    pub slurm: SlurmSpec,
}

fn default_params() -> String {
    "calibrated".into()
}

/// A name usable in file names and make targets: lower-case letters, digits, `_` and `-`.
pub fn is_plain_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-')
}

/// Slurm's time formats: `[days-]hours:minutes:seconds`, `minutes`, `minutes:seconds`, ...
fn is_slurm_time(s: &str) -> bool {
    let (days, rest) = match s.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, s),
    };
    let parts: Vec<&str> = rest.split(':').collect();
    let digits = |p: &str| !p.is_empty() && p.chars().all(|c| c.is_ascii_digit());
    days.is_none_or(digits) && (1..=3).contains(&parts.len()) && parts.iter().all(|p| digits(p))
}

impl SweepSpec {
    pub fn load(path: &Path) -> Result<Self, SweepError> {
        let text = std::fs::read_to_string(path).map_err(|cause| SweepError::Read {
            path: path.to_owned(),
            cause,
        })?;
        let spec: SweepSpec =
            crate::scene::deserialize_with_field(&text).map_err(|(field, message)| {
                SweepError::Field {
                    path: path.to_owned(),
                    field,
                    message,
                }
            })?;
        spec.validate(path)?;
        Ok(spec)
    }

    fn validate(&self, path: &Path) -> Result<(), SweepError> {
        let bad = |field: &str, message: String| {
            Err(SweepError::Field {
                path: path.to_owned(),
                field: field.into(),
                message,
            })
        };
        if !is_plain_name(&self.name) {
            return bad(
                "name",
                format!(
                    "{:?} is not a plain name. Fix: use lower-case letters, digits, `_` or `-`",
                    self.name
                ),
            );
        }
        if self.loads.is_empty() {
            return bad(
                "loads",
                "is empty. Fix: name at least one base scene".into(),
            );
        }
        for (i, l) in self.loads.iter().enumerate() {
            if !is_plain_name(&l.name) {
                return bad(
                    &format!("loads[{i}].name"),
                    format!(
                        "{:?} is not a plain name. Fix: use lower-case letters, digits, `_` or `-`",
                        l.name
                    ),
                );
            }
            if self.loads[..i].iter().any(|o| o.name == l.name) {
                return bad(
                    &format!("loads[{i}].name"),
                    format!(
                        "{:?} appears twice. Fix: give every load its own name",
                        l.name
                    ),
                );
            }
            if let Some(p) = &l.patch {
                if !p.is_object() {
                    return bad(
                        &format!("loads[{i}].patch"),
                        "must be an object (a JSON merge patch of the scene)".into(),
                    );
                }
            }
        }
        if self.densities.is_empty() {
            return bad(
                "densities",
                "is empty. Fix: list at least one density (0 = no bridges)".into(),
            );
        }
        for (i, &d) in self.densities.iter().enumerate() {
            if !(d.is_finite() && (0.0..=0.25).contains(&d)) {
                return bad(
                    &format!("densities[{i}]"),
                    format!("{d} is not a density in [0, 0.25] (bridges per reference cell; 0.02 = 2 %)"),
                );
            }
            if self.densities[..i].iter().any(|&o| (o - d).abs() < 1e-12) {
                return bad(&format!("densities[{i}]"), format!("{d} appears twice"));
            }
        }
        if self.densities.iter().any(|&d| d > 0.0) && self.bridge_types.is_empty() {
            return bad(
                "bridge_types",
                "is empty while a density is positive. Fix: list the bridge types, e.g. [\"sp3\"]"
                    .into(),
            );
        }
        for (i, b) in self.bridge_types.iter().enumerate() {
            if self.bridge_types[..i].contains(b) {
                return bad(
                    &format!("bridge_types[{i}]"),
                    format!("{} appears twice", b.id()),
                );
            }
        }
        for (i, seed) in self.seeds.iter().enumerate() {
            if self.seeds[..i].contains(seed) {
                return bad(&format!("seeds[{i}]"), format!("{seed} appears twice"));
            }
        }
        let s = &self.slurm;
        if s.cpus_per_task == 0 {
            return bad("slurm.cpus_per_task", "must be at least 1".into());
        }
        if !is_slurm_time(&s.time) {
            return bad(
                "slurm.time",
                format!(
                    "{:?} is not a Slurm time. Fix: e.g. \"04:00:00\" or \"1-00:00:00\"",
                    s.time
                ),
            );
        }
        Ok(())
    }
}

/// RFC 7386 merge patch of `target` by `patch`.
pub fn merge_patch(target: &mut Value, patch: &Value) {
    let Value::Object(p) = patch else {
        *target = patch.clone();
        return;
    };
    if !target.is_object() {
        *target = Value::Object(Default::default());
    }
    let t = target.as_object_mut().expect("made an object above");
    for (k, v) in p {
        if v.is_null() {
            t.remove(k);
        } else {
            merge_patch(t.entry(k.clone()).or_insert(Value::Null), v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn merge_patch_follows_rfc_7386() {
        // The RFC's own example.
        let mut t = json!({"title": "Goodbye!", "author": {"givenName": "John", "familyName": "Doe"},
                           "tags": ["example", "sample"], "content": "This will be unchanged"});
        let p = json!({"title": "Hello!", "phoneNumber": "+01-123-456-7890",
                       "author": {"familyName": null}, "tags": ["example"]});
        merge_patch(&mut t, &p);
        assert_eq!(
            t,
            json!({"title": "Hello!", "author": {"givenName": "John"}, "tags": ["example"],
                   "content": "This will be unchanged", "phoneNumber": "+01-123-456-7890"})
        );
    }

    #[test]
    fn slurm_times() {
        for ok in ["04:00:00", "1-00:00:00", "90", "30:00"] {
            assert!(is_slurm_time(ok), "{ok}");
        }
        for bad in ["", "4h", "1-", "1:2:3:4", "a:00"] {
            assert!(!is_slurm_time(bad), "{bad}");
        }
    }
}

//! Sweeps: bridge type x density x load, one scene and one `cntqc run` per case.
//!
//! `cntqc sweep plan SWEEP.json` expands a sweep file ([`spec`]) into cases, writes each
//! case's scene (`DIR/scenes/<case>.json`), `DIR/plan.json`, a Makefile that runs the cases
//! in parallel (`make -f DIR/Makefile -j N`) and a Slurm array script
//! (`DIR/sweep.sbatch`, [`jobs`]). Each case runs into `DIR/runs/<case>/`.
//!
//! **Resumable by content.** A case's key is the sha256 of its scene's physics (the parsed
//! scene without `name`, `description` and `output`, keys sorted), of the bridge parameter
//! file it reads and of the CH.rebo file. A finished run records the same three things in
//! its `provenance.json`, so [`status`] recomputes the key of what was run and compares:
//! a run of the same physics counts as done whatever its scene file was called, and a
//! changed scene, refitted bridge laws or another REBO file make it stale. The cntqc
//! version is not part of the key: `cntqc sweep case --force` reruns a case with a new
//! binary.

pub mod jobs;
pub mod spec;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::calibration::records::sha256_hex;
use crate::scene::Scene;
pub use spec::{SweepError, SweepSpec};

/// One case of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Case {
    /// Position in the plan (the Slurm array index).
    pub index: usize,
    /// `<load>_none` or `<load>_<bridge type>_<density in %>pct`.
    pub name: String,
    pub load: String,
    /// `compression`, `torsion` or `bending`.
    pub load_kind: String,
    /// `None` for the non-bridged case.
    pub bridge_type: Option<String>,
    pub density: f64,
    /// The imperfection seed the case sets (`None`: the base scene's).
    #[serde(default)]
    pub seed: Option<u64>,
    /// Scene and run directory, relative to the plan's root.
    pub scene: PathBuf,
    pub run_dir: PathBuf,
    /// sha256 of the case's physics (module docs).
    pub key: String,
}

/// The expanded sweep (`DIR/plan.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub schema: String,
    pub name: String,
    pub description: String,
    pub spec_file: PathBuf,
    pub spec_sha256: String,
    /// The directory every relative path of the plan is relative to (where the plan was
    /// made; the calibrated bridge laws are looked up from there).
    pub root: PathBuf,
    /// The sweep directory, relative to `root`.
    pub dir: PathBuf,
    pub rebo_sha256: String,
    pub cases: Vec<Case>,
}

pub const PLAN_SCHEMA: &str = "cntqc.sweep.v1";

/// A density as it appears in case names: 0.02 -> `2`, 0.005 -> `0p5`.
pub fn percent_label(density: f64) -> String {
    let pct = format!("{:.4}", density * 100.0);
    let pct = pct.trim_end_matches('0').trim_end_matches('.');
    pct.replace('.', "p")
}

/// JSON with object keys sorted at every level (a canonical form to hash).
pub fn canonical_json(v: &Value) -> String {
    fn sorted(v: &Value) -> Value {
        match v {
            Value::Object(m) => {
                let mut keys: Vec<_> = m.keys().collect();
                keys.sort();
                let mut out = serde_json::Map::new();
                for k in keys {
                    out.insert(k.clone(), sorted(&m[k]));
                }
                Value::Object(out)
            }
            Value::Array(a) => Value::Array(a.iter().map(sorted).collect()),
            other => other.clone(),
        }
    }
    // With serde_json's `preserve_order` (enabled by a dependency or not), insertion order
    // is the order above; without it the map is sorted anyway.
    serde_json::to_string(&sorted(v)).expect("a JSON value serialises")
}

/// The key of a scene's physics (module docs): `scene` is the serialised scene.
pub fn physics_key(scene: &Value, params_sha256: Option<&str>, rebo_sha256: &str) -> String {
    let mut physics = scene.clone();
    if let Some(m) = physics.as_object_mut() {
        for k in ["name", "description", "output"] {
            m.remove(k);
        }
    }
    let text = format!(
        "{}\nbridge_params_sha256:{}\nrebo_sha256:{}\n",
        canonical_json(&physics),
        params_sha256.unwrap_or("-"),
        rebo_sha256
    );
    sha256_hex(text.as_bytes())
}

/// The key of a parsed scene at `path` (its bridge parameter file resolved from there).
pub fn scene_key(scene: &Scene, path: &Path, rebo_sha256: &str) -> Result<String, SweepError> {
    let params = scene
        .bridge_settings(path)
        .map_err(|e| SweepError::Plan {
            path: path.to_owned(),
            message: e.to_string(),
        })?
        .and_then(|b| b.params_sha256);
    let value = serde_json::to_value(scene).expect("a scene serialises");
    Ok(physics_key(&value, params.as_deref(), rebo_sha256))
}

/// The key of what a finished run ran, from its `provenance.json`.
pub fn provenance_key(provenance: &Value) -> Option<String> {
    let scene = provenance.get("scene")?;
    let rebo = provenance.pointer("/potential/rebo_sha256")?.as_str()?;
    let params = provenance
        .pointer("/bridges/settings/params_sha256")
        .and_then(Value::as_str);
    Some(physics_key(scene, params, rebo))
}

/// Where a case stands.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Status {
    /// A complete run of this key.
    Done,
    /// A run of this key that stopped early (`"complete": false`): rerunning the same
    /// physics stops the same way, so it is not rerun unless forced.
    Incomplete,
    /// A run of other physics (the key it ran).
    Stale(String),
    /// No finished run (perhaps a `.partial` staging directory of an interrupted one).
    Missing,
}

impl Status {
    pub fn label(&self) -> &'static str {
        match self {
            Status::Done => "done",
            Status::Incomplete => "incomplete",
            Status::Stale(_) => "stale",
            Status::Missing => "missing",
        }
    }
    /// Whether `cntqc sweep case` runs the case (without `--force`).
    pub fn needs_run(&self) -> bool {
        matches!(self, Status::Stale(_) | Status::Missing)
    }
}

/// The status of `case` under `root`.
pub fn status(root: &Path, case: &Case) -> Status {
    let prov = root.join(&case.run_dir).join("provenance.json");
    let Ok(text) = std::fs::read_to_string(&prov) else {
        return Status::Missing;
    };
    let Ok(v) = serde_json::from_str::<Value>(&text) else {
        return Status::Stale("(unreadable provenance.json)".into());
    };
    match provenance_key(&v) {
        Some(k) if k == case.key => {
            if v.get("complete").and_then(Value::as_bool) == Some(true) {
                Status::Done
            } else {
                Status::Incomplete
            }
        }
        Some(k) => Status::Stale(k),
        None => Status::Stale("(provenance.json without scene or REBO hash)".into()),
    }
}

/// The scene JSON of one case: the base scene patched, renamed and given its bridges.
fn case_scene(
    base: &Value,
    patch: Option<&Value>,
    sweep: &SweepSpec,
    case: &str,
    bridge: Option<(&str, f64, &str)>,
) -> Value {
    let mut s = base.clone();
    if let Some(p) = patch {
        spec::merge_patch(&mut s, p);
    }
    let m = s.as_object_mut().expect("checked to be an object");
    let description = m
        .get("description")
        .and_then(Value::as_str)
        .unwrap_or_default()
        .to_string();
    m.insert("name".into(), Value::from(format!("{}_{case}", sweep.name)));
    m.insert(
        "description".into(),
        Value::from(format!(
            "Sweep `{}`, case `{case}`: {}. Base: {description}",
            sweep.name,
            match bridge {
                Some((t, d, _)) =>
                    format!("{t} bridges at {} %", percent_label(d).replace('p', ".")),
                None => "no bridges".into(),
            }
        )),
    );
    match bridge {
        Some((t, d, params)) => {
            // Keep the base scene's own bridge settings (pairs, quadrature) if it has any.
            let mut b = m
                .get("bridges")
                .filter(|b| b.is_object())
                .cloned()
                .unwrap_or_else(|| Value::Object(Default::default()));
            let bm = b.as_object_mut().expect("an object");
            bm.insert("type".into(), Value::from(t));
            bm.insert("density".into(), Value::from(d));
            bm.insert("params".into(), Value::from(params));
            bm.remove("sites");
            m.insert("bridges".into(), b);
        }
        None => {
            m.remove("bridges");
        }
    }
    s
}

/// Expand `spec` (read from `spec_path`) into the plan of sweep directory `dir`, both
/// relative to `root`; returns the plan and each case's scene text.
pub fn plan(
    spec: &SweepSpec,
    spec_path: &Path,
    root: &Path,
    dir: &Path,
    rebo_sha256: &str,
) -> Result<(Plan, Vec<String>), SweepError> {
    let spec_dir = spec_path.parent().unwrap_or(Path::new(""));
    let spec_bytes = std::fs::read(spec_path).map_err(|cause| SweepError::Read {
        path: spec_path.to_owned(),
        cause,
    })?;
    // A parameter file is named relative to the sweep file; the case scenes name it by an
    // absolute path, since they live elsewhere.
    let params = match spec.params.as_str() {
        "calibrated" | "paper" | "plain_curvature" => spec.params.clone(),
        file => {
            let p = spec_dir.join(file);
            std::fs::canonicalize(&p)
                .map_err(|cause| SweepError::Field {
                    path: spec_path.to_owned(),
                    field: "params".into(),
                    message: format!("cannot open {}: {cause}. Fix: name an existing parameter file relative to the sweep file, or `calibrated`", p.display()),
                })?
                .display()
                .to_string()
        }
    };
    let mut cases = Vec::new();
    let mut texts = Vec::new();
    for (li, load) in spec.loads.iter().enumerate() {
        let base_path = spec_dir.join(&load.scene);
        let field = format!("loads[{li}].scene");
        let text = std::fs::read_to_string(&base_path).map_err(|cause| SweepError::Field {
            path: spec_path.to_owned(),
            field: field.clone(),
            message: format!(
                "cannot read {}: {cause}. Fix: name a scene file relative to the sweep file",
                base_path.display()
            ),
        })?;
        let base: Value = serde_json::from_str(&text).map_err(|e| SweepError::Field {
            path: spec_path.to_owned(),
            field: field.clone(),
            message: format!("{} is not JSON: {e}", base_path.display()),
        })?;
        if !base.is_object() {
            return Err(SweepError::Field {
                path: spec_path.to_owned(),
                field,
                message: format!("{} is not a scene object", base_path.display()),
            });
        }
        let mut variants: Vec<Option<(&str, f64)>> = Vec::new();
        if spec.densities.contains(&0.0) {
            variants.push(None);
        }
        for t in &spec.bridge_types {
            for &d in spec.densities.iter().filter(|&&d| d > 0.0) {
                variants.push(Some((t.id(), d)));
            }
        }
        let seeds: Vec<Option<u64>> = if spec.seeds.is_empty() {
            vec![None]
        } else {
            spec.seeds.iter().copied().map(Some).collect()
        };
        for (v, seed) in variants
            .iter()
            .flat_map(|&v| seeds.iter().map(move |&s| (v, s)))
        {
            let mut name = match v {
                None => format!("{}_none", load.name),
                Some((t, d)) => format!("{}_{t}_{}pct", load.name, percent_label(d)),
            };
            if let Some(s) = seed {
                name = format!("{name}_seed{s}");
            }
            let mut value = case_scene(
                &base,
                load.patch.as_ref(),
                spec,
                &name,
                v.map(|(t, d)| (t, d, params.as_str())),
            );
            if let Some(s) = seed {
                match value.get_mut("imperfection").and_then(Value::as_object_mut) {
                    Some(imp) => {
                        imp.insert("seed".into(), Value::from(s));
                    }
                    None => {
                        return Err(SweepError::Field {
                            path: spec_path.to_owned(),
                            field: "seeds".into(),
                            message: format!(
                                "case `{name}`: the scene {} has no `imperfection` to seed. Fix: give it one (or its load a patch with one), or drop `seeds`",
                                base_path.display()
                            ),
                        });
                    }
                }
            }
            let text = serde_json::to_string_pretty(&value).expect("serialises") + "\n";
            let scene_rel = dir.join("scenes").join(format!("{name}.json"));
            let scene_path = root.join(&scene_rel);
            let scene = Scene::parse(&text, &scene_path).map_err(|e| SweepError::Plan {
                path: spec_path.to_owned(),
                message: format!(
                    "case `{name}` (base {}, patch loads[{li}].patch): {e}",
                    base_path.display()
                ),
            })?;
            let key = scene_key(&scene, &scene_path, rebo_sha256)?;
            cases.push(Case {
                index: cases.len(),
                name: name.clone(),
                load: load.name.clone(),
                load_kind: scene.loading.kind().id().to_string(),
                bridge_type: v.map(|(t, _)| t.to_string()),
                density: v.map_or(0.0, |(_, d)| d),
                seed,
                scene: scene_rel,
                run_dir: dir.join("runs").join(&name),
                key,
            });
            texts.push(text);
        }
    }
    Ok((
        Plan {
            schema: PLAN_SCHEMA.into(),
            name: spec.name.clone(),
            description: spec.description.clone(),
            spec_file: spec_path.to_owned(),
            spec_sha256: sha256_hex(&spec_bytes),
            root: root.to_owned(),
            dir: dir.to_owned(),
            rebo_sha256: rebo_sha256.into(),
            cases,
        },
        texts,
    ))
}

/// Write `text` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, text: &str) -> Result<(), SweepError> {
    let tmp = path.with_extension("tmp");
    let fail = |cause| SweepError::Write {
        path: path.to_owned(),
        cause,
    };
    std::fs::write(&tmp, text).map_err(fail)?;
    std::fs::rename(&tmp, path).map_err(fail)
}

/// Read `DIR/plan.json`.
pub fn read_plan(dir: &Path) -> Result<Plan, SweepError> {
    let path = dir.join("plan.json");
    let text = std::fs::read_to_string(&path).map_err(|cause| SweepError::Read {
        path: path.clone(),
        cause,
    })?;
    let plan: Plan = serde_json::from_str(&text).map_err(|e| SweepError::Plan {
        path: path.clone(),
        message: format!("not a sweep plan ({e}). Fix: run `cntqc sweep plan SWEEP.json` again"),
    })?;
    if plan.schema != PLAN_SCHEMA {
        return Err(SweepError::Plan {
            path,
            message: format!(
                "schema {:?}, expected {PLAN_SCHEMA:?}. Fix: run `cntqc sweep plan SWEEP.json` again",
                plan.schema
            ),
        });
    }
    Ok(plan)
}

/// Find a case by name or array index.
pub fn find_case<'p>(
    plan: &'p Plan,
    name: Option<&str>,
    index: Option<usize>,
) -> Result<&'p Case, String> {
    let names = || {
        plan.cases
            .iter()
            .map(|c| c.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    match (name, index) {
        (Some(n), None) => plan.cases.iter().find(|c| c.name == n).ok_or_else(|| {
            format!(
                "sweep `{}` has no case `{n}`; its cases: {}",
                plan.name,
                names()
            )
        }),
        (None, Some(i)) => plan.cases.get(i).ok_or_else(|| {
            format!(
                "sweep `{}` has {} cases (indices 0-{}), not index {i}",
                plan.name,
                plan.cases.len(),
                plan.cases.len().saturating_sub(1)
            )
        }),
        _ => Err("name exactly one case: CASE or --index K".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn percent_labels() {
        assert_eq!(percent_label(0.02), "2");
        assert_eq!(percent_label(0.04), "4");
        assert_eq!(percent_label(0.005), "0p5");
        assert_eq!(percent_label(0.0125), "1p25");
    }

    #[test]
    fn the_key_ignores_names_and_key_order_but_not_physics() {
        let a = json!({"name": "a", "description": "x", "length_a": 60.0, "mesh": {"span_a": 2.5, "quadrature": [2, 2]}, "output": {"vtu_every": 1}});
        let b = json!({"mesh": {"quadrature": [2, 2], "span_a": 2.5}, "length_a": 60.0, "name": "b", "output": {"vtu_every": 9}});
        let c =
            json!({"name": "a", "length_a": 60.0, "mesh": {"span_a": 3.0, "quadrature": [2, 2]}});
        let k = |v: &Value, p: Option<&str>, r: &str| physics_key(v, p, r);
        assert_eq!(k(&a, None, "r"), k(&b, None, "r"));
        assert_ne!(k(&a, None, "r"), k(&c, None, "r"));
        assert_ne!(k(&a, None, "r"), k(&a, Some("p"), "r"));
        assert_ne!(k(&a, None, "r"), k(&a, None, "s"));
    }
}

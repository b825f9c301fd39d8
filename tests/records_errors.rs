//! The records reader rejects bad files with errors that name the file and the field (and the
//! line and column where there is one), and say how to fix them.

mod common;

use cntqc::calibration::fit::{fit_directory, FitOptions};
use cntqc::calibration::records::{self, RecordsError};
use cntqc::calibration::{BridgeType, Mode};
use common::{Synthetic, TempDir};
use std::path::Path;

fn read(dir: &Path) -> Result<records::Record, RecordsError> {
    records::read_record(dir, BridgeType::Sp3, Mode::Pull)
}

fn setup(name: &str) -> TempDir {
    let dir = TempDir::new(name);
    Synthetic::sp3().write(dir.path());
    dir
}

fn edit(path: &Path, f: impl FnOnce(String) -> String) {
    let text = std::fs::read_to_string(path).unwrap();
    std::fs::write(path, f(text)).unwrap();
}

fn assert_names(e: &RecordsError, parts: &[&str]) {
    let msg = e.to_string();
    for p in parts {
        assert!(msg.contains(p), "`{p}` missing from: {msg}");
    }
    assert!(msg.contains("Fix:"), "no fix in: {msg}");
}

#[test]
fn good_records_read() {
    let dir = setup("good");
    let r = read(dir.path()).unwrap();
    assert_eq!(r.increments.len(), Synthetic::sp3().pull_break + 5);
    assert_eq!(r.meta.chiralities, vec![[5, 5], [10, 10]]);
}

#[test]
fn truncated_csv() {
    let dir = setup("truncated");
    let path = dir.path().join("sp3_pull.csv");
    edit(&path, |t| t[..t.len() - 20].to_owned());
    let e = read(dir.path()).unwrap_err();
    assert!(matches!(e, RecordsError::Truncated { .. }), "{e}");
    let lines = std::fs::read_to_string(&path).unwrap().lines().count();
    assert_names(&e, &["sp3_pull.csv", &format!(":{lines}:"), "truncated"]);
}

#[test]
fn missing_column() {
    let dir = setup("missingcol");
    edit(&dir.path().join("sp3_pull.csv"), |t| {
        t.lines()
            .map(|l| {
                let mut f: Vec<&str> = l.split(',').collect();
                f.remove(4); // bridge_bond_max_a
                f.join(",") + "\n"
            })
            .collect()
    });
    let e = read(dir.path()).unwrap_err();
    assert!(matches!(
        e,
        RecordsError::MissingColumn {
            column: "bridge_bond_max_a",
            ..
        }
    ));
    assert_names(&e, &["sp3_pull.csv:1", "bridge_bond_max_a"]);
}

#[test]
fn nan_and_non_numeric_fields() {
    let dir = setup("nan");
    let path = dir.path().join("sp3_pull.csv");
    let original = std::fs::read_to_string(&path).unwrap();
    let replace_energy_on_line = |text: &str, line: usize, value: &str| -> String {
        text.lines()
            .enumerate()
            .map(|(i, l)| {
                if i + 1 == line {
                    let mut f: Vec<String> = l.split(',').map(str::to_owned).collect();
                    f[2] = value.to_owned();
                    f.join(",") + "\n"
                } else {
                    l.to_owned() + "\n"
                }
            })
            .collect()
    };
    std::fs::write(&path, replace_energy_on_line(&original, 4, "NaN")).unwrap();
    let e = read(dir.path()).unwrap_err();
    assert!(
        matches!(
            e,
            RecordsError::BadField {
                line: 4,
                column: "energy_ev",
                ..
            }
        ),
        "{e}"
    );
    assert_names(&e, &["sp3_pull.csv:4", "energy_ev", "NaN", "not finite"]);

    std::fs::write(&path, replace_energy_on_line(&original, 9, "-10654.3x")).unwrap();
    let e = read(dir.path()).unwrap_err();
    assert_names(&e, &["sp3_pull.csv:9", "energy_ev", "not a number"]);

    std::fs::write(&path, replace_energy_on_line(&original, 5, "inf")).unwrap();
    let e = read(dir.path()).unwrap_err();
    assert_names(&e, &["sp3_pull.csv:5", "not finite"]);
}

#[test]
fn malformed_json() {
    let dir = setup("badjson");
    let path = dir.path().join("sp3_pull.json");
    edit(&path, |t| t.replace("\"gap_a\": 3.39", "\"gap_a\": NaN"));
    let e = read(dir.path()).unwrap_err();
    assert!(matches!(e, RecordsError::Json { .. }), "{e}");
    assert_names(&e, &["sp3_pull.json:", "gap_a", "NaN"]);

    Synthetic::sp3().write(dir.path());
    edit(&path, |t| t[..t.len() / 2].to_owned());
    let e = read(dir.path()).unwrap_err();
    assert_names(&e, &["sp3_pull.json:", "malformed JSON"]);
}

#[test]
fn missing_or_mistyped_json_fields() {
    let dir = setup("jsonfield");
    let path = dir.path().join("sp3_pull.json");
    let original = std::fs::read_to_string(&path).unwrap();
    let mut meta: serde_json::Value = serde_json::from_str(&original).unwrap();
    meta.as_object_mut().unwrap().remove("e_walls_frozen_ev");
    std::fs::write(&path, meta.to_string()).unwrap();
    let e = read(dir.path()).unwrap_err();
    assert!(matches!(
        e,
        RecordsError::JsonField {
            field: "e_walls_frozen_ev",
            ..
        }
    ));
    assert_names(&e, &["sp3_pull.json", "e_walls_frozen_ev", "missing"]);

    let mut meta: serde_json::Value = serde_json::from_str(&original).unwrap();
    meta["n_atoms"] = serde_json::json!("many");
    std::fs::write(&path, meta.to_string()).unwrap();
    let e = read(dir.path()).unwrap_err();
    assert_names(&e, &["sp3_pull.json", "n_atoms", "integer"]);

    let mut meta: serde_json::Value = serde_json::from_str(&original).unwrap();
    meta["mode"] = serde_json::json!("shear");
    std::fs::write(&path, meta.to_string()).unwrap();
    let e = read(dir.path()).unwrap_err();
    assert_names(&e, &["sp3_pull.json", "mode", "file name"]);

    let mut meta: serde_json::Value = serde_json::from_str(&original).unwrap();
    meta["break_increment"] = serde_json::json!(3);
    std::fs::write(&path, meta.to_string()).unwrap();
    let e = read(dir.path()).unwrap_err();
    assert_names(&e, &["sp3_pull.json", "break_increment", "sp3_pull.csv"]);
}

#[test]
fn missing_files() {
    let dir = setup("missingfile");
    std::fs::remove_file(dir.path().join("sp3_shear.json")).unwrap();
    let e = fit_directory(dir.path(), &FitOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("sp3_shear.json") && msg.contains("missing") && msg.contains("Fix:"),
        "{msg}"
    );

    let empty = TempDir::new("empty");
    let e = fit_directory(empty.path(), &FitOptions::default()).unwrap_err();
    assert!(e.to_string().contains("no calibration records"), "{e}");
    let e = fit_directory(&empty.path().join("nope"), &FitOptions::default()).unwrap_err();
    assert!(e.to_string().contains("does not exist"), "{e}");
}

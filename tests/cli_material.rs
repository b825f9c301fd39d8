//! `cntqc material`: JSON on stdout with the documented fields, clear errors on bad input.

use std::process::Command;

fn cntqc(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_cntqc"))
        .args(args)
        .output()
        .expect("run cntqc");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json(args: &[&str]) -> serde_json::Value {
    let (ok, out, err) = cntqc(args);
    assert!(ok, "cntqc {args:?} failed: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("not one JSON object ({e}): {out}"))
}

#[test]
fn every_query_prints_its_documented_fields() {
    let s = json(&["material", "sheet", "--strain", "0.02,0,0"]);
    for k in [
        "energy_per_atom_ev",
        "inner_shift_a",
        "stress_n_per_m",
        "cutoff",
    ] {
        assert!(s.get(k).is_some(), "sheet: no `{k}` in {s}");
    }
    assert_eq!(s["cutoff"], "mtb-g2");
    let frozen = json(&["material", "sheet", "--strain", "0.02,0", "--frozen-shift"]);
    // Relaxing the shift can only lower the energy.
    assert!(s["energy_per_atom_ev"].as_f64() < frozen["energy_per_atom_ev"].as_f64());
    let m = json(&["material", "moduli"]);
    for k in ["c11_n_per_m", "c12_n_per_m", "young_2d_n_per_m", "poisson"] {
        assert!(m[k].as_f64().is_some(), "moduli: no `{k}`");
    }
    let b = json(&["material", "bending", "--cutoff", "stock"]);
    assert_eq!(b["cutoff"], "stock");
    assert!(b["bending_rigidity_ev"].as_f64().unwrap() > 1.0);
    let t = json(&["material", "tube", "--chirality", "6,4"]);
    for k in [
        "energy_per_atom_ev",
        "radius_a",
        "axial_stretch",
        "circumferential_stretch",
    ] {
        assert!(t[k].as_f64().is_some(), "tube: no `{k}`");
    }
}

#[test]
fn bad_input_names_the_argument() {
    let (ok, _, err) = cntqc(&["material", "tube", "--chirality", "3,5"]);
    assert!(
        !ok && err.contains("--chirality") && err.contains("N >= M"),
        "{err}"
    );
    let (ok, _, err) = cntqc(&["material", "sheet", "--strain", "0.05"]);
    assert!(
        !ok && err.contains("--strain") && err.contains("EXX,EYY"),
        "{err}"
    );
    let (ok, _, err) = cntqc(&["material", "moduli", "--cutoff", "tersoff"]);
    assert!(
        !ok && err.contains("mtb-g2") && err.contains("stock"),
        "{err}"
    );
    let (ok, _, err) = cntqc(&["material", "bending", "--rebo-file", "/nonexistent/CH.rebo"]);
    assert!(
        !ok && err.contains("/nonexistent/CH.rebo") && err.contains("Fix"),
        "{err}"
    );
    // A strain that pushes second neighbours into the cutoff is a topology error, not a number.
    let (ok, _, err) = cntqc(&["material", "sheet", "--strain", "-0.3,-0.3"]);
    assert!(!ok && err.contains("cutoff"), "{err}");
}

//! Scene files: every committed scene loads; bad scenes fail with an error that names the
//! file and the field (schema errors through the field path, value errors with the value
//! and the fix).

use cntqc::scene::{LoadingSpec, Scene};
use std::path::Path;

const GOOD: &str = r#"{
  "name": "tiny",
  "walls": [[5, 5], [10, 10]],
  "length_a": 20.0,
  "loading": { "kind": "compression", "max_strain": 0.01, "steps": 2 }
}"#;

fn parse(text: &str) -> Result<Scene, String> {
    Scene::parse(text, Path::new("scenes/test.json")).map_err(|e| e.to_string())
}

#[test]
fn committed_scenes_load() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let s = Scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(!s.loads().is_empty());
            n += 1;
        }
    }
    assert!(
        n >= 3,
        "scenes/ should hold the SWCNT, DWCNT and 10-wall scenes"
    );
    let dw = Scene::load(&dir.join("dwcnt_compression.json")).unwrap();
    assert_eq!(dw.walls, vec![[5, 5], [10, 10]]);
    assert_eq!(dw.length_a, 60.0);
}

#[test]
fn defaults_fill_a_minimal_scene() {
    let s = parse(GOOD).unwrap();
    assert_eq!(s.mesh.quadrature, [2, 2]);
    let v = s.vdw.as_ref().expect("vdW on by default");
    // The issue's default: 9 vdW points per element.
    assert_eq!(v.quadrature, [3, 3]);
    assert_eq!(v.c6_ev_a6, 15.2);
    assert_eq!(s.boundary.clamped_rows, 2);
    assert_eq!(s.loads(), vec![0.005, 0.01]);
    assert!(matches!(
        s.loading,
        LoadingSpec::Compression { steps: 2, .. }
    ));
    // The mesh: columns from the span, at least min_columns.
    let m = s.mesh_of(1, 1.42);
    assert_eq!(m.columns, (42.6f64 / 2.5).round() as usize);
    assert_eq!(m.axial_spans, 8);
    // An anisotropic mesh: the columns from around_span_a, the axial spans from span_a.
    let aniso = parse(&GOOD.replace(
        "\"length_a\": 20.0,",
        "\"length_a\": 20.0, \"mesh\": {\"span_a\": 2.5, \"around_span_a\": 1.25},",
    ))
    .unwrap();
    let m = aniso.mesh_of(1, 1.42);
    assert_eq!(m.columns, (42.6f64 / 1.25).round() as usize);
    assert_eq!(m.axial_spans, 8);
    // Unset, the field is not serialised (sweep case keys stay what they were).
    assert!(!serde_json::to_string(&s.mesh)
        .unwrap()
        .contains("around_span_a"));
    let off =
        parse(&GOOD.replace("\"length_a\": 20.0,", "\"length_a\": 20.0, \"vdw\": null,")).unwrap();
    assert!(off.vdw.is_none());
}

/// Each bad scene and the text its error must contain.
#[test]
fn bad_scenes_name_the_file_and_the_field() {
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"lenght_a\": 3",
            &["scenes/test.json", "unknown field `lenght_a`"],
        ),
        (
            "\"steps\": 2",
            "\"steps\": 2, \"foo\": 1",
            &["loading", "unknown field `foo`"],
        ),
        (
            "\"kind\": \"compression\"",
            "\"kind\": \"shear\"",
            &[
                "loading",
                "unknown variant `shear`",
                "compression",
                "torsion",
                "bending",
            ],
        ),
        (
            "\"kind\": \"compression\", \"max_strain\": 0.01",
            "\"kind\": \"torsion\", \"max_strain\": 0.01",
            &[
                "loading",
                "unknown field `max_strain`",
                "max_twist_rad_per_a",
            ],
        ),
        (
            "\"kind\": \"compression\", \"max_strain\": 0.01",
            "\"kind\": \"torsion\", \"max_twist_rad_per_a\": 0.5",
            &["`loading.max_twist_rad_per_a` = 0.5", "one turn"],
        ),
        (
            "\"kind\": \"compression\", \"max_strain\": 0.01",
            "\"kind\": \"torsion\", \"max_twist_rad_per_a\": -0.001",
            &["`loading.max_twist_rad_per_a` = -0.001"],
        ),
        (
            "\"kind\": \"compression\", \"max_strain\": 0.01",
            "\"kind\": \"four_point_bending\", \"support_span_a\": 20.0, \"load_span_a\": 10.0, \"max_deflection_a\": 1.0",
            &["`loading.support_span_a` = 20", "0 < support_span_a < length_a = 20"],
        ),
        (
            "\"kind\": \"compression\", \"max_strain\": 0.01",
            "\"kind\": \"four_point_bending\", \"support_span_a\": 16.0, \"load_span_a\": 16.0, \"max_deflection_a\": 1.0",
            &["`loading.load_span_a` = 16", "between the supports"],
        ),
        (
            "\"kind\": \"compression\", \"max_strain\": 0.01",
            "\"kind\": \"four_point_bending\", \"support_span_a\": 16.0, \"load_span_a\": 8.0, \"max_deflection_a\": 5.0",
            &["`loading.max_deflection_a` = 5", "the lever"],
        ),
        (
            "\"kind\": \"compression\", \"max_strain\": 0.01",
            "\"kind\": \"four_point_bending\", \"support_span_a\": 16.0, \"load_span_a\": 8.0, \"max_deflection_a\": 1.0, \"roller\": [0, 0]",
            &["`loading.roller` = [0, 0]", "n >= m >= 0"],
        ),
        (
            "\"kind\": \"compression\", \"max_strain\": 0.01",
            "\"kind\": \"bending\", \"max_curvature_per_a\": 0.2",
            &[
                "`loading.max_curvature_per_a` = 0.2",
                "90 degrees",
                "outer radius",
            ],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": -1.0",
            &["`length_a` = -1", "positive"],
        ),
        (
            "\"max_strain\": 0.01",
            "\"max_strain\": 0.7",
            &["`loading.max_strain` = 0.7", "(0, 0.5)"],
        ),
        ("\"steps\": 2", "\"steps\": 0", &["`loading.steps`"]),
        (
            "[[5, 5], [10, 10]]",
            "[[10, 10], [5, 5]]",
            &["`walls[1]`", "innermost first"],
        ),
        ("[[5, 5], [10, 10]]", "[[5, 6]]", &["`walls[0]`", "n >= m"]),
        (
            "[[5, 5], [10, 10]]",
            "[]",
            &["`walls`", "at least one wall"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": \"long\"",
            &["`length_a`", "invalid type"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"mesh\": {\"quadrature\": [2, 17]}",
            &["`mesh.quadrature`", "1 to 16"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"mesh\": {\"columns\": [8]}",
            &["`mesh.columns`", "one entry per wall (2)"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"vdw\": {\"r_on_a\": 12.0}",
            &["`vdw.r_on_a` = 12", "below r_cut_a"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"vdw\": {\"pairs\": \"some\"}",
            &["vdw.pairs", "unknown variant `some`"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"vdw\": {\"audit\": {\"quadrature\": [0, 3]}}",
            &["`vdw.audit.quadrature`", "1 to 16"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"vdw\": {\"audit\": {\"sample_spacing_a\": 0.05}}",
            &["`vdw.audit.sample_spacing_a` = 0.05", "0.5-1.5 A"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"vdw\": {\"audit\": {\"model\": \"fast\"}}",
            &["vdw.audit.model", "unknown variant `fast`"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"vdw\": {\"audit\": {}}",
            &["`vdw.audit.model` = exact", "repeats the run's vdW energy"],
        ),
        (
            "\"loading\": { \"kind\": \"compression\", \"max_strain\": 0.01",
            "\"vdw\": {\"audit\": {\"relax\": true}}, \"loading\": { \"kind\": \"four_point_bending\", \"support_span_a\": 16.0, \"load_span_a\": 8.0, \"max_deflection_a\": 1.0",
            &["`vdw.audit.relax` = true", "rollers are not in the audit tube"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"imperfection\": {\"amplitude_a\": -0.1}",
            &["`imperfection.amplitude_a`"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"imperfection\": {\"amplitude_a\": 0.1, \"shape\": \"square\"}",
            &["imperfection.shape", "unknown variant `square`"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"boundary\": {\"clamped_rows\": 0}",
            &["`boundary.clamped_rows`"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"solver\": {\"memory\": 0}",
            &["`solver.memory`"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"solver\": {\"preconditioner_stress\": 1.5}",
            &["`solver.preconditioner_stress`", "between 0"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"solver\": {\"preconditioner\": \"shell\", \"escape\": {\"lanczos_steps\": 1}}",
            &["`solver.escape.lanczos_steps` = 1", "at least 2"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"solver\": {\"escape\": {}}",
            &["`solver.escape`", "rebuilds of the shell preconditioner"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"solver\": {\"preconditioner\": \"shell\", \"escape\": {\"first_step_a\": 0.5, \"max_step_a\": 0.1}}",
            &["`solver.escape.max_step_a` = 0.1", "at least first_step_a"],
        ),
        ("\"name\": \"tiny\",", "", &["missing field `name`"]),
        (
            "\"name\": \"tiny\"",
            "\"name\": \"..\"",
            &["`name`", "output directory"],
        ),
        ("\"name\": \"tiny\"", "\"name\": \"a/b\"", &["`name`"]),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"mesh\": {\"axial_spans\": 0}",
            &["`mesh.axial_spans`"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"mesh\": {\"around_span_a\": 0.0}",
            &["`mesh.around_span_a`", "positive"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"mesh\": {\"around_span_a\": 1.0, \"columns\": [8, 17]}",
            &["`mesh.around_span_a`", "not both"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"mesh\": {\"span_a\": 2.5, \"end_span_a\": 3.0}",
            &["`mesh.end_span_a` = 3", "finer than span_a"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"mesh\": {\"end_zone_a\": 5.0}",
            &["`mesh.end_zone_a`", "give end_span_a too"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"mesh\": {\"end_span_a\": 1.0, \"end_zone_a\": 12.0}",
            &["`mesh.end_zone_a` = 12", "fit in the tube"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"mesh\": {\"end_span_a\": 1.0, \"end_zone_a\": 9.0}",
            &["`mesh.end_zone_a` = 9", "do not fit"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"boundary\": {\"clamped_rows\": 6}",
            &["`boundary.clamped_rows` = 6", "none free"],
        ),
        (
            "\"length_a\": 20.0",
            "\"length_a\": 20.0, \"mesh\": {\"span_a\": 0.001}",
            &["`mesh.span_a`", "DOFs"],
        ),
        (
            "\"steps\": 2",
            "\"steps\": 1000000000",
            &["`loading.steps`"],
        ),
        ("}", "", &["scenes/test.json"]),
    ];
    for (from, to, expected) in cases {
        let text = if *from == "}" {
            GOOD.trim_end().trim_end_matches('}').to_string()
        } else {
            assert!(GOOD.contains(from), "{from}");
            GOOD.replacen(from, to, 1)
        };
        let err = parse(&text).expect_err(&text);
        for e in *expected {
            assert!(
                err.contains(e),
                "error for {to:?} should contain {e:?}: {err}"
            );
        }
    }
}

#[test]
fn a_missing_scene_file_is_an_error_naming_it() {
    let err = Scene::load(Path::new("scenes/does_not_exist.json"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("scenes/does_not_exist.json"), "{err}");
}

fn with_bridges(bridges: &str) -> String {
    GOOD.replacen(
        "\"length_a\": 20.0,",
        &format!("\"length_a\": 20.0, \"bridges\": {bridges},"),
        1,
    )
}

#[test]
fn bridges_resolve_their_law_and_reject_bad_values() {
    use cntqc::calibration::BridgeType;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scene_path = root.join("scenes").join("test.json");
    // The paper preset in cntqc's units: Table 1's 43.31 aJ/nm^2 = 2.703 eV/A^2.
    let s = parse(&with_bridges(
        r#"{"type": "sp3", "density": 0.01, "params": "paper"}"#,
    ))
    .unwrap();
    let b = s.bridge_settings(&scene_path).unwrap().unwrap();
    assert_eq!(b.kind, BridgeType::Sp3);
    assert_eq!(b.pairs, vec![(0, 1)]);
    assert!((b.law.k_r_ev_per_a2 - 43.31 / 16.021_766_34).abs() < 1e-12);
    assert!((b.law.r0_a - 2.8).abs() < 1e-12 && (b.law.r_cut_a - 5.2).abs() < 1e-12);
    assert!(b.params_file.is_none());
    // Calibrated (the committed file, found beside the scene's directory) and the
    // plain-curvature variant of the same record.
    let cal = parse(&with_bridges(r#"{"type": "sp3", "density": 0.01}"#)).unwrap();
    let c = cal.bridge_settings(&scene_path).unwrap().unwrap();
    let file = cntqc::calibration::params::BridgeParamsFile::load(
        &root.join("calibration/bridge_params.json"),
    )
    .unwrap();
    let p = &file.bridges[&BridgeType::Sp3];
    assert_eq!(c.law, p.law());
    assert_eq!(c.params_sha256.as_deref().map(str::len), Some(64));
    let plain = parse(&with_bridges(
        r#"{"type": "sp3", "density": 0.01, "params": "plain_curvature"}"#,
    ))
    .unwrap()
    .bridge_settings(&scene_path)
    .unwrap()
    .unwrap();
    assert_eq!(plain.law.r0_a, p.gap_a);
    assert_eq!(plain.law.k_r_ev_per_a2, p.plain_curvature.k_r_ev_per_a2);
    assert_eq!(plain.law.k_theta_ev_per_rad2, p.k_theta_ev_per_rad2);
    // Bad values name the field and the fix.
    for (bridges, field) in [
        (r#"{"type": "sp3", "density": 0.5}"#, "bridges.density"),
        (r#"{"type": "sp3", "density": -0.01}"#, "bridges.density"),
        (
            r#"{"type": "sp3", "density": 0.01, "pairs": [[1, 0]]}"#,
            "bridges.pairs[0]",
        ),
        (
            r#"{"type": "sp3", "density": 0.01, "quadrature": [0, 2]}"#,
            "bridges.quadrature",
        ),
        (r#"{"type": "sp4", "density": 0.01}"#, "bridges.type"),
        (r#"{"type": "sp3", "rho": 0.01}"#, "bridges"),
    ] {
        let e = parse(&with_bridges(bridges)).unwrap_err();
        assert!(
            e.contains(field) && e.contains("scenes/test.json"),
            "{bridges}: {e}"
        );
    }
    // A parameter file that does not exist: the error names it and the field.
    let missing = parse(&with_bridges(
        r#"{"type": "sp3", "density": 0.01, "params": "no/such/params.json"}"#,
    ))
    .unwrap();
    let e = missing
        .bridge_settings(&scene_path)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("bridges.params") && e.contains("no/such/params.json"),
        "{e}"
    );
}

#[test]
fn bridge_sites_must_match_the_density_and_lie_on_the_wall() {
    // (10,10) wall, 20 A: 20 / 2.4595 periods x 20 cells = 162.6 cells; 2 sites = 1.23 %.
    let good = r#"{"type": "sp3", "density": 0.0123, "params": "paper", "sites": [[0.0, 5.0], [3.0, 15.0]]}"#;
    let s = parse(&with_bridges(good)).unwrap();
    let b = s
        .bridge_settings(Path::new("scenes/test.json"))
        .unwrap()
        .unwrap();
    assert_eq!(b.sites.as_ref().map(Vec::len), Some(2));
    for (bridges, field) in [
        (
            r#"{"type": "sp3", "density": 0.01, "params": "paper", "sites": [[0.0, 5.0], [3.0, 15.0]]}"#,
            "bridges.density",
        ),
        (
            r#"{"type": "sp3", "density": 0.0123, "params": "paper", "sites": [[0.0, 5.0], [3.0, 25.0]]}"#,
            "bridges.sites[1]",
        ),
    ] {
        let e = parse(&with_bridges(bridges)).unwrap_err();
        assert!(e.contains(field), "{bridges}: {e}");
    }
}

#[test]
fn walls_too_small_for_the_lattice_are_rejected_at_load() {
    // (1,0): the second neighbour along C_h is the atom itself; (2,0), (3,0), (1,1): second
    // neighbours at 1.57, 2.03, 1.83 A once rolled, which the relaxation then pushes inside
    // the 2 A cutoff. One sentence naming the wall, at load, not mid-relaxation.
    for wall in ["[1, 0]", "[2, 0]", "[3, 0]", "[1, 1]"] {
        let text = GOOD.replacen("[[5, 5], [10, 10]]", &format!("[{wall}]"), 1);
        let e = parse(&text).unwrap_err();
        assert!(
            e.contains("walls[0]") && e.contains("too small for the lattice"),
            "{wall}: {e}"
        );
    }
    for wall in ["[2, 2]", "[4, 0]", "[5, 5]"] {
        let text = GOOD.replacen("[[5, 5], [10, 10]]", &format!("[{wall}]"), 1);
        parse(&text).unwrap_or_else(|e| panic!("{wall}: {e}"));
    }
}

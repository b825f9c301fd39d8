//! The fits recover known bridge laws from synthetic records; the parameter file round-trips
//! and is strict on load.

mod common;

use cntqc::calibration::fit::{fit_directory, FitEndReason, FitOptions};
use cntqc::calibration::params::{BridgeParamsFile, ParamsError};
use cntqc::calibration::BridgeType;
use common::{rel, write_all, Synthetic, TempDir, GAP_A};

const TOL: f64 = 1e-6;

#[test]
fn recovers_every_parameter_to_1e_6() {
    let dir = TempDir::new("recover");
    let truth = write_all(dir.path());
    let cal = fit_directory(dir.path(), &FitOptions::default()).unwrap();
    assert_eq!(cal.bridges.len(), 3);
    for (fit, t) in cal.bridges.iter().zip(&truth) {
        assert_eq!(fit.bridge.id(), t.bridge);
        let law = fit.law();
        assert!(
            rel(law.r0_a, t.law.r0_a) < TOL,
            "{}: r0 {} vs {}",
            t.bridge,
            law.r0_a,
            t.law.r0_a
        );
        assert!(
            rel(law.k_r_ev_per_a2, t.law.k_r_ev_per_a2) < TOL,
            "{}: k_r",
            t.bridge
        );
        assert!(
            rel(law.k_theta_ev_per_rad2, t.law.k_theta_ev_per_rad2) < TOL,
            "{}: k_theta",
            t.bridge
        );
        assert!(rel(law.r_cut_a, t.law.r_cut_a) < TOL, "{}: r_cut", t.bridge);
        assert!(rel(fit.e_pre_ev, t.e_pre_ev()) < 1e-9);
        assert!(fit.pull_fit.rms_residual_ev < 1e-8);
        assert!(fit.shear_fit.rms_residual_ev < 1e-8);
        // The synthetic pulling curve is exactly quadratic in s, so its plain curvature is
        // k_r itself; on atomistic curves it is ~3x larger (PHYSICS.md section 3).
        assert!(rel(fit.plain_curvature.k_r_ev_per_a2, t.law.k_r_ev_per_a2) < TOL);
        assert!(fit.warnings.is_empty(), "{:?}", fit.warnings);
    }
}

#[test]
fn exclusions_are_counted() {
    let dir = TempDir::new("exclusions");
    let t = Synthetic::sp3();
    t.write(dir.path());
    let cal = fit_directory(dir.path(), &FitOptions::default()).unwrap();
    let fit = &cal.bridges[0];
    let sel = &fit.pull_selection;
    assert_eq!(sel.end_increment, Some(t.pull_break));
    assert_eq!(sel.end_reason, FitEndReason::BreakFlag);
    assert_eq!(sel.n_excluded_unconverged, t.unconverged.len());
    assert_eq!(sel.n_excluded_after_end, 5);
    assert_eq!(
        fit.pull_fit.n_points,
        t.pull_break - 1 - t.unconverged.len()
    );
    assert_eq!(
        fit.shear_selection.n_excluded_unconverged,
        t.unconverged.len()
    );
    assert_eq!(fit.pull_drops.len(), 1);
    assert!(fit.pull_drops[0].bridge_bond_broke);
}

#[test]
fn sp2_wall_tear_ends_the_fit_but_the_bridge_bond_defines_r_cut() {
    let dir = TempDir::new("sp2");
    let t = Synthetic::sp2("sp2_parallel");
    t.write(dir.path());
    let cal = fit_directory(dir.path(), &FitOptions::default()).unwrap();
    let fit = &cal.bridges[0];
    assert_eq!(fit.pull_drops.len(), 2);
    assert!(!fit.pull_drops[0].bridge_bond_broke);
    assert!(fit.pull_drops[1].bridge_bond_broke);
    assert_eq!(fit.cutoff.defining_drop, 1);
    assert_eq!(fit.pull_selection.end_reason, FitEndReason::ForceDrop);
    assert_eq!(fit.pull_selection.end_increment, t.wall_tear);
    assert!(rel(fit.cutoff.r_cut_a, t.expected_r_cut()) < 1e-12);
    assert!(
        fit.cutoff.note.contains("drop 2 of 2"),
        "{}",
        fit.cutoff.note
    );
    assert!(
        fit.cutoff.note.contains("wall bond tears"),
        "{}",
        fit.cutoff.note
    );
    assert!(rel(fit.law().k_r_ev_per_a2, t.law.k_r_ev_per_a2) < TOL);
}

#[test]
fn params_file_round_trips_and_is_strict() {
    let dir = TempDir::new("params");
    write_all(dir.path());
    let cal = fit_directory(dir.path(), &FitOptions::default()).unwrap();
    let file = BridgeParamsFile::from_calibration(&cal, "2025-01-01T00:00:00Z".into());
    let path = dir.path().join("out/bridge_params.json");
    file.write_atomic(&path).unwrap();
    let back = BridgeParamsFile::load(&path).unwrap();
    assert_eq!(back, file);
    let sp3 = &back.bridges[&BridgeType::Sp3];
    assert_eq!(sp3.gap_a, GAP_A);
    assert_eq!(
        sp3.provenance.pull.run.lammps_version,
        "29 Aug 2024 - Update 1"
    );
    assert_eq!(sp3.provenance.pull.csv_sha256.len(), 64);
    assert_eq!(back.cntqc_version, env!("CARGO_PKG_VERSION"));
    // No temporary file is left beside it.
    let names: Vec<_> = std::fs::read_dir(path.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("bridge_params.json")]);

    let text = std::fs::read_to_string(&path).unwrap();
    let with_extra = text.replacen("\"r0_a\"", "\"r00_a\": 1.0, \"r0_a\"", 1);
    std::fs::write(&path, with_extra).unwrap();
    let e = BridgeParamsFile::load(&path).unwrap_err();
    assert!(matches!(e, ParamsError::Json { .. }), "{e}");
    assert!(
        e.to_string().contains("r00_a") && e.to_string().contains("bridge_params.json"),
        "{e}"
    );

    let mut bad = file.clone();
    bad.schema_version = 99;
    bad.write_atomic(&path).unwrap();
    let e = BridgeParamsFile::load(&path).unwrap_err();
    assert!(e.to_string().contains("schema_version"), "{e}");

    let mut bad = file.clone();
    bad.bridges.get_mut(&BridgeType::Sp3).unwrap().r0_a = 4.0;
    bad.write_atomic(&path).unwrap();
    let e = BridgeParamsFile::load(&path).unwrap_err();
    assert!(e.to_string().contains("bridges.sp3.r0_a"), "{e}");
}

#[test]
fn one_failing_bridge_fails_the_calibration_and_names_it() {
    let dir = TempDir::new("onefails");
    write_all(dir.path());
    // sp2_perpendicular never breaks: r_cut is undefined.
    let mut t = Synthetic::sp2("sp2_perpendicular");
    t.pull_break = 10_000;
    t.wall_tear = None;
    let rows: Vec<_> = t.pull_rows().into_iter().take(40).collect();
    std::fs::write(
        dir.path().join("sp2_perpendicular_pull.csv"),
        common::to_csv(&rows),
    )
    .unwrap();
    let meta = serde_json::to_string(&t.metadata("pull", &rows)).unwrap();
    std::fs::write(dir.path().join("sp2_perpendicular_pull.json"), meta).unwrap();
    let e = fit_directory(dir.path(), &FitOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with("1 of 3 bridge type(s)"), "{msg}");
    assert!(
        msg.contains("sp2_perpendicular_pull.csv") && msg.contains("Fix:"),
        "{msg}"
    );
    assert!(msg.contains("no break"), "{msg}");
}

#[test]
fn inconsistent_pre_strain_is_an_error() {
    let dir = TempDir::new("epre");
    let t = Synthetic::sp3();
    t.write(dir.path());
    let path = dir.path().join("sp3_pull.json");
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    meta["e_walls_frozen_ev"] = meta["e_relaxed_ev"].clone();
    std::fs::write(&path, meta.to_string()).unwrap();
    let e = fit_directory(dir.path(), &FitOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("sp3_pull.json") && msg.contains("not positive"),
        "{msg}"
    );
}

#[test]
fn a_slip_ends_the_fit_window_even_without_a_force_drop() {
    use cntqc::calibration::fit::{select, FitEndReason};
    use cntqc::calibration::records::read_record;
    use cntqc::calibration::{BridgeType, Mode};
    let dir = common::TempDir::new("slip");
    common::write_all(dir.path());
    let shear = dir.path().join("sp3_shear.csv");
    let mut text = std::fs::read_to_string(&shear).unwrap();
    // Lower the energy of one increment in the middle by 1 eV: a slip.
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let k = lines.len() / 2;
    let mut cols: Vec<String> = lines[k].split(',').map(str::to_owned).collect();
    let e: f64 = cols[2].parse().unwrap();
    cols[2] = format!("{:.8}", e - 1.0);
    lines[k] = cols.join(",");
    text = lines.join("\n") + "\n";
    std::fs::write(&shear, text).unwrap();
    let rec = read_record(dir.path(), BridgeType::Sp3, Mode::Shear).unwrap();
    let sel = select(&rec, &[]).unwrap();
    assert_eq!(sel.end_reason, FitEndReason::EnergyDrop);
    assert_eq!(sel.end_increment, Some(k - 1));
}

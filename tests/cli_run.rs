//! `cntqc run` end to end on a tiny DWCNT scene: the output files and their contents, the
//! staging directory, and the errors for a bad scene and an existing output directory.
#![cfg(feature = "tables")]

mod common;

use common::TempDir;
use serde_json::Value;
use std::process::{Command, Output};

fn cntqc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cntqc"))
        .args(args)
        .output()
        .expect("the cntqc binary runs")
}

const TINY: &str = r#"{
  "name": "tiny_dwcnt",
  "walls": [[5, 5], [10, 10]],
  "length_a": 20.0,
  "mesh": { "span_a": 3.0 },
  "vdw": { "quadrature": [2, 2] },
  "loading": { "kind": "compression", "max_strain": 0.006, "steps": 3 },
  "imperfection": { "amplitude_a": 0.001, "seed": 3 },
  "output": { "vtu_every": 2, "samples_per_span": 1 }
}"#;

/// Write `text` as scene `file` in `dir`, run it with `--out DIR/out --quiet`, require
/// success; returns the output directory.
fn run_quietly(dir: &TempDir, file: &str, text: &str) -> std::path::PathBuf {
    let scene = dir.path().join(file);
    std::fs::write(&scene, text).unwrap();
    let out = dir.path().join("out");
    let o = cntqc(&[
        "run",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

#[test]
fn run_writes_tables_plot_provenance_and_morphologies() {
    let dir = TempDir::new("cli-run");
    let out = run_quietly(&dir, "tiny.json", TINY);
    assert!(
        !dir.path().join("out.partial").exists(),
        "the staging directory is renamed"
    );
    for f in [
        "steps.csv",
        "steps.parquet",
        "steps.png",
        "provenance.json",
        "summary.txt",
        "morphology.pvd",
        "morphology.csv",
        "morphology.parquet",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    for c in [
        "step",
        "load",
        "energy_ev",
        "energy_intrawall_ev",
        "energy_vdw_ev",
        "energy_bridge_ev",
        "reaction",
        "reaction_nn",
        "load_mid",
        "iterations",
        "converged",
        "phase",
        "ripple_amplitude_max_a",
    ] {
        assert!(header.contains(&c), "column {c} missing from {header:?}");
    }
    // One morphology row per (state, wall): 4 states x 2 walls.
    let morph = std::fs::read_to_string(out.join("morphology.csv")).unwrap();
    assert_eq!(
        morph.lines().next().unwrap(),
        "step,load,wall,amplitude_a,rms_deviation_a,smooth_amplitude_a,periodic_amplitude_a,wave_number,axial_wavelength_a,helicity"
    );
    assert_eq!(morph.lines().count(), 1 + 4 * 2);
    assert!(
        !header.contains(&"energy_vdw_audit_ev"),
        "no audit column without an audit"
    );
    let rows: Vec<Vec<String>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), 4, "the rest state and three steps");
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let e: Vec<f64> = rows
        .iter()
        .map(|r| r[col("energy_ev")].parse().unwrap())
        .collect();
    let parts: Vec<f64> = rows
        .iter()
        .map(|r| {
            ["energy_intrawall_ev", "energy_vdw_ev", "energy_bridge_ev"]
                .iter()
                .map(|c| r[col(c)].parse::<f64>().unwrap())
                .sum()
        })
        .collect();
    for (a, b) in e.iter().zip(&parts) {
        assert!(
            (a - b).abs() < 1e-8 * (1.0 + a.abs()),
            "energy_ev is the sum of its parts"
        );
    }
    assert!(
        e.windows(2).all(|w| w[1] > w[0]),
        "compression raises the energy: {e:?}"
    );
    assert!(rows.iter().all(|r| r[col("converged")] == "true"));
    let p: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("provenance.json")).unwrap())
            .unwrap();
    assert_eq!(p["complete"], true);
    assert_eq!(p["vdw"]["c6_ev_a6"], 15.2);
    assert_eq!(p["scene"]["name"], "tiny_dwcnt");
    assert_eq!(p["scene_sha256"].as_str().unwrap().len(), 64);
    assert!(p["potential"]["rebo_sha256"].as_str().unwrap().len() == 64);
    assert!(p["summary"]["initial_rigidity"].as_f64().unwrap() > 0.0);
    assert_eq!(p["summary"]["load_kind"], "compression");
    assert_eq!(p["summary"]["units"]["rigidity"], "eV/A");
    // Three small compression steps stay uniform (phase I).
    assert_eq!(
        p["summary"]["phases"],
        serde_json::json!(["I", "I", "I", "I"])
    );
    // Snapshots of steps 0 and 2 (every 2nd) and the last one (3), in time order.
    let pvd = std::fs::read_to_string(out.join("morphology.pvd")).unwrap();
    let listed: Vec<&str> = pvd
        .split("file=\"morphology/")
        .skip(1)
        .map(|s| s.split('"').next().unwrap())
        .collect();
    assert_eq!(listed, ["step_0000.vtu", "step_0002.vtu", "step_0003.vtu"]);
    assert!(!out.join("morphology/step_0001.vtu").exists());
    for s in &listed {
        assert!(out.join("morphology").join(s).is_file(), "{s}");
    }
    let vtu = std::fs::read_to_string(out.join("morphology/step_0003.vtu")).unwrap();
    let attribute = |name: &str| -> usize {
        let after = vtu.split(&format!("{name}=\"")).nth(1).unwrap();
        after.split('"').next().unwrap().parse().unwrap()
    };
    let (points, cells) = (attribute("NumberOfPoints"), attribute("NumberOfCells"));
    // Two walls of columns x (spans + 1) samples; quads between neighbouring rows.
    assert!(points > 0 && cells > 0 && cells < points);
    assert!(vtu.contains("Name=\"radial_deviation_a\""));
    // An existing output directory is refused without --force, replaced with it.
    let scene = dir.path().join("tiny.json");
    let again = cntqc(&[
        "run",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
}

#[test]
fn a_bad_scene_fails_before_any_output() {
    let dir = TempDir::new("cli-run-bad");
    let scene = dir.path().join("bad.json");
    std::fs::write(
        &scene,
        TINY.replace("\"max_strain\": 0.006", "\"max_strian\": 0.006"),
    )
    .unwrap();
    let out = dir.path().join("out");
    let o = cntqc(&[
        "run",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.json") && err.contains("max_strian"),
        "{err}"
    );
    assert!(!out.exists() && !dir.path().join("out.partial").exists());
}

#[test]
fn a_bridged_run_reports_its_bridges_and_their_law() {
    let dir = TempDir::new("cli-run-bridges");
    let text = TINY.replacen(
        "\"length_a\": 20.0,",
        "\"length_a\": 20.0, \"bridges\": {\"type\": \"sp3\", \"density\": 0.01},",
        1,
    );
    let out = run_quietly(&dir, "bridged.json", &text);
    // The law read, and the file it came from with its sha256.
    let prov: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("provenance.json")).unwrap())
            .unwrap();
    let params =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/bridge_params.json");
    let sha = cntqc::calibration::records::sha256_hex(&std::fs::read(params).unwrap());
    let b = &prov["bridges"];
    assert_eq!(b["settings"]["params_sha256"].as_str(), Some(sha.as_str()));
    assert_eq!(b["settings"]["kind"].as_str(), Some("sp3"));
    // (10,10) over 20 A: 0.01 x 162.6 cells.
    let n = b["bridges_represented"].as_f64().unwrap();
    assert!((n - 1.626).abs() < 0.01, "{n}");
    // steps.csv: bridge energy and the bridges holding.
    let csv = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (e, alive) = (col("energy_bridge_ev"), col("bridges_alive"));
    let last: Vec<&str> = lines.last().unwrap().split(',').collect();
    assert!(
        last[e].parse::<f64>().unwrap() != 0.0,
        "bridge energy changes under load"
    );
    assert!((last[alive].parse::<f64>().unwrap() - n).abs() < 1e-9);
    let summary = std::fs::read_to_string(out.join("summary.txt")).unwrap();
    assert!(
        summary.contains("bridges: sp3 (calibrated law)"),
        "{summary}"
    );
}

#[test]
fn an_interrupted_run_leaves_its_steps_so_far_in_the_staging_directory() {
    // The tables are rewritten after every step (each file renamed into place), so a long
    // run that is killed keeps its moments and phases readable in OUT.partial.
    let dir = TempDir::new("cli-run-killed");
    let scene = dir.path().join("long.json");
    std::fs::write(
        &scene,
        TINY.replace("\"steps\": 3", "\"steps\": 400")
            .replace("\"max_strain\": 0.006", "\"max_strain\": 0.04"),
    )
    .unwrap();
    let out = dir.path().join("out");
    let mut child = Command::new(env!("CARGO_BIN_EXE_cntqc"))
        .args([
            "run",
            scene.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .spawn()
        .expect("the cntqc binary runs");
    let partial = dir.path().join("out.partial");
    let rows = |p: &std::path::Path| {
        std::fs::read_to_string(p.join("steps.csv"))
            .map_or(0, |t| t.lines().count().saturating_sub(1))
    };
    let started = std::time::Instant::now();
    while rows(&partial) < 3 && started.elapsed().as_secs() < 120 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the 400-step run ended early"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out.exists(), "a killed run must not look complete");
    let csv = std::fs::read_to_string(partial.join("steps.csv")).unwrap();
    let n = csv.lines().count() - 1;
    assert!((3..400).contains(&n), "{n} rows");
    // Every row is whole (as many fields as the header), the steps in order.
    let width = csv.lines().next().unwrap().split(',').count();
    let mut previous = None;
    for line in csv.lines().skip(1) {
        assert_eq!(line.split(',').count(), width, "{line}");
        let step: usize = line.split(',').next().unwrap().parse().unwrap();
        assert!(previous.is_none_or(|p| step > p), "{line}");
        previous = Some(step);
    }
    assert!(partial.join("morphology.csv").is_file());
}

#[test]
fn an_audit_adds_its_column_and_summary_line() {
    let dir = TempDir::new("cli-run-audit");
    let scene = TINY
        .replace(
            r#""vdw": { "quadrature": [2, 2] }"#,
            r#""vdw": { "model": "local", "audit": { "model": "exact", "quadrature": [3, 3], "relax": true } }"#,
        )
        .replace(r#""vtu_every": 2"#, r#""vtu_every": 0"#);
    assert!(scene.contains("audit"));
    let out = run_quietly(&dir, "audit.json", &scene);
    let csv = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let at = |c: &str| header.iter().position(|h| *h == c).unwrap();
    assert_eq!(at("energy_vdw_audit_ev"), at("energy_vdw_ev") + 1);
    assert_eq!(at("energy_audit_relaxed_ev"), at("energy_vdw_ev") + 2);
    assert_eq!(at("audit_evaluations"), header.len() - 1);
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            [
                "energy_vdw_ev",
                "energy_vdw_audit_ev",
                "energy_ev",
                "energy_audit_relaxed_ev",
            ]
            .iter()
            .map(|c| f[at(c)].parse().unwrap())
            .collect()
        })
        .collect();
    assert_eq!(rows.len(), 4);
    assert_eq!(rows[0][1], 0.0, "the relaxed state is the audit's zero");
    assert!(
        rows[1..].iter().all(|r| r[1] != r[0] && r[1] < 0.0),
        "the exact model's vdW energy, not the local one's: {rows:?}"
    );
    assert!(
        rows[1..]
            .iter()
            .all(|r| r[3] != r[2] && (r[3] / r[2] - 1.0).abs() < 0.02),
        "the exact model minimised from each state: {rows:?}"
    );
    let summary = std::fs::read_to_string(out.join("summary.txt")).unwrap();
    let line = |start: &str| {
        summary
            .lines()
            .find(|l| l.starts_with(start))
            .unwrap_or_else(|| panic!("no line `{start}` in {summary}"))
            .to_string()
    };
    let last = line("vdW audit at the last converged load 6.00000e-3");
    let worst = line("vdW audit (energy_audit_relaxed_ev): at most");
    for l in [&last, &worst] {
        assert!(!l.contains("NaN") && l.contains(" %"), "{l}");
    }
    assert!(
        !summary.contains("problem(s)"),
        "no audit problem on this tube: {summary}"
    );
}

//! The built `cntqc` binary on synthetic records in a temporary directory.

mod common;

use common::{rel, write_all, Synthetic, TempDir};
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn cntqc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cntqc"))
        .args(args)
        .env("SOURCE_DATE_EPOCH", "1700000000")
        .output()
        .expect("the cntqc binary runs")
}

fn fit(dir: &Path) -> Output {
    let d = dir.display().to_string();
    cntqc(&[
        "fit",
        "--records",
        &format!("{d}/records"),
        "--out",
        &format!("{d}/bridge_params.json"),
        "--plots",
        &format!("{d}/plots"),
    ])
}

fn setup(name: &str) -> (TempDir, Vec<Synthetic>) {
    let dir = TempDir::new(name);
    std::fs::create_dir(dir.path().join("records")).unwrap();
    let truth = write_all(&dir.path().join("records"));
    (dir, truth)
}

#[test]
fn fit_writes_the_parameter_file() {
    let (dir, truth) = setup("cli-fit");
    let out = fit(dir.path());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("fitted 3 bridge type(s)"), "{stdout}");
    let text = std::fs::read_to_string(dir.path().join("bridge_params.json")).unwrap();
    let v: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["date_of_fit"], "2023-11-14T22:13:20Z");
    assert_eq!(v["cntqc_version"], env!("CARGO_PKG_VERSION"));
    for t in &truth {
        let b = &v["bridges"][t.bridge];
        let num = |k: &str| b[k].as_f64().unwrap_or_else(|| panic!("{k} in {b}"));
        assert!(rel(num("r0_a"), t.law.r0_a) < 1e-6);
        assert!(rel(num("k_r_ev_per_a2"), t.law.k_r_ev_per_a2) < 1e-6);
        assert!(rel(num("k_theta_ev_per_rad2"), t.law.k_theta_ev_per_rad2) < 1e-6);
        assert!(rel(num("r_cut_a"), t.law.r_cut_a) < 1e-6);
        for k in [
            "r0_std_err_a",
            "k_r_std_err_ev_per_a2",
            "k_theta_std_err_ev_per_rad2",
        ] {
            assert!(num(k) >= 0.0 && num(k) < 1e-6, "{k} = {}", num(k));
        }
        assert!(b["plain_curvature"]["k_r_ev_per_a2"].is_f64());
        assert_eq!(
            b["pull_fit"]["selection"]["n_excluded_unconverged"],
            t.unconverged.len()
        );
        let prov = &b["provenance"]["pull"];
        for k in [
            "lammps_version",
            "potential_file",
            "potential_sha256",
            "ase_version",
            "input_hash",
            "git_revision",
            "date",
        ] {
            assert!(prov["run"][k].is_string(), "{k}");
        }
    }
    #[cfg(feature = "tables")]
    for t in &truth {
        for mode in ["pull", "shear"] {
            let png =
                std::fs::read(dir.path().join(format!("plots/{}_{mode}.png", t.bridge))).unwrap();
            assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        }
    }
}

#[test]
fn failure_writes_nothing() {
    let (dir, _) = setup("cli-fail");
    let csv = dir.path().join("records/sp2_parallel_shear.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(&csv, &text[..text.len() - 10]).unwrap();
    let out = fit(dir.path());
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("nothing written"), "{stderr}");
    assert!(
        stderr.contains("sp2_parallel_shear.csv") && stderr.contains("truncated"),
        "{stderr}"
    );
    assert!(stderr.contains("Fix:"), "{stderr}");
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec!["records".to_owned()], "left behind: {names:?}");
}

#[test]
fn failure_keeps_an_existing_parameter_file_intact() {
    let (dir, _) = setup("cli-keep");
    assert!(fit(dir.path()).status.success());
    let params = dir.path().join("bridge_params.json");
    let before = std::fs::read(&params).unwrap();
    std::fs::remove_file(dir.path().join("records/sp3_pull.json")).unwrap();
    let out = fit(dir.path());
    assert!(!out.status.success());
    assert_eq!(std::fs::read(&params).unwrap(), before);
}

#[cfg(feature = "tables")]
mod table {
    use super::*;
    use cntqc::units::{AJ_PER_NM2_PER_EV_PER_A2, AJ_PER_RAD2_PER_EV_PER_RAD2, NM_PER_A};

    /// The expected paper-unit values of one bridge, computed from the parameter file by the
    /// conversion constants: (column, value).
    fn expected(b: &Value) -> Vec<(&'static str, f64)> {
        let n = |k: &str| b[k].as_f64().unwrap();
        vec![
            ("r0_nm", n("r0_a") * NM_PER_A),
            (
                "k_r_aj_per_nm2",
                n("k_r_ev_per_a2") * AJ_PER_NM2_PER_EV_PER_A2,
            ),
            (
                "k_theta_aj_per_rad2",
                n("k_theta_ev_per_rad2") * AJ_PER_RAD2_PER_EV_PER_RAD2,
            ),
            ("r_cut_nm", n("r_cut_a") * NM_PER_A),
            (
                "k_r_plain_aj_per_nm2",
                b["plain_curvature"]["k_r_ev_per_a2"].as_f64().unwrap() * AJ_PER_NM2_PER_EV_PER_A2,
            ),
        ]
    }

    /// Published Table 1 values (PHYSICS.md) by bridge and column.
    fn table1(bridge: &str, column: &str) -> f64 {
        let sp3 = bridge == "sp3";
        match column {
            "r0_table1_nm" => 0.28,
            "k_r_table1_aj_per_nm2" => {
                if sp3 {
                    43.31
                } else {
                    34.60
                }
            }
            "k_theta_table1_aj_per_rad2" => {
                if sp3 {
                    2.20
                } else {
                    2.54
                }
            }
            "r_cut_table1_nm" => {
                if sp3 {
                    0.52
                } else {
                    0.57
                }
            }
            _ => unreachable!(),
        }
    }

    fn run_table(dir: &Path, format: &str) -> String {
        let params = dir.join("bridge_params.json").display().to_string();
        let out = cntqc(&["table", "--params", &params, "--format", format]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    }

    /// Check parsed rows (column name -> cell text) against the parameter file.
    fn check_rows(rows: &[Vec<(String, String)>], params: &Value, tol: f64) {
        assert_eq!(rows.len(), 3);
        for row in rows {
            let get = |c: &str| {
                row.iter()
                    .find(|(k, _)| k == c)
                    .unwrap_or_else(|| panic!("no column {c}"))
                    .1
                    .clone()
            };
            let num = |c: &str| -> f64 {
                get(c)
                    .trim_matches('$')
                    .parse()
                    .unwrap_or_else(|_| panic!("{c}: {}", get(c)))
            };
            let bridge = get("bridge");
            let b = &params["bridges"][&bridge];
            for (column, value) in expected(b) {
                assert!(
                    rel(num(column), value) < tol,
                    "{bridge} {column}: {} vs {value}",
                    num(column)
                );
            }
            for (column, fit_column, diff_column) in [
                ("r0_table1_nm", "r0_nm", "r0_rel_diff"),
                ("k_r_table1_aj_per_nm2", "k_r_aj_per_nm2", "k_r_rel_diff"),
                (
                    "k_theta_table1_aj_per_rad2",
                    "k_theta_aj_per_rad2",
                    "k_theta_rel_diff",
                ),
                ("r_cut_table1_nm", "r_cut_nm", "r_cut_rel_diff"),
            ] {
                let t = table1(&bridge, column);
                assert!(rel(num(column), t) < tol, "{bridge} {column}");
                let fit_value = expected(b)
                    .into_iter()
                    .find(|(c, _)| *c == fit_column)
                    .unwrap()
                    .1;
                let want = fit_value / t - 1.0;
                let got = num(diff_column);
                assert!(
                    (got - want).abs() < tol * want.abs().max(1.0),
                    "{bridge} {diff_column}: {got} vs {want}"
                );
            }
            if bridge == "sp2_perpendicular" {
                assert!(get("table1_row").contains("perpendicular"));
            }
        }
    }

    fn setup_fitted(name: &str) -> (TempDir, Value) {
        let (dir, _) = setup(name);
        assert!(fit(dir.path()).status.success());
        let params: Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("bridge_params.json")).unwrap(),
        )
        .unwrap();
        (dir, params)
    }

    #[test]
    fn json_format() {
        let (dir, params) = setup_fitted("table-json");
        let v: Value = serde_json::from_str(&run_table(dir.path(), "json")).unwrap();
        let rows: Vec<Vec<(String, String)>> = v["rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_object()
                    .unwrap()
                    .iter()
                    .map(|(k, v)| (k.clone(), v.as_str().map_or(v.to_string(), str::to_owned)))
                    .collect()
            })
            .collect();
        check_rows(&rows, &params, 1e-12);
    }

    #[test]
    fn csv_format() {
        let (dir, params) = setup_fitted("table-csv");
        let text = run_table(dir.path(), "csv");
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .unwrap()
            .split(',')
            .map(str::to_owned)
            .collect();
        let rows: Vec<Vec<(String, String)>> = lines
            .map(|l| {
                header
                    .iter()
                    .cloned()
                    .zip(l.split(',').map(str::to_owned))
                    .collect()
            })
            .collect();
        check_rows(&rows, &params, 1e-12);
    }

    #[test]
    fn md_format() {
        let (dir, params) = setup_fitted("table-md");
        let text = run_table(dir.path(), "md");
        let table: Vec<Vec<String>> = text
            .lines()
            .take_while(|l| l.starts_with('|'))
            .map(|l| {
                l.trim_matches('|')
                    .split(" | ")
                    .map(|c| c.trim().to_owned())
                    .collect()
            })
            .collect();
        assert!(
            table[1].iter().all(|c| c.starts_with("---")),
            "{:?}",
            table[1]
        );
        let rows: Vec<Vec<(String, String)>> = table[2..]
            .iter()
            .map(|r| table[0].iter().cloned().zip(r.iter().cloned()).collect())
            .collect();
        // Six significant digits.
        check_rows(&rows, &params, 1e-5);
        assert!(text.contains("Table 1"));
    }

    #[test]
    fn tex_format() {
        let (dir, params) = setup_fitted("table-tex");
        let text = run_table(dir.path(), "tex");
        assert!(text.contains("\\begin{tabular}") && text.contains("\\bottomrule"));
        let body: Vec<&str> = text
            .lines()
            .skip_while(|l| !l.starts_with("\\toprule"))
            .skip(1)
            .take_while(|l| !l.starts_with("\\bottomrule"))
            .filter(|l| !l.starts_with("\\midrule"))
            .collect();
        let split = |l: &str| -> Vec<String> {
            l.trim_end_matches(" \\\\")
                .split(" & ")
                .map(|c| c.replace("\\_", "_"))
                .collect()
        };
        let header = split(body[0]);
        let rows: Vec<Vec<(String, String)>> = body[1..]
            .iter()
            .map(|l| header.iter().cloned().zip(split(l)).collect())
            .collect();
        // Four significant digits.
        check_rows(&rows, &params, 1e-3);
    }

    #[test]
    fn missing_params_file_says_how_to_fix() {
        let dir = TempDir::new("table-missing");
        let p = dir.path().join("nope.json").display().to_string();
        let out = cntqc(&["table", "--params", &p, "--format", "md"]);
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("nope.json") && stderr.contains("cntqc fit"),
            "{stderr}"
        );
    }
}

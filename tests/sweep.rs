//! `cntqc sweep` end to end on a tiny DWCNT: the plan (cases, scenes, keys), the generated
//! Makefile run with `make -j 2`, resuming (done cases skipped, a changed scene rerun, a run
//! of the same physics under another name adopted), the Slurm script's dry run, the report,
//! the errors for bad sweep files, and the committed case scenes of every sweep in `sweeps/`.
#![cfg(feature = "tables")]

mod common;

use common::TempDir;
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_cntqc");

fn cntqc_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the cntqc binary runs")
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn err(o: &Output) -> String {
    assert!(!o.status.success(), "expected a failure");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const TINY: &str = r#"{
  "name": "tiny_dwcnt",
  "description": "tiny",
  "walls": [[5, 5], [10, 10]],
  "length_a": 20.0,
  "mesh": { "span_a": 3.0 },
  "vdw": { "quadrature": [2, 2] },
  "loading": { "kind": "compression", "max_strain": 0.006, "steps": 3 },
  "imperfection": { "amplitude_a": 0.001, "seed": 3 },
  "output": { "vtu_every": 0, "samples_per_span": 1 }
}"#;

fn spec(steps: usize) -> String {
    format!(
        r#"{{
  "name": "tiny",
  "description": "a tiny sweep",
  "loads": [
    {{"name": "compression", "scene": "base/tiny.json", "patch": {{"loading": {{"steps": {steps}}}}}}},
    {{"name": "torsion", "scene": "base/tiny.json",
     "patch": {{"loading": {{"kind": "torsion", "max_strain": null, "max_twist_rad_per_a": 0.002, "steps": 2}}}}}}
  ],
  "bridge_types": ["sp3"],
  "densities": [0.0, 0.01],
  "params": "paper",
  "slurm": {{"time": "00:10:00", "cpus_per_task": 1}}
}}"#
    )
}

fn setup(name: &str) -> TempDir {
    let dir = TempDir::new(name);
    std::fs::create_dir_all(dir.path().join("base")).unwrap();
    std::fs::write(dir.path().join("base/tiny.json"), TINY).unwrap();
    std::fs::write(dir.path().join("tiny.json"), spec(3)).unwrap();
    dir
}

/// The JSON file at `path`.
fn read_json(path: impl AsRef<Path>) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn plan(dir: &TempDir) -> Value {
    ok(&cntqc_in(dir.path(), &["sweep", "plan", "tiny.json"]));
    read_json(dir.path().join("sweeps/tiny/plan.json"))
}

fn case_names(plan: &Value) -> Vec<String> {
    plan["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap().to_string())
        .collect()
}

fn make(dir: &TempDir, target: &str) -> Output {
    Command::new("make")
        .args(["-s", "-f", "sweeps/tiny/Makefile", "-j", "2", target])
        .arg(format!("CNTQC={BIN}"))
        .current_dir(dir.path())
        .output()
        .expect("make runs")
}

#[test]
fn plan_expands_the_cases_with_their_scenes_and_keys() {
    let dir = setup("sweep-plan");
    let p = plan(&dir);
    assert_eq!(
        case_names(&p),
        [
            "compression_none",
            "compression_sp3_1pct",
            "torsion_none",
            "torsion_sp3_1pct"
        ]
    );
    let keys: Vec<&str> = p["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["key"].as_str().unwrap())
        .collect();
    for (i, k) in keys.iter().enumerate() {
        assert_eq!(k.len(), 64);
        assert!(!keys[..i].contains(k), "every case has its own key");
    }
    // The scenes are the base scene patched, renamed and given their bridges.
    let scene = read_json(dir.path().join("sweeps/tiny/scenes/torsion_sp3_1pct.json"));
    assert_eq!(scene["name"], "tiny_torsion_sp3_1pct");
    assert_eq!(scene["loading"]["kind"], "torsion");
    assert!(
        scene["loading"].get("max_strain").is_none(),
        "null removes a key"
    );
    assert_eq!(scene["bridges"]["type"], "sp3");
    assert_eq!(scene["bridges"]["density"], 0.01);
    assert_eq!(scene["bridges"]["params"], "paper");
    let none = read_json(dir.path().join("sweeps/tiny/scenes/compression_none.json"));
    assert!(none.get("bridges").is_none());
    assert_eq!(none["loading"]["steps"], 3);
    // Planning again changes nothing.
    assert_eq!(plan(&dir)["cases"], p["cases"]);
    // Another density replaces the cases, and the scenes directory follows.
    let other = spec(3).replace("[0.0, 0.01]", "[0.0, 0.005]");
    std::fs::write(dir.path().join("tiny.json"), other).unwrap();
    let p2 = plan(&dir);
    assert_eq!(
        case_names(&p2),
        [
            "compression_none",
            "compression_sp3_0p5pct",
            "torsion_none",
            "torsion_sp3_0p5pct"
        ]
    );
    let mut files: Vec<String> = std::fs::read_dir(dir.path().join("sweeps/tiny/scenes"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(
        files,
        [
            "compression_none.json",
            "compression_sp3_0p5pct.json",
            "torsion_none.json",
            "torsion_sp3_0p5pct.json"
        ]
    );
    assert_eq!(
        p2["cases"][0]["key"], p["cases"][0]["key"],
        "the unchanged case keeps its key"
    ); // Seeds: every case once per seed, the imperfection's seed replaced.
    let seeded = spec(3).replace(
        "\"params\": \"paper\",",
        "\"params\": \"paper\", \"seeds\": [5, 6],",
    );
    std::fs::write(dir.path().join("tiny.json"), seeded).unwrap();
    let p3 = plan(&dir);
    let names = case_names(&p3);
    assert_eq!(names.len(), 8);
    assert_eq!(
        names[..2],
        ["compression_none_seed5", "compression_none_seed6"]
    );
    let scene = read_json(
        dir.path()
            .join("sweeps/tiny/scenes/torsion_sp3_1pct_seed6.json"),
    );
    assert_eq!(scene["imperfection"]["seed"], 6);
    assert_eq!(p3["cases"][7]["seed"], 6);
}

#[test]
fn make_runs_the_cases_resumes_by_key_and_reports() {
    let dir = setup("sweep-make");
    plan(&dir);
    let o = make(&dir, "all");
    let out = ok(&o);
    assert_eq!(out.matches(": done (key").count(), 4, "{out}");
    // Everything done: a second make skips every case.
    let out = ok(&make(&dir, "all"));
    assert_eq!(out.matches("done, skipping").count(), 4, "{out}");

    // The report: one row per case, in the paper's units too.
    let out = ok(&make(&dir, "report"));
    assert!(out.contains("4 of 4 cases done"), "{out}");
    let report = dir.path().join("sweeps/tiny/report");
    for f in [
        "sweep.csv",
        "sweep.parquet",
        "report.md",
        "phase_diagram.png",
        "rigidity.png",
    ] {
        assert!(report.join(f).is_file(), "{f}");
    }
    assert!(!dir.path().join("sweeps/tiny/report.partial").exists());
    let csv = std::fs::read_to_string(report.join("sweep.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 5, "{csv}");
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let row: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(row[col("case")], "compression_none");
    assert_eq!(row[col("status")], "done");
    assert_eq!(row[col("rigidity_unit_paper")], "nN");
    // The initial rigidity in nN is the one in eV/A times 1.602.
    let ev: f64 = row[col("initial_rigidity")].parse().unwrap();
    let prov = read_json(
        dir.path()
            .join("sweeps/tiny/runs/compression_none/provenance.json"),
    );
    let summary = prov["summary"]["initial_rigidity"].as_f64().unwrap();
    assert!(
        (ev - summary).abs() <= 1e-6 * summary.abs(),
        "{ev} vs {summary}"
    );
    let torsion: Vec<&str> = lines[3].split(',').collect();
    assert_eq!(torsion[col("load_unit_paper")], "twist per length (rad/nm)");
    assert_eq!(torsion[col("max_load")].parse::<f64>().unwrap(), 0.002);

    // A changed scene (one more compression step) makes the compression cases stale only.
    std::fs::write(dir.path().join("tiny.json"), spec(4)).unwrap();
    let out = ok(&cntqc_in(dir.path(), &["sweep", "plan", "tiny.json"]));
    assert_eq!(out.matches(" stale ").count(), 2, "{out}");
    assert_eq!(out.matches(" done ").count(), 2, "{out}");
    let dry = ok(&cntqc_in(
        dir.path(),
        &[
            "sweep",
            "case",
            "sweeps/tiny",
            "compression_none",
            "--dry-run",
        ],
    ));
    assert!(
        dry.contains("stale, would run `cntqc run sweeps/tiny/scenes/compression_none.json"),
        "{dry}"
    );

    // A run of the same physics under another scene name counts as done (adopted).
    let adopted = dir.path().join("elsewhere.json");
    let mut scene = read_json(dir.path().join("sweeps/tiny/scenes/compression_none.json"));
    scene["name"] = "some_other_name".into();
    scene["description"] = "run by hand".into();
    scene["output"]["vtu_every"] = 1.into();
    std::fs::write(&adopted, serde_json::to_string(&scene).unwrap()).unwrap();
    ok(&cntqc_in(
        dir.path(),
        &[
            "run",
            "elsewhere.json",
            "--out",
            "sweeps/tiny/runs/compression_none",
            "--force",
            "--quiet",
        ],
    ));
    let out = ok(&cntqc_in(
        dir.path(),
        &["sweep", "case", "sweeps/tiny", "compression_none"],
    ));
    assert!(out.contains("done, skipping"), "{out}");

    // A scene edited after planning is refused, naming the fix.
    let path = dir.path().join("sweeps/tiny/scenes/torsion_none.json");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, text.replace("\"seed\": 3", "\"seed\": 4")).unwrap();
    let e = err(&cntqc_in(
        dir.path(),
        &["sweep", "case", "sweeps/tiny", "torsion_none"],
    ));
    assert!(
        e.contains("no longer has the planned key") && e.contains("cntqc sweep plan"),
        "{e}"
    );
}

#[test]
fn the_slurm_array_maps_every_index_to_its_case() {
    let dir = setup("sweep-slurm");
    let p = plan(&dir);
    let script = std::fs::read_to_string(dir.path().join("sweeps/tiny/sweep.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-3"), "{script}");
    assert!(script.contains("#SBATCH --time=00:10:00"), "{script}");
    assert!(script.contains("#SBATCH --cpus-per-task=1"), "{script}");
    let run = |index: Option<usize>| {
        let mut c = Command::new("bash");
        c.arg("sweeps/tiny/sweep.sbatch")
            .current_dir(dir.path())
            .env("CNTQC", BIN)
            .env("CNTQC_SWEEP_DRY_RUN", "1")
            .env_remove("SLURM_ARRAY_TASK_ID");
        if let Some(i) = index {
            c.env("SLURM_ARRAY_TASK_ID", i.to_string());
        }
        c.output().unwrap()
    };
    for (i, name) in case_names(&p).iter().enumerate() {
        let out = ok(&run(Some(i)));
        assert!(
            out.contains(&format!("case {name} (index {i}): missing, would run")),
            "{out}"
        );
    }
    assert!(
        !dir.path().join("sweeps/tiny/runs").exists(),
        "a dry run runs nothing"
    );
    let e = err(&run(Some(4)));
    assert!(e.contains("has 4 cases (indices 0-3), not index 4"), "{e}");
    let e = err(&run(None));
    assert!(e.contains("submit with sbatch"), "{e}");
}

#[test]
fn bad_sweep_files_name_the_field() {
    let dir = setup("sweep-bad");
    let cases: [(&str, String, &str); 10] = [
        (
            "name",
            spec(3).replace("\"tiny\",", "\"Tiny sweep\","),
            "not a plain name",
        ),
        (
            "loads[1].name",
            spec(3).replace("\"name\": \"torsion\"", "\"name\": \"compression\""),
            "appears twice",
        ),
        (
            "densities[1]",
            spec(3).replace("0.01]", "-0.01]"),
            "not a density",
        ),
        (
            "bridge_types",
            spec(3).replace("[\"sp3\"]", "[]"),
            "is empty while a density is positive",
        ),
        (
            "bridge_types[0]",
            spec(3).replace("\"sp3\"", "\"sp4\""),
            "unknown variant",
        ),
        (
            "slurm.time",
            spec(3).replace("00:10:00", "ten minutes"),
            "not a Slurm time",
        ),
        (
            "loads[0].scene",
            spec(3).replace(
                "\"base/tiny.json\", \"patch\"",
                "\"base/missing.json\", \"patch\"",
            ),
            "cannot read",
        ),
        (
            "loads[0].patch",
            spec(3).replace("{\"loading\": {\"steps\": 3}}", "[1]"),
            "must be an object",
        ),
        (
            "parms",
            spec(3).replace("\"params\"", "\"parms\""),
            "unknown field",
        ),
        (
            "seeds[1]",
            spec(3).replace(
                "\"params\": \"paper\",",
                "\"params\": \"paper\", \"seeds\": [1, 1],",
            ),
            "appears twice",
        ),
    ];
    for (field, text, message) in cases {
        std::fs::write(dir.path().join("bad.json"), text).unwrap();
        let e = err(&cntqc_in(dir.path(), &["sweep", "plan", "bad.json"]));
        assert!(
            e.contains("bad.json") && e.contains(&format!("`{field}`")) && e.contains(message),
            "{field}: {e}"
        );
    }
    // A patch that makes a scene invalid names the case and the scene's field.
    std::fs::write(dir.path().join("bad.json"), spec(0)).unwrap();
    let e = err(&cntqc_in(dir.path(), &["sweep", "plan", "bad.json"]));
    assert!(
        e.contains("case `compression_none`") && e.contains("loading.steps"),
        "{e}"
    );
    // A case that is not in the plan, and a plan made elsewhere.
    plan(&dir);
    let e = err(&cntqc_in(
        dir.path(),
        &["sweep", "case", "sweeps/tiny", "bending_none"],
    ));
    assert!(
        e.contains("has no case `bending_none`") && e.contains("torsion_sp3_1pct"),
        "{e}"
    );
    let sub = dir.path().join("base");
    let e = err(&cntqc_in(&sub, &["sweep", "report", "../sweeps/tiny"]));
    assert!(e.contains("the plan was made in"), "{e}");
}

/// The committed case scenes of every sweep file in `sweeps/` are what `cntqc sweep plan`
/// makes of it today.
#[test]
fn the_committed_sweep_scenes_are_current() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut specs: Vec<_> = std::fs::read_dir(repo.join("sweeps"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    specs.sort();
    assert!(
        specs.len() >= 2,
        "sweeps/ holds the reduced and the bending sweep"
    );
    for spec in specs {
        let name = spec.file_stem().unwrap().to_string_lossy().into_owned();
        let dir = TempDir::new(&format!("sweep-committed-{name}"));
        let o = Command::new(BIN)
            .args(["sweep", "plan"])
            .arg(&spec)
            .args(["--out", "planned"])
            .env(
                "CNTQC_BRIDGE_PARAMS",
                repo.join("calibration/bridge_params.json"),
            )
            .current_dir(dir.path())
            .output()
            .unwrap();
        ok(&o);
        let committed = repo.join("sweeps").join(&name).join("scenes");
        let mut names: Vec<_> = std::fs::read_dir(&committed)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        names.sort();
        let mut fresh_names: Vec<_> = std::fs::read_dir(dir.path().join("planned/scenes"))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        fresh_names.sort();
        assert_eq!(names, fresh_names, "{name}: the case scenes");
        for n in names {
            let fresh =
                std::fs::read_to_string(dir.path().join("planned/scenes").join(&n)).unwrap();
            let kept = std::fs::read_to_string(committed.join(&n)).unwrap();
            assert_eq!(
                fresh, kept,
                "{name}/{n:?}: run `make sweep-plan SWEEP=sweeps/{name}.json` and commit sweeps/{name}/scenes"
            );
        }
    }
}

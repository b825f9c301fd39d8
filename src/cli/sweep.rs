//! `cntqc sweep plan|case|report`: bridge type x density x load sweeps ([`cntqc::sweep`]).
//!
//! - `plan SWEEP.json [--out DIR]`: the case scenes (`DIR/scenes/`), `DIR/plan.json`,
//!   `DIR/Makefile` and `DIR/sweep.sbatch`; prints each case's status.
//! - `case DIR (CASE | --index K) [--dry-run] [--force]`: run one case (`cntqc run` into
//!   `DIR/runs/CASE`) unless its finished run has the case's key.
//! - `report DIR`: `DIR/report/` (table, phase diagram, rigidity plot; the `tables` build).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use cntqc::potential::default_rebo_path;
use cntqc::scene::Scene;
use cntqc::sweep::{self, jobs, Plan, Status, SweepSpec};

use super::sha256_file;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Sub,
}

#[derive(clap::Subcommand)]
enum Sub {
    /// Expand a sweep file into case scenes, plan.json, a Makefile and a Slurm script.
    Plan {
        /// Sweep file (JSON; see sweeps/ and the README).
        spec: PathBuf,
        /// Sweep directory (default: sweeps/<name>, relative to the working directory).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// CH.rebo to key the cases with (default: the installed LAMMPS's).
        #[arg(long, value_name = "PATH")]
        rebo_file: Option<PathBuf>,
    },
    /// Run one case of a plan unless it is done (by content key).
    Case {
        /// Sweep directory (holding plan.json).
        dir: PathBuf,
        /// Case name (see plan.json).
        case: Option<String>,
        /// The case by its index in plan.json (the Slurm array index).
        #[arg(long, value_name = "K")]
        index: Option<usize>,
        /// Say what would be done, run nothing.
        #[arg(long)]
        dry_run: bool,
        /// Run even a done or incomplete case again.
        #[arg(long)]
        force: bool,
    },
    /// Tables and plots of the finished cases: DIR/report/.
    Report {
        /// Sweep directory (holding plan.json).
        dir: PathBuf,
    },
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Sub::Plan {
            spec,
            out,
            rebo_file,
        } => plan(&spec, out, rebo_file),
        Sub::Case {
            dir,
            case,
            index,
            dry_run,
            force,
        } => run_case(&dir, case.as_deref(), index, dry_run, force),
        Sub::Report { dir } => report(&dir),
    }
}

fn plan(spec_path: &Path, out: Option<PathBuf>, rebo_file: Option<PathBuf>) -> anyhow::Result<()> {
    let spec = SweepSpec::load(spec_path)?;
    let dir = out.unwrap_or_else(|| PathBuf::from("sweeps").join(&spec.name));
    if dir.is_absolute() {
        bail!(
            "--out {}: give the sweep directory relative to the working directory (the plan's \
             paths are relative to it)",
            dir.display()
        );
    }
    let root = std::env::current_dir().context("reading the working directory")?;
    let rebo = match rebo_file {
        Some(p) => p,
        None => default_rebo_path().map_err(anyhow::Error::msg)?,
    };
    let rebo_sha = sha256_file(&rebo)?;
    let (plan, texts) = sweep::plan(&spec, spec_path, &root, &dir, &rebo_sha)?;
    let scenes = dir.join("scenes");
    for d in [&dir, &scenes, &dir.join("logs")] {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    // The scenes directory holds exactly the plan's scenes.
    for entry in
        std::fs::read_dir(&scenes).with_context(|| format!("reading {}", scenes.display()))?
    {
        let p = entry?.path();
        let planned = plan
            .cases
            .iter()
            .any(|c| root.join(&c.scene) == root.join(&p));
        if p.extension().is_some_and(|e| e == "json") && !planned {
            std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
        }
    }
    for (case, text) in plan.cases.iter().zip(&texts) {
        // Unchanged scenes keep their file (and time stamp).
        if std::fs::read_to_string(&case.scene).ok().as_deref() != Some(text.as_str()) {
            sweep::write_atomic(&case.scene, text)?;
        }
    }
    let exe = std::env::current_exe().context("locating the cntqc binary")?;
    sweep::write_atomic(
        &dir.join("plan.json"),
        &(serde_json::to_string_pretty(&plan)? + "\n"),
    )?;
    sweep::write_atomic(&dir.join("Makefile"), &jobs::makefile(&plan, &exe))?;
    sweep::write_atomic(
        &dir.join("sweep.sbatch"),
        &jobs::sbatch(&plan, &spec.slurm, &exe),
    )?;
    println!(
        "sweep `{}`: {} cases in {} (plan.json, scenes/, Makefile, sweep.sbatch)",
        plan.name,
        plan.cases.len(),
        dir.display()
    );
    let width = plan.cases.iter().map(|c| c.name.len()).max().unwrap_or(0);
    for c in &plan.cases {
        let st = sweep::status(&root, c);
        println!(
            "  [{:>2}] {:<width$} {:<10} key {}",
            c.index,
            c.name,
            st.label(),
            &c.key[..12]
        );
    }
    println!(
        "next: make -f {0}/Makefile -j 2 (this machine), or sbatch {0}/sweep.sbatch (Slurm); then cntqc sweep report {0}",
        dir.display()
    );
    Ok(())
}

/// The plan of `dir`, with the working directory checked against its root.
fn load_plan(dir: &Path) -> anyhow::Result<Plan> {
    let plan = sweep::read_plan(dir)?;
    let cwd = std::env::current_dir().context("reading the working directory")?;
    if std::fs::canonicalize(&cwd).ok() != std::fs::canonicalize(&plan.root).ok() {
        bail!(
            "{}: the plan was made in {} and its paths are relative to it. Fix: run from there, \
             or plan again here",
            dir.join("plan.json").display(),
            plan.root.display()
        );
    }
    Ok(plan)
}

fn run_case(
    dir: &Path,
    name: Option<&str>,
    index: Option<usize>,
    dry_run: bool,
    force: bool,
) -> anyhow::Result<()> {
    let plan = load_plan(dir)?;
    let case = sweep::find_case(&plan, name, index).map_err(anyhow::Error::msg)?;
    // The scene on disk must still be the planned one.
    let scene = Scene::load(&case.scene)?;
    let key = sweep::scene_key(&scene, &case.scene, &plan.rebo_sha256)?;
    if key != case.key {
        bail!(
            "{}: its physics no longer has the planned key (the file, the bridge parameters or \
             CH.rebo changed). Fix: run `cntqc sweep plan {}` again",
            case.scene.display(),
            plan.spec_file.display()
        );
    }
    let st = sweep::status(&plan.root, case);
    let what = format!("case {} (index {})", case.name, case.index);
    if !st.needs_run() && !force {
        println!(
            "{what}: {}, skipping (key {})",
            match st {
                Status::Incomplete => "ran and stopped early (see its summary.txt; --force reruns)",
                _ => "done",
            },
            &case.key[..12]
        );
        return Ok(());
    }
    if let Status::Stale(old) = &st {
        eprintln!(
            "{what}: {} holds a run of other physics (key {}), replacing it",
            case.run_dir.display(),
            &old[..old.len().min(12)]
        );
    }
    let command = format!(
        "cntqc run {} --out {} --force",
        case.scene.display(),
        case.run_dir.display()
    );
    if dry_run {
        println!("{what}: {}, would run `{command}`", st.label());
        return Ok(());
    }
    eprintln!("{what}: {}, running `{command}`", st.label());
    super::run::run(super::run::Args {
        scene: case.scene.clone(),
        out: Some(case.run_dir.clone()),
        force: true,
        rebo_file: None,
        quiet: false,
    })?;
    println!("{what}: done (key {})", &case.key[..12]);
    Ok(())
}

#[cfg(feature = "tables")]
fn report(dir: &Path) -> anyhow::Result<()> {
    let plan = load_plan(dir)?;
    let (rows, out) = cntqc::output::sweep::write(&plan, dir)?;
    let done = rows.iter().filter(|r| r.status == Status::Done).count();
    println!(
        "sweep `{}`: {done} of {} cases done; report in {} (sweep.csv, sweep.parquet, report.md, phase_diagram.png, rigidity.png)",
        plan.name,
        rows.len(),
        out.display()
    );
    for r in rows.iter().filter(|r| r.status != Status::Done) {
        println!("  {}: {}", r.case.name, r.status.label());
    }
    Ok(())
}

#[cfg(not(feature = "tables"))]
fn report(dir: &Path) -> anyhow::Result<()> {
    let _ = dir;
    bail!(
        "`cntqc sweep report` writes tables and plots with the `tables` feature (polars, \
         plotters), and this binary was built without it. Fix: rebuild with default features \
         (`make build`)"
    )
}

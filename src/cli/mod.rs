//! Command-line interface. Only this module knows clap: parse -> validated options -> run.

use anyhow::Context;
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod fit;
mod material;
mod run;
mod stress;
mod sweep;
mod table;

#[derive(Parser)]
#[command(
    name = "cntqc",
    version,
    about = "Multiscale mechanics of bridged multi-walled carbon nanotubes"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// REBO-II / exponential Cauchy-Born material queries; prints one JSON object on stdout.
    Material(material::Args),
    /// Fit the bridge laws (k_r, r_0, k_theta, r_cut) from the LAMMPS calibration records.
    Fit(fit::Args),
    /// Print the calibrated bridge parameters in the paper's units beside Table 1.
    Table(table::Args),
    /// Run a scene (shell solver): steps.csv/.parquet/.png, provenance, VTU morphologies.
    Run(run::Args),
    /// The seeded, randomised stress suite: every solve must end converged or with a typed reason.
    Stress(stress::Args),
    /// Bridge type x density x load sweeps: plan (scenes, Makefile, Slurm script), case, report.
    Sweep(sweep::Args),
}

/// The staging directory of an output directory `out`: `out.partial` beside it (`runs/x/`
/// and `runs/x` both stage in `runs/x.partial`), emptied of a stale earlier attempt and
/// created. `example` names a valid `--out` in the error for a path without a final name.
pub(crate) fn staging_dir(out: &Path, example: &str) -> anyhow::Result<PathBuf> {
    let Some(leaf) = out.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        anyhow::bail!(
            "--out {} does not name a directory. Fix: give a path such as {example}",
            out.display()
        );
    };
    let partial = out
        .parent()
        .unwrap_or_else(|| Path::new(""))
        .join(format!("{leaf}.partial"));
    if partial.exists() {
        std::fs::remove_dir_all(&partial)
            .with_context(|| format!("removing the stale {}", partial.display()))?;
    }
    std::fs::create_dir_all(&partial).with_context(|| format!("creating {}", partial.display()))?;
    Ok(partial)
}

/// The sha256 of the file at `path` (hex), naming the file in the error.
pub(crate) fn sha256_file(path: &Path) -> anyhow::Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(cntqc::calibration::records::sha256_hex(&bytes))
}

/// Write `text` to `path`, naming the file in the error.
pub(crate) fn write_text(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    // Plots use the bundled font only: register it before anything draws.
    #[cfg(feature = "tables")]
    if let Err(e) = cntqc::output::plots::register_font() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let result = match cli.command {
        Command::Material(a) => material::run(a),
        Command::Fit(a) => fit::run(a),
        Command::Table(a) => table::run(a),
        Command::Run(a) => run::run(a),
        Command::Stress(a) => stress::run(a),
        Command::Sweep(a) => sweep::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

//! Command-line interface. Only this module knows clap: parse -> validated options -> run.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod fit;
mod material;
mod run;
mod stress;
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
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

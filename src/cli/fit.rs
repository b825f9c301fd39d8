//! `cntqc fit`: fit the bridge laws from the stage-one records and write `bridge_params.json`
//! (plus PNG plots with the feature `tables`). All or nothing: if any bridge type fails, no
//! parameter file is written.

use anyhow::Context;
use cntqc::calibration::fit::{fit_directory, Calibration, FitOptions};
use cntqc::calibration::params::{now_iso8601_utc, BridgeParamsFile};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Directory of the stage-one records (`<bridge>_<pull|shear>.csv` + `.json`).
    #[arg(long, default_value = "calibration/records")]
    records: PathBuf,
    /// Parameter file to write (atomically; nothing is written if any bridge type fails).
    #[arg(long, default_value = "calibration/bridge_params.json")]
    out: PathBuf,
    /// Directory for the PNG plots of each curve with its fit.
    #[arg(long, default_value = "calibration/plots")]
    plots: PathBuf,
    /// Write no plots.
    #[arg(long)]
    no_plots: bool,
    /// Increments (from increment 0) of the quadratic giving the plain-curvature k_r.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u16).range(3..))]
    curvature_points: u16,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let options = FitOptions {
        curvature_points: usize::from(args.curvature_points),
        ..FitOptions::default()
    };
    let nothing_written = || format!("nothing written to {}", args.out.display());
    let calibration = fit_directory(&args.records, &options).with_context(nothing_written)?;
    let plots = write_plots(&args, &calibration).with_context(nothing_written)?;
    let file = BridgeParamsFile::from_calibration(&calibration, now_iso8601_utc());
    file.write_atomic(&args.out)?;
    print_summary(&args.out, &calibration, &file, &plots);
    Ok(())
}

#[cfg(feature = "tables")]
fn write_plots(args: &Args, calibration: &Calibration) -> anyhow::Result<Option<Vec<PathBuf>>> {
    if args.no_plots {
        return Ok(None);
    }
    Ok(Some(cntqc::output::plots::write_all(
        &args.plots,
        &calibration.bridges,
    )?))
}

#[cfg(not(feature = "tables"))]
fn write_plots(_args: &Args, _calibration: &Calibration) -> anyhow::Result<Option<Vec<PathBuf>>> {
    Ok(None)
}

fn print_summary(
    out: &Path,
    calibration: &Calibration,
    file: &BridgeParamsFile,
    plots: &Option<Vec<PathBuf>>,
) {
    println!(
        "fitted {} bridge type(s) from {} (convention: r_0 from the pre-strain energy)",
        file.bridges.len(),
        calibration.records_dir.display()
    );
    for (bridge, p) in &file.bridges {
        println!(
            "  {bridge:<18} r0 = {:.5} +- {:.1e} A  k_r = {:.5} +- {:.1e} eV/A^2  k_theta = {:.5} +- {:.1e} eV/rad^2  r_cut = {:.4} +- {:.4} A",
            p.r0_a,
            p.r0_std_err_a,
            p.k_r_ev_per_a2,
            p.k_r_std_err_ev_per_a2,
            p.k_theta_ev_per_rad2,
            p.k_theta_std_err_ev_per_rad2,
            p.r_cut_a,
            p.r_cut_resolution_a
        );
        println!(
            "  {:<18} plain-curvature k_r = {:.5} eV/A^2 ({:.2}x); E_pre = {:.5} eV; pull: {} points, {} unconverged + {} after break excluded, rms {:.2e} eV; shear: {} points, {} + {} excluded, rms {:.2e} eV",
            "",
            p.plain_curvature.k_r_ev_per_a2,
            p.plain_curvature.k_r_ev_per_a2 / p.k_r_ev_per_a2,
            p.e_pre_ev,
            p.pull_fit.selection.n_points,
            p.pull_fit.selection.n_excluded_unconverged,
            p.pull_fit.selection.n_excluded_after_break,
            p.pull_fit.rms_residual_ev,
            p.shear_fit.selection.n_points,
            p.shear_fit.selection.n_excluded_unconverged,
            p.shear_fit.selection.n_excluded_after_break,
            p.shear_fit.rms_residual_ev
        );
        println!("  {:<18} {}", "", p.r_cut_note);
        for w in &p.warnings {
            println!("  {:<18} warning: {w}", "");
        }
    }
    for name in &calibration.ignored_files {
        println!("note: ignored {name} (not a known bridge type)");
    }
    match plots {
        Some(files) => println!(
            "wrote {} plot(s): {}",
            files.len(),
            files
                .iter()
                .map(|f| f.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        None if cfg!(feature = "tables") => println!("plots: skipped (--no-plots)"),
        None => println!("plots: skipped (cntqc built without the `tables` feature)"),
    }
    println!("wrote {}", out.display());
}

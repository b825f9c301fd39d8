//! `cntqc run SCENE --out DIR`: run a scene with the shell solver and write
//! `DIR/steps.csv`, `DIR/steps.parquet`, `DIR/steps.png`, `DIR/provenance.json`,
//! `DIR/summary.txt` and the morphologies `DIR/morphology/step_NNNN.vtu` with
//! `DIR/morphology.pvd` (ParaView).
//!
//! Everything is written into `DIR.partial` first and renamed to `DIR` at the end, so a
//! directory named `DIR` is always a finished run. A run that stops early (a load step that
//! does not converge after the allowed halvings) is still written, marked
//! `"complete": false` in provenance.json and on the first line of summary.txt, and the
//! command exits with an error.

use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Scene file (JSON; see scenes/ and the README).
    pub(super) scene: PathBuf,
    /// Output directory (created; must not exist unless --force).
    #[arg(long, value_name = "DIR")]
    pub(super) out: Option<PathBuf>,
    /// Replace an existing output directory.
    #[arg(long)]
    pub(super) force: bool,
    /// CH.rebo to read (default: the installed LAMMPS's, see `make venv`).
    #[arg(long, value_name = "PATH")]
    pub(super) rebo_file: Option<PathBuf>,
    /// No progress display.
    #[arg(long, short)]
    pub(super) quiet: bool,
}

#[cfg(feature = "tables")]
mod imp;

#[cfg(feature = "tables")]
pub fn run(args: Args) -> anyhow::Result<()> {
    imp::run(args)
}

#[cfg(not(feature = "tables"))]
pub fn run(args: Args) -> anyhow::Result<()> {
    let _ = args;
    anyhow::bail!(
        "`cntqc run` writes its tables and plots with the `tables` feature (polars, plotters), \
         and this binary was built without it. Fix: rebuild with default features (`make build`)"
    )
}

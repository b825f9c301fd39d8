//! Tables and plots (polars, plotters): the thin output layer, behind the feature `tables`.
//!
//! The only place where the internal eV / Angstrom / radian values are converted to the
//! paper's aJ and nm ([`crate::units`]). [`table`] builds the comparison with the published
//! Table 1 as a polars DataFrame; each output format has its own file ([`md`], [`csv`],
//! [`tex`], [`json`]); [`plots`] draws each calibration curve with its fit.

pub mod csv;
pub mod json;
pub mod md;
pub mod plots;
pub mod run_plot;
pub mod steps;
pub mod sweep;
pub mod table;
pub mod tex;
pub mod vtu;

use std::path::PathBuf;

/// The formats of `cntqc table`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Md,
    Csv,
    Tex,
    Json,
}

/// Render the comparison table in `format`.
pub fn render(table: &table::ComparisonTable, format: Format) -> Result<String, OutputError> {
    match format {
        Format::Md => md::render(table),
        Format::Csv => csv::render(table),
        Format::Tex => tex::render(table),
        Format::Json => json::render(table),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error(transparent)]
    Polars(#[from] polars::error::PolarsError),
    #[error("{}: cannot draw the plot ({message}). Fix: check that the directory is writable, or pass `--plots DIR` / `--no-plots`", path.display())]
    Plot { path: PathBuf, message: String },
    #[error("{}: cannot create the plot directory ({cause}). Fix: pass a writable `--plots DIR`, or `--no-plots`", path.display())]
    PlotDir {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("the bundled font assets/fonts/DejaVuSans.ttf could not be loaded")]
    Font,
    #[error("{}: cannot write ({cause}). Fix: choose a writable --out directory", path.display())]
    Write {
        path: PathBuf,
        #[source]
        cause: std::io::Error,
    },
    #[error("{}: cannot read ({message}). Fix: run the case again (cntqc sweep case DIR CASE --force)", path.display())]
    Read { path: PathBuf, message: String },
    #[error("{}: cannot draw ({message})", path.display())]
    Draw { path: PathBuf, message: String },
    #[error("morphology output: {0}")]
    Morphology(String),
}

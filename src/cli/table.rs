//! `cntqc table`: the calibrated bridge parameters in the paper's units beside Table 1.

use std::path::PathBuf;

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Format {
    Md,
    Csv,
    Tex,
    Json,
}

#[derive(clap::Args)]
pub struct Args {
    /// Parameter file written by `cntqc fit`.
    #[arg(long, default_value = "calibration/bridge_params.json")]
    params: PathBuf,
    /// Output format (printed on stdout).
    #[arg(long, value_enum, default_value_t = Format::Md)]
    format: Format,
}

#[cfg(feature = "tables")]
pub fn run(args: Args) -> anyhow::Result<()> {
    use cntqc::calibration::params::BridgeParamsFile;
    use cntqc::output;
    let params = BridgeParamsFile::load(&args.params)?;
    let table = output::table::comparison(&params, &args.params.display().to_string())?;
    let format = match args.format {
        Format::Md => output::Format::Md,
        Format::Csv => output::Format::Csv,
        Format::Tex => output::Format::Tex,
        Format::Json => output::Format::Json,
    };
    print!("{}", output::render(&table, format)?);
    Ok(())
}

#[cfg(not(feature = "tables"))]
pub fn run(args: Args) -> anyhow::Result<()> {
    let _ = (args.params, args.format);
    anyhow::bail!(
        "`cntqc table` needs the `tables` feature (polars), and this binary was built without it. \
         Fix: rebuild with default features (`make build`)"
    )
}

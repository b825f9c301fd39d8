//! CSV rendering of the comparison table (polars' writer, full precision, header row).

use super::table::ComparisonTable;
use super::OutputError;
use polars::prelude::{CsvWriter, SerWriter};

pub fn render(table: &ComparisonTable) -> Result<String, OutputError> {
    let mut frame = table.frame.clone();
    let mut buffer = Vec::new();
    CsvWriter::new(&mut buffer)
        .include_header(true)
        .finish(&mut frame)?;
    Ok(String::from_utf8(buffer).expect("polars writes UTF-8"))
}

//! Markdown (GitHub pipe table) rendering of the comparison table.

use super::table::{column_names, row_cells, significant, Cell, ComparisonTable};
use super::OutputError;

/// Significant digits of numbers in the Markdown table.
pub const DIGITS: usize = 6;

pub fn render(table: &ComparisonTable) -> Result<String, OutputError> {
    let frame = &table.frame;
    let names = column_names(frame);
    let mut out = format!("| {} |\n", names.join(" | "));
    out.push_str(&format!("|{}\n", "---|".repeat(names.len())));
    for i in 0..frame.height() {
        let cells: Vec<String> = row_cells(frame, i)?
            .into_iter()
            .map(|c| match c {
                Cell::Text(s) => s.replace('|', "\\|"),
                Cell::Number(x) => significant(x, DIGITS),
                Cell::Null => "-".to_owned(),
            })
            .collect();
        out.push_str(&format!("| {} |\n", cells.join(" | ")));
    }
    out.push_str(&format!(
        "\n{} Parameters: `{}` (fitted {}, cntqc {}).\n",
        table.caption, table.params_file, table.date_of_fit, table.cntqc_version
    ));
    Ok(out)
}

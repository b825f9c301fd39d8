//! JSON rendering of the comparison table: an object with the caption and provenance, and
//! `rows`, one object per table row keyed by column name (numbers at full precision).

use super::table::{column_names, row_cells, Cell, ComparisonTable};
use super::OutputError;
use serde_json::{json, Map, Value};

pub fn render(table: &ComparisonTable) -> Result<String, OutputError> {
    let frame = &table.frame;
    let names = column_names(frame);
    let mut rows = Vec::with_capacity(frame.height());
    for i in 0..frame.height() {
        let row: Map<String, Value> = names
            .iter()
            .cloned()
            .zip(row_cells(frame, i)?.into_iter().map(|c| match c {
                Cell::Text(s) => Value::String(s),
                Cell::Number(x) => json!(x),
                Cell::Null => Value::Null,
            }))
            .collect();
        rows.push(Value::Object(row));
    }
    let doc = json!({
        "caption": table.caption,
        "params_file": table.params_file,
        "date_of_fit": table.date_of_fit,
        "cntqc_version": table.cntqc_version,
        "columns": names,
        "rows": rows,
    });
    Ok(serde_json::to_string_pretty(&doc).expect("JSON values serialise") + "\n")
}

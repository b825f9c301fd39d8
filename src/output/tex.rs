//! LaTeX (booktabs) rendering of the comparison table.

use super::table::{column_names, row_cells, significant, Cell, ComparisonTable};
use super::OutputError;

/// Significant digits of numbers in the LaTeX table.
pub const DIGITS: usize = 4;

/// Escape the characters LaTeX treats specially in text.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '_' | '%' | '&' | '#' | '$' | '{' | '}' => {
                out.push('\\');
                out.push(c);
            }
            '^' => out.push_str("\\^{}"),
            '~' => out.push_str("\\~{}"),
            '\\' => out.push_str("\\textbackslash{}"),
            _ => out.push(c),
        }
    }
    out
}

pub fn render(table: &ComparisonTable) -> Result<String, OutputError> {
    let frame = &table.frame;
    let names = column_names(frame);
    let align: String = row_cells(frame, 0)
        .map(|cells| {
            cells
                .iter()
                .map(|c| {
                    if matches!(c, Cell::Number(_)) {
                        'r'
                    } else {
                        'l'
                    }
                })
                .collect()
        })
        .unwrap_or_else(|_| "l".repeat(names.len()));
    let mut out = String::new();
    out.push_str(&format!(
        "% cntqc {}: {} (fitted {})\n",
        table.cntqc_version, table.params_file, table.date_of_fit
    ));
    out.push_str("% requires \\usepackage{booktabs}\n");
    out.push_str("\\begin{table}\n\\centering\n\\scriptsize\n");
    out.push_str(&format!("\\caption{{{}}}\n", escape(&table.caption)));
    out.push_str(&format!("\\begin{{tabular}}{{{align}}}\n\\toprule\n"));
    let header: Vec<String> = names.iter().map(|n| escape(n)).collect();
    out.push_str(&format!("{} \\\\\n\\midrule\n", header.join(" & ")));
    for i in 0..frame.height() {
        let cells: Vec<String> = row_cells(frame, i)?
            .into_iter()
            .map(|c| match c {
                Cell::Text(s) => escape(&s),
                Cell::Number(x) => format!("${}$", significant(x, DIGITS)),
                Cell::Null => "--".to_owned(),
            })
            .collect();
        out.push_str(&format!("{} \\\\\n", cells.join(" & ")));
    }
    out.push_str("\\bottomrule\n\\end{tabular}\n\\end{table}\n");
    Ok(out)
}

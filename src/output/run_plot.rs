//! `steps.png`: the energy split (upper panel) and the reaction (lower panel) against the
//! load, unconverged states as crosses, the detected critical load dashed.

use std::path::Path;

use plotters::prelude::*;

use super::plots::{
    draw, draw_axes, draw_legend, range, vertical, Area, DrawResult, FAMILY, GREEN, ORANGE,
};
use super::OutputError;
use crate::shell::loading::StepRecord;
use crate::shell::loads::LoadKind;

pub fn write(
    path: &Path,
    title: &str,
    kind: LoadKind,
    records: &[StepRecord],
    buckling: Option<f64>,
) -> Result<(), OutputError> {
    super::plots::register_font()?;
    draw(path, |root| {
        draw_steps(root, title, kind, records, buckling)
    })
    .map_err(|e| match e {
        OutputError::Plot { path, message } => OutputError::Draw { path, message },
        other => other,
    })
}

/// A plotted energy series: legend, colour, and the value of a record.
type Series = (&'static str, RGBColor, fn(&StepRecord) -> f64);

fn draw_steps(
    root: &Area,
    title: &str,
    kind: LoadKind,
    records: &[StepRecord],
    buckling: Option<f64>,
) -> DrawResult {
    let xlabel = format!("load ({})", kind.load_label());
    let root = root.titled(title, (FAMILY, 22))?;
    let (top, bottom) = root.split_vertically(470);
    let x = range(records.iter().map(|r| r.load).chain([0.0]));
    let series: [Series; 4] = [
        ("total", BLACK, |r| r.energy.total()),
        ("intra-wall", BLUE, |r| r.energy.intrawall_ev),
        ("vdW", GREEN, |r| r.energy.vdw_ev),
        ("bridges", ORANGE, |r| r.energy.bridge_ev),
    ];
    let ye = range(
        records
            .iter()
            .flat_map(|r| series.iter().map(move |s| (s.2)(r))),
    );
    let mut chart = ChartBuilder::on(&top)
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x.clone(), ye.clone())?;
    draw_axes(&mut chart, &xlabel, "energy - relaxed (eV)")?;
    for (name, color, f) in series {
        chart
            .draw_series(LineSeries::new(
                records.iter().map(|r| (r.load, f(r))),
                color.stroke_width(2),
            ))?
            .label(name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    if let Some(b) = buckling {
        vertical(
            &mut chart,
            b,
            &ye,
            RED,
            Some(format!("critical load {b:.4e}")),
        )?;
    }
    draw_legend(&mut chart)?;
    let yf = range(records.iter().map(|r| r.reaction).chain([0.0]));
    let mut chart = ChartBuilder::on(&bottom)
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x, yf.clone())?;
    draw_axes(&mut chart, &xlabel, kind.reaction_label())?;
    chart
        .draw_series(LineSeries::new(
            records.iter().map(|r| (r.load, r.reaction)),
            BLACK.stroke_width(2),
        ))?
        .label("reaction")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    chart.draw_series(
        records
            .iter()
            .filter(|r| r.converged)
            .map(|r| Circle::new((r.load, r.reaction), 3, BLUE.filled())),
    )?;
    let bad: Vec<_> = records.iter().filter(|r| !r.converged).collect();
    if !bad.is_empty() {
        chart
            .draw_series(
                bad.iter()
                    .map(|r| Cross::new((r.load, r.reaction), 5, RED.stroke_width(2))),
            )?
            .label("not converged")
            .legend(|(x, y)| Cross::new((x + 10, y), 5, RED.stroke_width(2)));
    }
    if let Some(b) = buckling {
        vertical(&mut chart, b, &yf, RED, None)?;
    }
    draw_legend(&mut chart)?;
    Ok(())
}

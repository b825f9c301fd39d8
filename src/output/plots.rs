//! PNG plots of each calibration curve with its fit (plotters, bitmap backend).
//!
//! `<bridge>_pull.png`: pulling energy E(s) - E(0) with the fitted pre-stretched law and the
//! plain-curvature parabola (upper panel) and the pulling force (lower panel), the force drops
//! and r_cut marked. `<bridge>_shear.png`: shearing energy E(u) - E(0) with the fitted law and
//! its radial part, the break marked. Points in the fit are filled; unconverged increments are
//! crosses; increments at or after the fit end are grey.
//!
//! The font is bundled (assets/fonts/DejaVuSans.ttf, Bitstream Vera licence, see
//! assets/fonts/LICENSE-DejaVu.txt) and registered at start-up, so no system font library is
//! needed.

use super::OutputError;
use crate::calibration::fit::{BridgeFit, Selection};
use crate::calibration::records::Record;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
pub(crate) const FAMILY: &str = "sans-serif";

/// Register the bundled font with plotters (idempotent).
pub fn register_font() -> Result<(), OutputError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    ok.then_some(()).ok_or(OutputError::Font)
}

/// Write the plots of every bridge type into `dir`; returns the files written.
pub fn write_all(dir: &Path, fits: &[BridgeFit]) -> Result<Vec<PathBuf>, OutputError> {
    register_font()?;
    std::fs::create_dir_all(dir).map_err(|cause| OutputError::PlotDir {
        path: dir.to_owned(),
        cause,
    })?;
    let mut written = Vec::new();
    for fit in fits {
        let pull = dir.join(format!("{}_pull.png", fit.bridge));
        draw(&pull, |root| draw_pull(root, fit))?;
        written.push(pull);
        let shear = dir.join(format!("{}_shear.png", fit.bridge));
        draw(&shear, |root| draw_shear(root, fit))?;
        written.push(shear);
    }
    Ok(written)
}

pub(crate) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
pub(crate) type DrawResult = Result<(), Box<dyn std::error::Error>>;

pub(crate) fn draw(path: &Path, f: impl FnOnce(&Area) -> DrawResult) -> Result<(), OutputError> {
    draw_sized(path, (1000, 900), f)
}

/// [`draw`] on a canvas of `size` pixels (width, height).
pub(crate) fn draw_sized(
    path: &Path,
    size: (u32, u32),
    f: impl FnOnce(&Area) -> DrawResult,
) -> Result<(), OutputError> {
    let fail = |e: Box<dyn std::error::Error>| OutputError::Plot {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.into()))?;
    f(&root).map_err(fail)?;
    root.present().map_err(|e| fail(e.into()))
}

/// Padded range over the values (never empty).
pub(crate) fn range(values: impl IntoIterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 };
    (lo - pad)..(hi + pad)
}

/// Samples of `f` on [x0, x1].
fn sample(x0: f64, x1: f64, f: impl Fn(f64) -> f64) -> Vec<(f64, f64)> {
    (0..=200)
        .map(|i| {
            let x = x0 + (x1 - x0) * i as f64 / 200.0;
            (x, f(x))
        })
        .collect()
}

/// Data points of a record split into fitted, unconverged (before the fit end) and after
/// the fit end, each as (displacement, value).
struct Groups {
    fitted: Vec<(f64, f64)>,
    unconverged: Vec<(f64, f64)>,
    after_end: Vec<(f64, f64)>,
}

fn groups(record: &Record, selection: &Selection, value: impl Fn(usize) -> f64) -> Groups {
    let end = selection.end_increment.unwrap_or(usize::MAX);
    let mut g = Groups {
        fitted: Vec::new(),
        unconverged: Vec::new(),
        after_end: Vec::new(),
    };
    for (k, inc) in record.increments.iter().enumerate() {
        let p = (inc.displacement_a, value(k));
        if inc.increment >= end {
            g.after_end.push(p);
        } else if selection.is_included(inc.increment) {
            g.fitted.push(p);
        } else {
            g.unconverged.push(p);
        }
    }
    g
}

pub(crate) const GREY: RGBColor = RGBColor(150, 150, 150);
pub(crate) const ORANGE: RGBColor = RGBColor(230, 120, 0);
pub(crate) const GREEN: RGBColor = RGBColor(0, 140, 60);

pub(crate) type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The legend box, upper left, as every panel has it.
pub(crate) fn draw_legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> DrawResult {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FAMILY, 14))
        .draw()?;
    Ok(())
}

/// Grid and axis labels of a panel.
pub(crate) fn draw_axes(chart: &mut Chart, x_desc: &str, y_desc: &str) -> DrawResult {
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style((FAMILY, 14))
        .draw()?;
    Ok(())
}

fn draw_points(chart: &mut Chart, g: &Groups) -> DrawResult {
    chart
        .draw_series(g.fitted.iter().map(|&p| Circle::new(p, 3, BLUE.filled())))?
        .label("in the fit")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, BLUE.filled()));
    if !g.unconverged.is_empty() {
        chart
            .draw_series(
                g.unconverged
                    .iter()
                    .map(|&p| Cross::new(p, 4, ORANGE.stroke_width(2))),
            )?
            .label("not converged (excluded)")
            .legend(|(x, y)| Cross::new((x + 10, y), 4, ORANGE.stroke_width(2)));
    }
    if !g.after_end.is_empty() {
        chart
            .draw_series(
                g.after_end
                    .iter()
                    .map(|&p| Circle::new(p, 3, GREY.filled())),
            )?
            .label("at/after the end of the fit window (excluded)")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, GREY.filled()));
    }
    Ok(())
}

pub(crate) fn vertical(
    chart: &mut Chart,
    x: f64,
    y: &std::ops::Range<f64>,
    color: RGBColor,
    label: Option<String>,
) -> DrawResult {
    let series = chart.draw_series(DashedLineSeries::new(
        [(x, y.start), (x, y.end)],
        6,
        4,
        color.stroke_width(2),
    ))?;
    if let Some(label) = label {
        series
            .label(label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    Ok(())
}

/// Dashed verticals at the pulling force drops: black for the one that defines r_cut.
fn mark_drops(chart: &mut Chart, fit: &BridgeFit, y: &std::ops::Range<f64>) -> DrawResult {
    for (i, d) in fit.pull_drops.iter().enumerate() {
        let defining = i == fit.cutoff.defining_drop;
        let what = if d.bridge_bond_broke {
            "bridge bond breaks"
        } else {
            "wall bond tears"
        };
        vertical(
            chart,
            d.midpoint_a(),
            y,
            if defining { BLACK } else { MAGENTA },
            Some(format!(
                "force drop at s = {:.3} A ({what}{})",
                d.midpoint_a(),
                if defining {
                    ", defines r_cut = d + s"
                } else {
                    ""
                }
            )),
        )?;
    }
    Ok(())
}

fn draw_pull(root: &Area, fit: &BridgeFit) -> DrawResult {
    let rec = &fit.pull;
    let law = fit.law();
    let e0 = rec.increments[0].energy_ev;
    let energy = groups(rec, &fit.pull_selection, |k| {
        rec.increments[k].energy_ev - e0
    });
    let force = groups(rec, &fit.pull_selection, |k| {
        rec.increments[k].force_ev_per_a
    });
    let s_last = rec.increments.last().map_or(1.0, |i| i.displacement_a);
    let s_cut = law.r_cut_a - fit.gap_a;
    let model = sample(0.0, s_cut.min(s_last), |s| {
        law.pull_energy(fit.gap_a, s).value
    });
    let model_force = sample(0.0, s_cut.min(s_last), |s| {
        law.pull_energy(fit.gap_a, s).derivative
    });
    let pc = &fit.plain_curvature;
    let parabola_end = (4.0 * pc.s_max_a).min(s_last);
    let parabola = sample(0.0, parabola_end, |s| {
        pc.slope_ev_per_a * s + 0.5 * pc.k_r_ev_per_a2 * s * s
    });
    let x = range(rec.increments.iter().map(|i| i.displacement_a).chain([0.0]));

    let (upper, lower) = root.split_vertically(560);
    let y = range(
        rec.increments
            .iter()
            .map(|i| i.energy_ev - e0)
            .chain(model.iter().map(|p| p.1)),
    );
    let mut chart = ChartBuilder::on(&upper)
        .caption(
            format!(
                "{} pulling: k_r = {:.4} eV/A^2, r_0 = {:.4} A, r_cut = {:.4} A (d = {:.4} A, E_pre = {:.4} eV)",
                fit.bridge, law.k_r_ev_per_a2, law.r0_a, law.r_cut_a, fit.gap_a, fit.e_pre_ev
            ),
            (FAMILY, 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x.clone(), y.clone())?;
    draw_axes(&mut chart, "separation s (A)", "E(s) - E(0) (eV)")?;
    chart
        .draw_series(LineSeries::new(model, RED.stroke_width(2)))?
        .label("fit: k_r/2 [(d+s-r_0)^2 - (d-r_0)^2]")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
    chart
        .draw_series(DashedLineSeries::new(parabola, 5, 4, GREEN.stroke_width(2)))?
        .label(format!(
            "plain curvature k_r = {:.4} eV/A^2 (first {} points)",
            pc.k_r_ev_per_a2, pc.n_points
        ))
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREEN.stroke_width(2)));
    draw_points(&mut chart, &energy)?;
    mark_drops(&mut chart, fit, &y)?;
    draw_legend(&mut chart)?;

    let yf = range(
        rec.increments
            .iter()
            .map(|i| i.force_ev_per_a)
            .chain(model_force.iter().map(|p| p.1)),
    );
    let mut chart = ChartBuilder::on(&lower)
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x, yf.clone())?;
    draw_axes(&mut chart, "separation s (A)", "force (eV/A)")?;
    chart
        .draw_series(LineSeries::new(model_force, RED.stroke_width(2)))?
        .label("fit: k_r (d+s-r_0)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
    draw_points(&mut chart, &force)?;
    mark_drops(&mut chart, fit, &yf)?;
    draw_legend(&mut chart)?;
    Ok(())
}

fn draw_shear(root: &Area, fit: &BridgeFit) -> DrawResult {
    let rec = &fit.shear;
    let law = fit.law();
    let e0 = rec.increments[0].energy_ev;
    let energy = groups(rec, &fit.shear_selection, |k| {
        rec.increments[k].energy_ev - e0
    });
    let u_last = rec.increments.last().map_or(1.0, |i| i.displacement_a);
    let u_fit = fit
        .shear_selection
        .end_increment
        .map_or(u_last, |e| rec.increments[e].displacement_a);
    let model = sample(0.0, u_fit, |u| law.shear_energy(fit.gap_a, u).value);
    let radial = sample(0.0, u_fit, |u| law.shear_radial_energy(fit.gap_a, u).value);
    let x = range(rec.increments.iter().map(|i| i.displacement_a).chain([0.0]));
    let y = range(
        rec.increments
            .iter()
            .map(|i| i.energy_ev - e0)
            .chain(model.iter().map(|p| p.1))
            .chain(radial.iter().map(|p| p.1)),
    );
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!(
                "{} shearing: k_theta = {:.4} eV/rad^2 (with k_r = {:.4} eV/A^2, r_0 = {:.4} A)",
                fit.bridge, law.k_theta_ev_per_rad2, law.k_r_ev_per_a2, law.r0_a
            ),
            (FAMILY, 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y.clone())?;
    draw_axes(&mut chart, "shear displacement u (A)", "E(u) - E(0) (eV)")?;
    chart
        .draw_series(LineSeries::new(model, RED.stroke_width(2)))?
        .label("fit: V_r(r) - V_r(d) + k_theta/2 theta^2, r = sqrt(d^2+u^2), theta = atan(u/d)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
    chart
        .draw_series(DashedLineSeries::new(radial, 5, 4, GREEN.stroke_width(2)))?
        .label("radial part V_r(r) - V_r(d)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], GREEN.stroke_width(2)));
    draw_points(&mut chart, &energy)?;
    if let Some(e) = fit.shear_selection.end_increment {
        let u = rec.increments[e].displacement_a;
        vertical(
            &mut chart,
            u,
            &y,
            BLACK,
            Some(format!(
                "end of the fit window: {:?} (increment {e}, u = {u:.3} A)",
                fit.shear_selection.end_reason
            )),
        )?;
    }
    draw_legend(&mut chart)?;
    Ok(())
}

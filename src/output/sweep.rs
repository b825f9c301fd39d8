//! The report of a sweep (`cntqc sweep report DIR`): one row per case from its run's
//! `provenance.json` (the summary) and `steps.parquet` / `morphology.parquet`, written to
//! `DIR/report/`:
//!
//! - `sweep.csv`, `sweep.parquet`: loads and rigidities in the internal units (`load_unit`,
//!   `rigidity_unit` columns) and again in the paper's (`*_paper`, with `load_unit_paper`,
//!   `rigidity_unit_paper`): strain in %, twist and curvature per nm, nN and nN nm^2;
//! - `phase_diagram.png`: per load, density against the critical load, the first load out of
//!   phase I (rippling or Yoshimura) and the onset of the Yoshimura pattern (III), each
//!   boundary with its least-squares line over the densities, in the manner of the paper's
//!   Figs. 8, 11 and 13;
//! - `rigidity.png`: per load, the pre- and post-buckling rigidity against density (Figs.
//!   14, 15);
//! - `report.md`: the table in Markdown.
//!
//! The report is staged in `DIR/report.partial` and renamed, so `DIR/report` is always a
//! finished one.

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use polars::prelude::*;
use serde_json::Value;

use super::plots::{
    draw_axes, draw_legend, draw_sized, range, Area, DrawResult, FAMILY, GREEN, GREY,
};
use super::OutputError;
use crate::morphology::{classify, Criteria, WallMorphology};
use crate::shell::loads::LoadKind;
use crate::sweep::{status, Case, Plan, Status};
use crate::units::{NN_NM2_PER_EV_A, NN_NM_PER_EV, NN_PER_EV_PER_A};

/// The paper's unit of a load kind's load parameter: (factor from the internal unit, name).
pub fn paper_load(kind: LoadKind) -> (f64, &'static str) {
    match kind {
        LoadKind::Compression => (100.0, "strain (%)"),
        LoadKind::Torsion => (10.0, "twist per length (rad/nm)"),
        LoadKind::Bending => (10.0, "curvature (1/nm)"),
        LoadKind::FourPointBending => (10.0, "curvature of the central span (1/nm)"),
    }
}

/// The paper's unit of a load kind's reaction: (factor from the internal unit, name).
pub fn paper_reaction(kind: LoadKind) -> (f64, &'static str) {
    match kind {
        LoadKind::Compression => (NN_PER_EV_PER_A, "nN"),
        LoadKind::Torsion | LoadKind::Bending | LoadKind::FourPointBending => {
            (NN_NM_PER_EV, "nN nm")
        }
    }
}

/// The short form of [`paper_load`]'s unit, for table cells.
fn paper_load_short(kind: LoadKind) -> &'static str {
    match kind {
        LoadKind::Compression => "%",
        LoadKind::Torsion => "rad/nm",
        LoadKind::Bending | LoadKind::FourPointBending => "1/nm",
    }
}

/// The paper's unit of a load kind's rigidity: (factor from the internal unit, name).
pub fn paper_rigidity(kind: LoadKind) -> (f64, &'static str) {
    match kind {
        LoadKind::Compression => (NN_PER_EV_PER_A, "nN"),
        LoadKind::Torsion | LoadKind::Bending | LoadKind::FourPointBending => {
            (NN_NM2_PER_EV_A, "nN nm^2")
        }
    }
}

/// What the report knows about one case.
#[derive(Debug, Clone)]
pub struct CaseRow {
    pub case: Case,
    pub status: Status,
    pub kind: Option<LoadKind>,
    pub critical_load: Option<f64>,
    pub buckling_load: Option<f64>,
    /// First load in phase II or III, and first in phase III.
    pub leaves_phase_i: Option<f64>,
    pub onset_yoshimura: Option<f64>,
    pub max_load: Option<f64>,
    /// The reaction at the last recorded state (the post-buckling load the tube carries).
    pub final_reaction: Option<f64>,
    pub final_phase: Option<String>,
    /// The phases in the order they appear, e.g. `I-II-III`.
    pub phase_sequence: Option<String>,
    pub initial_rigidity: Option<f64>,
    pub rigidity_pre: Option<f64>,
    pub rigidity_post: Option<f64>,
    pub exact_rigidity: Option<f64>,
    /// Circumferential wave number, axial wavelength and amplitude of the outer wall at
    /// the last state.
    pub outer_wave_number: Option<u64>,
    pub outer_axial_wavelength_a: Option<f64>,
    pub outer_amplitude_a: Option<f64>,
    pub total_seconds: Option<f64>,
    pub threads: Option<u64>,
    /// The run's morphology predates the smooth / periodic split (`src/morphology.rs`):
    /// its phases come from the per-wall numbers it recorded.
    pub legacy_morphology: Option<bool>,
}

fn read_parquet(path: &Path) -> Result<DataFrame, OutputError> {
    let fail = |message: String| OutputError::Read {
        path: path.to_owned(),
        message,
    };
    let file = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
    ParquetReader::new(file)
        .finish()
        .map_err(|e| fail(e.to_string()))
}

/// The rows of `morphology.parquet`: (step, that wall's morphology), and whether the file
/// predates the smooth / periodic split.
type WallRows = (Vec<(f64, WallMorphology)>, bool);

fn wall_rows(morph: &DataFrame) -> Result<WallRows, OutputError> {
    let step = f64s(morph, "step")?;
    let wall = f64s(morph, "wall")?;
    let amp = f64s(morph, "amplitude_a")?;
    let rms = f64s(morph, "rms_deviation_a")?;
    let wave = f64s(morph, "wave_number")?;
    let lambda = f64s(morph, "axial_wavelength_a")?;
    let hel = f64s(morph, "helicity")?;
    // Runs made before the smooth / periodic split lack the two columns: there, an axially
    // uniform m = 2 counts as ovalisation (periodic part 0) and anything else as periodic,
    // which is how they were classified then (the report says which runs these are).
    let split = morph.column("periodic_amplitude_a").is_ok();
    let (smooth, periodic) = if split {
        (
            f64s(morph, "smooth_amplitude_a")?,
            f64s(morph, "periodic_amplitude_a")?,
        )
    } else {
        (vec![None; step.len()], vec![None; step.len()])
    };
    let rows = (0..step.len())
        .map(|i| {
            let amplitude_a = amp[i].unwrap_or(0.0);
            let wave_number = wave[i].unwrap_or(0.0) as usize;
            let oval = wave_number == 2 && lambda[i].is_none();
            (
                step[i].unwrap_or(f64::NAN),
                WallMorphology {
                    wall: wall[i].unwrap_or(0.0) as usize,
                    amplitude_a,
                    rms_deviation_a: rms[i].unwrap_or(0.0),
                    smooth_amplitude_a: smooth[i].unwrap_or(f64::NAN),
                    periodic_amplitude_a: periodic[i].unwrap_or(if oval {
                        0.0
                    } else {
                        amplitude_a
                    }),
                    wave_number,
                    axial_wavelength_a: lambda[i],
                    helicity: hel[i].unwrap_or(0.0),
                },
            )
        })
        .collect();
    Ok((rows, !split))
}

fn f64s(df: &DataFrame, name: &str) -> Result<Vec<Option<f64>>, OutputError> {
    Ok(df
        .column(name)?
        .as_materialized_series()
        .cast(&DataType::Float64)?
        .f64()?
        .iter()
        .collect())
}

impl CaseRow {
    fn empty(case: &Case, status: Status) -> Self {
        Self {
            case: case.clone(),
            status,
            kind: None,
            critical_load: None,
            buckling_load: None,
            leaves_phase_i: None,
            onset_yoshimura: None,
            max_load: None,
            final_reaction: None,
            final_phase: None,
            phase_sequence: None,
            initial_rigidity: None,
            rigidity_pre: None,
            rigidity_post: None,
            exact_rigidity: None,
            outer_wave_number: None,
            outer_axial_wavelength_a: None,
            outer_amplitude_a: None,
            total_seconds: None,
            threads: None,
            legacy_morphology: None,
        }
    }

    /// Read the run of `case` under `root` (if it is done or incomplete).
    pub fn read(root: &Path, case: &Case) -> Result<Self, OutputError> {
        let st = status(root, case);
        let mut row = Self::empty(case, st.clone());
        if !matches!(st, Status::Done | Status::Incomplete) {
            return Ok(row);
        }
        let dir = root.join(&case.run_dir);
        let prov_path = dir.join("provenance.json");
        let read_fail = |message: String| OutputError::Read {
            path: prov_path.clone(),
            message,
        };
        let text = std::fs::read_to_string(&prov_path).map_err(|e| read_fail(e.to_string()))?;
        let prov: Value = serde_json::from_str(&text).map_err(|e| read_fail(e.to_string()))?;
        let s = &prov["summary"];
        let num = |k: &str| s.get(k).and_then(Value::as_f64);
        row.kind = serde_json::from_value(s["load_kind"].clone()).ok();
        row.critical_load = num("critical_load");
        row.buckling_load = num("buckling_load");
        row.initial_rigidity = num("initial_rigidity");
        row.rigidity_pre = num("rigidity_pre");
        row.rigidity_post = num("rigidity_post");
        row.exact_rigidity = num("exact_rigidity");
        row.total_seconds = num("total_seconds");
        row.threads = prov.get("threads").and_then(Value::as_u64);

        let steps = read_parquet(&dir.join("steps.parquet"))?;
        // Four-point bending's fits and onsets are against the central span's curvature.
        let column = match row.kind {
            Some(k) if k.fits_mid_load() => "load_mid",
            _ => "load",
        };
        let loads = f64s(&steps, column)?;
        let steps_index = f64s(&steps, "step")?;
        let (walls, legacy) = wall_rows(&read_parquet(&dir.join("morphology.parquet"))?)?;
        row.legacy_morphology = Some(legacy);
        // The phases are classified again from the walls' morphologies with today's
        // criteria (a run's own `phase` column keeps the criteria it ran with).
        let criteria = Criteria::default();
        let phases: Vec<String> = steps_index
            .iter()
            .map(|&s| {
                let at_step: Vec<WallMorphology> = walls
                    .iter()
                    .filter(|(step, _)| Some(*step) == s)
                    .map(|(_, w)| w.clone())
                    .collect();
                classify(&at_step, &criteria).roman().to_string()
            })
            .collect();
        let at = |pred: &dyn Fn(&str) -> bool| {
            loads
                .iter()
                .zip(&phases)
                .find(|(_, p)| pred(p))
                .and_then(|(l, _)| *l)
        };
        row.leaves_phase_i = at(&|p| p != "I");
        row.onset_yoshimura = at(&|p| p == "III");
        row.max_load = loads.iter().flatten().copied().reduce(f64::max);
        row.final_reaction = f64s(&steps, "reaction")?.last().copied().flatten();
        row.final_phase = phases.last().cloned();
        let mut seq: Vec<&str> = Vec::new();
        for p in &phases {
            if seq.last() != Some(&p.as_str()) {
                seq.push(p);
            }
        }
        row.phase_sequence = Some(seq.join("-"));

        // The outer wall at the last state.
        let last = walls
            .iter()
            .map(|(s, _)| *s)
            .fold(f64::NEG_INFINITY, f64::max);
        if let Some((_, w)) = walls
            .iter()
            .filter(|(s, _)| *s == last)
            .max_by_key(|(_, w)| w.wall)
        {
            row.outer_wave_number = Some(w.wave_number as u64);
            row.outer_axial_wavelength_a = w.axial_wavelength_a;
            row.outer_amplitude_a = Some(w.amplitude_a);
        }
        Ok(row)
    }
}

/// The report's table.
pub fn frame(rows: &[CaseRow]) -> Result<DataFrame, OutputError> {
    let col_s = |name: &str, f: &dyn Fn(&CaseRow) -> String| {
        Column::new(name.into(), rows.iter().map(f).collect::<Vec<String>>())
    };
    let col_o = |name: &str, f: &dyn Fn(&CaseRow) -> Option<f64>| {
        Column::new(
            name.into(),
            rows.iter().map(f).collect::<Vec<Option<f64>>>(),
        )
    };
    let load_f = |r: &CaseRow| r.kind.map_or(f64::NAN, |k| paper_load(k).0);
    let rig_f = |r: &CaseRow| r.kind.map_or(f64::NAN, |k| paper_rigidity(k).0);
    let df = DataFrame::new(
        rows.len(),
        vec![
            col_s("case", &|r| r.case.name.clone()),
            col_s("load", &|r| r.case.load.clone()),
            col_s("load_kind", &|r| r.case.load_kind.clone()),
            col_s("bridge_type", &|r| {
                r.case.bridge_type.clone().unwrap_or_else(|| "none".into())
            }),
            col_o("density", &|r| Some(r.case.density)),
            col_o("seed", &|r| r.case.seed.map(|s| s as f64)),
            col_s("status", &|r| r.status.label().into()),
            col_s("load_unit", &|r| {
                r.kind.map_or("", |k| k.load_label()).into()
            }),
            col_o("critical_load", &|r| r.critical_load),
            col_o("buckling_load", &|r| r.buckling_load),
            col_o("leaves_phase_i_load", &|r| r.leaves_phase_i),
            col_o("onset_yoshimura_load", &|r| r.onset_yoshimura),
            col_o("max_load", &|r| r.max_load),
            col_s("reaction_unit", &|r| {
                r.kind.map_or("", |k| k.reaction_unit()).into()
            }),
            col_o("final_reaction", &|r| r.final_reaction),
            col_s("phase_sequence", &|r| {
                r.phase_sequence.clone().unwrap_or_default()
            }),
            col_s("final_phase", &|r| {
                r.final_phase.clone().unwrap_or_default()
            }),
            col_s("rigidity_unit", &|r| {
                r.kind.map_or("", |k| k.rigidity_unit()).into()
            }),
            col_o("initial_rigidity", &|r| r.initial_rigidity),
            col_o("rigidity_pre", &|r| r.rigidity_pre),
            col_o("rigidity_post", &|r| r.rigidity_post),
            col_o("exact_rigidity", &|r| r.exact_rigidity),
            col_s("load_unit_paper", &|r| {
                r.kind.map_or("", |k| paper_load(k).1).into()
            }),
            col_o("critical_load_paper", &|r| {
                r.critical_load.map(|v| v * load_f(r))
            }),
            col_o("leaves_phase_i_paper", &|r| {
                r.leaves_phase_i.map(|v| v * load_f(r))
            }),
            col_o("onset_yoshimura_paper", &|r| {
                r.onset_yoshimura.map(|v| v * load_f(r))
            }),
            col_s("rigidity_unit_paper", &|r| {
                r.kind.map_or("", |k| paper_rigidity(k).1).into()
            }),
            col_o("rigidity_pre_paper", &|r| {
                r.rigidity_pre.map(|v| v * rig_f(r))
            }),
            col_o("rigidity_post_paper", &|r| {
                r.rigidity_post.map(|v| v * rig_f(r))
            }),
            col_s("reaction_unit_paper", &|r| {
                r.kind.map_or("", |k| paper_reaction(k).1).into()
            }),
            col_o("final_reaction_paper", &|r| {
                r.final_reaction
                    .zip(r.kind)
                    .map(|(v, k)| v * paper_reaction(k).0)
            }),
            col_o("buckling_load_paper", &|r| {
                r.buckling_load.map(|v| v * load_f(r))
            }),
            col_o("outer_wave_number", &|r| {
                r.outer_wave_number.map(|w| w as f64)
            }),
            col_o("outer_axial_wavelength_a", &|r| r.outer_axial_wavelength_a),
            col_o("outer_amplitude_a", &|r| r.outer_amplitude_a),
            col_o("total_seconds", &|r| r.total_seconds),
            col_o("threads", &|r| r.threads.map(|t| t as f64)),
            col_s("morphology_analysis", &|r| {
                match r.legacy_morphology {
                    Some(true) => "legacy",
                    Some(false) => "smooth_periodic",
                    None => "",
                }
                .into()
            }),
        ],
    )?;
    Ok(df)
}

/// `report.md`: the table in the paper's units.
pub fn markdown(plan: &Plan, rows: &[CaseRow]) -> String {
    let mut s = format!(
        "# Sweep `{}`\n\n{}\n\nLoads, reactions and rigidities in the paper's units. Buckling: the \
         last load before the reaction first drops by 5 %; critical: the kink of the continuous \
         two-segment fit (whose segments give the rigidities); leaves I: the first recorded load \
         in phase II (rippling) or III (Yoshimura); onset III: the first in III; final reaction: at the largest load; `-`: \
         not reached. Internal units in `sweep.csv`.\n\n\
         | case | status | buckling | critical (fit) | leaves I | onset III | phases | rigidity pre | rigidity post | final reaction | outer wall m, wavelength | run time |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
        plan.name, plan.description
    );
    for r in rows {
        let lf = r.kind.map_or(f64::NAN, |k| paper_load(k).0);
        let lu = r.kind.map_or("", paper_load_short);
        let (rf, ru) = r.kind.map_or((f64::NAN, ""), paper_rigidity);
        let load = |v: Option<f64>| {
            v.map_or("-".into(), |x| {
                format!("{} {}", super::table::significant(x * lf, 3), lu)
            })
        };
        let rig = |v: Option<f64>| {
            v.map_or("-".into(), |x| {
                format!("{} {}", super::table::significant(x * rf, 3), ru)
            })
        };
        let reaction = match (r.final_reaction, r.kind) {
            (Some(v), Some(k)) => {
                let (f, u) = paper_reaction(k);
                format!("{} {u}", super::table::significant(v * f, 3))
            }
            _ => "-".into(),
        };
        let wave = match (r.outer_wave_number, r.outer_axial_wavelength_a) {
            (Some(m), Some(l)) => format!("{m}, {l:.0} A"),
            (Some(m), None) => format!("{m}, -"),
            _ => "-".into(),
        };
        let time = match (r.total_seconds, r.threads) {
            (Some(t), Some(n)) => format!("{t:.0} s ({n} thr.)"),
            (Some(t), None) => format!("{t:.0} s"),
            _ => "-".into(),
        };
        let legacy = if r.legacy_morphology == Some(true) {
            " (a)"
        } else {
            ""
        };
        s.push_str(&format!(
            "| {}{legacy} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.case.name,
            r.status.label(),
            load(r.buckling_load),
            load(r.critical_load),
            load(r.leaves_phase_i),
            load(r.onset_yoshimura),
            r.phase_sequence.as_deref().unwrap_or("-"),
            rig(r.rigidity_pre),
            rig(r.rigidity_post),
            reaction,
            wave,
            time,
        ));
    }
    if rows.iter().any(|r| r.legacy_morphology == Some(true)) {
        s.push_str(
            "\n(a) Run before the morphology split each wall's deviation into its axially smooth \
             part and the periodic rest (`src/morphology.rs`): its phases come from the per-wall \
             numbers it recorded, with an axially uniform m = 2 counted as ovalisation; rerun \
             it (`cntqc sweep case DIR CASE --force`) for today's analysis.\n",
        );
    }
    s
}

/// Least-squares line y = a + b x through the points (None below two distinct x).
pub fn line_fit(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let b = sxy / sxx;
    Some((my - b * mx, b))
}

/// The distinct loads of the rows, in plan order, each with its kind.
/// The rows per load, in plan order.
fn load_groups(rows: &[CaseRow]) -> Vec<(String, LoadKind, Vec<&CaseRow>)> {
    let mut out: Vec<(String, LoadKind, Vec<&CaseRow>)> = Vec::new();
    for r in rows {
        let Some(kind) = r.kind else { continue };
        match out.iter_mut().find(|g| g.0 == r.case.load) {
            Some(g) => g.2.push(r),
            None => out.push((r.case.load.clone(), kind, vec![r])),
        }
    }
    out
}

/// The bridge types of the rows in plan order (none: only non-bridged cases).
fn bridge_types(rows: &[CaseRow]) -> Vec<Option<&str>> {
    let mut types: Vec<Option<&str>> = Vec::new();
    for r in rows {
        if let Some(t) = r.case.bridge_type.as_deref() {
            if !types.contains(&Some(t)) {
                types.push(Some(t));
            }
        }
    }
    if types.is_empty() {
        types.push(None);
    }
    types
}

/// Points grouped by density (x), in increasing x: (x, mean, min, max, count). Several
/// points at one density are the runs of a seed ensemble.
fn by_density(points: &[(f64, f64)]) -> Vec<(f64, f64, f64, f64, usize)> {
    let mut sorted = points.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<(f64, f64, f64, f64, usize)> = Vec::new();
    for (x, y) in sorted {
        match out.last_mut() {
            Some(g) if g.0 == x => {
                g.1 += y;
                g.2 = g.2.min(y);
                g.3 = g.3.max(y);
                g.4 += 1;
            }
            _ => out.push((x, y, y, y, 1)),
        }
    }
    for g in &mut out {
        g.1 /= g.4 as f64;
    }
    out
}

type Extract = fn(&CaseRow) -> Option<f64>;

/// One panel per load (rows) and bridge type (columns), the non-bridged case of a load in
/// every column of its row; the panels of one load share their axes, so that the types
/// compare by eye.
fn draw_panels(
    root: &Area,
    title: &str,
    rows: &[CaseRow],
    series: &[(&str, RGBColor, Extract)],
    unit: fn(LoadKind) -> (f64, &'static str),
    y_name: &str,
    fits: bool,
) -> DrawResult {
    let root = root.titled(title, (FAMILY, 22))?;
    let groups = load_groups(rows);
    let types = bridge_types(rows);
    let panels = root.split_evenly((groups.len().max(1), types.len()));
    let mut panels = panels.iter();
    for (load, kind, all) in &groups {
        let (f, u) = unit(*kind);
        let in_type = |ty: Option<&str>| -> Vec<&CaseRow> {
            all.iter()
                .copied()
                .filter(|r| r.case.bridge_type.is_none() || r.case.bridge_type.as_deref() == ty)
                .collect()
        };
        let pts = |members: &[&CaseRow], e: Extract| -> Vec<(f64, f64)> {
            members
                .iter()
                .filter_map(|r| e(r).map(|v| (100.0 * r.case.density, v * f)))
                .collect()
        };
        let x = range(all.iter().map(|r| 100.0 * r.case.density));
        let y = range(
            series
                .iter()
                .flat_map(|s| pts(all, s.2).into_iter().map(|p| p.1))
                .chain(
                    all.iter()
                        .filter_map(|r| r.max_load.map(|m| m * f))
                        .filter(|_| fits),
                ),
        );
        for &ty in &types {
            let Some(panel) = panels.next() else { break };
            let members = in_type(ty);
            let mut caption = if load == kind.id() {
                load.clone()
            } else {
                format!("{load} ({})", kind.id())
            };
            if let Some(ty) = ty {
                caption = format!("{caption}, {ty}");
            }
            let mut chart = ChartBuilder::on(panel)
                .caption(caption, (FAMILY, 18))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(80)
                .build_cartesian_2d(x.clone(), y.clone())?;
            draw_axes(&mut chart, "bridge density (%)", &format!("{y_name}: {u}"))?;
            for &(name, color, e) in series {
                let p = pts(&members, e);
                if p.is_empty() {
                    continue;
                }
                let groups = by_density(&p);
                if groups.iter().any(|g| g.4 > 1) {
                    // Seed ensembles: every run (hollow), the spread (bar) and the mean.
                    chart.draw_series(p.iter().map(|&q| Circle::new(q, 3, color)))?;
                    chart.draw_series(groups.iter().filter(|g| g.4 > 1).map(|g| {
                        PathElement::new([(g.0, g.2), (g.0, g.3)], color.stroke_width(2))
                    }))?;
                }
                let means: Vec<(f64, f64)> = groups.iter().map(|g| (g.0, g.1)).collect();
                if fits {
                    chart
                        .draw_series(means.iter().map(|&q| Circle::new(q, 5, color.filled())))?
                        .label(name)
                        .legend(move |(x, y)| Circle::new((x + 10, y), 5, color.filled()));
                    if let Some((a, b)) = line_fit(&p) {
                        chart
                            .draw_series(LineSeries::new(
                                [(x.start, a + b * x.start), (x.end, a + b * x.end)],
                                color.stroke_width(2),
                            ))?
                            .label(format!(
                                "  fit: {} + {} x",
                                super::table::significant(a, 3),
                                super::table::significant(b, 3)
                            ))
                            .legend(move |(x, y)| {
                                PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                            });
                    }
                } else {
                    chart
                        .draw_series(LineSeries::new(means.clone(), color.stroke_width(2)))?
                        .label(name)
                        .legend(move |(x, y)| {
                            PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                        });
                    chart.draw_series(means.iter().map(|&q| Circle::new(q, 5, color.filled())))?;
                }
            }
            if fits {
                // The largest load reached: an onset above it was not seen.
                let reached: Vec<(f64, f64)> = members
                    .iter()
                    .filter_map(|r| r.max_load.map(|m| (100.0 * r.case.density, m * f)))
                    .collect();
                chart
                    .draw_series(
                        reached
                            .iter()
                            .map(|&q| Cross::new(q, 6, GREY.stroke_width(2))),
                    )?
                    .label("largest load reached")
                    .legend(|(x, y)| Cross::new((x + 10, y), 6, GREY.stroke_width(2)));
            }
            draw_legend(&mut chart)?;
        }
    }
    Ok(())
}

/// Write the report of `plan` (runs under `plan.root`) into `DIR/report`; returns the rows.
pub fn write(plan: &Plan, dir: &Path) -> Result<(Vec<CaseRow>, PathBuf), OutputError> {
    super::plots::register_font()?;
    let rows: Vec<CaseRow> = plan
        .cases
        .iter()
        .map(|c| CaseRow::read(&plan.root, c))
        .collect::<Result<_, _>>()?;
    let out = dir.join("report");
    let partial = dir.join("report.partial");
    let io = |path: &Path| {
        let path = path.to_owned();
        move |cause| OutputError::Write { path, cause }
    };
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(io(&partial))?;
    }
    std::fs::create_dir_all(&partial).map_err(io(&partial))?;
    let mut df = frame(&rows)?;
    let open = |name: &str| {
        let path = partial.join(name);
        std::fs::File::create(&path).map_err(|cause| OutputError::Write { path, cause })
    };
    CsvWriter::new(open("sweep.csv")?)
        .include_header(true)
        .with_float_precision(Some(8))
        .finish(&mut df)?;
    ParquetWriter::new(open("sweep.parquet")?).finish(&mut df)?;
    let md = partial.join("report.md");
    std::fs::write(&md, markdown(plan, &rows)).map_err(io(&md))?;
    let phases: [(&str, RGBColor, Extract); 3] = [
        ("critical load (two-segment fit)", BLACK, |r| {
            r.critical_load
        }),
        ("leaves phase I (II or III)", BLUE, |r| r.leaves_phase_i),
        ("onset of Yoshimura (III)", RED, |r| r.onset_yoshimura),
    ];
    let title = format!("sweep {}: phase boundaries", plan.name);
    let size = (1000 * bridge_types(&rows).len() as u32, 900);
    draw_sized(&partial.join("phase_diagram.png"), size, |root| {
        draw_panels(root, &title, &rows, &phases, paper_load, "load", true)
    })?;
    let rig: [(&str, RGBColor, Extract); 3] = [
        ("pre-buckling", BLUE, |r| r.rigidity_pre),
        ("post-buckling", RED, |r| r.rigidity_post),
        ("initial (quadratic fit at zero load)", GREEN, |r| {
            r.initial_rigidity
        }),
    ];
    let title = format!("sweep {}: rigidity against bridge density", plan.name);
    draw_sized(&partial.join("rigidity.png"), size, |root| {
        draw_panels(root, &title, &rows, &rig, paper_rigidity, "rigidity", false)
    })?;
    if out.exists() {
        std::fs::remove_dir_all(&out).map_err(io(&out))?;
    }
    std::fs::rename(&partial, &out).map_err(io(&out))?;
    Ok((rows, out))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_fit_recovers_a_line_and_refuses_one_point() {
        let pts = [(0.0, 1.0), (2.0, 2.0), (4.0, 3.0)];
        let (a, b) = line_fit(&pts).unwrap();
        assert!((a - 1.0).abs() < 1e-12 && (b - 0.5).abs() < 1e-12);
        assert!(line_fit(&pts[..1]).is_none());
        assert!(line_fit(&[(1.0, 0.0), (1.0, 2.0)]).is_none());
    }

    #[test]
    fn each_bridge_type_gets_a_column_and_the_non_bridged_case_joins_every_one() {
        let case = |index: usize, ty: Option<&str>, density: f64| Case {
            index,
            name: format!("c{index}"),
            load: "torsion".into(),
            load_kind: "torsion".into(),
            bridge_type: ty.map(str::to_string),
            density,
            seed: None,
            scene: PathBuf::new(),
            run_dir: PathBuf::new(),
            key: String::new(),
        };
        let rows: Vec<CaseRow> = [
            case(0, None, 0.0),
            case(1, Some("sp3"), 0.02),
            case(2, Some("sp2_parallel"), 0.02),
            case(3, Some("sp3"), 0.04),
        ]
        .iter()
        .map(|c| CaseRow::empty(c, Status::Missing))
        .collect();
        assert_eq!(bridge_types(&rows), [Some("sp3"), Some("sp2_parallel")]);
        assert_eq!(bridge_types(&rows[..1]), [None]);
    }

    #[test]
    fn seed_runs_at_one_density_become_mean_and_spread() {
        let g = by_density(&[(2.0, 3.0), (0.0, 1.0), (2.0, 5.0), (2.0, 4.0)]);
        assert_eq!(g, [(0.0, 1.0, 1.0, 1.0, 1), (2.0, 4.0, 3.0, 5.0, 3)]);
    }
}

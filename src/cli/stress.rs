//! `cntqc stress`: the seeded, randomised stress suite ([`cntqc::stress`]).
//!
//! Writes `DIR/cases.csv` (one row per case: family, outcome, message, seconds, DOFs,
//! evaluations), `DIR/summary.json`, `DIR/summary.md` (the README's table) and, for every
//! unexplained case, `DIR/failures/case_NNNN.json` (its scene and action, to replay). All of
//! it is staged in `DIR.partial` and renamed at the end. Exits with an error if any case is
//! unexplained.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use cntqc::stress::{case, run_suite, summarise, CaseRecord, Outcome, SuiteOptions};

use super::{staging_dir, write_text};

#[derive(clap::Args)]
pub struct Args {
    /// Suite seed: case I of seed S is the same on every machine.
    #[arg(long, default_value_t = SuiteOptions::default().seed)]
    seed: u64,
    /// Number of cases (one in five is a malformed scene, the rest are solves).
    #[arg(long, default_value_t = SuiteOptions::default().cases)]
    cases: usize,
    /// Run only these case indices (comma-separated), printing each case's scene.
    #[arg(long, value_delimiter = ',', value_name = "I,J,...")]
    only: Option<Vec<usize>>,
    /// Output directory (replaced).
    #[arg(long, value_name = "DIR", default_value = "stress")]
    out: PathBuf,
    /// A case slower than this per energy-and-gradient evaluation (per 1,000 DOFs beyond the
    /// first 1,000), after 5 s of set-up, counts as unexplained (s).
    #[arg(long, default_value_t = SuiteOptions::default().seconds_per_evaluation_bound)]
    seconds_per_evaluation_bound: f64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(only) = &args.only {
        for &i in only {
            let c = case(args.seed, i);
            eprintln!(
                "case {i} ({}): {}\nscene:\n{}",
                c.family.name(),
                serde_json::to_string(&c.action)?,
                c.scene_text
            );
        }
    }
    let options = SuiteOptions {
        seed: args.seed,
        cases: args.cases,
        only: args.only.clone(),
        seconds_per_evaluation_bound: args.seconds_per_evaluation_bound,
        ..SuiteOptions::default()
    };
    let started = Instant::now();
    let records = run_suite(&options, &|done, total, r| {
        if r.outcome == Outcome::Unexplained {
            eprintln!(
                "stress: UNEXPLAINED case {} ({}): {}; replay: cntqc stress --seed {} --only {}",
                r.index,
                r.family.name(),
                r.detail,
                args.seed,
                r.index
            );
        } else if args.only.is_some() {
            eprintln!(
                "case {}: {} in {:.2} s: {}",
                r.index,
                r.outcome.name(),
                r.seconds,
                r.detail
            );
        }
        if done % 50 == 0 || done == total {
            eprintln!(
                "stress: {done}/{total} cases, {:.0} s",
                started.elapsed().as_secs_f64()
            );
        }
    })?;
    let mut records = records;
    records.sort_by_key(|r| r.index);
    write_outputs(&args, &records, started.elapsed().as_secs_f64())?;
    let table = summary_markdown(&records);
    println!("{table}");
    let bad: Vec<&CaseRecord> = records
        .iter()
        .filter(|r| r.outcome == Outcome::Unexplained)
        .collect();
    if !bad.is_empty() {
        bail!(
            "{} of {} cases ended unexplained (listed above and in {}/failures/)",
            bad.len(),
            records.len(),
            args.out.display()
        );
    }
    Ok(())
}

/// The per-family table: cases, outcome counts, median and worst time.
pub fn summary_markdown(records: &[CaseRecord]) -> String {
    let mut s = String::from(
        "| family | cases | converged | max iterations | line search failed | step failed | outside domain | rejected | unexplained | median s | worst s (case) | max evaluations |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let rows = summarise(records);
    for f in &rows {
        let counts: Vec<String> = f.outcomes.iter().map(|(_, n)| n.to_string()).collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.2} | {:.1} ({}) | {} |",
            f.family.name(),
            f.cases,
            counts.join(" | "),
            f.median_seconds,
            f.worst_seconds,
            f.worst_case,
            f.max_evaluations
        );
    }
    let total = |o: Outcome| records.iter().filter(|r| r.outcome == o).count();
    let solves = records.iter().filter(|r| r.family.solves()).count();
    let _ = writeln!(
        s,
        "\n{} cases ({solves} solves): {} unexplained.",
        records.len(),
        total(Outcome::Unexplained)
    );
    s
}

fn csv_field(text: &str) -> String {
    format!("\"{}\"", text.replace('"', "\"\"").replace('\n', " "))
}

fn write_outputs(args: &Args, records: &[CaseRecord], seconds: f64) -> anyhow::Result<()> {
    let out = &args.out;
    let partial = staging_dir(out, "stress")?;
    std::fs::create_dir_all(partial.join("failures"))
        .with_context(|| format!("creating {}", partial.display()))?;
    let mut csv = String::from(
        "case,family,outcome,seconds,dofs,evaluations,iterations,bridges_broken,walls,quadrature,preconditioner,vdw,escape_at_convergence,audit_relax,detail\n",
    );
    for r in records {
        let c = case(args.seed, r.index);
        // The scene's main knobs, for slicing the outcomes (empty for unparsable text).
        let scene: serde_json::Value = serde_json::from_str(&c.scene_text).unwrap_or_default();
        let knob = |v: &serde_json::Value| csv_field(&v.to_string().replace('"', ""));
        let _ = writeln!(
            csv,
            "{},{},{},{:.4},{},{},{},{},{},{},{},{},{},{},{}",
            r.index,
            r.family.name(),
            r.outcome.name(),
            r.seconds,
            r.dofs,
            r.evaluations,
            r.iterations,
            r.bridges_broken,
            knob(&scene["walls"]),
            knob(&scene["mesh"]["quadrature"]),
            knob(&scene["solver"]["preconditioner"]),
            knob(&scene["vdw"]["model"]),
            knob(&scene["solver"]["escape"]["at_convergence"]),
            knob(&scene["vdw"]["audit"]["relax"]),
            csv_field(&r.detail)
        );
        if r.outcome == Outcome::Unexplained {
            let text = serde_json::to_string_pretty(&serde_json::json!({
                "replay": format!("cntqc stress --seed {} --only {}", args.seed, r.index),
                "record": r,
                "action": c.action,
                "scene_text": c.scene_text,
            }))?;
            write_text(
                &partial
                    .join("failures")
                    .join(format!("case_{:04}.json", r.index)),
                &text,
            )?;
        }
    }
    write_text(&partial.join("cases.csv"), &csv)?;
    let summary = serde_json::json!({
        "seed": args.seed,
        "cases": records.len(),
        "solves": records.iter().filter(|r| r.family.solves()).count(),
        "unexplained": records.iter().filter(|r| r.outcome == Outcome::Unexplained).count(),
        "outcomes": Outcome::ALL.iter().map(|&o| (o.name(), records.iter().filter(|r| r.outcome == o).count())).collect::<std::collections::BTreeMap<_, _>>(),
        "families": summarise(records),
        "wall_seconds": seconds,
        "threads": rayon::current_num_threads(),
        "units": {"seconds": "s (wall time of one case)"},
    });
    write_text(
        &partial.join("summary.json"),
        &serde_json::to_string_pretty(&summary)?,
    )?;
    write_text(&partial.join("summary.md"), &summary_markdown(records))?;
    if out.exists() {
        std::fs::remove_dir_all(out).with_context(|| format!("removing {}", out.display()))?;
    }
    std::fs::rename(&partial, out)
        .with_context(|| format!("renaming {} to {}", partial.display(), out.display()))
}

//! The `tables` build of `cntqc run` (polars and plotters write the outputs).

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use cntqc::morphology::Morphology;
use cntqc::output::{run_plot, steps, vtu};
use cntqc::potential::{default_rebo_path, Rebo};
use cntqc::scene::audit::{AuditRun, AuditValue};
use cntqc::scene::run::{run_scene, Progress, SceneResult};
use cntqc::scene::Scene;
use cntqc::shell::loading::StepRecord;
use cntqc::shell::loads::LoadKind;
use serde_json::json;

use super::Args;
use crate::cli::{sha256_file, staging_dir, write_text};

fn git_revision() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

/// One progress line per step (a bar on a terminal).
struct ProgressBar {
    tty: bool,
    quiet: bool,
    started: Instant,
}

impl ProgressBar {
    fn line(&self, text: &str) {
        if self.quiet {
            return;
        }
        let mut err = std::io::stderr();
        if self.tty {
            let _ = write!(err, "\r\x1b[2K{text}");
        } else {
            let _ = writeln!(err, "{text}");
        }
        let _ = err.flush();
    }
    fn done(&self) {
        if self.tty && !self.quiet {
            eprintln!();
        }
    }
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let scene = Scene::load(&args.scene)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&scene.name));
    if out.exists() && !args.force {
        bail!(
            "output directory {} exists. Fix: pass --force to replace it, or another --out",
            out.display()
        );
    }
    let rebo_path = match &args.rebo_file {
        Some(p) => p.clone(),
        None => default_rebo_path().map_err(anyhow::Error::msg)?,
    };
    let rebo = Rebo::load(&rebo_path, scene.potential.cutoff.into())
        .with_context(|| format!("loading {}", rebo_path.display()))?;
    let partial = staging_dir(&out, "runs/my_run")?;
    let morph = partial.join("morphology");
    std::fs::create_dir_all(&morph).with_context(|| format!("creating {}", morph.display()))?;

    let bar = ProgressBar {
        tty: std::io::stderr().is_terminal(),
        quiet: args.quiet,
        started: Instant::now(),
    };
    let every = scene.output.vtu_every;
    let kind = scene.loading.kind();
    let per_span = scene.output.samples_per_span;
    let mut pvd: Vec<(f64, PathBuf)> = Vec::new();
    // The latest state without a snapshot, and the latest state of all.
    let mut last: Option<(usize, f64, Vec<f64>)> = None;
    let mut final_step = 0;
    let mut write_error: Option<anyhow::Error> = None;
    let mut tube_ref: Option<cntqc::shell::Tube> = None;
    // The step tables so far, rewritten in the staging directory after every step so that
    // an interrupted long run leaves its moments, curvatures and phases readable.
    let mut so_far: (Vec<StepRecord>, Vec<Morphology>, Vec<AuditValue>) =
        (Vec::new(), Vec::new(), Vec::new());
    // A ticker for the phases that report nothing until they end (the free relaxation of
    // a big tube, a long post-buckling step): evaluations and time every 10 s.
    let ticking = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(!args.quiet));
    let ticker = {
        let ticking = ticking.clone();
        let started = bar.started;
        std::thread::spawn(move || {
            let mut last = cntqc::shell::tube::evaluation_count();
            let mut waited = 0;
            while ticking.load(std::sync::atomic::Ordering::Relaxed) {
                std::thread::sleep(std::time::Duration::from_millis(250));
                waited += 1;
                if waited % 40 == 0 {
                    let n = cntqc::shell::tube::evaluation_count();
                    if n != last {
                        eprintln!(
                            "  ... {n} energy-gradient evaluations, {:.0} s",
                            started.elapsed().as_secs_f64()
                        );
                        last = n;
                    }
                }
            }
        })
    };
    let result = run_scene(&scene, &args.scene, &rebo, &mut |p| match p {
        Progress::Built { tube } => {
            tube_ref = Some(tube.clone());
            bar.line(&format!(
                "{}: {} walls, {} DOFs, {} intra-wall points; relaxing with free ends ...",
                scene.name,
                tube.walls().len(),
                tube.dof_count(),
                tube.walls().iter().map(|w| w.points().len()).sum::<usize>()
            ));
        }
        Progress::Relaxed { report, seconds } => bar.line(&format!(
            "relaxed: {} iterations, {:.1} s, {:?}",
            report.iterations, seconds, report.termination
        )),
        Progress::Step {
            record: r,
            dofs,
            targets,
            morphology,
            audit,
        } => {
            let width = 30;
            let done = r.target_step * width / targets.max(1);
            bar.line(&format!(
                "[{}{}] {}/{} load {:.5e} E {:.4} eV F {:.4e} {} phase {} ripple {:.3} A {} it {} ev{} {:.1} s{}{}",
                "#".repeat(done),
                ".".repeat(width - done),
                r.target_step,
                targets,
                r.load,
                r.energy.total(),
                r.reaction,
                kind.reaction_unit(),
                morphology.phase.roman(),
                morphology.max_ripple_a(),
                r.iterations,
                r.evaluations,
                if r.escapes > 0 {
                    format!(" (escaped along {} unstable mode(s), lowest curvature {:.3e})", r.escapes, r.lowest_curvature)
                } else if r.lowest_curvature.is_finite() {
                    format!(" (lowest curvature {:.3e}, stable)", r.lowest_curvature)
                } else {
                    String::new()
                },
                bar.started.elapsed().as_secs_f64(),
                match audit {
                    Some(a) if r.energy.total() != 0.0 => audit_note(r, &a),
                    _ => String::new(),
                },
                if r.converged { "" } else { " NOT CONVERGED" }
            ));
            final_step = r.step;
            so_far.0.push(r.clone());
            so_far.1.push(morphology.clone());
            so_far.2.extend(audit);
            if write_error.is_none() {
                let audited = audit.is_some().then_some(so_far.2.as_slice());
                if let Err(e) = steps::write(&partial, kind, &so_far.0, &so_far.1, audited) {
                    write_error = Some(anyhow::Error::from(e).context("writing the step tables"));
                }
            }
            if every > 0 && write_error.is_none() {
                if r.step % every == 0 {
                    if let Some(tube) = &tube_ref {
                        let name = PathBuf::from(format!("morphology/step_{:04}.vtu", r.step));
                        match vtu::Snapshot::of(tube, dofs, per_span)
                            .and_then(|s| vtu::write_vtu(&partial.join(&name), &s))
                        {
                            Ok(()) => pvd.push((r.load, name)),
                            Err(e) => write_error = Some(e.into()),
                        }
                    }
                } else {
                    last = Some((r.step, r.load, dofs.to_vec()));
                }
            }
        }
    });
    bar.done();
    ticking.store(false, std::sync::atomic::Ordering::Relaxed);
    let _ = ticker.join();
    let result = result?;
    if let Some(e) = write_error {
        return Err(e.context("writing morphology"));
    }
    // The last state always gets a snapshot.
    if let (Some((step, load, dofs)), true) = (last, every > 0) {
        if step == final_step {
            let name = PathBuf::from(format!("morphology/step_{step:04}.vtu"));
            vtu::write_vtu(
                &partial.join(&name),
                &vtu::Snapshot::of(&result.tube, &dofs, per_span)?,
            )?;
            pvd.push((load, name));
        }
    }
    if every > 0 {
        vtu::write_pvd(&partial.join("morphology.pvd"), &pvd)?;
    }
    steps::write(
        &partial,
        kind,
        &result.run.records,
        &result.morphology,
        result.audit.as_ref().map(|a| a.values.as_slice()),
    )?;
    run_plot::write(
        &partial.join("steps.png"),
        &format!("{}: energy and reaction", scene.name),
        kind,
        &result.run.records,
        result
            .summary
            .critical_load
            .or(result.summary.buckling_load),
    )?;
    let complete = result.run.stopped.is_none();
    let provenance = provenance(&args, &scene, &rebo_path, &result, complete)?;
    write_text(
        &partial.join("provenance.json"),
        &serde_json::to_string_pretty(&provenance)?,
    )?;
    write_text(&partial.join("summary.txt"), &summary(&scene, &result))?;
    if out.exists() {
        if !args.force {
            bail!(
                "{} appeared while the run was going; the results are in {}. Fix: move one of them, or rerun with --force",
                out.display(),
                partial.display()
            );
        }
        std::fs::remove_dir_all(&out).with_context(|| format!("removing {}", out.display()))?;
    }
    std::fs::rename(&partial, &out)
        .with_context(|| format!("renaming {} to {}", partial.display(), out.display()))?;
    if !args.quiet {
        eprint!("{}", summary(&scene, &result));
        eprintln!("wrote {}", out.display());
    }
    if let Some(why) = &result.run.stopped {
        bail!(
            "the run stopped early: {why}. The states reached are in {} (marked incomplete). \
             Fix: more load steps (loading.steps), more halvings (solver.max_halvings) or \
             more iterations (solver.max_iterations)",
            out.display()
        );
    }
    Ok(())
}

fn provenance(
    args: &Args,
    scene: &Scene,
    rebo_path: &Path,
    result: &SceneResult,
    complete: bool,
) -> anyhow::Result<serde_json::Value> {
    let tube = &result.tube;
    let walls: Vec<_> = tube
        .walls()
        .iter()
        .zip(&scene.walls)
        .map(|(w, nm)| {
            json!({
                "chirality": nm,
                "columns": w.mesh().columns,
                "axial_spans": w.mesh().axial_spans,
                "control_rows": w.rows(),
                "intrawall_points": w.points().len(),
                "reference_area_a2": w.reference_area(),
                "atoms_represented": w.atoms(),
            })
        })
        .collect();
    let lj = scene.lennard_jones().transpose()?;
    Ok(json!({
        "schema": "cntqc.run.v1",
        "complete": complete,
        "stopped": result.run.stopped,
        "cntqc_version": env!("CARGO_PKG_VERSION"),
        "git_revision": git_revision(),
        "created_unix_s": std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        "threads": rayon::current_num_threads(),
        "command": std::env::args().collect::<Vec<_>>(),
        "scene_file": args.scene.display().to_string(),
        "scene_sha256": sha256_file(&args.scene)?,
        "scene": scene,
        "potential": {
            "rebo_file": rebo_path.display().to_string(),
            "rebo_sha256": sha256_file(rebo_path)?,
            "cutoff": scene.potential.cutoff,
            "relaxed_bond_length_a": result.a0,
        },
        "vdw": lj.map(|l| json!({
            "c6_ev_a6": l.c6,
            "c12_ev_a12": l.c12,
            "eta_ev_a6": l.c6,
            "r_on_a": l.r_on,
            "r_cut_a": l.r_cut,
            "pairs": tube.vdw_pairs(),
            "note": "eta = C6 = 15.2 eV A^6 (Girifalco 2000); the seed paper's 1.52 is treated as a misprint (PHYSICS.md section 2)",
        })),
        "bridges": tube.bridge_settings().map(|b| json!({
            "settings": b,
            "bridges_represented": tube.bridge_pairs().iter().map(|(_, g)| g.bridges()).sum::<f64>(),
            "master": "outer wall of each pair; density = bridges per reference cell of the master",
            "wall_energy_scales": tube.wall_scales(),
            "units": {"r0_a": "A", "k_r_ev_per_a2": "eV/A^2", "k_theta_ev_per_rad2": "eV/rad^2", "r_cut_a": "A"},
        })),
        "mesh": { "walls": walls, "dofs": tube.dof_count() },
        "units": {
            "length": "A", "energy": "eV", "load": scene.loading.kind().load_description(),
            "reaction": scene.loading.kind().reaction_description(),
            "energies": "relative to the relaxed unloaded state",
        },
        "reference_energy_ev": result.run.reference,
        "relaxation": result.relax,
        "summary": result.summary,
    }))
}

fn summary(scene: &Scene, r: &SceneResult) -> String {
    let s = &r.summary;
    let mut t = String::new();
    if let Some(why) = &r.run.stopped {
        t.push_str(&format!("INCOMPLETE: {why}\n"));
    }
    t.push_str(&format!(
        "scene {}: walls {:?}, length {} A\n",
        scene.name, scene.walls, scene.length_a
    ));
    t.push_str(&format!(
        "mesh: {} DOFs, {} intra-wall points, {} vdW pairs in the lists at rest\n",
        s.dofs, s.intrawall_points, s.vdw_pairs
    ));
    if let Some(b) = r.tube.bridge_settings() {
        let represented: f64 = r.tube.bridge_pairs().iter().map(|(_, g)| g.bridges()).sum();
        let holding = r
            .run
            .records
            .last()
            .map_or(represented, |x| x.bridges_alive);
        t.push_str(&format!(
            "bridges: {} ({} law{}), {:.2} bridges between walls {:?} (outer wall master), {:.2} still holding at the last state\n",
            b.kind,
            b.params,
            if b.sites.is_some() { ", at discrete sites" } else { "" },
            represented,
            b.pairs,
            holding
        ));
    }
    t.push_str(&format!(
        "relaxed: mean radii {:?} A, grip-to-grip length {:.4} A ({} iterations, {:.2} s)\n",
        s.relaxed_mean_radii_a
            .iter()
            .map(|r| (r * 1e4).round() / 1e4)
            .collect::<Vec<_>>(),
        s.relaxed_length_a,
        s.relax_iterations,
        s.relax_seconds
    ));
    let kind = s.load_kind;
    let unit = s.units.rigidity;
    let what = match kind {
        LoadKind::Compression => "axial stiffness dF/dstrain",
        LoadKind::Torsion => "torsional rigidity dT/dtwist",
        LoadKind::Bending => "bending rigidity dM/dcurvature",
        LoadKind::FourPointBending => "bending rigidity dM/dcurvature (central span)",
    };
    let compare = |k: f64| {
        format!(
            "exact tubes sum {:.5e} ({:+.2} %); flat-sheet formula {:.5e} ({:+.2} %)",
            s.exact_rigidity,
            100.0 * (k / s.exact_rigidity - 1.0),
            s.flat_formula_rigidity,
            100.0 * (k / s.flat_formula_rigidity - 1.0)
        )
    };
    if let Some(k) = s.initial_rigidity {
        t.push_str(&format!(
            "pre-buckling {what}: {k:.5e} {unit}; {}\n",
            compare(k)
        ));
    }
    if let Some(km) = s.mid_rigidity {
        t.push_str(&format!(
            "middle half (load between the quarter rows): {km:.5e} {unit}; {}\n",
            compare(km)
        ));
    }
    match (s.rigidity_pre, s.rigidity_post, s.critical_load) {
        (Some(pre), Some(post), Some(c)) => t.push_str(&format!(
            "two-segment fit: rigidity {pre:.5e} -> {post:.5e} {unit} ({:.0} %), critical load {c:.5e} ({})\n",
            100.0 * post / pre,
            s.units.load
        )),
        _ => t.push_str("two-segment fit: no softening of 10 % within the load path\n"),
    }
    // The phase sequence: each phase with the first load it was seen at.
    let mut sequence: Vec<String> = Vec::new();
    let mut last = "";
    for (rec, phase) in r.run.records.iter().zip(&s.phases) {
        if *phase != last {
            sequence.push(format!("{phase} from {:.4e}", rec.load));
            last = phase;
        }
    }
    t.push_str(&format!(
        "phases (I uniform, II rippling, III Yoshimura; morphology.csv): {}\n",
        sequence.join(" -> ")
    ));
    if let Some(audit) = &r.audit {
        t.push_str(&audit_lines(&r.run.records, audit));
    }
    match s.buckling_load {
        Some(b) => t.push_str(&format!(
            "buckling: the reaction first drops after load {b:.5e}\n"
        )),
        None => t.push_str("buckling: no drop of the reaction within the load path\n"),
    }
    t.push_str(&format!(
        "time: {:.1} s in all, {:.2} s per load step, {:.2} ms per energy-gradient evaluation (warm, at rest)\n",
        s.total_seconds,
        s.seconds_per_step,
        1e3 * s.seconds_per_evaluation
    ));
    t
}

/// The progress note of an audited state: how far the audit model's vdW energy of the state
/// and (if it relaxes) its minimised energy lie from the run's energy, relative to it.
fn audit_note(r: &StepRecord, a: &AuditValue) -> String {
    let (vdw, relaxed) = a.deviations(&r.energy);
    let mut note = format!(" audit vdW {:+.3} %", 100.0 * vdw);
    if let Some(relaxed) = relaxed {
        note.push_str(&format!(
            ", relaxed {:+.3} % ({} ev)",
            100.0 * relaxed,
            a.evaluations
        ));
    }
    note
}

/// The summary lines of a vdW audit, relative to the run's energy: at the last converged
/// loaded state the audit model's vdW energy of the state (it carries a term linear in the
/// load from the two models' different relaxed states, large relative to small energies) and,
/// if it relaxes, its minimised energy; the largest deviation of the minimised energy over the
/// converged loaded states; and the audit's problems.
fn audit_lines(records: &[StepRecord], audit: &AuditRun) -> String {
    let audited: Vec<(&StepRecord, &AuditValue)> = records
        .iter()
        .zip(&audit.values)
        .filter(|(r, _)| r.converged && r.step > 0 && r.energy.total() != 0.0)
        .collect();
    let mut t = String::new();
    match audited.last() {
        Some((r, a)) => {
            let (vdw, relaxed) = a.deviations(&r.energy);
            t.push_str(&format!(
                "vdW audit at the last converged load {:.5e}: the audit model's vdW energy of the state moves the total by {:+.3} % (energy_vdw_audit_ev; includes the pre-stress term linear in the load)",
                r.load,
                100.0 * vdw
            ));
            if let Some(d) = relaxed {
                t.push_str(&format!(
                    ", the audit model minimised from it lies {:+.3} % from the run's energy (energy_audit_relaxed_ev)",
                    100.0 * d
                ));
            }
            t.push('\n');
        }
        None => t.push_str("vdW audit: no converged loaded state\n"),
    }
    let worst = audited
        .iter()
        .filter_map(|(r, a)| {
            let d = a.deviations(&r.energy).1?;
            d.is_finite().then_some((r.load, d))
        })
        .max_by(|x, y| x.1.abs().total_cmp(&y.1.abs()));
    if let Some((load, d)) = worst {
        t.push_str(&format!(
            "vdW audit (energy_audit_relaxed_ev): at most {:+.3} % from the run's energy (at load {load:.5e}), {} evaluations in all\n",
            100.0 * d,
            audit.values.iter().map(|a| a.evaluations).sum::<usize>()
        ));
    }
    if !audit.problems.is_empty() {
        t.push_str(&format!(
            "vdW audit: {} problem(s), their values NaN: {}\n",
            audit.problems.len(),
            audit.problems.join("; ")
        ));
    }
    t
}

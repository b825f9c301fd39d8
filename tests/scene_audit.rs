//! The vdW audit (`vdw.audit`): every recorded state's vdW energy evaluated a second time in
//! another model, on the run's own path, and (`relax`) the audit model minimised from it.
//! Checked against an independent evaluation of the recorded states by a tube built in the
//! audit model, against a whole run in the audit model, and against the run itself when the
//! audit model is the run's.

mod common;

use cntqc::potential::Cutoff;
use cntqc::scene::audit::AuditValue;
use cntqc::scene::run::{run_scene, Progress, SceneResult};
use cntqc::scene::Scene;
use cntqc::shell::tube::VdwModel;
use std::path::Path;

/// A small DWCNT compressed past 1 % with a seeded imperfection: ripples are small, the
/// local model's error is not zero.
fn scene(model: &str, audit: &str) -> Scene {
    let text = format!(
        r#"{{
  "name": "audit_dwcnt",
  "walls": [[5, 5], [10, 10]],
  "length_a": 20.0,
  "mesh": {{ "span_a": 3.0 }},
  "vdw": {{ "model": "{model}", "quadrature": [2, 2], "audit": {audit} }},
  "loading": {{ "kind": "compression", "max_strain": 0.012, "steps": 2 }},
  "imperfection": {{ "amplitude_a": 0.01, "seed": 3 }}
}}"#
    );
    Scene::parse(&text, Path::new("audit.json")).unwrap()
}

/// Run `scene`, returning the result, the audit values the progress reported and the DOFs
/// of every recorded state.
fn run(scene: &Scene) -> (SceneResult, Vec<AuditValue>, Vec<Vec<f64>>) {
    let rebo = common::rebo(Cutoff::MtbG2);
    let (mut reported, mut states) = (Vec::new(), Vec::new());
    let result = run_scene(scene, Path::new("audit.json"), &rebo, &mut |p| {
        if let Progress::Step { dofs, audit, .. } = p {
            reported.push(audit.expect("an audit was asked for"));
            states.push(dofs.to_vec());
        }
    })
    .unwrap();
    (result, reported, states)
}

#[test]
fn the_audit_is_the_audit_models_vdw_energy_of_each_recorded_state() {
    let s = scene("local", r#"{ "model": "exact", "quadrature": [3, 3] }"#);
    let (result, reported, states) = run(&s);
    let audit: Vec<f64> = result
        .audit
        .as_ref()
        .expect("audit values kept")
        .values
        .iter()
        .map(|a| a.vdw_ev)
        .collect();
    assert_eq!(
        result.audit.as_ref().map(|a| &a.values),
        Some(&reported),
        "the result keeps what the progress reported"
    );
    assert!(reported
        .iter()
        .all(|a| a.relaxed_ev.is_none() && a.evaluations == 1));
    assert_eq!(audit.len(), result.run.records.len());

    // An independent tube in the audit model (exact, 3 x 3), evaluated on the same states.
    let mut exact = s.clone();
    let v = exact.vdw.as_mut().unwrap();
    v.model = VdwModel::Exact;
    v.quadrature = [3, 3];
    v.audit = None;
    let rebo = common::rebo(Cutoff::MtbG2);
    let a0 = cntqc::material::sheet::relaxed_bond_length(&rebo).unwrap();
    let tube = exact.build(&rebo, a0, Path::new("audit.json")).unwrap();
    let mut state = tube.state().unwrap();
    let vdw: Vec<f64> = states
        .iter()
        .map(|d| tube.energy(d, &mut state).unwrap().vdw_ev)
        .collect();
    for (i, (a, r)) in audit.iter().zip(&result.run.records).enumerate() {
        let independent = vdw[i] - vdw[0];
        println!(
            "state {i}: load {:.4}, local vdW {:+.6e}, audit {a:+.6e}, independent {independent:+.6e} eV, total {:.6e} eV",
            r.load,
            r.energy.vdw_ev,
            r.energy.total()
        );
        assert!(
            (a - independent).abs() <= 1e-9 * vdw[0].abs(),
            "state {i}: audit {a} against {independent}"
        );
    }
    assert_eq!(audit[0], 0.0, "the relaxed state is the audit's zero");
    // The two models differ on the loaded states (the audit measures something), by little
    // on this nearly uniform tube.
    let last = result.run.records.last().unwrap();
    let d = (audit.last().unwrap() - last.energy.vdw_ev) / last.energy.total();
    println!("audit moves the last total by {:+.3e}", d);
    assert!(d != 0.0 && d.abs() < 0.02, "{d}");
}

#[test]
fn an_audit_in_the_runs_own_model_repeats_its_vdw_energy() {
    // The same samples asked for another way (at most 1.6 A apart on spans under 3.2 A: two
    // per span, as the run's 2 x 2): the scene check refuses the literal same set-up.
    let s = scene("exact", r#"{ "model": "exact", "sample_spacing_a": 1.6 }"#);
    let (result, _, _) = run(&s);
    let audit = result.audit.unwrap();
    assert!(audit.problems.is_empty(), "{:?}", audit.problems);
    for (a, r) in audit.values.iter().zip(&result.run.records) {
        let a = a.vdw_ev;
        assert!(
            (a - r.energy.vdw_ev).abs() < 1e-9,
            "load {}: audit {a} against the run's {}",
            r.load,
            r.energy.vdw_ev
        );
    }
}

#[test]
fn no_audit_by_default() {
    let mut s = scene("local", "null");
    s.output.vtu_every = 0;
    let rebo = common::rebo(Cutoff::MtbG2);
    let result = run_scene(&s, Path::new("audit.json"), &rebo, &mut |p| {
        if let Progress::Step { audit, .. } = p {
            assert!(audit.is_none());
        }
    })
    .unwrap();
    assert!(result.audit.is_none());
}

#[test]
fn a_relaxed_audit_in_the_runs_own_model_repeats_its_energies() {
    // The run's states are minima of the audit model already, and its free relaxation
    // starts at the run's relaxed state: the minimisations stop at once.
    let s = scene(
        "exact",
        r#"{ "model": "exact", "quadrature": [2, 2], "relax": true }"#,
    );
    let (result, audit, _) = run(&s);
    for (a, r) in audit.iter().zip(&result.run.records) {
        let relaxed = a.relaxed_ev.unwrap();
        // The state evaluated, the minimisation's first gradient already below the test.
        assert!(a.evaluations <= 3, "{} evaluations", a.evaluations);
        println!(
            "load {:.4}: run {:.9} eV, relaxed audit {relaxed:.9} eV, {} evaluations",
            r.load,
            r.energy.total(),
            a.evaluations
        );
        assert!(
            (relaxed - r.energy.total()).abs() < 1e-6 * (1.0 + r.energy.total().abs()),
            "load {}",
            r.load
        );
    }
}

#[test]
fn a_relaxed_exact_audit_of_a_local_run_matches_a_run_in_the_exact_model() {
    let s = scene(
        "local",
        r#"{ "model": "exact", "quadrature": [3, 3], "relax": true, "gradient_rms_tolerance_ev_per_a": 1e-5 }"#,
    );
    let (local, audit, _) = run(&s);
    let mut exact = s.clone();
    let v = exact.vdw.as_mut().unwrap();
    v.model = VdwModel::Exact;
    v.quadrature = [3, 3];
    v.audit = None;
    exact.solver.gradient_rms_tolerance_ev_per_a = 1e-5;
    let rebo = common::rebo(Cutoff::MtbG2);
    let exact = run_scene(&exact, Path::new("exact.json"), &rebo, &mut |_| {}).unwrap();
    for ((a, l), e) in audit.iter().zip(&local.run.records).zip(&exact.run.records) {
        assert_eq!(l.load, e.load);
        let (relaxed, e) = (a.relaxed_ev.unwrap(), e.energy.total());
        println!(
            "load {:.4}: local run {:.6} eV, relaxed exact audit {relaxed:.6} eV, exact run {e:.6} eV ({:+.2e}), {} evaluations",
            l.load,
            l.energy.total(),
            relaxed / e - 1.0,
            a.evaluations
        );
        if l.step == 0 {
            // At rest the audit starts from its own relaxed state, a minimum already.
            assert!(a.evaluations <= 3, "{} evaluations at rest", a.evaluations);
        } else {
            // The exact run's minimum at each load, reached from the local run's states.
            assert!((relaxed / e - 1.0).abs() < 2e-4, "load {}", l.load);
            // The local run itself is further off (the audit measures something).
            assert!((l.energy.total() / e - 1.0).abs() > 4.0 * (relaxed / e - 1.0).abs());
        }
    }
}

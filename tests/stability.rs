//! The stability check at convergence (`solver.escape.at_convergence`, src/shell/escape.rs)
//! on the Fig. 4 DWCNT scene (4 A spans, 0.5 % steps to 6 %): the lowest curvature of P^-1 H
//! at each equilibrium falls as the tube is compressed, and the first equilibrium that is a
//! saddle is left along its unstable mode. The buckling strain then does not depend on the
//! size of the imperfection, where without the check it does (PERFORMANCE.md: 6.1 % at
//! 0.002 A against 5.5 % at 0.02 A on the 2.5 A mesh). Reference: LAMMPS buckles this tube at
//! 5.5 % (validation/fig4, `make validate`).

mod common;

use std::path::Path;

use cntqc::potential::Cutoff;
use cntqc::scene::run::{run_scene, SceneResult};
use cntqc::scene::{LoadingSpec, Scene};
use cntqc::shell::escape::EscapeOptions;

fn run(amplitude_a: f64, check: bool) -> SceneResult {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/dwcnt_compression.json");
    let mut s = Scene::load(&path).unwrap();
    s.loading = LoadingSpec::Compression {
        max_strain: 0.06,
        steps: 12,
    };
    s.imperfection.as_mut().unwrap().amplitude_a = amplitude_a;
    s.solver.escape = check.then(|| EscapeOptions {
        at_convergence: true,
        max_searches: 4,
        ..EscapeOptions::default()
    });
    run_scene(
        &s,
        Path::new("test"),
        &common::rebo(Cutoff::MtbG2),
        &mut |_| {},
    )
    .unwrap()
}

/// Load of the first step that left a saddle, and the phase of every step.
fn first_escape(r: &SceneResult) -> Option<f64> {
    r.run.records.iter().find(|s| s.escapes > 0).map(|s| s.load)
}

#[test]
fn with_the_check_the_buckling_strain_does_not_depend_on_the_imperfection() {
    let small = run(0.002, true);
    let large = run(0.02, true);
    let plain = run(0.002, false);
    for (a, b) in small.run.records.iter().zip(&large.run.records).skip(1) {
        println!(
            "strain {:.4}: lowest curvature {:.4} / {:.4}, escapes {} / {}, E {:.4} / {:.4} eV",
            a.load,
            a.lowest_curvature,
            b.lowest_curvature,
            a.escapes,
            b.escapes,
            a.energy.total(),
            b.energy.total()
        );
    }
    let (es, el) = (first_escape(&small), first_escape(&large));
    println!("first escape: {es:?} (0.002 A), {el:?} (0.02 A)");
    let es = es.expect("the 0.002 A run leaves a saddle by 6 %");
    assert_eq!(
        Some(es),
        el,
        "the critical step depends on the imperfection"
    );
    // LAMMPS: 5.5 %; the bracket is one step either side.
    assert!((0.05..=0.06).contains(&es), "{es}");
    // Before it the equilibria are stable and soften monotonically.
    let before: Vec<f64> = small
        .run
        .records
        .iter()
        .skip(1)
        .take_while(|s| s.load < es)
        .map(|s| s.lowest_curvature)
        .collect();
    assert!(before.len() >= 8, "{before:?}");
    assert!(before.iter().all(|&t| t > 0.0), "{before:?}");
    assert!(before.windows(2).skip(1).all(|w| w[1] < w[0]), "{before:?}");
    // Both end on the same buckled branch, in phase II or III.
    let (ls, ll) = (
        small.run.records.last().unwrap(),
        large.run.records.last().unwrap(),
    );
    let rel = (ls.energy.total() - ll.energy.total()).abs() / ls.energy.total();
    assert!(rel < 1e-3, "{rel}");
    assert_ne!(small.morphology.last().unwrap().phase.roman(), "I");
    // Without the check the small imperfection is still on the straight branch at 6 %,
    // a saddle: higher in energy.
    let lp = plain.run.records.last().unwrap();
    println!(
        "without the check at {:.4}: E {:.4} eV, phase {}",
        lp.load,
        lp.energy.total(),
        plain.morphology.last().unwrap().phase.roman()
    );
    assert_eq!(plain.morphology.last().unwrap().phase.roman(), "I");
    assert!(lp.energy.total() > ls.energy.total() + 0.1);
    assert!(plain.run.records.iter().all(|s| s.escapes == 0));
}

/// The free relaxation never searches for unstable modes, whatever `solver.escape` says
/// (`Scene::relax_options`): the homogenised vdW energy has no corrugation, so the walls of a
/// free tube slide and turn against each other at no cost, and a search finds those neutral
/// modes with values near zero of either sign and walks along them. On the 6 nm 10-wall
/// piece (6 A spans, 1 A ends, the setting of the 34 nm scene) that telescoped the walls by
/// about 0.7 A and raised every later energy by 2.5 % (make bench-post-piece). With the check
/// asked for, the relaxed state is the one without it, to the last bit.
#[test]
fn the_free_relaxation_does_not_search_for_unstable_modes() {
    use cntqc::shell::loading::relax_free;
    use cntqc::shell::{PreconditionerKind, VdwModel};
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/mwcnt10_piece_compression.json");
    let mut s = Scene::load(&path).unwrap();
    s.mesh.span_a = 6.0;
    s.mesh.end_span_a = Some(1.0);
    s.mesh.end_zone_a = Some(15.0);
    s.vdw.as_mut().unwrap().model = VdwModel::Local;
    s.solver.preconditioner = PreconditionerKind::Shell;
    let (tube, x0) = common::scene_tube(&s);
    let relax = |s: &Scene| {
        let (mut x, mut state) = (x0.clone(), tube.state().unwrap());
        let r = relax_free(&tube, &mut state, &mut x, &s.relax_options()).unwrap();
        (r, x)
    };
    let (plain_report, plain) = relax(&s);
    s.solver.escape = Some(EscapeOptions {
        at_convergence: true,
        ..EscapeOptions::default()
    });
    let (checked_report, checked) = relax(&s);
    let moved = plain
        .iter()
        .zip(&checked)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    println!(
        "relaxation with the check asked for: {} escapes, DOFs {moved:e} A from the plain one",
        checked_report.escapes
    );
    assert_eq!(checked_report.escapes, 0);
    assert_eq!(checked_report.evaluations, plain_report.evaluations);
    assert!(plain
        .iter()
        .zip(&checked)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
}

//! The shell preconditioner and the preconditioned L-BFGS (`src/shell/precond.rs`,
//! `src/shell/plbfgs.rs`): P^-1 is symmetric positive definite on the free DOFs and zero on
//! the held ones, and a preconditioned load path reaches the same equilibria as plain
//! L-BFGS (to 1e-6 relative at 1e-7 eV/A) in fewer evaluations.

mod common;

use cntqc::potential::Cutoff;
use cntqc::scene::run::run_scene;
use cntqc::scene::{LoadingSpec, Scene};
use cntqc::shell::loading::relax_free;
use cntqc::shell::precond::ShellPreconditioner;
use cntqc::shell::{PreconditionerKind, VdwModel};
use common::Rng;
use std::path::Path;

fn scene(model: VdwModel, pc: PreconditionerKind) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/dwcnt_compression.json");
    let mut s = Scene::load(&path).unwrap();
    s.length_a = 30.0;
    s.mesh.span_a = 3.0;
    s.vdw.as_mut().unwrap().model = model;
    s.solver.preconditioner = pc;
    // Tight tolerances for both the relaxed reference and the steps: the energies are
    // relative to each run's own relaxed state.
    s.solver.gradient_rms_tolerance_ev_per_a = 1e-7;
    s.solver.relax_tolerance_ev_per_a = 1e-7;
    s.loading = LoadingSpec::Compression {
        max_strain: 0.01,
        steps: 2,
    };
    s.imperfection = None;
    s
}

#[test]
fn inverse_is_symmetric_positive_definite_and_respects_held_dofs() {
    let (rebo, a0) = common::mtb_g2_material();
    let path = Path::new("test");
    let s = scene(VdwModel::Local, PreconditionerKind::Shell);
    let tube = s.build(rebo, *a0, path).unwrap();
    let (_, refs) = cntqc::scene::run::wall_references(rebo, *a0, &s.walls).unwrap();
    let radii: Vec<f64> = refs.iter().map(|w| w.radius_a).collect();
    let mut x = tube.cylinders(&radii, refs[0].axial_stretch);
    let mut state = tube.state().unwrap();
    relax_free(&tube, &mut state, &mut x, &s.relax_options()).unwrap();
    let n = x.len();
    let fixed: Vec<bool> = (0..n).map(|i| i < 3 * 40 || i % 7 == 0).collect();
    for mask in [None, Some(&fixed[..])] {
        let p = ShellPreconditioner::new(&tube, &x, mask).unwrap();
        let mut rng = Rng::new(3);
        let vec = |rng: &mut Rng| -> Vec<f64> {
            (0..n)
                .map(|i| {
                    if mask.is_some_and(|m| m[i]) {
                        0.0
                    } else {
                        rng.sym()
                    }
                })
                .collect()
        };
        for _ in 0..5 {
            let (u, v) = (vec(&mut rng), vec(&mut rng));
            let (pu, pv) = (p.apply(&u), p.apply(&v));
            let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
            let (uv, vu) = (dot(&u, &pv), dot(&v, &pu));
            assert!(
                (uv - vu).abs() < 1e-9 * uv.abs().max(dot(&u, &pu)),
                "{uv} vs {vu}"
            );
            assert!(dot(&u, &pu) > 0.0);
            if let Some(m) = mask {
                assert!(pu.iter().zip(m).all(|(z, &f)| !f || *z == 0.0));
            }
        }
    }
}

#[test]
fn preconditioned_path_matches_plain_lbfgs_with_fewer_evaluations() {
    let rebo = common::rebo(Cutoff::MtbG2);
    let path = Path::new("test");
    let plain = run_scene(
        &scene(VdwModel::Exact, PreconditionerKind::None),
        path,
        &rebo,
        &mut |_| {},
    )
    .unwrap();
    let pre = run_scene(
        &scene(VdwModel::Exact, PreconditionerKind::Shell),
        path,
        &rebo,
        &mut |_| {},
    )
    .unwrap();
    let evals = |r: &cntqc::scene::run::SceneResult| -> usize {
        r.run.records.iter().map(|s| s.evaluations).sum::<usize>() + r.relax.evaluations
    };
    for (a, b) in plain.run.records.iter().zip(&pre.run.records).skip(1) {
        let rel = (a.energy.total() - b.energy.total()).abs() / a.energy.total().abs();
        println!(
            "strain {:.4}: plain {:.8} eV ({} evaluations), preconditioned {:.8} eV ({}), rel {rel:.1e}",
            a.load,
            a.energy.total(),
            a.evaluations,
            b.energy.total(),
            b.evaluations
        );
        assert!(rel < 1e-6, "{rel}");
    }
    println!(
        "free relaxation: plain {} evaluations, preconditioned {}; total {} vs {}",
        plain.relax.evaluations,
        pre.relax.evaluations,
        evals(&plain),
        evals(&pre)
    );
    // Measured 76 against 162 (the first clamped step rebuilds P and takes the most).
    assert!(evals(&pre) * 4 < evals(&plain) * 3);
}

//! Cost of the shell solver's unit of work on the 6 nm (5,5)/(10,10) DWCNT of
//! `scenes/dwcnt_compression.json` on 2.5 A spans (exact vdW, 2 x 2 points): one energy + gradient
//! evaluation of the whole tube at rest (warm shifts and pair lists), one right after a
//! 0.25 % strain increment (every point re-relaxes its shift), and the vdW part alone. The
//! intra-wall and vdW numbers come from the same run, side by side.
//!
//! Run with `make bench` (or `cargo bench --no-default-features --bench tube`).

use cntqc::material::sheet::relaxed_bond_length;
use cntqc::potential::{default_rebo_path, Rebo};
use cntqc::scene::run::WallReference;
use cntqc::scene::Scene;
use cntqc::shell::loading::relax_free;
use cntqc::shell::precond::ShellPreconditioner;
use cntqc::shell::{Tube, TubeState, VdwModel};
use divan::{black_box, Bencher};
use std::path::Path;

fn main() {
    divan::main();
}

fn relaxed(vdw: bool) -> (Tube, TubeState, Vec<f64>) {
    relaxed_with(vdw, None)
}

/// The DWCNT scene relaxed, vdW on or off, with its vdW model replaced if given.
fn relaxed_with(vdw: bool, model: Option<VdwModel>) -> (Tube, TubeState, Vec<f64>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/dwcnt_compression.json");
    let mut scene = Scene::load(&path).unwrap();
    // The mesh these numbers have always been measured on (main's scene before the local
    // model): 2.5 A spans, exact vdW with 2 x 2 points per span, unless `model` says otherwise.
    scene.mesh.span_a = 2.5;
    if let Some(v) = scene.vdw.as_mut() {
        v.model = model.unwrap_or(VdwModel::Exact);
        v.quadrature = [2, 2];
    }
    if !vdw {
        scene.vdw = None;
    }
    let (tube, refs) = built(&scene, &path);
    let radii: Vec<f64> = refs.iter().map(|w| w.radius_a).collect();
    let mut x = tube.cylinders(&radii, refs[0].axial_stretch);
    let mut state = tube.state().unwrap();
    relax_free(&tube, &mut state, &mut x, &scene.relax_options()).unwrap();
    (tube, state, x)
}

/// The tube of `scene` and its walls' exact-tube references.
fn built(scene: &Scene, path: &Path) -> (Tube, Vec<WallReference>) {
    let rebo = Rebo::load(&default_rebo_path().unwrap(), scene.potential.cutoff.into()).unwrap();
    let a0 = relaxed_bond_length(&rebo).unwrap();
    let tube = scene.build(&rebo, a0, path).unwrap();
    let (_, refs) = cntqc::scene::run::wall_references(&rebo, a0, &scene.walls).unwrap();
    (tube, refs)
}

/// One energy + gradient evaluation of `tube` at `x` per iteration, warm `state`.
fn bench_evaluation(b: Bencher, tube: &Tube, mut state: TubeState, x: &[f64]) {
    let mut g = vec![0.0; x.len()];
    b.bench_local(|| {
        tube.energy_gradient(black_box(x), &mut state, &mut g)
            .unwrap()
    });
}

#[divan::bench(args = [false, true])]
fn energy_gradient_at_rest(b: Bencher, vdw: bool) {
    let (tube, state, x) = relaxed(vdw);
    bench_evaluation(b, &tube, state, &x);
}

#[divan::bench(args = [false, true])]
fn energy_gradient_after_increment(b: Bencher, vdw: bool) {
    // Alternate between the rest state and 0.25 % axial compression (affine): every
    // quadrature point's shift has to be re-relaxed at each evaluation.
    let (tube, mut state, x) = relaxed(vdw);
    let mut y = x.clone();
    for z in y.iter_mut().skip(2).step_by(3) {
        *z *= 1.0 - 0.0025;
    }
    let mut g = vec![0.0; x.len()];
    let mut flip = false;
    b.bench_local(|| {
        flip = !flip;
        let s = if flip { &y } else { &x };
        tube.energy_gradient(black_box(s), &mut state, &mut g)
            .unwrap()
    });
}

/// One evaluation at rest with each vdW model (the intra-wall part is the same).
#[divan::bench(args = ["exact", "local"])]
fn energy_gradient_at_rest_by_vdw_model(b: Bencher, model: &str) {
    let m = if model == "local" {
        VdwModel::Local
    } else {
        VdwModel::Exact
    };
    let (tube, state, x) = relaxed_with(true, Some(m));
    bench_evaluation(b, &tube, state, &x);
}

/// Assembling and factoring the shell preconditioner (done once per load step), and one
/// application P^-1 g (once or twice per L-BFGS iteration).
#[divan::bench]
fn preconditioner_build(b: Bencher) {
    let (tube, _, x) = relaxed(true);
    b.bench_local(|| ShellPreconditioner::new(&tube, black_box(&x), None).unwrap());
}

#[divan::bench]
fn preconditioner_apply(b: Bencher) {
    let (tube, _, x) = relaxed(true);
    let p = ShellPreconditioner::new(&tube, &x, None).unwrap();
    let g: Vec<f64> = (0..x.len()).map(|i| (i as f64).sin()).collect();
    b.bench_local(|| p.apply(black_box(&g)));
}

/// What a scene does not need, and what skipping it saves (issue 11). A four-wall tube
/// (5,5)..(20,20), 3 nm, exact vdW, all pairs: walls 0 and 3 are 10.2 A apart, beyond the
/// 10 A cutoff, so `Tube::new` does not assemble that pair. `far_pair_if_assembled` is what
/// one evaluation of it would cost (its pair list comes out empty, but the points of both
/// walls are still mapped and binned every time); `four_walls_as_assembled` is the whole tube
/// as it runs, the far pair costing nothing.
fn four_walls() -> (Scene, Tube, Vec<f64>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/dwcnt_compression.json");
    let mut scene = Scene::load(&path).unwrap();
    scene.walls = vec![[5, 5], [10, 10], [15, 15], [20, 20]];
    scene.length_a = 30.0;
    scene.mesh.span_a = 2.5;
    if let Some(v) = scene.vdw.as_mut() {
        v.model = VdwModel::Exact;
        v.pairs = cntqc::shell::WallPairs::All;
    }
    let (tube, refs) = built(&scene, &path);
    let x = cntqc::scene::run::reference_cylinders(&tube, &refs);
    (scene, tube, x)
}

#[divan::bench]
fn four_walls_as_assembled(b: Bencher) {
    let (_, tube, x) = four_walls();
    assert_eq!(
        tube.vdw_pairs().len(),
        5,
        "the far pair (0, 3) is not assembled"
    );
    let state = tube.state().unwrap();
    bench_evaluation(b, &tube, state, &x);
}

#[divan::bench]
fn far_pair_if_assembled(b: Bencher) {
    let (scene, tube, x) = four_walls();
    let v = scene.vdw.as_ref().unwrap();
    let law = scene.lennard_jones().unwrap().unwrap();
    let mut pair = cntqc::shell::VdwPair::new(law, v.skin_a)
        .unwrap()
        .with_quadrature(v.quadrature);
    let (wa, wb) = (&tube.walls()[0], &tube.walls()[3]);
    let (da, db) = (tube.wall_dofs(0, &x), tube.wall_dofs(3, &x));
    let (mut ga, mut gb) = (vec![0.0; da.len()], vec![0.0; db.len()]);
    b.bench_local(|| {
        pair.energy_gradient_into(wa, black_box(&da), wb, &db, &mut ga, &mut gb)
            .unwrap()
    });
}

/// A load-step attempt used to start from a copy of the whole state (pair lists included);
/// it now keeps a snapshot of what a failed attempt must not leave behind (shifts, bridges,
/// the preconditioner handle). Both on the relaxed DWCNT bench tube.
#[divan::bench(args = ["state_clone", "snapshot"])]
fn load_step_attempt_copy(b: Bencher, what: &str) {
    let (_, state, _) = relaxed(true);
    b.bench_local(|| {
        if what == "snapshot" {
            drop(black_box(state.snapshot()));
        } else {
            drop(black_box(state.clone()));
        }
    });
}

//! What an output a scene does not ask for would cost (issue 11: outputs only when asked):
//! one VTU morphology of the relaxed 6 nm DWCNT bench tube (`benches/tube.rs`'s state, 2.5 A
//! spans), sampled and written as `cntqc run` writes one per recorded step when
//! `output.vtu_every` > 0. With `vtu_every: 0` none is sampled or written.
//!
//! Needs the `tables` feature: `cargo bench --bench output` (part of `make bench`).

use cntqc::material::sheet::relaxed_bond_length;
use cntqc::output::vtu;
use cntqc::potential::{default_rebo_path, Rebo};
use cntqc::scene::Scene;
use cntqc::shell::loading::relax_free;
use divan::{black_box, Bencher};
use std::path::Path;

fn main() {
    divan::main();
}

#[divan::bench(args = [1, 2])]
fn vtu_of_one_step(b: Bencher, samples_per_span: usize) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/dwcnt_compression.json");
    let mut scene = Scene::load(&path).unwrap();
    scene.mesh.span_a = 2.5;
    let rebo = Rebo::load(&default_rebo_path().unwrap(), scene.potential.cutoff.into()).unwrap();
    let a0 = relaxed_bond_length(&rebo).unwrap();
    let tube = scene.build(&rebo, a0, &path).unwrap();
    let (_, refs) = cntqc::scene::run::wall_references(&rebo, a0, &scene.walls).unwrap();
    let mut x = cntqc::scene::run::reference_cylinders(&tube, &refs);
    let mut state = tube.state().unwrap();
    relax_free(&tube, &mut state, &mut x, &scene.relax_options()).unwrap();
    let dir = std::env::temp_dir().join(format!("cntqc-bench-vtu-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("step.vtu");
    b.bench_local(|| {
        let s = vtu::Snapshot::of(&tube, black_box(&x), samples_per_span).unwrap();
        vtu::write_vtu(&file, &s).unwrap();
    });
    let _ = std::fs::remove_dir_all(&dir);
}

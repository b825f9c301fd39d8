//! Cost of one energy + gradient evaluation of a B-spline wall (the unit of work of every
//! L-BFGS iteration), warm-started shifts as in a quasi-static solve.
//!
//! Meshes: a (10,10) wall 34 A long (open ends) with 16 columns around and 12 spans along,
//! at 2x2 and 4x4 Gauss points per span, and the same at 32 x 24 spans. Divan reports the
//! time per evaluation; divide by the quadrature-point count printed in the bench name for
//! the cost per point.
//!
//! Run with `make bench` (or `cargo bench --no-default-features --bench shell`).

use cntqc::lattice::{Chirality, ReferenceLattice};
use cntqc::material::ShiftGuess;
use cntqc::material::{sheet::relaxed_bond_length, EnergyDensity};
use cntqc::potential::{default_rebo_path, Cutoff, Rebo};
use cntqc::shell::{
    compute_wall_energy, compute_wall_energy_gradient_into, AxialEnds, Wall, WallMesh,
};
use divan::{black_box, Bencher};

fn main() {
    divan::main();
}

fn wall(columns: usize, spans: usize, order: usize) -> Wall {
    let path = default_rebo_path().unwrap_or_else(|e| panic!("{e}"));
    let rebo = Rebo::load(&path, Cutoff::MtbG2).unwrap();
    let a0 = relaxed_bond_length(&rebo).unwrap();
    let ed = EnergyDensity::new(rebo, ReferenceLattice::new(a0, Chirality::new(10, 10)));
    Wall::new(
        ed,
        WallMesh {
            columns,
            axial_spans: spans,
            ends: AxialEnds::Open,
            length_a: 34.0,
            quadrature: [order, order],
            grading: None,
        },
    )
    .unwrap()
}

/// A slightly perturbed tube with relaxed warm-start shifts.
fn state(w: &Wall) -> (Vec<f64>, Vec<ShiftGuess>) {
    let r0 = w.density().lattice.circumference() / (2.0 * std::f64::consts::PI);
    let mut x = w.cylinder(r0, 1.0);
    for (i, v) in x.iter_mut().enumerate() {
        *v += 0.01 * ((i as f64 * 0.7).sin());
    }
    let mut eta = w.initial_shifts();
    compute_wall_energy(w, &x, &mut eta).unwrap();
    (x, eta)
}

// (columns, axial spans, Gauss order): 16x12x(2x2) = 768 points, 16x12x(4x4) = 3072,
// 32x24x(2x2) = 3072.
const MESHES: [(usize, usize, usize); 3] = [(16, 12, 2), (16, 12, 4), (32, 24, 2)];

#[divan::bench(args = MESHES)]
fn energy_and_gradient(b: Bencher, mesh: (usize, usize, usize)) {
    let w = wall(mesh.0, mesh.1, mesh.2);
    let (x, mut eta) = state(&w);
    let mut g = vec![0.0; w.dof_count()];
    b.bench_local(|| {
        g.iter_mut().for_each(|v| *v = 0.0);
        compute_wall_energy_gradient_into(&w, black_box(&x), &mut eta, &mut g).unwrap()
    });
}

#[divan::bench(args = MESHES)]
fn energy_and_gradient_after_small_step(b: Bencher, mesh: (usize, usize, usize)) {
    // Alternate between two nearby states: each point's warm start needs a Newton step.
    let w = wall(mesh.0, mesh.1, mesh.2);
    let (x, mut eta) = state(&w);
    let x2: Vec<f64> = x.iter().map(|v| v * (1.0 + 1e-4)).collect();
    let mut g = vec![0.0; w.dof_count()];
    let mut flip = false;
    b.bench_local(|| {
        flip = !flip;
        let xs = if flip { &x2 } else { &x };
        g.iter_mut().for_each(|v| *v = 0.0);
        compute_wall_energy_gradient_into(&w, black_box(xs), &mut eta, &mut g).unwrap()
    });
}

#[divan::bench(args = MESHES)]
fn energy_only(b: Bencher, mesh: (usize, usize, usize)) {
    let w = wall(mesh.0, mesh.1, mesh.2);
    let (x, mut eta) = state(&w);
    b.bench_local(|| compute_wall_energy(&w, black_box(&x), &mut eta).unwrap());
}

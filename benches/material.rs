//! Cost of the constitutive core: one W(C, K) evaluation with S and M, warm-started inner
//! relaxation (the shift is already relaxed from the previous evaluation at a nearby state,
//! as in a quasi-static solve), a cold relaxation, and the tangent.
//!
//! Run with `make bench`.

use cntqc::lattice::{Chirality, ReferenceLattice};
use cntqc::material::{sheet::relaxed_bond_length, EnergyDensity};
use cntqc::math::{Sym2, Vec2};
use cntqc::potential::{default_rebo_path, Cutoff, Rebo};
use divan::{black_box, Bencher};

fn main() {
    divan::main();
}

fn density() -> EnergyDensity {
    let path = default_rebo_path().unwrap_or_else(|e| panic!("{e}"));
    let rebo = Rebo::load(&path, Cutoff::MtbG2).unwrap();
    let a0 = relaxed_bond_length(&rebo).unwrap();
    EnergyDensity::new(rebo, ReferenceLattice::new(a0, Chirality::new(10, 10)))
}

/// A (10,10)-like wall state: stretched, sheared, curved around the circumference.
fn state() -> (Sym2, Sym2) {
    (
        Sym2::new(1.012, 0.995, 0.004),
        Sym2::new(0.147, 0.002, 0.001),
    )
}

#[divan::bench]
fn w_s_m_warm_started(b: Bencher) {
    let ed = density();
    let (c, k) = state();
    let mut eta = Vec2::zeros();
    ed.evaluate(c, k, &mut eta).unwrap();
    b.bench_local(|| ed.evaluate(black_box(c), black_box(k), &mut eta).unwrap());
}

#[divan::bench]
fn w_s_m_warm_started_after_small_step(b: Bencher) {
    // Alternate between two nearby states: the warm start needs one Newton step each time.
    let ed = density();
    let (c, k) = state();
    let c2 = Sym2::new(c.xx + 1e-4, c.yy, c.xy);
    let mut eta = Vec2::zeros();
    ed.evaluate(c, k, &mut eta).unwrap();
    let mut flip = false;
    b.bench_local(|| {
        flip = !flip;
        let cc = if flip { c2 } else { c };
        ed.evaluate(black_box(cc), black_box(k), &mut eta).unwrap()
    });
}

#[divan::bench]
fn w_s_m_cold_relaxation(b: Bencher) {
    let ed = density();
    let (c, k) = state();
    b.bench_local(|| {
        let mut eta = Vec2::zeros();
        ed.evaluate(black_box(c), black_box(k), &mut eta).unwrap()
    });
}

#[divan::bench]
fn energy_only_fixed_shift(b: Bencher) {
    let ed = density();
    let (c, k) = state();
    b.bench_local(|| {
        ed.w_at(black_box(c.as_array()), black_box(k.as_array()), [0.0, 0.0])
            .unwrap()
    });
}

#[divan::bench]
fn tangent(b: Bencher) {
    let ed = density();
    let (c, k) = state();
    let mut eta = Vec2::zeros();
    ed.evaluate(c, k, &mut eta).unwrap();
    b.bench_local(|| ed.tangent(black_box(c), black_box(k), eta).unwrap());
}

//! Inter-wall vdW: the tapered Lennard-Jones law, the two-wall energy gradient against
//! central differences, coaxial large-radius cylinders against the flat-sheet closed form,
//! and the pair-list skin logic (run with `--nocapture` to see the numbers).

mod common;

use cntqc::lattice::{Chirality, ReferenceLattice};
use cntqc::material::EnergyDensity;
use cntqc::potential::{Cutoff, Rebo};
use cntqc::shell::vdw::{GIRIFALCO_C12, GIRIFALCO_C6};
use cntqc::shell::{AxialEnds, LennardJones, VdwError, VdwPair, Wall, WallMesh};
use common::{rebo, relative_deviation, Rng};
use std::f64::consts::PI;
use std::sync::OnceLock;

/// The vdW path uses only the lattice; a0 = 1.42 A so rho = 2 / s_0 as in PHYSICS.md.
const A0: f64 = 1.42;

fn material() -> &'static Rebo {
    static M: OnceLock<Rebo> = OnceLock::new();
    M.get_or_init(|| rebo(Cutoff::MtbG2))
}

fn wall(chirality: (u32, u32), columns: usize, spans: usize, length: f64, q: usize) -> Wall {
    wall_ends(chirality, columns, spans, length, q, AxialEnds::Open)
}

fn wall_ends(
    chirality: (u32, u32),
    columns: usize,
    spans: usize,
    length: f64,
    q: usize,
    ends: AxialEnds,
) -> Wall {
    let lattice = ReferenceLattice::new(A0, Chirality::new(chirality.0, chirality.1));
    let mesh = WallMesh {
        columns,
        axial_spans: spans,
        ends,
        length_a: length,
        quadrature: [q, q],
        grading: None,
    };
    Wall::new(EnergyDensity::new(material().clone(), lattice), mesh).unwrap()
}

fn radius(w: &Wall) -> f64 {
    w.density().lattice.circumference() / (2.0 * PI)
}

/// Cylinder DOFs of radius r, control points shifted by dz along the axis.
fn cylinder(w: &Wall, r: f64, dz: f64) -> Vec<f64> {
    let mut x = w.cylinder(r, 1.0);
    for c in x[..3 * w.control_points()].chunks_mut(3) {
        c[2] += dz;
    }
    x
}

#[test]
fn lennard_jones_taper_value_derivative_and_continuity() {
    let lj = LennardJones::default();
    assert_eq!((lj.c6, lj.c12), (GIRIFALCO_C6, GIRIFALCO_C12));
    // eta form reproduces Girifalco's C12 to 0.2 %.
    let eta = LennardJones::from_eta(15.2, 8.0, 10.0).unwrap();
    assert!((eta.c12 / GIRIFALCO_C12 - 1.0).abs() < 2e-3, "{}", eta.c12);
    // Derivative against central differences, inside, in and beyond the taper.
    let h = 1e-6;
    for i in 0..200 {
        let r = 2.8 + 7.5 * i as f64 / 199.0;
        let (_, dv) = lj.eval(r);
        let fd = (lj.eval(r + h).0 - lj.eval(r - h).0) / (2.0 * h);
        assert!(
            (dv - fd).abs() < 1e-7 * (1.0 + dv.abs()),
            "r {r}: {dv} vs {fd}"
        );
        // The squared-distance form used in the pair loops.
        let (v2, dvr) = lj.eval_sq(r * r);
        assert!((v2 - lj.eval(r).0).abs() < 1e-15 && (dvr * r - dv).abs() < 1e-13);
        // And the switch's own derivative.
        let (_, ds) = lj.switch(r);
        let fds = (lj.switch(r + h).0 - lj.switch(r - h).0) / (2.0 * h);
        assert!((ds - fds).abs() < 1e-7, "r {r}: {ds} vs {fds}");
    }
    // C0, C1 and C2 at r_on and r_cut (second derivative by differences of dV).
    for r in [lj.r_on, lj.r_cut] {
        let e = 1e-9;
        let (lo, hi) = (lj.eval(r - e), lj.eval(r + e));
        assert!((lo.0 - hi.0).abs() < 1e-12, "V jumps at {r}");
        assert!((lo.1 - hi.1).abs() < 1e-11, "V' jumps at {r}");
        let d2 = |x: f64| (lj.eval(x + 1e-5).1 - lj.eval(x - 1e-5).1) / 2e-5;
        assert!(
            (d2(r - 1e-4) - d2(r + 1e-4)).abs() < 1e-6,
            "V'' jumps at {r}"
        );
    }
    assert_eq!(lj.eval(lj.r_on), lj.bare(lj.r_on));
    assert_eq!(lj.eval(lj.r_cut), (0.0, 0.0));
    assert_eq!(lj.eval(12.0), (0.0, 0.0));
    assert_eq!(lj.eval(5.0), lj.bare(5.0));
    // Minimum of the bare law at (2 C12 / C6)^(1/6) = 3.8 A, depth C6^2 / (4 C12).
    let rm = lj.r_min();
    assert!((rm - (2.0 * GIRIFALCO_C12 / GIRIFALCO_C6).powf(1.0 / 6.0)).abs() < 1e-14);
    assert!(lj.bare(rm).1.abs() < 1e-14, "{}", lj.bare(rm).1);
    let depth = GIRIFALCO_C6 * GIRIFALCO_C6 / (4.0 * GIRIFALCO_C12);
    assert!((lj.bare(rm).0 + depth).abs() < 1e-15);
    assert!(lj.bare(rm - 1e-3).0 > lj.bare(rm).0 && lj.bare(rm + 1e-3).0 > lj.bare(rm).0);
}

#[test]
fn lennard_jones_parameters_are_validated() {
    assert!(matches!(
        LennardJones::new(-1.0, 24.1e3, 8.0, 10.0),
        Err(VdwError::NonPositive { name: "c6", .. })
    ));
    assert!(matches!(
        LennardJones::new(15.2, 0.0, 8.0, 10.0),
        Err(VdwError::NonPositive { name: "c12", .. })
    ));
    assert!(matches!(
        LennardJones::new(15.2, 24.1e3, f64::NAN, 10.0),
        Err(VdwError::NonPositive { name: "r_on", .. })
    ));
    assert!(matches!(
        LennardJones::new(15.2, 24.1e3, 10.0, 10.0),
        Err(VdwError::TaperOrder { .. })
    ));
    assert!(matches!(
        VdwPair::new(LennardJones::default(), 0.0),
        Err(VdwError::NonPositive { name: "skin", .. })
    ));
}

#[test]
fn two_wall_gradient_matches_central_differences() {
    // (5,5) in (10,10), 12 A long, the outer one shifted axially, both perturbed; open walls,
    // and periodic ones (the period vector T is a DOF; no images are searched).
    for ends in [AxialEnds::Open, AxialEnds::Periodic] {
        gradient_check(ends);
    }
}

fn gradient_check(ends: AxialEnds) {
    let a = wall_ends((5, 5), 8, 4, 12.0, 2, ends);
    let b = wall_ends((10, 10), 12, 4, 12.0, 2, ends);
    let mut rng = Rng::new(7);
    let mut xa = cylinder(&a, radius(&a), 0.0);
    let mut xb = cylinder(&b, radius(&b), 1.3);
    for v in xa.iter_mut().chain(xb.iter_mut()) {
        *v += 0.1 * rng.sym();
    }
    let mut vdw = VdwPair::new(LennardJones::default(), 1.0).unwrap();
    // The buffers are added into: start from ones and subtract.
    let mut ga = vec![1.0; a.dof_count()];
    let mut gb = vec![1.0; b.dof_count()];
    let e = vdw
        .energy_gradient_into(&a, &xa, &b, &xb, &mut ga, &mut gb)
        .unwrap();
    ga.iter_mut().chain(gb.iter_mut()).for_each(|g| *g -= 1.0);
    assert!((e - vdw.energy(&a, &xa, &b, &xb).unwrap()).abs() < 1e-12 * e.abs());
    assert!(e < 0.0, "{e}");
    let h = 1e-5;
    let fd = |which: usize, i: usize, vdw: &mut VdwPair| {
        let eval = |d: f64, vdw: &mut VdwPair| {
            let (mut pa, mut pb) = (xa.clone(), xb.clone());
            if which == 0 {
                pa[i] += d;
            } else {
                pb[i] += d;
            }
            vdw.energy(&a, &pa, &b, &pb).unwrap()
        };
        let ep = eval(h, vdw);
        let em = eval(-h, vdw);
        (ep - em) / (2.0 * h)
    };
    let fa: Vec<f64> = (0..xa.len()).map(|i| fd(0, i, &mut vdw)).collect();
    let fb: Vec<f64> = (0..xb.len()).map(|i| fd(1, i, &mut vdw)).collect();
    let (da, db) = (relative_deviation(&fa, &ga), relative_deviation(&fb, &gb));
    println!(
        "{ends:?} walls, vdW gradient vs FD: E = {e:.6e} eV, {} pairs, rel dev A {da:.2e}, B {db:.2e}",
        vdw.pairs()
    );
    assert!(da < 1e-6 && db < 1e-6, "{da:e} {db:e}");
    // Newton's third law: the total force vanishes (translation invariance).
    for d in 0..3 {
        let s: f64 = ga[..3 * a.control_points()]
            .iter()
            .chain(&gb[..3 * b.control_points()])
            .skip(d)
            .step_by(3)
            .sum();
        assert!(s.abs() < 1e-10, "net force {d}: {s}");
    }
}

/// 2 pi rho^2 int_h^inf r V_s(r) dr: the flat-sheet energy per area with the tapered law.
fn flat_sheet_tapered(lj: &LennardJones, rho: f64, h: f64) -> f64 {
    // Composite Simpson on [h, r_cut] (V_s = 0 beyond), fine enough for 1e-10.
    let n = 20000;
    let dr = (lj.r_cut - h) / n as f64;
    let f = |r: f64| r * lj.eval(r).0;
    let mut s = f(h) + f(lj.r_cut);
    for i in 1..n {
        s += f(h + i as f64 * dr) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    2.0 * PI * rho * rho * s * dr / 3.0
}

fn flat_sheet_bare(lj: &LennardJones, rho: f64, h: f64) -> f64 {
    2.0 * PI * rho * rho * (lj.c12 / (10.0 * h.powi(10)) - lj.c6 / (4.0 * h.powi(4)))
}

/// Exact energy per inner area of a circle of radius r_in (density rho) facing a cylinder of
/// radius r_out whose reference circumference is 2 pi r_nat (density rho per reference area):
/// rho^2 r_nat int dphi int dz V_s(sqrt(r_in^2 + r_out^2 - 2 r_in r_out cos phi + z^2)),
/// by composite Simpson over the quarter phi, z >= 0 inside the cutoff.
fn coaxial_exact(lj: &LennardJones, rho: f64, r_in: f64, r_out: f64, r_nat: f64) -> f64 {
    let h = r_out - r_in;
    let phi_max = (1.0 - (lj.r_cut * lj.r_cut - h * h) / (2.0 * r_in * r_out)).acos();
    let n = 1200;
    let simpson = |i: usize| match i {
        0 => 1.0,
        i if i == n => 1.0,
        i if i % 2 == 1 => 4.0,
        _ => 2.0,
    };
    let (dphi, dz) = (phi_max / n as f64, lj.r_cut / n as f64);
    let mut s = 0.0;
    for i in 0..=n {
        let c = 1.0 - (i as f64 * dphi).cos();
        let d2 = h * h + 2.0 * r_in * r_out * c;
        let mut row = 0.0;
        for k in 0..=n {
            let z = k as f64 * dz;
            row += simpson(k) * lj.eval((d2 + z * z).sqrt()).0;
        }
        s += simpson(i) * row;
    }
    4.0 * rho * rho * r_nat * s * dphi * dz / 9.0
}

#[test]
fn coaxial_large_cylinders_approach_the_flat_sheet() {
    let lj = LennardJones::default();
    let rho = 1.0 / ReferenceLattice::new(A0, Chirality::new(1, 1)).area_per_atom();
    // PHYSICS.md reference: -0.01534 eV/A^2 at 3.4148 A (bare law).
    let b0 = flat_sheet_bare(&lj, rho, 3.4148);
    assert!((b0 + 0.01534).abs() < 2e-5, "{b0}");
    println!(
        "flat sheet at 3.4148 A: bare {b0:.6} eV/A^2, tapered (r_on {}, r_cut {}) {:.6}",
        lj.r_on,
        lj.r_cut,
        flat_sheet_tapered(&lj, rho, 3.4148)
    );
    // Inner (40,40), 10 A long at its natural radius; the outer (45,45) at r_in + h (so
    // stretched or compressed around) overhangs it by r_cut + 2 A at both ends, so every
    // inner point sees a complete outer wall. Per inner area the energy is the coaxial
    // integral above; mapping s = sqrt(r_in r_out) phi, it is r_nat / sqrt(r_in r_out) times
    // the flat-sheet value up to the curvature term (1 - cos phi = phi^2 / 2 (1 - phi^2 / 12)),
    // of relative size ~ r_cut^2 / (12 r_in r_out) ~ 1e-3 here.
    let over = lj.r_cut + 2.0;
    let len = 10.0;
    let (mut dev_exact, mut dev_flat) = (0.0f64, 0.0f64);
    for (columns, spans, q) in [(64, 4, 2), (96, 6, 3), (128, 8, 4)] {
        let a = wall((40, 40), columns, spans, len, q);
        let ob = ((len + 2.0 * over) / len * spans as f64).round() as usize;
        let b = wall((45, 45), columns + columns / 8, ob, len + 2.0 * over, q);
        let mut vdw = VdwPair::new(lj, 1.0).unwrap();
        println!("n1 {columns} x {spans} spans, {q} x {q} points:");
        (dev_exact, dev_flat) = (0.0, 0.0);
        for h in [3.2, 3.4, 3.6, 4.0] {
            let (r_in, r_nat) = (radius(&a), radius(&b));
            let r_out = r_in + h;
            let xa = cylinder(&a, r_in, 0.0);
            let xb = cylinder(&b, r_out, -over);
            let per_area = vdw.energy(&a, &xa, &b, &xb).unwrap() / a.reference_area();
            let exact = coaxial_exact(&lj, rho, r_in, r_out, r_nat);
            let flat_equiv = per_area * (r_in * r_out).sqrt() / r_nat;
            let flat = flat_sheet_tapered(&lj, rho, h);
            let (de, df) = (per_area / exact - 1.0, flat_equiv / flat - 1.0);
            dev_exact = dev_exact.max(de.abs());
            dev_flat = dev_flat.max(df.abs());
            println!(
                "  h {h}: E/A {per_area:.6} eV/A^2, coaxial integral {exact:.6} ({de:+.1e}); \
                 flat-equivalent {flat_equiv:.6} vs flat sheet {flat:.6} ({df:+.1e})"
            );
        }
    }
    // Finest mesh: discretisation error against the exact coaxial integral, and the flat-sheet
    // closed form (same taper) within the curvature term.
    assert!(dev_exact < 1e-4, "{dev_exact:e}");
    assert!(dev_flat < 2e-3, "{dev_flat:e}");
}

#[test]
fn pair_list_is_reused_within_half_the_skin() {
    let a = wall((5, 5), 8, 4, 12.0, 2);
    let b = wall((10, 10), 12, 4, 12.0, 2);
    let xa = cylinder(&a, radius(&a), 0.0);
    let xb = cylinder(&b, radius(&b), 0.0);
    let skin = 1.0;
    let mut vdw = VdwPair::new(LennardJones::default(), skin).unwrap();
    assert_eq!(vdw.builds(), 0);
    let e0 = vdw.energy(&a, &xa, &b, &xb).unwrap();
    assert_eq!(vdw.builds(), 1);
    let pairs = vdw.pairs();
    let mut ga = vec![0.0; a.dof_count()];
    let mut gb = vec![0.0; b.dof_count()];
    let e1 = vdw
        .energy_gradient_into(&a, &xa, &b, &xb, &mut ga, &mut gb)
        .unwrap();
    assert_eq!((vdw.builds(), vdw.pairs()), (1, pairs));
    assert!((e0 - e1).abs() < 1e-12 * e0.abs());
    // Move the inner wall by 0.45 A (< skin / 2): reused, and the energy agrees with a
    // fresh list.
    let shift = |x: &[f64], d: f64| -> Vec<f64> {
        let mut y = x.to_vec();
        y.chunks_mut(3).for_each(|c| c[0] += d);
        y
    };
    let near = shift(&xa, 0.45);
    let e_reused = vdw.energy(&a, &near, &b, &xb).unwrap();
    assert_eq!(vdw.builds(), 1);
    let mut fresh = VdwPair::new(LennardJones::default(), skin).unwrap();
    let e_fresh = fresh.energy(&a, &near, &b, &xb).unwrap();
    assert!((e_reused - e_fresh).abs() < 1e-12 * e_fresh.abs());
    // Past skin / 2: rebuilt.
    let far = shift(&xa, 0.55);
    vdw.energy(&a, &far, &b, &xb).unwrap();
    assert_eq!(vdw.builds(), 2);
    vdw.energy(&a, &far, &b, &xb).unwrap();
    assert_eq!(vdw.builds(), 2);
    // Moving B also counts.
    vdw.energy(&a, &far, &b, &shift(&xb, -0.6)).unwrap();
    assert_eq!(vdw.builds(), 3);
}

#[test]
#[ignore = "timing; run with --ignored --nocapture"]
fn timing_dwcnt_6nm() {
    // (5,5)/(10,10), 60 A, 768 elements on the inner wall (16 x 48), q x q points.
    for q in [2, 3] {
        let a = wall((5, 5), 16, 48, 60.0, q);
        let b = wall((10, 10), 32, 48, 60.0, q);
        let xa = cylinder(&a, radius(&a), 0.0);
        let xb = cylinder(&b, radius(&b), 0.0);
        let mut vdw = VdwPair::new(LennardJones::default(), 1.0).unwrap();
        let mut ga = vec![0.0; a.dof_count()];
        let mut gb = vec![0.0; b.dof_count()];
        let t = std::time::Instant::now();
        vdw.energy_gradient_into(&a, &xa, &b, &xb, &mut ga, &mut gb)
            .unwrap();
        let build = t.elapsed();
        let n = 20;
        let t = std::time::Instant::now();
        let mut e = 0.0;
        for _ in 0..n {
            e = vdw
                .energy_gradient_into(&a, &xa, &b, &xb, &mut ga, &mut gb)
                .unwrap();
        }
        println!(
            "q {q}: {} + {} points, {} pairs, E = {e:.4} eV: first call (with build) {build:?}, \
             then {:?} per energy+gradient ({} threads)",
            a.points().len(),
            b.points().len(),
            vdw.pairs(),
            t.elapsed() / n,
            rayon::current_num_threads()
        );
    }
}

#[test]
#[ignore = "study; run with --ignored --nocapture"]
fn quadrature_study_dwcnt_6nm() {
    // (5,5)/(10,10), 60 A, open, ideal radii: E per inner reference area against the number
    // of Gauss points per span direction, and against the coaxial integral times the inner
    // area (open ends lose part of it).
    let lj = LennardJones::default();
    for q in 1..=4 {
        let a = wall((5, 5), 16, 48, 60.0, q);
        let b = wall((10, 10), 32, 48, 60.0, q);
        let (ra, rb) = (radius(&a), radius(&b));
        let mut vdw = VdwPair::new(lj, 1.0).unwrap();
        let e = vdw
            .energy(&a, &cylinder(&a, ra, 0.0), &b, &cylinder(&b, rb, 0.0))
            .unwrap();
        let rho = 1.0 / a.density().lattice.area_per_atom();
        println!(
            "q {q}: E = {e:.6} eV, E / A_in = {:.6} eV/A^2 (infinite coaxial {:.6}), {} pairs",
            e / a.reference_area(),
            coaxial_exact(&lj, rho, ra, rb, rb),
            vdw.pairs()
        );
    }
}

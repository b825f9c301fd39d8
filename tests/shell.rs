//! The B-spline wall: geometry of the initial tube, energy gradient against central
//! differences (element and global level, open and periodic walls), the gradient buffer
//! contract, and relaxed single-wall tubes against the exact homogeneous tube with a
//! refinement study (run with `--nocapture` to see the tables); axially graded walls
//! (exact cylinder, gradient, bad gradings).

mod common;

use cntqc::lattice::{Chirality, ReferenceLattice};
use cntqc::material::tube::relax_tube;
use cntqc::material::EnergyDensity;
use cntqc::material::ShiftGuess;
use cntqc::math::Vec3;
use cntqc::potential::Rebo;
use cntqc::shell::wall::NODES;
use cntqc::shell::{
    compute_element_energy, compute_element_energy_gradient_into, compute_wall_energy,
    compute_wall_energy_gradient_into, relax_wall, AxialEnds, AxialGrading, RelaxOptions,
    Termination, Wall, WallMesh,
};
use common::{relative_deviation, Rng};
use std::f64::consts::PI;

fn material() -> &'static (Rebo, f64) {
    common::mtb_g2_material()
}

fn wall(chirality: (u32, u32), mesh: WallMesh) -> Wall {
    let (rebo, a0) = material();
    let lattice = ReferenceLattice::new(*a0, Chirality::new(chirality.0, chirality.1));
    Wall::new(EnergyDensity::new(rebo.clone(), lattice), mesh).unwrap()
}

fn ideal_radius(w: &Wall) -> f64 {
    w.density().lattice.circumference() / (2.0 * PI)
}

/// A tube off equilibrium (stretched, then every DOF displaced randomly by up to `amp` A).
fn perturbed(w: &Wall, amp: f64, seed: u64) -> Vec<f64> {
    let mut rng = Rng::new(seed);
    let mut x = w.cylinder(1.01 * ideal_radius(w), 1.005);
    for v in x.iter_mut() {
        *v += amp * rng.sym();
    }
    x
}

fn mesh(columns: usize, spans: usize, ends: AxialEnds, length: f64, q: [usize; 2]) -> WallMesh {
    WallMesh {
        columns,
        axial_spans: spans,
        ends,
        length_a: length,
        quadrature: q,
        grading: None,
    }
}

#[test]
fn quadrature_weights_sum_to_the_reference_area() {
    for ends in [AxialEnds::Open, AxialEnds::Periodic] {
        let w = wall((6, 4), mesh(7, 5, ends, 23.0, [2, 3]));
        let area: f64 = w.points().iter().map(|q| q.weight).sum();
        assert!((area / w.reference_area() - 1.0).abs() < 1e-14);
        assert_eq!(w.points().len(), 7 * 5 * 6);
    }
}

#[test]
fn the_initial_tube_is_close_to_the_cylinder() {
    // Radius at the knots exactly R, relative deviation between them O(n1^-4); metric and
    // curvature of the roll-up (C = diag(1, lambda^2), K_11 = -1/R in reference units).
    for ends in [AxialEnds::Open, AxialEnds::Periodic] {
        let w = wall((5, 5), mesh(16, 3, ends, 10.0, [4, 2]));
        let r = ideal_radius(&w);
        let x = w.cylinder(r, 1.02);
        for (p, geo) in w
            .positions(&x)
            .unwrap()
            .iter()
            .zip(w.kinematics(&x).unwrap())
        {
            let rho = (p.x * p.x + p.y * p.y).sqrt();
            assert!((rho / r - 1.0).abs() < 1e-4, "{rho} vs {r}");
            assert!((geo.c.xx - 1.0).abs() < 1e-3, "{:?}", geo.c);
            assert!((geo.c.yy - 1.02 * 1.02).abs() < 1e-13 && geo.c.xy.abs() < 1e-13);
            // The curvature of a cubic spline circle is accurate to O(n1^-2).
            assert!((geo.k.xx * r + 1.0).abs() < 1e-2, "{:?}", geo.k);
            assert!(geo.k.yy.abs() < 1e-13 && geo.k.xy.abs() < 1e-13);
            // Outward normal.
            assert!(geo.normal.dot(&Vec3::new(p.x, p.y, 0.0)) > 0.0);
        }
        // At the knots the surface is (P_{i-1} + 4 P_i + P_{i+1}) / 6: on the circle.
        let p = |i: usize| {
            let k = 3 * w.control_index(i % 16, 1);
            Vec3::new(x[k], x[k + 1], 0.0)
        };
        for i in 1..=16 {
            let knot = (p(i - 1) + p(i) * 4.0 + p(i + 1)) / 6.0;
            assert!((knot.norm() / r - 1.0).abs() < 1e-14);
        }
    }
}

#[test]
fn element_gradient_matches_central_differences() {
    let w = wall((5, 5), mesh(8, 4, AxialEnds::Open, 10.0, [3, 3]));
    let x = perturbed(&w, 0.03, 7);
    let h = 1e-5;
    let mut worst = 0.0f64;
    // A boundary element, an interior one, the last one.
    for e in [0, 13, w.elements().len() - 1] {
        let xe = w.gather(e, &x);
        let q = w.points_per_element();
        let mut eta = vec![ShiftGuess::default(); q];
        let mut g = [Vec3::zeros(); NODES];
        compute_element_energy_gradient_into(&w, e, &xe, &mut eta, &mut g).unwrap();
        let mut fd = vec![0.0; 3 * NODES];
        for k in 0..NODES {
            for d in 0..3 {
                let mut xp = xe;
                xp[k][d] += h;
                let ep = compute_element_energy(&w, e, &xp, &mut eta).unwrap();
                let mut xm = xe;
                xm[k][d] -= h;
                let em = compute_element_energy(&w, e, &xm, &mut eta).unwrap();
                fd[3 * k + d] = (ep - em) / (2.0 * h);
            }
        }
        let analytic: Vec<f64> = g.iter().flat_map(|v| [v.x, v.y, v.z]).collect();
        let dev = relative_deviation(&analytic, &fd);
        println!("element {e}: max |dE/dx - FD| / max |dE/dx| = {dev:.2e}");
        worst = worst.max(dev);
    }
    assert!(worst < 1e-6, "{worst:e}");
}

fn global_fd_check(w: &Wall, x: &[f64]) -> f64 {
    let mut eta = w.initial_shifts();
    let mut g = vec![0.0; w.dof_count()];
    compute_wall_energy_gradient_into(w, x, &mut eta, &mut g).unwrap();
    let h = 1e-5;
    let mut fd = vec![0.0; x.len()];
    let mut xs = x.to_vec();
    for i in 0..x.len() {
        xs[i] = x[i] + h;
        let ep = compute_wall_energy(w, &xs, &mut eta).unwrap();
        xs[i] = x[i] - h;
        let em = compute_wall_energy(w, &xs, &mut eta).unwrap();
        xs[i] = x[i];
        fd[i] = (ep - em) / (2.0 * h);
    }
    relative_deviation(&g, &fd)
}

#[test]
fn global_gradient_matches_central_differences() {
    for (ends, chir, seed) in [
        (AxialEnds::Open, (5, 5), 3),
        (AxialEnds::Periodic, (6, 4), 11),
    ] {
        let w = wall(chir, mesh(8, 3, ends, 9.0, [3, 2]));
        let x = perturbed(&w, 0.03, seed);
        let dev = global_fd_check(&w, &x);
        println!(
            "{ends:?} {chir:?} wall, {} DOFs: max |dE/dx - FD| / max |dE/dx| = {dev:.2e}",
            w.dof_count()
        );
        assert!(dev < 1e-6, "{ends:?}: {dev:e}");
    }
}

#[test]
fn periodic_wall_with_one_row_still_has_the_right_gradient() {
    // Every axial function maps to the same row with different wraps: the scatter must add.
    let w = wall((5, 5), mesh(6, 1, AxialEnds::Periodic, 2.5, [2, 2]));
    let x = perturbed(&w, 0.02, 5);
    let dev = global_fd_check(&w, &x);
    assert!(dev < 1e-6, "{dev:e}");
}

#[test]
fn gradient_is_added_into_a_non_zero_buffer() {
    let w = wall((5, 5), mesh(8, 3, AxialEnds::Periodic, 9.0, [2, 2]));
    let x = perturbed(&w, 0.02, 9);
    let mut eta = w.initial_shifts();
    let mut clean = vec![0.0; w.dof_count()];
    let e1 = compute_wall_energy_gradient_into(&w, &x, &mut eta, &mut clean).unwrap();
    let mut rng = Rng::new(21);
    let start: Vec<f64> = (0..w.dof_count()).map(|_| rng.sym()).collect();
    let mut dirty = start.clone();
    let e2 = compute_wall_energy_gradient_into(&w, &x, &mut eta, &mut dirty).unwrap();
    assert_eq!(e1.to_bits(), e2.to_bits());
    for i in 0..dirty.len() {
        assert!((dirty[i] - start[i] - clean[i]).abs() < 1e-14 * (1.0 + clean[i].abs()));
    }
    // The energy-only kernel agrees with the energy of the gradient kernel.
    let e3 = compute_wall_energy(&w, &x, &mut eta).unwrap();
    assert!((e3 - e1).abs() < 1e-12 * e1.abs());
    // Wrong buffer lengths are errors, not panics.
    let mut short = vec![0.0; 3];
    assert!(compute_wall_energy_gradient_into(&w, &x, &mut eta, &mut short).is_err());
    assert!(compute_wall_energy(&w, &x[1..], &mut eta).is_err());
}

/// Mean, min and max distance of the quadrature points from the tube axis (the z line
/// through their weighted centroid).
fn radius_stats(w: &Wall, x: &[f64]) -> (f64, f64, f64) {
    let pos = w.positions(x).unwrap();
    let wsum: f64 = w.points().iter().map(|q| q.weight).sum();
    let centre: Vec3 = pos
        .iter()
        .zip(w.points())
        .map(|(p, q)| p * q.weight)
        .sum::<Vec3>()
        / wsum;
    let mut mean = 0.0;
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for (p, q) in pos.iter().zip(w.points()) {
        let r = ((p.x - centre.x).powi(2) + (p.y - centre.y).powi(2)).sqrt();
        mean += r * q.weight / wsum;
        lo = lo.min(r);
        hi = hi.max(r);
    }
    (mean, lo, hi)
}

struct Row {
    columns: usize,
    energy_error: f64,
    radius_error: f64,
    stretch_error: f64,
    termination: Termination,
    gradient_rms: f64,
}

fn relaxed_periodic_tube(chir: (u32, u32), columns: usize, q: [usize; 2]) -> Row {
    let (rebo, a0) = material();
    let exact = relax_tube(rebo, *a0, Chirality::new(chir.0, chir.1)).unwrap();
    let lattice = ReferenceLattice::new(*a0, Chirality::new(chir.0, chir.1));
    let length = 2.0 * lattice.axial_period();
    let w = wall(chir, mesh(columns, 2, AxialEnds::Periodic, length, q));
    let mut x = w.cylinder(ideal_radius(&w), 1.0);
    let mut eta = w.initial_shifts();
    // Tighter than the default: the mean radius (a stiff breathing mode) needs it at n1 = 64.
    let opts = RelaxOptions {
        gradient_rms_tolerance_ev_per_a: 1e-8,
        ..RelaxOptions::default()
    };
    let t0 = std::time::Instant::now();
    let report = relax_wall(&w, &mut x, &mut eta, None, &opts).unwrap();
    let elapsed = t0.elapsed();
    let (mean, lo, hi) = radius_stats(&w, &x);
    let t = w.period(&x).unwrap();
    println!(
        "  {chir:?} n1 = {columns}: {:?} after {} iterations ({} restarts) / {} evaluations, |g|_rms = {:.1e}, {:.2} s, radius {lo:.6}..{hi:.6}",
        report.termination, report.iterations, report.restarts, report.evaluations, report.gradient_rms_ev_per_a, elapsed.as_secs_f64()
    );
    Row {
        columns,
        energy_error: report.energy_ev / w.atoms() - exact.energy_per_atom_ev,
        radius_error: mean - exact.radius_a,
        stretch_error: t.norm() / length - exact.axial_stretch,
        termination: report.termination,
        gradient_rms: report.gradient_rms_ev_per_a,
    }
}

/// The refinement study of the issue: relaxed periodic (5,5) and (10,10) walls against
/// `relax_tube` (exact for the homogeneous cylinder), n1 = 8 .. 64 columns around, 4 x 2
/// Gauss points per span. The axial direction is exact (periodic with the period T an
/// unknown), so the error is that of the spline circle: O(n1^-4) in energy and radius.
#[test]
fn relaxed_tubes_converge_to_the_exact_tube_at_fourth_order() {
    for chir in [(5, 5), (10, 10)] {
        let rows: Vec<Row> = [8, 16, 32, 64]
            .iter()
            .map(|&n| relaxed_periodic_tube(chir, n, [4, 2]))
            .collect();
        println!(
            "{chir:?}: n1 | energy error (eV/atom) | rate | radius error (A) | rate | axial stretch error"
        );
        for (i, r) in rows.iter().enumerate() {
            let rate = |f: fn(&Row) -> f64| {
                if i == 0 {
                    f64::NAN
                } else {
                    (f(&rows[i - 1]).abs() / f(r).abs()).log2()
                }
            };
            println!(
                "  {:3} | {:+.3e} | {:.2} | {:+.3e} | {:.2} | {:+.3e}",
                r.columns,
                r.energy_error,
                rate(|r| r.energy_error),
                r.radius_error,
                rate(|r| r.radius_error),
                r.stretch_error
            );
            assert_eq!(r.termination, Termination::Converged);
            assert!(r.gradient_rms < 1e-8);
            // Rates only where the coarser error is well above the floor the minimiser
            // reaches on the finest mesh (about 1e-8 here, set by round-off in W): there
            // the sign of a 4e-9 A radius error is noise.
            if i > 0 && f64::abs(rows[i - 1].radius_error) > 1e-7 {
                assert!(
                    rate(|r| r.energy_error) > 3.7,
                    "{chir:?} n1 = {}",
                    r.columns
                );
                assert!(
                    rate(|r| r.radius_error) > 3.7,
                    "{chir:?} n1 = {}",
                    r.columns
                );
            }
            assert!(r.energy_error.abs() < 2e-4 && r.radius_error.abs() < 5e-5);
        }
        let fine = &rows[2];
        assert!(fine.energy_error.abs() < 5e-7 && fine.radius_error.abs() < 2e-7);
        assert!(fine.stretch_error.abs() < 1e-7);
    }
}

/// Quadrature around the circumference at n1 = 16: the rule's error against the
/// discretisation error (4 points is the reference).
#[test]
fn gauss_order_around_the_circumference() {
    let reference = relaxed_periodic_tube((5, 5), 16, [4, 2]);
    println!("(5,5), n1 = 16: Gauss points around | energy - 4-point energy (eV/atom)");
    for q in [2, 3] {
        let r = relaxed_periodic_tube((5, 5), 16, [q, 2]);
        let d = r.energy_error - reference.energy_error;
        println!(
            "  {q} | {d:+.3e}  (discretisation error {:.3e})",
            reference.energy_error
        );
        if q == 3 {
            assert!(d.abs() < 0.1 * reference.energy_error.abs());
        }
    }
}

#[test]
fn relaxation_keeps_fixed_dofs_and_lowers_the_energy() {
    // An open tube with both end rows and their neighbours held (clamped ends).
    let w = wall((5, 5), mesh(8, 4, AxialEnds::Open, 12.0, [2, 2]));
    let mut x = perturbed(&w, 0.01, 17);
    let start = x.clone();
    let rows = w.rows();
    let mut fixed = vec![false; w.dof_count()];
    for j in [0, 1, rows - 2, rows - 1] {
        for i in 0..8 {
            let k = 3 * w.control_index(i, j);
            fixed[k..k + 3].iter_mut().for_each(|f| *f = true);
        }
    }
    let mut eta = w.initial_shifts();
    let e0 = compute_wall_energy(&w, &x, &mut eta).unwrap();
    let report = relax_wall(&w, &mut x, &mut eta, Some(&fixed), &RelaxOptions::default()).unwrap();
    println!("{report:?}");
    assert_eq!(report.termination, Termination::Converged);
    assert!(report.energy_ev < e0);
    for i in 0..x.len() {
        if fixed[i] {
            assert_eq!(x[i].to_bits(), start[i].to_bits());
        }
    }
    let mut wrong = vec![false; 3];
    assert!(relax_wall(
        &w,
        &mut x,
        &mut eta,
        Some(&wrong[..]),
        &RelaxOptions::default()
    )
    .is_err());
    wrong.clear();
}

#[test]
fn energy_is_invariant_under_rigid_motions() {
    let w = wall((6, 4), mesh(8, 3, AxialEnds::Periodic, 9.0, [2, 2]));
    let x = perturbed(&w, 0.03, 13);
    let mut eta = w.initial_shifts();
    let e0 = compute_wall_energy(&w, &x, &mut eta).unwrap();
    let rot = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.1);
    let shift = Vec3::new(1.5, -2.0, 0.7);
    let mut y = x.clone();
    let n = w.control_points();
    for i in 0..n {
        let p = rot * Vec3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]) + shift;
        y[3 * i..3 * i + 3].copy_from_slice(p.as_slice());
    }
    // The period vector rotates but does not translate.
    let t = rot * w.period(&x).unwrap();
    y[3 * n..].copy_from_slice(t.as_slice());
    let e1 = compute_wall_energy(&w, &y, &mut eta).unwrap();
    assert!((e1 - e0).abs() < 1e-11 * e0.abs(), "{e0} vs {e1}");
}

#[test]
fn invalid_meshes_are_errors_that_say_why() {
    let (rebo, a0) = material();
    let ed = || {
        EnergyDensity::new(
            rebo.clone(),
            ReferenceLattice::new(*a0, Chirality::new(5, 5)),
        )
    };
    let bad = [
        mesh(2, 3, AxialEnds::Open, 10.0, [2, 2]),
        mesh(8, 0, AxialEnds::Open, 10.0, [2, 2]),
        mesh(8, 3, AxialEnds::Periodic, -1.0, [2, 2]),
        mesh(8, 3, AxialEnds::Open, 10.0, [17, 2]),
    ];
    let expect = [
        "at least 3",
        "at least one knot span",
        "must be positive",
        "choose 1 to 16",
    ];
    for (m, e) in bad.into_iter().zip(expect) {
        let msg = Wall::new(ed(), m).unwrap_err().to_string();
        assert!(msg.contains(e), "{msg}");
    }
}

#[test]
fn collapsed_or_overstretched_surfaces_are_errors() {
    let w = wall((5, 5), mesh(8, 3, AxialEnds::Open, 9.0, [2, 2]));
    let mut eta = w.initial_shifts();
    let flat = vec![0.0; w.dof_count()];
    let e = compute_wall_energy(&w, &flat, &mut eta).unwrap_err();
    assert!(e.to_string().contains("degenerate surface"), "{e}");
    // Stretched by 60 %: bonds beyond the 2.0 A cutoff, a material (topology) error.
    let x = w.cylinder(1.6 * ideal_radius(&w), 1.6);
    let e = compute_wall_energy(&w, &x, &mut eta).unwrap_err();
    assert!(e.to_string().contains("material failure"), "{e}");
}

/// A graded (16-column, (10,10)) wall: spans of 0.75 A at the edges growing to about 3 A
/// within 6 A of them.
fn graded_wall(length: f64) -> Wall {
    let g = AxialGrading::from_lengths(3.0, 0.75, 6.0);
    let m = WallMesh {
        grading: Some(g),
        ..mesh(16, g.spans(length, 3.0), AxialEnds::Open, length, [2, 2])
    };
    wall((10, 10), m)
}

#[test]
fn a_graded_wall_represents_the_stretched_cylinder_exactly() {
    let w = graded_wall(30.0);
    // The reference area: Gauss integrates Z' (quadratic in a span) exactly.
    let area: f64 = w.points().iter().map(|q| q.weight).sum();
    assert!((area / w.reference_area() - 1.0).abs() < 1e-13, "{area}");
    // Spans: h_e at the edges, the mid span largest and near 3 A.
    let first = w.axial_position(1.0) - w.axial_position(0.0);
    let spans = w.mesh().axial_spans as f64;
    let mid = w.axial_position(0.5 * spans + 0.5) - w.axial_position(0.5 * spans - 0.5);
    println!(
        "{spans} spans: first {first:.4} A, mid {mid:.4} A, largest {:.4} A",
        w.spacing()[1]
    );
    // The first span averages G' over a span in which it grows: between h_e and half the
    // mid span.
    assert!(first > 0.75 && first < 0.5 * mid, "{first}");
    assert!((mid / 3.0 - 1.0).abs() < 0.05 && w.spacing()[1] <= mid * (1.0 + 1e-12));
    // Rows by position (the middle-half extensometer's quarter rows): the ends, the middle
    // (the grading is symmetric), and at a quarter of the length a row past a quarter of the
    // rows, as the refined ends hold more of them.
    let rows = w.rows();
    assert_eq!(
        (w.row_at(0.0), w.row_at(0.5), w.row_at(1.0)),
        (0, (rows - 1) / 2, rows - 1)
    );
    let j = w.row_at(0.25) as f64;
    assert!(
        j > 0.25 * (rows - 1) as f64,
        "the graded ends hold extra rows: {j}"
    );
    // The inverse map.
    for z in [0.0, 0.3, 4.9, 15.0, 29.99, 30.0] {
        let back = w.axial_position(w.axial_parameter(z));
        assert!((back - z).abs() < 1e-10, "{z}: {back}");
    }
    // The axially stretched cylinder: C_22 = lambda^2 and no axial curvature, as on a
    // uniform wall, and so the same energy per reference area as the uniform wall with the
    // same columns (one axial span is enough for a homogeneous state).
    let x = w.cylinder(ideal_radius(&w), 1.02);
    for geo in w.kinematics(&x).unwrap() {
        assert!((geo.c.yy - 1.02 * 1.02).abs() < 1e-12 && geo.c.xy.abs() < 1e-12);
        assert!(
            geo.k.yy.abs() < 1e-12 && geo.k.xy.abs() < 1e-12,
            "{:?}",
            geo.k
        );
    }
    let uniform = wall((10, 10), mesh(16, 1, AxialEnds::Open, 30.0, [2, 2]));
    let xu = uniform.cylinder(ideal_radius(&uniform), 1.02);
    let density = |w: &Wall, x: &[f64]| {
        compute_wall_energy(w, x, &mut w.initial_shifts()).unwrap() / w.reference_area()
    };
    let (eg, eu) = (density(&w, &x), density(&uniform, &xu));
    println!("energy per area: graded {eg:.15e}, uniform {eu:.15e} eV/A^2");
    assert!((eg / eu - 1.0).abs() < 1e-11, "{eg} vs {eu}");
}

#[test]
fn graded_wall_gradient_matches_central_differences() {
    let w = graded_wall(18.0);
    // 0.01 A of noise on 0.75-1 A spans strains the wall as 0.03 A does the 1.7-3 A spans
    // of the uniform check.
    let x = perturbed(&w, 0.01, 5);
    let dev = global_fd_check(&w, &x);
    println!(
        "graded wall, {} spans, {} DOFs: max |dE/dx - FD| / max |dE/dx| = {dev:.2e}",
        w.mesh().axial_spans,
        w.dof_count()
    );
    assert!(dev < 1e-6, "{dev:e}");
}

#[test]
fn impossible_gradings_are_errors_that_say_why() {
    let (rebo, a0) = material();
    let ed = || {
        EnergyDensity::new(
            rebo.clone(),
            ReferenceLattice::new(*a0, Chirality::new(5, 5)),
        )
    };
    let graded = |ends, spans, end_span, zone_spans| WallMesh {
        grading: Some(AxialGrading {
            end_span_a: end_span,
            zone_spans,
        }),
        ..mesh(8, spans, ends, 20.0, [2, 2])
    };
    let cases = [
        (
            graded(AxialEnds::Periodic, 8, 1.0, 1.0),
            "periodic wall has none",
        ),
        (graded(AxialEnds::Open, 8, 1.0, 3.0), "do not fit"),
        (
            graded(AxialEnds::Open, 8, 3.0, 1.0),
            "not finer than the mid spans",
        ),
        (graded(AxialEnds::Open, 8, -1.0, 1.0), "positive end span"),
    ];
    for (m, e) in cases {
        let msg = Wall::new(ed(), m).unwrap_err().to_string();
        assert!(msg.contains(e), "{msg}");
    }
}

//! Rigid rollers against the walls (`src/shell/contact.rs`): the point-roller kernel against
//! an independent midpoint quadrature of the tapered law over the roller surface, the wall
//! gradient and dE/dlambda against central differences, the forces on the rollers against
//! the walls' total gradient (action and reaction), the rest gap against the zero of the
//! kernel (Derjaguin), and the convergence of the contact energy with the wall mesh.

mod common;

use cntqc::lattice::{Chirality, ReferenceLattice};
use cntqc::material::tube::relax_tube;
use cntqc::math::Vec3;
use cntqc::shell::contact::{Roller, RollerSet};
use cntqc::shell::vdw_local::CylinderPotential;
use cntqc::shell::{AxialEnds, LennardJones, Wall};
use common::Rng;

const LENGTH: f64 = 60.0;

/// The (10,10) wall relaxed as an exact tube: (wall, its cylinder DOFs, its radius).
fn wall(columns: usize, spans: usize) -> (Wall, Vec<f64>, f64) {
    let (rebo, a0) = common::mtb_g2_material();
    let t = relax_tube(rebo, *a0, Chirality::new(10, 10)).unwrap();
    let w = common::armchair_wall(10, columns, spans, AxialEnds::Open, LENGTH);
    let x = w.cylinder(t.radius_a, t.axial_stretch);
    (w, x, t.radius_a)
}

/// A rigid (10,10) roller (the MTB-G2 sheet rolled, unrelaxed): radius and area per atom.
fn roller_lattice() -> (f64, f64) {
    let (_, a0) = common::mtb_g2_material();
    let l = ReferenceLattice::new(*a0, Chirality::new(10, 10));
    (l.circumference() / std::f64::consts::TAU, l.area_per_atom())
}

/// One roller across the tube's middle, its axis along y, above the wall at gap `gap`,
/// pressed down (rate -x).
fn rollers(radius: f64, gap: f64) -> RollerSet {
    let (rc, area) = roller_lattice();
    RollerSet::new(
        vec![Roller {
            point: Vec3::new(radius + rc + gap, 0.0, 0.5 * LENGTH),
            direction: Vec3::new(0.0, 1.0, 0.0),
            rate: Vec3::new(-1.0, 0.0, 0.0),
        }],
        rc,
        area,
        LennardJones::default(),
    )
    .unwrap()
}

#[test]
fn the_roller_kernel_matches_a_midpoint_quadrature_over_the_roller() {
    let lj = LennardJones::default();
    let (rc, _) = roller_lattice();
    let kernel = CylinderPotential::new(lj, rc, false).unwrap();
    // Independent: the atom at (rc + h, 0, 0), the roller points (rc cos p, rc sin p, z),
    // a plain midpoint rule on a fine (p, z) grid over the part within the cutoff.
    let midpoint = |h: f64| {
        let (np, nz) = (20_000, 4_000);
        let zmax = lj.r_cut;
        let mut s = 0.0;
        for i in 0..np {
            let p = (i as f64 + 0.5) / np as f64 * std::f64::consts::TAU;
            let d2 = (rc + h - rc * p.cos()).powi(2) + (rc * p.sin()).powi(2);
            if d2 >= lj.r_cut * lj.r_cut {
                continue;
            }
            for k in 0..nz {
                let z = -zmax + (k as f64 + 0.5) / nz as f64 * 2.0 * zmax;
                s += lj.eval((d2 + z * z).sqrt()).0;
            }
        }
        s * (std::f64::consts::TAU * rc / np as f64) * (2.0 * zmax / nz as f64)
    };
    let mut worst = 0.0f64;
    for h in [2.9, 3.2, 3.4, 4.0, 5.0, 7.0, 9.0] {
        let (phi, _) = kernel.eval(h);
        let reference = midpoint(h);
        let rel = (phi - reference).abs() / reference.abs();
        println!("h {h}: kernel {phi:.6e}, midpoint {reference:.6e}, rel {rel:.1e}");
        worst = worst.max(rel);
    }
    assert!(
        worst < 2e-4,
        "kernel against the midpoint rule: {worst:.2e}"
    );
}

#[test]
fn wall_gradient_and_load_derivative_match_central_differences() {
    let (w, mut x, r) = wall(24, 20);
    let mut rng = Rng::new(7);
    for v in x.iter_mut() {
        *v += 0.05 * rng.sym();
    }
    let set = rollers(r, 3.2);
    let walls = [w];
    let energy = |x: &[f64], lambda: f64| set.evaluate(&walls, &[x.to_vec()], lambda, None).energy;
    let lambda = 0.3;
    let mut grads = vec![vec![0.0; x.len()]];
    let c = set.evaluate(&walls, &[x.clone()], lambda, Some(&mut grads));
    let g = &grads[0];
    assert!(
        c.energy < 0.0,
        "the roller is in the attractive range: {}",
        c.energy
    );
    // Central differences on the DOFs with the largest gradients and on a few others.
    let mut order: Vec<usize> = (0..g.len()).collect();
    order.sort_by(|&a, &b| g[b].abs().total_cmp(&g[a].abs()));
    let h = 1e-5;
    let mut worst = 0.0f64;
    let scale = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(scale > 1e-3, "the contact pulls on the wall: {scale}");
    for &k in order
        .iter()
        .take(30)
        .chain(order.iter().skip(200).step_by(97).take(10))
    {
        let mut xp = x.clone();
        xp[k] += h;
        let mut xm = x.clone();
        xm[k] -= h;
        let fd = (energy(&xp, lambda) - energy(&xm, lambda)) / (2.0 * h);
        worst = worst.max((fd - g[k]).abs() / scale);
    }
    println!("wall gradient: worst {worst:.2e} of the largest component {scale:.3e} eV/A");
    assert!(
        worst < 1e-6,
        "wall gradient against central differences: {worst:.2e}"
    );
    let fd = (energy(&x, lambda + h) - energy(&x, lambda - h)) / (2.0 * h);
    let rel = (fd - c.load_derivative).abs() / fd.abs();
    println!(
        "dE/dlambda {:.6e}, central difference {fd:.6e}, rel {rel:.1e}",
        c.load_derivative
    );
    assert!(rel < 1e-6, "dE/dlambda: {rel:.2e}");
    // Action and reaction: the walls' total gradient is the force on the roller (the
    // B-spline basis sums to one), and dE/dlambda is minus its component along the rate.
    let total = (0..3).map(|d| g.iter().skip(d).step_by(3).sum::<f64>());
    let total = Vec3::from_iterator(total);
    let diff = (total - c.on_rollers[0]).norm() / c.on_rollers[0].norm();
    assert!(
        diff < 1e-10,
        "force on the roller against the wall gradient: {diff:.2e}"
    );
    let along = -c.on_rollers[0].dot(&set.rollers()[0].rate);
    assert!((along - c.load_derivative).abs() < 1e-10 * along.abs());
}

#[test]
fn the_roller_rests_where_the_point_kernel_vanishes_and_the_energy_converges_with_the_mesh() {
    // Crossed cylinders touch in a patch whose gap grows quadratically from the contact
    // gap g, so dE/dg is proportional to -Phi_R(g) (the Derjaguin approximation): the rest
    // gap lies near the zero of the point-roller kernel, below the 3.4 A of parallel sheets.
    let (w, x, r) = wall(48, 40);
    let walls = [w];
    let e = |gap: f64| {
        rollers(r, gap)
            .evaluate(&walls, std::slice::from_ref(&x), 0.0, None)
            .energy
    };
    let gaps: Vec<f64> = (0..=30).map(|i| 2.8 + 0.01 * i as f64).collect();
    let (g_min, e_min) = gaps
        .iter()
        .map(|&g| (g, e(g)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    let (rc, _) = roller_lattice();
    let kernel = CylinderPotential::new(LennardJones::default(), rc, false).unwrap();
    let (mut lo, mut hi) = (2.5, 3.4);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if kernel.eval(mid).0 > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    println!("rest gap {g_min:.2} A (kernel zero {lo:.3} A), binding {e_min:.4} eV");
    assert!(
        g_min > gaps[0] && g_min < gaps[gaps.len() - 1],
        "an interior minimum: {g_min}"
    );
    assert!(
        (g_min - lo).abs() < 0.02,
        "rest gap {g_min} against the kernel zero {lo}"
    );
    assert!(
        e_min < -0.5,
        "a (10,10) roller across a (10,10) tube binds: {e_min}"
    );
    // Mesh convergence at the rest gap: spans of 5, 2.5 and 1.25 A along (and columns to
    // match around).
    let energies: Vec<f64> = [(12, 12), (24, 24), (48, 48)]
        .iter()
        .map(|&(c, s)| {
            let (w, x, r) = wall(c, s);
            rollers(r, g_min).evaluate(&[w], &[x], 0.0, None).energy
        })
        .collect();
    let d1 = (energies[1] - energies[0]).abs();
    let d2 = (energies[2] - energies[1]).abs();
    println!("energies {energies:?}: differences {d1:.3e}, {d2:.3e}");
    assert!(d2 < d1, "refining converges");
    // Measured: 5 A spans 2.8 % and 2.5 A spans 1.4e-4 from 1.25 A.
    assert!(
        d2 < 5e-4 * energies[2].abs(),
        "2.5 A spans within 5e-4 of 1.25 A"
    );
}

#[test]
fn the_contact_springs_carry_the_normal_stiffness_of_a_pressed_roller() {
    // The preconditioner's contact springs k = (w_p / A_atom) rho_c Phi_R''(h) along u:
    // for the roller's own motion (rate v) their sum of k (u . v)^2 is d^2E/dlambda^2 less
    // the parts a preconditioner leaves out (the concave tail, where k < 0, and the turning
    // of u, Phi_R' (1 - (u . v)^2) / d). With the roller pressed 0.6 A below its first gap
    // those parts are small against the repulsion.
    let (w, x, r) = wall(24, 20);
    let set = rollers(r, 3.2);
    let walls = [w];
    let locals = [x];
    let v = set.rollers()[0].rate;
    let lambda = 0.6;
    let mut springs = 0.0;
    let mut count = 0;
    set.normal_springs(&walls, &locals, lambda, &mut |s| {
        assert_eq!(s.wall, 0);
        assert!(s.element < walls[0].elements().len());
        assert!((s.values.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(s.k > 0.0 && (s.u.norm() - 1.0).abs() < 1e-12);
        springs += s.k * s.u.dot(&v).powi(2);
        count += 1;
    });
    let energy = |lambda: f64| set.evaluate(&walls, &locals, lambda, None).energy;
    let h = 1e-3;
    let second = (energy(lambda + h) - 2.0 * energy(lambda) + energy(lambda - h)) / (h * h);
    println!("{count} springs: sum k (u.v)^2 = {springs:.4e}, d2E/dlambda2 = {second:.4e} eV/A^2");
    assert!(count > 0 && second > 0.0);
    assert!(
        (springs / second - 1.0).abs() < 0.05,
        "springs {springs:.4e} against the contact's stiffness {second:.4e}"
    );
    // No roller in reach: no spring.
    let mut none = 0;
    set.normal_springs(&walls, &locals, -20.0, &mut |_| none += 1);
    assert_eq!(none, 0);
}

//! The local vdW model (`src/shell/vdw_local.rs`): the flat-sheet potential against an
//! independent quadrature and the untapered closed form, its gradient against central
//! differences (open and periodic DWCNTs, feet on the open ends included), and its error
//! against the exact double integral on relaxed, compressed, rippled and buckled states.

mod common;

use cntqc::lattice::{Chirality, ReferenceLattice};
use cntqc::material::tube::relax_tube;
use cntqc::math::Vec3;
use cntqc::shell::vdw_local::project;
use cntqc::shell::{
    AxialEnds, LennardJones, SheetPotential, Tube, VdwModel, VdwSettings, Wall, WallPairs,
};
use common::Rng;

fn wall(n: u32, columns: usize, spans: usize, ends: AxialEnds, length: f64) -> Wall {
    common::armchair_wall(n, columns, spans, ends, length)
}

fn settings(model: VdwModel, spacing: Option<f64>) -> Option<VdwSettings> {
    Some(VdwSettings {
        law: LennardJones::default(),
        pairs: WallPairs::All,
        model,
        quadrature: [3, 3],
        sample_spacing_a: spacing,
        skin_a: 1.0,
    })
}

fn tube(
    walls: &[(u32, usize)],
    spans: usize,
    ends: AxialEnds,
    length: f64,
    model: VdwModel,
    spacing: Option<f64>,
) -> Tube {
    Tube::new(
        walls
            .iter()
            .map(|&(n, c)| wall(n, c, spans, ends, length))
            .collect(),
        settings(model, spacing),
    )
    .unwrap()
}

fn radii(ns: &[u32]) -> (Vec<f64>, f64) {
    let (rebo, a0) = common::mtb_g2_material();
    let t: Vec<_> = ns
        .iter()
        .map(|&n| relax_tube(rebo, *a0, Chirality::new(n, n)).unwrap())
        .collect();
    (t.iter().map(|t| t.radius_a).collect(), t[0].axial_stretch)
}

#[test]
fn sheet_potential_matches_an_independent_quadrature_and_the_closed_form() {
    let lj = LennardJones::default();
    let sheet = SheetPotential::new(lj).unwrap();
    // Independent: composite Simpson on a fine grid of 2 pi int_h^r_cut V_s(r) r dr.
    let simpson = |h: f64| {
        let n = 200_000;
        let w = (lj.r_cut - h) / n as f64;
        let f = |r: f64| lj.eval(r).0 * r;
        let mut s = f(h) + f(lj.r_cut);
        for i in 1..n {
            s += f(h + i as f64 * w) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        2.0 * std::f64::consts::PI * s * w / 3.0
    };
    let mut worst = 0.0f64;
    for h in [2.8, 3.0, 3.4, 4.0, 5.5, 6.8, 7.9, 8.0, 8.5, 9.3, 9.99] {
        let (phi, dphi, d2phi) = sheet.eval(h);
        let reference = simpson(h);
        worst = worst.max((phi - reference).abs() / reference.abs().max(1e-6));
        // Derivatives against central differences of Phi itself.
        let d = 1e-5;
        let fd1 = (sheet.eval(h + d).0 - sheet.eval(h - d).0) / (2.0 * d);
        let fd2 = (sheet.eval(h + d).1 - sheet.eval(h - d).1) / (2.0 * d);
        assert!(
            (dphi - fd1).abs() < 1e-8 * dphi.abs().max(1e-3),
            "h = {h}: {dphi} vs {fd1}"
        );
        assert!(
            (d2phi - fd2).abs() < 1e-6 * d2phi.abs().max(1e-3),
            "h = {h}: {d2phi} vs {fd2}"
        );
    }
    println!("Phi against composite Simpson: worst relative difference {worst:.2e}");
    assert!(worst < 1e-10, "{worst}");
    assert_eq!(sheet.eval(lj.r_cut).0, 0.0);
    // Without the taper in reach (cutoff moved far out), two sheets of density rho bind as
    // 2 pi rho^2 [C12 / (10 h^10) - C6 / (4 h^4)] (PHYSICS.md section 5): -0.01534 eV/A^2 at
    // the 3.4148 A minimum.
    let far = SheetPotential::new(LennardJones::new(lj.c6, lj.c12, 60.0, 61.0).unwrap()).unwrap();
    let (_, a0) = common::mtb_g2_material();
    let rho = 1.0 / ReferenceLattice::new(*a0, Chirality::new(5, 5)).area_per_atom();
    let h: f64 = 3.4148;
    let closed = 2.0
        * std::f64::consts::PI
        * rho
        * rho
        * (lj.c12 / (10.0 * h.powi(10)) - lj.c6 / (4.0 * h.powi(4)));
    let tail = 2.0 * std::f64::consts::PI * rho * rho * lj.c6 / (4.0 * 60.0f64.powi(4));
    let local = rho * rho * far.eval(h).0;
    println!("flat-sheet binding at {h} A: {local:.6} eV/A^2, closed form {closed:.6}");
    assert!(
        (local - (closed + tail)).abs() < 1e-6 * closed.abs(),
        "{local} vs {closed}"
    );
    assert!((closed + 0.01534).abs() < 5e-5, "{closed}");
}

#[test]
fn cylinder_potential_tends_to_the_flat_sheet_and_is_differentiable() {
    use cntqc::shell::vdw_local::CylinderPotential;
    let lj = LennardJones::default();
    let flat = SheetPotential::new(lj).unwrap();
    for inside in [true, false] {
        let big = CylinderPotential::new(lj, 1e5, inside).unwrap();
        let small = CylinderPotential::new(lj, 10.2, inside).unwrap();
        for h in [2.9, 3.4, 4.5, 6.8, 8.7] {
            let (f, _, _) = flat.eval(h);
            let (b, _) = big.eval(h);
            assert!(
                (b - f).abs() < 1e-4 * f.abs(),
                "R = 1e5, h = {h}: {b} vs {f}"
            );
            // Concave side sees more of the wall than a flat sheet, convex side less.
            let (c, dc) = small.eval(h);
            if inside {
                assert!(c.abs() > f.abs(), "inside R = 10.2, h = {h}");
            } else {
                assert!(c.abs() < f.abs(), "outside R = 10.2, h = {h}");
            }
            let d = 1e-6;
            let fd = (small.eval(h + d).0 - small.eval(h - d).0) / (2.0 * d);
            assert!(
                (dc - fd).abs() < 1e-6 * dc.abs().max(1e-4),
                "h = {h}: {dc} vs {fd}"
            );
        }
    }
}

#[test]
fn projection_finds_the_nearest_point_of_a_cylinder() {
    let (r, s) = radii(&[10]);
    let w = wall(10, 16, 8, AxialEnds::Open, 20.0);
    let x = w.cylinder(r[0], s);
    let mut rng = Rng::new(4);
    for _ in 0..50 {
        let phi = std::f64::consts::PI * rng.sym();
        let z = 10.0 + 8.0 * rng.sym();
        let p = Vec3::new(3.4 * phi.cos(), 3.4 * phi.sin(), z);
        let foot = project(&w, &x, Vec3::zeros(), &p, [0.0, 4.0]);
        // The foot lies on the surface; its residual is normal to it.
        let d = p - foot.position;
        for t in foot.tangents {
            assert!(d.dot(&t).abs() < 1e-9 * t.norm(), "residual not normal");
        }
        let radial = (foot.position.x.powi(2) + foot.position.y.powi(2)).sqrt();
        assert!((radial - r[0]).abs() < 2e-3, "foot radius {radial}");
        assert!(
            (foot.position.z - z).abs() < 1e-2,
            "foot z {} vs {z}",
            foot.position.z
        );
    }
}

/// Max over a sample of DOFs of |g - g_fd| / max|g| for the vdW term alone (the tube's
/// gradient minus that of the same walls without vdW), 4th-order central differences, a fresh
/// state (feet from the initial guess) at every energy.
fn fd_check(tube: &Tube, x: &[f64], samples: usize, seed: u64) -> f64 {
    let g = vdw_gradient(tube, x);
    let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut rng = Rng::new(seed);
    let mut idx: Vec<usize> = (0..samples)
        .map(|_| ((rng.sym() * 0.5 + 0.5) * x.len() as f64) as usize % x.len())
        .collect();
    // The first and last control rows of both walls: feet on the open ends.
    idx.extend([0, 1, 2, tube.offset(1), tube.offset(1) + 2, x.len() - 1]);
    if let Some(t) = tube.period_offset() {
        idx.extend([t, t + 1, t + 2]);
    }
    let h = 1e-4;
    let mut worst = 0.0f64;
    for i in idx {
        let e = |d: f64| {
            let mut y = x.to_vec();
            y[i] += d;
            tube.energy(&y, &mut tube.state().unwrap()).unwrap().vdw_ev
        };
        let fd = (8.0 * (e(h) - e(-h)) - (e(2.0 * h) - e(-2.0 * h))) / (12.0 * h);
        worst = worst.max((g[i] - fd).abs() / gmax);
    }
    worst
}

fn vdw_gradient(tube: &Tube, x: &[f64]) -> Vec<f64> {
    let no_vdw = Tube::new(tube.walls().to_vec(), None).unwrap();
    let mut g = vec![0.0; x.len()];
    let mut g0 = vec![0.0; x.len()];
    tube.energy_gradient(x, &mut tube.state().unwrap(), &mut g)
        .unwrap();
    no_vdw
        .energy_gradient(x, &mut no_vdw.state().unwrap(), &mut g0)
        .unwrap();
    g.iter().zip(&g0).map(|(a, b)| a - b).collect()
}

fn perturb(x: &mut [f64], amp: f64, seed: u64) {
    let mut rng = Rng::new(seed);
    for v in x.iter_mut() {
        *v += amp * rng.sym();
    }
}

#[test]
fn local_vdw_gradient_matches_central_differences() {
    let (r, s) = radii(&[5, 10]);
    for ends in [AxialEnds::Open, AxialEnds::Periodic] {
        let t = tube(&[(5, 8), (10, 12)], 5, ends, 12.0, VdwModel::Local, None);
        let mut x = t.cylinders(&r, s);
        perturb(&mut x, 0.05, 7);
        let worst = fd_check(&t, &x, 40, 9);
        println!("{ends:?} DWCNT, local vdW: max |g - g_fd| / max|g| = {worst:.2e}");
        assert!(worst < 1e-7, "{ends:?}: {worst}");
    }
}

/// Radial displacement of the control points of wall `w`: `f(phi, z)` (A).
fn displace(t: &Tube, x: &mut [f64], w: usize, f: &dyn Fn(f64, f64) -> f64) {
    let wall = &t.walls()[w];
    for j in 0..wall.rows() {
        for i in 0..wall.mesh().columns {
            let k = t.dof_index(w, i, j, 0);
            let (px, py, pz) = (x[k], x[k + 1], x[k + 2]);
            let r = (px * px + py * py).sqrt();
            let phi = py.atan2(px);
            let d = f(phi, pz);
            x[k] += d * px / r;
            x[k + 1] += d * py / r;
        }
    }
}

/// Relative error of the local model against the exact double integral (0.6 A samples).
fn local_error(
    walls: &[(u32, usize)],
    ns: &[u32],
    stretch: f64,
    shape: &dyn Fn(&Tube, &mut [f64]),
) -> (f64, f64) {
    let (r, s) = radii(ns);
    let length = 24.0;
    let exact = tube(
        walls,
        10,
        AxialEnds::Periodic,
        length,
        VdwModel::Exact,
        Some(0.6),
    );
    let local = tube(
        walls,
        10,
        AxialEnds::Periodic,
        length,
        VdwModel::Local,
        None,
    );
    let mut x = exact.cylinders(&r, s * stretch);
    shape(&exact, &mut x);
    let ee = exact
        .energy(&x, &mut exact.state().unwrap())
        .unwrap()
        .vdw_ev;
    let el = local
        .energy(&x, &mut local.state().unwrap())
        .unwrap()
        .vdw_ev;
    ((el - ee) / ee.abs(), ee)
}

#[test]
fn local_vdw_agrees_with_the_double_integral_on_coaxial_and_deformed_walls() {
    let dw = [(5, 16), (10, 32)];
    type Shape = Box<dyn Fn(&Tube, &mut [f64])>;
    let cases: Vec<(&str, f64, Shape, f64)> = vec![
        ("relaxed", 1.0, Box::new(|_: &Tube, _: &mut [f64]| {}), 4e-4),
        (
            "compressed 4 %",
            0.96,
            Box::new(|_: &Tube, _: &mut [f64]| {}),
            4e-4,
        ),
        (
            // A 3-D ripple patch of the outer wall: n = 3 around, 12 A along, 0.3 A: the gap
            // varies by +-0.3 A over 6 A.
            "rippled outer wall",
            1.0,
            Box::new(|t: &Tube, x: &mut [f64]| {
                displace(t, x, 1, &|phi, z| {
                    0.3 * (3.0 * phi).cos() * (std::f64::consts::TAU * z / 12.0).cos()
                })
            }),
            8e-3,
        ),
        (
            // Both walls dimpled inward together (a buckling lobe, 1 A deep, 8 A wide): the
            // gap stays, the walls curve strongly.
            "buckled (common dimple)",
            1.0,
            Box::new(|t: &Tube, x: &mut [f64]| {
                for w in 0..2 {
                    displace(t, x, w, &|phi, z| {
                        -(-(phi / 0.8).powi(2) - ((z - 12.0) / 4.0).powi(2)).exp()
                    })
                }
            }),
            4e-3,
        ),
    ];
    for (name, stretch, shape, tol) in &cases {
        let (err, e) = local_error(&dw, &[5, 10], *stretch, shape.as_ref());
        println!("(5,5)/(10,10) {name}: exact {e:.4} eV, local relative error {err:+.3e}");
        assert!(err.abs() < *tol, "{name}: {err}");
    }
    // A larger pair and the next-nearest wall (6.8 A apart, inside the cutoff).
    let (err, e) = local_error(&[(10, 24), (15, 32)], &[10, 15], 1.0, &|_, _| {});
    println!("(10,10)/(15,15) relaxed: exact {e:.4} eV, local relative error {err:+.3e}");
    assert!(err.abs() < 1e-4, "{err}");
    let (err, e) = local_error(
        &[(5, 12), (10, 24), (15, 32)],
        &[5, 10, 15],
        1.0,
        &|_, _| {},
    );
    println!("(5,5)/(10,10)/(15,15) relaxed, all pairs: exact {e:.4} eV, local relative error {err:+.3e}");
    assert!(err.abs() < 3e-4, "{err}");
}

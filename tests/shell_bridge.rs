//! The homogenised bridge term (`src/shell/bridge.rs`): analytic energies of coaxial,
//! sheared and rotated walls, density scaling, master/slave pairing on meshes of different
//! sizes, the gradient against central differences (open and periodic walls, bridges near
//! and beyond r_cut), irreversible breaking, the sp2 wall factor, and the quadrature
//! convergence study that picks the scene default.

mod common;

use std::sync::Arc;

use cntqc::calibration::law::{BridgeLaw, ShearGeometry};
use cntqc::calibration::BridgeType;
use cntqc::shell::{AxialEnds, BridgeGeometry, BridgeSettings, BridgeTerm, Tube, Wall};
use common::Rng;

/// A law like the calibrated sp3 one (A, eV, rad).
const LAW: BridgeLaw = BridgeLaw {
    r0_a: 2.81,
    k_r_ev_per_a2: 2.55,
    k_theta_ev_per_rad2: 23.7,
    r_cut_a: 4.455,
};

fn wall(n: u32, columns: usize, spans: usize, ends: AxialEnds, length: f64) -> Wall {
    common::armchair_wall(n, columns, spans, ends, length)
}

/// Inner (5,5) and outer (10,10) walls of the given meshes, as cylinders of radii 3.39 and
/// 6.78 A (gap d = 3.39 A), unstretched.
struct Pair {
    inner: Wall,
    outer: Wall,
    di: Vec<f64>,
    dm: Vec<f64>,
}

const R_IN: f64 = 3.39;
const R_OUT: f64 = 6.78;

fn pair(cols: [usize; 2], spans: [usize; 2], ends: AxialEnds, length: f64) -> Pair {
    let inner = wall(5, cols[0], spans[0], ends, length);
    let outer = wall(10, cols[1], spans[1], ends, length);
    let di = inner.cylinder(R_IN, 1.0);
    let dm = outer.cylinder(R_OUT, 1.0);
    Pair {
        inner,
        outer,
        di,
        dm,
    }
}

/// Both walls' DOFs of `p` with uniform noise of amplitude `amp` (A), seeded.
fn perturbed(p: &Pair, amp: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Rng::new(seed);
    let (mut di, mut dm) = (p.di.clone(), p.dm.clone());
    for v in di.iter_mut().chain(dm.iter_mut()) {
        *v += amp * rng.sym();
    }
    (di, dm)
}

fn term(p: &Pair, density: f64, orders: [usize; 2]) -> BridgeTerm {
    BridgeTerm::new(Arc::new(
        BridgeGeometry::new(LAW, density, &p.inner, &p.outer, orders).unwrap(),
    ))
}

fn energy(t: &BridgeTerm, p: &Pair, di: &[f64], dm: &[f64]) -> f64 {
    t.energy(&p.inner, di, &p.outer, dm).unwrap()
}

/// Bridges a density stands for: rho times the outer wall's reference cells.
fn bridges(p: &Pair, density: f64) -> f64 {
    density * p.outer.atoms() / 2.0
}

/// Apply `f` to every control point of a wall's DOFs.
fn map_points(d: &mut [f64], f: impl Fn([f64; 3]) -> [f64; 3]) {
    for c in d.chunks_exact_mut(3) {
        let y = f([c[0], c[1], c[2]]);
        c.copy_from_slice(&y);
    }
}

#[test]
fn coaxial_walls_carry_the_pre_strain_energy_of_every_bridge() {
    // Fine meshes: the B-spline circle dips between knots by O(n1^-4).
    let p = pair([32, 64], [6, 6], AxialEnds::Open, 24.0);
    let t = term(&p, 0.01, [2, 2]);
    let e = energy(&t, &p, &p.di, &p.dm);
    let expected = bridges(&p, 0.01) * LAW.radial(R_OUT - R_IN).value;
    println!("coaxial: E = {e:.9} eV, N V_r(d) = {expected:.9} eV");
    assert!((e / expected - 1.0).abs() < 5e-5, "{e} vs {expected}");
    // The term counts the bridges the density stands for.
    let n = t.geometry().bridges();
    assert!((n / bridges(&p, 0.01) - 1.0).abs() < 1e-12, "{n}");
}

#[test]
fn sheared_walls_follow_the_shear_law_of_the_calibration() {
    // Periodic walls: an axial shift of the inner wall is a uniform shear of every bridge.
    let p = pair([32, 64], [6, 6], AxialEnds::Periodic, 24.0);
    let t = term(&p, 0.01, [2, 2]);
    for u in [0.3, 1.0, 2.0] {
        let mut di = p.di.clone();
        let n = 3 * p.inner.control_points();
        map_points(&mut di[..n], |[x, y, z]| [x, y, z + u]);
        let e = energy(&t, &p, &di, &p.dm);
        let g = ShearGeometry::new(R_OUT - R_IN, u);
        let v = LAW.radial(g.r.value).value + LAW.angular(g.theta.value).value;
        let expected = bridges(&p, 0.01) * v;
        println!("shear u = {u}: E = {e:.6} eV, analytic {expected:.6} eV");
        assert!(
            (e / expected - 1.0).abs() < 5e-5,
            "u = {u}: {e} vs {expected}"
        );
    }
}

#[test]
fn energy_is_frame_indifferent_and_linear_in_the_density() {
    let p = pair([10, 16], [5, 5], AxialEnds::Open, 20.0);
    let (di, dm) = perturbed(&p, 0.2, 3);
    let t1 = term(&p, 0.01, [2, 2]);
    let e1 = energy(&t1, &p, &di, &dm);
    // A rigid rotation (about an oblique axis) and translation of both walls.
    let (c, s) = (0.6f64.cos(), 0.6f64.sin());
    let rot = |[x, y, z]: [f64; 3]| {
        // About x, then a shift.
        [x + 5.0, c * y - s * z - 1.0, s * y + c * z + 2.0]
    };
    let (mut ri, mut rm) = (di.clone(), dm.clone());
    map_points(&mut ri, rot);
    map_points(&mut rm, rot);
    let e_rot = energy(&t1, &p, &ri, &rm);
    println!("rigid motion: E = {e1:.12} vs {e_rot:.12}");
    assert!(
        (e_rot - e1).abs() < 1e-12 * e1.abs().max(1.0),
        "{e1} vs {e_rot}"
    );
    let t2 = term(&p, 0.02, [2, 2]);
    let e2 = energy(&t2, &p, &di, &dm);
    assert!((e2 - 2.0 * e1).abs() < 1e-12 * e1.abs(), "{e2} vs 2 x {e1}");
    // rho = 0 costs nothing.
    assert_eq!(energy(&term(&p, 0.0, [2, 2]), &p, &di, &dm), 0.0);
}

#[test]
fn master_slave_pairing_does_not_depend_on_the_meshes() {
    // The facing point is a material point: coarse inner / fine outer, the reverse, and
    // equal meshes give the same coaxial and sheared energies (up to the mesh's circle
    // error).
    let mut results = Vec::new();
    for (cols, spans) in [([32, 64], [6, 6]), ([48, 32], [4, 9]), ([24, 96], [9, 3])] {
        let p = pair(cols, spans, AxialEnds::Periodic, 24.0);
        let t = term(&p, 0.01, [3, 3]);
        let n = 3 * p.inner.control_points();
        let mut di = p.di.clone();
        map_points(&mut di[..n], |[x, y, z]| [x, y, z + 1.0]);
        // A twist of the inner wall by alpha: a circumferential shear of every bridge.
        let alpha = 0.1f64;
        let (c, s) = (alpha.cos(), alpha.sin());
        let mut dt = p.di.clone();
        map_points(&mut dt[..n], |[x, y, z]| [c * x - s * y, s * x + c * y, z]);
        let e = [
            energy(&t, &p, &p.di, &p.dm),
            energy(&t, &p, &di, &p.dm),
            energy(&t, &p, &dt, &p.dm),
        ];
        // By geometry: radial and tangential components of r in the master's frame.
        let (r_r, r_t) = (R_OUT - R_IN * c, R_IN * s);
        let expected = bridges(&p, 0.01)
            * (LAW.radial(r_r.hypot(r_t)).value + LAW.angular(r_t.atan2(r_r)).value);
        println!("meshes {cols:?} x {spans:?}: {e:?}; twist analytic {expected:.6}");
        assert!(
            (e[2] / expected - 1.0).abs() < 1e-4,
            "twist: {} vs {expected}",
            e[2]
        );
        results.push(e);
    }
    for e in &results {
        for (k, v) in e.iter().enumerate() {
            let reference = results[0][k];
            assert!(
                (v / reference - 1.0).abs() < 1e-4,
                "{k}: {v} vs {reference}"
            );
        }
    }
}

/// Max over all DOFs of |g - g_fd| / max|g| (4th-order central differences).
fn fd_check(t: &BridgeTerm, p: &Pair, di: &[f64], dm: &[f64]) -> f64 {
    let mut gi = vec![0.0; di.len()];
    let mut gm = vec![0.0; dm.len()];
    t.energy_gradient_into(&p.inner, di, &p.outer, dm, &mut gi, &mut gm)
        .unwrap();
    let gmax = gi.iter().chain(&gm).fold(0.0f64, |m, v| m.max(v.abs()));
    let h = 1e-4;
    let mut worst = 0.0f64;
    for side in 0..2 {
        let n = if side == 0 { di.len() } else { dm.len() };
        for i in 0..n {
            let e = |d: f64| {
                let (mut a, mut b) = (di.to_vec(), dm.to_vec());
                if side == 0 {
                    a[i] += d
                } else {
                    b[i] += d
                };
                energy(t, p, &a, &b)
            };
            let fd = (8.0 * (e(h) - e(-h)) - (e(2.0 * h) - e(-2.0 * h))) / (12.0 * h);
            let g = if side == 0 { gi[i] } else { gm[i] };
            worst = worst.max((g - fd).abs() / gmax);
        }
    }
    worst
}

#[test]
fn gradient_matches_central_differences() {
    for ends in [AxialEnds::Open, AxialEnds::Periodic] {
        let p = pair([8, 12], [4, 5], ends, 12.0);
        let t = term(&p, 0.03, [2, 2]);
        let (di, dm) = perturbed(&p, 0.3, 11);
        let worst = fd_check(&t, &p, &di, &dm);
        println!("{ends:?}: max |g - g_fd| / max|g| = {worst:.2e}");
        assert!(worst < 1e-9, "{ends:?}: {worst}");
    }
    // The reference state itself (theta = 0 exactly at the knots: the angle's derivative
    // is taken through theta / |r_perp|, finite there).
    let p = pair([8, 12], [4, 5], AxialEnds::Open, 12.0);
    let t = term(&p, 0.03, [2, 2]);
    let worst = fd_check(&t, &p, &p.di, &p.dm);
    println!("coaxial: {worst:.2e}");
    assert!(worst < 1e-9, "coaxial: {worst}");
}

/// The outer wall shifted sideways by `dx`: gaps from d - dx to d + dx around the tube.
fn shifted(p: &Pair, dx: f64) -> Vec<f64> {
    let mut dm = p.dm.clone();
    map_points(&mut dm, |[x, y, z]| [x + dx, y, z]);
    dm
}

#[test]
fn bridges_beyond_r_cut_break_between_solves_irreversibly() {
    let p = pair([12, 24], [4, 4], AxialEnds::Open, 12.0);
    let mut t = term(&p, 0.01, [2, 2]);
    // Gaps up to 3.39 + 1.5 = 4.89 A > r_cut = 4.455 A on one side.
    let dm = shifted(&p, 1.5);
    let before = energy(&t, &p, &p.di, &dm);
    // Within a solve the law is smooth across r_cut: the gradient holds there.
    let worst = fd_check(&t, &p, &p.di, &dm);
    println!("across r_cut (unbroken): {worst:.2e}");
    assert!(worst < 1e-9, "{worst}");
    // The update breaks exactly the points whose bridge is longer than r_cut.
    let broken = t.update(&p.inner, &p.di, &p.outer, &dm).unwrap();
    let n = t.alive().len();
    println!("broken {broken} of {n}");
    assert!(broken > 0 && broken < n, "{broken} of {n}");
    assert_eq!(t.alive().iter().filter(|a| !**a).count(), broken);
    let after = energy(&t, &p, &p.di, &dm);
    assert!(after < before, "{after} vs {before}");
    let worst = fd_check(&t, &p, &p.di, &dm);
    assert!(worst < 1e-9, "after breaking: {worst}");
    // A second update at the same state breaks nothing more.
    assert_eq!(t.update(&p.inner, &p.di, &p.outer, &dm).unwrap(), 0);
    // Back to the coaxial state: the broken bridges stay broken.
    let fresh = term(&p, 0.01, [2, 2]);
    let e_back = energy(&t, &p, &p.di, &p.dm);
    let e_fresh = energy(&fresh, &p, &p.di, &p.dm);
    let holding = t.bridges_alive() / fresh.bridges_alive();
    println!("coaxial again: {e_back:.6} eV vs fresh {e_fresh:.6} eV, holding {holding:.3}");
    assert!(
        (e_back / e_fresh - holding).abs() < 1e-3,
        "{e_back} {e_fresh} {holding}"
    );
    assert_eq!(t.update(&p.inner, &p.di, &p.outer, &p.dm).unwrap(), 0);
    // Everything stretched beyond r_cut: nothing holds.
    let mut far = p.dm.clone();
    map_points(&mut far, |[x, y, z]| [1.7 * x, 1.7 * y, z]);
    t.update(&p.inner, &p.di, &p.outer, &far).unwrap();
    assert_eq!(t.bridges_alive(), 0.0);
    assert_eq!(energy(&t, &p, &p.di, &far), 0.0);
}

/// Bridges of `law` at `density` between walls 0 and 1 of a two-wall tube, 2 x 2 points.
fn tube_bridges(kind: BridgeType, law: BridgeLaw, density: f64) -> BridgeSettings {
    BridgeSettings {
        kind,
        law,
        density,
        pairs: vec![(0, 1)],
        quadrature: [2, 2],
        sites: None,
        params: "test".into(),
        params_file: None,
        params_sha256: None,
    }
}

#[test]
fn tube_splits_the_bridge_energy_and_weakens_sp2_walls() {
    let p = pair([10, 16], [5, 5], AxialEnds::Open, 20.0);
    let walls = vec![p.inner.clone(), p.outer.clone()];
    let plain = Tube::new(walls.clone(), None).unwrap();
    let settings = |kind, density| tube_bridges(kind, LAW, density);
    let sp3 = Tube::new(walls.clone(), None)
        .unwrap()
        .with_bridges(settings(BridgeType::Sp3, 0.01))
        .unwrap();
    let sp2 = Tube::new(walls.clone(), None)
        .unwrap()
        .with_bridges(settings(BridgeType::Sp2Parallel, 0.01))
        .unwrap();
    let none = Tube::new(walls, None)
        .unwrap()
        .with_bridges(settings(BridgeType::Sp3, 0.0))
        .unwrap();
    let mut x = plain.cylinders(&[R_IN, R_OUT], 1.0);
    let mut rng = Rng::new(5);
    for v in x.iter_mut() {
        *v += 0.05 * rng.sym();
    }
    let e0 = plain.energy(&x, &mut plain.state().unwrap()).unwrap();
    let e3 = sp3.energy(&x, &mut sp3.state().unwrap()).unwrap();
    let e2 = sp2.energy(&x, &mut sp2.state().unwrap()).unwrap();
    let direct = energy(
        &term(&p, 0.01, [2, 2]),
        &p,
        &x[..p.di.len()],
        &x[p.di.len()..],
    );
    println!("plain {e0:?}\nsp3 {e3:?}\nsp2 {e2:?}");
    assert_eq!(e3.intrawall_ev, e0.intrawall_ev);
    assert!((e3.bridge_ev - direct).abs() < 1e-12 * direct.abs());
    // sp2: each wall's intra-wall energy scaled by 1 - 3 rho, every fresh state included.
    assert_eq!(sp2.wall_scales(), &[0.97, 0.97]);
    assert!((e2.intrawall_ev - 0.97 * e0.intrawall_ev).abs() < 1e-9 * e0.intrawall_ev.abs());
    // rho = 0: no bridge term is assembled at all.
    assert!(none.bridge_pairs().is_empty());
    assert_eq!(none.state().unwrap().terms.len(), 0);
    // The tube's gradient carries the bridge term (central differences on a few DOFs).
    let mut g = vec![0.0; x.len()];
    sp3.energy_gradient(&x, &mut sp3.state().unwrap(), &mut g)
        .unwrap();
    let h = 1e-4;
    for i in [0, 7, 100, x.len() / 2, x.len() - 1] {
        let e = |d: f64| {
            let mut y = x.clone();
            y[i] += d;
            sp3.energy(&y, &mut sp3.state().unwrap()).unwrap().total()
        };
        let fd = (8.0 * (e(h) - e(-h)) - (e(2.0 * h) - e(-2.0 * h))) / (12.0 * h);
        assert!(
            (g[i] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
            "{i}: {} vs {fd}",
            g[i]
        );
    }
}

#[test]
fn quadrature_convergence_study() {
    // A rippled, sheared state of the 6 nm Fig. 4 tube's mesh (4 A spans): bridge energy
    // against the Gauss points per span. Order 2 (the paper's, the scene default) must be
    // within 5e-4 of the converged value; print the study.
    let p = pair([5, 11], [15, 15], AxialEnds::Open, 60.0);
    let (mut di, mut dm) = (p.di.clone(), p.dm.clone());
    map_points(&mut dm, |[x, y, z]| {
        let phi = y.atan2(x);
        let a = 0.3 * (3.0 * phi).cos() * (2.0 * std::f64::consts::PI * z / 12.0).sin();
        let r = (x * x + y * y).sqrt();
        [x * (1.0 + a / r), y * (1.0 + a / r), z]
    });
    map_points(&mut di, |[x, y, z]| [x, y, z + 0.4 * z / 60.0]);
    let orders = [1, 2, 3, 4, 6, 8];
    let e: Vec<f64> = orders
        .iter()
        .map(|&q| energy(&term(&p, 0.01, [q, q]), &p, &di, &dm))
        .collect();
    let best = *e.last().unwrap();
    for (q, v) in orders.iter().zip(&e) {
        println!(
            "order {q}: E = {v:.9} eV, rel. diff to order 8 = {:.2e}",
            v / best - 1.0
        );
    }
    assert!(
        (e[1] / best - 1.0).abs() < 5e-4,
        "order 2: {}",
        e[1] / best - 1.0
    );
    // Convergence: order 4 closer than order 2.
    assert!((e[3] - best).abs() < (e[1] - best).abs());
}

#[test]
fn a_relaxation_is_re_solved_when_bridges_break() {
    use cntqc::shell::loading::relax_free;
    use cntqc::shell::RelaxOptions;
    // r_cut below the wall gap: every bridge breaks at the first update, and the state is
    // re-solved without them (the result is the unbridged relaxation).
    let p = pair([8, 12], [4, 4], AxialEnds::Open, 12.0);
    let walls = vec![p.inner.clone(), p.outer.clone()];
    let short = BridgeLaw {
        r_cut_a: 3.0,
        ..LAW
    };
    let bridged = Tube::new(walls.clone(), None)
        .unwrap()
        .with_bridges(tube_bridges(BridgeType::Sp3, short, 0.05))
        .unwrap();
    let plain = Tube::new(walls, None).unwrap();
    let options = RelaxOptions {
        gradient_rms_tolerance_ev_per_a: 1e-6,
        ..RelaxOptions::default()
    };
    let x0 = plain.cylinders(&[R_IN, R_OUT], 1.0);
    let (mut xb, mut xp) = (x0.clone(), x0);
    let mut sb = bridged.state().unwrap();
    let mut sp = plain.state().unwrap();
    let rb = relax_free(&bridged, &mut sb, &mut xb, &options).unwrap();
    let rp = relax_free(&plain, &mut sp, &mut xp, &options).unwrap();
    println!(
        "bridged {:.9} eV ({} it), plain {:.9} eV ({} it)",
        rb.energy_ev, rb.iterations, rp.energy_ev, rp.iterations
    );
    assert_eq!(sb.bridges_alive(), 0.0);
    assert!(rb.iterations > rp.iterations, "a second solve ran");
    assert!((rb.energy_ev - rp.energy_ev).abs() < 1e-6 * rp.energy_ev.abs());
}

#[test]
fn discrete_sites_are_single_bridges_with_a_correct_gradient() {
    let p = pair([32, 64], [6, 6], AxialEnds::Periodic, 24.0);
    let sites = [[0.3, 2.0], [-2.0, 11.7], [4.0, 23.5]];
    let geometry = BridgeGeometry::at_sites(LAW, &p.inner, &p.outer, &sites).unwrap();
    assert_eq!(geometry.orders(), None);
    assert!((geometry.bridges() - 3.0).abs() < 1e-15);
    let t = BridgeTerm::new(Arc::new(geometry));
    // Coaxial: three bridges at the gap d; sheared by u: three times the shear law.
    let e = energy(&t, &p, &p.di, &p.dm);
    let expected = 3.0 * LAW.radial(R_OUT - R_IN).value;
    println!("3 sites coaxial: {e:.9} vs {expected:.9}");
    assert!((e / expected - 1.0).abs() < 5e-5, "{e} vs {expected}");
    let u = 1.0;
    let mut di = p.di.clone();
    let n = 3 * p.inner.control_points();
    map_points(&mut di[..n], |[x, y, z]| [x, y, z + u]);
    let g = ShearGeometry::new(R_OUT - R_IN, u);
    let expected = 3.0 * (LAW.radial(g.r.value).value + LAW.angular(g.theta.value).value);
    let e = energy(&t, &p, &di, &p.dm);
    assert!((e / expected - 1.0).abs() < 5e-5, "{e} vs {expected}");
    // Gradient on perturbed open walls.
    let q = pair([8, 12], [4, 5], AxialEnds::Open, 12.0);
    let t = BridgeTerm::new(Arc::new(
        BridgeGeometry::at_sites(
            LAW,
            &q.inner,
            &q.outer,
            &[[0.3, 0.0], [2.5, 7.1], [5.0, 12.0]],
        )
        .unwrap(),
    ));
    let (di, dm) = perturbed(&q, 0.3, 17);
    let worst = fd_check(&t, &q, &di, &dm);
    println!("sites, open: {worst:.2e}");
    assert!(worst < 1e-9, "{worst}");
    // A site outside the wall is an error naming it.
    let e = BridgeGeometry::at_sites(LAW, &q.inner, &q.outer, &[[0.0, 1.0], [0.0, 13.0]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("site 1"), "{e}");
}

#[test]
fn preconditioner_bridge_springs_are_the_unstrained_bridges_second_derivatives() {
    // Bridges at their rest length (r_0 = the gap) on coaxial periodic walls: moving the
    // inner wall rigidly along the axis by t shears every bridge, E = N V_theta(atan(t/d))
    // + N V_r(sqrt(d^2 + t^2)), d^2E/dt^2 = N k_theta / d^2 at t = 0; shrinking it by delta
    // moves every bridge end inwards (the facing point by the basis-weighted mean of the
    // control points' unit radials, a little less than delta). The preconditioner's bridge
    // springs (its operator with bridges minus without) must give the bridge term's second
    // derivative along both, and the slide's in closed form.
    use cntqc::shell::precond::ShellPreconditioner;
    let p = pair([16, 32], [6, 6], AxialEnds::Periodic, 24.0);
    let law = BridgeLaw {
        r0_a: R_OUT - R_IN,
        ..LAW
    };
    let walls = vec![p.inner.clone(), p.outer.clone()];
    let plain = Tube::new(walls.clone(), None).unwrap();
    let bridged = Tube::new(walls, None)
        .unwrap()
        .with_bridges(tube_bridges(BridgeType::Sp3, law, 0.01))
        .unwrap();
    let x = plain.cylinders(&[R_IN, R_OUT], 1.0);
    let n_inner = 3 * p.inner.control_points();
    let n = bridges(&p, 0.01);
    let form = |u: &[f64]| {
        ShellPreconditioner::quadratic_form(&bridged, &x, 0.0, 0.0, u).unwrap()
            - ShellPreconditioner::quadratic_form(&plain, &x, 0.0, 0.0, u).unwrap()
    };
    let mut axial = vec![0.0; x.len()];
    for c in axial[..n_inner].chunks_exact_mut(3) {
        c[2] = 1.0;
    }
    let mut radial = vec![0.0; x.len()];
    for (c, y) in radial[..n_inner]
        .chunks_exact_mut(3)
        .zip(x[..n_inner].chunks_exact(3))
    {
        let r = (y[0] * y[0] + y[1] * y[1]).sqrt();
        c[0] = -y[0] / r;
        c[1] = -y[1] / r;
    }
    // The reference: the second difference of the bridge term's own energy along u (the
    // master wall does not move, so its normal does not turn and no other term enters).
    let second = |u: &[f64]| {
        let h = 1e-3;
        let e = |t: f64| {
            let y: Vec<f64> = x.iter().zip(u).map(|(a, b)| a + t * b).collect();
            bridged
                .energy(&y, &mut bridged.state().unwrap())
                .unwrap()
                .bridge_ev
        };
        (e(h) + e(-h) - 2.0 * e(0.0)) / (h * h)
    };
    for (label, u) in [("axial slide", &axial), ("radial", &radial)] {
        let (q, expected) = (form(u), second(u));
        println!("{label}: u^T P_bridges u = {q:.9}, second difference {expected:.9}");
        // The B-spline circles are not exact: the bridges sit a little off r_0 (O(n1^-4)).
        assert!(
            (q / expected - 1.0).abs() < 2e-4,
            "{label}: {q} vs {expected}"
        );
    }
    // The slide is a uniform shear of every bridge: N k_theta / d^2 in closed form.
    let d = R_OUT - R_IN;
    let (q, analytic) = (form(&axial), n * law.k_theta_ev_per_rad2 / (d * d));
    assert!((q / analytic - 1.0).abs() < 1e-6, "{q} vs {analytic}");
}

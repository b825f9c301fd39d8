//! Multi-wall tubes: the total discrete energy (intra-wall + vdW) against central differences
//! on perturbed open and periodic DWCNTs, periodic vdW images against a doubled cell, the
//! zero gradient of a relaxed tube, and compression stepping (clamps, predictor, reaction).

mod common;

use cntqc::lattice::Chirality;
use cntqc::material::tube::relax_tube;
use cntqc::potential::Rebo;
use cntqc::shell::loading::{relax_free, step_load, StepOptions};
use cntqc::shell::loads::{Load, LoadKind};
use cntqc::shell::{
    AxialEnds, LennardJones, RelaxOptions, Termination, Tube, VdwModel, VdwSettings, Wall,
    WallPairs,
};
use common::Rng;

fn material() -> &'static (Rebo, f64) {
    common::mtb_g2_material()
}

fn wall(n: u32, columns: usize, spans: usize, ends: AxialEnds, length: f64) -> Wall {
    common::armchair_wall(n, columns, spans, ends, length)
}

fn vdw(pairs: WallPairs, q: usize) -> Option<VdwSettings> {
    Some(VdwSettings {
        law: LennardJones::default(),
        pairs,
        model: VdwModel::Exact,
        quadrature: [q, q],
        sample_spacing_a: None,
        skin_a: 1.0,
    })
}

fn exact_radius(n: u32) -> (f64, f64) {
    let (rebo, a0) = material();
    let t = relax_tube(rebo, *a0, Chirality::new(n, n)).unwrap();
    (t.radius_a, t.axial_stretch)
}

fn dwcnt(ends: AxialEnds, length: f64, spans: usize, pairs: WallPairs) -> Tube {
    Tube::new(
        vec![
            wall(5, 8, spans, ends, length),
            wall(10, 12, spans, ends, length),
        ],
        vdw(pairs, 3),
    )
    .unwrap()
}

fn start(tube: &Tube) -> Vec<f64> {
    let (r5, s5) = exact_radius(5);
    let (r10, _) = exact_radius(10);
    tube.cylinders(&[r5, r10], s5)
}

/// Max over a sample of DOFs of |g - g_fd| / max|g|, 4th-order central differences.
fn fd_check(tube: &Tube, x: &[f64], samples: usize, seed: u64) -> f64 {
    let mut state = tube.state().unwrap();
    let mut g = vec![0.0; x.len()];
    tube.energy_gradient(x, &mut state, &mut g).unwrap();
    let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut rng = Rng::new(seed);
    let mut worst = 0.0f64;
    let h = 1e-4;
    let mut idx: Vec<usize> = (0..samples)
        .map(|_| ((rng.sym() * 0.5 + 0.5) * x.len() as f64) as usize % x.len())
        .collect();
    if let Some(t) = tube.period_offset() {
        idx.extend([t, t + 1, t + 2]);
    }
    for i in idx {
        let e = |d: f64| {
            let mut y = x.to_vec();
            y[i] += d;
            // A fresh state: shifts warm-started from zero every time, pair lists rebuilt.
            tube.energy(&y, &mut tube.state().unwrap()).unwrap().total()
        };
        let fd = (8.0 * (e(h) - e(-h)) - (e(2.0 * h) - e(-2.0 * h))) / (12.0 * h);
        worst = worst.max((g[i] - fd).abs() / gmax);
    }
    worst
}

fn perturb(x: &mut [f64], amp: f64, seed: u64) {
    let mut rng = Rng::new(seed);
    for v in x.iter_mut() {
        *v += amp * rng.sym();
    }
}

#[test]
fn total_gradient_matches_central_differences_on_an_open_dwcnt() {
    let tube = dwcnt(AxialEnds::Open, 20.0, 6, WallPairs::Adjacent);
    let mut x = start(&tube);
    perturb(&mut x, 0.05, 3);
    let worst = fd_check(&tube, &x, 40, 11);
    println!("open DWCNT: max |g - g_fd| / max|g| = {worst:.2e}");
    assert!(worst < 1e-6, "{worst}");
}

#[test]
fn total_gradient_matches_central_differences_on_a_periodic_dwcnt() {
    // 12 A period: the vdW images k = -1, 0, 1 all contribute (r_cut + skin = 11 A).
    let tube = dwcnt(AxialEnds::Periodic, 12.0, 4, WallPairs::All);
    let mut x = start(&tube);
    perturb(&mut x, 0.05, 5);
    let worst = fd_check(&tube, &x, 40, 13);
    println!("periodic DWCNT: max |g - g_fd| / max|g| = {worst:.2e}");
    assert!(worst < 1e-6, "{worst}");
}

#[test]
fn periodic_vdw_images_make_the_energy_extensive() {
    // One period of length L and two of 2L with twice the spans describe the same crystal:
    // without images the short cell would miss the interactions across its ends.
    let one = dwcnt(AxialEnds::Periodic, 12.0, 4, WallPairs::Adjacent);
    let two = dwcnt(AxialEnds::Periodic, 24.0, 8, WallPairs::Adjacent);
    let e1 = one.energy(&start(&one), &mut one.state().unwrap()).unwrap();
    let e2 = two.energy(&start(&two), &mut two.state().unwrap()).unwrap();
    println!(
        "vdW per period: L = 12: {:.9} eV, 2L / 2: {:.9} eV",
        e1.vdw_ev,
        e2.vdw_ev / 2.0
    );
    assert!(e1.vdw_ev < -1.0, "{}", e1.vdw_ev);
    assert!((e1.vdw_ev - e2.vdw_ev / 2.0).abs() < 1e-9 * e1.vdw_ev.abs());
    assert!((e1.intrawall_ev - e2.intrawall_ev / 2.0).abs() < 1e-9 * e1.intrawall_ev.abs());
}

#[test]
fn a_relaxed_periodic_dwcnt_has_zero_gradient_and_keeps_its_gap() {
    let tube = dwcnt(AxialEnds::Periodic, 12.0, 4, WallPairs::Adjacent);
    let mut x = start(&tube);
    let r0 = tube.mean_radii(&x).unwrap();
    let mut state = tube.state().unwrap();
    let opts = RelaxOptions {
        gradient_rms_tolerance_ev_per_a: 1e-6,
        ..RelaxOptions::default()
    };
    let report = relax_free(&tube, &mut state, &mut x, &opts).unwrap();
    assert_eq!(report.termination, Termination::Converged, "{report:?}");
    let mut g = vec![0.0; x.len()];
    tube.energy_gradient(&x, &mut state, &mut g).unwrap();
    let rms = (g.iter().map(|v| v * v).sum::<f64>() / g.len() as f64).sqrt();
    assert!(rms < 1e-6, "{rms}");
    let r = tube.mean_radii(&x).unwrap();
    println!(
        "radii before {r0:?}, after {r:?}: gap {:.4} -> {:.4} A",
        r0[1] - r0[0],
        r[1] - r[0]
    );
    // The vdW pressure is tiny against the hoop stiffness: the gap moves by far less than
    // 0.01 A, and both walls expand a little.
    assert!(((r[1] - r[0]) - (r0[1] - r0[0])).abs() < 0.01);
}

#[test]
fn clamps_hold_the_end_rows_and_the_predictor_moves_the_grip_rigidly() {
    let tube = dwcnt(AxialEnds::Open, 20.0, 6, WallPairs::Adjacent);
    let x = start(&tube);
    let clamp = Load::new(LoadKind::Compression, &tube, &x, 2).unwrap();
    let fixed = clamp.fixed().iter().filter(|&&f| f).count();
    // 2 rows at each end, 8 + 12 columns, 3 coordinates.
    assert_eq!(fixed, 2 * 2 * (8 + 12) * 3);
    let mut y = x.clone();
    clamp.predict(&mut y, 0.0, 0.01);
    let w = &tube.walls()[1];
    let top = w.rows() - 1;
    let dz = y[tube.dof_index(1, 3, top, 2)] - x[tube.dof_index(1, 3, top, 2)];
    let dz2 = y[tube.dof_index(1, 3, top - 1, 2)] - x[tube.dof_index(1, 3, top - 1, 2)];
    assert!((dz + 0.01 * clamp.length_a()).abs() < 1e-12);
    assert!((dz - dz2).abs() < 1e-12, "the grip translates rigidly");
    assert_eq!(y[tube.dof_index(1, 3, 1, 2)], x[tube.dof_index(1, 3, 1, 2)]);
    assert!(Load::new(LoadKind::Compression, &tube, &x, 0).is_err());
    assert!(Load::new(LoadKind::Compression, &tube, &x, 5).is_err());
}

#[test]
fn compression_steps_converge_and_the_reaction_is_the_energy_slope() {
    let tube = dwcnt(AxialEnds::Open, 30.0, 10, WallPairs::Adjacent);
    let mut x = start(&tube);
    let mut state = tube.state().unwrap();
    let opts = StepOptions {
        relax: RelaxOptions {
            gradient_rms_tolerance_ev_per_a: 1e-6,
            ..RelaxOptions::default()
        },
        max_halvings: 2,
        imperfection: None,
        ..StepOptions::default()
    };
    relax_free(&tube, &mut state, &mut x, &opts.relax).unwrap();
    let strains = [0.002, 0.004, 0.006];
    let run = step_load(
        &tube,
        state,
        x,
        LoadKind::Compression,
        2,
        &strains,
        &opts,
        &mut |_, _| {},
    )
    .unwrap();
    assert!(run.stopped.is_none(), "{:?}", run.stopped);
    let r = &run.records;
    assert_eq!(r.len(), 4);
    let l0 = run.length_a;
    for s in r.windows(2) {
        // dE/dDelta from the energies against the trapezoid of the reactions.
        let de = s[1].energy.total() - s[0].energy.total();
        let work = 0.5 * (s[0].reaction + s[1].reaction) * (s[1].load - s[0].load) * l0;
        println!(
            "strain {:.3}: E {:.6} eV, F {:.5} eV/A, work {:.6} vs dE {:.6}",
            s[1].load,
            s[1].energy.total(),
            s[1].reaction,
            work,
            de
        );
        assert!((de - work).abs() < 0.02 * de.abs(), "{de} vs {work}");
        assert!(s[1].converged);
    }
    // The reaction grows with the strain (REBO-II stiffens in compression, see
    // periodic_walls_under_axial_strain_match_the_exact_tube).
    assert!(r[1].reaction > 0.0);
    assert!(r[3].reaction > r[2].reaction);
    // Rest state: the free relaxation left no axial force on the grips.
    assert!(r[0].reaction.abs() < 1e-3 * r[1].reaction);
}

/// Uniform axial compression of periodic single walls against the exact homogeneous tube at
/// the same axial stretch (radius relaxed), and the exact tube against the flat-sheet formula
/// k = 2 pi R Y_s t: curvature stiffens small REBO-II tubes (printed with `--nocapture`).
#[test]
fn periodic_walls_under_axial_strain_match_the_exact_tube() {
    use cntqc::material::sheet::Sheet;
    use cntqc::material::tube::axially_stretched_tube;
    use cntqc::shell::{minimize, TubeObjective};
    use std::f64::consts::PI;
    let (rebo, a0) = material();
    let yt = Sheet::new(rebo.clone())
        .unwrap()
        .moduli(true)
        .unwrap()
        .young_2d_n_per_m
        / cntqc::units::N_PER_M_PER_EV_PER_A2;
    for n in [5u32, 10, 40] {
        let tube = Tube::new(vec![wall(n, 16, 4, AxialEnds::Periodic, 12.0)], None).unwrap();
        let chir = Chirality::new(n, n);
        let relaxed = relax_tube(rebo, *a0, chir).unwrap();
        let atoms = tube.walls()[0].atoms();
        let mut x = tube.cylinders(&[relaxed.radius_a], relaxed.axial_stretch);
        let t = tube.period_offset().unwrap();
        let mut state = tube.state().unwrap();
        let opts = RelaxOptions {
            gradient_rms_tolerance_ev_per_a: 1e-8,
            ..RelaxOptions::default()
        };
        relax_free(&tube, &mut state, &mut x, &opts).unwrap();
        let l0 = x[t + 2];
        let e0 = tube.energy(&x, &mut state).unwrap().total();
        let mut fixed = vec![false; x.len()];
        fixed[t + 2] = true;
        for eps in [0.0005, 0.002, 0.01] {
            let mut y = x.clone();
            for z in y.iter_mut().skip(2).step_by(3) {
                *z *= 1.0 - eps;
            }
            let mut obj = TubeObjective::new(&tube, tube.state().unwrap());
            minimize(&mut obj, &mut y, Some(&fixed), &opts).unwrap();
            let de = tube.energy(&y, &mut tube.state().unwrap()).unwrap().total() - e0;
            let exact =
                axially_stretched_tube(rebo, *a0, chir, relaxed.axial_stretch * (1.0 - eps))
                    .unwrap();
            let de_exact = (exact.energy_per_atom_ev - relaxed.energy_per_atom_ev) * atoms;
            let k = 2.0 * de_exact / (l0 * eps * eps);
            let flat = 2.0 * PI * yt * relaxed.radius_a;
            println!(
                "({n},{n}) strain {eps}: shell dE {de:.6e} eV, exact {de_exact:.6e} ({:+.2e}); \
                 secant k {k:.1} eV/A vs 2 pi R Y_s t {flat:.1} ({:+.2} %)",
                de / de_exact - 1.0,
                100.0 * (k / flat - 1.0)
            );
            assert!((de / de_exact - 1.0).abs() < 5e-5, "{de} vs {de_exact}");
        }
    }
}

#[test]
fn a_nan_in_the_state_is_a_clear_error_not_a_silent_result() {
    use cntqc::shell::{minimize, TubeObjective};
    let tube = dwcnt(AxialEnds::Open, 20.0, 6, WallPairs::Adjacent);
    let mut x = start(&tube);
    x[7] = f64::NAN;
    let mut obj = TubeObjective::new(&tube, tube.state().unwrap());
    let err = minimize(&mut obj, &mut x, None, &RelaxOptions::default()).unwrap_err();
    let msg = err.to_string();
    println!("NaN DOF: {msg}");
    assert!(
        msg.contains("wall 0") && msg.contains("non-finite"),
        "{msg}"
    );
    // A collapsed wall (all control points on the axis) names the wall and the element.
    let mut y = start(&tube);
    for v in y.iter_mut().take(3 * tube.walls()[0].control_points()) {
        *v = 0.0;
    }
    let err = tube
        .energy(&y, &mut tube.state().unwrap())
        .unwrap_err()
        .to_string();
    println!("collapsed wall: {err}");
    assert!(err.contains("wall 0") && err.contains("element"), "{err}");
}

#[test]
fn vdw_gradient_with_many_periodic_images_matches_central_differences() {
    use cntqc::shell::VdwPair;
    // A 5 A period: |k| <= ceil(11 / 5) = 3 images each side. The vdW term alone, so that
    // the intra-wall gradient cannot hide an image or dE/dT error.
    let a = wall(5, 8, 2, AxialEnds::Periodic, 5.0);
    let b = wall(10, 12, 2, AxialEnds::Periodic, 5.0);
    let (r5, s5) = exact_radius(5);
    let (r10, _) = exact_radius(10);
    let mut xa = a.cylinder(r5, s5);
    let mut xb = b.cylinder(r10, s5);
    perturb(&mut xa, 0.05, 21);
    perturb(&mut xb, 0.05, 22);
    // Both walls share one period, as in a Tube.
    let ta = a.period_offset().unwrap();
    let tb = b.period_offset().unwrap();
    let t: Vec<f64> = xa[ta..ta + 3].to_vec();
    xb[tb..tb + 3].copy_from_slice(&t);
    let mut vdw = VdwPair::new(LennardJones::default(), 1.0)
        .unwrap()
        .with_quadrature([3, 3]);
    let (mut ga, mut gb) = (vec![0.0; xa.len()], vec![0.0; xb.len()]);
    let e = vdw
        .energy_gradient_into(&a, &xa, &b, &xb, &mut ga, &mut gb)
        .unwrap();
    assert!(e < -0.5, "{e}");
    let gmax = ga.iter().chain(&gb).fold(0.0f64, |m, v| m.max(v.abs()));
    let h = 1e-4;
    let mut worst = 0.0f64;
    let energy = |xa: &[f64], xb: &[f64]| {
        VdwPair::new(LennardJones::default(), 1.0)
            .unwrap()
            .with_quadrature([3, 3])
            .energy(&a, xa, &b, xb)
            .unwrap()
    };
    let mut rng = Rng::new(5);
    for _ in 0..30 {
        let i = ((rng.sym() * 0.5 + 0.5) * (3 * a.control_points()) as f64) as usize;
        let fd = |d: f64| {
            let mut y = xa.clone();
            y[i] += d;
            energy(&y, &xb)
        };
        let g = (8.0 * (fd(h) - fd(-h)) - (fd(2.0 * h) - fd(-2.0 * h))) / (12.0 * h);
        worst = worst.max((ga[i] - g).abs() / gmax);
    }
    // dE/dT: move the shared period of both walls together.
    for d in 0..3 {
        let fd = |dd: f64| {
            let (mut ya, mut yb) = (xa.clone(), xb.clone());
            ya[ta + d] += dd;
            yb[tb + d] += dd;
            energy(&ya, &yb)
        };
        let g = (8.0 * (fd(h) - fd(-h)) - (fd(2.0 * h) - fd(-2.0 * h))) / (12.0 * h);
        worst = worst.max((ga[ta + d] + gb[tb + d] - g).abs() / gmax);
    }
    println!("vdW with 3 images each side: max |g - g_fd| / max|g| = {worst:.2e}");
    assert!(worst < 1e-6, "{worst}");
}

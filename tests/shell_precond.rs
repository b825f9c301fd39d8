//! The shell preconditioner and the preconditioned L-BFGS (`src/shell/precond.rs`,
//! `src/shell/plbfgs.rs`): P^-1 is symmetric positive definite on the free DOFs and zero on
//! the held ones, and a preconditioned load path reaches the same equilibria as plain
//! L-BFGS (to 1e-6 relative at 1e-7 eV/A) in fewer evaluations; searches for unstable modes
//! on a stable path find none and leave the equilibria as they are.

mod common;

use cntqc::potential::Cutoff;
use cntqc::scene::run::run_scene;
use cntqc::scene::{LoadingSpec, Scene};
use cntqc::shell::loading::relax_free;
use cntqc::shell::precond::ShellPreconditioner;
use cntqc::shell::{PreconditionerKind, VdwModel};
use common::Rng;
use std::path::Path;

fn scene(model: VdwModel, pc: PreconditionerKind) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/dwcnt_compression.json");
    let mut s = Scene::load(&path).unwrap();
    s.length_a = 30.0;
    s.mesh.span_a = 3.0;
    s.vdw.as_mut().unwrap().model = model;
    s.solver.preconditioner = pc;
    // Tight tolerances for both the relaxed reference and the steps: the energies are
    // relative to each run's own relaxed state.
    s.solver.gradient_rms_tolerance_ev_per_a = 1e-7;
    s.solver.relax_tolerance_ev_per_a = 1e-7;
    s.loading = LoadingSpec::Compression {
        max_strain: 0.01,
        steps: 2,
    };
    s.imperfection = None;
    s
}

/// P^-1 is applied in single precision (`src/shell/precond.rs`, `values`), so symmetry holds
/// to f32 round-off (measured 1e-9 to 4e-8 relative with DOFs held, up to 3e-6 without,
/// where the rigid-body modes are only regularised), asserted at 1e-5; with DOFs held,
/// u = P^-1 g solves (B + shift I) u = g, B the assembled operator, to a relative residual
/// of 5e-7 to 2.1e-6 (measured), asserted at 1e-5.
#[test]
fn inverse_is_symmetric_positive_definite_and_respects_held_dofs() {
    let s = scene(VdwModel::Local, PreconditionerKind::Shell);
    let (tube, mut x) = common::scene_tube(&s);
    let mut state = tube.state().unwrap();
    relax_free(&tube, &mut state, &mut x, &s.relax_options()).unwrap();
    let n = x.len();
    let fixed: Vec<bool> = (0..n).map(|i| i < 3 * 40 || i % 7 == 0).collect();
    for mask in [None, Some(&fixed[..])] {
        let p = ShellPreconditioner::new(&tube, &x, mask).unwrap();
        let mut rng = Rng::new(3);
        let vec = |rng: &mut Rng| -> Vec<f64> {
            (0..n)
                .map(|i| {
                    if mask.is_some_and(|m| m[i]) {
                        0.0
                    } else {
                        rng.sym()
                    }
                })
                .collect()
        };
        for _ in 0..5 {
            let (u, v) = (vec(&mut rng), vec(&mut rng));
            let (pu, pv) = (p.apply(&u), p.apply(&v));
            let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
            let (uv, vu) = (dot(&u, &pv), dot(&v, &pu));
            let asymmetry = (uv - vu).abs() / uv.abs().max(dot(&u, &pu));
            println!("mask {}: asymmetry {asymmetry:.1e}", mask.is_some());
            assert!(asymmetry < 1e-5, "{uv} vs {vu}");
            assert!(dot(&u, &pu) > 0.0);
            if let Some(m) = mask {
                assert!(pu.iter().zip(m).all(|(z, &f)| !f || *z == 0.0));
                let bu = ShellPreconditioner::operator_product(&tube, &x, 0.0, 0.0, &pu).unwrap();
                let shift = p.regularisation();
                let (mut r2, mut g2) = (0.0, 0.0);
                for i in (0..n).filter(|&i| !m[i]) {
                    r2 += (bu[i] + shift * pu[i] - u[i]).powi(2);
                    g2 += u[i] * u[i];
                }
                let residual = (r2 / g2).sqrt();
                println!("residual of P u = g: {residual:.1e}");
                assert!(residual < 1e-5, "relative residual {residual:e}");
            }
        }
    }
}

#[test]
fn preconditioned_path_matches_plain_lbfgs_with_fewer_evaluations() {
    let rebo = common::rebo(Cutoff::MtbG2);
    let path = Path::new("test");
    let plain = run_scene(
        &scene(VdwModel::Exact, PreconditionerKind::None),
        path,
        &rebo,
        &mut |_| {},
    )
    .unwrap();
    let pre = run_scene(
        &scene(VdwModel::Exact, PreconditionerKind::Shell),
        path,
        &rebo,
        &mut |_| {},
    )
    .unwrap();
    let evals = |r: &cntqc::scene::run::SceneResult| -> usize {
        r.run.records.iter().map(|s| s.evaluations).sum::<usize>() + r.relax.evaluations
    };
    for (a, b) in plain.run.records.iter().zip(&pre.run.records).skip(1) {
        let rel = (a.energy.total() - b.energy.total()).abs() / a.energy.total().abs();
        println!(
            "strain {:.4}: plain {:.8} eV ({} evaluations), preconditioned {:.8} eV ({}), rel {rel:.1e}",
            a.load,
            a.energy.total(),
            a.evaluations,
            b.energy.total(),
            b.evaluations
        );
        assert!(rel < 1e-6, "{rel}");
    }
    println!(
        "free relaxation: plain {} evaluations, preconditioned {}; total {} vs {}",
        plain.relax.evaluations,
        pre.relax.evaluations,
        evals(&plain),
        evals(&pre)
    );
    // Measured 30 against 162 (76 before the rigid-body motions were projected out of the
    // free relaxation's P^-1, which took 150 evaluations with the band ordering).
    assert!(evals(&pre) * 3 < evals(&plain));
}

/// The escape from unstable states (`solver.escape`, src/shell/escape.rs) on a stable load
/// path: forced to look at every rebuild (every 3 iterations), it finds every lowest mode
/// stable, takes no step and so ends on the same equilibria as the run without it, at the
/// cost of its Lanczos evaluations (recorded in the steps).
#[test]
fn escape_searches_on_a_stable_path_change_nothing_but_the_evaluations() {
    let rebo = common::rebo(Cutoff::MtbG2);
    let path = Path::new("test");
    let with = |escape: bool| {
        let mut s = scene(VdwModel::Local, PreconditionerKind::Shell);
        s.solver.refresh_preconditioner_after = 3;
        s.solver.escape = escape.then(cntqc::shell::escape::EscapeOptions::default);
        run_scene(&s, path, &rebo, &mut |_| {}).unwrap()
    };
    let (off, on) = (with(false), with(true));
    let mut searched = 0;
    for (a, b) in off.run.records.iter().zip(&on.run.records).skip(1) {
        let rel = (a.energy.total() - b.energy.total()).abs() / a.energy.total().abs();
        println!(
            "strain {:.4}: {:.8} eV ({} evaluations) vs with searches {:.8} eV ({}, lowest curvature {:.3e}, {} escapes)",
            a.load,
            a.energy.total(),
            a.evaluations,
            b.energy.total(),
            b.evaluations,
            b.lowest_curvature,
            b.escapes
        );
        assert!(rel < 1e-6, "{rel}");
        assert_eq!(b.escapes, 0);
        assert!(a.lowest_curvature.is_nan());
        if b.lowest_curvature.is_finite() {
            searched += 1;
            assert!(b.lowest_curvature > 0.0, "{}", b.lowest_curvature);
            assert!(b.evaluations > a.evaluations);
        }
    }
    assert!(searched > 0, "no step ran long enough to search");
}

/// A rebuild at a new geometry reuses the symbolic factorisation (the pattern depends on the
/// tube and the mask only) and gives the same P^-1 as a fresh build there; the ordering is
/// the one with the smaller factor: the axial band on a tube long against its girth, AMD on
/// a short one.
#[test]
fn rebuild_reuses_the_symbolic_factorisation_and_the_smaller_factor_is_chosen() {
    use cntqc::shell::precond::Ordering;
    let mut fills = Vec::new();
    // A (30,30)/(35,35) ring 9 A long (girth 130-150 A), and the DWCNT 60 A long.
    for (walls, length_a) in [
        (vec![[30, 30], [35, 35]], 9.0),
        (vec![[5, 5], [10, 10]], 60.0),
    ] {
        let mut s = scene(VdwModel::Local, PreconditionerKind::Shell);
        s.walls = walls;
        s.length_a = length_a;
        let (tube, x) = common::scene_tube(&s);
        let n = x.len();
        let fixed: Vec<bool> = (0..n).map(|i| i < 3 * 40).collect();
        let p = ShellPreconditioner::new(&tube, &x, Some(&fixed)).unwrap();
        let mut rng = Rng::new(5);
        let y: Vec<f64> = x.iter().map(|v| v + 0.05 * rng.sym()).collect();
        let again = p.rebuild(&tube, &y, Some(&fixed), 0.0, 0.0).unwrap();
        let fresh = ShellPreconditioner::new(&tube, &y, Some(&fixed)).unwrap();
        assert!(again.shares_symbolic(&p) && !fresh.shares_symbolic(&p));
        assert_eq!(again.ordering(), fresh.ordering());
        let g: Vec<f64> = (0..n)
            .map(|i| if fixed[i] { 0.0 } else { rng.sym() })
            .collect();
        let (a, b, c) = (again.apply(&g), fresh.apply(&g), p.apply(&g));
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let diff = |u: &[f64], v: &[f64]| {
            norm(&u.iter().zip(v).map(|(x, y)| x - y).collect::<Vec<_>>()) / norm(v)
        };
        println!(
            "L = {length_a} A: {:?}, {} nonzeros in L; rebuild vs fresh {:.1e}, vs the old geometry {:.1e}",
            p.ordering(),
            p.factor_nonzeros(),
            diff(&a, &b),
            diff(&c, &b)
        );
        assert!(diff(&a, &b) < 1e-12, "rebuild differs from a fresh build");
        assert!(diff(&c, &b) > 1e-6, "the geometry change did not reach P");
        fills.push(p.ordering());
    }
    assert_eq!(fills, [Ordering::Amd, Ordering::AxialBand]);
}

/// P is assembled in parallel (walls, ranges of rows) with every block summing its terms
/// in one order, so it is the same to the last bit on one thread and on three; a rebuild
/// under other fixed DOFs keeps the node pattern (not the symbolic factorisation) and
/// equals a fresh build. On the DWCNT with its vdW springs and a tube with sp3 bridges.
#[test]
fn assembly_does_not_depend_on_the_threads_and_rebuilds_across_masks() {
    let mut s = scene(VdwModel::Local, PreconditionerKind::Shell);
    s.bridges = Some(
        serde_json::from_value(
            serde_json::json!({"type": "sp3", "density": 0.02, "params": "paper"}),
        )
        .unwrap(),
    );
    let (tube, x) = common::scene_tube(&s);
    let n = x.len();
    let fixed: Vec<bool> = (0..n).map(|i| i < 3 * 40).collect();
    let mut rng = Rng::new(9);
    let y: Vec<f64> = x.iter().map(|v| v + 0.03 * rng.sym()).collect();
    let g: Vec<f64> = (0..n)
        .map(|i| if fixed[i] { 0.0 } else { rng.sym() })
        .collect();
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let p = ShellPreconditioner::new(&tube, &y, Some(&fixed)).unwrap();
                let b = ShellPreconditioner::operator_product(&tube, &y, 0.5, 0.0, &g).unwrap();
                (p.apply(&g), b)
            })
    };
    let same_bits = |u: &[f64], v: &[f64]| u.iter().zip(v).all(|(a, b)| a.to_bits() == b.to_bits());
    let (one, three) = (on(1), on(3));
    assert!(same_bits(&one.0, &three.0), "P^-1 g depends on the threads");
    assert!(same_bits(&one.1, &three.1), "B u depends on the threads");
    let free = ShellPreconditioner::new(&tube, &x, None).unwrap();
    let again = free.rebuild(&tube, &y, Some(&fixed), 0.0, 0.0).unwrap();
    let fresh = ShellPreconditioner::new(&tube, &y, Some(&fixed)).unwrap();
    assert!(!again.shares_symbolic(&free));
    assert!(
        same_bits(&again.apply(&g), &fresh.apply(&g)),
        "a rebuild under other fixed DOFs differs from a fresh build"
    );
}

/// The initial-stress stiffness of P is the exact stress part of the Hessian of the linear
/// membrane energy E_lin = sum w (1/2) E : A : E, E = (C - I) / 2, that P's membrane rows
/// linearise: along any direction u, u^T (P(1) - P(0)) u = d^2 E_lin(x + t u)/dt^2 at 0
/// minus the material part sum w dE : A : dE. The second derivative comes from a five-point
/// stencil, exact for E_lin(x + t u), a quartic in t. On a compressed, sheared DWCNT.
#[test]
fn initial_stress_stiffness_is_the_stress_part_of_the_membrane_hessian() {
    use cntqc::shell::precond::{POISSON, YOUNG_2D_EV_PER_A2};
    use cntqc::shell::wall::point_kinematics;
    let s = scene(VdwModel::Local, PreconditionerKind::Shell);
    let (tube, x0) = common::scene_tube(&s);
    let mut rng = Rng::new(11);
    // 3 % axial compression, a twist-like shear and noise.
    let x: Vec<f64> = x0
        .chunks(3)
        .flat_map(|p| {
            let z = 0.97 * p[2];
            [p[0] - 0.01 * z * p[1], p[1] + 0.01 * z * p[0], z]
        })
        .map(|v| v + 0.01 * rng.sym())
        .collect();
    let ym = YOUNG_2D_EV_PER_A2 / (1.0 - POISSON * POISSON);
    let a = [
        [ym, ym * POISSON, 0.0],
        [ym * POISSON, ym, 0.0],
        [0.0, 0.0, ym * 0.5 * (1.0 - POISSON)],
    ];
    let quad = |e: [f64; 3], f: [f64; 3]| -> f64 {
        (0..3)
            .map(|i| (0..3).map(|j| e[i] * a[i][j] * f[j]).sum::<f64>())
            .sum()
    };
    // E_lin at y, and the material part along u at y.
    let membrane = |y: &[f64], u: &[f64]| -> (f64, f64) {
        let (mut energy, mut material) = (0.0, 0.0);
        for (i, wall) in tube.walls().iter().enumerate() {
            let (dy, du) = (tube.wall_dofs(i, y), tube.wall_dofs(i, u));
            for e in 0..wall.elements().len() {
                let (ye, ue) = (wall.gather(e, &dy), wall.gather(e, &du));
                for qp in wall.element_points(e) {
                    let geo = point_kinematics(qp, &ye).unwrap();
                    let [x1, x2] = geo.tangents;
                    let (mut u1, mut u2) = (ue[0] * 0.0, ue[0] * 0.0);
                    for (k, uk) in ue.iter().enumerate() {
                        u1 += uk * qp.grad[k][0];
                        u2 += uk * qp.grad[k][1];
                    }
                    let strain = [
                        0.5 * (x1.dot(&x1) - 1.0),
                        0.5 * (x2.dot(&x2) - 1.0),
                        x1.dot(&x2),
                    ];
                    let d = [x1.dot(&u1), x2.dot(&u2), x1.dot(&u2) + x2.dot(&u1)];
                    energy += qp.weight * 0.5 * quad(strain, strain);
                    material += qp.weight * quad(d, d);
                }
            }
        }
        (energy, material)
    };
    for trial in 0..3 {
        let u: Vec<f64> = (0..x.len()).map(|_| rng.sym()).collect();
        let h = 1e-3;
        let at = |t: f64| -> f64 {
            let y: Vec<f64> = x.iter().zip(&u).map(|(a, b)| a + t * b).collect();
            membrane(&y, &u).0
        };
        let second = (-at(2.0 * h) + 16.0 * at(h) - 30.0 * at(0.0) + 16.0 * at(-h) - at(-2.0 * h))
            / (12.0 * h * h);
        let stress_part = second - membrane(&x, &u).1;
        let p1 = ShellPreconditioner::quadratic_form(&tube, &x, 1.0, 0.0, &u).unwrap();
        let p0 = ShellPreconditioner::quadratic_form(&tube, &x, 0.0, 0.0, &u).unwrap();
        let half = ShellPreconditioner::quadratic_form(&tube, &x, 0.5, 0.0, &u).unwrap();
        let geo = p1 - p0;
        let rel = (geo - stress_part).abs() / stress_part.abs();
        println!(
            "direction {trial}: u^T K_sigma u = {geo:.6e} (P), {stress_part:.6e} (stencil), rel {rel:.1e}; u^T P(0) u = {p0:.4e}"
        );
        assert!(rel < 1e-6, "{rel}");
        assert!(((half - p0) - 0.5 * geo).abs() < 1e-9 * p0.abs());
    }
}

/// Under mild compression the full initial-stress share keeps P positive definite; far
/// past the shell's buckling strain it does not, and the factor falls back to a smaller
/// share (halved, then none) instead of failing.
#[test]
fn stressed_preconditioner_falls_back_where_it_is_indefinite() {
    let s = scene(VdwModel::Local, PreconditionerKind::Shell);
    let (tube, x0) = common::scene_tube(&s);
    // The scene's grips: both ends of every wall held (with a free inner wall its sliding
    // and twist would be held by the regularisation alone, and any stress would tip them).
    let grips =
        cntqc::shell::loads::Load::new(cntqc::shell::loads::LoadKind::Compression, &tube, &x0, 2)
            .unwrap();
    let fixed = grips.fixed().to_vec();
    let squeeze = |f: f64| -> Vec<f64> {
        let mut x = x0.clone();
        grips.predict(&mut x, 0.0, f);
        x
    };
    let mild = ShellPreconditioner::with_stress(&tube, &squeeze(0.01), Some(&fixed), 1.0).unwrap();
    let hard = ShellPreconditioner::with_stress(&tube, &squeeze(0.4), Some(&fixed), 1.0).unwrap();
    println!(
        "share carried: {} at 1 % compression, {} at 40 %",
        mild.stress_share(),
        hard.stress_share()
    );
    assert_eq!(mild.stress_share(), 1.0);
    assert!(hard.stress_share() < 1.0);
    assert!(ShellPreconditioner::with_stress(&tube, &x0, None, 1.5).is_err());
}

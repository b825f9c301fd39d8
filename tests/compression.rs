//! Compression validations of the shell solver (PHYSICS.md section 7): pre-buckling
//! stiffness of the DWCNT and of the 10-wall tube against the exact homogeneous tubes
//! (LAMMPS-confirmed, `tests/fixtures/lammps/tube_strain_mtb-g2.json`) and against the flat
//! formula 2 pi Y_s t sum R_i; run with `--nocapture` for the numbers.

mod common;

use cntqc::potential::Cutoff;
use cntqc::scene::run::{run_scene, SceneResult};
use cntqc::scene::{LoadingSpec, Scene};
use cntqc::units::NN_PER_EV_PER_A;
use std::path::{Path, PathBuf};

fn scene(name: &str) -> (Scene, PathBuf) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name);
    (Scene::load(&path).unwrap(), path)
}

fn run(scene: &Scene, path: &Path) -> SceneResult {
    let rebo = common::rebo(Cutoff::MtbG2);
    let r = run_scene(scene, path, &rebo, &mut |_| {}).unwrap();
    assert!(r.run.stopped.is_none(), "{:?}", r.run.stopped);
    r
}

/// (grip stiffness, middle-half stiffness, exact tubes, flat formula), eV/A.
fn report(label: &str, r: &SceneResult) -> (f64, f64, f64, f64) {
    let s = &r.summary;
    let k = s.initial_rigidity.unwrap();
    let km = s.mid_rigidity.unwrap();
    println!(
        "{label}: middle-half stiffness {km:.1} eV/A; exact tubes {:+.2} %, flat formula {:+.2} %",
        100.0 * (km / s.exact_rigidity - 1.0),
        100.0 * (km / s.flat_formula_rigidity - 1.0)
    );
    println!(
        "{label}: k = {k:.1} eV/A ({:.0} nN); exact tubes {:.1} ({:+.2} %); 2 pi Y_s t sum R {:.1} ({:.0} nN, {:+.2} %); {} DOFs, {:.2} s per step, {:.1} ms per evaluation",
        k * NN_PER_EV_PER_A,
        s.exact_rigidity,
        100.0 * (k / s.exact_rigidity - 1.0),
        s.flat_formula_rigidity,
        s.flat_formula_rigidity * NN_PER_EV_PER_A,
        100.0 * (k / s.flat_formula_rigidity - 1.0),
        s.dofs,
        s.seconds_per_step,
        1e3 * s.seconds_per_evaluation,
    );
    (k, km, s.exact_rigidity, s.flat_formula_rigidity)
}

/// The committed scene, stopped at 0.75 % strain (pre-buckling) with three steps.
fn prebuckling(mut s: Scene) -> Scene {
    s.loading = LoadingSpec::Compression {
        max_strain: 0.0075,
        steps: 3,
    };
    s.imperfection = None;
    s
}

#[test]
fn dwcnt_prebuckling_stiffness_matches_the_exact_tubes_within_3_percent() {
    let (s, path) = scene("dwcnt_compression.json");
    let r = run(&prebuckling(s), &path);
    let (k, km, exact, flat) = report("DWCNT 6 nm", &r);
    // The two grips' reactions balance (translation invariance), up to the residual forces
    // on the free DOFs at the stopping test (their axial sum). Measured 1e-6 of the
    // reaction, asserted 1e-5 (5e-11 while P^-1 was applied in double precision: a
    // preconditioned step then undershot the tolerance by more).
    for rec in r.run.records.iter().filter(|x| x.load > 0.0) {
        let imbalance = (rec.reaction - rec.reaction_bottom).abs() / rec.reaction.abs();
        println!(
            "strain {:.4}: top {:.4} eV/A, bottom {:.4} eV/A, imbalance {imbalance:.1e}",
            rec.load, rec.reaction, rec.reaction_bottom
        );
        assert!(rec.converged && imbalance < 1e-5, "{imbalance}");
    }
    // The middle half is the tube itself: the exact tubes to discretisation error.
    assert!((km / exact - 1.0).abs() < 0.01, "{km} vs {exact}");
    // Grip to grip, the clamped end zones stiffen the short tube a little, never soften it.
    assert!(k > exact && k / exact - 1.0 < 0.03, "{k} vs {exact}");
    // Curvature stiffening of REBO-II's small walls (LAMMPS: +12.2 % for (5,5), +5.7 %
    // for (10,10)) puts the flat formula 5-12 % low for this tube.
    assert!(km / flat > 1.05 && km / flat < 1.12, "{}", km / flat);
}

#[test]
fn mwcnt10_prebuckling_stiffness_matches_the_exact_tubes_and_the_flat_formula_within_3_percent() {
    let (mut s, path) = scene("mwcnt10_compression_5a.json");
    // 6 nm instead of 34: the middle-half stiffness does not depend on the length. The
    // scene's 5 A spans with the local vdW model (the exact double integral aliases on such
    // spans: +3.5 % stiffness for a (45,45)/(50,50) pair; the local model has no samples to
    // alias) and the shell preconditioner.
    s.length_a = 60.0;
    let r = run(&prebuckling(s), &path);
    let (k, km, exact, flat) = report("10-wall 6 nm", &r);
    // Measured with all wall pairs: +0.00 % from the exact isolated tubes. (With adjacent
    // pairs only it was +1.2 to +1.7 %: dropping the next-nearest walls is not neutral.)
    assert!((km / exact - 1.0).abs() < 0.03, "{km} vs {exact}");
    // PHYSICS.md section 7: within 3 % of 2 pi Y_s t sum R_i. Measured +1.37 %, which is
    // REBO-II's curvature stiffening of the small walls (exact tubes, confirmed by LAMMPS).
    assert!((km / flat - 1.0).abs() < 0.03, "{km} vs {flat}");
    assert!(k > km);
    println!(
        "flat formula {:.3e} nN (PHYSICS.md: ~2.86e4 nN)",
        flat * NN_PER_EV_PER_A
    );
    // PHYSICS.md section 4: measure what the next-nearest walls contribute before skipping
    // them. At the relaxed state, the scene's pairs (all) against adjacent ones only:
    assert_eq!(r.tube.vdw().unwrap().pairs, cntqc::shell::WallPairs::All);
    let (mut adjacent, _) = scene("mwcnt10_compression_5a.json");
    adjacent.length_a = 60.0;
    adjacent.vdw.as_mut().unwrap().pairs = cntqc::shell::WallPairs::Adjacent;
    let rebo = common::rebo(Cutoff::MtbG2);
    let tube_adj = adjacent.build(&rebo, r.a0, &path).unwrap();
    let e_adj = tube_adj
        .energy(&r.relaxed_dofs, &mut tube_adj.state().unwrap())
        .unwrap();
    let e_all = r
        .tube
        .energy(&r.relaxed_dofs, &mut r.tube.state().unwrap())
        .unwrap();
    let share = e_all.vdw_ev / e_adj.vdw_ev - 1.0;
    println!(
        "vdW at rest: adjacent pairs {:.4} eV, all pairs {:.4} eV: the others add {:+.3} %",
        e_adj.vdw_ev,
        e_all.vdw_ev,
        100.0 * share
    );
    // Walls two apart (6.8 A) sit inside the 10 A cutoff and add about 6 % of the binding:
    // not negligible, hence `all` in the scene and as the default.
    assert!(share > 0.03 && share < 0.10, "{share}");
}

/// A clamped (20,20) tube of 4 nm compressed by 1 % in one step, no vdW: its energy on a
/// mesh of `span` A around and in the middle, with end spans of `end` A if given.
fn clamped_energy(span: f64, end: Option<f64>) -> (f64, usize) {
    let json = format!(
        r#"{{"name": "graded", "walls": [[20, 20]], "length_a": 40.0,
        "mesh": {{"span_a": {span}, "quadrature": [2, 2] {} }},
        "vdw": null, "boundary": {{"clamped_rows": 2}},
        "loading": {{"kind": "compression", "max_strain": 0.01, "steps": 1}},
        "solver": {{"gradient_rms_tolerance_ev_per_a": 1e-6, "relax_tolerance_ev_per_a": 1e-6,
                    "max_iterations": 20000, "preconditioner": "shell"}},
        "output": {{"vtu_every": 0}} }}"#,
        end.map_or(String::new(), |e| format!(
            r#", "end_span_a": {e}, "end_zone_a": 12"#
        ))
    );
    let path = Path::new("graded.json");
    let s = Scene::parse(&json, path).unwrap();
    let r = run(&s, path);
    (r.run.records.last().unwrap().energy.total(), r.summary.dofs)
}

#[test]
fn graded_ends_resolve_the_boundary_layer_of_a_clamped_edge() {
    // A clamped edge holds the wall's radius against the Poisson expansion of compression:
    // a bending boundary layer a few A long (sqrt(R t_b) / (3 (1 - nu^2))^(1/4) = 2.8 A for
    // R = 13.6 A), which a uniform coarse mesh smears over its first span, stiffening the
    // tube in proportion to h / L (on the 10-wall 6 nm piece: +1.8 % at 6 A spans, halved
    // on a 12 nm piece). End spans of 1 A remove that error at a few more rows.
    let (reference, n_ref) = clamped_energy(1.5, Some(0.4));
    let (uniform, n_uni) = clamped_energy(6.0, None);
    let (graded, n_gr) = clamped_energy(6.0, Some(1.0));
    let (fine, n_fine) = clamped_energy(1.5, None);
    let err = |e: f64| e / reference - 1.0;
    println!(
        "clamped (20,20), 4 nm, 1 %: reference (1.5 A, ends 0.4 A, {n_ref} DOFs) {reference:.6} eV; \
         6 A uniform ({n_uni} DOFs) {:+.3} %, 6 A with 1 A ends ({n_gr} DOFs) {:+.3} %, \
         1.5 A uniform ({n_fine} DOFs) {:+.3} %",
        100.0 * err(uniform),
        100.0 * err(graded),
        100.0 * err(fine)
    );
    assert!(err(uniform) > 0.0 && err(graded).abs() < 0.25 * err(uniform));
    assert!(err(graded).abs() < err(fine).abs());
}

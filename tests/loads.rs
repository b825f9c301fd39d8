//! Loads (compression, torsion, bending; `cntqc::shell::loads`): the generalised force is
//! the energy's slope along the grips' motion (central differences), the grips balance at
//! an equilibrium, the exact-tube torsional rigidity against its step study and the flat
//! formula, and the pre-buckling torsional and bending rigidities of the DWCNT and the
//! 10-wall tube against the sums of the exact tubes (PHYSICS.md section 7). Run with
//! `--nocapture` for the numbers.

mod common;

use std::path::{Path, PathBuf};

use cntqc::lattice::Chirality;
use cntqc::material::tube::relax_tube;
use cntqc::potential::Cutoff;
use cntqc::scene::run::{exact_tube_torsion, run_scene, SceneResult, EXACT_SHEAR_STEP};
use cntqc::scene::{LoadingSpec, Scene};
use cntqc::shell::loads::{Load, LoadKind};
use cntqc::units::NN_NM2_PER_EV_A;
use common::Rng;

fn scene(name: &str) -> (Scene, PathBuf) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name);
    (Scene::load(&path).unwrap(), path)
}

const KINDS: [(LoadKind, f64); 3] = [
    (LoadKind::Compression, 0.01),
    (LoadKind::Torsion, 0.004),
    (LoadKind::Bending, 0.004),
];

#[test]
fn the_reaction_is_the_energy_slope_along_the_grip_motion() {
    // A short DWCNT, noisy so that no symmetry helps, grips placed at a finite load.
    let (mut s, _) = scene("dwcnt_compression.json");
    s.length_a = 30.0;
    s.mesh.span_a = 3.0;
    let (tube, x0) = common::scene_tube(&s);
    let mut rng = Rng::new(7);
    let noisy: Vec<f64> = x0.iter().map(|v| v + 0.02 * rng.sym()).collect();
    for (kind, lambda) in KINDS {
        let load = Load::new(kind, &tube, &noisy, 2).unwrap();
        let placed = |l: f64| {
            let mut x = noisy.clone();
            load.place_grips(&mut x, l);
            x
        };
        let mut state = tube.state().unwrap();
        let x = placed(lambda);
        let mut grad = vec![0.0; x.len()];
        tube.energy_gradient(&x, &mut state, &mut grad).unwrap();
        let reaction = load.reaction(&grad, lambda);
        let h = 1e-4 * lambda;
        let mut e = |l: f64| tube.energy(&placed(l), &mut state).unwrap().total();
        let slope = (e(lambda + h) - e(lambda - h)) / (2.0 * h) / load.length_a();
        let rel = (reaction - slope).abs() / slope.abs();
        println!("{kind:?} at {lambda}: reaction {reaction:.8e}, slope {slope:.8e}, rel {rel:.1e}");
        assert!(rel < 1e-6, "{kind:?}: {reaction} vs {slope}");
    }
}

#[test]
fn predict_then_place_is_continuous_at_the_grips_and_exact_for_the_affine_map() {
    // Predicting from 0 to lambda and on to 2 lambda equals predicting from 0 to 2 lambda
    // (the affine maps compose), and the grips end where place_grips puts them.
    let (mut s, _) = scene("dwcnt_compression.json");
    s.length_a = 30.0;
    let (tube, x0) = common::scene_tube(&s);
    for (kind, lambda) in KINDS {
        let load = Load::new(kind, &tube, &x0, 2).unwrap();
        let mut two = x0.clone();
        load.predict(&mut two, 0.0, lambda);
        load.predict(&mut two, lambda, 2.0 * lambda);
        let mut one = x0.clone();
        load.predict(&mut one, 0.0, 2.0 * lambda);
        let worst = two
            .iter()
            .zip(&one)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-10, "{kind:?}: {worst}");
        let mut placed = one.clone();
        load.place_grips(&mut placed, 2.0 * lambda);
        assert_eq!(placed, one);
        // The predicted tube is at the load it was sent to, on its middle half too.
        let mid = load.mid_load(&one);
        println!("{kind:?}: mid-half load {mid:.6e} for {:.6e}", 2.0 * lambda);
        assert!((mid / (2.0 * lambda) - 1.0).abs() < 1e-3, "{kind:?}: {mid}");
    }
}

#[test]
fn exact_tube_torsional_rigidity_is_converged_in_its_step_and_near_the_flat_formula() {
    let (rebo, a0) = common::mtb_g2_material();
    let moduli = cntqc::material::sheet::Sheet::with_bond_length(rebo.clone(), *a0)
        .moduli(true)
        .unwrap();
    let gt = moduli.young_2d_n_per_m
        / cntqc::units::N_PER_M_PER_EV_PER_A2
        / (2.0 * (1.0 + moduli.poisson));
    let mut previous = f64::INFINITY;
    // Measured excesses over the flat formula (README), asserted to 0.5 points.
    for (n, measured) in [
        (5, 0.5895),
        (10, 0.2792),
        (20, 0.0864),
        (40, 0.0229),
        (80, 0.0058),
    ] {
        let chir = Chirality::new(n, n);
        let t = relax_tube(rebo, *a0, chir).unwrap();
        let gj = exact_tube_torsion(rebo, *a0, chir, &t, EXACT_SHEAR_STEP).unwrap();
        let half = exact_tube_torsion(rebo, *a0, chir, &t, EXACT_SHEAR_STEP / 2.0).unwrap();
        let flat = 2.0 * std::f64::consts::PI * gt * t.radius_a.powi(3);
        println!(
            "({n},{n}): GJ {gj:.6e} eV A ({:.4e} nN nm^2), half step {:+.1e}, flat formula {flat:.6e} ({:+.2} %)",
            gj * NN_NM2_PER_EV_A,
            half / gj - 1.0,
            100.0 * (gj / flat - 1.0)
        );
        // Measured: at most 1.2e-6.
        assert!((half / gj - 1.0).abs() < 1e-5, "step study: {gj} vs {half}");
        // Curvature stiffens small walls in shear far more than axially ((5,5): +59 %
        // against +12 %); the excess falls with the radius and is below 1 % at (80,80).
        let excess = gj / flat - 1.0;
        assert!(excess > 0.0 && excess < previous, "({n},{n}): {excess}");
        assert!(
            (excess - measured).abs() < 0.005,
            "({n},{n}): {excess} vs {measured}"
        );
        previous = excess;
    }
    assert!(previous < 0.01, "(80,80): {previous}");
}

fn run(s: &Scene, path: &Path) -> SceneResult {
    let rebo = common::rebo(Cutoff::MtbG2);
    let r = run_scene(s, path, &rebo, &mut |_| {}).unwrap();
    assert!(r.run.stopped.is_none(), "{:?}", r.run.stopped);
    r
}

/// Three small pre-buckling steps of `kind` to `max_load`, no imperfection; checks that the
/// two grips balance at every step and returns the middle-half rigidity against the exact
/// tubes and against the flat formula.
fn prebuckling_rigidity(
    label: &str,
    mut s: Scene,
    path: &Path,
    kind: LoadKind,
    max_load: f64,
) -> (f64, f64) {
    s.loading = match kind {
        LoadKind::Torsion => LoadingSpec::Torsion {
            max_twist_rad_per_a: max_load,
            steps: 3,
        },
        LoadKind::Bending => LoadingSpec::Bending {
            max_curvature_per_a: max_load,
            steps: 3,
        },
        LoadKind::Compression => LoadingSpec::Compression {
            max_strain: max_load,
            steps: 3,
        },
        LoadKind::FourPointBending => unreachable!("tests/four_point.rs"),
    };
    s.imperfection = None;
    let r = run(&s, path);
    let sm = &r.summary;
    for rec in r.run.records.iter().filter(|x| x.load > 0.0) {
        let imbalance = (rec.reaction - rec.reaction_bottom).abs() / rec.reaction.abs();
        println!(
            "{label} {kind:?} {:.3e}: reaction {:.6e}, bottom {:.6e}, imbalance {imbalance:.1e}, mid load {:.6e}, {} it",
            rec.load, rec.reaction, rec.reaction_bottom, rec.mid_load, rec.iterations
        );
        // The residual torque or moment of the stopping test. Measured: torsion up to 6.3e-4,
        // bending up to 7.7e-5 (8e-10 while P^-1 was applied in double precision: a
        // preconditioned step then undershot the tolerance by more).
        let bound = if kind == LoadKind::Torsion {
            2e-3
        } else {
            5e-4
        };
        assert!(rec.converged && imbalance < bound, "{imbalance}");
    }
    let (k, km) = (sm.initial_rigidity.unwrap(), sm.mid_rigidity.unwrap());
    println!(
        "{label} {kind:?}: grip-to-grip {k:.5e}, middle half {km:.5e} eV A ({:.4e} nN nm^2); exact tubes {:.5e} ({:+.2} %); flat formula {:.5e} ({:+.2} %)",
        km * NN_NM2_PER_EV_A,
        sm.exact_rigidity,
        100.0 * (km / sm.exact_rigidity - 1.0),
        sm.flat_formula_rigidity,
        100.0 * (km / sm.flat_formula_rigidity - 1.0)
    );
    (km / sm.exact_rigidity, km / sm.flat_formula_rigidity)
}

#[test]
fn dwcnt_prebuckling_torsion_and_bending_match_the_exact_tubes() {
    // Measured: torsion -1.53 %, bending +1.25 % from the exact tubes; +29.4 % and +8.0 %
    // from the flat formulas (the small walls' curvature stiffening, larger in shear).
    let (s, path) = scene("dwcnt_compression.json");
    let (exact, flat) =
        prebuckling_rigidity("DWCNT 6 nm", s.clone(), &path, LoadKind::Torsion, 1.5e-3);
    assert!((exact - 1.0).abs() < 0.025, "torsion: {exact}");
    assert!(
        flat > 1.25 && flat < 1.34,
        "torsion against the flat formula: {flat}"
    );
    let (exact, flat) = prebuckling_rigidity("DWCNT 6 nm", s, &path, LoadKind::Bending, 1.5e-3);
    assert!((exact - 1.0).abs() < 0.02, "bending: {exact}");
    assert!(
        flat > 1.05 && flat < 1.11,
        "bending against the flat formula: {flat}"
    );
}

#[test]
fn mwcnt10_prebuckling_torsion_and_bending_match_the_exact_tubes_within_5_percent() {
    // The 34 nm scene cut to 6 nm, as the compression check: the middle-half rigidity does
    // not depend on the length. Issue 10 asks for 5 %; measured -0.63 % (torsion) and
    // +0.64 % (bending), asserted at 1.5 %; against the flat formulas +1.94 % and +1.18 %
    // (PHYSICS.md section 7: 6.49e4 and 9.0e4 nN nm^2).
    let (mut s, path) = scene("mwcnt10_compression_5a.json");
    s.length_a = 60.0;
    let (exact, flat) =
        prebuckling_rigidity("10-wall 6 nm", s.clone(), &path, LoadKind::Torsion, 3e-4);
    assert!((exact - 1.0).abs() < 0.015, "torsion: {exact}");
    assert!(
        flat > 1.01 && flat < 1.03,
        "torsion against the flat formula: {flat}"
    );
    let (exact, flat) = prebuckling_rigidity("10-wall 6 nm", s, &path, LoadKind::Bending, 3e-4);
    assert!((exact - 1.0).abs() < 0.015, "bending: {exact}");
    assert!(
        flat > 1.005 && flat < 1.02,
        "bending against the flat formula: {flat}"
    );
}

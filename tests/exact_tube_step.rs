//! The exact-tube reference stiffness (`scene::run::exact_tube_stiffness`) against its
//! finite-difference step: the step the scenes use gives a value that halving the step no
//! longer moves (step study), where the old step 5e-4 carried a (5,5) bias comparable to the
//! deviations the compression summary reports.

mod common;

use cntqc::lattice::Chirality;
use cntqc::material::tube::relax_tube;
use cntqc::scene::run::{exact_tube_stiffness, EXACT_STIFFNESS_STEP};

#[test]
fn exact_tube_stiffness_is_converged_in_its_step() {
    let (rebo, a0) = common::mtb_g2_material();
    for n in [5u32, 10] {
        let chir = Chirality::new(n, n);
        let t = relax_tube(rebo, *a0, chir).unwrap();
        let k = |h: f64| exact_tube_stiffness(rebo, *a0, chir, &t, h).unwrap();
        let steps = [
            1e-3,
            5e-4,
            2.5e-4,
            EXACT_STIFFNESS_STEP,
            EXACT_STIFFNESS_STEP / 2.0,
        ];
        let ks: Vec<f64> = steps.iter().map(|&h| k(h)).collect();
        for (h, v) in steps.iter().zip(&ks) {
            println!("({n},{n}) h = {h:.3e}: {v:.6} eV/A");
        }
        let used = ks[3];
        let halved = (ks[4] / used - 1.0).abs();
        let old = (ks[1] / used - 1.0).abs();
        println!("({n},{n}): halving the step moves it by {halved:.1e}; the old step 5e-4 was {old:.1e} off");
        assert!(halved < 5e-5, "({n},{n}): {halved}");
        if n == 5 {
            // The bias the old step carried, now removed.
            assert!(old > 5e-4, "{old}");
        }
    }
}

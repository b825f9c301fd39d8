//! Results and the thread count (README, `src/shell/wall.rs`): the intra-wall energy and
//! gradient are reduced in element order, so they are bit for bit the same on any number of
//! threads; the vdW sums (exact double integral and local model) are reduced in the order
//! rayon splits them and agree to round-off.

mod common;

use cntqc::scene::Scene;
use cntqc::shell::VdwModel;
use common::Rng;
use std::path::Path;

/// Energy split and gradient of the perturbed Fig. 4 DWCNT (30 A, 3 A spans) on `threads`.
fn evaluate(model: Option<VdwModel>, threads: usize) -> (f64, f64, Vec<f64>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/dwcnt_compression.json");
    let mut s = Scene::load(&path).unwrap();
    s.length_a = 30.0;
    s.mesh.span_a = 3.0;
    match model {
        Some(m) => s.vdw.as_mut().unwrap().model = m,
        None => s.vdw = None,
    }
    let (tube, mut x) = common::scene_tube(&s);
    let mut rng = Rng::new(11);
    x.iter_mut().for_each(|v| *v += 0.02 * rng.sym());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut state = tube.state().unwrap();
        let mut g = vec![0.0; x.len()];
        let parts = tube.energy_gradient(&x, &mut state, &mut g).unwrap();
        (parts.intrawall_ev, parts.vdw_ev, g)
    })
}

#[test]
fn intrawall_sums_do_not_depend_on_the_thread_count() {
    let (e1, _, g1) = evaluate(None, 1);
    for threads in [2, 3] {
        let (e, _, g) = evaluate(None, threads);
        assert_eq!(e.to_bits(), e1.to_bits(), "{threads} threads: {e} vs {e1}");
        assert!(
            g.iter().zip(&g1).all(|(a, b)| a.to_bits() == b.to_bits()),
            "{threads} threads: the gradient differs"
        );
    }
}

#[test]
fn vdw_sums_agree_to_round_off_on_any_thread_count() {
    for model in [VdwModel::Exact, VdwModel::Local] {
        let (w1, v1, g1) = evaluate(Some(model), 1);
        for threads in [2, 3] {
            let (w, v, g) = evaluate(Some(model), threads);
            let gdev = common::relative_deviation(&g, &g1);
            println!(
                "{model:?}, {threads} threads: vdW {:.1e} relative, gradient {gdev:.1e}",
                (v - v1).abs() / v1.abs()
            );
            assert_eq!(w.to_bits(), w1.to_bits());
            assert!((v - v1).abs() <= 1e-12 * v1.abs(), "{model:?}: {v} vs {v1}");
            assert!(gdev <= 1e-11, "{model:?}: gradient {gdev:.1e}");
        }
    }
}

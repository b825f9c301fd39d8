//! Four-point bending (`src/shell/loads.rs`, rollers of `src/shell/contact.rs`) on a short
//! DWCNT: the moment against the central difference of the energy along the rollers'
//! motion, the loading and support rollers in balance at every equilibrium, the free rigid
//! motions removed, and the bending rigidity dM/d(curvature of the central span) against
//! the exact tubes' EI, and the morphology of the central span (no ripples from the dents).

mod common;

use cntqc::scene::run::{run_scene, Progress};
use cntqc::scene::Scene;
use cntqc::shell::loads::{Load, LoadKind};
use cntqc::shell::precond::ShellPreconditioner;
use std::path::Path;

const SCENE: &str = r#"{
  "name": "dwcnt_four_point",
  "walls": [[5, 5], [10, 10]],
  "length_a": 240.0,
  "mesh": { "span_a": 4.0 },
  "vdw": { "model": "local" },
  "loading": { "kind": "four_point_bending", "support_span_a": 200.0, "load_span_a": 100.0,
               "max_deflection_a": 1.5, "steps": 3 },
  "imperfection": { "amplitude_a": 0.0005, "seed": 2 },
  "solver": { "gradient_rms_tolerance_ev_per_a": 1e-5, "preconditioner": "shell" },
  "output": { "vtu_every": 0 }
}"#;

#[test]
fn four_point_bending_balances_and_bends_with_the_exact_rigidity() {
    let (rebo, _) = common::mtb_g2_material();
    let scene = Scene::parse(SCENE, Path::new("four_point.json")).unwrap();
    let mut dofs = Vec::new();
    let r = run_scene(
        &scene,
        Path::new("four_point.json"),
        rebo,
        &mut |p: Progress| {
            if let Progress::Step { dofs: d, .. } = p {
                dofs = d.to_vec();
            }
        },
    )
    .unwrap();
    assert!(r.run.stopped.is_none(), "{:?}", r.run.stopped);
    let rollers = r.tube.rollers().expect("the tube has its rollers");
    assert_eq!(rollers.rollers().len(), 4);

    // The moment is (dE/dlambda) a / 2 at fixed DOFs: central differences of the energy
    // along the loading rollers' motion, at the last equilibrium.
    let last = r.run.records.last().unwrap();
    let load = Load::new(LoadKind::FourPointBending, &r.tube, &r.relaxed_dofs, 0).unwrap();
    let mut state = r.tube.state().unwrap();
    let e = |lambda: f64, state: &mut cntqc::shell::TubeState| {
        state.body_load = lambda;
        r.tube.energy(&dofs, state).unwrap().total()
    };
    let h = 1e-4;
    let fd = (e(last.load + h, &mut state) - e(last.load - h, &mut state)) / (2.0 * h);
    state.body_load = last.load;
    let c = r.tube.contact(&dofs, &state).unwrap();
    let lever = 50.0;
    let moment = load.reactions(&[], last.load, Some(&c))[0];
    let rel = (moment - fd * lever / 2.0).abs() / moment.abs();
    println!(
        "moment {moment:.6e} eV, from central differences {:.6e}, rel {rel:.1e}",
        fd * lever / 2.0
    );
    assert!(rel < 1e-5, "moment against central differences: {rel:.2e}");

    for rec in &r.run.records[1..] {
        let balance = (rec.reaction - rec.reaction_bottom).abs() / rec.reaction.abs();
        println!(
            "deflection {:.3} A: moment {:.4e} eV, supports {:.4e} eV (balance {balance:.1e}), central curvature {:.4e} 1/A",
            rec.load, rec.reaction, rec.reaction_bottom, rec.mid_load
        );
        assert!(
            rec.reaction > 0.0 && rec.mid_load > 0.0,
            "the tube bends under the rollers"
        );
        assert!(
            balance < 1e-2,
            "loading and support rollers balance: {balance:.2e}"
        );
    }
    // The morphology looks at the central span only: the rollers' dents are no ripples.
    println!("phases {:?}", r.summary.phases);
    assert!(
        r.summary.phases.iter().all(|p| *p == "I"),
        "{:?}",
        r.summary.phases
    );
    let s = &r.summary;
    let ei = s.mid_rigidity.expect("a rigidity");
    let rel = (ei - s.exact_rigidity) / s.exact_rigidity;
    println!(
        "EI {ei:.5e} eV A against the exact tubes' {:.5e} ({:+.2} %)",
        s.exact_rigidity,
        100.0 * rel
    );
    assert!(
        rel.abs() < 0.05,
        "EI within 5 % of the exact tubes: {:+.2} %",
        100.0 * rel
    );

    // The shell preconditioner holds the rollers' contact at the load it is built for. Its
    // loading rollers' part (P at the last load less P with those rollers moved out of
    // reach; the supports do not move with the load) along a rigid move of the tube along
    // their motion v is the contact energy's second derivative along that motion (only
    // they move): d2E/dlambda2 = u.P_loading.u |v|^2, u = v / |v| on every node (a
    // preconditioner's normal springs, which leave out the concave tail: to 15 %).
    let v = rollers
        .rollers()
        .iter()
        .map(|r| r.rate)
        .find(|v| v.norm() > 0.0)
        .expect("loading rollers move with the load");
    let mut u = vec![0.0; dofs.len()];
    for k in (0..dofs.len()).step_by(3) {
        for d in 0..3 {
            u[k + d] = v[d] / v.norm();
        }
    }
    let far = last.load - 1e4;
    let contact_part = ShellPreconditioner::quadratic_form(&r.tube, &dofs, 0.0, last.load, &u)
        .unwrap()
        - ShellPreconditioner::quadratic_form(&r.tube, &dofs, 0.0, far, &u).unwrap();
    let contact = |lambda: f64, state: &mut cntqc::shell::TubeState| {
        state.body_load = lambda;
        r.tube.contact(&dofs, state).unwrap().energy
    };
    let h = 1e-3;
    let second = (contact(last.load + h, &mut state) - 2.0 * contact(last.load, &mut state)
        + contact(last.load - h, &mut state))
        / (h * h);
    let springs = contact_part * v.norm_squared();
    println!("loading rollers' contact in P along their motion: {springs:.4e} eV/A^2, d2E/dlambda2 {second:.4e}");
    assert!(
        second > 0.0,
        "the loading rollers press the tube: {second:.3e}"
    );
    assert!(
        (springs / second - 1.0).abs() < 0.15,
        "P's contact part {springs:.4e} against d2E/dlambda2 {second:.4e}"
    );
}

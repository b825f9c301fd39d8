//! Scenes end to end (library level): the committed scenes load, and timing runs.

mod common;

use cntqc::potential::Cutoff;
use cntqc::scene::run::{run_scene, Progress};
use cntqc::scene::Scene;
use std::path::Path;

#[test]
#[ignore = "timing; run with --ignored --nocapture"]
fn dwcnt_scene_timing() {
    let path = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/dwcnt_compression.json"
    ));
    let scene = Scene::load(path).unwrap();
    let rebo = common::rebo(Cutoff::MtbG2);
    let t = std::time::Instant::now();
    let res = run_scene(&scene, path, &rebo, &mut |p| match p {
        Progress::Built { tube } => println!("dofs {}", tube.dof_count()),
        Progress::Relaxed { report, seconds } => println!("relaxed: {} it, {:.2} s {:?}", report.iterations, seconds, report.termination),
        Progress::Step { record: r, .. } => println!(
            "step {:3} strain {:.4} E {:9.4} (in {:9.4} vdw {:8.4}) F {:8.3} it {:5} ev {:5} {:?} h{} {:.2} s  t={:.1}",
            r.step, r.load, r.energy.total(), r.energy.intrawall_ev, r.energy.vdw_ev, r.reaction, r.iterations, r.evaluations, r.termination, r.halvings, r.wall_time_s, t.elapsed().as_secs_f64()
        ),
    })
    .unwrap();
    println!("{:#?}", res.summary);
}

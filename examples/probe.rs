use cntqc::lattice::Chirality;
use cntqc::material::sheet::Sheet;
use cntqc::material::tension::{tension_curve, Direction};
use cntqc::material::tube::relax_tube;
use cntqc::potential::{default_rebo_path, Cutoff, Rebo};
fn main() {
    let p = default_rebo_path().unwrap();
    for cut in [Cutoff::MtbG2, Cutoff::Stock] {
        let rebo = Rebo::load(&p, cut).unwrap();
        let sheet = Sheet::new(rebo.clone()).unwrap();
        println!(
            "{cut:?} a0 = {:.10} D = {:.6} eV",
            sheet.a0(),
            sheet.bending_rigidity().unwrap()
        );
        for ch in [(5, 5), (8, 0), (6, 4), (10, 10), (17, 0)] {
            let t = relax_tube(&rebo, sheet.a0(), Chirality::new(ch.0, ch.1)).unwrap();
            println!(
                "  {:?} R={:.6} E={:.8} l=({:.6},{:.6}) eta={:?} steps={}",
                ch,
                t.radius_a,
                t.energy_per_atom_ev,
                t.circumferential_stretch,
                t.axial_stretch,
                t.inner_shift_a,
                t.newton_steps
            );
        }
        for d in [Direction::Zigzag, Direction::Armchair] {
            let c = tension_curve(&sheet, d, 0.01).unwrap();
            for p in c.points.iter().step_by(3) {
                println!(
                    "    {:.3} {:.3} {:.4}",
                    p.strain, p.stress_n_per_m, p.lateral_strain
                );
            }
            println!(
                "  {d:?}: peak {:.6} at {:.6} ({}) npts {}",
                c.peak_stress_n_per_m,
                c.peak_strain,
                c.end,
                c.points.len()
            );
        }
    }
}
#[allow(dead_code)]
fn dump() {}

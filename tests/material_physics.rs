//! Physics checks of the constitutive core that need no LAMMPS run: internal consistency
//! between independent routes (moduli by exact Hessian vs stress differences, tube energy vs
//! bending rigidity), and the CH.rebo reader.

mod common;

use cntqc::lattice::Chirality;
use cntqc::material::sheet::Sheet;
use cntqc::material::tube::relax_tube;
use cntqc::potential::{default_rebo_path, Cutoff, ReboFile};
use common::rebo;

#[test]
fn moduli_from_the_hessian_agree_with_stress_differences() {
    let sheet = Sheet::new(rebo(Cutoff::MtbG2)).unwrap();
    let m = sheet.moduli(true).unwrap();
    // Cauchy stress differences at +-1e-5 uniaxial strain along x give c11 and c12.
    let h = 1e-5;
    let sp = sheet.state([h, 0.0, 0.0], true).unwrap();
    let sm = sheet.state([-h, 0.0, 0.0], true).unwrap();
    let c11 = (sp.pk2_stress_n_per_m[0] - sm.pk2_stress_n_per_m[0]) / (2.0 * h);
    let c12 = (sp.pk2_stress_n_per_m[1] - sm.pk2_stress_n_per_m[1]) / (2.0 * h);
    // The g spline is only C2 at 120 degrees: differences converge slowly, hence 1e-4.
    assert!(
        (c11 / m.c11_n_per_m - 1.0).abs() < 1e-4,
        "{c11} vs {}",
        m.c11_n_per_m
    );
    assert!(
        (c12 / m.c12_n_per_m - 1.0).abs() < 1e-4,
        "{c12} vs {}",
        m.c12_n_per_m
    );
    // Isotropy of the hexagonal lattice: c11 = c22, c66 = (c11 - c12) / 2.
    assert!((m.c11_n_per_m - m.c22_n_per_m).abs() < 1e-8 * m.c11_n_per_m);
    assert!((m.c66_n_per_m - 0.5 * (m.c11_n_per_m - m.c12_n_per_m)).abs() < 1e-6 * m.c11_n_per_m);
}

#[test]
fn inner_relaxation_softens_the_membrane_as_expected() {
    // PHYSICS.md section 5: without inner relaxation Y_s t ~ 347 N/m and nu ~ 0.14; with it
    // 243 N/m and 0.397 (analytic Cauchy-Born for REBO-II).
    let sheet = Sheet::new(rebo(Cutoff::MtbG2)).unwrap();
    let relaxed = sheet.moduli(true).unwrap();
    let frozen = sheet.moduli(false).unwrap();
    assert!(
        (relaxed.young_2d_n_per_m - 243.0).abs() < 1.0,
        "{relaxed:?}"
    );
    assert!((relaxed.poisson - 0.397).abs() < 0.002, "{relaxed:?}");
    assert!((frozen.young_2d_n_per_m - 347.0).abs() < 1.5, "{frozen:?}");
    assert!((frozen.poisson - 0.14).abs() < 0.005, "{frozen:?}");
}

#[test]
fn wide_tube_energy_follows_the_bending_rigidity() {
    // E_tube - E_flat -> D / (2 R^2) per reference area for R >> a0.
    let r = rebo(Cutoff::MtbG2);
    let sheet = Sheet::new(r.clone()).unwrap();
    let d = sheet.bending_rigidity().unwrap();
    let area = sheet.ed.lattice.area_per_atom();
    for ch in [(40, 40), (60, 0)] {
        let t = relax_tube(&r, sheet.a0(), Chirality::new(ch.0, ch.1)).unwrap();
        let expected = d / (2.0 * t.radius_a * t.radius_a) * area;
        let rel = t.curvature_energy_per_atom_ev / expected - 1.0;
        assert!(
            rel.abs() < 5e-3,
            "{ch:?}: {} vs {expected} ({rel:e})",
            t.curvature_energy_per_atom_ev
        );
    }
}

#[test]
fn cutoffs_agree_while_every_bond_is_below_1_7_a() {
    let a = Sheet::new(rebo(Cutoff::MtbG2)).unwrap();
    let b = Sheet::new(rebo(Cutoff::Stock)).unwrap();
    let sa = a.state([0.08, -0.02, 0.03], true).unwrap();
    let sb = b.state([0.08, -0.02, 0.03], true).unwrap();
    assert_eq!(sa.energy_per_atom_ev, sb.energy_per_atom_ev);
    // Beyond 1.7 A the stock switching function changes the energy.
    let sa = a.state([0.35, 0.0, 0.0], true).unwrap();
    let sb = b.state([0.35, 0.0, 0.0], true).unwrap();
    assert!((sa.energy_per_atom_ev - sb.energy_per_atom_ev).abs() > 1e-3);
}

fn installed_rebo_text() -> (std::path::PathBuf, String) {
    let p = default_rebo_path().unwrap_or_else(|e| panic!("{e}"));
    let t = std::fs::read_to_string(&p).unwrap();
    (p, t)
}

#[test]
fn rebo_file_is_read_strictly() {
    let (path, text) = installed_rebo_text();
    let f = ReboFile::parse(&text, &path).unwrap();
    assert_eq!(f.scalar("rcmax_CC"), 2.0);
    assert_eq!(f.g_c1.knots.len(), 5);
    assert_eq!(f.g_c1.coeffs.len(), 4);
    // The pieces of gC1 join continuously (value and slope) at the interior knots.
    for i in 1..4 {
        let x = f.g_c1.knots[i];
        let val = |c: &[f64; 6]| (0..6).map(|k| c[k] * x.powi(k as i32)).sum::<f64>();
        let der = |c: &[f64; 6]| {
            (1..6)
                .map(|k| k as f64 * c[k] * x.powi(k as i32 - 1))
                .sum::<f64>()
        };
        let (l, r) = (&f.g_c1.coeffs[i - 1], &f.g_c1.coeffs[i]);
        assert!((val(l) - val(r)).abs() < 1e-6, "value jump at knot {x}");
        assert!((der(l) - der(r)).abs() < 1e-5, "slope jump at knot {x}");
    }
    // Bad files: each error names the problem.
    let renamed = text.replacen("alpha_CC", "alpha_XX", 1);
    let e = ReboFile::parse(&renamed, &path).unwrap_err().to_string();
    assert!(e.contains("alpha_CC") && e.contains("alpha_XX"), "{e}");
    let truncated = &text[..text.len() - 2000];
    let e = ReboFile::parse(truncated, &path).unwrap_err().to_string();
    assert!(e.contains("truncated") && e.contains("Tij"), "{e}");
    let trailing = format!("{text}\n1.0 2.0\n");
    let e = ReboFile::parse(&trailing, &path).unwrap_err().to_string();
    assert!(e.contains("2 unexpected numbers"), "{e}");
    let no_header = text.replace("REBO2", "AIREBO");
    let e = ReboFile::parse(&no_header, &path).unwrap_err().to_string();
    assert!(e.contains("REBO-II"), "{e}");
    let bad_number = text.replacen("0.2816950000", "0.28x6950000", 1);
    let e = ReboFile::parse(&bad_number, &path).unwrap_err().to_string();
    assert!(e.contains("0.28x6950000") && e.contains("gC1"), "{e}");
}

/// W(C, K) is continuous across umbilic curvatures (equal principal curvatures, where the
/// principal frame of the exponential map turns by 45 degrees under an arbitrarily small
/// change of K; src/lattice/ecb.rs blends it there with the frame-free normal-curvature
/// chord). Before that blend W jumped there: by 6.7e-4 eV/A^2 at K = (-0.4, -0.4) 1/A and
/// 1.4e-5 at (+-0.2, +-0.2), between two states 1.4e-7 1/A apart, and its second difference
/// along K_xy grew like 1/h^2 (17, 1.3e3, 1.3e5 eV A^2 at h = 1e-2, 1e-3, 1e-4).
#[test]
fn w_is_continuous_across_umbilic_curvatures() {
    use cntqc::lattice::ReferenceLattice;
    use cntqc::material::EnergyDensity;
    use cntqc::math::{Sym2, Vec2};
    let ed = EnergyDensity::new(
        rebo(Cutoff::MtbG2),
        ReferenceLattice::new(1.4204, Chirality::new(10, 10)),
    );
    let w = |c: [f64; 3], k: [f64; 3]| {
        let mut eta = Vec2::new(0.0, 0.0);
        ed.evaluate(
            Sym2::new(c[0], c[1], c[2]),
            Sym2::new(k[0], k[1], k[2]),
            &mut eta,
        )
        .unwrap()
        .w
    };
    let unit = [1.0, 1.0, 0.0];
    // Two states 1.4e-7 1/A apart: the deviatoric part of K along the lattice axes or at 45
    // degrees to them.
    let e = 1e-7;
    for k in [-0.4, -0.2, 0.2] {
        let jump = (w(unit, [k + e, k - e, 0.0]) - w(unit, [k, k, e])).abs();
        println!("umbilic K = {k} 1/A: W changes by {jump:.3e} eV/A^2");
        assert!(jump < 1e-6, "{jump}");
        // The second difference along K_xy converges instead of growing like 1/h^2.
        let d2 = |h: f64| {
            (w(unit, [k, k, h]) + w(unit, [k, k, -h]) - 2.0 * w(unit, [k, k, 0.0])) / (h * h)
        };
        let (a, b) = (d2(1e-3), d2(1e-4));
        println!("  d2W/dK_xy^2: {a:.5} (h 1e-3), {b:.5} (1e-4) eV A^2");
        assert!((a - b).abs() < 1e-2 * b.abs().max(1.0), "{a} vs {b}");
    }
    // Near a cylinder (k_2 = 0) the same change moves W by what its gradient predicts.
    for k in [-0.4, -0.2, 0.2] {
        let change = (w(unit, [k + e, -e, 0.0]) - w(unit, [k, 0.0, e])).abs();
        println!("cylinder K = {k} 1/A: W changes by {change:.3e} eV/A^2");
        assert!(change < 1e-6, "{change}");
    }
}

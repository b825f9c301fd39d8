//! Derivatives and invariances of W(C, K): automatic-differentiation S, M and dW/deta
//! against finite differences on random states, and the symmetries W must have.

mod common;

use cntqc::lattice::{Chirality, LocalFrame, ReferenceLattice};
use cntqc::material::sheet::relaxed_bond_length;
use cntqc::material::EnergyDensity;
use cntqc::math::{Mat2, Sym2, Vec2};
use cntqc::potential::Cutoff;
use common::{rebo, rel_close, Rng};

fn density(cutoff: Cutoff, chirality: Chirality) -> EnergyDensity {
    let r = rebo(cutoff);
    let a0 = relaxed_bond_length(&r).unwrap();
    EnergyDensity::new(r, ReferenceLattice::new(a0, chirality))
}

/// Fourth-order central difference of f at 0.
fn fd(f: impl Fn(f64) -> f64, h: f64) -> f64 {
    (8.0 * (f(h) - f(-h)) - (f(2.0 * h) - f(-2.0 * h))) / (12.0 * h)
}

/// A random metric C = F^T F with |F - I| up to `amp`.
fn random_metric(rng: &mut Rng, amp: f64) -> Sym2 {
    let f = Mat2::new(
        1.0 + amp * rng.sym(),
        amp * rng.sym(),
        amp * rng.sym(),
        1.0 + amp * rng.sym(),
    );
    Sym2::from_mat(&(f.transpose() * f))
}

#[derive(Clone, Copy, Debug)]
enum Kind {
    Generic,
    StronglyCurved,
    NearUmbilic,
}

fn random_state(rng: &mut Rng, kind: Kind) -> (Sym2, Sym2, Vec2) {
    let c = random_metric(rng, 0.06);
    let k = match kind {
        Kind::Generic => Sym2::new(0.08 * rng.sym(), 0.08 * rng.sym(), 0.05 * rng.sym()),
        // Radii of curvature down to about 3 A.
        Kind::StronglyCurved => {
            Sym2::new(0.3 + 0.05 * rng.sym(), 0.05 * rng.sym(), 0.05 * rng.sym())
        }
        // k1 - k2 about 1e-2 of the mean curvature 0.15.
        Kind::NearUmbilic => {
            let k0 = 0.15;
            Sym2::new(
                k0 * c.xx + 1e-3 * rng.sym(),
                k0 * c.yy + 1e-3 * rng.sym(),
                k0 * c.xy + 1e-3 * rng.sym(),
            )
        }
    };
    let eta = Vec2::new(0.02 * rng.sym(), 0.02 * rng.sym());
    (c, k, eta)
}

fn check_first_derivatives(ed: &EnergyDensity, kind: Kind, seed: u64) {
    let mut rng = Rng::new(seed);
    // Near an umbilic the eigenvector derivatives scale like 1/(k1 - k2): a finer step keeps
    // the difference quotient's truncation error below the tolerance.
    for trial in 0..6 {
        let (c, k, eta) = random_state(&mut rng, kind);
        let dk = {
            let f = LocalFrame::new(c.as_array(), k.as_array()).unwrap();
            (f.k[0] - f.k[1]).abs()
        };
        let h = match kind {
            Kind::NearUmbilic => (0.005 * dk).min(1e-5),
            _ => 1e-5,
        };
        let e = ed.evaluate_at_shift(c, k, eta).unwrap();
        let x0 = [c.xx, c.yy, c.xy, k.xx, k.yy, k.xy, eta.x, eta.y];
        let w = |x: [f64; 8]| {
            ed.w_at([x[0], x[1], x[2]], [x[3], x[4], x[5]], [x[6], x[7]])
                .unwrap()
        };
        // The AD gradient in variable order, reconstructed from S, M, dW/deta.
        let ad = e.gradient();
        let scale = ad.iter().fold(0.0f64, |a, b| a.max(b.abs())) * 1e-3;
        for i in 0..8 {
            let num = fd(
                |h| {
                    let mut x = x0;
                    x[i] += h;
                    w(x)
                },
                h,
            );
            assert!(
                rel_close(ad[i], num, 1e-6, scale),
                "{kind:?} trial {trial} variable {i}: AD {} vs FD {num} at C = {c:?}, K = {k:?}, eta = {eta:?}",
                ad[i]
            );
        }
    }
}

#[test]
fn derivatives_match_finite_differences_generic_states() {
    for cutoff in [Cutoff::MtbG2, Cutoff::Stock] {
        let ed = density(cutoff, Chirality::new(5, 5));
        check_first_derivatives(&ed, Kind::Generic, 11);
    }
    check_first_derivatives(
        &density(Cutoff::MtbG2, Chirality::new(6, 4)),
        Kind::Generic,
        12,
    );
}

#[test]
fn derivatives_match_finite_differences_strongly_curved_states() {
    check_first_derivatives(
        &density(Cutoff::MtbG2, Chirality::new(8, 0)),
        Kind::StronglyCurved,
        21,
    );
}

#[test]
fn derivatives_match_finite_differences_near_umbilic_states() {
    check_first_derivatives(
        &density(Cutoff::MtbG2, Chirality::new(10, 10)),
        Kind::NearUmbilic,
        31,
    );
}

#[test]
fn relaxed_stress_is_the_derivative_of_the_relaxed_energy() {
    // Envelope theorem: with the shift relaxed at every state, dW/dC = S/2 without any
    // dW/deta term.
    let ed = density(Cutoff::MtbG2, Chirality::new(6, 4));
    let mut rng = Rng::new(41);
    for _ in 0..3 {
        let (c, k, _) = random_state(&mut rng, Kind::Generic);
        let mut eta = Vec2::zeros();
        let e = ed.evaluate(c, k, &mut eta).unwrap();
        assert!(e.w_eta.norm() < 1e-10);
        let relaxed = |c: Sym2, k: Sym2| {
            let mut g = eta;
            ed.evaluate(c, k, &mut g).unwrap().w
        };
        let dwdcxx = fd(|h| relaxed(Sym2::new(c.xx + h, c.yy, c.xy), k), 1e-5);
        let dwdkyy = fd(|h| relaxed(c, Sym2::new(k.xx, k.yy + h, k.xy)), 1e-5);
        assert!(
            rel_close(0.5 * e.s.xx, dwdcxx, 1e-6, 1e-6),
            "{} {dwdcxx}",
            0.5 * e.s.xx
        );
        assert!(rel_close(e.m.yy, dwdkyy, 1e-6, 1e-6), "{} {dwdkyy}", e.m.yy);
    }
}

#[test]
fn tangent_is_the_derivative_of_the_relaxed_stress() {
    let ed = density(Cutoff::MtbG2, Chirality::new(5, 5));
    let mut rng = Rng::new(51);
    let (c, k, _) = random_state(&mut rng, Kind::Generic);
    let mut eta = Vec2::zeros();
    ed.evaluate(c, k, &mut eta).unwrap();
    let t = ed.tangent(c, k, eta).unwrap();
    // d(S_xx/2)/dC_yy and dM_xx/dK_xx by differences of relaxed evaluations.
    let sxx = |cyy: f64| {
        let mut g = eta;
        0.5 * ed
            .evaluate(Sym2::new(c.xx, cyy, c.xy), k, &mut g)
            .unwrap()
            .s
            .xx
    };
    let mxx = |kxx: f64| {
        let mut g = eta;
        ed.evaluate(c, Sym2::new(kxx, k.yy, k.xy), &mut g)
            .unwrap()
            .m
            .xx
    };
    let d1 = fd(|h| sxx(c.yy + h), 1e-5);
    let d2 = fd(|h| mxx(k.xx + h), 1e-5);
    assert!(rel_close(t[(0, 1)], d1, 1e-5, 1e-4), "{} {d1}", t[(0, 1)]);
    assert!(rel_close(t[(3, 3)], d2, 1e-5, 1e-4), "{} {d2}", t[(3, 3)]);
}

fn rot(theta: f64) -> Mat2 {
    let (s, c) = theta.sin_cos();
    Mat2::new(c, -s, s, c)
}

fn relaxed_w(ed: &EnergyDensity, c: Sym2, k: Sym2) -> f64 {
    let mut eta = Vec2::zeros();
    ed.evaluate(c, k, &mut eta).unwrap().w
}

#[test]
fn rotating_lattice_and_state_together_leaves_w_unchanged() {
    // The (6,4) lattice is the (1,0) lattice rotated by -theta_c; W_(6,4)(C, K) must equal
    // W_(1,0)(R C R^T, R K R^T) with R the rotation taking (6,4)-frame vectors to (1,0)-frame
    // vectors.
    let r = rebo(Cutoff::MtbG2);
    let a0 = relaxed_bond_length(&r).unwrap();
    let l1 = ReferenceLattice::new(a0, Chirality::new(1, 0));
    let l2 = ReferenceLattice::new(a0, Chirality::new(6, 4));
    let theta = l1.bonds[0].y.atan2(l1.bonds[0].x) - l2.bonds[0].y.atan2(l2.bonds[0].x);
    let q = rot(theta);
    assert!(((q * l2.bonds[1]) - l1.bonds[1]).norm() < 1e-12);
    let ed1 = EnergyDensity::new(r.clone(), l1);
    let ed2 = EnergyDensity::new(r, l2);
    let mut rng = Rng::new(61);
    for kind in [Kind::Generic, Kind::StronglyCurved] {
        let (c, k, _) = random_state(&mut rng, kind);
        // L1 = Q L2, so L2^T C L2 = L1^T (Q C Q^T) L1... with C acting on L2-frame vectors.
        let qc = Sym2::from_mat(&(q * c.to_mat() * q.transpose()));
        let qk = Sym2::from_mat(&(q * k.to_mat() * q.transpose()));
        let w2 = relaxed_w(&ed2, c, k);
        let w1 = relaxed_w(&ed1, qc, qk);
        assert!((w1 - w2).abs() < 1e-12, "{kind:?}: {w1} vs {w2}");
    }
    // The hexagonal lattice maps onto itself under a 120 degree rotation.
    let ed = density(Cutoff::MtbG2, Chirality::new(1, 0));
    let q = rot(2.0 * std::f64::consts::PI / 3.0);
    let (c, k, _) = random_state(&mut rng, Kind::Generic);
    let qc = Sym2::from_mat(&(q.transpose() * c.to_mat() * q));
    let qk = Sym2::from_mat(&(q.transpose() * k.to_mat() * q));
    assert!((relaxed_w(&ed, c, k) - relaxed_w(&ed, qc, qk)).abs() < 1e-12);
}

#[test]
fn flipping_the_curvature_leaves_w_unchanged() {
    let ed = density(Cutoff::MtbG2, Chirality::new(6, 4));
    let mut rng = Rng::new(71);
    for kind in [Kind::Generic, Kind::StronglyCurved, Kind::NearUmbilic] {
        let (c, k, eta) = random_state(&mut rng, kind);
        let neg = Sym2::new(-k.xx, -k.yy, -k.xy);
        let a = ed.evaluate_at_shift(c, k, eta).unwrap();
        let b = ed.evaluate_at_shift(c, neg, eta).unwrap();
        assert!((a.w - b.w).abs() < 1e-13, "{kind:?}");
        assert!((a.s.xx - b.s.xx).abs() < 1e-12);
        // M is odd in K.
        assert!((a.m.xx + b.m.xx).abs() < 1e-12);
    }
}

#[test]
fn both_sublattices_have_the_same_site_energy() {
    // A sublattice-B base atom sees the bonds -A_m and the shift -eta.
    let ed_a = density(Cutoff::MtbG2, Chirality::new(6, 4));
    let mut lb = ed_a.lattice.clone();
    lb.bonds = lb.bonds.map(|b| -b);
    let ed_b = EnergyDensity::new(ed_a.rebo.clone(), lb);
    let mut rng = Rng::new(81);
    for kind in [Kind::Generic, Kind::StronglyCurved] {
        let (c, k, eta) = random_state(&mut rng, kind);
        let a = ed_a
            .w_at(c.as_array(), k.as_array(), [eta.x, eta.y])
            .unwrap();
        let b = ed_b
            .w_at(c.as_array(), k.as_array(), [-eta.x, -eta.y])
            .unwrap();
        assert!((a - b).abs() < 1e-13, "{kind:?}: {a} vs {b}");
    }
}

#[test]
fn reverse_mode_site_gradient_matches_forward_mode_ad() {
    use nalgebra::SVector;
    let ed = density(Cutoff::MtbG2, Chirality::new(6, 4));
    let mut rng = Rng::new(91);
    for kind in [Kind::Generic, Kind::StronglyCurved, Kind::NearUmbilic] {
        for _ in 0..4 {
            let (c, k, eta) = random_state(&mut rng, kind);
            let fast = ed.evaluate_at_shift(c, k, eta).unwrap();
            let x = SVector::<f64, 8>::from([c.xx, c.yy, c.xy, k.xx, k.yy, k.xy, eta.x, eta.y]);
            let (w, g) = num_dual::gradient(
                |x| ed.w_at([x[0], x[1], x[2]], [x[3], x[4], x[5]], [x[6], x[7]]),
                &x,
            )
            .unwrap();
            let fast_g = fast.gradient();
            assert!((fast.w - w).abs() < 1e-13 * w.abs(), "{kind:?}");
            let scale = g.amax();
            for i in 0..8 {
                assert!(
                    (fast_g[i] - g[i]).abs() < 1e-11 * scale,
                    "{kind:?} {i}: {} vs {}",
                    fast_g[i],
                    g[i]
                );
            }
        }
    }
}

//! The exponential Cauchy-Born map (Arroyo & Belytschko, J. Mech. Phys. Solids 50 (2002)
//! 1941; Int. J. Numer. Meth. Eng. 59 (2004) 419), in its local approximation that is exact
//! on every cylinder.
//!
//! Inputs are the surface metric C (Green deformation tensor) and curvature K (second
//! fundamental form), both pulled back to reference coordinates. With the principal
//! curvatures k_a and C-orthonormal principal directions v_a (K v = k C v), a reference
//! lattice vector L is mapped to the chord of the geodesic with initial velocity F L:
//!   p_a = v_a^T C L,  a(L) = ( sin(k_1 p_1)/k_1, sin(k_2 p_2)/k_2,
//!                              (1 - cos k_1 p_1)/k_1 + (1 - cos k_2 p_2)/k_2 )
//! in the orthonormal frame {F v_1, F v_2, n}. The energy only needs lengths and angles, so
//! the vectors are returned in that frame.
//!
//! Computation: C = U^T U (Cholesky, U upper triangular), so l = U L are the components of
//! F L in an orthonormal tangent basis, and K~ = U^-T K U^-1 is symmetric; its orthonormal
//! eigenvectors w_a give p_a = w_a . l.
//!
//! Near umbilics. The principal chord depends on the frame where k_1 = k_2 (at a sphere it
//! is not the great-circle chord), and that frame turns by 45 degrees under an arbitrarily
//! small change of K there, so on its own it makes W jump across umbilic states of doubly
//! curved points. Where the curvatures have the same sign and are close, the chord is
//! therefore blended with the frame-free chord of the circle with the normal curvature along
//! the bond, k_n = l . K~ l / |l|^2 (tangential sin(k_n s)/k_n along l, normal
//! (1 - cos k_n s)/k_n, s = |l|), which is the exact great-circle chord on a sphere:
//!   a = phi a_principal + (1 - phi) a_normal,  phi = 1 - (1 - y)^3 for y < 1, else 1,
//!   y = ((k_1 - k_2) / (k_1 + k_2))^2 / UMBILIC_BAND^2.
//! Both agree to first order in K, so the blend only changes higher-order terms; phi = 1
//! (the principal chord, bit for bit) wherever |k_1 - k_2| >= UMBILIC_BAND |k_1 + k_2|, which
//! holds on every cylinder (k_2 = 0) and every saddle; phi ~ 3 y near an umbilic keeps the
//! frame's discontinuity out of W and its first derivatives. At an exact umbilic
//! (|k_1 - k_2| / 2 < UMBILIC_TOL) the Cholesky frame is used, which avoids the singular
//! eigenvector derivatives; there phi = 0 (1 on the flat state K = 0, where the two agree).

use num_dual::DualNum;

use crate::math::{GVec3, Vec2};

/// Below this |k_1 - k_2| / 2 (1/A) a state is treated as umbilic.
pub const UMBILIC_TOL: f64 = 1e-9;
/// Relative width |k_1 - k_2| / |k_1 + k_2| below which the principal chord is blended with
/// the normal-curvature chord (module documentation); cylinders have 1.
pub const UMBILIC_BAND: f64 = 0.5;

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MetricError {
    #[error("the metric C = [[{cxx}, {cxy}], [{cxy}, {cyy}]] is not positive definite (a collapsed or inverted surface element)")]
    NotPositiveDefinite { cxx: f64, cyy: f64, cxy: f64 },
}

/// The local geometry of a point: metric factor and principal frame.
#[derive(Debug, Clone, Copy)]
pub struct LocalFrame<S> {
    /// Upper-triangular Cholesky factor of C: (u11, u12, u22).
    u: [S; 3],
    /// Principal curvatures.
    pub k: [S; 2],
    /// Orthonormal principal directions in the Cholesky frame.
    w: [[S; 2]; 2],
    /// Weight of the principal chord (1 away from umbilics).
    phi: S,
}

impl<S: DualNum<f64> + Copy> LocalFrame<S> {
    /// `c` and `k` as (xx, yy, xy).
    pub fn new(c: [S; 3], k: [S; 3]) -> Result<Self, MetricError> {
        let (cxx, cyy, cxy) = (c[0], c[1], c[2]);
        let det = cxx * cyy - cxy * cxy;
        if !(cxx.re() > 0.0 && det.re() > 0.0) {
            return Err(MetricError::NotPositiveDefinite {
                cxx: cxx.re(),
                cyy: cyy.re(),
                cxy: cxy.re(),
            });
        }
        let u11 = cxx.sqrt();
        let u12 = cxy / u11;
        let u22 = (cyy - u12 * u12).sqrt();
        // U^-1 = [[1/u11, -u12/(u11 u22)], [0, 1/u22]]; K~ = U^-T K U^-1.
        let i11 = u11.recip();
        let i12 = -u12 / (u11 * u22);
        let i22 = u22.recip();
        let (kxx, kyy, kxy) = (k[0], k[1], k[2]);
        // First K U^-1, then U^-T times that.
        let m11 = kxx * i11;
        let m12 = kxx * i12 + kxy * i22;
        let m22 = kxy * i12 + kyy * i22;
        let a = i11 * m11;
        let b = i11 * m12;
        let c2 = i12 * m12 + i22 * m22;
        let h = (a + c2) * 0.5;
        let half = (a - c2) * 0.5;
        let disc = half * half + b * b;
        let (k, w, phi) = if disc.re().sqrt() < UMBILIC_TOL {
            // The flat state (h = 0 too) keeps the principal chord: both agree there.
            let phi = if h.re() == 0.0 { S::one() } else { S::zero() };
            ([h, h], [[S::one(), S::zero()], [S::zero(), S::one()]], phi)
        } else {
            let d = disc.sqrt();
            // Eigenvector of k_1 = h + d, from the better-conditioned of the two rows.
            let (x, y) = if half.re() >= 0.0 {
                (half + d, b)
            } else {
                (b, d - half)
            };
            let n = (x * x + y * y).sqrt();
            let (x, y) = (x / n, y / n);
            // y = (d / h)^2 / band^2: at or above 1 (and for h = 0) the principal chord alone.
            let band = h * h * (UMBILIC_BAND * UMBILIC_BAND);
            let phi = if disc.re() >= band.re() {
                S::one()
            } else {
                let rest = -(disc / band) + 1.0;
                -(rest * rest * rest) + 1.0
            };
            ([h + d, h - d], [[x, y], [-y, x]], phi)
        };
        Ok(Self {
            u: [u11, u12, u22],
            k,
            w,
            phi,
        })
    }

    /// The deformed chord a(L) of a reference vector L = `base` + `shift`.
    pub fn map(&self, base: Vec2, shift: [S; 2]) -> GVec3<S> {
        let lx = shift[0] + base.x;
        let ly = shift[1] + base.y;
        let l1 = self.u[0] * lx + self.u[1] * ly;
        let l2 = self.u[2] * ly;
        let p = self.w[0][0] * l1 + self.w[0][1] * l2;
        let q = self.w[1][0] * l1 + self.w[1][1] * l2;
        let (t1, n1) = arc(self.k[0], p);
        let (t2, n2) = arc(self.k[1], q);
        let principal = GVec3::new(t1, t2, n1 + n2);
        if self.phi.re() >= 1.0 {
            return principal;
        }
        // The chord of the circle of normal curvature k_n along l, in the same frame.
        let s2 = p * p + q * q;
        let s = s2.sqrt();
        let kn = (self.k[0] * p * p + self.k[1] * q * q) / s2;
        let (t, n) = arc(kn, s);
        let along = t / s;
        let normal = GVec3::new(along * p, along * q, n);
        let keep = -self.phi + 1.0;
        GVec3::new(
            principal.x * self.phi + normal.x * keep,
            principal.y * self.phi + normal.y * keep,
            principal.z * self.phi + normal.z * keep,
        )
    }
}

/// (sin(k s)/k, (1 - cos(k s))/k), smooth and exact as k -> 0: s sinc(x) and
/// k s^2 (1 - cos x)/x^2 with x = k s; one sin_cos for |x| >= 0.1, Taylor series below
/// (truncation below 1e-16 relative there).
fn arc<S: DualNum<f64> + Copy>(k: S, s: S) -> (S, S) {
    let x = k * s;
    let (sinc, vers) = if x.re().abs() >= 0.1 {
        let (sin, cos) = x.sin_cos();
        let inv = x.recip();
        (sin * inv, (-cos + 1.0) * inv * inv)
    } else {
        let x2 = x * x;
        (
            // 1 - x^2/3! + x^4/5! - x^6/7! + x^8/9!
            (((x2 * (1.0 / 362880.0) - 1.0 / 5040.0) * x2 + 1.0 / 120.0) * x2 - 1.0 / 6.0) * x2
                + 1.0,
            // 1/2 - x^2/4! + x^4/6! - x^6/8! + x^8/10!
            (((x2 * (1.0 / 3628800.0) - 1.0 / 40320.0) * x2 + 1.0 / 720.0) * x2 - 1.0 / 24.0) * x2
                + 0.5,
        )
    };
    (s * sinc, k * s * s * vers)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(c: [f64; 3], k: [f64; 3]) -> LocalFrame<f64> {
        LocalFrame::new(c, k).unwrap()
    }

    #[test]
    fn flat_metric_maps_by_the_stretch() {
        // C = F^T F for F = diag(1.1, 0.9): lengths scale by the stretches.
        let f = frame([1.21, 0.81, 0.0], [0.0; 3]);
        let a = f.map(Vec2::new(1.0, 0.0), [0.0; 2]);
        assert!((a.re().norm() - 1.1).abs() < 1e-14);
        let b = f.map(Vec2::new(0.0, 1.0), [0.0; 2]);
        assert!((b.re().norm() - 0.9).abs() < 1e-14);
        assert!(a.z.abs() < 1e-15);
    }

    #[test]
    fn cylinder_chords_are_exact() {
        // Unit metric, curvature 1/R around X1: a point at arc length s along X1 and axial
        // offset t lands on the cylinder: chord (R sin(s/R), t, R (1 - cos(s/R))).
        let r = 3.4;
        let f = frame([1.0, 1.0, 0.0], [1.0 / r, 0.0, 0.0]);
        for (s, t) in [(1.42, 0.0), (0.7, -1.2), (-2.1, 0.4)] {
            let a = f.map(Vec2::new(s, t), [0.0; 2]).re();
            let exact = crate::math::Vec3::new(r * (s / r).sin(), t, r * (1.0 - (s / r).cos()));
            // Components in the principal frame; compare invariants.
            assert!((a.norm() - exact.norm()).abs() < 1e-13);
            assert!((a.z - exact.z).abs() < 1e-13);
        }
    }

    #[test]
    fn rotated_cylinder_gives_the_same_chord_lengths() {
        // A cylinder whose axis is at angle phi in the reference plane.
        let r = 5.0;
        let phi: f64 = 0.3;
        let (c, s) = (phi.cos(), phi.sin());
        // K = (1/R) n n^T with n = (c, s) the curved direction.
        let k = [c * c / r, s * s / r, c * s / r];
        let f = frame([1.0, 1.0, 0.0], k);
        let l = Vec2::new(1.3, -0.4);
        let along = l.x * c + l.y * s;
        let across = -l.x * s + l.y * c;
        let exact = (r * r * (2.0 - 2.0 * (along / r).cos()) + across * across).sqrt();
        assert!((f.map(l, [0.0; 2]).re().norm() - exact).abs() < 1e-13);
    }

    #[test]
    fn sphere_chords_are_the_great_circle_chords_in_every_direction() {
        // At an umbilic the chord is the frame-free one: on a sphere of radius R a bond of
        // length s in any direction has chord 2 R sin(s / 2R) and rise R (1 - cos(s / R)).
        let r = 4.0;
        for metric in [[1.0, 1.0, 0.0], [1.21, 1.21, 0.0]] {
            // K = C / R: the shape operator C^-1 K is I / R.
            let k = [metric[0] / r, metric[1] / r, 0.0];
            let f = frame(metric, k);
            for angle in [0.0f64, 0.3, 0.785, 1.2, 2.0] {
                let l = Vec2::new(1.42 * angle.cos(), 1.42 * angle.sin());
                let s = 1.42 * metric[0].sqrt();
                let a = f.map(l, [0.0; 2]).re();
                assert!((a.norm() - 2.0 * r * (s / (2.0 * r)).sin()).abs() < 1e-13);
                assert!((a.z - r * (1.0 - (s / r).cos())).abs() < 1e-13);
            }
        }
    }

    #[test]
    fn the_blend_is_continuous_at_its_band_edge() {
        // k_1 = 1/R, k_2 = k_1 (1 - b) / (1 + b) puts |k_1 - k_2| / |k_1 + k_2| at b.
        let k1 = 0.3;
        let chord = |b: f64| {
            let k2 = k1 * (1.0 - b) / (1.0 + b);
            frame([1.0, 1.0, 0.0], [k1, k2, 0.0])
                .map(Vec2::new(1.0, 0.9), [0.0; 2])
                .re()
                .norm()
        };
        // C1 at the edge: equal increments across it and beside it.
        let (e, d) = (UMBILIC_BAND, 1e-7);
        let across = chord(e + d) - chord(e - d);
        let beside = chord(e + 3.0 * d) - chord(e + d);
        assert!((across - beside).abs() < 1e-13, "{across} vs {beside}");
    }

    #[test]
    fn arc_is_continuous_across_the_series_threshold() {
        for x in [0.0999999999, 0.1, 0.1000000001, 0.05, 0.3, -0.1, 1e-9] {
            let (k, s) = (x / 1.3, 1.3);
            let (t, n) = arc(k, s);
            let exact_t = if x == 0.0 { s } else { (k * s).sin() / k };
            let exact_n = if x.abs() < 1e-6 {
                k * s * s / 2.0
            } else {
                (1.0 - (k * s).cos()) / k
            };
            assert!((t - exact_t).abs() < 1e-15, "{x}");
            assert!(
                (n - exact_n).abs() < 1e-15 * s.max(1e-30) + 1e-17,
                "{x}: {n} vs {exact_n}"
            );
        }
    }

    #[test]
    fn non_positive_metric_is_an_error() {
        assert!(LocalFrame::<f64>::new([1.0, 1.0, 1.0], [0.0; 3]).is_err());
        assert!(LocalFrame::<f64>::new([-1.0, 1.0, 0.0], [0.0; 3]).is_err());
    }
}

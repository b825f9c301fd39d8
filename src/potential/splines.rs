//! Spline building blocks of REBO-II, generic over the scalar so that forward-mode
//! automatic differentiation (num-dual) flows through them.

use num_dual::DualNum;

use super::rebo_file::QuinticSpline;

/// Evaluate a piecewise quintic at `x`, clamped to the knot range (as LAMMPS does for g).
pub fn quintic<S: DualNum<f64> + Copy>(s: &QuinticSpline, x: S) -> S {
    let lo = s.knots[0];
    let hi = *s.knots.last().expect("spline has knots");
    let xr = x.re();
    let (x, xr) = if xr < lo {
        (S::from(lo), lo)
    } else if xr > hi {
        (S::from(hi), hi)
    } else {
        (x, xr)
    };
    let i = s
        .knots
        .windows(2)
        .position(|w| xr >= w[0] && xr <= w[1])
        .unwrap_or(s.coeffs.len() - 1);
    let c = &s.coeffs[i];
    // Horner on absolute powers of x.
    let mut v = S::from(c[5]);
    for k in (0..5).rev() {
        v = v * x + c[k];
    }
    v
}

/// The REBO cutoff function S(t): 1 below `xmin`, 0 above `xmax`, (1 + cos(pi t)) / 2 in
/// between, t = (x - xmin) / (xmax - xmin). `xmin == xmax` is a step (MTB-G2).
pub fn switch<S: DualNum<f64> + Copy>(x: S, xmin: f64, xmax: f64) -> S {
    let xr = x.re();
    if xr <= xmin {
        S::one()
    } else if xr >= xmax {
        S::zero()
    } else {
        let t = (x - xmin) / (xmax - xmin);
        ((t * std::f64::consts::PI).cos() + 1.0) * 0.5
    }
}

/// Knot data of a tricubic spline on integer knots: value and the three first derivatives at
/// every knot; cross derivatives are zero. Between knots the unique tricubic matching these
/// data (the tensor-product cubic Hermite form) is used; this is the interpolant that
/// LAMMPS builds from the same knot data.
#[derive(Debug, Clone)]
pub struct TricubicKnots<const NX: usize, const NY: usize, const NZ: usize> {
    pub f: [[[f64; NZ]; NY]; NX],
    pub fx: [[[f64; NZ]; NY]; NX],
    pub fy: [[[f64; NZ]; NY]; NX],
    pub fz: [[[f64; NZ]; NY]; NX],
}

impl<const NX: usize, const NY: usize, const NZ: usize> TricubicKnots<NX, NY, NZ> {
    pub fn zeros() -> Self {
        let z = [[[0.0; NZ]; NY]; NX];
        Self {
            f: z,
            fx: z,
            fy: z,
            fz: z,
        }
    }

    /// Evaluate at (x, y, z), each clamped to its knot range [0, N - 1].
    pub fn eval<S: DualNum<f64> + Copy>(&self, x: S, y: S, z: S) -> S {
        let (ix, tx) = cell(x, NX);
        let (iy, ty) = cell(y, NY);
        let (iz, tz) = cell(z, NZ);
        let hx = hermite(tx);
        let hy = hermite(ty);
        let hz = hermite(tz);
        let mut v = S::zero();
        for a in 0..2 {
            for b in 0..2 {
                for c in 0..2 {
                    let (i, j, k) = (ix + a, iy + b, iz + c);
                    let f = self.f[i][j][k];
                    let fx = self.fx[i][j][k];
                    let fy = self.fy[i][j][k];
                    let fz = self.fz[i][j][k];
                    if f == 0.0 && fx == 0.0 && fy == 0.0 && fz == 0.0 {
                        continue;
                    }
                    let v0 = hx.value[a] * hy.value[b] * hz.value[c];
                    v += v0 * f
                        + hx.slope[a] * hy.value[b] * hz.value[c] * fx
                        + hx.value[a] * hy.slope[b] * hz.value[c] * fy
                        + hx.value[a] * hy.value[b] * hz.slope[c] * fz;
                }
            }
        }
        v
    }
}

/// Cell index and local coordinate in [0, 1] of `x` on knots 0, 1, ..., n - 1.
fn cell<S: DualNum<f64> + Copy>(x: S, n: usize) -> (usize, S) {
    let hi = (n - 1) as f64;
    let xr = x.re();
    let xc = if xr < 0.0 {
        S::zero()
    } else if xr > hi {
        S::from(hi)
    } else {
        x
    };
    let i = (xc.re().floor() as usize).min(n - 2);
    (i, xc - i as f64)
}

/// Cubic Hermite basis on [0, 1]: `value[e]` carries the value at end e, `slope[e]` the
/// derivative at end e.
struct Hermite<S> {
    value: [S; 2],
    slope: [S; 2],
}

fn hermite<S: DualNum<f64> + Copy>(t: S) -> Hermite<S> {
    let t2 = t * t;
    let t3 = t2 * t;
    Hermite {
        value: [t3 * 2.0 - t2 * 3.0 + 1.0, t2 * 3.0 - t3 * 2.0],
        slope: [t3 - t2 * 2.0 + t, t3 - t2],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tricubic_reproduces_knot_data() {
        let mut k = TricubicKnots::<3, 3, 4>::zeros();
        k.f[1][1][2] = 0.7;
        k.fx[1][1][2] = -0.3;
        k.fy[1][1][2] = 0.2;
        k.fz[1][1][2] = 0.5;
        k.f[2][1][2] = 0.1;
        let at = |x: f64, y: f64, z: f64| k.eval(x, y, z);
        assert!((at(1.0, 1.0, 2.0) - 0.7).abs() < 1e-15);
        assert!((at(2.0, 1.0, 2.0) - 0.1).abs() < 1e-15);
        // Derivatives at the knot by forward-mode AD (the patch is only C1 across knots).
        use num_dual::{first_derivative, Dual64};
        let d = |axis: usize| {
            first_derivative(
                |t: Dual64| {
                    let mut p = [Dual64::from(1.0), Dual64::from(1.0), Dual64::from(2.0)];
                    p[axis] += t;
                    k.eval(p[0], p[1], p[2])
                },
                0.0,
            )
            .1
        };
        assert!((d(0) + 0.3).abs() < 1e-14);
        assert!((d(1) - 0.2).abs() < 1e-14);
        assert!((d(2) - 0.5).abs() < 1e-14);
        // A cubic along x is reproduced exactly by Hermite data taken from it.
        let cubic = |x: f64| 0.2 * x * x * x - x * x + 0.5;
        let dcubic = |x: f64| 0.6 * x * x - 2.0 * x;
        let mut c = TricubicKnots::<3, 2, 2>::zeros();
        for i in 0..3 {
            for j in 0..2 {
                for l in 0..2 {
                    c.f[i][j][l] = cubic(i as f64);
                    c.fx[i][j][l] = dcubic(i as f64);
                }
            }
        }
        for x in [0.1, 0.77, 1.3, 1.99] {
            assert!((c.eval(x, 0.4, 0.6) - cubic(x)).abs() < 1e-13);
        }
    }

    #[test]
    fn switch_is_a_step_when_the_range_is_empty() {
        assert_eq!(switch(1.999, 2.0, 2.0), 1.0);
        assert_eq!(switch(2.001, 2.0, 2.0), 0.0);
        assert!((switch(1.85, 1.7, 2.0) - 0.5).abs() < 1e-12);
    }
}

//! Cubic B-spline bases of the shell surface: periodic uniform around the circumference and
//! open (clamped) uniform along the axis.
//!
//! Both are built from integer knots, so a parameter value theta lies in the knot span
//! floor(theta) and one span has four nonzero functions. Values and derivatives follow the
//! Cox-de Boor recursion; derivatives use N'_{i,p} = p [N_{i,p-1} / (u_{i+p} - u_i) -
//! N_{i+1,p-1} / (u_{i+p+1} - u_{i+1})] (de Boor, A Practical Guide to Splines, ch. IX),
//! with 0/0 = 0 at the repeated end knots of the open basis.
//!
//! Index conventions:
//! - periodic with n functions: theta in [0, n), knots u_j = j, and control column c is the
//!   cubic B-spline on [c - 2, c + 2] (its peak at theta = c), taken modulo n. Span s carries
//!   the columns s - 1, s, s + 1, s + 2 (mod n). `wrap` counts how many periods the unwrapped
//!   column index lies beyond [0, n): a surface periodic up to a translation T adds wrap * T
//!   to that control point.
//! - open with m spans: theta in [0, m], knots 0,0,0,0,1,...,m-1,m,m,m,m, m + 3 functions;
//!   span s carries the functions s..s+3.

/// The four cubic B-splines that are nonzero on one knot span, at one parameter value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpanBasis {
    /// Knot span.
    pub span: usize,
    /// Control index of each function (reduced modulo n for a periodic basis).
    pub index: [usize; 4],
    /// Periods between the unwrapped index and `index` (unwrapped = index + wrap * n); always
    /// zero for an open basis.
    pub wrap: [i32; 4],
    pub value: [f64; 4],
    /// d/dtheta.
    pub d1: [f64; 4],
    /// d^2/dtheta^2.
    pub d2: [f64; 4],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum BasisKind {
    /// Uniform and periodic: as many functions as spans.
    Periodic,
    /// Uniform with clamped (fourfold) end knots: spans + 3 functions, interpolating the end
    /// control points.
    Open,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BasisError {
    #[error("a B-spline basis needs at least one knot span (got 0)")]
    NoSpans,
}

/// A uniform cubic B-spline basis over integer knots.
#[derive(Debug, Clone, PartialEq)]
pub struct CubicBasis {
    kind: BasisKind,
    spans: usize,
}

impl CubicBasis {
    /// Periodic basis with `n` functions (and `n` spans), theta in [0, n).
    pub fn periodic(n: usize) -> Result<Self, BasisError> {
        Self::new(BasisKind::Periodic, n)
    }

    /// Open (clamped) basis over `spans` spans: `spans + 3` functions, theta in [0, spans].
    pub fn open(spans: usize) -> Result<Self, BasisError> {
        Self::new(BasisKind::Open, spans)
    }

    pub fn new(kind: BasisKind, spans: usize) -> Result<Self, BasisError> {
        if spans == 0 {
            return Err(BasisError::NoSpans);
        }
        Ok(Self { kind, spans })
    }

    pub fn kind(&self) -> BasisKind {
        self.kind
    }

    pub fn spans(&self) -> usize {
        self.spans
    }

    pub fn functions(&self) -> usize {
        match self.kind {
            BasisKind::Periodic => self.spans,
            BasisKind::Open => self.spans + 3,
        }
    }

    /// The parameter at which function `i` "sits" (Greville abscissa): a control point placed
    /// at f(greville(i)) for every i reproduces any linear f exactly.
    pub fn greville(&self, i: usize) -> f64 {
        match self.kind {
            BasisKind::Periodic => i as f64,
            BasisKind::Open => {
                let m = self.spans as f64;
                let knot = |j: usize| (j as f64 - 3.0).clamp(0.0, m);
                (knot(i + 1) + knot(i + 2) + knot(i + 3)) / 3.0
            }
        }
    }

    /// The knot span holding `theta` (periodic: reduced to [0, n); open: clamped to the
    /// first and last span, so theta = m belongs to the last span).
    pub fn span_of(&self, theta: f64) -> usize {
        let n = self.spans as f64;
        let s = match self.kind {
            BasisKind::Periodic => theta.rem_euclid(n).floor(),
            BasisKind::Open => theta.clamp(0.0, n).floor(),
        };
        (s as usize).min(self.spans - 1)
    }

    /// Basis at `theta` (see [`Self::span_of`] for which span is used).
    pub fn eval(&self, theta: f64) -> SpanBasis {
        let span = self.span_of(theta);
        let local = match self.kind {
            BasisKind::Periodic => theta.rem_euclid(self.spans as f64) - span as f64,
            BasisKind::Open => theta - span as f64,
        };
        self.eval_span(span, local)
    }

    /// Basis on span `span` at local coordinate `t` (theta = span + t; t in [0, 1], values
    /// outside extrapolate the span's polynomial).
    pub fn eval_span(&self, span: usize, t: f64) -> SpanBasis {
        assert!(span < self.spans, "span {span} out of 0..{}", self.spans);
        // The eight knots u_{k-3} .. u_{k+4} around the span [u_k, u_{k+1}).
        let knots: [f64; 8] = match self.kind {
            BasisKind::Periodic => std::array::from_fn(|j| span as f64 - 3.0 + j as f64),
            BasisKind::Open => {
                let m = self.spans as f64;
                std::array::from_fn(|j| (span as f64 - 3.0 + j as f64).clamp(0.0, m))
            }
        };
        let (value, d1, d2) = span_polynomials(&knots, span as f64 + t);
        let (index, wrap) = match self.kind {
            BasisKind::Periodic => {
                let n = self.spans as i64;
                let mut index = [0; 4];
                let mut wrap = [0; 4];
                for r in 0..4 {
                    let c = span as i64 - 1 + r as i64;
                    index[r] = c.rem_euclid(n) as usize;
                    wrap[r] = c.div_euclid(n) as i32;
                }
                (index, wrap)
            }
            BasisKind::Open => (std::array::from_fn(|r| span + r), [0; 4]),
        };
        SpanBasis {
            span,
            index,
            wrap,
            value,
            d1,
            d2,
        }
    }
}

fn ratio(a: f64, b: f64) -> f64 {
    if b == 0.0 {
        0.0
    } else {
        a / b
    }
}

/// Values, first and second derivatives of the four cubics N_{k-3..k} on [u_k, u_{k+1}),
/// given the knots u_{k-3} .. u_{k+4} (local index l = global - (k - 3), so u_k = knots[3]).
fn span_polynomials(knots: &[f64; 8], u: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    // levels[p][r] = N_{k-p+r, p}(u), r = 0..=p.
    let mut levels = [[0.0; 4]; 4];
    levels[0][0] = 1.0;
    for p in 1..=3 {
        for r in 0..=p {
            let li = 3 - p + r; // local knot index of u_i, i = k - p + r
            let left = if r >= 1 { levels[p - 1][r - 1] } else { 0.0 };
            let right = if r < p { levels[p - 1][r] } else { 0.0 };
            levels[p][r] = ratio(u - knots[li], knots[li + p] - knots[li]) * left
                + ratio(knots[li + p + 1] - u, knots[li + p + 1] - knots[li + 1]) * right;
        }
    }
    // First derivatives of the quadratics N_{k-2..k, 2} from the linears.
    let mut dq = [0.0; 3];
    for (r, d) in dq.iter_mut().enumerate() {
        let li = 1 + r;
        let left = if r >= 1 { levels[1][r - 1] } else { 0.0 };
        let right = if r < 2 { levels[1][r] } else { 0.0 };
        *d = 2.0
            * (ratio(left, knots[li + 2] - knots[li])
                - ratio(right, knots[li + 3] - knots[li + 1]));
    }
    let mut value = [0.0; 4];
    let mut d1 = [0.0; 4];
    let mut d2 = [0.0; 4];
    for r in 0..4 {
        let li = r;
        let (left, right) = (
            if r >= 1 { levels[2][r - 1] } else { 0.0 },
            if r < 3 { levels[2][r] } else { 0.0 },
        );
        let (dleft, dright) = (
            if r >= 1 { dq[r - 1] } else { 0.0 },
            if r < 3 { dq[r] } else { 0.0 },
        );
        let (den_l, den_r) = (knots[li + 3] - knots[li], knots[li + 4] - knots[li + 1]);
        value[r] = levels[3][r];
        d1[r] = 3.0 * (ratio(left, den_l) - ratio(right, den_r));
        d2[r] = 3.0 * (ratio(dleft, den_l) - ratio(dright, den_r));
    }
    (value, d1, d2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    fn sample_points(b: &CubicBasis) -> Vec<f64> {
        let n = b.spans() as f64;
        (0..=40).map(|i| n * i as f64 / 40.0 * 0.999_9).collect()
    }

    #[test]
    fn uniform_periodic_basis_matches_the_textbook_blending_functions() {
        let b = CubicBasis::periodic(7).unwrap();
        for t in [0.0, 0.2, 0.5, 0.9] {
            let s = b.eval_span(3, t);
            let expect = [
                (1.0 - t).powi(3) / 6.0,
                (3.0 * t.powi(3) - 6.0 * t * t + 4.0) / 6.0,
                (-3.0 * t.powi(3) + 3.0 * t * t + 3.0 * t + 1.0) / 6.0,
                t.powi(3) / 6.0,
            ];
            for (v, e) in s.value.iter().zip(expect) {
                assert!((v - e).abs() < 1e-15);
            }
            assert_eq!(s.index, [2, 3, 4, 5]);
        }
        // Wrap-around at both ends.
        let s = b.eval_span(0, 0.5);
        assert_eq!((s.index, s.wrap), ([6, 0, 1, 2], [-1, 0, 0, 0]));
        let s = b.eval_span(6, 0.5);
        assert_eq!((s.index, s.wrap), ([5, 6, 0, 1], [0, 0, 1, 1]));
    }

    #[test]
    fn partition_of_unity() {
        for b in [
            CubicBasis::periodic(5).unwrap(),
            CubicBasis::periodic(1).unwrap(),
            CubicBasis::open(1).unwrap(),
            CubicBasis::open(6).unwrap(),
        ] {
            for theta in sample_points(&b) {
                let s = b.eval(theta);
                let sum: f64 = s.value.iter().sum();
                let sum1: f64 = s.d1.iter().sum();
                let sum2: f64 = s.d2.iter().sum();
                assert!((sum - 1.0).abs() < 1e-14, "{b:?} {theta}: {sum}");
                assert!(sum1.abs() < 1e-13 && sum2.abs() < 1e-12, "{sum1} {sum2}");
                assert!(s.value.iter().all(|&v| v >= -1e-15));
            }
        }
    }

    #[test]
    fn periodic_basis_reproduces_linear_functions_through_the_wrap() {
        let b = CubicBasis::periodic(6).unwrap();
        let n = b.functions() as f64;
        for theta in sample_points(&b) {
            let s = b.eval(theta);
            let mut f = 0.0;
            let mut df = 0.0;
            for r in 0..4 {
                let unwrapped = s.index[r] as f64 + s.wrap[r] as f64 * n;
                f += s.value[r] * unwrapped;
                df += s.d1[r] * unwrapped;
            }
            assert!((f - theta).abs() < 1e-13 && (df - 1.0).abs() < 1e-13);
        }
    }

    #[test]
    fn open_basis_reproduces_cubics_exactly() {
        // Interpolate a cubic at the Greville abscissae (Schoenberg-Whitney: nonsingular),
        // then compare value and two derivatives everywhere.
        let f = |x: f64| (1.3 - 0.7 * x + 0.25 * x * x - 0.04 * x * x * x, 0.0);
        let df = |x: f64| -0.7 + 0.5 * x - 0.12 * x * x;
        let ddf = |x: f64| 0.5 - 0.24 * x;
        for spans in [1, 2, 5] {
            let b = CubicBasis::open(spans).unwrap();
            let nf = b.functions();
            let mut a = DMatrix::zeros(nf, nf);
            let mut rhs = DVector::zeros(nf);
            for i in 0..nf {
                let g = b.greville(i);
                let s = b.eval(g);
                for r in 0..4 {
                    a[(i, s.index[r])] += s.value[r];
                }
                rhs[i] = f(g).0;
            }
            let coef = a.lu().solve(&rhs).unwrap();
            for theta in sample_points(&b) {
                let s = b.eval(theta);
                let (mut v, mut d, mut dd) = (0.0, 0.0, 0.0);
                for r in 0..4 {
                    v += s.value[r] * coef[s.index[r]];
                    d += s.d1[r] * coef[s.index[r]];
                    dd += s.d2[r] * coef[s.index[r]];
                }
                assert!((v - f(theta).0).abs() < 1e-12, "{spans} {theta}");
                assert!((d - df(theta)).abs() < 1e-11);
                assert!((dd - ddf(theta)).abs() < 1e-10);
            }
        }
    }

    #[test]
    fn open_basis_greville_points_reproduce_linears_and_interpolate_the_ends() {
        let b = CubicBasis::open(4).unwrap();
        for theta in sample_points(&b) {
            let s = b.eval(theta);
            let f: f64 = (0..4).map(|r| s.value[r] * b.greville(s.index[r])).sum();
            assert!((f - theta).abs() < 1e-13);
        }
        assert_eq!(b.eval(0.0).value, [1.0, 0.0, 0.0, 0.0]);
        assert!((b.eval(4.0).value[3] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn derivatives_match_central_differences() {
        let h = 1e-6;
        for b in [
            CubicBasis::periodic(5).unwrap(),
            CubicBasis::open(1).unwrap(),
            CubicBasis::open(5).unwrap(),
        ] {
            for span in 0..b.spans() {
                for t in [0.13, 0.5, 0.87] {
                    let s = b.eval_span(span, t);
                    let p = b.eval_span(span, t + h);
                    let m = b.eval_span(span, t - h);
                    for r in 0..4 {
                        let d1 = (p.value[r] - m.value[r]) / (2.0 * h);
                        let d2 = (p.d1[r] - m.d1[r]) / (2.0 * h);
                        assert!((d1 - s.d1[r]).abs() < 1e-8, "{b:?} {span} {t} {r}");
                        assert!((d2 - s.d2[r]).abs() < 1e-7, "{b:?} {span} {t} {r}");
                    }
                }
            }
        }
    }

    #[test]
    fn periodic_basis_is_c2_across_span_boundaries() {
        let b = CubicBasis::periodic(5).unwrap();
        let n = b.functions();
        for span in 0..n {
            let left = b.eval_span(span, 1.0);
            let right = b.eval_span((span + 1) % n, 0.0);
            // Accumulate by control index: the two spans share three functions.
            let mut acc = vec![[0.0; 3]; n];
            for r in 0..4 {
                let l = &mut acc[left.index[r]];
                l[0] += left.value[r];
                l[1] += left.d1[r];
                l[2] += left.d2[r];
                let q = &mut acc[right.index[r]];
                q[0] -= right.value[r];
                q[1] -= right.d1[r];
                q[2] -= right.d2[r];
            }
            assert!(acc.iter().flatten().all(|v| v.abs() < 1e-14), "{acc:?}");
        }
    }

    #[test]
    fn zero_spans_is_an_error() {
        assert_eq!(CubicBasis::open(0), Err(BasisError::NoSpans));
    }
}

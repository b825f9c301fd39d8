//! Gauss-Legendre quadrature rules as plain data on the unit interval and the unit square
//! (one knot span of the tensor-product surface).
//!
//! An n-point rule integrates polynomials of degree 2n - 1 exactly. Nodes and weights on
//! [-1, 1] are the classical closed forms (Abramowitz & Stegun 25.4.29) for n <= 4 and, up to
//! [`MAX_ORDER`], the roots of P_n found by Newton's method from the Tricomi estimate
//! cos(pi (i - 1/4) / (n + 1/2)), with w_i = 2 / ((1 - x_i^2) P_n'(x_i)^2) (A&S 25.4.29 and
//! 22.16.6), mapped to [0, 1]. Higher orders let a term sample a coarse span finely (the vdW
//! integrand varies on the 1-2 A scale of the kernel, whatever the span length).

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QuadratureError {
    #[error("Gauss-Legendre order {0} is not available: choose 1 to 16 points per direction")]
    UnsupportedOrder(usize),
}

/// A rule on [0, 1]: sum_i weights[i] f(points[i]) ~ integral_0^1 f.
#[derive(Debug, Clone, PartialEq)]
pub struct Rule1 {
    pub points: Vec<f64>,
    pub weights: Vec<f64>,
}

/// A rule on [0, 1]^2.
#[derive(Debug, Clone, PartialEq)]
pub struct Rule2 {
    pub points: Vec<[f64; 2]>,
    pub weights: Vec<f64>,
}

impl Rule1 {
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

impl Rule2 {
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Highest Gauss-Legendre order offered.
pub const MAX_ORDER: usize = 16;

/// P_n(x) and P_n'(x) by the three-term recurrence.
fn legendre(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    for k in 2..=n {
        let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
        p0 = p1;
        p1 = p2;
    }
    (p1, n as f64 * (x * p1 - p0) / (x * x - 1.0))
}

/// Nodes and weights on [-1, 1] of the n-point rule, n >= 2, by Newton on P_n.
fn newton_rule(n: usize) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = (1..=n)
        .map(|i| {
            let mut x = (std::f64::consts::PI * (i as f64 - 0.25) / (n as f64 + 0.5)).cos();
            for _ in 0..100 {
                let (p, dp) = legendre(n, x);
                let dx = p / dp;
                x -= dx;
                if dx.abs() < 1e-16 {
                    break;
                }
            }
            let dp = legendre(n, x).1;
            (x, 2.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect();
    out.reverse();
    out
}

/// The `order`-point Gauss-Legendre rule on [0, 1], order 1..=[`MAX_ORDER`].
pub fn gauss_legendre(order: usize) -> Result<Rule1, QuadratureError> {
    // (node, weight) pairs on [-1, 1].
    let on_pm1: Vec<(f64, f64)> = match order {
        1 => vec![(0.0, 2.0)],
        2 => {
            let x = 1.0 / 3f64.sqrt();
            vec![(-x, 1.0), (x, 1.0)]
        }
        3 => {
            let x = (3.0f64 / 5.0).sqrt();
            vec![(-x, 5.0 / 9.0), (0.0, 8.0 / 9.0), (x, 5.0 / 9.0)]
        }
        4 => {
            let r = (6.0f64 / 5.0).sqrt();
            let inner = (3.0 / 7.0 - 2.0 / 7.0 * r).sqrt();
            let outer = (3.0 / 7.0 + 2.0 / 7.0 * r).sqrt();
            let w_inner = (18.0 + 30f64.sqrt()) / 36.0;
            let w_outer = (18.0 - 30f64.sqrt()) / 36.0;
            vec![
                (-outer, w_outer),
                (-inner, w_inner),
                (inner, w_inner),
                (outer, w_outer),
            ]
        }
        n if (5..=MAX_ORDER).contains(&n) => newton_rule(n),
        n => return Err(QuadratureError::UnsupportedOrder(n)),
    };
    Ok(Rule1 {
        points: on_pm1.iter().map(|&(x, _)| 0.5 * (1.0 + x)).collect(),
        weights: on_pm1.iter().map(|&(_, w)| 0.5 * w).collect(),
    })
}

/// Tensor product: points (a_i, b_j) ordered with the first direction fastest.
pub fn tensor(a: &Rule1, b: &Rule1) -> Rule2 {
    let mut points = Vec::with_capacity(a.len() * b.len());
    let mut weights = Vec::with_capacity(a.len() * b.len());
    for (&pb, &wb) in b.points.iter().zip(&b.weights) {
        for (&pa, &wa) in a.points.iter().zip(&a.weights) {
            points.push([pa, pb]);
            weights.push(wa * wb);
        }
    }
    Rule2 { points, weights }
}

/// The tensor-product Gauss-Legendre rule with `orders[d]` points in direction d.
pub fn gauss_legendre_2d(orders: [usize; 2]) -> Result<Rule2, QuadratureError> {
    Ok(tensor(
        &gauss_legendre(orders[0])?,
        &gauss_legendre(orders[1])?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_dimensional_rules_are_exact_to_degree_2n_minus_1() {
        for n in 1..=MAX_ORDER {
            let r = gauss_legendre(n).unwrap();
            assert_eq!(r.len(), n);
            for p in 0..=(2 * n) {
                let q: f64 = r
                    .points
                    .iter()
                    .zip(&r.weights)
                    .map(|(x, w)| w * x.powi(p as i32))
                    .sum();
                let exact = 1.0 / (p as f64 + 1.0);
                if p < 2 * n {
                    assert!((q - exact).abs() < 2e-15, "order {n}, degree {p}: {q}");
                } else {
                    // Degree 2n is the first one the rule misses, by the Gauss remainder
                    // (n!)^4 / ((2n + 1) ((2n)!)^2) on [0, 1] (A&S 25.4.30 with f = x^2n).
                    let fact = |k: usize| (1..=k).map(|i| i as f64).product::<f64>();
                    let remainder = fact(n).powi(4) / ((2 * n + 1) as f64 * fact(2 * n).powi(2));
                    let miss = exact - q;
                    assert!(
                        (miss - remainder).abs() < 1e-6 * remainder + 4e-16,
                        "order {n}, degree {p}: missed by {miss:e}, remainder {remainder:e}"
                    );
                }
            }
        }
    }

    #[test]
    fn tensor_rules_integrate_monomials_exactly() {
        for na in 1..=4 {
            for nb in 1..=4 {
                let r = gauss_legendre_2d([na, nb]).unwrap();
                assert_eq!(r.len(), na * nb);
                for pa in 0..2 * na {
                    for pb in 0..2 * nb {
                        let q: f64 = r
                            .points
                            .iter()
                            .zip(&r.weights)
                            .map(|(x, w)| w * x[0].powi(pa as i32) * x[1].powi(pb as i32))
                            .sum();
                        let exact = 1.0 / ((pa + 1) * (pb + 1)) as f64;
                        assert!((q - exact).abs() < 1e-15, "{na}x{nb}: x^{pa} y^{pb}");
                    }
                }
            }
        }
    }

    #[test]
    fn points_lie_inside_the_span_and_are_symmetric() {
        for n in 1..=MAX_ORDER {
            let r = gauss_legendre(n).unwrap();
            for i in 0..n {
                assert!(r.points[i] > 0.0 && r.points[i] < 1.0);
                assert!((r.points[i] + r.points[n - 1 - i] - 1.0).abs() < 1e-15);
                assert!((r.weights[i] - r.weights[n - 1 - i]).abs() < 1e-15);
                if i > 0 {
                    assert!(r.points[i] > r.points[i - 1], "order {n}: nodes ascending");
                }
            }
        }
    }

    #[test]
    fn unsupported_orders_name_the_choices() {
        for n in [0, MAX_ORDER + 1] {
            let e = gauss_legendre(n).unwrap_err();
            assert!(e.to_string().contains("choose 1 to 16"));
        }
    }
}

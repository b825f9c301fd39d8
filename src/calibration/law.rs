//! The continuum bridge law (PHYSICS.md section 3).
//!
//! Between a material point X on one wall and the facing point X' on the next,
//! V_bg(r, theta) = V_r(r) + V_theta(theta) with
//!
//! * V_r(r) = k_r / 2 (r - r_0)^2,
//! * V_theta(theta) = k_theta / 2 (theta - theta_0)^2, theta_0 = 0 for every bridge type,
//!   theta measured from the radial direction,
//! * the bridge removed (V_bg = 0) for r > r_cut: the law has a step there, as in the paper.
//!
//! r_0 is not the relaxed bond geometry: the continuum reference state (walls undeformed,
//! material gap d) carries the pre-strain energy V_r(d) = k_r / 2 (d - r_0)^2 with r_0 < d.
//! Every scalar building block returns its value and derivative together.

/// A scalar function value and its derivative with respect to the one argument.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValueDerivative {
    pub value: f64,
    pub derivative: f64,
}

impl ValueDerivative {
    pub const ZERO: Self = Self {
        value: 0.0,
        derivative: 0.0,
    };
}

/// Parameters of one bridge law, in eV, Angstrom and radians.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BridgeLaw {
    /// Rest length r_0 of the radial spring (A).
    pub r0_a: f64,
    /// Radial stiffness k_r (eV/A^2).
    pub k_r_ev_per_a2: f64,
    /// Angular stiffness k_theta (eV/rad^2).
    pub k_theta_ev_per_rad2: f64,
    /// Cutoff r_cut (A): no bridge beyond it.
    pub r_cut_a: f64,
}

/// Geometry of a sheared bridge: r = sqrt(d^2 + u^2), theta = atan(u / d), each with its
/// derivative with respect to the axial displacement u.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShearGeometry {
    pub r: ValueDerivative,
    pub theta: ValueDerivative,
}

impl ShearGeometry {
    /// Two facing points a material gap `gap_a` apart, displaced axially by `u_a`.
    pub fn new(gap_a: f64, u_a: f64) -> Self {
        let r = gap_a.hypot(u_a);
        Self {
            r: ValueDerivative {
                value: r,
                derivative: u_a / r,
            },
            theta: ValueDerivative {
                value: u_a.atan2(gap_a),
                derivative: gap_a / (r * r),
            },
        }
    }
}

impl BridgeLaw {
    /// V_r(r) = k_r / 2 (r - r_0)^2 and dV_r/dr, ignoring the cutoff.
    pub fn radial(&self, r_a: f64) -> ValueDerivative {
        let x = r_a - self.r0_a;
        ValueDerivative {
            value: 0.5 * self.k_r_ev_per_a2 * x * x,
            derivative: self.k_r_ev_per_a2 * x,
        }
    }

    /// V_theta(theta) = k_theta / 2 theta^2 and dV_theta/dtheta (theta_0 = 0).
    pub fn angular(&self, theta_rad: f64) -> ValueDerivative {
        ValueDerivative {
            value: 0.5 * self.k_theta_ev_per_rad2 * theta_rad * theta_rad,
            derivative: self.k_theta_ev_per_rad2 * theta_rad,
        }
    }

    /// Whether the bridge exists at length `r_a` (removed for r > r_cut).
    pub fn is_bonded(&self, r_a: f64) -> bool {
        r_a <= self.r_cut_a
    }

    /// V_bg(r, theta) with the cutoff, and its partial derivatives (dV/dr, dV/dtheta).
    pub fn energy(&self, r_a: f64, theta_rad: f64) -> (f64, f64, f64) {
        if !self.is_bonded(r_a) {
            return (0.0, 0.0, 0.0);
        }
        let vr = self.radial(r_a);
        let vt = self.angular(theta_rad);
        (vr.value + vt.value, vr.derivative, vt.derivative)
    }

    /// Pre-strain energy of the continuum reference state, V_r(d) = k_r / 2 (d - r_0)^2.
    pub fn pre_strain_energy(&self, gap_a: f64) -> f64 {
        self.radial(gap_a).value
    }

    /// Pulling energy above the reference, V_r(d + s) - V_r(d)
    /// = k_r / 2 [(d + s - r_0)^2 - (d - r_0)^2], and its derivative in s (the pulling force),
    /// ignoring the cutoff.
    pub fn pull_energy(&self, gap_a: f64, s_a: f64) -> ValueDerivative {
        let v = self.radial(gap_a + s_a);
        ValueDerivative {
            value: v.value - self.pre_strain_energy(gap_a),
            derivative: v.derivative,
        }
    }

    /// The radial part of the shearing energy above the reference, V_r(r(u)) - V_r(d), and
    /// its derivative in u, ignoring the cutoff.
    pub fn shear_radial_energy(&self, gap_a: f64, u_a: f64) -> ValueDerivative {
        let g = ShearGeometry::new(gap_a, u_a);
        let v = self.radial(g.r.value);
        ValueDerivative {
            value: v.value - self.pre_strain_energy(gap_a),
            derivative: v.derivative * g.r.derivative,
        }
    }

    /// The whole shearing energy above the reference, V_r(r(u)) - V_r(d) + V_theta(theta(u)),
    /// and its derivative in u, ignoring the cutoff.
    pub fn shear_energy(&self, gap_a: f64, u_a: f64) -> ValueDerivative {
        let g = ShearGeometry::new(gap_a, u_a);
        let radial = self.shear_radial_energy(gap_a, u_a);
        let angular = self.angular(g.theta.value);
        ValueDerivative {
            value: radial.value + angular.value,
            derivative: radial.derivative + angular.derivative * g.theta.derivative,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LAW: BridgeLaw = BridgeLaw {
        r0_a: 2.8,
        k_r_ev_per_a2: 2.7,
        k_theta_ev_per_rad2: 13.7,
        r_cut_a: 5.2,
    };
    const GAP: f64 = 3.39;

    fn central_difference(f: impl Fn(f64) -> f64, x: f64) -> f64 {
        let h = 1e-6;
        (f(x + h) - f(x - h)) / (2.0 * h)
    }

    #[test]
    fn derivatives_match_finite_differences() {
        for x in [0.0, 0.13, 0.7, 1.9] {
            let fd = central_difference(|s| LAW.pull_energy(GAP, s).value, x);
            assert!((LAW.pull_energy(GAP, x).derivative - fd).abs() < 1e-7);
            let fd = central_difference(|u| LAW.shear_energy(GAP, u).value, x);
            assert!((LAW.shear_energy(GAP, x).derivative - fd).abs() < 1e-7);
            let fd = central_difference(|u| LAW.shear_radial_energy(GAP, u).value, x);
            assert!((LAW.shear_radial_energy(GAP, x).derivative - fd).abs() < 1e-7);
            let fd = central_difference(|u| ShearGeometry::new(GAP, u).theta.value, x);
            assert!((ShearGeometry::new(GAP, x).theta.derivative - fd).abs() < 1e-8);
            let fd = central_difference(|r| LAW.radial(r).value, GAP + x);
            assert!((LAW.radial(GAP + x).derivative - fd).abs() < 1e-7);
            let fd = central_difference(|t| LAW.angular(t).value, x);
            assert!((LAW.angular(x).derivative - fd).abs() < 1e-6);
        }
    }

    #[test]
    fn reference_state_carries_the_pre_strain_energy() {
        let e_pre = LAW.pre_strain_energy(GAP);
        assert!((e_pre - 0.5 * 2.7 * 0.59 * 0.59).abs() < 1e-12);
        assert_eq!(LAW.pull_energy(GAP, 0.0).value, 0.0);
        // The pre-stretched spring pulls back already at s = 0.
        assert!((LAW.pull_energy(GAP, 0.0).derivative - 2.7 * 0.59).abs() < 1e-12);
        assert_eq!(LAW.shear_energy(GAP, 0.0).value, 0.0);
    }

    #[test]
    fn cutoff_removes_the_bridge() {
        let (v, dr, dt) = LAW.energy(5.2 + 1e-9, 0.1);
        assert_eq!((v, dr, dt), (0.0, 0.0, 0.0));
        let (v, _, _) = LAW.energy(5.2, 0.0);
        assert!((v - 0.5 * 2.7 * 2.4 * 2.4).abs() < 1e-12);
    }
}

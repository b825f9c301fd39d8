//! The flat graphene reference lattice, oriented by a wall's chirality.
//!
//! Reference coordinates X = (X1, X2): X1 along the chiral vector C_h = n a1 + m a2 (around
//! the circumference once rolled), X2 along the tube axis. In the canonical frame
//! a1 = sqrt(3) a0 (1, 0), a2 = sqrt(3) a0 (1/2, sqrt(3)/2), and the three bonds of a
//! sublattice-A atom are d1 = (a1 + a2)/3, d2 = d1 - a1, d3 = d1 - a2.
//! With chirality (1, 0) (zigzag along X1) one bond is parallel to X2: the sheet convention
//! of the LAMMPS fixtures (x zigzag, y armchair).

use crate::math::Vec2;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Chirality {
    pub n: u32,
    pub m: u32,
}

impl Chirality {
    pub const fn new(n: u32, m: u32) -> Self {
        Self { n, m }
    }
    /// The sheet orientation of the fixtures: X1 along zigzag.
    pub const ZIGZAG_FRAME: Chirality = Chirality::new(1, 0);
}

impl std::str::FromStr for Chirality {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("chirality `{s}` is not of the form N,M with N >= M >= 0, N > 0");
        let (a, b) = s.split_once(',').ok_or_else(bad)?;
        let n: u32 = a.trim().parse().map_err(|_| bad())?;
        let m: u32 = b.trim().parse().map_err(|_| bad())?;
        if n == 0 || m > n {
            return Err(bad());
        }
        Ok(Self { n, m })
    }
}

impl std::fmt::Display for Chirality {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({},{})", self.n, self.m)
    }
}

/// Reference graphene lattice with bond length `a0`, rotated so that X1 is along C_h.
#[derive(Debug, Clone)]
pub struct ReferenceLattice {
    pub a0: f64,
    pub chirality: Chirality,
    /// The three bond vectors of a sublattice-A atom, in reference coordinates.
    pub bonds: [Vec2; 3],
}

impl ReferenceLattice {
    pub fn new(a0: f64, chirality: Chirality) -> Self {
        let s3 = 3f64.sqrt();
        let a1 = Vec2::new(s3 * a0, 0.0);
        let a2 = Vec2::new(0.5 * s3 * a0, 1.5 * a0);
        let ch = a1 * chirality.n as f64 + a2 * chirality.m as f64;
        let (sin, cos) = (ch.y / ch.norm(), ch.x / ch.norm());
        let rot = |v: Vec2| Vec2::new(cos * v.x + sin * v.y, -sin * v.x + cos * v.y);
        let d1 = (a1 + a2) / 3.0;
        Self {
            a0,
            chirality,
            bonds: [rot(d1), rot(d1 - a1), rot(d1 - a2)],
        }
    }

    /// Reference area per atom, (3 sqrt(3) / 4) a0^2.
    pub fn area_per_atom(&self) -> f64 {
        0.75 * 3f64.sqrt() * self.a0 * self.a0
    }

    /// |C_h|: the reference circumference of the rolled wall.
    pub fn circumference(&self) -> f64 {
        let (n, m) = (self.chirality.n as f64, self.chirality.m as f64);
        3f64.sqrt() * self.a0 * (n * n + n * m + m * m).sqrt()
    }

    /// The shortest second-neighbour distance of the unrelaxed rolled-up wall (A): the six
    /// second-neighbour vectors a0 (d_m - d_n) mapped onto the cylinder of radius |C_h| / 2 pi
    /// as the exponential Cauchy-Born rule maps them (angle x1 / R around, x2 along; chord
    /// 2 R sin(x1 / 2R)). The three-neighbour lattice energy needs it above the C-C cutoff
    /// (2 A); for very small tubes it is not: 0 for (1,0), whose second neighbour along C_h
    /// is the atom itself, 1.57 A for (2,0), 2.03 A for (3,0).
    pub fn rolled_second_neighbour_distance(&self) -> f64 {
        let r = self.circumference() / std::f64::consts::TAU;
        let d = &self.bonds;
        let mut best = f64::INFINITY;
        for m in 0..3 {
            for n in 0..3 {
                if m != n {
                    let v = d[m] - d[n];
                    let chord = 2.0 * r * (0.5 * v.x / r).sin();
                    best = best.min(chord.hypot(v.y));
                }
            }
        }
        best
    }

    /// Number of atoms in one translational period of the (n, m) tube: 4 (n^2+nm+m^2)/d_R,
    /// d_R = gcd(2n + m, 2m + n).
    pub fn atoms_per_period(&self) -> u64 {
        let (n, m) = (self.chirality.n as u64, self.chirality.m as u64);
        let dr = gcd(2 * n + m, 2 * m + n);
        4 * (n * n + n * m + m * m) / dr
    }

    /// Axial length of one translational period: sqrt(3) |C_h| / d_R.
    pub fn axial_period(&self) -> f64 {
        let (n, m) = (self.chirality.n as u64, self.chirality.m as u64);
        let dr = gcd(2 * n + m, 2 * m + n) as f64;
        3f64.sqrt() * self.circumference() / dr
    }
}

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bonds_have_length_a0_and_sum_to_zero() {
        for ch in [(1, 0), (5, 5), (6, 4), (17, 0)] {
            let l = ReferenceLattice::new(1.42, Chirality::new(ch.0, ch.1));
            let sum: Vec2 = l.bonds.iter().sum();
            assert!(sum.norm() < 1e-14);
            for b in &l.bonds {
                assert!((b.norm() - 1.42).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn armchair_has_a_bond_along_the_circumference_and_zigzag_along_the_axis() {
        let arm = ReferenceLattice::new(1.0, Chirality::new(5, 5));
        assert!(arm.bonds.iter().any(|b| b.y.abs() < 1e-14));
        let zig = ReferenceLattice::new(1.0, Chirality::new(8, 0));
        assert!(zig.bonds.iter().any(|b| b.x.abs() < 1e-14));
    }

    #[test]
    fn tube_geometry_matches_the_textbook_formulas() {
        // (5,5): radius 3 n a0 / (2 pi), 4n atoms per period sqrt(3) a0.
        let l = ReferenceLattice::new(1.42, Chirality::new(5, 5));
        let r = l.circumference() / (2.0 * std::f64::consts::PI);
        assert!((r - 3.0 * 5.0 * 1.42 / (2.0 * std::f64::consts::PI)).abs() < 1e-12);
        assert_eq!(l.atoms_per_period(), 20);
        assert!((l.axial_period() - 3f64.sqrt() * 1.42).abs() < 1e-12);
        // (6,4): d_R = gcd(16, 14) = 2, N = 4 * 76 / 2 = 152.
        assert_eq!(
            ReferenceLattice::new(1.42, Chirality::new(6, 4)).atoms_per_period(),
            152
        );
    }
}

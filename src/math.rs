//! Concrete linear-algebra aliases used across cntqc (fixed-size nalgebra types for
//! everything pointwise, dynamic vectors for global quantities).

pub type Vec2 = nalgebra::Vector2<f64>;
pub type Vec3 = nalgebra::Vector3<f64>;
pub type Mat2 = nalgebra::Matrix2<f64>;
pub type Mat3 = nalgebra::Matrix3<f64>;
/// A tangent basis: two 3-vectors as columns.
pub type Mat3x2 = nalgebra::Matrix3x2<f64>;
pub type DVec = nalgebra::DVector<f64>;

/// A symmetric 2x2 tensor stored as (xx, yy, xy); used for the metric C and the curvature K.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sym2 {
    pub xx: f64,
    pub yy: f64,
    pub xy: f64,
}

impl Sym2 {
    pub const fn new(xx: f64, yy: f64, xy: f64) -> Self {
        Self { xx, yy, xy }
    }
    pub const fn identity() -> Self {
        Self::new(1.0, 1.0, 0.0)
    }
    pub const fn zero() -> Self {
        Self::new(0.0, 0.0, 0.0)
    }
    pub fn to_mat(self) -> Mat2 {
        Mat2::new(self.xx, self.xy, self.xy, self.yy)
    }
    pub fn from_mat(m: &Mat2) -> Self {
        Self::new(m[(0, 0)], m[(1, 1)], 0.5 * (m[(0, 1)] + m[(1, 0)]))
    }
    pub fn as_array(self) -> [f64; 3] {
        [self.xx, self.yy, self.xy]
    }
    pub fn from_array(a: [f64; 3]) -> Self {
        Self::new(a[0], a[1], a[2])
    }
}

/// A 3-vector over a generic scalar (f64 or a num-dual number), for kernels that are
/// differentiated by forward-mode automatic differentiation.
#[derive(Debug, Clone, Copy)]
pub struct GVec3<S> {
    pub x: S,
    pub y: S,
    pub z: S,
}

impl<S: num_dual::DualNum<f64> + Copy> GVec3<S> {
    pub fn new(x: S, y: S, z: S) -> Self {
        Self { x, y, z }
    }
    pub fn dot(&self, o: &Self) -> S {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    pub fn cross(&self, o: &Self) -> Self {
        Self::new(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }
    pub fn norm(&self) -> S {
        self.dot(self).sqrt()
    }
    pub fn sub(&self, o: &Self) -> Self {
        Self::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
    pub fn neg(&self) -> Self {
        Self::new(-self.x, -self.y, -self.z)
    }
    pub fn re(&self) -> Vec3 {
        Vec3::new(self.x.re(), self.y.re(), self.z.re())
    }
}

//! Small geometric types shared by the whole crate: `Vec3`, `Mat3` (nalgebra) and the axis-aligned box.
//!
//! Conventions: positions and vectors in any consistent length unit; a velocity gradient is stored as
//! `G[(i, j)] = ∂u_i/∂x_j` (row = velocity component, column = derivative direction).

/// A 3-vector of `f64` (position, vortex strength, velocity, dipole moment).
pub type Vec3 = nalgebra::Vector3<f64>;

/// A 3×3 matrix of `f64`; as a velocity gradient, `G[(i, j)] = ∂u_i/∂x_j`.
pub type Mat3 = nalgebra::Matrix3<f64>;

/// `v / |v|` for a finite non-zero `v` of any magnitude (`None` for the zero vector or a
/// non-finite `v`).
///
/// `v` is first scaled by a power of two that brings its largest component near 1, which is exact,
/// so |v|² can neither overflow (|v| ≳ 1.3e154 made `normalize` return zeros or NaN) nor lose its
/// digits to underflow (|v| ≲ 1e-154), and for an ordinary `v` the result is bitwise that of
/// `v.normalize()`.
///
/// ```
/// use vortex_fmm::{Vec3, geom::unit};
/// let u = unit(Vec3::new(1e200, 1e200, 0.0)).unwrap();
/// assert!((u.x - 0.5f64.sqrt()).abs() < 1e-15 && u.z == 0.0);
/// assert!(unit(Vec3::zeros()).is_none());
/// ```
pub fn unit(v: Vec3) -> Option<Vec3> {
    let largest = v.amax();
    if !(largest.is_finite() && largest > 0.0) {
        return None;
    }
    // floor(log2) may be off by one at a power of two; the largest component then lies in
    // [1/2, 4), as good. Two factors: 2^±1074 alone is outside the f64 range.
    let e = largest.log2().floor() as i32;
    let half = -e / 2;
    let scaled = v * 2f64.powi(half) * 2f64.powi(-e - half);
    Some(scaled.normalize())
}

/// Axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

impl Aabb {
    /// The empty box (min = +∞, max = −∞); growing it with a point gives that point's box.
    pub fn empty() -> Self {
        Self {
            min: [f64::INFINITY; 3],
            max: [f64::NEG_INFINITY; 3],
        }
    }

    /// Grows the box to contain `p`.
    pub fn grow(&mut self, p: [f64; 3]) {
        for d in 0..3 {
            self.min[d] = self.min[d].min(p[d]);
            self.max[d] = self.max[d].max(p[d]);
        }
    }

    /// Whether no point was ever added.
    pub fn is_empty(&self) -> bool {
        self.min[0] > self.max[0]
    }

    /// Box centre.
    pub fn center(&self) -> [f64; 3] {
        std::array::from_fn(|d| 0.5 * (self.min[d] + self.max[d]))
    }

    /// Largest edge length.
    pub fn max_extent(&self) -> f64 {
        (0..3).map(|d| self.max[d] - self.min[d]).fold(0.0, f64::max)
    }
}

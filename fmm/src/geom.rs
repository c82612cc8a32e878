//! Small geometric types shared by the whole crate: `Vec3`, `Mat3` (nalgebra) and the axis-aligned box.
//!
//! Conventions: positions and vectors in any consistent length unit; a velocity gradient is stored as
//! `G[(i, j)] = ∂u_i/∂x_j` (row = velocity component, column = derivative direction).

/// A 3-vector of `f64` (position, vortex strength, velocity, dipole moment).
pub type Vec3 = nalgebra::Vector3<f64>;

/// A 3×3 matrix of `f64`; as a velocity gradient, `G[(i, j)] = ∂u_i/∂x_j`.
pub type Mat3 = nalgebra::Matrix3<f64>;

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

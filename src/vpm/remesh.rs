//! Redistribution (remeshing) of particle strengths onto a Cartesian lattice with Monaghan's (1985)
//! M4′ kernel (DESIGN §5.3), applied as a tensor product over the 4×4×4 nodes around a particle:
//!
//! W(s) = 1 − 5s²/2 + 3|s|³/2 (|s| ≤ 1),  (2 − |s|)² (1 − |s|)/2 (1 < |s| ≤ 2),  0 beyond.
//!
//! W reproduces polynomials up to degree 2, so Σα, the linear impulse ½Σ x×α (first moments) and
//! the second moments in the angular impulse are conserved by the interpolation itself (to
//! round-off); dropping the nodes below a relative strength threshold is the only loss, and is
//! reported. New particles sit on the nodes with volume h³.

use std::collections::HashMap;

use vortex_fmm::Vec3;

use crate::vpm::error::VpmError;
use crate::vpm::particles::Particles;

/// The M4′ weight W(s).
pub fn m4prime(s: f64) -> f64 {
    let a = s.abs();
    if a <= 1.0 {
        1.0 - 2.5 * a * a + 1.5 * a * a * a
    } else if a <= 2.0 {
        0.5 * (2.0 - a) * (2.0 - a) * (1.0 - a)
    } else {
        0.0
    }
}

/// A Cartesian lattice: nodes at origin + h (i, j, k).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lattice {
    /// Spacing h.
    pub h: f64,
    /// A node.
    pub origin: Vec3,
}

/// What a redistribution did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RemeshReport {
    /// Particles redistributed.
    pub redistributed: usize,
    /// Particles kept as they were (outside the region).
    pub kept: usize,
    /// Lattice particles created.
    pub created: usize,
    /// Nodes dropped below the threshold.
    pub dropped: usize,
    /// Σ|α| of the dropped nodes over Σ|α| of all nodes.
    pub dropped_fraction: f64,
}

impl Lattice {
    /// A lattice of spacing `h` through `origin`.
    ///
    /// # Errors
    /// [`VpmError::InvalidSetting`] unless h is finite and > 0.
    pub fn new(h: f64, origin: Vec3) -> Result<Self, VpmError> {
        if !(h.is_finite() && h > 0.0) {
            return Err(VpmError::InvalidSetting {
                what: "lattice spacing h",
                value: h,
                hint: "a finite length > 0, typically σ/1.2 to σ/1.5",
            });
        }
        Ok(Self { h, origin })
    }

    /// Redistributes the particles for which `region(x)` holds onto the lattice, keeps the others,
    /// and drops nodes with |α| below `threshold` × the largest node |α|.
    pub fn remesh(&self, p: &mut Particles, threshold: f64, region: impl Fn(Vec3) -> bool) -> RemeshReport {
        let mut nodes: HashMap<[i64; 3], Vec3> = HashMap::with_capacity(8 * p.len());
        let mut report = RemeshReport::default();
        let h = self.h;
        for i in 0..p.len() {
            if !region(p.x[i]) {
                continue;
            }
            report.redistributed += 1;
            let s = (p.x[i] - self.origin) / h;
            let base = [s.x.floor() as i64 - 1, s.y.floor() as i64 - 1, s.z.floor() as i64 - 1];
            let mut w = [[0.0; 4]; 3];
            for (axis, wa) in w.iter_mut().enumerate() {
                for (k, wk) in wa.iter_mut().enumerate() {
                    *wk = m4prime(s[axis] - (base[axis] + k as i64) as f64);
                }
            }
            let a = p.alpha[i];
            for (a_i, wx) in w[0].iter().enumerate() {
                for (b_i, wy) in w[1].iter().enumerate() {
                    let wxy = wx * wy;
                    for (c_i, wz) in w[2].iter().enumerate() {
                        let key = [base[0] + a_i as i64, base[1] + b_i as i64, base[2] + c_i as i64];
                        *nodes.entry(key).or_insert_with(Vec3::zeros) += a * (wxy * wz);
                    }
                }
            }
        }
        p.retain(|x, _, _| !region(x));
        report.kept = p.len();
        let mut nodes: Vec<([i64; 3], Vec3)> = nodes.into_iter().collect();
        nodes.sort_unstable_by_key(|(k, _)| *k);
        let max = nodes.iter().map(|(_, a)| a.norm()).fold(0.0, f64::max);
        let (mut total, mut lost) = (0.0, 0.0);
        let volume = h * h * h;
        for (key, a) in nodes {
            let m = a.norm();
            total += m;
            if m < threshold * max || m == 0.0 {
                report.dropped += 1;
                lost += m;
                continue;
            }
            let x = self.origin + Vec3::new(key[0] as f64, key[1] as f64, key[2] as f64) * h;
            p.push(x, a, volume);
            report.created += 1;
        }
        report.dropped_fraction = if total > 0.0 { lost / total } else { 0.0 };
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// M4′ is a partition of unity and reproduces s and s² on the integers (the moment conditions
    /// behind the conservation of Σα and the impulses): to round-off for any offset.
    #[test]
    fn m4prime_moments() {
        for k in 0..50 {
            let s = k as f64 / 50.0;
            let m = |p: i32| -> f64 { (-3..=3).map(|j| (s - j as f64).powi(p) * m4prime(s - j as f64)).sum() };
            assert!((m(0) - 1.0).abs() < 1e-15);
            assert!(m(1).abs() < 1e-15);
            assert!(m(2).abs() < 1e-15);
        }
        // Interpolating: 1 at its own node, 0 at the others, compact support of 2.
        assert!((m4prime(0.0) - 1.0).abs() < 1e-16 && m4prime(1.0).abs() < 1e-16 && m4prime(2.0).abs() < 1e-16);
        assert!(m4prime(2.5).abs() < 1e-300 && m4prime(-3.0).abs() < 1e-300);
    }
}

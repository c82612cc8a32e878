//! The particle field: positions x_p, vortex strengths α_p = ∫ω dV and volumes V_p in a structure of
//! arrays, with one Gaussian core size σ for all (the engine evaluates one σ per call). Adding and
//! removing particles reuses the arrays' capacity.

use vortex_fmm::Vec3;

use crate::vpm::error::VpmError;

/// Vortex particles with a common Gaussian core size σ (standard deviation).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Particles {
    /// Positions.
    pub x: Vec<Vec3>,
    /// Vortex strengths α = ∫ω dV (pseudovectors).
    pub alpha: Vec<Vec3>,
    /// Volumes (h³ for particles on a lattice of spacing h).
    pub volume: Vec<f64>,
    /// Core size σ of every particle.
    pub sigma: f64,
}

impl Particles {
    /// An empty field of core size `sigma`.
    ///
    /// # Errors
    /// [`VpmError::InvalidSetting`] unless σ is finite and > 0.
    pub fn new(sigma: f64) -> Result<Self, VpmError> {
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(VpmError::InvalidSetting {
                what: "core size sigma",
                value: sigma,
                hint: "a finite length > 0, typically 1 to 2 lattice spacings",
            });
        }
        Ok(Self {
            sigma,
            ..Self::default()
        })
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Adds one particle.
    pub fn push(&mut self, x: Vec3, alpha: Vec3, volume: f64) {
        self.x.push(x);
        self.alpha.push(alpha);
        self.volume.push(volume);
    }

    /// Removes every particle.
    pub fn clear(&mut self) {
        self.x.clear();
        self.alpha.clear();
        self.volume.clear();
    }

    /// Keeps the particles for which `keep(x, α, V)` is true, in order, in place; `keep` is called
    /// once per particle, in index order.
    pub fn retain(&mut self, mut keep: impl FnMut(Vec3, Vec3, f64) -> bool) {
        let mut kept = 0;
        for i in 0..self.len() {
            if keep(self.x[i], self.alpha[i], self.volume[i]) {
                self.x[kept] = self.x[i];
                self.alpha[kept] = self.alpha[i];
                self.volume[kept] = self.volume[i];
                kept += 1;
            }
        }
        self.x.truncate(kept);
        self.alpha.truncate(kept);
        self.volume.truncate(kept);
    }

    /// Deletes the particles on the far side of the plane through `point` with normal `normal`
    /// (n·(x − point) > 0); returns how many were deleted.
    pub fn delete_behind(&mut self, point: Vec3, normal: Vec3) -> usize {
        let before = self.len();
        self.retain(|x, _, _| normal.dot(&(x - point)) <= 0.0);
        before - self.len()
    }

    /// Checks lengths, finiteness and volumes.
    pub fn validate(&self) -> Result<(), VpmError> {
        let n = self.x.len();
        for (what, got) in [("alpha", self.alpha.len()), ("volume", self.volume.len())] {
            if got != n {
                return Err(VpmError::LengthMismatch { what, expected: n, got });
            }
        }
        if let Some(index) = self.volume.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(VpmError::InvalidVolume {
                index,
                value: self.volume[index],
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retain_and_delete_keep_order_and_capacity() {
        let mut p = Particles::new(0.1).unwrap();
        for i in 0..10 {
            p.push(Vec3::new(i as f64, 0.0, 0.0), Vec3::new(0.0, 0.0, i as f64), 1.0);
        }
        let cap = p.x.capacity();
        assert_eq!(p.delete_behind(Vec3::new(6.5, 0.0, 0.0), Vec3::x()), 3);
        p.retain(|_, a, _| (a.z as usize).is_multiple_of(2));
        let z: Vec<f64> = p.alpha.iter().map(|a| a.z).collect();
        assert_eq!(z, vec![0.0, 2.0, 4.0, 6.0]);
        assert_eq!(p.x.capacity(), cap);
        p.validate().unwrap();
    }

    #[test]
    fn bad_input_is_reported() {
        assert!(Particles::new(0.0).is_err());
        assert!(Particles::new(f64::NAN).is_err());
        let mut p = Particles::new(1.0).unwrap();
        p.push(Vec3::zeros(), Vec3::zeros(), -1.0);
        assert!(matches!(p.validate(), Err(VpmError::InvalidVolume { index: 0, .. })));
        p.volume.clear();
        assert!(matches!(
            p.validate(),
            Err(VpmError::LengthMismatch { what: "volume", .. })
        ));
    }
}

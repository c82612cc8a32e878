//! Particle distributions of the validation scenes: a vortex ring with a Gaussian core and a
//! Gaussian vorticity blob, sampled on lattices of spacing h.
//!
//! Ring: the core's cross-section is sampled on a square lattice of spacing h out to `cutoff`
//! standard deviations, with weights e^(−ρ²/2σ_c²) normalised to the circulation Γ; each sample is
//! swept around the ring in n_φ = round(2πR/h) particles with α = Γ_k (2π r/n_φ) e_θ and volume
//! h² · 2π r/n_φ. The vorticity the particles carry is that core convolved with the particles'
//! own Gaussian σ, so the ring's effective core size is σ_eff = (σ_c² + σ²)^½, the σ of the
//! Saffman speed U = Γ/(4πR) [ln(8R/σ_eff) − 0.904539] (σ_c = 0 gives a single circle of particles).

use std::f64::consts::TAU;

use vortex_fmm::Vec3;

use crate::vpm::error::VpmError;
use crate::vpm::particles::Particles;

/// A vortex ring with a Gaussian core.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ring {
    /// Ring radius R.
    pub radius: f64,
    /// Circulation Γ.
    pub circulation: f64,
    /// Standard deviation σ_c of the sampled core (0: one circle of particles).
    pub core: f64,
    /// Particle core size σ.
    pub sigma: f64,
    /// Lattice spacing h.
    pub h: f64,
    /// Centre of the ring.
    pub centre: Vec3,
    /// Unit axis (direction of travel for Γ > 0).
    pub axis: Vec3,
    /// Core samples out to this many σ_c.
    pub cutoff: f64,
}

impl Ring {
    /// A ring of radius R and circulation Γ about the z axis through the origin whose effective core
    /// is `sigma_eff`, made of particles of core `sigma` (< σ_eff) on spacing `h`.
    pub fn with_effective_core(radius: f64, circulation: f64, sigma_eff: f64, sigma: f64, h: f64) -> Self {
        Self {
            radius,
            circulation,
            core: (sigma_eff * sigma_eff - sigma * sigma).max(0.0).sqrt(),
            sigma,
            h,
            centre: Vec3::zeros(),
            axis: Vec3::z(),
            cutoff: 3.0,
        }
    }

    /// The effective core size (σ_c² + σ²)^½.
    pub fn sigma_eff(&self) -> f64 {
        self.core.hypot(self.sigma)
    }

    /// Saffman's translation speed Γ/(4πR) [ln(8R/σ_eff) − 0.904539] for a thin Gaussian core
    /// (standard-deviation convention).
    pub fn saffman_speed(&self) -> f64 {
        self.circulation / (2.0 * TAU * self.radius) * ((8.0 * self.radius / self.sigma_eff()).ln() - 0.904539)
    }

    /// About how many particles [`Ring::add_to`] appends: n_φ times the lattice points of the
    /// sampled cross-section (π (3σ_c/h)², one without a core), in f64 so that any input is safe.
    pub fn particle_count(&self) -> f64 {
        let n_phi = (TAU * self.radius / self.h).round().max(3.0);
        let reach = self.cutoff * self.core / self.h;
        n_phi * (std::f64::consts::PI * reach * reach).max(1.0)
    }

    /// The angle (rad, up to 2π) that the ring's sampled torus (radius R, tube 3σ_c) spans about
    /// the line through `origin` along the unit `axis`: 2π less the widest gap between the angles
    /// of 64 × 16 points on it (2π when a point lies on the line).
    pub fn angular_span(&self, axis: Vec3, origin: Vec3) -> f64 {
        let ring_axis = self.axis.normalize();
        let e1 = ring_axis
            .cross(&if ring_axis.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() })
            .normalize();
        let e2 = ring_axis.cross(&e1);
        let f1 = axis
            .cross(&if axis.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() })
            .normalize();
        let f2 = axis.cross(&f1);
        let tube = self.cutoff * self.core + self.sigma;
        let mut angles = Vec::with_capacity(64 * 16);
        for k in 0..64 {
            let phi = TAU * k as f64 / 64.0;
            let e_r = e1 * phi.cos() + e2 * phi.sin();
            for m in 0..16 {
                let psi = TAU * m as f64 / 16.0;
                let x = self.centre + e_r * (self.radius + tube * psi.cos()) + ring_axis * (tube * psi.sin()) - origin;
                let (a, b) = (x.dot(&f1), x.dot(&f2));
                if a.hypot(b) <= 1e-12 * x.norm() {
                    return TAU;
                }
                angles.push(b.atan2(a));
            }
        }
        angles.sort_by(f64::total_cmp);
        let wrap = angles[0] + TAU - angles[angles.len() - 1];
        let gap = angles.windows(2).map(|w| w[1] - w[0]).fold(wrap, f64::max);
        TAU - gap
    }

    /// Appends the ring's particles to `p` (whose σ is used).
    pub fn add_to(&self, p: &mut Particles) -> Result<(), VpmError> {
        if !(self.h > 0.0 && self.radius > 0.0 && self.core >= 0.0 && self.h.is_finite()) {
            return Err(VpmError::InvalidSetting {
                what: "ring spacing h",
                value: self.h,
                hint: "h > 0, R > 0 and σ_c ≥ 0",
            });
        }
        let mut samples: Vec<(f64, f64, f64)> = Vec::new();
        if self.core == 0.0 {
            samples.push((0.0, 0.0, 1.0));
        } else {
            let reach = self.cutoff * self.core;
            let m = (reach / self.h).ceil() as i64;
            for i in -m..=m {
                for j in -m..=m {
                    let (a, b) = (i as f64 * self.h, j as f64 * self.h);
                    if a * a + b * b <= reach * reach {
                        samples.push((a, b, (-(a * a + b * b) / (2.0 * self.core * self.core)).exp()));
                    }
                }
            }
        }
        let total: f64 = samples.iter().map(|s| s.2).sum();
        let n_phi = ((TAU * self.radius / self.h).round() as usize).max(3);
        let axis = self.axis.normalize();
        let e1 = axis
            .cross(&if axis.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() })
            .normalize();
        let e2 = axis.cross(&e1);
        for k in 0..n_phi {
            let phi = TAU * (k as f64 + 0.5) / n_phi as f64;
            let e_r = e1 * phi.cos() + e2 * phi.sin();
            let e_t = axis.cross(&e_r);
            for &(a, b, w) in &samples {
                let r = self.radius + a;
                let ds = TAU * r / n_phi as f64;
                let x = self.centre + e_r * r + axis * b;
                p.push(x, e_t * (self.circulation * w / total * ds), self.h * self.h * ds);
            }
        }
        Ok(())
    }
}

/// A Gaussian blob of one vorticity component: ω(x) = ω₀ e^(−|x − c|²/2s²) sampled on the lattice of
/// spacing `h` through `centre` out to `extent`·s (α = ω V, V = h³). Not divergence-free: a test
/// field for diffusion, which acts on each component alone. The extent must leave room for the
/// diffusion to spread into (6 keeps 1e-8 of the peak at the edge).
pub fn gaussian_blob(p: &mut Particles, centre: Vec3, s: f64, omega0: Vec3, h: f64, extent: f64) {
    let m = (extent * s / h).ceil() as i64;
    for i in -m..=m {
        for j in -m..=m {
            for k in -m..=m {
                let d = Vec3::new(i as f64, j as f64, k as f64) * h;
                if d.norm() <= extent * s {
                    let w = (-d.norm_squared() / (2.0 * s * s)).exp();
                    p.push(centre + d, omega0 * (w * h * h * h), h * h * h);
                }
            }
        }
    }
}

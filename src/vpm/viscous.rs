//! Viscous diffusion by particle strength exchange (Degond & Mas-Gallic 1989; DESIGN §5.3):
//!
//! dα_p/dt = (2ν/σ²) Σ_q (V_p α_q − V_q α_p) η_σ(x_p − x_q),  η_σ = ζ_σ(x) = (2π)^(−3/2) σ⁻³ e^(−|x|²/2σ²).
//!
//! Because ∫ z_i z_j ζ_σ(z) dz = σ² δ_ij, the sum is a quadrature of ν Δα with second-order
//! consistency. The exchange form is antisymmetric in (p, q), so Σ_p dα_p/dt = 0 to round-off when
//! it is summed pair by pair ([`Symmetry::Antisymmetric`]); with images the one-sided sum over image
//! copies is used instead (the copies' strengths are det(R) R α_q).

use std::f64::consts::TAU;

use vortex_fmm::pairs::{GaussianWeight, Symmetry, pair_exchange_with_images_weighted};
use vortex_fmm::{Images, Par, Vec3};

use crate::vpm::error::VpmError;
use crate::vpm::particles::Particles;

/// Checks a Gaussian pair kernel's cutoff in units of σ (at least 3).
pub(crate) fn check_cutoff(what: &'static str, cutoff_sigmas: f64) -> Result<(), VpmError> {
    if cutoff_sigmas.is_finite() && cutoff_sigmas >= 3.0 {
        Ok(())
    } else {
        Err(VpmError::InvalidSetting {
            what,
            value: cutoff_sigmas,
            hint: "at least 3; 5 keeps the kernel to 4e-6 of its peak",
        })
    }
}

/// ζ_σ(r) for r² = `r2`: the Gaussian core of standard deviation σ (for single evaluations; the
/// pair sums take it as [`GaussianWeight::core`], whose exponential vectorises across pairs).
pub fn zeta(r2: f64, sigma: f64) -> f64 {
    (-0.5 * r2 / (sigma * sigma)).exp() / (TAU.powf(1.5) * sigma.powi(3))
}

/// The PSE rates dα_p/dt of the particles (and their `images`), for kinematic viscosity `nu` and a
/// cutoff of `cutoff_sigmas` σ (5σ: ζ has fallen to 4e-6 of its peak there).
///
/// # Errors
/// [`VpmError::InvalidSetting`] for ν < 0 or a cutoff below 3σ; engine errors for NaN positions.
pub fn pse(p: &Particles, nu: f64, cutoff_sigmas: f64, images: &Images, par: Par) -> Result<Vec<Vec3>, VpmError> {
    if !(nu.is_finite() && nu >= 0.0) {
        return Err(VpmError::InvalidSetting {
            what: "viscosity nu",
            value: nu,
            hint: "a kinematic viscosity ≥ 0 (m²/s); 0 switches diffusion off",
        });
    }
    check_cutoff("PSE cutoff (in sigma)", cutoff_sigmas)?;
    let sigma = p.sigma;
    let c = 2.0 * nu / (sigma * sigma);
    let (x, a, v) = (&p.x, &p.alpha, &p.volume);
    let cutoff = cutoff_sigmas * sigma;
    let core = GaussianWeight::core(sigma)?;
    // Exchanged within the set (half the pair evaluations), one-sided with the image copies.
    let rates = pair_exchange_with_images_weighted(
        x,
        images,
        cutoff,
        Symmetry::Antisymmetric,
        par,
        &core,
        |i, j, t, _d, _r2, z| {
            let a_j = t.map_or(a[j], |t| t.pseudovector(a[j]));
            (a_j * v[i] - a[i] * v[j]) * (c * z)
        },
    )?;
    Ok(rates)
}

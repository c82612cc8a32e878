//! Divergence control by relaxation (Pedrizzetti 1992, as used by Winckelmans 1995): the strengths
//! are pulled toward the curl of the velocity they induce,
//!
//! α_p ← α_p + (Δt/τ) (ω(x_p) V_p − α_p),  ω_i = ε_ijk ∂u_k/∂x_j,
//!
//! with a relaxation time τ (not a per-step factor, so the effect does not depend on Δt). The curl
//! comes from the velocity gradient the right-hand side already computed.

use vortex_fmm::{Mat3, Vec3};

use crate::vpm::error::VpmError;
use crate::vpm::particles::Particles;

/// The vorticity ω = ∇ × u from G_ij = ∂u_i/∂x_j.
pub fn curl(g: &Mat3) -> Vec3 {
    Vec3::new(g[(2, 1)] - g[(1, 2)], g[(0, 2)] - g[(2, 0)], g[(1, 0)] - g[(0, 1)])
}

/// Relaxes `p` toward the curl of `gradient` (one per particle) over `dt` with time scale `tau`.
///
/// # Errors
/// [`VpmError::InvalidSetting`] unless τ ≥ Δt > 0 (τ < Δt would overshoot);
/// [`VpmError::LengthMismatch`] without one gradient per particle (ask for stretching or pass them).
pub fn relax(p: &mut Particles, gradient: &[Mat3], dt: f64, tau: f64) -> Result<(), VpmError> {
    if !(dt > 0.0 && tau.is_finite() && tau >= dt) {
        return Err(VpmError::InvalidSetting {
            what: "relaxation time tau",
            value: tau,
            hint: "τ ≥ Δt; a few hundred steps' worth is typical",
        });
    }
    if gradient.len() != p.len() {
        return Err(VpmError::LengthMismatch {
            what: "velocity gradient",
            expected: p.len(),
            got: gradient.len(),
        });
    }
    let f = dt / tau;
    for i in 0..p.len() {
        let target = curl(&gradient[i]) * p.volume[i];
        let a = p.alpha[i];
        p.alpha[i] = a + (target - a) * f;
    }
    Ok(())
}

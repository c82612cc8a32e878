//! Cottet's (1996) artificial-viscosity subgrid model for vortex particles (the paper's §3.2 SGS
//! term; G.-H. Cottet, "Artificial viscosity models for vortex and particle methods", J. Comput.
//! Phys. 127, 299–308, 1996; used for vortex LES by Mansfield, Knio & Meneveau 1998).
//!
//! Cottet replaces the Smagorinsky flux ∇·(ν_T ∇ω), ν_T ∝ ε²|S|, by an integral operator whose
//! weight is the velocity difference projected on the separation, so that no strain rate is
//! formed and the model switches itself off where the resolved velocity is locally rigid:
//!
//! (∂ω/∂t)_sgs(x) = (C/ε²) ∫ (ω(y) − ω(x)) |(u(y) − u(x))·(y − x)| η_ε(x − y) dy.
//!
//! Discretised by particle strength exchange on the particles' own Gaussian (ε = σ, η_ε = ζ_σ),
//!
//! dα_p/dt = (C/σ²) Σ_q (V_p α_q − V_q α_p) |(u_q − u_p)·(x_q − x_p)| ζ_σ(x_p − x_q),
//!
//! which is antisymmetric in (p, q): Σα is conserved to round-off, and the added enstrophy flux is
//! dissipative (the weight is ≥ 0).
//!
//! **Constant.** Cottet's paper and the hybrid paper give no value; we let the user give the
//! Smagorinsky constant C_s of the equivalent eddy viscosity ν_T = (C_s σ)² |S|, with the filter
//! width the particle core σ. Expanding u(y) − u(x) ≈ ∇u·z (z = y − x) turns the operator into the
//! anisotropic diffusion ∂_ij(D_ij ∂ω) with D_ij = (C σ²/2) ∫ w_i w_j |w·S·w| ζ(w) dw (w = z/σ,
//! ζ the unit Gaussian). For a simple shear u = γ y e_x (|S| = γ), w·S·w = γ w_x w_y and the
//! Gaussian moments give D_xx = D_yy = 2Cσ²γ/π, D_zz = Cσ²γ/π, so the mean ν_T = tr D/3 =
//! (5/3π) C σ² γ. Matching (C_s σ)² γ gives C = (3π/5) C_s² ([`cottet_coefficient`]).
//! The rates are tested against these moments (`tests/vpm.rs`).

use std::f64::consts::PI;

use vortex_fmm::pairs::{GaussianWeight, Symmetry, pair_exchange_with_images_weighted};
use vortex_fmm::{Images, Par, Vec3};

use crate::vpm::error::VpmError;
use crate::vpm::particles::Particles;
use crate::vpm::viscous::check_cutoff;

/// Cottet's dimensionless constant C for a Smagorinsky-equivalent constant C_s (filter width σ):
/// C = (3π/5) C_s², from the simple-shear calibration of the [module docs](self).
pub fn cottet_coefficient(cs: f64) -> f64 {
    0.6 * PI * cs * cs
}

/// The subgrid rates dα_p/dt of Cottet's model for particles `p` moving with velocities `u` (the
/// full velocity at the particles; with rotational images the copy of particle q moves with R u_q),
/// Smagorinsky-equivalent constant `cs`, kernel cutoff `cutoff_sigmas` σ.
///
/// # Errors
/// [`VpmError::InvalidSetting`] for C_s < 0 or not finite, a cutoff below 3σ, or a velocity array
/// of the wrong length; engine errors for NaN positions.
pub fn cottet(
    p: &Particles,
    u: &[Vec3],
    cs: f64,
    cutoff_sigmas: f64,
    images: &Images,
    par: Par,
) -> Result<Vec<Vec3>, VpmError> {
    if !(cs.is_finite() && cs >= 0.0) {
        return Err(VpmError::InvalidSetting {
            what: "subgrid constant C_s",
            value: cs,
            hint: "a Smagorinsky constant ≥ 0, typically 0.1 to 0.2; 0 switches the model off",
        });
    }
    check_cutoff("subgrid kernel cutoff (in sigma)", cutoff_sigmas)?;
    if u.len() != p.len() {
        return Err(VpmError::InvalidSetting {
            what: "number of velocities for the subgrid model",
            value: u.len() as f64,
            hint: "one velocity per particle",
        });
    }
    let sigma = p.sigma;
    let c = cottet_coefficient(cs) / (sigma * sigma);
    let (x, a, v) = (&p.x, &p.alpha, &p.volume);
    let cutoff = cutoff_sigmas * sigma;
    let core = GaussianWeight::core(sigma)?;
    // Exchanged within the set (half the pair evaluations), one-sided with the image copies;
    // d = x_i − T(x_j), so (u_j − u_i)·(x_j − x_i) = −(u_j − u_i)·d.
    let rates = pair_exchange_with_images_weighted(
        x,
        images,
        cutoff,
        Symmetry::Antisymmetric,
        par,
        &core,
        |i, j, t, d, _r2, z| {
            let (u_j, a_j) = t.map_or((u[j], a[j]), |t| (t.vector(u[j]), t.pseudovector(a[j])));
            let weight = (u_j - u[i]).dot(&d).abs();
            (a_j * v[i] - a[i] * v[j]) * (c * weight * z)
        },
    )?;
    Ok(rates)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vpm::scenes::gaussian_blob;
    use crate::vpm::viscous::zeta;

    /// A small random cloud with random strengths, volumes and velocities (a fixed LCG).
    fn cloud(n: usize, seed: u64) -> (Particles, Vec<Vec3>) {
        let mut state = seed;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut p = Particles::new(0.15).unwrap();
        let mut u = Vec::new();
        for _ in 0..n {
            let x = Vec3::new(next(), next(), next()) + Vec3::new(1.0, 0.0, 0.0);
            p.push(x, Vec3::new(next(), next(), next()), 1e-3 * (1.0 + next()));
            u.push(Vec3::new(next(), next(), next()));
        }
        (p, u)
    }

    #[test]
    fn exchange_conserves_total_strength() {
        let (p, u) = cloud(800, 7);
        let rates = cottet(&p, &u, 0.17, 5.0, &Images::none(), Par::Rayon).unwrap();
        let total: Vec3 = rates.iter().sum();
        let scale: f64 = rates.iter().map(|r| r.norm()).sum();
        assert!(scale > 0.0);
        // Each pair's update is added to one particle and subtracted from the other: round-off only.
        assert!(
            total.norm() <= 1e-13 * scale,
            "Σ dα/dt = {total:?} against Σ|dα/dt| = {scale}"
        );
    }

    #[test]
    fn rigid_motion_gives_no_subgrid_dissipation() {
        // u = U + Ω × x: (u_q − u_p)·(x_q − x_p) = (Ω × z)·z = 0 for every pair, so the model is off.
        let (p, _) = cloud(500, 11);
        let (big_u, omega) = (Vec3::new(3.0, -1.0, 2.0), Vec3::new(0.4, 1.1, -0.7));
        let u: Vec<Vec3> = p.x.iter().map(|x| big_u + omega.cross(x)).collect();
        let rates = cottet(&p, &u, 0.2, 5.0, &Images::none(), Par::Rayon).unwrap();
        let worst = rates.iter().map(|r| r.norm()).fold(0.0, f64::max);
        // Against the size of the same sum with a sheared u of the same magnitude (|Ω| r ≈ 1):
        // what is left is the round-off of (Ω × z)·z ≈ 1e-16 |Ω| |z|².
        let sheared: Vec<Vec3> = p.x.iter().map(|x| Vec3::new(2.0 * x.y, 0.0, 0.0)).collect();
        let reference = cottet(&p, &sheared, 0.2, 5.0, &Images::none(), Par::Rayon).unwrap();
        let scale = reference.iter().map(|r| r.norm()).fold(0.0, f64::max);
        assert!(worst <= 1e-12 * scale, "{worst} against {scale}");
    }

    /// (C/σ²) Σ_z V K(z) z_k² over the lattice vectors z = h (i, j, k) inside the cutoff, with
    /// K(z) = γ |z_x z_y| ζ_σ(z): the second-moment rate per unit strength of the model's particle
    /// sum in the shear u = γ y e_x (summed here by a plain triple loop).
    fn lattice_moment_rate(k: usize, gamma: f64, cs: f64, sigma: f64, h: f64, cutoff: f64) -> f64 {
        let m = (cutoff / h).ceil() as i64;
        let mut sum = 0.0;
        for i in -m..=m {
            for j in -m..=m {
                for l in -m..=m {
                    let z = Vec3::new(i as f64, j as f64, l as f64) * h;
                    if z.norm_squared() < cutoff * cutoff {
                        sum += gamma * (z.x * z.y).abs() * zeta(z.norm_squared(), sigma) * z[k] * z[k];
                    }
                }
            }
        }
        cottet_coefficient(cs) / (sigma * sigma) * h * h * h * sum
    }

    #[test]
    fn shear_moments_match_the_lattice_sum_of_the_kernel() {
        // A Gaussian blob ω_z (on a lattice) in the shear u = γ y e_x. For a kernel that depends on
        // x_p − x_q only, d/dt Σ_p x_p,k² α_z,p = Σ_q α_z,q (C/σ²) Σ_z V K(z) z_k² exactly when each
        // particle's lattice neighbourhood is complete (the odd terms cancel pair by pair). The blob
        // is cut at 8 s; the particles within the 5σ cutoff of that edge lack neighbours, and they
        // carry α ≤ e^(−10.9) ≈ 2e-5 of the peak, so the identity holds to ~1e-5 (measured 1e-7).
        let (gamma, cs, s) = (0.8, 0.15, 0.15);
        let h = 0.05;
        let sigma = 2.0 * h;
        let mut p = Particles::new(sigma).unwrap();
        gaussian_blob(&mut p, Vec3::zeros(), s, Vec3::z(), h, 8.0);
        let u: Vec<Vec3> = p.x.iter().map(|x| Vec3::new(gamma * x.y, 0.0, 0.0)).collect();
        let rates = cottet(&p, &u, cs, 5.0, &Images::none(), Par::Rayon).unwrap();
        let total: f64 = p.alpha.iter().map(|a| a.z).sum();
        for k in 0..3 {
            let got: f64 = p.x.iter().zip(&rates).map(|(x, r)| x[k] * x[k] * r.z).sum::<f64>() / total;
            let want = lattice_moment_rate(k, gamma, cs, sigma, h, 5.0 * sigma);
            assert!((got / want - 1.0).abs() < 1e-4, "moment {k}: {got} against {want}");
        }
        // Nothing leaks into the other components of α.
        let other: f64 = rates.iter().map(|r| r.x.abs() + r.y.abs()).sum();
        assert!(other == 0.0, "{other}"); // exact: the weight multiplies α_z only
    }

    #[test]
    fn kernel_moments_give_the_calibrated_eddy_viscosity() {
        // The module's calibration: as h/σ → 0 the lattice sum tends to 2 D_kk with D_xx = D_yy =
        // 2Cσ²γ/π and D_zz = Cσ²γ/π, so that the mean eddy viscosity is (C_s σ)² γ. The lattice
        // quadrature of the kinked |z_x z_y| converges as h²: at h/σ = 1/8 its error is −0.13 %
        // (xx) and −0.26 % (zz) from the one-dimensional sums, and the cutoff at 5σ removes
        // < 0.1 %; 0.5 % tolerates both and fails for a constant off by even 3π/5 against 2.
        let (gamma, cs, sigma) = (1.3, 0.12, 1.0);
        let h = sigma / 8.0;
        let c = cottet_coefficient(cs);
        let d = [2.0 * c / PI, 2.0 * c / PI, c / PI].map(|x| x * sigma * sigma * gamma);
        for (k, d_kk) in d.iter().enumerate() {
            let rate = lattice_moment_rate(k, gamma, cs, sigma, h, 5.0 * sigma);
            assert!(
                (rate / (2.0 * d_kk) - 1.0).abs() < 5e-3,
                "k = {k}: {rate} against {}",
                2.0 * d_kk
            );
        }
        let nu_t = (d[0] + d[1] + d[2]) / 3.0;
        assert!((nu_t / ((cs * sigma).powi(2) * gamma) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn rotational_images_equal_the_replicated_particles() {
        // Three-fold symmetry about z: the velocity field u(x) is equivariant, u(Rx) = R u(x).
        let field = |x: &Vec3| Vec3::new(-x.y, x.x, 0.0) * (1.0 + x.z * x.z) + Vec3::new(x.x, x.y, -2.0 * x.z) * 0.3;
        let (sector, _) = cloud(300, 3);
        let u: Vec<Vec3> = sector.x.iter().map(field).collect();
        let images = Images::rotational(3, Vec3::z(), Vec3::zeros()).unwrap();
        let with_images = cottet(&sector, &u, 0.17, 5.0, &images, Par::Rayon).unwrap();
        let mut full = Particles::new(sector.sigma).unwrap();
        for t in images.transforms() {
            for i in 0..sector.len() {
                full.push(t.point(sector.x[i]), t.pseudovector(sector.alpha[i]), sector.volume[i]);
            }
        }
        let u_full: Vec<Vec3> = full.x.iter().map(field).collect();
        let replicated = cottet(&full, &u_full, 0.17, 5.0, &Images::none(), Par::Rayon).unwrap();
        let scale = replicated.iter().map(|r| r.norm()).fold(0.0, f64::max);
        for (a, b) in with_images.iter().zip(&replicated) {
            // Same pairs, summed in a different order: round-off.
            assert!((a - b).norm() <= 1e-12 * scale, "{a:?} against {b:?}");
        }
    }

    #[test]
    fn bad_settings_are_reported() {
        let (p, u) = cloud(10, 1);
        for (cs, cutoff, n) in [(-0.1, 5.0, 10), (f64::NAN, 5.0, 10), (0.1, 2.0, 10), (0.1, 5.0, 9)] {
            let err = cottet(&p, &u[..n], cs, cutoff, &Images::none(), Par::Seq).unwrap_err();
            assert!(matches!(err, VpmError::InvalidSetting { .. }), "{err}");
        }
    }
}

//! Diagnostics of a particle field (Winckelmans & Leonard 1993; Cottet & Koumoutsakos 2000 §2.6):
//!
//! * total strength Ω = Σ α_p (conserved by the transpose scheme and by PSE);
//! * linear impulse I = ½ Σ x_p × α_p (conserved in unbounded flow);
//! * angular impulse A = ⅓ Σ x_p × (x_p × α_p);
//! * an enstrophy estimate E = Σ |α_p|²/V_p (∫|ω|² dV with ω_p = α_p/V_p);
//! * max |α_p|, the particle count, and the divergence of the smoothed vorticity
//!   ω_σ(x) = Σ ζ_σ(x − x_q) α_q, whose ∇·ω_σ is zero for a consistent field;
//! * the impulse-weighted centroid of an axisymmetric ring (Saffman 1970), whose axial velocity is
//!   the ring's translation speed.
//!
//! [`BlowUpGuard`] turns growth beyond set bounds into [`VpmError::BlowUp`], naming the particle.

use vortex_fmm::pairs::{GaussianWeight, pair_sum_weighted};
use vortex_fmm::{Images, Par, Vec3};

use crate::vpm::error::VpmError;
use crate::vpm::particles::Particles;

/// The invariants and magnitudes of a particle field at one time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Diagnostics {
    /// Simulation time.
    pub t: f64,
    /// Particle count.
    pub n: usize,
    /// Σ α.
    pub total_alpha: Vec3,
    /// ½ Σ x × α.
    pub linear_impulse: Vec3,
    /// ⅓ Σ x × (x × α).
    pub angular_impulse: Vec3,
    /// Σ |α|²/V.
    pub enstrophy: f64,
    /// max |α|.
    pub max_alpha: f64,
    /// Where max |α| is.
    pub max_alpha_index: usize,
}

impl Diagnostics {
    /// The diagnostics of `p` at time `t`.
    pub fn of(p: &Particles, t: f64) -> Self {
        let mut d = Diagnostics {
            t,
            n: p.len(),
            ..Self::default()
        };
        for i in 0..p.len() {
            let (x, a) = (p.x[i], p.alpha[i]);
            d.total_alpha += a;
            d.linear_impulse += x.cross(&a) * 0.5;
            d.angular_impulse += x.cross(&x.cross(&a)) / 3.0;
            d.enstrophy += a.norm_squared() / p.volume[i];
            let m = a.norm();
            if m > d.max_alpha || !m.is_finite() {
                d.max_alpha = m;
                d.max_alpha_index = i;
            }
        }
        d
    }

    /// The CSV header matching [`csv_row`](Self::csv_row).
    pub const CSV_HEADER: &'static str = "t,n,total_alpha_x,total_alpha_y,total_alpha_z,impulse_x,impulse_y,impulse_z,\
angular_impulse_x,angular_impulse_y,angular_impulse_z,enstrophy,max_alpha";

    /// One CSV row.
    pub fn csv_row(&self) -> String {
        let v = |v: Vec3| format!("{:e},{:e},{:e}", v.x, v.y, v.z);
        format!(
            "{:e},{},{},{},{},{:e},{:e}",
            self.t,
            self.n,
            v(self.total_alpha),
            v(self.linear_impulse),
            v(self.angular_impulse),
            self.enstrophy,
            self.max_alpha
        )
    }
}

/// Bounds whose violation stops a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlowUpGuard {
    /// max |α| may grow to this multiple of its initial value.
    pub alpha_growth: f64,
    /// |u| may not exceed this.
    pub max_speed: f64,
}

impl Default for BlowUpGuard {
    fn default() -> Self {
        Self {
            alpha_growth: 100.0,
            max_speed: f64::INFINITY,
        }
    }
}

impl BlowUpGuard {
    /// Checks the current field against the initial diagnostics and the last velocities.
    pub fn check(&self, initial: &Diagnostics, now: &Diagnostics, velocity: &[Vec3]) -> Result<(), VpmError> {
        let bound = self.alpha_growth * initial.max_alpha;
        if !(now.max_alpha <= bound) {
            return Err(VpmError::BlowUp {
                what: "|alpha|",
                index: now.max_alpha_index,
                value: now.max_alpha,
                bound,
                t: now.t,
            });
        }
        if let Some((index, u)) = velocity
            .iter()
            .map(|u| u.norm())
            .enumerate()
            .find(|(_, u)| !(*u <= self.max_speed))
        {
            return Err(VpmError::BlowUp {
                what: "|u|",
                index,
                value: u,
                bound: self.max_speed,
                t: now.t,
            });
        }
        Ok(())
    }
}

/// The relative divergence ‖∇·ω_σ‖ σ / ‖ω_σ‖ of the smoothed vorticity at the particles (L2 norms
/// over the particles), with ∇·ω_σ(x_p) = −σ⁻² Σ_q (α_q·d) ζ_σ(d), d = x_p − x_q, summed within
/// `cutoff_sigmas` σ. Zero for a divergence-free field; a few percent is typical of a resolved one.
pub fn relative_divergence(p: &Particles, cutoff_sigmas: f64, images: &Images, par: Par) -> Result<f64, VpmError> {
    let s = p.sigma;
    let core = GaussianWeight::core(s)?;
    let sums: Vec<[f64; 4]> = pair_sum_weighted(
        &p.x,
        &p.x,
        images,
        cutoff_sigmas * s,
        par,
        &core,
        |_, q, t, d, _r2, z| {
            let a = t.pseudovector(p.alpha[q]);
            Quad([-(a.dot(&d)) / (s * s) * z, a.x * z, a.y * z, a.z * z])
        },
    )?
    .into_iter()
    .map(|q| q.0)
    .collect();
    let div2: f64 = sums.iter().map(|q| q[0] * q[0]).sum();
    let om2: f64 = sums.iter().map(|q| q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sum();
    Ok(if om2 > 0.0 { (div2 / om2).sqrt() * s } else { 0.0 })
}

/// Four accumulated reals (pair-sum value type).
#[derive(Clone, Copy, Debug, Default)]
struct Quad([f64; 4]);

impl std::ops::AddAssign for Quad {
    fn add_assign(&mut self, o: Self) {
        for k in 0..4 {
            self.0[k] += o.0[k];
        }
    }
}

/// The impulse-weighted centroid of an axisymmetric ring about the axis through `origin` along the
/// unit vector `axis` (Saffman 1970): weights w_p = (α_p · e_θ) r_p, i.e. the circulation α_θ/r
/// times r².
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RingCentroid {
    /// Z = Σ w z / Σ w: the ring's axial position.
    pub axial: f64,
    /// R = (Σ α_θ r / Σ α_θ/r)^½: its impulse radius (I = πΓR², with Γ-weights α_θ/r), which
    /// for a Gaussian core of σ_c is (R₀² + σ_c²)^½.
    pub radius: f64,
    /// dZ/dt = Σ w (u_z + 2 u_r z / r) / Σ w, from velocities at the particles (the translation
    /// speed); `None` when no velocities were given.
    pub speed: Option<f64>,
}

/// The [`RingCentroid`] of `p` (and its speed, if the particle velocities `u` are given).
///
/// With c_p = α_θ/r materially invariant in axisymmetric flow (ω_θ/r and V are) and w = c r²,
/// Z = Σ c r² z / Σ c r² gives dZ/dt = [Σ w (u_z + 2 u_r z/r) − Z Σ w 2 u_r/r] / Σ w.
pub fn ring_centroid(p: &Particles, axis: Vec3, origin: Vec3, u: Option<&[Vec3]>) -> RingCentroid {
    let (mut w_sum, mut wz, mut gamma) = (0.0, 0.0, 0.0);
    let (mut w_uz, mut w_ur_z, mut w_ur) = (0.0, 0.0, 0.0);
    for i in 0..p.len() {
        let rel = p.x[i] - origin;
        let z = rel.dot(&axis);
        let radial = rel - axis * z;
        let r = radial.norm();
        if r == 0.0 {
            continue;
        }
        let e_r = radial / r;
        let w = p.alpha[i].dot(&axis.cross(&e_r)) * r;
        w_sum += w;
        wz += w * z;
        gamma += w / (r * r);
        if let Some(u) = u {
            let ur = u[i].dot(&e_r);
            w_uz += w * u[i].dot(&axis);
            w_ur_z += w * 2.0 * ur * z / r;
            w_ur += w * 2.0 * ur / r;
        }
    }
    let axial = wz / w_sum;
    RingCentroid {
        axial,
        radius: (w_sum / gamma).sqrt(),
        speed: u.map(|_| (w_uz + w_ur_z - axial * w_ur) / w_sum),
    }
}

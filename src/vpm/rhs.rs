//! The right-hand side of the particle equations (paper eqs. 8–9, DESIGN §5.3):
//!
//! * dx_p/dt = u(x_p) = U_∞ + u_particles(x_p) + u_external(x_p);
//! * dα_p/dt = S(α_p, ∇u(x_p)) + (PSE) + (subgrid) with the stretching S of [`Stretching`].
//!
//! The particles' velocity (and gradient, only when stretching is on) comes from one FMM evaluation
//! of the Gaussian kernel, with image copies when the scene has them; diffusion is a pair sum
//! ([`crate::vpm::viscous`]), computed only when ν > 0, and so is Cottet's subgrid model
//! ([`crate::vpm::subgrid`]), computed only when C_s > 0.

use std::time::Instant;

use vortex_fmm::{Accuracy, Field, Fmm, Gaussian, Images, Mat3, Output, Par, Sources, Stats, Targets, Vec3};

use crate::vpm::error::VpmError;
use crate::vpm::particles::Particles;
use crate::vpm::subgrid::cottet;
use crate::vpm::viscous::pse;

/// The vortex stretching term, with G_ij = ∂u_i/∂x_j.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Stretching {
    /// No stretching (and no velocity gradient computed at all).
    Off,
    /// (α·∇)u = G α: the paper's eq. 9.
    #[default]
    Classic,
    /// (∇u)ᵀ α = Gᵀ α: conserves Σα exactly (Winckelmans & Leonard 1993).
    Transpose,
    /// ½ (G + Gᵀ) α.
    Mixed,
}

impl Stretching {
    /// The rate S(α, G).
    pub fn rate(self, alpha: &Vec3, g: &Mat3) -> Vec3 {
        match self {
            Stretching::Off => Vec3::zeros(),
            Stretching::Classic => g * alpha,
            Stretching::Transpose => g.tr_mul(alpha),
            Stretching::Mixed => (g * alpha + g.tr_mul(alpha)) * 0.5,
        }
    }
}

/// The physics of a scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Physics {
    /// Uniform free stream U_∞.
    pub freestream: Vec3,
    /// Vortex stretching.
    pub stretching: Stretching,
    /// Kinematic viscosity ν (0: inviscid, no PSE).
    pub viscosity: f64,
    /// Cutoff of the PSE and subgrid kernels in units of σ.
    pub pse_cutoff: f64,
    /// Smagorinsky-equivalent constant C_s of Cottet's subgrid model (0: off).
    pub subgrid_cs: f64,
}

impl Default for Physics {
    fn default() -> Self {
        Self {
            freestream: Vec3::zeros(),
            stretching: Stretching::Classic,
            viscosity: 0.0,
            pse_cutoff: 5.0,
            subgrid_cs: 0.0,
        }
    }
}

/// A velocity field from outside the particles (the panels of the hybrid, an analytic field),
/// added at the particle positions.
pub trait ExternalField: Sync {
    /// Adds the field's velocity to `u` and, when `grad` is given, its gradient ∂u_i/∂x_j to `grad`.
    fn add_to(&self, x: &[Vec3], u: &mut [Vec3], grad: Option<&mut [Mat3]>);
}

/// The rates of one right-hand-side evaluation.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rates {
    /// dx/dt = u.
    pub dx: Vec<Vec3>,
    /// dα/dt.
    pub dalpha: Vec<Vec3>,
    /// ∇u at the particles (empty without stretching).
    pub gradient: Vec<Mat3>,
}

impl Rates {
    /// The largest Frobenius norm of ∇u and where it is (None without gradients).
    pub fn max_gradient(&self) -> Option<(f64, usize)> {
        self.gradient
            .iter()
            .enumerate()
            .map(|(i, g)| (g.norm(), i))
            .fold(None, |best, cur| match best {
                Some(b) if !(cur.0 > b.0) => Some(b),
                _ => Some(cur),
            })
    }
}

/// Wall time spent in each part of the right-hand side, summed over calls.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timing {
    /// FMM evaluations (s).
    pub fmm_s: f64,
    /// Pair sums (PSE and subgrid model) (s).
    pub pairs_s: f64,
    /// Everything else in the right-hand side (s).
    pub other_s: f64,
    /// Right-hand-side evaluations.
    pub evaluations: usize,
}

/// The right-hand side: an FMM evaluator (keeping its workspace and calibration between stages),
/// the physics and the images of the scene.
#[derive(Clone, Debug)]
pub struct Rhs {
    fmm: Fmm<Gaussian>,
    sigma: f64,
    physics: Physics,
    images: Images,
    field: Field,
    last: Option<Stats>,
    /// Time spent so far.
    pub timing: Timing,
    /// Parallel mode of the pair sums.
    pub par: Par,
}

impl Rhs {
    /// A right-hand side for particles of core size `sigma` with the FMM at `accuracy`.
    pub fn new(sigma: f64, physics: Physics, accuracy: Accuracy, images: Images) -> Result<Self, VpmError> {
        if !(physics.viscosity.is_finite() && physics.viscosity >= 0.0) {
            return Err(VpmError::InvalidSetting {
                what: "viscosity nu",
                value: physics.viscosity,
                hint: "a kinematic viscosity ≥ 0 (m²/s); 0 switches diffusion off",
            });
        }
        if !(physics.subgrid_cs.is_finite() && physics.subgrid_cs >= 0.0) {
            return Err(VpmError::InvalidSetting {
                what: "subgrid constant C_s",
                value: physics.subgrid_cs,
                hint: "a Smagorinsky constant ≥ 0, typically 0.1 to 0.2; 0 switches the model off",
            });
        }
        Ok(Self {
            fmm: Fmm::with_accuracy(Gaussian::new(sigma)?, accuracy)?,
            sigma,
            physics,
            images,
            field: Field::default(),
            last: None,
            timing: Timing::default(),
            par: Par::Rayon,
        })
    }

    /// The physics.
    pub fn physics(&self) -> &Physics {
        &self.physics
    }

    /// The image copies of the scene.
    pub fn images(&self) -> &Images {
        &self.images
    }

    /// Whether an evaluation computes ∇u (only with stretching).
    pub fn needs_gradient(&self) -> bool {
        self.physics.stretching != Stretching::Off
    }

    /// The FMM statistics of the last evaluation.
    pub fn last_stats(&self) -> Option<&Stats> {
        self.last.as_ref()
    }

    /// Evaluates the rates of `p` into `out` (resized), with an optional external field.
    pub fn evaluate(
        &mut self,
        p: &Particles,
        external: Option<&dyn ExternalField>,
        out: &mut Rates,
    ) -> Result<(), VpmError> {
        let start = Instant::now();
        p.validate()?;
        #[allow(clippy::float_cmp)] // a changed core size, not a rounding question
        if p.sigma != self.sigma {
            self.fmm = Fmm::with_accuracy(Gaussian::new(p.sigma)?, self.fmm.accuracy())?;
            self.sigma = p.sigma;
        }
        let output = if self.needs_gradient() {
            Output::VelocityGradient
        } else {
            Output::Velocity
        };
        let sources = Sources::new(&p.x).with_vortex(&p.alpha);
        let t_fmm = Instant::now();
        let stats =
            self.fmm
                .evaluate_with_images_into(&sources, Targets::Sources, &self.images, output, &mut self.field)?;
        let fmm_s = t_fmm.elapsed().as_secs_f64();
        self.timing.fmm_s += fmm_s;
        self.last = Some(stats);

        let n = p.len();
        out.dx.clear();
        out.dx
            .extend(self.field.velocity.iter().map(|u| u + self.physics.freestream));
        out.gradient.clear();
        out.gradient.extend_from_slice(&self.field.gradient);
        if let Some(ext) = external {
            let grad = (!out.gradient.is_empty()).then_some(out.gradient.as_mut_slice());
            ext.add_to(&p.x, &mut out.dx, grad);
        }
        out.dalpha.clear();
        match self.physics.stretching {
            Stretching::Off => out.dalpha.resize(n, Vec3::zeros()),
            s => out
                .dalpha
                .extend(p.alpha.iter().zip(&out.gradient).map(|(a, g)| s.rate(a, g))),
        }
        // Pair-sum terms (PSE, subgrid model), each only when the scene has it.
        let t_pairs_start = Instant::now();
        let mut add = |rates: Vec<Vec3>| out.dalpha.iter_mut().zip(&rates).for_each(|(d, v)| *d += v);
        if self.physics.viscosity > 0.0 {
            add(pse(
                p,
                self.physics.viscosity,
                self.physics.pse_cutoff,
                &self.images,
                self.par,
            )?);
        }
        if self.physics.subgrid_cs > 0.0 {
            add(cottet(
                p,
                &out.dx,
                self.physics.subgrid_cs,
                self.physics.pse_cutoff,
                &self.images,
                self.par,
            )?);
        }
        let t_pairs = t_pairs_start.elapsed().as_secs_f64();
        self.timing.pairs_s += t_pairs;
        self.timing.other_s += start.elapsed().as_secs_f64() - fmm_s - t_pairs;
        self.timing.evaluations += 1;
        Ok(())
    }
}

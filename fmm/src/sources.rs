//! Inputs and outputs of an evaluation: source particles with their optional strength kinds,
//! the target set, and the computed field. Validation of every input happens here, once, in O(N).

use crate::error::{FmmError, Quantity};
use crate::geom::{Mat3, Vec3};

/// Largest magnitude of a coordinate of a source or target position, and of an image copy of a
/// source ([`crate::Images`]). Two points within it are less than 3.5e150 apart, so |x − y|² (about
/// 1.2e301) and the tree's boxes stay finite: beyond |x − y| ≈ 1.3e154 the square overflows and the
/// direct sum returns NaN. A wider scene needs a larger length unit.
pub const MAX_COORDINATE: f64 = 1e150;

/// Largest magnitude of a strength component (vortex strength, source strength, dipole moment).
/// The field and its gradient are strengths times kernel factors, summed over the sources, and
/// tolerance mode's check squares them: |α| = 1e308 gave a NaN field, 1e300 a NaN estimate. A
/// larger strength needs a larger strength unit (the field is linear in the strengths).
pub const MAX_STRENGTH: f64 = 1e150;

/// Source particles: positions and any of vortex strengths α, scalar source strengths s and dipole
/// moments m (all one per position). At least one kind should be given; none gives a zero field.
///
/// # Example
/// ```
/// use vortex_fmm::{Sources, Vec3};
/// let x = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0)];
/// let alpha = [Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, -1.0)];
/// let sources = Sources::new(&x).with_vortex(&alpha);
/// assert_eq!(sources.len(), 2);
/// ```
#[derive(Clone, Copy, Debug)]
pub struct Sources<'a> {
    /// Particle positions.
    pub positions: &'a [Vec3],
    /// Vortex strengths α_p = ∫ω dV (pseudovectors).
    pub vortex: Option<&'a [Vec3]>,
    /// Scalar source strengths (volume flux).
    pub source: Option<&'a [f64]>,
    /// Dipole moments.
    pub dipole: Option<&'a [Vec3]>,
    /// Per-particle core sizes σ_p (`None`: every particle has the kernel's own core size). The
    /// field of particle p is that of the kernel's family member with core σ_p, e.g.
    /// erf(r/√2σ_p)/(4πr) for the Gaussian: the discretised vorticity Σ_p α_p ζ_{σ_p}(x − x_p).
    /// Needs a kernel with [`Kernel::core_size`](crate::Kernel::core_size) and a singular far field.
    pub core_size: Option<&'a [f64]>,
}

impl<'a> Sources<'a> {
    /// Sources at `positions` with no strengths yet.
    pub fn new(positions: &'a [Vec3]) -> Self {
        Self {
            positions,
            vortex: None,
            source: None,
            dipole: None,
            core_size: None,
        }
    }

    /// Adds vortex strengths.
    pub fn with_vortex(mut self, alpha: &'a [Vec3]) -> Self {
        self.vortex = Some(alpha);
        self
    }

    /// Adds scalar source strengths.
    pub fn with_source(mut self, s: &'a [f64]) -> Self {
        self.source = Some(s);
        self
    }

    /// Adds dipole moments.
    pub fn with_dipole(mut self, m: &'a [Vec3]) -> Self {
        self.dipole = Some(m);
        self
    }

    /// Adds per-particle core sizes σ_p (see [`Sources::core_size`]).
    pub fn with_core_sizes(mut self, sigma: &'a [f64]) -> Self {
        self.core_size = Some(sigma);
        self
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Checks lengths, finiteness and magnitudes (coordinates within ±[`MAX_COORDINATE`],
    /// strength components within ±[`MAX_STRENGTH`]); the first problem found is returned.
    pub fn validate(&self) -> Result<(), FmmError> {
        let n = self.positions.len();
        check_bounded(self.positions, Quantity::SourcePosition, MAX_COORDINATE)?;
        if let Some(a) = self.vortex {
            check_len(a.len(), n, Quantity::VortexStrength)?;
            check_bounded(a, Quantity::VortexStrength, MAX_STRENGTH)?;
        }
        if let Some(s) = self.source {
            check_len(s.len(), n, Quantity::SourceStrength)?;
            if let Some(index) = s.iter().position(|v| !(v.abs() <= MAX_STRENGTH)) {
                return Err(out_of_range(Quantity::SourceStrength, index, s[index], MAX_STRENGTH));
            }
        }
        if let Some(m) = self.dipole {
            check_len(m.len(), n, Quantity::DipoleMoment)?;
            check_bounded(m, Quantity::DipoleMoment, MAX_STRENGTH)?;
        }
        if let Some(sigma) = self.core_size {
            check_len(sigma.len(), n, Quantity::CoreSize)?;
            if let Some(index) = sigma.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(FmmError::InvalidCoreSize {
                    index,
                    value: sigma[index],
                });
            }
        }
        Ok(())
    }
}

fn check_len(got: usize, expected: usize, what: Quantity) -> Result<(), FmmError> {
    if got != expected {
        return Err(FmmError::LengthMismatch { what, expected, got });
    }
    Ok(())
}

/// The first vector of `v` with a component that is not finite ([`FmmError::NonFinite`]) or
/// beyond ±`bound` ([`FmmError::OutOfRange`]).
pub(crate) fn check_bounded(v: &[Vec3], what: Quantity, bound: f64) -> Result<(), FmmError> {
    // One comparison per component, false for NaN: as cheap as the finiteness check alone.
    match v.iter().position(|p| !p.iter().all(|c| c.abs() <= bound)) {
        Some(index) => {
            let bad = v[index]
                .iter()
                .copied()
                .find(|c| !(c.abs() <= bound))
                .unwrap_or(f64::NAN);
            Err(out_of_range(what, index, bad, bound))
        }
        None => Ok(()),
    }
}

/// [`FmmError::NonFinite`] for a non-finite offending `value`, [`FmmError::OutOfRange`] otherwise.
fn out_of_range(what: Quantity, index: usize, value: f64, bound: f64) -> FmmError {
    if value.is_finite() {
        FmmError::OutOfRange {
            what,
            index,
            value,
            bound,
        }
    } else {
        FmmError::NonFinite { what, index }
    }
}

pub(crate) fn check_vectors(v: &[Vec3], what: Quantity) -> Result<(), FmmError> {
    match v
        .iter()
        .position(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
    {
        Some(index) => Err(FmmError::NonFinite { what, index }),
        None => Ok(()),
    }
}

/// Where the field is evaluated.
#[derive(Clone, Copy, Debug)]
pub enum Targets<'a> {
    /// At the source positions themselves (self-interaction: zero velocity, finite gradient for a
    /// mollified kernel; excluded for the singular kernel).
    Sources,
    /// At these points.
    Points(&'a [Vec3]),
}

impl Targets<'_> {
    /// Number of targets given `n_sources`.
    pub fn len(&self, n_sources: usize) -> usize {
        match self {
            Targets::Sources => n_sources,
            Targets::Points(p) => p.len(),
        }
    }

    /// Checks that explicit target points are finite and within ±[`MAX_COORDINATE`].
    pub fn validate(&self) -> Result<(), FmmError> {
        match self {
            Targets::Sources => Ok(()),
            Targets::Points(p) => check_bounded(p, Quantity::TargetPosition, MAX_COORDINATE),
        }
    }
}

/// The computed field at the targets, in the caller's order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Field {
    /// Velocity at each target.
    pub velocity: Vec<Vec3>,
    /// Velocity gradient `G[(i, j)] = ∂u_i/∂x_j` at each target; empty when only the velocity was asked.
    pub gradient: Vec<Mat3>,
}

impl Field {
    /// A zero field for `n` targets, with or without gradients.
    pub fn zeros(n: usize, with_gradient: bool) -> Self {
        Self {
            velocity: vec![Vec3::zeros(); n],
            gradient: if with_gradient {
                vec![Mat3::zeros(); n]
            } else {
                Vec::new()
            },
        }
    }

    /// Resizes to `n` targets and sets everything to zero (keeps the allocation).
    pub fn reset(&mut self, n: usize, with_gradient: bool) {
        self.velocity.clear();
        self.velocity.resize(n, Vec3::zeros());
        self.gradient.clear();
        if with_gradient {
            self.gradient.resize(n, Mat3::zeros());
        }
    }
}

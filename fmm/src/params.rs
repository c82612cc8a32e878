//! FMM parameters: expansion order p, opening angle θ of the multipole acceptance criterion
//! (Dehnen 2002: cells A, B interact by M2L when r_A + r_B < θ |c_A − c_B|), leaf size, depth
//! limit, and the parallel mode.

use crate::error::ParamError;

/// Largest supported expansion order.
pub const MAX_ORDER: usize = 20;

/// Deepest octree level (Morton keys hold 21 bits per axis).
pub const MAX_DEPTH: usize = 21;

/// How orchestration is parallelised. Results are bitwise identical for every mode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Par {
    /// Everything on the calling thread.
    Seq,
    /// Rayon's current thread pool (use `ThreadPool::install` to choose its size).
    #[default]
    Rayon,
}

/// Parameters of one FMM evaluation.
///
/// # Accuracy
/// The error of a fixed setting depends on the targets, not on (p, θ) alone: the relative L2 error
/// averages over the targets, and one target, one source, or points on a line see the MAC's
/// worst-case pairs with nothing to average them against. At p = 10, θ = 0.5, 3000 sources give
/// 2e-6 at the sources themselves and 1.5e-3 at one target. For a guaranteed (sampled and checked)
/// error use tolerance mode ([`Fmm::with_tolerance`](crate::Fmm::with_tolerance)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FmmParams {
    /// Expansion order p (an M2L at the MAC's limit keeps |k| + |m| ≤ p; better separated pairs a
    /// lower order with the same error bound). 0..=[`MAX_ORDER`].
    pub order: usize,
    /// Opening angle θ in [0, 1); θ = 0 makes every interaction direct.
    pub theta: f64,
    /// Largest number of points in a leaf.
    pub leaf_size: usize,
    /// Depth limit of the octree (coincident points stop splitting here).
    pub max_depth: usize,
    /// The relative difference per particle pair accepted where the kernel is replaced by the
    /// singular 1/(4πr) (cell pairs whose closest particles are far enough apart take the singular
    /// M2L, and near-field source chunks the singular pair factors;
    /// [`Kernel::singular_beyond_within`](crate::Kernel::singular_beyond_within)). `None` (the
    /// default): the kernel's own switch, equal to far below any tolerance (the Gaussian: 8σ,
    /// 3e-11). Tolerance mode sets ε/10. For the Gaussian, 1e-4 switches at 5.5σ and 1e-7 at 6.8σ.
    pub singular_tol: Option<f64>,
    /// Parallel mode.
    pub par: Par,
}

impl Default for FmmParams {
    fn default() -> Self {
        Self {
            order: 6,
            theta: 0.5,
            leaf_size: 64,
            max_depth: MAX_DEPTH,
            singular_tol: None,
            par: Par::Rayon,
        }
    }
}

impl FmmParams {
    /// Parameters with the given order and θ, defaults otherwise.
    pub fn with_order_theta(order: usize, theta: f64) -> Self {
        Self {
            order,
            theta,
            ..Self::default()
        }
    }

    /// Checks every field; returns the first problem.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.order > MAX_ORDER {
            return Err(ParamError::OrderTooHigh {
                order: self.order,
                max: MAX_ORDER,
            });
        }
        if !(self.theta >= 0.0 && self.theta < 1.0) {
            return Err(ParamError::InvalidTheta { theta: self.theta });
        }
        if self.leaf_size == 0 {
            return Err(ParamError::ZeroLeafSize);
        }
        if let Some(tol) = self.singular_tol
            && !(tol > 0.0 && tol < 1.0)
        {
            return Err(ParamError::InvalidSingularTol { tol });
        }
        if self.max_depth == 0 || self.max_depth > MAX_DEPTH {
            return Err(ParamError::InvalidDepth {
                depth: self.max_depth,
                max: MAX_DEPTH,
            });
        }
        Ok(())
    }
}

//! The kernel plug-in contract: a radial Green's function G(r) described by its radial derivative
//! sequence D_n(r) = ((1/r) d/dr)ⁿ G(r) (DESIGN §4.2).
//!
//! Everything the engine does with a kernel follows from D_n:
//! * stream function of vortex particles ψ(x) = Σ_p G(|x − x_p|) α_p, velocity u = ∇ × ψ;
//! * scalar potential of sources and dipoles Φ(x) = Σ_p s_p G(|x − x_p|) + m_p · ∇_y G(|x − y|)|_{y = x_p},
//!   velocity u = −∇Φ (a source of strength s has volume flux s for G = 1/(4πr));
//! * pair interactions, with r = x − x_p (target minus source) and r = |r|:
//!   - vortex:  u_i = D_1 (r × α)_i,  ∂_j u_i = D_2 r_j (r × α)_i + D_1 ε_ijl α_l;
//!   - source:  u_i = −s D_1 r_i,  ∂_j u_i = −s (D_2 r_i r_j + D_1 δ_ij);
//!   - dipole:  u_i = D_2 (m·r) r_i + D_1 m_i,
//!     ∂_j u_i = D_3 (m·r) r_i r_j + D_2 (m_j r_i + m_i r_j + (m·r) δ_ij);
//! * Cartesian derivative tensors for the expansions, ∂^k G from D_0..D_|k| (see `expansion`).
//!
//! Because d/dx_j D_n(r) = x_j D_{n+1}(r), the derivative tensors and the pair interactions above are
//! consistent by construction: the FMM converges to the direct sum of the same kernel.
//!
//! A kernel written outside this crate implements [`Kernel`] and runs [`conformance::check`] in its
//! own tests.

pub mod algebraic;
pub mod conformance;
pub mod gaussian;
pub mod singular;
pub(crate) mod special;

pub use algebraic::{RosenheadMoore, WinckelmansLeonard};
pub use gaussian::Gaussian;
pub use singular::Singular;

use crate::direct::LANES;
use crate::error::FmmError;

/// The radial derivatives D_1, D_2, D_3 at one separation, as used by a pair interaction.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairFactors {
    /// D_1(r) = G'(r)/r.
    pub d1: f64,
    /// D_2(r) = ((1/r) d/dr)² G.
    pub d2: f64,
    /// D_3(r) = ((1/r) d/dr)³ G.
    pub d3: f64,
}

/// D_1, D_2, D_3 at the [`LANES`] separations of one chunk of the pair loop (structure of arrays).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairFactorLanes {
    /// D_1 per lane.
    pub d1: [f64; LANES],
    /// D_2 per lane.
    pub d2: [f64; LANES],
    /// D_3 per lane.
    pub d3: [f64; LANES],
}

/// A radial Green's function: the contract between a kernel and the FMM engine.
///
/// # Contract
/// * [`radial_derivatives`](Kernel::radial_derivatives) fills `out[n] = D_n(r)` for
///   `n = 0..out.len()` (up to `MAX_ORDER + 3` is requested), accurately for every r > 0 that the
///   caller's geometry can produce, with no overflow or cancellation; it is called only for
///   well-separated cell centres (r > 0).
/// * [`pair_factors`](Kernel::pair_factors) gives D_1..D_3 exactly (to a few ulps) for every r² ≥ 0,
///   and is **always finite**: a regular kernel returns its finite limit at r = 0 (zero velocity,
///   finite gradient for a self-interaction); a singular kernel returns zeros at r = 0, which drops
///   coincident pairs. It is the P2P hot path: make it `#[inline]` and free of branches (use
///   selects) so that the pair loop vectorises.
/// * Both describe the same G; [`conformance::check`] verifies it.
pub trait Kernel: Send + Sync {
    /// A short lower-case name, e.g. `"gaussian"`.
    fn name(&self) -> &'static str;

    /// Checks the kernel's own parameters (e.g. σ > 0 and finite).
    fn validate(&self) -> Result<(), FmmError>;

    /// Writes D_n(r) into `out[n]` for n = 0..out.len(), with `r2` = r².
    fn radial_derivatives(&self, r2: f64, out: &mut [f64]);

    /// D_1, D_2, D_3 at `r2` = r² for the pair interaction (finite for every r2 ≥ 0).
    fn pair_factors(&self, r2: f64) -> PairFactors;

    /// Whether the pair loop should call [`pair_factor_lanes`](Kernel::pair_factor_lanes) (true)
    /// or [`pair_factors`](Kernel::pair_factors) lane by lane inside its own loop (false, the
    /// default: one fused loop, measured fastest for branch-free kernels). Return true only
    /// together with an override of `pair_factor_lanes`; it must be a constant.
    #[inline(always)]
    fn has_chunk_forms(&self) -> bool {
        false
    }

    /// [`pair_factors`](Kernel::pair_factors) at the [`LANES`] separations of one chunk of the
    /// pair loop. The default calls it lane by lane (and vectorises across the lanes). A kernel
    /// whose formula has regions of different cost may override it to pick, for the whole chunk,
    /// the one region its lanes share (a branch per chunk, not per lane); the result must equal
    /// `pair_factors` lane by lane to its accuracy ([`conformance::check`] verifies it).
    ///
    /// `singular_r2` is the square of the caller's singular switch distance (from
    /// [`singular_beyond`](Kernel::singular_beyond) or
    /// [`singular_beyond_within`](Kernel::singular_beyond_within); ∞ where there is none): a chunk
    /// whose every r2 is at least that far out may take the singular 1/(4πr) factors instead,
    /// which the caller has accepted as equal to within that switch's bound. The default ignores
    /// it.
    #[inline(always)]
    fn pair_factor_lanes(&self, r2: &[f64; LANES], singular_r2: f64) -> PairFactorLanes {
        let _ = singular_r2;
        let mut out = PairFactorLanes::default();
        for l in 0..LANES {
            let f = self.pair_factors(r2[l]);
            out.d1[l] = f.d1;
            out.d2[l] = f.d2;
            out.d3[l] = f.d3;
        }
        out
    }

    /// A distance beyond which a particle pair's field under this kernel (its pair factors D_1,
    /// D_2, D_3) equals the singular 1/(4πr)'s to far below any tolerance the engine is asked for
    /// (the Gaussian: 8σ, within 3e-11 relative), or `None` if there is none.
    ///
    /// The FMM expands the singular kernel instead for cell pairs whose closest possible particle
    /// separation exceeds it, and the near field takes the singular pair factors for sources that
    /// far: the singular series converges to the singular interaction, which differs from the
    /// kernel's by at most that bound per pair, the singular radial sequence is cheaper, and its
    /// Taylor series has the better convergence bound ((r/d)^p, against about (√2 r/d)^p for G_σ
    /// when d ≫ σ, since |erf| grows like e^{(ρ² − d²/2)/2σ²} on the complex disk of radius ρ). In
    /// the measured sweeps (validation/README.md) the switch changed the errors by less than their
    /// third digit. Default: `None` (always expand the kernel itself).
    fn singular_beyond(&self) -> Option<f64> {
        None
    }

    /// A distance beyond which the pair factors D_1, D_2, D_3 each equal the singular kernel's to
    /// the relative amount `rel` (never farther out than [`singular_beyond`](Kernel::singular_beyond)),
    /// or `None` if there is none: the switch for a caller who accepts that much per pair
    /// ([`FmmParams::singular_tol`](crate::FmmParams::singular_tol); tolerance mode asks for a tenth
    /// of its ε). A pair's error is then at most `rel` of its own contribution, so the field's
    /// relative error grows by at most about `rel` (measured: far less, validation/README.md).
    /// The default ignores `rel` and returns `singular_beyond()`.
    fn singular_beyond_within(&self, rel: f64) -> Option<f64> {
        let _ = rel;
        self.singular_beyond()
    }

    /// The core size σ_K of a mollified kernel that belongs to a family G_σ(r) = G_1(r/σ)/σ, or
    /// `None` (the default). Such a family's radial derivatives obey
    ///   D_n(r; σ) = λ^(2n+1) D_n(λ r; σ_K),   λ = σ_K/σ,
    /// so one kernel serves particles of any core size σ_p ([`Sources::core_size`](crate::Sources::core_size)):
    /// the pair loop evaluates this kernel at λ_p r and scales D_1, D_2, D_3 by λ_p³, λ_p⁵, λ_p⁷.
    /// Return `Some` only for such a family; per-particle core sizes also need
    /// [`singular_beyond`](Kernel::singular_beyond), since cells of mixed core sizes are translated
    /// with the singular tensor only (beyond the switch scaled to the cell's largest σ_p).
    fn core_size(&self) -> Option<f64> {
        None
    }

    /// Writes the scaled sequence d_n(r) = r^(2n+1) D_n(r) into `out[n]` (r > 0).
    ///
    /// The expansions use d_n, which stays O(1)·(2n−1)!! for any length scale, so high orders neither
    /// overflow at tiny r nor underflow at huge r. The default multiplies
    /// [`radial_derivatives`](Kernel::radial_derivatives) by r^(2n+1), which is exact where D_n itself
    /// is representable; built-in kernels compute d_n directly.
    fn scaled_radial_derivatives(&self, r2: f64, out: &mut [f64]) {
        self.radial_derivatives(r2, out);
        scale_radial_sequence(r2, out);
    }
}

impl<K: Kernel + ?Sized> Kernel for &K {
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn validate(&self) -> Result<(), FmmError> {
        (**self).validate()
    }
    fn radial_derivatives(&self, r2: f64, out: &mut [f64]) {
        (**self).radial_derivatives(r2, out)
    }
    #[inline(always)]
    fn pair_factors(&self, r2: f64) -> PairFactors {
        (**self).pair_factors(r2)
    }
    #[inline(always)]
    fn pair_factor_lanes(&self, r2: &[f64; LANES], singular_r2: f64) -> PairFactorLanes {
        (**self).pair_factor_lanes(r2, singular_r2)
    }
    #[inline(always)]
    fn has_chunk_forms(&self) -> bool {
        (**self).has_chunk_forms()
    }
    fn scaled_radial_derivatives(&self, r2: f64, out: &mut [f64]) {
        (**self).scaled_radial_derivatives(r2, out)
    }
    fn singular_beyond(&self) -> Option<f64> {
        (**self).singular_beyond()
    }
    fn singular_beyond_within(&self, rel: f64) -> Option<f64> {
        (**self).singular_beyond_within(rel)
    }
    fn core_size(&self) -> Option<f64> {
        (**self).core_size()
    }
}

/// The `singular_r2` argument of [`Kernel::pair_factor_lanes`] for a switch distance (∞ for none).
pub(crate) fn switch_r2(switch: Option<f64>) -> f64 {
    switch.map_or(f64::INFINITY, |d| d * d)
}

/// Turns D_n(r) into d_n(r) = r^(2n+1) D_n(r) in place (`out[n]`), with `r2` = r²: the default of
/// [`Kernel::scaled_radial_derivatives`], exact wherever D_n itself is representable.
pub fn scale_radial_sequence(r2: f64, out: &mut [f64]) {
    let mut scale = r2.sqrt();
    for v in out.iter_mut() {
        *v *= scale;
        scale *= r2;
    }
}

/// Which fields an evaluation computes. Only what is asked is computed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Output {
    /// Velocity only (no gradient work at all).
    #[default]
    Velocity,
    /// Velocity and velocity gradient ∂u_i/∂x_j.
    VelocityGradient,
}

impl Output {
    /// Whether the gradient is requested.
    pub fn has_gradient(self) -> bool {
        matches!(self, Output::VelocityGradient)
    }
}

/// 1/(4π).
pub const INV_4PI: f64 = 0.079_577_471_545_947_67;

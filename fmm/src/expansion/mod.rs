//! Cartesian Taylor expansion machinery (DESIGN §4.3; Dehnen 2002, 2014; Visscher & Apalkov 2010).
//!
//! Multi-index k = (k₁,k₂,k₃), |k| = k₁+k₂+k₃, k! = k₁!k₂!k₃!, x^k = x₁^k₁ x₂^k₂ x₃^k₃.
//! Coefficients of order ≤ p are stored in graded order (all |k| = 0, then |k| = 1, …), so the
//! coefficients of order ≤ q < p are a prefix. Every coefficient carries [`N_CHANNELS`] = 4
//! interleaved channels: the three components of the vortex stream function ψ and the scalar
//! potential Φ of sources and dipoles (unused channels stay zero). The channel interleave lets the
//! M2L, M2M and L2L inner loops work on four lanes at once.
//!
//! Conventions (sign and factorials folded in so that all operators have the same shape):
//! * multipole about c: M̃_m = (−1)^|m| Σ_p q_p (x_p − c)^m / m!, so Φ(x) = Σ_m M̃_m ∂^m G(x − c);
//! * local about c:    L̃_k = ∂^k Φ(c), so Φ(c + y) = Σ_k L̃_k y^k / k!.
//!
//! With these, M2M is out\[a+b\] += in\[a\]·(c_parent − c_child)^b/b!, M2L is
//! out\[a\] += T\[a+b\]·in\[b\] with T = ∂^(a+b) G(c_t − c_s) truncated at |a| + |b| ≤ p, L2L is
//! out\[a\] += in\[a+b\]·(c_child − c_parent)^b/b!, and L2P is L2L onto a point, kept to |a| ≤ 2.

pub mod derivatives;
pub mod multi_index;
pub mod operators;

pub use multi_index::MultiIndexTable;

/// Channels per coefficient: ψ_x, ψ_y, ψ_z, Φ.
pub const N_CHANNELS: usize = 4;

/// One coefficient's four channels.
pub type Coef = [f64; N_CHANNELS];

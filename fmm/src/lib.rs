//! # vortex-fmm
//!
//! A fast multipole method (FMM) for vortex particle methods: the velocity and velocity gradient of
//! N vortex particles (plus point sources and dipoles) at N or M targets in O(N + M) work, with the
//! *mollified* kernel expanded itself, so the result converges to the mollified direct sum.
//!
//! ## The method on one page
//! * **Kernel.** A radial Green's function G(r) given by its radial derivative sequence
//!   D_n = ((1/r) d/dr)ⁿ G ([`Kernel`]). Vortex particles: ψ = Σ G(|x − x_p|) α_p, u = ∇ × ψ;
//!   sources and dipoles: Φ = Σ s_p G + m_p·∇_y G, u = −∇Φ. Built in: [`Gaussian`] (standard-deviation
//!   core, G_σ = erf(r/√2σ)/(4πr)), [`Singular`] (1/(4πr)), [`RosenheadMoore`], [`WinckelmansLeonard`].
//! * **Tree.** An adaptive octree ([`tree`]), split at each cell's bounding-box centre.
//! * **Expansions.** Cartesian Taylor series of order p ([`expansion`]): P2M, M2M (exact), M2L
//!   truncated at |k| + |m| ≤ q with the derivative tensor ∂^k G shared by the four channels
//!   (ψ_x, ψ_y, ψ_z, Φ), where q ≤ p is the pair's own order (the MAC's worst pairs keep p; better
//!   separated ones need less for the same bound, see `traversal.rs`), L2L (exact), L2P giving u
//!   and ∇u. Where the kernel's pair field equals that of 1/(4πr) for every pair of the two cells
//!   (beyond [`Kernel::singular_beyond`], to 3e-11 relative for the Gaussian, or to the caller's
//!   [`FmmParams::singular_tol`] beyond [`Kernel::singular_beyond_within`]; tolerance mode gives it
//!   ε/10), the M2L uses that harmonic tensor on the multipole folded onto its (p + 1)²
//!   coefficients with k_x ≤ 1 (exact, by ∇²G = 0).
//! * **Traversal.** Dual-tree (Dehnen 2002): M2L when r_A + r_B < θ |c_A − c_B|, P2P between leaves
//!   otherwise. G_σ is entire, so the series converge at any separation: no near-field floor in σ.
//! * **Near field.** The direct sum ([`direct`]), vectorised over chunks of 8 tree-sorted sources
//!   (the Gaussian picks its cheapest exact form per chunk), is also the test oracle.
//! * **Parallelism.** Rayon over a fixed set of target subtrees: identical results for any thread
//!   count ([`Par`]).
//! * **Images.** Rotational, mirror and lattice copies of the sources ([`Images`]), with the
//!   pseudovector rule det(R) R α for vortex strengths: one blade of a propeller plus Z − 1 copies.
//! * **Tolerance mode.** [`Fmm::with_tolerance`] picks p, θ and the leaf size for a requested relative
//!   error and reports its sampled estimate ([`tolerance`]).
//! * **Per-particle core sizes.** [`Sources::with_core_sizes`]: each particle's own σ_p, by
//!   rescaling the kernel's pair factors (D_n(r; σ_p) = λ^(2n+1) D_n(λr; σ), λ = σ/σ_p,
//!   [`Kernel::core_size`]); cells are translated with the singular tensor only, beyond the
//!   switch scaled to their largest σ_p.
//! * **Pair sums.** Sums over neighbours within a cutoff, with images ([`pairs`]).
//!
//! ## Symbols
//! | symbol | meaning |
//! | --- | --- |
//! | σ | Gaussian core size (standard deviation) |
//! | ρ | r/σ |
//! | α | vortex strength ∫ω dV (pseudovector) |
//! | p | expansion order |
//! | θ | opening angle of the acceptance criterion |
//! | D_n | ((1/r) d/dr)ⁿ G |
//! | G\[i\]\[j\] | ∂u_i/∂x_j (row = velocity component) |
//!
//! ## Example
//! ```
//! use vortex_fmm::{direct, Fmm, FmmParams, Gaussian, Output, Par, Sources, Targets, Vec3};
//! use vortex_fmm::testing::{cloud, rel_l2_vec, Distribution};
//!
//! let c = cloud(Distribution::Helix, 3000, 1);
//! let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
//! let mut fmm = Fmm::new(Gaussian::new(c.h()).unwrap(), FmmParams::with_order_theta(8, 0.5)).unwrap();
//! let (field, stats) = fmm.evaluate(&sources, Targets::Sources, Output::VelocityGradient).unwrap();
//! let exact = direct::evaluate(fmm.kernel(), &sources, Targets::Sources, Output::VelocityGradient, Par::Rayon).unwrap();
//! assert!(rel_l2_vec(&field.velocity, &exact.velocity) < 1e-4);
//! assert!(stats.n_m2l > 0);
//! ```
//!
//! ## References
//! Dehnen (2002) J. Comput. Phys. 179, 27–42; Dehnen (2014) Comput. Astrophys. Cosmol. 1:1;
//! Winckelmans & Leonard (1993) J. Comput. Phys. 109, 247–273; Cottet & Koumoutsakos (2000),
//! *Vortex Methods*, CUP.
#![warn(missing_docs)]

pub mod direct;
pub mod dynamic;
pub mod error;
mod evaluate;
pub mod expansion;
pub mod geom;
pub mod images;
pub mod kernel;
pub mod pairs;
pub mod params;
mod passes;
pub mod sources;
pub mod testing;
pub mod tolerance;
mod traversal;
pub mod tree;
pub mod workspace;

pub use error::{FmmError, ParamError, Quantity};
pub use evaluate::{Fmm, Stats};
pub use geom::{Aabb, Mat3, Vec3};
pub use images::{ImageSources, Images, Transform};
pub use kernel::{Gaussian, Kernel, Output, PairFactors, RosenheadMoore, Singular, WinckelmansLeonard};
pub use params::{FmmParams, MAX_DEPTH, MAX_ORDER, Par};
pub use sources::{Field, Sources, Targets};
pub use tolerance::{Accuracy, ErrorEstimate, TuneConfig};

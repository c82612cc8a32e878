//! Typed errors of the public API. Every input is checked once, before any work, and a bad value is
//! reported with the quantity and the index where it was found.

use thiserror::Error;

/// The input quantity an error refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// Source positions.
    SourcePosition,
    /// Target positions.
    TargetPosition,
    /// Vortex strengths α.
    VortexStrength,
    /// Scalar source strengths.
    SourceStrength,
    /// Dipole moments.
    DipoleMoment,
    /// The kernel's core size σ (or δ).
    CoreSize,
}

impl std::fmt::Display for Quantity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = match self {
            Quantity::SourcePosition => "source position",
            Quantity::TargetPosition => "target position",
            Quantity::VortexStrength => "vortex strength",
            Quantity::SourceStrength => "source strength",
            Quantity::DipoleMoment => "dipole moment",
            Quantity::CoreSize => "core size",
        };
        f.write_str(s)
    }
}

/// A problem with the FMM parameters.
#[derive(Clone, Debug, PartialEq, Error)]
#[non_exhaustive]
pub enum ParamError {
    /// The expansion order exceeds what the engine supports.
    #[error("expansion order {order} exceeds the maximum {max}; choose order in 0..={max}")]
    OrderTooHigh {
        /// Requested order.
        order: usize,
        /// Largest supported order.
        max: usize,
    },
    /// θ must lie in [0, 1).
    #[error("opening angle theta = {theta:?} is outside [0, 1); use e.g. 0.5 (smaller is more accurate)")]
    InvalidTheta {
        /// Requested θ.
        theta: f64,
    },
    /// The leaf size must be at least 1.
    #[error("leaf size must be at least 1 (got 0); typical values are 16..128")]
    ZeroLeafSize,
    /// A tolerance must lie in (0, 1).
    #[error("tolerance eps = {eps:?} is outside (0, 1); ask for a relative L2 error such as 1e-6")]
    InvalidTolerance {
        /// Requested tolerance.
        eps: f64,
    },
    /// A singular-switch tolerance must lie in (0, 1).
    #[error(
        "singular_tol = {tol:?} is outside (0, 1); give the relative error per particle pair accepted \
         for the singular far field (e.g. 1e-7), or None for the kernel's own switch"
    )]
    InvalidSingularTol {
        /// Requested tolerance.
        tol: f64,
    },
    /// A count of [`TuneConfig`](crate::TuneConfig) outside its range.
    #[error("TuneConfig::{field} = {value} is outside {min}..={max}; {hint}")]
    InvalidTuneCount {
        /// The field's name.
        field: &'static str,
        /// The given value.
        value: usize,
        /// Smallest accepted value.
        min: usize,
        /// Largest accepted value.
        max: usize,
        /// What the field does and a typical value.
        hint: &'static str,
    },
    /// A factor of [`TuneConfig`](crate::TuneConfig) that is not finite or below its minimum.
    #[error("TuneConfig::{field} = {value:?} must be finite and ≥ {min:?}; {hint}")]
    InvalidTuneFactor {
        /// The field's name.
        field: &'static str,
        /// The given value.
        value: f64,
        /// Smallest accepted value.
        min: f64,
        /// What the field does and a typical value.
        hint: &'static str,
    },
    /// The tree depth limit must be in 1..=MAX_DEPTH.
    #[error("max_depth = {depth} is outside 1..={max}")]
    InvalidDepth {
        /// Requested depth.
        depth: usize,
        /// Largest supported depth.
        max: usize,
    },
}

/// Errors returned by the public API of `vortex-fmm`.
#[derive(Clone, Debug, PartialEq, Error)]
#[non_exhaustive]
pub enum FmmError {
    /// A NaN or infinite value in an input array.
    #[error("non-finite {what} at index {index}: every component must be a finite number")]
    NonFinite {
        /// Which input.
        what: Quantity,
        /// Index of the first offending element.
        index: usize,
    },
    /// A finite input value beyond the supported magnitude ([`crate::sources::MAX_COORDINATE`]
    /// for positions, [`crate::sources::MAX_STRENGTH`] for strengths).
    #[error(
        "{what} at index {index} has a component {value:?}, beyond ±{bound:e}: squared distances \
         and strength sums would overflow f64; rescale the length or strength unit"
    )]
    OutOfRange {
        /// Which input.
        what: Quantity,
        /// Index of the first offending element.
        index: usize,
        /// Its first component beyond the bound.
        value: f64,
        /// The bound on its magnitude.
        bound: f64,
    },
    /// An image copy of a (valid) source beyond [`crate::sources::MAX_COORDINATE`], or not
    /// finite: its transform moves it there.
    #[error(
        "source {index} of image copy {copy} lands at a coordinate {value:?}, beyond ±{bound:e}: \
         keep the image offsets (rotation origin, mirror point, lattice vectors) within range"
    )]
    ImageOutOfRange {
        /// Index of the source in the caller's array.
        index: usize,
        /// The image copy (0 is the modelled part; see [`crate::Images::transforms`]).
        copy: usize,
        /// Its first coordinate beyond the bound (possibly infinite or NaN).
        value: f64,
        /// The bound on its coordinates.
        bound: f64,
    },
    /// A mollified kernel (or a pair weight) was given a core size that is not strictly positive
    /// and finite, or one so small or large that the kernel's factors (1/(2σ²), σ⁻⁷) overflow.
    #[error(
        "invalid core size {value:?} (index {index}): {}",
        core_size_problem(*.value)
    )]
    InvalidCoreSize {
        /// Index of the particle (0 for a uniform core size).
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// Two arrays that must have the same length do not.
    #[error("{what} has length {got} but {expected} was expected (one per source position)")]
    LengthMismatch {
        /// Which input.
        what: Quantity,
        /// Required length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// Invalid FMM parameters.
    #[error("invalid FMM parameters: {0}")]
    InvalidParams(#[from] ParamError),
    /// An image set that cannot be built (zero Z, a zero axis or normal, a non-finite point).
    #[error("invalid images: {0}")]
    InvalidImages(String),
    /// An image set with more copies than [`crate::images::MAX_COPIES`].
    #[error(
        "{copies} image copies exceed the maximum {max}: every copy is a full set of sources in \
         the tree; use fewer lattice counts or rotational copies"
    )]
    TooManyImages {
        /// The number of copies asked for (saturated at `usize::MAX`).
        copies: usize,
        /// The largest supported number.
        max: usize,
    },
    /// The cutoff radius of a short-range pair sum ([`crate::pairs`]) is unusable.
    #[error(
        "invalid pair-sum cutoff {value:?}: it must be finite and > 0 with cutoff² a normal f64 \
         (about 1.5e-154 ≤ cutoff ≤ 1.3e154); pass the interaction radius, e.g. 5σ for a Gaussian"
    )]
    InvalidCutoff {
        /// The offending value.
        value: f64,
    },
    /// The amplitude of a pair sum's radial weight ([`crate::pairs::GaussianWeight`]) is not finite.
    #[error(
        "invalid pair-weight amplitude {value:?}: it must be finite; for the Gaussian core ζ_σ use \
         GaussianWeight::core(σ), whose amplitude (2π)^(-3/2) σ^(-3) overflows below σ ≈ 1e-103"
    )]
    InvalidWeightAmplitude {
        /// The offending value.
        value: f64,
    },
    /// A kernel name that is not one of the built-in kernels ([`crate::dynamic::KERNEL_NAMES`]).
    #[error("unknown kernel {name:?}: choose one of singular, gaussian, rosenhead-moore, winckelmans-leonard")]
    UnknownKernel {
        /// The name given.
        name: String,
    },
    /// Per-particle core sizes were given with a kernel that cannot take them.
    #[error(
        "per-particle core sizes need a mollified kernel with a core-size family and a singular far \
         field (the Gaussian); the {kernel} kernel has none: drop Sources::core_size or use Gaussian"
    )]
    CoreSizesUnsupported {
        /// The kernel's name.
        kernel: &'static str,
    },
    /// A per-particle core size too far from the kernel's own for the pair factors' rescaling.
    #[error(
        "core size {value:?} (index {index}) is more than 1e40 times larger or smaller than the \
         kernel's core size {reference:?}: build the kernel with a core size near the particles'"
    )]
    CoreSizeOutOfRange {
        /// Index of the particle.
        index: usize,
        /// The offending value.
        value: f64,
        /// The kernel's own core size.
        reference: f64,
    },
    /// A requested feature is not available in this version.
    #[error("unsupported: {0}")]
    Unsupported(&'static str),
}

/// What is wrong with an invalid core size: a non-finite or non-positive value, or a finite
/// positive one outside what the kernel's factors can represent.
fn core_size_problem(value: f64) -> &'static str {
    if value.is_finite() && value > 0.0 {
        "it is finite and positive, but the kernel's factors (such as 1/(2σ²)) overflow or \
         underflow at this scale; rescale the length unit"
    } else {
        "a mollified kernel needs a finite core size > 0; use the singular kernel for point vortices"
    }
}

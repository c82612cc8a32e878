//! Errors of the particle method: bad input, an engine error, a refused time step, a blow-up.

use thiserror::Error;
use vortex_fmm::FmmError;

/// What went wrong in a particle simulation, with what to do about it.
#[derive(Clone, Debug, PartialEq, Error)]
#[non_exhaustive]
pub enum VpmError {
    /// The FMM or the pair sums rejected their input.
    #[error(transparent)]
    Engine(#[from] FmmError),
    /// A setting is out of its range.
    #[error("invalid {what} = {value}: {hint}")]
    InvalidSetting {
        /// Which setting.
        what: &'static str,
        /// Its value.
        value: f64,
        /// The valid range and a typical value.
        hint: &'static str,
    },
    /// Particle arrays of different lengths.
    #[error("particle arrays differ in length: {what} has {got}, positions have {expected}")]
    LengthMismatch {
        /// Which array.
        what: &'static str,
        /// Number of positions.
        expected: usize,
        /// Its length.
        got: usize,
    },
    /// A particle volume that is not finite and > 0.
    #[error("particle {index} has volume {value}; volumes must be finite and > 0 (h³ on a lattice)")]
    InvalidVolume {
        /// The particle.
        index: usize,
        /// Its volume.
        value: f64,
    },
    /// The time step is too large for the flow's strain rate.
    #[error(
        "time step {dt} is too large: dt·max|∇u| = {courant:.3} exceeds {limit} (at particle {index}); \
         use dt ≤ {suggested:.3e}"
    )]
    TimeStepTooLarge {
        /// The step.
        dt: f64,
        /// dt·max|∇u| (Frobenius norm).
        courant: f64,
        /// The refusal limit.
        limit: f64,
        /// Where the strain is largest.
        index: usize,
        /// A step that would pass (half the limit).
        suggested: f64,
    },
    /// A quantity grew beyond its bound or became non-finite: the run was stopped.
    #[error(
        "blow-up at t = {t}: {what} = {value:e} at particle {index} (bound {bound:e}); \
         reduce the time step, increase the core overlap σ/h, or redistribute more often"
    )]
    BlowUp {
        /// Which quantity.
        what: &'static str,
        /// The particle where it is worst.
        index: usize,
        /// Its value (NaN if non-finite).
        value: f64,
        /// The bound it exceeded.
        bound: f64,
        /// Simulation time.
        t: f64,
    },
}

//! The boundary element method (paper §3.1, DESIGN §5.2): constant-strength source and doublet
//! panels with the internal Dirichlet (Morino) condition.
//!
//! * [`influence`]: exact potentials and velocities of flat source and doublet panels, point
//!   singularities in the far field.
//! * [`solve`]: the internal Dirichlet system in a free stream or an inflow field, its dense LU
//!   (faer), steady wakes with Morino's linear or the iterative pressure Kutta condition,
//!   rotational images, and the surface velocity and pressure from the surface gradient of μ.
//! * [`openwater`]: the propeller in open water (blade frame, helical wake and its alignment, an
//!   optional hub, loads with friction, K_T, K_Q, η).
//! * [`study`]: `propwake run` and `sweep` of a panel-method case file, and their outputs.
//! * [`reference`](mod@reference): the sphere and the elliptic wing against their reference flows (tests and the
//!   `sphere` and `wing` validation cases).

pub mod influence;
pub mod openwater;
pub mod reference;
pub mod solve;
pub mod study;

use thiserror::Error;

/// `x` as a person would write it in a message: in exponent notation when very large or small
/// (1e300, not 301 digits).
pub(crate) fn readable(x: f64) -> String {
    if x.abs() > 0.0 && !(1e-4..1e6).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        x.to_string()
    }
}

/// What can go wrong in a panel-method solution.
#[derive(Debug, Error)]
pub enum BemError {
    /// The mesh has no panels.
    #[error("the panel mesh is empty: a body needs at least one panel of non-zero area")]
    EmptyMesh,
    /// A non-finite input.
    #[error("{what} is not finite ({value}); check the geometry and the inflow")]
    NonFinite {
        /// The quantity.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// A wake that cannot be built.
    #[error("invalid wake: expected {what} (at wake panel {index})")]
    InvalidWake {
        /// What was expected.
        what: &'static str,
        /// The panel (or count) where it failed.
        index: usize,
    },
    /// A numerical setting out of range.
    #[error("{what} = {value} is out of range: {hint}")]
    InvalidSetting {
        /// The setting.
        what: &'static str,
        /// Its value.
        value: f64,
        /// What would do.
        hint: &'static str,
    },
    /// The free stream is not invariant under the image transforms.
    #[error("the inflow is not symmetric under the images: a rotational arrangement needs a stream along its axis")]
    AsymmetricInflow,
    /// A trailing-edge panel of the blade has zero area.
    #[error(
        "the blade's trailing-edge panel of radial strip {strip} has zero area: the blade is too small or \
         too large for double precision (check the diameter and the table's lengths)"
    )]
    DegenerateBlade {
        /// The radial strip (0 at the root).
        strip: usize,
    },
    /// The problem would take more memory than [`openwater::MEMORY_BUDGET_BYTES`].
    #[error(
        "the computation needs about {gigabytes:.1} GB ({n_body} body and {n_wake} wake panels per blade), \
         beyond the 4 GB budget: use fewer chordwise, radial or hub panels, a shorter wake or fewer blades"
    )]
    TooLarge {
        /// The estimate ([`openwater::footprint`]).
        gigabytes: f64,
        /// Body panels of one blade.
        n_body: f64,
        /// Wake panels of one blade.
        n_wake: f64,
    },
    /// K_T, K_Q or the solution came out non-finite.
    #[error(
        "the loads came out non-finite (K_T = {kt}, K_Q = {kq}): the operating point is outside double \
         precision's range (a rotation rate, diameter or advance ratio far from a propeller's) or the \
         panels overlap"
    )]
    NonFiniteLoads {
        /// The thrust coefficient.
        kt: f64,
        /// The torque coefficient.
        kq: f64,
    },
    /// The solution came out non-finite (a singular system: overlapping or inverted panels).
    #[error("the panel system has no finite solution: check for overlapping, duplicated or inward-facing panels")]
    Singular,
}

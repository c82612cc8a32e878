//! The viscous vortex particle method (paper §3.2, DESIGN §5.3): Gaussian particles carrying
//! vortex strengths α_p = ∫ω dV, moved by the velocity they induce (dx/dt = u, eq. 8) and changed by
//! vortex stretching and viscous diffusion (dα/dt = (α·∇)u + ν Δα, eq. 9), with redistribution onto
//! a lattice and the diagnostics a long run needs.
//!
//! * [`particles`]: the particle field (structure of arrays).
//! * [`rhs`]: the right-hand side — velocity and stretching by one FMM evaluation, PSE diffusion by a
//!   pair sum; each term only when the scene asks for it.
//! * [`viscous`]: particle strength exchange (Degond & Mas-Gallic 1989).
//! * [`subgrid`]: Cottet's (1996) artificial-viscosity subgrid model.
//! * [`integrate`]: Euler, RK2, low-storage RK3 (Williamson 1980) and the time-step check.
//! * [`remesh`]: M4′ redistribution onto a Cartesian lattice or a propeller sector (Monaghan 1985).
//! * [`diagnostics`]: Σα, impulses, enstrophy, divergence, blow-up detection.
//! * [`scenes`]: a Gaussian-core vortex ring and a Gaussian blob on lattices.
//! * [`simulation`]: a run of a case file with its outputs (summary, diagnostics CSV, VTK).
//! * [`relax`]: divergence control by relaxation toward ∇ × u (Pedrizzetti).

mod deposit;
pub mod diagnostics;
pub mod error;
pub mod integrate;
pub mod particles;
pub mod relax;
pub mod remesh;
pub mod rhs;
pub mod scenes;
pub mod simulation;
pub mod subgrid;
pub mod viscous;

pub use diagnostics::{BlowUpGuard, Diagnostics};
pub use error::VpmError;
pub use integrate::{Scheme, StepCheck, StepReport, Stepper};
pub use particles::Particles;
pub use remesh::{Lattice, SectorLattice};
pub use rhs::{ExternalField, Physics, Rates, Rhs, Stretching, Timing};

//! # propwake
//!
//! A boundary-element / vortex-particle hybrid solver for marine propellers, built on the
//! `vortex-fmm` engine (see `../shared/DESIGN.md` §5). Today it has the particle wake ([`vpm`]);
//! the panel method and the coupling follow.

pub mod vpm;

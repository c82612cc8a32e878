//! # propwake
//!
//! A boundary-element / vortex-particle hybrid solver for marine propellers, built on the
//! `vortex-fmm` engine (see `../shared/DESIGN.md` §5). Today it has the particle wake ([`vpm`]),
//! its case files ([`case`]) and outputs ([`output`]), and the first part of the panel method
//! ([`bem`] on [`geometry`]: exact panel influences and the non-lifting Morino solver); lifting
//! bodies, the propeller and the coupling follow.

pub mod bem;
pub mod case;
pub mod geometry;
pub mod output;
pub mod vpm;

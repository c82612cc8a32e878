//! # propwake
//!
//! A boundary-element / vortex-particle hybrid solver for marine propellers, built on the
//! `vortex-fmm` engine (see `../shared/DESIGN.md` §5). Today it has the particle wake ([`vpm`]),
//! its case files ([`case`]) and outputs ([`output`]); the panel method and the coupling follow.

pub mod case;
pub mod output;
pub mod vpm;

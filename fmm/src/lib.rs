//! # vortex-fmm
//!
//! A fast multipole method for vortex particle methods (work in progress; see the crate README).
#![warn(missing_docs)]

pub mod direct;
pub mod error;
mod evaluate;
pub mod expansion;
pub mod geom;
pub mod kernel;
pub mod params;
mod passes;
pub mod sources;
pub mod testing;
mod traversal;
pub mod tree;
pub mod workspace;

pub use error::{FmmError, ParamError, Quantity};
pub use evaluate::{Fmm, Stats};
pub use geom::{Aabb, Mat3, Vec3};
pub use kernel::{Gaussian, Kernel, Output, PairFactors, RosenheadMoore, Singular, WinckelmansLeonard};
pub use params::{FmmParams, MAX_DEPTH, MAX_ORDER, Par};
pub use sources::{Field, Sources, Targets};

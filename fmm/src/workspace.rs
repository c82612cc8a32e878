//! Buffers reused across evaluations: trees, sorted sources, expansion coefficients and per-target
//! accumulators. A time-stepping code calls the FMM thousands of times; keeping these avoids
//! reallocating every step.

use crate::direct::{PointField, SourceSoa};
use crate::expansion::{Coef, MultiIndexTable};
use crate::images::ImageSources;
use crate::tree::Octree;
use std::sync::Arc;

/// Everything an [`Fmm`](crate::Fmm) keeps between calls.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    /// Tree over the sources.
    pub(crate) source_tree: Octree,
    /// Tree over the modelled sources when images make the source tree a forest and the targets
    /// are other points.
    pub(crate) base_tree: Octree,
    /// Tree over explicit target points (unused when targets are the sources).
    pub(crate) target_tree: Octree,
    /// Sources in tree order.
    pub(crate) soa: SourceSoa,
    /// Multipoles, `n_coefficients(p)` per source cell.
    pub(crate) multipoles: Vec<Coef>,
    /// Locals, `n_coefficients(p)` per target cell.
    pub(crate) locals: Vec<Coef>,
    /// Multipoles folded onto the harmonic coefficients, (p + 1)² per source cell (kernels with a
    /// singular far field only).
    pub(crate) harmonic_multipoles: Vec<Coef>,
    /// Per-particle core sizes: the singular switch distance of each source cell, scaled to its
    /// largest σ_p (empty when the particles share the kernel's core size).
    pub(crate) cell_switch: Vec<f64>,
    /// Targets (caller's order, ascending) under a risky translation of the last evaluation
    /// (`traversal::RISK_CORES`); tolerance mode samples them separately.
    pub(crate) risky_targets: Vec<u32>,
    /// Field accumulated at the targets, in target-tree order.
    pub(crate) acc: Vec<PointField>,
    /// Length unit ℓ of the expansions (the tree size).
    pub(crate) length: f64,
    /// The sources with all their images (only used when images are asked for).
    pub(crate) images: ImageSources,
    /// Multi-index tables for the current order.
    pub(crate) table: Option<Arc<MultiIndexTable>>,
}

impl Workspace {
    /// The multi-index table for order `p`, rebuilt only when the order changes.
    pub(crate) fn table_for(&mut self, p: usize) -> Arc<MultiIndexTable> {
        match &self.table {
            Some(t) if t.order() == p => Arc::clone(t),
            _ => {
                let t = Arc::new(MultiIndexTable::new(p));
                self.table = Some(Arc::clone(&t));
                t
            }
        }
    }

    /// Bytes held by the large buffers (a lower bound of the memory footprint).
    pub fn bytes(&self) -> usize {
        let coef = std::mem::size_of::<Coef>();
        (self.multipoles.capacity() + self.locals.capacity() + self.harmonic_multipoles.capacity()) * coef
            + self.acc.capacity() * std::mem::size_of::<PointField>()
            + (self.source_tree.cells.capacity() + self.target_tree.cells.capacity())
                * std::mem::size_of::<crate::tree::Cell>()
    }
}

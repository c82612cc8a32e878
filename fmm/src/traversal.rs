//! Dual-tree traversal (Dehnen 2002) of one target subtree against the source tree, with the
//! interactions done as they are found: M2L when the cells are well separated, P2P between leaves,
//! otherwise the larger cell is split.
//!
//! Multipole acceptance criterion (MAC): cells A (targets) and B (sources) interact by M2L when
//!   r_A + r_B < θ |c_A − c_B|,
//! with r the cell radius about its expansion centre c. Because a mollified kernel is entire, its
//! Taylor series converge at any separation and the MAC is purely geometric (DESIGN §4.2).
//!
//! M2L uses the singular kernel's tensor when every particle pair of the two cells is farther apart
//! than [`Kernel::singular_beyond`] (there the kernels agree to round-off and the singular series
//! converges faster), and the kernel's own tensor otherwise.
//!
//! A task owns one target subtree: its locals and its targets' accumulators. Tasks never write
//! outside what they own, so no locks are needed and results do not depend on the thread count.

use crate::direct::{PairMode, PointField, SourceSoa, p2p};
use crate::expansion::derivatives::{TensorScratch, scaled_derivative_tensor_into};
use crate::expansion::operators::m2l;
use crate::expansion::{Coef, MultiIndexTable};
use crate::kernel::{Kernel, Singular};
use crate::tree::Octree;

/// Read-only inputs shared by every task.
pub(crate) struct Scene<'a, K: Kernel> {
    pub kernel: &'a K,
    pub table: &'a MultiIndexTable,
    pub sources: &'a Octree,
    pub targets: &'a Octree,
    pub soa: &'a SourceSoa,
    pub multipoles: &'a [Coef],
    pub theta: f64,
    pub mode: PairMode,
    /// The expansions' length unit ℓ.
    pub length: f64,
}

/// Interaction counts of one task.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Counts {
    pub m2l: u64,
    pub p2p_pairs: u64,
    /// Thread time in the traversal with its M2L and in the downward pass (s).
    pub t_far: f64,
    /// Thread time in the near field (s).
    pub t_near: f64,
}

/// What a task writes: its subtree's locals and its targets' fields, and scratch.
pub(crate) struct TaskOutput<'a> {
    /// Id of the subtree root; `locals` starts at this cell.
    pub root: u32,
    /// First target (sorted order) of the subtree; `acc` starts here.
    pub first_target: usize,
    pub locals: &'a mut [Coef],
    pub has_local: Vec<bool>,
    pub acc: &'a mut [PointField],
    pub tensor: Vec<f64>,
    /// Near-field leaf pairs (target leaf, source leaf) found by the traversal, done afterwards.
    pub near: Vec<(u32, u32)>,
    /// The near-field sources of one target leaf, gathered contiguously (scratch).
    pub gathered: SourceSoa,
    pub scratch: TensorScratch,
    pub counts: Counts,
}

impl<K: Kernel> Scene<'_, K> {
    /// Adds every interaction of target cell `a` with source cell `b` (and their subtrees) to `out`.
    pub fn interact(&self, a: u32, b: u32, out: &mut TaskOutput<'_>) {
        let (ca, cb) = (&self.targets.cells[a as usize], &self.sources.cells[b as usize]);
        let d = [
            ca.center[0] - cb.center[0],
            ca.center[1] - cb.center[1],
            ca.center[2] - cb.center[2],
        ];
        let dist2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let reach = ca.radius + cb.radius;
        if reach * reach < self.theta * self.theta * dist2 {
            let closest = dist2.sqrt() - reach;
            self.m2l_cell(a, b, d, closest, out);
        } else if ca.is_leaf() && cb.is_leaf() {
            out.near.push((a, b));
        } else if cb.is_leaf() || (!ca.is_leaf() && ca.radius >= cb.radius) {
            for &child in ca.child_ids() {
                self.interact(child, b, out);
            }
        } else {
            for &child in cb.child_ids() {
                self.interact(a, child, out);
            }
        }
    }

    fn m2l_cell(&self, a: u32, b: u32, d: [f64; 3], closest: f64, out: &mut TaskOutput<'_>) {
        let n = self.table.len();
        if self.kernel.singular_beyond().is_some_and(|far| closest >= far) {
            scaled_derivative_tensor_into(&Singular, self.table, d, self.length, &mut out.scratch, &mut out.tensor);
        } else {
            scaled_derivative_tensor_into(
                self.kernel,
                self.table,
                d,
                self.length,
                &mut out.scratch,
                &mut out.tensor,
            );
        }
        let la = (a - out.root) as usize;
        let lb = b as usize;
        m2l(
            self.table,
            &out.tensor,
            &self.multipoles[lb * n..(lb + 1) * n],
            &mut out.locals[la * n..(la + 1) * n],
        );
        out.has_local[la] = true;
        out.counts.m2l += 1;
    }

    /// Does the near field of every target leaf of the task: all its source leaves in one pass per
    /// target (one lane reduction per target), in traversal order.
    pub fn near_field(&self, out: &mut TaskOutput<'_>) {
        let mut near = std::mem::take(&mut out.near);
        near.sort_by_key(|&(a, _)| a);
        let x = &self.targets.sorted;
        let mut ranges = Vec::new();
        for group in near.chunk_by(|p, q| p.0 == q.0) {
            let ca = &self.targets.cells[group[0].0 as usize];
            ranges.clear();
            ranges.extend(group.iter().map(|&(_, b)| self.sources.cells[b as usize].points()));
            merge_adjacent(&mut ranges);
            let n_sources: usize = ranges.iter().map(|r| r.len()).sum();
            out.gathered.gather_padded(self.soa, &ranges);
            let all = 0..out.gathered.len();
            for i in ca.points() {
                let target = [x[0][i], x[1][i], x[2][i]];
                let acc = &mut out.acc[i - out.first_target];
                p2p(
                    self.kernel,
                    self.mode,
                    &out.gathered,
                    std::slice::from_ref(&all),
                    target,
                    acc,
                );
            }
            out.counts.p2p_pairs += (ca.len() * n_sources) as u64;
        }
        out.near = near;
    }
}

/// Sorts index ranges and merges those that touch, so the pair loop runs over fewer, longer runs
/// (fewer partially filled lane chunks). The result depends only on the input set.
fn merge_adjacent(ranges: &mut Vec<std::ops::Range<usize>>) {
    ranges.sort_unstable_by_key(|r| r.start);
    let mut merged: Vec<std::ops::Range<usize>> = Vec::with_capacity(ranges.len());
    for r in ranges.drain(..) {
        match merged.last_mut() {
            Some(last) if last.end == r.start => last.end = r.end,
            _ => merged.push(r),
        }
    }
    *ranges = merged;
}

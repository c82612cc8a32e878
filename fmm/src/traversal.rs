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
//! than the evaluation's switch ([`Kernel::singular_beyond`], where the pair fields agree to 3e-11
//! relative or better, or [`Kernel::singular_beyond_within`] the caller's `singular_tol`; the
//! singular series also converges faster), and the kernel's own tensor otherwise. The singular tensor is harmonic, so
//! that M2L runs on the multipole folded onto its (p + 1)² coefficients with k_x ≤ 1 and fills a
//! harmonic local, completed by the Laplace relation in the downward pass
//! (`operators::m2l_harmonic_to_order`: 2.2× fewer terms at order 8, 4× at 14).
//!
//! **Accuracy depends on the targets.** The MAC bounds each translation's error relative to the
//! field of that source cell, not the relative L2 error of the result, which is an average over
//! the targets: a cloud's targets see mostly well-separated pairs and a large near field, while one
//! target (or one source, or points on a line) can see the worst-case pairs alone. At p = 10,
//! θ = 0.5, 3000 sources give a relative error of 2e-6 at the sources themselves but 1.5e-3 at a
//! single target (an audit's measurement). A fixed setting therefore has no guaranteed error;
//! tolerance mode ([`crate::tolerance`]) measures it on the actual targets.
//!
//! **Order per pair.** A singular-kernel M2L truncated at |k| + |m| ≤ q errs by about ρ^(q+1−s)
//! relative, ρ = (r_A + r_B)/d < θ, with s ≤ 2 orders lost to the gradient and to dipole sources.
//! The MAC's worst pairs (ρ → θ) set the accuracy of the whole evaluation at order p, so a pair
//! with smaller ρ reaches the same error bound θ^(p+1−s) at the lower order
//! q = ⌈s + (p − s) ln θ / ln ρ⌉ ([`pair_order`], s = 2, at least min(p, 3), θ capped at 0.75
//! so that the order still buys accuracy as θ → 1). The M2L costs
//! ~q⁶/720 multiply-adds per channel, so the pairs well inside the MAC, a large share of all,
//! become cheap. The rule is applied to the mollified kernel's own tensor too: its series converges
//! at least as fast away from σ, and measured against the direct sum (Gaussian, σ = h, N = 10⁵,
//! u + ∇u) the errors grew by 1.1–1.4× (p = 14, θ = 0.6: 5.4e-5 → 6.0e-5 for ∇u; p = 8, θ = 0.7:
//! 1.5e-3 → 2.1e-3) for a 2.0–2.4× faster far field.
//!
//! **Four pairs per translation.** An accepted pair waits in its group (tensor kind and order,
//! [`PendingM2l`]) until the group holds four; the four tensors are then built in one lane-wide
//! recurrence and translated by one four-lane M2L (`operators::m2l_lanes_to_order`,
//! `m2l_harmonic_lanes_to_order`), which shares the index lists and the loop overhead of both.
//! On one thread that took 1.6–2.9× less time per pair at orders 4–16 (`examples/operator_rate`,
//! 2026-12-20).
//!
//! A task owns one target subtree: its locals and its targets' accumulators. Tasks never write
//! outside what they own, so no locks are needed and results do not depend on the thread count.

use crate::direct::{PairMode, PointField, SourceSoa, p2p};
use crate::expansion::derivatives::{
    TENSOR_LANES, TensorLanesScratch, TensorScratch, scaled_derivative_tensor_to_order_into,
    scaled_derivative_tensors_to_order_into,
};
use crate::expansion::operators::{
    m2l_harmonic_lanes_to_order, m2l_harmonic_to_order, m2l_lanes_to_order, m2l_to_order,
};
use crate::expansion::{Coef, MultiIndexTable, N_CHANNELS};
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
    /// The multipoles folded onto their harmonic coefficients, when the kernel has a singular far
    /// field: the singular-tensor M2L then runs on those (`operators::m2l_harmonic_to_order`).
    pub harmonic_multipoles: Option<&'a [Coef]>,
    /// The evaluation's singular switch: cell pairs whose closest particles are this far apart
    /// take the singular tensor (`FmmParams::singular_tol`; `None`: never).
    pub singular_beyond: Option<f64>,
    /// Per-particle core sizes: each source cell's singular switch, scaled to its largest σ_p.
    /// Cells of mixed core sizes have no common tensor but the singular one, so a pair closer
    /// than its source cell's switch is not translated (it is split, or done by P2P).
    pub cell_switch: Option<&'a [f64]>,
    pub theta: f64,
    /// Cell pairs translated with the kernel's own tensor whose radii sum beyond this length mark
    /// their target cell as risky ([`RISK_CORES`] core sizes; ∞ without a singular far field).
    pub risk_reach: f64,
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

/// The harmonic locals ((p + 1)² coefficients) of a task's cells, kept only for the cells that
/// receive a singular-tensor M2L: a pool with one slot per such cell.
#[derive(Debug, Default)]
pub(crate) struct HarmonicLocals {
    /// Slot of each cell of the subtree (from its root), or `u32::MAX` for none.
    slot: Vec<u32>,
    pool: Vec<Coef>,
}

impl HarmonicLocals {
    /// Room for a subtree of `n_cells` cells (0 when the kernel has no singular far field).
    pub fn new(n_cells: usize) -> Self {
        Self {
            slot: vec![u32::MAX; n_cells],
            pool: Vec::new(),
        }
    }

    /// Where in the pool the harmonic local of cell `local` starts, created (zero) on first use.
    fn offset(&mut self, local: usize, nh: usize) -> usize {
        if self.slot[local] == u32::MAX {
            self.slot[local] = (self.pool.len() / nh) as u32;
            self.pool.resize(self.pool.len() + nh, [0.0; 4]);
        }
        self.slot[local] as usize * nh
    }

    /// The harmonic local of cell `local`, if it has one.
    pub fn get(&self, local: usize, nh: usize) -> Option<&[Coef]> {
        let s = *self.slot.get(local)?;
        (s != u32::MAX).then(|| &self.pool[s as usize * nh..(s as usize + 1) * nh])
    }
}

/// What a task writes: its subtree's locals and its targets' fields, and scratch.
pub(crate) struct TaskOutput<'a> {
    /// Id of the subtree root; `locals` starts at this cell.
    pub root: u32,
    /// First target (sorted order) of the subtree; `acc` starts here.
    pub first_target: usize,
    pub locals: &'a mut [Coef],
    pub has_local: Vec<bool>,
    /// Harmonic locals of the singular-tensor M2L, for the cells that receive one.
    pub harmonic: HarmonicLocals,
    /// Cells that received a risky translation (see [`Scene::risk_reach`]).
    pub risky: Vec<bool>,
    pub acc: &'a mut [PointField],
    /// Accepted cell pairs waiting for their tensors (see [`PendingM2l`]).
    pub pending: PendingM2l,
    /// Near-field leaf pairs (target leaf, source leaf) found by the traversal, done afterwards.
    pub near: Vec<(u32, u32)>,
    /// The near-field sources of one target leaf, gathered contiguously (scratch).
    pub gathered: SourceSoa,
    pub counts: Counts,
}

/// One accepted cell pair: target cell (from the task's root), source cell, centre offset.
type M2lPair = (u32, u32, [f64; 3]);

/// Accepted M2L pairs grouped by tensor (singular or the kernel's own) and order, so that
/// [`TENSOR_LANES`] pairs of a group share one lane-wide build of their derivative tensors
/// ([`scaled_derivative_tensors_to_order_into`]; at the orders most pairs take, the tensor's
/// recurrence costs about as much as the M2L, and most of it is loop overhead that the lanes
/// share). A group is translated when it is full, and the rest when the traversal ends
/// ([`Scene::flush_m2l`]), so each task's sums keep a fixed order.
pub(crate) struct PendingM2l {
    groups: Vec<Vec<M2lPair>>,
    /// The tensors of one group, lane-interleaved.
    tensors: Vec<[f64; TENSOR_LANES]>,
    scratch: TensorLanesScratch,
    /// One pair's tensor, for the groups left partly filled.
    tensor: Vec<f64>,
    single: TensorScratch,
}

impl PendingM2l {
    /// Empty groups for expansions of order ≤ `order` (`n` coefficients).
    pub fn new(order: usize, n: usize) -> Self {
        Self {
            groups: vec![Vec::with_capacity(TENSOR_LANES); 2 * (order + 1)],
            tensors: vec![[0.0; TENSOR_LANES]; n],
            scratch: TensorLanesScratch::default(),
            tensor: vec![0.0; n],
            single: TensorScratch::default(),
        }
    }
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
        let translatable = |far: &[f64]| dist2.sqrt() - reach >= far[b as usize];
        if reach * reach < self.theta * self.theta * dist2 && self.cell_switch.is_none_or(translatable) {
            self.m2l_cell(a, b, d, dist2.sqrt(), reach, out);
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

    fn m2l_cell(&self, a: u32, b: u32, d: [f64; 3], dist: f64, reach: f64, out: &mut TaskOutput<'_>) {
        let la = a - out.root;
        let (closest, rho) = (dist - reach, reach / dist);
        let singular = self.cell_switch.is_some() || self.singular_beyond.is_some_and(|far| closest >= far);
        if !singular && reach > self.risk_reach {
            out.risky[la as usize] = true;
        }
        let order = pair_order(self.table.order(), self.theta, rho);
        let group = usize::from(singular) * (self.table.order() + 1) + order;
        out.pending.groups[group].push((la, b, d));
        if out.pending.groups[group].len() == TENSOR_LANES {
            self.translate(group, out);
        }
        out.counts.m2l += 1;
    }

    /// Translates the pairs still waiting in [`PendingM2l`]; called once a task's traversal is done.
    pub fn flush_m2l(&self, out: &mut TaskOutput<'_>) {
        for group in 0..out.pending.groups.len() {
            if !out.pending.groups[group].is_empty() {
                self.translate(group, out);
            }
        }
    }

    /// Builds the tensors of the pairs of one group and adds their M2L, in the order the pairs were
    /// found. A group of fewer than [`TENSOR_LANES`] pairs (only when a task's traversal ends) is
    /// translated pair by pair instead: empty lanes would cost as much as full ones, and a task
    /// with few translations per order (a thin cloud at high order) has many such groups.
    fn translate(&self, group: usize, out: &mut TaskOutput<'_>) {
        let (singular, order) = (group > self.table.order(), group % (self.table.order() + 1));
        if out.pending.groups[group].len() < TENSOR_LANES {
            let mut pairs = std::mem::take(&mut out.pending.groups[group]);
            for &(la, lb, d) in &pairs {
                self.translate_one(singular, order, la as usize, lb as usize, d, out);
            }
            pairs.clear();
            out.pending.groups[group] = pairs;
            return;
        }
        let pending = &mut out.pending;
        let pairs = &pending.groups[group];
        let r = std::array::from_fn(|j| pairs[j].2);
        let t = &mut pending.tensors;
        if singular {
            scaled_derivative_tensors_to_order_into(
                &Singular,
                self.table,
                order,
                r,
                self.length,
                &mut pending.scratch,
                t,
            );
        } else {
            scaled_derivative_tensors_to_order_into(
                self.kernel,
                self.table,
                order,
                r,
                self.length,
                &mut pending.scratch,
                t,
            );
        }
        let targets: [usize; TENSOR_LANES] = std::array::from_fn(|j| pairs[j].0 as usize);
        let sources: [usize; TENSOR_LANES] = std::array::from_fn(|j| pairs[j].1 as usize);
        match self.harmonic_multipoles {
            Some(folded) if singular => {
                let nh = self.table.harmonic_len();
                let mh = sources.map(|b| &folded[b * nh..(b + 1) * nh]);
                let offsets = targets.map(|la| out.harmonic.offset(la, nh));
                let pool = &mut out.harmonic.pool;
                m2l_harmonic_lanes_to_order(self.table, order, t, mh, |a, sums| {
                    for (&offset, sum) in offsets.iter().zip(sums) {
                        let l = &mut pool[offset + a];
                        for c in 0..N_CHANNELS {
                            l[c] += sum[c];
                        }
                    }
                });
            }
            _ => {
                let n = self.table.len();
                let m = sources.map(|b| &self.multipoles[b * n..(b + 1) * n]);
                let locals = &mut *out.locals;
                m2l_lanes_to_order(self.table, order, t, m, |a, sums| {
                    for (&la, sum) in targets.iter().zip(sums) {
                        let l = &mut locals[la * n + a];
                        for c in 0..N_CHANNELS {
                            l[c] += sum[c];
                        }
                    }
                });
                for &la in &targets {
                    out.has_local[la] = true;
                }
            }
        }
        pending.groups[group].clear();
    }

    /// One pair's tensor and M2L (see [`Scene::translate`]).
    fn translate_one(&self, singular: bool, order: usize, la: usize, lb: usize, d: [f64; 3], out: &mut TaskOutput<'_>) {
        let pending = &mut out.pending;
        let tensor = &mut pending.tensor;
        if singular {
            scaled_derivative_tensor_to_order_into(
                &Singular,
                self.table,
                order,
                d,
                self.length,
                &mut pending.single,
                tensor,
            );
        } else {
            scaled_derivative_tensor_to_order_into(
                self.kernel,
                self.table,
                order,
                d,
                self.length,
                &mut pending.single,
                tensor,
            );
        }
        match self.harmonic_multipoles {
            Some(folded) if singular => {
                let nh = self.table.harmonic_len();
                let offset = out.harmonic.offset(la, nh);
                m2l_harmonic_to_order(
                    self.table,
                    order,
                    tensor,
                    &folded[lb * nh..(lb + 1) * nh],
                    &mut out.harmonic.pool[offset..offset + nh],
                );
            }
            _ => {
                let n = self.table.len();
                m2l_to_order(
                    self.table,
                    order,
                    tensor,
                    &self.multipoles[lb * n..(lb + 1) * n],
                    &mut out.locals[la * n..(la + 1) * n],
                );
                out.has_local[la] = true;
            }
        }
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

/// Per-particle core sizes: the singular switch of each cell of `tree` ([`Scene::cell_switch`]),
/// i.e. `far`, the kernel's switch at its own core size `core`, scaled to the cell's largest σ_p,
/// from `inv_core(i)` = 1/σ_p of the i-th point in the tree's sorted order.
pub(crate) fn cell_switches(tree: &Octree, inv_core: impl Fn(usize) -> f64, far: f64, core: f64, out: &mut Vec<f64>) {
    // max σ_p = 1/min(1/σ_p) = 1/(−max(−1/σ_p)).
    tree.cell_max_into(|i| -inv_core(i), out);
    for v in out.iter_mut() {
        *v = far / (-*v * core);
    }
}

/// Core sizes (`singular_beyond` / `SINGULAR_BEYOND_SIGMAS` in the Gaussian's units) beyond which
/// the radii of two cells translated with the kernel's own tensor make the pair risky. The
/// mollified kernel's Taylor series converges more slowly than the singular one's when the cells
/// are not small against the core, and at the MAC's worst separations such pairs leave a few
/// targets with errors 100–1000× the typical one (validation/README.md, trade study). Tolerance
/// mode samples the targets under such pairs separately, so that its estimate sees that tail.
pub(crate) const RISK_CORES: f64 = 1.0;

/// The targets (sorted order) of the subtree at `root` that lie in a risky cell or below one;
/// `risky` starts at `root` and is propagated down in place.
pub(crate) fn risky_targets(tree: &Octree, root: u32, risky: &mut [bool]) -> Vec<u32> {
    let mut out = Vec::new();
    if risky.is_empty() {
        return out;
    }
    for id in root..tree.cells[root as usize].subtree_end {
        let local = (id - root) as usize;
        if !risky[local] {
            continue;
        }
        let cell = &tree.cells[id as usize];
        if cell.is_leaf() {
            out.extend(cell.points().map(|i| i as u32));
        } else {
            for &child in cell.child_ids() {
                risky[(child - root) as usize] = true;
            }
        }
    }
    out
}

/// The truncation order of an M2L at separation ratio ρ = (r_A + r_B)/d under the MAC θ at order
/// p: q = ⌈s + (p − s) ln θ' / ln ρ⌉ with s = 2, clamped to [min(p, 3), p] (module docs), and
/// θ' = min(θ, 0.75): near θ = 1 the worst-pair bound θ^(p−1) promises nothing, and the order of
/// the many better-separated pairs is what makes the error fall with p. Equal to p for ρ ≥ θ'.
pub(crate) fn pair_order(p: usize, theta: f64, rho: f64) -> usize {
    order_for_log_ratio(p, pair_log_ratio(theta, rho))
}

/// The θ' = min(θ, 0.75) of [`pair_log_ratio`]: beyond it the order still buys accuracy.
pub(crate) const THETA_CAP: f64 = 0.75;

/// l = ln θ' / ln ρ ∈ [0, 1] of [`pair_order`] (1: the full order; 0: a zero-radius pair).
pub(crate) fn pair_log_ratio(theta: f64, rho: f64) -> f64 {
    let theta = theta.min(THETA_CAP);
    if !(theta > 0.0) || !(rho < theta) {
        1.0
    } else if rho > 0.0 {
        theta.ln() / rho.ln()
    } else {
        0.0
    }
}

/// [`pair_order`] from l = ln θ / ln ρ ∈ [0, 1].
pub(crate) fn order_for_log_ratio(p: usize, l: f64) -> usize {
    const SHIFT: f64 = 2.0;
    let floor = p.min(3);
    let q = (SHIFT + (p as f64 - SHIFT) * l.clamp(0.0, 1.0)).ceil();
    (q as usize).clamp(floor, p)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_order_spends_only_the_geometric_margin() {
        for p in 0..=16 {
            // The MAC's worst pairs and every pair under θ ≥ 0.75 keep the full order.
            assert_eq!(pair_order(p, 0.5, 0.5), p);
            assert_eq!(pair_order(p, 0.9, 0.8), p);
            // Never above p, never below min(p, 3) (charges' gradient and dipoles need 3).
            for rho in [0.0, 1e-3, 0.1, 0.3, 0.49] {
                let q = pair_order(p, 0.5, rho);
                assert!(q <= p && q >= p.min(3), "p={p} ρ={rho}: q={q}");
                // The pair's bound ρ^(q−1) is at most the worst pair's θ^(p−1).
                if q < p && rho > 0.0 {
                    assert!(rho.powi(q as i32 - 1) <= 0.5f64.powi(p as i32 - 1) * (1.0 + 1e-12));
                }
            }
        }
        // Monotone in ρ.
        let orders: Vec<usize> = (1..50).map(|i| pair_order(12, 0.6, 0.6 * i as f64 / 50.0)).collect();
        assert!(orders.windows(2).all(|w| w[0] <= w[1]), "{orders:?}");
        assert_eq!(pair_order(8, 0.7, 0.35), 5);
    }
}

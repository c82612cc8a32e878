//! The upward pass (P2M at leaves, M2M towards the root) over the source tree and the downward pass
//! (L2L towards the leaves, L2P at the targets) over one target subtree.
//!
//! Expansions are stored in units of the tree length ℓ (offsets x − c are divided by ℓ), so their
//! coefficients stay O(strength) on any length scale; see `expansion::derivatives` (Scaling).
//!
//! L2P turns the derivatives of the four channels into the field: with ψ the vortex stream function
//! and Φ the scalar potential, u = ∇ × ψ − ∇Φ and ∂_j u_i = ε_ilm ∂_j∂_l ψ_m − ∂_i∂_j Φ.

use crate::direct::{PointField, SourceSoa};
use rayon::prelude::{IndexedParallelIterator, ParallelIterator, ParallelSlice, ParallelSliceMut};

use crate::expansion::operators::{
    ParticleStrength, PointDerivatives, add_harmonic_local, fold_harmonic, l2l, l2p, m2m, p2m,
};
use crate::expansion::{Coef, MultiIndexTable};
use crate::params::Par;
use crate::traversal::HarmonicLocals;
use crate::tree::Octree;

/// Computes the multipoles of every cell of the subtree rooted at `root` into `m` (which starts at
/// that cell: `m[(id − root)·n ..]`). Children have larger ids than parents, so a descending sweep
/// sees children first.
pub(crate) fn upward_subtree(
    tree: &Octree,
    soa: &SourceSoa,
    table: &MultiIndexTable,
    root: u32,
    inv_len: f64,
    m: &mut [Coef],
) {
    let n = table.len();
    let end = tree.cells[root as usize].subtree_end;
    let mut mono = vec![0.0; n];
    for id in (root..end).rev() {
        let local = (id - root) as usize;
        let (head, tail) = m.split_at_mut((local + 1) * n);
        let target = &mut head[local * n..];
        target.fill([0.0; 4]);
        let cell = &tree.cells[id as usize];
        if cell.is_leaf() {
            for j in cell.points() {
                let d = [
                    (soa.pos[0][j] - cell.center[0]) * inv_len,
                    (soa.pos[1][j] - cell.center[1]) * inv_len,
                    (soa.pos[2][j] - cell.center[2]) * inv_len,
                ];
                p2m(table, d, &strength(soa, j, inv_len), &mut mono, target);
            }
        } else {
            for &child in cell.child_ids() {
                let c = &tree.cells[child as usize];
                let shift = std::array::from_fn(|d| (cell.center[d] - c.center[d]) * inv_len);
                let off = (child - id - 1) as usize * n;
                m2m(table, shift, &tail[off..off + n], &mut mono, target);
            }
        }
    }
}

/// Computes the multipole of a cell above the task subtrees from its children's (already complete).
pub(crate) fn upward_top_cell(tree: &Octree, table: &MultiIndexTable, id: u32, inv_len: f64, m: &mut [Coef]) {
    let n = table.len();
    let mut mono = vec![0.0; n];
    let (head, tail) = m.split_at_mut((id as usize + 1) * n);
    let target = &mut head[id as usize * n..];
    target.fill([0.0; 4]);
    let cell = &tree.cells[id as usize];
    for &child in cell.child_ids() {
        let c = &tree.cells[child as usize];
        let shift = std::array::from_fn(|d| (cell.center[d] - c.center[d]) * inv_len);
        let off = (child - id - 1) as usize * n;
        m2m(table, shift, &tail[off..off + n], &mut mono, target);
    }
}

/// Particle j's strengths in tree units: a dipole moment carries one length, so it is divided by ℓ.
fn strength(soa: &SourceSoa, j: usize, inv_len: f64) -> ParticleStrength {
    let get3 = |v: &[Vec<f64>; 3]| {
        if v[0].is_empty() {
            [0.0; 3]
        } else {
            [v[0][j], v[1][j], v[2][j]]
        }
    };
    ParticleStrength {
        alpha: get3(&soa.alpha),
        source: soa.source.get(j).copied().unwrap_or(0.0),
        dipole: get3(&soa.dipole).map(|v| v * inv_len),
    }
}

/// Folds every cell's multipole onto its harmonic coefficients (`operators::fold_harmonic`),
/// (p + 1)² per cell into `out`, for the singular-tensor M2L.
pub(crate) fn fold_all_harmonic(par: Par, table: &MultiIndexTable, multipoles: &[Coef], out: &mut [Coef]) {
    let (n, nh) = (table.len(), table.harmonic_len());
    let fold = |work: &mut Vec<Coef>, (m, h): (&[Coef], &mut [Coef])| fold_harmonic(table, m, work, h);
    match par {
        Par::Seq => {
            let mut work = Vec::new();
            multipoles
                .chunks(n)
                .zip(out.chunks_mut(nh))
                .for_each(|pair| fold(&mut work, pair));
        }
        Par::Rayon => multipoles
            .par_chunks(n)
            .zip(out.par_chunks_mut(nh))
            .for_each_init(Vec::new, fold),
    }
}

/// Target-side context of one downward pass.
pub(crate) struct Downward<'a> {
    pub tree: &'a Octree,
    pub table: &'a MultiIndexTable,
    pub gradient: bool,
    /// 1/ℓ of the expansion units.
    pub inv_len: f64,
}

impl Downward<'_> {
    /// Pushes locals from parents to children (L2L) and evaluates them at the leaves' targets (L2P),
    /// over the subtree rooted at `root`; `locals`, `has_local` and `harmonic` start at `root`, `acc`
    /// at `first_target`. A cell's harmonic local is completed and added to its local first.
    pub fn run(
        &self,
        root: u32,
        locals: &mut [Coef],
        has_local: &mut [bool],
        harmonic: &HarmonicLocals,
        acc: &mut [PointField],
        first_target: usize,
    ) {
        let (n, nh) = (self.table.len(), self.table.harmonic_len());
        let end = self.tree.cells[root as usize].subtree_end;
        let mut mono = vec![0.0; n];
        let mut parent = vec![[0.0; 4]; n];
        let mut work = Vec::new();
        for id in root..end {
            let local = (id - root) as usize;
            if let Some(lh) = harmonic.get(local, nh) {
                add_harmonic_local(self.table, lh, &mut work, &mut locals[local * n..(local + 1) * n]);
                has_local[local] = true;
            }
            if !has_local[local] {
                continue;
            }
            let cell = &self.tree.cells[id as usize];
            parent.copy_from_slice(&locals[local * n..(local + 1) * n]);
            if cell.is_leaf() {
                for i in cell.points() {
                    let x = &self.tree.sorted;
                    let y = std::array::from_fn(|d| (x[d][i] - cell.center[d]) * self.inv_len);
                    let der = l2p(self.table, y, &parent, self.gradient, &mut mono);
                    add_field(&der, self.gradient, self.inv_len, &mut acc[i - first_target]);
                }
            } else {
                for &child in cell.child_ids() {
                    let c = &self.tree.cells[child as usize];
                    let shift = std::array::from_fn(|d| (c.center[d] - cell.center[d]) * self.inv_len);
                    let lc = (child - root) as usize;
                    l2l(self.table, shift, &parent, &mut mono, &mut locals[lc * n..(lc + 1) * n]);
                    has_local[lc] = true;
                }
            }
        }
    }
}

/// Index of ∂_i∂_j in the symmetric storage (xx, xy, xz, yy, yz, zz).
const SYM: [[usize; 3]; 3] = [[0, 1, 2], [1, 3, 4], [2, 4, 5]];

/// Adds u = ∇×ψ − ∇Φ (and ∂_j u_i) from channel derivatives in tree units (first derivatives
/// carry 1/ℓ, second 1/ℓ²) to `out`.
fn add_field(der: &PointDerivatives, gradient: bool, inv_len: f64, out: &mut PointField) {
    const PHI: usize = 3;
    let f = &der.first.map(|c| c.map(|v| v * inv_len));
    let inv_len2 = inv_len * inv_len;
    out.u[0] += f[1][2] - f[2][1] - f[0][PHI];
    out.u[1] += f[2][0] - f[0][2] - f[1][PHI];
    out.u[2] += f[0][1] - f[1][0] - f[2][PHI];
    if gradient {
        let h = |j: usize, l: usize, c: usize| der.second[SYM[j][l]][c] * inv_len2;
        for j in 0..3 {
            out.g[j] += h(j, 1, 2) - h(j, 2, 1) - h(j, 0, PHI);
            out.g[3 + j] += h(j, 2, 0) - h(j, 0, 2) - h(j, 1, PHI);
            out.g[6 + j] += h(j, 0, 1) - h(j, 1, 0) - h(j, 2, PHI);
        }
    }
}

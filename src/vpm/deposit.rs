//! Deterministic parallel deposition: the per-node sums Σ_p W_pn α_p of a redistribution (remesh.rs)
//! onto an integer lattice, computed on several threads with the bits of one sequential pass.
//!
//! Each node adds its contributions in particle order (and, inside one particle, in the order its
//! stencil gives them), whatever the number of threads. The lattice is cut into slabs along its
//! longest allowed axis, one task per slab; a task runs, in index order, every particle whose
//! stencil reaches its slab and keeps the contributions that fall in it. Since each node lies in
//! exactly one slab and sees its particles in index order, how the lattice is cut cannot change a
//! sum. A slab sums into a dense box over its nodes when the box holds at most
//! [`DENSE_NODES_PER_CONTRIBUTION`] nodes per contribution (the usual case: particles fill the
//! cells they occupy), into a hash map otherwise (a sparse cloud, e.g. two clusters far apart),
//! so memory stays proportional to the contributions.

use std::collections::HashMap;

use rayon::prelude::{IntoParallelIterator, ParallelIterator, ParallelSliceMut};
use vortex_fmm::Vec3;

/// The box of lattice keys a particle's stencil may add to (bounds inclusive).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Reach {
    pub lo: [i64; 3],
    pub hi: [i64; 3],
}

/// A slab sums into a dense box when the box has at most this many nodes per contribution
/// (stencil point) of its particles; beyond, into a hash map.
pub(crate) const DENSE_NODES_PER_CONTRIBUTION: usize = 8;

/// Slabs per thread (more than one, so that a slab of few particles does not leave a thread idle).
const SLABS_PER_THREAD: usize = 4;

/// The narrowest slab, in nodes: a particle whose stencil is 4 nodes wide is run by at most two
/// slabs, and by one in at least 13/16 of the cases.
const MIN_SLAB_WIDTH: i128 = 16;

/// Where one slab's contributions are summed.
enum Sums {
    /// Nodes lo..=hi in lexicographic order, with whether each was touched.
    Dense {
        lo: [i64; 3],
        dims: [usize; 3],
        value: Vec<Vec3>,
        touched: Vec<bool>,
    },
    Sparse(HashMap<[i64; 3], Vec3>),
}

/// Receives the contributions of one particle's stencil for one slab.
pub(crate) struct Sink<'a> {
    axis: usize,
    slab: (i128, i128),
    sums: &'a mut Sums,
}

impl Sink<'_> {
    /// Adds `value` to node `key` if the node lies in this slab.
    #[inline]
    pub fn add(&mut self, key: [i64; 3], value: Vec3) {
        let c = i128::from(key[self.axis]);
        if c < self.slab.0 || c >= self.slab.1 {
            return;
        }
        match self.sums {
            Sums::Dense {
                lo,
                dims,
                value: v,
                touched,
            } => {
                // A key outside the box would alias another node: refuse it (a caller's bug).
                let offset = |d: usize| {
                    let o = key[d].wrapping_sub(lo[d]) as u64 as usize;
                    assert!(
                        o < dims[d],
                        "deposit: key {key:?} outside its particle's declared reach"
                    );
                    o
                };
                let index = (offset(0) * dims[1] + offset(1)) * dims[2] + offset(2);
                v[index] += value;
                touched[index] = true;
            }
            Sums::Sparse(map) => *map.entry(key).or_insert_with(Vec3::zeros) += value,
        }
    }
}

/// The sum at every node that some particle's stencil touched, sorted by key.
///
/// `reach[i]` bounds the keys particle i adds to (`None`: it adds nothing), `points` is the number
/// of stencil points per particle (for the dense/sparse choice), `axes` the axes along which the
/// lattice may be cut (those whose keys are not wrapped), and `contribute(i, sink)` passes each of
/// particle i's contributions to `sink.add`, each key within `reach[i]` (a key outside it is a bug
/// of the caller: it panics in a dense slab rather than add to a wrong node). `dense_limit` is the
/// nodes per contribution a dense slab may have ([`DENSE_NODES_PER_CONTRIBUTION`]; 0 forces hash
/// maps).
pub(crate) fn deposit<C>(
    reach: &[Option<Reach>],
    points: usize,
    axes: &[usize],
    dense_limit: usize,
    contribute: C,
) -> Vec<([i64; 3], Vec3)>
where
    C: Fn(usize, &mut Sink<'_>) + Sync,
{
    let Some(all) = reach.iter().flatten().copied().reduce(|a, b| Reach {
        lo: std::array::from_fn(|d| a.lo[d].min(b.lo[d])),
        hi: std::array::from_fn(|d| a.hi[d].max(b.hi[d])),
    }) else {
        return Vec::new();
    };
    // In i128: a cloud spread over the whole i64 range of keys cannot overflow the slab bounds.
    let extent = |d: usize| i128::from(all.hi[d]) - i128::from(all.lo[d]) + 1;
    let axis = axes.iter().copied().max_by_key(|&d| extent(d)).unwrap_or(0);
    let slabs = (SLABS_PER_THREAD * rayon::current_num_threads()).max(1) as i128;
    let width = (extent(axis) / slabs).max(MIN_SLAB_WIDTH);
    let count = (extent(axis) + width - 1) / width;
    let lo = i128::from(all.lo[axis]);
    let mut nodes: Vec<([i64; 3], Vec3)> = (0..count)
        .into_par_iter()
        .flat_map_iter(|s| {
            let slab = (lo + s * width, lo + (s + 1) * width);
            slab_sums(reach, points, axis, slab, dense_limit, &contribute)
        })
        .collect();
    nodes.par_sort_unstable_by_key(|(key, _)| *key);
    nodes
}

/// A dense box over the nodes lo..=hi if it has at most `dense_limit` nodes per contribution,
/// a hash map otherwise.
fn storage(lo: [i64; 3], hi: [i64; 3], contributions: usize, dense_limit: usize) -> Sums {
    // Each side fits a u128; their product may not (2¹⁹² for a box spanning the i64 range).
    let dims_wide: [u128; 3] = std::array::from_fn(|d| (i128::from(hi[d]) - i128::from(lo[d]) + 1) as u128);
    let volume = dims_wide.iter().try_fold(1u128, |v, &n| v.checked_mul(n));
    if volume.is_some_and(|v| v <= (contributions as u128) * (dense_limit as u128)) {
        let dims = dims_wide.map(|n| n as usize);
        let n = dims.iter().product();
        Sums::Dense {
            lo,
            dims,
            value: vec![Vec3::zeros(); n],
            touched: vec![false; n],
        }
    } else {
        Sums::Sparse(HashMap::with_capacity(contributions))
    }
}

/// The touched nodes of one slab, [slab.0, slab.1) along `axis`.
fn slab_sums<C>(
    reach: &[Option<Reach>],
    points: usize,
    axis: usize,
    slab: (i128, i128),
    dense_limit: usize,
    contribute: &C,
) -> Vec<([i64; 3], Vec3)>
where
    C: Fn(usize, &mut Sink<'_>),
{
    let members: Vec<(usize, Reach)> = reach
        .iter()
        .enumerate()
        .filter_map(|(i, r)| r.map(|r| (i, r)))
        .filter(|(_, r)| i128::from(r.hi[axis]) >= slab.0 && i128::from(r.lo[axis]) < slab.1)
        .collect();
    let Some(&(_, first)) = members.first() else {
        return Vec::new();
    };
    let (mut lo, mut hi) = (first.lo, first.hi);
    for (_, r) in &members {
        for d in 0..3 {
            lo[d] = lo[d].min(r.lo[d]);
            hi[d] = hi[d].max(r.hi[d]);
        }
    }
    // The slab's bounds lie within [lo, hi] of its members along the axis, so they fit an i64.
    lo[axis] = i128::from(lo[axis]).max(slab.0) as i64;
    hi[axis] = i128::from(hi[axis]).min(slab.1 - 1) as i64;
    let mut sums = storage(lo, hi, members.len() * points, dense_limit);
    let mut sink = Sink {
        axis,
        slab,
        sums: &mut sums,
    };
    for &(i, _) in &members {
        contribute(i, &mut sink);
    }
    match sums {
        Sums::Dense {
            lo,
            dims,
            value,
            touched,
        } => {
            let key = |index: usize| {
                let k = index % dims[2];
                let j = index / dims[2] % dims[1];
                let i = index / (dims[1] * dims[2]);
                [lo[0] + i as i64, lo[1] + j as i64, lo[2] + k as i64]
            };
            value
                .into_iter()
                .zip(touched)
                .enumerate()
                .filter(|(_, (_, t))| *t)
                .map(|(index, (v, _))| (key(index), v))
                .collect()
        }
        Sums::Sparse(map) => map.into_iter().collect(),
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use vortex_fmm::testing::SplitMix64;

    /// Particles with random 4×4×4 stencils (some absent) inside `span` nodes around `centre`, and
    /// random contributions, derived from the particle index so that any pass sees the same ones.
    fn stencils(n: usize, centre: [i64; 3], span: i64, seed: u64) -> Vec<Option<Reach>> {
        let mut rng = SplitMix64::new(seed);
        (0..n)
            .map(|_| {
                let lo: [i64; 3] = std::array::from_fn(|d| centre[d] + (rng.uniform() * span as f64) as i64);
                (rng.uniform() > 0.1).then_some(Reach {
                    lo,
                    hi: lo.map(|c| c + 3),
                })
            })
            .collect()
    }

    fn contribution(i: usize, k: usize) -> Vec3 {
        let mut rng = SplitMix64::new((i * 64 + k) as u64);
        Vec3::new(rng.uniform() - 0.5, rng.uniform(), -rng.uniform())
    }

    fn contribute(reach: &[Option<Reach>]) -> impl Fn(usize, &mut Sink<'_>) + Sync + '_ {
        move |i, sink| {
            if let Some(r) = reach[i] {
                for k in 0..64 {
                    sink.add(
                        [
                            r.lo[0] + (k / 16) as i64,
                            r.lo[1] + (k / 4 % 4) as i64,
                            r.lo[2] + (k % 4) as i64,
                        ],
                        contribution(i, k),
                    );
                }
            }
        }
    }

    /// The sums of one sequential pass in particle order: the definition the parallel deposit
    /// must reproduce bit for bit.
    fn sequential(reach: &[Option<Reach>]) -> Vec<([i64; 3], Vec3)> {
        let mut sums: BTreeMap<[i64; 3], Vec3> = BTreeMap::new();
        for (i, r) in reach.iter().enumerate() {
            let Some(r) = r else { continue };
            for k in 0..64 {
                let key = [
                    r.lo[0] + (k / 16) as i64,
                    r.lo[1] + (k / 4 % 4) as i64,
                    r.lo[2] + (k % 4) as i64,
                ];
                *sums.entry(key).or_insert_with(Vec3::zeros) += contribution(i, k);
            }
        }
        sums.into_iter().collect()
    }

    fn bits(nodes: &[([i64; 3], Vec3)]) -> Vec<([i64; 3], [u64; 3])> {
        nodes
            .iter()
            .map(|(k, v)| (*k, [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()]))
            .collect()
    }

    fn on_threads(threads: usize, reach: &[Option<Reach>], dense_limit: usize) -> Vec<([i64; 3], Vec3)> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool");
        pool.install(|| deposit(reach, 64, &[0, 1, 2], dense_limit, contribute(reach)))
    }

    /// Dense slabs and hash maps, on 1, 2 and 5 threads (so 4 to 20 slabs, with particles on
    /// their borders), give the sequential pass's sums exactly: same nodes, same bits.
    #[test]
    fn slabs_threads_and_storage_do_not_change_a_bit() {
        let reach = stencils(3000, [-40, 7, 1000], 80, 1);
        let want = bits(&sequential(&reach));
        for threads in [1, 2, 5] {
            for dense_limit in [DENSE_NODES_PER_CONTRIBUTION, 0] {
                let got = bits(&on_threads(threads, &reach, dense_limit));
                assert!(got == want, "{threads} threads, dense limit {dense_limit}");
            }
        }
    }

    /// Two clusters 2⁶⁰ nodes apart along each axis, and keys at both ends of the i64 range: the
    /// slab arithmetic must not overflow, and the sums are the sequential ones.
    #[test]
    fn far_apart_clusters_and_extreme_keys_are_summed_exactly() {
        let mut reach = stencils(500, [-(1 << 60); 3], 20, 2);
        reach.extend(stencils(500, [1 << 60; 3], 20, 3));
        reach.push(Some(Reach {
            lo: [i64::MAX - 3; 3],
            hi: [i64::MAX; 3],
        }));
        reach.push(Some(Reach {
            lo: [i64::MIN; 3],
            hi: [i64::MIN + 3; 3],
        }));
        let want = bits(&sequential(&reach));
        for threads in [1, 2] {
            let got = bits(&on_threads(threads, &reach, DENSE_NODES_PER_CONTRIBUTION));
            assert!(got == want, "{threads} threads");
        }
    }

    /// A box of ≤ 8 nodes per contribution is dense; a larger one (a sparse filament, clusters
    /// far apart) and one spanning the i64 range are hash maps.
    #[test]
    fn storage_is_dense_only_for_compact_boxes() {
        let dense = |lo, hi, n| matches!(storage(lo, hi, n, DENSE_NODES_PER_CONTRIBUTION), Sums::Dense { .. });
        assert!(dense([0; 3], [15; 3], 64 * 8));
        assert!(!dense([0; 3], [16; 3], 64 * 8));
        assert!(!dense([i64::MIN; 3], [i64::MAX; 3], 64 * 1000));
        assert!(dense([5, -3, 2], [5, -3, 2], 1));
    }

    /// A diagonal filament of stencils, one per node: a slab (166 nodes wide on 3 threads) spans
    /// a box of 166³ nodes holding 166 · 64 contributions, so it takes a hash map; the sums are the
    /// sequential ones.
    #[test]
    fn a_sparse_filament_is_summed_exactly() {
        let reach: Vec<Option<Reach>> = (0..2000)
            .map(|t| {
                Some(Reach {
                    lo: [t; 3],
                    hi: [t + 3; 3],
                })
            })
            .collect();
        let want = bits(&sequential(&reach));
        assert!(bits(&on_threads(3, &reach, DENSE_NODES_PER_CONTRIBUTION)) == want);
    }

    #[test]
    fn no_particle_gives_no_node() {
        assert!(on_threads(2, &[None, None], DENSE_NODES_PER_CONTRIBUTION).is_empty());
        assert!(on_threads(2, &[], DENSE_NODES_PER_CONTRIBUTION).is_empty());
    }
}

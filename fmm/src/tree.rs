//! Adaptive octree over a point set, in octant (Morton) order of nested cell boxes.
//!
//! Each cell splits at the centre of its own points' bounding box into up to eight octants (children
//! in Morton order x, y, z bits), so clusters far apart do not waste levels and zero-extent sets
//! (points on a line or a plane) simply use fewer octants. Splitting stops at `leaf_size` points,
//! at `max_depth`, or when the points cannot be separated (coincident points). Cells are stored in
//! depth-first preorder, so every subtree is a contiguous range of cells `[id, subtree_end)` and
//! its points a contiguous range `[begin, end)` of the sorted order: parallel tasks over disjoint
//! subtrees then own disjoint slices of every per-cell and per-point array.
//!
//! Each cell's expansion centre is its points' bounding-box centre and its radius the largest
//! distance from that centre to one of its points (the r_A of the acceptance criterion).

use crate::geom::Vec3;
use crate::images::Transform;

/// No child.
const NO_CHILD: u32 = u32::MAX;

/// One octree cell.
#[derive(Clone, Copy, Debug)]
pub struct Cell {
    /// First point (sorted order).
    pub begin: u32,
    /// One past the last point.
    pub end: u32,
    /// One past the last cell of this subtree (preorder).
    pub subtree_end: u32,
    /// Child cell ids (the first `n_children` are valid).
    pub children: [u32; 8],
    /// Number of children (0 for a leaf).
    pub n_children: u8,
    /// Depth (root = 0).
    pub level: u8,
    /// Expansion centre.
    pub center: [f64; 3],
    /// Largest distance from the centre to a point of the cell.
    pub radius: f64,
}

impl Cell {
    /// Whether the cell has no children.
    pub fn is_leaf(&self) -> bool {
        self.n_children == 0
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        (self.end - self.begin) as usize
    }

    /// Whether the cell holds no points.
    pub fn is_empty(&self) -> bool {
        self.end == self.begin
    }

    /// Valid children.
    pub fn child_ids(&self) -> &[u32] {
        &self.children[..self.n_children as usize]
    }

    /// Sorted-order point range.
    pub fn points(&self) -> std::ops::Range<usize> {
        self.begin as usize..self.end as usize
    }
}

/// An adaptive octree: cells in preorder and the sort permutation.
#[derive(Clone, Debug, Default)]
pub struct Octree {
    /// Cells; id 0 is the root (absent for an empty point set).
    pub cells: Vec<Cell>,
    /// `perm[i]` = caller index of the i-th point in sorted order.
    pub perm: Vec<u32>,
    /// Sorted coordinates, `sorted[d][i]` = coordinate d of point `perm[i]`.
    pub sorted: [Vec<f64>; 3],
    /// Root cells: `[0]` for a tree, one per copy for a forest of image trees ([`Octree::forest`]).
    pub roots: Vec<u32>,
    scratch: Vec<u32>,
}

/// Limits of the tree build.
#[derive(Clone, Copy, Debug)]
pub struct TreeLimits {
    /// Largest number of points in a leaf.
    pub leaf_size: usize,
    /// Deepest level.
    pub max_depth: usize,
}

impl Octree {
    /// Rebuilds the tree over `points`, reusing allocations.
    pub fn rebuild(&mut self, points: &[Vec3], limits: TreeLimits) {
        self.cells.clear();
        self.perm.clear();
        self.perm.extend(0..points.len() as u32);
        self.scratch.resize(points.len(), 0);
        self.roots.clear();
        if !points.is_empty() {
            self.build_cell(points, 0, points.len(), 0, limits);
            self.roots.push(0);
        }
        for d in 0..3 {
            self.sorted[d].clear();
            self.sorted[d].extend(self.perm.iter().map(|&i| points[i as usize][d]));
        }
    }

    /// Rebuilds as a forest: one copy of `base` per transform, copy k holding points k·N.. of
    /// `points` (the copy-major replication of `base`'s N points, see
    /// [`Images::replicate_into`](crate::Images::replicate_into)). A copy's cells are `base`'s cells
    /// with the centres mapped by its transform; radii and point membership are unchanged because
    /// the transforms are isometries. So the modelled part keeps exactly the cells of `base`, and
    /// when `base` is also the target tree its near field is the same as without images.
    pub fn forest(&mut self, base: &Octree, transforms: &[Transform], points: &[Vec3]) {
        let (n, nc) = (base.perm.len(), base.cells.len());
        self.cells.clear();
        self.perm.clear();
        self.roots.clear();
        for (k, t) in transforms.iter().enumerate() {
            let (dp, dc) = ((k * n) as u32, (k * nc) as u32);
            if nc > 0 {
                self.roots.push(dc);
            }
            self.cells.extend(base.cells.iter().map(|c| {
                let mut copy = *c;
                copy.begin += dp;
                copy.end += dp;
                copy.subtree_end += dc;
                for child in &mut copy.children[..c.n_children as usize] {
                    *child += dc;
                }
                let x = t.point(Vec3::from(c.center));
                copy.center = [x.x, x.y, x.z];
                copy
            }));
            self.perm.extend(base.perm.iter().map(|&i| i + dp));
        }
        for d in 0..3 {
            self.sorted[d].clear();
            self.sorted[d].extend(self.perm.iter().map(|&i| points[i as usize][d]));
        }
    }

    /// Depth of the deepest cell.
    pub fn depth(&self) -> usize {
        self.cells.iter().map(|c| c.level as usize).max().unwrap_or(0)
    }

    /// Number of leaves.
    pub fn n_leaves(&self) -> usize {
        self.cells.iter().filter(|c| c.is_leaf()).count()
    }

    /// The largest `value(i)` over the points i (sorted order) of each cell, into `out` (one per
    /// cell; −∞ for an empty one): leaves from their points, the others from their children,
    /// whose points are theirs. O(N + cells), no allocation beyond `out`.
    pub fn cell_max_into(&self, value: impl Fn(usize) -> f64, out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.cells.len(), f64::NEG_INFINITY);
        for (id, cell) in self.cells.iter().enumerate().rev() {
            out[id] = if cell.is_leaf() {
                cell.points().map(&value).fold(f64::NEG_INFINITY, f64::max)
            } else {
                cell.child_ids()
                    .iter()
                    .map(|&c| out[c as usize])
                    .fold(f64::NEG_INFINITY, f64::max)
            };
        }
    }

    /// Builds the cell over `perm[begin..end]` and its subtree; returns its id.
    fn build_cell(&mut self, points: &[Vec3], begin: usize, end: usize, level: usize, limits: TreeLimits) -> u32 {
        let (center, radius, extent) = bounding_sphere(points, &self.perm[begin..end]);
        let id = self.cells.len() as u32;
        self.cells.push(Cell {
            begin: begin as u32,
            end: end as u32,
            subtree_end: id + 1,
            children: [NO_CHILD; 8],
            n_children: 0,
            level: level as u8,
            center,
            radius,
        });
        let splittable = end - begin > limits.leaf_size && level < limits.max_depth && extent > 0.0;
        if splittable {
            let bounds = self.partition(points, begin, end, center);
            let non_empty = (0..8).filter(|&o| bounds[o + 1] > bounds[o]).count();
            // Coincident-in-floating-point points can land in one octant: no progress, stay a leaf.
            if non_empty > 1 {
                let mut n_children = 0;
                for o in 0..8 {
                    if bounds[o + 1] > bounds[o] {
                        let child = self.build_cell(points, bounds[o], bounds[o + 1], level + 1, limits);
                        self.cells[id as usize].children[n_children] = child;
                        n_children += 1;
                    }
                }
                self.cells[id as usize].n_children = n_children as u8;
            }
        }
        self.cells[id as usize].subtree_end = self.cells.len() as u32;
        id
    }

    /// Stable counting sort of `perm[begin..end]` by octant about `c`; returns octant boundaries.
    fn partition(&mut self, points: &[Vec3], begin: usize, end: usize, c: [f64; 3]) -> [usize; 9] {
        let octant = |p: &Vec3| (p.x >= c[0]) as usize | ((p.y >= c[1]) as usize) << 1 | ((p.z >= c[2]) as usize) << 2;
        let mut counts = [0usize; 9];
        for &i in &self.perm[begin..end] {
            counts[octant(&points[i as usize]) + 1] += 1;
        }
        for o in 0..8 {
            counts[o + 1] += counts[o];
        }
        let mut next = counts;
        for &i in &self.perm[begin..end] {
            let o = octant(&points[i as usize]);
            self.scratch[begin + next[o]] = i;
            next[o] += 1;
        }
        self.perm[begin..end].copy_from_slice(&self.scratch[begin..end]);
        counts.map(|b| begin + b)
    }
}

/// Bounding-box centre, largest distance from it, and largest box edge of the given points.
fn bounding_sphere(points: &[Vec3], ids: &[u32]) -> ([f64; 3], f64, f64) {
    let mut bb = crate::geom::Aabb::empty();
    for &i in ids {
        let p = points[i as usize];
        bb.grow([p.x, p.y, p.z]);
    }
    let c = bb.center();
    let r2 = ids.iter().fold(0.0f64, |m, &i| {
        let p = points[i as usize];
        m.max((p.x - c[0]).powi(2) + (p.y - c[1]).powi(2) + (p.z - c[2]).powi(2))
    });
    (c, r2.sqrt(), bb.max_extent())
}

/// Picks at least `min_tasks` disjoint subtrees covering all points (fewer if the tree is small):
/// repeatedly replaces the largest non-leaf cell by its children. Depends only on the tree, never
/// on the thread count, so results are identical for any parallelism. Returned in preorder.
pub fn task_roots(tree: &Octree, min_tasks: usize) -> Vec<u32> {
    task_roots_with(tree, min_tasks, |c| c.is_leaf())
}

/// [`task_roots`] of a coarser tree emulated on `tree`: cells for which `is_leaf` holds are not
/// split. With `is_leaf(c) = c.is_leaf() || c.len() <= L` these are, cell for cell, the task roots
/// of the tree of the same points built with leaf size L ≥ this tree's (both split at the same
/// bounding-box centres, and stop at L points).
pub fn task_roots_with(tree: &Octree, min_tasks: usize, is_leaf: impl Fn(&Cell) -> bool) -> Vec<u32> {
    if tree.cells.is_empty() {
        return Vec::new();
    }
    let mut tasks = tree.roots.clone();
    while tasks.len() < min_tasks {
        let Some((pos, _)) = tasks
            .iter()
            .enumerate()
            .filter(|&(_, &c)| !is_leaf(&tree.cells[c as usize]))
            .max_by_key(|&(_, &c)| (tree.cells[c as usize].len(), std::cmp::Reverse(c)))
        else {
            break;
        };
        let cell = tasks.swap_remove(pos);
        tasks.extend_from_slice(tree.cells[cell as usize].child_ids());
    }
    tasks.sort_unstable();
    tasks
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg_points(n: usize, seed: u64) -> Vec<Vec3> {
        let mut s = seed;
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n).map(|_| Vec3::new(next(), next(), next())).collect()
    }

    fn check_invariants(tree: &Octree, points: &[Vec3], leaf_size: usize) {
        let mut seen = vec![false; points.len()];
        for &i in &tree.perm {
            assert!(!seen[i as usize]);
            seen[i as usize] = true;
        }
        for (id, c) in tree.cells.iter().enumerate() {
            for i in c.points() {
                let p = points[tree.perm[i] as usize];
                let d =
                    ((p.x - c.center[0]).powi(2) + (p.y - c.center[1]).powi(2) + (p.z - c.center[2]).powi(2)).sqrt();
                assert!(d <= c.radius * (1.0 + 1e-12) + 1e-300);
            }
            if !c.is_leaf() {
                let covered: usize = c.child_ids().iter().map(|&k| tree.cells[k as usize].len()).sum();
                assert_eq!(covered, c.len());
                assert!(c.child_ids().iter().all(|&k| (k as usize) > id && k < c.subtree_end));
            } else if c.len() > leaf_size {
                // Only unsplittable cells may exceed the leaf size.
                let p0 = points[tree.perm[c.begin as usize] as usize];
                assert!(
                    c.points().all(|i| points[tree.perm[i] as usize] == p0) || c.level as usize == crate::MAX_DEPTH
                );
            }
        }
    }

    #[test]
    fn uniform_tree_invariants() {
        let pts = lcg_points(5000, 1);
        let mut t = Octree::default();
        t.rebuild(
            &pts,
            TreeLimits {
                leaf_size: 32,
                max_depth: 21,
            },
        );
        check_invariants(&t, &pts, 32);
        assert!(t.n_leaves() >= 5000 / 32);
    }

    #[test]
    fn coincident_and_planar_points() {
        let mut pts = vec![Vec3::new(0.5, 0.5, 0.5); 300];
        pts.extend(lcg_points(200, 2).into_iter().map(|p| Vec3::new(p.x, p.y, 0.0)));
        let mut t = Octree::default();
        t.rebuild(
            &pts,
            TreeLimits {
                leaf_size: 16,
                max_depth: 21,
            },
        );
        check_invariants(&t, &pts, 16);
        assert!(t.depth() <= 21);
    }

    #[test]
    fn cell_max_is_the_largest_value_over_each_cell_s_points() {
        // Bottom-up from the leaves must equal the maximum over each cell's own point range
        // (exact: a maximum of the same values), here with coincident points as well.
        let mut pts = lcg_points(3000, 4);
        pts.extend(vec![Vec3::new(0.25, 0.25, 0.25); 100]);
        let mut t = Octree::default();
        t.rebuild(
            &pts,
            TreeLimits {
                leaf_size: 16,
                max_depth: 21,
            },
        );
        let values: Vec<f64> = (0..pts.len()).map(|i| ((i * 7919) % 1009) as f64).collect();
        let mut out = Vec::new();
        t.cell_max_into(|i| values[i], &mut out);
        for (cell, &m) in t.cells.iter().zip(&out) {
            let want = values[cell.points()].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert_eq!(m.to_bits(), want.to_bits());
        }
    }

    #[test]
    fn tasks_cover_points_once() {
        let pts = lcg_points(20000, 3);
        let mut t = Octree::default();
        t.rebuild(
            &pts,
            TreeLimits {
                leaf_size: 64,
                max_depth: 21,
            },
        );
        let tasks = task_roots(&t, 64);
        assert!(tasks.len() >= 64);
        let mut next = 0;
        for &k in &tasks {
            let c = &t.cells[k as usize];
            assert_eq!(c.begin as usize, next);
            next = c.end as usize;
        }
        assert_eq!(next, pts.len());
    }
}

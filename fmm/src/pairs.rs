//! Short-range pair sums (DESIGN §4.5): sums of a caller's pair function over the neighbours of each
//! point within a cutoff radius, with image copies of the sources, in O(N) by a cell list.
//!
//! PSE diffusion (Degond & Mas-Gallic 1989), Cottet's (1996) subgrid term and the sampling of the
//! vorticity ω(x) = Σ_q ζ_σ(x − x_q) α_q are all sums of the form
//!
//! $$S_i=\sum_{k}\sum_{j\,:\,|\mathbf d|<c} f\big(i,j,T_k,\mathbf d,|\mathbf d|^2\big),\qquad
//!   \mathbf d=\mathbf x_i-T_k(\mathbf y_j),$$
//!
//! over targets x_i, sources y_j and the image transforms T_k of an [`Images`] set (the identity
//! first), with a pair function that vanishes, or is negligible, beyond the cutoff c (5–6σ for the
//! Gaussian core, where ζ has fallen below 4e-6 of its peak).
//!
//! # Method
//! A cell list (Allen & Tildesley, *Computer Simulation of Liquids*, 1987, §5.3): space is cut into
//! cubes of edge s ≥ c, each point is keyed by its integer cell coordinates ⌊(x − o)/s⌋, and the
//! points are sorted by key, then by z. A pair closer than c lies in the same or in adjacent cells,
//! so each target visits the 27 cells around its own, found by binary search in the sorted keys as
//! nine rows of three consecutive cells along z. A row is sorted by z, so the target scans only the
//! z window √(c² − g²) that its cutoff ball reaches there (g: its distance to the row), and skips
//! rows out of reach. Only occupied cells are stored, so a huge bounding box with a tiny cutoff
//! costs no memory. The work is O(N log N) for the sorts plus O(N · m) pair tests; for a uniform
//! cloud m is about 12.5 c³ times the density, 3× the neighbours within c, where the 27 whole
//! cells would be 6.4× (measured at N = 1e5, c = 5h: 2.8× and 5.8×, fewer at the cloud's faces).
//! Every bound on the search carries an allowance for rounding, so the result is exactly that of
//! a brute-force loop making the same comparison r² < c² (tested).
//!
//! # Radial weights
//! The users' pair functions share a radial factor, the Gaussian core ζ_σ(r). Called per pair
//! inside a closure, its exponential runs through scalar `libm` code, about 40 % of a PSE sum's
//! time. The `_weighted` variants take that factor as a [`PairWeight`], evaluated for all the
//! pairs of one target at once, so that its arithmetic vectorises across pairs
//! ([`GaussianWeight`]: a branch-free exponential within 2 ulp), and hand each pair its weight.
//!
//! Image copies are searched only where they can matter: a copy whose transformed bounding box is
//! farther than c from the targets' box is skipped whole, and of the others only the copied points
//! within c of the targets' box (per axis) are binned.
//!
//! # Conventions
//! * d = x_target − T(x_source) (target minus source), r² = |d|² evaluated as `d.norm_squared()`;
//!   a pair counts when r² < c² in floating point (the comparison a brute-force loop makes).
//! * The zero-distance self pair (a target that is also a source, and a source on the axis of a
//!   rotation or in a mirror plane meeting its own image) is *included*: the caller's f decides.
//!   The PSE exchange term vanishes there; vorticity sampling needs it.
//! * The caller transforms the source's quantities itself with the [`Transform`] it is handed:
//!   [`Transform::pseudovector`] for vortex strengths, [`Transform::vector`] for true vectors.
//! * Results come back in the caller's order, and are bitwise identical for [`Par::Seq`] and
//!   [`Par::Rayon`] at any thread count: every sum is accumulated in a fixed order.

use std::ops::{AddAssign, Range, SubAssign};
use std::sync::{Mutex, PoisonError};

use rayon::iter::{IndexedParallelIterator, IntoParallelIterator, IntoParallelRefIterator, ParallelIterator};
use rayon::slice::ParallelSliceMut;

use crate::error::{FmmError, Quantity};
use crate::geom::{Aabb, Vec3};
use crate::images::{Images, Transform};
use crate::kernel::special::{EXP_NEG_MAX, exp_neg};
use crate::params::Par;
use crate::sources::check_vectors;

/// How [`pair_exchange`] deposits a pair value v = f(i, j, …) on the second particle j.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Symmetry {
    /// out\[j\] += v: the pair function is symmetric, f(j, i) = f(i, j) (neighbour counts, densities).
    Symmetric,
    /// out\[j\] −= v: the pair function is antisymmetric, f(j, i) = −f(i, j) (PSE exchange), so
    /// Σ_i out\[i\] vanishes to round-off (conservation of Σα in the PSE).
    Antisymmetric,
}

/// A radial weight w(r²) shared by the pairs of a sum, evaluated for a batch of pairs at once so
/// that its arithmetic can vectorise across them (see the [module docs](self)).
pub trait PairWeight: Sync {
    /// Writes w(`r2[k]`) into `out[k]` for every k (`out.len() == r2.len()`).
    fn weights(&self, r2: &[f64], out: &mut [f64]);
}

/// The Gaussian weight w(r²) = a·e^(−r²/(2σ²)) (a = (2π)^(−3/2) σ⁻³ gives the core ζ_σ of the
/// PSE, DESIGN §5.3), by a branch-free exponential within 2 ulp of e^(−r²/(2σ²)); 0 where that
/// would be subnormal (r > 37.6σ).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaussianWeight {
    amplitude: f64,
    half_inv_sigma2: f64,
}

impl GaussianWeight {
    /// The weight of standard deviation `sigma` and value `amplitude` at r = 0.
    ///
    /// # Errors
    /// [`FmmError::InvalidCoreSize`] (index 0) unless σ is finite and > 0 with a finite 1/(2σ²);
    /// [`FmmError::InvalidWeightAmplitude`] for a non-finite amplitude.
    pub fn new(sigma: f64, amplitude: f64) -> Result<Self, FmmError> {
        let half_inv_sigma2 = 0.5 / (sigma * sigma);
        if !(sigma.is_finite() && sigma > 0.0 && half_inv_sigma2.is_finite()) {
            return Err(FmmError::InvalidCoreSize { index: 0, value: sigma });
        }
        if !amplitude.is_finite() {
            return Err(FmmError::InvalidWeightAmplitude { value: amplitude });
        }
        Ok(Self {
            amplitude,
            half_inv_sigma2,
        })
    }

    /// The core ζ_σ(r) = (2π)^(−3/2) σ⁻³ e^(−r²/(2σ²)), whose integral over space is 1.
    ///
    /// # Errors
    /// As [`GaussianWeight::new`].
    pub fn core(sigma: f64) -> Result<Self, FmmError> {
        Self::new(sigma, (std::f64::consts::TAU * sigma * sigma).powf(-1.5))
    }

    /// w(r²) for one pair (the same arithmetic as [`PairWeight::weights`]).
    #[inline]
    pub fn at(&self, r2: f64) -> f64 {
        self.amplitude * exp_neg(r2 * self.half_inv_sigma2, EXP_NEG_MAX)
    }
}

impl PairWeight for GaussianWeight {
    fn weights(&self, r2: &[f64], out: &mut [f64]) {
        for (w, &r2) in out.iter_mut().zip(r2) {
            *w = self.at(r2);
        }
    }
}

/// The weight type of the unweighted sums, which pass no weight (`None`) to the shared search.
struct Unweighted;

impl PairWeight for Unweighted {
    fn weights(&self, _r2: &[f64], out: &mut [f64]) {
        out.fill(1.0);
    }
}

/// Sums `f` over every pair of a target and a source copy closer than `cutoff`; returns one sum per
/// target, in target order.
///
/// For target i, `out[i] = Σ f(i, j, T, d, r²)` over the transforms T of `images` (identity first)
/// and sources j with r² = |d|² < cutoff², d = `targets[i]` − T(`sources[j]`). The zero-distance self
/// pair is included when a target coincides with a source copy (see the [module docs](self)). `f`
/// is handed the transform the copy belongs to, and applies the pseudovector rule
/// ([`Transform::pseudovector`]) to vortex strengths itself.
///
/// # Errors
/// [`FmmError::NonFinite`] for a NaN or infinite target ([`Quantity::TargetPosition`]) or source
/// ([`Quantity::SourcePosition`]) position, naming the first index; [`FmmError::InvalidCutoff`] when
/// `cutoff` is not finite and positive with a normal square; the errors of [`Images::validate`]
/// (a non-finite transform). All are checked before any work.
///
/// # Example
/// PSE diffusion with five-fold rotational images, dα_p/dt = (2ν/σ²) Σ_q (V_p α_q − V_q α_p) η_σ(x_p − x_q)
/// with η_σ = ζ_σ the Gaussian core (DESIGN §5.3); the image of α_q is det(R) R α_q.
/// ```
/// use std::f64::consts::TAU;
/// use vortex_fmm::pairs::pair_sum;
/// use vortex_fmm::testing::{Distribution, cloud};
/// use vortex_fmm::{Images, Par, Vec3};
///
/// let c = cloud(Distribution::Uniform, 500, 1);
/// let (sigma, nu, volume) = (c.h(), 1e-3, c.volume / 500.0);
/// let zeta = |r2: f64| (-0.5 * r2 / (sigma * sigma)).exp() / (TAU.powf(1.5) * sigma.powi(3));
/// let images = Images::rotational(5, Vec3::z(), Vec3::zeros())?;
/// let dalpha = pair_sum(&c.positions, &c.positions, &images, 5.0 * sigma, Par::Rayon, |p, q, t, _d, r2| {
///     (t.pseudovector(c.alpha[q]) * volume - c.alpha[p] * volume) * (2.0 * nu / (sigma * sigma) * zeta(r2))
/// })?;
/// assert_eq!(dalpha.len(), 500);
/// # Ok::<(), vortex_fmm::FmmError>(())
/// ```
pub fn pair_sum<T, F>(
    targets: &[Vec3],
    sources: &[Vec3],
    images: &Images,
    cutoff: f64,
    par: Par,
    f: F,
) -> Result<Vec<T>, FmmError>
where
    T: Default + Clone + AddAssign + Send,
    F: Fn(usize, usize, &Transform, Vec3, f64) -> T + Sync,
{
    pair_sum_search(
        targets,
        sources,
        images,
        0,
        cutoff,
        par,
        None::<&Unweighted>,
        |i, j, t, d, r2, _w| f(i, j, t, d, r2),
    )
}

/// [`pair_sum`] with a radial weight: `out[i] = Σ f(i, j, T, d, r², w(r²))`, the weights of each
/// target's pairs evaluated together by `weight` (see the [module docs](self)).
///
/// # Errors
/// As [`pair_sum`].
///
/// # Example
/// The smoothed vorticity ω_σ(x_i) = Σ_j ζ_σ(x_i − x_j) α_j V_j:
/// ```
/// use vortex_fmm::pairs::{GaussianWeight, pair_sum_weighted};
/// use vortex_fmm::testing::{Distribution, cloud};
/// use vortex_fmm::{Images, Par};
///
/// let c = cloud(Distribution::Uniform, 500, 1);
/// let (sigma, volume) = (c.h(), c.volume / 500.0);
/// let zeta = GaussianWeight::core(sigma)?;
/// let omega = pair_sum_weighted(&c.positions, &c.positions, &Images::none(), 5.0 * sigma, Par::Rayon, &zeta,
///     |_, j, t, _d, _r2, w| t.pseudovector(c.alpha[j]) * (volume * w))?;
/// assert_eq!(omega.len(), 500);
/// # Ok::<(), vortex_fmm::FmmError>(())
/// ```
pub fn pair_sum_weighted<T, W, F>(
    targets: &[Vec3],
    sources: &[Vec3],
    images: &Images,
    cutoff: f64,
    par: Par,
    weight: &W,
    f: F,
) -> Result<Vec<T>, FmmError>
where
    T: Default + Clone + AddAssign + Send,
    W: PairWeight + ?Sized,
    F: Fn(usize, usize, &Transform, Vec3, f64, f64) -> T + Sync,
{
    pair_sum_search(targets, sources, images, 0, cutoff, par, Some(weight), f)
}

/// The search behind [`pair_sum`] and [`pair_sum_weighted`], over the images from `first_image` on
/// (0: all of them; 1: all but the identity).
#[allow(clippy::too_many_arguments)]
fn pair_sum_search<T, W, F>(
    targets: &[Vec3],
    sources: &[Vec3],
    images: &Images,
    first_image: usize,
    cutoff: f64,
    par: Par,
    weight: Option<&W>,
    f: F,
) -> Result<Vec<T>, FmmError>
where
    T: Default + Clone + AddAssign + Send,
    W: PairWeight + ?Sized,
    F: Fn(usize, usize, &Transform, Vec3, f64, f64) -> T + Sync,
{
    check_vectors(targets, Quantity::TargetPosition)?;
    check_vectors(sources, Quantity::SourcePosition)?;
    images.validate()?;
    let cutoff2 = check_cutoff(cutoff)?;
    let target_box = bounding_box(targets);
    let copies = Copies::near(&target_box, sources, images, first_image, cutoff, cutoff2);
    if targets.is_empty() || copies.positions.is_empty() {
        return Ok(vec![T::default(); targets.len()]);
    }
    let mut grid_box = target_box;
    copies.positions.iter().for_each(|y| grid_box.grow((*y).into()));
    let grid = Grid::new(&grid_box, cutoff);
    let target_cells = CellList::new(targets, &grid, par);
    let source_cells = CellList::new(&copies.positions, &grid, par);
    let copies = copies.permuted(&source_cells.order);
    let search = Search {
        targets,
        target_cells: &target_cells,
        source_cells: &source_cells,
        copies: &copies,
        transforms: images.transforms(),
        reach: Reach::new(grid, cutoff, cutoff2),
    };
    let mut sorted = vec![T::default(); targets.len()];
    let chunks = split_by_cells(&mut sorted, &target_cells.start);
    let sum_cell = |(cell, out): (usize, &mut [T])| search.sum_cell(cell, out, weight, &f);
    match par {
        Par::Seq => chunks.into_iter().enumerate().for_each(sum_cell),
        Par::Rayon => chunks.into_par_iter().enumerate().for_each(sum_cell),
    }
    Ok(scatter(sorted, &target_cells.order))
}

/// The one-sided sums of [`pair_sum`], target cell by target cell.
struct Search<'a> {
    targets: &'a [Vec3],
    target_cells: &'a CellList,
    source_cells: &'a CellList,
    /// The source copies in the order of `source_cells`.
    copies: &'a Copies,
    transforms: &'a [Transform],
    reach: Reach,
}

impl Search<'_> {
    /// Writes the sums of the targets of `cell` (in cell order) into `out`: for each target, the
    /// copies that pass the cutoff test in the z windows of the nine rows around it, in row order.
    fn sum_cell<T, W, F>(&self, cell: usize, out: &mut [T], weight: Option<&W>, f: &F)
    where
        T: AddAssign,
        W: PairWeight + ?Sized,
        F: Fn(usize, usize, &Transform, Vec3, f64, f64) -> T,
    {
        let key = self.target_cells.keys[cell];
        let runs = self.source_cells.neighbourhood(key);
        let ys = &self.copies.positions;
        let mut found = Vec::new();
        let mut batch = Batch::default();
        let targets = &self.target_cells.order[self.target_cells.entries(cell..cell + 1)];
        for (slot, &i_target) in out.iter_mut().zip(targets) {
            let x = self.targets[i_target];
            let u = self.reach.grid.coords(&x);
            found.clear();
            for (row, run) in ROWS.iter().zip(&runs) {
                if let Some(w) = self.reach.half_width(&u, &key, *row) {
                    collect_within(
                        ys,
                        z_window(ys, run.clone(), x.z, w),
                        &x,
                        self.reach.cutoff2,
                        &mut found,
                    );
                }
            }
            batch.for_each_pair(ys, &found, &x, weight, |k, d, r2, w| {
                let e = found[k];
                let t = &self.transforms[self.copies.image[e]];
                *slot += f(i_target, self.copies.source[e], t, d, r2, w);
            });
        }
    }
}

/// The points one point found within the cutoff, with their pairs' r² and weights.
#[derive(Default)]
struct Found {
    idx: Vec<usize>,
    batch: Batch,
}

/// The separations, squared distances and weights of the pairs of one point with the points it
/// found, for a weighted sum.
#[derive(Default)]
struct Batch {
    d: Vec<Vec3>,
    r2: Vec<f64>,
    w: Vec<f64>,
}

impl Batch {
    /// Calls `g(k, d, r², w)` for the pair of `x` with each `points[found[k]]`, in order, with
    /// d = x − y and r² = |d|² (the value the cutoff test compared). With a weight, the pairs' w(r²)
    /// come from one call of [`PairWeight::weights`]; without one, w = 1 and nothing is stored.
    #[inline(always)]
    fn for_each_pair<W: PairWeight + ?Sized>(
        &mut self,
        points: &[Vec3],
        found: &[usize],
        x: &Vec3,
        weight: Option<&W>,
        mut g: impl FnMut(usize, Vec3, f64, f64),
    ) {
        let Some(weight) = weight else {
            for (k, &e) in found.iter().enumerate() {
                let d = x - points[e];
                g(k, d, d.norm_squared(), 1.0);
            }
            return;
        };
        self.d.clear();
        self.d.extend(found.iter().map(|&e| x - points[e]));
        self.r2.clear();
        self.r2.extend(self.d.iter().map(|d| d.norm_squared()));
        self.w.resize(found.len(), 0.0);
        weight.weights(&self.r2, &mut self.w);
        for (k, (d, (&r2, &w))) in self.d.iter().zip(self.r2.iter().zip(&self.w)).enumerate() {
            g(k, *d, r2, w);
        }
    }
}

/// Evaluates `f` once on every unordered pair i < j of `positions` closer than `cutoff`, adds the
/// value to `out[i]` and adds it to (Symmetric) or subtracts it from (Antisymmetric) `out[j]`.
///
/// With v = f(i, j, d, r²), d = x_i − x_j, r² = |d|² < cutoff²: `out[i] += v` and `out[j] ±= v`.
/// In the antisymmetric case every pair adds +v and −v, so Σ_i `out[i]` vanishes to round-off
/// (about n ε max|v| for n terms), which a one-sided [`pair_sum`] only does to truncation error.
/// Half the pair evaluations of [`pair_sum`]; there is no self pair (i < j).
///
/// There are no images here: the exchange of i with an image T(x_j) is not the negative of j's
/// exchange with the inverse image T⁻¹(x_i) (that is the first one transformed by T⁻¹, with its
/// pseudovectors rotated), so the per-pair bookkeeping that gives conservation does not carry over.
/// With images, [`pair_exchange_with_images_weighted`] exchanges the pairs within the set and adds
/// the image pairs one-sided.
///
/// # Parallelism
/// Cells are processed in 27 colour classes (cell coordinates mod 3): two cells of one class are at
/// least three cells apart, so the cells they write (themselves and their neighbours) are disjoint,
/// each particle is written by one task per class, and every sum is accumulated in the same order
/// for [`Par::Seq`] and [`Par::Rayon`] (bitwise identical results).
///
/// # Errors
/// [`FmmError::NonFinite`] ([`Quantity::SourcePosition`]) for a NaN or infinite position;
/// [`FmmError::InvalidCutoff`] as for [`pair_sum`].
///
/// # Example
/// ```
/// use vortex_fmm::pairs::{Symmetry, pair_exchange};
/// use vortex_fmm::{Par, Vec3};
///
/// let x = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.5, 0.0, 0.0), Vec3::new(3.0, 0.0, 0.0)];
/// let a = [1.0, 4.0, 9.0];
/// // Exchange toward the mean of each pair within distance 1: a_j − a_i flows to i.
/// let da = pair_exchange(&x, 1.0, Symmetry::Antisymmetric, Par::Seq, |i, j, _d, _r2| a[j] - a[i])?;
/// assert_eq!(da, vec![3.0, -3.0, 0.0]);
/// # Ok::<(), vortex_fmm::FmmError>(())
/// ```
pub fn pair_exchange<T, F>(
    positions: &[Vec3],
    cutoff: f64,
    symmetry: Symmetry,
    par: Par,
    f: F,
) -> Result<Vec<T>, FmmError>
where
    T: Default + Clone + AddAssign + SubAssign + Send,
    F: Fn(usize, usize, Vec3, f64) -> T + Sync,
{
    pair_exchange_search(
        positions,
        cutoff,
        symmetry,
        par,
        None::<&Unweighted>,
        |i, j, d, r2, _w| f(i, j, d, r2),
    )
}

/// [`pair_exchange`] with a radial weight: v = f(i, j, d, r², w(r²)), the weights of each
/// point's partners evaluated together by `weight` (see the [module docs](self)).
///
/// # Errors
/// As [`pair_exchange`].
///
/// # Example
/// ```
/// use vortex_fmm::pairs::{GaussianWeight, Symmetry, pair_exchange_weighted};
/// use vortex_fmm::{Par, Vec3};
///
/// let x = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.5, 0.0, 0.0), Vec3::new(3.0, 0.0, 0.0)];
/// let a = [1.0, 4.0, 9.0];
/// let w = GaussianWeight::new(0.5, 1.0)?;
/// let da = pair_exchange_weighted(&x, 1.0, Symmetry::Antisymmetric, Par::Seq, &w, |i, j, _d, _r2, w| {
///     (a[j] - a[i]) * w
/// })?;
/// let e = (-0.5f64).exp(); // w at r = 0.5 = σ
/// assert!((da[0] - 3.0 * e).abs() < 1e-15 && (da[1] + 3.0 * e).abs() < 1e-15 && da[2] == 0.0);
/// # Ok::<(), vortex_fmm::FmmError>(())
/// ```
pub fn pair_exchange_weighted<T, W, F>(
    positions: &[Vec3],
    cutoff: f64,
    symmetry: Symmetry,
    par: Par,
    weight: &W,
    f: F,
) -> Result<Vec<T>, FmmError>
where
    T: Default + Clone + AddAssign + SubAssign + Send,
    W: PairWeight + ?Sized,
    F: Fn(usize, usize, Vec3, f64, f64) -> T + Sync,
{
    pair_exchange_search(positions, cutoff, symmetry, par, Some(weight), f)
}

/// [`pair_exchange_weighted`] for particles with image copies: the pairs within `positions` by the
/// exchange (each pair evaluated once, deposited on both particles), plus the pairs of each particle
/// with the copies T(x_j) of the other images, one-sided as in [`pair_sum_weighted`]:
///
/// `out[i] = Σ_{j≠i} ±f(i, j, None, d, r², w) + Σ_{T≠I} Σ_j f(i, j, Some(T), x_i − T(x_j), r², w)`,
/// the sign of the first sum from `symmetry` for the pairs where i is the second particle (and
/// f(i, i, None, …) is not evaluated). `None` stands for the identity, so that the pairs within the
/// set skip the transform of the source's quantities (the two calls of f are compiled apart, and
/// the test on the option vanishes from both).
///
/// This is the one-sided `pair_sum_weighted(positions, positions, images, …)` (with the identity
/// for `None`) computed with half the within-set pair evaluations, when f(j, i, None, …) =
/// ±f(i, j, None, …) (the PSE and Cottet's subgrid term are antisymmetric there) and f vanishes on
/// a zero-distance self pair.
/// Σ_i out\[i\] then loses the within-set part to round-off, as in [`pair_exchange`]; the image
/// part is what the one-sided sum gives. With no images (or only the identity) it is
/// [`pair_exchange_weighted`] exactly. Bitwise identical for [`Par::Seq`] and [`Par::Rayon`] at any
/// thread count.
///
/// # Errors
/// As [`pair_exchange`].
pub fn pair_exchange_with_images_weighted<T, W, F>(
    positions: &[Vec3],
    images: &Images,
    cutoff: f64,
    symmetry: Symmetry,
    par: Par,
    weight: &W,
    f: F,
) -> Result<Vec<T>, FmmError>
where
    T: Default + Clone + AddAssign + SubAssign + Send,
    W: PairWeight + ?Sized,
    F: Fn(usize, usize, Option<&Transform>, Vec3, f64, f64) -> T + Sync,
{
    let mut out = pair_exchange_search(positions, cutoff, symmetry, par, Some(weight), |i, j, d, r2, w| {
        f(i, j, None, d, r2, w)
    })?;
    if images.len() > 1 {
        let copy = |i, j, t: &Transform, d, r2, w| f(i, j, Some(t), d, r2, w);
        let copies = pair_sum_search(positions, positions, images, 1, cutoff, par, Some(weight), copy)?;
        for (o, c) in out.iter_mut().zip(copies) {
            *o += c;
        }
    }
    Ok(out)
}

/// The search behind [`pair_exchange`] and [`pair_exchange_weighted`].
fn pair_exchange_search<T, W, F>(
    positions: &[Vec3],
    cutoff: f64,
    symmetry: Symmetry,
    par: Par,
    weight: Option<&W>,
    f: F,
) -> Result<Vec<T>, FmmError>
where
    T: Default + Clone + AddAssign + SubAssign + Send,
    W: PairWeight + ?Sized,
    F: Fn(usize, usize, Vec3, f64, f64) -> T + Sync,
{
    check_vectors(positions, Quantity::SourcePosition)?;
    let cutoff2 = check_cutoff(cutoff)?;
    if positions.len() < 2 {
        return Ok(vec![T::default(); positions.len()]);
    }
    let grid = Grid::new(&bounding_box(positions), cutoff);
    let cells = CellList::new(positions, &grid, par);
    let exchange = Exchange {
        sorted: cells.order.iter().map(|&i| positions[i]).collect(),
        cells: &cells,
        reach: Reach::new(grid, cutoff, cutoff2),
        symmetry,
        weight,
        f: &f,
    };
    let mut sorted = vec![T::default(); positions.len()];
    {
        let slots: Vec<Mutex<&mut [T]>> = split_by_cells(&mut sorted, &cells.start)
            .into_iter()
            .map(Mutex::new)
            .collect();
        for class in colour_classes(&cells.keys) {
            let work = |&cell: &usize| exchange.cell(cell, &slots);
            match par {
                Par::Seq => class.iter().for_each(work),
                Par::Rayon => class.par_iter().for_each(work),
            }
        }
    }
    Ok(scatter(sorted, &cells.order))
}

/// The pair exchange of one cell with itself and its 13 neighbours of larger key (each pair of
/// cells once).
struct Exchange<'a, W: ?Sized, F> {
    cells: &'a CellList,
    /// The positions in cell order (`sorted[e] = positions[cells.order[e]]`).
    sorted: Vec<Vec3>,
    reach: Reach,
    symmetry: Symmetry,
    weight: Option<&'a W>,
    f: &'a F,
}

impl<W: PairWeight + ?Sized, F> Exchange<'_, W, F> {
    /// The pairs within `cell` and between it and its upper neighbours.
    fn cell<T>(&self, cell: usize, slots: &[Mutex<&mut [T]>])
    where
        T: Clone + AddAssign + SubAssign,
        F: Fn(usize, usize, Vec3, f64, f64) -> T,
    {
        // Locks are taken in ascending cell order (own cell, then larger keys), and the colouring
        // keeps tasks of one class apart, so they never wait.
        let mut own = slots[cell].lock().unwrap_or_else(PoisonError::into_inner);
        let mut found = Found::default();
        self.within(cell, &mut own, &mut found);
        for other in self.cells.upper_neighbours(self.cells.keys[cell]).into_iter().flatten() {
            let mut theirs = slots[other].lock().unwrap_or_else(PoisonError::into_inner);
            self.between(cell, other, &mut own, &mut theirs, &mut found);
        }
    }

    /// The pairs a < b of one cell: sorted by z, the partners of a follow it up to the z reach.
    fn within<T>(&self, cell: usize, out: &mut [T], found: &mut Found)
    where
        T: Clone + AddAssign + SubAssign,
        F: Fn(usize, usize, Vec3, f64, f64) -> T,
    {
        let entries = self.cells.entries(cell..cell + 1);
        let ids = &self.cells.order[entries.clone()];
        let x = &self.sorted[entries];
        for a in 0..ids.len() {
            let (head, tail) = out.split_at_mut(a + 1);
            found.idx.clear();
            let window = z_window(x, a + 1..ids.len(), x[a].z, self.reach.full_width());
            collect_within(x, window, &x[a], self.reach.cutoff2, &mut found.idx);
            let Found { idx, batch } = found;
            batch.for_each_pair(x, idx, &x[a], self.weight, |k, d, r2, w| {
                let b = idx[k];
                self.pair((ids[a], ids[b]), (d, r2, w), &mut head[a], &mut tail[b - a - 1]);
            });
        }
    }

    /// The pairs of a point of `cell` and one of `other` (a neighbour with a larger key).
    fn between<T>(&self, cell: usize, other: usize, own: &mut [T], theirs: &mut [T], found: &mut Found)
    where
        T: Clone + AddAssign + SubAssign,
        F: Fn(usize, usize, Vec3, f64, f64) -> T,
    {
        let (key, their_key) = (self.cells.keys[cell], self.cells.keys[other]);
        let row = [their_key[0] - key[0], their_key[1] - key[1]];
        let own_entries = self.cells.entries(cell..cell + 1);
        let their_entries = self.cells.entries(other..other + 1);
        let their_ids = &self.cells.order[their_entries.clone()];
        let their_x = &self.sorted[their_entries];
        for ((slot_a, &i_a), x_a) in own
            .iter_mut()
            .zip(&self.cells.order[own_entries.clone()])
            .zip(&self.sorted[own_entries])
        {
            let Some(w) = self.reach.half_width(&self.reach.grid.coords(x_a), &key, row) else {
                continue;
            };
            found.idx.clear();
            collect_within(
                their_x,
                z_window(their_x, 0..their_x.len(), x_a.z, w),
                x_a,
                self.reach.cutoff2,
                &mut found.idx,
            );
            let Found { idx, batch } = found;
            batch.for_each_pair(their_x, idx, x_a, self.weight, |k, d, r2, w| {
                let b = idx[k];
                self.pair((i_a, their_ids[b]), (d, r2, w), slot_a, &mut theirs[b]);
            });
        }
    }

    /// One pair a, b (caller indices) that passed the cutoff test, with d = x_a − x_b from the
    /// cell-ordered copy of the positions (the caller's values, so the caller's d), its r² and its
    /// weight. The pair function sees i < j and d = x_i − x_j (−d when b < a: exact, and with
    /// the same r²).
    #[inline]
    fn pair<T>(&self, (i_a, i_b): (usize, usize), (d, r2, w): (Vec3, f64, f64), slot_a: &mut T, slot_b: &mut T)
    where
        T: Clone + AddAssign + SubAssign,
        F: Fn(usize, usize, Vec3, f64, f64) -> T,
    {
        let (i, j, d, slot_i, slot_j) = if i_a < i_b {
            (i_a, i_b, d, slot_a, slot_b)
        } else {
            (i_b, i_a, -d, slot_b, slot_a)
        };
        let v = (self.f)(i, j, d, r2, w);
        match self.symmetry {
            Symmetry::Symmetric => *slot_j += v.clone(),
            Symmetry::Antisymmetric => *slot_j -= v.clone(),
        }
        *slot_i += v;
    }
}

/// Checks the cutoff and returns c².
fn check_cutoff(cutoff: f64) -> Result<f64, FmmError> {
    let cutoff2 = cutoff * cutoff;
    // c² must be normal: a subnormal or zero c² would drop coincident pairs, an infinite one is
    // no cutoff at all.
    if !(cutoff > 0.0 && cutoff2.is_normal()) {
        return Err(FmmError::InvalidCutoff { value: cutoff });
    }
    Ok(cutoff2)
}

fn bounding_box(points: &[Vec3]) -> Aabb {
    let mut b = Aabb::empty();
    points.iter().for_each(|x| b.grow((*x).into()));
    b
}

/// Relative margin of the cell edge over the cutoff. It must exceed the rounding error of a key,
/// at most 2⁻¹¹ of a cell with at most 2^[`MAX_CELLS_LOG2`] cells per axis, so that two points
/// closer than the cutoff never get keys two apart.
const CELL_MARGIN: f64 = 1.0 / 256.0;

/// At most 2^40 cells per axis: beyond that the cells grow past the cutoff (a bounding box more
/// than 1e12 cutoffs across), which keeps the key rounding small and the keys far from i64 limits.
const MAX_CELLS_LOG2: i32 = 40;

/// Integer cell coordinates k_d = ⌊(x_d − o_d)/s⌋, evaluated as (x_d/2 − o_d/2)/(s/2) so that no
/// intermediate overflows even for a box as wide as the f64 range.
#[derive(Clone, Copy, Debug)]
struct Grid {
    half_origin: [f64; 3],
    half_cell: f64,
}

impl Grid {
    fn new(bbox: &Aabb, cutoff: f64) -> Self {
        let half_origin = bbox.min.map(|m| 0.5 * m);
        let half_extent = (0..3).map(|d| 0.5 * bbox.max[d] - half_origin[d]).fold(0.0, f64::max);
        let cell = (cutoff * (1.0 + CELL_MARGIN)).max(half_extent * 2f64.powi(1 - MAX_CELLS_LOG2));
        Self {
            half_origin,
            half_cell: 0.5 * cell,
        }
    }

    /// Continuous cell coordinates u = (x − o)/s, to within 2⁻¹² (the key is ⌊u⌋).
    fn coords(&self, x: &Vec3) -> [f64; 3] {
        std::array::from_fn(|d| (0.5 * x[d] - self.half_origin[d]) / self.half_cell)
    }

    fn key(&self, x: &Vec3) -> [i64; 3] {
        self.coords(x).map(|u| u.floor() as i64)
    }

    /// The cell edge s (lengths are cell coordinates times s, exactly).
    fn edge(&self) -> f64 {
        2.0 * self.half_cell
    }
}

/// Safety allowance on the distance from a point to a neighbour cell, in cells: more than the
/// 2 × 2⁻¹² rounding of two cell coordinates, so a bound from it never drops a pair.
const KEY_SLACK: f64 = 1.0 / 512.0;

/// Relative allowance on a z window, far above the rounding of its square root (√ε relative for
/// the worst cancellation in c² − g²): the window only ever keeps a pair that fails the cutoff test.
const WINDOW_SLACK: f64 = 1.0 / 4096.0;

/// The (d0, d1) offsets of the nine rows of three cells (along the last key coordinate) around a
/// cell, in ascending key order.
const ROWS: [[i64; 2]; 9] = [
    [-1, -1],
    [-1, 0],
    [-1, 1],
    [0, -1],
    [0, 0],
    [0, 1],
    [1, -1],
    [1, 0],
    [1, 1],
];

/// How far the cutoff ball around a point reaches into the rows of neighbouring cells.
#[derive(Clone, Copy, Debug)]
struct Reach {
    grid: Grid,
    cutoff: f64,
    cutoff2: f64,
}

impl Reach {
    fn new(grid: Grid, cutoff: f64, cutoff2: f64) -> Self {
        Self { grid, cutoff, cutoff2 }
    }

    /// The half-width in z of the part of the cutoff ball around a point at cell coordinates `u`
    /// (in the cell `key`) that meets the row of cells `row` = (d0, d1), or `None` when the ball
    /// misses the row: with g the point's distance to the row across the first two axes,
    /// w = √(c² − g²) plus allowances. Every point of the row that passes the cutoff test lies in
    /// |x_z − y_z| < w.
    fn half_width(&self, u: &[f64; 3], key: &[i64; 3], row: [i64; 2]) -> Option<f64> {
        let gap = |d: usize| {
            let cells = match row[d] {
                0 => 0.0,
                -1 => u[d] - key[d] as f64,
                _ => key[d] as f64 + 1.0 - u[d],
            };
            (cells - KEY_SLACK).max(0.0) * self.grid.edge()
        };
        let g2 = gap(0).powi(2) + gap(1).powi(2);
        (g2 < self.cutoff2).then(|| (self.cutoff2 - g2).sqrt() + self.cutoff * WINDOW_SLACK)
    }

    /// The half-width for g = 0 (a point's own row).
    fn full_width(&self) -> f64 {
        self.cutoff * (1.0 + WINDOW_SLACK)
    }
}

/// The entries of `run` (a range of `points` sorted by z) with |z − y_z| < w, as evaluated in the
/// pair's own difference x_z − y_z.
fn z_window(points: &[Vec3], run: Range<usize>, z: f64, w: f64) -> Range<usize> {
    let ys = &points[run.clone()];
    let lo = ys.partition_point(|y| z - y.z >= w);
    let hi = ys.partition_point(|y| y.z - z < w);
    run.start + lo..run.start + hi.max(lo)
}

/// Points binned into cells: `order` lists point indices cell by cell, cells ascending by key
/// (lexicographic), points ascending by z within a cell; cell c holds `order[start[c]..start[c + 1]]`.
#[derive(Debug)]
struct CellList {
    keys: Vec<[i64; 3]>,
    start: Vec<usize>,
    order: Vec<usize>,
}

impl CellList {
    fn new(points: &[Vec3], grid: &Grid, par: Par) -> Self {
        let mut keyed: Vec<([i64; 3], f64, usize)> =
            points.iter().enumerate().map(|(i, x)| (grid.key(x), x.z, i)).collect();
        // By key, then z (so that a row of cells is sorted by z: the key is monotone in z), then
        // index. The triples are distinct, so the unstable sorts give one order.
        let order = |a: &([i64; 3], f64, usize), b: &([i64; 3], f64, usize)| {
            a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2))
        };
        match par {
            Par::Seq => keyed.sort_unstable_by(order),
            Par::Rayon => keyed.par_sort_unstable_by(order),
        }
        let mut keys = Vec::new();
        let mut start = Vec::new();
        for (at, (key, _, _)) in keyed.iter().enumerate() {
            if keys.last() != Some(key) {
                keys.push(*key);
                start.push(at);
            }
        }
        start.push(keyed.len());
        let order = keyed.into_iter().map(|(_, _, i)| i).collect();
        Self { keys, start, order }
    }

    /// The cells with keys in `lo..=hi` (lexicographic), as a range of cell indices.
    fn cells_between(&self, lo: [i64; 3], hi: [i64; 3]) -> Range<usize> {
        self.keys.partition_point(|k| *k < lo)..self.keys.partition_point(|k| *k <= hi)
    }

    /// The positions in `order` of the points of a range of cells.
    fn entries(&self, cells: Range<usize>) -> Range<usize> {
        self.start[cells.start]..self.start[cells.end]
    }

    /// The points of the 27 cells around `key` (occupied or not), as nine runs of three
    /// consecutive keys, each a range in `order`.
    fn neighbourhood(&self, key: [i64; 3]) -> [Range<usize>; 9] {
        ROWS.map(|[d0, d1]| {
            let row = [key[0] + d0, key[1] + d1];
            self.entries(self.cells_between([row[0], row[1], key[2] - 1], [row[0], row[1], key[2] + 1]))
        })
    }

    /// The neighbour cells of `key` with larger keys (13 of the 26), as five ranges of cell indices.
    fn upper_neighbours(&self, key: [i64; 3]) -> [Range<usize>; 5] {
        let [k0, k1, k2] = key;
        let row = |a: i64, b: i64| self.cells_between([a, b, k2 - 1], [a, b, k2 + 1]);
        [
            self.cells_between([k0, k1, k2 + 1], [k0, k1, k2 + 1]),
            row(k0, k1 + 1),
            row(k0 + 1, k1 - 1),
            row(k0 + 1, k1),
            row(k0 + 1, k1 + 1),
        ]
    }
}

/// The cells split into 27 classes by their coordinates mod 3 (each class ascending).
fn colour_classes(keys: &[[i64; 3]]) -> Vec<Vec<usize>> {
    let mut classes = vec![Vec::new(); 27];
    for (cell, key) in keys.iter().enumerate() {
        let colour = key.iter().fold(0, |c, k| 3 * c + k.rem_euclid(3) as usize);
        classes[colour].push(cell);
    }
    classes
}

/// The source copies that may lie within the cutoff of a target: position, source index, image
/// index, in (image, source) order.
#[derive(Debug, Default)]
struct Copies {
    positions: Vec<Vec3>,
    source: Vec<usize>,
    image: Vec<usize>,
}

impl Copies {
    /// The copies of images whose transformed source box is within `cutoff` of `target_box`, and
    /// of those the copied points within `cutoff` of `target_box` on every axis.
    /// Images before `first` (the identity when 1) are not copied.
    fn near(target_box: &Aabb, sources: &[Vec3], images: &Images, first: usize, cutoff: f64, cutoff2: f64) -> Self {
        let mut out = Self::default();
        if target_box.is_empty() || sources.is_empty() {
            return out;
        }
        let source_box = bounding_box(sources);
        for (k, t) in images.transforms().iter().enumerate().skip(first) {
            if !image_may_reach(t, &source_box, target_box, cutoff) {
                continue;
            }
            for (j, x) in sources.iter().enumerate() {
                let y = t.point(*x);
                // If fl(gap)² ≥ c² on one axis then, rounding being monotone, every target's
                // fl(|d|²) ≥ c² too: the test drops no pair the brute-force comparison keeps. A
                // copy that overflowed (a lattice vector near f64::MAX) reaches nothing.
                let near = |d: usize| axis_gap(y[d], target_box.min[d], target_box.max[d]).powi(2) < cutoff2;
                if y.iter().all(|v| v.is_finite()) && (0..3).all(near) {
                    out.positions.push(y);
                    out.source.push(j);
                    out.image.push(k);
                }
            }
        }
        out
    }

    fn permuted(self, order: &[usize]) -> Self {
        Self {
            positions: order.iter().map(|&e| self.positions[e]).collect(),
            source: order.iter().map(|&e| self.source[e]).collect(),
            image: order.iter().map(|&e| self.image[e]).collect(),
        }
    }
}

/// Relative allowance for the rounding of T(x) against the transformed corners (a few ε in exact
/// terms; 1e-12 is generous and still prunes everything that is not within the cutoff).
const IMAGE_BOX_SLACK: f64 = 1e-12;

/// Whether image `t` of `source_box` comes within `cutoff` of `target_box` (Euclidean box distance,
/// with margins that only ever keep an image that could be dropped).
fn image_may_reach(t: &Transform, source_box: &Aabb, target_box: &Aabb, cutoff: f64) -> bool {
    let mut image_box = Aabb::empty();
    let mut scale = t.translation.amax();
    for corner in 0..8 {
        let c = Vec3::from_fn(|d, _| match (corner >> d) & 1 {
            0 => source_box.min[d],
            _ => source_box.max[d],
        });
        scale = scale.max(3.0 * c.amax());
        image_box.grow(t.point(c).into());
    }
    let slack = IMAGE_BOX_SLACK * scale;
    let dist2: f64 = (0..3)
        .map(|d| {
            let gap = (target_box.min[d] - image_box.max[d]).max(image_box.min[d] - target_box.max[d]);
            (gap - slack).max(0.0).powi(2)
        })
        .sum();
    dist2 < (cutoff * (1.0 + CELL_MARGIN)).powi(2)
}

/// The distance from `y` to the interval `[lo, hi]`.
fn axis_gap(y: f64, lo: f64, hi: f64) -> f64 {
    (lo - y).max(y - hi).max(0.0)
}

/// Appends to `found`, in ascending order, the indices in `window` of the points with
/// |x − y|² < c². The test outcome moves a cursor instead of a branch: a third or so of the
/// candidates pass, in no predictable pattern, and the mispredicted branches cost more than the
/// distance test itself.
fn collect_within(points: &[Vec3], window: Range<usize>, x: &Vec3, cutoff2: f64, found: &mut Vec<usize>) {
    let mut n = found.len();
    found.resize(n + window.len(), 0);
    for (e, y) in window.clone().zip(&points[window]) {
        found[n] = e;
        n += usize::from((x - y).norm_squared() < cutoff2);
    }
    found.truncate(n);
}

/// Cuts `values` into one chunk per cell of a [`CellList`] with these `start` offsets.
fn split_by_cells<'a, T>(mut rest: &'a mut [T], start: &[usize]) -> Vec<&'a mut [T]> {
    start
        .windows(2)
        .map(|w| {
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(w[1] - w[0]);
            rest = tail;
            head
        })
        .collect()
}

/// Returns the values in caller order: `sorted[r]` belongs to point `order[r]`.
fn scatter<T: Default + Clone>(sorted: Vec<T>, order: &[usize]) -> Vec<T> {
    let mut out = vec![T::default(); sorted.len()];
    for (v, &i) in sorted.into_iter().zip(order) {
        out[i] = v;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::SplitMix64;

    /// Points closer than the cutoff get keys at most one apart on each axis, even with the
    /// largest coordinates relative to the cell that the grid allows (2^40 cells per axis).
    #[test]
    fn close_points_get_adjacent_keys() {
        let mut rng = SplitMix64::new(3);
        for &(offset, extent, cutoff) in &[
            (0.0, 1.0, 0.1),
            (1e8, 1e8, 1e-3),
            (-1e15, 3e15, 1e-3),
            (1e300, 1e300, 1.0),
        ] {
            let bbox = Aabb {
                min: [offset; 3],
                max: [offset + extent; 3],
            };
            let grid = Grid::new(&bbox, cutoff);
            for _ in 0..10_000 {
                let x = Vec3::from_fn(|_, _| offset + extent * rng.uniform());
                let step = Vec3::from_fn(|_, _| rng.range(-1.0, 1.0)).normalize() * (cutoff * rng.uniform());
                let y = x + step;
                if (x - y).norm_squared() >= cutoff * cutoff {
                    continue;
                }
                let (kx, ky) = (grid.key(&x), grid.key(&y));
                assert!((0..3).all(|d| (kx[d] - ky[d]).abs() <= 1), "{x:?} {y:?} {kx:?} {ky:?}");
            }
        }
    }

    #[test]
    fn cell_list_runs_cover_the_neighbourhood() {
        let grid = Grid::new(
            &Aabb {
                min: [0.0; 3],
                max: [4.0; 3],
            },
            1.0,
        );
        // One point per unit cell of a 4×4×4 block.
        let points: Vec<Vec3> = (0..64)
            .map(|i| Vec3::new((i % 4) as f64, (i / 4 % 4) as f64, (i / 16) as f64) + Vec3::repeat(0.5))
            .collect();
        let cells = CellList::new(&points, &grid, Par::Seq);
        assert_eq!(cells.keys.len(), 64);
        let inner = cells.keys.iter().position(|k| *k == [1, 1, 1]).expect("occupied");
        let found: usize = cells
            .neighbourhood(cells.keys[inner])
            .iter()
            .map(ExactSizeIterator::len)
            .sum();
        assert_eq!(found, 27);
        let upper: usize = cells
            .upper_neighbours(cells.keys[inner])
            .iter()
            .map(ExactSizeIterator::len)
            .sum();
        assert_eq!(upper, 13);
        let corner = cells.keys.iter().position(|k| *k == [0, 0, 0]).expect("occupied");
        let found: usize = cells
            .neighbourhood(cells.keys[corner])
            .iter()
            .map(ExactSizeIterator::len)
            .sum();
        assert_eq!(found, 8);
        let classes = colour_classes(&cells.keys);
        assert_eq!(classes.iter().map(Vec::len).sum::<usize>(), 64);
        assert!(classes.iter().all(|c| !c.is_empty()));
    }

    #[test]
    fn far_images_are_pruned() {
        let sources = [Vec3::zeros(), Vec3::new(1.0, 1.0, 1.0)];
        let target_box = bounding_box(&sources);
        let lattice = Images::lattice(&[Vec3::new(1.5, 0.0, 0.0)], &[3]).expect("valid");
        let copies = Copies::near(&target_box, &sources, &lattice, 0, 0.6, 0.36);
        // Copies at x-shifts 0 and ±1.5 (transforms 0, 3 and 4: the lattice lists n = −3..3 after
        // the identity) reach the box [0, 1]³ within 0.6; ±3 and ±4.5 do not.
        let mut kept: Vec<usize> = copies.image.clone();
        kept.dedup();
        assert_eq!(kept, vec![0, 3, 4]);
        // Of the ±1.5 copies only the point nearer the box (gap 0.5, not 1.5) is kept.
        assert_eq!(copies.positions.len(), 4);
        let shifted = Transform::translation(Vec3::new(3.0, 0.0, 0.0));
        assert!(!image_may_reach(&shifted, &target_box, &target_box, 0.6));
        assert!(image_may_reach(&shifted, &target_box, &target_box, 2.1));
    }

    #[test]
    fn cutoff_check() {
        assert!(check_cutoff(1.0).is_ok());
        assert!(check_cutoff(1e-150).is_ok());
        assert!(check_cutoff(1e150).is_ok());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-160, 1e160] {
            assert!(
                matches!(check_cutoff(bad), Err(FmmError::InvalidCutoff { .. })),
                "{bad}"
            );
        }
    }
}

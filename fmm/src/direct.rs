//! Direct O(N·M) summation for any kernel: the oracle of every accuracy test and the P2P (near-field)
//! engine of the FMM.
//!
//! With r = x − y_p and D_n = D_n(|r|) from [`Kernel::pair_factors`], one target accumulates
//! (see `kernel` module doc for the derivation)
//!   u_i  += D_1 (r × α)_i − s D_1 r_i + D_2 (m·r) r_i + D_1 m_i,
//!   ∂_j u_i += D_2 r_j (r × α)_i + D_1 ε_ijl α_l − s (D_2 r_i r_j + D_1 δ_ij)
//!            + D_3 (m·r) r_i r_j + D_2 (m_j r_i + m_i r_j + (m·r) δ_ij).
//!
//! Layout: sources in structure-of-arrays form ([`SourceSoa`]); the pair loop runs over
//! [`LANES`] sources at a time into per-lane accumulators, so that it vectorises without
//! reassociating floating-point sums; lanes are summed in a fixed order at the end, making results
//! independent of the thread count.

use rayon::prelude::{IndexedParallelIterator, IntoParallelRefMutIterator, ParallelIterator};

use crate::error::FmmError;
use crate::geom::{Mat3, Vec3};
use crate::images::{ImageSources, Images, check_replicated};
use crate::kernel::{Kernel, Output, PairFactors, Singular, switch_r2};
use crate::params::{MAX_DEPTH, Par};
use crate::sources::{Field, Sources, Targets};
use crate::tree::{Octree, TreeLimits};

/// Sources processed together by the vectorised pair loop.
pub const LANES: usize = 8;

/// Source particles in structure-of-arrays form. Absent strength kinds have empty vectors.
#[derive(Clone, Debug, Default)]
pub struct SourceSoa {
    /// Coordinates.
    pub pos: [Vec<f64>; 3],
    /// Vortex strength components (empty when absent).
    pub alpha: [Vec<f64>; 3],
    /// Scalar source strengths (empty when absent).
    pub source: Vec<f64>,
    /// Dipole moment components (empty when absent).
    pub dipole: [Vec<f64>; 3],
    /// Inverse per-particle core sizes 1/σ_p (empty when every particle has the kernel's core).
    pub inv_core: Vec<f64>,
}

impl SourceSoa {
    /// Fills from `sources` taken in the order `perm` (tree order); `perm = None` keeps the order.
    pub fn fill(&mut self, sources: &Sources<'_>, perm: Option<&[u32]>) {
        let n = sources.len();
        let order = |i: usize| perm.map_or(i, |p| p[i] as usize);
        for d in 0..3 {
            self.pos[d].clear();
            self.pos[d].extend((0..n).map(|i| sources.positions[order(i)][d]));
            self.alpha[d].clear();
            self.dipole[d].clear();
            if let Some(a) = sources.vortex {
                self.alpha[d].extend((0..n).map(|i| a[order(i)][d]));
            }
            if let Some(m) = sources.dipole {
                self.dipole[d].extend((0..n).map(|i| m[order(i)][d]));
            }
        }
        self.source.clear();
        if let Some(s) = sources.source {
            self.source.extend((0..n).map(|i| s[order(i)]));
        }
        self.inv_core.clear();
        if let Some(sigma) = sources.core_size {
            self.inv_core.extend((0..n).map(|i| 1.0 / sigma[order(i)]));
        }
    }

    /// Overwrites with the sources of `ranges` of `src`, contiguous and padded with zero-strength
    /// sources (placed on the last copied one) to a multiple of [`LANES`], so the pair loop runs on
    /// full lane chunks only.
    pub fn gather_padded(&mut self, src: &SourceSoa, ranges: &[std::ops::Range<usize>]) {
        let n: usize = ranges.iter().map(|r| r.len()).sum();
        let padded = n.div_ceil(LANES) * LANES;
        let copy = |dst: &mut Vec<f64>, from: &[f64], pad_with_last: bool| {
            dst.clear();
            if from.is_empty() {
                return;
            }
            for r in ranges {
                dst.extend_from_slice(&from[r.clone()]);
            }
            let fill = if pad_with_last {
                dst.last().copied().unwrap_or(0.0)
            } else {
                0.0
            };
            dst.resize(padded, fill);
        };
        for d in 0..3 {
            copy(&mut self.pos[d], &src.pos[d], true);
            copy(&mut self.alpha[d], &src.alpha[d], false);
            copy(&mut self.dipole[d], &src.dipole[d], false);
        }
        copy(&mut self.source, &src.source, false);
        copy(&mut self.inv_core, &src.inv_core, true);
    }

    /// Number of sources.
    pub fn len(&self) -> usize {
        self.pos[0].len()
    }

    /// Whether there are no sources.
    pub fn is_empty(&self) -> bool {
        self.pos[0].is_empty()
    }
}

/// Velocity and gradient accumulated at one target.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PointField {
    /// Velocity.
    pub u: [f64; 3],
    /// Gradient, row-major: g\[3 i + j\] = ∂u_i/∂x_j.
    pub g: [f64; 9],
}

impl PointField {
    /// Converts to nalgebra types.
    pub fn to_vec3(&self) -> Vec3 {
        Vec3::new(self.u[0], self.u[1], self.u[2])
    }
    /// The gradient as a matrix.
    pub fn to_mat3(&self) -> Mat3 {
        Mat3::from_row_slice(&self.g)
    }
}

/// Which strength kinds and outputs a pair loop handles (monomorphised), and from which squared
/// separation a source chunk may take the singular pair factors (`Kernel::pair_factor_lanes`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PairMode {
    pub gradient: bool,
    pub vortex: bool,
    pub source: bool,
    pub dipole: bool,
    pub singular_r2: f64,
    /// The kernel's core size σ_K when the sources carry their own (`SourceSoa::inv_core`): the
    /// pair loop then scales each pair by λ_p = σ_K/σ_p ([`Kernel::core_size`]).
    pub core: Option<f64>,
}

impl PairMode {
    /// `switch`: the singular switch distance of the evaluation for the kernel's own core size
    /// (`None`: never singular); `core`: the kernel's core size ([`Kernel::core_size`]), used
    /// when the sources carry per-particle core sizes.
    pub fn new(src: &SourceSoa, output: Output, switch: Option<f64>, core: Option<f64>) -> Self {
        Self {
            gradient: output.has_gradient(),
            vortex: !src.alpha[0].is_empty(),
            source: !src.source.is_empty(),
            dipole: !src.dipole[0].is_empty(),
            singular_r2: switch_r2(switch),
            core: core.filter(|_| !src.inv_core.is_empty()),
        }
    }
}

/// Adds the field of the sources in `ranges` (index ranges of `src`) at target `x` to `out`.
///
/// The lane accumulators run over all ranges and are reduced once, in a fixed order.
#[inline]
pub(crate) fn p2p<K: Kernel>(
    kernel: &K,
    mode: PairMode,
    src: &SourceSoa,
    ranges: &[std::ops::Range<usize>],
    x: [f64; 3],
    out: &mut PointField,
) {
    macro_rules! go {
        ($g:literal, $v:literal, $s:literal, $d:literal, $c:literal) => {
            p2p_mode::<K, $g, $v, $s, $d, $c>(kernel, mode, src, ranges, x, out)
        };
    }
    match (
        mode.gradient,
        mode.vortex,
        mode.source,
        mode.dipole,
        mode.core.is_some(),
    ) {
        (false, true, false, false, false) => go!(false, true, false, false, false),
        (true, true, false, false, false) => go!(true, true, false, false, false),
        (false, _, _, _, false) => go!(false, true, true, true, false),
        (true, _, _, _, false) => go!(true, true, true, true, false),
        (false, true, false, false, true) => go!(false, true, false, false, true),
        (true, true, false, false, true) => go!(true, true, false, false, true),
        (false, _, _, _, true) => go!(false, true, true, true, true),
        (true, _, _, _, true) => go!(true, true, true, true, true),
    }
}

/// Lane accumulators of one target.
struct Acc {
    u: [[f64; LANES]; 3],
    g: [[f64; LANES]; 9],
}

#[inline(always)]
fn p2p_mode<K: Kernel, const GRAD: bool, const VORT: bool, const SRC: bool, const DIP: bool, const CORE: bool>(
    kernel: &K,
    mode: PairMode,
    src: &SourceSoa,
    ranges: &[std::ops::Range<usize>],
    x: [f64; 3],
    out: &mut PointField,
) {
    let mut acc = Acc {
        u: [[0.0; LANES]; 3],
        g: [[0.0; LANES]; 9],
    };
    let core = mode.core.unwrap_or(1.0);
    for range in ranges {
        let (start, end) = (range.start, range.end);
        let n_full = (end - start) / LANES * LANES;
        let mut j = start;
        while j < start + n_full {
            let chunk = Chunk::<VORT, SRC, DIP>::load(src, j, LANES);
            if CORE {
                let lam = core_scales(src, j, LANES, core);
                core_pair_lanes::<K, GRAD, VORT, SRC, DIP>(kernel, mode.singular_r2, &chunk, &lam, x, &mut acc);
            } else {
                pair_lanes::<K, GRAD, VORT, SRC, DIP>(kernel, mode.singular_r2, &chunk, x, &mut acc);
            }
            j += LANES;
        }
        if j < end {
            let chunk = Chunk::<VORT, SRC, DIP>::load(src, j, end - j);
            if CORE {
                let lam = core_scales(src, j, end - j, core);
                core_pair_lanes::<K, GRAD, VORT, SRC, DIP>(kernel, mode.singular_r2, &chunk, &lam, x, &mut acc);
            } else {
                pair_lanes::<K, GRAD, VORT, SRC, DIP>(kernel, mode.singular_r2, &chunk, x, &mut acc);
            }
        }
    }
    for c in 0..3 {
        out.u[c] += acc.u[c].iter().sum::<f64>();
    }
    if GRAD {
        for c in 0..9 {
            out.g[c] += acc.g[c].iter().sum::<f64>();
        }
    }
}

/// Up to LANES sources copied into fixed-size arrays; unused lanes have zero strength.
struct Chunk<const VORT: bool, const SRC: bool, const DIP: bool> {
    y: [[f64; LANES]; 3],
    a: [[f64; LANES]; 3],
    s: [f64; LANES],
    m: [[f64; LANES]; 3],
}

/// λ_p = σ_K/σ_p of sources j..j + n (`core` = σ_K), 1 in the unused lanes.
#[inline(always)]
fn core_scales(src: &SourceSoa, j: usize, n: usize, core: f64) -> [f64; LANES] {
    let mut lam = [1.0; LANES];
    for (l, &inv) in lam[..n].iter_mut().zip(&src.inv_core[j..j + n]) {
        *l = core * inv;
    }
    lam
}

impl<const VORT: bool, const SRC: bool, const DIP: bool> Chunk<VORT, SRC, DIP> {
    #[inline(always)]
    fn load(src: &SourceSoa, j: usize, n: usize) -> Self {
        let mut c = Self {
            y: [[0.0; LANES]; 3],
            a: [[0.0; LANES]; 3],
            s: [0.0; LANES],
            m: [[0.0; LANES]; 3],
        };
        for d in 0..3 {
            // Padding lanes sit on the first source of the chunk: a finite separation, zero strength.
            c.y[d] = [src.pos[d][j]; LANES];
            c.y[d][..n].copy_from_slice(&src.pos[d][j..j + n]);
            if VORT && !src.alpha[d].is_empty() {
                c.a[d][..n].copy_from_slice(&src.alpha[d][j..j + n]);
            }
            if DIP && !src.dipole[d].is_empty() {
                c.m[d][..n].copy_from_slice(&src.dipole[d][j..j + n]);
            }
        }
        if SRC && !src.source.is_empty() {
            c.s[..n].copy_from_slice(&src.source[j..j + n]);
        }
        c
    }
}

#[inline(always)]
fn pair_lanes<K: Kernel, const GRAD: bool, const VORT: bool, const SRC: bool, const DIP: bool>(
    kernel: &K,
    singular_r2: f64,
    c: &Chunk<VORT, SRC, DIP>,
    x: [f64; 3],
    acc: &mut Acc,
) {
    // Chunk forms pay off with the gradient (Gaussian u + ∇u: 1.0e8 → 1.45e8 pairs/s in
    // `p2p_rate`, 10–15 % off the FMM at N = 1e5); for velocity alone the fused loop was faster
    // (1.6e8 against 1.26e8 pairs/s), so it keeps the per-lane call (ARCHITECTURE.md), except
    // that a chunk wholly beyond the evaluation's switch takes the singular factors (the kernel
    // agrees with them there by the switch's definition): velocity-only near fields are mostly
    // such chunks. Each case is its own loop, so that each vectorises.
    let chunk_r2 = || -> [f64; LANES] {
        std::array::from_fn(|l| {
            let r = [x[0] - c.y[0][l], x[1] - c.y[1][l], x[2] - c.y[2][l]];
            r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
        })
    };
    if GRAD && kernel.has_chunk_forms() {
        let f = kernel.pair_factor_lanes(&chunk_r2(), singular_r2);
        accumulate::<GRAD, VORT, SRC, DIP>(c, x, acc, |l, _| PairFactors {
            d1: f.d1[l],
            d2: f.d2[l],
            d3: f.d3[l],
        });
        return;
    }
    // Only kernels with chunk forms test for it: the test slowed the singular kernel's fused loop
    // by 17–25 % (it has nothing to gain). No switch (∞), or one at 0 (a core size so small that
    // the switch underflowed): the kernel's own factors, which then must stay the exact ones.
    let has_switch = kernel.has_chunk_forms() && singular_r2.is_finite() && singular_r2 > 0.0;
    if has_switch && min_lanes(&chunk_r2()) >= singular_r2 {
        accumulate::<GRAD, VORT, SRC, DIP>(c, x, acc, |_, r2| Singular.pair_factors(r2));
    } else {
        accumulate::<GRAD, VORT, SRC, DIP>(c, x, acc, |_, r2| kernel.pair_factors(r2));
    }
}

/// [`pair_lanes`] for sources with their own core sizes: the kernel's factors at λ_p r (λ_p =
/// σ_K/σ_p), scaled by λ_p³, λ_p⁵, λ_p⁷ ([`Kernel::core_size`]). `singular_r2` is the kernel's
/// own switch, so a pair takes the singular factors beyond the switch scaled to its σ_p; a
/// chunk wholly beyond takes them at the true r (the singular kernel has no core to scale).
#[inline(always)]
fn core_pair_lanes<K: Kernel, const GRAD: bool, const VORT: bool, const SRC: bool, const DIP: bool>(
    kernel: &K,
    singular_r2: f64,
    c: &Chunk<VORT, SRC, DIP>,
    lam: &[f64; LANES],
    x: [f64; 3],
    acc: &mut Acc,
) {
    let scaled: [f64; LANES] = std::array::from_fn(|l| {
        let r = [x[0] - c.y[0][l], x[1] - c.y[1][l], x[2] - c.y[2][l]];
        (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) * (lam[l] * lam[l])
    });
    if singular_r2.is_finite() && singular_r2 > 0.0 && min_lanes(&scaled) >= singular_r2 {
        accumulate::<GRAD, VORT, SRC, DIP>(c, x, acc, |_, r2| Singular.pair_factors(r2));
        return;
    }
    // λ_p³, λ_p⁵, λ_p⁷ D_n(λ_p r).
    let rescaled = |f: PairFactors, lam: f64| {
        let lam2 = lam * lam;
        let lam3 = lam2 * lam;
        let lam5 = lam3 * lam2;
        PairFactors {
            d1: f.d1 * lam3,
            d2: f.d2 * lam5,
            d3: f.d3 * (lam5 * lam2),
        }
    };
    if GRAD && kernel.has_chunk_forms() {
        let f = kernel.pair_factor_lanes(&scaled, singular_r2);
        accumulate::<GRAD, VORT, SRC, DIP>(c, x, acc, |l, _| {
            let f = PairFactors {
                d1: f.d1[l],
                d2: f.d2[l],
                d3: f.d3[l],
            };
            rescaled(f, lam[l])
        });
    } else {
        // One fused loop, as the uniform velocity path (ARCHITECTURE.md).
        accumulate::<GRAD, VORT, SRC, DIP>(c, x, acc, |l, _| rescaled(kernel.pair_factors(scaled[l]), lam[l]));
    }
}

/// The smallest of a chunk's values (not NaN: inputs are validated), by halving, so that the
/// comparisons run as three vector min instructions rather than a chain of eight (`f64::min`,
/// which must also handle NaN, compiles to a serial chain of scalar min, compare and blend).
#[inline(always)]
pub(crate) fn min_lanes(v: &[f64; LANES]) -> f64 {
    reduce_lanes(v, |a, b| if b < a { b } else { a })
}

/// The largest of a chunk's values (not NaN), by halving as [`min_lanes`].
#[inline(always)]
pub(crate) fn max_lanes(v: &[f64; LANES]) -> f64 {
    reduce_lanes(v, |a, b| if b > a { b } else { a })
}

#[inline(always)]
fn reduce_lanes(v: &[f64; LANES], pick: impl Fn(f64, f64) -> f64) -> f64 {
    let mut m = *v;
    let mut width = LANES / 2;
    while width > 0 {
        for l in 0..width {
            m[l] = pick(m[l], m[l + width]);
        }
        width /= 2;
    }
    m[0]
}

/// Adds the chunk's pair fields to the lane accumulators, with the pair factors of lane l at
/// squared separation r2 from `factors(l, r2)`.
#[inline(always)]
fn accumulate<const GRAD: bool, const VORT: bool, const SRC: bool, const DIP: bool>(
    c: &Chunk<VORT, SRC, DIP>,
    x: [f64; 3],
    acc: &mut Acc,
    factors: impl Fn(usize, f64) -> PairFactors,
) {
    for l in 0..LANES {
        let r = [x[0] - c.y[0][l], x[1] - c.y[1][l], x[2] - c.y[2][l]];
        let f = factors(l, r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
        if VORT {
            let a = [c.a[0][l], c.a[1][l], c.a[2][l]];
            let rxa = [
                r[1] * a[2] - r[2] * a[1],
                r[2] * a[0] - r[0] * a[2],
                r[0] * a[1] - r[1] * a[0],
            ];
            for i in 0..3 {
                acc.u[i][l] += f.d1 * rxa[i];
            }
            if GRAD {
                for i in 0..3 {
                    let t = f.d2 * rxa[i];
                    for j in 0..3 {
                        acc.g[3 * i + j][l] += t * r[j];
                    }
                }
                let da = [f.d1 * a[0], f.d1 * a[1], f.d1 * a[2]];
                // D_1 ε_ijl α_l: (0,1) → α_z, (0,2) → −α_y, (1,2) → α_x, antisymmetric.
                acc.g[1][l] += da[2];
                acc.g[3][l] -= da[2];
                acc.g[2][l] -= da[1];
                acc.g[6][l] += da[1];
                acc.g[5][l] += da[0];
                acc.g[7][l] -= da[0];
            }
        }
        if SRC {
            let s = c.s[l];
            for i in 0..3 {
                acc.u[i][l] -= s * f.d1 * r[i];
            }
            if GRAD {
                for i in 0..3 {
                    let t = s * f.d2 * r[i];
                    for j in 0..3 {
                        acc.g[3 * i + j][l] -= t * r[j];
                    }
                    acc.g[4 * i][l] -= s * f.d1;
                }
            }
        }
        if DIP {
            let m = [c.m[0][l], c.m[1][l], c.m[2][l]];
            let mr = m[0] * r[0] + m[1] * r[1] + m[2] * r[2];
            for i in 0..3 {
                acc.u[i][l] += f.d2 * mr * r[i] + f.d1 * m[i];
            }
            if GRAD {
                for i in 0..3 {
                    for j in 0..3 {
                        acc.g[3 * i + j][l] += f.d3 * mr * r[i] * r[j] + f.d2 * (m[j] * r[i] + m[i] * r[j]);
                    }
                    acc.g[4 * i][l] += f.d2 * mr;
                }
            }
        }
    }
}

/// Validates all inputs of an evaluation (shared by the direct sum and the FMM).
pub(crate) fn validate_inputs<K: Kernel>(
    kernel: &K,
    sources: &Sources<'_>,
    targets: &Targets<'_>,
) -> Result<(), FmmError> {
    kernel.validate()?;
    sources.validate()?;
    if let Some(sigma) = sources.core_size {
        let reference = match (kernel.core_size(), kernel.singular_beyond()) {
            (Some(core), Some(_)) => core,
            _ => return Err(FmmError::CoreSizesUnsupported { kernel: kernel.name() }),
        };
        // λ = σ_K/σ_p and its powers up to 7 (the pair loop's scales) stay finite and normal.
        let within = |v: f64| (1e-40..=1e40).contains(&(reference / v));
        if let Some(index) = sigma.iter().position(|&v| !within(v)) {
            return Err(FmmError::CoreSizeOutOfRange {
                index,
                value: sigma[index],
                reference,
            });
        }
    }
    targets.validate()
}

/// Direct sum: the field of every source at every target, in the caller's order.
///
/// Cost O(N·M); parallel over blocks of targets (results identical for every thread count). From
/// 1024 targets on, each target sums the sources in octree (Morton) order, a permutation of the
/// caller's fixed by the positions, so that neighbouring sources share a chunk of the pair loop
/// (up to 1.5× faster); a sum in the caller's order differs by round-off.
///
/// # Example
/// ```
/// use vortex_fmm::{direct, Gaussian, Output, Par, Sources, Targets, Vec3};
/// let x = [Vec3::new(0.0, 0.0, 0.0)];
/// let a = [Vec3::new(0.0, 0.0, 1.0)];
/// let probe = [Vec3::new(1.0, 0.0, 0.0)];
/// let k = Gaussian::new(0.1).unwrap();
/// let f = direct::evaluate(&k, &Sources::new(&x).with_vortex(&a), Targets::Points(&probe), Output::Velocity, Par::Seq).unwrap();
/// // Far from the core, the point-vortex value −(1/4π) r×α/r³ = (0, 1/4π, 0).
/// assert!((f.velocity[0].y - 1.0 / (4.0 * std::f64::consts::PI)).abs() < 1e-12);
/// ```
pub fn evaluate<K: Kernel>(
    kernel: &K,
    sources: &Sources<'_>,
    targets: Targets<'_>,
    output: Output,
    par: Par,
) -> Result<Field, FmmError> {
    validate_inputs(kernel, sources, &targets)?;
    let points: &[Vec3] = match targets {
        Targets::Sources => sources.positions,
        Targets::Points(p) => p,
    };
    // The sources in octree (Morton) order: the 8 sources of a chunk are then neighbours and
    // usually share one pair-factor form (all beyond the switch, or one Gaussian form), which
    // the pair loop computes once per chunk; in the caller's order most chunks may mix forms.
    // Only for many targets: the tree costs as much as a few dozen targets' sums (at N = 1e6 the
    // bench's two trees take 0.33 s, one target's sum 6–7 ms per core), and the sampled checks
    // of tolerance mode, with a few hundred targets, would pay up to a sixth more.
    let mut soa = SourceSoa::default();
    if points.len() >= SORT_MIN_TARGETS {
        let mut tree = Octree::default();
        let limits = TreeLimits {
            leaf_size: ORDER_LEAF,
            max_depth: MAX_DEPTH,
        };
        tree.rebuild(sources.positions, limits);
        soa.fill(sources, Some(&tree.perm));
    } else {
        soa.fill(sources, None);
    }
    let mut acc = vec![PointField::default(); points.len()];
    // The oracle keeps the kernel's own switch (D_1..D_3 within 3e-11 for the Gaussian).
    let mode = PairMode::new(&soa, output, kernel.singular_beyond(), kernel.core_size());
    let one = |(i, out): (usize, &mut PointField)| {
        let x = points[i];
        p2p(
            kernel,
            mode,
            &soa,
            std::slice::from_ref(&(0..soa.len())),
            [x.x, x.y, x.z],
            out,
        );
    };
    match par {
        Par::Seq => acc.iter_mut().enumerate().for_each(one),
        Par::Rayon => acc.par_iter_mut().with_min_len(16).enumerate().for_each(one),
    }
    let mut field = Field::zeros(points.len(), output.has_gradient());
    for (i, a) in acc.iter().enumerate() {
        field.velocity[i] = a.to_vec3();
        if output.has_gradient() {
            field.gradient[i] = a.to_mat3();
        }
    }
    Ok(field)
}

/// Leaf size of the tree that orders the direct sum's sources (only its point order is used).
const ORDER_LEAF: usize = 16;

/// The direct sum orders its sources along the octree from this many targets on.
const SORT_MIN_TARGETS: usize = 1024;

/// Direct sum over `sources` and all their `images`, evaluated at `targets` in the modelled part
/// (`Targets::Sources` = the untransformed source positions). The oracle of the image tests.
pub fn evaluate_with_images<K: Kernel>(
    kernel: &K,
    sources: &Sources<'_>,
    targets: Targets<'_>,
    images: &Images,
    output: Output,
    par: Par,
) -> Result<Field, FmmError> {
    images.validate()?;
    if images.is_trivial() {
        return evaluate(kernel, sources, targets, output, par);
    }
    validate_inputs(kernel, sources, &targets)?;
    let mut all = ImageSources::default();
    images.replicate_into(sources, &mut all);
    check_replicated(sources.len(), &all.positions)?;
    let points = match targets {
        Targets::Sources => sources.positions,
        Targets::Points(p) => p,
    };
    evaluate(kernel, &all.as_sources(), Targets::Points(points), output, par)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::{Gaussian, Singular};
    use crate::testing::SplitMix64;

    /// n points in the unit ball with random vortex, source and dipole strengths.
    fn random_set(rng: &mut SplitMix64, n: usize) -> (Vec<Vec3>, Vec<Vec3>, Vec<f64>, Vec<Vec3>) {
        let x = (0..n).map(|_| rng.in_ball()).collect();
        let a = (0..n).map(|_| rng.in_ball()).collect();
        let s = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
        let m = (0..n).map(|_| rng.in_ball()).collect();
        (x, a, s, m)
    }

    /// The P2P gradient against centred finite differences of the P2P velocity, for vortex, source
    /// and dipole strengths together and for each kernel: O(h²) truncation with h = 1e-5 of the
    /// length scale (≈ 1e-10 relative) plus round-off amplified by 1/h (≈ 1e-11), so 1e-7 relative
    /// to the largest gradient entry has a wide margin, and a wrong sign or factor fails it.
    #[test]
    fn gradient_matches_finite_differences_of_velocity() {
        let mut rng = SplitMix64::new(5);
        let n = 40;
        let (x, a, s, m) = random_set(&mut rng, n);
        let sources = Sources::new(&x).with_vortex(&a).with_source(&s).with_dipole(&m);
        let probes: Vec<Vec3> = (0..10).map(|_| rng.in_ball() * 1.5).collect();
        let gaussian = Gaussian::new(0.3).expect("valid sigma");
        check_fd(&gaussian, &sources, &probes);
        check_fd(&Singular, &sources, &probes);
    }

    /// Velocity alone: a chunk of 8 sources wholly beyond the switch takes the singular factors,
    /// so targets ≥ 8σ from every source get the singular kernel's sum bitwise (the same factors in
    /// the same order), for vortices, sources and dipoles. A chunk with one source inside the
    /// switch keeps the Gaussian: its velocity differs from the singular one by much more than
    /// the 3e-11 beyond the switch (the inner source sits at 2σ, where D_1 is 26 % below the
    /// singular one, and it dominates the sum).
    #[test]
    fn velocity_chunks_beyond_the_switch_take_the_singular_factors() {
        let mut rng = SplitMix64::new(9);
        let n = 64;
        let (x, a, s, m) = random_set(&mut rng, n);
        let sources = Sources::new(&x).with_vortex(&a).with_source(&s).with_dipole(&m);
        let sigma = 0.05;
        let gaussian = Gaussian::new(sigma).expect("valid sigma");
        // Unit ball of sources, targets at radius 1.5: at least 0.5 = 10σ from each source.
        let far: Vec<Vec3> = (0..10).map(|_| rng.in_ball().normalize() * 1.5).collect();
        let near = [x[3] + Vec3::new(2.0 * sigma, 0.0, 0.0)];
        let velocity = |k: &dyn Fn(Targets<'_>) -> Result<Field, FmmError>, t: &[Vec3]| {
            k(Targets::Points(t)).expect("valid").velocity
        };
        let g = |t: Targets<'_>| evaluate(&gaussian, &sources, t, Output::Velocity, Par::Seq);
        let sg = |t: Targets<'_>| evaluate(&Singular, &sources, t, Output::Velocity, Par::Seq);
        for (i, (ug, us)) in velocity(&g, &far).iter().zip(velocity(&sg, &far)).enumerate() {
            for c in 0..3 {
                assert_eq!(ug[c].to_bits(), us[c].to_bits(), "target {i}, component {c}");
            }
        }
        let (ug, us) = (velocity(&g, &near)[0], velocity(&sg, &near)[0]);
        assert!((ug - us).norm() > 1e-3 * us.norm(), "{ug:?} vs {us:?}");
    }

    fn check_fd<K: Kernel>(kernel: &K, sources: &Sources<'_>, probes: &[Vec3]) {
        let h = 1e-5;
        let exact = evaluate(
            kernel,
            sources,
            Targets::Points(probes),
            Output::VelocityGradient,
            Par::Seq,
        )
        .expect("valid");
        for (i, p) in probes.iter().enumerate() {
            let g = exact.gradient[i];
            let scale = g.amax();
            for j in 0..3 {
                let mut e = Vec3::zeros();
                e[j] = h;
                let pts = [p + e, p - e];
                let f = evaluate(kernel, sources, Targets::Points(&pts), Output::Velocity, Par::Seq).expect("valid");
                let fd = (f.velocity[0] - f.velocity[1]) / (2.0 * h);
                for c in 0..3 {
                    assert!(
                        (fd[c] - g[(c, j)]).abs() <= 1e-7 * scale,
                        "{}: ∂u_{c}/∂x_{j}: fd {} vs {}",
                        kernel.name(),
                        fd[c],
                        g[(c, j)]
                    );
                }
            }
        }
    }
}

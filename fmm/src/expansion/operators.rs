//! The five expansion operators P2M, M2M, M2L, L2L, L2P on 4-channel coefficient arrays, in the
//! scaled conventions of the `expansion` module doc. All of them **add** into their output.
//!
//! Truncation: M2L keeps |k| + |m| ≤ p (Dehnen 2002), or ≤ q < p for a better separated pair
//! ([`m2l_to_order`]); M2M and L2L are exact re-expansions of the
//! truncated series (binomial shifts), so they are exact to round-off.

use super::derivatives::TENSOR_LANES;
use super::multi_index::{MultiIndexTable, NONE, n_coefficients};
use super::{Coef, N_CHANNELS};

/// One source particle's strengths, as seen by P2M.
#[derive(Clone, Copy, Debug, Default)]
pub struct ParticleStrength {
    /// Vortex strength α (channels 0..3).
    pub alpha: [f64; 3],
    /// Scalar source strength s (channel 3).
    pub source: f64,
    /// Dipole moment m (channel 3).
    pub dipole: [f64; 3],
}

/// Adds one particle at offset d = x_p − c to the multipole `m` about c.
///
/// M̃_k += q (−d)^k/k! for the charges q = (α, s), and M̃_(j+e_i) −= m_i (−d)^j/j! for the dipole.
/// `mono` is scratch of length n_coefficients(p).
pub fn p2m(table: &MultiIndexTable, d: [f64; 3], q: &ParticleStrength, mono: &mut [f64], m: &mut [Coef]) {
    let n = table.len();
    table.scaled_monomials_into([-d[0], -d[1], -d[2]], table.order(), mono);
    let charge = [q.alpha[0], q.alpha[1], q.alpha[2], q.source];
    for (mk, &w) in m[..n].iter_mut().zip(mono.iter()) {
        for c in 0..N_CHANNELS {
            mk[c] += charge[c] * w;
        }
    }
    if q.dipole.iter().any(|v| v.abs() > 0.0) {
        for (j, &w) in mono[..n].iter().enumerate() {
            let up = table.up(j);
            for i in 0..3 {
                if up[i] != NONE {
                    m[up[i] as usize][3] -= q.dipole[i] * w;
                }
            }
        }
    }
}

/// Adds the child multipole `child` (about c_child) to `parent` (about c_parent).
///
/// M̃_parent\[a + b\] += M̃_child\[a\] · w\[b\], w\[b\] = (c_parent − c_child)^b / b!.
pub fn m2m(table: &MultiIndexTable, shift: [f64; 3], child: &[Coef], mono: &mut [f64], parent: &mut [Coef]) {
    table.scaled_monomials_into(shift, table.order(), mono);
    for (a, ca) in child[..table.len()].iter().enumerate() {
        if ca.iter().all(|v| *v == 0.0) {
            continue;
        }
        for (b, &ab) in table.sums(a).iter().enumerate() {
            let w = mono[b];
            let out = &mut parent[ab as usize];
            for c in 0..N_CHANNELS {
                out[c] += ca[c] * w;
            }
        }
    }
}

/// Adds the field of multipole `m` to local `l` given the derivative tensor T = ∂^k G(c_t − c_s).
///
/// L̃\[a\] += Σ_{|b| ≤ p − |a|} T\[a + b\] · M̃\[b\].
#[inline]
pub fn m2l(table: &MultiIndexTable, t: &[f64], m: &[Coef], l: &mut [Coef]) {
    m2l_to_order(table, table.order(), t, m, l);
}

/// M2L truncated at |a| + |b| ≤ `order` ≤ p: the terms of the full operator with the local's
/// degree |a| and the multipole's degree |b| summing to at most `order` (the local's coefficients
/// above `order` receive nothing). `t` needs the degrees ≤ `order` only.
///
/// For a singular-kernel translation between cells of radii r_A, r_B at distance d the dropped
/// terms are of relative size ρ^(order+1), ρ = (r_A + r_B)/d, so a pair well inside the MAC
/// reaches the accuracy of the MAC's worst pair at a lower order (see the traversal).
#[inline]
pub fn m2l_to_order(table: &MultiIndexTable, order: usize, t: &[f64], m: &[Coef], l: &mut [Coef]) {
    let order = order.min(table.order());
    for (a, la) in l[..n_coefficients(order)].iter_mut().enumerate() {
        let keep = n_coefficients(order - table.degree(a));
        let acc = dot_gather(t, &table.sums(a)[..keep], m);
        for c in 0..N_CHANNELS {
            la[c] += acc[c];
        }
    }
}

/// [`m2l_to_order`] for [`TENSOR_LANES`] pairs of one `order` at once: lane j translates `m[j]`
/// with lane j of the lane-interleaved tensor `t`
/// ([`scaled_derivative_tensors_to_order_into`](super::derivatives::scaled_derivative_tensors_to_order_into)),
/// and `add(a, sums)` receives the four lanes' L̃\[a\] contributions, in increasing a. The lanes
/// share the index lists, so the loop overhead and the index loads are paid once for four pairs,
/// and their four accumulators keep the multiply-add units busy without partial sums. Several
/// lanes may belong to one target cell: `add` applies them in lane order.
#[inline]
pub fn m2l_lanes_to_order(
    table: &MultiIndexTable,
    order: usize,
    t: &[[f64; TENSOR_LANES]],
    m: [&[Coef]; TENSOR_LANES],
    mut add: impl FnMut(usize, &[Coef; TENSOR_LANES]),
) {
    let order = order.min(table.order());
    for a in 0..n_coefficients(order) {
        let keep = n_coefficients(order - table.degree(a));
        add(a, &dot_gather_lanes(t, &table.sums(a)[..keep], m));
    }
}

/// Folds the multipole `m` onto the harmonic coefficients (k_x ≤ 1), for M2L with a harmonic
/// kernel (∇²G = 0 away from 0, the singular kernel): there
/// ∂^(k) G = −∂^(k − 2e_x + 2e_y) G − ∂^(k − 2e_x + 2e_z) G for k_x ≥ 2, so each M̃_k with
/// k_x ≥ 2 can be moved, with a minus sign, onto those two indices of the same degree, repeatedly,
/// until only k_x ≤ 1 carry weight: Σ_b T\[a+b\] M̃\[b\] = Σ_{b_x ≤ 1} T\[a+b\] M̃'\[b\] exactly,
/// for every a and every truncation by degree. Writes the (p + 1)² entries of M̃' to `out`;
/// `work` is scratch.
pub fn fold_harmonic(table: &MultiIndexTable, m: &[Coef], work: &mut Vec<Coef>, out: &mut [Coef]) {
    work.clear();
    work.extend_from_slice(&m[..table.len()]);
    for &[k, y, z] in table.trace_steps() {
        let v = work[k as usize];
        for c in 0..N_CHANNELS {
            work[y as usize][c] -= v[c];
            work[z as usize][c] -= v[c];
        }
    }
    for (o, &i) in out.iter_mut().zip(table.harmonic_indices()) {
        *o = work[i as usize];
    }
}

/// M2L for a harmonic kernel on harmonic coefficients, truncated at |a| + |b| ≤ `order` ≤ p:
/// L̃'\[a\] += Σ_{b_x ≤ 1} T\[a+b\] M̃'\[b\] for the a with a_x ≤ 1, `mh` from [`fold_harmonic`].
/// The local's other coefficients follow from the same Laplace relation ([`add_harmonic_local`]).
/// It does Σ_{|a|+|b| ≤ q} (2|a|+1)(2|b|+1) terms instead of C(q + 6, 6): 2.2× fewer at q = 8,
/// 4.0× at q = 14.
#[inline]
pub fn m2l_harmonic_to_order(table: &MultiIndexTable, order: usize, t: &[f64], mh: &[Coef], lh: &mut [Coef]) {
    let order = order.min(table.order());
    for degree in 0..=order {
        let keep = (order - degree + 1).pow(2);
        for a in degree * degree..(degree + 1) * (degree + 1) {
            let acc = dot_gather(t, &table.harmonic_sums(a)[..keep], &mh[..keep]);
            for c in 0..N_CHANNELS {
                lh[a][c] += acc[c];
            }
        }
    }
}

/// [`m2l_harmonic_to_order`] for [`TENSOR_LANES`] pairs of one `order` at once (see
/// [`m2l_lanes_to_order`]): `add(a, sums)` receives the four lanes' L̃'\[a\] contributions.
#[inline]
pub fn m2l_harmonic_lanes_to_order(
    table: &MultiIndexTable,
    order: usize,
    t: &[[f64; TENSOR_LANES]],
    mh: [&[Coef]; TENSOR_LANES],
    mut add: impl FnMut(usize, &[Coef; TENSOR_LANES]),
) {
    let order = order.min(table.order());
    for degree in 0..=order {
        let keep = (order - degree + 1).pow(2);
        for a in degree * degree..(degree + 1) * (degree + 1) {
            add(a, &dot_gather_lanes(t, &table.harmonic_sums(a)[..keep], mh));
        }
    }
}

/// Completes a harmonic local `lh` (the a with a_x ≤ 1) by L̃\[a\] = −L̃\[a − 2e_x + 2e_y\] −
/// L̃\[a − 2e_x + 2e_z\] (in order of increasing a_x) and adds it to the full local `l`; `work`
/// is scratch.
pub fn add_harmonic_local(table: &MultiIndexTable, lh: &[Coef], work: &mut Vec<Coef>, l: &mut [Coef]) {
    work.clear();
    work.resize(table.len(), [0.0; N_CHANNELS]);
    for (&i, v) in table.harmonic_indices().iter().zip(lh) {
        work[i as usize] = *v;
    }
    for &[k, y, z] in table.trace_steps().iter().rev() {
        let (vy, vz) = (work[y as usize], work[z as usize]);
        work[k as usize] = std::array::from_fn(|c| -(vy[c] + vz[c]));
    }
    for (a, w) in l.iter_mut().zip(work.iter()) {
        for c in 0..N_CHANNELS {
            a[c] += w[c];
        }
    }
}

/// Adds the parent local `parent` (about c_parent) re-expanded about c_child to `child`.
///
/// L̃_child\[a\] += Σ_b L̃_parent\[a + b\] · w\[b\], w\[b\] = (c_child − c_parent)^b / b!.
pub fn l2l(table: &MultiIndexTable, shift: [f64; 3], parent: &[Coef], mono: &mut [f64], child: &mut [Coef]) {
    table.scaled_monomials_into(shift, table.order(), mono);
    for (a, ca) in child[..table.len()].iter_mut().enumerate() {
        let acc = gather_dot(parent, table.sums(a), mono);
        for c in 0..N_CHANNELS {
            ca[c] += acc[c];
        }
    }
}

/// The first and second derivatives of the four channels at a point, from a local expansion.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PointDerivatives {
    /// ∂_i of each channel: `first[i][c]`.
    pub first: [Coef; 3],
    /// ∂_i∂_j of each channel, `second[s][c]` with s over (xx, xy, xz, yy, yz, zz).
    pub second: [Coef; 6],
}

/// Evaluates the derivatives (orders 1 and, if `with_second`, 2) of the local `l` at offset y = x − c.
///
/// ∂^n Φ(c + y) = Σ_b L̃\[n + b\] y^b/b!. `mono` is scratch of length n_coefficients(p).
pub fn l2p(table: &MultiIndexTable, y: [f64; 3], l: &[Coef], with_second: bool, mono: &mut [f64]) -> PointDerivatives {
    let p = table.order();
    let mut out = PointDerivatives::default();
    if p == 0 {
        return out;
    }
    table.scaled_monomials_into(y, p - 1, mono);
    // Graded order: indices 1, 2, 3 are e_x, e_y, e_z; 4..10 are xx, xy, xz, yy, yz, zz.
    for (i, first) in out.first.iter_mut().enumerate() {
        *first = contract(table, 1 + i, l, mono);
    }
    if with_second && p >= 2 {
        for (s, second) in out.second.iter_mut().enumerate() {
            *second = contract(table, 4 + s, l, mono);
        }
    }
    out
}

#[inline]
fn contract(table: &MultiIndexTable, a: usize, l: &[Coef], mono: &[f64]) -> Coef {
    gather_dot(
        l,
        table.sums(a),
        &mono[..n_coefficients(table.order() - table.degree(a))],
    )
}

/// Independent partial sums per inner loop: breaks the floating-point add latency chain so the
/// 4-channel multiply-adds pipeline (the order of summation is fixed, so results are reproducible).
const PARTIAL_SUMS: usize = 4;

/// Σ_b t[idx\[b\]] · m\[b\] over the channels (scalar gathered, coefficient contiguous).
/// Σ_j t\[idx\[j\]\]\[lane\] · m\[lane\]\[j\] for each lane (the four channels at once).
#[inline(always)]
fn dot_gather_lanes(t: &[[f64; TENSOR_LANES]], idx: &[u32], m: [&[Coef]; TENSOR_LANES]) -> [Coef; TENSOR_LANES] {
    let n = idx.len();
    let m: [&[Coef]; TENSOR_LANES] = std::array::from_fn(|l| &m[l][..n]);
    let mut acc = [[0.0; N_CHANNELS]; TENSOR_LANES];
    for (j, &i) in idx.iter().enumerate() {
        let tv = t[i as usize];
        for lane in 0..TENSOR_LANES {
            for c in 0..N_CHANNELS {
                acc[lane][c] = tv[lane].mul_add(m[lane][j][c], acc[lane][c]);
            }
        }
    }
    acc
}

#[inline(always)]
fn dot_gather(t: &[f64], idx: &[u32], m: &[Coef]) -> Coef {
    let mut acc = [[0.0; N_CHANNELS]; PARTIAL_SUMS];
    let n = idx.len().min(m.len());
    let (idx, m) = (&idx[..n], &m[..n]);
    let mut chunks_i = idx.chunks_exact(PARTIAL_SUMS);
    let mut chunks_m = m.chunks_exact(PARTIAL_SUMS);
    for (ci, cm) in (&mut chunks_i).zip(&mut chunks_m) {
        for k in 0..PARTIAL_SUMS {
            let tv = t[ci[k] as usize];
            for c in 0..N_CHANNELS {
                acc[k][c] = tv.mul_add(cm[k][c], acc[k][c]);
            }
        }
    }
    for (&i, mb) in chunks_i.remainder().iter().zip(chunks_m.remainder()) {
        let tv = t[i as usize];
        for c in 0..N_CHANNELS {
            acc[0][c] = tv.mul_add(mb[c], acc[0][c]);
        }
    }
    reduce(acc)
}

/// Σ_b l[idx\[b\]] · w\[b\] over the channels (coefficient gathered, scalar weight contiguous).
#[inline]
fn gather_dot(l: &[Coef], idx: &[u32], w: &[f64]) -> Coef {
    let mut acc = [[0.0; N_CHANNELS]; PARTIAL_SUMS];
    let n = idx.len().min(w.len());
    let (idx, w) = (&idx[..n], &w[..n]);
    let mut chunks_i = idx.chunks_exact(PARTIAL_SUMS);
    let mut chunks_w = w.chunks_exact(PARTIAL_SUMS);
    for (ci, cw) in (&mut chunks_i).zip(&mut chunks_w) {
        for k in 0..PARTIAL_SUMS {
            let la = &l[ci[k] as usize];
            for c in 0..N_CHANNELS {
                acc[k][c] += la[c] * cw[k];
            }
        }
    }
    for (&i, &wb) in chunks_i.remainder().iter().zip(chunks_w.remainder()) {
        let la = &l[i as usize];
        for c in 0..N_CHANNELS {
            acc[0][c] += la[c] * wb;
        }
    }
    reduce(acc)
}

#[inline]
fn reduce(acc: [Coef; PARTIAL_SUMS]) -> Coef {
    std::array::from_fn(|c| (acc[0][c] + acc[1][c]) + (acc[2][c] + acc[3][c]))
}

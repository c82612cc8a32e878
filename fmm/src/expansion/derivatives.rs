//! Cartesian derivative tensors ∂^k G(R) of a radial kernel for all |k| ≤ p, from its radial
//! derivative sequence D_n (DESIGN §4.2–4.3).
//!
//! With f_n(x) = D_n(|x|) and ∂_i f_n = x_i f_{n+1}, the Leibniz rule gives the recurrence
//!   A_n\[k\] = x_i A_{n+1}[k − e_i] + (k_i − 1) A_{n+1}[k − 2e_i],   A_n\[0\] = D_n,
//! where A_n\[k\] = ∂^k f_n and i is any direction with k_i ≥ 1. ∂^k G = A_0\[k\] needs A_n\[k\] for
//! |k| ≤ p − n only, C(p+4, 4) operations in all. It agrees with the closed (Hermite-type) form
//!   ∂^k G(x) = Σ_{j : 2j ≤ k} k! / ((k−2j)! j! 2^|j|) x^(k−2j) D_{|k|−|j|}(|x|),
//! which the tests check, together with finite differences.
//!
//! # Scaling
//! D_n ∝ r^−(2n+1) leaves the f64 range at high n on tiny or huge length scales, so the recurrence
//! runs on the dimensionless Â_n\[k\] = r^(2n+|k|+1) A_n\[k\]:
//!   Â_n\[k\] = n̂_i Â_{n+1}[k − e_i] + (k_i − 1) Â_{n+1}[k − 2e_i],   Â_n\[0\] = d_n = r^(2n+1) D_n,
//! with n̂ = R/r, and the result is returned in units of a length ℓ (the tree's size):
//!   T_k = ℓ^|k| ∂^k G(R) = Â_0\[k\] (ℓ/r)^(|k|+1) / ℓ.

use super::multi_index::{MultiIndexTable, n_coefficients};
use crate::kernel::Kernel;
use crate::kernel::special::mul_add;

/// Scratch space for [`derivative_tensor_into`]: two levels of coefficients, plus D_n.
#[derive(Clone, Debug, Default)]
pub struct TensorScratch {
    upper: Vec<f64>,
    lower: Vec<f64>,
    radial: Vec<f64>,
}

/// Writes T\[idx(k)\] = ∂^k G(R) for every |k| ≤ p into `out` (length ≥ n_coefficients(p)).
pub fn derivative_tensor_into<K: Kernel>(
    kernel: &K,
    table: &MultiIndexTable,
    r: [f64; 3],
    scratch: &mut TensorScratch,
    out: &mut [f64],
) {
    scaled_derivative_tensor_into(kernel, table, r, 1.0, scratch, out);
}

/// Writes T\[idx(k)\] = ℓ^|k| ∂^k G(R) for every |k| ≤ p into `out`, with `length` = ℓ > 0 (see the
/// module doc: no overflow or underflow for any r/ℓ the tree can produce). Requires |R| > 0.
pub fn scaled_derivative_tensor_into<K: Kernel>(
    kernel: &K,
    table: &MultiIndexTable,
    r: [f64; 3],
    length: f64,
    scratch: &mut TensorScratch,
    out: &mut [f64],
) {
    scaled_derivative_tensor_to_order_into(kernel, table, table.order(), r, length, scratch, out);
}

/// As [`scaled_derivative_tensor_into`], for the degrees |k| ≤ `order` ≤ p only (the first
/// n_coefficients(`order`) entries of `out`; the rest are left as they are).
pub fn scaled_derivative_tensor_to_order_into<K: Kernel>(
    kernel: &K,
    table: &MultiIndexTable,
    order: usize,
    r: [f64; 3],
    length: f64,
    scratch: &mut TensorScratch,
    out: &mut [f64],
) {
    debug_assert!(order <= table.order());
    let p = order.min(table.order());
    let r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    let dist = r2.sqrt();
    let unit = [r[0] / dist, r[1] / dist, r[2] / dist];
    scratch.radial.resize(p + 1, 0.0);
    kernel.scaled_radial_derivatives(r2, &mut scratch.radial);
    let s = scratch;
    recurrence(table, p, unit, &s.radial, &mut s.upper, &mut s.lower);
    to_length_units(p, &s.upper, length / dist, length, out);
}

/// Number of tensors [`scaled_derivative_tensors_to_order_into`] builds at once.
pub const TENSOR_LANES: usize = 4;

/// Scratch space for [`scaled_derivative_tensors_to_order_into`]: two stages of lane-interleaved
/// coefficients, and the lanes' d_n.
#[derive(Clone, Debug, Default)]
pub struct TensorLanesScratch {
    upper: Vec<[f64; TENSOR_LANES]>,
    lower: Vec<[f64; TENSOR_LANES]>,
    radial: Vec<[f64; TENSOR_LANES]>,
    one: Vec<f64>,
}

/// [`scaled_derivative_tensor_to_order_into`] for [`TENSOR_LANES`] offsets at once, all of the same
/// `order`: entry k of `out` (length ≥ n_coefficients(`order`)) holds lane j's T\[k\] for the offset
/// `r[j]`. Each run of the recurrence then costs its loop overhead once for four tensors, and its
/// arithmetic runs four lanes wide; every lane's values are bitwise those of a single call (the
/// same operations).
pub fn scaled_derivative_tensors_to_order_into<K: Kernel>(
    kernel: &K,
    table: &MultiIndexTable,
    order: usize,
    r: [[f64; 3]; TENSOR_LANES],
    length: f64,
    scratch: &mut TensorLanesScratch,
    out: &mut [[f64; TENSOR_LANES]],
) {
    debug_assert!(order <= table.order());
    let p = order.min(table.order());
    let mut unit = [[0.0; TENSOR_LANES]; 3];
    let mut ratio = [0.0; TENSOR_LANES];
    scratch.radial.resize(p + 1, [0.0; TENSOR_LANES]);
    scratch.one.resize(p + 1, 0.0);
    for (lane, x) in r.iter().enumerate() {
        let r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
        let dist = r2.sqrt();
        ratio[lane] = length / dist;
        for d in 0..3 {
            unit[d][lane] = x[d] / dist;
        }
        kernel.scaled_radial_derivatives(r2, &mut scratch.one);
        for (v, &d) in scratch.radial.iter_mut().zip(&scratch.one) {
            v[lane] = d;
        }
    }
    let s = scratch;
    recurrence(table, p, unit, &s.radial, &mut s.upper, &mut s.lower);
    to_length_units(p, &s.upper, ratio, [length; TENSOR_LANES], out);
}

/// The value type of the recurrence: one tensor's (f64) or four tensors' lanes.
trait Lane: Copy + Default {
    /// c·f2 + u·f1, the product c·f2 fused into the sum.
    fn step(c: f64, f2: Self, u: Self, f1: Self) -> Self;
    fn mul(self, other: Self) -> Self;
    fn div(self, other: Self) -> Self;
}

impl Lane for f64 {
    #[inline(always)]
    fn step(c: f64, f2: f64, u: f64, f1: f64) -> f64 {
        mul_add(c, f2, u * f1)
    }
    #[inline(always)]
    fn mul(self, other: f64) -> f64 {
        self * other
    }
    #[inline(always)]
    fn div(self, other: f64) -> f64 {
        self / other
    }
}

impl Lane for [f64; TENSOR_LANES] {
    #[inline(always)]
    fn step(c: f64, f2: Self, u: Self, f1: Self) -> Self {
        lanes(|l| mul_add(c, f2[l], u[l] * f1[l]))
    }
    #[inline(always)]
    fn mul(self, other: Self) -> Self {
        lanes(|l| self[l] * other[l])
    }
    #[inline(always)]
    fn div(self, other: Self) -> Self {
        lanes(|l| self[l] / other[l])
    }
}

#[inline(always)]
fn lanes(f: impl Fn(usize) -> f64) -> [f64; TENSOR_LANES] {
    [f(0), f(1), f(2), f(3)]
}

/// The recurrence of the module doc from d_0..=d_p (`radial`) and the unit vector: Â_0\[k\] for
/// |k| ≤ p ends in `upper`. Level n + 1 lives in `upper` (|k| ≤ p − n − 1), level n is built into
/// `lower`, and the buffers are swapped.
#[inline(always)]
fn recurrence<L: Lane>(
    table: &MultiIndexTable,
    p: usize,
    unit: [L; 3],
    radial: &[L],
    upper: &mut Vec<L>,
    lower: &mut Vec<L>,
) {
    let n = n_coefficients(p);
    upper.resize(n, L::default());
    lower.resize(n, L::default());
    upper[0] = radial[p];
    let km1 = table.km1();
    for level in (0..p).rev() {
        let len = n_coefficients(p - level);
        let next = &upper[..n];
        let dest = &mut lower[..len];
        dest[0] = radial[level];
        for run in table.runs(p - level) {
            let (start, n_run) = (run.start as usize, run.len as usize);
            let (j1, j2, ui) = (run.j1 as usize, run.j2 as usize, unit[run.dir as usize]);
            let dest = &mut dest[start..start + n_run];
            let from1 = &next[j1..j1 + n_run];
            let from2 = &next[j2..j2 + n_run];
            let coef = &km1[start..start + n_run];
            for ((v, &f1), (&f2, &c)) in dest.iter_mut().zip(from1).zip(from2.iter().zip(coef)) {
                *v = L::step(c, f2, ui, f1);
            }
        }
        std::mem::swap(upper, lower);
    }
}

/// Â_0\[k\] → T\[k\] = ℓ^|k| ∂^k G = Â_0\[k\] (ℓ/r)^(|k|+1) / ℓ, degree by degree, with `ratio` = ℓ/r.
#[inline(always)]
fn to_length_units<L: Lane>(p: usize, top: &[L], ratio: L, length: L, out: &mut [L]) {
    let mut factor = ratio.div(length);
    let mut start = 0;
    for degree in 0..=p {
        let end = n_coefficients(degree);
        for (v, &a) in out[start..end].iter_mut().zip(&top[start..end]) {
            *v = a.mul(factor);
        }
        factor = factor.mul(ratio);
        start = end;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::{Gaussian, Singular};

    fn fact(n: usize) -> f64 {
        (1..=n).product::<usize>() as f64
    }

    /// The closed Hermite-type formula of DESIGN §4.3, evaluated term by term.
    fn hermite<K: Kernel>(kernel: &K, k: [usize; 3], x: [f64; 3]) -> f64 {
        let deg = k[0] + k[1] + k[2];
        let mut d = vec![0.0; deg + 1];
        kernel.radial_derivatives(x[0] * x[0] + x[1] * x[1] + x[2] * x[2], &mut d);
        let mut sum = 0.0;
        for j0 in 0..=k[0] / 2 {
            for j1 in 0..=k[1] / 2 {
                for j2 in 0..=k[2] / 2 {
                    let j = [j0, j1, j2];
                    let jj = j0 + j1 + j2;
                    let mut c = 1.0;
                    for a in 0..3 {
                        c *= fact(k[a]) / (fact(k[a] - 2 * j[a]) * fact(j[a]) * 2f64.powi(j[a] as i32));
                        c *= x[a].powi((k[a] - 2 * j[a]) as i32);
                    }
                    sum += c * d[deg - jj];
                }
            }
        }
        sum
    }

    #[test]
    fn recurrence_matches_hermite_formula() {
        let x = [0.7, -0.4, 1.1];
        for p in [0usize, 1, 3, 8] {
            let table = MultiIndexTable::new(p);
            let mut out = vec![0.0; table.len()];
            let mut s = TensorScratch::default();
            let g = Gaussian::new(0.6).expect("valid sigma");
            derivative_tensor_into(&Singular, &table, x, &mut s, &mut out);
            let mut out_g = vec![0.0; table.len()];
            derivative_tensor_into(&g, &table, x, &mut s, &mut out_g);
            for i in 0..table.len() {
                let k = table.multi_index(i);
                let (hs, hg) = (hermite(&Singular, k, x), hermite(&g, k, x));
                // Both are sums of O(|k|) terms of mixed sign of similar size: a few hundred ulps
                // of the largest term at |k| = 8 (|term| ≲ 1e3 · |value| here).
                assert!((out[i] - hs).abs() <= 1e-11 * hs.abs().max(1.0), "singular k={k:?}");
                assert!((out_g[i] - hg).abs() <= 1e-11 * hg.abs().max(1.0), "gaussian k={k:?}");
            }
        }
    }

    #[test]
    fn lane_tensors_are_bitwise_the_single_tensors() {
        let table = MultiIndexTable::new(9);
        let g = Gaussian::new(0.6).expect("valid sigma");
        let r = [
            [0.7, -0.4, 1.1],
            [3.0, 0.2, -0.1],
            [-0.05, 0.01, 0.02],
            [40.0, -25.0, 9.0],
        ];
        let mut single = TensorScratch::default();
        let mut lanes = TensorLanesScratch::default();
        let mut one = vec![0.0; table.len()];
        let mut four = vec![[0.0; TENSOR_LANES]; table.len()];
        for order in [0usize, 1, 5, 9] {
            let n = n_coefficients(order);
            scaled_derivative_tensors_to_order_into(&Singular, &table, order, r, 0.5, &mut lanes, &mut four);
            for (lane, &x) in r.iter().enumerate() {
                scaled_derivative_tensor_to_order_into(&Singular, &table, order, x, 0.5, &mut single, &mut one);
                // The same operations in the same order: equal to the bit.
                assert!(
                    (0..n).all(|k| four[k][lane].to_bits() == one[k].to_bits()),
                    "singular {order} {lane}"
                );
            }
            scaled_derivative_tensors_to_order_into(&g, &table, order, r, 0.5, &mut lanes, &mut four);
            for (lane, &x) in r.iter().enumerate() {
                scaled_derivative_tensor_to_order_into(&g, &table, order, x, 0.5, &mut single, &mut one);
                assert!(
                    (0..n).all(|k| four[k][lane].to_bits() == one[k].to_bits()),
                    "gaussian {order} {lane}"
                );
            }
        }
    }

    #[test]
    fn tensor_matches_finite_differences() {
        // ∂^(k + e_d) G ≈ [∂^k G(x + h e_d) − ∂^k G(x − h e_d)] / 2h, error O(h²) ≈ 1e-8 relative.
        let p = 6;
        let table = MultiIndexTable::new(p);
        let g = Gaussian::new(0.8).expect("valid sigma");
        let x = [0.9, 0.3, -0.5];
        let h = 1e-4;
        let mut s = TensorScratch::default();
        let mut t0 = vec![0.0; table.len()];
        let mut tp = vec![0.0; table.len()];
        let mut tm = vec![0.0; table.len()];
        derivative_tensor_into(&g, &table, x, &mut s, &mut t0);
        for d in 0..3 {
            let mut xp = x;
            let mut xm = x;
            xp[d] += h;
            xm[d] -= h;
            derivative_tensor_into(&g, &table, xp, &mut s, &mut tp);
            derivative_tensor_into(&g, &table, xm, &mut s, &mut tm);
            for i in 0..n_coefficients(p - 1) {
                let up = table.up(i)[d] as usize;
                let fd = (tp[i] - tm[i]) / (2.0 * h);
                let scale = t0[up].abs().max(t0.iter().take(20).fold(0.0f64, |m, v| m.max(v.abs())));
                assert!(
                    (fd - t0[up]).abs() <= 1e-6 * scale,
                    "i={i} d={d}: fd {fd} vs {}",
                    t0[up]
                );
            }
        }
    }
}

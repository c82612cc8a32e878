//! Special functions of the mollified kernels: the Boys function F_n(a), a branch-free e^{−a} and a
//! branch-free scaled complementary error function erfcx(x) = e^{x²} erfc(x) on x ≥ 1.
//!
//! # Boys function
//! $$F_n(a)=\int_0^1 t^{2n}e^{-at^2}\,dt,\qquad a\ge 0,$$
//! with F_0(a) = (√π/2) erf(√a)/√a and the two-term recurrence (integration by parts)
//! $$F_{n+1}(a)=\frac{(2n+1)F_n(a)-e^{-a}}{2a},\qquad F_n(a)=\frac{2aF_{n+1}(a)+e^{-a}}{2n+1}.$$
//! The upward form subtracts, and a relative error in F_n reaches F_{n+1} multiplied by
//! (2n+1)F_n/(2aF_{n+1}) = 1 + e^{−a}/(2aF_{n+1}) ≥ 1. Over n = 0..n_max the product of these factors is
//! at most 2.2 for a ≥ n_max and at most 1.05 for a ≥ n_max + 10 (computed with mpmath for
//! n_max ≤ 26), so for a > n_max + [`BOYS_UPWARD_MARGIN`] we recur upward from erf; the error is then the
//! accumulated rounding of the n_max steps. Below, F_{n_max} comes from the positive series
//! $$F_n(a)=e^{-a}\sum_{k\ge0}\frac{(2a)^k}{(2n+1)(2n+3)\cdots(2n+2k+1)}$$
//! and the downward form, which only adds positive terms (errors are damped).
//! References: Boys (1950), Proc. R. Soc. A 200, 542; Helgaker, Jørgensen & Olsen (2000),
//! *Molecular Electronic-Structure Theory*, §9.8 (eqs. 9.8.12–9.8.13, 9.8.18).
//!
//! # Branch-free helpers for the pair hot path
//! [`exp_neg`] and [`erfcx_ge1`] contain no branches and no calls, only f64 arithmetic, bit casts and
//! selects, so that a loop over 8 lanes that calls them vectorises (AVX-512: one zmm per quantity).
//! * e^{−a}: Cody–Waite reduction a = k ln 2 + f, |f| ≤ ln2/2 (Cody & Waite 1980, *Software Manual
//!   for the Elementary Functions*, ch. 6), Taylor polynomial of e^{−f}, scaling by 2^{−k} built in the
//!   exponent bits.
//! * erfcx(x) for x ∈ [1, 7.5]: Chebyshev interpolant in u = 1/x, evaluated by Clenshaw's recurrence
//!   (Clenshaw 1955, Math. Tables Aids Comput. 9, 118). The coefficients are computed once at run time
//!   from libm (see [`erfcx_table`]) and passed in by reference.

use std::sync::OnceLock;

/// √π / 2.
const SQRT_PI_OVER_2: f64 = 0.886_226_925_452_758;

/// The upward Boys recurrence is used for a > n_max + `BOYS_UPWARD_MARGIN` (error amplification
/// ≤ 1.05 there, see the module doc); below, the series and the downward recurrence.
pub(crate) const BOYS_UPWARD_MARGIN: f64 = 10.0;

/// The Boys series stops when a term falls below this fraction of the partial sum. After the peak
/// (k ≈ a − n) the terms fall faster than geometrically, so the neglected tail is below one ulp/4.
const BOYS_SERIES_REL_TOL: f64 = 0.25 * f64::EPSILON;

/// Safety cap on the number of series terms (only reached for a NaN argument). For a ≤ n_max + 10
/// the series needs about (a − n_max) + 10√a + 30 ≤ 40 + 10√(n_max + 10) terms.
const BOYS_SERIES_BASE_TERMS: usize = 500;

/// a·b + c: fused (one rounding, one instruction) where the target has FMA, two roundings otherwise.
///
/// `f64::mul_add` without hardware FMA is a slow library call that does not vectorise, hence the cfg.
#[inline(always)]
pub(crate) fn mul_add(a: f64, b: f64, c: f64) -> f64 {
    #[cfg(target_feature = "fma")]
    {
        a.mul_add(b, c)
    }
    #[cfg(not(target_feature = "fma"))]
    {
        a * b + c
    }
}

/// Horner evaluation of Σ_k c_k x^k (all terms written out by the unroller; no branches).
#[inline(always)]
pub(crate) fn horner<const N: usize>(x: f64, c: &[f64; N]) -> f64 {
    let mut p = c[N - 1];
    for k in (0..N - 1).rev() {
        p = mul_add(p, x, c[k]);
    }
    p
}

/// Whether the upward Boys recurrence is accurate for orders 0..=n_max at `a` (see the module doc).
pub(crate) fn boys_upward_is_stable(n_max: usize, a: f64) -> bool {
    a > n_max as f64 + BOYS_UPWARD_MARGIN
}

/// Writes the Boys function F_n(a) = ∫₀¹ t^{2n} e^{−a t²} dt into `out[n]` for n = 0..=n_max.
///
/// # Accuracy
/// A few ulps times n_max for every a ≥ 0 where F_n(a) is a normal number (tested against quadrature
/// for a ∈ [1e-16, 1e6], n ≤ 20: relative error ≤ 1e-13). For a = 0 it is exactly 1/(2n+1) up to
/// rounding; for huge a, F_n ~ Γ(n+½)/(2a^{n+½}) underflows to 0 as the true value does.
///
/// # Panics
/// If `out.len() <= n_max`.
#[track_caller]
pub(crate) fn boys(n_max: usize, a: f64, out: &mut [f64]) {
    assert!(
        out.len() > n_max,
        "boys: out has {} entries, n_max = {n_max}",
        out.len()
    );
    debug_assert!(a >= 0.0, "boys: a = {a} must be ≥ 0");
    if boys_upward_is_stable(n_max, a) {
        boys_upward(n_max, a, &mut out[..=n_max]);
    } else {
        boys_downward(n_max, a, &mut out[..=n_max]);
    }
}

/// F_0 = (√π/2) erf(√a)/√a, then F_{n+1} = ((2n+1)F_n − e^{−a})/(2a); `f.len()` = n_max + 1.
fn boys_upward(n_max: usize, a: f64, f: &mut [f64]) {
    let sqrt_a = a.sqrt();
    let e = libm::exp(-a);
    let two_a = 2.0 * a;
    f[0] = SQRT_PI_OVER_2 * libm::erf(sqrt_a) / sqrt_a;
    for n in 0..n_max {
        f[n + 1] = ((2 * n + 1) as f64 * f[n] - e) / two_a;
    }
}

/// F_{n_max} from the positive series, then F_n = (2a F_{n+1} + e^{−a})/(2n+1); `f.len()` = n_max + 1.
fn boys_downward(n_max: usize, a: f64, f: &mut [f64]) {
    let e = libm::exp(-a);
    let two_a = 2.0 * a;
    let mut denom = (2 * n_max + 1) as f64;
    let mut term = 1.0 / denom;
    let mut sum = term;
    for _ in 0..BOYS_SERIES_BASE_TERMS + 2 * n_max {
        denom += 2.0;
        term *= two_a / denom;
        sum += term;
        if term <= BOYS_SERIES_REL_TOL * sum {
            break;
        }
    }
    f[n_max] = e * sum;
    for n in (0..n_max).rev() {
        f[n] = (two_a * f[n + 1] + e) / (2 * n + 1) as f64;
    }
}

/// log₂ e.
const LOG2_E: f64 = std::f64::consts::LOG2_E;

/// 1.5·2⁵²: adding it to |y| < 2⁵¹ rounds y to the nearest integer, which then sits in the low
/// mantissa bits (the "magic number" rounding; no float→int conversion, which would not vectorise).
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// High part of ln 2 (fdlibm's `ln2HI`): 32 significant bits, so k·LN2_HI is exact for |k| < 2²¹.
const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-1;

/// ln 2 − LN2_HI (fdlibm's `ln2LO`).
const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;

/// 1022 ln 2 = −ln(f64::MIN_POSITIVE): beyond it e^{−a} is subnormal and [`exp_neg`] returns 0.
pub(crate) const EXP_NEG_MAX: f64 = 708.396_418_532_264_1;

/// Bits of 2⁰: the exponent bias 1023 in the exponent field.
const EXP_BIAS_BITS: u64 = 1023 << 52;

/// Degree of the Taylor polynomial of e^{−f} on |f| ≤ ln2/2: the first neglected term
/// (ln2/2)¹⁴/14! = 4.1e-18 is 0.05 ulp of e^{−f} ≥ 0.707, while degree 12 would leave 1.5 ulp.
const EXP_DEGREE: usize = 13;

/// Taylor coefficients 1/j!, j = 0..=EXP_DEGREE (each correctly rounded: j! is exact in f64).
const EXP_TAYLOR: [f64; EXP_DEGREE + 1] = inverse_factorials();

const fn inverse_factorials<const N: usize>() -> [f64; N] {
    let mut c = [0.0; N];
    let mut factorial = 1.0;
    let mut j = 0;
    while j < N {
        if j > 0 {
            factorial *= j as f64;
        }
        c[j] = 1.0 / factorial;
        j += 1;
    }
    c
}

/// e^{−a} for a ≥ 0, branch-free: with k = round(a log₂e) and f = a − k ln 2 (|f| ≤ ln2/2),
/// $$e^{-a}=2^{-k}\,e^{-f},\qquad e^{-f}\approx\sum_{j=0}^{13}\frac{(-f)^j}{j!}.$$
///
/// # Numerics
/// k·LN2_HI is exact and a − k·LN2_HI is exact (Sterbenz), so f carries one rounding; 2^{−k} is built
/// in the exponent bits from the integer left in the low bits of a·log₂e + 1.5·2⁵². Returns 0 for
/// a > 1022 ln 2 ≈ 708.4, where e^{−a} would be subnormal: relative to anything the kernels add it to,
/// such a value is negligible, and subnormal operands would stall the vector units (microcode assists).
///
/// # Accuracy
/// ≤ 2 ulp against a correctly rounded e^{−a} on [0, 708.39] (tested densely against `libm::exp`).
#[inline(always)]
pub(crate) fn exp_neg(a: f64) -> f64 {
    let t = mul_add(a, LOG2_E, ROUND_MAGIC);
    let k = t - ROUND_MAGIC;
    let f = mul_add(-k, LN2_LO, mul_add(-k, LN2_HI, a));
    let p = horner(-f, &EXP_TAYLOR);
    let k_bits = t.to_bits().wrapping_sub(ROUND_MAGIC.to_bits());
    let two_pow_minus_k = f64::from_bits(EXP_BIAS_BITS.wrapping_sub(k_bits << 52));
    let y = p * two_pow_minus_k;
    if a <= EXP_NEG_MAX { y } else { 0.0 }
}

/// Upper end of the erfcx interpolation interval: erfc(7.5) = 2.7e-26, so beyond it the clamped
/// value, once multiplied by e^{−x²} ≤ 3.6e-25, is a negligible absolute error.
pub(crate) const ERFCX_X_MAX: f64 = 7.5;

/// Degree D of the Chebyshev interpolant of g(u) = x erfcx(x), x = 1/u ∈ [1, 7.5]. g lies in
/// [0.4276, 0.5594], so absolute and relative errors are alike (erfcx itself falls to 0.075, which
/// would magnify the coefficients' rounding sixfold). The Chebyshev tail Σ_{k>D}|c_k|/min g is 1.5e-14
/// at D = 21, 1.0e-16 at D = 24 and 2.9e-17 at D = 26 (mpmath, 40 digits): D = 26 leaves only rounding.
pub(crate) const ERFCX_DEGREE: usize = 26;

/// Chebyshev coefficients of g(u) = erfcx(1/u)/u in t = (2u − u_lo − u_hi)/(u_hi − u_lo),
/// u ∈ [1/7.5, 1]; entry 0 holds c_0/2 so that g = Σ_k table[k] T_k(t).
pub(crate) type ErfcxTable = [f64; ERFCX_DEGREE + 1];

/// u = 1/x at the upper end of the x interval.
const ERFCX_U_LO: f64 = 1.0 / ERFCX_X_MAX;

/// u = 1/x at x = 1.
const ERFCX_U_HI: f64 = 1.0;

/// 2t = u·ERFCX_2T_SCALE + ERFCX_2T_SHIFT maps u ∈ [u_lo, u_hi] onto 2t ∈ [−2, 2].
const ERFCX_2T_SCALE: f64 = 4.0 / (ERFCX_U_HI - ERFCX_U_LO);

/// See [`ERFCX_2T_SCALE`].
const ERFCX_2T_SHIFT: f64 = -2.0 * (ERFCX_U_HI + ERFCX_U_LO) / (ERFCX_U_HI - ERFCX_U_LO);

/// Number M of Chebyshev nodes used to compute the coefficients: the M-point discrete cosine
/// transform gives the first D + 1 Chebyshev series coefficients up to aliasing by c_{M−k} < 1e-25.
const ERFCX_NODES: usize = 64;

/// The erfcx Chebyshev table, computed on first use (64 libm erfc/exp pairs) and then shared.
pub(crate) fn erfcx_table() -> &'static ErfcxTable {
    static TABLE: OnceLock<ErfcxTable> = OnceLock::new();
    TABLE.get_or_init(erfcx_chebyshev_coefficients)
}

/// c_k = (2/M) Σ_j g(u_j) cos(kθ_j), θ_j = π(2j + 1)/(2M), u_j = u_mid + u_half cos θ_j. The sums
/// are compensated and the cosines exact to ½ ulp (see [`cos_pi_ratio`]), so the coefficients carry
/// only the averaged ~1-ulp errors of the libm values (≈ 1e-17).
fn erfcx_chebyshev_coefficients() -> ErfcxTable {
    let u_mid = 0.5 * (ERFCX_U_HI + ERFCX_U_LO);
    let u_half = 0.5 * (ERFCX_U_HI - ERFCX_U_LO);
    let m = 2 * ERFCX_NODES;
    let g: [f64; ERFCX_NODES] = std::array::from_fn(|j| {
        let x = 1.0 / (u_mid + u_half * cos_pi_ratio(2 * j + 1, m));
        x * erfcx_reference(x)
    });
    let mut c = [0.0; ERFCX_DEGREE + 1];
    for (k, ck) in c.iter_mut().enumerate() {
        let terms = g
            .iter()
            .enumerate()
            .map(|(j, gj)| gj * cos_pi_ratio(k * (2 * j + 1), m));
        *ck = 2.0 * compensated_sum(terms) / ERFCX_NODES as f64;
    }
    c[0] *= 0.5;
    c
}

/// cos(π p/q) with the argument reduced exactly (in integers) to [0, π/4] before the libm call, so
/// that the result is within about ½ ulp.
fn cos_pi_ratio(p: usize, q: usize) -> f64 {
    let p = p % (2 * q);
    let p = if p > q { 2 * q - p } else { p };
    let (p, sign) = if 2 * p > q { (q - p, -1.0) } else { (p, 1.0) };
    let angle = |p: usize| std::f64::consts::PI * p as f64 / q as f64;
    sign * if 4 * p > q {
        libm::sin(angle(q - 2 * p) / 2.0)
    } else {
        libm::cos(angle(p))
    }
}

/// Neumaier's compensated sum (Neumaier 1974, ZAMM 54, 39).
fn compensated_sum(terms: impl Iterator<Item = f64>) -> f64 {
    let (mut sum, mut compensation) = (0.0f64, 0.0f64);
    for t in terms {
        let s = sum + t;
        compensation += if sum.abs() >= t.abs() {
            (sum - s) + t
        } else {
            (t - s) + sum
        };
        sum = s;
    }
    sum + compensation
}

/// erfc(x)·e^{x²} from libm for x ≤ 7.5 (scalar reference): x² = hi + lo exactly (fma), and
/// e^{x²} = e^{hi}(1 + lo), so the rounding of x² (up to 3.5e-15 absolute at x = 7.5) does not enter.
pub(crate) fn erfcx_reference(x: f64) -> f64 {
    let hi = x * x;
    let lo = libm::fma(x, x, -hi);
    libm::erfc(x) * libm::exp(hi) * (1.0 + lo)
}

/// erfcx(x) = e^{x²} erfc(x) for x ≥ 1, branch-free; x is clamped to 7.5 (see [`ERFCX_X_MAX`]).
///
/// # Accuracy
/// A few ulps on [1, 7.5] (tested against [`erfcx_reference`]).
#[inline(always)]
#[allow(
    dead_code,
    reason = "the x-form of the helper; the Gaussian hot path already has 1/x"
)]
pub(crate) fn erfcx_ge1(x: f64, table: &ErfcxTable) -> f64 {
    erfcx_ge1_of_inverse(1.0 / x, table)
}

/// erfcx(1/u) for u = 1/x ∈ (0, 1] (x ≥ 1), branch-free: u·g(u) with g = Σ_k c_k T_k(t) by Clenshaw's
/// recurrence b_k = c_k + 2t b_{k+1} − b_{k+2}, g = c_0 + t b_1 − b_2. Taking u spares a division where
/// the caller already has 1/x. u is clamped to [1/7.5, 1].
#[inline(always)]
pub(crate) fn erfcx_ge1_of_inverse(u: f64, table: &ErfcxTable) -> f64 {
    let u = if u > ERFCX_U_LO { u } else { ERFCX_U_LO };
    let u = if u < ERFCX_U_HI { u } else { ERFCX_U_HI };
    let two_t = mul_add(u, ERFCX_2T_SCALE, ERFCX_2T_SHIFT);
    let mut b1 = 0.0;
    let mut b2 = 0.0;
    for k in (1..=ERFCX_DEGREE).rev() {
        let b0 = mul_add(two_t, b1, table[k] - b2);
        b2 = b1;
        b1 = b0;
    }
    u * mul_add(0.5 * two_t, b1, table[0] - b2)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ∫₀¹ t^{2n} e^{−a t²} dt by composite 5-point Gauss–Legendre on uniform panels over
    /// [0, t_end], t_end = min(1, 12/√a) (beyond, the integrand is below e^{−144} of its peak).
    /// The integrand varies on the scale ℓ = min(t/(2n), 1/√(2a)); 32(2n+1) + 200 panels make
    /// h/ℓ ≤ 0.1, where the rule error ~ (h/ℓ)^{10}/10! is far below 1e-16. The panel sums are added
    /// with Neumaier compensation, so the quadrature is accurate to a few ulps.
    fn boys_quadrature(n: usize, a: f64) -> f64 {
        const X: [f64; 5] = [
            0.0,
            0.538_469_310_105_683_1,
            -0.538_469_310_105_683_1,
            0.906_179_845_938_664,
            -0.906_179_845_938_664,
        ];
        const W: [f64; 5] = [
            0.568_888_888_888_888_9,
            0.478_628_670_499_366_47,
            0.478_628_670_499_366_47,
            0.236_926_885_056_189_08,
            0.236_926_885_056_189_08,
        ];
        let t_end = if a > 144.0 { 12.0 / a.sqrt() } else { 1.0 };
        let n_panels = 32 * (2 * n + 1) + 200;
        let h = t_end / n_panels as f64;
        let (mut sum, mut compensation) = (0.0f64, 0.0f64);
        for p in 0..n_panels {
            let mid = (p as f64 + 0.5) * h;
            let part: f64 = X
                .iter()
                .zip(W.iter())
                .map(|(x, w)| {
                    let t = mid + 0.5 * h * x;
                    w * t.powi(2 * n as i32) * libm::exp(-a * t * t)
                })
                .sum::<f64>()
                * (0.5 * h);
            let s = sum + part;
            compensation += if sum.abs() >= part.abs() {
                (sum - s) + part
            } else {
                (part - s) + sum
            };
            sum = s;
        }
        sum + compensation
    }

    fn rel_err(got: f64, want: f64) -> f64 {
        ((got - want) / want).abs()
    }

    #[test]
    fn boys_matches_quadrature() {
        // Both sides are accurate to ~n ulps (quadrature: ≤ 64 panels of 5 rounded terms; recurrence:
        // ≤ 20 steps of ~1.5 ulp), so 1e-13 ≈ 450 ε leaves a wide margin yet catches any real error
        // (a wrong branch or a lost term gives ≥ 1e-8).
        const TOL: f64 = 1e-13;
        let n_max = 20;
        let mut f = vec![0.0; n_max + 1];
        let mut worst: f64 = 0.0;
        // a = ρ²/2 for ρ from 1e-8 to 1e3; densely across the branch switches a = n_max + 10.
        let mut a_values: Vec<f64> = (0..=120).map(|i| 5e-17 * 10f64.powf(i as f64 * 0.19)).collect();
        a_values.extend((0..100).map(|i| 5.0 + 0.5 * i as f64));
        for switch in [10.0, 13.0, 30.0] {
            a_values.extend([switch, switch * (1.0 + 1e-15), switch * (1.0 - 1e-15)]);
        }
        a_values.extend([1.0, 2.0, 1e6]);
        for &a in &a_values {
            for top in [n_max, 3, 0] {
                boys(top, a, &mut f);
                for (n, &fn_) in f.iter().enumerate().take(top + 1) {
                    let q = boys_quadrature(n, a);
                    let e = rel_err(fn_, q);
                    worst = worst.max(e);
                    assert!(
                        e <= TOL,
                        "F_{n}({a}) = {fn_:e}, quadrature {q:e}, rel {e:e} (n_max {top})"
                    );
                }
            }
        }
        assert!(worst <= TOL);
    }

    #[test]
    fn boys_at_zero_and_huge() {
        // F_n(0) = 1/(2n+1): the series reduces to its first term, 1 rounding of 1/(2n+1) + e^0 = 1.
        let mut f = [0.0; 27];
        boys(26, 0.0, &mut f);
        for (n, &v) in f.iter().enumerate() {
            assert!(rel_err(v, 1.0 / (2 * n + 1) as f64) <= 2.0 * f64::EPSILON);
        }
        // For a = 1e300, F_0 = (√π/2)/√a exactly up to rounding; the rest underflows to 0, no NaN.
        boys(26, 1e300, &mut f);
        assert!(rel_err(f[0], SQRT_PI_OVER_2 / 1e150) <= 2.0 * f64::EPSILON);
        assert!(f.iter().all(|v| v.is_finite() && *v >= 0.0));
    }

    /// Distance in ulps between two positive normal f64 values.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn exp_neg_matches_libm() {
        // The polynomial leaves 0.05 ulp, the Horner sum and the reduction ≲ 1 ulp, and libm's exp is
        // itself < 1 ulp from the correctly rounded value: ≤ 2 ulp apart (the contract), tested at
        // 2·10⁶ points covering [0, 1022 ln 2] including the k-boundaries a = (k + ½) ln 2.
        let mut worst = 0;
        let n = 2_000_000;
        for i in 0..=n {
            let a = EXP_NEG_MAX * i as f64 / n as f64;
            worst = worst.max(ulps(exp_neg(a), libm::exp(-a)));
        }
        for k in 0..1022 {
            let a = (k as f64 + 0.5) * std::f64::consts::LN_2;
            for a in [a, a.next_up(), a.next_down()] {
                worst = worst.max(ulps(exp_neg(a), libm::exp(-a)));
            }
        }
        assert!(worst <= 2, "exp_neg differs from libm by {worst} ulp");
        // Exact at 0; zero (not subnormal garbage) beyond 1022 ln 2, and for +∞.
        assert_eq!(exp_neg(0.0).to_bits(), 1f64.to_bits());
        for a in [EXP_NEG_MAX.next_up(), 709.0, 745.2, 1e10, 1e300, f64::INFINITY] {
            assert_eq!(exp_neg(a).to_bits(), 0f64.to_bits(), "a = {a}");
        }
    }

    #[test]
    fn erfcx_matches_libm_reference() {
        // Chebyshev truncation ≤ 1.3e-17·erfcx(7.5)/erfcx, Clenshaw rounding ~ 2–4 ulp (the b_k are of
        // the size of the function), reference ~ 2 ulp: 2e-15 ≈ 9 ε bounds the sum.
        const TOL: f64 = 2e-15;
        let table = erfcx_table();
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for i in 0..=n {
            let x = 1.0 + (ERFCX_X_MAX - 1.0) * i as f64 / n as f64;
            let e = rel_err(erfcx_ge1(x, table), erfcx_reference(x));
            worst = worst.max(e);
        }
        if std::env::var("ERFCX_DUMP").is_ok() {
            for c in table.iter() {
                eprintln!("C {c:.17e}");
            }
            for i in 0..=200 {
                let x = 1.0 + (ERFCX_X_MAX - 1.0) * i as f64 / 200.0;
                eprintln!("{x:.17e} {:.17e} {:.17e}", erfcx_ge1(x, table), erfcx_reference(x));
            }
        }
        assert!(worst <= TOL, "erfcx max relative error {worst:e}");
        // Beyond 7.5 the value is clamped: e^{−x²}·(error) stays below 1e-25 absolute.
        let x = 9.0;
        let err = (erfcx_ge1(x, table) - erfcx_reference(x)).abs() * libm::exp(-x * x);
        assert!(err < 1e-25);
    }

    #[test]
    fn erfcx_reference_is_consistent_with_erf() {
        // erfc = 1 − erf where erfc is not small (x = 1: erfc = 0.157, both libm values ~1 ulp).
        let x = 1.0;
        let via_erf = (1.0 - libm::erf(x)) * libm::exp(x * x);
        assert!(rel_err(erfcx_reference(x), via_erf) <= 4.0 * f64::EPSILON / 0.157);
    }
}

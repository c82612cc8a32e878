//! Special functions of the Gaussian kernel: the Boys function F_n(a), and branch-free e^{−a},
//! e^{a}F_3(a) (a ≤ 4) and scaled complementary error function erfcx(x) = e^{x²} erfc(x) (x ≥ 2)
//! for the pair hot path.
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
//! [`exp_neg`], [`boys3_scaled`] and [`x_erfcx_ge2`] contain no branches and no calls, only f64
//! arithmetic, bit casts and selects, so that a loop over 8 lanes that calls them vectorises
//! (AVX-512: one zmm per quantity).
//! * e^{−a}: Cody–Waite reduction a = k ln 2 + f, |f| ≤ ln2/2 (Cody & Waite 1980, *Software Manual
//!   for the Elementary Functions*, ch. 6), Taylor polynomial of e^{−f}, scaling by 2^{−k} built in the
//!   exponent bits.
//! * e^{a}F_3(a) on [0, 4] and x·erfcx(x) = x e^{x²} erfc(x) on x ∈ [2, 10] (in u = 1/x): weighted
//!   minimax polynomials (Lawson 1961; Cody 1969, Math. Comp. 23, 631, for the erfc/erfcx split), each
//!   fitted to the accuracy its use needs (relative for F_3, absolute in erfc = e^{−x²}erfcx next
//!   to 1), evaluated by [`polynomial`].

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

/// Σ_k c_k x^k (N ≥ 2) as E(x²) + x·O(x²), each half by Horner's rule: two independent chains of
/// N/2 fused multiply-adds, so half the latency of plain Horner for one more multiplication (the pair
/// loop is latency-bound). Rounding as Horner's where the terms do not cancel.
#[inline(always)]
pub(crate) fn polynomial<const N: usize>(x: f64, c: &[f64; N]) -> f64 {
    const { assert!(N >= 2) };
    let x2 = x * x;
    let n_even = N.div_ceil(2);
    let n_odd = N / 2;
    let mut even = c[2 * (n_even - 1)];
    for k in (0..n_even - 1).rev() {
        even = mul_add(even, x2, c[2 * k]);
    }
    let mut odd = c[2 * n_odd - 1];
    for k in (0..n_odd - 1).rev() {
        odd = mul_add(odd, x2, c[2 * k + 1]);
    }
    mul_add(odd, x, even)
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
const LN2_HI: f64 = 0.693_147_180_369_123_8;

/// ln 2 − LN2_HI (fdlibm's `ln2LO`).
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;

/// 1022 ln 2 = −ln(f64::MIN_POSITIVE): beyond it e^{−a} is subnormal and [`exp_neg`] returns 0.
pub(crate) const EXP_NEG_MAX: f64 = 708.396_418_532_264_1;

/// Bits of 2⁰: the exponent bias 1023 in the exponent field.
const EXP_BIAS_BITS: u64 = 1023 << 52;

/// Degree of the Taylor polynomial of e^{−f} on |f| ≤ ln2/2: the first neglected term
/// (ln2/2)¹⁴/14! = 4.1e-18 is 0.05 ulp of e^{−f} ≥ 0.707, while degree 12 would leave 1.5 ulp.
const EXP_DEGREE: usize = 13;

/// Coefficients 1/j!, j = 2..=EXP_DEGREE, of R(x) = (e^x − 1 − x)/x² (each correctly rounded: j! is
/// exact in f64).
const EXP_TAYLOR_TAIL: [f64; EXP_DEGREE - 1] = inverse_factorials_from_2();

const fn inverse_factorials_from_2<const N: usize>() -> [f64; N] {
    let mut c = [0.0; N];
    let mut factorial = 2.0;
    let mut j = 0;
    while j < N {
        c[j] = 1.0 / factorial;
        factorial *= (j + 3) as f64;
        j += 1;
    }
    c
}

/// e^{−a} for 0 ≤ a ≤ `a_max`, and 0 beyond, branch-free (`a_max` ≤ 1022 ln 2): with
/// k = round(a log₂e), f = a − k ln 2 (|f| ≤ ln2/2) and x = −f,
/// $$e^{-a}=2^{-k}\,e^{x},\qquad e^{x}\approx1+\big(x+x^2R(x)\big),\quad
///   R(x)=\sum_{j=2}^{13}\frac{x^{j-2}}{j!}.$$
///
/// # Numerics
/// k·LN2_HI is exact and a − k·LN2_HI is exact (Sterbenz), so f carries one rounding; R's rounding
/// enters scaled by x² ≤ 0.12 and the 1 is added last, so e^{x} is within ~0.8 ulp. 2^{−k} is built
/// in the exponent bits from the integer left in the low bits of a·log₂e + 1.5·2⁵². Beyond
/// 1022 ln 2 ≈ 708.4 ([`EXP_NEG_MAX`]) e^{−a} would be subnormal: relative to anything the kernels add
/// it to, such a value is negligible, and subnormal operands would stall the vector units (microcode
/// assists), hence the cut, which callers may put lower where the terms it multiplies are negligible
/// earlier (one select serves both purposes).
///
/// # Accuracy
/// ≤ 2 ulp against a correctly rounded e^{−a} on [0, a_max] (tested densely against `libm::exp`).
#[inline(always)]
pub(crate) fn exp_neg(a: f64, a_max: f64) -> f64 {
    debug_assert!(a_max <= EXP_NEG_MAX, "exp_neg: a_max = {a_max} > 1022 ln 2");
    let t = mul_add(a, LOG2_E, ROUND_MAGIC);
    let k = t - ROUND_MAGIC;
    let x = mul_add(k, LN2_LO, mul_add(k, LN2_HI, -a));
    let p = 1.0 + mul_add(x * x, polynomial(x, &EXP_TAYLOR_TAIL), x);
    let k_bits = t.to_bits().wrapping_sub(ROUND_MAGIC.to_bits());
    let y = p * f64::from_bits(EXP_BIAS_BITS.wrapping_sub(k_bits << 52));
    if a <= a_max { y } else { 0.0 }
}

/// Upper end a = 4 of the interval on which [`boys3_scaled`] is fitted.
pub(crate) const BOYS3_FIT_A_MAX: f64 = 4.0;

/// Coefficients of e^{a}F_3(a) ≈ Σ_k p_k a^k on a ∈ [0, 4]: weighted minimax fit of relative error
/// (Lawson's iteratively reweighted least squares on 150 Chebyshev points, mpmath at 50 digits), with
/// the degree chosen as the smallest reaching 1e-17. Max relative error 6.6e-18 before and 6.8e-17 after
/// rounding the coefficients to f64 (the rounding of p_0 ≈ 1/7). The Taylor series
/// Σ_k (2a)^k/(7·9·…·(2k+7)) needs 29 terms for the same accuracy at a = 4.
const BOYS3_FIT: [f64; 17] = [
    0.14285714285714285,
    0.031746031746031605,
    0.005772005772009346,
    0.0008880008879656301,
    0.00011840011858230456,
    1.3929425125561095e-5,
    1.4662565010719293e-6,
    1.3964171392683257e-7,
    1.214457776872635e-8,
    9.70187174205025e-10,
    7.264202426230737e-11,
    4.6837769455152896e-12,
    4.0386973077904486e-13,
    1.2630574598960594e-15,
    3.8376482374835454e-15,
    -2.033733856720261e-16,
    1.6589636182040123e-17,
];

/// e^{a}F_3(a) for a ∈ [0, 4], branch-free (one polynomial, all coefficients but one positive: no
/// cancellation). Outside [0, 4] the value is meaningless; callers select it away.
///
/// # Accuracy
/// ≤ 1 ulp from the fit plus ~1 ulp of rounding (tested against [`boys`]).
#[inline(always)]
pub(crate) fn boys3_scaled(a: f64) -> f64 {
    polynomial(a, &BOYS3_FIT)
}

/// The interval x ∈ [2, 10] (u = 1/x ∈ [0.1, 0.5]) on which [`x_erfcx_ge2`] is fitted.
pub(crate) const ERFCX_FIT_X_MIN: f64 = 2.0;

/// See [`ERFCX_FIT_X_MIN`]. Beyond x = 10, erfc(x) < 2.1e-45.
pub(crate) const ERFCX_FIT_X_MAX: f64 = 10.0;

/// u = 1/x at x = 2: the fit is a polynomial in s = u − 1/2, expanded about the end where accuracy
/// matters most.
const ERFCX_FIT_U_HI: f64 = 0.5;

/// Coefficients of x·erfcx(x) ≈ Σ_k g_k (u − 1/2)^k, u = 1/x ∈ [0.1, 0.5]: minimax fit (Lawson's
/// iteratively reweighted least squares on 200 Chebyshev points in u, mpmath at 50 digits) of the
/// *absolute error of erfc*, i.e. with weight e^{−x²}u, the degree chosen as the smallest reaching
/// 1e-17. Max |e^{−x²}u·p(u) − erfc(x)| = 5.0e-18 with the f64 coefficients. A uniformly accurate
/// Chebyshev interpolant of erfcx on the same interval would need degree ≳ 30: accuracy is spent only
/// where erfc is not negligible next to 1.
const ERFCX_FIT: [f64; 11] = [
    0.510791352621011,
    -0.16721101041495023,
    -0.03663328574551659,
    0.11896262719662273,
    -0.10875474129813878,
    0.04246334323860402,
    0.03997720599375983,
    -0.11093049239340393,
    0.07953352033773238,
    -0.24910367508332637,
    -0.321290640484961,
];

/// x·erfcx(x) = x e^{x²} erfc(x) from u = 1/x, for x ∈ [2, 10], branch-free, to the accuracy that
/// erfc(x) = e^{−x²}·u·[x erfcx(x)] needs next to 1:
/// $$\big|e^{-x^2}\,u\,\mathrm{x\_erfcx\_ge2}(u)-\operatorname{erfc}(x)\big|\le 10^{-17}$$
/// (relative error ≤ 2e-15 at x = 2, growing as erfc decays). Taking u spares a division where the
/// caller already has 1/x, and leaving the factor u to the caller shortens its dependency chain.
/// Outside the interval the value is meaningless; callers select it away.
#[inline(always)]
pub(crate) fn x_erfcx_ge2(u: f64) -> f64 {
    polynomial(u - ERFCX_FIT_U_HI, &ERFCX_FIT)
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
        // The polynomial leaves 0.05 ulp, its rounding and the reduction ≲ 1 ulp, and libm's exp is
        // itself < 1 ulp from the correctly rounded value: ≤ 2 ulp apart (the contract), tested at
        // 2·10⁶ points covering [0, 1022 ln 2] including the k-boundaries a = (k + ½) ln 2.
        let mut worst = 0;
        let n = 2_000_000;
        for i in 0..=n {
            let a = EXP_NEG_MAX * i as f64 / n as f64;
            worst = worst.max(ulps(exp_neg(a, EXP_NEG_MAX), libm::exp(-a)));
        }
        for k in 0..1022 {
            let a = (k as f64 + 0.5) * std::f64::consts::LN_2;
            for a in [a, a.next_up(), a.next_down()] {
                worst = worst.max(ulps(exp_neg(a, EXP_NEG_MAX), libm::exp(-a)));
            }
        }
        assert!(worst <= 2, "exp_neg differs from libm by {worst} ulp");
        // Exact at 0; zero (not subnormal garbage) beyond 1022 ln 2, and for +∞.
        assert_eq!(exp_neg(0.0, EXP_NEG_MAX).to_bits(), 1f64.to_bits());
        for a in [EXP_NEG_MAX.next_up(), 709.0, 745.2, 1e10, 1e300, f64::INFINITY] {
            assert_eq!(exp_neg(a, EXP_NEG_MAX).to_bits(), 0f64.to_bits(), "a = {a}");
        }
    }

    /// erfc(x)·e^{x²} from libm (scalar reference): x² = hi + lo exactly (fma), and
    /// e^{x²} = e^{hi}(1 + lo), so the rounding of x² (up to 3.5e-15 absolute at x = 7.5) does not
    /// enter; libm's erfc and exp are within ~1 ulp.
    fn erfcx_reference(x: f64) -> f64 {
        let hi = x * x;
        let lo = libm::fma(x, x, -hi);
        libm::erfc(x) * libm::exp(hi) * (1.0 + lo)
    }

    #[test]
    fn x_erfcx_ge2_gives_erfc_to_1e_17() {
        // The fit leaves 5.0e-18 (mpmath); Horner rounding ≲ 1 ulp of e^{−x²}u·p ≤ erfc(2) = 4.7e-3,
        // i.e. ≤ 1e-18; libm's erfc is within an ulp (≤ 1e-18 here): 1e-17 bounds the sum.
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for i in 0..=n {
            let x = ERFCX_FIT_X_MIN + (ERFCX_FIT_X_MAX - ERFCX_FIT_X_MIN) * i as f64 / n as f64;
            let u = 1.0 / x;
            let erfc = libm::exp(-x * x) * u * x_erfcx_ge2(u);
            worst = worst.max((erfc - libm::erfc(x)).abs());
        }
        assert!(worst <= 1e-17, "erfc absolute error {worst:e}");
        // Where erfc matters most (x = 2…3) it is also accurate in relative terms.
        for i in 0..=1000 {
            let x = 2.0 + i as f64 / 1000.0;
            let e = rel_err(x_erfcx_ge2(1.0 / x), x * erfcx_reference(x));
            assert!(e <= 2e-15 * libm::exp(x * x - 4.0), "x {x}: {e:e}");
        }
    }

    #[test]
    fn boys3_scaled_matches_boys() {
        // Fit ≤ 0.6 ulp and Horner ~1 ulp (1.1e-16 against mpmath), times libm's exp (≤ 1 ulp). The
        // reference series' k-th term carries 2k roundings and at a ≤ 4 the terms k ≤ 6 dominate:
        // ≤ 6 ε, plus its e^{−a} and sum (6.4e-16 against mpmath): 10 ε bounds both.
        let mut f = [0.0; 4];
        let mut worst: f64 = 0.0;
        for i in 0..=4000 {
            let a = BOYS3_FIT_A_MAX * i as f64 / 4000.0;
            boys(3, a, &mut f);
            let e = rel_err(libm::exp(-a) * boys3_scaled(a), f[3]);
            worst = worst.max(e);
        }
        assert!(worst <= 10.0 * f64::EPSILON, "{worst:e}");
    }
}

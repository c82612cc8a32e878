//! The Gaussian-regularised kernel, standard-deviation convention (DESIGN §3, the paper's eq. 6):
//! $$G_\sigma(r)=\frac{\operatorname{erf}\!\big(r/(\sqrt2\,\sigma)\big)}{4\pi r},\qquad
//!   -\Delta G_\sigma=\zeta_\sigma=\frac{e^{-\rho^2/2}}{(2\pi)^{3/2}\sigma^3},\qquad\rho=r/\sigma.$$
//!
//! # Radial derivatives
//! With erf(z)/z = (2/√π)∫₀¹e^{−z²t²}dt and a = r²/(2σ²) = ρ²/2, each (1/r)d/dr brings down −t²/σ²:
//! $$D_n(r)=(-1)^n\sqrt{2/\pi}\;\frac{\sigma^{-(2n+1)}}{4\pi}\,F_n(a),\qquad
//!   F_n(a)=\int_0^1t^{2n}e^{-at^2}dt\ \text{(the Boys function)}.$$
//! For large a the same numbers are written in *r-form*, d_n := r^{2n+1} D_n, which never forms
//! σ^{−(2n+1)} (no overflow for tiny σ). The Boys upward recurrence becomes, with
//! c = √(2/π)/(4π) and ρ^{2n+1} = r^{2n+1}σ^{−(2n+1)},
//! $$d_0=\frac{\operatorname{erf}(\sqrt a)}{4\pi},\qquad
//!   d_{n+1}=-\Big[(2n+1)\,d_n-(-1)^n\,c\,\rho^{2n+1}e^{-a}\Big],$$
//! (multiply F_{n+1} = ((2n+1)F_n − e^{−a})/(2a) by (−1)^{n+1} c ρ^{2n+3} and use 2a = ρ²).
//! As ρ → ∞ the e^{−a} terms vanish and d_n → (−1)ⁿ(2n−1)!!/(4π): the singular kernel.
//!
//! # Conventions
//! r = x − y (target minus source); σ is the standard deviation of the Gaussian core; the
//! self-interaction (r = 0) has zero velocity and the finite gradient D_1(0) ε_ijl α_l with
//! D_n(0) = (−1)ⁿ c σ^{−(2n+1)}/(2n+1).
//!
//! References: Winckelmans & Leonard (1993), J. Comput. Phys. 109, 247 (mollified Biot–Savart
//! kernels); Boys (1950), Proc. R. Soc. A 200, 542 (F_n); DESIGN §4.2.

use super::special::{
    ErfcxTable, boys, boys_upward_is_stable, erfcx_ge1_of_inverse, erfcx_table, exp_neg, horner, mul_add,
};
use super::{INV_4PI, Kernel, PairFactors};
use crate::error::FmmError;

/// c = √(2/π)/(4π) = (2π)^{−3/2}: D_n = (−1)ⁿ c σ^{−(2n+1)} F_n(a).
const C_GAUSS: f64 = 0.063_493_635_934_240_97;

/// c·√2 = 1/(2π^{3/2}): with x = √a = ρ/√2, c ρ e^{−a} = C_X x e^{−a}.
const C_X: f64 = 0.089_793_561_062_583_28;

/// The pair hot path uses the Boys form for a < A_SWITCH and the r-form above. The r-form cancels:
/// d_3 = −15 d_0 + (e^{−a} terms), and 15 d_0/|d_3| = 21 at a = 1, 4.3 at a = 2, 2.1 at a = 3
/// (mpmath). At a = 2 that factor is small, while the cancellation-free series below needs only 21
/// terms (17 at a = 1, 25 at a = 3).
const A_SWITCH: f64 = 2.0;

/// Number of terms of the series F_3(a) = e^{−a} Σ_k (2a)^k/(7·9·…·(2k+7)) for a < A_SWITCH:
/// at a = 2 the first neglected term is 4.7e-18 of the sum (< ε/4).
const N_SERIES: usize = 21;

/// Coefficients p_k = 2^k/(7·9·…·(2k+7)) of F_3(a) e^{a} = Σ_k p_k a^k (all positive: no
/// cancellation, unlike the alternating Taylor series Σ (−a)^k/(k!(2k+7)), whose terms at a = 2 sum to
/// 16 times the result).
const BOYS3_SERIES: [f64; N_SERIES] = boys3_series();

const fn boys3_series<const N: usize>() -> [f64; N] {
    let mut c = [0.0; N];
    // 2^k is exact; the denominator is exact while below 2^53 (k ≤ 10), and the rounding of the later
    // ones only touches terms below 1e-9 of the sum.
    let mut numerator = 1.0;
    let mut denominator = 7.0;
    let mut k = 0;
    while k < N {
        c[k] = numerator / denominator;
        numerator *= 2.0;
        denominator *= (2 * k + 9) as f64;
        k += 1;
    }
    c
}

/// Beyond a = A_TAIL the far branch drops the e^{−a} terms: c ρ⁵ e^{−a} ≤ 6e-40 relative to
/// d_3 ≈ −15/(4π) (and e^{−a} erfcx ≤ 4e-45), far below one ulp, and the terms stay free of 0·∞.
const A_TAIL: f64 = 100.0;

/// x = √a at a = A_TAIL, where x is clamped in the far branch.
const X_TAIL: f64 = 10.0;

/// In [`Gaussian::radial_derivatives`] the r-form drops the e^{−a} terms beyond a = 700: for n ≤ 40
/// they are below ρ^{81}e^{−a}/(2n−1)!! < e^{−400} of d_n, and e^{−700} is still a normal number.
const A_TAIL_RADIAL: f64 = 700.0;

/// The Gaussian-regularised kernel G_σ(r) = erf(r/(√2σ))/(4πr) (standard-deviation convention).
///
/// # Example
/// ```
/// use vortex_fmm::{Gaussian, Kernel};
/// let g = Gaussian::new(0.1)?;
/// // Self-interaction: D_1(0) = −√(2/π)/(3·4π σ³), finite.
/// let d1_0 = -(2.0 / std::f64::consts::PI).sqrt() / (3.0 * 4.0 * std::f64::consts::PI * 1e-3);
/// assert!((g.pair_factors(0.0).d1 / d1_0 - 1.0).abs() < 1e-15);
/// // Far from the core (ρ = 20) it is the singular kernel.
/// let r = 2.0;
/// assert!((g.pair_factors(r * r).d1 * 4.0 * std::f64::consts::PI * r.powi(3) + 1.0).abs() < 1e-15);
/// # Ok::<(), vortex_fmm::FmmError>(())
/// ```
#[derive(Clone, Copy)]
pub struct Gaussian {
    /// Core size σ.
    sigma: f64,
    /// 1/(2σ²), so that a = r² · half_inv_sigma2 (saturated at f64::MAX for tiny σ).
    half_inv_sigma2: f64,
    /// 1/(√2σ): x = √a = r/(√2σ) (saturated).
    inv_sqrt2_sigma: f64,
    /// √2σ: 1/x = √2σ/r (saturated).
    sqrt2_sigma: f64,
    /// D_1 = k[0]·3F_1, D_2 = k[1]·5F_2, D_3 = k[2]·F_3 with k = (−c/(3σ³), c/(5σ⁵), −c/σ⁷)
    /// (saturated, so that the r = 0 limit is finite for every σ > 0).
    near_scale: [f64; 3],
    /// Chebyshev table of erfcx, shared by all instances.
    erfcx: &'static ErfcxTable,
}

/// Clamps ±∞ to ±f64::MAX (keeps constants finite where σ^{−7} overflows).
fn saturate(x: f64) -> f64 {
    x.clamp(-f64::MAX, f64::MAX)
}

impl Gaussian {
    /// A Gaussian kernel of core size (standard deviation) σ.
    ///
    /// # Errors
    /// [`FmmError::InvalidCoreSize`] (index 0) unless σ is finite and > 0.
    pub fn new(sigma: f64) -> Result<Gaussian, FmmError> {
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(FmmError::InvalidCoreSize { index: 0, value: sigma });
        }
        let sqrt2 = std::f64::consts::SQRT_2;
        Ok(Gaussian {
            sigma,
            half_inv_sigma2: saturate(0.5 / (sigma * sigma)),
            inv_sqrt2_sigma: saturate(1.0 / (sqrt2 * sigma)),
            sqrt2_sigma: saturate(sqrt2 * sigma),
            near_scale: [
                saturate(-C_GAUSS / 3.0 * libm::pow(sigma, -3.0)),
                saturate(C_GAUSS / 5.0 * libm::pow(sigma, -5.0)),
                saturate(-C_GAUSS * libm::pow(sigma, -7.0)),
            ],
            erfcx: erfcx_table(),
        })
    }

    /// The core size σ.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// a ≤ n_max + 10: D_n = (−1)ⁿ c σ^{−(2n+1)} F_n(a) with F_n from [`boys`].
    fn boys_form(&self, a: f64, out: &mut [f64]) {
        let n_max = out.len() - 1;
        boys(n_max, a, out);
        let inv_sigma = 1.0 / self.sigma;
        let inv_sigma2 = inv_sigma * inv_sigma;
        let mut scale = C_GAUSS * inv_sigma;
        for d in out.iter_mut() {
            *d *= scale;
            scale *= -inv_sigma2;
        }
    }

    /// a > n_max + 10: the r-form d_{n+1} = −(2n+1) d_n + (−1)ⁿ c ρ^{2n+1} e^{−a}, D_n = d_n/r^{2n+1}.
    fn r_form(&self, r2: f64, a: f64, out: &mut [f64]) {
        let r = r2.sqrt();
        let inv_r = 1.0 / r;
        let inv_r2 = inv_r * inv_r;
        // t = (−1)ⁿ c ρ^{2n+1} e^{−a}; for a ≥ A_TAIL_RADIAL it is 0, and ρ (possibly ∞) is not used.
        let tail = a < A_TAIL_RADIAL;
        let rho = if tail { r / self.sigma } else { 0.0 };
        let rho2 = rho * rho;
        let mut t = if tail { C_GAUSS * rho * libm::exp(-a) } else { 0.0 };
        let mut d = libm::erf(a.sqrt()) * INV_4PI;
        let mut inv_r_pow = inv_r;
        for (n, out_n) in out.iter_mut().enumerate() {
            *out_n = d * inv_r_pow;
            d = -((2 * n + 1) as f64) * d + t;
            t *= -rho2;
            inv_r_pow *= inv_r2;
        }
    }

    /// a < A_SWITCH: F_3 = e^{−a} Σ p_k a^k, 5F_2 = 2aF_3 + e^{−a}, 3F_1 = 2aF_2 + e^{−a}.
    #[inline(always)]
    fn pair_factors_boys(&self, a: f64, e: f64) -> PairFactors {
        let two_a = 2.0 * a;
        let f3 = e * horner(a, &BOYS3_SERIES);
        let five_f2 = mul_add(two_a, f3, e);
        let three_f1 = mul_add(two_a * 0.2, five_f2, e);
        PairFactors {
            d1: self.near_scale[0] * three_f1,
            d2: self.near_scale[1] * five_f2,
            d3: self.near_scale[2] * f3,
        }
    }

    /// a ≥ A_SWITCH: the r-form with erf(x) = 1 − e^{−x²} erfcx(x), x = √a = r/(√2σ).
    /// Produces ∞/NaN at r2 = 0 (1/r); the caller's select discards it there.
    #[inline(always)]
    fn pair_factors_r_form(&self, r2: f64, a: f64, e: f64) -> PairFactors {
        let r = r2.sqrt();
        let inv_r = 1.0 / r;
        let x = r * self.inv_sqrt2_sigma;
        let e = if a < A_TAIL { e } else { 0.0 };
        let x = if x < X_TAIL { x } else { X_TAIL };
        let erfc = e * erfcx_ge1_of_inverse(self.sqrt2_sigma * inv_r, self.erfcx);
        let rho2 = 2.0 * x * x;
        let d0 = mul_add(-INV_4PI, erfc, INV_4PI);
        let t1 = C_X * x * e;
        let d1 = t1 - d0;
        let t3 = t1 * rho2;
        let d2 = mul_add(-3.0, d1, -t3);
        let t5 = t3 * rho2;
        let d3 = mul_add(-5.0, d2, t5);
        let inv_r2 = inv_r * inv_r;
        let inv_r3 = inv_r * inv_r2;
        let inv_r5 = inv_r3 * inv_r2;
        PairFactors {
            d1: d1 * inv_r3,
            d2: d2 * inv_r5,
            d3: d3 * (inv_r5 * inv_r2),
        }
    }
}

impl std::fmt::Debug for Gaussian {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gaussian")
            .field("sigma", &self.sigma)
            .finish_non_exhaustive()
    }
}

impl Kernel for Gaussian {
    fn name(&self) -> &'static str {
        "gaussian"
    }

    fn validate(&self) -> Result<(), FmmError> {
        if self.sigma.is_finite() && self.sigma > 0.0 {
            Ok(())
        } else {
            Err(FmmError::InvalidCoreSize {
                index: 0,
                value: self.sigma,
            })
        }
    }

    /// Boys form for a = r²/(2σ²) ≤ n_max + 10, r-form beyond (no overflow for any σ).
    ///
    /// # Accuracy
    /// A few ulps times n (the recurrences' roundings), for every r > 0 where D_n is representable.
    fn radial_derivatives(&self, r2: f64, out: &mut [f64]) {
        if out.is_empty() {
            return;
        }
        let a = 0.5 * (r2 / self.sigma) / self.sigma;
        if boys_upward_is_stable(out.len() - 1, a) {
            self.r_form(r2, a, out);
        } else {
            self.boys_form(a, out);
        }
    }

    /// D_1, D_2, D_3, branch-free: both forms are computed and a < 2 selects the Boys form.
    ///
    /// # Accuracy
    /// Within 1e-14 relative of [`radial_derivatives`](Kernel::radial_derivatives) for every r
    /// (tested for ρ ∈ [1e-8, 1e3]; typically a few ulps); exact limit at r = 0.
    #[inline(always)]
    fn pair_factors(&self, r2: f64) -> PairFactors {
        let a = r2 * self.half_inv_sigma2;
        let e = exp_neg(a);
        let boys_form = self.pair_factors_boys(a, e);
        let r_form = self.pair_factors_r_form(r2, a, e);
        let near = a < A_SWITCH;
        PairFactors {
            d1: if near { boys_form.d1 } else { r_form.d1 },
            d2: if near { boys_form.d2 } else { r_form.d2 },
            d3: if near { boys_form.d3 } else { r_form.d3 },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Singular;
    use crate::kernel::conformance::{ConformanceSpec, FarField, Origin, check};

    fn rel(got: f64, want: f64) -> f64 {
        if got == want { 0.0 } else { ((got - want) / want).abs() }
    }

    fn as_array(f: PairFactors) -> [f64; 3] {
        [f.d1, f.d2, f.d3]
    }

    fn reference(g: &Gaussian, r2: f64) -> [f64; 3] {
        let mut d = [0.0; 4];
        g.radial_derivatives(r2, &mut d);
        [d[1], d[2], d[3]]
    }

    #[test]
    fn new_rejects_bad_core_sizes() {
        for s in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                Gaussian::new(s),
                Err(FmmError::InvalidCoreSize { index: 0, .. })
            ));
        }
        assert_eq!(Gaussian::new(0.25).map(|g| g.sigma()), Ok(0.25));
    }

    #[test]
    fn boys3_series_truncation_is_below_a_quarter_ulp() {
        // The first neglected coefficient p_N a^N at a = A_SWITCH, relative to the sum.
        let next: [f64; N_SERIES + 1] = boys3_series();
        let sum = horner(A_SWITCH, &BOYS3_SERIES);
        assert!(next[N_SERIES] * A_SWITCH.powi(N_SERIES as i32) < 0.25 * f64::EPSILON * sum);
    }

    #[test]
    fn pair_factors_match_boys_reference() {
        // The reference (series + downward recurrence, n ≤ 3) is within a few ulps. pair_factors
        // adds exp_neg (≤ 2 ulp), the series (~1 ulp) and, in the r-form, the cancellation
        // 15 d_0/|d_3| ≤ 4.3 acting on ~5 ulp of rounding in erfc, x and ρ^5: ≤ 25 ulp ≈ 5.6e-15.
        // σ = 2^k makes a = r²/(2σ²) exact in both, so their inputs agree.
        const TOL: f64 = 1e-14;
        let mut worst = [0.0f64; 3];
        for sigma in [1.0, 0.5, 2f64.powi(-10), 2f64.powi(12)] {
            let g = Gaussian::new(sigma).unwrap();
            let mut rhos: Vec<f64> = (0..=220).map(|i| 1e-8 * 10f64.powf(i as f64 * 0.05)).collect();
            rhos.extend((0..2000).map(|i| 1.0 + 1e-3 * i as f64));
            for rho in rhos {
                let r2 = (rho * sigma) * (rho * sigma);
                let got = as_array(g.pair_factors(r2));
                let want = reference(&g, r2);
                for n in 0..3 {
                    let e = rel(got[n], want[n]);
                    worst[n] = worst[n].max(e);
                    assert!(
                        e <= TOL,
                        "σ {sigma}, ρ {rho}: D_{} {:e} vs {:e} ({e:e})",
                        n + 1,
                        got[n],
                        want[n]
                    );
                }
            }
        }
        assert!(worst.iter().all(|&w| w <= TOL), "{worst:?}");
    }

    #[test]
    fn pair_factors_continuous_across_switch() {
        // Both forms are accurate to ≤ 25 ulp at a = 2 (see above), so they agree to 1e-14.
        let g = Gaussian::new(1.0).unwrap();
        let r2 = 2.0 * A_SWITCH;
        let below = as_array(g.pair_factors(r2.next_down()));
        let above = as_array(g.pair_factors(r2));
        for n in 0..3 {
            assert!(
                rel(below[n], above[n]) <= 1e-14,
                "D_{}: {:e} vs {:e}",
                n + 1,
                below[n],
                above[n]
            );
        }
    }

    #[test]
    fn origin_limit_is_exact() {
        // D_n(0) = (−1)ⁿ c σ^{−(2n+1)}/(2n+1): pow (< 1 ulp), two constant roundings, F_n(0) products
        // (2 ulp): 4 ε.
        for sigma in [1.0, 0.1, 3.7e-3, 42.0] {
            let g = Gaussian::new(sigma).unwrap();
            let got = as_array(g.pair_factors(0.0));
            for n in 1..=3 {
                let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
                let want =
                    sign * (2.0 / std::f64::consts::PI).sqrt() * INV_4PI / sigma.powi(2 * n + 1) / (2 * n + 1) as f64;
                assert!(rel(got[n as usize - 1], want) <= 4.0 * f64::EPSILON, "σ {sigma}, n {n}");
            }
        }
    }

    #[test]
    fn far_field_is_singular() {
        // Beyond ρ = 10 the e^{−ρ²/2} terms are below c ρ⁵ e^{−50}/(15/4π) = 1e-17 (n ≤ 3), and beyond
        // ρ = 15 below e^{−46} for n ≤ 23; what is left is the rounding of both recurrences:
        // 1e-14 for n ≤ 3 (pair factors, ~6 ulp each side) and 2e-14 for n ≤ 23 (radial, n ulps).
        let g = Gaussian::new(0.3).unwrap();
        for rho in [10.0, 12.5, 20.0, 100.0, 1e3, 1e6] {
            let r2 = (rho * 0.3) * (rho * 0.3);
            let got = as_array(g.pair_factors(r2));
            let want = as_array(Singular.pair_factors(r2));
            for n in 0..3 {
                assert!(rel(got[n], want[n]) <= 1e-14, "ρ {rho}, D_{}", n + 1);
            }
            if rho >= 15.0 {
                let (mut dg, mut ds) = ([0.0; 24], [0.0; 24]);
                g.radial_derivatives(r2, &mut dg);
                Singular.radial_derivatives(r2, &mut ds);
                for n in 0..24 {
                    assert!(rel(dg[n], ds[n]) <= 2e-14, "ρ {rho}, D_{n}: {:e} vs {:e}", dg[n], ds[n]);
                }
            }
        }
    }

    #[test]
    fn tiny_sigma_is_singular_without_overflow() {
        // σ = 1e-10 r: a = 5e19, all e^{−a} terms are exactly 0, erf = 1: same recurrences as the
        // singular kernel, within a few ulps (8 ε for n ≤ 3, 4(n+2) ε for the radial sequence).
        for (sigma, r) in [(1e-10, 1.0), (1e-200, 1.0), (1e-200, 1e-150), (f64::MIN_POSITIVE, 1e3)] {
            let g = Gaussian::new(sigma).unwrap();
            let r2 = r * r;
            let got = as_array(g.pair_factors(r2));
            let want = as_array(Singular.pair_factors(r2));
            for n in 0..3 {
                assert!(rel(got[n], want[n]) <= 8.0 * f64::EPSILON, "σ {sigma}, D_{}", n + 1);
            }
            let (mut dg, mut ds) = ([0.0; 24], [0.0; 24]);
            g.radial_derivatives(r2, &mut dg);
            Singular.radial_derivatives(r2, &mut ds);
            for n in 0..24 {
                assert!(dg[n].is_finite(), "σ {sigma}: D_{n} = {}", dg[n]);
                assert!(
                    rel(dg[n], ds[n]) <= 4.0 * (n + 2) as f64 * f64::EPSILON,
                    "σ {sigma}, D_{n}"
                );
            }
            // The r = 0 limit overflows for σ < 1e-44; it saturates and stays finite.
            assert!(as_array(g.pair_factors(0.0)).iter().all(|d| d.is_finite()));
        }
    }

    #[test]
    fn huge_sigma_is_finite_and_near_the_origin_limit() {
        // σ = 1e4 r: a = 5e-9, D_n(r) = D_n(0)(1 − (2n+1)a/(2n+3) + …): within 1e-8 of the limit.
        for (sigma, r) in [(1e4, 1.0), (1e150, 1.0), (1e300, 1e-10)] {
            let g = Gaussian::new(sigma).unwrap();
            let at_r = as_array(g.pair_factors(r * r));
            let at_0 = as_array(g.pair_factors(0.0));
            let mut d = [0.0; 24];
            g.radial_derivatives(r * r, &mut d);
            assert!(d.iter().all(|v| v.is_finite()));
            for n in 0..3 {
                assert!(at_r[n].is_finite());
                if at_0[n] != 0.0 {
                    assert!(rel(at_r[n], at_0[n]) <= 1e-8, "σ {sigma}, D_{}", n + 1);
                }
            }
        }
    }

    #[test]
    fn minus_laplacian_is_the_gaussian_vorticity() {
        // −ΔG = −(3D_1 + r²D_2) = c σ^{−3}(3F_1 − 2aF_2) = (2π)^{−3/2} σ^{−3} e^{−a}. The difference
        // cancels for large ρ, so it is compared to the size of the terms: 1e-14 (3|D_1| + r²|D_2|),
        // a few ulps of the larger term.
        let sigma = 0.7;
        let g = Gaussian::new(sigma).unwrap();
        for i in 0..=160 {
            let rho = 0.05 * i as f64;
            let r2 = (rho * sigma) * (rho * sigma);
            let zeta = C_GAUSS / sigma.powi(3) * libm::exp(-0.5 * rho * rho);
            let f = g.pair_factors(r2);
            let mut d = [0.0; 3];
            g.radial_derivatives(r2, &mut d);
            for (d1, d2) in [(f.d1, f.d2), (d[1], d[2])] {
                let lap = -(3.0 * d1 + r2 * d2);
                let scale = 3.0 * d1.abs() + r2 * d2.abs();
                assert!((lap - zeta).abs() <= 1e-14 * scale, "ρ {rho}: {lap:e} vs {zeta:e}");
            }
        }
    }

    #[test]
    fn conformance_several_core_sizes_and_length_scales() {
        for l in [1e-2, 1.0, 1e2] {
            for sigma_over_l in [1e-3, 0.1, 1.0, 30.0] {
                let g = Gaussian::new(sigma_over_l * l).unwrap();
                let spec = ConformanceSpec {
                    origin: Origin::Regular,
                    // At r_max = 100 l, ρ ≥ 100 for σ ≤ l: D_0·4πr = erf(ρ/√2) = 1 to the rounding
                    // of 1/√r² (2 ε); for σ = 30 l, ρ = 3.3 and G is not yet Coulombic.
                    far_field: if sigma_over_l <= 1.0 {
                        FarField::Coulomb {
                            rel_tol: 4.0 * f64::EPSILON,
                        }
                    } else {
                        FarField::Unchecked
                    },
                    // See pair_factors_match_boys_reference.
                    rel_tol: 1e-14,
                    ..ConformanceSpec::for_length_scale(l)
                };
                let report = check(&g, &spec).unwrap_or_else(|e| panic!("σ/l {sigma_over_l}: {e}"));
                assert!(report.pair_factors_max_rel <= 1e-14);
            }
        }
    }
}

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
//! # Pair factors (the P2P hot path)
//! D_3 in both forms, selected on a < 4 without branches: the Boys form from a polynomial fit of
//! e^{a}F_3(a) and a branch-free e^{−a}, the r-form from a fit of x e^{x²} erfc(x) (see `special`).
//! D_2 and D_1 then follow from the downward recurrence D_n = (k_n e^{−a} − r² D_{n+1})/(2n+1),
//! k_n = (−1)ⁿ c σ^{−(2n+1)}, valid and cancellation-free for every a.
//!
//! # Conventions
//! r = x − y (target minus source); σ is the standard deviation of the Gaussian core; the
//! self-interaction (r = 0) has zero velocity and the finite gradient D_1(0) ε_ijl α_l with
//! D_n(0) = (−1)ⁿ c σ^{−(2n+1)}/(2n+1).
//!
//! References: Winckelmans & Leonard (1993), J. Comput. Phys. 109, 247 (mollified Biot–Savart
//! kernels); Boys (1950), Proc. R. Soc. A 200, 542 (F_n); DESIGN §4.2.

use super::special::{
    BOYS3_FIT_A_MAX, ERFCX_FIT_X_MAX, ERFCX_FIT_X_MIN, boys, boys_upward_is_stable, boys3_scaled, exp_neg, mul_add,
    x_erfcx_ge2,
};
use super::{INV_4PI, Kernel, PairFactorLanes, PairFactors, Singular};
use crate::direct::{LANES, max_lanes, min_lanes};
use crate::error::FmmError;

/// c = √(2/π)/(4π) = (2π)^{−3/2}: D_n = (−1)ⁿ c σ^{−(2n+1)} F_n(a).
const C_GAUSS: f64 = 0.063_493_635_934_240_97;

/// c·√2 = 1/(2π^{3/2}): with x = √a = ρ/√2, c ρ e^{−a} = C_X x e^{−a}.
const C_X: f64 = 0.089_793_561_062_583_28;

/// The pair hot path takes D_3 from the Boys form for a < A_SWITCH and from the r-form beyond. The
/// r-form cancels: d_3 = −15 d_0 + (e^{−a} terms), and 15 d_0/|d_3| = 21 at a = 1, 4.3 at a = 2 and
/// 1.5 at a = 4 (mpmath); at a = 4 the error of the r-form is hardly amplified, and the
/// cancellation-free F_3 = e^{−a}·[e^{a}F_3] needs a degree-16 polynomial ([`boys3_scaled`]).
const A_SWITCH: f64 = BOYS3_FIT_A_MAX;

/// Beyond a = A_TAIL the far branch drops the e^{−a} terms: c ρ⁵ e^{−a} ≤ 6e-40 relative to
/// d_3 ≈ −15/(4π) (and erfc(10) = 2e-45), far below one ulp, and the terms stay free of 0·∞.
const A_TAIL: f64 = ERFCX_FIT_X_MAX * ERFCX_FIT_X_MAX;

/// 1/5 and 1/3 (rounded) for the pair recurrence.
const ONE_FIFTH: f64 = 0.2;

/// See [`ONE_FIFTH`].
const ONE_THIRD: f64 = 1.0 / 3.0;

/// x = √a at a = A_TAIL, where x is clamped in the far branch.
const X_TAIL: f64 = ERFCX_FIT_X_MAX;

// The r-form uses x_erfcx_ge2 on exactly x ∈ [√A_SWITCH, √A_TAIL], where it is fitted.
const _: () = assert!(ERFCX_FIT_X_MIN * ERFCX_FIT_X_MIN == A_SWITCH);

/// In [`Gaussian::radial_derivatives`] and the scaled sequence the r-form drops the e^{−a} terms beyond a = 700: for n ≤ 40
/// they are below ρ^{81}e^{−a}/(2n−1)!! < e^{−400} of d_n, and e^{−700} is still a normal number.
const A_TAIL_RADIAL: f64 = 700.0;

/// The Gaussian-regularised kernel G_σ(r) = erf(r/(√2σ))/(4πr) (standard-deviation convention).
///
/// # Range
/// Any finite σ > 0. Where σ^{−7} overflows (σ ≲ 1e-44) the r = 0 limit D_3(0) ∝ σ^{−7} is not
/// representable; `pair_factors` then saturates it at ±f64::MAX (finite), and is exact again as soon
/// as D_n(r) itself is representable.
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
    /// (k_1/3, k_2/5, k_3) with k_n = (−1)ⁿ c σ^{−(2n+1)}, the constants of the pair recurrence
    /// (saturated, so that the r = 0 limit is finite for every σ > 0).
    k_over_odd: [f64; 3],
}

/// Clamps ±∞ to ±f64::MAX (keeps constants finite where σ^{−7} overflows).
fn saturate(x: f64) -> f64 {
    x.clamp(-f64::MAX, f64::MAX)
}

impl Gaussian {
    /// A Gaussian kernel of core size (standard deviation) σ.
    ///
    /// Any finite σ > 0 is accepted, but where the core matters (pairs within about 8σ) the
    /// factors σ⁻³ … σ⁻⁷ under- or overflow outside about 1e-40 ≤ σ ≤ 1e40: rescale the length
    /// unit there. A tiny σ with ordinary distances is the singular limit and is exact.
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
            k_over_odd: [
                saturate(-C_GAUSS / 3.0 * libm::pow(sigma, -3.0)),
                saturate(C_GAUSS / 5.0 * libm::pow(sigma, -5.0)),
                saturate(-C_GAUSS * libm::pow(sigma, -7.0)),
            ],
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

    /// a > n_max + 10: the r-form d_0 = erf(√a)/(4π), d_{n+1} = −(2n+1) d_n + (−1)ⁿ c ρ^{2n+1} e^{−a}.
    fn scaled_r_form(&self, r2: f64, a: f64, out: &mut [f64]) {
        // t = (−1)ⁿ c ρ^{2n+1} e^{−a}; for a ≥ A_TAIL_RADIAL it is 0, and ρ (possibly ∞) is not used.
        let tail = a < A_TAIL_RADIAL;
        let rho = if tail { r2.sqrt() / self.sigma } else { 0.0 };
        let rho2 = rho * rho;
        let mut t = if tail { C_GAUSS * rho * libm::exp(-a) } else { 0.0 };
        let mut d = libm::erf(a.sqrt()) * INV_4PI;
        for (n, out_n) in out.iter_mut().enumerate() {
            *out_n = d;
            d = -((2 * n + 1) as f64) * d + t;
            t *= -rho2;
        }
    }

    /// a ≤ n_max + 10: d_n = (−1)ⁿ c ρ^{2n+1} F_n(a), with ρ² = 2a ≤ 2(n_max + 10) (no overflow).
    fn scaled_boys_form(&self, r2: f64, a: f64, out: &mut [f64]) {
        boys(out.len() - 1, a, out);
        let rho = r2.sqrt() / self.sigma;
        let rho2 = rho * rho;
        let mut scale = C_GAUSS * rho;
        for d in out.iter_mut() {
            *d *= scale;
            scale *= -rho2;
        }
    }

    /// D_2 and D_1 from D_3 by the downward recurrence D_n = (k_n e^{−a} − r² D_{n+1})/(2n+1).
    #[inline(always)]
    fn pair_recurrence(&self, r2: f64, e: f64, d3: f64) -> PairFactors {
        let [k1_over_3, k2_over_5, _] = self.k_over_odd;
        let d2 = mul_add(-ONE_FIFTH * r2, d3, k2_over_5 * e);
        let d1 = mul_add(-ONE_THIRD * r2, d2, k1_over_3 * e);
        PairFactors { d1, d2, d3 }
    }

    /// D_3 for a ≥ A_SWITCH in r-form, d_3 = r⁷D_3 = T(15 + 5ρ² + ρ⁴) − 15 d_0 with T = c ρ e^{−a},
    /// ρ² = 2a, and d_0 = (1 − e^{−a}erfcx(x))/(4π), x = √a = r/(√2σ), erfcx = u·g(u), u = 1/x:
    /// $$r^7D_3=\beta+\alpha\,g(u),\qquad\beta=T(15+10a+4a^2)-\tfrac{15}{4\pi},\quad
    ///   \alpha=\tfrac{15}{4\pi}e^{-a}u.$$
    /// 1/r = √r²/r² runs the square root and the division side by side. Produces ∞/NaN at r2 = 0
    /// and meaningless values for a < A_SWITCH; the caller's select discards them. `e` must already
    /// be 0 for a > A_TAIL, so that a and x may be clamped there.
    #[inline(always)]
    fn d3_r_form(&self, r2: f64, a: f64, e: f64) -> f64 {
        let inv_r2 = 1.0 / r2;
        let r = r2.sqrt();
        let inv_r = r * inv_r2;
        let inv_r7 = inv_r * inv_r2 * (inv_r2 * inv_r2);
        let x = r * self.inv_sqrt2_sigma;
        let x = if x < X_TAIL { x } else { X_TAIL };
        let a = if a < A_TAIL { a } else { A_TAIL };
        let u = self.sqrt2_sigma * inv_r;
        let t = C_X * x * e;
        let beta = mul_add(t, mul_add(a, mul_add(a, 4.0, 10.0), 15.0), -15.0 * INV_4PI);
        let alpha = 15.0 * INV_4PI * e * u;
        mul_add(x_erfcx_ge2(u), alpha, beta) * inv_r7
    }
}

impl std::fmt::Debug for Gaussian {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gaussian")
            .field("sigma", &self.sigma)
            .finish_non_exhaustive()
    }
}

/// Separation, in core sizes, beyond which a particle pair's velocity, gradient and dipole
/// gradient under G_σ equal the singular kernel's to a relative 1e-13, 2e-12 and 3e-11: the pair
/// factors D_1, D_2, D_3 differ by erfc(ρ/√2) and ρ^(2n−1) e^{−ρ²/2} terms, 8.2e-14, 1.8e-12 and
/// 2.4e-11 relative at ρ = 8 and falling faster than e^{−ρ²/2} beyond (test
/// `singular_factors_beyond_the_switch_are_within_their_bounds`).
///
/// The FMM expands the singular kernel for cell pairs whose closest particles are this far apart,
/// and its series converges to the singular interaction of those particles, so the switch adds at
/// most these relative amounts per particle pair, whatever the order. (The radial derivatives of
/// higher order differ by more, about ρ^(2n−1) e^{−ρ²/2}/(2n−1)!!: 2e-7 at n = 8 and 2e-2 at
/// n = 23 for ρ = 8, but they only shape the truncated series, not its limit.) Until 2026-12-18
/// the switch was at 10σ, where every derivative up to order 23 agreed to 2e-12; 8σ gave the same
/// errors to three digits and 0–14 % shorter evaluations at N = 1e5 (15–18 % for the VPM step;
/// validation/README.md), mostly through more source chunks of the near field taking the cheaper
/// singular pair factors.
pub(crate) const SINGULAR_BEYOND_SIGMAS: f64 = 8.0;

/// The largest relative difference between the Gaussian's pair factors D_1, D_2, D_3 at ρ = r/σ
/// and the singular ones (that of D_3; D_2 lacks its ρ⁵ term, D_1 its ρ³ and ρ⁵ terms):
/// $$b(\rho)=\operatorname{erfc}\!\big(\rho/\sqrt2\big)+\sqrt{2/\pi}\;e^{-\rho^2/2}
///   \Big(\rho+\frac{\rho^3}{3}+\frac{\rho^5}{15}\Big),$$
/// from the r-form recurrence (module doc): d_3 = −(15/4π)(1 − b) against the singular −15/(4π).
/// Returned as b/(1 − b), the difference relative to the Gaussian's own value. b′(ρ) =
/// −√(2/π) e^{−ρ²/2} ρ⁶/15 < 0, so b falls monotonically from 1 at ρ = 0.
fn singular_mismatch(rho: f64) -> f64 {
    let rho2 = rho * rho;
    let poly = rho * (1.0 + rho2 * (1.0 / 3.0 + rho2 / 15.0));
    let b = libm::erfc(rho * std::f64::consts::FRAC_1_SQRT_2)
        + (2.0 / std::f64::consts::PI).sqrt() * libm::exp(-0.5 * rho2) * poly;
    b / (1.0 - b)
}

impl Kernel for Gaussian {
    fn name(&self) -> &'static str {
        "gaussian"
    }

    fn singular_beyond(&self) -> Option<f64> {
        Some(SINGULAR_BEYOND_SIGMAS * self.sigma)
    }

    /// σ: G_σ(r) = erf(r/√2σ)/(4πr) = G_1(r/σ)/σ.
    fn core_size(&self) -> Option<f64> {
        Some(self.sigma)
    }

    /// The smallest ρσ with b(ρ) ≤ rel, by bisection, capped at 8σ, where b(ρ) =
    /// erfc(ρ/√2) + √(2/π) e^{−ρ²/2}(ρ + ρ³/3 + ρ⁵/15) bounds the relative differences of D_1,
    /// D_2, D_3 from the singular factors (decreasing in ρ): 5.47σ for rel = 1e-4, 6.76σ for
    /// 1e-7, and the cap for rel ≤ 2.4e-11. A `rel` that is not a positive number gets the cap.
    fn singular_beyond_within(&self, rel: f64) -> Option<f64> {
        if !(rel > singular_mismatch(SINGULAR_BEYOND_SIGMAS)) {
            return self.singular_beyond();
        }
        let (mut lo, mut hi) = (0.0, SINGULAR_BEYOND_SIGMAS);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if singular_mismatch(mid) <= rel {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Some(hi * self.sigma)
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
            self.scaled_r_form(r2, a, out);
            let inv_r2 = 1.0 / r2;
            let mut inv_r_pow = r2.sqrt() * inv_r2;
            for d in out.iter_mut() {
                *d *= inv_r_pow;
                inv_r_pow *= inv_r2;
            }
        } else {
            self.boys_form(a, out);
        }
    }

    /// d_n = r^{2n+1} D_n: (−1)ⁿ c ρ^{2n+1} F_n(a) for a ≤ n_max + 10, the r-form beyond; never
    /// forms r^{±(2n+1)} or σ^{−(2n+1)}, so it neither overflows nor underflows for any r/σ (beyond
    /// the genuine underflow of ρ^{2n+1} F_n for ρ → 0).
    fn scaled_radial_derivatives(&self, r2: f64, out: &mut [f64]) {
        if out.is_empty() {
            return;
        }
        let a = 0.5 * (r2 / self.sigma) / self.sigma;
        if boys_upward_is_stable(out.len() - 1, a) {
            self.scaled_r_form(r2, a, out);
        } else {
            self.scaled_boys_form(r2, a, out);
        }
    }

    /// D_1, D_2, D_3, branch-free. D_3 is computed in both forms and a < 4 selects the Boys form
    /// D_3 = k_3 e^{−a}·[e^{a}F_3(a)] (a fitted polynomial) over the r-form; D_2 and D_1 follow from
    /// the downward recurrence written for D_n (multiply F_n = (2aF_{n+1} + e^{−a})/(2n+1) by k_n,
    /// k_n/k_{n+1} = −σ²):
    /// $$D_n=\frac{k_n e^{-a}-r^2D_{n+1}}{2n+1},\qquad k_n=(-1)^n c\,\sigma^{-(2n+1)},$$
    /// whose two terms always have the same sign (no cancellation, for every a) and which reduces to
    /// the singular D_n = −r²D_{n+1}/(2n+1) where e^{−a} = 0.
    ///
    /// # Accuracy
    /// Within 1e-14 relative of [`radial_derivatives`](Kernel::radial_derivatives) for every r
    /// (tested for ρ ∈ [1e-8, 1e3]; typically a few ulps); exact limit at r = 0.
    #[inline(always)]
    fn pair_factors(&self, r2: f64) -> PairFactors {
        let a = r2 * self.half_inv_sigma2;
        // The e^{−a} terms are dropped beyond A_TAIL.
        let e = exp_neg(a, A_TAIL);
        let d3_boys = self.k_over_odd[2] * e * boys3_scaled(a);
        let d3_r = self.d3_r_form(r2, a, e);
        let d3 = if a < A_SWITCH { d3_boys } else { d3_r };
        self.pair_recurrence(r2, e, d3)
    }

    /// Per chunk, the one form all its lanes need: the Boys form when every a < A_SWITCH, the
    /// r-form when every a ≥ A_SWITCH, the singular kernel when every separation is at least the
    /// caller's switch (`SINGULAR_BEYOND_SIGMAS` = 8σ by default, where the two agree to the bounds
    /// stated there; [`singular_beyond_within`](Kernel::singular_beyond_within) otherwise), and both
    /// forms with a per-lane select otherwise. Neighbouring sources
    /// share a chunk, so most chunks take one form and skip the other's work.
    #[inline(always)]
    fn has_chunk_forms(&self) -> bool {
        true
    }

    #[inline(always)]
    fn pair_factor_lanes(&self, r2: &[f64; LANES], singular_r2: f64) -> PairFactorLanes {
        let a: [f64; LANES] = std::array::from_fn(|l| r2[l] * self.half_inv_sigma2);
        // Rounding is monotone, so min/max of the lanes' a are those of r2 scaled: the same bits.
        let lo_r2 = min_lanes(r2);
        let lo = lo_r2 * self.half_inv_sigma2;
        let hi = max_lanes(r2) * self.half_inv_sigma2;
        let mut out = PairFactorLanes::default();
        let mut put = |l: usize, f: PairFactors| {
            out.d1[l] = f.d1;
            out.d2[l] = f.d2;
            out.d3[l] = f.d3;
        };
        // r2 > 0 as well: a switch that underflowed to 0 (σ ≲ 1e-155) must not drop the
        // self-interaction's finite gradient.
        if lo_r2 >= singular_r2 && lo_r2 > 0.0 {
            for l in 0..LANES {
                put(l, Singular.pair_factors(r2[l]));
            }
        } else if hi < A_SWITCH {
            for l in 0..LANES {
                let e = exp_neg(a[l], A_TAIL);
                let d3 = self.k_over_odd[2] * e * boys3_scaled(a[l]);
                put(l, self.pair_recurrence(r2[l], e, d3));
            }
        } else if lo >= A_SWITCH {
            for l in 0..LANES {
                let e = exp_neg(a[l], A_TAIL);
                let d3 = self.d3_r_form(r2[l], a[l], e);
                put(l, self.pair_recurrence(r2[l], e, d3));
            }
        } else {
            for l in 0..LANES {
                put(l, self.pair_factors(r2[l]));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::conformance::{ConformanceSpec, FarField, Origin, check};
    use crate::kernel::{Singular, switch_r2};

    fn rel(got: f64, want: f64) -> f64 {
        let diff = (got - want).abs();
        if diff == 0.0 { 0.0 } else { diff / want.abs() }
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
    fn pair_factors_match_boys_reference() {
        // The reference (series + downward recurrence, n ≤ 3) is within a few ulps. pair_factors
        // adds exp_neg (≤ 2 ulp), the fitted polynomial (~1 ulp) and, in the r-form, the cancellation
        // 15 d_0/|d_3| ≤ 1.5 acting on ~5 ulp of rounding in erfc, x, ρ⁵ and 1/r⁷, with ρ and a
        // rounded separately: ≤ 20 ulp ≈ 4.4e-15 before the reference's own few ulps.
        // σ = 2^k makes a = r²/(2σ²) exact in both, so their inputs agree.
        const TOL: f64 = 1e-14;
        let mut worst = [0.0f64; 3];
        for sigma in [1.0, 0.5, 2f64.powi(-10), 2f64.powi(12)] {
            let g = Gaussian::new(sigma).unwrap();
            let mut rhos: Vec<f64> = (0..=220).map(|i| 1e-8 * 10f64.powf(i as f64 * 0.05)).collect();
            rhos.extend((0..4000).map(|i| 1.0 + 1e-3 * i as f64));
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
    fn singular_factors_beyond_the_switch_are_within_their_bounds() {
        let g = Gaussian::new(0.3).unwrap();
        let mut worst = [0.0f64; 3];
        for i in 0..=400 {
            let rho = SINGULAR_BEYOND_SIGMAS + 0.05 * i as f64;
            let r2 = (rho * 0.3) * (rho * 0.3);
            let got = as_array(Singular.pair_factors(r2));
            let want = reference(&g, r2);
            for n in 0..3 {
                worst[n] = worst[n].max(rel(got[n], want[n]));
            }
        }
        // The bounds of `SINGULAR_BEYOND_SIGMAS`' doc: the analytic differences at ρ = 8 (8.2e-14,
        // 1.8e-12, 2.4e-11), with room for the reference's own rounding.
        assert!(worst[0] < 1e-13 && worst[1] < 2e-12 && worst[2] < 3e-11, "{worst:?}");
        // And they are not far below them: the switch is not needlessly far out.
        assert!(worst[2] > 1e-11, "{worst:?}");
    }

    #[test]
    fn switch_within_a_tolerance_meets_it_and_no_more() {
        // The switch for rel must keep the singular factors within rel of the Gaussian reference
        // (the Boys-function quadrature, a few ulps) at and beyond it, and be the nearest such
        // distance: 1 % closer in, D_3 must already differ by more than rel (b′ < 0 and
        // b(0.99ρ)/b(ρ) ≥ 1.4 for ρ ≥ 4, so this is no rounding question).
        let sigma = 0.3;
        let g = Gaussian::new(sigma).unwrap();
        let differences = |rho: f64| {
            let r2 = (rho * sigma) * (rho * sigma);
            let (got, want) = (as_array(Singular.pair_factors(r2)), reference(&g, r2));
            [0, 1, 2].map(|n| rel(got[n], want[n]))
        };
        for rel_tol in [1e-2, 1e-4, 1e-7, 1e-10] {
            let rho = g.singular_beyond_within(rel_tol).unwrap() / sigma;
            assert!(rho < SINGULAR_BEYOND_SIGMAS, "{rel_tol:e}: {rho}");
            for k in 0..40 {
                let d = differences(rho * (1.0 + 0.01 * k as f64));
                // 1e-14: the rounding of the two factors compared (a few ulps each).
                assert!(
                    d.iter().all(|&v| v <= rel_tol + 1e-14),
                    "{rel_tol:e} at {rho}σ + {k} %: {d:?}"
                );
            }
            assert!(
                differences(0.99 * rho)[2] > rel_tol,
                "{rel_tol:e}: not the nearest, {rho}"
            );
        }
        // The values the docs quote.
        let at = |rel_tol: f64| g.singular_beyond_within(rel_tol).unwrap() / sigma;
        assert!(
            (at(1e-4) - 5.47).abs() < 0.01 && (at(1e-7) - 6.76).abs() < 0.01,
            "{} {}",
            at(1e-4),
            at(1e-7)
        );
        // Never beyond the default switch; tolerances below its bound, or not positive numbers,
        // get the default.
        for rel_tol in [1e-11, 1e-20, 0.0, -1.0, f64::NAN] {
            assert_eq!(g.singular_beyond_within(rel_tol), g.singular_beyond(), "{rel_tol:e}");
        }
    }

    #[test]
    fn pair_factor_lanes_take_each_form_and_equal_per_lane() {
        // Each pure form is the per-lane formula itself (the Boys or the r-form branch of the
        // select), so those chunks agree bitwise; the singular form differs from the Gaussian's by
        // the dropped terms, ≤ 2e-19 relative beyond 10σ (these lanes are all beyond 10σ), i.e.
        // within rounding: 4 ulp covers the two different operation sequences.
        let g = Gaussian::new(0.7).unwrap();
        let s2 = 0.49;
        let boys: [f64; LANES] = std::array::from_fn(|l| s2 * (0.05 + 0.9 * l as f64));
        let r_form: [f64; LANES] = std::array::from_fn(|l| s2 * (8.0 + 11.0 * l as f64));
        let singular: [f64; LANES] = std::array::from_fn(|l| s2 * (100.0 + 300.0 * l as f64));
        let mixed: [f64; LANES] = std::array::from_fn(|l| s2 * [0.0, 3.0, 9.0, 150.0, 7.9, 8.1, 1e4, 0.5][l]);
        for (name, r2, tol) in [
            ("boys", boys, 0.0),
            ("r-form", r_form, 0.0),
            ("singular", singular, 4.0 * f64::EPSILON),
            ("mixed", mixed, 0.0),
        ] {
            let lanes = g.pair_factor_lanes(&r2, switch_r2(g.singular_beyond()));
            for l in 0..LANES {
                let f = g.pair_factors(r2[l]);
                for (got, want) in [(lanes.d1[l], f.d1), (lanes.d2[l], f.d2), (lanes.d3[l], f.d3)] {
                    assert!(rel(got, want) <= tol, "{name} lane {l}: {got:e} vs {want:e}");
                }
            }
        }
    }

    #[test]
    fn core_size_family_obeys_the_scaling_law() {
        // D_n(r; σ_p) = λ^(2n+1) D_n(λ r; σ), λ = σ/σ_p: what the pair loop uses for
        // per-particle core sizes. Both sides are within 1e-14 relative of the exact factors
        // (`pair_factors` accuracy), and the scaling adds three roundings: 5e-14.
        let g = Gaussian::new(0.7).expect("valid sigma");
        assert_eq!(g.core_size().map(f64::to_bits), Some(0.7f64.to_bits()));
        for sigma_p in [1e-3, 0.2, 0.7, 3.0, 1e4] {
            let own = Gaussian::new(sigma_p).expect("valid sigma");
            let lam: f64 = 0.7 / sigma_p;
            for rho in [0.0, 1e-6, 0.1, 1.0, 2.9, 3.0, 5.0, 7.9, 8.1, 30.0, 1e3] {
                let r2 = (rho * sigma_p) * (rho * sigma_p);
                let want = own.pair_factors(r2);
                let f = g.pair_factors(lam * lam * r2);
                let got = [f.d1 * lam.powi(3), f.d2 * lam.powi(5), f.d3 * lam.powi(7)];
                for (i, (&x, &y)) in got.iter().zip(&as_array(want)).enumerate() {
                    assert!(rel(x, y) <= 5e-14, "σ_p {sigma_p}, ρ {rho}, D_{}: {x} vs {y}", i + 1);
                }
            }
        }
    }

    #[test]
    fn pair_factors_continuous_across_switch() {
        // Both forms are accurate to ≤ 20 ulp at a = 4 (see above), so they agree to 1e-14.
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
        for (sigma, r) in [(1e-10, 1.0), (1e-200, 1.0), (1e-200, 1e-5), (f64::MIN_POSITIVE, 1e3)] {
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
    fn scaled_sequence_is_scale_free() {
        // d_n = r^{2n+1} D_n depends on ρ only. At σ = L the inputs r² = (ρL)² and a carry ≤ 2 extra
        // roundings, which d_n feels with weight ≤ n + 1/2; the recurrences add ~n ulps: 8(n+2) ε.
        // At L = 1e-150 or 1e150 D_23 itself is far outside the f64 range, d_n is not.
        let reference = Gaussian::new(1.0).unwrap();
        let (mut d_ref, mut d) = ([0.0; 24], [0.0; 24]);
        for rho in [1e-3, 0.5, 2.0, 5.0, 8.0, 12.0, 100.0] {
            reference.scaled_radial_derivatives(rho * rho, &mut d_ref);
            for l in [1e-150, 1e-9, 1e9, 1e150] {
                let g = Gaussian::new(l).unwrap();
                g.scaled_radial_derivatives((rho * l) * (rho * l), &mut d);
                for n in 0..24 {
                    let tol = 8.0 * (n + 2) as f64 * f64::EPSILON;
                    assert!(
                        rel(d[n], d_ref[n]) <= tol,
                        "ρ {rho}, L {l}, n {n}: {:e} vs {:e}",
                        d[n],
                        d_ref[n]
                    );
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

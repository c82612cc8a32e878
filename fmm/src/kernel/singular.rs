//! The singular (point-vortex, Coulomb) kernel G(r) = 1/(4πr) and its radial derivatives
//! $$D_n(r)=\Big(\frac1r\frac{d}{dr}\Big)^nG=\frac{(-1)^n(2n-1)!!}{4\pi\,r^{2n+1}},\qquad(-1)!!=1$$
//! (DESIGN §4.2; e.g. Greengard & Rokhlin 1987, J. Comput. Phys. 73, 325). With r = x − y,
//! D_1 = −1/(4πr³) gives the Biot–Savart velocity u = −(1/4π) r × α / r³.
//!
//! Self-interaction: [`pair_factors`](crate::Kernel::pair_factors) returns zeros at r = 0, so a
//! coincident pair contributes nothing (the singular self-field is dropped).

use super::{INV_4PI, Kernel, PairFactors};
use crate::error::FmmError;

/// The singular kernel G(r) = 1/(4πr), without regularisation.
///
/// # Example
/// ```
/// use vortex_fmm::{Kernel, Singular};
/// let f = Singular.pair_factors(4.0); // r = 2
/// assert!((f.d1 + 1.0 / (4.0 * std::f64::consts::PI * 8.0)).abs() < 1e-17);
/// assert_eq!(Singular.pair_factors(0.0).d2, 0.0);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Singular;

impl Kernel for Singular {
    fn name(&self) -> &'static str {
        "singular"
    }

    fn validate(&self) -> Result<(), FmmError> {
        Ok(())
    }

    /// D_0 = 1/(4πr), D_{n+1} = −(2n+1) D_n / r² (error ≈ n ulps; for r > 0 only).
    fn radial_derivatives(&self, r2: f64, out: &mut [f64]) {
        let inv_r2 = 1.0 / r2;
        let inv_r = r2.sqrt() * inv_r2;
        let mut d = INV_4PI * inv_r;
        for (n, out_n) in out.iter_mut().enumerate() {
            *out_n = d;
            d *= -((2 * n + 1) as f64) * inv_r2;
        }
    }

    fn singular_beyond(&self) -> Option<f64> {
        Some(0.0)
    }

    /// d_n = r^(2n+1) D_n = (−1)ⁿ (2n−1)!!/(4π), independent of r.
    fn scaled_radial_derivatives(&self, _r2: f64, out: &mut [f64]) {
        let mut d = INV_4PI;
        for (n, out_n) in out.iter_mut().enumerate() {
            *out_n = d;
            d *= -((2 * n + 1) as f64);
        }
    }

    /// D_1 = −1/(4πr³), D_2 = 3/(4πr⁵), D_3 = −15/(4πr⁷); all zero at r2 = 0 (a select, no branch).
    /// 1/r = √r²/r² runs the square root and the division side by side (not one after the other).
    #[inline(always)]
    fn pair_factors(&self, r2: f64) -> PairFactors {
        let inv_r2 = 1.0 / r2;
        let inv_r = r2.sqrt() * inv_r2;
        let d1 = -INV_4PI * inv_r * inv_r2;
        let d2 = -3.0 * d1 * inv_r2;
        let d3 = -5.0 * d2 * inv_r2;
        let coincident = r2 == 0.0;
        PairFactors {
            d1: if coincident { 0.0 } else { d1 },
            d2: if coincident { 0.0 } else { d2 },
            d3: if coincident { 0.0 } else { d3 },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::conformance::{ConformanceSpec, FarField, Origin, check};

    /// (2n − 1)!! as f64 (exact for n ≤ 13).
    fn double_factorial_odd(n: usize) -> f64 {
        (1..=n).map(|i| (2 * i - 1) as f64).product()
    }

    #[test]
    fn radial_derivatives_match_closed_form() {
        // The recurrence makes n roundings of ≤ 1.5 ulp each, plus 1/√: (2n + 2) ε bounds it; the
        // closed form here is itself within ~(n + 2) ulp (powi, product), so 4(n + 2) ε.
        let mut d = [0.0; 13];
        for r in [1e-3, 0.37, 1.0, 2.5, 1e3] {
            Singular.radial_derivatives(r * r, &mut d);
            for (n, &dn) in d.iter().enumerate() {
                let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
                let exact = sign * double_factorial_odd(n) * INV_4PI / r.powi(2 * n as i32 + 1);
                let tol = 4.0 * (n + 2) as f64 * f64::EPSILON;
                assert!(
                    ((dn - exact) / exact).abs() <= tol,
                    "n = {n}, r = {r}: {dn:e} vs {exact:e}"
                );
            }
        }
    }

    #[test]
    fn pair_factors_zero_at_origin() {
        assert_eq!(Singular.pair_factors(0.0), PairFactors::default());
    }

    #[test]
    fn conformance_several_length_scales() {
        for l in [1e-3, 1.0, 1e3] {
            let spec = ConformanceSpec {
                origin: Origin::Singular,
                // D_0 · 4πr = 1 up to the rounding of 1/√r² (≤ 2 ε).
                far_field: FarField::Coulomb {
                    rel_tol: 4.0 * f64::EPSILON,
                },
                ..ConformanceSpec::for_length_scale(l)
            };
            let report = check(&Singular, &spec).unwrap_or_else(|e| panic!("{e}"));
            // Both compute 1/r (1.5 ulp) and 1/r² (0.5 ulp) the same way and then differ only in the
            // order of ≤ 6 roundings of ½ ulp: ≤ 4.5 ulp each side, 16 ε bounds the difference.
            assert!(report.pair_factors_max_rel <= 16.0 * f64::EPSILON, "{report:?}");
        }
    }
}

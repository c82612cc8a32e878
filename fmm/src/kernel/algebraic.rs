//! Algebraic mollified kernels, sums of the terms h_k(r) = (r² + δ²)^{−k−1/2}, with closed-form radial
//! derivatives
//! $$\Big(\frac1r\frac{d}{dr}\Big)^n h_k=(-1)^n(2k+1)(2k+3)\cdots(2k+2n-1)\,(r^2+\delta^2)^{-k-n-1/2}.$$
//! * Rosenhead–Moore (Rosenhead 1930, Proc. R. Soc. A 127, 590; Moore 1972): G = h_0/(4π),
//!   $$D_n=\frac{(-1)^n(2n-1)!!}{4\pi}\,s^{-n-1/2},\qquad s=r^2+\delta^2,\qquad
//!   -\Delta G=\frac{3}{4\pi}\frac{\delta^2}{s^{5/2}};$$
//! * Winckelmans–Leonard (Winckelmans & Leonard 1993, J. Comput. Phys. 109, 247, the "high-order
//!   algebraic" kernel): G = (r² + 3δ²/2)/(4π s^{3/2}) = (h_0 + (δ²/2) h_1)/(4π),
//!   $$D_n=\frac{(-1)^n(2n-1)!!}{4\pi}\,s^{-n-1/2}\Big(1+\frac{(2n+1)\,\delta^2}{2s}\Big),\qquad
//!   -\Delta G=\frac{15}{8\pi}\frac{\delta^4}{s^{7/2}}.$$
//!
//! Conventions: r = x − y; δ is the core radius; both kernels are regular at r = 0 with
//! D_n(0) = (−1)ⁿ(2n−1)!!/(4πδ^{2n+1}) (times 1 + (2n+1)/2 for Winckelmans–Leonard). All terms have
//! one sign, so the closed forms have no cancellation.

use super::{INV_4PI, Kernel, PairFactors};
use crate::error::FmmError;

/// Checks δ > 0 and at most [`MAX_COORDINATE`](crate::sources::MAX_COORDINATE) (1e150, the bound
/// on positions): beyond about 1.3e154, δ² overflows and every factor is NaN.
fn check_core_size(delta: f64) -> Result<(), FmmError> {
    if delta.is_finite() && delta > 0.0 && delta <= crate::sources::MAX_COORDINATE {
        Ok(())
    } else {
        Err(FmmError::InvalidCoreSize { index: 0, value: delta })
    }
}

/// δ², kept ≥ f64::MIN_POSITIVE so that s = r² + δ² > 0 even where δ² underflows.
fn delta_squared(delta: f64) -> f64 {
    (delta * delta).max(f64::MIN_POSITIVE)
}

/// Clamps ±∞ to ±f64::MAX: for s < ~1e-88 the exact s^{−7/2} overflows; the pair factors stay finite.
#[inline(always)]
fn saturate(x: f64) -> f64 {
    x.clamp(-f64::MAX, f64::MAX)
}

/// Writes A_n = (−1)ⁿ(2n−1)!! s^{−n−1/2}/(4π), the Rosenhead–Moore D_n, into `out` (n ulps).
fn h0_derivatives(s: f64, out: &mut [f64]) {
    let inv_s = 1.0 / s;
    let inv_sqrt_s = s.sqrt() * inv_s;
    let mut d = INV_4PI * inv_sqrt_s;
    for (n, out_n) in out.iter_mut().enumerate() {
        *out_n = d;
        d *= -((2 * n + 1) as f64) * inv_s;
    }
}

/// Writes r^{2n+1} A_n = (−1)ⁿ(2n−1)!! (r²/s)^{n+1/2}/(4π) into `out` (r²/s ≤ 1: no overflow).
fn h0_scaled_derivatives(r2: f64, s: f64, out: &mut [f64]) {
    let w = r2 / s;
    let mut d = INV_4PI * w.sqrt();
    for (n, out_n) in out.iter_mut().enumerate() {
        *out_n = d;
        d *= -((2 * n + 1) as f64) * w;
    }
}

/// (A_1, A_2, A_3) of [`h0_derivatives`] and 1/s, branch-free; 1/√s = √s/s runs the square root
/// and the division side by side.
#[inline(always)]
fn h0_pair(s: f64) -> ([f64; 3], f64) {
    let inv_s = 1.0 / s;
    let inv_sqrt_s = s.sqrt() * inv_s;
    let a1 = -INV_4PI * inv_sqrt_s * inv_s;
    let a2 = -3.0 * a1 * inv_s;
    let a3 = -5.0 * a2 * inv_s;
    ([a1, a2, a3], inv_s)
}

/// The Rosenhead–Moore kernel G = 1/(4π√(r² + δ²)).
///
/// # Example
/// ```
/// use vortex_fmm::{Kernel, RosenheadMoore};
/// let k = RosenheadMoore::new(0.5)?;
/// // D_1(0) = −1/(4π δ³).
/// assert!((k.pair_factors(0.0).d1 * 4.0 * std::f64::consts::PI * 0.125 + 1.0).abs() < 1e-15);
/// # Ok::<(), vortex_fmm::FmmError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RosenheadMoore {
    /// Core radius δ.
    delta: f64,
    /// δ² (≥ f64::MIN_POSITIVE).
    delta2: f64,
}

impl RosenheadMoore {
    /// A Rosenhead–Moore kernel of core radius δ.
    ///
    /// # Errors
    /// [`FmmError::InvalidCoreSize`] (index 0) unless δ is finite and > 0.
    pub fn new(delta: f64) -> Result<Self, FmmError> {
        check_core_size(delta)?;
        Ok(Self {
            delta,
            delta2: delta_squared(delta),
        })
    }

    /// The core radius δ.
    pub fn delta(&self) -> f64 {
        self.delta
    }
}

impl Kernel for RosenheadMoore {
    fn name(&self) -> &'static str {
        "rosenhead-moore"
    }

    fn validate(&self) -> Result<(), FmmError> {
        check_core_size(self.delta)
    }

    /// D_n = (−1)ⁿ(2n−1)!! s^{−n−1/2}/(4π) by D_{n+1} = −(2n+1) D_n/s (n ulps).
    fn radial_derivatives(&self, r2: f64, out: &mut [f64]) {
        h0_derivatives(r2 + self.delta2, out);
    }

    /// d_n = r^{2n+1} D_n = (−1)ⁿ(2n−1)!! (r²/s)^{n+1/2}/(4π).
    fn scaled_radial_derivatives(&self, r2: f64, out: &mut [f64]) {
        h0_scaled_derivatives(r2, r2 + self.delta2, out);
    }

    /// D_1..D_3 of the closed form (a few ulps; finite for every r2 ≥ 0).
    #[inline(always)]
    fn pair_factors(&self, r2: f64) -> PairFactors {
        let ([a1, a2, a3], _) = h0_pair(r2 + self.delta2);
        PairFactors {
            d1: saturate(a1),
            d2: saturate(a2),
            d3: saturate(a3),
        }
    }
}

/// The Winckelmans–Leonard kernel G = (r² + 3δ²/2)/(4π(r² + δ²)^{3/2}).
///
/// # Example
/// ```
/// use vortex_fmm::{Kernel, WinckelmansLeonard};
/// let k = WinckelmansLeonard::new(0.5)?;
/// // D_1(0) = −(5/2)/(4π δ³).
/// assert!((k.pair_factors(0.0).d1 * 4.0 * std::f64::consts::PI * 0.125 + 2.5).abs() < 1e-14);
/// # Ok::<(), vortex_fmm::FmmError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WinckelmansLeonard {
    /// Core radius δ.
    delta: f64,
    /// δ² (≥ f64::MIN_POSITIVE).
    delta2: f64,
}

impl WinckelmansLeonard {
    /// A Winckelmans–Leonard kernel of core radius δ.
    ///
    /// # Errors
    /// [`FmmError::InvalidCoreSize`] (index 0) unless δ is finite and > 0.
    pub fn new(delta: f64) -> Result<Self, FmmError> {
        check_core_size(delta)?;
        Ok(Self {
            delta,
            delta2: delta_squared(delta),
        })
    }

    /// The core radius δ.
    pub fn delta(&self) -> f64 {
        self.delta
    }
}

impl Kernel for WinckelmansLeonard {
    fn name(&self) -> &'static str {
        "winckelmans-leonard"
    }

    fn validate(&self) -> Result<(), FmmError> {
        check_core_size(self.delta)
    }

    /// D_n = A_n (1 + (2n+1) δ²/(2s)) with A_n the Rosenhead–Moore sequence (n ulps).
    fn radial_derivatives(&self, r2: f64, out: &mut [f64]) {
        let s = r2 + self.delta2;
        h0_derivatives(s, out);
        let q = 0.5 * self.delta2 / s;
        for (n, out_n) in out.iter_mut().enumerate() {
            *out_n *= 1.0 + (2 * n + 1) as f64 * q;
        }
    }

    /// d_n = r^{2n+1} D_n: the Rosenhead–Moore sequence scaled, times 1 + (2n+1) δ²/(2s).
    fn scaled_radial_derivatives(&self, r2: f64, out: &mut [f64]) {
        let s = r2 + self.delta2;
        h0_scaled_derivatives(r2, s, out);
        let q = 0.5 * self.delta2 / s;
        for (n, out_n) in out.iter_mut().enumerate() {
            *out_n *= 1.0 + (2 * n + 1) as f64 * q;
        }
    }

    /// D_1..D_3 of the closed form (a few ulps; finite for every r2 ≥ 0).
    #[inline(always)]
    fn pair_factors(&self, r2: f64) -> PairFactors {
        let ([a1, a2, a3], inv_s) = h0_pair(r2 + self.delta2);
        let q = 0.5 * self.delta2 * inv_s;
        PairFactors {
            d1: saturate(a1 * (1.0 + 3.0 * q)),
            d2: saturate(a2 * (1.0 + 5.0 * q)),
            d3: saturate(a3 * (1.0 + 7.0 * q)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::conformance::{ConformanceSpec, FarField, Origin, check};

    /// A core beyond the bound on positions is refused: at 1.4e154 δ² overflowed and every factor
    /// was NaN. At the bound itself the pair factors are finite.
    #[test]
    fn cores_beyond_the_coordinate_bound_are_refused() {
        for delta in [1.4e154, 1e300, f64::MAX] {
            assert!(RosenheadMoore::new(delta).is_err(), "{delta:e}");
            assert!(WinckelmansLeonard::new(delta).is_err(), "{delta:e}");
        }
        let k = RosenheadMoore::new(crate::sources::MAX_COORDINATE).unwrap();
        let f = k.pair_factors(1.0);
        assert!(f.d1.is_finite() && f.d2.is_finite() && f.d3.is_finite(), "{f:?}");
    }

    fn double_factorial_odd(n: usize) -> f64 {
        (1..=n).map(|i| (2 * i - 1) as f64).product()
    }

    fn rel(got: f64, want: f64) -> f64 {
        ((got - want) / want).abs()
    }

    #[test]
    fn new_rejects_bad_core_sizes() {
        for d in [0.0, -0.1, f64::NAN, f64::NEG_INFINITY] {
            assert!(matches!(
                RosenheadMoore::new(d),
                Err(FmmError::InvalidCoreSize { index: 0, .. })
            ));
            assert!(matches!(
                WinckelmansLeonard::new(d),
                Err(FmmError::InvalidCoreSize { index: 0, .. })
            ));
        }
        assert_eq!(RosenheadMoore::new(0.3).map(|k| k.delta()), Ok(0.3));
        assert_eq!(WinckelmansLeonard::new(0.3).map(|k| k.delta()), Ok(0.3));
    }

    #[test]
    fn closed_forms() {
        // Recurrence (≤ 1.5 ulp per order plus 1/√s) against powf closed forms (≤ 2 ulp plus the
        // double factorial product): 4(n + 3) ε.
        let delta = 0.3;
        let rm = RosenheadMoore::new(delta).unwrap();
        let wl = WinckelmansLeonard::new(delta).unwrap();
        let (mut d_rm, mut d_wl) = ([0.0; 12], [0.0; 12]);
        for r in [0.0, 1e-3, 0.2, 0.3, 1.0, 50.0] {
            let s: f64 = r * r + delta * delta;
            rm.radial_derivatives(r * r, &mut d_rm);
            wl.radial_derivatives(r * r, &mut d_wl);
            for n in 0..12 {
                let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
                let a = sign * double_factorial_odd(n) * INV_4PI * s.powf(-(n as f64) - 0.5);
                let wl_exact = a * (1.0 + (2 * n + 1) as f64 * delta * delta / (2.0 * s));
                let tol = 4.0 * (n + 3) as f64 * f64::EPSILON;
                assert!(rel(d_rm[n], a) <= tol, "RM n {n} r {r}");
                assert!(rel(d_wl[n], wl_exact) <= tol, "WL n {n} r {r}");
            }
            // G itself, written directly.
            let g_wl = (r * r + 1.5 * delta * delta) * INV_4PI / s.powf(1.5);
            assert!(rel(d_wl[0], g_wl) <= 8.0 * f64::EPSILON);
        }
    }

    #[test]
    fn minus_laplacian_is_the_core_vorticity() {
        // −ΔG = −(3D_1 + r²D_2); the two terms nearly cancel for r ≫ δ, so the error is measured
        // against their size: 1e-14 (3|D_1| + r²|D_2|) is ~20 ulp of the larger term.
        let delta = 0.2;
        let rm = RosenheadMoore::new(delta).unwrap();
        let wl = WinckelmansLeonard::new(delta).unwrap();
        for i in 0..=200 {
            let r = 0.01 * i as f64;
            let r2 = r * r;
            let s: f64 = r2 + delta * delta;
            let zeta_rm = 3.0 * INV_4PI * delta.powi(2) / s.powf(2.5);
            let zeta_wl = 15.0 / (8.0 * std::f64::consts::PI) * delta.powi(4) / s.powf(3.5);
            for (k, zeta) in [(&rm as &dyn Kernel, zeta_rm), (&wl, zeta_wl)] {
                let f = k.pair_factors(r2);
                let lap = -(3.0 * f.d1 + r2 * f.d2);
                let scale = 3.0 * f.d1.abs() + r2 * f.d2.abs();
                assert!(
                    (lap - zeta).abs() <= 1e-14 * scale,
                    "{} r {r}: {lap:e} vs {zeta:e}",
                    k.name()
                );
            }
        }
    }

    #[test]
    fn scaled_sequence_is_scale_free() {
        // d_n = r^{2n+1} D_n depends on r/δ only; the inputs (r/δ·L)² and δ² carry ≤ 2 extra roundings
        // felt with weight ≤ n + 1/2, plus ~n ulps of recurrence: 8(n+2) ε.
        let (mut d_ref, mut d) = ([0.0; 24], [0.0; 24]);
        for t in [1e-3, 0.5, 2.0, 100.0] {
            for make in [
                |l: f64| Box::new(RosenheadMoore::new(l).unwrap()) as Box<dyn Kernel>,
                |l: f64| Box::new(WinckelmansLeonard::new(l).unwrap()) as Box<dyn Kernel>,
            ] {
                make(1.0).scaled_radial_derivatives(t * t, &mut d_ref);
                for l in [1e-150, 1e-9, 1e9, 1e150] {
                    make(l).scaled_radial_derivatives((t * l) * (t * l), &mut d);
                    for n in 0..24 {
                        let tol = 8.0 * (n + 2) as f64 * f64::EPSILON;
                        assert!(
                            rel(d[n], d_ref[n]) <= tol,
                            "r/δ {t}, L {l}, n {n}: {:e} vs {:e}",
                            d[n],
                            d_ref[n]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn tiny_core_stays_finite_at_origin() {
        for delta in [1e-50, 1e-200] {
            for k in [
                &RosenheadMoore::new(delta).unwrap() as &dyn Kernel,
                &WinckelmansLeonard::new(delta).unwrap(),
            ] {
                let f = k.pair_factors(0.0);
                assert!(f.d1.is_finite() && f.d2.is_finite() && f.d3.is_finite(), "{}", k.name());
            }
        }
    }

    #[test]
    fn conformance_several_core_sizes_and_length_scales() {
        for l in [1e-2_f64, 1.0, 1e2] {
            for delta_over_l in [1e-3_f64, 0.1, 1.0, 30.0] {
                let delta = delta_over_l * l;
                // 4πr D_0 − 1 at r_max = 100 l with ε = δ²/r_max²: −ε/2 (RM) and −3ε²/8 (WL), plus
                // rounding (4 ε_mach); checked only where r_max ≥ 100 δ.
                let eps = (delta / (100.0 * l)).powi(2_i32);
                let far = |dev: f64| {
                    if delta_over_l <= 1.0 {
                        FarField::Coulomb {
                            rel_tol: 1.01 * dev + 4.0 * f64::EPSILON,
                        }
                    } else {
                        FarField::Unchecked
                    }
                };
                // Both descriptions are the same closed form: 1e-14 is ample (few-ulp agreement).
                let base = ConformanceSpec {
                    origin: Origin::Regular,
                    rel_tol: 1e-14,
                    ..ConformanceSpec::for_length_scale(l)
                };
                let rm = RosenheadMoore::new(delta).unwrap();
                let wl = WinckelmansLeonard::new(delta).unwrap();
                let spec_rm = ConformanceSpec {
                    far_field: far(0.5 * eps),
                    ..base
                };
                let spec_wl = ConformanceSpec {
                    far_field: far(0.375 * eps * eps),
                    ..base
                };
                let report = check(&rm, &spec_rm).unwrap_or_else(|e| panic!("{e}"));
                assert!(report.pair_factors_max_rel <= 1e-14);
                let report = check(&wl, &spec_wl).unwrap_or_else(|e| panic!("{e}"));
                assert!(report.pair_factors_max_rel <= 1e-14);
            }
        }
    }
}

//! Kernel conformance: checks that a [`Kernel`]'s two descriptions of G, the radial derivative
//! sequence D_n(r) = ((1/r) d/dr)ⁿ G and the pair factors D_1..D_3, agree with each other and with
//! calculus (DESIGN §4.2, STYLE "Kernel conformance").
//!
//! [`check`] runs, over log-spaced radii r_i ∈ [r_min, r_max]:
//! 1. **finite**: `radial_derivatives` gives finite D_n for n ≤ max_order + 3 (what the engine asks);
//! 2. **pair factors**: `pair_factors(r²)` equals D_1, D_2, D_3 to `rel_tol`;
//! 3. **finite difference**: D_{n+1}(r) = (1/r) dD_n/dr for n ≤ min(max_order, 8), by a centred
//!    difference with step h = 5·10⁻⁴ r and one Richardson extrapolation,
//!    $$D_n'(r)\approx\frac{4C(h/2)-C(h)}{3},\qquad C(h)=\frac{D_n(r+h)-D_n(r-h)}{2h},$$
//!    whose truncation error is −h⁴D_n^{(5)}/480 (Richardson 1911; e.g. Press et al.,
//!    *Numerical Recipes*, 3rd ed., §5.7);
//! 4. **origin**: `pair_factors(0)` is finite ([`Origin::Regular`]) or exactly zero
//!    ([`Origin::Singular`]);
//! 5. **far field** (only if asked, [`FarField::Coulomb`]): 4πr D_0(r_max) → 1, i.e. G → 1/(4πr);
//! 6. **scaled sequence**: `scaled_radial_derivatives` is finite and equals r^{2n+1} D_n to
//!    (n + 1)·`rel_tol` wherever that product is a normal number (both sides, and r^{2n+1}, come
//!    from n-step recurrences whose rounding grows linearly with n).
//!
//! A kernel written outside this crate calls [`check`] in its own tests:
//! ```
//! use vortex_fmm::kernel::conformance::{check, ConformanceSpec, Origin};
//! use vortex_fmm::RosenheadMoore;
//! let kernel = RosenheadMoore::new(0.05)?;
//! let report = check(&kernel, &ConformanceSpec { origin: Origin::Regular, ..ConformanceSpec::default() })
//!     .map_err(|e| e.to_string())?;
//! assert!(report.pair_factors_max_rel < 1e-12);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use super::{Kernel, switch_r2};
use crate::direct::LANES;
use crate::error::FmmError;
use crate::params::MAX_ORDER;

/// Relative finite-difference step h/r. The round-off of the difference is ≈ δ/(h/r) for kernel
/// values accurate to δ ~ 1e-14, i.e. ≈ 2e-11; the Richardson truncation is ≈ 30 (h/r)⁴ ≈ 2e-12 at
/// n = 8 for r^{−(2n+1)}-like decay, and (h ρ/σ)⁴/480 ≲ 1e-10 on the e^{−ρ²/2} part of a Gaussian.
const FD_STEP: f64 = 5e-4;

/// Highest n for which D_{n+1} is compared with the finite difference of D_n (the truncation grows
/// like (2n)⁵ h⁴).
const FD_MAX_N: usize = 8;

/// What a kernel does at r = 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Origin {
    /// G is smooth at 0 (mollified kernels): `pair_factors(0)` is its finite limit.
    #[default]
    Regular,
    /// G is singular at 0: `pair_factors(0)` is exactly zero (coincident pairs are dropped).
    Singular,
}

/// Whether to check the Coulomb far field 4πr G(r) → 1 at `r_max`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum FarField {
    /// Not checked (e.g. r_max is not far from the core).
    #[default]
    Unchecked,
    /// |4πr D_0(r) − 1| ≤ `rel_tol` at r = r_max (algebraic kernels approach it only like δ²/r²).
    Coulomb {
        /// Allowed deviation.
        rel_tol: f64,
    },
}

/// What [`check`] tests, and how strictly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConformanceSpec {
    /// Smallest radius (> 0).
    pub r_min: f64,
    /// Largest radius (≥ r_min).
    pub r_max: f64,
    /// Number of log-spaced radii (≥ 1).
    pub n_radii: usize,
    /// Expansion order: D_n is checked for n ≤ max_order + 3.
    pub max_order: usize,
    /// Behaviour at r = 0.
    pub origin: Origin,
    /// Far-field check.
    pub far_field: FarField,
    /// Allowed relative difference between `pair_factors` and `radial_derivatives`.
    pub rel_tol: f64,
    /// Allowed deviation of the finite difference, relative to |D_{n+1}| + |D_n|/r² (the second term
    /// is the scale of the difference's round-off, which dominates where D_n is flat, r ≪ σ).
    pub fd_rel_tol: f64,
}

impl ConformanceSpec {
    /// Radii from l/100 to 100 l (41 of them), orders up to [`MAX_ORDER`], regular origin, no far-field
    /// check, `rel_tol` = 1e-12 (a few thousand ulps: room for the scalar recurrences of any sound
    /// kernel) and `fd_rel_tol` = 1e-7 (four orders above the difference's own error, see the module
    /// doc).
    ///
    /// With max_order = 20, D_23 ~ 45!!/(4π r^{47}) must be representable: l ≳ 1e-3 for a unit-free
    /// Coulomb-like kernel.
    pub fn for_length_scale(l: f64) -> Self {
        ConformanceSpec {
            r_min: 1e-2 * l,
            r_max: 1e2 * l,
            n_radii: 41,
            max_order: MAX_ORDER,
            origin: Origin::Regular,
            far_field: FarField::Unchecked,
            rel_tol: 1e-12,
            fd_rel_tol: 1e-7,
        }
    }
}

impl Default for ConformanceSpec {
    /// [`ConformanceSpec::for_length_scale`] with l = 1.
    fn default() -> Self {
        Self::for_length_scale(1.0)
    }
}

/// The individual checks of [`check`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Check {
    /// `radial_derivatives` returns finite values.
    Finite,
    /// `pair_factors` equals `radial_derivatives`' D_1..D_3.
    PairFactors,
    /// D_{n+1} = (1/r) dD_n/dr by finite differences.
    FiniteDifference,
    /// `pair_factors(0)` is finite (regular) or zero (singular).
    Origin,
    /// 4πr D_0(r) → 1.
    FarField,
    /// `scaled_radial_derivatives` is finite and equals r^{2n+1} D_n.
    ScaledRadial,
    /// `pair_factor_lanes` equals `pair_factors` lane by lane.
    PairFactorLanes,
}

impl std::fmt::Display for Check {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Check::Finite => "finite radial derivatives",
            Check::PairFactors => "pair factors vs radial derivatives",
            Check::FiniteDifference => "D_{n+1} = (1/r) dD_n/dr",
            Check::Origin => "pair factors at r = 0",
            Check::FarField => "Coulomb far field",
            Check::ScaledRadial => "scaled radial derivatives d_n = r^(2n+1) D_n",
            Check::PairFactorLanes => "pair factors per chunk vs per lane",
        })
    }
}

/// The largest deviations [`check`] found (each below its tolerance when `check` returns `Ok`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ConformanceReport {
    /// max |pair factor − D_n| / |D_n| over n = 1..3 and all radii.
    pub pair_factors_max_rel: f64,
    /// max |FD − D_{n+1}| / (|D_{n+1}| + |D_n|/r²) over n ≤ min(max_order, 8) and all radii.
    pub finite_difference_max_rel: f64,
    /// |4πr D_0 − 1| at r_max, when checked.
    pub far_field_rel: Option<f64>,
    /// max |d_n − r^{2n+1} D_n| / ((n + 1) |r^{2n+1} D_n|) over n ≤ max_order + 3 and all radii.
    pub scaled_max_rel: f64,
}

/// Why a kernel failed [`check`].
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConformanceFailure {
    /// The kernel rejects its own parameters.
    #[error("kernel `{kernel}` rejects its parameters: {source}")]
    InvalidParameters {
        /// [`Kernel::name`].
        kernel: &'static str,
        /// What `validate` returned.
        source: FmmError,
    },
    /// A value that must be finite is not.
    #[error("kernel `{kernel}`, check `{check}`: D_{n}(r = {r:e}) = {value} is not finite")]
    NotFinite {
        /// [`Kernel::name`].
        kernel: &'static str,
        /// Which check.
        check: Check,
        /// Derivative order.
        n: usize,
        /// Radius.
        r: f64,
        /// The value found.
        value: f64,
    },
    /// Two values that must agree do not.
    #[error(
        "kernel `{kernel}`, check `{check}`: D_{n}(r = {r:e}) = {got:e} but {expected:e} was expected \
         (deviation {deviation:e} > tolerance {tol:e})"
    )]
    Mismatch {
        /// [`Kernel::name`].
        kernel: &'static str,
        /// Which check.
        check: Check,
        /// Derivative order.
        n: usize,
        /// Radius.
        r: f64,
        /// The kernel's value.
        got: f64,
        /// The value it should have (the other description, or the finite difference).
        expected: f64,
        /// Measured deviation (as defined for the check in [`ConformanceReport`]).
        deviation: f64,
        /// The tolerance it exceeded.
        tol: f64,
    },
}

/// Runs the conformance checks of the module doc on `kernel`.
///
/// # Errors
/// The first failed check, with the order n, the radius and the two values.
///
/// # Panics
/// If the spec is malformed: r_min ≤ 0, r_max < r_min, non-finite radii or tolerances, n_radii = 0.
#[track_caller]
pub fn check<K: Kernel + ?Sized>(kernel: &K, spec: &ConformanceSpec) -> Result<ConformanceReport, ConformanceFailure> {
    assert_spec_is_valid(spec);
    let name = kernel.name();
    kernel
        .validate()
        .map_err(|source| ConformanceFailure::InvalidParameters { kernel: name, source })?;
    let mut report = ConformanceReport::default();
    let mut d = vec![0.0; spec.max_order + 4];
    let mut d_scaled = vec![0.0; spec.max_order + 4];
    for i in 0..spec.n_radii {
        let r = radius(spec, i);
        kernel.radial_derivatives(r * r, &mut d);
        check_finite(name, Check::Finite, r, &d)?;
        kernel.scaled_radial_derivatives(r * r, &mut d_scaled);
        let dev = check_scaled(name, spec, r, &d, &d_scaled)?;
        report.scaled_max_rel = report.scaled_max_rel.max(dev);
        let dev = check_pair_factors(kernel, spec, r, &d)?;
        report.pair_factors_max_rel = report.pair_factors_max_rel.max(dev);
        let dev = check_finite_difference(kernel, spec, r, &d)?;
        report.finite_difference_max_rel = report.finite_difference_max_rel.max(dev);
    }
    check_pair_factor_lanes(kernel, spec)?;
    check_origin(kernel, spec)?;
    report.far_field_rel = check_far_field(kernel, spec)?;
    Ok(report)
}

/// Check 7: `pair_factor_lanes` against `pair_factors`, on one-radius chunks and on chunks of
/// [`LANES`] consecutive radii (wrapping around), with the kernel's own
/// [`singular_beyond`](Kernel::singular_beyond) as the switch.
fn check_pair_factor_lanes<K: Kernel + ?Sized>(kernel: &K, spec: &ConformanceSpec) -> Result<(), ConformanceFailure> {
    let r2_of = |i: usize| {
        let r = radius(spec, i % spec.n_radii);
        r * r
    };
    for i in 0..spec.n_radii {
        let one = [r2_of(i); LANES];
        let consecutive: [f64; LANES] = std::array::from_fn(|l| r2_of(i + l));
        for r2 in [one, consecutive] {
            let lanes = kernel.pair_factor_lanes(&r2, switch_r2(kernel.singular_beyond()));
            for l in 0..LANES {
                let f = kernel.pair_factors(r2[l]);
                for (n, got, expected) in [(1, lanes.d1[l], f.d1), (2, lanes.d2[l], f.d2), (3, lanes.d3[l], f.d3)] {
                    let deviation = relative_deviation(got, expected);
                    if !(deviation <= spec.rel_tol) {
                        return Err(ConformanceFailure::Mismatch {
                            kernel: kernel.name(),
                            check: Check::PairFactorLanes,
                            n,
                            r: r2[l].sqrt(),
                            got,
                            expected,
                            deviation,
                            tol: spec.rel_tol,
                        });
                    }
                }
            }
        }
    }
    Ok(())
}

#[track_caller]
fn assert_spec_is_valid(spec: &ConformanceSpec) {
    assert!(
        spec.r_min > 0.0 && spec.r_max >= spec.r_min && spec.r_max.is_finite(),
        "conformance: need 0 < r_min ≤ r_max < ∞ (got {} and {})",
        spec.r_min,
        spec.r_max
    );
    assert!(spec.n_radii > 0, "conformance: n_radii must be ≥ 1");
    assert!(
        spec.rel_tol >= 0.0 && spec.fd_rel_tol >= 0.0,
        "conformance: tolerances must be ≥ 0 (got {} and {})",
        spec.rel_tol,
        spec.fd_rel_tol
    );
}

/// r_i = r_min (r_max/r_min)^{i/(n−1)}.
fn radius(spec: &ConformanceSpec, i: usize) -> f64 {
    if spec.n_radii == 1 {
        return spec.r_min;
    }
    let t = i as f64 / (spec.n_radii - 1) as f64;
    spec.r_min * (spec.r_max / spec.r_min).powf(t)
}

/// |got − expected| / |expected| (0 when equal, ∞ when only expected is 0, NaN for ∞ − ∞).
fn relative_deviation(got: f64, expected: f64) -> f64 {
    let diff = (got - expected).abs();
    if diff == 0.0 { 0.0 } else { diff / expected.abs() }
}

fn check_finite(kernel: &'static str, check: Check, r: f64, d: &[f64]) -> Result<(), ConformanceFailure> {
    match d.iter().position(|v| !v.is_finite()) {
        Some(n) => Err(ConformanceFailure::NotFinite {
            kernel,
            check,
            n,
            r,
            value: d[n],
        }),
        None => Ok(()),
    }
}

/// Compares d_n (scaled) with r^{2n+1} D_n wherever the latter is a normal number.
fn check_scaled(
    kernel: &'static str,
    spec: &ConformanceSpec,
    r: f64,
    d: &[f64],
    d_scaled: &[f64],
) -> Result<f64, ConformanceFailure> {
    check_finite(kernel, Check::ScaledRadial, r, d_scaled)?;
    let mut worst: f64 = 0.0;
    let mut r_pow = r;
    for (n, (&dn, &got)) in d.iter().zip(d_scaled).enumerate() {
        let expected = dn * r_pow;
        r_pow *= r * r;
        if !expected.is_normal() {
            continue;
        }
        let deviation = relative_deviation(got, expected);
        let tol = (n + 1) as f64 * spec.rel_tol;
        if !(deviation <= tol) {
            return Err(ConformanceFailure::Mismatch {
                kernel,
                check: Check::ScaledRadial,
                n,
                r,
                got,
                expected,
                deviation,
                tol,
            });
        }
        worst = worst.max(deviation / (n + 1) as f64);
    }
    Ok(worst)
}
fn check_pair_factors<K: Kernel + ?Sized>(
    kernel: &K,
    spec: &ConformanceSpec,
    r: f64,
    d: &[f64],
) -> Result<f64, ConformanceFailure> {
    let f = kernel.pair_factors(r * r);
    let mut worst: f64 = 0.0;
    for (n, got) in [(1, f.d1), (2, f.d2), (3, f.d3)] {
        let deviation = relative_deviation(got, d[n]);
        if !(deviation <= spec.rel_tol) {
            return Err(ConformanceFailure::Mismatch {
                kernel: kernel.name(),
                check: Check::PairFactors,
                n,
                r,
                got,
                expected: d[n],
                deviation,
                tol: spec.rel_tol,
            });
        }
        worst = worst.max(deviation);
    }
    Ok(worst)
}

/// Compares D_{n+1}(r) (from `d`) with (1/r) dD_n/dr by the Richardson-extrapolated difference.
fn check_finite_difference<K: Kernel + ?Sized>(
    kernel: &K,
    spec: &ConformanceSpec,
    r: f64,
    d: &[f64],
) -> Result<f64, ConformanceFailure> {
    let n_fd = spec.max_order.min(FD_MAX_N);
    let h = FD_STEP * r;
    let mut stencil = [[0.0; FD_MAX_N + 1]; 4];
    for (values, offset) in stencil.iter_mut().zip([-h, -0.5 * h, 0.5 * h, h]) {
        let rr = r + offset;
        kernel.radial_derivatives(rr * rr, &mut values[..=n_fd]);
    }
    let [minus_h, minus_half, plus_half, plus_h] = stencil;
    let mut worst: f64 = 0.0;
    for n in 0..=n_fd {
        let c_h = (plus_h[n] - minus_h[n]) / (2.0 * h);
        let c_half = (plus_half[n] - minus_half[n]) / h;
        let expected = (4.0 * c_half - c_h) / (3.0 * r);
        let got = d[n + 1];
        let scale = got.abs() + d[n].abs() / (r * r);
        let deviation = (got - expected).abs() / scale;
        if !(deviation <= spec.fd_rel_tol) {
            return Err(ConformanceFailure::Mismatch {
                kernel: kernel.name(),
                check: Check::FiniteDifference,
                n: n + 1,
                r,
                got,
                expected,
                deviation,
                tol: spec.fd_rel_tol,
            });
        }
        worst = worst.max(deviation);
    }
    Ok(worst)
}

fn check_origin<K: Kernel + ?Sized>(kernel: &K, spec: &ConformanceSpec) -> Result<(), ConformanceFailure> {
    let f = kernel.pair_factors(0.0);
    for (n, value) in [(1, f.d1), (2, f.d2), (3, f.d3)] {
        match spec.origin {
            Origin::Regular if !value.is_finite() => {
                return Err(ConformanceFailure::NotFinite {
                    kernel: kernel.name(),
                    check: Check::Origin,
                    n,
                    r: 0.0,
                    value,
                });
            }
            Origin::Singular if value != 0.0 => {
                return Err(ConformanceFailure::Mismatch {
                    kernel: kernel.name(),
                    check: Check::Origin,
                    n,
                    r: 0.0,
                    got: value,
                    expected: 0.0,
                    deviation: value.abs(),
                    tol: 0.0,
                });
            }
            _ => {}
        }
    }
    Ok(())
}

fn check_far_field<K: Kernel + ?Sized>(kernel: &K, spec: &ConformanceSpec) -> Result<Option<f64>, ConformanceFailure> {
    let FarField::Coulomb { rel_tol } = spec.far_field else {
        return Ok(None);
    };
    let r = spec.r_max;
    let mut d0 = [0.0];
    kernel.radial_derivatives(r * r, &mut d0);
    let got = 4.0 * std::f64::consts::PI * r * d0[0];
    let deviation = (got - 1.0).abs();
    if deviation <= rel_tol {
        Ok(Some(deviation))
    } else {
        Err(ConformanceFailure::Mismatch {
            kernel: kernel.name(),
            check: Check::FarField,
            n: 0,
            r,
            got,
            expected: 1.0,
            deviation,
            tol: rel_tol,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::{Gaussian, INV_4PI, PairFactors, Singular};

    /// A deliberately wrong kernel: the singular kernel with one defect.
    struct Broken(Defect);

    #[derive(Clone, Copy)]
    enum Defect {
        /// pair_factors' D_2 is 1.5 times too large.
        PairD2,
        /// radial_derivatives' D_4 is off by 1e-6 relative (D_4 ≠ (1/r) dD_3/dr).
        RadialD4,
        /// A NaN in D_23.
        NanTop,
        /// Non-zero at the origin although declared singular.
        Origin,
        /// scaled_radial_derivatives' d_2 is 1e-6 off.
        ScaledD2,
    }

    impl Kernel for Broken {
        fn name(&self) -> &'static str {
            "broken"
        }
        fn validate(&self) -> Result<(), FmmError> {
            Ok(())
        }
        fn radial_derivatives(&self, r2: f64, out: &mut [f64]) {
            Singular.radial_derivatives(r2, out);
            match self.0 {
                Defect::RadialD4 if out.len() > 4 => out[4] *= 1.0 + 1e-6,
                Defect::NanTop if out.len() > 23 => out[23] = f64::NAN,
                _ => {}
            }
        }
        fn scaled_radial_derivatives(&self, r2: f64, out: &mut [f64]) {
            // As the trait's default (consistent with radial_derivatives), unless that is the defect.
            self.radial_derivatives(r2, out);
            crate::kernel::scale_radial_sequence(r2, out);
            if let Defect::ScaledD2 = self.0 {
                out[2] *= 1.0 + 1e-6;
            }
        }
        fn pair_factors(&self, r2: f64) -> PairFactors {
            let mut f = Singular.pair_factors(r2);
            match self.0 {
                Defect::PairD2 => f.d2 *= 1.5,
                Defect::Origin if r2 == 0.0 => f.d1 = -INV_4PI,
                _ => {}
            }
            f
        }
    }

    fn singular_spec() -> ConformanceSpec {
        ConformanceSpec {
            origin: Origin::Singular,
            ..ConformanceSpec::default()
        }
    }

    #[test]
    fn catches_wrong_pair_factor() {
        let err = check(&Broken(Defect::PairD2), &singular_spec()).unwrap_err();
        assert!(
            matches!(
                err,
                ConformanceFailure::Mismatch {
                    check: Check::PairFactors,
                    n: 2,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn catches_inconsistent_radial_derivative() {
        // A 1e-6 error in D_4 is ten times fd_rel_tol: the difference quotient of D_3 sees it.
        let err = check(&Broken(Defect::RadialD4), &singular_spec()).unwrap_err();
        assert!(
            matches!(
                err,
                ConformanceFailure::Mismatch {
                    check: Check::FiniteDifference,
                    n: 4,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn catches_non_finite_and_origin() {
        let err = check(&Broken(Defect::NanTop), &singular_spec()).unwrap_err();
        assert!(
            matches!(
                err,
                ConformanceFailure::NotFinite {
                    check: Check::Finite,
                    n: 23,
                    ..
                }
            ),
            "{err}"
        );
        let err = check(&Broken(Defect::Origin), &singular_spec()).unwrap_err();
        assert!(
            matches!(
                err,
                ConformanceFailure::Mismatch {
                    check: Check::Origin,
                    n: 1,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn catches_wrong_scaled_sequence() {
        let err = check(&Broken(Defect::ScaledD2), &singular_spec()).unwrap_err();
        assert!(
            matches!(
                err,
                ConformanceFailure::Mismatch {
                    check: Check::ScaledRadial,
                    n: 2,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn catches_wrong_far_field() {
        // A Gaussian whose core reaches r_max is not Coulombic there: erf(100/(√2·40)) = 0.9876.
        let spec = ConformanceSpec {
            far_field: FarField::Coulomb { rel_tol: 1e-12 },
            ..ConformanceSpec::default()
        };
        let err = check(&Gaussian::new(40.0).unwrap(), &spec).unwrap_err();
        assert!(
            matches!(
                err,
                ConformanceFailure::Mismatch {
                    check: Check::FarField,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn report_is_within_tolerances_for_the_singular_kernel() {
        let report = check(&Singular, &singular_spec()).unwrap();
        // The same closed form on both sides, rounded in a different order: 16 ε (see singular.rs);
        // the difference quotient ≈ 2e-11 (module doc).
        assert!(report.pair_factors_max_rel <= 16.0 * f64::EPSILON, "{report:?}");
        assert!(report.finite_difference_max_rel <= 1e-9, "{report:?}");
        assert_eq!(report.far_field_rel, None);
    }
}

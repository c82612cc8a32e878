//! Kernels chosen at run time: [`KernelSpec`] names one of the built-in kernels with its core size
//! (from a case file, a command line or a foreign-language binding), and [`AnyFmm`] is an
//! [`Fmm`] over whichever kernel it names.
//!
//! The dispatch happens once per call, outside the pair loops: each variant holds a monomorphised
//! `Fmm<K>`, so the near field of [`AnyFmm`] vectorises exactly as that of `Fmm<K>` does and the
//! results are bitwise identical to it.

use crate::direct;
use crate::error::FmmError;
use crate::evaluate::{Fmm, Stats};
use crate::images::Images;
use crate::kernel::{Gaussian, Output, RosenheadMoore, Singular, WinckelmansLeonard};
use crate::params::{FmmParams, Par};
use crate::sources::{Field, Sources, Targets};
use crate::tolerance::{Accuracy, TuneConfig};

/// A built-in kernel and its core size, validated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KernelSpec {
    /// The singular 1/(4πr) kernel (point vortices; coincident pairs are dropped).
    Singular,
    /// The Gaussian-mollified kernel of standard deviation σ ([`Gaussian`]).
    Gaussian {
        /// Core size σ (standard deviation).
        sigma: f64,
    },
    /// The Rosenhead–Moore algebraic kernel of core radius δ ([`RosenheadMoore`]).
    RosenheadMoore {
        /// Core radius δ.
        delta: f64,
    },
    /// The Winckelmans–Leonard algebraic kernel of core radius δ ([`WinckelmansLeonard`]).
    WinckelmansLeonard {
        /// Core radius δ.
        delta: f64,
    },
}

/// The names [`KernelSpec::from_name`] accepts, in a fixed order (also the C enum's order).
pub const KERNEL_NAMES: [&str; 4] = ["singular", "gaussian", "rosenhead-moore", "winckelmans-leonard"];

impl KernelSpec {
    /// The kernel called `name` (one of [`KERNEL_NAMES`]; `_` and `-` are interchangeable, case is
    /// ignored) with core size `core_size`, which the mollified kernels need and the singular one
    /// ignores.
    ///
    /// # Errors
    /// [`FmmError::UnknownKernel`] for another name; [`FmmError::InvalidCoreSize`] unless a mollified
    /// kernel's core size is given, finite and > 0.
    ///
    /// # Example
    /// ```
    /// use vortex_fmm::dynamic::KernelSpec;
    /// let k = KernelSpec::from_name("Gaussian", Some(0.1)).unwrap();
    /// assert_eq!(k, KernelSpec::Gaussian { sigma: 0.1 });
    /// assert!(KernelSpec::from_name("gaussian", None).is_err());
    /// ```
    pub fn from_name(name: &str, core_size: Option<f64>) -> Result<Self, FmmError> {
        let normalised = name.trim().to_ascii_lowercase().replace('_', "-");
        let core = || core_size.unwrap_or(f64::NAN);
        let spec = match normalised.as_str() {
            "singular" => KernelSpec::Singular,
            "gaussian" => KernelSpec::Gaussian { sigma: core() },
            "rosenhead-moore" => KernelSpec::RosenheadMoore { delta: core() },
            "winckelmans-leonard" => KernelSpec::WinckelmansLeonard { delta: core() },
            _ => return Err(FmmError::UnknownKernel { name: name.to_string() }),
        };
        spec.validate()?;
        Ok(spec)
    }

    /// Checks the core size of a mollified kernel.
    pub fn validate(&self) -> Result<(), FmmError> {
        match self.core_size() {
            Some(c) if !(c.is_finite() && c > 0.0) => Err(FmmError::InvalidCoreSize { index: 0, value: c }),
            _ => Ok(()),
        }
    }

    /// The kernel's name, one of [`KERNEL_NAMES`].
    pub fn name(&self) -> &'static str {
        KERNEL_NAMES[self.index()]
    }

    /// The position of this kernel in [`KERNEL_NAMES`].
    pub fn index(&self) -> usize {
        match self {
            KernelSpec::Singular => 0,
            KernelSpec::Gaussian { .. } => 1,
            KernelSpec::RosenheadMoore { .. } => 2,
            KernelSpec::WinckelmansLeonard { .. } => 3,
        }
    }

    /// σ or δ of a mollified kernel; `None` for the singular kernel.
    pub fn core_size(&self) -> Option<f64> {
        match *self {
            KernelSpec::Singular => None,
            KernelSpec::Gaussian { sigma } => Some(sigma),
            KernelSpec::RosenheadMoore { delta } | KernelSpec::WinckelmansLeonard { delta } => Some(delta),
        }
    }
}

/// Calls `$body` with `$k` bound to the concrete kernel of a [`KernelSpec`].
macro_rules! with_kernel {
    ($spec:expr, $k:ident => $body:expr) => {
        match *$spec {
            KernelSpec::Singular => {
                let $k = Singular;
                $body
            }
            KernelSpec::Gaussian { sigma } => {
                let $k = Gaussian::new(sigma)?;
                $body
            }
            KernelSpec::RosenheadMoore { delta } => {
                let $k = RosenheadMoore::new(delta)?;
                $body
            }
            KernelSpec::WinckelmansLeonard { delta } => {
                let $k = WinckelmansLeonard::new(delta)?;
                $body
            }
        }
    };
}

/// An [`Fmm`] over a kernel chosen at run time.
///
/// # Example
/// ```
/// use vortex_fmm::dynamic::{AnyFmm, KernelSpec};
/// use vortex_fmm::{Accuracy, FmmParams, Output, Sources, Targets};
/// use vortex_fmm::testing::{cloud, Distribution};
/// let c = cloud(Distribution::Uniform, 500, 3);
/// let spec = KernelSpec::from_name("gaussian", Some(c.h())).unwrap();
/// let mut fmm = AnyFmm::new(spec, Accuracy::Fixed(FmmParams::with_order_theta(6, 0.5))).unwrap();
/// let (field, _) = fmm.evaluate(&Sources::new(&c.positions).with_vortex(&c.alpha), Targets::Sources, Output::Velocity).unwrap();
/// assert_eq!(field.velocity.len(), 500);
/// ```
#[derive(Clone, Debug)]
pub struct AnyFmm {
    spec: KernelSpec,
    inner: Inner,
}

#[derive(Clone, Debug)]
enum Inner {
    Singular(Fmm<Singular>),
    Gaussian(Fmm<Gaussian>),
    RosenheadMoore(Fmm<RosenheadMoore>),
    WinckelmansLeonard(Fmm<WinckelmansLeonard>),
}

/// Calls `$body` with `$f` bound to the `Fmm<K>` inside an [`Inner`].
macro_rules! with_fmm {
    ($inner:expr, $f:ident => $body:expr) => {
        match $inner {
            Inner::Singular($f) => $body,
            Inner::Gaussian($f) => $body,
            Inner::RosenheadMoore($f) => $body,
            Inner::WinckelmansLeonard($f) => $body,
        }
    };
}

impl AnyFmm {
    /// An evaluator for `spec` with fixed parameters or in tolerance mode.
    pub fn new(spec: KernelSpec, accuracy: Accuracy) -> Result<Self, FmmError> {
        Self::with_config(spec, accuracy, TuneConfig::default())
    }

    /// [`new`](Self::new) with explicit settings of the tolerance mode (ignored for fixed
    /// parameters).
    pub fn with_config(spec: KernelSpec, accuracy: Accuracy, config: TuneConfig) -> Result<Self, FmmError> {
        fn build<K: crate::Kernel>(k: K, accuracy: Accuracy, config: TuneConfig) -> Result<Fmm<K>, FmmError> {
            match accuracy {
                Accuracy::Fixed(params) => Fmm::new(k, params),
                Accuracy::Tolerance(eps) => Fmm::with_tolerance_config(k, eps, config),
            }
        }
        let inner = match spec {
            KernelSpec::Singular => Inner::Singular(build(Singular, accuracy, config)?),
            KernelSpec::Gaussian { sigma } => Inner::Gaussian(build(Gaussian::new(sigma)?, accuracy, config)?),
            KernelSpec::RosenheadMoore { delta } => {
                Inner::RosenheadMoore(build(RosenheadMoore::new(delta)?, accuracy, config)?)
            }
            KernelSpec::WinckelmansLeonard { delta } => {
                Inner::WinckelmansLeonard(build(WinckelmansLeonard::new(delta)?, accuracy, config)?)
            }
        };
        Ok(Self { spec, inner })
    }

    /// The kernel.
    pub fn kernel_spec(&self) -> KernelSpec {
        self.spec
    }

    /// The parameters (in tolerance mode: those chosen for the last evaluation).
    pub fn params(&self) -> FmmParams {
        with_fmm!(&self.inner, f => *f.params())
    }

    /// The requested accuracy.
    pub fn accuracy(&self) -> Accuracy {
        with_fmm!(&self.inner, f => f.accuracy())
    }

    /// Switches to fixed parameters (leaving tolerance mode; the workspace is kept).
    pub fn set_params(&mut self, params: FmmParams) -> Result<(), FmmError> {
        with_fmm!(&mut self.inner, f => f.set_params(params))
    }

    /// See [`Fmm::evaluate`].
    pub fn evaluate(
        &mut self,
        sources: &Sources<'_>,
        targets: Targets<'_>,
        output: Output,
    ) -> Result<(Field, Stats), FmmError> {
        let mut field = Field::default();
        let stats = self.evaluate_with_images_into(sources, targets, &Images::none(), output, &mut field)?;
        Ok((field, stats))
    }

    /// See [`Fmm::evaluate_with_images_into`].
    pub fn evaluate_with_images_into(
        &mut self,
        sources: &Sources<'_>,
        targets: Targets<'_>,
        images: &Images,
        output: Output,
        field: &mut Field,
    ) -> Result<Stats, FmmError> {
        with_fmm!(&mut self.inner, f => f.evaluate_with_images_into(sources, targets, images, output, field))
    }
}

/// The direct sum of [`direct::evaluate_with_images`] for the kernel `spec` names.
pub fn direct_evaluate(
    spec: &KernelSpec,
    sources: &Sources<'_>,
    targets: Targets<'_>,
    images: &Images,
    output: Output,
    par: Par,
) -> Result<Field, FmmError> {
    with_kernel!(spec, k => direct::evaluate_with_images(&k, sources, targets, images, output, par))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{Distribution, cloud};

    /// Every name round-trips, and a bad name or core size is reported rather than defaulted.
    #[test]
    fn names_round_trip_and_bad_input_is_rejected() {
        for (i, name) in KERNEL_NAMES.iter().enumerate() {
            let spec = KernelSpec::from_name(name, Some(0.2)).unwrap();
            assert_eq!(spec.name(), *name);
            assert_eq!(spec.index(), i);
        }
        assert_eq!(
            KernelSpec::from_name("Winckelmans_Leonard", Some(0.3)).unwrap(),
            KernelSpec::WinckelmansLeonard { delta: 0.3 }
        );
        assert_eq!(KernelSpec::from_name("singular", None).unwrap(), KernelSpec::Singular);
        assert!(matches!(
            KernelSpec::from_name("gauss", Some(1.0)),
            Err(FmmError::UnknownKernel { .. })
        ));
        for bad in [None, Some(0.0), Some(-1.0), Some(f64::NAN), Some(f64::INFINITY)] {
            assert!(matches!(
                KernelSpec::from_name("rosenhead-moore", bad),
                Err(FmmError::InvalidCoreSize { .. })
            ));
        }
    }

    /// The run-time dispatch is the generic code itself: bitwise equal results for each kernel,
    /// for the FMM and for the direct sum.
    #[test]
    fn any_fmm_equals_the_generic_fmm_bitwise() -> Result<(), FmmError> {
        let c = cloud(Distribution::Helix, 800, 4);
        let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
        let params = FmmParams::with_order_theta(5, 0.6);
        for name in KERNEL_NAMES {
            let spec = KernelSpec::from_name(name, Some(c.h())).unwrap();
            let mut any = AnyFmm::new(spec, Accuracy::Fixed(params)).unwrap();
            let (got, _) = any
                .evaluate(&sources, Targets::Sources, Output::VelocityGradient)
                .unwrap();
            let images = Images::none();
            let expected = with_kernel!(&spec, k => {
                Fmm::new(k, params).unwrap().evaluate(&sources, Targets::Sources, Output::VelocityGradient)
            })
            .unwrap()
            .0;
            assert_eq!(got, expected, "{name}");
            let d = direct_evaluate(&spec, &sources, Targets::Sources, &images, Output::Velocity, Par::Seq).unwrap();
            let d_expected = with_kernel!(&spec, k => {
                direct::evaluate(&k, &sources, Targets::Sources, Output::Velocity, Par::Seq)
            })
            .unwrap();
            assert_eq!(d, d_expected, "{name}");
        }
        Ok(())
    }
}

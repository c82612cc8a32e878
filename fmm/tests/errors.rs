//! Input validation (DESIGN §4.6, STYLE "Errors and input validation"): every bad input gives the
//! right `FmmError` variant naming the quantity and the index, before any work (the output field is
//! left untouched), from `Fmm::evaluate`, `Fmm::evaluate_into` and `direct::evaluate` alike, and
//! nothing panics.

mod common;

use std::error::Error;

use common::{points_in_box, rng, scalars, vectors};
use vortex_fmm::sources::Field;
use vortex_fmm::{
    Fmm, FmmError, FmmParams, Gaussian, Kernel, MAX_DEPTH, MAX_ORDER, Mat3, Output, PairFactors, Par, ParamError,
    Quantity, RosenheadMoore, Singular, Sources, Targets, Vec3, WinckelmansLeonard, direct,
};

const N: usize = 300;
const BAD: [f64; 3] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
/// Where the bad value goes: first, middle, last.
const INDICES: [usize; 3] = [0, 137, N - 1];

/// A valid input set: positions, all three strength kinds, and target points.
struct Inputs {
    x: Vec<Vec3>,
    alpha: Vec<Vec3>,
    s: Vec<f64>,
    m: Vec<Vec3>,
    targets: Vec<Vec3>,
}

fn inputs() -> Inputs {
    let mut rng = rng(1);
    Inputs {
        x: points_in_box(&mut rng, N, 0.0, 1.0),
        alpha: vectors(&mut rng, N, 1e-3),
        s: scalars(&mut rng, N, 1e-3),
        m: vectors(&mut rng, N, 1e-4),
        targets: points_in_box(&mut rng, N, -0.5, 1.5),
    }
}

impl Inputs {
    fn sources(&self) -> Sources<'_> {
        Sources::new(&self.x)
            .with_vortex(&self.alpha)
            .with_source(&self.s)
            .with_dipole(&self.m)
    }
}

/// Asserts that every entry point rejects the inputs with `expected` and leaves a given field as it was.
fn assert_rejected<K: Kernel>(kernel: &K, sources: &Sources<'_>, targets: Targets<'_>, expected: &FmmError) {
    let sentinel = Field {
        velocity: vec![Vec3::new(1.0, 2.0, 3.0); 7],
        gradient: vec![Mat3::identity(); 7],
    };
    let mut fmm = Fmm::new(kernel, FmmParams::with_order_theta(6, 0.5)).expect("valid kernel and parameters");
    for output in [Output::Velocity, Output::VelocityGradient] {
        let mut field = sentinel.clone();
        let err = fmm
            .evaluate_into(sources, targets, output, &mut field)
            .expect_err("invalid input accepted");
        assert_eq!(&err, expected);
        assert_eq!(field, sentinel, "the output was touched before validation failed");
        assert_eq!(
            &fmm.evaluate(sources, targets, output)
                .expect_err("invalid input accepted"),
            expected
        );
        for par in [Par::Seq, Par::Rayon] {
            assert_eq!(
                &direct::evaluate(kernel, sources, targets, output, par).expect_err("invalid input accepted"),
                expected
            );
        }
    }
}

/// Asserts the message names the quantity and the index.
fn assert_message(err: &FmmError, quantity: &str, index: usize) {
    let msg = err.to_string();
    assert!(
        msg.contains(quantity) && msg.contains(&format!("index {index}")),
        "message {msg:?} lacks {quantity} / {index}"
    );
}

#[test]
fn non_finite_source_position_is_reported_with_its_index() {
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    for bad in BAD {
        for index in INDICES {
            for d in 0..3 {
                let mut inp = inputs();
                inp.x[index][d] = bad;
                let expected = FmmError::NonFinite {
                    what: Quantity::SourcePosition,
                    index,
                };
                assert_rejected(&kernel, &inp.sources(), Targets::Sources, &expected);
                assert_rejected(&Singular, &inp.sources(), Targets::Points(&inp.targets), &expected);
                assert_message(&expected, "source position", index);
            }
        }
    }
}

#[test]
fn the_first_bad_index_is_reported() {
    let mut inp = inputs();
    inp.x[200].y = f64::NAN;
    inp.x[50].z = f64::INFINITY;
    inp.x[250].x = f64::NAN;
    let expected = FmmError::NonFinite {
        what: Quantity::SourcePosition,
        index: 50,
    };
    assert_rejected(&Singular, &inp.sources(), Targets::Sources, &expected);
}

#[test]
fn non_finite_target_position_is_reported_with_its_index() {
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    for bad in BAD {
        for index in INDICES {
            let mut inp = inputs();
            inp.targets[index][index % 3] = bad;
            let expected = FmmError::NonFinite {
                what: Quantity::TargetPosition,
                index,
            };
            assert_rejected(&kernel, &inp.sources(), Targets::Points(&inp.targets), &expected);
            assert_message(&expected, "target position", index);
        }
    }
}

#[test]
fn non_finite_strengths_are_reported_with_their_index() {
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    for bad in BAD {
        for index in INDICES {
            let mut inp = inputs();
            inp.alpha[index][2 - index % 3] = bad;
            let expected = FmmError::NonFinite {
                what: Quantity::VortexStrength,
                index,
            };
            assert_rejected(&kernel, &inp.sources(), Targets::Sources, &expected);
            assert_message(&expected, "vortex strength", index);

            let mut inp = inputs();
            inp.s[index] = bad;
            let expected = FmmError::NonFinite {
                what: Quantity::SourceStrength,
                index,
            };
            assert_rejected(&kernel, &inp.sources(), Targets::Points(&inp.targets), &expected);
            assert_message(&expected, "source strength", index);

            let mut inp = inputs();
            inp.m[index][index % 3] = bad;
            let expected = FmmError::NonFinite {
                what: Quantity::DipoleMoment,
                index,
            };
            assert_rejected(&Singular, &inp.sources(), Targets::Sources, &expected);
            assert_message(&expected, "dipole moment", index);
        }
    }
}

#[test]
fn non_positive_or_non_finite_core_size_is_rejected() {
    for value in [0.0, -0.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let check = |err: FmmError, who: &str| {
            match err {
                FmmError::InvalidCoreSize { index: 0, value: v } => {
                    assert!(
                        v.to_bits() == value.to_bits() || (v.is_nan() && value.is_nan()),
                        "{who}: value {v}"
                    );
                }
                other => panic!("{who}({value}): expected InvalidCoreSize, got {other:?}"),
            }
            let msg = err.to_string();
            assert!(
                msg.contains("core size") && msg.contains(&value.to_string()),
                "{who}: {msg}"
            );
        };
        check(
            Gaussian::new(value).map(|_| ()).expect_err("invalid sigma accepted"),
            "Gaussian::new",
        );
        check(
            RosenheadMoore::new(value)
                .map(|_| ())
                .expect_err("invalid delta accepted"),
            "RosenheadMoore::new",
        );
        check(
            WinckelmansLeonard::new(value)
                .map(|_| ())
                .expect_err("invalid delta accepted"),
            "WinckelmansLeonard::new",
        );
    }
}

/// A kernel whose own parameters are invalid: both entry points must ask it before any work.
struct InvalidKernel;

impl Kernel for InvalidKernel {
    fn name(&self) -> &'static str {
        "invalid"
    }
    fn validate(&self) -> Result<(), FmmError> {
        Err(FmmError::InvalidCoreSize { index: 0, value: -2.0 })
    }
    fn radial_derivatives(&self, _r2: f64, _out: &mut [f64]) {
        panic!("an invalid kernel must never be evaluated");
    }
    fn pair_factors(&self, _r2: f64) -> PairFactors {
        panic!("an invalid kernel must never be evaluated");
    }
}

#[test]
fn invalid_kernel_is_rejected_before_any_work() {
    let expected = FmmError::InvalidCoreSize { index: 0, value: -2.0 };
    assert_eq!(
        Fmm::new(InvalidKernel, FmmParams::default())
            .map(|_| ())
            .expect_err("invalid kernel accepted"),
        expected
    );
    let inp = inputs();
    for par in [Par::Seq, Par::Rayon] {
        let err = direct::evaluate(&InvalidKernel, &inp.sources(), Targets::Sources, Output::Velocity, par)
            .expect_err("accepted");
        assert_eq!(err, expected);
    }
}

#[test]
fn length_mismatches_are_reported() {
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    let inp = inputs();
    for got in [0, N - 1, N + 1] {
        let alpha: Vec<Vec3> = (0..got).map(|i| inp.alpha[i % N]).collect();
        let s: Vec<f64> = (0..got).map(|i| inp.s[i % N]).collect();
        let m: Vec<Vec3> = (0..got).map(|i| inp.m[i % N]).collect();
        for (what, sources, name) in [
            (
                Quantity::VortexStrength,
                Sources::new(&inp.x).with_vortex(&alpha),
                "vortex strength",
            ),
            (
                Quantity::SourceStrength,
                Sources::new(&inp.x).with_vortex(&inp.alpha).with_source(&s),
                "source strength",
            ),
            (
                Quantity::DipoleMoment,
                Sources::new(&inp.x).with_source(&inp.s).with_dipole(&m),
                "dipole moment",
            ),
        ] {
            let expected = FmmError::LengthMismatch { what, expected: N, got };
            assert_rejected(&kernel, &sources, Targets::Sources, &expected);
            let msg = expected.to_string();
            assert!(
                msg.contains(name) && msg.contains(&got.to_string()) && msg.contains(&N.to_string()),
                "{msg}"
            );
        }
    }
}

/// Every invalid parameter set with the error it must produce.
fn invalid_params() -> Vec<(FmmParams, ParamError)> {
    let base = FmmParams::default();
    let mut out = vec![
        (
            FmmParams {
                order: MAX_ORDER + 1,
                ..base
            },
            ParamError::OrderTooHigh {
                order: MAX_ORDER + 1,
                max: MAX_ORDER,
            },
        ),
        (
            FmmParams {
                order: usize::MAX,
                ..base
            },
            ParamError::OrderTooHigh {
                order: usize::MAX,
                max: MAX_ORDER,
            },
        ),
        (FmmParams { leaf_size: 0, ..base }, ParamError::ZeroLeafSize),
        (
            FmmParams { max_depth: 0, ..base },
            ParamError::InvalidDepth {
                depth: 0,
                max: MAX_DEPTH,
            },
        ),
        (
            FmmParams {
                max_depth: MAX_DEPTH + 1,
                ..base
            },
            ParamError::InvalidDepth {
                depth: MAX_DEPTH + 1,
                max: MAX_DEPTH,
            },
        ),
    ];
    for theta in [-0.1, 1.0, 1.5, f64::INFINITY, f64::NEG_INFINITY] {
        out.push((FmmParams { theta, ..base }, ParamError::InvalidTheta { theta }));
    }
    for tol in [0.0, -1e-6, 1.0, 2.0, f64::INFINITY] {
        out.push((
            FmmParams {
                singular_tol: Some(tol),
                ..base
            },
            ParamError::InvalidSingularTol { tol },
        ));
    }
    out
}

#[test]
fn invalid_parameters_are_rejected_by_new_and_set_params() {
    let mut fmm = Fmm::new(Singular, FmmParams::default()).expect("valid");
    for (params, expected) in invalid_params() {
        assert_eq!(params.validate(), Err(expected.clone()));
        let err = Fmm::new(Singular, params)
            .map(|_| ())
            .expect_err("invalid parameters accepted");
        assert_eq!(err, FmmError::InvalidParams(expected.clone()));
        assert_eq!(fmm.set_params(params), Err(FmmError::InvalidParams(expected.clone())));
        assert_eq!(
            fmm.params(),
            &FmmParams::default(),
            "a rejected set_params must keep the old parameters"
        );
        // The message carries the parameter's message, and the source chain leads to it.
        assert!(err.to_string().contains(&expected.to_string()), "{err}");
        assert!(err.source().is_some_and(|s| s.to_string() == expected.to_string()));
    }
    // θ = NaN: the variant carries NaN, which does not compare equal to itself.
    let nan = FmmParams {
        theta: f64::NAN,
        ..FmmParams::default()
    };
    for err in [
        Fmm::new(Singular, nan).map(|_| ()).expect_err("NaN theta accepted"),
        fmm.set_params(nan).expect_err("NaN theta accepted"),
    ] {
        assert!(
            matches!(err, FmmError::InvalidParams(ParamError::InvalidTheta { theta }) if theta.is_nan()),
            "{err:?}"
        );
    }
    let nan = FmmParams {
        singular_tol: Some(f64::NAN),
        ..FmmParams::default()
    };
    for err in [
        Fmm::new(Singular, nan)
            .map(|_| ())
            .expect_err("NaN singular_tol accepted"),
        fmm.set_params(nan).expect_err("NaN singular_tol accepted"),
    ] {
        assert!(
            matches!(err, FmmError::InvalidParams(ParamError::InvalidSingularTol { tol }) if tol.is_nan()),
            "{err:?}"
        );
    }
    let msg = FmmError::InvalidParams(ParamError::OrderTooHigh { order: 21, max: 20 }).to_string();
    assert!(msg.contains("21") && msg.contains("20"), "{msg}");
}

#[test]
fn valid_boundary_parameters_are_accepted() {
    let base = FmmParams::default();
    for params in [
        FmmParams { order: 0, ..base },
        FmmParams {
            order: MAX_ORDER,
            ..base
        },
        FmmParams { theta: 0.0, ..base },
        FmmParams {
            theta: 1.0 - f64::EPSILON,
            ..base
        },
        FmmParams { leaf_size: 1, ..base },
        FmmParams {
            singular_tol: Some(1e-300),
            ..base
        },
        FmmParams {
            singular_tol: Some(1.0 - f64::EPSILON),
            ..base
        },
        FmmParams { max_depth: 1, ..base },
        FmmParams {
            max_depth: MAX_DEPTH,
            ..base
        },
    ] {
        assert_eq!(params.validate(), Ok(()));
        assert!(Fmm::new(Singular, params).is_ok());
    }
}

#[test]
fn an_evaluator_works_after_rejecting_inputs() {
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    let inp = inputs();
    let params = FmmParams::with_order_theta(6, 0.5);
    let mut fmm = Fmm::new(kernel, params).expect("valid");
    let good = fmm
        .evaluate(&inp.sources(), Targets::Sources, Output::VelocityGradient)
        .expect("valid")
        .0;
    let mut bad = inputs();
    bad.x[7].x = f64::NAN;
    assert!(
        fmm.evaluate(&bad.sources(), Targets::Sources, Output::VelocityGradient)
            .is_err()
    );
    let again = fmm
        .evaluate(&inp.sources(), Targets::Sources, Output::VelocityGradient)
        .expect("valid")
        .0;
    assert_eq!(again, good);
}

/// Audit item 6: finite but huge inputs overflowed inside the sums: points more than 1.3e154
/// apart gave a NaN direct sum (r² overflows), clouds spanning ±1.7e308 a NaN field, strengths of
/// 1e308 a NaN field. Coordinates beyond ±MAX_COORDINATE and strength components beyond
/// ±MAX_STRENGTH are now rejected with the quantity and index; at the bounds the field is finite.
#[test]
fn magnitudes_beyond_the_bounds_are_reported_with_their_index() {
    use vortex_fmm::sources::{MAX_COORDINATE, MAX_STRENGTH};
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    for index in INDICES {
        let d = index % 3;
        let cases: [(Quantity, Spoil<'_>); 5] = [
            (
                Quantity::SourcePosition,
                Box::new(|i: &mut Inputs| i.x[index][d] = -1.7e308),
            ),
            (
                Quantity::TargetPosition,
                Box::new(|i: &mut Inputs| i.targets[index][d] = 2.0 * MAX_COORDINATE),
            ),
            (
                Quantity::VortexStrength,
                Box::new(|i: &mut Inputs| i.alpha[index][d] = 1e308),
            ),
            (Quantity::SourceStrength, Box::new(|i: &mut Inputs| i.s[index] = -1e300)),
            (
                Quantity::DipoleMoment,
                Box::new(|i: &mut Inputs| i.m[index][d] = 1.5 * MAX_STRENGTH),
            ),
        ];
        for (what, spoil) in cases {
            let mut inp = inputs();
            spoil(&mut inp);
            let value = match what {
                Quantity::SourcePosition => inp.x[index][d],
                Quantity::TargetPosition => inp.targets[index][d],
                Quantity::VortexStrength => inp.alpha[index][d],
                Quantity::SourceStrength => inp.s[index],
                _ => inp.m[index][d],
            };
            let bound = match what {
                Quantity::SourcePosition | Quantity::TargetPosition => MAX_COORDINATE,
                _ => MAX_STRENGTH,
            };
            let expected = FmmError::OutOfRange {
                what,
                index,
                value,
                bound,
            };
            assert_rejected(&kernel, &inp.sources(), Targets::Points(&inp.targets), &expected);
            assert_message(&expected, &what.to_string(), index);
            assert!(expected.to_string().contains("e150"), "{expected}");
        }
    }
    // A NaN before an out-of-range value in the same vector is reported as non-finite.
    let mut inp = inputs();
    inp.x[7] = Vec3::new(f64::NAN, 1e200, 0.0);
    let expected = FmmError::NonFinite {
        what: Quantity::SourcePosition,
        index: 7,
    };
    assert_rejected(&Singular, &inp.sources(), Targets::Sources, &expected);
}

/// A change that spoils one input.
type Spoil<'a> = Box<dyn Fn(&mut Inputs) + 'a>;

/// At the bounds themselves nothing overflows: two clusters at ±MAX_COORDINATE with strengths
/// of MAX_STRENGTH give a finite field, from the FMM and from the direct sum.
#[test]
fn inputs_at_the_bounds_give_a_finite_field() {
    use vortex_fmm::sources::{MAX_COORDINATE, MAX_STRENGTH};
    let mut inp = inputs();
    for (i, x) in inp.x.iter_mut().enumerate() {
        let side = if i % 2 == 0 { 1.0 } else { -1.0 };
        *x = Vec3::repeat(side * MAX_COORDINATE) - *x * (side * 1e140);
    }
    for a in &mut inp.alpha {
        *a = Vec3::new(MAX_STRENGTH, -MAX_STRENGTH, MAX_STRENGTH);
    }
    let sources = Sources::new(&inp.x).with_vortex(&inp.alpha);
    let kernel = Gaussian::new(1e140).expect("valid sigma");
    let mut fmm = Fmm::new(kernel, FmmParams::with_order_theta(6, 0.5)).expect("valid");
    let (field, _) = fmm
        .evaluate(&sources, Targets::Sources, Output::VelocityGradient)
        .expect("within the bounds");
    let exact = direct::evaluate(&kernel, &sources, Targets::Sources, Output::VelocityGradient, Par::Seq)
        .expect("within the bounds");
    for f in [&field, &exact] {
        assert!(f.velocity.iter().all(|u| u.iter().all(|c| c.is_finite())));
        assert!(f.gradient.iter().all(|g| g.iter().all(|c| c.is_finite())));
    }
}

/// Audit item 8: messages printed f64 with `{}`, so 1e-200 appeared as a 200-digit decimal; and
/// `GaussianWeight::new(1e-200, 1.0)` said it "needs a finite core size > 0" of a finite positive
/// value (1/(2σ²) overflows). Values now print in their short form, and the message says which.
#[test]
fn messages_print_extreme_values_short_and_say_what_is_wrong() {
    let tiny = -1e-200;
    let messages = [
        ParamError::InvalidTheta { theta: tiny }.to_string(),
        ParamError::InvalidTolerance { eps: tiny }.to_string(),
        ParamError::InvalidSingularTol { tol: tiny }.to_string(),
        FmmError::InvalidCutoff { value: tiny }.to_string(),
        FmmError::InvalidWeightAmplitude { value: -1e300 }.to_string(),
        FmmError::InvalidCoreSize { index: 3, value: tiny }.to_string(),
        FmmError::CoreSizeOutOfRange {
            index: 3,
            value: 1e-200,
            reference: 1e-150,
        }
        .to_string(),
    ];
    for m in &messages {
        assert!(m.contains("e-200") || m.contains("e300"), "{m}");
        assert!(!m.contains("00000000"), "a long decimal: {m}");
    }
    let err = vortex_fmm::pairs::GaussianWeight::new(1e-200, 1.0).expect_err("1/(2σ²) overflows");
    let m = err.to_string();
    assert!(
        m.contains("1e-200") && m.contains("finite and positive") && m.contains("rescale"),
        "{m}"
    );
    let m = FmmError::InvalidCoreSize { index: 0, value: -1.0 }.to_string();
    assert!(m.contains("needs a finite core size > 0"), "{m}");
}

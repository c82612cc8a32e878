//! Tolerance mode: over the trade study's distributions and core sizes, the error achieved
//! (measured here on every target against the full direct sum, not the engine's own sample) is at
//! most the requested ε, for ε = 1e-3, 1e-6, 1e-9; the engine's estimate is reported; the choice is
//! reused across calls.

use vortex_fmm::testing::{Distribution, Strengths, cloud_with, rel_l2_mat, rel_l2_vec};
use vortex_fmm::{Field, Fmm, Gaussian, Images, Output, Par, Sources, Stats, Targets, Vec3, direct};

/// The direct-sum u and ∇u at the sources themselves: the reference of every test here.
fn exact_field(kernel: &Gaussian, sources: &Sources<'_>) -> Field {
    direct::evaluate(kernel, sources, Targets::Sources, Output::VelocityGradient, Par::Rayon).expect("valid")
}

/// One tolerance-mode evaluation of u + ∇u at the sources, with its true relative L2 errors
/// (u, ∇u) over all targets against `exact`.
fn evaluate_with_true_errors(fmm: &mut Fmm<Gaussian>, sources: &Sources<'_>, exact: &Field) -> (Stats, f64, f64) {
    let (field, stats) = fmm
        .evaluate(sources, Targets::Sources, Output::VelocityGradient)
        .expect("valid");
    let eu = rel_l2_vec(&field.velocity, &exact.velocity);
    let eg = rel_l2_mat(&field.gradient, &exact.gradient);
    (stats, eu, eg)
}

/// Every combination of the list (27 cases at N = 4000, on two seeds). The engine accepts a
/// result when its 512-target estimate is below ε/2; the true error can exceed the estimate by the
/// sampling spread, so this test is the statistical evidence: over the 54 cases × 2 outputs the true
/// error must never exceed ε (a strict check with no margin of its own).
#[test]
fn achieved_error_is_within_tolerance_over_distributions_and_core_sizes() {
    let n = 4000;
    let mut worst: f64 = 0.0;
    for (dist, seed) in [Distribution::Uniform, Distribution::Helix, Distribution::Sheet]
        .into_iter()
        .flat_map(|d| [(d, 7), (d, 8)])
    {
        let c = cloud_with(dist, n, seed, Strengths::Smooth);
        let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
        for sigma_over_h in [0.5, 1.0, 4.0] {
            let kernel = Gaussian::new(sigma_over_h * c.h()).expect("valid");
            let exact = exact_field(&kernel, &sources);
            for eps in [1e-3, 1e-6, 1e-9] {
                let mut fmm =
                    Fmm::with_tolerance(Gaussian::new(sigma_over_h * c.h()).expect("valid"), eps).expect("valid");
                let (stats, eu, eg) = evaluate_with_true_errors(&mut fmm, &sources, &exact);
                let est = stats.estimate.expect("tolerance mode reports an estimate");
                let label = format!(
                    "{} σ/h {sigma_over_h} ε {eps:e}: p {} θ {} leaf {}: true u {eu:.2e} ∇u {eg:.2e}, est {:.2e} / {:.2e}",
                    dist.name(),
                    stats.params.order,
                    stats.params.theta,
                    stats.params.leaf_size,
                    est.err_u,
                    est.err_gradu.unwrap_or(f64::NAN)
                );
                println!("{label}");
                assert!(est.met, "{label}: estimate misses ε");
                assert!(eu <= eps && eg <= eps, "{label}");
                worst = worst.max(eu.max(eg) / eps);
            }
        }
    }
    println!("worst true error / ε = {worst:.3}");
}

/// The trade study's one miss (validation/README.md): N = 1e4 on the helix, σ/h = 0.5, ε = 1e-6.
/// There a setting's ∇u error is carried by ~10 targets under Gaussian-tensor translations of
/// cells larger than σ, which a uniform 512-target sample misses with probability ≈ 0.6; the
/// first call then accepted 3.3e-6 on an estimate of 4.3e-7. The risky stratum samples exactly
/// those targets. Checked on all 10⁴ targets against the full direct sum, after each of three
/// calls (the trade study reports the third), with no margin of its own.
#[test]
fn heavy_tailed_errors_under_risky_translations_are_sampled() {
    let c = cloud_with(Distribution::Helix, 10_000, 1, Strengths::Smooth);
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    let kernel = Gaussian::new(0.5 * c.h()).expect("valid");
    let exact = exact_field(&kernel, &sources);
    let eps = 1e-6;
    let mut fmm = Fmm::with_tolerance(kernel, eps).expect("valid");
    for call in 0..3 {
        let (stats, eu, eg) = evaluate_with_true_errors(&mut fmm, &sources, &exact);
        assert!(
            eu <= eps && eg <= eps,
            "call {call}: {:?}: err u {eu:e}, ∇u {eg:e}",
            stats.params
        );
    }
}

#[test]
fn choice_is_reused_and_estimates_follow_the_cloud() {
    let c = cloud_with(Distribution::Helix, 3000, 3, Strengths::Smooth);
    let mut fmm = Fmm::with_tolerance(Gaussian::new(c.h()).expect("valid"), 1e-6).expect("valid");
    let mut x = c.positions.clone();
    let mut chosen = Vec::new();
    for step in 0..4 {
        // A slowly moving cloud: a small rigid drift per call.
        for p in &mut x {
            *p += Vec3::new(1e-3, 0.0, 0.0);
        }
        let sources = Sources::new(&x).with_vortex(&c.alpha);
        let (_, stats) = fmm
            .evaluate(&sources, Targets::Sources, Output::Velocity)
            .expect("valid");
        let est = stats.estimate.expect("estimate");
        assert!(est.met && est.n_check > 0, "step {step}: {est:?}");
        chosen.push(stats.params);
    }
    // After the first calls the choice settles: the last two calls use the same setting.
    assert_eq!(chosen[2], chosen[3], "{chosen:?}");
}

/// Settled calls (the setting of the previous checked call repeated) check 128 targets and pool
/// them with the previous checks of that setting. Over the distributions and core sizes at
/// ε = 1e-3 and 1e-6, four calls on one cloud: every call's true error (all targets, full direct
/// sum) is within ε with no margin of its own, and the settled calls check at most 128 + 64
/// targets while their estimates rest on at least 512.
#[test]
fn settled_calls_check_fewer_targets_and_still_meet_the_tolerance() {
    let n = 4000;
    let mut settled_calls = 0;
    let mut retried_calls = 0;
    for dist in [Distribution::Uniform, Distribution::Helix, Distribution::Sheet] {
        let c = cloud_with(dist, n, 11, Strengths::Smooth);
        let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
        for sigma_over_h in [0.5, 1.0, 4.0] {
            let kernel = Gaussian::new(sigma_over_h * c.h()).expect("valid");
            let exact = exact_field(&kernel, &sources);
            for eps in [1e-3, 1e-6] {
                let mut fmm = Fmm::with_tolerance(kernel, eps).expect("valid");
                let mut previous = None;
                for call in 0..4 {
                    let (field, stats) = fmm
                        .evaluate(&sources, Targets::Sources, Output::VelocityGradient)
                        .expect("valid");
                    let est = stats.estimate.expect("estimate");
                    let eu = rel_l2_vec(&field.velocity, &exact.velocity);
                    let eg = rel_l2_mat(&field.gradient, &exact.gradient);
                    let label = format!(
                        "{} σ/h {sigma_over_h} ε {eps:e} call {call}: {:?}: true {eu:.2e} / {eg:.2e}, {est:?}",
                        dist.name(),
                        stats.params
                    );
                    assert!(eu <= eps && eg <= eps, "{label}");
                    if call > 0 && est.tries > 1 {
                        retried_calls += 1;
                    }
                    if previous == Some(stats.params) && est.tries == 1 && est.n_check <= 192 {
                        settled_calls += 1;
                        assert!(est.n_pooled >= 512, "{label}");
                    }
                    previous = Some(stats.params);
                }
            }
        }
    }
    // 18 evaluators × 3 later calls: most of them settle (a re-exploration or a widened check
    // takes a call out of this count, so it is not all 54).
    println!("{settled_calls} of 54 later calls settled, {retried_calls} needed a second evaluation");
    assert!(settled_calls >= 27, "{settled_calls} settled calls");
    // A later call that re-explores a cheaper candidate and fails pays for a second evaluation.
    // Measured: 8 of 54 with the stricter re-exploration target (`REEXPLORE_MARGIN` = 1.5 in
    // fmm/src/tolerance.rs), 14 when re-exploring at the first choice's ε/2; 11 separates them.
    assert!(
        retried_calls <= 11,
        "{retried_calls} later calls needed a second evaluation"
    );
}

/// A settled setting whose error grows: three calls with smooth strengths settle on a setting
/// (at N = 4000, ε = 1e-3: p 9, θ 0.7, true ∇u error 4.8e-4), then white-noise strengths on the
/// same points, whose error at that setting is 2.2e-3. Pooled with the earlier checks the
/// estimate would average part of the jump away; the call's own 128-target estimate sees it, the
/// evaluation is checked in full and the setting given up. The call must meet ε (true error,
/// all targets, no margin), in at most 3 tries.
#[test]
fn a_settled_setting_is_rechecked_when_the_error_grows() {
    let c = cloud_with(Distribution::Uniform, 4000, 12, Strengths::Smooth);
    let noisy = cloud_with(Distribution::Uniform, 4000, 12, Strengths::Random);
    assert_eq!(c.positions, noisy.positions);
    let kernel = Gaussian::new(c.h()).expect("valid");
    let eps = 1e-3;
    let mut fmm = Fmm::with_tolerance(kernel, eps).expect("valid");
    let smooth = Sources::new(&c.positions).with_vortex(&c.alpha);
    let mut settled = None;
    for _ in 0..3 {
        let (_, stats) = fmm
            .evaluate(&smooth, Targets::Sources, Output::VelocityGradient)
            .expect("valid");
        settled = Some(stats.params);
    }
    let random = Sources::new(&noisy.positions).with_vortex(&noisy.alpha);
    let exact = exact_field(&kernel, &random);
    let (stats, eu, eg) = evaluate_with_true_errors(&mut fmm, &random, &exact);
    let est = stats.estimate.expect("estimate");
    let label = format!(
        "{:?} after {settled:?}: true {eu:.2e} / {eg:.2e}, {est:?}",
        stats.params
    );
    assert!(eu <= eps && eg <= eps, "{label}");
    // The jump was seen: more than the settled call's 128 + 64 targets were checked, or the
    // setting changed.
    assert!(
        est.n_check > 192 || est.tries > 1 || Some(stats.params) != settled,
        "{label}"
    );
    // After the failed try the model's predictions carry the factor by which it missed there
    // (`Tuner::bias`), so the next candidate is chosen with the error level the check saw: 2
    // tries here (true 3.6e-4 / ε = 1e-3). Without it the fit, still averaging the smooth calls'
    // checks, crept up one setting per try and used all 4 (returning 1.0e-3 with ε/2 as the
    // choice target). One try more than measured allows for the model's slope being off.
    assert!(est.tries <= 3, "{label}");
}

#[test]
fn tolerance_mode_with_images_meets_the_tolerance() {
    let c = cloud_with(Distribution::Sheet, 2000, 5, Strengths::Smooth);
    let images = vortex_fmm::testing::images_around("rot:5", &c.positions).expect("valid");
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    let kernel = Gaussian::new(c.h()).expect("valid");
    let exact = direct::evaluate_with_images(
        &kernel,
        &sources,
        Targets::Sources,
        &images,
        Output::VelocityGradient,
        Par::Rayon,
    )
    .expect("valid");
    let mut fmm = Fmm::with_tolerance(kernel, 1e-6).expect("valid");
    let (field, stats) = fmm
        .evaluate_with_images(&sources, Targets::Sources, &images, Output::VelocityGradient)
        .expect("valid");
    let eu = rel_l2_vec(&field.velocity, &exact.velocity);
    let eg = rel_l2_mat(&field.gradient, &exact.gradient);
    assert!(eu <= 1e-6 && eg <= 1e-6, "u {eu:e} ∇u {eg:e} ({:?})", stats.estimate);
    assert_eq!(Images::none().len(), 1);
}

#[test]
fn bad_tolerances_are_rejected() {
    for eps in [0.0, -1e-3, 1.0, f64::NAN, f64::INFINITY] {
        let err = Fmm::with_tolerance(Gaussian::new(0.1).expect("valid"), eps).expect_err("must be rejected");
        assert!(err.to_string().contains("tolerance"), "{err}");
    }
}

/// Audit item 1: `TuneConfig` was never validated, so `n_check: 0` reported `met` with an
/// estimate of 6e-11 against true errors of 1e-6, a NaN or zero `choose_margin` picked p = 0, and
/// an `accept_margin` ≤ 0 accepted anything. Every out-of-range field is now an error naming it,
/// from `with_tolerance_config` and from `TuneConfig::validate`.
#[test]
fn invalid_tune_configs_are_rejected_naming_the_field() {
    use vortex_fmm::tolerance::{MAX_TRIES, MIN_CHECK};
    use vortex_fmm::{FmmError, ParamError, TuneConfig};
    let base = TuneConfig::default();
    assert_eq!(base.validate(), Ok(()));
    let bad = [
        ("n_check", TuneConfig { n_check: 0, ..base }),
        (
            "n_check",
            TuneConfig {
                n_check: MIN_CHECK - 1,
                ..base
            },
        ),
        (
            "n_check_settled",
            TuneConfig {
                n_check_settled: 0,
                ..base
            },
        ),
        (
            "n_check_settled",
            TuneConfig {
                n_check_settled: base.n_check + 1,
                ..base
            },
        ),
        (
            "settled_check_budget",
            TuneConfig {
                settled_check_budget: f64::NAN,
                ..base
            },
        ),
        (
            "settled_check_budget",
            TuneConfig {
                settled_check_budget: -0.1,
                ..base
            },
        ),
        (
            "choose_margin",
            TuneConfig {
                choose_margin: f64::NAN,
                ..base
            },
        ),
        (
            "choose_margin",
            TuneConfig {
                choose_margin: 0.0,
                ..base
            },
        ),
        (
            "choose_margin",
            TuneConfig {
                choose_margin: f64::INFINITY,
                ..base
            },
        ),
        (
            "accept_margin",
            TuneConfig {
                accept_margin: 0.0,
                ..base
            },
        ),
        (
            "accept_margin",
            TuneConfig {
                accept_margin: -2.0,
                ..base
            },
        ),
        (
            "accept_margin",
            TuneConfig {
                accept_margin: 0.5,
                ..base
            },
        ),
        ("max_tries", TuneConfig { max_tries: 0, ..base }),
        (
            "max_tries",
            TuneConfig {
                max_tries: MAX_TRIES + 1,
                ..base
            },
        ),
        ("check_every", TuneConfig { check_every: 0, ..base }),
    ];
    for (field, config) in bad {
        let err = config.validate().expect_err(field);
        let named = match &err {
            ParamError::InvalidTuneCount { field, .. } | ParamError::InvalidTuneFactor { field, .. } => *field,
            other => panic!("{field}: unexpected {other:?}"),
        };
        assert_eq!(named, field);
        assert!(err.to_string().contains(field), "{err}");
        let built = Fmm::with_tolerance_config(Gaussian::new(0.1).expect("valid"), 1e-6, config);
        assert!(
            // Compared as text: a NaN field makes the errors unequal under PartialEq.
            matches!(&built, Err(FmmError::InvalidParams(e)) if e.to_string() == err.to_string()),
            "{field}: {:?}",
            built.err()
        );
    }
    // The boundary values are accepted.
    let edge = TuneConfig {
        n_check: MIN_CHECK,
        n_check_settled: MIN_CHECK,
        settled_check_budget: 0.0,
        choose_margin: 1.0,
        accept_margin: 1.0,
        max_tries: MAX_TRIES,
        check_every: 1,
        par: Par::Seq,
    };
    assert_eq!(edge.validate(), Ok(()));
}

/// Audit item 5: at ε = 1e-12 no candidate is predicted to meet ε/2, and the fallback was the fixed
/// (p 20, θ 0.3, leaf 32), run again after it failed: 4 tries, 41 s, `met = false` at a ∇u error
/// of 2.4e-10 (its mollified translations between cells a few σ apart do not converge by p = 20).
/// The fallback now takes the cheapest setting at the largest order that has not failed, here
/// leaf 64, which meets ε. The true errors are held to ε itself, as in the test above.
#[test]
fn a_tight_tolerance_is_met_without_repeating_a_failed_setting() {
    let c = vortex_fmm::testing::cloud(Distribution::Uniform, 3000, 7);
    let kernel = Gaussian::new(c.h()).expect("valid");
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    let exact = exact_field(&kernel, &sources);
    let mut fmm = Fmm::with_tolerance(kernel, 1e-12).expect("valid");
    let (stats, eu, eg) = evaluate_with_true_errors(&mut fmm, &sources, &exact);
    let est = stats.estimate.expect("tolerance mode");
    assert!(est.met, "{est:?} at {:?}", stats.params);
    assert!(est.tries <= 2, "{est:?}");
    assert!(eu <= 1e-12 && eg <= 1e-12, "u {eu:e} ∇u {eg:e} at {:?}", stats.params);
}

/// Strengths at the engine's bound (1e150) make ∇u about 1e155, whose square overflows: the
/// estimate's sums are scaled, so tolerance mode still meets ε and reports a finite estimate.
/// The true errors are measured on the fields divided by the strength scale (their own squares
/// would overflow too) and held to ε, as in the tests above.
#[test]
fn tolerance_mode_meets_eps_on_fields_whose_squares_overflow() {
    let c = vortex_fmm::testing::cloud(Distribution::Uniform, 20_000, 7);
    // The strongest component at 0.9e150, just inside the bound.
    let big = 0.9e150 / c.alpha.iter().map(|a| a.amax()).fold(0.0, f64::max);
    let alpha: Vec<Vec3> = c.alpha.iter().map(|a| a * big).collect();
    // A cloud of side 1 cm: ∇u ∝ α/L³ grows by 1e6.
    let positions: Vec<Vec3> = c.positions.iter().map(|x| x * 0.01).collect();
    let kernel = Gaussian::new(0.01 * c.h()).expect("valid");
    let sources = Sources::new(&positions).with_vortex(&alpha);
    let exact = exact_field(&kernel, &sources);
    let largest = exact.gradient.iter().map(|g| g.amax()).fold(0.0, f64::max);
    assert!(largest > 1e154, "the test needs |∇u|² to overflow: {largest:e}");
    let mut fmm = Fmm::with_tolerance(kernel, 1e-6).expect("valid");
    let (field, stats) = fmm
        .evaluate(&sources, Targets::Sources, Output::VelocityGradient)
        .expect("valid");
    let est = stats.estimate.expect("tolerance mode");
    // Unscaled, Σ‖f‖² overflowed: err_u came out 0 and err_gradu NaN.
    let eg_est = est.err_gradu.unwrap_or(f64::NAN);
    assert!(
        est.met && est.err_u > 0.0 && eg_est > 0.0 && eg_est.is_finite(),
        "{est:?}"
    );
    let unscaled = |f: &Field| Field {
        velocity: f.velocity.iter().map(|v| v / big).collect(),
        gradient: f.gradient.iter().map(|g| g / big).collect(),
    };
    let (got, want) = (unscaled(&field), unscaled(&exact));
    let eu = rel_l2_vec(&got.velocity, &want.velocity);
    let eg = rel_l2_mat(&got.gradient, &want.gradient);
    assert!(eu <= 1e-6 && eg <= 1e-6, "u {eu:e} ∇u {eg:e} at {:?}", stats.params);
}

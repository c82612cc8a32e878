//! Degenerate and extreme inputs (DESIGN §4.6, STYLE "Degenerate and extreme cases"): every row of
//! the table is a test. "Equals direct" means the relative L2 error of u and ∇u against the direct
//! sum is within [`HIGH_TOL`], the accuracy `accuracy.rs` establishes for [`high_params`].

mod common;

use common::{
    EPS, HIGH_TOL, epsilon_dot, errors, fmm_stats, gaussian_particle, high_params, is_finite, params_leaf,
    points_in_box, rng, scalars, singular_particle, vectors,
};
use vortex_fmm::{
    Field, Fmm, FmmError, FmmParams, Gaussian, Kernel, MAX_DEPTH, MAX_ORDER, Mat3, Output, ParamError, Singular,
    Sources, Targets, Vec3,
};

const GRAD: Output = Output::VelocityGradient;
const INV_4PI: f64 = 0.25 / std::f64::consts::PI;

/// Asserts that the FMM at the accurate setting equals the direct sum and is finite; returns its
/// statistics and the errors.
fn assert_equals_direct<K: Kernel>(
    label: &str,
    kernel: &K,
    params: FmmParams,
    sources: &Sources<'_>,
    targets: Targets<'_>,
) -> (f64, f64) {
    let (field, stats) = fmm_stats(kernel, params, sources, targets, GRAD);
    let exact = common::direct(kernel, sources, targets, GRAD);
    assert!(is_finite(&field), "{label}: non-finite FMM field");
    assert!(is_finite(&exact), "{label}: non-finite direct field");
    assert!(
        stats.depth <= params.max_depth,
        "{label}: depth {} > {}",
        stats.depth,
        params.max_depth
    );
    let (eu, eg) = errors(&field, &exact);
    eprintln!(
        "{label}: err_u={eu:.2e} err_gradu={eg:.2e} m2l={} depth={}",
        stats.n_m2l, stats.depth
    );
    assert!(
        eu <= HIGH_TOL && eg <= HIGH_TOL,
        "{label}: err_u {eu:e}, err_gradu {eg:e}"
    );
    (eu, eg)
}

/// |a − b| ≤ tol·|b| for vectors and matrices (Frobenius), with `what` in the message.
fn assert_close_vec(a: Vec3, b: Vec3, tol: f64, what: &str) {
    assert!((a - b).norm() <= tol * b.norm(), "{what}: {a:?} vs {b:?}");
}

fn assert_close_mat(a: &Mat3, b: &Mat3, tol: f64, what: &str) {
    assert!((a - b).norm() <= tol * b.norm(), "{what}: {a:?} vs {b:?}");
}

/// D_1(0) = −√(2/π)/(3·4π σ³): the self-gradient of a Gaussian particle is D_1(0) ε_ijl α_l.
fn gaussian_self_gradient(alpha: Vec3, sigma: f64) -> Mat3 {
    let d1_0 = -(2.0 / std::f64::consts::PI).sqrt() * INV_4PI / (3.0 * sigma.powi(3));
    d1_0 * epsilon_dot(alpha)
}

#[test]
fn no_sources_gives_empty_or_zero_fields() {
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    let (x, a): (Vec<Vec3>, Vec<Vec3>) = (Vec::new(), Vec::new());
    let sources = Sources::new(&x).with_vortex(&a);
    let probes = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 2.0, 3.0)];
    let mut fmm = Fmm::new(kernel, FmmParams::default()).expect("valid");
    let (f, stats) = fmm.evaluate(&sources, Targets::Sources, GRAD).expect("N = 0 is valid");
    assert!(f.velocity.is_empty() && f.gradient.is_empty());
    assert_eq!(stats.n_m2l + stats.n_p2p_pairs, 0);
    let (f, _) = fmm
        .evaluate(&sources, Targets::Points(&probes), GRAD)
        .expect("N = 0 is valid");
    assert_eq!(f, Field::zeros(probes.len(), true));
    let d = common::direct(&kernel, &sources, Targets::Points(&probes), GRAD);
    assert_eq!(d, Field::zeros(probes.len(), true));
}

#[test]
fn no_targets_gives_empty_field() {
    let mut rng = rng(1);
    let x = points_in_box(&mut rng, 100, 0.0, 1.0);
    let a = vectors(&mut rng, 100, 1.0);
    let sources = Sources::new(&x).with_vortex(&a);
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    let f = common::fmm(kernel, FmmParams::default(), &sources, Targets::Points(&[]), GRAD);
    assert!(f.velocity.is_empty() && f.gradient.is_empty());
    let d = common::direct(&kernel, &sources, Targets::Points(&[]), GRAD);
    assert!(d.velocity.is_empty() && d.gradient.is_empty());
}

#[test]
fn sources_without_strengths_give_zero_field() {
    let mut rng = rng(2);
    let x = points_in_box(&mut rng, 300, 0.0, 1.0);
    let sources = Sources::new(&x);
    let f = common::fmm(
        Gaussian::new(0.1).expect("valid sigma"),
        params_leaf(6, 0.5, 16),
        &sources,
        Targets::Sources,
        GRAD,
    );
    assert_eq!(f, Field::zeros(x.len(), true));
}

#[test]
fn one_source_matches_closed_form() {
    let sigma = 0.3;
    let kernel = Gaussian::new(sigma).expect("valid sigma");
    let x = [Vec3::new(0.2, -0.1, 0.4)];
    let a = [Vec3::new(0.3, -1.2, 0.7)];
    let sources = Sources::new(&x).with_vortex(&a);
    // ρ from 0.5 to 20: core, transition and singular tail; the closed form does not cancel there.
    let probes: Vec<Vec3> = [0.5, 1.0, 2.0, 4.0, 20.0]
        .iter()
        .map(|&rho| x[0] + Vec3::new(0.48, -0.6, 0.64) * (rho * sigma))
        .collect();
    let f = common::fmm(kernel, FmmParams::default(), &sources, Targets::Points(&probes), GRAD);
    for (i, p) in probes.iter().enumerate() {
        let (u, g) = gaussian_particle(*p, x[0], a[0], sigma);
        // erf, exp and a two-term difference that cancels by at most a factor 2: a few ulps.
        assert_close_vec(f.velocity[i], u, 1e-13, "velocity");
        assert_close_mat(&f.gradient[i], &g, 1e-13, "gradient");
    }
    // The singular kernel: the point vortex.
    let f = common::fmm(Singular, FmmParams::default(), &sources, Targets::Points(&probes), GRAD);
    for (i, p) in probes.iter().enumerate() {
        let (u, g) = singular_particle(*p, x[0], a[0]);
        assert_close_vec(f.velocity[i], u, 1e-14, "singular velocity");
        assert_close_mat(&f.gradient[i], &g, 1e-14, "singular gradient");
    }
}

#[test]
fn self_target_has_zero_velocity_and_the_analytic_gradient() {
    let sigma = 0.05;
    let kernel = Gaussian::new(sigma).expect("valid sigma");
    let x = [Vec3::new(0.3, 0.1, -0.2)];
    let a = [Vec3::new(0.4, -0.9, 1.3)];
    let sources = Sources::new(&x).with_vortex(&a);
    let expected = gaussian_self_gradient(a[0], sigma);
    for f in [
        common::fmm(kernel, FmmParams::default(), &sources, Targets::Sources, GRAD),
        common::fmm(kernel, FmmParams::default(), &sources, Targets::Points(&x), GRAD),
        common::direct(&kernel, &sources, Targets::Sources, GRAD),
    ] {
        assert_eq!(f.velocity[0], Vec3::zeros(), "a particle does not move itself");
        // D_1(0) ε α: one product per entry, ≤ 4 ulps.
        assert_close_mat(&f.gradient[0], &expected, 4.0 * EPS, "self gradient");
    }
    // The singular kernel drops the self pair: zero velocity and gradient.
    let f = common::fmm(Singular, FmmParams::default(), &sources, Targets::Sources, GRAD);
    assert_eq!(f, Field::zeros(1, true));
}

#[test]
fn two_sources_match_closed_form() {
    let sigma = 0.2;
    let kernel = Gaussian::new(sigma).expect("valid sigma");
    let x = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.15, -0.2, 0.1)];
    let a = [Vec3::new(1.0, 0.5, -0.3), Vec3::new(-0.2, 0.8, 0.6)];
    let sources = Sources::new(&x).with_vortex(&a);
    let f = common::fmm(kernel, FmmParams::default(), &sources, Targets::Sources, GRAD);
    let fs = common::fmm(Singular, FmmParams::default(), &sources, Targets::Sources, GRAD);
    for i in 0..2 {
        let j = 1 - i;
        let (u, g) = gaussian_particle(x[i], x[j], a[j], sigma);
        assert_close_vec(f.velocity[i], u, 1e-13, "gaussian velocity");
        assert_close_mat(
            &f.gradient[i],
            &(g + gaussian_self_gradient(a[i], sigma)),
            1e-13,
            "gaussian gradient",
        );
        let (u, g) = singular_particle(x[i], x[j], a[j]);
        assert_close_vec(fs.velocity[i], u, 1e-14, "singular velocity");
        assert_close_mat(&fs.gradient[i], &g, 1e-14, "singular gradient");
    }
}

/// A cloud with many exactly coincident particles: `n_same` at one point, `n_rest` uniform.
fn coincident_cloud(seed: u64, n_same: usize, n_rest: usize) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut rng = rng(seed);
    let mut x = vec![Vec3::new(0.5, 0.25, 0.75); n_same];
    x.extend(points_in_box(&mut rng, n_rest, 0.0, 1.0));
    let a = vectors(&mut rng, x.len(), 1e-3);
    (x, a)
}

#[test]
fn many_coincident_particles_equal_direct() {
    let (x, a) = coincident_cloud(3, 500, 500);
    let sources = Sources::new(&x).with_vortex(&a);
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    assert_equals_direct(
        "coincident gaussian",
        &kernel,
        high_params(),
        &sources,
        Targets::Sources,
    );
    assert_equals_direct(
        "coincident singular",
        &Singular,
        high_params(),
        &sources,
        Targets::Sources,
    );
    // A shallow depth limit: the coincident leaf and others stay above leaf_size.
    let shallow = FmmParams {
        max_depth: 3,
        ..high_params()
    };
    assert_equals_direct("coincident depth 3", &kernel, shallow, &sources, Targets::Sources);
    // All particles coincident: the tree is a single unsplittable leaf.
    let same = vec![Vec3::new(0.1, 0.2, 0.3); 200];
    let (field, stats) = fmm_stats(
        kernel,
        high_params(),
        &Sources::new(&same).with_vortex(&a[..200]),
        Targets::Sources,
        GRAD,
    );
    assert_eq!((stats.depth, stats.n_leaves, stats.n_m2l), (0, 1, 0));
    assert!(
        field.velocity.iter().all(|u| *u == Vec3::zeros()),
        "coincident Gaussian particles do not move each other"
    );
    let sum: Vec3 = a[..200].iter().sum();
    // 200 terms summed in another order, with |Σα| ≈ Σ|α|/14: eps·200·14 ≈ 6e-13.
    assert_close_mat(
        &field.gradient[0],
        &gaussian_self_gradient(sum, 0.1),
        1e-12,
        "sum of self gradients",
    );
}

#[test]
fn all_points_on_a_line_equal_direct() {
    let mut rng = rng(4);
    let n = 1500;
    let x: Vec<Vec3> = scalars(&mut rng, n, 1.0)
        .into_iter()
        .map(|t| Vec3::new(t, 0.3, -0.2))
        .collect();
    let a = vectors(&mut rng, n, 1e-3);
    let sources = Sources::new(&x).with_vortex(&a);
    let probes = points_in_box(&mut rng, 500, -1.0, 1.0);
    let kernel = Gaussian::new(4.0 / n as f64).expect("valid sigma");
    assert_equals_direct("line gaussian", &kernel, high_params(), &sources, Targets::Sources);
    assert_equals_direct(
        "line gaussian probes",
        &kernel,
        high_params(),
        &sources,
        Targets::Points(&probes),
    );
    // Targets on a line too (the target tree has zero extent in two directions).
    let line_targets: Vec<Vec3> = x.iter().map(|p| p + Vec3::new(0.0, 0.01, 0.0)).collect();
    assert_equals_direct(
        "line singular",
        &Singular,
        high_params(),
        &sources,
        Targets::Points(&line_targets),
    );
}

#[test]
fn all_points_on_a_plane_equal_direct() {
    let mut rng = rng(5);
    let n = 2000;
    let x: Vec<Vec3> = (0..n)
        .map(|_| {
            Vec3::new(
                rand::Rng::gen_range(&mut rng, 0.0..1.0),
                rand::Rng::gen_range(&mut rng, 0.0..1.0),
                0.25,
            )
        })
        .collect();
    let a = vectors(&mut rng, n, 1e-3);
    let sources = Sources::new(&x).with_vortex(&a);
    let kernel = Gaussian::new(1.0 / (n as f64).sqrt()).expect("valid sigma");
    assert_equals_direct("plane gaussian", &kernel, high_params(), &sources, Targets::Sources);
    assert_equals_direct("plane singular", &Singular, high_params(), &sources, Targets::Sources);
}

#[test]
fn points_on_bounding_box_faces_and_corners_equal_direct() {
    // An 11³ lattice on [0, 1]³: faces, edges and corners of the bounding box are all occupied, and
    // the lattice planes x = 0.5 lie exactly on the first split planes.
    let x: Vec<Vec3> = (0..11 * 11 * 11)
        .map(|i| {
            Vec3::new(
                (i % 11) as f64 / 10.0,
                (i / 11 % 11) as f64 / 10.0,
                (i / 121) as f64 / 10.0,
            )
        })
        .collect();
    let mut rng = rng(6);
    let a = vectors(&mut rng, x.len(), 1e-3);
    let sources = Sources::new(&x).with_vortex(&a);
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    assert_equals_direct("lattice gaussian", &kernel, high_params(), &sources, Targets::Sources);
    // Random points plus the eight corners of their bounding box, as explicit targets.
    let mut y = points_in_box(&mut rng, 1000, 0.0, 1.0);
    y.extend((0..8).map(|c| Vec3::new((c & 1) as f64, (c >> 1 & 1) as f64, (c >> 2) as f64)));
    let b = vectors(&mut rng, y.len(), 1e-3);
    let sources = Sources::new(&y).with_vortex(&b);
    assert_equals_direct("corners singular", &Singular, high_params(), &sources, Targets::Sources);
    assert_equals_direct(
        "corners gaussian targets",
        &kernel,
        high_params(),
        &sources,
        Targets::Points(&x),
    );
}

#[test]
fn tiny_core_equals_the_singular_kernel() {
    let mut rng = rng(7);
    let n = 1000;
    let x = points_in_box(&mut rng, n, 0.0, 1.0);
    let a = vectors(&mut rng, n, 1e-3);
    let probes = points_in_box(&mut rng, 300, -0.5, 1.5);
    let sources = Sources::new(&x).with_vortex(&a);
    let h = 1.0 / (n as f64).cbrt();
    for sigma_over_h in [1e-8, 1e-10] {
        let kernel = Gaussian::new(sigma_over_h * h).expect("valid sigma");
        // Every pair is ≫ 10σ apart, where q(ρ) = 1 to machine precision: the singular kernel.
        let singular = common::direct(&Singular, &sources, Targets::Sources, GRAD);
        let (field, _) = fmm_stats(kernel, high_params(), &sources, Targets::Sources, GRAD);
        assert!(is_finite(&field), "sigma/h={sigma_over_h}: non-finite");
        let (eu, _) = errors(&field, &singular);
        assert!(
            eu <= HIGH_TOL,
            "sigma/h={sigma_over_h}: velocity at sources vs singular {eu:e}"
        );
        // At the sources the gradient adds the (huge, finite) self term D_1(0) ε α.
        for (g, (gs, ai)) in field.gradient.iter().zip(singular.gradient.iter().zip(&a)) {
            let expected = gaussian_self_gradient(*ai, sigma_over_h * h);
            assert_close_mat(g, &(gs + expected), 1e-12, "self term dominates");
        }
        // Away from the particles the gradient is the singular one.
        let (field, _) = fmm_stats(kernel, high_params(), &sources, Targets::Points(&probes), GRAD);
        let singular = common::direct(&Singular, &sources, Targets::Points(&probes), GRAD);
        let (eu, eg) = errors(&field, &singular);
        assert!(
            eu <= HIGH_TOL && eg <= HIGH_TOL,
            "sigma/h={sigma_over_h}: probes {eu:e} {eg:e}"
        );
    }
}

#[test]
fn huge_core_is_finite_and_equals_direct() {
    let mut rng = rng(8);
    let x = points_in_box(&mut rng, 1500, 0.0, 1.0);
    let a = vectors(&mut rng, x.len(), 1e-3);
    let sources = Sources::new(&x).with_vortex(&a);
    for sigma in [1e4, 1e6] {
        let kernel = Gaussian::new(sigma).expect("valid sigma");
        let (field, _) = fmm_stats(kernel, high_params(), &sources, Targets::Sources, GRAD);
        let exact = common::direct(&kernel, &sources, Targets::Sources, GRAD);
        assert!(is_finite(&field) && is_finite(&exact));
        // u ~ |α| r/σ³ ≈ 1e-15 (σ = 1e4): tiny but not flushed to zero.
        assert!(exact.velocity.iter().any(|u| u.norm() > 0.0));
        // For σ ≫ cell separations the Taylor terms fall like (d/σ)^k: only round-off of the
        // N-term sums remains, eps·N ≈ 3e-13.
        let (eu, eg) = errors(&field, &exact);
        assert!(
            eu <= EPS * x.len() as f64 && eg <= EPS * x.len() as f64,
            "sigma={sigma}: {eu:e} {eg:e}"
        );
    }
}

#[test]
fn clusters_far_apart_equal_direct() {
    let mut rng = rng(9);
    let mut x = points_in_box(&mut rng, 1000, 0.0, 1.0);
    x.extend(
        points_in_box(&mut rng, 1000, 0.0, 1.0)
            .into_iter()
            .map(|p| p + Vec3::new(1e6, -3e5, 5e5)),
    );
    let a = vectors(&mut rng, x.len(), 1e-3);
    let sources = Sources::new(&x).with_vortex(&a);
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    assert_equals_direct(
        "clusters 1e6 apart gaussian",
        &kernel,
        high_params(),
        &sources,
        Targets::Sources,
    );
    assert_equals_direct(
        "clusters 1e6 apart singular",
        &Singular,
        high_params(),
        &sources,
        Targets::Sources,
    );
}

#[test]
fn offset_by_1e8_keeps_the_field() {
    let mut rng = rng(10);
    let n = 1500;
    let x = points_in_box(&mut rng, n, 0.0, 1.0);
    let a = vectors(&mut rng, n, 1e-3);
    let sigma = 1.0 / (n as f64).cbrt();
    let kernel = Gaussian::new(sigma).expect("valid sigma");
    let offset = Vec3::new(1e8, -2e8, 3e8);
    let far: Vec<Vec3> = x.iter().map(|p| p + offset).collect();
    // far − offset is exact (Sterbenz), so `back` is exactly the geometry the FMM sees at 1e8.
    let back: Vec<Vec3> = far.iter().map(|p| p - offset).collect();
    let rounding = x.iter().zip(&back).map(|(p, q)| (p - q).amax()).fold(0.0, f64::max);
    // Half an ulp of 3e8 is 3e-8.
    assert!(rounding <= 3e-8 && rounding > 0.0);
    let (field_far, _) = fmm_stats(
        kernel,
        high_params(),
        &Sources::new(&far).with_vortex(&a),
        Targets::Sources,
        GRAD,
    );
    let exact_back = common::direct(&kernel, &Sources::new(&back).with_vortex(&a), Targets::Sources, GRAD);
    let (eu, eg) = errors(&field_far, &exact_back);
    assert!(
        eu <= HIGH_TOL && eg <= HIGH_TOL,
        "offset vs exact geometry: {eu:e} {eg:e}"
    );
    // Against the unrounded cloud: the rounding moves points by δ ≤ 3e-8, changing the field by
    // ~ δ/σ relatively (σ is the field's shortest length scale here); factor 10 for slack.
    let exact = common::direct(&kernel, &Sources::new(&x).with_vortex(&a), Targets::Sources, GRAD);
    let (eu, eg) = errors(&field_far, &exact);
    let tol = HIGH_TOL + 10.0 * rounding / sigma;
    assert!(
        eu <= tol && eg <= tol,
        "offset vs original: {eu:e} {eg:e} (tol {tol:e})"
    );
}

#[test]
fn order_zero_is_finite() {
    let mut rng = rng(11);
    let x = points_in_box(&mut rng, 1500, 0.0, 1.0);
    let a = vectors(&mut rng, x.len(), 1e-3);
    let s = scalars(&mut rng, x.len(), 1e-3);
    let m = vectors(&mut rng, x.len(), 1e-4);
    let sources = Sources::new(&x).with_vortex(&a).with_source(&s).with_dipole(&m);
    for output in [Output::Velocity, GRAD] {
        let (f, stats) = fmm_stats(
            Gaussian::new(0.1).expect("valid sigma"),
            params_leaf(0, 0.5, 16),
            &sources,
            Targets::Sources,
            output,
        );
        assert!(stats.n_m2l > 0 && is_finite(&f));
        let (f, _) = fmm_stats(Singular, params_leaf(0, 0.5, 16), &sources, Targets::Sources, output);
        assert!(is_finite(&f));
    }
}

#[test]
fn max_order_is_finite_and_accurate() {
    let mut rng = rng(12);
    let n = 1000;
    let unit = points_in_box(&mut rng, n, 0.0, 1.0);
    let a = vectors(&mut rng, n, 1e-3);
    let params = params_leaf(MAX_ORDER, 0.5, 32);
    for scale in [1.0, 1e-6, 1e6] {
        let x: Vec<Vec3> = unit.iter().map(|p| p * scale).collect();
        let sources = Sources::new(&x).with_vortex(&a);
        let kernel = Gaussian::new(0.1 * scale).expect("valid sigma");
        for (name, (field, stats), exact) in [
            (
                "gaussian",
                fmm_stats(kernel, params, &sources, Targets::Sources, GRAD),
                common::direct(&kernel, &sources, Targets::Sources, GRAD),
            ),
            (
                "singular",
                fmm_stats(Singular, params, &sources, Targets::Sources, GRAD),
                common::direct(&Singular, &sources, Targets::Sources, GRAD),
            ),
        ] {
            assert!(stats.n_m2l > 0 && is_finite(&field), "{name} scale {scale}: non-finite");
            let (eu, eg) = errors(&field, &exact);
            eprintln!("max order {name} scale {scale}: err_u={eu:.2e} err_gradu={eg:.2e}");
            // θ^p = 0.5^20 ≈ 1e-6 for the gradient's truncation, with the measured constants ≤ 1.5.
            assert!(eu <= 1e-6 && eg <= 2e-6, "{name} scale {scale}: {eu:e} {eg:e}");
        }
    }
}

/// Regression (found while building the engine): at high order, derivative tensors built from
/// D_n(r) ∝ r^−(2n+1) overflowed f64 once r ≲ 1e-7 at n = 20, although the field (∝ 1/r²) is finite;
/// cells that small appear at unit scale whenever particles cluster, and inf·0 in M2L gave NaN.
/// Fixed by building the tensors from the scaled sequence d_n = r^(2n+1) D_n in tree-length units
/// (`expansion::derivatives`, Scaling). DESIGN §4.6: "order p from 0 to the maximum (no overflow or NaN)".
#[test]
fn max_order_with_a_micro_cluster_is_finite() {
    let mut rng = rng(17);
    let mut x = points_in_box(&mut rng, 1000, 0.0, 1.0);
    x.extend(common::points_in_ball(&mut rng, 500, Vec3::new(0.3, 0.6, 0.2), 1e-7));
    let a = vectors(&mut rng, x.len(), 1e-3);
    let sources = Sources::new(&x).with_vortex(&a);
    let params = FmmParams::with_order_theta(MAX_ORDER, 0.5);
    let gaussian = Gaussian::new(1e-8).expect("valid sigma");
    for (name, kernel) in [
        ("singular", &Singular as &dyn Kernel),
        ("gaussian sigma=1e-8", &gaussian),
    ] {
        let (field, _) = fmm_stats(kernel, params, &sources, Targets::Sources, GRAD);
        let exact = common::direct(&kernel, &sources, Targets::Sources, GRAD);
        assert!(is_finite(&exact), "{name}: the direct sum is finite");
        let bad = field
            .velocity
            .iter()
            .filter(|u| !u.iter().all(|c| c.is_finite()))
            .count();
        assert_eq!(
            bad,
            0,
            "{name}: {bad} of {} targets non-finite at p = MAX_ORDER",
            x.len()
        );
        let (eu, eg) = errors(&field, &exact);
        // Same bound as max_order_is_finite_and_accurate: θ^p = 0.5^20 ≈ 1e-6.
        assert!(eu <= 1e-6 && eg <= 2e-6, "{name}: {eu:e} {eg:e}");
    }
}

#[test]
fn order_above_max_is_rejected() {
    let err = Fmm::new(Singular, FmmParams::with_order_theta(MAX_ORDER + 1, 0.5)).expect_err("order too high");
    assert_eq!(
        err,
        FmmError::InvalidParams(ParamError::OrderTooHigh {
            order: MAX_ORDER + 1,
            max: MAX_ORDER
        })
    );
}

#[test]
fn theta_zero_equals_direct_to_round_off() {
    let mut rng = rng(13);
    let x = points_in_box(&mut rng, 1500, 0.0, 1.0);
    let a = vectors(&mut rng, x.len(), 1e-3);
    let s = scalars(&mut rng, x.len(), 1e-3);
    let m = vectors(&mut rng, x.len(), 1e-4);
    let sources = Sources::new(&x).with_vortex(&a).with_source(&s).with_dipole(&m);
    let probes = points_in_box(&mut rng, 300, -0.5, 1.5);
    for targets in [Targets::Sources, Targets::Points(&probes)] {
        for (name, kernel) in [
            ("gaussian", &Gaussian::new(0.08).expect("valid sigma") as &dyn Kernel),
            ("singular", &Singular),
        ] {
            let (field, stats) = fmm_stats(kernel, params_leaf(8, 0.0, 16), &sources, targets, GRAD);
            assert_eq!(stats.n_m2l, 0, "θ = 0 must keep every pair in the near field");
            let exact = common::direct(&kernel, &sources, targets, GRAD);
            let (eu, eg) = errors(&field, &exact);
            // Same pair terms, summed in another order: eps·N ≈ 3e-13 relative; 1e-12 with slack.
            assert!(eu <= 1e-12 && eg <= 1e-12, "{name}: {eu:e} {eg:e}");
        }
    }
}

#[test]
fn leaf_size_one_equals_direct() {
    // One point per leaf: the deepest trees, and almost every pair goes through M2L, so the error is
    // the pure far-field truncation: u ~ θ^p and ∇u ~ θ^(p−1) with C ≤ 1.5 (operators.rs).
    let mut rng = rng(15);
    let x = points_in_box(&mut rng, 300, 0.0, 1.0);
    let a = vectors(&mut rng, x.len(), 1e-3);
    let sources = Sources::new(&x).with_vortex(&a);
    let params = FmmParams {
        leaf_size: 1,
        ..high_params()
    };
    let (p, theta) = (params.order as i32, params.theta);
    for (name, kernel) in [
        ("gaussian", &Gaussian::new(0.1).expect("valid sigma") as &dyn Kernel),
        ("singular", &Singular),
    ] {
        let (field, stats) = fmm_stats(kernel, params, &sources, Targets::Sources, GRAD);
        let exact = common::direct(&kernel, &sources, Targets::Sources, GRAD);
        assert!(is_finite(&field));
        assert!(
            stats.n_p2p_pairs < (x.len() * x.len() / 10) as u64,
            "{name}: leaf 1 should be far-field dominated"
        );
        let (eu, eg) = errors(&field, &exact);
        eprintln!("leaf 1 {name}: err_u={eu:.2e} err_gradu={eg:.2e} depth={}", stats.depth);
        // C = 3: the per-pair order (traversal.rs) spends the margin of the better-separated pairs,
        // so they all contribute near the worst pair's bound; measured C = 2.2 for ∇u (1.7 with
        // every pair at order p).
        assert!(
            eu <= 3.0 * theta.powi(p) && eg <= 3.0 * theta.powi(p - 1),
            "{name}: {eu:e} {eg:e}"
        );
    }
}

#[test]
fn theta_near_one_is_finite_and_converges() {
    // θ → 1 accepts cells that nearly touch: the series still converge (ratio < 1), slowly.
    let mut rng = rng(16);
    let x = points_in_box(&mut rng, 1500, 0.0, 1.0);
    let a = vectors(&mut rng, x.len(), 1e-3);
    let sources = Sources::new(&x).with_vortex(&a);
    let kernel = Gaussian::new(0.1).expect("valid sigma");
    let exact = common::direct(&kernel, &sources, Targets::Sources, GRAD);
    let theta = 1.0 - 1e-9;
    let mut previous = f64::INFINITY;
    for p in [2, 6, 12] {
        let (field, _) = fmm_stats(kernel, params_leaf(p, theta, 16), &sources, Targets::Sources, GRAD);
        assert!(is_finite(&field), "θ≈1 p={p}: non-finite");
        let (eu, eg) = errors(&field, &exact);
        eprintln!("theta=1-1e-9 p={p}: err_u={eu:.2e} err_gradu={eg:.2e}");
        // Most accepted pairs are far better separated than θ: the error still falls with p.
        assert!(
            eu.max(eg) < previous,
            "θ≈1: error {:e} at p={p} did not fall",
            eu.max(eg)
        );
        previous = eu.max(eg);
    }
}

#[test]
fn depth_limit_is_respected() {
    let (x, a) = coincident_cloud(14, 300, 700);
    let sources = Sources::new(&x).with_vortex(&a);
    for max_depth in [1, 2, 5, MAX_DEPTH] {
        let params = FmmParams {
            max_depth,
            leaf_size: 4,
            ..FmmParams::with_order_theta(6, 0.5)
        };
        let (field, stats) = fmm_stats(Singular, params, &sources, Targets::Sources, Output::Velocity);
        assert!(
            stats.depth <= max_depth && is_finite(&field),
            "depth {} > {max_depth}",
            stats.depth
        );
    }
}

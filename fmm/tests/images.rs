//! Image copies (DESIGN §4.4): the FMM with images against the direct sum over sources replicated
//! by hand in this file (an independent construction of the transforms and the pseudovector rule),
//! Z = 1 as no images, and the symmetry of a Z-fold flow.

mod common;

use common::{high_params_dipoles, rng};
use nalgebra::{Rotation3, Unit};
use rand::Rng;
use vortex_fmm::testing::{rel_l2_mat, rel_l2_vec};
use vortex_fmm::{
    Field, Fmm, FmmParams, Gaussian, Images, Kernel, Mat3, Output, Par, Singular, Sources, Targets, Vec3, direct,
};

/// An isometry built independently of the library: x ↦ R x + t.
#[derive(Clone, Copy)]
struct Iso {
    r: Mat3,
    t: Vec3,
}

fn rotation(axis: Vec3, origin: Vec3, angle: f64) -> Iso {
    let r = *Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle).matrix();
    Iso {
        r,
        t: origin - r * origin,
    }
}

fn reflection(normal: Vec3, point: Vec3) -> Iso {
    let n = normal.normalize();
    // Householder: x ↦ x − 2 n (n·(x − point)).
    let r = Mat3::from_fn(|i, j| if i == j { 1.0 } else { 0.0 } - 2.0 * n[i] * n[j]);
    Iso {
        r,
        t: 2.0 * n * n.dot(&point),
    }
}

fn translation(t: Vec3) -> Iso {
    Iso { r: Mat3::identity(), t }
}

/// A test scene: vortex, source and dipole strengths on a random blob away from the symmetry axes.
struct Scene {
    x: Vec<Vec3>,
    alpha: Vec<Vec3>,
    s: Vec<f64>,
    m: Vec<Vec3>,
}

impl Scene {
    fn new(n: usize, seed: u64, centre: Vec3, radius: f64) -> Self {
        let mut r = rng(seed);
        let x = common::points_in_ball(&mut r, n, centre, radius);
        let mut v = || Vec3::new(r.gen_range(-1.0..1.0), r.gen_range(-1.0..1.0), r.gen_range(-1.0..1.0));
        let alpha = (0..n).map(|_| v() * 1e-3).collect();
        let m = (0..n).map(|_| v() * 1e-3).collect();
        let s = (0..n).map(|i| 1e-3 * ((i % 7) as f64 - 3.0)).collect();
        Self { x, alpha, s, m }
    }

    fn sources(&self) -> Sources<'_> {
        Sources::new(&self.x)
            .with_vortex(&self.alpha)
            .with_source(&self.s)
            .with_dipole(&self.m)
    }

    /// Every copy under `isos` by the DESIGN §4.4 rules, written out by hand.
    fn replicated(&self, isos: &[Iso]) -> Scene {
        let mut out = Scene {
            x: Vec::new(),
            alpha: Vec::new(),
            s: Vec::new(),
            m: Vec::new(),
        };
        for iso in isos {
            let det = iso.r.determinant().signum();
            for p in 0..self.x.len() {
                out.x.push(iso.r * self.x[p] + iso.t);
                out.alpha.push(iso.r * self.alpha[p] * det);
                out.s.push(self.s[p]);
                out.m.push(iso.r * self.m[p]);
            }
        }
        out
    }
}

fn check_images<K: Kernel>(kernel: K, images: &Images, isos: &[Iso], label: &str) {
    let scene = Scene::new(1500, 11, Vec3::new(1.3, 0.4, 0.2), 0.5);
    let full = scene.replicated(isos);
    let exact = direct::evaluate(
        &kernel,
        &full.sources(),
        Targets::Points(&scene.x),
        Output::VelocityGradient,
        Par::Rayon,
    )
    .expect("valid");
    // The library's own direct sum with images must agree with the hand replication to round-off:
    // the same pairs summed in the same order except for the transform of each copy (a few ulp of
    // the positions and strengths), so 1e-12 relative.
    let direct_images = direct::evaluate_with_images(
        &kernel,
        &scene.sources(),
        Targets::Sources,
        images,
        Output::VelocityGradient,
        Par::Rayon,
    )
    .expect("valid");
    let e = rel_l2_vec(&direct_images.velocity, &exact.velocity);
    assert!(e < 1e-12, "{label}: direct with images vs replicated: {e:e}");
    // `high_params_dipoles` reaches 1e-6 relative L2 on the clouds of accuracy.rs; a mirror image
    // overlapping its original makes the source cloud denser next to the targets and measured
    // 1.2e-6 for ∇u, so two orders more (each order gains ≈ θ = 0.3) restore a tenfold margin.
    let params = FmmParams {
        order: high_params_dipoles().order + 2,
        ..high_params_dipoles()
    };
    let mut fmm = Fmm::new(kernel, params).expect("valid");
    let (field, _) = fmm
        .evaluate_with_images(&scene.sources(), Targets::Sources, images, Output::VelocityGradient)
        .expect("valid");
    let eu = rel_l2_vec(&field.velocity, &exact.velocity);
    let eg = rel_l2_mat(&field.gradient, &exact.gradient);
    assert!(
        eu < common::HIGH_TOL && eg < common::HIGH_TOL,
        "{label}: FMM with images: u {eu:e}, ∇u {eg:e}"
    );
}

#[test]
fn rotational_images_equal_replicated_direct_sum() {
    let (axis, origin) = (Vec3::new(0.2, 0.1, 1.0), Vec3::new(-0.1, 0.05, 0.0));
    let z = 5;
    let images = Images::rotational(z, axis, origin).expect("valid");
    let isos: Vec<Iso> = (0..z)
        .map(|k| rotation(axis, origin, std::f64::consts::TAU * k as f64 / z as f64))
        .collect();
    check_images(Gaussian::new(0.05).expect("valid"), &images, &isos, "rot:5 gaussian");
    check_images(Singular, &images, &isos, "rot:5 singular");
}

#[test]
fn mirror_images_equal_replicated_direct_sum() {
    let (normal, point) = (Vec3::new(0.0, 0.3, 1.0), Vec3::new(0.0, 0.0, -0.4));
    let images = Images::mirror(normal, point).expect("valid");
    let isos = [translation(Vec3::zeros()), reflection(normal, point)];
    check_images(Gaussian::new(0.05).expect("valid"), &images, &isos, "mirror gaussian");
}

#[test]
fn lattice_images_equal_replicated_direct_sum() {
    let (a, b) = (Vec3::new(1.2, 0.0, 0.0), Vec3::new(0.0, 1.1, 0.3));
    let images = Images::lattice(&[a, b], &[1, 1]).expect("valid");
    let mut isos = Vec::new();
    for i in -1i32..=1 {
        for j in -1i32..=1 {
            isos.push(translation(a * f64::from(i) + b * f64::from(j)));
        }
    }
    check_images(Gaussian::new(0.05).expect("valid"), &images, &isos, "lattice 3×3");
}

#[test]
fn rotation_combined_with_mirror_equals_replicated_direct_sum() {
    let z = 3;
    let images = Images::rotational(z, Vec3::x(), Vec3::zeros())
        .expect("valid")
        .combine(&Images::mirror(Vec3::x(), Vec3::new(-0.9, 0.0, 0.0)).expect("valid"));
    let mut isos = Vec::new();
    for k in 0..z {
        let rot = rotation(Vec3::x(), Vec3::zeros(), std::f64::consts::TAU * k as f64 / z as f64);
        for mirror in [
            translation(Vec3::zeros()),
            reflection(Vec3::x(), Vec3::new(-0.9, 0.0, 0.0)),
        ] {
            isos.push(Iso {
                r: rot.r * mirror.r,
                t: rot.r * mirror.t + rot.t,
            });
        }
    }
    check_images(Gaussian::new(0.05).expect("valid"), &images, &isos, "rot:3 + mirror");
}

#[test]
fn one_fold_rotation_changes_nothing() {
    let scene = Scene::new(800, 3, Vec3::new(0.5, 0.0, 0.0), 0.4);
    let mut fmm = Fmm::new(Gaussian::new(0.05).expect("valid"), FmmParams::with_order_theta(8, 0.5)).expect("valid");
    let (plain, _) = fmm
        .evaluate(&scene.sources(), Targets::Sources, Output::VelocityGradient)
        .expect("valid");
    let images = Images::rotational(1, Vec3::z(), Vec3::zeros()).expect("valid");
    let (with, _) = fmm
        .evaluate_with_images(&scene.sources(), Targets::Sources, &images, Output::VelocityGradient)
        .expect("valid");
    assert_eq!(plain, with, "Z = 1 must be bitwise the plain evaluation");
}

/// A circular ring of `n` particles with circulation Γ = 1 about `axis` through `centre`.
fn ring(n: usize, centre: Vec3, radius: f64, tilt: f64) -> (Vec<Vec3>, Vec<Vec3>) {
    let (mut x, mut a) = (Vec::new(), Vec::new());
    let ds = std::f64::consts::TAU * radius / n as f64;
    for i in 0..n {
        let t = std::f64::consts::TAU * i as f64 / n as f64;
        let e = Vec3::new(t.cos(), t.sin() * tilt.cos(), t.sin() * tilt.sin());
        let tangent = Vec3::new(-t.sin(), t.cos() * tilt.cos(), t.cos() * tilt.sin());
        x.push(centre + e * radius);
        a.push(tangent * ds);
    }
    (x, a)
}

#[test]
fn z_rings_around_an_axis_give_a_symmetric_field() {
    let z = 4;
    let axis = Vec3::new(0.0, 0.0, 1.0);
    let (x0, a0) = ring(600, Vec3::new(1.0, 0.0, 0.3), 0.4, 0.7);
    let kernel = Gaussian::new(0.03).expect("valid");
    let images = Images::rotational(z, axis, Vec3::zeros()).expect("valid");
    let quarter = images.transforms()[1];

    // All Z rings explicitly, no images: the FMM field at ring k's particles is R_k of ring 0's.
    let mut x = Vec::new();
    let mut a = Vec::new();
    for t in images.transforms() {
        x.extend(x0.iter().map(|&p| t.point(p)));
        a.extend(a0.iter().map(|&v| t.pseudovector(v)));
    }
    let mut fmm = Fmm::new(kernel, common::high_params()).expect("valid");
    let (full, _) = fmm
        .evaluate(
            &Sources::new(&x).with_vortex(&a),
            Targets::Sources,
            Output::VelocityGradient,
        )
        .expect("valid");
    let n = x0.len();
    let ring0 = Field {
        velocity: full.velocity[..n].to_vec(),
        gradient: full.gradient[..n].to_vec(),
    };
    let rotated_u: Vec<Vec3> = ring0.velocity.iter().map(|&u| quarter.vector(u)).collect();
    let rotated_g: Vec<Mat3> = ring0
        .gradient
        .iter()
        .map(|g| quarter.rotation * g * quarter.rotation.transpose())
        .collect();
    // The two rings' fields are independent FMM evaluations (different cells), each within
    // HIGH_TOL of the exact symmetric field, so they agree within 2·HIGH_TOL.
    let eu = rel_l2_vec(&full.velocity[n..2 * n], &rotated_u);
    let eg = rel_l2_mat(&full.gradient[n..2 * n], &rotated_g);
    assert!(
        eu < 2.0 * common::HIGH_TOL && eg < 2.0 * common::HIGH_TOL,
        "u {eu:e}, ∇u {eg:e}"
    );

    // One ring plus images gives ring 0's part of the full field.
    let (sector, _) = fmm
        .evaluate_with_images(
            &Sources::new(&x0).with_vortex(&a0),
            Targets::Sources,
            &images,
            Output::VelocityGradient,
        )
        .expect("valid");
    let eu = rel_l2_vec(&sector.velocity, &ring0.velocity);
    let eg = rel_l2_mat(&sector.gradient, &ring0.gradient);
    assert!(
        eu < 2.0 * common::HIGH_TOL && eg < 2.0 * common::HIGH_TOL,
        "sector: u {eu:e}, ∇u {eg:e}"
    );
}

#[test]
fn invalid_images_input_is_reported_before_work() {
    let scene = Scene::new(10, 1, Vec3::zeros(), 1.0);
    let mut bad = scene.alpha.clone();
    bad[4].y = f64::NAN;
    let images = Images::rotational(3, Vec3::z(), Vec3::new(5.0, 0.0, 0.0)).expect("valid");
    let mut fmm = Fmm::new(Singular, FmmParams::default()).expect("valid");
    let err = fmm
        .evaluate_with_images(
            &Sources::new(&scene.x).with_vortex(&bad),
            Targets::Sources,
            &images,
            Output::Velocity,
        )
        .expect_err("NaN must be rejected");
    assert!(err.to_string().contains("index 4"), "{err}");
}

#[test]
fn images_at_explicit_targets_equal_replicated_direct_sum() {
    // Targets other than the sources take the other forest path (a separate tree over the modelled
    // sources, and one over the targets).
    let scene = Scene::new(1200, 21, Vec3::new(1.2, 0.3, 0.0), 0.5);
    let mut r = rng(22);
    let probes = common::points_in_ball(&mut r, 700, Vec3::new(1.1, 0.3, 0.1), 0.7);
    let (axis, origin) = (Vec3::z(), Vec3::zeros());
    let images = Images::rotational(4, axis, origin)
        .expect("valid")
        .combine(&Images::mirror(Vec3::z(), Vec3::new(0.0, 0.0, -0.6)).expect("valid"));
    let kernel = Gaussian::new(0.04).expect("valid");
    let exact = direct::evaluate_with_images(
        &kernel,
        &scene.sources(),
        Targets::Points(&probes),
        &images,
        Output::VelocityGradient,
        Par::Rayon,
    )
    .expect("valid");
    let params = FmmParams {
        order: high_params_dipoles().order + 2,
        ..high_params_dipoles()
    };
    let mut fmm = Fmm::new(kernel, params).expect("valid");
    let (field, _) = fmm
        .evaluate_with_images(
            &scene.sources(),
            Targets::Points(&probes),
            &images,
            Output::VelocityGradient,
        )
        .expect("valid");
    // The same setting and bound as `check_images`.
    let eu = rel_l2_vec(&field.velocity, &exact.velocity);
    let eg = rel_l2_mat(&field.gradient, &exact.gradient);
    assert!(eu < common::HIGH_TOL && eg < common::HIGH_TOL, "u {eu:e}, ∇u {eg:e}");
}

/// Audit item 3: `lattice(&[x], &[usize::MAX])` converted the count with `as i64`, which wrapped
/// into no images or a translation of −9.2e18. Counts whose copies exceed `MAX_COPIES` (and
/// rotational Z beyond it, and combinations beyond it) are now an error.
#[test]
fn image_sets_beyond_max_copies_are_rejected() {
    use vortex_fmm::FmmError;
    use vortex_fmm::images::MAX_COPIES;
    for counts in [
        vec![usize::MAX],
        vec![usize::MAX / 2],
        vec![1000, 1000],
        vec![100, 100, 100],
    ] {
        let vectors = vec![Vec3::x(); counts.len()];
        let err = Images::lattice(&vectors, &counts).expect_err("too many copies");
        assert!(
            matches!(err, FmmError::TooManyImages { copies, max: MAX_COPIES } if copies > MAX_COPIES),
            "{counts:?}: {err}"
        );
    }
    let err = Images::rotational(usize::MAX, Vec3::z(), Vec3::zeros()).expect_err("too many copies");
    assert!(matches!(err, FmmError::TooManyImages { .. }), "{err}");
    // At the cap and below: accepted, with the documented count.
    assert_eq!(Images::lattice(&[Vec3::x()], &[12]).expect("valid").len(), 25);
    let big = Images::lattice(&[Vec3::x(), Vec3::y()], &[300, 300]).expect("valid");
    assert_eq!(big.len(), 601 * 601);
    assert!(matches!(big.try_combine(&big), Err(FmmError::TooManyImages { .. })));
}

/// Audit item 4: a mirror through a point near `f64::MAX` had translation (∞, ∞, 0): a fixed
/// evaluation returned Ok with a NaN field, and tolerance mode and the direct sum reported a
/// "non-finite source position at index 3000" for 3000 sources. The constructors now reject a
/// non-finite transform, as the evaluators do for an overflowing product.
#[test]
fn non_finite_transforms_are_rejected() {
    use vortex_fmm::FmmError;
    let err = Images::mirror(Vec3::new(1.0, 1.0, 0.0), Vec3::new(1e308, 1e308, 0.0)).expect_err("overflows");
    assert!(
        matches!(&err, FmmError::InvalidImages(m) if m.contains("copy 1") && m.contains("not finite")),
        "{err}"
    );
    assert!(Images::rotational(3, Vec3::z(), Vec3::new(1.7e308, 0.0, 0.0)).is_err());
    // Each lattice is finite, their product overflows: kept by `combine`, rejected on use.
    let far = Images::lattice(&[Vec3::x() * 1e308], &[1]).expect("finite offsets");
    let product = far.combine(&far);
    assert!(matches!(far.try_combine(&far), Err(FmmError::InvalidImages(_))));
    assert!(matches!(product.validate(), Err(FmmError::InvalidImages(_))));
    let scene = Scene::new(50, 3, Vec3::zeros(), 1.0);
    let sources = scene.sources();
    let mut fmm = Fmm::new(Singular, FmmParams::default()).expect("valid");
    let fixed = fmm.evaluate_with_images(&sources, Targets::Sources, &product, Output::Velocity);
    assert!(matches!(fixed, Err(FmmError::InvalidImages(_))), "{fixed:?}");
    let direct = direct::evaluate_with_images(
        &Singular,
        &sources,
        Targets::Sources,
        &product,
        Output::Velocity,
        Par::Seq,
    );
    assert!(matches!(direct, Err(FmmError::InvalidImages(_))), "{direct:?}");
}

/// Audit item 4 (second half): an image copy that a finite transform moves beyond the coordinate
/// bound is reported with the caller's index and the copy, not with an index into the internal
/// replicated array (past the caller's), by every evaluator.
#[test]
fn an_image_copy_out_of_range_names_the_source_and_the_copy() {
    use vortex_fmm::FmmError;
    use vortex_fmm::sources::MAX_COORDINATE;
    let mut scene = Scene::new(3000, 4, Vec3::zeros(), 1.0);
    scene.x[12] = Vec3::new(0.95 * MAX_COORDINATE, 0.0, 0.0);
    // Copies: the identity, then the offsets −a and +a; only +a moves source 12 beyond the bound.
    let images = Images::lattice(&[Vec3::x() * 0.1 * MAX_COORDINATE], &[1]).expect("valid");
    let sources = scene.sources();
    let expected = |r: Result<_, FmmError>| {
        let err = r.expect_err("out of range");
        assert!(
            matches!(err, FmmError::ImageOutOfRange { index: 12, copy: 2, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("source 12 of image copy 2"), "{err}");
    };
    let mut fixed = Fmm::new(Gaussian::new(0.05).expect("valid"), FmmParams::default()).expect("valid");
    expected(
        fixed
            .evaluate_with_images(&sources, Targets::Sources, &images, Output::Velocity)
            .map(|_| ()),
    );
    let mut tol = Fmm::with_tolerance(Gaussian::new(0.05).expect("valid"), 1e-6).expect("valid");
    expected(
        tol.evaluate_with_images(&sources, Targets::Sources, &images, Output::Velocity)
            .map(|_| ()),
    );
    let kernel = Gaussian::new(0.05).expect("valid");
    expected(
        direct::evaluate_with_images(&kernel, &sources, Targets::Sources, &images, Output::Velocity, Par::Seq)
            .map(|_| ()),
    );
    // The evaluator is usable afterwards.
    let ok = Images::lattice(&[Vec3::x() * 3.0], &[1]).expect("valid");
    scene.x[12] = Vec3::new(0.5, 0.5, 0.5);
    assert!(
        fixed
            .evaluate_with_images(&scene.sources(), Targets::Sources, &ok, Output::Velocity)
            .is_ok()
    );
}

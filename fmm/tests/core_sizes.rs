//! Per-particle core sizes (`Sources::core_size`): the direct sum against each particle's own
//! kernel, the FMM against the direct sum (falling with p, on clustered and thin clouds, with
//! images, at extreme core spreads), tolerance mode, and the rejection of bad core sizes.

mod common;

use common::{rng, scalars, vectors};
use vortex_fmm::testing::{Distribution, cloud, rel_l2_mat, rel_l2_vec, spread_core_sizes};
use vortex_fmm::{
    Field, Fmm, FmmError, FmmParams, Gaussian, Kernel, Mat3, Output, Par, Quantity, RosenheadMoore, Singular, Sources,
    Targets, Vec3, direct,
};

const GRAD: Output = Output::VelocityGradient;

/// The field of `sources` at `x`, each particle with its own `Gaussian::new(σ_p)`: the kernel
/// module's pair formulas written out once more, term by term (the independent oracle).
fn own_kernels(sources: &Sources<'_>, sigma: &[f64], x: Vec3) -> (Vec3, Mat3) {
    let (mut u, mut g) = (Vec3::zeros(), Mat3::zeros());
    for (p, &y) in sources.positions.iter().enumerate() {
        let r = x - y;
        let f = Gaussian::new(sigma[p])
            .expect("valid sigma")
            .pair_factors(r.norm_squared());
        if let Some(alpha) = sources.vortex {
            let a = alpha[p];
            let rxa = r.cross(&a);
            u += rxa * f.d1;
            g += rxa * r.transpose() * f.d2;
            // D_1 ε_ijl α_l.
            g += Mat3::new(0.0, a.z, -a.y, -a.z, 0.0, a.x, a.y, -a.x, 0.0) * f.d1;
        }
        if let Some(s) = sources.source {
            u -= r * (s[p] * f.d1);
            g -= (r * r.transpose() * f.d2 + Mat3::identity() * f.d1) * s[p];
        }
        if let Some(dipole) = sources.dipole {
            let m = dipole[p];
            let mr = m.dot(&r);
            u += r * (f.d2 * mr) + m * f.d1;
            g += r * r.transpose() * (f.d3 * mr)
                + (r * m.transpose() + m * r.transpose()) * f.d2
                + Mat3::identity() * (f.d2 * mr);
        }
    }
    (u, g)
}

struct Scene {
    x: Vec<Vec3>,
    alpha: Vec<Vec3>,
    s: Vec<f64>,
    m: Vec<Vec3>,
    sigma: Vec<f64>,
    h: f64,
}

/// `n` particles of `dist` with every strength kind and cores log-uniform in [σ/spread, σ·spread],
/// σ = h.
fn scene(dist: Distribution, n: usize, spread: f64, seed: u64) -> Scene {
    let c = cloud(dist, n, seed);
    let h = c.h();
    let mut r = rng(seed + 7);
    Scene {
        s: scalars(&mut r, n, h.powi(3)),
        m: vectors(&mut r, n, h.powi(4)),
        sigma: spread_core_sizes(n, h, spread, seed),
        x: c.positions,
        alpha: c.alpha,
        h,
    }
}

impl Scene {
    fn vortices(&self) -> Sources<'_> {
        Sources::new(&self.x)
            .with_vortex(&self.alpha)
            .with_core_sizes(&self.sigma)
    }
    fn all_kinds(&self) -> Sources<'_> {
        self.vortices().with_source(&self.s).with_dipole(&self.m)
    }
}

fn fmm_field(kernel: Gaussian, params: FmmParams, sources: &Sources<'_>, targets: Targets<'_>) -> Field {
    let mut fmm = Fmm::new(kernel, params).expect("valid");
    fmm.evaluate(sources, targets, GRAD).expect("valid").0
}

fn errors(f: &Field, exact: &Field) -> (f64, f64) {
    (
        rel_l2_vec(&f.velocity, &exact.velocity),
        rel_l2_mat(&f.gradient, &exact.gradient),
    )
}

#[test]
fn direct_sum_with_per_particle_cores_is_each_particle_s_own_kernel() {
    // Cores spread over two decades (σ/10 to 10σ), every strength kind, targets at the sources
    // (the self terms: zero velocity, a finite gradient of the particle's own core) and between.
    // The engine evaluates one kernel at λ_p r and rescales; the oracle builds Gaussian(σ_p).
    // Both are exact to a few ulps per pair, except that each takes the singular factors beyond
    // 8σ_p, where they agree with the Gaussian ones to 3e-11 relative: 1e-10 of the field.
    let sc = scene(Distribution::Plummer, 400, 10.0, 3);
    let sources = sc.all_kinds();
    let kernel = Gaussian::new(sc.h).expect("valid sigma");
    let mut probes = sc.x[..50].to_vec();
    probes.extend(sc.x[50..100].iter().map(|&x| x + Vec3::new(0.3, -0.2, 0.1) * sc.h));
    let got = direct::evaluate(&kernel, &sources, Targets::Points(&probes), GRAD, Par::Rayon).expect("valid");
    let (want_u, want_g): (Vec<Vec3>, Vec<Mat3>) = probes.iter().map(|&x| own_kernels(&sources, &sc.sigma, x)).unzip();
    assert!(got.velocity.iter().all(|v| v.iter().all(|c| c.is_finite())));
    let eu = rel_l2_vec(&got.velocity, &want_u);
    let eg = rel_l2_mat(&got.gradient, &want_g);
    assert!(eu <= 1e-10 && eg <= 1e-10, "u {eu:.2e}, ∇u {eg:.2e}");
    // Velocity alone takes the per-lane loop (no chunk forms), to the same bound.
    let u_only = direct::evaluate(
        &kernel,
        &sources,
        Targets::Points(&probes),
        Output::Velocity,
        Par::Rayon,
    )
    .expect("valid");
    let eu = rel_l2_vec(&u_only.velocity, &want_u);
    assert!(u_only.gradient.is_empty() && eu <= 1e-10, "u alone {eu:.2e}");
}

#[test]
fn equal_per_particle_cores_give_the_kernel_s_own_field() {
    // σ_p = σ for every particle: the per-particle path (λ_p = σ·(1/σ), within an ulp of 1)
    // equals the uniform one to round-off in the direct sum, and the FMM (which then translates
    // only beyond the switch, P2P inside it) stays within its accurate setting's error.
    let sc = scene(Distribution::Uniform, 3000, 1.0, 4);
    let kernel = Gaussian::new(sc.h).expect("valid sigma");
    let uniform = Sources::new(&sc.x).with_vortex(&sc.alpha);
    let flat = vec![sc.h; sc.x.len()];
    let per = uniform.with_core_sizes(&flat);
    let exact = direct::evaluate(&kernel, &uniform, Targets::Sources, GRAD, Par::Rayon).expect("valid");
    let same = direct::evaluate(&kernel, &per, Targets::Sources, GRAD, Par::Rayon).expect("valid");
    let (eu, eg) = errors(&same, &exact);
    assert!(eu <= 1e-14 && eg <= 1e-14, "direct: u {eu:.2e}, ∇u {eg:.2e}");
    let fmm = fmm_field(kernel, common::high_params(), &per, Targets::Sources);
    let (eu, eg) = errors(&fmm, &exact);
    assert!(
        eu <= common::HIGH_TOL && eg <= common::HIGH_TOL,
        "fmm: u {eu:.2e}, ∇u {eg:.2e}"
    );
    // Velocity alone: the per-lane pair loop and no gradient work, to the same bound.
    let mut f = Fmm::new(kernel, common::high_params()).expect("valid");
    let (u_only, _) = f.evaluate(&per, Targets::Sources, Output::Velocity).expect("valid");
    let eu = rel_l2_vec(&u_only.velocity, &exact.velocity);
    assert!(
        u_only.gradient.is_empty() && eu <= common::HIGH_TOL,
        "fmm u alone {eu:.2e}"
    );
}

#[test]
fn fmm_with_per_particle_cores_converges_to_the_direct_sum() {
    // Cores spread by 3 either way, on a clustered, a thin and a uniform cloud. Cells are
    // translated with the singular tensor only, beyond 8 times their largest core, so the
    // error is that of the singular expansion, which falls about as θ^p: 0.5^8 = 1/256 from
    // p = 4 to 12. Measured: 1.2–5.4e-4 at p = 4, 3.4e-7–2.1e-6 at p = 12, a fall of
    // 112–430×. Asserted: a fall of at least 30×, and p = 12 below 1e-5.
    for dist in [Distribution::Plummer, Distribution::Helix, Distribution::Uniform] {
        let sc = scene(dist, 4000, 3.0, 5);
        let sources = sc.vortices();
        let kernel = Gaussian::new(sc.h).expect("valid sigma");
        let exact = direct::evaluate(&kernel, &sources, Targets::Sources, GRAD, Par::Rayon).expect("valid");
        let mut last = (f64::INFINITY, f64::INFINITY);
        for p in [4, 12] {
            let params = FmmParams {
                leaf_size: 32,
                ..FmmParams::with_order_theta(p, 0.5)
            };
            let (eu, eg) = errors(&fmm_field(kernel, params, &sources, Targets::Sources), &exact);
            eprintln!("{dist:?} p {p}: u {eu:.2e}, ∇u {eg:.2e}");
            if p == 12 {
                assert!(
                    30.0 * eu <= last.0 && 30.0 * eg <= last.1,
                    "{dist:?}: {last:?} → {eu:.2e}, {eg:.2e}"
                );
                assert!(eu <= 1e-5 && eg <= 1e-5, "{dist:?}: u {eu:.2e}, ∇u {eg:.2e}");
            }
            last = (eu, eg);
        }
    }
}

#[test]
fn every_strength_kind_and_separate_targets_take_per_particle_cores() {
    // Sources, dipoles and vortices together at points off the particles, with the accurate
    // setting for dipoles: its error bound (1e-6, `common::HIGH_TOL`) holds here as well.
    let sc = scene(Distribution::Plummer, 3000, 3.0, 6);
    let sources = sc.all_kinds();
    let kernel = Gaussian::new(sc.h).expect("valid sigma");
    let probes: Vec<Vec3> =
        sc.x.iter()
            .take(800)
            .map(|&x| x + Vec3::new(0.4, 0.1, -0.3) * sc.h)
            .collect();
    let exact = direct::evaluate(&kernel, &sources, Targets::Points(&probes), GRAD, Par::Rayon).expect("valid");
    let f = fmm_field(
        kernel,
        common::high_params_dipoles(),
        &sources,
        Targets::Points(&probes),
    );
    let (eu, eg) = errors(&f, &exact);
    assert!(
        eu <= common::HIGH_TOL && eg <= common::HIGH_TOL,
        "u {eu:.2e}, ∇u {eg:.2e}"
    );
}

#[test]
fn extreme_core_spreads_and_coincident_points_stay_finite_and_accurate() {
    // Cores from 1e-4 h to 1e4 h in one cloud (the largest cover the whole cloud, so their
    // cells are never translated), plus 200 copies of one point with different cores: finite
    // everywhere, and the FMM within its accurate setting's 1e-6 of the direct sum.
    let mut sc = scene(Distribution::Uniform, 2000, 1e4, 8);
    let x0 = sc.x[0];
    for i in 0..200 {
        sc.x[i] = x0;
    }
    let sources = sc.vortices();
    let kernel = Gaussian::new(sc.h).expect("valid sigma");
    let exact = direct::evaluate(&kernel, &sources, Targets::Sources, GRAD, Par::Rayon).expect("valid");
    let f = fmm_field(kernel, common::high_params(), &sources, Targets::Sources);
    let finite = |f: &Field| {
        f.velocity.iter().all(|v| v.iter().all(|c| c.is_finite()))
            && f.gradient.iter().all(|g| g.iter().all(|c| c.is_finite()))
    };
    assert!(finite(&exact) && finite(&f));
    let (eu, eg) = errors(&f, &exact);
    assert!(
        eu <= common::HIGH_TOL && eg <= common::HIGH_TOL,
        "u {eu:.2e}, ∇u {eg:.2e}"
    );
}

#[test]
fn images_carry_per_particle_cores() {
    // Three rotational copies and a mirror: the FMM with images against the direct sum over
    // the explicitly replicated sources (each copy keeps its particle's core), to the accurate
    // setting's 1e-6.
    let sc = scene(Distribution::Helix, 2000, 3.0, 9);
    let sources = sc.vortices();
    let kernel = Gaussian::new(sc.h).expect("valid sigma");
    let images = vortex_fmm::testing::images_around("rot:3+mirror:z", &sc.x).expect("valid images");
    let mut copies = vortex_fmm::ImageSources::default();
    images.replicate_into(&sources, &mut copies);
    let cores = copies.core_size.as_deref().expect("cores are replicated");
    assert_eq!(cores.len(), sc.x.len() * images.len());
    assert!(cores.chunks(sc.x.len()).all(|c| c == &sc.sigma[..]));
    let exact =
        direct::evaluate(&kernel, &copies.as_sources(), Targets::Points(&sc.x), GRAD, Par::Rayon).expect("valid");
    let mut fmm = Fmm::new(kernel, common::high_params()).expect("valid");
    let (f, _) = fmm
        .evaluate_with_images(&sources, Targets::Sources, &images, GRAD)
        .expect("valid");
    let (eu, eg) = errors(&f, &exact);
    assert!(
        eu <= common::HIGH_TOL && eg <= common::HIGH_TOL,
        "u {eu:.2e}, ∇u {eg:.2e}"
    );
}

#[test]
fn tolerance_mode_meets_its_tolerance_with_per_particle_cores() {
    // The achieved error over all targets, against the direct sum, is within ε for 1e-3 and
    // 1e-6, three calls in a row (the choice is reused). The estimate is a sampled check
    // (512 targets, acceptance margin 2), so the guarantee is statistical; on the clouds of
    // `tolerance.rs` the estimate was within 1.3× of the true error.
    let sc = scene(Distribution::Plummer, 20_000, 2.0, 10);
    let sources = sc.vortices();
    let kernel = Gaussian::new(sc.h).expect("valid sigma");
    let exact = direct::evaluate(&kernel, &sources, Targets::Sources, GRAD, Par::Rayon).expect("valid");
    for eps in [1e-3, 1e-6] {
        let mut fmm = Fmm::with_tolerance(kernel, eps).expect("valid");
        for call in 0..3 {
            let (f, stats) = fmm.evaluate(&sources, Targets::Sources, GRAD).expect("valid");
            let (eu, eg) = errors(&f, &exact);
            let est = stats.estimate.expect("tolerance mode estimates");
            eprintln!(
                "ε {eps:e} call {call}: {:?} u {eu:.2e} ∇u {eg:.2e} (est {:.2e})",
                stats.params, est.err_u
            );
            assert!(
                eu <= eps && eg <= eps,
                "ε {eps:e}, call {call}: u {eu:.2e}, ∇u {eg:.2e}"
            );
        }
    }
}

#[test]
fn bad_core_sizes_are_rejected_before_any_work() {
    let sc = scene(Distribution::Uniform, 50, 2.0, 11);
    let kernel = Gaussian::new(sc.h).expect("valid sigma");
    let base = Sources::new(&sc.x).with_vortex(&sc.alpha);
    let mut fmm = Fmm::new(kernel, FmmParams::default()).expect("valid");
    let sentinel = Field {
        velocity: vec![Vec3::new(7.0, 7.0, 7.0); 3],
        gradient: Vec::new(),
    };
    let check = |sigma: &[f64], want: FmmError, fmm: &mut Fmm<Gaussian>| {
        let sources = base.with_core_sizes(sigma);
        let mut field = sentinel.clone();
        let got = fmm.evaluate_into(&sources, Targets::Sources, GRAD, &mut field);
        assert_eq!(got.err(), Some(want.clone()));
        assert_eq!(field, sentinel, "the field must be untouched");
        let got = direct::evaluate(&kernel, &sources, Targets::Sources, GRAD, Par::Seq);
        assert_eq!(got.err(), Some(want));
    };
    check(
        &sc.sigma[..49],
        FmmError::LengthMismatch {
            what: Quantity::CoreSize,
            expected: 50,
            got: 49,
        },
        &mut fmm,
    );
    for (i, bad) in [(3, 0.0), (5, -1.0), (7, f64::NAN), (9, f64::INFINITY)] {
        let mut sigma = sc.sigma.clone();
        sigma[i] = bad;
        let got = fmm.evaluate(&base.with_core_sizes(&sigma), Targets::Sources, GRAD);
        assert!(
            matches!(got, Err(FmmError::InvalidCoreSize { index, .. }) if index == i),
            "σ = {bad} at {i}: {got:?}"
        );
    }
    let mut sigma = sc.sigma.clone();
    sigma[12] = sc.h * 1e41;
    check(
        &sigma,
        FmmError::CoreSizeOutOfRange {
            index: 12,
            value: sigma[12],
            reference: sc.h,
        },
        &mut fmm,
    );
    // Kernels without a core-size family (or without a singular far field) refuse them.
    let sources = base.with_core_sizes(&sc.sigma);
    let got = direct::evaluate(&Singular, &sources, Targets::Sources, GRAD, Par::Seq);
    assert_eq!(got.err(), Some(FmmError::CoreSizesUnsupported { kernel: "singular" }));
    let rm = RosenheadMoore::new(sc.h).expect("valid delta");
    let mut fmm_rm = Fmm::new(rm, FmmParams::default()).expect("valid");
    let got = fmm_rm.evaluate(&sources, Targets::Sources, GRAD);
    assert_eq!(got.err(), Some(FmmError::CoreSizesUnsupported { kernel: rm.name() }));
}

//! FMM against the direct sum (the oracle) on the seeded test clouds, for the Gaussian kernel over
//! four core sizes, the singular kernel, the algebraic kernels, the scalar channel (sources and
//! dipoles) and separate target points. Errors of u and ∇u are asserted separately.
//!
//! Run with `--nocapture` to see the table of measured errors.

mod common;

use common::{
    EPS, HIGH_TOL, errors, fmm_stats, high_params, max_errors, params_leaf, points_in_box, rng, scalars, vectors,
};
use vortex_fmm::testing::{Cloud, Distribution, cloud};
use vortex_fmm::{Gaussian, Kernel, Output, RosenheadMoore, Singular, Sources, Targets, Vec3, WinckelmansLeonard};

const N: usize = 2000;
const SIGMA_OVER_H: [f64; 4] = [0.5, 1.0, 4.0, 20.0];
/// Orders of the convergence sweep at θ = 0.5.
const SWEEP: [usize; 3] = [2, 4, 8];
const SWEEP_THETA: f64 = 0.5;
/// Leaf size of the sweep: small enough that at N = 2000 the far field (M2L) carries most pairs.
const SWEEP_LEAF: usize = 16;

/// How many derivatives of G the strongest strength kind adds: 0 for vortices and sources, 1 when
/// dipoles are present (a dipole's field is the gradient of a charge's, so it loses one order).
#[derive(Clone, Copy, PartialEq)]
enum Extra {
    Charges,
    Dipoles,
}

impl Extra {
    fn orders(self) -> i32 {
        match self {
            Extra::Charges => 0,
            Extra::Dipoles => 1,
        }
    }
}

/// Asserts that the errors fall with p at θ = 0.5 and that the accurate setting
/// ([`high_params`], one order more with dipoles) reaches [`HIGH_TOL`], for u and ∇u separately.
fn check_convergence<K: Kernel>(label: &str, kernel: &K, sources: &Sources<'_>, targets: Targets<'_>, extra: Extra) {
    let output = Output::VelocityGradient;
    let exact = common::direct(kernel, sources, targets, output);
    // Ties are allowed once an error reaches the round-off of the N-term reference sums.
    let roundoff = EPS * sources.len() as f64;
    let mut previous: Option<(usize, f64, f64)> = None;
    for p in SWEEP {
        let (field, stats) = fmm_stats(
            kernel,
            params_leaf(p, SWEEP_THETA, SWEEP_LEAF),
            sources,
            targets,
            output,
        );
        let (eu, eg) = errors(&field, &exact);
        let near = stats.n_p2p_pairs as f64 / (sources.len() * exact.velocity.len()) as f64;
        eprintln!(
            "{label:34} p={p:2} theta={SWEEP_THETA} leaf={SWEEP_LEAF} err_u={eu:.2e} err_gradu={eg:.2e} near={near:.2}"
        );
        assert!(common::is_finite(&field), "{label} p={p}: non-finite field");
        // The test means something only if the far field does most of the work.
        assert!(stats.n_m2l > 0 && near < 0.5, "{label}: near-field fraction {near}");
        // Each M2L truncates the double Taylor series at total degree p; the velocity (one derivative)
        // then carries a relative error ~ θ^p and the gradient ~ θ^(p−1) (operators.rs measures C ≤ 1.5),
        // one order less with dipoles.
        let q = p as i32 - extra.orders();
        assert!(eu <= 2.0 * SWEEP_THETA.powi(q), "{label} p={p}: err_u {eu:e}");
        assert!(eg <= 2.0 * SWEEP_THETA.powi(q - 1), "{label} p={p}: err_gradu {eg:e}");
        if let Some((q, pu, pg)) = previous {
            assert!(eu < pu || pu <= roundoff, "{label}: err_u p={p} {eu:e} ≥ p={q} {pu:e}");
            assert!(
                eg < pg || pg <= roundoff,
                "{label}: err_gradu p={p} {eg:e} ≥ p={q} {pg:e}"
            );
        }
        previous = Some((p, eu, eg));
    }
    let mut high = high_params();
    high.order += extra.orders() as usize;
    let (field, stats) = fmm_stats(kernel, high, sources, targets, output);
    let (eu, eg) = errors(&field, &exact);
    let (mu, mg) = max_errors(&field, &exact);
    let near = stats.n_p2p_pairs as f64 / (sources.len() * exact.velocity.len()) as f64;
    eprintln!(
        "{label:34} p={} theta={} leaf={} err_u={eu:.2e} err_gradu={eg:.2e} max_u={mu:.2e} max_gradu={mg:.2e} near={near:.2}",
        high.order, high.theta, high.leaf_size
    );
    assert!(stats.n_m2l > 0, "{label}: no far field at the accurate setting");
    assert!(
        eu <= HIGH_TOL && eg <= HIGH_TOL,
        "{label}: accurate setting gave err_u {eu:e}, err_gradu {eg:e}"
    );
    // The largest pointwise error, relative to the largest value, stays within a decade of the L2 error.
    assert!(
        mu <= 10.0 * HIGH_TOL && mg <= 10.0 * HIGH_TOL,
        "{label}: max errors {mu:e}, {mg:e}"
    );
}

fn gaussian_cloud(dist: Distribution, seed: u64) {
    let c = cloud(dist, N, seed);
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    for s in SIGMA_OVER_H {
        let kernel = Gaussian::new(s * c.h()).expect("valid sigma");
        let label = format!("gaussian {} sigma/h={s}", dist.name());
        check_convergence(&label, &kernel, &sources, Targets::Sources, Extra::Charges);
    }
}

#[test]
fn gaussian_uniform_converges() {
    gaussian_cloud(Distribution::Uniform, 1);
}

#[test]
fn gaussian_helix_converges() {
    gaussian_cloud(Distribution::Helix, 2);
}

#[test]
fn gaussian_sheet_converges() {
    gaussian_cloud(Distribution::Sheet, 3);
}

#[test]
fn gaussian_plummer_converges() {
    gaussian_cloud(Distribution::Plummer, 4);
}

/// Clouds of the extra kernels and strength kinds (smaller: they repeat the machinery above).
const N_EXTRA: usize = 1500;

#[test]
fn singular_converges() {
    let c = cloud(Distribution::Helix, N_EXTRA, 5);
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    check_convergence("singular helix", &Singular, &sources, Targets::Sources, Extra::Charges);
}

#[test]
fn algebraic_kernels_converge() {
    let c = cloud(Distribution::Uniform, N_EXTRA, 7);
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    let rm = RosenheadMoore::new(c.h()).expect("valid delta");
    check_convergence(
        "rosenhead-moore uniform delta=h",
        &rm,
        &sources,
        Targets::Sources,
        Extra::Charges,
    );
    let c = cloud(Distribution::Sheet, N_EXTRA, 8);
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    let wl = WinckelmansLeonard::new(c.h()).expect("valid delta");
    check_convergence(
        "winckelmans-leonard sheet delta=h",
        &wl,
        &sources,
        Targets::Sources,
        Extra::Charges,
    );
}

#[test]
fn sources_and_dipoles_converge() {
    let c = cloud(Distribution::Uniform, N_EXTRA, 9);
    let h = c.h();
    let mut rng = rng(10);
    // Strength scales as for the vortex clouds: s ~ h³ (a volume flux), m ~ h⁴.
    let s = scalars(&mut rng, N_EXTRA, h.powi(3));
    let m = vectors(&mut rng, N_EXTRA, h.powi(4));
    let scalar_only = Sources::new(&c.positions).with_source(&s).with_dipole(&m);
    let kernel = Gaussian::new(h).expect("valid sigma");
    check_convergence(
        "gaussian sources+dipoles",
        &kernel,
        &scalar_only,
        Targets::Sources,
        Extra::Dipoles,
    );
    check_convergence(
        "singular sources+dipoles",
        &Singular,
        &scalar_only,
        Targets::Sources,
        Extra::Dipoles,
    );
}

#[test]
fn separate_targets_converge() {
    let c = cloud(Distribution::Uniform, N_EXTRA, 11);
    let mut rng = rng(12);
    // Targets inside and around the unit cube, plus a few exactly on source positions.
    let mut targets = points_in_box(&mut rng, 1200, -0.5, 1.5);
    targets.extend_from_slice(&c.positions[..50]);
    let s = scalars(&mut rng, N_EXTRA, c.h().powi(3));
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha).with_source(&s);
    let kernel = Gaussian::new(2.0 * c.h()).expect("valid sigma");
    check_convergence(
        "gaussian separate targets",
        &kernel,
        &sources,
        Targets::Points(&targets),
        Extra::Charges,
    );
    check_convergence(
        "singular separate targets",
        &Singular,
        &sources,
        Targets::Points(&targets),
        Extra::Charges,
    );
}

#[test]
fn far_targets_converge_geometrically() {
    // Sources in the unit cube, targets in a unit cube centred 5√3 away: only far-field work, at a
    // separation ratio ρ = (r_A + r_B)/d = √3/(5√3 + …) ≈ 0.2. The traversal translates such a
    // pair at the order q = ⌈2 + (p − 2) ln θ / ln ρ⌉ (at least min(p, 3)) that meets the MAC's
    // worst-pair bound (traversal.rs), so the error falls like 0.2^q: geometrically in p.
    let c = cloud(Distribution::Uniform, N_EXTRA, 13);
    let mut rng = rng(14);
    let targets: Vec<_> = points_in_box(&mut rng, 500, 5.0, 6.0);
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    let kernel = Gaussian::new(c.h()).expect("valid sigma");
    let exact = common::direct(&kernel, &sources, Targets::Points(&targets), Output::VelocityGradient);
    let ratio: f64 = 0.2;
    for p in [2, 4, 6, 8] {
        let params = params_leaf(p, SWEEP_THETA, SWEEP_LEAF);
        let (field, stats) = fmm_stats(
            kernel,
            params,
            &sources,
            Targets::Points(&targets),
            Output::VelocityGradient,
        );
        assert_eq!(stats.n_p2p_pairs, 0, "far targets need no near field");
        let (eu, eg) = errors(&field, &exact);
        eprintln!("far targets p={p} err_u={eu:.2e} err_gradu={eg:.2e}");
        let q = ((2.0 + (p as f64 - 2.0) * SWEEP_THETA.ln() / ratio.ln()).ceil() as usize).clamp(p.min(3), p);
        // operators.rs measures C ≤ 1.5 for the velocity at total degree q; one order less for ∇u.
        assert!(eu <= 2.0 * ratio.powi(q as i32), "p={p} (q={q}): err_u {eu:e}");
        assert!(eg <= 2.0 * ratio.powi(q as i32 - 1), "p={p} (q={q}): err_gradu {eg:e}");
    }
}

#[test]
fn velocity_only_output_equals_the_velocity_of_the_gradient_output() {
    let c = cloud(Distribution::Sheet, N_EXTRA, 15);
    let mut rng = rng(16);
    let s = scalars(&mut rng, N_EXTRA, c.h().powi(3));
    let m = vectors(&mut rng, N_EXTRA, c.h().powi(4));
    let kernel = Gaussian::new(c.h()).expect("valid sigma");
    for sources in vortices_alone_and_with_scalars(&c, &s, &m) {
        let params = params_leaf(8, SWEEP_THETA, SWEEP_LEAF);
        let with_gradient = common::fmm(kernel, params, &sources, Targets::Sources, Output::VelocityGradient);
        let velocity_only = common::fmm(kernel, params, &sources, Targets::Sources, Output::Velocity);
        assert!(velocity_only.gradient.is_empty());
        // The same velocity terms in the same order, but with the gradient the near field takes
        // the singular pair factors for source chunks beyond 8σ, which differ from the Gaussian's
        // by at most 8.2e-14 relative (D_1, `SINGULAR_BEYOND_SIGMAS` in kernel/gaussian.rs); the
        // velocity-only loop keeps the Gaussian's. Measured: 1.2e-15.
        let bound = 1e-13;
        let err = vortex_fmm::testing::rel_l2_vec(&velocity_only.velocity, &with_gradient.velocity);
        assert!(err <= bound, "velocity-only differs by {err:e}");
        let direct_only = common::direct(&kernel, &sources, Targets::Sources, Output::Velocity);
        let direct_grad = common::direct(&kernel, &sources, Targets::Sources, Output::VelocityGradient);
        let err = vortex_fmm::testing::rel_l2_vec(&direct_only.velocity, &direct_grad.velocity);
        assert!(err <= bound, "direct velocity-only differs by {err:e}");
    }
}

/// `FmmParams::singular_tol`: a relaxed switch hands closer pairs to the singular kernel, and the
/// field moves by at most about the accepted per-pair difference. Each pair then errs by at most
/// `tol` of its own contribution (`Kernel::singular_beyond_within`), so the relative L2 change of
/// the summed field is bounded by `tol` times Σ|contributions|/|sum|; on these smooth strengths
/// the sums do not cancel much, and `tol` itself is asserted. The change must also be non-zero,
/// or the parameter was ignored.
#[test]
fn a_relaxed_singular_switch_moves_the_field_by_less_than_its_tolerance() {
    let c = cloud(Distribution::Uniform, N, 17);
    let mut rng = rng(23);
    let s = scalars(&mut rng, N, 1.0);
    let m = vectors(&mut rng, N, c.h());
    let kernel = Gaussian::new(c.h()).expect("valid sigma");
    for sources in vortices_alone_and_with_scalars(&c, &s, &m) {
        let base = params_leaf(8, SWEEP_THETA, SWEEP_LEAF);
        let default = common::fmm(kernel, base, &sources, Targets::Sources, Output::VelocityGradient);
        let exact = common::direct(&kernel, &sources, Targets::Sources, Output::VelocityGradient);
        let (eu0, eg0) = errors(&default, &exact);
        for tol in [1e-2, 1e-4, 1e-7] {
            let params = vortex_fmm::FmmParams {
                singular_tol: Some(tol),
                ..base
            };
            let relaxed = common::fmm(kernel, params, &sources, Targets::Sources, Output::VelocityGradient);
            let (du, dg) = errors(&relaxed, &default);
            let (eu, eg) = errors(&relaxed, &exact);
            eprintln!("singular_tol {tol:e}: change u {du:.2e} ∇u {dg:.2e}; error u {eu:.2e} ∇u {eg:.2e}");
            assert!(du <= tol && dg <= tol, "tol {tol:e}: changed by {du:e}, {dg:e}");
            assert!(du > 0.0 && dg > 0.0, "tol {tol:e}: nothing changed");
            assert!(eu <= eu0 + tol && eg <= eg0 + tol, "tol {tol:e}: errors {eu:e}, {eg:e}");
        }
    }
}

/// The cloud's vortex strengths alone, and with the scalar sources `s` and dipoles `m` added.
fn vortices_alone_and_with_scalars<'a>(c: &'a Cloud, s: &'a [f64], m: &'a [Vec3]) -> [Sources<'a>; 2] {
    [
        Sources::new(&c.positions).with_vortex(&c.alpha),
        Sources::new(&c.positions)
            .with_vortex(&c.alpha)
            .with_source(s)
            .with_dipole(m),
    ]
}

//! Invariance properties (STYLE "Testing habits", layer 4): linearity in the strengths, translation,
//! rotation, the scaling law, permutation of the sources, and ∇·u = 0.

mod common;

use common::{
    EPS, HIGH_TOL, errors, high_params, high_params_dipoles, params_leaf, permutation, points_in_box, rng, rotation,
    scalars, unpermute, vectors,
};
use rand::Rng;
use vortex_fmm::testing::{Distribution, cloud};
use vortex_fmm::{Field, FmmParams, Gaussian, Kernel, Mat3, Output, Singular, Sources, Targets, Vec3};

const GRAD: Output = Output::VelocityGradient;
const N: usize = 2000;

/// A moderately accurate setting with a deep tree, so that every operator takes part.
fn params() -> FmmParams {
    params_leaf(8, 0.5, 16)
}

/// Vortex, source and dipole strengths for `n` particles of mean spacing `h` (magnitudes ~ h³, h³,
/// h⁴, so that the three kinds contribute comparable velocities).
struct Strengths {
    alpha: Vec<Vec3>,
    source: Vec<f64>,
    dipole: Vec<Vec3>,
}

fn strengths(seed: u64, n: usize, h: f64) -> Strengths {
    let mut rng = rng(seed);
    Strengths {
        alpha: vectors(&mut rng, n, h.powi(3)),
        source: scalars(&mut rng, n, h.powi(3)),
        dipole: vectors(&mut rng, n, h.powi(4)),
    }
}

fn sources<'a>(x: &'a [Vec3], s: &'a Strengths) -> Sources<'a> {
    Sources::new(x)
        .with_vortex(&s.alpha)
        .with_source(&s.source)
        .with_dipole(&s.dipole)
}

fn combine(a: f64, f1: &Field, b: f64, f2: &Field) -> Field {
    Field {
        velocity: f1
            .velocity
            .iter()
            .zip(&f2.velocity)
            .map(|(u, v)| a * u + b * v)
            .collect(),
        gradient: f1
            .gradient
            .iter()
            .zip(&f2.gradient)
            .map(|(u, v)| a * u + b * v)
            .collect(),
    }
}

fn assert_errors_below(label: &str, a: &Field, b: &Field, tol: f64) {
    let (eu, eg) = errors(a, b);
    eprintln!("{label}: err_u={eu:.2e} err_gradu={eg:.2e} tol={tol:.0e}");
    assert!(
        eu <= tol && eg <= tol,
        "{label}: err_u {eu:e}, err_gradu {eg:e} (tol {tol:e})"
    );
}

#[test]
fn field_is_linear_in_the_strengths() {
    let c = cloud(Distribution::Plummer, N, 1);
    let (s1, s2) = (strengths(2, N, c.h()), strengths(3, N, c.h()));
    let (a, b) = (0.7, -1.3);
    let mix = Strengths {
        alpha: s1.alpha.iter().zip(&s2.alpha).map(|(x, y)| a * x + b * y).collect(),
        source: s1.source.iter().zip(&s2.source).map(|(x, y)| a * x + b * y).collect(),
        dipole: s1.dipole.iter().zip(&s2.dipole).map(|(x, y)| a * x + b * y).collect(),
    };
    let kernel = Gaussian::new(c.h()).expect("valid sigma");
    let x = &c.positions;
    for (name, k) in [("gaussian", &kernel as &dyn Kernel), ("singular", &Singular)] {
        let f1 = common::fmm(k, params(), &sources(x, &s1), Targets::Sources, GRAD);
        let f2 = common::fmm(k, params(), &sources(x, &s2), Targets::Sources, GRAD);
        let fm = common::fmm(k, params(), &sources(x, &mix), Targets::Sources, GRAD);
        // Every operator is linear and the tree depends on positions only: round-off of N-term sums,
        // eps·N ≈ 4e-13, plus the rounding of the mixed strengths (eps).
        assert_errors_below(name, &fm, &combine(a, &f1, b, &f2), 1e-12);
    }
}

/// Positions on a dyadic grid (multiples of 2⁻¹⁰ in [0, 1)): shifts by dyadic vectors are exact.
fn dyadic_points(seed: u64, n: usize) -> Vec<Vec3> {
    let mut rng = rng(seed);
    let mut k = || f64::from(rng.gen_range(0u32..1024)) / 1024.0;
    (0..n).map(|_| Vec3::new(k(), k(), k())).collect()
}

#[test]
fn translation_leaves_the_field_unchanged() {
    let kernel = Gaussian::new(0.08).expect("valid sigma");
    // Exact shifts: every difference the FMM forms is the same, so only the summation could differ.
    let x = dyadic_points(4, N);
    let s = strengths(5, N, 1.0 / (N as f64).cbrt());
    let shift = Vec3::new(3.25, -5.5, 7.125);
    let moved: Vec<Vec3> = x.iter().map(|p| p + shift).collect();
    let f0 = common::fmm(kernel, params(), &sources(&x, &s), Targets::Sources, GRAD);
    let f1 = common::fmm(kernel, params(), &sources(&moved, &s), Targets::Sources, GRAD);
    assert_errors_below("dyadic shift", &f1, &f0, 1e-13);
    // A generic shift rounds positions by ≤ eps·|x + t| ≈ 1e-15, a relative field change ~ 1e-14 at
    // σ = 0.08. The tree splits at the centres of the points' own boxes, which move with the points,
    // so the same pairs interact (no point of this seeded cloud lies within rounding of a split
    // plane) and only round-off differs: eps·N ≈ 4e-13.
    let c = cloud(Distribution::Uniform, N, 6);
    let shift = Vec3::new(0.37, -1.91, 2.53);
    let moved: Vec<Vec3> = c.positions.iter().map(|p| p + shift).collect();
    let f0 = common::fmm(kernel, params(), &sources(&c.positions, &s), Targets::Sources, GRAD);
    let f1 = common::fmm(kernel, params(), &sources(&moved, &s), Targets::Sources, GRAD);
    assert_errors_below("generic shift", &f1, &f0, 1e-12);
    // Separate targets shifted with the sources.
    let mut rng = rng(7);
    let probes = points_in_box(&mut rng, 500, -0.5, 1.5);
    let moved_probes: Vec<Vec3> = probes.iter().map(|p| p + shift).collect();
    let g0 = common::fmm(
        kernel,
        params(),
        &sources(&c.positions, &s),
        Targets::Points(&probes),
        GRAD,
    );
    let g1 = common::fmm(
        kernel,
        params(),
        &sources(&moved, &s),
        Targets::Points(&moved_probes),
        GRAD,
    );
    assert_errors_below("generic shift, probes", &g1, &g0, 1e-12);
}

fn rotate_field(r: &Mat3, f: &Field) -> Field {
    Field {
        velocity: f.velocity.iter().map(|u| r * u).collect(),
        gradient: f.gradient.iter().map(|g| r * g * r.transpose()).collect(),
    }
}

#[test]
fn rotation_rotates_the_field() {
    let c = cloud(Distribution::Helix, N, 8);
    let s = strengths(9, N, c.h());
    let r = rotation(Vec3::new(1.0, 2.0, -3.0), 0.7);
    let rot = |v: &[Vec3]| -> Vec<Vec3> { v.iter().map(|p| r * p).collect() };
    let x_rot = rot(&c.positions);
    // α is a pseudovector: det R α → R α for a proper rotation; s is a scalar; m a vector.
    let s_rot = Strengths {
        alpha: rot(&s.alpha),
        source: s.source.clone(),
        dipole: rot(&s.dipole),
    };
    let kernel = Gaussian::new(2.0 * c.h()).expect("valid sigma");
    let exact = common::direct(&kernel, &sources(&c.positions, &s), Targets::Sources, GRAD);
    let expected = rotate_field(&r, &exact);
    let exact_rot = common::direct(&kernel, &sources(&x_rot, &s_rot), Targets::Sources, GRAD);
    // The rotated inputs are rounded (eps·|x| ≈ 2e-16): relative field change ≲ eps·|x|/σ ≈ 1e-14.
    assert_errors_below("direct, rotated", &exact_rot, &expected, 1e-12);
    // The tree is not rotation invariant, so the FMM agrees only to its accuracy.
    let f_rot = common::fmm(
        kernel,
        high_params_dipoles(),
        &sources(&x_rot, &s_rot),
        Targets::Sources,
        GRAD,
    );
    assert_errors_below("fmm, rotated", &f_rot, &expected, HIGH_TOL);
    let f = common::fmm(
        kernel,
        high_params_dipoles(),
        &sources(&c.positions, &s),
        Targets::Sources,
        GRAD,
    );
    assert_errors_below("fmm vs rotated fmm", &f_rot, &rotate_field(&r, &f), 2.0 * HIGH_TOL);
}

fn scale_field(f: &Field, su: f64, sg: f64) -> Field {
    Field {
        velocity: f.velocity.iter().map(|u| u * su).collect(),
        gradient: f.gradient.iter().map(|g| g * sg).collect(),
    }
}

#[test]
fn scaling_law_of_the_biot_savart_field() {
    let c = cloud(Distribution::Sheet, N, 10);
    let st = strengths(11, N, c.h());
    let sigma = 2.0 * c.h();
    let f0 = common::fmm(
        Gaussian::new(sigma).expect("valid sigma"),
        params(),
        &sources(&c.positions, &st),
        Targets::Sources,
        GRAD,
    );
    let fs0 = common::fmm(Singular, params(), &sources(&c.positions, &st), Targets::Sources, GRAD);
    for s in [0.125, 3.7, 1e3] {
        // x → s x, σ → s σ, α and source strengths fixed, dipoles m → s m: u → u/s², ∇u → ∇u/s³.
        let x: Vec<Vec3> = c.positions.iter().map(|p| p * s).collect();
        let st_s = Strengths {
            alpha: st.alpha.clone(),
            source: st.source.clone(),
            dipole: st.dipole.iter().map(|m| m * s).collect(),
        };
        let f = common::fmm(
            Gaussian::new(s * sigma).expect("valid sigma"),
            params(),
            &sources(&x, &st_s),
            Targets::Sources,
            GRAD,
        );
        // Positions and σ round by eps relative; the tree splits at the scaled bounding-box centres,
        // so the same pairs interact and only round-off differs: eps·N ≈ 4e-13, and for the singular
        // kernel eps·|x|/r_min ≈ 2e-13 from the closest pairs of the thin sheet.
        let expected = scale_field(&f0, 1.0 / (s * s), 1.0 / (s * s * s));
        assert_errors_below(&format!("gaussian s={s}"), &f, &expected, 1e-12);
        let fs = common::fmm(Singular, params(), &sources(&x, &st_s), Targets::Sources, GRAD);
        assert_errors_below(
            &format!("singular s={s}"),
            &fs,
            &scale_field(&fs0, 1.0 / (s * s), 1.0 / (s * s * s)),
            1e-12,
        );
    }
}

/// Regression: the scaling law once failed at high order on very small or very large domains
/// (tensors from D_n(r) ∝ r^−(2n+1) left the f64 range: NaN for a 1e-7 domain at p = 20, a wrong far
/// field for 1e10). Expansions in tree-length units with scaled tensors fixed it; nothing but
/// round-off may change.
#[test]
fn scaling_law_holds_at_max_order_on_tiny_and_huge_domains() {
    let c = cloud(Distribution::Uniform, 500, 17);
    let sigma = 2.0 * c.h();
    let params = params_leaf(vortex_fmm::MAX_ORDER, 0.5, 32);
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    let g0 = common::fmm(
        Gaussian::new(sigma).expect("valid sigma"),
        params,
        &sources,
        Targets::Sources,
        GRAD,
    );
    let s0 = common::fmm(Singular, params, &sources, Targets::Sources, GRAD);
    for s in [1e-7, 1e10] {
        let x: Vec<Vec3> = c.positions.iter().map(|p| p * s).collect();
        let scaled = Sources::new(&x).with_vortex(&c.alpha);
        let g = common::fmm(
            Gaussian::new(s * sigma).expect("valid sigma"),
            params,
            &scaled,
            Targets::Sources,
            GRAD,
        );
        let f = common::fmm(Singular, params, &scaled, Targets::Sources, GRAD);
        // As in scaling_law_of_the_biot_savart_field: only round-off differs, ≤ eps·N plus the
        // eps·|x|/r_min of rounded positions; 1e-12 with slack.
        let (su, sg) = (1.0 / (s * s), 1.0 / (s * s * s));
        assert_errors_below(&format!("gaussian p=MAX s={s:e}"), &g, &scale_field(&g0, su, sg), 1e-12);
        assert_errors_below(&format!("singular p=MAX s={s:e}"), &f, &scale_field(&s0, su, sg), 1e-12);
    }
}

#[test]
fn permuting_sources_changes_nothing_but_round_off() {
    let c = cloud(Distribution::Uniform, N, 12);
    let st = strengths(13, N, c.h());
    let mut rng = rng(14);
    let perm = permutation(&mut rng, N);
    let pick = |v: &[Vec3]| -> Vec<Vec3> { perm.iter().map(|&i| v[i]).collect() };
    let x_p = pick(&c.positions);
    let st_p = Strengths {
        alpha: pick(&st.alpha),
        source: perm.iter().map(|&i| st.source[i]).collect(),
        dipole: pick(&st.dipole),
    };
    let kernel = Gaussian::new(c.h()).expect("valid sigma");
    let f = common::fmm(kernel, params(), &sources(&c.positions, &st), Targets::Sources, GRAD);
    let f_p = common::fmm(kernel, params(), &sources(&x_p, &st_p), Targets::Sources, GRAD);
    // Results come back in the caller's order: entry i of f_p belongs to original particle perm[i].
    let back = Field {
        velocity: unpermute(&f_p.velocity, &perm),
        gradient: unpermute(&f_p.gradient, &perm),
    };
    // Same cells, other summation order inside them: eps·N ≈ 4e-13.
    assert_errors_below("permuted sources", &back, &f, 1e-12);
    // Permuting separate targets permutes the result.
    let probes = points_in_box(&mut rng, 700, -0.2, 1.2);
    let tperm = permutation(&mut rng, probes.len());
    let probes_p: Vec<Vec3> = tperm.iter().map(|&i| probes[i]).collect();
    let g = common::fmm(
        kernel,
        params(),
        &sources(&c.positions, &st),
        Targets::Points(&probes),
        GRAD,
    );
    let g_p = common::fmm(
        kernel,
        params(),
        &sources(&c.positions, &st),
        Targets::Points(&probes_p),
        GRAD,
    );
    let back = Field {
        velocity: unpermute(&g_p.velocity, &tperm),
        gradient: unpermute(&g_p.gradient, &tperm),
    };
    assert_errors_below("permuted targets", &back, &g, 1e-12);
}

/// sqrt(Σ (tr ∇u)²) / sqrt(Σ |∇u|²) over all targets.
fn relative_divergence(f: &Field) -> f64 {
    let tr: f64 = f.gradient.iter().map(|g| g.trace().powi(2)).sum();
    let norm: f64 = f.gradient.iter().map(|g| g.norm_squared()).sum();
    (tr / norm).sqrt()
}

#[test]
fn velocity_is_divergence_free() {
    let c = cloud(Distribution::Uniform, N, 15);
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    let mut rng = rng(16);
    let probes = points_in_box(&mut rng, 800, -0.5, 1.5);
    let kernel = Gaussian::new(c.h()).expect("valid sigma");
    // u = ∇×ψ for every pair term and every local expansion, so tr ∇u cancels identically in exact
    // arithmetic; what is left is the round-off of the N-term sums, eps·N ≈ 4e-13 of |∇u|.
    let tol = EPS * N as f64;
    for (name, k, targets) in [
        ("singular, probes", &Singular as &dyn Kernel, Targets::Points(&probes)),
        ("gaussian, probes", &kernel, Targets::Points(&probes)),
        ("gaussian, at the particles", &kernel, Targets::Sources),
    ] {
        for p in [params(), high_params()] {
            let f = common::fmm(k, p, &sources, targets, GRAD);
            let div = relative_divergence(&f);
            assert!(div <= tol, "{name} p={}: relative divergence {div:e}", p.order);
        }
    }
}

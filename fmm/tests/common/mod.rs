//! Helpers shared by the integration tests: seeded point sets, FMM and direct evaluation in one
//! call, error norms, and small geometric utilities. Every random stream is seeded.
#![allow(dead_code)]

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use vortex_fmm::testing::{rel_l2_mat, rel_l2_vec};
use vortex_fmm::{Field, Fmm, FmmParams, Kernel, Mat3, Output, Par, Sources, Stats, Targets, Vec3, direct};

/// Machine epsilon of f64.
pub const EPS: f64 = f64::EPSILON;

/// The accurate setting found by `accuracy.rs`: p = 12, θ = 0.3 with leaves of 32 reaches a relative
/// L2 error ≤ 1e-6 for u and ∇u on every test cloud and core size there (N = 2000), so the other
/// test files use it as "equals direct".
pub fn high_params() -> FmmParams {
    FmmParams {
        leaf_size: 32,
        ..FmmParams::with_order_theta(12, 0.3)
    }
}
/// The accurate setting with dipoles present: a dipole's field is one derivative higher than a
/// charge's, so it takes one order more for the same error (measured in `accuracy.rs`).
pub fn high_params_dipoles() -> FmmParams {
    FmmParams {
        order: high_params().order + 1,
        ..high_params()
    }
}

/// Relative L2 error reached by [`high_params`], measured in `accuracy.rs`.
pub const HIGH_TOL: f64 = 1e-6;

/// A seeded random stream.
pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

/// `n` points uniform in the box [lo, hi)³.
pub fn points_in_box(rng: &mut StdRng, n: usize, lo: f64, hi: f64) -> Vec<Vec3> {
    (0..n)
        .map(|_| Vec3::new(rng.gen_range(lo..hi), rng.gen_range(lo..hi), rng.gen_range(lo..hi)))
        .collect()
}

/// `n` points uniform in the ball of radius `radius` about `center`.
pub fn points_in_ball(rng: &mut StdRng, n: usize, center: Vec3, radius: f64) -> Vec<Vec3> {
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let v = Vec3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        if v.norm_squared() <= 1.0 {
            out.push(center + v * radius);
        }
    }
    out
}

/// `n` vectors with components uniform in [−scale, scale).
pub fn vectors(rng: &mut StdRng, n: usize, scale: f64) -> Vec<Vec3> {
    (0..n)
        .map(|_| {
            Vec3::new(
                rng.gen_range(-scale..scale),
                rng.gen_range(-scale..scale),
                rng.gen_range(-scale..scale),
            )
        })
        .collect()
}

/// `n` scalars uniform in [−scale, scale).
pub fn scalars(rng: &mut StdRng, n: usize, scale: f64) -> Vec<f64> {
    (0..n).map(|_| rng.gen_range(-scale..scale)).collect()
}

/// Parameters with the given order and θ (defaults otherwise, `Par::Rayon`).
pub fn params(order: usize, theta: f64) -> FmmParams {
    FmmParams::with_order_theta(order, theta)
}

/// Parameters with the given order, θ and leaf size.
pub fn params_leaf(order: usize, theta: f64, leaf_size: usize) -> FmmParams {
    FmmParams {
        leaf_size,
        ..FmmParams::with_order_theta(order, theta)
    }
}

/// One FMM evaluation with a fresh evaluator.
pub fn fmm<K: Kernel>(
    kernel: K,
    params: FmmParams,
    sources: &Sources<'_>,
    targets: Targets<'_>,
    output: Output,
) -> Field {
    fmm_stats(kernel, params, sources, targets, output).0
}

/// One FMM evaluation with a fresh evaluator, with its statistics.
pub fn fmm_stats<K: Kernel>(
    kernel: K,
    params: FmmParams,
    sources: &Sources<'_>,
    targets: Targets<'_>,
    output: Output,
) -> (Field, Stats) {
    let mut fmm = Fmm::new(kernel, params).expect("valid kernel and parameters");
    fmm.evaluate(sources, targets, output).expect("valid inputs")
}

/// The direct sum (the oracle).
pub fn direct<K: Kernel>(kernel: &K, sources: &Sources<'_>, targets: Targets<'_>, output: Output) -> Field {
    direct::evaluate(kernel, sources, targets, output, Par::Rayon).expect("valid inputs")
}

/// Relative L2 errors of velocity and gradient (the gradient error is 0 when neither has one).
pub fn errors(a: &Field, reference: &Field) -> (f64, f64) {
    assert_eq!(a.velocity.len(), reference.velocity.len());
    assert_eq!(a.gradient.len(), reference.gradient.len());
    (
        rel_l2_vec(&a.velocity, &reference.velocity),
        rel_l2_mat(&a.gradient, &reference.gradient),
    )
}

/// Largest error normalised by the largest reference value, for velocity and gradient.
pub fn max_errors(a: &Field, reference: &Field) -> (f64, f64) {
    let max_u = reference.velocity.iter().map(|v| v.amax()).fold(0.0, f64::max);
    let err_u = a
        .velocity
        .iter()
        .zip(&reference.velocity)
        .map(|(x, y)| (x - y).amax())
        .fold(0.0, f64::max);
    let max_g = reference.gradient.iter().map(|g| g.amax()).fold(0.0, f64::max);
    let err_g = a
        .gradient
        .iter()
        .zip(&reference.gradient)
        .map(|(x, y)| (x - y).amax())
        .fold(0.0, f64::max);
    (
        err_u / max_u.max(f64::MIN_POSITIVE),
        if max_g > 0.0 { err_g / max_g } else { err_g },
    )
}

/// Whether every number in the field is finite.
pub fn is_finite(f: &Field) -> bool {
    f.velocity.iter().all(|v| v.iter().all(|x| x.is_finite()))
        && f.gradient.iter().all(|g| g.iter().all(|x| x.is_finite()))
}

/// The proper rotation by `angle` about `axis` (Rodrigues).
pub fn rotation(axis: Vec3, angle: f64) -> Mat3 {
    let k = axis.normalize();
    let kx = Mat3::new(0.0, -k.z, k.y, k.z, 0.0, -k.x, -k.y, k.x, 0.0);
    Mat3::identity() + kx * angle.sin() + kx * kx * (1.0 - angle.cos())
}

/// The Levi-Civita contraction E(a)[(i, j)] = ε_ijl a_l.
pub fn epsilon_dot(a: Vec3) -> Mat3 {
    Mat3::new(0.0, a.z, -a.y, -a.z, 0.0, a.x, a.y, -a.x, 0.0)
}

/// The Gaussian's q(ρ) = erf(ρ/√2) − √(2/π) ρ e^(−ρ²/2) (DESIGN §3), from its closed form.
pub fn gaussian_q(rho: f64) -> f64 {
    libm::erf(rho / std::f64::consts::SQRT_2) - (2.0 / std::f64::consts::PI).sqrt() * rho * (-0.5 * rho * rho).exp()
}

/// Velocity and gradient at `x` of one Gaussian vortex particle (α at y, core σ), from the closed
/// forms of DESIGN §3 (valid for |x − y| ≳ 0.1 σ, where the closed form does not cancel).
pub fn gaussian_particle(x: Vec3, y: Vec3, alpha: Vec3, sigma: f64) -> (Vec3, Mat3) {
    let inv_4pi = 0.25 / std::f64::consts::PI;
    let r = x - y;
    let rn = r.norm();
    let rho = rn / sigma;
    let q = gaussian_q(rho);
    let dq = (2.0 / std::f64::consts::PI).sqrt() * rho * rho * (-0.5 * rho * rho).exp();
    let rxa = r.cross(&alpha);
    let u = -inv_4pi * q / rn.powi(3) * rxa;
    let radial = dq / (sigma * rn.powi(4)) - 3.0 * q / rn.powi(5);
    let g = -inv_4pi * (radial * rxa * r.transpose() + q / rn.powi(3) * epsilon_dot(alpha));
    (u, g)
}

/// Velocity and gradient at `x` of one singular point vortex: u = −(1/4π) r×α/r³.
pub fn singular_particle(x: Vec3, y: Vec3, alpha: Vec3) -> (Vec3, Mat3) {
    let inv_4pi = 0.25 / std::f64::consts::PI;
    let r = x - y;
    let rn = r.norm();
    let rxa = r.cross(&alpha);
    let u = -inv_4pi * rxa / rn.powi(3);
    let g = -inv_4pi * (-3.0 / rn.powi(5) * rxa * r.transpose() + epsilon_dot(alpha) / rn.powi(3));
    (u, g)
}

/// Applies a source permutation's inverse: out[perm[i]] = v[i].
pub fn unpermute<T: Clone>(v: &[T], perm: &[usize]) -> Vec<T> {
    let mut out = v.to_vec();
    for (i, &p) in perm.iter().enumerate() {
        out[p] = v[i].clone();
    }
    out
}

/// A seeded random permutation of 0..n (Fisher–Yates).
pub fn permutation(rng: &mut StdRng, n: usize) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.gen_range(0..=i);
        p.swap(i, j);
    }
    p
}

/// A rayon pool of `n_threads` threads (for the thread-count independence tests).
pub fn pool(n_threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n_threads)
        .build()
        .expect("thread pool")
}

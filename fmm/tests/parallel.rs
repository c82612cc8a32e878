//! Parallel determinism and reuse (STYLE "Testing habits", layer 8): `Par::Seq` and `Par::Rayon` in
//! pools of 1, 2 and 4 threads give bitwise identical results, for the FMM and the direct sum; an
//! `Fmm` reused across calls (other N, other targets, other parameters) gives exactly what a fresh
//! one gives.

mod common;

use common::{params_leaf, points_in_box, pool, rng, scalars, vectors};
use vortex_fmm::testing::{Distribution, cloud};
use vortex_fmm::{
    Field, Fmm, FmmParams, Gaussian, Kernel, Output, Par, Singular, Sources, Stats, Targets, Vec3, direct,
};

const N: usize = 3000;
const THREADS: [usize; 3] = [1, 2, 4];
const GRAD: Output = Output::VelocityGradient;

/// A clustered cloud with every strength kind, and separate targets.
struct Scene {
    x: Vec<Vec3>,
    alpha: Vec<Vec3>,
    s: Vec<f64>,
    m: Vec<Vec3>,
    probes: Vec<Vec3>,
    h: f64,
}

fn scene(seed: u64, n: usize) -> Scene {
    let c = cloud(Distribution::Plummer, n, seed);
    let h = c.h();
    let mut rng = rng(seed + 100);
    Scene {
        s: scalars(&mut rng, n, h.powi(3)),
        m: vectors(&mut rng, n, h.powi(4)),
        probes: points_in_box(&mut rng, 1000, -0.5, 0.5),
        x: c.positions,
        alpha: c.alpha,
        h,
    }
}

impl Scene {
    fn sources(&self) -> Sources<'_> {
        Sources::new(&self.x)
            .with_vortex(&self.alpha)
            .with_source(&self.s)
            .with_dipole(&self.m)
    }
}

fn run_fmm<K: Kernel>(
    kernel: &K,
    params: FmmParams,
    sources: &Sources<'_>,
    targets: Targets<'_>,
    output: Output,
) -> (Field, Stats) {
    let mut fmm = Fmm::new(kernel, params).expect("valid");
    fmm.evaluate(sources, targets, output).expect("valid")
}

fn assert_fmm_deterministic<K: Kernel>(label: &str, kernel: &K, sources: &Sources<'_>, targets: Targets<'_>) {
    for output in [Output::Velocity, GRAD] {
        // A low order keeps it fast; the reduction order does not depend on p.
        let base = params_leaf(4, 0.5, 16);
        let (seq, seq_stats) = run_fmm(kernel, FmmParams { par: Par::Seq, ..base }, sources, targets, output);
        assert!(seq_stats.n_m2l > 0, "{label}: the far field must take part");
        for n_threads in THREADS {
            let (par, par_stats) = pool(n_threads).install(|| {
                run_fmm(
                    kernel,
                    FmmParams {
                        par: Par::Rayon,
                        ..base
                    },
                    sources,
                    targets,
                    output,
                )
            });
            assert_eq!(
                par.velocity, seq.velocity,
                "{label}: velocity differs with {n_threads} threads"
            );
            assert_eq!(
                par.gradient, seq.gradient,
                "{label}: gradient differs with {n_threads} threads"
            );
            assert_eq!(
                (par_stats.n_m2l, par_stats.n_p2p_pairs, par_stats.depth),
                (seq_stats.n_m2l, seq_stats.n_p2p_pairs, seq_stats.depth)
            );
        }
    }
}

#[test]
fn fmm_is_bitwise_identical_for_every_thread_count() {
    let sc = scene(1, N);
    let kernel = Gaussian::new(sc.h).expect("valid sigma");
    assert_fmm_deterministic("gaussian, self", &kernel, &sc.sources(), Targets::Sources);
    assert_fmm_deterministic("gaussian, probes", &kernel, &sc.sources(), Targets::Points(&sc.probes));
    let cores = vortex_fmm::testing::spread_core_sizes(sc.x.len(), sc.h, 3.0, 1);
    assert_fmm_deterministic(
        "gaussian, per-particle cores",
        &kernel,
        &sc.sources().with_core_sizes(&cores),
        Targets::Sources,
    );
    assert_fmm_deterministic(
        "singular, self",
        &Singular,
        &Sources::new(&sc.x).with_vortex(&sc.alpha),
        Targets::Sources,
    );
}

#[test]
fn direct_sum_is_bitwise_identical_for_every_thread_count() {
    let sc = scene(2, 2000);
    let kernel = Gaussian::new(sc.h).expect("valid sigma");
    let sources = sc.sources();
    for targets in [Targets::Sources, Targets::Points(&sc.probes)] {
        let seq = direct::evaluate(&kernel, &sources, targets, GRAD, Par::Seq).expect("valid");
        for n_threads in THREADS {
            let par = pool(n_threads)
                .install(|| direct::evaluate(&kernel, &sources, targets, GRAD, Par::Rayon))
                .expect("valid");
            assert_eq!(par.velocity, seq.velocity, "velocity differs with {n_threads} threads");
            assert_eq!(par.gradient, seq.gradient, "gradient differs with {n_threads} threads");
        }
    }
}

#[test]
fn reused_evaluator_equals_a_fresh_one() {
    let (big, small) = (scene(3, N), scene(4, 800));
    let kernel = Gaussian::new(big.h).expect("valid sigma");
    let params = params_leaf(5, 0.5, 16);
    let fresh = |sc: &Scene, targets: Targets<'_>, output: Output, p: FmmParams| {
        run_fmm(&kernel, p, &sc.sources(), targets, output).0
    };
    let mut fmm = Fmm::new(&kernel, params).expect("valid");
    let eval = |fmm: &mut Fmm<&Gaussian>, sc: &Scene, targets: Targets<'_>, output: Output| {
        fmm.evaluate(&sc.sources(), targets, output).expect("valid").0
    };
    // The same call twice, then other N, other targets, other outputs, and back.
    let first = eval(&mut fmm, &big, Targets::Sources, GRAD);
    assert_eq!(first, fresh(&big, Targets::Sources, GRAD, params));
    assert_eq!(eval(&mut fmm, &big, Targets::Sources, GRAD), first);
    assert_eq!(
        eval(&mut fmm, &small, Targets::Sources, GRAD),
        fresh(&small, Targets::Sources, GRAD, params)
    );
    assert_eq!(
        eval(&mut fmm, &small, Targets::Points(&big.probes), Output::Velocity),
        fresh(&small, Targets::Points(&big.probes), Output::Velocity, params)
    );
    assert_eq!(
        eval(&mut fmm, &big, Targets::Points(&small.probes[..100]), GRAD),
        fresh(&big, Targets::Points(&small.probes[..100]), GRAD, params)
    );
    assert_eq!(eval(&mut fmm, &big, Targets::Sources, GRAD), first);
    // Other parameters (the order changes the multi-index tables), then back.
    let low = params_leaf(3, 0.6, 32);
    fmm.set_params(low).expect("valid");
    assert_eq!(
        eval(&mut fmm, &big, Targets::Sources, GRAD),
        fresh(&big, Targets::Sources, GRAD, low)
    );
    fmm.set_params(params).expect("valid");
    assert_eq!(eval(&mut fmm, &big, Targets::Sources, GRAD), first);
}

#[test]
fn evaluate_into_reuses_the_output_field() {
    let sc = scene(5, 1500);
    let kernel = Gaussian::new(sc.h).expect("valid sigma");
    let params = params_leaf(6, 0.5, 16);
    let mut fmm = Fmm::new(kernel, params).expect("valid");
    let mut field = Field::default();
    for (targets, output) in [
        (Targets::Sources, GRAD),
        (Targets::Points(&sc.probes), Output::Velocity),
        (Targets::Points(&sc.probes[..10]), GRAD),
        (Targets::Sources, Output::Velocity),
    ] {
        fmm.evaluate_into(&sc.sources(), targets, output, &mut field)
            .expect("valid");
        let expected = run_fmm(&kernel, params, &sc.sources(), targets, output).0;
        assert_eq!(field, expected, "a reused output must be overwritten, not accumulated");
        // Only what is asked is returned: no stale gradients after a velocity-only call.
        assert_eq!(
            field.gradient.len(),
            if output.has_gradient() { field.velocity.len() } else { 0 }
        );
    }
}

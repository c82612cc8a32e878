//! `Fmm::evaluate` (tree build included) versus N at a fixed setting, and versus the order p at a
//! fixed N, with the direct sum at the smaller N as the crossover baseline. Gaussian kernel with
//! σ = h on the uniform cube, velocity and gradient.

// criterion_group! and criterion_main! generate undocumented functions.
#![allow(missing_docs)]

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use vortex_fmm::testing::{Distribution, cloud};
use vortex_fmm::{Fmm, FmmParams, Gaussian, Output, Par, Sources, Targets, direct};

fn versus_n(c: &mut Criterion) {
    let mut group = c.benchmark_group("evaluate/n");
    group.sample_size(10);
    for n in [10_000usize, 30_000, 100_000] {
        let cl = cloud(Distribution::Uniform, n, 3);
        let Ok(kernel) = Gaussian::new(cl.h()) else { continue };
        let sources = Sources::new(&cl.positions).with_vortex(&cl.alpha);
        let Ok(mut fmm) = Fmm::new(kernel, FmmParams::with_order_theta(6, 0.5)) else {
            continue;
        };
        group.throughput(Throughput::Elements(n as u64));
        group.bench_function(BenchmarkId::new("fmm_p6", n), |b| {
            b.iter(|| {
                fmm.evaluate(&sources, Targets::Sources, Output::VelocityGradient)
                    .map(|r| r.1.n_m2l)
            })
        });
        if n <= 10_000 {
            group.bench_function(BenchmarkId::new("direct", n), |b| {
                b.iter(|| {
                    direct::evaluate(
                        &kernel,
                        &sources,
                        Targets::Sources,
                        Output::VelocityGradient,
                        Par::Rayon,
                    )
                    .map(|f| f.velocity.len())
                })
            });
        }
    }
    group.finish();
}

fn versus_order(c: &mut Criterion) {
    let mut group = c.benchmark_group("evaluate/order");
    group.sample_size(10);
    let n = 30_000;
    let cl = cloud(Distribution::Uniform, n, 3);
    let Ok(kernel) = Gaussian::new(cl.h()) else { return };
    let sources = Sources::new(&cl.positions).with_vortex(&cl.alpha);
    for p in [2usize, 4, 6, 8, 12] {
        let Ok(mut fmm) = Fmm::new(kernel, FmmParams::with_order_theta(p, 0.5)) else {
            continue;
        };
        group.bench_function(BenchmarkId::from_parameter(p), |b| {
            b.iter(|| {
                fmm.evaluate(&sources, Targets::Sources, Output::VelocityGradient)
                    .map(|r| r.1.n_m2l)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, versus_n, versus_order);
criterion_main!(benches);

//! P2P throughput per kernel: the direct sum of M sources at M targets, velocity and velocity +
//! gradient, reported as pair interactions per second (`Throughput::Elements(M²)`).

// criterion_group! and criterion_main! generate undocumented functions.
#![allow(missing_docs)]

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use vortex_fmm::testing::{Distribution, cloud};
use vortex_fmm::{
    Gaussian, Kernel, Output, Par, RosenheadMoore, Singular, Sources, Targets, WinckelmansLeonard, direct,
};

const M: usize = 2048;

fn bench_kernel<K: Kernel>(c: &mut Criterion, name: &str, kernel: &K) {
    let cl = cloud(Distribution::Uniform, M, 7);
    let sources = Sources::new(&cl.positions).with_vortex(&cl.alpha);
    let mut group = c.benchmark_group(format!("p2p/{name}"));
    group.throughput(Throughput::Elements((M * M) as u64));
    group.sample_size(20);
    for (label, output) in [
        ("velocity", Output::Velocity),
        ("velocity_gradient", Output::VelocityGradient),
    ] {
        group.bench_function(BenchmarkId::from_parameter(label), |b| {
            b.iter(|| direct::evaluate(kernel, &sources, Targets::Sources, output, Par::Seq).map(|f| f.velocity.len()))
        });
    }
    group.finish();
}

fn p2p(c: &mut Criterion) {
    let h = cloud(Distribution::Uniform, M, 7).h();
    bench_kernel(c, "singular", &Singular);
    if let Ok(k) = Gaussian::new(h) {
        bench_kernel(c, "gaussian", &k);
    }
    if let Ok(k) = RosenheadMoore::new(h) {
        bench_kernel(c, "rosenhead_moore", &k);
    }
    if let Ok(k) = WinckelmansLeonard::new(h) {
        bench_kernel(c, "winckelmans_leonard", &k);
    }
}

criterion_group!(benches, p2p);
criterion_main!(benches);

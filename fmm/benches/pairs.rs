//! Short-range pair sums (`vortex_fmm::pairs`): the Gaussian PSE exchange over a uniform cloud of
//! N = 1e5 with σ = h (the mean spacing) and cutoff 5σ, by `pair_sum` without images and with
//! five-fold rotational images, and by the antisymmetric `pair_exchange`; and the neighbour search
//! alone (`pair_sum_count`, a trivial pair function); the `_weighted` rows take the Gaussian as a
//! batched [`GaussianWeight`] instead of calling `exp` in the pair function, and with the rot5
//! images the one-sided weighted sum is set against `pair_exchange_with_images_weighted`.
//! Throughput is the number of pair-function evaluations (pairs within the cutoff) per second,
//! except for that last pair of rows (see there).

// criterion_group! and criterion_main! generate undocumented functions.
#![allow(missing_docs)]

use std::f64::consts::TAU;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use vortex_fmm::pairs::{
    GaussianWeight, Symmetry, pair_exchange, pair_exchange_weighted, pair_exchange_with_images_weighted, pair_sum,
    pair_sum_weighted,
};
use vortex_fmm::testing::{Distribution, cloud};
use vortex_fmm::{Images, Par, Transform, Vec3};

const N: usize = 100_000;
const NU: f64 = 1e-3;

/// The number of (target, source copy) pairs within the cutoff, self pairs included.
fn count_pairs(x: &[Vec3], images: &Images, cutoff: f64) -> u64 {
    pair_sum(x, x, images, cutoff, Par::Rayon, |_, _, _, _, _| 1u64)
        .map(|counts| counts.iter().sum())
        .unwrap_or(0)
}

fn pairs(c: &mut Criterion) {
    let cl = cloud(Distribution::Uniform, N, 7);
    let sigma = cl.h();
    let cutoff = 5.0 * sigma;
    let volume = cl.volume / N as f64;
    let coef = 2.0 * NU / (sigma * sigma) * volume / (TAU.powf(1.5) * sigma.powi(3));
    let inv_two_sigma2 = 0.5 / (sigma * sigma);
    let alpha = &cl.alpha;
    let term = |p: usize, q: usize, t: &Transform, _d: Vec3, r2: f64| {
        (t.pseudovector(alpha[q]) - alpha[p]) * (coef * (-r2 * inv_two_sigma2).exp())
    };
    let x = &cl.positions;
    let none = Images::none();
    // The z axis through a corner of the unit cube: the copies at ±72° overlap a fifth of the cube
    // each, those at ±144° touch it along the axis, as for a sector of a rotor.
    let rot5 = Images::rotational(5, Vec3::z(), Vec3::zeros()).expect("valid images");

    let mut group = c.benchmark_group("pairs/pse_n1e5_cutoff5h");
    group.sample_size(10);
    for (label, images, par) in [
        ("none/rayon", &none, Par::Rayon),
        ("none/seq", &none, Par::Seq),
        ("rot5/rayon", &rot5, Par::Rayon),
    ] {
        group.throughput(Throughput::Elements(count_pairs(x, images, cutoff)));
        group.bench_function(BenchmarkId::new("pair_sum", label), |b| {
            b.iter(|| pair_sum(x, x, images, cutoff, par, term).map(|v| v.len()))
        });
    }
    let core = GaussianWeight::core(sigma).expect("valid core size");
    let scale = 2.0 * NU / (sigma * sigma) * volume;
    let weighted = |p: usize, q: usize, t: &Transform, _d: Vec3, _r2: f64, z: f64| {
        (t.pseudovector(alpha[q]) - alpha[p]) * (scale * z)
    };
    group.throughput(Throughput::Elements(count_pairs(x, &none, cutoff)));
    group.bench_function(BenchmarkId::new("pair_sum_weighted", "none/rayon"), |b| {
        b.iter(|| pair_sum_weighted(x, x, &none, cutoff, Par::Rayon, &core, weighted).map(|v| v.len()))
    });
    // The neighbour search alone: the pairs of "none" with a trivial pair function.
    group.throughput(Throughput::Elements(count_pairs(x, &none, cutoff)));
    group.bench_function(BenchmarkId::new("pair_sum_count", "none/seq"), |b| {
        b.iter(|| pair_sum(x, x, &none, cutoff, Par::Seq, |_, _, _, _, _| 1usize).map(|v| v.len()))
    });
    let exchange = |p: usize, q: usize, d: Vec3, r2: f64| term(p, q, &Transform::identity(), d, r2);
    // Each unordered pair is one evaluation: the (target, source) pairs without the self pairs, halved.
    group.throughput(Throughput::Elements((count_pairs(x, &none, cutoff) - N as u64) / 2));
    group.bench_function(BenchmarkId::new("pair_exchange", "none/rayon"), |b| {
        b.iter(|| pair_exchange(x, cutoff, Symmetry::Antisymmetric, Par::Rayon, exchange).map(|v| v.len()))
    });
    let exchange_weighted =
        |p: usize, q: usize, d: Vec3, r2: f64, z: f64| weighted(p, q, &Transform::identity(), d, r2, z);
    group.bench_function(BenchmarkId::new("pair_exchange_weighted", "none/rayon"), |b| {
        b.iter(|| {
            pair_exchange_weighted(x, cutoff, Symmetry::Antisymmetric, Par::Rayon, &core, exchange_weighted)
                .map(|v| v.len())
        })
    });
    // With the rot5 copies, the one-sided sum against the exchange within the cloud plus the
    // one-sided image pairs: both at the one-sided sum's (target, copy) pairs, so that their
    // pairs/s compare as times.
    group.throughput(Throughput::Elements(count_pairs(x, &rot5, cutoff)));
    group.bench_function(BenchmarkId::new("pair_sum_weighted", "rot5/rayon"), |b| {
        b.iter(|| pair_sum_weighted(x, x, &rot5, cutoff, Par::Rayon, &core, weighted).map(|v| v.len()))
    });
    let with_images = |p: usize, q: usize, t: Option<&Transform>, d: Vec3, r2: f64, z: f64| {
        weighted(p, q, t.unwrap_or(&Transform::identity()), d, r2, z)
    };
    group.bench_function(
        BenchmarkId::new("pair_exchange_with_images_weighted", "rot5/rayon"),
        |b| {
            b.iter(|| {
                pair_exchange_with_images_weighted(
                    x,
                    &rot5,
                    cutoff,
                    Symmetry::Antisymmetric,
                    Par::Rayon,
                    &core,
                    with_images,
                )
                .map(|v| v.len())
            })
        },
    );
    group.finish();
}

criterion_group!(benches, pairs);
criterion_main!(benches);

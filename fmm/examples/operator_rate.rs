//! Measures the M2L operator (full and harmonic) and the derivative tensor on one thread:
//! nanoseconds per call and per kept (k, m) term, for each order, on random coefficients; and
//! per pair, tensor and M2L together, as single calls and as the traversal's four-lane calls
//! (`lanes`: four pairs of one order share the recurrence's and the sums' loops).
//!
//! `cargo run --release -p vortex-fmm --example operator_rate -- [calls]`

use std::hint::black_box;
use std::time::Instant;

use vortex_fmm::expansion::derivatives::{
    TENSOR_LANES, TensorLanesScratch, TensorScratch, scaled_derivative_tensor_into,
    scaled_derivative_tensors_to_order_into,
};
use vortex_fmm::expansion::multi_index::n_coefficients;
use vortex_fmm::expansion::operators::{
    fold_harmonic, m2l, m2l_harmonic_lanes_to_order, m2l_harmonic_to_order, m2l_lanes_to_order, m2l_to_order,
};
use vortex_fmm::expansion::{Coef, MultiIndexTable};
use vortex_fmm::testing::SplitMix64;
use vortex_fmm::{Gaussian, Singular};

/// Number of (k, m) terms of a full M2L at order p: pairs of multi-indices with |k| + |m| ≤ p.
fn m2l_terms(p: usize) -> usize {
    (0..=p).map(|d| (d + 1) * (d + 2) / 2 * n_coefficients(p - d)).sum()
}

fn best_of<F: FnMut()>(calls: usize, mut f: F) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..calls {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() / calls as f64);
    }
    best
}

fn main() {
    let calls: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(20_000);
    let mut rng = SplitMix64::new(3);
    let gaussian = Gaussian::new(0.4).expect("positive sigma");
    println!(
        "p  terms  m2l_ns  ns_per_term  harmonic_terms  harmonic_m2l_ns  tensor_singular_ns  tensor_gaussian_ns  \
         pair_singular_ns  pair_singular_lanes_ns  pair_gaussian_ns  pair_gaussian_lanes_ns"
    );
    for p in [4usize, 6, 8, 10, 12, 14, 16] {
        let table = MultiIndexTable::new(p);
        let n = table.len();
        let t: Vec<f64> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
        let m: Vec<Coef> = (0..n).map(|_| std::array::from_fn(|_| rng.range(-1.0, 1.0))).collect();
        let mut l = vec![[0.0; 4]; n];
        let m2l_s = best_of(calls, || m2l(&table, black_box(&t), black_box(&m), black_box(&mut l)));
        let mut mh = vec![[0.0; 4]; table.harmonic_len()];
        fold_harmonic(&table, &m, &mut Vec::new(), &mut mh);
        let mut lh = vec![[0.0; 4]; table.harmonic_len()];
        let harmonic_s = best_of(calls, || {
            m2l_harmonic_to_order(&table, p, black_box(&t), black_box(&mh), black_box(&mut lh))
        });
        let harmonic_terms: usize = (0..table.harmonic_len()).map(|a| table.harmonic_sums(a).len()).sum();
        let mut scratch = TensorScratch::default();
        let mut out = vec![0.0; n];
        let r = [1.3, -0.7, 0.9];
        let ts = best_of(calls, || {
            scaled_derivative_tensor_into(&Singular, &table, black_box(r), 0.5, &mut scratch, &mut out)
        });
        let tg = best_of(calls, || {
            scaled_derivative_tensor_into(&gaussian, &table, black_box(r), 0.5, &mut scratch, &mut out)
        });
        // Per pair, as the traversal does them: tensor then M2L (harmonic for the singular one).
        let pair_s = best_of(calls, || {
            scaled_derivative_tensor_into(&Singular, &table, black_box(r), 0.5, &mut scratch, &mut out);
            m2l_harmonic_to_order(&table, p, &out, black_box(&mh), black_box(&mut lh));
        });
        let pair_g = best_of(calls, || {
            scaled_derivative_tensor_into(&gaussian, &table, black_box(r), 0.5, &mut scratch, &mut out);
            m2l_to_order(&table, p, &out, black_box(&m), black_box(&mut l));
        });
        let rs: [[f64; 3]; TENSOR_LANES] = std::array::from_fn(|j| [r[0] + 0.1 * j as f64, r[1], r[2]]);
        let mut lanes_scratch = TensorLanesScratch::default();
        let mut t4 = vec![[0.0; TENSOR_LANES]; n];
        let mut sink = [0.0; 4];
        fn add(sink: &mut [f64; 4]) -> impl FnMut(usize, &[[f64; 4]; TENSOR_LANES]) + '_ {
            move |_, sums| {
                for s in sums {
                    for c in 0..4 {
                        sink[c] += s[c];
                    }
                }
            }
        }
        let pair_s4 = best_of(calls, || {
            scaled_derivative_tensors_to_order_into(
                &Singular,
                &table,
                p,
                black_box(rs),
                0.5,
                &mut lanes_scratch,
                &mut t4,
            );
            m2l_harmonic_lanes_to_order(&table, p, &t4, [&mh[..]; TENSOR_LANES], add(&mut sink));
        }) / TENSOR_LANES as f64;
        let pair_g4 = best_of(calls, || {
            scaled_derivative_tensors_to_order_into(
                &gaussian,
                &table,
                p,
                black_box(rs),
                0.5,
                &mut lanes_scratch,
                &mut t4,
            );
            m2l_lanes_to_order(&table, p, &t4, [&m[..]; TENSOR_LANES], add(&mut sink));
        }) / TENSOR_LANES as f64;
        black_box((&l, &lh, sink));
        let terms = m2l_terms(p);
        println!(
            "{p:2} {terms:6} {:7.0} {:11.3} {harmonic_terms:15} {:16.0} {:19.0} {:19.0} {:17.0} {:23.0} {:17.0} {:23.0}",
            m2l_s * 1e9,
            m2l_s * 1e9 / terms as f64,
            harmonic_s * 1e9,
            ts * 1e9,
            tg * 1e9,
            pair_s * 1e9,
            pair_s4 * 1e9,
            pair_g * 1e9,
            pair_g4 * 1e9
        );
    }
}

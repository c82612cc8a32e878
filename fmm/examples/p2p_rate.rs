//! Measures the direct-sum (P2P) rate of each kernel on one thread: pair interactions per second for
//! velocity and for velocity + gradient, M sources at M targets of a uniform cloud.
//!
//! `cargo run --release -p vortex-fmm --example p2p_rate -- [M]`

use std::time::Instant;

use vortex_fmm::testing::{Distribution, cloud, spread_core_sizes};
use vortex_fmm::{Gaussian, Kernel, Output, Par, Singular, Sources, Targets, direct};

/// `spread`: per-particle core sizes log-uniform in [σ/spread, σ·spread] (`None`: the kernel's).
fn rate<K: Kernel>(kernel: &K, m: usize, output: Output, spread: Option<f64>) -> f64 {
    let cl = cloud(Distribution::Uniform, m, 11);
    let cores = spread
        .zip(kernel.core_size())
        .map(|(s, sigma)| spread_core_sizes(m, sigma, s, 11));
    let mut sources = Sources::new(&cl.positions).with_vortex(&cl.alpha);
    if let Some(c) = &cores {
        sources = sources.with_core_sizes(c);
    }
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        let f = direct::evaluate(kernel, &sources, Targets::Sources, output, Par::Seq);
        let dt = t.elapsed().as_secs_f64();
        assert!(f.is_ok());
        best = best.min(dt);
    }
    (m * m) as f64 / best
}

fn main() {
    let m: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(4096);
    let h = cloud(Distribution::Uniform, m, 11).h();
    let gaussian = Gaussian::new(h).expect("positive sigma");
    for (name, out) in [
        ("velocity", Output::Velocity),
        ("velocity_gradient", Output::VelocityGradient),
    ] {
        println!(
            "singular {name}: {:.3e} pairs/s (1 thread)",
            rate(&Singular, m, out, None)
        );
        println!(
            "gaussian {name}: {:.3e} pairs/s (1 thread)",
            rate(&gaussian, m, out, None)
        );
        // Every pair beyond the singular switch (σ = h/100) or inside the core (σ = 100 h): the two
        // ends of the Gaussian's chunk forms, between which an FMM near field lies.
        for (label, scale) in [("h/100", 0.01), ("100 h", 100.0)] {
            let g = Gaussian::new(scale * h).expect("positive sigma");
            println!(
                "gaussian σ = {label} {name}: {:.3e} pairs/s (1 thread)",
                rate(&g, m, out, None)
            );
        }
        // Per-particle core sizes between h/2 and 2h: the pair loop's rescaling by λ_p.
        println!(
            "gaussian per-particle σ ∈ [h/2, 2h] {name}: {:.3e} pairs/s (1 thread)",
            rate(&gaussian, m, out, Some(2.0))
        );
    }
}

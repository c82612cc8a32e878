//! Measures the direct-sum (P2P) rate of each kernel on one thread: pair interactions per second for
//! velocity and for velocity + gradient, M sources at M targets of a uniform cloud.
//!
//! `cargo run --release -p vortex-fmm --example p2p_rate -- [M]`

use std::time::Instant;

use vortex_fmm::testing::{Distribution, cloud};
use vortex_fmm::{Gaussian, Kernel, Output, Par, Singular, Sources, Targets, direct};

fn rate<K: Kernel>(kernel: &K, m: usize, output: Output) -> f64 {
    let cl = cloud(Distribution::Uniform, m, 11);
    let sources = Sources::new(&cl.positions).with_vortex(&cl.alpha);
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
        println!("singular {name}: {:.3e} pairs/s (1 thread)", rate(&Singular, m, out));
        println!("gaussian {name}: {:.3e} pairs/s (1 thread)", rate(&gaussian, m, out));
        // Every pair beyond the singular switch (σ = h/100) or inside the core (σ = 100 h): the two
        // ends of the Gaussian's chunk forms, between which an FMM near field lies.
        for (label, scale) in [("h/100", 0.01), ("100 h", 100.0)] {
            let g = Gaussian::new(scale * h).expect("positive sigma");
            println!(
                "gaussian σ = {label} {name}: {:.3e} pairs/s (1 thread)",
                rate(&g, m, out)
            );
        }
    }
}

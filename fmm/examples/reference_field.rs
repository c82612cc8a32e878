//! Writes a reference evaluation of the Rust API for the foreign-language bindings' tests: a
//! built-in cloud, its vortex strengths and the FMM's velocity and velocity gradient, as one raw
//! little-endian f64 file. The Python and C tests evaluate the same inputs through their binding and
//! require bitwise-equal results (the engine is deterministic for any thread count).
//!
//! ```text
//! cargo run --release -p vortex-fmm --example reference_field -- --n 3000 --out field.f64
//! ```
//! Layout: positions (3n), alpha (3n), velocity (3n), gradient (9n, row-major, g[9t + 3i + j] =
//! ∂u_i/∂x_j), in that order. σ is `--sigma-over-h` times the cloud's mean spacing, and its value
//! is printed as JSON on stdout together with n, order and θ.

use std::io::Write;

use clap::Parser;
use serde_json::json;
use vortex_fmm::testing::{Distribution, cloud};
use vortex_fmm::{Fmm, FmmParams, Gaussian, Output, Sources, Targets};

#[derive(Parser, Debug)]
#[command(about = "writes positions, strengths and the FMM field of a built-in cloud (raw f64)")]
struct Args {
    /// Number of particles.
    #[arg(long, default_value_t = 3000)]
    n: usize,
    /// uniform | helix | sheet | plummer.
    #[arg(long, default_value = "helix")]
    dist: Distribution,
    /// Random seed of the cloud.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Gaussian core size in units of the mean spacing.
    #[arg(long, default_value_t = 1.0)]
    sigma_over_h: f64,
    /// Expansion order.
    #[arg(long, default_value_t = 8)]
    order: usize,
    /// Opening angle θ.
    #[arg(long, default_value_t = 0.5)]
    theta: f64,
    /// Output file.
    #[arg(long)]
    out: std::path::PathBuf,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let c = cloud(args.dist, args.n, args.seed);
    let sigma = args.sigma_over_h * c.h();
    let mut fmm = Fmm::new(
        Gaussian::new(sigma)?,
        FmmParams::with_order_theta(args.order, args.theta),
    )?;
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    let (field, _) = fmm.evaluate(&sources, Targets::Sources, Output::VelocityGradient)?;
    let mut data: Vec<f64> = Vec::with_capacity(18 * args.n);
    for v in c.positions.iter().chain(&c.alpha).chain(&field.velocity) {
        data.extend_from_slice(v.as_slice());
    }
    for g in &field.gradient {
        for i in 0..3 {
            for j in 0..3 {
                data.push(g[(i, j)]);
            }
        }
    }
    let bytes: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
    let tmp = args.out.with_extension("tmp");
    std::fs::File::create(&tmp)?.write_all(&bytes)?;
    std::fs::rename(&tmp, &args.out)?;
    println!(
        "{}",
        json!({"n": args.n, "sigma": sigma, "order": args.order, "theta": args.theta, "dist": args.dist.name()})
    );
    Ok(())
}

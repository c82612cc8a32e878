//! The validation command of DESIGN §6: `cargo run --release -p validation -- CASE [--quick] --json`
//! runs one named case and prints one JSON object with at least
//! `case, reference, value, rel_err, goal, pass, t_s` and the case's own fields.
//!
//! Cases available now: `fmm-tradeoff` (the speed–accuracy trade of vortex-fmm against the direct
//! sum, with tolerance mode against the best fixed setting), `fmm3d` (side by side with FMM3D on
//! the same points), the particle method's `ring-speed`, `blob-diffusion`, `vpm-step`, `leapfrog`
//! and `ring-viscous`, and the panel method's `pptc-bem`, `sphere` and `wing`. Files go to `out/validation/<case>/` (CSV, JSON, PNG), written atomically.

mod bem;
mod common;
mod fmm3d;
mod tradeoff;
mod vpm;

use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;

#[derive(Parser, Debug)]
#[command(about = "Runs one validation case and prints one JSON object")]
struct Args {
    /// The case: fmm-tradeoff | fmm3d | ring-speed | blob-diffusion | vpm-step | leapfrog |
    /// ring-viscous | pptc-bem | sphere | wing.
    case: String,
    /// A reduced version (for CI): small N, few settings.
    #[arg(long)]
    quick: bool,
    /// Print the JSON object (the only output format; progress goes to stderr).
    #[arg(long)]
    json: bool,
    /// Largest N of the sweep (fmm-tradeoff, fmm3d); default: the case's own.
    #[arg(long)]
    n_max: Option<usize>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let start = Instant::now();
    let result = match args.case.as_str() {
        "fmm-tradeoff" => tradeoff::run(args.quick, args.n_max),
        "fmm3d" => fmm3d::run(args.quick, args.n_max),
        "ring-speed" => vpm::ring_speed(args.quick),
        "blob-diffusion" => vpm::blob_diffusion(args.quick),
        "vpm-step" => vpm::step_time(args.quick),
        "leapfrog" => vpm::leapfrog(args.quick),
        "ring-viscous" => vpm::ring_viscous(args.quick),
        "pptc-bem" => bem::pptc(args.quick),
        "sphere" => bem::sphere(args.quick),
        "wing" => bem::wing(args.quick),
        other => Err(format!(
            "unknown case '{other}': available cases are fmm-tradeoff, fmm3d, ring-speed, blob-diffusion, \
             vpm-step, leapfrog, ring-viscous, pptc-bem, sphere, wing (the hybrid cases of DESIGN §6 come with their issue)"
        )),
    };
    match result {
        Ok(mut v) => {
            v["t_s"] = serde_json::json!(start.elapsed().as_secs_f64());
            println!("{v}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

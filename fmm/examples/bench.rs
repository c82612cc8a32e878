//! The benchmark command of DESIGN §6: one FMM evaluation on a built-in particle cloud, its error
//! against the direct sum on a sample of targets, and the direct sum's estimated cost, as one JSON
//! object.
//!
//! ```text
//! cargo run --release -p vortex-fmm --example bench -- --n 100000 --dist uniform \
//!     --kernel gaussian --sigma-over-h 1 --order 8 --theta 0.5 --gradient --check 1000 --json
//! ```
//! `h` is the mean spacing (V/N)^(1/3) of the distribution. Times are medians over `--repeat` runs.
//! `--tol EPS` switches to tolerance mode (order, θ, leaf chosen by the engine; the JSON reports the
//! chosen ones and the engine's own estimate `est_err_*` beside the measured `err_*`). `--images`
//! places copies around the cloud (e.g. `rot:5`): the check then sums over every image too.

#![recursion_limit = "256"]

use std::time::Instant;

use clap::Parser;
use serde_json::json;
use vortex_fmm::testing::{
    Distribution, SplitMix64, Strengths, cloud_with, graded_core_sizes, images_around, median, rel_l2_mat, rel_l2_vec,
    spread_core_sizes,
};
use vortex_fmm::{Fmm, FmmParams, Gaussian, Kernel, Output, Par, Singular, Sources, Targets, Vec3, direct};

#[derive(Parser, Debug)]
#[command(about = "vortex-fmm benchmark: FMM vs direct sum on a built-in cloud")]
struct Args {
    /// Number of particles.
    #[arg(long, default_value_t = 100_000)]
    n: usize,
    /// uniform | helix | sheet | plummer.
    #[arg(long, default_value = "uniform")]
    dist: Distribution,
    /// smooth (a sampled smooth vorticity field, what a VPM carries) | random (white noise).
    #[arg(long, default_value = "smooth")]
    strengths: Strengths,
    /// gaussian | singular.
    #[arg(long, default_value = "gaussian")]
    kernel: String,
    /// Core size σ in units of the mean spacing h.
    #[arg(long, default_value_t = 1.0)]
    sigma_over_h: f64,
    /// Per-particle core sizes: σ_p log-uniform between σ/S and σ·S (`testing::spread_core_sizes`;
    /// Gaussian only; absent: every particle has σ).
    #[arg(long)]
    sigma_spread: Option<f64>,
    /// How per-particle cores are laid out: random (independent per particle, the hardest case:
    /// every cell holds nearly the whole range) | graded (growing along x,
    /// `testing::graded_core_sizes`).
    #[arg(long, default_value = "random")]
    sigma_layout: String,
    /// Expansion order p.
    #[arg(long, default_value_t = 6)]
    order: usize,
    /// Opening angle θ.
    #[arg(long, default_value_t = 0.5)]
    theta: f64,
    /// Leaf size.
    #[arg(long, default_value_t = 64)]
    leaf: usize,
    /// Relative difference per particle pair accepted for the singular far field
    /// (`FmmParams::singular_tol`; default: the kernel's own switch, 8σ for the Gaussian). Tolerance
    /// mode sets ε/10 itself.
    #[arg(long)]
    singular_tol: Option<f64>,
    /// Requested tolerance: tolerance mode picks order, θ and leaf (overrides --order/--theta/--leaf).
    #[arg(long)]
    tol: Option<f64>,
    /// Also compute the velocity gradient.
    #[arg(long)]
    gradient: bool,
    /// Image copies placed around the cloud: rot:Z[:axis], mirror:axis, lattice:axis:count, joined
    /// by '+' (see `testing::images_around`); the cloud is the modelled part.
    #[arg(long, default_value = "none")]
    images: String,
    /// Tolerance mode: evaluations in a row with the same evaluator (the choice is reused); the
    /// reported times are those of the last call, the first call's are reported separately.
    #[arg(long, default_value_t = 1)]
    calls: usize,
    /// Number of targets checked against the direct sum.
    #[arg(long, default_value_t = 1000)]
    check: usize,
    /// Repetitions (times are medians).
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// Seed of the cloud.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print JSON (the only output format).
    #[arg(long)]
    json: bool,
}

fn main() {
    let args = Args::parse();
    let result = match args.kernel.as_str() {
        "gaussian" => {
            let c = cloud_with(args.dist, args.n, args.seed, args.strengths);
            match Gaussian::new(args.sigma_over_h * c.h()) {
                Ok(k) => run(&args, k),
                Err(e) => Err(e.to_string()),
            }
        }
        "singular" => run(&args, Singular),
        other => Err(format!("unknown kernel '{other}': expected gaussian or singular")),
    };
    match result {
        Ok(v) => println!("{v}"),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}

fn run<K: Kernel>(args: &Args, kernel: K) -> Result<serde_json::Value, String> {
    let c = cloud_with(args.dist, args.n, args.seed, args.strengths);
    let cores = match (kernel.core_size(), args.sigma_spread) {
        (Some(sigma), Some(spread)) if spread.is_finite() && spread > 0.0 => match args.sigma_layout.as_str() {
            "random" => Some(spread_core_sizes(args.n, sigma, spread, args.seed)),
            "graded" => Some(graded_core_sizes(&c.positions, sigma, spread)),
            other => return Err(format!("unknown --sigma-layout '{other}': expected random or graded")),
        },
        (_, None) => None,
        (_, Some(spread)) => {
            return Err(format!(
                "--sigma-spread {spread}: needs a finite S > 0 and the Gaussian kernel"
            ));
        }
    };
    let mut sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    if let Some(cores) = &cores {
        sources = sources.with_core_sizes(cores);
    }
    let output = if args.gradient {
        Output::VelocityGradient
    } else {
        Output::Velocity
    };
    let images = images_around(&args.images, &c.positions)?;
    let params = FmmParams {
        order: args.order,
        theta: args.theta,
        leaf_size: args.leaf,
        singular_tol: args.singular_tol,
        ..FmmParams::default()
    };
    let mut fmm = match args.tol {
        Some(eps) => Fmm::with_tolerance(kernel, eps),
        None => Fmm::new(kernel, params),
    }
    .map_err(|e| e.to_string())?;
    let mut builds = Vec::new();
    let mut totals = Vec::new();
    let mut first = None;
    let mut last = None;
    let calls = if args.tol.is_some() { args.calls.max(1) } else { 1 };
    for call in 0..calls {
        let repeats = if call + 1 == calls { args.repeat.max(1) } else { 1 };
        for _ in 0..repeats {
            let (field, stats) = fmm
                .evaluate_with_images(&sources, Targets::Sources, &images, output)
                .map_err(|e| e.to_string())?;
            if first.is_none() {
                first = Some(stats);
            }
            if call + 1 == calls {
                builds.push(stats.t_build_s);
                totals.push(stats.t_total_s);
            }
            last = Some((field, stats));
        }
    }
    let (field, stats) = last.ok_or("no run")?;
    let first = first.ok_or("no run")?;
    let (t_build, t_total) = (median(&builds), median(&totals));

    let n_check = args.check.min(args.n);
    let mut rng = SplitMix64::new(args.seed ^ 0x5EED);
    let picks: Vec<usize> = (0..n_check)
        .map(|_| (rng.next_u64() % args.n.max(1) as u64) as usize)
        .collect();
    let probe: Vec<Vec3> = picks.iter().map(|&i| c.positions[i]).collect();
    let t0 = Instant::now();
    let exact = direct::evaluate_with_images(
        fmm.kernel(),
        &sources,
        Targets::Points(&probe),
        &images,
        output,
        Par::Rayon,
    )
    .map_err(|e| e.to_string())?;
    let t_check = t0.elapsed().as_secs_f64();
    let u: Vec<Vec3> = picks.iter().map(|&i| field.velocity[i]).collect();
    let err_u = rel_l2_vec(&u, &exact.velocity);
    let err_g = if args.gradient {
        let g: Vec<_> = picks.iter().map(|&i| field.gradient[i]).collect();
        Some(rel_l2_mat(&g, &exact.gradient))
    } else {
        None
    };
    let t_direct_est = if n_check > 0 {
        t_check * args.n as f64 / n_check as f64
    } else {
        0.0
    };
    let interactions = (n_check * args.n * images.len()) as f64;
    let est = stats.estimate;
    Ok(json!({
        "n": args.n,
        "dist": args.dist.name(),
        "strengths": args.strengths.name(),
        "kernel": args.kernel,
        "sigma_over_h": if args.kernel == "gaussian" { Some(args.sigma_over_h) } else { None },
        "sigma_spread": args.sigma_spread,
        "sigma_layout": args.sigma_spread.map(|_| args.sigma_layout.clone()),
        "h": c.h(),
        "order": stats.params.order,
        "theta": stats.params.theta,
        "leaf_size": stats.params.leaf_size,
        "singular_tol": stats.params.singular_tol,
        "tol": args.tol,
        "gradient": args.gradient,
        "images": args.images,
        "n_images": images.len(),
        "threads": rayon::current_num_threads(),
        "repeat": args.repeat.max(1),
        "t_build_s": t_build,
        "t_eval_s": t_total - t_build,
        "t_total_s": t_total,
        "t_upward_s": stats.t_upward_s,
        "t_interact_s": stats.t_interact_s,
        "n_m2l": stats.n_m2l,
        "n_p2p_pairs": stats.n_p2p_pairs,
        "tree_depth": stats.depth,
        "n_leaves": stats.n_leaves,
        "n_check": n_check,
        "err_u_rel_l2": err_u,
        "err_gradu_rel_l2": err_g,
        "t_direct_est_s": t_direct_est,
        "direct_interactions_per_s": if t_check > 0.0 { interactions / t_check } else { 0.0 },
        "speedup_vs_direct": if t_total > 0.0 { t_direct_est / t_total } else { 0.0 },
        "peak_rss_mb": peak_rss_mb(),
        "calls": calls,
        "est_err_u": est.map(|e| e.err_u),
        "est_err_gradu": est.and_then(|e| e.err_gradu),
        "est_n_check": est.map(|e| e.n_check),
        "est_n_pooled": est.map(|e| e.n_pooled),
        "est_tries": est.map(|e| e.tries),
        "t_est_check_s": est.map(|e| e.t_check_s),
        "first_call_t_total_s": first.t_total_s,
        "first_call_tries": first.estimate.map(|e| e.tries),
        "first_call_order": first.params.order,
        "first_call_theta": first.params.theta,
        "first_call_leaf_size": first.params.leaf_size,
    }))
}

/// Peak resident memory of this process (Linux VmHWM), in MiB; None elsewhere.
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

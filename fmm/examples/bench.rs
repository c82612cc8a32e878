//! The benchmark command of DESIGN §6: one FMM evaluation on a built-in particle cloud, its error
//! against the direct sum on a sample of targets, and the direct sum's estimated cost, as one JSON
//! object.
//!
//! ```text
//! cargo run --release -p vortex-fmm --example bench -- --n 100000 --dist uniform \
//!     --kernel gaussian --sigma-over-h 1 --order 8 --theta 0.5 --gradient --check 1000 --json
//! ```
//! `h` is the mean spacing (V/N)^(1/3) of the distribution. Times are medians over `--repeat` runs.

use std::time::Instant;

use clap::Parser;
use serde_json::json;
use vortex_fmm::testing::{Distribution, SplitMix64, Strengths, cloud_with, rel_l2_mat, rel_l2_vec};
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
    /// Expansion order p.
    #[arg(long, default_value_t = 6)]
    order: usize,
    /// Opening angle θ.
    #[arg(long, default_value_t = 0.5)]
    theta: f64,
    /// Leaf size.
    #[arg(long, default_value_t = 64)]
    leaf: usize,
    /// Requested tolerance (tolerance mode; comes with the images/tolerance issue).
    #[arg(long)]
    tol: Option<f64>,
    /// Also compute the velocity gradient.
    #[arg(long)]
    gradient: bool,
    /// Image copies, e.g. rot:5 (comes with the images/tolerance issue).
    #[arg(long)]
    images: Option<String>,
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
    if args.tol.is_some() || args.images.is_some() {
        eprintln!("unsupported: --tol and --images come with the images/tolerance-mode issue");
        std::process::exit(2);
    }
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

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn run<K: Kernel>(args: &Args, kernel: K) -> Result<serde_json::Value, String> {
    let c = cloud_with(args.dist, args.n, args.seed, args.strengths);
    let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    let output = if args.gradient {
        Output::VelocityGradient
    } else {
        Output::Velocity
    };
    let params = FmmParams {
        order: args.order,
        theta: args.theta,
        leaf_size: args.leaf,
        ..FmmParams::default()
    };
    let mut fmm = Fmm::new(kernel, params).map_err(|e| e.to_string())?;
    let mut builds = Vec::new();
    let mut totals = Vec::new();
    let mut last = None;
    for _ in 0..args.repeat.max(1) {
        let (field, stats) = fmm
            .evaluate(&sources, Targets::Sources, output)
            .map_err(|e| e.to_string())?;
        builds.push(stats.t_build_s);
        totals.push(stats.t_total_s);
        last = Some((field, stats));
    }
    let (field, stats) = last.ok_or("no run")?;
    let (t_build, t_total) = (median(builds), median(totals));

    let n_check = args.check.min(args.n);
    let mut rng = SplitMix64::new(args.seed ^ 0x5EED);
    let picks: Vec<usize> = (0..n_check)
        .map(|_| (rng.next_u64() % args.n.max(1) as u64) as usize)
        .collect();
    let probe: Vec<Vec3> = picks.iter().map(|&i| c.positions[i]).collect();
    let t0 = Instant::now();
    let exact = direct::evaluate(fmm.kernel(), &sources, Targets::Points(&probe), output, Par::Rayon)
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
    let interactions = (n_check * args.n) as f64;
    Ok(json!({
        "n": args.n,
        "dist": args.dist.name(),
        "strengths": args.strengths.name(),
        "kernel": args.kernel,
        "sigma_over_h": if args.kernel == "gaussian" { Some(args.sigma_over_h) } else { None },
        "h": c.h(),
        "order": args.order,
        "theta": args.theta,
        "leaf_size": args.leaf,
        "gradient": args.gradient,
        "images": "none",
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
    }))
}

/// Peak resident memory of this process (Linux VmHWM), in MiB; None elsewhere.
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

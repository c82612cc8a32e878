//! `fmm-tradeoff`: the speed–accuracy trade of vortex-fmm (issue: images / tolerance mode).
//!
//! For each group (N, distribution, σ/h) the case evaluates u + ∇u with the Gaussian kernel at a grid
//! of fixed (order, θ, leaf) settings and in tolerance mode at ε = 1e-3, 1e-6, 1e-9, measuring every
//! error against the direct sum at the same targets (all of them up to N = 1e5, a random sample of
//! 500 beyond: [`check_size`]). It writes a CSV of every run,
//! a markdown table (best fixed setting meeting ε against tolerance mode's choice) and a PNG of error
//! against time with the Pareto front per N. Value: the worst ratio of tolerance mode's time (after
//! the choice has settled) to that of the best fixed setting meeting ε; goal ≤ 1.5, and every
//! tolerance-mode result must meet ε. The sweep finds the best fixed setting; the ratio's two
//! times are then taken afresh, alternately (one evaluation of the best fixed setting, one settled
//! tolerance-mode call, 15 times at N = 1e4 and once beyond; medians), since the least of many
//! noisy sweep timings is biased low. At N = 1e4 every sweep time is a median of 5 (five
//! evaluations per fixed setting; tolerance mode's calls 3 to 7), since single timings there
//! scatter by up to 2×. The table
//! keeps the sweep's time of the best setting and tolerance mode's own settled median as well.

use std::fmt::Write as _;

use serde_json::{Value, json};
use vortex_fmm::testing::{Distribution, Strengths, cloud_with, median};
use vortex_fmm::{Field, Fmm, FmmParams, Gaussian, Output, Sources, Targets};

use crate::common::{Check, out_dir, run_python, worst, write_atomic};

/// One (N, distribution, σ/h) group and what to run on it.
struct Group {
    n: usize,
    dist: Distribution,
    sigma_over_h: f64,
    settings: Vec<(usize, f64, usize)>,
    eps: Vec<f64>,
    calls: usize,
    /// Timings per setting whose median is reported (fixed settings: repeated evaluations;
    /// tolerance mode: that many settled calls after `calls`). At N = 1e4 an evaluation takes
    /// 0.02–0.6 s and single timings scatter by up to 2× on this machine, so the best of 45
    /// single timings would be a lucky one.
    repeats: usize,
    /// Alternating pairs (best fixed setting, settled tolerance-mode call) whose medians give the
    /// ratio. At N = 1e4, 5 pairs left the ratio of two 0.02–0.1 s medians at the mercy of this
    /// machine's bursts: rows moved between 1.1 and 1.8 from one full run to the next.
    paired: usize,
}

/// Targets at which every run's error is measured: all of them up to N = 1e5 (the reference
/// costs N² pair evaluations once per group, ≤ 40 s), 500 random ones beyond. A sample misses the
/// heavy tails of the per-target error (a few targets carrying most of the norm, see
/// fmm/src/tolerance.rs), which would make both the best fixed setting and tolerance mode's
/// achieved error look better than they are.
fn check_size(quick: bool, n: usize) -> usize {
    match (quick, n) {
        (true, _) => 200,
        (false, n) if n <= 100_000 => n,
        _ => 500,
    }
}

fn grid(orders: &[usize], thetas: &[f64], leaf: impl Fn(usize) -> usize) -> Vec<(usize, f64, usize)> {
    orders
        .iter()
        .flat_map(|&p| thetas.iter().map(move |&t| (p, t)))
        .map(|(p, t)| (p, t, leaf(p)))
        .collect()
}

fn plan(quick: bool, n_max: Option<usize>) -> Vec<Group> {
    let dists = [Distribution::Uniform, Distribution::Helix, Distribution::Sheet];
    let mut groups = Vec::new();
    if quick {
        for dist in [Distribution::Uniform, Distribution::Helix] {
            groups.push(Group {
                n: 2000,
                dist,
                sigma_over_h: 1.0,
                settings: grid(&[4, 8, 12], &[0.4, 0.6], |_| 64),
                eps: vec![1e-3, 1e-6],
                calls: 2,
                repeats: 1,
                paired: 1,
            });
        }
        return groups;
    }
    for dist in dists {
        for s in [0.5, 1.0, 4.0] {
            groups.push(Group {
                n: 10_000,
                dist,
                sigma_over_h: s,
                settings: grid(&[2, 4, 6, 8, 10, 12, 14, 16, 18], &[0.3, 0.4, 0.5, 0.6, 0.7], |p| {
                    if p <= 6 { 64 } else { 128 }
                }),
                eps: vec![1e-3, 1e-6, 1e-9],
                calls: 3,
                repeats: 5,
                paired: 15,
            });
        }
    }
    let mid = dists.iter().flat_map(|&d| [0.5, 1.0, 4.0].map(|s| (d, s)));
    for (dist, s) in mid {
        groups.push(Group {
            n: 100_000,
            dist,
            sigma_over_h: s,
            settings: grid(&[4, 6, 8, 10, 12, 14, 16], &[0.5, 0.6, 0.7], |p| {
                if p <= 6 { 128 } else { 256 }
            }),
            eps: vec![1e-3, 1e-6, 1e-9],
            calls: 3,
            repeats: 1,
            paired: 1,
        });
    }
    for dist in [Distribution::Uniform, Distribution::Helix] {
        groups.push(Group {
            n: 1_000_000,
            dist,
            sigma_over_h: 1.0,
            settings: vec![
                (6, 0.5, 128),
                (8, 0.7, 256),
                (10, 0.6, 256),
                (14, 0.5, 256),
                (16, 0.6, 256),
            ],
            eps: vec![1e-3, 1e-6],
            calls: 2,
            repeats: 1,
            paired: 1,
        });
    }
    groups.retain(|g| n_max.is_none_or(|m| g.n <= m));
    groups
}

/// One measured run.
struct Row {
    n: usize,
    dist: &'static str,
    sigma_over_h: f64,
    mode: &'static str,
    eps: Option<f64>,
    order: usize,
    theta: f64,
    leaf: usize,
    t_s: f64,
    err: (f64, Option<f64>),
    est: Option<f64>,
    first_t_s: Option<f64>,
    /// Tolerance mode: evaluations in the last call (a try that missed ε is repeated).
    tries: Option<usize>,
}

impl Row {
    fn csv(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{:.6},{:.4e},{:.4e},{},{},{}\n",
            self.n,
            self.dist,
            self.sigma_over_h,
            self.mode,
            self.eps.map_or(String::new(), |e| format!("{e:e}")),
            self.order,
            self.theta,
            self.leaf,
            self.t_s,
            self.err.0,
            self.err.1.unwrap_or(f64::NAN),
            self.est.map_or(String::new(), |e| format!("{e:.4e}")),
            self.first_t_s.map_or(String::new(), |t| format!("{t:.6}")),
            self.tries.map_or(String::new(), |t| t.to_string()),
        )
    }
}

const CSV_HEADER: &str =
    "n,dist,sigma_over_h,mode,eps,order,theta,leaf,t_s,err_u,err_gradu,est_err,first_call_t_s,tries\n";

pub fn run(quick: bool, n_max: Option<usize>) -> Result<Value, String> {
    let dir = out_dir("fmm-tradeoff")?;
    let csv_path = dir.join("tradeoff.csv");
    let mut csv = CSV_HEADER.to_string();
    let mut table = String::from(
        "| N | dist | σ/h | ε | best fixed (p, θ, leaf) | its time in the sweep (s) | its error | tolerance mode (p, θ, leaf) | \
         time (s) | paired: best fixed / tolerance mode (s) | tries | first call (s) | achieved | ratio |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut worst_ratio: f64 = 0.0;
    let mut worst_err_over_eps: f64 = 0.0;
    let mut comparisons = Vec::new();
    for g in plan(quick, n_max) {
        eprintln!("fmm-tradeoff: N = {} {} σ/h = {}", g.n, g.dist.name(), g.sigma_over_h);
        let c = cloud_with(g.dist, g.n, 1, Strengths::Smooth);
        let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
        let sigma = g.sigma_over_h * c.h();
        let kernel = Gaussian::new(sigma).map_err(|e| e.to_string())?;
        let check = Check::new(&kernel, &sources, &c.positions, check_size(quick, g.n), 99)?;
        let mut rows = Vec::new();
        let mut fmm = Fmm::new(kernel, FmmParams::default()).map_err(|e| e.to_string())?;
        let mut field = Field::default();
        let mut scratch = Field::default();
        for &(order, theta, leaf) in &g.settings {
            fmm.set_params(FmmParams {
                order,
                theta,
                leaf_size: leaf,
                ..FmmParams::default()
            })
            .map_err(|e| e.to_string())?;
            let mut times = Vec::new();
            for _ in 0..g.repeats.max(1) {
                let stats = fmm
                    .evaluate_into(&sources, Targets::Sources, Output::VelocityGradient, &mut field)
                    .map_err(|e| e.to_string())?;
                times.push(stats.t_total_s);
            }
            rows.push(Row {
                n: g.n,
                dist: g.dist.name(),
                sigma_over_h: g.sigma_over_h,
                mode: "fixed",
                eps: None,
                order,
                theta,
                leaf,
                t_s: median(&times),
                err: check.errors(&field),
                est: None,
                first_t_s: None,
                tries: None,
            });
        }
        for &eps in &g.eps {
            let mut tuned = Fmm::with_tolerance(Gaussian::new(sigma).map_err(|e| e.to_string())?, eps)
                .map_err(|e| e.to_string())?;
            let mut first = None;
            let mut last = None;
            let mut settled_times = Vec::new();
            for call in 0..g.calls + g.repeats.max(1) - 1 {
                let stats = tuned
                    .evaluate_into(&sources, Targets::Sources, Output::VelocityGradient, &mut field)
                    .map_err(|e| e.to_string())?;
                first.get_or_insert(stats.t_total_s);
                if call + 1 >= g.calls {
                    settled_times.push(stats.t_total_s);
                }
                last = Some(stats);
            }
            let mut stats = last.ok_or("no tolerance-mode call")?;
            stats.t_total_s = median(&settled_times);
            let err = check.errors(&field);
            worst_err_over_eps = worst_err_over_eps.max(worst(err) / eps);
            let best = rows
                .iter()
                .filter(|r| r.mode == "fixed" && worst(r.err) <= eps)
                .min_by(|a, b| a.t_s.total_cmp(&b.t_s));
            // The sweep's best time is the least of some 45 noisy medians, so it is biased low
            // (at N = 1e4, where single timings scatter by ±30 %, by up to 1.5×), and it was taken
            // minutes before tolerance mode ran. The ratio compares fresh timings instead: the best
            // fixed setting and tolerance mode's settled calls, alternately, `paired` of each.
            let paired = match best {
                Some(b) => {
                    let setting = (b.order, b.theta, b.leaf);
                    let mut fixed_times = Vec::new();
                    let mut tol_times = Vec::new();
                    for _ in 0..g.paired.max(1) {
                        fmm.set_params(FmmParams {
                            order: setting.0,
                            theta: setting.1,
                            leaf_size: setting.2,
                            ..FmmParams::default()
                        })
                        .map_err(|e| e.to_string())?;
                        let f = fmm
                            .evaluate_into(&sources, Targets::Sources, Output::VelocityGradient, &mut scratch)
                            .map_err(|e| e.to_string())?;
                        fixed_times.push(f.t_total_s);
                        let t = tuned
                            .evaluate_into(&sources, Targets::Sources, Output::VelocityGradient, &mut scratch)
                            .map_err(|e| e.to_string())?;
                        tol_times.push(t.t_total_s);
                    }
                    Some((median(&fixed_times), median(&tol_times)))
                }
                None => None,
            };
            let ratio = paired.map(|(fixed, tol)| tol / fixed);
            if let Some(r) = ratio {
                worst_ratio = worst_ratio.max(r);
            }
            let fmt_best = best.map_or(("none meets ε".to_string(), "-".into(), "-".into()), |b| {
                (
                    format!("{}, {}, {}", b.order, b.theta, b.leaf),
                    format!("{:.3}", b.t_s),
                    format!("{:.1e}", worst(b.err)),
                )
            });
            let fmt_paired = paired.map_or("-".to_string(), |(f, t)| format!("{f:.3} / {t:.3}"));
            let p = stats.params;
            writeln!(
                table,
                "| {:.0e} | {} | {} | {eps:.0e} | {} | {} | {} | {}, {}, {} | {:.3} | {} | {} | {:.3} | {:.1e} | {} |",
                g.n as f64,
                g.dist.name(),
                g.sigma_over_h,
                fmt_best.0,
                fmt_best.1,
                fmt_best.2,
                p.order,
                p.theta,
                p.leaf_size,
                stats.t_total_s,
                fmt_paired,
                stats.estimate.map_or(0, |e| e.tries),
                first.unwrap_or(f64::NAN),
                worst(err),
                ratio.map_or("-".into(), |r| format!("{r:.2}")),
            )
            .map_err(|e| e.to_string())?;
            comparisons.push(json!({
                "n": g.n, "dist": g.dist.name(), "sigma_over_h": g.sigma_over_h, "eps": eps,
                "tol_order": p.order, "tol_theta": p.theta, "tol_leaf": p.leaf_size,
                "tol_t_s": stats.t_total_s, "tol_first_call_t_s": first, "tol_err": worst(err),
                "tol_est": stats.estimate.map(|e| e.max()),
                "tol_tries": stats.estimate.map(|e| e.tries),
                "best_fixed_t_s": best.map(|b| b.t_s),
                "paired_best_fixed_t_s": paired.map(|p| p.0), "paired_tol_t_s": paired.map(|p| p.1),
                "ratio": ratio,
            }));
            rows.push(Row {
                n: g.n,
                dist: g.dist.name(),
                sigma_over_h: g.sigma_over_h,
                mode: "tolerance",
                eps: Some(eps),
                order: p.order,
                theta: p.theta,
                leaf: p.leaf_size,
                t_s: stats.t_total_s,
                err,
                est: stats.estimate.map(|e| e.max()),
                first_t_s: first,
                tries: stats.estimate.map(|e| e.tries),
            });
        }
        for r in &rows {
            csv.push_str(&r.csv());
        }
        // Rewritten after every group, so a long sweep leaves its finished part behind.
        write_atomic(&csv_path, csv.as_bytes())?;
        write_atomic(&dir.join("table.md"), table.as_bytes())?;
    }
    let png = dir.join("tradeoff.png");
    let plot = run_python(
        "validation/plot_tradeoff.py",
        &[csv_path.display().to_string(), png.display().to_string()],
    );
    if let Err(e) = &plot {
        eprintln!("warning: no plot: {e}");
    }
    let goal = 1.5;
    Ok(json!({
        "case": "fmm-tradeoff",
        "reference": "direct sum of the same Gaussian kernel on a random sample of targets; best fixed setting of the sweep",
        "value": worst_ratio,
        "rel_err": worst_err_over_eps,
        "goal": goal,
        "pass": worst_ratio <= goal && worst_err_over_eps <= 1.0,
        "quick": quick,
        "csv": csv_path.display().to_string(),
        "table": dir.join("table.md").display().to_string(),
        "png": plot.ok().map(|_| png.display().to_string()),
        "threads": rayon::current_num_threads(),
        "comparisons": comparisons,
    }))
}

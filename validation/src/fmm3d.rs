//! `fmm3d`: vortex-fmm side by side with FMM3D (fmm3dpy, the Flatiron Institute's FMM) on the same
//! points and strengths.
//!
//! FMM3D has no mollifier, so the comparison uses our singular kernel: FMM3D's Laplace FMM with three
//! densities and Hessians gives ψ, ∇ψ → u and the Hessian → ∇u (validation/fmm3d/run_fmm3d.py). Both
//! codes' errors are measured against the same direct sum on the same sampled targets. For each
//! FMM3D ε, our cheapest setting of a small grid whose achieved error (max of u, ∇u) is at most
//! FMM3D's achieved error is its match; we report both times, their ratio, our 1-thread time at that
//! setting (FMM3D's PyPI wheel runs on one thread), and our Gaussian-kernel time (σ = h)
//! at the same setting. Value: the largest time ratio (ours / FMM3D's) at the largest N; goal < 1.

use serde_json::{Value, json};
use vortex_fmm::testing::{Distribution, Strengths, cloud_with};
use vortex_fmm::{Field, Fmm, FmmParams, Gaussian, Kernel, Output, Singular, Sources, Targets};

use crate::common::{Check, out_dir, run_python, worst, write_npy_f64, write_npy_i64};

/// Our settings tried for the match (p, θ, leaf).
fn settings(n: usize) -> Vec<(usize, f64, usize)> {
    if n >= 1_000_000 {
        vec![
            (6, 0.5, 64),
            (8, 0.5, 128),
            (10, 0.5, 128),
            (12, 0.5, 256),
            (14, 0.5, 256),
        ]
    } else {
        vec![
            (4, 0.5, 64),
            (6, 0.5, 64),
            (8, 0.5, 128),
            (10, 0.5, 128),
            (12, 0.5, 256),
            (14, 0.5, 256),
            (16, 0.5, 256),
            (18, 0.4, 256),
        ]
    }
}

fn time_setting<K: Kernel>(
    kernel: K,
    sources: &Sources<'_>,
    (order, theta, leaf): (usize, f64, usize),
    check: &Check,
) -> Result<(f64, (f64, Option<f64>)), String> {
    let params = FmmParams {
        order,
        theta,
        leaf_size: leaf,
        ..FmmParams::default()
    };
    let mut fmm = Fmm::new(kernel, params).map_err(|e| e.to_string())?;
    let mut field = Field::default();
    let stats = fmm
        .evaluate_into(sources, Targets::Sources, Output::VelocityGradient, &mut field)
        .map_err(|e| e.to_string())?;
    Ok((stats.t_total_s, check.errors(&field)))
}

pub fn run(quick: bool, n_max: Option<usize>) -> Result<Value, String> {
    let sizes: Vec<usize> = if quick { vec![5000] } else { vec![100_000, 1_000_000] };
    let sizes: Vec<usize> = sizes.into_iter().filter(|&n| n_max.is_none_or(|m| n <= m)).collect();
    let mut results = Vec::new();
    let mut value = 0.0f64;
    for &n in &sizes {
        eprintln!("fmm3d: N = {n}");
        let c = cloud_with(Distribution::Uniform, n, 1, Strengths::Smooth);
        let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
        let check = Check::new(&Singular, &sources, &c.positions, 1000, 77)?;
        let dir = out_dir("fmm3d")?.join(format!("n{n}"));
        std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
        let flat = |v: &[vortex_fmm::Vec3]| v.iter().flat_map(|x| [x.x, x.y, x.z]).collect::<Vec<_>>();
        write_npy_f64(&dir.join("positions.npy"), &[n, 3], flat(&c.positions).into_iter())?;
        write_npy_f64(&dir.join("alpha.npy"), &[n, 3], flat(&c.alpha).into_iter())?;
        let idx: Vec<i64> = check.index.iter().map(|&i| i as i64).collect();
        write_npy_i64(&dir.join("check_index.npy"), &idx)?;
        let m = idx.len();
        write_npy_f64(&dir.join("ref_u.npy"), &[m, 3], flat(&check.exact.velocity).into_iter())?;
        let grads = check.exact.gradient.iter().flat_map(|g| {
            let g = *g;
            (0..3).flat_map(move |i| (0..3).map(move |j| g[(i, j)]))
        });
        write_npy_f64(&dir.join("ref_gradu.npy"), &[m, 3, 3], grads)?;
        let eps_list = if n <= 100_000 { "1e-3,1e-6,1e-9" } else { "1e-3,1e-6" };
        let report = dir.join("fmm3d.json");
        let out = run_python(
            "validation/fmm3d/run_fmm3d.py",
            &[
                "--input".into(),
                dir.display().to_string(),
                "--eps".into(),
                eps_list.into(),
                "--out".into(),
                report.display().to_string(),
            ],
        )?;
        let theirs: Value = serde_json::from_str(&out).map_err(|e| format!("bad FMM3D report: {e}"))?;
        let mut ours = Vec::new();
        for s in settings(n) {
            let (t, err) = time_setting(Singular, &sources, s, &check)?;
            eprintln!(
                "  ours p {} θ {} leaf {}: {t:.3} s, err {:.2e}",
                s.0,
                s.1,
                s.2,
                worst(err)
            );
            ours.push((s, t, err));
        }
        let mut matches = Vec::new();
        for r in theirs["runs"].as_array().ok_or("FMM3D report without runs")? {
            let their_err = r["err_u_rel_l2"]
                .as_f64()
                .unwrap_or(f64::NAN)
                .max(r["err_gradu_rel_l2"].as_f64().unwrap_or(0.0));
            let their_t = r["t_s"].as_f64().unwrap_or(f64::NAN);
            let best = ours
                .iter()
                .filter(|(_, _, e)| worst(*e) <= their_err)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let entry = match best {
                Some(&(s, t, e)) => {
                    // FMM3D's PyPI wheel runs on one thread, so ours on one thread is the
                    // per-core comparison (at N = 1e6 too: ≈ 2 min more in all).
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(1)
                        .build()
                        .map_err(|e| e.to_string())?;
                    let one_thread = Some(pool.install(|| time_setting(Singular, &sources, s, &check))?.0);
                    let gaussian = Gaussian::new(c.h()).map_err(|e| e.to_string())?;
                    // The Gaussian field differs from the singular one (its ∇u most of all), so its
                    // error is measured against its own direct sum on the same targets.
                    let gaussian_check = Check::new(&gaussian, &sources, &c.positions, 1000, 77)?;
                    let gauss = time_setting(gaussian, &sources, s, &gaussian_check)?;
                    let ratio = t / their_t;
                    if n == *sizes.last().unwrap_or(&n) {
                        value = value.max(ratio);
                    }
                    json!({
                        "fmm3d_eps": r["eps"], "fmm3d_t_s": their_t, "fmm3d_err": their_err,
                        "ours_order": s.0, "ours_theta": s.1, "ours_leaf": s.2,
                        "ours_t_s": t, "ours_err_u": e.0, "ours_err_gradu": e.1, "ratio": ratio,
                        "ours_1thread_t_s": one_thread, "ratio_1thread": one_thread.map(|t1| t1 / their_t),
                        "ours_gaussian_t_s": gauss.0, "ours_gaussian_err": worst(gauss.1),
                    })
                }
                None => {
                    value = f64::INFINITY;
                    json!({"fmm3d_eps": r["eps"], "fmm3d_t_s": their_t, "fmm3d_err": their_err, "ours": "no setting of the grid reaches this error"})
                }
            };
            matches.push(entry);
        }
        results.push(json!({
            "n": n,
            "fmm3d": theirs,
            "ours": ours.iter().map(|(s, t, e)| json!({"order": s.0, "theta": s.1, "leaf": s.2, "t_s": t, "err_u": e.0, "err_gradu": e.1})).collect::<Vec<_>>(),
            "matched": matches,
        }));
    }
    Ok(json!({
        "case": "fmm3d",
        "reference": "FMM3D lfmm3d (fmm3dpy from PyPI, 1 thread) on the same points; errors against one direct sum",
        "value": value,
        "rel_err": Value::Null,
        "goal": 1.0,
        "pass": value < 1.0,
        "quick": quick,
        "threads": rayon::current_num_threads(),
        "sizes": results,
    }))
}

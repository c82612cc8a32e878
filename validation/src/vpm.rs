//! Validation cases of the vortex particle method (DESIGN §6–7):
//!
//! * `ring-speed`: a Gaussian vortex ring (Γ = 1, R = 1) run with RK3; the impulse centroid's mean
//!   speed against Saffman's U = Γ/(4πR)[ln(8R/σ) − 0.904539] at σ/R = 0.05 (goal 1.5 %), 0.1, 0.2;
//! * `blob-diffusion`: a Gaussian blob under PSE; its variance growth against 2νt (goal 1 %) and Σα;
//! * `vpm-step`: the time of one RK3 step with stretching and PSE at N ≈ 1e5, FMM at 1e-6
//!   (goal ≤ 2.5 s on 2 cores), split into FMM, pair sums and the rest.

use std::time::Instant;

use propwake::vpm::diagnostics::{Diagnostics, ring_centroid};
use propwake::vpm::scenes::{Ring, gaussian_blob};
use propwake::vpm::viscous::pse;
use propwake::vpm::{Particles, Physics, Rhs, Scheme, Stepper};
use serde_json::{Value, json};
use vortex_fmm::{Accuracy, Images, Par, Vec3};

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// One ring run: σ_eff/R, particles of σ = overlap·h; returns its JSON row.
fn ring_run(sigma_eff: f64, h: f64, overlap: f64, dt: f64, steps: usize) -> Result<Value, String> {
    let sigma = overlap * h;
    let ring = Ring::with_effective_core(1.0, 1.0, sigma_eff, sigma, h);
    let mut p = Particles::new(sigma).map_err(err)?;
    ring.add_to(&mut p).map_err(err)?;
    let mut rhs = Rhs::new(sigma, Physics::default(), Accuracy::Tolerance(1e-6), Images::none()).map_err(err)?;
    let mut stepper = Stepper::new(Scheme::Rk3);
    let d0 = Diagnostics::of(&p, 0.0);
    let z0 = ring_centroid(&p, Vec3::z(), Vec3::zeros(), None).axial;
    let start = Instant::now();
    let mut max_courant: f64 = 0.0;
    for _ in 0..steps {
        let report = stepper.step(&mut p, dt, &mut rhs, None).map_err(err)?;
        max_courant = max_courant.max(report.courant.unwrap_or(0.0));
    }
    let end = ring_centroid(&p, Vec3::z(), Vec3::zeros(), None);
    let speed = (end.axial - z0) / stepper.t;
    let d = Diagnostics::of(&p, stepper.t);
    let expected = ring.saffman_speed();
    Ok(json!({
        "sigma_over_r": sigma_eff, "core_sigma_c": ring.core, "particle_sigma": sigma, "h": h,
        "overlap_sigma_over_h": overlap, "n": p.len(), "dt": dt, "steps": steps, "t_end": stepper.t,
        "max_dt_grad_u": max_courant, "speed": speed, "saffman": expected, "rel_err": speed / expected - 1.0,
        "radius_end": end.radius,
        "impulse_drift": (d.linear_impulse - d0.linear_impulse).norm() / d0.linear_impulse.norm(),
        "t_run_s": start.elapsed().as_secs_f64(),
    }))
}

/// `ring-speed`.
pub fn ring_speed(quick: bool) -> Result<Value, String> {
    // (σ_eff/R, h): σ = 1.2 h, the core sampled out to 3σ_c; dt keeps Δt·max|∇u| ≈ 0.5.
    let cases: &[(f64, f64, f64, usize)] = if quick {
        &[(0.1, 0.05, 0.04, 3)]
    } else {
        &[(0.05, 0.025, 0.01, 20), (0.1, 0.05, 0.04, 20), (0.2, 0.1, 0.16, 20)]
    };
    let mut rows = Vec::new();
    for &(s, h, dt, steps) in cases {
        eprintln!("ring-speed: σ/R = {s}, h = {h}");
        rows.push(ring_run(s, h, 1.2, dt, steps)?);
    }
    let main = &rows[0];
    let rel = main["rel_err"].as_f64().unwrap_or(f64::NAN);
    let goal = if quick { 0.05 } else { 0.015 };
    Ok(json!({
        "case": "ring-speed",
        "reference": "Saffman (1970): U = Γ/(4πR)[ln(8R/σ) − 0.904539], σ the Gaussian core's standard deviation",
        "value": main["speed"], "rel_err": rel, "goal": goal, "pass": rel.abs() <= goal, "quick": quick,
        "runs": rows,
    }))
}

/// `blob-diffusion`.
pub fn blob_diffusion(quick: bool) -> Result<Value, String> {
    let (h, s0, nu) = (0.1, 0.2, 0.005);
    let extent = if quick { 6.0 } else { 8.0 };
    let mut p = Particles::new(1.5 * h).map_err(err)?;
    let centre = Vec3::new(0.3, -0.2, 0.1);
    gaussian_blob(&mut p, centre, s0, Vec3::z(), h, extent);
    let variance = |p: &Particles| -> f64 {
        let total: f64 = p.alpha.iter().map(|a| a.z).sum();
        p.x.iter()
            .zip(&p.alpha)
            .map(|(x, a)| (x - centre).norm_squared() * a.z)
            .sum::<f64>()
            / (3.0 * total)
    };
    let peak = |p: &Particles| p.alpha.iter().map(|a| a.z).fold(f64::MIN, f64::max);
    let (v0, peak0) = (variance(&p), peak(&p));
    let total0: Vec3 = p.alpha.iter().sum();
    let (dt, steps) = (0.1, 20);
    let start = Instant::now();
    // RK2 (Heun) on dα/dt = PSE(α): second order in time for the peak.
    for _ in 0..steps {
        let k1 = pse(&p, nu, 5.0, &Images::none(), Par::Rayon).map_err(err)?;
        let mut q = p.clone();
        for (a, r) in q.alpha.iter_mut().zip(&k1) {
            *a += r * dt;
        }
        let k2 = pse(&q, nu, 5.0, &Images::none(), Par::Rayon).map_err(err)?;
        for ((a, r1), r2) in p.alpha.iter_mut().zip(&k1).zip(&k2) {
            *a += (r1 + r2) * (0.5 * dt);
        }
    }
    let t = dt * steps as f64;
    let growth = variance(&p) - v0;
    let rel = growth / (2.0 * nu * t) - 1.0;
    let total: Vec3 = p.alpha.iter().sum();
    // The peak of ω falls as (s0² / (s0² + 2νt))^{3/2}; the discrete peak also carries the
    // lattice's quadrature of the Gaussian, so its ratio is reported, not graded.
    let peak_expected = (s0 * s0 / (s0 * s0 + 2.0 * nu * t)).powf(1.5);
    let goal = 0.01;
    Ok(json!({
        "case": "blob-diffusion",
        "reference": "heat equation: the variance of a Gaussian blob grows by 2νt; Σα conserved",
        "value": growth, "rel_err": rel, "goal": goal, "pass": rel.abs() <= goal, "quick": quick,
        "n": p.len(), "h": h, "sigma": 1.5 * h, "s0": s0, "nu": nu, "t": t, "dt": dt, "scheme": "Heun (RK2)",
        "lattice_extent_s": extent, "pse_cutoff_sigma": 5.0,
        "total_alpha_rel_change": (total - total0).norm() / total0.norm(),
        "peak_ratio": peak(&p) / peak0, "peak_ratio_expected": peak_expected,
        "t_run_s": start.elapsed().as_secs_f64(),
    }))
}

/// `vpm-step`.
pub fn step_time(quick: bool) -> Result<Value, String> {
    // A σ/R = 0.05 ring at h = 0.0158 (≈ 1e5 particles; --quick: h = 0.025, 1.7e4).
    let h = if quick { 0.025 } else { 0.0158 };
    let sigma = 1.2 * h;
    let ring = Ring::with_effective_core(1.0, 1.0, 0.05, sigma, h);
    let mut p = Particles::new(sigma).map_err(err)?;
    ring.add_to(&mut p).map_err(err)?;
    let physics = Physics {
        viscosity: 1e-4,
        ..Physics::default()
    };
    let mut rhs = Rhs::new(sigma, physics, Accuracy::Tolerance(1e-6), Images::none()).map_err(err)?;
    let mut stepper = Stepper::new(Scheme::Rk3);
    let dt = 0.005;
    let mut steps = Vec::new();
    for k in 0..3 {
        let before = rhs.timing;
        let start = Instant::now();
        stepper.step(&mut p, dt, &mut rhs, None).map_err(err)?;
        let total = start.elapsed().as_secs_f64();
        let t = rhs.timing;
        let stats = rhs.last_stats().copied().unwrap_or_default();
        steps.push(json!({
            "step": k, "t_step_s": total, "fmm_s": t.fmm_s - before.fmm_s, "pairs_s": t.pairs_s - before.pairs_s,
            "rhs_other_s": t.other_s - before.other_s,
            "integrator_s": total - (t.fmm_s - before.fmm_s) - (t.pairs_s - before.pairs_s) - (t.other_s - before.other_s),
            "fmm_order": stats.params.order, "fmm_theta": stats.params.theta, "fmm_leaf": stats.params.leaf_size,
            "est_err_u": stats.estimate.map(|e| e.err_u), "est_err_gradu": stats.estimate.and_then(|e| e.err_gradu),
            "est_n_check": stats.estimate.map(|e| e.n_check), "est_tries": stats.estimate.map(|e| e.tries),
            "fmm_n_m2l": stats.n_m2l, "fmm_n_p2p_pairs": stats.n_p2p_pairs,
        }));
        eprintln!("vpm-step: step {k}: {total:.2} s");
    }
    // The first step calibrates tolerance mode; the steady cost is the median of the later ones.
    let mut later: Vec<f64> = steps[1..]
        .iter()
        .map(|s| s["t_step_s"].as_f64().unwrap_or(f64::NAN))
        .collect();
    later.sort_by(f64::total_cmp);
    let value = later[later.len() / 2];
    let goal = 2.5;
    Ok(json!({
        "case": "vpm-step",
        "reference": "issue goal: one RK3 step with stretching and PSE at N = 1e5, FMM at 1e-6, ≤ 2.5 s on 2 cores",
        "value": value, "rel_err": value / goal - 1.0, "goal": goal, "pass": value <= goal, "quick": quick,
        "n": p.len(), "h": h, "sigma": sigma, "nu": 1e-4, "pse_cutoff_sigma": 5.0, "threads": rayon::current_num_threads(),
        "steps": steps,
    }))
}

//! Validation cases of the vortex particle method (DESIGN §6–7):
//!
//! * `ring-speed`: a Gaussian vortex ring (Γ = 1, R = 1) run with RK3; the impulse centroid's mean
//!   speed against Saffman's U = Γ/(4πR)[ln(8R/σ) − 0.904539] at σ/R = 0.05 (goal 1.5 %), 0.1, 0.2;
//! * `blob-diffusion`: a Gaussian blob under PSE; its variance growth against 2νt (goal 1 %) and Σα;
//! * `vpm-step`: the time of one RK3 step with stretching and PSE at N ≈ 1e5, FMM at 1e-6
//!   (goal ≤ 2.5 s on 2 cores), split into FMM, pair sums and the rest, and the time of one M4′
//!   redistribution of the stepped ring.

use std::time::Instant;

use propwake::vpm::diagnostics::{Diagnostics, ring_centroid};
use propwake::vpm::scenes::{Ring, gaussian_blob};
use propwake::vpm::viscous::pse;
use propwake::vpm::{Lattice, Particles, Physics, Rhs, Scheme, Stepper};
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
    let later: Vec<f64> = steps[1..]
        .iter()
        .map(|s| s["t_step_s"].as_f64().unwrap_or(f64::NAN))
        .collect();
    let value = vortex_fmm::testing::median(&later);
    // Redistribution is not part of a step (a run redistributes every few steps): one M4′
    // redistribution of the stepped ring onto the lattice of spacing h, timed alone.
    let n_before = p.len();
    let lattice = Lattice::new(h, Vec3::zeros()).map_err(err)?;
    let start = Instant::now();
    let remesh = lattice.remesh(&mut p, 1e-5, |_| true);
    let remesh_s = start.elapsed().as_secs_f64();
    eprintln!("vpm-step: redistribution of {n_before} particles: {remesh_s:.3} s");
    let goal = 2.5;
    Ok(json!({
        "case": "vpm-step",
        "reference": "issue goal: one RK3 step with stretching and PSE at N = 1e5, FMM at 1e-6, ≤ 2.5 s on 2 cores",
        "value": value, "rel_err": value / goal - 1.0, "goal": goal, "pass": value <= goal, "quick": quick,
        "n": n_before, "h": h, "sigma": sigma, "nu": 1e-4, "pse_cutoff_sigma": 5.0, "threads": rayon::current_num_threads(),
        "steps": steps,
        "remesh": {"t_s": remesh_s, "n_before": n_before, "created": remesh.created, "dropped": remesh.dropped,
                   "dropped_fraction": remesh.dropped_fraction, "threshold": 1e-5},
    }))
}

/// Complete elliptic integrals K(m), E(m) of parameter m = k² < 1, by the arithmetic–geometric
/// mean (Abramowitz & Stegun 17.6): K = π/(2 AGM(1, √(1−m))), E = K (1 − Σ 2^(n−1) c_n²).
fn elliptic_ke(m: f64) -> (f64, f64) {
    let (mut a, mut b) = (1.0, (1.0 - m).sqrt());
    let mut sum = 0.5 * m; // 2^(-1) c_0² with c_0² = m
    let mut pow = 0.5;
    for _ in 0..40 {
        let c = 0.5 * (a - b);
        let (an, bn) = (0.5 * (a + b), (a * b).sqrt());
        pow *= 2.0;
        sum += pow * c * c;
        a = an;
        b = bn;
        if c.abs() < 1e-17 * a {
            break;
        }
    }
    let k = std::f64::consts::PI / (2.0 * a);
    (k, k * (1.0 - sum))
}

/// Axial and radial velocity at (r, z) of a circular filament of radius `big_r` at z = 0 with
/// circulation Γ (Lamb 1932 §161; in terms of K, E with m = 4rR/((r+R)² + z²)).
fn filament_velocity(gamma: f64, big_r: f64, r: f64, z: f64) -> (f64, f64) {
    let a2 = (r + big_r).powi(2) + z * z;
    let b2 = (big_r - r).powi(2) + z * z;
    let (k, e) = elliptic_ke(4.0 * r * big_r / a2);
    let c = gamma / (2.0 * std::f64::consts::PI * a2.sqrt());
    let uz = c * (k + (big_r * big_r - r * r - z * z) / b2 * e);
    let ur = c * z / r * (-k + (big_r * big_r + r * r + z * z) / b2 * e);
    (uz, ur)
}

/// The coaxial-ring model: thin rings (Z_i, R_i) moving with Saffman's self-induced speed (core
/// σ_i = σ₀ (R₀/R_i)^½ by volume conservation) plus the other rings' filament velocity; RK4.
fn coaxial_model(gamma: f64, sigma0: f64, r0: f64, z0: &[f64], dt: f64, steps: usize) -> Vec<Vec<(f64, f64)>> {
    let rate = |s: &[(f64, f64)]| -> Vec<(f64, f64)> {
        (0..s.len())
            .map(|i| {
                let (zi, ri) = s[i];
                let sigma = sigma0 * (r0 / ri).sqrt();
                let mut uz = gamma / (4.0 * std::f64::consts::PI * ri) * ((8.0 * ri / sigma).ln() - 0.904539);
                let mut ur = 0.0;
                for (j, &(zj, rj)) in s.iter().enumerate() {
                    if j != i {
                        let (a, b) = filament_velocity(gamma, rj, ri, zi - zj);
                        uz += a;
                        ur += b;
                    }
                }
                (uz, ur)
            })
            .collect()
    };
    let mut s: Vec<(f64, f64)> = z0.iter().map(|&z| (z, r0)).collect();
    let mut history = vec![s.clone()];
    let add = |s: &[(f64, f64)], k: &[(f64, f64)], h: f64| -> Vec<(f64, f64)> {
        s.iter().zip(k).map(|(a, b)| (a.0 + h * b.0, a.1 + h * b.1)).collect()
    };
    for _ in 0..steps {
        let k1 = rate(&s);
        let k2 = rate(&add(&s, &k1, 0.5 * dt));
        let k3 = rate(&add(&s, &k2, 0.5 * dt));
        let k4 = rate(&add(&s, &k3, dt));
        for i in 0..s.len() {
            s[i].0 += dt / 6.0 * (k1[i].0 + 2.0 * k2[i].0 + 2.0 * k3[i].0 + k4[i].0);
            s[i].1 += dt / 6.0 * (k1[i].1 + 2.0 * k2[i].1 + 2.0 * k3[i].1 + k4[i].1);
        }
        history.push(s.clone());
    }
    history
}

/// `leapfrog`: two coaxial rings (Γ = 1, R = 1, σ_eff/R = 0.1, 0.5 R apart) until the rear ring has
/// passed through the front one; the centroid and radius histories against [`coaxial_model`]: the
/// largest |Z − Z_model| and |R − R_model| (in units of R) and the passage time's relative error.
pub fn leapfrog(quick: bool) -> Result<Value, String> {
    let (h, dt) = if quick { (0.07, 0.05) } else { (0.05, 0.025) };
    let (sigma_eff, gap) = (0.1, 1.0);
    let sigma = 1.2 * h;
    let mut p = Particles::new(sigma).map_err(err)?;
    let mut sizes = Vec::new();
    for k in 0..2 {
        let mut ring = Ring::with_effective_core(1.0, 1.0, sigma_eff, sigma, h);
        ring.centre = Vec3::new(0.0, 0.0, gap * k as f64);
        let before = p.len();
        ring.add_to(&mut p).map_err(err)?;
        sizes.push(before..p.len());
    }
    let mut rhs = Rhs::new(sigma, Physics::default(), Accuracy::Tolerance(1e-5), Images::none()).map_err(err)?;
    let mut stepper = Stepper::new(Scheme::Rk3);
    let centroid = |p: &Particles, range: &std::ops::Range<usize>| {
        let mut q = Particles::new(p.sigma).expect("σ > 0");
        for i in range.clone() {
            q.push(p.x[i], p.alpha[i], p.volume[i]);
        }
        ring_centroid(&q, Vec3::z(), Vec3::zeros(), None)
    };
    let max_steps = if quick { 20 } else { 400 };
    let substeps = 10;
    let model = coaxial_model(
        1.0,
        sigma_eff,
        1.0,
        &[0.0, gap],
        dt / substeps as f64,
        max_steps * substeps,
    );
    let mut rows = Vec::new();
    let (mut err_z, mut err_r) = (0.0f64, 0.0f64);
    let mut passage = None;
    let start = Instant::now();
    for k in 0..=max_steps {
        if k > 0 {
            stepper.step(&mut p, dt, &mut rhs, None).map_err(err)?;
        }
        let c: Vec<_> = sizes.iter().map(|r| centroid(&p, r)).collect();
        let m = &model[k * substeps];
        // Errors in units of the initial radius R = 1.
        for i in 0..2 {
            err_r = err_r.max((c[i].radius - m[i].1).abs());
            err_z = err_z.max((c[i].axial - m[i].0).abs());
        }
        rows.push(
            json!({"t": stepper.t, "z": [c[0].axial, c[1].axial], "r": [c[0].radius, c[1].radius],
                         "model_z": [m[0].0, m[1].0], "model_r": [m[0].1, m[1].1]}),
        );
        // The first passage: the initially rear ring (0) is ahead of ring 1.
        if passage.is_none() && c[0].axial > c[1].axial {
            passage = Some(stepper.t);
            break;
        }
    }
    let model_passage = model
        .iter()
        .position(|s| s[0].0 > s[1].0)
        .map(|i| i as f64 * dt / substeps as f64);
    let rel_passage = match (passage, model_passage) {
        (Some(a), Some(b)) => a / b - 1.0,
        _ => f64::NAN,
    };
    let worst = rel_passage.abs().max(err_r).max(err_z);
    let goal = 0.05;
    Ok(json!({
        "case": "leapfrog",
        "reference": "coaxial thin-ring model: Saffman self-induced speed + Lamb's filament velocity of the other ring (RK4)",
        "value": passage, "model_passage_t": model_passage, "rel_err": worst, "goal": goal,
        "pass": worst <= goal, "quick": quick,
        "rel_err_passage_time": rel_passage, "max_radius_err_over_r": err_r, "max_axial_err_over_r": err_z,
        "n": p.len(), "h": h, "sigma": sigma, "sigma_eff": sigma_eff, "gap": gap, "dt": dt,
        "t_run_s": start.elapsed().as_secs_f64(), "history": rows,
    }))
}

/// `ring-viscous`: a Gaussian ring (Γ = 1, R = 1, σ₀/R = 0.1) with ν = 0.004, classic stretching
/// and PSE, RK3, M4′ redistribution every 5 steps (so that the particles follow the spreading core;
/// it keeps the impulse centroid Z exactly, a quadratic moment); its speed over windows of 5 steps
/// against Saffman's formula with the diffused core σ(t)² = σ₀² + 2νt, and its circulation
/// Γ = Σ α_θ/(2πr) against its start.
pub fn ring_viscous(quick: bool) -> Result<Value, String> {
    let (sigma0, nu) = (0.1, 0.004);
    let (h, dt, steps) = if quick { (0.07, 0.08, 10) } else { (0.05, 0.04, 50) };
    let sigma = 1.2 * h;
    let ring = Ring::with_effective_core(1.0, 1.0, sigma0, sigma, h);
    let mut p = Particles::new(sigma).map_err(err)?;
    ring.add_to(&mut p).map_err(err)?;
    let physics = Physics {
        viscosity: nu,
        ..Physics::default()
    };
    let mut rhs = Rhs::new(sigma, physics, Accuracy::Tolerance(1e-6), Images::none()).map_err(err)?;
    let mut stepper = Stepper::new(Scheme::Rk3);
    let circulation = |p: &Particles| -> f64 {
        p.x.iter()
            .zip(&p.alpha)
            .map(|(x, a)| {
                let r = x.x.hypot(x.y);
                let e_t = Vec3::new(-x.y / r, x.x / r, 0.0);
                a.dot(&e_t) / (std::f64::consts::TAU * r)
            })
            .sum()
    };
    let gamma0 = circulation(&p);
    let lattice = propwake::vpm::Lattice::new(h, Vec3::zeros()).map_err(err)?;
    let start = Instant::now();
    let mut z_prev = ring_centroid(&p, Vec3::z(), Vec3::zeros(), None).axial;
    let mut t_prev = 0.0;
    let mut rows = Vec::new();
    let mut worst: f64 = 0.0;
    for k in 1..=steps {
        stepper.step(&mut p, dt, &mut rhs, None).map_err(err)?;
        if k % 5 == 0 {
            let z = ring_centroid(&p, Vec3::z(), Vec3::zeros(), None).axial;
            let t_mid = 0.5 * (t_prev + stepper.t);
            let speed = (z - z_prev) / (stepper.t - t_prev);
            let s_t = (sigma0 * sigma0 + 2.0 * nu * t_mid).sqrt();
            let mut r_t = ring;
            r_t.core = (s_t * s_t - sigma * sigma).sqrt();
            let saffman = r_t.saffman_speed();
            let inviscid = ring.saffman_speed();
            worst = worst.max((speed / saffman - 1.0).abs());
            rows.push(
                json!({"t_mid": t_mid, "speed": speed, "saffman_viscous": saffman, "saffman_inviscid_sigma0": inviscid,
                             "sigma_t": s_t, "rel_err": speed / saffman - 1.0, "circulation": circulation(&p)}),
            );
            z_prev = z;
            t_prev = stepper.t;
            lattice.remesh(&mut p, 1e-5, |_| true);
        }
    }
    let gamma_drift = circulation(&p) / gamma0 - 1.0;
    let goal = 0.02;
    Ok(json!({
        "case": "ring-viscous",
        "reference": "Saffman (1970) with the viscously growing core σ(t)² = σ₀² + 2νt; circulation conserved",
        "value": rows.last().map(|r| r["speed"].clone()), "rel_err": worst, "goal": goal, "pass": worst <= goal,
        "quick": quick, "n_end": p.len(), "h": h, "sigma": sigma, "sigma0": sigma0, "nu": nu, "dt": dt, "steps": steps,
        "remesh_every": 5, "remesh_threshold": 1e-5,
        "circulation_start": gamma0, "circulation_rel_change": gamma_drift,
        "t_run_s": start.elapsed().as_secs_f64(), "windows": rows,
    }))
}

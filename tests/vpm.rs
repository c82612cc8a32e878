//! Physics and conservation tests of the vortex particle method (DESIGN §5.3, §7): a Gaussian
//! ring's speed against Saffman's formula, PSE diffusion against the heat equation, conservation
//! laws, redistribution moments, images against the full simulation, and the extremes.

use propwake::vpm::diagnostics::{BlowUpGuard, Diagnostics, ring_centroid};
use propwake::vpm::scenes::{Ring, gaussian_blob};
use propwake::vpm::viscous::pse;
use propwake::vpm::{Lattice, Particles, Physics, Rhs, Scheme, Stepper, Stretching, VpmError};
use vortex_fmm::{Accuracy, FmmParams, Images, Par, Vec3};

fn rel(a: Vec3, b: Vec3) -> f64 {
    (a - b).norm() / b.norm()
}

/// The ring of the issue: Γ = 1, R = 1, σ_eff/R = 0.05, built from particles of σ = 0.03 on
/// h = 0.025 (σ/h = 1.2) sampling a core of σ_c = 0.04 (17 319 particles).
fn ring_005() -> (Ring, Particles) {
    let ring = Ring::with_effective_core(1.0, 1.0, 0.05, 0.03, 0.025);
    let mut p = Particles::new(0.03).unwrap();
    ring.add_to(&mut p).unwrap();
    (ring, p)
}

/// Saffman's U = Γ/(4πR)[ln(8R/σ) − 0.904539] at σ/R = 0.05 is 0.33189. The ring's impulse
/// centroid moved at 0.33173 on average over 10 RK3 steps of dt = 0.01 (−0.05 %; measured, with the
/// FMM at 1e-6); the bound is 1.5 %. The linear impulse drifted 8e-7 relative in those steps
/// (bound 1e-3 per the issue, for a whole run). Five steps here.
#[test]
fn gaussian_ring_moves_at_saffman_speed() {
    let (ring, mut p) = ring_005();
    let mut rhs = Rhs::new(p.sigma, Physics::default(), Accuracy::Tolerance(1e-6), Images::none()).unwrap();
    let mut stepper = Stepper::new(Scheme::Rk3);
    let start = ring_centroid(&p, Vec3::z(), Vec3::zeros(), None);
    let d0 = Diagnostics::of(&p, 0.0);
    for _ in 0..5 {
        let report = stepper.step(&mut p, 0.01, &mut rhs, None).unwrap();
        assert!(report.courant.unwrap() < 0.5, "{report:?}");
    }
    let end = ring_centroid(&p, Vec3::z(), Vec3::zeros(), None);
    let speed = (end.axial - start.axial) / stepper.t;
    let expected = ring.saffman_speed();
    assert!((speed / expected - 1.0).abs() < 0.015, "speed {speed} vs {expected}");
    let d = Diagnostics::of(&p, stepper.t);
    assert!(rel(d.linear_impulse, d0.linear_impulse) < 1e-3);
    // The ring's radius stays R to within the core's slow adjustment.
    assert!((end.radius - 1.0).abs() < 0.01, "{end:?}");
}

/// A Gaussian blob of variance s² under PSE: Σα is conserved to round-off (antisymmetric exchange),
/// and the variance Σ α|x|²/(3 Σα) grows by 2νt (the continuum result; on a lattice with σ/h = 1.5
/// the PSE quadrature of the second moment is exact to e^(−2π²σ²/h²) ≈ 1e-19, and the moment grows
/// linearly, which forward Euler integrates exactly). The lattice reaches 7s, so that hardly any
/// strength diffuses out of it: measured −0.08 % (the lattice edge). 1 % per the issue.
#[test]
fn pse_blob_spreads_like_the_heat_equation() {
    let (h, s0, nu) = (0.1, 0.2, 0.005);
    let mut p = Particles::new(1.5 * h).unwrap();
    gaussian_blob(&mut p, Vec3::new(0.3, -0.2, 0.1), s0, Vec3::new(0.0, 0.0, 1.0), h, 7.0);
    let centre = Vec3::new(0.3, -0.2, 0.1);
    let variance = |p: &Particles| -> f64 {
        let total: f64 = p.alpha.iter().map(|a| a.z).sum();
        p.x.iter()
            .zip(&p.alpha)
            .map(|(x, a)| (x - centre).norm_squared() * a.z)
            .sum::<f64>()
            / (3.0 * total)
    };
    let total0: Vec3 = p.alpha.iter().sum();
    let v0 = variance(&p);
    // Euler is stable for Δt · 2ν/σ² ≲ 1 (here 0.04).
    let (dt, steps) = (0.1, 20);
    for _ in 0..steps {
        let rates = pse(&p, nu, 5.0, &Images::none(), Par::Rayon).unwrap();
        for (a, r) in p.alpha.iter_mut().zip(&rates) {
            *a += r * dt;
        }
    }
    let t = dt * steps as f64;
    let total: Vec3 = p.alpha.iter().sum();
    assert!(rel(total, total0) < 1e-13, "Σα changed by {}", rel(total, total0));
    let growth = variance(&p) - v0;
    assert!(
        (growth / (2.0 * nu * t) - 1.0).abs() < 0.01,
        "variance grew by {growth}, expected {}",
        2.0 * nu * t
    );
}

/// A cloud with a smooth, non-trivial strength field for the conservation tests.
fn cloud(n: usize, sigma: f64) -> Particles {
    let c = vortex_fmm::testing::cloud(vortex_fmm::testing::Distribution::Helix, n, 3);
    let mut p = Particles::new(sigma).unwrap();
    let v = c.volume / n as f64;
    for (x, a) in c.positions.iter().zip(&c.alpha) {
        p.push(*x, *a, v);
    }
    p
}

/// With θ = 0 the FMM is the direct sum, whose transpose stretching Σ_p (∇u_p)ᵀ α_p cancels pair by
/// pair: Σα is conserved to round-off (1e-12 relative over 5 steps), while the classic scheme
/// changes it (by 1e-4 here), which shows the test can fail.
#[test]
fn transpose_scheme_conserves_total_strength() {
    let direct = Accuracy::Fixed(FmmParams::with_order_theta(0, 0.0));
    let mut drift = Vec::new();
    for stretching in [Stretching::Transpose, Stretching::Classic] {
        let mut p = cloud(400, 0.02);
        let physics = Physics {
            stretching,
            ..Physics::default()
        };
        let mut rhs = Rhs::new(p.sigma, physics, direct, Images::none()).unwrap();
        let mut stepper = Stepper::new(Scheme::Rk2);
        let before: Vec3 = p.alpha.iter().sum();
        let scale: f64 = p.alpha.iter().map(|a| a.norm()).sum();
        for _ in 0..5 {
            stepper.step(&mut p, 0.002, &mut rhs, None).unwrap();
        }
        let after: Vec3 = p.alpha.iter().sum();
        drift.push((after - before).norm() / scale);
    }
    assert!(drift[0] < 1e-12, "transpose: {}", drift[0]);
    assert!(drift[1] > 1e3 * drift[0].max(1e-15), "classic: {}", drift[1]);
}

/// M4′ reproduces polynomials to degree 2, so redistribution with no threshold keeps Σα, the linear
/// impulse (first moments) and the angular impulse (second moments) to round-off; a threshold
/// removes a reported fraction of the strength.
#[test]
fn redistribution_conserves_moments() {
    let (_, mut p) = ring_005();
    let d0 = Diagnostics::of(&p, 0.0);
    let lattice = Lattice::new(0.025, Vec3::new(0.0123, -0.004, 0.007)).unwrap();
    let report = lattice.remesh(&mut p, 0.0, |_| true);
    assert_eq!(report.kept, 0);
    assert!(report.created > report.redistributed, "{report:?}");
    let d = Diagnostics::of(&p, 0.0);
    let scale: f64 = d0.max_alpha * d0.n as f64;
    assert!((d.total_alpha - d0.total_alpha).norm() / scale < 1e-14);
    assert!(rel(d.linear_impulse, d0.linear_impulse) < 1e-12);
    assert!(rel(d.angular_impulse, d0.angular_impulse) < 1e-12 || d0.angular_impulse.norm() < 1e-12 * scale);
    let mut q = p.clone();
    let dropped = lattice.remesh(&mut q, 1e-3, |_| true);
    assert!(
        dropped.dropped > 0 && dropped.dropped_fraction > 0.0 && dropped.dropped_fraction < 1e-2,
        "{dropped:?}"
    );
    // Only the region is redistributed; the rest is untouched.
    let mut r = p.clone();
    let half = lattice.remesh(&mut r, 0.0, |x| x.x > 0.0);
    assert_eq!(half.kept, p.x.iter().filter(|x| x.x <= 0.0).count());
}

/// Both redistributions run on the rayon pool, each node summing its particles in index order:
/// the particles they create are bitwise the same on 1, 2 and 3 threads.
#[test]
fn redistribution_is_the_same_on_any_number_of_threads() {
    let (_, ring) = ring_005();
    let lattice = Lattice::new(0.025, Vec3::new(0.0123, -0.004, 0.007)).unwrap();
    let sector =
        propwake::vpm::SectorLattice::new(0.025, Vec3::z(), Vec3::zeros(), Vec3::x(), 5, f64::NEG_INFINITY).unwrap();
    let bits = |p: &Particles| -> Vec<u64> {
        (0..p.len())
            .flat_map(|i| {
                [
                    p.x[i].x,
                    p.x[i].y,
                    p.x[i].z,
                    p.alpha[i].x,
                    p.alpha[i].y,
                    p.alpha[i].z,
                    p.volume[i],
                ]
            })
            .map(f64::to_bits)
            .collect()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let (mut a, mut b) = (ring.clone(), ring.clone());
            lattice.remesh(&mut a, 1e-6, |x| x.x > -0.5);
            sector.remesh(&mut b, 1e-6);
            (bits(&a), bits(&b))
        })
    };
    let one = run(1);
    assert!(!one.0.is_empty() && !one.1.is_empty());
    for threads in [2, 3] {
        assert!(run(threads) == one, "{threads} threads");
    }
}

/// A particle 10²⁰ spacings away (beyond `MAX_LATTICE_COORDINATE`, where node indices are not
/// exact and would overflow) is kept as it is, counted among the kept, while the others are
/// redistributed with their Σα (to round-off, as in `redistribution_conserves_moments`).
#[test]
fn particles_off_the_lattice_are_kept_as_they_are() {
    let (_, mut p) = ring_005();
    let far = (Vec3::new(1e18, -2e18, 0.5), Vec3::new(0.1, 0.2, 0.3), 1e-6);
    p.push(far.0, far.1, far.2);
    let total: Vec3 = p.alpha.iter().sum();
    let n_ring = p.len() - 1;
    let lattice = Lattice::new(0.01, Vec3::zeros()).unwrap();
    let report = lattice.remesh(&mut p, 0.0, |_| true);
    assert_eq!((report.redistributed, report.kept), (n_ring, 1), "{report:?}");
    let kept = p.x.iter().position(|&x| x == far.0).expect("the far particle is kept");
    assert!(p.alpha[kept] == far.1 && p.volume[kept].to_bits() == far.2.to_bits());
    let after: Vec3 = p.alpha.iter().sum();
    assert!(
        (after - total).norm() < 1e-13 * total.norm().max(1.0),
        "{after} vs {total}"
    );
    let mut q = Particles::new(0.03).unwrap();
    q.push(Vec3::new(0.0, 0.0, 5e17), Vec3::x(), 1.0);
    let sector = propwake::vpm::SectorLattice::new(0.01, Vec3::z(), Vec3::zeros(), Vec3::x(), 5, 0.0).unwrap();
    let report = sector.remesh(&mut q, 0.0);
    assert_eq!((report.redistributed, report.kept, q.len()), (0, 1, 1), "{report:?}");
}

/// Three rings placed around the z axis, simulated whole and as one ring plus rot:3 images (with
/// stretching and PSE): positions and strengths agree after 3 RK3 steps to the FMM's accuracy
/// (p = 12, θ = 0.4: 1e-7 relative measured on such fields; 1e-6 asserted).
#[test]
fn sector_with_images_matches_the_full_simulation() {
    let physics = Physics {
        viscosity: 1e-3,
        ..Physics::default()
    };
    let params = Accuracy::Fixed(FmmParams::with_order_theta(12, 0.4));
    let images = Images::rotational(3, Vec3::z(), Vec3::zeros()).unwrap();
    let make = |k: usize| {
        let angle = std::f64::consts::TAU * k as f64 / 3.0;
        let (c, s) = (angle.cos(), angle.sin());
        let mut ring = Ring::with_effective_core(0.5, 1.0, 0.1, 0.08, 0.06);
        ring.centre = Vec3::new(1.2 * c, 1.2 * s, 0.0);
        ring.axis = Vec3::new(-0.3 * s, 0.3 * c, 1.0).normalize();
        ring
    };
    let mut sector = Particles::new(0.08).unwrap();
    make(0).add_to(&mut sector).unwrap();
    let mut full = Particles::new(0.08).unwrap();
    for k in 0..3 {
        make(k).add_to(&mut full).unwrap();
    }
    let n = sector.len();
    let x_start = sector.x.clone();
    let mut rhs_s = Rhs::new(0.08, physics, params, images).unwrap();
    let mut rhs_f = Rhs::new(0.08, physics, params, Images::none()).unwrap();
    let (mut st_s, mut st_f) = (Stepper::new(Scheme::Rk3), Stepper::new(Scheme::Rk3));
    for _ in 0..3 {
        st_s.step(&mut sector, 0.02, &mut rhs_s, None).unwrap();
        st_f.step(&mut full, 0.02, &mut rhs_f, None).unwrap();
    }
    let dx: f64 = (0..n)
        .map(|i| (sector.x[i] - full.x[i]).norm_squared())
        .sum::<f64>()
        .sqrt();
    let moved: f64 = (0..n)
        .map(|i| (full.x[i] - x_start[i]).norm_squared())
        .sum::<f64>()
        .sqrt();
    let da: f64 = (0..n)
        .map(|i| (sector.alpha[i] - full.alpha[i]).norm_squared())
        .sum::<f64>()
        .sqrt();
    let a: f64 = (0..n).map(|i| full.alpha[i].norm_squared()).sum::<f64>().sqrt();
    assert!(dx / moved < 1e-6, "positions: {}", dx / moved);
    assert!(da / a < 1e-6, "strengths: {}", da / a);
}

/// A step far too large for the strain is refused before anything moves, with a suggestion. With
/// that check switched off, a deliberately unstable setting (forward Euler at Δt·max|∇u| = 5 on
/// white-noise strengths, so stretching multiplies |α| by up to 6 per step) is stopped by the
/// blow-up guard within 10 steps, naming what grew and where; the guard also checks |u|.
#[test]
fn unstable_settings_are_detected_and_reported() {
    let ring = Ring::with_effective_core(1.0, 1.0, 0.15, 0.12, 0.1);
    let mut p = Particles::new(0.12).unwrap();
    ring.add_to(&mut p).unwrap();
    let before = p.clone();
    let params = Accuracy::Fixed(FmmParams::with_order_theta(6, 0.5));
    let mut rhs = Rhs::new(p.sigma, Physics::default(), params, Images::none()).unwrap();
    let mut stepper = Stepper::new(Scheme::Rk3);
    let err = stepper.step(&mut p, 5.0, &mut rhs, None).unwrap_err();
    let VpmError::TimeStepTooLarge { courant, suggested, .. } = err else {
        panic!("expected TimeStepTooLarge, got {err}");
    };
    assert!(courant > 1.7 && suggested * courant / 5.0 < 1.0, "{err}");
    assert!(err.to_string().contains("use dt ≤"));
    assert_eq!(p, before, "a refused step must leave the particles untouched");
    assert!(stepper.t == 0.0, "the clock must not advance on a refused step");

    // White-noise strengths: stretching acts on α in every direction.
    let mut p = {
        let c = vortex_fmm::testing::cloud(vortex_fmm::testing::Distribution::Uniform, 2000, 5);
        let mut q = Particles::new(c.h()).unwrap();
        for (x, a) in c.positions.iter().zip(&c.alpha) {
            q.push(*x, *a, c.volume / 2000.0);
        }
        q
    };
    let mut rhs = Rhs::new(p.sigma, Physics::default(), params, Images::none()).unwrap();
    let mut probe = propwake::vpm::Rates::default();
    rhs.evaluate(&p, None, &mut probe).unwrap();
    let dt = 5.0 / probe.max_gradient().unwrap().0;
    let mut euler = Stepper::new(Scheme::Euler);
    euler.check.refuse = f64::INFINITY;
    let d0 = Diagnostics::of(&p, 0.0);
    let guard = BlowUpGuard::default();
    let mut stopped = None;
    for _ in 0..10 {
        let result = euler
            .step(&mut p, dt, &mut rhs, None)
            .and_then(|_| guard.check(&d0, &Diagnostics::of(&p, euler.t), &euler.last_rates().dx));
        if let Err(e) = result {
            stopped = Some(e);
            break;
        }
    }
    match stopped {
        Some(e @ VpmError::BlowUp { .. }) => assert!(e.to_string().contains("at particle"), "{e}"),
        other => panic!("the unstable run was not stopped: {other:?}"),
    }
    let slow = BlowUpGuard {
        alpha_growth: 1e9,
        max_speed: 1e-3,
    };
    let now = Diagnostics::of(&before, 0.0);
    assert!(matches!(
        slow.check(&now, &now, &euler.last_rates().dx),
        Err(VpmError::BlowUp { what: "|u|", .. })
    ));
}

/// Overlaps σ/h from 0.8 to 3 (σ_eff/R = 0.1, 3 RK3 steps): every run stays finite, conserves the
/// impulse to 1e-4 and moves at Saffman's speed within 5 % (coarse cores: the 1.5 % goal is for the
/// resolved ring above; measured spreads are in validation/README.md).
#[test]
fn core_overlap_from_0_8_to_3() {
    for overlap in [0.8, 1.0, 1.5, 2.0, 3.0] {
        let sigma = 0.07;
        let ring = Ring::with_effective_core(1.0, 1.0, 0.1, sigma, sigma / overlap);
        let mut p = Particles::new(sigma).unwrap();
        ring.add_to(&mut p).unwrap();
        let d0 = Diagnostics::of(&p, 0.0);
        let z0 = ring_centroid(&p, Vec3::z(), Vec3::zeros(), None).axial;
        let mut rhs = Rhs::new(sigma, Physics::default(), Accuracy::Tolerance(1e-5), Images::none()).unwrap();
        let mut stepper = Stepper::new(Scheme::Rk3);
        for _ in 0..3 {
            stepper.step(&mut p, 0.02, &mut rhs, None).unwrap();
        }
        let d = Diagnostics::of(&p, stepper.t);
        assert!(rel(d.linear_impulse, d0.linear_impulse) < 1e-4, "overlap {overlap}");
        let speed = (ring_centroid(&p, Vec3::z(), Vec3::zeros(), None).axial - z0) / stepper.t;
        assert!(
            (speed / ring.saffman_speed() - 1.0).abs() < 0.05,
            "overlap {overlap}: {speed} vs {}",
            ring.saffman_speed()
        );
    }
}

/// 1000 RK3 steps of a coarse viscous ring (1.3k particles) stay bounded: everything finite,
/// max|α| within 2× its start, the impulse within 1 % (viscosity and the FMM's 1e-4 are the only
/// sources of drift), the ring still a ring of radius ≈ R.
#[test]
fn thousand_step_ring_stays_bounded() {
    let ring = Ring::with_effective_core(1.0, 1.0, 0.15, 0.12, 0.1);
    let mut p = Particles::new(0.12).unwrap();
    ring.add_to(&mut p).unwrap();
    let physics = Physics {
        viscosity: 1e-4,
        ..Physics::default()
    };
    let mut rhs = Rhs::new(
        0.12,
        physics,
        Accuracy::Fixed(FmmParams::with_order_theta(6, 0.5)),
        Images::none(),
    )
    .unwrap();
    let mut stepper = Stepper::new(Scheme::Rk3);
    let d0 = Diagnostics::of(&p, 0.0);
    let guard = BlowUpGuard {
        alpha_growth: 2.0,
        max_speed: 5.0,
    };
    for _ in 0..1000 {
        stepper.step(&mut p, 0.02, &mut rhs, None).unwrap();
        guard
            .check(&d0, &Diagnostics::of(&p, stepper.t), &stepper.last_rates().dx)
            .unwrap();
    }
    let d = Diagnostics::of(&p, stepper.t);
    assert!(
        rel(d.linear_impulse, d0.linear_impulse) < 1e-2,
        "{}",
        rel(d.linear_impulse, d0.linear_impulse)
    );
    let c = ring_centroid(&p, Vec3::z(), Vec3::zeros(), None);
    assert!((c.radius - 1.0).abs() < 0.05 && c.axial > 0.0, "{c:?}");
}

/// Cylindrical components (axial, radial, tangential) of α about the z axis, summed.
fn cylindrical_sums(p: &Particles) -> (f64, f64, f64) {
    let (mut a, mut r, mut t) = (0.0, 0.0, 0.0);
    for (x, al) in p.x.iter().zip(&p.alpha) {
        let e_r = Vec3::new(x.x, x.y, 0.0).normalize();
        let e_t = Vec3::z().cross(&e_r);
        a += al.z.abs();
        r += al.dot(&e_r).abs();
        t += al.dot(&e_t);
    }
    (a, r, t)
}

/// The sector lattice with Z = 1 on a ring about its axis: M4′ in the strip and cell indices keeps
/// Σα_θ and the axial impulse ½Σ r α_θ to round-off (zeroth and first radial moments; the ring is
/// far from the axis, where the weights are folded), the ring stays purely azimuthal, and its
/// speed after redistribution (the impulse centroid's, from one evaluation) changes by < 1 %
/// (the core is re-sampled on cells of h = 0.05 against σ_eff = 0.1).
#[test]
fn sector_lattice_keeps_a_ring_a_ring() {
    let ring = Ring::with_effective_core(1.0, 1.0, 0.1, 0.06, 0.05);
    let mut p = Particles::new(0.06).unwrap();
    ring.add_to(&mut p).unwrap();
    let speed = |p: &Particles| {
        let mut rhs = Rhs::new(p.sigma, Physics::default(), Accuracy::Tolerance(1e-6), Images::none()).unwrap();
        let mut rates = propwake::vpm::Rates::default();
        rhs.evaluate(p, None, &mut rates).unwrap();
        ring_centroid(p, Vec3::z(), Vec3::zeros(), Some(&rates.dx))
            .speed
            .unwrap()
    };
    let (u0, d0, c0) = (speed(&p), Diagnostics::of(&p, 0.0), cylindrical_sums(&p));
    let lattice =
        propwake::vpm::SectorLattice::new(0.05, Vec3::z(), Vec3::zeros(), Vec3::x(), 1, f64::NEG_INFINITY).unwrap();
    let report = lattice.remesh(&mut p, 0.0);
    assert_eq!(report.kept, 0);
    let (d, c) = (Diagnostics::of(&p, 0.0), cylindrical_sums(&p));
    assert!((c.2 / c0.2 - 1.0).abs() < 1e-13, "Σα_θ {} vs {}", c.2, c0.2);
    assert!((d.linear_impulse.z / d0.linear_impulse.z - 1.0).abs() < 1e-13);
    assert!(c.0 < 1e-13 * c.2 && c.1 < 1e-13 * c.2, "{c:?}");
    let u = speed(&p);
    assert!((u / u0 - 1.0).abs() < 0.01, "speed {u} vs {u0} before");
    // Cells of a strip are about h long: the new particles' volumes are ≈ h³.
    let mean_v = p.volume.iter().sum::<f64>() / p.len() as f64;
    assert!((mean_v / 0.05f64.powi(3) - 1.0).abs() < 0.1, "{mean_v}");
}

/// One third of a ring in a Z = 3 sector: the stencils of particles near the faces wrap into the
/// cells at the other face, so Σα_θ and the axial impulse are kept to round-off, cells at both faces
/// are filled, and the field of the sector with rot:3 images at probes (the axis, inside and outside
/// the ring) changes by < 1e-2 (re-sampling at h = σ_eff/2). Particles in front of x_start stay put.
#[test]
fn sector_lattice_wraps_across_the_periodic_faces() {
    let ring = Ring::with_effective_core(1.0, 1.0, 0.1, 0.06, 0.05);
    let mut all = Particles::new(0.06).unwrap();
    ring.add_to(&mut all).unwrap();
    let third = std::f64::consts::TAU / 3.0;
    let mut p = all.clone();
    p.retain(|x, _, _| x.y.atan2(x.x).rem_euclid(std::f64::consts::TAU) < third);
    let images = Images::rotational(3, Vec3::z(), Vec3::zeros()).unwrap();
    let probes = [
        Vec3::new(0.0, 0.0, 0.3),
        Vec3::new(0.5, 0.2, 0.1),
        Vec3::new(-1.6, 0.3, -0.2),
    ];
    let field = |p: &Particles| {
        let kernel = vortex_fmm::Gaussian::new(p.sigma).unwrap();
        let s = vortex_fmm::Sources::new(&p.x).with_vortex(&p.alpha);
        vortex_fmm::direct::evaluate_with_images(
            &kernel,
            &s,
            vortex_fmm::Targets::Points(&probes),
            &images,
            vortex_fmm::Output::Velocity,
            Par::Rayon,
        )
        .unwrap()
        .velocity
    };
    let (u0, d0, c0) = (field(&p), Diagnostics::of(&p, 0.0), cylindrical_sums(&p));
    let lattice =
        propwake::vpm::SectorLattice::new(0.05, Vec3::z(), Vec3::zeros(), Vec3::x(), 3, f64::NEG_INFINITY).unwrap();
    lattice.remesh(&mut p, 0.0);
    let (u, d, c) = (field(&p), Diagnostics::of(&p, 0.0), cylindrical_sums(&p));
    assert!((c.2 / c0.2 - 1.0).abs() < 1e-13);
    assert!((d.linear_impulse.z / d0.linear_impulse.z - 1.0).abs() < 1e-13);
    let angles: Vec<f64> =
        p.x.iter()
            .map(|x| x.y.atan2(x.x).rem_euclid(std::f64::consts::TAU))
            .collect();
    assert!(
        angles.iter().all(|&a| a < third),
        "every new particle lies in the sector"
    );
    assert!(
        angles.iter().any(|&a| a < 0.02) && angles.iter().any(|&a| a > third - 0.02),
        "both faces filled"
    );
    for (a, b) in u.iter().zip(&u0) {
        assert!((a - b).norm() < 1e-2 * b.norm(), "{a} vs {b}");
    }
    // Only what is behind x_start moves.
    let mut q = all.clone();
    q.retain(|x, _, _| x.y.atan2(x.x).rem_euclid(std::f64::consts::TAU) < third);
    let front = q.x.iter().filter(|x| x.z < 0.0).count();
    let behind = propwake::vpm::SectorLattice::new(0.05, Vec3::z(), Vec3::zeros(), Vec3::x(), 3, 0.0).unwrap();
    let report = behind.remesh(&mut q, 0.0);
    assert_eq!(report.kept, front);
}

/// The divergence diagnostic is small for a resolved ring and grows with white-noise strengths;
/// relaxation with Δt/τ = 1 replaces α by (∇ × u) V, which removes most of the noise's divergence;
/// with τ = 10 Δt it moves a tenth of the way. A τ below Δt is refused.
#[test]
fn divergence_diagnostic_and_relaxation() {
    use propwake::vpm::diagnostics::relative_divergence;
    use propwake::vpm::relax::relax;
    let ring = Ring::with_effective_core(1.0, 1.0, 0.1, 0.06, 0.05);
    let mut clean = Particles::new(0.06).unwrap();
    ring.add_to(&mut clean).unwrap();
    let none = Images::none();
    let div_clean = relative_divergence(&clean, 5.0, &none, Par::Rayon).unwrap();
    let mut noisy = clean.clone();
    let mut rng = vortex_fmm::testing::SplitMix64::new(8);
    let scale = clean.alpha.iter().map(|a| a.norm()).fold(0.0, f64::max);
    for a in noisy.alpha.iter_mut() {
        *a += rng.in_ball() * (0.3 * scale);
    }
    let div_noisy = relative_divergence(&noisy, 5.0, &none, Par::Rayon).unwrap();
    assert!(div_clean < 0.05, "clean ring: {div_clean}");
    assert!(div_noisy > 5.0 * div_clean, "noisy {div_noisy} vs clean {div_clean}");

    let mut rhs = Rhs::new(0.06, Physics::default(), Accuracy::Tolerance(1e-6), none.clone()).unwrap();
    let mut rates = propwake::vpm::Rates::default();
    rhs.evaluate(&noisy, None, &mut rates).unwrap();
    let mut partial = noisy.clone();
    relax(&mut partial, &rates.gradient, 0.1, 1.0).unwrap();
    let mut full = noisy.clone();
    relax(&mut full, &rates.gradient, 0.1, 0.1).unwrap();
    let div_full = relative_divergence(&full, 5.0, &none, Par::Rayon).unwrap();
    assert!(div_full < 0.5 * div_noisy, "after relaxation {div_full} vs {div_noisy}");
    for i in 0..noisy.len() {
        let step = partial.alpha[i] - noisy.alpha[i];
        let whole = full.alpha[i] - noisy.alpha[i];
        assert!((step * 10.0 - whole).norm() <= 1e-12 * (1.0 + whole.norm()));
    }
    assert!(relax(&mut full, &rates.gradient, 0.1, 0.05).is_err());
    assert!(relax(&mut full, &rates.gradient[1..], 0.1, 1.0).is_err());
}

/// Cottet's subgrid model through the right-hand side: switched on by `subgrid_cs`, it adds exactly
/// the model's rates computed from the particles' velocities (round-off: the same sums), it
/// conserves Σα (antisymmetric exchange), and it only removes enstrophy: with ω_p = α_p/V_p,
/// d/dt Σ|α_p|²/V_p = −(C/σ²) Σ_pq K_pq V_p V_q |ω_q − ω_p|² ≤ 0 for the weight K ≥ 0.
#[test]
fn subgrid_model_is_wired_conservative_and_dissipative() {
    use propwake::vpm::Rates;
    use propwake::vpm::subgrid::cottet;
    let ring = Ring::with_effective_core(1.0, 1.0, 0.2, 0.12, 0.1);
    let mut p = Particles::new(0.12).unwrap();
    ring.add_to(&mut p).unwrap();
    let rates_with = |cs: f64| -> Rates {
        let physics = Physics {
            stretching: Stretching::Off,
            subgrid_cs: cs,
            ..Physics::default()
        };
        let mut rhs = Rhs::new(p.sigma, physics, Accuracy::Tolerance(1e-8), Images::none()).unwrap();
        let mut out = Rates::default();
        rhs.evaluate(&p, None, &mut out).unwrap();
        out
    };
    let (off, on) = (rates_with(0.0), rates_with(0.15));
    // The model from the velocities of the same evaluation: the two evaluators' tolerance modes
    // calibrate their costs on their own timings and may pick different settings, whose
    // velocities differ at the 1e-8 level (seen once in CI with `off.dx` here).
    let model = cottet(&p, &on.dx, 0.15, 5.0, &Images::none(), Par::Rayon).unwrap();
    let scale = model.iter().map(|m| m.norm()).fold(0.0, f64::max);
    assert!(scale > 0.0);
    for ((a, b), m) in on.dalpha.iter().zip(&off.dalpha).zip(&model) {
        assert!((a - b - m).norm() <= 1e-12 * scale);
    }
    let total: Vec3 = model.iter().sum();
    let sum_abs: f64 = model.iter().map(|m| m.norm()).sum();
    assert!(total.norm() <= 1e-13 * sum_abs, "Σ dα/dt = {total:?}");
    let enstrophy_rate: f64 = p
        .alpha
        .iter()
        .zip(&p.volume)
        .zip(&model)
        .map(|((a, v), m)| 2.0 * a.dot(m) / v)
        .sum();
    let enstrophy: f64 = p.alpha.iter().zip(&p.volume).map(|(a, v)| a.norm_squared() / v).sum();
    assert!(enstrophy_rate < 0.0, "{enstrophy_rate}");
    // The relative rate is of the order of the eddy viscosity over the core size squared,
    // ν_T/σ_eff² ≈ (C_s σ)²|S|/σ_eff² with |S| ≈ Γ/(2πσ_eff²) ≈ 4: about 0.01 per unit time
    // (measured 0.013); the bounds catch a constant or a scaling off by orders of magnitude.
    let relative = -enstrophy_rate / enstrophy;
    assert!(relative > 1e-3 && relative < 1.0, "{relative}");
}

/// A run reports each finished step, in order, as `Progress::Step` (what the command line's bar
/// shows), and its frames as lines; a resumed run continues the count where the checkpoint is.
#[test]
fn a_run_reports_every_step_in_order() {
    use propwake::case::VpmCase;
    use propwake::output::Progress;
    use propwake::vpm::simulation;
    let text = |steps: usize| {
        format!(
            "method = \"vpm\"\n[vpm]\nsteps = {steps}\ndt_s = 0.04\nfmm_tolerance = 1e-4\nh_m = 0.1\noutput_every = 2\n\
             [[vpm.rings]]\nradius_m = 1.0\ncirculation_m2_s = 1.0\ncore_m = 0.15\n"
        )
    };
    let out = std::env::temp_dir().join(format!("propwake-progress-{}", std::process::id()));
    let case = |steps: usize| VpmCase::parse(&text(steps), std::path::Path::new("p.toml"), "p").expect("valid");
    let mut steps = Vec::new();
    let mut lines = 0;
    simulation::run(&case(3), &out, |p| match p {
        Progress::Step { done, total } => steps.push((done, total)),
        Progress::Line(_) => lines += 1,
    })
    .expect("runs");
    assert_eq!(steps, [(1, 3), (2, 3), (3, 3)]);
    assert_eq!(lines, 1, "one frame line (step 2)");
    steps.clear();
    simulation::resume(&case(5), &out, |p| {
        if let Progress::Step { done, total } = p {
            steps.push((done, total));
        }
    })
    .expect("resumes");
    assert_eq!(steps, [(4, 5), (5, 5)]);
    let _ = std::fs::remove_dir_all(&out);
}

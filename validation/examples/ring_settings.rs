//! Fixed FMM settings on the particle method's ring (the cloud of `vpm-step`: the σ/R = 0.05
//! ring at h = 0.0158, σ = 1.2h, 95 918 particles), u + ∇u with the Gaussian kernel and the
//! singular switch of a 1e-6 tolerance (`singular_tol` 1e-7): the median time of 5 evaluations,
//! the near- and far-field thread times, the counts, and the errors at 500 random particles
//! against the direct sum.
//!
//! ```sh
//! cargo run --release -p validation --example ring_settings -- 14,0.5,256 8,0.6,64   # p,θ,leaf ...
//! ```
use propwake::vpm::particles::Particles;
use propwake::vpm::scenes::Ring;
use vortex_fmm::testing::{SplitMix64, rel_l2_mat, rel_l2_vec};
use vortex_fmm::{Fmm, FmmParams, Gaussian, Output, Par, Sources, Targets, Vec3, direct};

fn main() {
    let h = 0.0158;
    let sigma = 1.2 * h;
    let ring = Ring::with_effective_core(1.0, 1.0, 0.05, sigma, h);
    let mut p = Particles::new(sigma).unwrap();
    ring.add_to(&mut p).unwrap();
    let n = p.len();
    let sources = Sources::new(&p.x).with_vortex(&p.alpha);
    let kernel = Gaussian::new(sigma).unwrap();
    let mut rng = SplitMix64::new(7);
    let picks: Vec<usize> = (0..500).map(|_| (rng.next_u64() % n as u64) as usize).collect();
    let probe: Vec<Vec3> = picks.iter().map(|&i| p.x[i]).collect();
    let exact = direct::evaluate(
        &kernel,
        &sources,
        Targets::Points(&probe),
        Output::VelocityGradient,
        Par::Rayon,
    )
    .unwrap();
    let args: Vec<String> = std::env::args().skip(1).collect();
    for s in args {
        let v: Vec<f64> = s.split(',').map(|x| x.parse().expect("p,theta,leaf")).collect();
        assert!(v.len() == 3, "each argument is p,theta,leaf: {s}");
        let params = FmmParams {
            order: v[0] as usize,
            theta: v[1],
            leaf_size: v[2] as usize,
            singular_tol: Some(1e-7),
            ..FmmParams::default()
        };
        let mut fmm = Fmm::new(kernel, params).unwrap();
        let mut ts = Vec::new();
        let mut nears = Vec::new();
        let mut last = None;
        for _ in 0..5 {
            let (f, st) = fmm
                .evaluate(&sources, Targets::Sources, Output::VelocityGradient)
                .unwrap();
            ts.push(st.t_total_s);
            nears.push(st.t_near_thread_s);
            last = Some((f, st));
        }
        ts.sort_by(f64::total_cmp);
        nears.sort_by(f64::total_cmp);
        let best = ts[2];
        let (f, st) = last.expect("five evaluations");
        let u: Vec<Vec3> = picks.iter().map(|&i| f.velocity[i]).collect();
        let g: Vec<_> = picks.iter().map(|&i| f.gradient[i]).collect();
        println!(
            "{s}: n={n} t={best:.3} near_thr={:.3} (median {:.3}) far_thr={:.3} p2p={:.3e} m2l={} eu={:.2e} eg={:.2e}",
            st.t_near_thread_s,
            nears[2],
            st.t_far_thread_s,
            st.n_p2p_pairs as f64,
            st.n_m2l,
            rel_l2_vec(&u, &exact.velocity),
            rel_l2_mat(&g, &exact.gradient)
        );
    }
}

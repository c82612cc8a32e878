//! Expansion operators (STYLE "Testing habits", layer 2): M2M and L2L are exact re-expansions of
//! truncated Cartesian series, so they must agree with the direct construction to round-off; only
//! M2L carries truncation error, which must decay geometrically with the order p.

mod common;

use common::{EPS, points_in_ball, rng, scalars, vectors};
use rand::Rng;
use vortex_fmm::expansion::derivatives::{
    TENSOR_LANES, TensorLanesScratch, TensorScratch, derivative_tensor_into, scaled_derivative_tensors_to_order_into,
};
use vortex_fmm::expansion::operators::{
    ParticleStrength, PointDerivatives, add_harmonic_local, fold_harmonic, l2l, l2p, m2l, m2l_harmonic_lanes_to_order,
    m2l_harmonic_to_order, m2l_lanes_to_order, m2l_to_order, m2m, p2m,
};
use vortex_fmm::expansion::{Coef, MultiIndexTable, N_CHANNELS};
use vortex_fmm::testing::rel_l2_vec;
use vortex_fmm::{Gaussian, Kernel, MAX_ORDER, Output, Par, Singular, Sources, Targets, Vec3, direct};

const ORDERS: [usize; 7] = [0, 1, 2, 4, 7, 10, MAX_ORDER];

fn arr(v: Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn abs3(v: [f64; 3]) -> [f64; 3] {
    v.map(f64::abs)
}

/// A small cluster of particles carrying every strength kind about `center`.
struct Cluster {
    x: Vec<Vec3>,
    q: Vec<ParticleStrength>,
}

fn cluster(seed: u64, n: usize, center: Vec3, radius: f64) -> Cluster {
    let mut rng = rng(seed);
    let x = points_in_ball(&mut rng, n, center, radius);
    let alpha = vectors(&mut rng, n, 1.0);
    let dip = vectors(&mut rng, n, 1.0);
    let s = scalars(&mut rng, n, 1.0);
    let q = (0..n)
        .map(|i| ParticleStrength {
            alpha: arr(alpha[i]),
            source: s[i],
            dipole: arr(dip[i]),
        })
        .collect();
    Cluster { x, q }
}

/// P2M of the cluster about `c`; with `abs`, every term is replaced by its absolute value (the
/// sum of |terms| that bounds the round-off of each coefficient).
fn multipole(table: &MultiIndexTable, cl: &Cluster, c: Vec3, abs: bool) -> Vec<Coef> {
    let mut m = vec![[0.0; N_CHANNELS]; table.len()];
    let mut mono = vec![0.0; table.len()];
    for (x, q) in cl.x.iter().zip(&cl.q) {
        let d = arr(x - c);
        if abs {
            // p2m uses (−d)^k and subtracts the dipole: flip both signs to make every term ≥ 0.
            let qa = ParticleStrength {
                alpha: abs3(q.alpha),
                source: q.source.abs(),
                dipole: abs3(q.dipole).map(|v| -v),
            };
            p2m(table, abs3(d).map(|v| -v), &qa, &mut mono, &mut m);
        } else {
            p2m(table, d, q, &mut mono, &mut m);
        }
    }
    m
}

fn shifted_multipole(table: &MultiIndexTable, child: &[Coef], shift: [f64; 3]) -> Vec<Coef> {
    let mut parent = vec![[0.0; N_CHANNELS]; table.len()];
    let mut mono = vec![0.0; table.len()];
    m2m(table, shift, child, &mut mono, &mut parent);
    parent
}

/// Asserts |a − b| ≤ tol · scale coefficient by coefficient and channel by channel, where `scale`
/// bounds the sum of the absolute values of the terms behind each coefficient.
#[track_caller]
fn assert_round_off(table: &MultiIndexTable, a: &[Coef], b: &[Coef], scale: &[Coef], tol: f64) {
    for k in 0..table.len() {
        for c in 0..N_CHANNELS {
            let err = (a[k][c] - b[k][c]).abs();
            assert!(
                err <= tol * scale[k][c],
                "p={} k={:?} c={c}: {err:e} ({:e} vs {:e}, scale {:e})",
                table.order(),
                table.multi_index(k),
                a[k][c],
                b[k][c],
                scale[k][c]
            );
        }
    }
}

fn abs_coefs(c: &[Coef]) -> Vec<Coef> {
    c.iter().map(|v| v.map(f64::abs)).collect()
}

#[test]
fn m2m_equals_p2m_about_the_new_centre() {
    let c1 = Vec3::new(0.1, -0.2, 0.05);
    let c2 = Vec3::new(0.3, 0.1, -0.15);
    let cl = cluster(11, 25, c1, 0.3);
    for p in ORDERS {
        let table = MultiIndexTable::new(p);
        let shift = arr(c2 - c1);
        let via_m2m = shifted_multipole(&table, &multipole(&table, &cl, c1, false), shift);
        let direct = multipole(&table, &cl, c2, false);
        // Bound on |terms|: P2M of |q|, |d| then M2M by |shift|, which dominates both constructions.
        let scale = shifted_multipole(&table, &multipole(&table, &cl, c1, true), abs3(shift));
        // Each coefficient is a sum of ≤ N particle terms times ≤ n_coef binomial terms, each with
        // ≤ p + 2 roundings: |error| ≤ eps · (N + n_coef + p) · Σ|terms|, with a factor 4 of slack.
        let n_terms = (cl.x.len() + table.len() + p) as f64;
        assert_round_off(&table, &via_m2m, &direct, &scale, 4.0 * EPS * n_terms);
        for deg in 0..=p {
            let (num, den) = degree_norms(&table, deg, &via_m2m, &direct);
            assert!(num <= 1e-12 * den, "p={p} degree {deg}: relative {:e}", num / den);
        }
    }
}

/// (‖a − b‖, ‖b‖) over the coefficients of one degree, all channels.
fn degree_norms(table: &MultiIndexTable, deg: usize, a: &[Coef], b: &[Coef]) -> (f64, f64) {
    let (mut num, mut den) = (0.0, 0.0);
    for k in (0..table.len()).filter(|&k| table.degree(k) == deg) {
        for c in 0..N_CHANNELS {
            num += (a[k][c] - b[k][c]).powi(2);
            den += b[k][c].powi(2);
        }
    }
    (num.sqrt(), den.sqrt())
}

/// The harmonic M2L (multipole folded onto k_x ≤ 1, translated, local completed by the Laplace
/// relation) is the full M2L of the singular kernel rearranged exactly, so the fields the two
/// locals give (first and second derivatives at a point of the target cell, what L2P uses) agree
/// to round-off for every order and every truncation q ≤ p. The rearrangement relies on
/// T\[k\] = −T\[k − 2e_x + 2e_y\] − T\[k − 2e_x + 2e_z\], which the computed tensor obeys only to its
/// own round-off, amplified by the 2^(p/2) unit weights of the fold; the measured worst
/// discrepancy is 1.5e-15 of the largest derivative (p ≤ 20), so 1e-13 leaves a wide margin and a
/// wrong index or sign (an O(1) error) fails it.
#[test]
fn harmonic_m2l_equals_the_full_m2l_for_the_singular_kernel() {
    let centre_s = Vec3::new(0.1, -0.2, 0.05);
    let centre_t = Vec3::new(2.3, 1.1, -1.7);
    let cl = cluster(31, 40, centre_s, 0.6);
    let y = [0.3, -0.25, 0.4];
    for p in [0usize, 1, 2, 3, 6, 11, 16, MAX_ORDER] {
        let table = MultiIndexTable::new(p);
        let m = multipole(&table, &cl, centre_s, false);
        let mut t = vec![0.0; table.len()];
        derivative_tensor_into(
            &Singular,
            &table,
            arr(centre_t - centre_s),
            &mut TensorScratch::default(),
            &mut t,
        );
        let mut work = Vec::new();
        let mut mh = vec![[0.0; N_CHANNELS]; table.harmonic_len()];
        fold_harmonic(&table, &m, &mut work, &mut mh);
        for q in [0, p / 2, p] {
            let mut full = vec![[0.0; N_CHANNELS]; table.len()];
            m2l_to_order(&table, q, &t, &m, &mut full);
            let mut lh = vec![[0.0; N_CHANNELS]; table.harmonic_len()];
            m2l_harmonic_to_order(&table, q, &t, &mh, &mut lh);
            let mut harmonic = vec![[0.0; N_CHANNELS]; table.len()];
            add_harmonic_local(&table, &lh, &mut work, &mut harmonic);
            // The completed local's entries of degree > q are zero, as in the truncated M2L.
            for (k, v) in harmonic.iter().enumerate() {
                if table.degree(k) > q {
                    assert!(v.iter().all(|&x| x == 0.0), "p={p} q={q} k={:?}", table.multi_index(k));
                }
            }
            let a = flatten(&eval_local(&table, &full, y));
            let b = flatten(&eval_local(&table, &harmonic, y));
            let largest = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (i, (u, v)) in a.iter().zip(&b).enumerate() {
                let diff = (u - v).abs();
                let dev = if diff > 0.0 { diff / largest } else { 0.0 };
                assert!(dev <= 1e-13, "p={p} q={q} entry {i}: {u:e} vs {v:e}");
            }
        }
    }
}

/// The four-lane M2L of the traversal (four pairs of one order, lane-interleaved tensors) against
/// four single M2Ls, for the full and the harmonic operator, with two lanes sharing a target as
/// in the traversal: the same terms, summed in a different order, so equal to round-off.
#[test]
fn lane_m2l_equals_four_single_m2ls() {
    let g = Gaussian::new(0.5).expect("valid sigma");
    for p in [0usize, 3, 8, MAX_ORDER] {
        let table = MultiIndexTable::new(p);
        let centres = [
            (Vec3::new(0.1, -0.2, 0.05), Vec3::new(2.3, 1.1, -1.7)),
            (Vec3::new(-1.0, 0.4, 0.3), Vec3::new(1.9, 0.8, 2.2)),
            (Vec3::new(0.6, 0.6, -0.9), Vec3::new(-2.0, -1.5, 1.0)),
            (Vec3::new(0.0, 0.3, 0.2), Vec3::new(2.3, 1.1, -1.7)),
        ];
        let m: Vec<Vec<Coef>> = (0..TENSOR_LANES)
            .map(|j| {
                multipole(
                    &table,
                    &cluster(40 + j as u64, 30, centres[j].0, 0.5),
                    centres[j].0,
                    false,
                )
            })
            .collect();
        let mut work = Vec::new();
        let mh: Vec<Vec<Coef>> = m
            .iter()
            .map(|m| {
                let mut out = vec![[0.0; N_CHANNELS]; table.harmonic_len()];
                fold_harmonic(&table, m, &mut work, &mut out);
                out
            })
            .collect();
        let r: [[f64; 3]; TENSOR_LANES] = std::array::from_fn(|j| arr(centres[j].1 - centres[j].0));
        // Lanes 0 and 3 add into one local, as pairs of one target cell do.
        let target = [0usize, 1, 2, 0];
        for q in [0, p / 2, p] {
            for singular in [false, true] {
                let mut t4 = vec![[0.0; TENSOR_LANES]; table.len()];
                let mut scratch = TensorLanesScratch::default();
                if singular {
                    scaled_derivative_tensors_to_order_into(&Singular, &table, q, r, 1.0, &mut scratch, &mut t4);
                } else {
                    scaled_derivative_tensors_to_order_into(&g, &table, q, r, 1.0, &mut scratch, &mut t4);
                }
                let tensor = |j: usize| -> Vec<f64> { t4.iter().map(|v| v[j]).collect() };
                let len = if singular { table.harmonic_len() } else { table.len() };
                let mut lanes = vec![vec![[0.0; N_CHANNELS]; len]; 3];
                let mut single = lanes.clone();
                let mut scale = lanes.clone();
                let add = |a: usize, sums: &[Coef; TENSOR_LANES]| {
                    for (j, sum) in sums.iter().enumerate() {
                        for c in 0..N_CHANNELS {
                            lanes[target[j]][a][c] += sum[c];
                        }
                    }
                };
                if singular {
                    let inputs = std::array::from_fn(|j| &mh[j][..]);
                    m2l_harmonic_lanes_to_order(&table, q, &t4, inputs, add);
                } else {
                    let inputs = std::array::from_fn(|j| &m[j][..]);
                    m2l_lanes_to_order(&table, q, &t4, inputs, add);
                }
                for j in 0..TENSOR_LANES {
                    let t = tensor(j);
                    let t_abs: Vec<f64> = t.iter().map(|v| v.abs()).collect();
                    let m_abs = abs_coefs(if singular { &mh[j] } else { &m[j] });
                    if singular {
                        m2l_harmonic_to_order(&table, q, &t, &mh[j], &mut single[target[j]]);
                        m2l_harmonic_to_order(&table, q, &t_abs, &m_abs, &mut scale[target[j]]);
                    } else {
                        m2l_to_order(&table, q, &t, &m[j], &mut single[target[j]]);
                        m2l_to_order(&table, q, &t_abs, &m_abs, &mut scale[target[j]]);
                    }
                }
                // Each sum has at most n = C(p + 3, 3) terms, and a sum of n terms in any order
                // errs by at most (n − 1)·EPS·Σ|terms| (to first order), so two orders differ by
                // at most twice that.
                let bound = 2.0 * table.len() as f64 * EPS;
                for (k, ((a, b), s)) in lanes
                    .iter()
                    .flatten()
                    .zip(single.iter().flatten())
                    .zip(scale.iter().flatten())
                    .enumerate()
                {
                    for c in 0..N_CHANNELS {
                        let err = (a[c] - b[c]).abs();
                        assert!(
                            err <= bound * s[c],
                            "p={p} q={q} singular={singular} entry {k} channel {c}: {err:e}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn m2m_chain_equals_one_shift() {
    // Translations compose: c1 → c2 → c3 equals c1 → c3, to round-off.
    let (c1, c2, c3) = (
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(0.2, -0.1, 0.3),
        Vec3::new(-0.1, 0.25, 0.1),
    );
    let cl = cluster(12, 15, c1, 0.25);
    for p in ORDERS {
        let table = MultiIndexTable::new(p);
        let m1 = multipole(&table, &cl, c1, false);
        let chain = shifted_multipole(&table, &shifted_multipole(&table, &m1, arr(c2 - c1)), arr(c3 - c2));
        let once = shifted_multipole(&table, &m1, arr(c3 - c1));
        let m1_abs = multipole(&table, &cl, c1, true);
        let scale = shifted_multipole(
            &table,
            &shifted_multipole(&table, &m1_abs, abs3(arr(c2 - c1))),
            abs3(arr(c3 - c2)),
        );
        // Two binomial sums of ≤ n_coef terms each: eps · 2 (n_coef + p) · Σ|terms|, slack 4.
        let n_terms = 2.0 * (table.len() + p) as f64;
        assert_round_off(&table, &chain, &once, &scale, 4.0 * EPS * n_terms);
    }
}

/// An arbitrary local expansion: coefficients uniform in [−1, 1) in every channel.
fn random_local(table: &MultiIndexTable, seed: u64) -> Vec<Coef> {
    let mut rng = rng(seed);
    (0..table.len())
        .map(|_| std::array::from_fn(|_| rng.gen_range(-1.0..1.0)))
        .collect()
}

fn shifted_local(table: &MultiIndexTable, parent: &[Coef], shift: [f64; 3]) -> Vec<Coef> {
    let mut child = vec![[0.0; N_CHANNELS]; table.len()];
    let mut mono = vec![0.0; table.len()];
    l2l(table, shift, parent, &mut mono, &mut child);
    child
}

fn eval_local(table: &MultiIndexTable, l: &[Coef], y: [f64; 3]) -> PointDerivatives {
    let mut mono = vec![0.0; table.len()];
    l2p(table, y, l, true, &mut mono)
}

/// All first and second derivatives of all channels as one list.
fn flatten(d: &PointDerivatives) -> Vec<f64> {
    d.first
        .iter()
        .chain(d.second.iter())
        .flat_map(|c| c.iter().copied())
        .collect()
}

#[test]
fn l2l_is_an_exact_reexpansion_of_the_local_polynomial() {
    // Φ(c1 + y) = Σ L̃_k y^k/k! is a polynomial of degree p; L2L to c2 re-expands it exactly, so its
    // first and second derivatives at a point x agree via c1 and via c2 to round-off.
    let c1 = Vec3::new(0.0, 0.0, 0.0);
    let c2 = Vec3::new(0.3, -0.2, 0.25);
    let x = Vec3::new(0.45, 0.05, -0.1);
    let (y1, y2, shift) = (arr(x - c1), arr(x - c2), arr(c2 - c1));
    for p in ORDERS {
        let table = MultiIndexTable::new(p);
        let l1 = random_local(&table, 21 + p as u64);
        let via_c1 = flatten(&eval_local(&table, &l1, y1));
        let via_c2 = flatten(&eval_local(&table, &shifted_local(&table, &l1, shift), y2));
        // Σ|terms| along both paths (all coefficients and offsets replaced by absolute values).
        let l1_abs = abs_coefs(&l1);
        let scale1 = flatten(&eval_local(&table, &l1_abs, abs3(y1)));
        let scale2 = flatten(&eval_local(
            &table,
            &shifted_local(&table, &l1_abs, abs3(shift)),
            abs3(y2),
        ));
        // Two nested sums of ≤ n_coef terms with ≤ p roundings in each monomial.
        let n_terms = 2.0 * (table.len() + p) as f64;
        for (i, (a, b)) in via_c1.iter().zip(&via_c2).enumerate() {
            let tol = 4.0 * EPS * n_terms * scale1[i].max(scale2[i]);
            assert!((a - b).abs() <= tol, "p={p} entry {i}: {a} vs {b}");
        }
    }
}

#[test]
fn l2l_chain_equals_one_shift() {
    let (s12, s23) = ([0.2, -0.1, 0.05], [-0.15, 0.3, 0.2]);
    let s13 = [s12[0] + s23[0], s12[1] + s23[1], s12[2] + s23[2]];
    for p in ORDERS {
        let table = MultiIndexTable::new(p);
        let l1 = random_local(&table, 31 + p as u64);
        let chain = shifted_local(&table, &shifted_local(&table, &l1, s12), s23);
        let once = shifted_local(&table, &l1, s13);
        let l1_abs = abs_coefs(&l1);
        let scale = shifted_local(&table, &shifted_local(&table, &l1_abs, abs3(s12)), abs3(s23));
        // s13 is itself rounded (≤ eps relative); the bound covers it with the two binomial sums.
        let n_terms = 2.0 * (table.len() + p) as f64 + 2.0;
        assert_round_off(&table, &chain, &once, &scale, 4.0 * EPS * n_terms);
    }
}

/// Relative L2 error of the velocity from P2M → M2L → L2P against the direct sum, for a source
/// cluster and a target cluster with (r_A + r_B)/d = `ratio`, for each order.
fn m2l_velocity_errors<K: Kernel>(kernel: &K, ratio: f64, orders: &[usize]) -> Vec<f64> {
    let mut rng = rng(41);
    let (r_a, r_b) = (0.25, 0.25);
    let d = (r_a + r_b) / ratio;
    let c_s = Vec3::new(0.1, -0.3, 0.2);
    let c_t = c_s + Vec3::new(1.0, 0.6, -0.3).normalize() * d;
    let xs = points_in_ball(&mut rng, 60, c_s, r_b);
    let xt = points_in_ball(&mut rng, 40, c_t, r_a);
    let alpha = vectors(&mut rng, xs.len(), 1.0);
    let s = scalars(&mut rng, xs.len(), 1.0);
    let sources = Sources::new(&xs).with_vortex(&alpha).with_source(&s);
    let exact = direct::evaluate(kernel, &sources, Targets::Points(&xt), Output::Velocity, Par::Seq).expect("valid");
    let cl = Cluster {
        x: xs.clone(),
        q: (0..xs.len())
            .map(|i| ParticleStrength {
                alpha: arr(alpha[i]),
                source: s[i],
                dipole: [0.0; 3],
            })
            .collect(),
    };
    orders
        .iter()
        .map(|&p| {
            let table = MultiIndexTable::new(p);
            let m = multipole(&table, &cl, c_s, false);
            let mut t = vec![0.0; table.len()];
            derivative_tensor_into(kernel, &table, arr(c_t - c_s), &mut TensorScratch::default(), &mut t);
            let mut l = vec![[0.0; N_CHANNELS]; table.len()];
            m2l(&table, &t, &m, &mut l);
            let mut mono = vec![0.0; table.len()];
            let u: Vec<Vec3> = xt
                .iter()
                .map(|x| {
                    let f = l2p(&table, arr(x - c_t), &l, false, &mut mono).first;
                    // u = ∇×ψ − ∇Φ, channels 0..3 = ψ, channel 3 = Φ.
                    Vec3::new(
                        f[1][2] - f[2][1] - f[0][3],
                        f[2][0] - f[0][2] - f[1][3],
                        f[0][1] - f[1][0] - f[2][3],
                    )
                })
                .collect();
            rel_l2_vec(&u, &exact.velocity)
        })
        .collect()
}

fn assert_geometric_decay<K: Kernel>(name: &str, kernel: &K) {
    let ratio = 0.5;
    let orders: Vec<usize> = (1..=12).collect();
    let errs = m2l_velocity_errors(kernel, ratio, &orders);
    for (&p, &e) in orders.iter().zip(&errs) {
        // Truncation of the double Taylor series at total degree p: error ≤ C·ratio^(p+1); the
        // measured C is ≤ 1.5 for p = 1..12 (log with --nocapture), asserted loosely with C = 10.
        assert!(e <= 10.0 * ratio.powi(p as i32 + 1), "{name}: p={p} error {e:e}");
        eprintln!(
            "m2l {name}: p={p:2} err_u={e:.3e} bound={:.3e}",
            10.0 * ratio.powi(p as i32 + 1)
        );
    }
    // Eight more orders must buy at least two decades (ratio^8 = 1/256).
    assert!(
        errs[1] >= 100.0 * errs[9],
        "{name}: p=2 {:e}, p=10 {:e}",
        errs[1],
        errs[9]
    );
}

#[test]
fn m2l_error_decays_geometrically_singular() {
    assert_geometric_decay("singular", &Singular);
}

#[test]
fn m2l_error_decays_geometrically_gaussian_core_like_cluster() {
    // σ equal to the cluster radius: the cores of sources and targets overlap the clusters.
    assert_geometric_decay("gaussian sigma=0.25", &Gaussian::new(0.25).expect("valid sigma"));
}

#[test]
fn m2l_error_decays_geometrically_gaussian_small_core() {
    assert_geometric_decay("gaussian sigma=0.01", &Gaussian::new(0.01).expect("valid sigma"));
}

#[test]
fn m2l_error_is_round_off_when_the_clusters_are_far_apart() {
    // At (r_A + r_B)/d = 0.05 the truncation term 0.05^(p+1) is below 1e-14 for p ≥ 10.
    for (name, errs) in [
        ("singular", m2l_velocity_errors(&Singular, 0.05, &[10, 12])),
        (
            "gaussian",
            m2l_velocity_errors(&Gaussian::new(0.25).expect("valid sigma"), 0.05, &[10, 12]),
        ),
    ] {
        for e in errs {
            // 60 sources, a few hundred coefficient terms each: eps·n ≈ 1e-13 with slack.
            assert!(e <= 1e-12, "{name}: {e:e}");
        }
    }
}

/// (2n − 1)!! as a product (1 for n = 0).
fn double_factorial_odd(n: usize) -> f64 {
    (1..=n).map(|k| (2 * k - 1) as f64).product()
}

/// F_n(a) for n = 0..=n_max: the all-positive series F_N(a) = e^{−a} Σ_k (2a)^k/((2N+1)(2N+3)⋯(2N+2k+1))
/// for the top order, then the stable downward recurrence F_n = (2a F_{n+1} + e^{−a})/(2n+1).
fn boys_reference(a: f64, n_max: usize) -> Vec<f64> {
    let top = n_max as f64;
    let (mut term, mut k) = (1.0 / (2.0 * top + 1.0), 1.0);
    let mut sum = term;
    while term > 1e-18 * sum {
        term *= 2.0 * a / (2.0 * top + 2.0 * k + 1.0);
        sum += term;
        k += 1.0;
    }
    let e = (-a).exp();
    let mut f = vec![0.0; n_max + 1];
    f[n_max] = e * sum;
    for n in (0..n_max).rev() {
        f[n] = (2.0 * a * f[n + 1] + e) / (2 * n + 1) as f64;
    }
    f
}

/// Checks D_n of `kernel` (n ≤ MAX_ORDER + 3, as the contract requests) against `reference` over `r2s`,
/// and that `pair_factors` gives the same D_1..D_3.
fn assert_radial_derivatives<K: Kernel>(
    name: &str,
    kernel: &K,
    r2s: &[f64],
    reference: impl Fn(f64, usize) -> f64,
    tol: f64,
) {
    let n_max = MAX_ORDER + 3;
    let mut d = vec![0.0; n_max + 1];
    for &r2 in r2s {
        kernel.radial_derivatives(r2, &mut d);
        for (n, &dn) in d.iter().enumerate() {
            let want = reference(r2, n);
            assert!(
                (dn - want).abs() <= tol * want.abs(),
                "{name}: D_{n}(r²={r2:e}) = {dn:e}, reference {want:e}"
            );
        }
        let f = kernel.pair_factors(r2);
        for (got, want) in [(f.d1, d[1]), (f.d2, d[2]), (f.d3, d[3])] {
            assert!(
                (got - want).abs() <= tol * want.abs(),
                "{name}: pair_factors at r²={r2:e}: {got:e} vs {want:e}"
            );
        }
    }
}

#[test]
fn radial_derivatives_match_independent_closed_forms() {
    let inv_4pi = 0.25 / std::f64::consts::PI;
    let sign = |n: usize| if n.is_multiple_of(2) { 1.0 } else { -1.0 };
    // r from 1e-2 to 1e2 (no over- or underflow of r^−47 there).
    let r2s: Vec<f64> = (0..41).map(|i| 10f64.powf(-4.0 + 0.2 * f64::from(i))).collect();
    // A product of ≤ 2n + 2 rounded factors each: ≤ 50 ulps; 1e-13 with slack.
    let singular = |r2: f64, n: usize| sign(n) * double_factorial_odd(n) * inv_4pi / r2.sqrt().powi(2 * n as i32 + 1);
    assert_radial_derivatives("singular", &Singular, &r2s, singular, 1e-13);
    let delta: f64 = 0.3;
    let rm = |r2: f64, n: usize| {
        let s: f64 = r2 + delta * delta;
        sign(n) * double_factorial_odd(n) * inv_4pi / s.sqrt().powi(2 * n as i32 + 1)
    };
    let r2s_with_zero: Vec<f64> = std::iter::once(0.0).chain(r2s.iter().copied()).collect();
    assert_radial_derivatives(
        "rosenhead-moore",
        &vortex_fmm::RosenheadMoore::new(delta).expect("valid"),
        &r2s_with_zero,
        rm,
        1e-13,
    );
    let wl = |r2: f64, n: usize| {
        let s: f64 = r2 + delta * delta;
        rm(r2, n) * (1.0 + (2 * n + 1) as f64 * delta * delta / (2.0 * s))
    };
    let wl_kernel = vortex_fmm::WinckelmansLeonard::new(delta).expect("valid");
    assert_radial_derivatives("winckelmans-leonard", &wl_kernel, &r2s_with_zero, wl, 1e-13);
}

#[test]
fn gaussian_radial_derivatives_match_an_independent_boys_series() {
    // D_n = (−1)ⁿ √(2/π) σ^−(2n+1) F_n(a)/(4π), a = r²/(2σ²) (DESIGN §4.2), from a 1e-6 to 250:
    // the core, the switch between the kernel's near and far forms, and the singular tail.
    let sigma: f64 = 0.7;
    let c = (2.0 / std::f64::consts::PI).sqrt() * 0.25 / std::f64::consts::PI;
    let a_values: Vec<f64> = (0..300)
        .map(|i| 1e-6 * 10f64.powf(8.4 * f64::from(i) / 299.0))
        .collect();
    let r2s: Vec<f64> = a_values.iter().map(|a| 2.0 * a * sigma * sigma).collect();
    let reference = |r2: f64, n: usize| {
        let f = boys_reference(r2 / (2.0 * sigma * sigma), n);
        let sign = if n.is_multiple_of(2) { 1.0 } else { -1.0 };
        sign * c * sigma.powi(-(2 * n as i32 + 1)) * f[n]
    };
    // Series of ≤ 300 positive terms and ≤ 23 recurrence steps of ≤ 2 ulps each, in both the kernel
    // and the reference: ≤ 1e-13 relative (measured ≤ 1.1e-14).
    assert_radial_derivatives(
        "gaussian",
        &Gaussian::new(sigma).expect("valid"),
        &r2s,
        reference,
        1e-13,
    );
}

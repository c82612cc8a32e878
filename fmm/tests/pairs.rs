//! Short-range pair sums (`vortex_fmm::pairs`, DESIGN §4.5): the cell-list sums equal brute-force
//! loops over every (target, source, image) triple, the antisymmetric PSE exchange conserves Σα to
//! round-off and equals the one-sided sum, and the extremes of DESIGN §4.6 work (coincident points,
//! points on a line, N = 0 and 1, huge extents with tiny cutoffs, bad input, Seq = Rayon).

mod common;

use std::f64::consts::TAU;
use std::ops::AddAssign;

use common::pool;
use vortex_fmm::pairs::{
    GaussianWeight, PairWeight, Symmetry, pair_exchange, pair_exchange_weighted, pair_exchange_with_images_weighted,
    pair_sum, pair_sum_weighted,
};
use vortex_fmm::testing::{Distribution, SplitMix64, cloud};
use vortex_fmm::{FmmError, Images, Par, Quantity, Transform, Vec3};

const EPS: f64 = f64::EPSILON;

/// Gaussian PSE (Degond & Mas-Gallic; DESIGN §5.3) with uniform particle volume V:
/// dα_p = (2ν/σ²) Σ_q (V_p α_q − V_q α_p) η_σ(x_p − x_q), η_σ = ζ_σ = (2π)^(−3/2) σ⁻³ e^(−ρ²/2).
struct Pse {
    alpha: Vec<Vec3>,
    sigma: f64,
    volume: f64,
    nu: f64,
}

impl Pse {
    fn new(alpha: &[Vec3], sigma: f64, volume: f64) -> Self {
        Self {
            alpha: alpha.to_vec(),
            sigma,
            volume,
            nu: 1e-3,
        }
    }

    fn eta(&self, r2: f64) -> f64 {
        (-0.5 * r2 / (self.sigma * self.sigma)).exp() / (TAU.powf(1.5) * self.sigma.powi(3))
    }

    /// The one-sided term of target p and source copy q (the pseudovector rule for α_q).
    fn term(&self, p: usize, q: usize, t: &Transform, r2: f64) -> Vec3 {
        let coef = 2.0 * self.nu / (self.sigma * self.sigma) * self.volume * self.eta(r2);
        (t.pseudovector(self.alpha[q]) - self.alpha[p]) * coef
    }

    /// The exchange term of the pair p < q (no images), antisymmetric in (p, q).
    fn exchange(&self, p: usize, q: usize, r2: f64) -> Vec3 {
        self.term(p, q, &Transform::identity(), r2)
    }
}

/// The oracle: every (target, image, source) triple, the same comparison r² < c².
fn brute<T, F>(targets: &[Vec3], sources: &[Vec3], images: &Images, cutoff: f64, f: F) -> Vec<T>
where
    T: Default + AddAssign,
    F: Fn(usize, usize, &Transform, Vec3, f64) -> T,
{
    let cutoff2 = cutoff * cutoff;
    let copies: Vec<Vec<Vec3>> = images
        .transforms()
        .iter()
        .map(|t| sources.iter().map(|y| t.point(*y)).collect())
        .collect();
    targets
        .iter()
        .enumerate()
        .map(|(i, x)| {
            let mut acc = T::default();
            for (t, ys) in images.transforms().iter().zip(&copies) {
                for (j, y) in ys.iter().enumerate() {
                    let d = x - y;
                    let r2 = d.norm_squared();
                    if r2 < cutoff2 {
                        acc += f(i, j, t, d, r2);
                    }
                }
            }
            acc
        })
        .collect()
}

fn count_pairs(targets: &[Vec3], sources: &[Vec3], images: &Images, cutoff: f64, par: Par) -> Vec<usize> {
    pair_sum(targets, sources, images, cutoff, par, |_, _, _, _, _| 1usize).expect("valid input")
}

/// Two sums of the same n terms in different orders differ by at most 2(n − 1) ε Σ|term| (to first
/// order: each recursive summation errs by (n − 1) ε Σ|term|); `abs_sums[i]` is Σ|term| of target i.
fn assert_same_sum(got: &[Vec3], want: &[Vec3], counts: &[usize], abs_sums: &[f64]) {
    assert_eq!(got.len(), want.len());
    for i in 0..got.len() {
        let tol = 2.0 * counts[i].max(1) as f64 * EPS * abs_sums[i];
        let err = (got[i] - want[i]).amax();
        assert!(err <= tol, "target {i}: |Δ| = {err:e} > {tol:e} ({} terms)", counts[i]);
    }
}

fn bitwise_eq(a: &[Vec3], b: &[Vec3]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.iter().zip(y.iter()).all(|(u, v)| u.to_bits() == v.to_bits()))
}

/// A uniform unit-cube cloud with σ = h/2 and cutoff 5σ: about 65 neighbours per particle and some
/// 5 cells per axis, so the cell bookkeeping (edges, runs, empty cells) is exercised.
struct Scene {
    x: Vec<Vec3>,
    probes: Vec<Vec3>,
    pse: Pse,
    cutoff: f64,
}

fn scene(n: usize, seed: u64) -> Scene {
    let c = cloud(Distribution::Uniform, n, seed);
    let sigma = 0.5 * c.h();
    let mut rng = SplitMix64::new(seed + 1);
    let probes = (0..n / 5)
        .map(|_| Vec3::new(rng.range(-0.2, 1.2), rng.range(-0.2, 1.2), rng.range(-0.2, 1.2)))
        .collect();
    Scene {
        pse: Pse::new(&c.alpha, sigma, c.volume / n as f64),
        x: c.positions,
        probes,
        cutoff: 5.0 * sigma,
    }
}

/// pair_sum against the brute-force loop: neighbour counts exactly, the PSE sum to round-off, for
/// the sources themselves as targets and for probes partly outside the cloud.
fn check_against_brute(s: &Scene, images: &Images) {
    for targets in [&s.x, &s.probes] {
        let counts = count_pairs(targets, &s.x, images, s.cutoff, Par::Rayon);
        let want_counts: Vec<usize> = brute(targets, &s.x, images, s.cutoff, |_, _, _, _, _| 1usize);
        assert_eq!(counts, want_counts);
        assert!(counts.iter().any(|&c| c > 1), "the scene must have neighbours");
        let term = |p: usize, q: usize, t: &Transform, _d: Vec3, r2: f64| s.pse.term(p, q, t, r2);
        let got = pair_sum(targets, &s.x, images, s.cutoff, Par::Rayon, term).expect("valid input");
        let want: Vec<Vec3> = brute(targets, &s.x, images, s.cutoff, term);
        let abs: Vec<f64> = brute(targets, &s.x, images, s.cutoff, |p, q, t, d, r2| {
            term(p, q, t, d, r2).norm()
        });
        assert_same_sum(&got, &want, &counts, &abs);
    }
}

#[test]
fn pair_sum_equals_brute_force_without_images() {
    check_against_brute(&scene(1500, 1), &Images::none());
}

#[test]
fn pair_sum_equals_brute_force_with_rotational_images() {
    // A tilted axis through a point near the cube: the copies overlap the cube partly, so both
    // pruned and searched copies occur.
    let images = Images::rotational(5, Vec3::new(0.3, 0.2, 1.0), Vec3::new(0.1, -0.2, 0.0)).expect("valid");
    check_against_brute(&scene(1500, 2), &images);
}

#[test]
fn pair_sum_equals_brute_force_with_a_mirror() {
    // The plane z = −0.05 just below the cloud: pairs across it reach some 0.17 into the cloud.
    let images = Images::mirror(Vec3::z(), Vec3::new(0.0, 0.0, -0.05)).expect("valid");
    check_against_brute(&scene(1500, 3), &images);
}

#[test]
fn pair_sum_equals_brute_force_with_a_lattice() {
    // 5 × 3 = 15 copies with gaps of 0.1 and 0.05 between cells; the ±2 copies along x are pruned.
    let images = Images::lattice(&[Vec3::new(1.1, 0.0, 0.0), Vec3::new(0.0, 1.05, 0.0)], &[2, 1]).expect("valid");
    check_against_brute(&scene(1000, 4), &images);
}

#[test]
fn pair_sum_equals_brute_force_with_rotation_and_mirror() {
    let rot = Images::rotational(5, Vec3::z(), Vec3::new(-0.1, -0.1, 0.0)).expect("valid");
    let images = rot.combine(&Images::mirror(Vec3::z(), Vec3::zeros()).expect("valid"));
    assert_eq!(images.len(), 10);
    check_against_brute(&scene(1000, 5), &images);
}

#[test]
fn antisymmetric_pse_conserves_total_strength_and_equals_one_sided_sum() {
    // σ = h, cutoff 5σ: the DESIGN §4.5 setting, about 520 neighbours per interior particle.
    let n = 2000;
    let c = cloud(Distribution::Uniform, n, 6);
    let pse = Pse::new(&c.alpha, c.h(), c.volume / n as f64);
    let cutoff = 5.0 * pse.sigma;
    let exchanged = pair_exchange(
        &c.positions,
        cutoff,
        Symmetry::Antisymmetric,
        Par::Rayon,
        |p, q, _d, r2| pse.exchange(p, q, r2),
    )
    .expect("valid input");
    let none = Images::none();
    let one_sided = pair_sum(
        &c.positions,
        &c.positions,
        &none,
        cutoff,
        Par::Rayon,
        |p, q, t, _d, r2| pse.term(p, q, t, r2),
    )
    .expect("valid input");
    let counts = count_pairs(&c.positions, &c.positions, &none, cutoff, Par::Rayon);
    let abs = pair_sum(
        &c.positions,
        &c.positions,
        &none,
        cutoff,
        Par::Rayon,
        |p, q, t, _d, r2| pse.term(p, q, t, r2).norm(),
    )
    .expect("valid input");
    // Both hold the same terms up to an exact sign (α_p − α_q = −(α_q − α_p) in IEEE arithmetic),
    // summed in other orders.
    assert_same_sum(&exchanged, &one_sided, &counts, &abs);

    // Every pair adds +v and −v exactly. The accumulation of out_i over n_i terms errs by at most
    // n_i ε Σ_q|v_iq|, and summing the N results by N ε Σ_i |out_i| ≤ N ε S, with S = Σ_i Σ_q |v_iq|:
    // |Σ_i out_i| ≤ (max n_i + N) ε S (first order, per component).
    let total_abs: f64 = abs.iter().sum();
    let n_max = *counts.iter().max().expect("non-empty");
    let tol = (n_max + n) as f64 * EPS * total_abs;
    let sum: Vec3 = exchanged.iter().sum();
    assert!(sum.amax() <= tol, "Σ dα = {sum:?}, bound {tol:e}");
    // A round-off statement, not a vacuous one: the bound is ~2500 ε of the gross exchange.
    assert!(tol <= 1e-12 * total_abs && total_abs > 0.0);
}

#[test]
fn symmetric_exchange_counts_each_pair_for_both_particles() {
    let s = scene(1500, 7);
    let none = Images::none();
    let with_self = count_pairs(&s.x, &s.x, &none, s.cutoff, Par::Rayon);
    let counts: Vec<usize> =
        pair_exchange(&s.x, s.cutoff, Symmetry::Symmetric, Par::Rayon, |_, _, _, _| 1usize).expect("valid input");
    let want: Vec<usize> = with_self.iter().map(|c| c - 1).collect();
    assert_eq!(counts, want);
    // A symmetric smooth function: Σ_{j ≠ i} η(r_ij²) against the one-sided sum minus its self term
    // η(0) (both sums hold the same terms; tolerance as in `assert_same_sum`, on the scalar).
    let density = pair_exchange(&s.x, s.cutoff, Symmetry::Symmetric, Par::Seq, |_, _, _, r2| {
        s.pse.eta(r2)
    })
    .expect("valid");
    let one_sided =
        pair_sum(&s.x, &s.x, &none, s.cutoff, Par::Seq, |_, _, _, _, r2| s.pse.eta(r2)).expect("valid input");
    for i in 0..s.x.len() {
        let want = one_sided[i] - s.pse.eta(0.0);
        let tol = 3.0 * with_self[i] as f64 * EPS * one_sided[i];
        assert!((density[i] - want).abs() <= tol, "{i}: {} vs {want}", density[i]);
    }
}

#[test]
fn exchange_calls_the_pair_function_once_per_pair_with_i_below_j() {
    let s = scene(600, 8);
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let ordered = pair_exchange(&s.x, s.cutoff, Symmetry::Symmetric, Par::Rayon, |i, j, d, r2| {
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        // d = x_i − x_j exactly, r² its squared norm.
        usize::from(i < j && d == s.x[i] - s.x[j] && r2.to_bits() == d.norm_squared().to_bits())
    })
    .expect("valid input");
    let neighbours = count_pairs(&s.x, &s.x, &Images::none(), s.cutoff, Par::Seq);
    let n_pairs: usize = neighbours.iter().map(|c| c - 1).sum::<usize>() / 2;
    assert_eq!(calls.into_inner(), n_pairs);
    assert_eq!(ordered, neighbours.iter().map(|c| c - 1).collect::<Vec<_>>());
}

#[test]
fn coincident_points() {
    let mut rng = SplitMix64::new(9);
    let mut x = vec![Vec3::new(0.3, 0.3, 0.3); 300];
    x.extend((0..50).map(|_| Vec3::new(rng.uniform(), rng.uniform(), rng.uniform())));
    let none = Images::none();
    let counts = count_pairs(&x, &x, &none, 0.1, Par::Rayon);
    assert_eq!(counts, brute(&x, &x, &none, 0.1, |_, _, _, _, _| 1usize));
    assert!(counts[..300].iter().all(|&c| c >= 300));
    let exchanged: Vec<usize> = pair_exchange(&x, 0.1, Symmetry::Symmetric, Par::Rayon, |_, _, _, _| 1).expect("ok");
    assert_eq!(exchanged, counts.iter().map(|c| c - 1).collect::<Vec<_>>());
    // The antisymmetric exchange of coincident equal particles is exactly zero.
    let zero: Vec<Vec3> = pair_exchange(&x[..300], 0.1, Symmetry::Antisymmetric, Par::Rayon, |i, j, _, _| {
        Vec3::new(1.0, 2.0, 3.0) * (j as f64 - i as f64)
    })
    .expect("ok");
    let sum: Vec3 = zero.iter().sum();
    // Integer-valued terms below 2^53 with integer partial sums: exact.
    assert_eq!(sum, Vec3::zeros());
}

#[test]
fn points_on_a_line_and_a_plane() {
    let mut rng = SplitMix64::new(10);
    let dir = Vec3::new(1.0, 2.0, 3.0).normalize();
    let line: Vec<Vec3> = (0..2000)
        .map(|_| Vec3::new(0.5, -1.0, 2.0) + dir * rng.uniform())
        .collect();
    let plane: Vec<Vec3> = (0..2000)
        .map(|_| Vec3::new(rng.uniform(), 7.0, rng.uniform()))
        .collect();
    let none = Images::none();
    for (x, cutoff) in [(&line, 2e-3), (&plane, 0.03)] {
        let counts = count_pairs(x, x, &none, cutoff, Par::Rayon);
        assert_eq!(counts, brute(x, x, &none, cutoff, |_, _, _, _, _| 1usize));
        assert!(counts.iter().any(|&c| c > 2));
        let exchanged: Vec<usize> =
            pair_exchange(x, cutoff, Symmetry::Symmetric, Par::Rayon, |_, _, _, _| 1).expect("ok");
        assert_eq!(exchanged, counts.iter().map(|c| c - 1).collect::<Vec<_>>());
    }
}

#[test]
fn empty_and_single_inputs() {
    let none = Images::none();
    let one = [Vec3::new(1.0, 2.0, 3.0)];
    let nothing: [Vec3; 0] = [];
    assert!(count_pairs(&nothing, &one, &none, 1.0, Par::Rayon).is_empty());
    assert_eq!(count_pairs(&one, &nothing, &none, 1.0, Par::Rayon), vec![0]);
    assert_eq!(count_pairs(&one, &one, &none, 1.0, Par::Rayon), vec![1]);
    let mirror = Images::mirror(Vec3::x(), Vec3::new(1.0, 0.0, 0.0)).expect("valid");
    // A source in the mirror plane meets its own image at distance 0: the self pair twice.
    assert_eq!(count_pairs(&one, &one, &mirror, 1.0, Par::Rayon), vec![2]);
    let empty: Vec<f64> =
        pair_exchange(&nothing, 1.0, Symmetry::Antisymmetric, Par::Rayon, |_, _, _, _| 1.0).expect("ok");
    assert!(empty.is_empty());
    let single: Vec<usize> = pair_exchange(&one, 1.0, Symmetry::Symmetric, Par::Rayon, |_, _, _, _| 1).expect("ok");
    assert_eq!(single, vec![0]);
}

#[test]
fn targets_without_neighbours_get_zero() {
    let s = scene(500, 11);
    let far: Vec<Vec3> = s.probes.iter().map(|p| p + Vec3::new(10.0, 0.0, 0.0)).collect();
    let rot = Images::rotational(3, Vec3::z(), Vec3::new(20.0, 0.0, 0.0)).expect("valid");
    let counts = count_pairs(&far, &s.x, &Images::none(), s.cutoff, Par::Rayon);
    assert!(counts.iter().all(|&c| c == 0));
    // With images far from the targets too (copies about 20 and 35 away).
    let counts = count_pairs(&far, &s.x, &rot, s.cutoff, Par::Rayon);
    assert_eq!(counts, brute(&far, &s.x, &rot, s.cutoff, |_, _, _, _, _| 1usize));
}

#[test]
fn huge_extent_with_a_tiny_cutoff() {
    // Two clusters 1e8 apart, cutoff 1e-3: a dense grid would need 1e33 cells; the cell list
    // stores only the occupied ones.
    let mut rng = SplitMix64::new(12);
    let far = Vec3::repeat(1e8);
    let x: Vec<Vec3> = (0..600)
        .map(|i| {
            let p = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 1e-2;
            if i % 2 == 0 { p } else { p + far }
        })
        .collect();
    let none = Images::none();
    let cutoff = 1e-3;
    let counts = count_pairs(&x, &x, &none, cutoff, Par::Rayon);
    assert_eq!(counts, brute(&x, &x, &none, cutoff, |_, _, _, _, _| 1usize));
    assert!(counts.iter().any(|&c| c > 1));
    let exchanged: Vec<usize> = pair_exchange(&x, cutoff, Symmetry::Symmetric, Par::Rayon, |_, _, _, _| 1).expect("ok");
    assert_eq!(exchanged, counts.iter().map(|c| c - 1).collect::<Vec<_>>());
    // Coordinates spanning the whole f64 range (the box extent itself overflows).
    let extreme = [
        Vec3::repeat(1.5e308),
        Vec3::repeat(-1.5e308),
        Vec3::new(1.5e308, -1.5e308, 0.0),
    ];
    assert_eq!(count_pairs(&extreme, &extreme, &none, 1.0, Par::Rayon), vec![1, 1, 1]);
    let exchanged: Vec<usize> =
        pair_exchange(&extreme, 1.0, Symmetry::Symmetric, Par::Seq, |_, _, _, _| 1).expect("ok");
    assert_eq!(exchanged, vec![0, 0, 0]);
    // Image copies near the end of the f64 range (a lattice reaching 1.6e308, turned by a rotation)
    // reach no target and leave the other pairs alone. (A lattice whose offsets overflow is
    // rejected by `Images::lattice` itself.)
    let lattice = Images::lattice(&[Vec3::new(8e307, 0.0, 0.0)], &[2]).expect("valid");
    let images = Images::rotational(4, Vec3::z(), Vec3::zeros())
        .expect("valid")
        .combine(&lattice);
    let near = &x[..300];
    let counts = count_pairs(near, near, &images, cutoff, Par::Rayon);
    assert_eq!(counts, brute(near, near, &images, cutoff, |_, _, _, _, _| 1usize));
}

#[test]
fn bad_input_gives_typed_errors_before_any_work() {
    let s = scene(100, 13);
    let none = Images::none();
    let never = |_: usize, _: usize, _: &Transform, _: Vec3, _: f64| -> f64 { panic!("called before validation") };
    let never_pair = |_: usize, _: usize, _: Vec3, _: f64| -> f64 { panic!("called before validation") };
    let mut bad = s.x.clone();
    bad[7].y = f64::NAN;
    assert_eq!(
        pair_sum(&bad, &s.x, &none, 0.1, Par::Rayon, never),
        Err(FmmError::NonFinite {
            what: Quantity::TargetPosition,
            index: 7
        })
    );
    bad[7].y = 0.5;
    bad[42].z = f64::NEG_INFINITY;
    assert_eq!(
        pair_sum(&s.x, &bad, &none, 0.1, Par::Rayon, never),
        Err(FmmError::NonFinite {
            what: Quantity::SourcePosition,
            index: 42
        })
    );
    assert_eq!(
        pair_exchange(&bad, 0.1, Symmetry::Antisymmetric, Par::Rayon, never_pair),
        Err(FmmError::NonFinite {
            what: Quantity::SourcePosition,
            index: 42
        })
    );
    for cutoff in [0.0, -0.1, f64::NAN, f64::INFINITY, 1e-200, 1e200] {
        let expect = |r: Result<Vec<f64>, FmmError>| match r {
            Err(FmmError::InvalidCutoff { value }) => assert!(value.to_bits() == cutoff.to_bits()),
            other => panic!("cutoff {cutoff}: {other:?}"),
        };
        expect(pair_sum(&s.x, &s.x, &none, cutoff, Par::Rayon, never));
        expect(pair_exchange(&s.x, cutoff, Symmetry::Symmetric, Par::Rayon, never_pair));
    }
    let message = FmmError::InvalidCutoff { value: -1.0 }.to_string();
    assert!(message.contains("-1") && message.contains("> 0"), "{message}");
}

#[test]
fn seq_and_rayon_are_bitwise_identical() {
    let s = scene(1500, 14);
    let rot = Images::rotational(5, Vec3::z(), Vec3::new(-0.1, -0.1, 0.0)).expect("valid");
    let images = rot.combine(&Images::mirror(Vec3::z(), Vec3::zeros()).expect("valid"));
    let term = |p: usize, q: usize, t: &Transform, _d: Vec3, r2: f64| s.pse.term(p, q, t, r2);
    let exchange = |p: usize, q: usize, _d: Vec3, r2: f64| s.pse.exchange(p, q, r2);
    let seq_sum = pair_sum(&s.x, &s.x, &images, s.cutoff, Par::Seq, term).expect("valid");
    let seq_exchange = pair_exchange(&s.x, s.cutoff, Symmetry::Antisymmetric, Par::Seq, exchange).expect("valid");
    for n_threads in [1, 2, 4] {
        pool(n_threads).install(|| {
            let sum = pair_sum(&s.x, &s.x, &images, s.cutoff, Par::Rayon, term).expect("valid");
            assert!(bitwise_eq(&sum, &seq_sum), "pair_sum, {n_threads} threads");
            let ex = pair_exchange(&s.x, s.cutoff, Symmetry::Antisymmetric, Par::Rayon, exchange).expect("valid");
            assert!(bitwise_eq(&ex, &seq_exchange), "pair_exchange, {n_threads} threads");
        });
    }
}

/// The weighted sums hand each pair w(r²) from one batched call per point, and the same r² the
/// unweighted sums pass: so they equal, bit for bit, the unweighted sums whose pair function
/// evaluates the same weight itself (`GaussianWeight::at` is the batch's arithmetic), with
/// images, for the exchange, and for 1, 2 and 4 threads.
#[test]
fn weighted_sums_equal_unweighted_sums_evaluating_the_weight_per_pair() {
    let s = scene(1500, 15);
    let rot = Images::rotational(3, Vec3::z(), Vec3::new(-0.1, -0.1, 0.0)).expect("valid");
    let w = GaussianWeight::core(s.pse.sigma).expect("valid core size");
    let alpha = &s.pse.alpha;
    let one_sided = |p: usize, q: usize, t: &Transform, d: Vec3, r2: f64, z: f64| {
        (t.pseudovector(alpha[q]) - alpha[p]) * (z * (1.0 + d.x)) + Vec3::repeat(r2)
    };
    let exchanged = |p: usize, q: usize, d: Vec3, r2: f64, z: f64| (alpha[q] - alpha[p]) * (z * d.y) + Vec3::repeat(r2);
    for images in [Images::none(), rot] {
        let want = pair_sum(&s.probes, &s.x, &images, s.cutoff, Par::Seq, |p, q, t, d, r2| {
            one_sided(p, q, t, d, r2, w.at(r2))
        })
        .expect("valid");
        for n_threads in [1, 2, 4] {
            let got = pool(n_threads).install(|| {
                pair_sum_weighted(&s.probes, &s.x, &images, s.cutoff, Par::Rayon, &w, one_sided).expect("valid")
            });
            assert!(bitwise_eq(&got, &want), "pair_sum_weighted, {n_threads} threads");
        }
    }
    let want = pair_exchange(&s.x, s.cutoff, Symmetry::Antisymmetric, Par::Seq, |p, q, d, r2| {
        exchanged(p, q, d, r2, w.at(r2))
    })
    .expect("valid");
    for n_threads in [1, 2, 4] {
        let got = pool(n_threads).install(|| {
            pair_exchange_weighted(&s.x, s.cutoff, Symmetry::Antisymmetric, Par::Rayon, &w, exchanged).expect("valid")
        });
        assert!(bitwise_eq(&got, &want), "pair_exchange_weighted, {n_threads} threads");
    }
}

/// The exchange with images against the one-sided sum over all copies (the PSE term, with its
/// Gaussian weight), for rotational copies that overlap the cloud, a mirror just below it and the
/// two combined: the same terms up to an exact sign (α_q − α_p = −(α_p − α_q) in IEEE arithmetic),
/// summed in other orders, so within `assert_same_sum`'s bound. Bitwise the same on 1, 2 and 4
/// threads, and with no images bitwise `pair_exchange_weighted`.
#[test]
fn exchange_with_images_equals_the_one_sided_sum_over_all_copies() {
    let s = scene(1500, 16);
    let w = GaussianWeight::core(s.pse.sigma).expect("valid core size");
    let coef = 2.0 * s.pse.nu / (s.pse.sigma * s.pse.sigma) * s.pse.volume;
    let alpha = &s.pse.alpha;
    let one_sided = |p: usize, q: usize, t: &Transform, _d: Vec3, _r2: f64, z: f64| {
        (t.pseudovector(alpha[q]) - alpha[p]) * (coef * z)
    };
    let exchanged = |p: usize, q: usize, t: Option<&Transform>, _d: Vec3, _r2: f64, z: f64| {
        (t.map_or(alpha[q], |t| t.pseudovector(alpha[q])) - alpha[p]) * (coef * z)
    };
    let rot = Images::rotational(3, Vec3::new(0.2, 0.1, 1.0), Vec3::new(0.2, 0.3, 0.0)).expect("valid");
    let mirror = Images::mirror(Vec3::z(), Vec3::new(0.0, 0.0, -0.05)).expect("valid");
    let both = rot.combine(&mirror);
    for images in [rot, mirror, both] {
        let want = pair_sum_weighted(&s.x, &s.x, &images, s.cutoff, Par::Rayon, &w, one_sided).expect("valid input");
        let counts = count_pairs(&s.x, &s.x, &images, s.cutoff, Par::Rayon);
        let abs: Vec<f64> = pair_sum_weighted(&s.x, &s.x, &images, s.cutoff, Par::Rayon, &w, |p, q, t, d, r2, z| {
            one_sided(p, q, t, d, r2, z).norm()
        })
        .expect("valid input");
        let image_pairs: usize = counts.iter().sum::<usize>()
            - count_pairs(&s.x, &s.x, &Images::none(), s.cutoff, Par::Rayon)
                .iter()
                .sum::<usize>();
        // Measured: 94 316 image pairs with the rotation, 463 with the mirror (the cutoff reaches
        // 0.11 into the cloud from 0.05 below it), 95 340 with both.
        assert!(
            image_pairs > 100,
            "the copies must reach the cloud: {image_pairs} pairs"
        );
        let seq = pair_exchange_with_images_weighted(
            &s.x,
            &images,
            s.cutoff,
            Symmetry::Antisymmetric,
            Par::Seq,
            &w,
            exchanged,
        )
        .expect("valid input");
        assert_same_sum(&seq, &want, &counts, &abs);
        for n_threads in [1, 2, 4] {
            let got = pool(n_threads).install(|| {
                pair_exchange_with_images_weighted(
                    &s.x,
                    &images,
                    s.cutoff,
                    Symmetry::Antisymmetric,
                    Par::Rayon,
                    &w,
                    exchanged,
                )
                .expect("valid input")
            });
            assert!(bitwise_eq(&got, &seq), "{n_threads} threads, {} copies", images.len());
        }
    }
    let plain = pair_exchange_weighted(
        &s.x,
        s.cutoff,
        Symmetry::Antisymmetric,
        Par::Rayon,
        &w,
        |p, q, d, r2, z| exchanged(p, q, None, d, r2, z),
    )
    .expect("valid input");
    let with_none = pair_exchange_with_images_weighted(
        &s.x,
        &Images::none(),
        s.cutoff,
        Symmetry::Antisymmetric,
        Par::Rayon,
        &w,
        exchanged,
    )
    .expect("valid input");
    assert!(bitwise_eq(&with_none, &plain));
}

/// GaussianWeight against libm: its exponential is within 2 ulp (kernel::special's exp_neg), the
/// amplitude and the product add one rounding each, so 4 ulp relative; and the two sides form the
/// exponent a = r²/(2σ²) with different roundings (r²·(0.5/σ²) against 0.5 r²/σ²), up to 2ε
/// relative in a, i.e. 2aε relative in e^(−a). So (4 + 2a)ε, for r from 0 to 37σ (plus
/// the smallest normal, for products that fall into the subnormals at σ = 1e100); 0 past the
/// subnormal cut; typed errors for a bad σ or amplitude.
#[test]
fn gaussian_weight_is_the_gaussian_core_to_a_few_ulps() {
    for sigma in [1e-100, 1e-3, 0.7, 1e100] {
        let w = GaussianWeight::core(sigma).expect("valid core size");
        let peak = (TAU * sigma * sigma).powf(-1.5);
        let rhos: Vec<f64> = (0..=3700).map(|k| k as f64 * 0.01).collect();
        let r2: Vec<f64> = rhos.iter().map(|rho| (rho * sigma) * (rho * sigma)).collect();
        let mut out = vec![0.0; r2.len()];
        w.weights(&r2, &mut out);
        for (k, (&r2, &got)) in r2.iter().zip(&out).enumerate() {
            let want = peak * (-0.5 * r2 / (sigma * sigma)).exp();
            let a = 0.5 * rhos[k] * rhos[k];
            assert!(
                (got - want).abs() <= (4.0 + 2.0 * a) * EPS * want + f64::MIN_POSITIVE,
                "σ {sigma:e}, ρ {}: {got:e} vs {want:e}",
                rhos[k]
            );
            assert_eq!(got.to_bits(), w.at(r2).to_bits());
        }
    }
    let w = GaussianWeight::new(1.0, 2.0).expect("valid");
    assert_eq!(w.at(0.0).to_bits(), 2.0f64.to_bits());
    assert_eq!(w.at(2.0 * 709.0).to_bits(), 0.0f64.to_bits());
    for sigma in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-160] {
        assert!(
            matches!(
                GaussianWeight::new(sigma, 1.0),
                Err(FmmError::InvalidCoreSize { index: 0, .. })
            ),
            "σ = {sigma}"
        );
    }
    assert!(matches!(
        GaussianWeight::new(1.0, f64::NAN),
        Err(FmmError::InvalidWeightAmplitude { .. })
    ));
    // The core's amplitude overflows below σ ≈ 1e-103: an error naming the fix, not infinite weights.
    let message = GaussianWeight::core(1e-110)
        .expect_err("overflowing amplitude")
        .to_string();
    assert!(message.contains("amplitude") && message.contains("finite"), "{message}");
}

//! Tolerance mode: the user asks for an accuracy, the engine picks the expansion order p, the
//! opening angle θ and the leaf size that reach it at the least predicted time.
//!
//! * **Error model.** For the θ criterion the M2L truncation error falls geometrically in p at a
//!   rate set by θ, so the relative L2 error of each output q (u, ∇u) is modelled as
//!   ln ε_q = a_q + b_q x with x = (p − 2) ln θ. The shift by 2 orders is measured: at fixed p the
//!   error depends on θ more weakly than the worst-case bound θ^(p+1) (p = 5, θ = 0.4 and p = 6,
//!   θ = 0.5 give the same 4e-4 at N = 1e5), while at fixed θ it falls by about θ per order. The
//!   prior (a_u = −6.5, a_∇u = −4, b = 1.1) is pessimistic for smooth strengths; every evaluation measures the error on a random sample of targets against the
//!   direct sum, and (a_q, b_q) are refitted by least squares on the recent measurements.
//! * **Cost model.** The numbers of P2P pairs and M2L translations of every (θ, leaf) candidate are
//!   counted by a dry dual-tree walk (no arithmetic) over one fine tree, whose cells with at most L
//!   points stand in for the leaves of the tree with leaf size L (the trees split at the same bounding
//!   box centres, so this is exact). One walk serves all 20 candidates at once (it visits each
//!   pair of cells once for all the candidates that reach it), and translations are binned by
//!   comparing ρ² with precomputed edges. Beyond 150 000 targets the walk counts a systematic
//!   sample of them, every k-th cell of a fine cover, and scales it (`dry_walk_weights`; within
//!   8.2 % of the full counts in the test, 12–17 % less first-call time at N = 1e6, 1e-3). Per-pair and
//!   per-term costs come from a microbenchmark of the real P2P and M2L kernels on this machine.
//! * **Control.** The cheapest candidate whose predicted error is below ε/`choose_margin` is run; the
//!   result is accepted when the sampled error is below ε/`accept_margin`, otherwise the model is
//!   refitted and the next candidate run (at most `max_tries`; when all of them miss ε, the
//!   try with the smallest estimate is returned, `met = false`). Both margins are 2: the accept
//!   margin covers the sampled estimate's error (the trade study's own 500-target errors were
//!   up to 1.7× the estimate), and a choice aimed lower than the acceptance test only buys a more
//!   accurate, slower setting (ε/3 cost up to 2.9× the best fixed setting at N = 10⁴;
//!   validation/README.md). A candidate replacing an accepted setting must be predicted below
//!   ε/3 (`REEXPLORE_MARGIN`), since a failed re-exploration costs a second evaluation, and it
//!   replaces it only when its check passes below ε/3 too (its result is returned either way);
//!   no prediction falls below an error measured at the same order and θ. After a
//!   failed try the model's predictions are scaled for the rest of the call by the factor it
//!   missed by, so a sudden rise of the error is met in one more try rather than one order at a
//!   time. The choice is kept for the next call
//!   (time steps of a slowly changing cloud), re-explored when a cheaper candidate is predicted to
//!   suffice and recounted when the numbers of sources or targets change by more than 25 %.
//! * **Settled calls.** A call that repeats the setting the previous checked call accepted checks
//!   `n_check_settled` = 128 targets (plus 64 risky ones) instead of 512, and its estimate averages
//!   the relative squared errors of the recent checks of that setting (≥ 512 uniform targets in
//!   all). Its own small-sample estimate must pass too; if it or the average fails, the same
//!   evaluation is checked in full before the setting is given up. At N = 10⁴ the full check
//!   (768 × 10⁴ pairs with the risky stratum) cost as much as the evaluation itself, and even the
//!   settled 192 targets took 7 ms beside a 38 ms evaluation, so a settled check is cut further
//!   (to at least 32 uniform targets) when its predicted time exceeds `settled_check_budget`
//!   (10 %) of the evaluation's: at N = 10⁴, ε = 1e-3 that left 34 (helix, σ/h = 0.5) to 114
//!   (sheet, σ/h = 4) uniform targets and made the settled calls 0–12 % faster.
//! * **Singular switch.** Every candidate carries `singular_tol` = ε/10 (`SINGULAR_TOL_SHARE`):
//!   particle pairs and cell pairs far enough apart for the singular kernel to be within ε/10 of
//!   the mollified one per pair take it (5.5σ instead of 8σ for the Gaussian at ε = 1e-3), and
//!   the checks measure that with the rest of the error.
//!
//! The sampled error is a statistical estimate: per-target errors are heavy-tailed (a few targets next
//! to the θ-criterion's worst cases carry much of the norm), so a 256-target estimate was seen 2× low
//! on the helix. With n_check = 512 and `accept_margin` = 2 every one of the 27 test cases of
//! `tests/tolerance.rs` meets ε; the check costs n_check·N pair evaluations (10–50 % of the
//! FMM's own pair count at N = 10⁴–10⁶ and 1e-3, hence the smaller check on settled calls).
//!
//! **Limit at tight ε.** The error model is geometric in p, but the mollified M2L between cells a
//! few σ apart has a floor at p = [`MAX_ORDER`]: at N = 3000, uniform, σ = h, (20, 0.3, leaf 32)
//! stalls at a ∇u error of 2.4e-10 while leaf 64 (nearly all direct) reaches 2.3e-14. When no
//! candidate is predicted to meet ε (below about 1e-10) the choice falls back to the cheapest
//! candidate at `MAX_ORDER` not yet failed, and when every try misses ε the best one is returned
//! (`met = false`).
//!
//! **Risky stratum.** The worst tail comes from translations with the kernel's own (mollified)
//! tensor between cells whose radii add up to more than a core size
//! (`traversal::RISK_CORES`): at the MAC's worst separations that series converges more slowly
//! than the singular one. On the helix at σ/h = 0.5, for example, 10 of 10⁴ targets carried 87 %
//! of the squared ∇u error, and a uniform sample missed them. The traversal marks those targets.
//! When they are at most half of all targets, n_check/2 more check targets are drawn from them,
//! and the error is estimated by stratified sampling (`stratified_estimate`).

use std::time::Instant;

use rayon::prelude::{IntoParallelRefIterator, ParallelIterator};

use crate::direct::{PairMode, PointField, SourceSoa, p2p};
use crate::error::ParamError;
use crate::evaluate::{MIN_TASKS, Stats};
use crate::expansion::derivatives::{TENSOR_LANES, TensorLanesScratch, scaled_derivative_tensors_to_order_into};
use crate::expansion::multi_index::n_coefficients;
use crate::expansion::operators::m2l_lanes_to_order;
use crate::expansion::{Coef, MultiIndexTable};
use crate::geom::Vec3;
use crate::kernel::{Kernel, Output};
use crate::params::{FmmParams, MAX_ORDER, Par};
use crate::sources::{Field, Sources};
use crate::testing::SplitMix64;
use crate::traversal::{THETA_CAP, cell_switches, order_for_log_ratio};
use crate::tree::{Octree, TreeLimits, task_roots, task_roots_with};

/// How accurate an evaluation must be.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Accuracy {
    /// Fixed order, θ and leaf size.
    Fixed(FmmParams),
    /// Relative L2 errors of u (and ∇u when asked) at most this value, as estimated on a sample.
    ///
    /// The setting is chosen by a cost model calibrated on this machine's timings, so two runs, or
    /// two evaluators in one run, may choose different settings: their results then agree to
    /// within the tolerance, not bitwise. For a bitwise repeatable run, pass the setting a
    /// tolerance-mode call reported (`Stats::params`) as [`Accuracy::Fixed`].
    Tolerance(f64),
}

/// Settings of tolerance mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TuneConfig {
    /// Targets checked against the direct sum after each evaluation that chooses a setting (at
    /// least [`MIN_CHECK`]).
    pub n_check: usize,
    /// Targets checked on a settled call: one that repeats the setting the previous checked call
    /// accepted. Its relative squared errors are averaged with those of the previous checks of
    /// that setting (weighted by their sample sizes, up to `n_check` uniform targets), so the
    /// estimate rests on as many targets as a full check at a quarter of the cost. The call's
    /// own small-sample estimate must pass too, so that a jump in the error is not averaged away;
    /// when either fails, the same evaluation gets a full check before the setting is rejected.
    /// [`MIN_CHECK`]`..=n_check`.
    pub n_check_settled: usize,
    /// A settled call checks fewer than `n_check_settled` targets (but at least 32) when checking
    /// them would cost more than this fraction of the evaluation's predicted time. The check's
    /// cost per target is a direct sum over all sources, so it grows with N like the evaluation
    /// itself, but the evaluation's cost per target is smallest at small N: at N = 10⁴ the 192
    /// targets (with the risky stratum) took 7 ms beside a 38 ms evaluation, at N = 10⁵ 6 %.
    pub settled_check_budget: f64,
    /// Candidates must be predicted below ε / `choose_margin` (finite, ≥ 1).
    pub choose_margin: f64,
    /// A result is accepted when its sampled error is below ε / `accept_margin` (finite, ≥ 1).
    pub accept_margin: f64,
    /// Evaluations per call at most, 1..=[`MAX_TRIES`] (when every one misses ε, the one with the
    /// smallest estimated error is returned, with `met = false`).
    pub max_tries: usize,
    /// Check every `check_every`-th call only (1 = every call, at least 1); unchecked calls reuse
    /// the choice.
    pub check_every: usize,
    /// Parallel mode of the evaluations and checks.
    pub par: Par,
}

/// Fewest targets of a full check ([`TuneConfig::n_check`]): below this a sample says little about
/// a heavy-tailed error (even 256 targets were seen 2× low, see the module doc), and with none at
/// all the estimate is of nothing (`n_check = 0` reported 6e-11 against true errors of 1e-6).
pub const MIN_CHECK: usize = MIN_SETTLED_CHECK;

/// Most evaluations of one call ([`TuneConfig::max_tries`]): each is a full FMM evaluation and
/// its check, and a call that has not met ε after a few tries (the default is 4) is better given
/// a larger ε or fixed parameters.
pub const MAX_TRIES: usize = 32;

impl TuneConfig {
    /// Checks every field; returns the first problem.
    ///
    /// `n_check` in [`MIN_CHECK`]`..`, `n_check_settled` in [`MIN_CHECK`]`..=n_check`,
    /// `settled_check_budget` finite and ≥ 0, `choose_margin` and `accept_margin` finite and ≥ 1
    /// (a margin below 1 would accept, or aim at, an estimate above ε), `max_tries` in
    /// `1..=`[`MAX_TRIES`], `check_every` ≥ 1.
    pub fn validate(&self) -> Result<(), ParamError> {
        let count = |field, value: usize, min, max, hint| {
            if (min..=max).contains(&value) {
                Ok(())
            } else {
                Err(ParamError::InvalidTuneCount {
                    field,
                    value,
                    min,
                    max,
                    hint,
                })
            }
        };
        let factor = |field, value: f64, min: f64, hint| {
            if value.is_finite() && value >= min {
                Ok(())
            } else {
                Err(ParamError::InvalidTuneFactor {
                    field,
                    value,
                    min,
                    hint,
                })
            }
        };
        count(
            "n_check",
            self.n_check,
            MIN_CHECK,
            usize::MAX,
            "the targets checked against the direct sum; the default is 512",
        )?;
        count(
            "n_check_settled",
            self.n_check_settled,
            MIN_CHECK,
            self.n_check,
            "a settled call's check, at most n_check; the default is 128",
        )?;
        factor(
            "settled_check_budget",
            self.settled_check_budget,
            0.0,
            "the settled check's share of the evaluation time; the default is 0.1",
        )?;
        factor(
            "choose_margin",
            self.choose_margin,
            1.0,
            "candidates are predicted below eps / choose_margin; the default is 2",
        )?;
        factor(
            "accept_margin",
            self.accept_margin,
            1.0,
            "results are accepted below eps / accept_margin; the default is 2",
        )?;
        count(
            "max_tries",
            self.max_tries,
            1,
            MAX_TRIES,
            "evaluations per call at most; the default is 4",
        )?;
        count(
            "check_every",
            self.check_every,
            1,
            usize::MAX,
            "1 checks every call, k every k-th; the default is 1",
        )
    }
}

impl Default for TuneConfig {
    fn default() -> Self {
        Self {
            n_check: 512,
            n_check_settled: 128,
            settled_check_budget: 0.1,
            choose_margin: 2.0,
            accept_margin: 2.0,
            max_tries: 4,
            check_every: 1,
            par: Par::Rayon,
        }
    }
}

/// The estimated achieved accuracy of one evaluation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ErrorEstimate {
    /// Relative L2 error of u on the sampled targets.
    pub err_u: f64,
    /// Relative L2 error (Frobenius) of ∇u, when the gradient was computed.
    pub err_gradu: Option<f64>,
    /// Number of targets checked in this call (0: this call was not checked and repeats the
    /// last estimate).
    pub n_check: usize,
    /// Number of checked targets behind the estimate: this call's, plus on a settled call those of
    /// the previous checks of the same setting ([`TuneConfig::n_check_settled`]).
    pub n_pooled: usize,
    /// Whether the estimate is below the tolerance.
    pub met: bool,
    /// FMM evaluations this call needed.
    pub tries: usize,
    /// Time of the direct check (s).
    pub t_check_s: f64,
}

impl ErrorEstimate {
    /// The larger of the two errors; +∞ when either is NaN (an estimate that failed must not
    /// pass for a met tolerance: `f64::max` would drop the NaN).
    pub fn max(&self) -> f64 {
        let g = self.err_gradu.unwrap_or(0.0);
        if self.err_u.is_nan() || g.is_nan() {
            f64::INFINITY
        } else {
            self.err_u.max(g)
        }
    }
}

const THETAS: [f64; N_THETAS] = [0.3, 0.4, 0.5, 0.6, 0.7];
const N_THETAS: usize = 5;
const LEAVES: [usize; N_LEAVES] = [32, 64, 128, 256];
const N_LEAVES: usize = 4;
/// The dry walk's candidates, θ-major: walk i·N_LEAVES + k is (THETAS\[i\], LEAVES\[k\]).
const N_WALKS: usize = N_THETAS * N_LEAVES;
/// Prior (a_u, a_∇u) and b: fitted to the N = 1e5 bench rows of validation/README.md for smooth
/// strengths (b ≈ 1.1, a_∇u ≈ −4.9 … −5.6), with a made about 2.5× pessimistic; for white-noise
/// strengths the prior is optimistic, which costs one more try on the first call.
const PRIOR_A: [f64; 2] = [-6.5, -4.0];
const PRIOR_B: f64 = 1.1;
const B_RANGE: (f64, f64) = (0.4, 2.0);
const RECORDS_KEPT: usize = 12;
/// A cheaper candidate replaces the accepted setting only below this fraction of its cost.
const SWITCH_GAIN: f64 = 0.85;
/// While an accepted setting exists, a candidate replacing it must be predicted below
/// ε / (`choose_margin` · REEXPLORE_MARGIN). A failed re-exploration costs a whole second
/// evaluation in that call, a successful one saves 15–50 %; at N = 1e5, uniform, σ = h, 1e-3, ε/2
/// made three calls in a row try a cheaper setting that failed (10, 0.7 at 2× the predicted
/// error, then 8, 0.6 just above ε/2).
const REEXPLORE_MARGIN: f64 = 1.5;
/// The share of ε given to the singular switch ([`FmmParams::singular_tol`] = ε/10): a particle
/// pair taken as singular differs from the kernel's by at most a tenth of ε of its own
/// contribution, which the direct checks measure with the rest of the error. For the Gaussian it
/// moves the switch from 8σ to 5.5σ at ε = 1e-3 and to 6.8σ at 1e-6 (N = 1e5, uniform, σ = h, p 7,
/// θ 0.5, leaf 64: 14 % faster, the errors equal to 4 digits; validation/README.md).
const SINGULAR_TOL_SHARE: f64 = 0.1;
const FLOOR: f64 = 1e-16;
/// Fewest uniform targets of a settled call's own check (its drift alarm; the pooled estimate
/// always rests on at least `n_check` targets).
const MIN_SETTLED_CHECK: usize = 32;

/// One measured evaluation.
#[derive(Clone, Copy, Debug)]
struct Record {
    x: f64,
    ln_err: [f64; 2],
    has_gradient: bool,
}

/// Bins of the M2L histogram over l = ln θ / ln ρ ∈ [0, 1] (the per-pair order of the traversal).
const L_BINS: usize = 32;

/// Dry-walk counts of one (θ, leaf) candidate.
#[derive(Clone, Copy, Debug)]
struct Counts {
    theta: f64,
    leaf: usize,
    /// M2L translations by bin of l = ln θ / ln ρ (each translates at the order of its bin).
    m2l: [f64; L_BINS],
    /// Those of them with the singular tensor, which run on harmonic coefficients.
    m2l_harmonic: [f64; L_BINS],
    pairs: f64,
    cells: f64,
}

impl Counts {
    /// (multiply-adds per channel, tensor operations) of this candidate's M2L at order p, each
    /// bin at the order of its upper edge (the conservative side).
    fn m2l_work(&self, order: usize) -> (f64, f64) {
        self.m2l
            .iter()
            .zip(&self.m2l_harmonic)
            .enumerate()
            .fold((0.0, 0.0), |(terms, tensor), (i, (&n, &nh))| {
                let q = order_for_log_ratio(order, (i + 1) as f64 / L_BINS as f64);
                (
                    terms + (n - nh) * m2l_term_count(q) as f64 + nh * harmonic_m2l_term_count(q) as f64,
                    tensor + n * (n_coefficients(q) * (q + 1)) as f64,
                )
            })
    }

    fn n_m2l(&self) -> f64 {
        self.m2l.iter().sum()
    }
}

/// Measured unit costs (s) on this machine: the microbenchmark's, times the ratios of measured to
/// predicted thread time of the real evaluations (cache misses and gathers the microbenchmark
/// does not see).
#[derive(Clone, Copy, Debug)]
struct UnitCosts {
    pair: f64,
    m2l_term: f64,
    tensor_term: f64,
    near_scale: f64,
    far_scale: f64,
}

/// The state of tolerance mode, kept by the evaluator between calls.
#[derive(Clone, Debug)]
pub(crate) struct Tuner {
    pub eps: f64,
    pub config: TuneConfig,
    records: Vec<Record>,
    counts: Vec<Counts>,
    counted_for: (usize, usize, bool),
    costs: Option<(UnitCosts, bool)>,
    good: Option<FmmParams>,
    failed: Vec<FmmParams>,
    calls: u64,
    last: Option<ErrorEstimate>,
    /// The checks of the recent calls that accepted the setting `.0`, oldest first.
    pool: Option<(FmmParams, Vec<PooledCheck>)>,
    /// Factor (≥ 1) on the model's predictions for the rest of the current call: after a failed
    /// try, the refitted model times `bias` reproduces that try's sampled error, so the next
    /// candidate is chosen as if the model erred everywhere as it did there.
    bias: f64,
}

/// A scene as the tuner sees it.
pub(crate) struct Problem<'a> {
    pub sources: &'a Sources<'a>,
    pub targets: &'a [Vec3],
    pub output: Output,
    pub max_depth: usize,
}

impl Tuner {
    pub fn new(eps: f64, config: TuneConfig) -> Self {
        Self {
            eps,
            config,
            records: Vec::new(),
            counts: Vec::new(),
            counted_for: (0, 0, false),
            costs: None,
            good: None,
            failed: Vec::new(),
            calls: 0,
            last: None,
            pool: None,
            bias: 1.0,
        }
    }

    /// Runs `evaluate` with chosen parameters until the sampled error meets the tolerance.
    pub fn run<K: Kernel>(
        &mut self,
        kernel: &K,
        problem: &Problem<'_>,
        mut evaluate: impl FnMut(FmmParams, &mut Field) -> (Stats, Vec<u32>),
        field: &mut Field,
    ) -> Result<(Stats, ErrorEstimate), crate::FmmError> {
        self.calls += 1;
        let gradient = problem.output.has_gradient();
        let check_now = self.good.is_none() || (self.calls - 1).is_multiple_of(self.config.check_every.max(1) as u64);
        if !check_now && let Some(params) = self.good {
            let (stats, _) = evaluate(params, field);
            let mut est = self.last.unwrap_or_default();
            est.n_check = 0;
            est.tries = 1;
            est.t_check_s = 0.0;
            return Ok((stats, est));
        }
        self.refresh_counts(kernel, problem);
        self.bias = 1.0;
        let n_targets = problem.targets.len();
        // A settled call repeats the setting whose checks are pooled: it checks fewer targets.
        let settled = self.good.filter(|g| self.pool.as_ref().is_some_and(|(p, _)| p == g));
        let mut size = match settled {
            Some(g) => self.settled_size(&g, gradient, problem.sources.len()),
            None => self.config.n_check,
        };
        let t0 = Instant::now();
        let mut sample = self.sample(n_targets, size, 0);
        let mut reference = direct_reference(kernel, problem, &sample, self.config.par)?;
        let mut t_check = t0.elapsed().as_secs_f64();
        let mut tries = 0;
        // The failed try with the smallest estimate so far, returned if the tries run out and
        // the last one is worse (a tight ε can fail every candidate, the last not the best).
        let mut best: Option<(Stats, ErrorEstimate, Field)> = None;
        loop {
            tries += 1;
            let params = self.choose(gradient, problem.max_depth);
            let (stats, risky) = evaluate(params, field);
            self.calibrate_costs(&stats);
            let t1 = Instant::now();
            let mut sums = self.check_sums(kernel, problem, field, (&sample, &reference), &risky, size, tries)?;
            let mut est = sums.estimate(&risky, n_targets, gradient);
            let own_fails = est.max() * self.config.accept_margin > self.eps;
            let previous = match &self.pool {
                Some((p, old)) if settled == Some(params) && *p == params => &old[..],
                _ => &[],
            };
            let mut own = PooledCheck::of(&est, sums.n_uniform);
            let pooled = own.pooled_with(previous);
            est.err_u = pooled.err_u;
            est.err_gradu = pooled.err_gradu;
            est.n_pooled = pooled.n_pooled;
            let pooled_fails = est.max() * self.config.accept_margin > self.eps;
            if size < self.config.n_check && (own_fails || pooled_fails || pooled.n_uniform < self.config.n_check) {
                // A full check of this evaluation, added to the small one: when the pooled or
                // the call's own estimate fails (a drift, or a small sample that hit the tail),
                // before the setting is given up; and when the evaluation is not the settled
                // setting (a cheaper candidate tried on re-exploration), so has no pool.
                size = self.config.n_check;
                sample = self.sample(n_targets, size, 1);
                reference = direct_reference(kernel, problem, &sample, self.config.par)?;
                let full = self.check_sums(kernel, problem, field, (&sample, &reference), &risky, size, tries + 16)?;
                sums = sums.add(&full);
                est = sums.estimate(&risky, n_targets, gradient);
                own = PooledCheck::of(&est, sums.n_uniform);
            }
            est.tries = tries;
            t_check += t1.elapsed().as_secs_f64();
            est.t_check_s = t_check;
            self.record(params, &est, gradient);
            let accepted = est.max() * self.config.accept_margin <= self.eps;
            est.met = est.max() <= self.eps;
            if accepted {
                // A candidate replaces the accepted setting only when it passes as clearly as it
                // was predicted to (below ε/3): one at the edge of ε/2 would fail a later call's
                // fresh sample about every other time, at the price of a second evaluation each
                // (seen at N = 1e5, uniform, σ = h, 1e-3: 8, 0.6 at 4.8e-4, then 5.6e-4). Its
                // result is returned all the same: it met the acceptance test.
                let clear = est.max() * self.config.accept_margin * REEXPLORE_MARGIN <= self.eps;
                let adopt = match self.good {
                    None => true,
                    Some(g) if g == params => true,
                    Some(g) => clear && self.cost_of(&g, gradient) >= self.cost_of(&params, gradient),
                };
                if adopt {
                    self.good = Some(params);
                    self.pool_add(params, own);
                } else {
                    // Not re-explored again: its error is now known to be at the edge.
                    self.failed.push(params);
                }
            } else {
                // A drift (new strengths, a changed cloud) can put the error far above a fit
                // that still averages the earlier calls' checks; without the bias the next tries
                // would creep up one order at a time and could run out (`max_tries`).
                let predicted = self.model(params.order, params.theta, gradient);
                if predicted > 0.0 && est.max() > predicted && est.max().is_finite() {
                    self.bias *= est.max() / predicted;
                }
                self.failed.push(params);
                if self.good == Some(params) {
                    self.good = None;
                }
                // A failed check was a full one (a small one that fails is widened above), so
                // the next candidate is checked on that full sample. A failed re-exploration
                // leaves the settled setting's pool alone.
                if self.pool.as_ref().is_some_and(|(p, _)| *p == params) {
                    self.pool = None;
                }
            }
            if accepted {
                self.last = Some(est);
                return Ok((stats, est));
            }
            if tries >= self.config.max_tries.max(1) {
                let (stats, est) = match best.filter(|b| b.1.max() <= est.max()) {
                    Some((b_stats, mut b_est, b_field)) => {
                        *field = b_field;
                        b_est.tries = tries;
                        b_est.t_check_s = est.t_check_s;
                        (b_stats, b_est)
                    }
                    None => (stats, est),
                };
                self.last = Some(est);
                return Ok((stats, est));
            }
            if best.as_ref().is_none_or(|b| est.max() < b.1.max()) {
                best = Some((stats, est, field.clone()));
            }
        }
    }

    /// The check of one evaluation: squared errors at the uniform `sample` (with its direct
    /// `reference`) and, when the risky set is small enough, at `size / 2` targets drawn from it.
    #[allow(clippy::too_many_arguments)]
    fn check_sums<K: Kernel>(
        &self,
        kernel: &K,
        problem: &Problem<'_>,
        field: &Field,
        (sample, reference): (&[usize], &Field),
        risky: &[u32],
        size: usize,
        salt: usize,
    ) -> Result<CheckSums, crate::FmmError> {
        let gradient = problem.output.has_gradient();
        Ok(match self.risky_sample(risky, problem.targets.len(), size, salt) {
            Some(extra) => {
                let extra_reference = direct_reference(kernel, problem, &extra, self.config.par)?;
                let strata = Strata {
                    risky,
                    extra: &extra,
                    extra_reference: &extra_reference,
                };
                CheckSums::of(field, sample, reference, Some(&strata), gradient)
            }
            None => CheckSums::of(field, sample, reference, None, gradient),
        })
    }

    /// Uniform targets of a settled call's check: `n_check_settled`, or fewer when their direct
    /// sums (with the risky stratum's half as many again, over all `n_sources`) would take more
    /// than `settled_check_budget` of the predicted time of evaluating `params`; at least
    /// [`MIN_SETTLED_CHECK`]. Both times are the calibrated predictions of the cost model (thread
    /// time per pair, the same P2P kernel), so the size does not follow the machine's noise.
    fn settled_size(&self, params: &FmmParams, gradient: bool, n_sources: usize) -> usize {
        let most = self.config.n_check_settled.clamp(1, self.config.n_check.max(1));
        let Some((u, _)) = self.costs else {
            return most;
        };
        let per_target = 1.5 * n_sources as f64 * u.pair * u.near_scale;
        let affordable = self.config.settled_check_budget * self.cost_of(params, gradient) / per_target;
        if !(affordable.is_finite() && affordable >= 0.0) {
            return most;
        }
        (affordable as usize).clamp(MIN_SETTLED_CHECK.min(most), most)
    }

    /// Adds an accepted check of `params` to the pool (a new pool for a new setting), keeping the
    /// newest checks that hold at least `n_check` uniform targets.
    fn pool_add(&mut self, params: FmmParams, check: PooledCheck) {
        match &mut self.pool {
            Some((p, list)) if *p == params => list.push(check),
            _ => self.pool = Some((params, vec![check])),
        }
        if let Some((_, list)) = &mut self.pool {
            let mut total: usize = list.iter().map(|c| c.n_uniform).sum();
            while list.len() > 1 && total - list[0].n_uniform >= self.config.n_check {
                total -= list[0].n_uniform;
                list.remove(0);
            }
        }
    }

    /// `m` sampled target indices: a fresh seeded draw each call (and `salt`), so repeated calls
    /// see new targets.
    fn sample(&self, n_targets: usize, m: usize, salt: u64) -> Vec<usize> {
        let m = m.min(n_targets);
        if m == n_targets {
            return (0..n_targets).collect();
        }
        let mut rng = SplitMix64::new(0x7013_u64 ^ self.calls.wrapping_mul(0x9E37_79B9) ^ salt << 48);
        (0..m).map(|_| (rng.next_u64() % n_targets as u64) as usize).collect()
    }

    /// A second sample of `size / 2` targets drawn from the risky set (caller's indices,
    /// ascending), when that set is non-empty and at most half of all targets: a larger set is
    /// already well covered by the uniform sample.
    fn risky_sample(&self, risky: &[u32], n_targets: usize, size: usize, salt: usize) -> Option<Vec<usize>> {
        if risky.is_empty() || 2 * risky.len() > n_targets {
            return None;
        }
        let m = (size / 2).max(1);
        if m >= risky.len() {
            return Some(risky.iter().map(|&i| i as usize).collect());
        }
        let mut rng = SplitMix64::new(0x51A7_u64 ^ self.calls.wrapping_mul(0x9E37_79B9) ^ (salt as u64) << 40);
        Some(
            (0..m)
                .map(|_| risky[(rng.next_u64() % risky.len() as u64) as usize] as usize)
                .collect(),
        )
    }

    fn record(&mut self, params: FmmParams, est: &ErrorEstimate, gradient: bool) {
        let ln = |e: f64| e.max(FLOOR).ln();
        self.records.push(Record {
            x: model_x(params.order, params.theta),
            ln_err: [ln(est.err_u), ln(est.err_gradu.unwrap_or(FLOOR))],
            has_gradient: gradient,
        });
        if self.records.len() > RECORDS_KEPT {
            self.records.remove(0);
        }
    }

    /// Fitted (a, b) of output `q` (0 = u, 1 = ∇u).
    fn fit(&self, q: usize) -> (f64, f64) {
        let pts: Vec<(f64, f64)> = self
            .records
            .iter()
            .filter(|r| q == 0 || r.has_gradient)
            .map(|r| (r.x, r.ln_err[q]))
            .collect();
        if pts.is_empty() {
            return (PRIOR_A[q], PRIOR_B);
        }
        let n = pts.len() as f64;
        let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
        let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
        let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let b = if sxx > 0.25 {
            (sxy / sxx).clamp(B_RANGE.0, B_RANGE.1)
        } else {
            PRIOR_B
        };
        (my - b * mx, b)
    }

    /// The fitted model's error at (order, θ), times the current call's [`bias`](Self::bias).
    fn model(&self, order: usize, theta: f64, gradient: bool) -> f64 {
        let x = model_x(order, theta);
        let (au, bu) = self.fit(0);
        let mut e = (au + bu * x).exp();
        if gradient {
            let (ag, bg) = self.fit(1);
            e = e.max((ag + bg * x).exp());
        }
        e * self.bias
    }

    /// The predicted error at (order, θ): the model, but never below an error measured at the
    /// same order and θ among the recent records (the leaf size hardly changes the error, and a
    /// straight-line fit through several settings can pass below one of them: at N = 1e5 it
    /// predicted 8, 0.6 below ε/3 right after a check had measured it at ε/2).
    fn predict(&self, order: usize, theta: f64, gradient: bool) -> f64 {
        let x = model_x(order, theta);
        let measured = self
            .records
            .iter()
            .filter(|r| (r.x - x).abs() <= 1e-12 * x.abs().max(1.0))
            .map(|r| {
                if gradient && r.has_gradient {
                    r.ln_err[0].max(r.ln_err[1])
                } else {
                    r.ln_err[0]
                }
            })
            .fold(f64::NEG_INFINITY, f64::max);
        self.model(order, theta, gradient).max(measured.exp())
    }

    /// The cheapest candidate predicted to meet ε / choose_margin (ε / (choose_margin ·
    /// [`REEXPLORE_MARGIN`]) to replace an accepted setting; the most accurate one if none).
    fn choose(&self, gradient: bool, max_depth: usize) -> FmmParams {
        let target = match self.good {
            Some(_) => self.eps / (self.config.choose_margin * REEXPLORE_MARGIN),
            None => self.eps / self.config.choose_margin,
        };
        let mut best: Option<(f64, FmmParams)> = None;
        // The accepted setting's θ and leaf at the lowest order predicted to meet the target.
        let mut good_lowered: Option<FmmParams> = None;
        for c in &self.counts {
            for order in 0..=MAX_ORDER {
                let params = FmmParams {
                    order,
                    theta: c.theta,
                    leaf_size: c.leaf,
                    max_depth,
                    singular_tol: Some(self.singular_tol()),
                    par: self.config.par,
                };
                if self.failed.contains(&params) || self.predict(order, c.theta, gradient) > target {
                    continue;
                }
                let cost = self.cost(c, order, gradient);
                if self.good.is_some_and(|g| same_candidate(c, &g) && order < g.order) {
                    good_lowered = Some(params);
                }
                if best.is_none_or(|(b, _)| cost < b) {
                    best = Some((cost, params));
                }
                break; // higher orders at this (θ, leaf) only cost more
            }
        }
        match (best, self.good) {
            (Some((cost, params)), Some(good)) => {
                // Hysteresis: leave a setting that met ε only for a clear predicted gain, so the
                // machine's timing noise does not make the choice flip between calls. A lower
                // order at the same θ and leaf needs no such margin: it has the same near field
                // and less of every far-field operation, so it is faster whatever the noise. (The
                // VPM step's first call once accepted 16, 0.5, 256 at 7e-8 for ε = 1e-6, and the
                // margin kept it over 14, 0.5, 256, 5 % faster.)
                let kept = good_lowered.unwrap_or(good);
                if self.cost_of(&kept, gradient) * SWITCH_GAIN <= cost {
                    kept
                } else {
                    params
                }
            }
            (Some((_, params)), None) => params,
            (None, Some(good)) => good,
            (None, None) => self.most_accurate(gradient, max_depth),
        }
    }

    /// The choice when no candidate is predicted to meet the target: at [`MAX_ORDER`], the
    /// smallest predicted error among the candidates not yet failed, the cheapest of those (the
    /// prediction does not see the leaf size). It was once a fixed (p 20, θ 0.3, leaf 32), tried
    /// again after it failed: at ε = 1e-12, N = 3000, uniform, σ = h that setting's ∇u error
    /// stalls at 2.4e-10 (139 704 translations with the mollified tensor between cells a few σ
    /// apart, whose series p = 20 does not resolve), and the call ran it 4 times (41 s), while
    /// leaf 64 (nearly all direct) reaches 2.3e-14 in 0.08 s.
    fn most_accurate(&self, gradient: bool, max_depth: usize) -> FmmParams {
        let params = |theta: f64, leaf_size: usize| FmmParams {
            order: MAX_ORDER,
            theta,
            leaf_size,
            max_depth,
            singular_tol: Some(self.singular_tol()),
            par: self.config.par,
        };
        let key = |c: &Counts| {
            (
                self.predict(MAX_ORDER, c.theta, gradient),
                self.cost(c, MAX_ORDER, gradient),
            )
        };
        self.counts
            .iter()
            .filter(|c| !self.failed.contains(&params(c.theta, c.leaf)))
            .min_by(|a, b| key(a).partial_cmp(&key(b)).unwrap_or(std::cmp::Ordering::Equal))
            .map_or(params(THETAS[0], LEAVES[0]), |c| params(c.theta, c.leaf))
    }

    /// [`FmmParams::singular_tol`] of every candidate.
    fn singular_tol(&self) -> f64 {
        SINGULAR_TOL_SHARE * self.eps
    }

    fn cost_of(&self, params: &FmmParams, gradient: bool) -> f64 {
        self.counts
            .iter()
            .find(|c| same_candidate(c, params))
            .map_or(f64::INFINITY, |c| self.cost(c, params.order, gradient))
    }

    /// Predicted thread time (s) of candidate `c` at `order`: (near, far).
    fn cost_parts(&self, c: &Counts, order: usize) -> (f64, f64) {
        let Some((u, _)) = self.costs else {
            return (0.0, 0.0);
        };
        let (near, far) = raw_cost(&u, c.pairs, c.m2l_work(order), c.cells, order);
        (near * u.near_scale, far * u.far_scale)
    }

    /// Predicted thread time (s) of candidate `c` at `order`.
    fn cost(&self, c: &Counts, order: usize, _gradient: bool) -> f64 {
        let (near, far) = self.cost_parts(c, order);
        near + far
    }

    /// Rescales the unit costs so that they reproduce the thread times of evaluation `stats`
    /// (geometric mean with the previous scale, to damp the machine's noise).
    fn calibrate_costs(&mut self, stats: &Stats) {
        let Some((u, g)) = self.costs.as_mut() else {
            return;
        };
        let _ = g;
        let order = stats.params.order;
        let n_m2l = stats.n_m2l as f64;
        // The M2L work of the evaluation: its candidate's histogram scaled to its count (the full
        // order for every translation when the setting is not a candidate).
        let (cells, work) = self
            .counts
            .iter()
            .find(|c| same_candidate(c, &stats.params))
            .filter(|c| c.n_m2l() > 0.0)
            .map_or(
                (
                    0.0,
                    (
                        n_m2l * m2l_term_count(order) as f64,
                        n_m2l * (n_coefficients(order) * (order + 1)) as f64,
                    ),
                ),
                |c| {
                    let (terms, tensor) = c.m2l_work(order);
                    let scale = n_m2l / c.n_m2l();
                    (c.cells, (terms * scale, tensor * scale))
                },
            );
        let (near, far) = raw_cost(u, stats.n_p2p_pairs as f64, work, cells, order);
        let blend = |old: f64, measured: f64, predicted: f64| {
            if predicted > 0.0 && measured > 0.0 {
                (old * measured / predicted).sqrt().clamp(0.05, 20.0)
            } else {
                old
            }
        };
        u.near_scale = blend(u.near_scale, stats.t_near_thread_s, near);
        u.far_scale = blend(u.far_scale, stats.t_far_thread_s, far);
    }

    fn refresh_counts<K: Kernel>(&mut self, kernel: &K, problem: &Problem<'_>) {
        let gradient = problem.output.has_gradient();
        if self.costs.is_none_or(|(_, g)| g != gradient) {
            self.costs = Some((measure_unit_costs(kernel, problem.sources, problem.output), gradient));
        }
        let (ns, nt) = (problem.sources.len(), problem.targets.len());
        let (os, ot, _) = self.counted_for;
        let similar = |a: usize, b: usize| (a as f64) <= 1.25 * b as f64 && (b as f64) <= 1.25 * a as f64;
        if !self.counts.is_empty() && similar(ns, os) && similar(nt, ot) {
            return;
        }
        let limits = TreeLimits {
            leaf_size: LEAVES[0],
            max_depth: problem.max_depth,
        };
        let mut src = Octree::default();
        src.rebuild(problem.sources.positions, limits);
        let mut tgt = Octree::default();
        tgt.rebuild(problem.targets, limits);
        // The evaluation of leaf size L starts its traversals at the task roots of its own tree,
        // which for a small cloud (all of its cells leaves before there are 96 of them) are
        // coarser than the fine tree's: the walk for L starts at those (`task_roots_with`), one
        // walk per distinct set of roots (a single one for large clouds). From the fine tree's
        // roots, a helix of 1e4 points was counted with 2.6e7 pairs and 3582 translations at
        // θ = 0.4, L = 256, where the evaluation does 3.2e7 and 1542.
        let roots: Vec<Vec<u32>> = LEAVES
            .iter()
            .map(|&leaf| task_roots_with(&tgt, MIN_TASKS, |c| c.is_leaf() || c.len() <= leaf))
            .collect();
        let weight = dry_walk_weights(&tgt, DRY_WALK_FULL_TARGETS);
        let switch = kernel.singular_beyond_within(self.singular_tol());
        let mut cell_switch = Vec::new();
        if let (Some(sigma), Some(core), Some(far)) = (problem.sources.core_size, kernel.core_size(), switch) {
            cell_switches(&src, |i| 1.0 / sigma[src.perm[i] as usize], far, core, &mut cell_switch);
        }
        let walk = DryWalk::new(&src, &tgt, &weight, switch)
            .with_cell_switch((!cell_switch.is_empty()).then_some(&cell_switch[..]));
        let mut per_task: Vec<Vec<[WalkCounts; N_WALKS]>> = Vec::with_capacity(N_LEAVES);
        for (k, r) in roots.iter().enumerate() {
            let walked = match roots[..k].iter().position(|earlier| earlier == r) {
                Some(same) => per_task[same].clone(),
                None => match self.config.par {
                    Par::Seq => r.iter().map(|&r| walk.counted(r)).collect(),
                    Par::Rayon => r.par_iter().map(|&r| walk.counted(r)).collect(),
                },
            };
            per_task.push(walked);
        }
        let mut counts = Vec::new();
        for (i, &theta) in THETAS.iter().enumerate() {
            for (k, &leaf) in LEAVES.iter().enumerate() {
                // Summed in task order: the same for every thread count.
                let total = per_task[k]
                    .iter()
                    .fold(WalkCounts::ZERO, |a, c| a.add(&c[i * N_LEAVES + k]));
                let cells = (effective_cells(&src, leaf) + effective_cells(&tgt, leaf)) as f64;
                counts.push(Counts {
                    theta,
                    leaf,
                    m2l: total.m2l,
                    m2l_harmonic: total.m2l_harmonic,
                    pairs: total.pairs,
                    cells,
                });
            }
        }
        self.counts = counts;
        self.counted_for = (ns, nt, gradient);
        // Settings judged on another problem size are re-explored.
        self.failed.clear();
    }
}

/// Unscaled (near, far) thread time of `pairs` P2P pairs and M2L translations of total work
/// `m2l` = (multiply-adds per channel, tensor operations) at `order`.
fn raw_cost(u: &UnitCosts, pairs: f64, m2l: (f64, f64), cells: f64, order: usize) -> (f64, f64) {
    // M2L sums over all (a, b) with |a| + |b| ≤ q for its pair order q; the L2L shifts of the
    // downward pass (inside the measured far time) have about a sixth of the full order's terms
    // per cell; the tensor recurrence is about (q + 1) operations per coefficient.
    let shifts = cells * m2l_term_count(order) as f64 / 6.0;
    (pairs * u.pair, (m2l.0 + shifts) * u.m2l_term + m2l.1 * u.tensor_term)
}

/// The model's abscissa x = max(p − 2, 1/2) ln θ (see the module doc).
fn model_x(order: usize, theta: f64) -> f64 {
    (order as f64 - 2.0).max(0.5) * theta.ln()
}

/// Number of (a, b) pairs with |a| + |b| ≤ p, i.e. the M2L's multiply-adds per channel: C(p+6, 6).
fn m2l_term_count(p: usize) -> usize {
    (1..=6).fold(1usize, |acc, i| acc * (p + i) / i)
}

/// Terms of the harmonic M2L at order p (`operators::m2l_harmonic_to_order`): pairs of harmonic
/// indices (2d + 1 of degree d) with |a| + |b| ≤ p.
fn harmonic_m2l_term_count(p: usize) -> usize {
    (0..=p)
        .map(|da| (0..=p - da).map(|db| (2 * da + 1) * (2 * db + 1)).sum::<usize>())
        .sum()
}

/// Whether `c` counts the candidate `params` (θ values come from the same constant table).
fn same_candidate(c: &Counts, params: &FmmParams) -> bool {
    c.leaf == params.leaf_size && (c.theta - params.theta).abs() < 1e-12
}

fn effective_cells(tree: &Octree, leaf: usize) -> usize {
    // A cell exists in the leaf-L tree when its parent has more than L points; count cells whose
    // parent splits, plus the root.
    let mut n = usize::from(!tree.cells.is_empty());
    for c in &tree.cells {
        if !c.is_leaf() && c.len() > leaf {
            n += c.child_ids().len();
        }
    }
    n
}

/// Up to this many targets the dry walk counts every target's interactions; beyond, those of a
/// systematic sample of about this many ([`dry_walk_weights`]). At N = 1e6 the full walk of the
/// 20 candidates had been a fifth of a first call (4–5 s of 23 s, `perf`, uniform, σ = h, 1e-3).
const DRY_WALK_FULL_TARGETS: usize = 150_000;

/// Weights of the target cells in the dry walk's counts: 1 everywhere when there are at most
/// `full` targets. Beyond, the cells of a finer cover (the task roots for k = N / `full` times as
/// many tasks) are sampled systematically: every k-th in Morton order, so the sample is spread
/// over the whole cloud. A sampled cell's subtree counts with the weight N / (targets in the
/// sample), the others' subtrees are not walked (weight 0), and the cells above the cover count
/// once, as in the evaluation. A tree that has fewer cells than that cover needs is walked
/// whole. Fixed by the tree alone (the same for every thread count).
fn dry_walk_weights(tgt: &Octree, full: usize) -> Vec<f64> {
    let mut weight = vec![1.0; tgt.cells.len()];
    let stride = tgt.perm.len() / full.max(1);
    if stride <= 1 {
        return weight;
    }
    let cover = task_roots(tgt, 96 * stride);
    if cover.len() < 96 * stride {
        // A tree that cannot be cut that finely (coincident points, a few dense clumps): a
        // sample of a few cells would not represent it, so every cell is walked.
        return weight;
    }
    let sampled = |i: usize| i % stride == stride / 2;
    let held: usize = cover
        .iter()
        .enumerate()
        .filter(|&(i, _)| sampled(i))
        .map(|(_, &c)| tgt.cells[c as usize].len())
        .sum();
    let scale = tgt.perm.len() as f64 / held.max(1) as f64;
    for (i, &c) in cover.iter().enumerate() {
        let w = if sampled(i) { scale } else { 0.0 };
        weight[c as usize..tgt.cells[c as usize].subtree_end as usize].fill(w);
    }
    weight
}

/// The traversal of `traversal.rs` without arithmetic, on trees whose cells with at most `leaf`
/// points act as leaves.
struct DryWalk<'a> {
    src: &'a Octree,
    tgt: &'a Octree,
    /// Weight of each target cell's counts ([`dry_walk_weights`]; 0: not walked).
    weight: &'a [f64],
    /// [`Kernel::singular_beyond`]: M2L of cells at least this far apart are harmonic.
    singular_beyond: Option<f64>,
    /// Per-particle core sizes: each source cell's singular switch (`traversal::cell_switches`);
    /// closer pairs are not translated, as in the evaluation.
    cell_switch: Option<&'a [f64]>,
    /// θ² of each of [`THETAS`], as the traversal's MAC forms it.
    theta2: [f64; N_THETAS],
    /// [`bin_edges`] of each of [`THETAS`].
    edges: [[f64; L_BINS - 1]; N_THETAS],
}

/// The bits of one θ's walks (all leaf sizes) in a [`DryWalk`] mask.
const THETA_BITS: u32 = (1 << N_LEAVES) - 1;

/// The bits of one leaf size's walks (all θ) in a [`DryWalk`] mask.
const LEAF_BITS: u32 = {
    let mut bits = 0;
    let mut i = 0;
    while i < N_THETAS {
        bits |= 1 << (i * N_LEAVES);
        i += 1;
    }
    bits
};

/// The walk indices (bit positions) set in `mask`, ascending.
fn walks_in(mut mask: u32) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let w = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            w
        })
    })
}

/// ρ² at the lower edges of the histogram's bins 1..L_BINS. Bin k holds l = ln θ'/ln ρ ∈ [k/L,
/// (k + 1)/L) (θ' = min(θ, [`THETA_CAP`]), as `traversal::pair_log_ratio`), and since ln ρ and
/// ln θ' are negative, l ≥ k/L ⟺ ρ ≥ θ'^(L/k). A translation's bin is then the number of edges
/// at or below its ρ², found without the logarithm and the square root per translation (the
/// logarithm was 12 % of a tolerance-mode first call at N = 1e6, in the 20 dry walks). The edges
/// rise with k; ρ ≥ θ' lands in the last bin, as l = 1 does.
fn bin_edges(theta: f64) -> [f64; L_BINS - 1] {
    let theta = theta.min(THETA_CAP);
    std::array::from_fn(|i| theta.powf(2.0 * L_BINS as f64 / (i + 1) as f64))
}

/// What a dry walk counts: M2L translations by bin of ln θ / ln ρ, and P2P pairs.
#[derive(Clone, Copy, Debug)]
struct WalkCounts {
    m2l: [f64; L_BINS],
    m2l_harmonic: [f64; L_BINS],
    pairs: f64,
}

impl WalkCounts {
    const ZERO: Self = Self {
        m2l: [0.0; L_BINS],
        m2l_harmonic: [0.0; L_BINS],
        pairs: 0.0,
    };

    fn add(mut self, other: &Self) -> Self {
        self.m2l.iter_mut().zip(&other.m2l).for_each(|(a, b)| *a += b);
        self.m2l_harmonic
            .iter_mut()
            .zip(&other.m2l_harmonic)
            .for_each(|(a, b)| *a += b);
        self.pairs += other.pairs;
        self
    }
}

impl<'a> DryWalk<'a> {
    /// The walk of the candidates' trees `src` and `tgt` (both built with the smallest leaf
    /// size), with target-cell weights `weight` and the evaluations' singular switch.
    fn new(src: &'a Octree, tgt: &'a Octree, weight: &'a [f64], singular_beyond: Option<f64>) -> Self {
        Self {
            src,
            tgt,
            weight,
            singular_beyond,
            cell_switch: None,
            theta2: THETAS.map(|t| t * t),
            edges: THETAS.map(bin_edges),
        }
    }

    /// The walk for sources with per-particle core sizes, with the source cells' switches.
    fn with_cell_switch(self, cell_switch: Option<&'a [f64]>) -> Self {
        Self { cell_switch, ..self }
    }

    /// The walks of every candidate (θ, leaf) at once: `live` holds the bits of the walks that
    /// reach the pair (a, b) (bit i·N_LEAVES + k for THETAS\[i\], LEAVES\[k\]). A pair that the
    /// MAC accepts at θ is accepted at every larger θ, and a cell that is a leaf at one size is
    /// one at every larger size, so the walks part only where one accepts or stops and another
    /// goes on: each pair of cells is visited once for all the walks that reach it. The 20
    /// separate walks had been 40 % of a first call at N = 1e6. The counts are those of separate
    /// walks: the same recursion per walk, integer-valued sums.
    fn count(&self, a: u32, b: u32, live: u32, out: &mut [WalkCounts; N_WALKS]) {
        let weight = self.weight[a as usize];
        if weight == 0.0 {
            return;
        }
        let (ca, cb) = (&self.tgt.cells[a as usize], &self.src.cells[b as usize]);
        let d2: f64 = (0..3).map(|k| (ca.center[k] - cb.center[k]).powi(2)).sum();
        let reach = ca.radius + cb.radius;
        let mut accepted = 0;
        for (i, &t2) in self.theta2.iter().enumerate() {
            if reach * reach < t2 * d2 {
                accepted |= THETA_BITS << (i * N_LEAVES);
            }
        }
        if self.cell_switch.is_some_and(|far| d2.sqrt() - reach < far[b as usize]) {
            accepted = 0;
        }
        let m2l = live & accepted;
        if m2l != 0 {
            let rho2 = reach * reach / d2;
            let harmonic =
                self.cell_switch.is_some() || self.singular_beyond.is_some_and(|far| d2.sqrt() - reach >= far);
            for (i, edges) in self.edges.iter().enumerate() {
                let bits = m2l & (THETA_BITS << (i * N_LEAVES));
                if bits == 0 {
                    continue;
                }
                let bin = edges.partition_point(|&e| e <= rho2);
                for w in walks_in(bits) {
                    out[w].m2l[bin] += weight;
                    if harmonic {
                        out[w].m2l_harmonic[bin] += weight;
                    }
                }
            }
        }
        let rest = live & !accepted;
        if rest == 0 {
            return;
        }
        let (mut split_a, mut split_b) = (0, 0);
        for (k, &leaf) in LEAVES.iter().enumerate() {
            let bits = rest & (LEAF_BITS << k);
            if bits == 0 {
                continue;
            }
            let leaf_a = ca.is_leaf() || ca.len() <= leaf;
            let leaf_b = cb.is_leaf() || cb.len() <= leaf;
            if leaf_a && leaf_b {
                for w in walks_in(bits) {
                    out[w].pairs += weight * (ca.len() * cb.len()) as f64;
                }
            } else if leaf_b || (!leaf_a && ca.radius >= cb.radius) {
                split_a |= bits;
            } else {
                split_b |= bits;
            }
        }
        if split_a != 0 {
            for &c in ca.child_ids() {
                self.count(c, b, split_a, out);
            }
        }
        if split_b != 0 {
            for &c in cb.child_ids() {
                self.count(a, c, split_b, out);
            }
        }
    }

    fn counted(&self, root: u32) -> [WalkCounts; N_WALKS] {
        let mut out = [WalkCounts::ZERO; N_WALKS];
        self.count(root, 0, (1 << N_WALKS) - 1, &mut out);
        out
    }
}

/// Times the real P2P (in the requested output mode, on up to 2048 of the sources) and the M2L and
/// tensor kernels at p = 8; the minimum of three repetitions.
fn measure_unit_costs<K: Kernel>(kernel: &K, sources: &Sources<'_>, output: Output) -> UnitCosts {
    let ns = sources.len().clamp(1, 2048);
    let mut soa = SourceSoa::default();
    let head = Sources {
        positions: &sources.positions[..ns.min(sources.len())],
        vortex: sources.vortex.map(|a| &a[..ns.min(a.len())]),
        source: sources.source.map(|s| &s[..ns.min(s.len())]),
        dipole: sources.dipole.map(|m| &m[..ns.min(m.len())]),
        core_size: sources.core_size.map(|c| &c[..ns.min(c.len())]),
    };
    soa.fill(&head, None);
    let mode = PairMode::new(&soa, output, kernel.singular_beyond(), kernel.core_size());
    let n_t = 32;
    let all = 0..soa.len();
    let range = std::slice::from_ref(&all);
    let best = |f: &mut dyn FnMut()| {
        (0..3)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut acc = PointField::default();
    let t_p2p = best(&mut || {
        for i in 0..n_t {
            let x = [0.37 * i as f64, 0.11, -0.23];
            p2p(kernel, mode, &soa, range, x, &mut acc);
        }
    });
    std::hint::black_box(&acc);
    let p = 8;
    let table = MultiIndexTable::new(p);
    let n = table.len();
    // As the traversal translates: four pairs of one order per call (`traversal::PendingM2l`),
    // each lane with its own multipole and local, drawn from more cells than the caches hold (the
    // traversal's cells come from all over the tree; in a hot loop on one cell the four-lane M2L
    // runs twice as fast as it does there).
    let pool = 256;
    let m: Vec<Coef> = (0..pool * n).map(|i| [1.0 / (i % n + 1) as f64; 4]).collect();
    let mut l: Vec<Coef> = vec![[0.0; 4]; pool * n];
    let mut tensors = vec![[0.0; TENSOR_LANES]; n];
    let mut scratch = TensorLanesScratch::default();
    let reps = 64;
    let t_tensor = best(&mut || {
        for i in 0..reps / TENSOR_LANES {
            let d = std::array::from_fn(|j| [3.0 + 0.01 * (TENSOR_LANES * i + j) as f64, 1.0, 0.5]);
            scaled_derivative_tensors_to_order_into(kernel, &table, p, d, 1.0, &mut scratch, &mut tensors);
        }
    });
    // Cells visited in a scattered order (a stride prime to the pool).
    let cell = |k: usize| (k * 97) % pool;
    let t_m2l = best(&mut || {
        for i in 0..reps / TENSOR_LANES {
            let source: [usize; TENSOR_LANES] = std::array::from_fn(|j| cell(TENSOR_LANES * i + j));
            let target = source.map(|b| (b + pool / 2) % pool);
            let inputs = source.map(|b| &m[b * n..(b + 1) * n]);
            m2l_lanes_to_order(&table, p, &tensors, inputs, |a, sums| {
                for (&t, sum) in target.iter().zip(sums) {
                    for (c, s) in l[t * n + a].iter_mut().zip(sum) {
                        *c += s;
                    }
                }
            });
        }
    });
    std::hint::black_box(&l);
    UnitCosts {
        pair: (t_p2p / (n_t * soa.len().max(1)) as f64).max(1e-12),
        m2l_term: (t_m2l / (reps * m2l_term_count(p)) as f64).max(1e-13),
        tensor_term: (t_tensor / (reps * n * (p + 1)) as f64).max(1e-13),
        near_scale: 1.0,
        far_scale: 1.0,
    }
}

/// √(num/den) for sums of squared errors and of squared values: ∞ for error on a zero field, 0 for
/// none.
fn relative_l2(num: f64, den: f64) -> f64 {
    if den > 0.0 {
        (num / den).sqrt()
    } else if num > 0.0 {
        f64::INFINITY
    } else {
        0.0
    }
}

/// The direct sum at the problem's targets `sample` (the check's reference).
fn direct_reference<K: Kernel>(
    kernel: &K,
    problem: &Problem<'_>,
    sample: &[usize],
    par: Par,
) -> Result<Field, crate::FmmError> {
    let probe: Vec<Vec3> = sample.iter().map(|&i| problem.targets[i]).collect();
    crate::direct::evaluate(
        kernel,
        problem.sources,
        crate::Targets::Points(&probe),
        problem.output,
        par,
    )
}

/// The risky stratum of a stratified check: the risky targets (ascending), and a sample drawn
/// from them with its direct reference.
struct Strata<'a> {
    risky: &'a [u32],
    extra: &'a [usize],
    extra_reference: &'a Field,
}

/// The sums of one check, which checks of the same setting can pool: squared errors and counts
/// per stratum (0: risky targets, from the uniform sample's members and the extra sample; 1: the
/// others), and the squared field over the uniform sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct CheckSums {
    /// Σ‖e‖² of [u, ∇u] per stratum.
    err: [[f64; 2]; 2],
    count: [usize; 2],
    /// Σ‖f‖² of [u, ∇u] over the uniform sample.
    norm: [f64; 2],
    n_uniform: usize,
    /// Targets checked (uniform and extra).
    n_checked: usize,
    /// Whether the extra risky sample was drawn (else every target counts as "other").
    stratified: bool,
    /// The power of two that scales [u, ∇u] before squaring (the sums are of (scale·e)² and
    /// (scale·f)²), so that a field beyond 1e154 does not overflow them: 1/2^⌊log₂ max‖f‖∞⌋ over
    /// the references; exact, so that an ordinary field's estimate keeps its bits.
    scale: [f64; 2],
}

/// 2^−⌊log₂ m⌋ for the largest magnitude `m` of a set of values (1 when it is zero or not
/// finite), kept within the normal range.
fn pow2_scale(m: f64) -> f64 {
    if m.is_finite() && m > 0.0 {
        2f64.powi(-(m.log2().floor() as i32).clamp(-1000, 1000))
    } else {
        1.0
    }
}

impl CheckSums {
    /// The sums of `field` against `reference` at the uniform `sample`, with the risky stratum's
    /// extra sample when there is one.
    fn of(field: &Field, sample: &[usize], reference: &Field, strata: Option<&Strata<'_>>, gradient: bool) -> Self {
        let largest = |r: &Field, q: usize| {
            if q == 0 {
                r.velocity.iter().map(|v| v.amax()).fold(0.0, f64::max)
            } else {
                r.gradient.iter().map(|g| g.amax()).fold(0.0, f64::max)
            }
        };
        let scale = std::array::from_fn(|q| {
            let extra = strata.map_or(0.0, |s| largest(s.extra_reference, q));
            pow2_scale(largest(reference, q).max(extra))
        });
        let mut c = CheckSums {
            stratified: strata.is_some(),
            n_uniform: sample.len(),
            n_checked: sample.len() + strata.map_or(0, |s| s.extra.len()),
            scale,
            ..CheckSums::default()
        };
        let [su, sg] = scale;
        let in_risky = |i: usize| strata.is_some_and(|s| s.risky.binary_search(&(i as u32)).is_ok());
        let mut add = |i: usize, reference: &Field, k: usize, uniform: bool| {
            let s = usize::from(!in_risky(i));
            if uniform || s == 0 {
                c.count[s] += 1;
                c.err[0][s] += ((field.velocity[i] - reference.velocity[k]) * su).norm_squared();
                if gradient {
                    c.err[1][s] += ((field.gradient[i] - reference.gradient[k]) * sg).norm_squared();
                }
            }
            if uniform {
                c.norm[0] += (reference.velocity[k] * su).norm_squared();
                if gradient {
                    c.norm[1] += (reference.gradient[k] * sg).norm_squared();
                }
            }
        };
        for (k, &i) in sample.iter().enumerate() {
            add(i, reference, k, true);
        }
        if let Some(s) = strata {
            for (k, &i) in s.extra.iter().enumerate() {
                add(i, s.extra_reference, k, false);
            }
        }
        c
    }

    /// The sums of two checks of the same evaluation (the same risky set, so the same strata).
    fn add(mut self, other: &Self) -> Self {
        debug_assert_eq!(self.stratified, other.stratified);
        for q in 0..2 {
            // The common scale is the smaller one (the larger field); powers of two, so exact.
            let common = self.scale[q].min(other.scale[q]);
            let (mine, theirs) = ((common / self.scale[q]).powi(2), (common / other.scale[q]).powi(2));
            self.scale[q] = common;
            self.norm[q] = self.norm[q] * mine + other.norm[q] * theirs;
            for s in 0..2 {
                self.err[q][s] = self.err[q][s] * mine + other.err[q][s] * theirs;
            }
        }
        for s in 0..2 {
            self.count[s] += other.count[s];
        }
        self.n_uniform += other.n_uniform;
        self.n_checked += other.n_checked;
        self
    }

    /// Relative L2 errors, by stratified sampling over the `risky` targets (ascending) of
    /// `n_targets` when the check drew the extra risky sample:
    ///   E ≈ |R| mean_R ‖e‖² + (N − |R|) mean_O ‖e‖²,   F ≈ N mean ‖f‖²,   error = √(E / F).
    /// Each stratum's mean is unbiased, so the estimate targets the same quantity as a plain
    /// sample, √(Σ‖e‖² / Σ‖f‖²) over the uniform sample, which it is without the extra sample; but
    /// a tail of large errors inside R, which a uniform sample of a few hundred can miss entirely,
    /// is sampled `size / 2` more times.
    fn estimate(&self, risky: &[u32], n_targets: usize, gradient: bool) -> ErrorEstimate {
        let mean = |sum: f64, c: usize| if c > 0 { sum / c as f64 } else { 0.0 };
        let rel = |q: usize| {
            if self.stratified {
                let n_r = risky.len() as f64;
                let n_o = (n_targets - risky.len()) as f64;
                let e = n_r * mean(self.err[q][0], self.count[0]) + n_o * mean(self.err[q][1], self.count[1]);
                relative_l2(e, n_targets as f64 * mean(self.norm[q], self.n_uniform))
            } else {
                relative_l2(self.err[q][0] + self.err[q][1], self.norm[q])
            }
        };
        ErrorEstimate {
            err_u: rel(0),
            err_gradu: gradient.then(|| rel(1)),
            n_check: self.n_checked,
            n_pooled: self.n_checked,
            ..ErrorEstimate::default()
        }
    }
}

/// One accepted check as the pool keeps it: its relative errors and sample sizes. Checks of
/// different calls see different fields (the cloud moves, the strengths change), so they are
/// pooled as relative squared errors, ε² ≈ Σ n_c ε_c² / Σ n_c, not as sums of squares, which would
/// let a call with a larger field hide the errors of one with a smaller field.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct PooledCheck {
    err_u: f64,
    err_gradu: Option<f64>,
    /// Uniform targets (the weight).
    n_uniform: usize,
    /// Targets checked, uniform and risky.
    n_pooled: usize,
}

impl PooledCheck {
    fn of(est: &ErrorEstimate, n_uniform: usize) -> Self {
        Self {
            err_u: est.err_u,
            err_gradu: est.err_gradu,
            n_uniform,
            n_pooled: est.n_pooled,
        }
    }

    /// This check averaged with `older` ones (weights: uniform sample sizes).
    fn pooled_with(&self, older: &[PooledCheck]) -> Self {
        let all = || std::iter::once(self).chain(older);
        let w: f64 = all().map(|c| c.n_uniform as f64).sum();
        let mean = |f: &dyn Fn(&PooledCheck) -> f64| {
            if w > 0.0 {
                (all().map(|c| c.n_uniform as f64 * f(c).powi(2)).sum::<f64>() / w).sqrt()
            } else {
                f(self)
            }
        };
        Self {
            err_u: mean(&|c| c.err_u),
            err_gradu: self.err_gradu.map(|_| mean(&|c| c.err_gradu.unwrap_or(0.0))),
            n_uniform: all().map(|c| c.n_uniform).sum(),
            n_pooled: all().map(|c| c.n_pooled).sum(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn m2l_term_count_is_the_binomial() {
        // Brute-force count of pairs (a, b) of 3-multi-indices with |a| + |b| ≤ p.
        for p in 0..6 {
            let n3 = |d: usize| (d + 1) * (d + 2) / 2;
            let brute: usize = (0..=p)
                .map(|da| (0..=p - da).map(|db| n3(da) * n3(db)).sum::<usize>())
                .sum();
            assert_eq!(m2l_term_count(p), brute, "p = {p}");
        }
    }

    /// Audit item 5: when every try missed ε the last one was returned, even when an earlier try
    /// had a smaller estimate. Here a stand-in evaluation returns the exact field times 1 + δ_k,
    /// δ = 4e-8, 2e-8, 8e-8 (the relative error of try k, to rounding: 1e-3 of δ is far above
    /// it), all above ε = 1e-9: the second try, its field and its estimate are returned.
    #[test]
    fn when_every_try_misses_the_best_one_is_returned() {
        let c = crate::testing::cloud(crate::testing::Distribution::Uniform, 400, 3);
        let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
        let kernel = crate::Gaussian::new(c.h()).expect("valid");
        let output = Output::VelocityGradient;
        let exact =
            crate::direct::evaluate(&kernel, &sources, crate::Targets::Sources, output, Par::Seq).expect("valid");
        let problem = Problem {
            sources: &sources,
            targets: &c.positions,
            output,
            max_depth: crate::MAX_DEPTH,
        };
        let deltas = [4e-8, 2e-8, 8e-8];
        let config = TuneConfig {
            max_tries: deltas.len(),
            par: Par::Seq,
            ..TuneConfig::default()
        };
        let mut tuner = Tuner::new(1e-9, config);
        let mut k = 0;
        let mut field = Field::default();
        let (stats, est) = tuner
            .run(
                &kernel,
                &problem,
                |params, field| {
                    let scale = 1.0 + deltas[k];
                    k += 1;
                    field.velocity = exact.velocity.iter().map(|u| u * scale).collect();
                    field.gradient = exact.gradient.iter().map(|g| g * scale).collect();
                    let stats = Stats {
                        params,
                        n_m2l: k as u64,
                        ..Stats::default()
                    };
                    (stats, Vec::new())
                },
                &mut field,
            )
            .expect("valid");
        assert_eq!(k, 3);
        assert!(!est.met);
        assert_eq!(est.tries, 3);
        assert_eq!(stats.n_m2l, 2, "the second try's stats");
        assert!((est.max() - 2e-8).abs() < 2e-11, "{est:?}");
        let got = field.velocity[7].norm() / exact.velocity[7].norm() - 1.0;
        assert!((got - 2e-8).abs() < 1e-12, "the second try's field: {got:e}");
    }

    /// With the uniform sample covering every target once and the risky sample covering the risky
    /// set once, every stratum mean is exact, so the stratified estimate is the exact relative
    /// error (to rounding), here with all the error inside the risky set.
    #[test]
    fn stratified_estimate_is_exact_on_complete_samples() {
        let n = 50;
        let risky: Vec<u32> = vec![3, 17, 18, 40];
        let mut reference = Field::zeros(n, true);
        let mut field = Field::zeros(n, true);
        for i in 0..n {
            let x = i as f64;
            reference.velocity[i] = Vec3::new(1.0 + 0.1 * x, -0.5, 0.3 * x.sin());
            reference.gradient[i] = crate::geom::Mat3::from_fn(|r, c| (x + r as f64 - c as f64).cos());
            field.velocity[i] = reference.velocity[i];
            field.gradient[i] = reference.gradient[i];
        }
        for (k, &i) in risky.iter().enumerate() {
            field.velocity[i as usize].x += 1e-3 * (k + 1) as f64;
            field.gradient[i as usize][(1, 2)] -= 2e-3 * (k + 1) as f64;
        }
        let all: Vec<usize> = (0..n).collect();
        let extra: Vec<usize> = risky.iter().map(|&i| i as usize).collect();
        let extra_reference = Field {
            velocity: extra.iter().map(|&i| reference.velocity[i]).collect(),
            gradient: extra.iter().map(|&i| reference.gradient[i]).collect(),
        };
        let strata = Strata {
            risky: &risky,
            extra: &extra,
            extra_reference: &extra_reference,
        };
        let got = CheckSums::of(&field, &all, &reference, Some(&strata), true).estimate(&risky, n, true);
        let plain = CheckSums::of(&field, &all, &reference, None, true).estimate(&risky, n, true);
        // Same sums in a different order: a few ulps.
        assert!(
            (got.err_u / plain.err_u - 1.0).abs() < 1e-12,
            "{} vs {}",
            got.err_u,
            plain.err_u
        );
        let (g, p) = (got.err_gradu.unwrap_or(0.0), plain.err_gradu.unwrap_or(1.0));
        assert!((g / p - 1.0).abs() < 1e-12, "{g} vs {p}");
        assert_eq!(got.n_check, n + risky.len());
        // Two checks of one evaluation add up: the same estimates from twice the targets.
        let once = CheckSums::of(&field, &all, &reference, Some(&strata), true);
        let twice = once.add(&once).estimate(&risky, n, true);
        assert!((twice.err_u / got.err_u - 1.0).abs() < 1e-12 && twice.n_pooled == 2 * got.n_pooled);
    }

    /// A NaN in either error makes the estimate's maximum +∞, so it fails every ε (f64::max
    /// would have returned the other error).
    #[test]
    fn a_nan_error_never_passes_for_a_met_tolerance() {
        let nan_grad = ErrorEstimate {
            err_u: 1e-9,
            err_gradu: Some(f64::NAN),
            ..ErrorEstimate::default()
        };
        let nan_u = ErrorEstimate {
            err_u: f64::NAN,
            ..ErrorEstimate::default()
        };
        assert!(nan_grad.max().is_infinite() && nan_u.max().is_infinite());
        let fine = ErrorEstimate {
            err_u: 1e-9,
            err_gradu: Some(3e-9),
            ..ErrorEstimate::default()
        };
        assert!((fine.max() - 3e-9).abs() < 1e-24);
    }

    /// A check's estimate does not depend on the field's magnitude: fields of 1e±200 (whose
    /// squares over- or underflow) give the estimate of the unit-sized one, also when a huge and
    /// an ordinary check of one evaluation are added.
    #[test]
    fn check_estimates_are_free_of_the_field_s_scale() {
        let n = 40;
        let make = |scale: f64| {
            let mut reference = Field::zeros(n, true);
            let mut field = Field::zeros(n, true);
            for i in 0..n {
                let x = i as f64;
                reference.velocity[i] = Vec3::new(1.0 + 0.1 * x, -0.5, 0.3 * x.sin()) * scale;
                reference.gradient[i] = crate::geom::Mat3::from_fn(|r, c| (x + r as f64 - c as f64).cos()) * scale;
                field.velocity[i] = reference.velocity[i] * (1.0 + 1e-4 * x.cos());
                field.gradient[i] = reference.gradient[i] * (1.0 - 3e-5 * x.sin());
            }
            (field, reference)
        };
        let all: Vec<usize> = (0..n).collect();
        let est = |scale: f64| {
            let (field, reference) = make(scale);
            CheckSums::of(&field, &all, &reference, None, true)
        };
        let unit = est(1.0).estimate(&[], n, true);
        for scale in [1e200, 1e-200, 1e300] {
            let got = est(scale).estimate(&[], n, true);
            // The scaling by a power of two is exact; the data's own rounding (x·scale in f64,
            // then the products) differs by a few ulps, far below 1e-12 of the estimate.
            assert!(
                (got.err_u / unit.err_u - 1.0).abs() < 1e-12,
                "{scale}: {} vs {}",
                got.err_u,
                unit.err_u
            );
            let (g, u) = (got.err_gradu.unwrap_or(f64::NAN), unit.err_gradu.unwrap_or(1.0));
            assert!((g / u - 1.0).abs() < 1e-12, "{scale}: {g} vs {u}");
        }
        // A huge check pooled with an ordinary one: the ordinary one's errors count for nothing
        // next to the huge one's (relative to the total field), and nothing overflows.
        let pooled = est(1e200).add(&est(1.0)).estimate(&[], n, true);
        assert!((pooled.err_u / unit.err_u - 1.0).abs() < 1e-12, "{}", pooled.err_u);
    }

    /// Pooled checks average relative squared errors by sample size: a check of a field 10⁶×
    /// weaker counts as much as its sample size says, not by its field's norm.
    #[test]
    fn pooled_checks_average_relative_errors() {
        let check = |e: f64, n: usize| PooledCheck {
            err_u: e,
            err_gradu: Some(2.0 * e),
            n_uniform: n,
            n_pooled: n + n / 2,
        };
        let new = check(4e-3, 128);
        let old = [check(1e-3, 512), check(1e-3, 128)];
        let p = new.pooled_with(&old);
        // √((128·16 + 640·1)/768)·1e-3 = √(2688/768)·1e-3 = 1.8708e-3.
        let want = (2688.0f64 / 768.0).sqrt() * 1e-3;
        assert!((p.err_u / want - 1.0).abs() < 1e-14, "{}", p.err_u);
        assert!((p.err_gradu.unwrap_or(0.0) / (2.0 * want) - 1.0).abs() < 1e-14);
        assert_eq!((p.n_uniform, p.n_pooled), (768, 1152));
        assert_eq!(new.pooled_with(&[]), new);
    }

    #[test]
    fn harmonic_term_count_is_what_the_harmonic_m2l_does() {
        for p in 0..=12 {
            let table = MultiIndexTable::new(p);
            let done: usize = (0..table.harmonic_len()).map(|a| table.harmonic_sums(a).len()).sum();
            assert_eq!(harmonic_m2l_term_count(p), done, "p = {p}");
        }
        // Σ_s (s + 1)(2s² + 4s + 3)/3 by hand: 1365 at p = 8 (3003 full), 9640 at p = 14 (38760).
        assert_eq!(harmonic_m2l_term_count(8), 1365);
        assert_eq!(harmonic_m2l_term_count(14), 9640);
    }

    #[test]
    fn fit_recovers_a_line() {
        let mut t = Tuner::new(1e-6, TuneConfig::default());
        for (p, theta) in [(4, 0.5), (8, 0.5), (10, 0.4)] {
            let x = (p as f64 + 1.0) * f64::ln(theta);
            t.records.push(Record {
                x,
                ln_err: [-1.0 + 1.2 * x, 0.5 + 0.9 * x],
                has_gradient: true,
            });
        }
        let (a, b) = t.fit(0);
        // Exact data on a line: least squares returns it to round-off.
        assert!((a + 1.0).abs() < 1e-12 && (b - 1.2).abs() < 1e-12, "{a} {b}");
        let (a, b) = t.fit(1);
        assert!((a - 0.5).abs() < 1e-12 && (b - 0.9).abs() < 1e-12, "{a} {b}");
    }

    #[test]
    fn settled_checks_fit_the_budget() {
        let mut t = Tuner::new(1e-3, TuneConfig::default());
        let params = FmmParams {
            order: 8,
            theta: 0.5,
            leaf_size: 64,
            ..FmmParams::default()
        };
        // No cost model yet: the configured size.
        assert_eq!(t.settled_size(&params, true, 10_000), 128);
        t.costs = Some((
            UnitCosts {
                pair: 1e-9,
                m2l_term: 0.0,
                tensor_term: 0.0,
                near_scale: 1.0,
                far_scale: 1.0,
            },
            true,
        ));
        let with_pairs = |t: &mut Tuner, pairs: f64| {
            t.counts = vec![Counts {
                theta: 0.5,
                leaf: 64,
                m2l: [0.0; L_BINS],
                m2l_harmonic: [0.0; L_BINS],
                pairs,
                cells: 0.0,
            }];
        };
        // The evaluation costs `pairs` pair times and each checked target 1.5 N of them, so the
        // budget affords 0.1 · pairs / (1.5 N) targets: 1e8 pairs at N = 1e4 afford 666 (the
        // configured 128 is the most), 1e7 afford 66, 1e6 only 6 (32 is the least).
        for (pairs, want) in [(1e8, 128), (1e7, 66), (1e6, 32)] {
            with_pairs(&mut t, pairs);
            assert_eq!(t.settled_size(&params, true, 10_000), want, "{pairs:e} pairs");
        }
        // A setting that is not a candidate has no predicted cost: the configured size.
        let other = FmmParams {
            leaf_size: 128,
            ..params
        };
        assert_eq!(t.settled_size(&other, true, 10_000), 128);
    }

    #[test]
    fn a_tree_too_coarse_for_the_sample_is_walked_whole() {
        // 2e5 coincident points make one leaf; 2e5 points in three coincident clumps, four
        // cells: neither has the 96 k cells of the cover, so no cell may be left out (the
        // counts would be zero or rest on one clump).
        for clumps in [1, 3] {
            let x: Vec<Vec3> = (0..200_000)
                .map(|i| Vec3::new((i % clumps) as f64, 0.5, 0.25))
                .collect();
            let mut tree = Octree::default();
            tree.rebuild(
                &x,
                TreeLimits {
                    leaf_size: LEAVES[0],
                    max_depth: crate::params::MAX_DEPTH,
                },
            );
            let weight = dry_walk_weights(&tree, 50_000);
            assert!(
                weight.iter().all(|&w| w.to_bits() == 1.0f64.to_bits()),
                "{clumps} clumps"
            );
        }
    }

    #[test]
    fn a_sampled_dry_walk_estimates_the_full_counts() {
        // N = 3e5 with `full` = 5e4: a sample of every 6th of 576 cells, as at N = 1e6 with the
        // default. Each candidate's pairs, translations and translation work (at p = 10, over
        // the bins) are compared with the full walk. Measured: ≤ 3.0 %, 3.8 % and 5.0 % for the
        // uniform cube and the helix, 4.4 %, 3.9 % and 8.2 % for the Plummer cluster (≤ 7 % at
        // N = 1e6 with the default, uniform and helix). The bound of 10 % is below the
        // 15 % by which a candidate must be predicted cheaper to replace an accepted setting
        // (`SWITCH_GAIN`), and the choice among candidates closer than that matters little.
        use crate::testing::Distribution;
        for dist in [Distribution::Uniform, Distribution::Helix, Distribution::Plummer] {
            let c = crate::testing::cloud(dist, 300_000, 3);
            let mut tree = Octree::default();
            let limits = TreeLimits {
                leaf_size: LEAVES[0],
                max_depth: crate::params::MAX_DEPTH,
            };
            tree.rebuild(&c.positions, limits);
            let totals = |full: usize| {
                let weight = dry_walk_weights(&tree, full);
                let walk = DryWalk::new(&tree, &tree, &weight, Some(6.0 * c.h()));
                let per: Vec<_> = task_roots(&tree, 96).iter().map(|&r| walk.counted(r)).collect();
                (0..N_WALKS)
                    .map(|w| per.iter().fold(WalkCounts::ZERO, |a, t| a.add(&t[w])))
                    .collect::<Vec<_>>()
            };
            assert!(dry_walk_weights(&tree, 50_000).contains(&0.0), "the walk is sampled");
            let (exact, sampled) = (totals(usize::MAX), totals(50_000));
            for w in 0..N_WALKS {
                let work = |x: &WalkCounts| {
                    let counts = Counts {
                        theta: 0.5,
                        leaf: 64,
                        m2l: x.m2l,
                        m2l_harmonic: x.m2l_harmonic,
                        pairs: x.pairs,
                        cells: 0.0,
                    };
                    counts.m2l_work(10).0
                };
                let rel = |a: f64, b: f64| (a - b).abs() / b;
                let (e, s) = (&exact[w], &sampled[w]);
                let m2l = |x: &WalkCounts| x.m2l.iter().sum::<f64>();
                let errors = [rel(s.pairs, e.pairs), rel(m2l(s), m2l(e)), rel(work(s), work(e))];
                assert!(errors.iter().all(|&x| x <= 0.1), "{dist:?}, walk {w}: {errors:?}");
            }
        }
    }

    #[test]
    fn one_walk_for_all_candidates_counts_what_separate_walks_and_evaluations_count() {
        // N = 3e4: even at leaf 256 the task roots lie above the leaves (with fewer leaves than
        // tasks they would not, and the walk from a root inside a leaf is not the evaluation's).
        let c = crate::testing::cloud(crate::testing::Distribution::Helix, 30_000, 5);
        let limits = TreeLimits {
            leaf_size: LEAVES[0],
            max_depth: crate::params::MAX_DEPTH,
        };
        let mut tree = Octree::default();
        tree.rebuild(&c.positions, limits);
        let weight = vec![1.0; tree.cells.len()];
        let walk = DryWalk::new(&tree, &tree, &weight, Some(4.0 * c.h()));
        let bits = |w: &WalkCounts| {
            let mut v = vec![w.pairs.to_bits()];
            v.extend(w.m2l.iter().chain(&w.m2l_harmonic).map(|x| x.to_bits()));
            v
        };
        // A walk with one live bit is the plain walk of that candidate; the joint walk must give
        // each candidate exactly those counts (integer-valued sums, so the equality is exact),
        // and touch no other.
        let joint = walk.counted(0);
        let untouched = bits(&WalkCounts::ZERO);
        for w in 0..N_WALKS {
            let mut alone = [WalkCounts::ZERO; N_WALKS];
            walk.count(0, 0, 1 << w, &mut alone);
            assert!(
                alone[w].pairs > 0.0 && alone[w].m2l.iter().sum::<f64>() > 0.0,
                "walk {w}"
            );
            assert_eq!(bits(&joint[w]), bits(&alone[w]), "walk {w}");
            assert!(alone.iter().enumerate().all(|(v, a)| v == w || bits(a) == untouched));
        }
        // Against the evaluations themselves: the interactions the traversal of the leaf-L tree
        // counts, from the same task roots (the walk's exact counts), at two of the θ.
        let roots = task_roots(&tree, 96);
        let per_task: Vec<_> = roots.iter().map(|&r| walk.counted(r)).collect();
        let sources = crate::Sources::new(&c.positions).with_vortex(&c.alpha);
        for i in [0, 3] {
            for (k, &leaf) in LEAVES.iter().enumerate() {
                let total = per_task
                    .iter()
                    .fold(WalkCounts::ZERO, |a, t| a.add(&t[i * N_LEAVES + k]));
                let theta = THETAS[i];
                let params = FmmParams {
                    order: 4,
                    theta,
                    leaf_size: leaf,
                    ..FmmParams::default()
                };
                let kernel = crate::Gaussian::new(c.h()).expect("valid sigma");
                let mut fmm = crate::Fmm::new(kernel, params).expect("valid");
                let (_, stats) = fmm
                    .evaluate(&sources, crate::Targets::Sources, crate::Output::Velocity)
                    .expect("valid");
                assert_eq!(total.pairs as u64, stats.n_p2p_pairs, "θ {theta}, leaf {leaf}");
                assert_eq!(
                    total.m2l.iter().sum::<f64>() as u64,
                    stats.n_m2l,
                    "θ {theta}, leaf {leaf}"
                );
            }
        }
    }

    #[test]
    fn the_tuner_counts_what_evaluations_count_on_a_small_cloud() {
        // 4000 points: the trees of leaf sizes 128 and 256 are all leaves before there are 96
        // cells, so their evaluations start at coarser task roots than the fine tree's; the
        // tuner's counts (one walk per distinct set of roots) equal the evaluations' exactly
        // anyway, for every leaf size at two θ (integer-valued sums).
        let c = crate::testing::cloud(crate::testing::Distribution::Helix, 4000, 3);
        let kernel = crate::Gaussian::new(c.h()).expect("valid sigma");
        let sources = crate::Sources::new(&c.positions).with_vortex(&c.alpha);
        let problem = Problem {
            sources: &sources,
            targets: &c.positions,
            output: Output::Velocity,
            max_depth: crate::params::MAX_DEPTH,
        };
        let mut tuner = Tuner::new(1e-6, TuneConfig::default());
        tuner.refresh_counts(&kernel, &problem);
        let mut fine = Octree::default();
        fine.rebuild(
            &c.positions,
            TreeLimits {
                leaf_size: LEAVES[0],
                max_depth: crate::params::MAX_DEPTH,
            },
        );
        let coarse = task_roots_with(&fine, MIN_TASKS, |c| c.is_leaf() || c.len() <= LEAVES[N_LEAVES - 1]);
        assert_ne!(
            coarse,
            task_roots(&fine, MIN_TASKS),
            "the case must exercise coarser roots"
        );
        for i in [0, 3] {
            for &leaf in &LEAVES {
                let params = FmmParams {
                    order: 4,
                    theta: THETAS[i],
                    leaf_size: leaf,
                    singular_tol: Some(tuner.singular_tol()),
                    ..FmmParams::default()
                };
                let counted = tuner
                    .counts
                    .iter()
                    .find(|k| same_candidate(k, &params))
                    .expect("every candidate is counted");
                let mut fmm = crate::Fmm::new(kernel, params).expect("valid");
                let (_, stats) = fmm
                    .evaluate(&sources, crate::Targets::Sources, Output::Velocity)
                    .expect("valid");
                assert_eq!(counted.pairs as u64, stats.n_p2p_pairs, "θ {}, leaf {leaf}", THETAS[i]);
                assert_eq!(counted.n_m2l() as u64, stats.n_m2l, "θ {}, leaf {leaf}", THETAS[i]);
            }
        }
    }

    #[test]
    fn the_walk_counts_what_evaluations_count_with_per_particle_cores() {
        // Cores spread by 3 either way: pairs closer than their source cell's switch (8 times
        // its largest core) are not translated, in the walk as in the traversal, so the counts
        // of every leaf size at two θ equal the evaluations' exactly (integer-valued sums).
        let c = crate::testing::cloud(crate::testing::Distribution::Helix, 30_000, 6);
        let cores = crate::testing::spread_core_sizes(c.positions.len(), c.h(), 3.0, 6);
        let kernel = crate::Gaussian::new(c.h()).expect("valid sigma");
        let limits = TreeLimits {
            leaf_size: LEAVES[0],
            max_depth: crate::params::MAX_DEPTH,
        };
        let mut tree = Octree::default();
        tree.rebuild(&c.positions, limits);
        let far = kernel.singular_beyond().expect("the Gaussian has a switch");
        let mut switches = Vec::new();
        cell_switches(&tree, |i| 1.0 / cores[tree.perm[i] as usize], far, c.h(), &mut switches);
        let weight = vec![1.0; tree.cells.len()];
        let walk = DryWalk::new(&tree, &tree, &weight, Some(far)).with_cell_switch(Some(&switches));
        let per_task: Vec<_> = task_roots(&tree, 96).iter().map(|&r| walk.counted(r)).collect();
        let sources = crate::Sources::new(&c.positions)
            .with_vortex(&c.alpha)
            .with_core_sizes(&cores);
        for i in [0, 3] {
            for (k, &leaf) in LEAVES.iter().enumerate() {
                let total = per_task
                    .iter()
                    .fold(WalkCounts::ZERO, |a, t| a.add(&t[i * N_LEAVES + k]));
                let params = FmmParams {
                    order: 4,
                    theta: THETAS[i],
                    leaf_size: leaf,
                    ..FmmParams::default()
                };
                let mut fmm = crate::Fmm::new(kernel, params).expect("valid");
                let (_, stats) = fmm
                    .evaluate(&sources, crate::Targets::Sources, crate::Output::Velocity)
                    .expect("valid");
                let m2l = total.m2l.iter().sum::<f64>();
                assert!(m2l > 0.0, "θ {}, leaf {leaf}", THETAS[i]);
                assert_eq!(total.pairs as u64, stats.n_p2p_pairs, "θ {}, leaf {leaf}", THETAS[i]);
                assert_eq!(m2l as u64, stats.n_m2l, "θ {}, leaf {leaf}", THETAS[i]);
                assert_eq!(total.m2l_harmonic.iter().sum::<f64>().to_bits(), m2l.to_bits());
            }
        }
    }

    #[test]
    fn bin_edges_give_the_bins_of_the_log_ratio() {
        // The bin of ρ by the edges equals ⌊L · ln θ'/ln ρ⌋ (capped at L − 1), the traversal's l,
        // except within rounding of an edge: the two computations may round differently there,
        // so ρ within 1e-12 relative of an edge is skipped.
        use crate::traversal::pair_log_ratio;
        for theta in THETAS {
            let edges = bin_edges(theta);
            assert!(edges.windows(2).all(|w| w[0] < w[1]));
            let mut rng = crate::testing::SplitMix64::new(3);
            for i in 0..20_000 {
                let rho = if i == 0 { 0.0 } else { theta * rng.uniform().powi(3) };
                let rho2 = rho * rho;
                if edges.iter().any(|&e| (rho2 / e - 1.0).abs() < 1e-12) {
                    continue;
                }
                let by_log = ((pair_log_ratio(theta, rho) * L_BINS as f64) as usize).min(L_BINS - 1);
                let by_edges = edges.partition_point(|&e| e <= rho2);
                assert_eq!(by_edges, by_log, "θ {theta}, ρ {rho}");
            }
        }
    }

    #[test]
    fn a_lower_order_of_the_accepted_setting_is_taken_without_the_margin() {
        // One candidate walk (θ 0.5, leaf 64) whose cost is nearly all near-field pairs, so every
        // order costs within a few per cent of every other: the hysteresis alone would keep the
        // accepted (10, 0.5, 64). The prior model (ε = 1e-3, re-exploration target ε/3) first
        // meets the target at order 8 for θ = 0.5 (1.9e-4; order 7 predicts 4.1e-4).
        let mut t = Tuner::new(1e-3, TuneConfig::default());
        t.costs = Some((
            UnitCosts {
                pair: 1e-9,
                m2l_term: 1e-12,
                tensor_term: 1e-12,
                near_scale: 1.0,
                far_scale: 1.0,
            },
            true,
        ));
        let walk = |theta: f64, pairs: f64| Counts {
            theta,
            leaf: 64,
            m2l: [1e3; L_BINS],
            m2l_harmonic: [0.0; L_BINS],
            pairs,
            cells: 0.0,
        };
        t.counts = vec![walk(0.5, 1e8)];
        let good = FmmParams {
            order: 10,
            theta: 0.5,
            leaf_size: 64,
            singular_tol: Some(t.singular_tol()),
            ..FmmParams::default()
        };
        t.good = Some(good);
        let lowered = FmmParams { order: 8, ..good };
        assert!(t.cost_of(&lowered, true) > SWITCH_GAIN * t.cost_of(&good, true));
        assert_eq!(t.choose(true, good.max_depth), lowered);
        // Another walk a little cheaper than the lowered setting, but not by the margin: the
        // lowered setting is kept.
        t.counts.push(walk(0.4, 0.95e8));
        assert_eq!(t.choose(true, good.max_depth), lowered);
        // A lowered order that failed is not tried again; the next one up is.
        t.failed.push(lowered);
        assert_eq!(t.choose(true, good.max_depth), FmmParams { order: 9, ..good });
    }

    #[test]
    fn prediction_is_never_below_a_measurement_of_the_same_setting() {
        // Three settings on the line ln ε = −4 + x and one, (8, 0.6), measured 5× above it: the
        // least-squares line passes below that measurement, the prediction must not.
        let mut t = Tuner::new(1e-3, TuneConfig::default());
        let push = |t: &mut Tuner, p: usize, theta: f64, above: f64| {
            let x = model_x(p, theta);
            let ln = -4.0 + x + above.ln();
            t.records.push(Record {
                x,
                ln_err: [ln - 1.0, ln],
                has_gradient: true,
            });
        };
        for (p, theta) in [(4, 0.5), (10, 0.4), (12, 0.7)] {
            push(&mut t, p, theta, 1.0);
        }
        push(&mut t, 8, 0.6, 5.0);
        let measured = (-4.0 + model_x(8, 0.6)).exp() * 5.0;
        assert!(t.model(8, 0.6, true) < 0.9 * measured, "the fit should pass below");
        let got = t.predict(8, 0.6, true);
        assert!((got / measured - 1.0).abs() < 1e-12, "{got:e} vs {measured:e}");
        // Velocity only: the floor is the velocity's own measurement (e times lower here).
        let got_u = t.predict(8, 0.6, false);
        assert!(got_u >= measured / std::f64::consts::E * (1.0 - 1e-12), "{got_u:e}");
        // Other settings keep the model.
        assert!(t.predict(9, 0.6, true).to_bits() == t.model(9, 0.6, true).to_bits());
    }
}

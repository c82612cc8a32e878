//! The FMM evaluation: validate → trees → upward pass → interactions and downward pass per target
//! subtree → scatter to the caller's order.

use std::time::Instant;

use rayon::prelude::{IntoParallelIterator, ParallelIterator};

use crate::direct::{PairMode, PointField, SourceSoa, validate_inputs};
use crate::error::{FmmError, ParamError};
use crate::expansion::MultiIndexTable;
use crate::images::{Images, check_replicated};
use crate::kernel::gaussian::SINGULAR_BEYOND_SIGMAS;
use crate::kernel::{Kernel, Output};
use crate::params::{FmmParams, Par};
use crate::passes::{Downward, fold_all_harmonic, upward_subtree, upward_top_cell};
use crate::sources::{Field, Sources, Targets};
use crate::tolerance::{Accuracy, ErrorEstimate, Problem, TuneConfig, Tuner};
use crate::traversal::{
    Counts, HarmonicLocals, PendingM2l, RISK_CORES, Scene, TaskOutput, cell_switches, risky_targets,
};
use crate::tree::{Octree, TreeLimits, task_roots};
use crate::workspace::Workspace;

/// Number of independent subtrees the work is cut into (fixed, so results never depend on threads).
pub(crate) const MIN_TASKS: usize = 96;

/// Diagnostics of one evaluation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stats {
    /// Tree builds and source sorting (s).
    pub t_build_s: f64,
    /// Upward pass (s).
    pub t_upward_s: f64,
    /// Traversal with M2L and P2P, and the downward pass (s).
    pub t_interact_s: f64,
    /// Whole evaluation including validation and scatter (s).
    pub t_total_s: f64,
    /// Thread time (summed over tasks) of the traversal with its M2L and of the downward pass (s).
    pub t_far_thread_s: f64,
    /// Thread time (summed over tasks) of the near field (s).
    pub t_near_thread_s: f64,
    /// Number of M2L translations.
    pub n_m2l: u64,
    /// Number of particle–particle pairs in the near field.
    pub n_p2p_pairs: u64,
    /// Source-tree depth.
    pub depth: usize,
    /// Source-tree leaves.
    pub n_leaves: usize,
    /// The parameters used (chosen by tolerance mode, or the fixed ones).
    pub params: FmmParams,
    /// Tolerance mode: the sampled error of the returned result and how it was reached.
    pub estimate: Option<ErrorEstimate>,
}

/// A fast multipole evaluator for kernel `K`, keeping its workspace between calls.
///
/// # Example
/// ```
/// use vortex_fmm::{direct, Fmm, FmmParams, Gaussian, Output, Par, Sources, Targets, Vec3};
/// let n = 2000;
/// let x: Vec<Vec3> = (0..n).map(|i| { let t = i as f64; Vec3::new((t * 0.37).sin(), (t * 0.71).cos(), (t * 0.13).sin()) }).collect();
/// let a: Vec<Vec3> = (0..n).map(|i| Vec3::new(1.0, (i % 3) as f64, -0.5)).collect();
/// let kernel = Gaussian::new(0.05).unwrap();
/// let mut fmm = Fmm::new(kernel, FmmParams::with_order_theta(10, 0.5)).unwrap();
/// let sources = Sources::new(&x).with_vortex(&a);
/// let (field, _stats) = fmm.evaluate(&sources, Targets::Sources, Output::Velocity).unwrap();
/// let exact = direct::evaluate(fmm.kernel(), &sources, Targets::Sources, Output::Velocity, Par::Rayon).unwrap();
/// let err: f64 = field.velocity.iter().zip(&exact.velocity).map(|(u, v)| (u - v).norm_squared()).sum::<f64>().sqrt();
/// let norm: f64 = exact.velocity.iter().map(|v| v.norm_squared()).sum::<f64>().sqrt();
/// assert!(err / norm < 1e-5); // measured 2e-6 at p = 10, θ = 0.5
/// ```
#[derive(Clone, Debug)]
pub struct Fmm<K: Kernel> {
    kernel: K,
    params: FmmParams,
    ws: Workspace,
    tuner: Option<Tuner>,
}

impl<K: Kernel> Fmm<K> {
    /// A new evaluator with fixed parameters; checks the kernel and the parameters.
    pub fn new(kernel: K, params: FmmParams) -> Result<Self, FmmError> {
        kernel.validate()?;
        params.validate()?;
        Ok(Self {
            kernel,
            params,
            ws: Workspace::default(),
            tuner: None,
        })
    }

    /// A new evaluator in tolerance mode (see [`tolerance`](crate::tolerance)): each evaluation
    /// picks order, θ and leaf size so that the sampled relative L2 errors of u (and ∇u when asked)
    /// are at most `eps`, and reports its estimate in [`Stats::estimate`].
    ///
    /// # Example
    /// ```
    /// use vortex_fmm::{Fmm, Gaussian, Output, Sources, Targets};
    /// use vortex_fmm::testing::{cloud, Distribution};
    /// let c = cloud(Distribution::Sheet, 4000, 2);
    /// let mut fmm = Fmm::with_tolerance(Gaussian::new(c.h()).unwrap(), 1e-6).unwrap();
    /// let sources = Sources::new(&c.positions).with_vortex(&c.alpha);
    /// let (_field, stats) = fmm.evaluate(&sources, Targets::Sources, Output::VelocityGradient).unwrap();
    /// let est = stats.estimate.unwrap();
    /// assert!(est.met && est.max() <= 1e-6);
    /// ```
    pub fn with_tolerance(kernel: K, eps: f64) -> Result<Self, FmmError> {
        Self::with_tolerance_config(kernel, eps, TuneConfig::default())
    }

    /// [`with_tolerance`](Self::with_tolerance) with explicit settings of the tolerance mode,
    /// checked by [`TuneConfig::validate`].
    pub fn with_tolerance_config(kernel: K, eps: f64, config: TuneConfig) -> Result<Self, FmmError> {
        if !(eps > 0.0 && eps < 1.0) {
            return Err(ParamError::InvalidTolerance { eps }.into());
        }
        config.validate()?;
        let mut fmm = Self::new(kernel, FmmParams::default())?;
        fmm.tuner = Some(Tuner::new(eps, config));
        Ok(fmm)
    }

    /// A new evaluator for either kind of [`Accuracy`].
    pub fn with_accuracy(kernel: K, accuracy: Accuracy) -> Result<Self, FmmError> {
        match accuracy {
            Accuracy::Fixed(params) => Self::new(kernel, params),
            Accuracy::Tolerance(eps) => Self::with_tolerance(kernel, eps),
        }
    }

    /// The kernel.
    pub fn kernel(&self) -> &K {
        &self.kernel
    }

    /// The parameters (in tolerance mode: those chosen for the last evaluation).
    pub fn params(&self) -> &FmmParams {
        &self.params
    }

    /// The requested accuracy.
    pub fn accuracy(&self) -> Accuracy {
        match &self.tuner {
            Some(t) => Accuracy::Tolerance(t.eps),
            None => Accuracy::Fixed(self.params),
        }
    }

    /// Switches to fixed parameters (leaving tolerance mode; the workspace is kept).
    pub fn set_params(&mut self, params: FmmParams) -> Result<(), FmmError> {
        params.validate()?;
        self.params = params;
        self.tuner = None;
        Ok(())
    }

    /// The workspace (e.g. to read its memory footprint).
    pub fn workspace(&self) -> &Workspace {
        &self.ws
    }

    /// Evaluates the field of `sources` at `targets`; see [`evaluate_into`](Self::evaluate_into).
    pub fn evaluate(
        &mut self,
        sources: &Sources<'_>,
        targets: Targets<'_>,
        output: Output,
    ) -> Result<(Field, Stats), FmmError> {
        let mut field = Field::default();
        let stats = self.evaluate_into(sources, targets, output, &mut field)?;
        Ok((field, stats))
    }

    /// Evaluates the field of `sources` at `targets` into `field` (overwritten, caller's order).
    ///
    /// All inputs are validated first; on error nothing is computed and `field` is untouched.
    pub fn evaluate_into(
        &mut self,
        sources: &Sources<'_>,
        targets: Targets<'_>,
        output: Output,
        field: &mut Field,
    ) -> Result<Stats, FmmError> {
        self.evaluate_with_images_into(sources, targets, &Images::none(), output, field)
    }

    /// Evaluates the field of `sources` and all their `images` at `targets` (which stay in the
    /// modelled part; `Targets::Sources` means the untransformed source positions). See
    /// [`evaluate_into`](Self::evaluate_into) and [`Images`].
    pub fn evaluate_with_images(
        &mut self,
        sources: &Sources<'_>,
        targets: Targets<'_>,
        images: &Images,
        output: Output,
    ) -> Result<(Field, Stats), FmmError> {
        let mut field = Field::default();
        let stats = self.evaluate_with_images_into(sources, targets, images, output, &mut field)?;
        Ok((field, stats))
    }

    /// [`evaluate_with_images`](Self::evaluate_with_images) into `field` (overwritten).
    ///
    /// Every image is placed in the source tree, so the cost grows with the images that are near
    /// the targets (near field and fine M2L), while distant images are reached through coarse
    /// cells. With trivial images this is exactly [`evaluate_into`](Self::evaluate_into).
    pub fn evaluate_with_images_into(
        &mut self,
        sources: &Sources<'_>,
        targets: Targets<'_>,
        images: &Images,
        output: Output,
        field: &mut Field,
    ) -> Result<Stats, FmmError> {
        let start = Instant::now();
        validate_inputs(&self.kernel, sources, &targets)?;
        images.validate()?;
        let trivial = images.is_trivial();
        let mut all = std::mem::take(&mut self.ws.images);
        if !trivial {
            images.replicate_into(sources, &mut all);
            if let Err(e) = check_replicated(sources.len(), &all.positions) {
                self.ws.images = all;
                return Err(e);
            }
        }
        let (src, tgt) = if trivial {
            (*sources, targets)
        } else {
            let points = match targets {
                Targets::Sources => sources.positions,
                Targets::Points(p) => p,
            };
            (all.as_sources(), Targets::Points(points))
        };
        let forest = (!trivial).then_some(Forest {
            base: sources,
            images,
            targets_are_sources: matches!(targets, Targets::Sources),
        });
        let t_replicate = start.elapsed().as_secs_f64();
        let Self {
            kernel,
            params,
            ws,
            tuner,
        } = self;
        let result = match tuner {
            None => Ok(Run {
                kernel,
                params: *params,
                ws,
                forest,
                track_risk: false,
            }
            .evaluate(&src, tgt, output, field)),
            Some(tuner) => {
                let problem = Problem {
                    sources: &src,
                    targets: match tgt {
                        Targets::Sources => src.positions,
                        Targets::Points(p) => p,
                    },
                    output,
                    max_depth: params.max_depth,
                };
                tuner
                    .run(
                        kernel,
                        &problem,
                        |chosen, field| {
                            *params = chosen;
                            let stats = Run {
                                kernel,
                                params: chosen,
                                ws,
                                forest,
                                track_risk: true,
                            }
                            .evaluate(&src, tgt, output, field);
                            (stats, ws.risky_targets.clone())
                        },
                        field,
                    )
                    .map(|(stats, est)| {
                        // The returned try's (the best one when every try missed ε).
                        *params = stats.params;
                        Stats {
                            estimate: Some(est),
                            ..stats
                        }
                    })
            }
        };
        self.ws.images = all;
        let mut stats = result?;
        stats.t_build_s += t_replicate;
        stats.t_total_s = start.elapsed().as_secs_f64();
        Ok(stats)
    }
}

/// One evaluation with fixed parameters: the borrowed parts of an [`Fmm`].
struct Run<'a, K: Kernel> {
    kernel: &'a K,
    params: FmmParams,
    ws: &'a mut Workspace,
    /// With images: the source tree is a forest of transformed copies of the modelled part's tree.
    forest: Option<Forest<'a>>,
    /// Collect the targets under risky translations into `ws.risky_targets` (tolerance mode's
    /// check needs them; a fixed evaluation skips the work).
    track_risk: bool,
}

/// The modelled part of an evaluation with images.
#[derive(Clone, Copy)]
struct Forest<'a> {
    base: &'a Sources<'a>,
    images: &'a Images,
    /// The targets are the modelled sources themselves: their tree is the forest's first copy.
    targets_are_sources: bool,
}

impl<K: Kernel> Run<'_, K> {
    /// The evaluation's singular switch distance ([`FmmParams::singular_tol`]).
    fn singular_beyond(&self) -> Option<f64> {
        match self.params.singular_tol {
            Some(tol) => self.kernel.singular_beyond_within(tol),
            None => self.kernel.singular_beyond(),
        }
    }

    /// The whole evaluation on validated inputs.
    fn evaluate(&mut self, sources: &Sources<'_>, targets: Targets<'_>, output: Output, field: &mut Field) -> Stats {
        let start = Instant::now();
        let mut stats = Stats {
            params: self.params,
            ..Stats::default()
        };
        let table = self.ws.table_for(self.params.order);
        self.build_trees(sources, targets);
        stats.t_build_s = start.elapsed().as_secs_f64();
        self.upward_pass(&table);
        stats.t_upward_s = start.elapsed().as_secs_f64() - stats.t_build_s;
        let counts = self.interactions(&table, output, targets);
        stats.t_interact_s = start.elapsed().as_secs_f64() - stats.t_build_s - stats.t_upward_s;
        self.scatter(targets, output, field);
        stats.n_m2l = counts.m2l;
        stats.n_p2p_pairs = counts.p2p_pairs;
        stats.t_far_thread_s = counts.t_far;
        stats.t_near_thread_s = counts.t_near;
        stats.depth = self.ws.source_tree.depth();
        stats.n_leaves = self.ws.source_tree.n_leaves();
        stats.t_total_s = start.elapsed().as_secs_f64();
        stats
    }

    fn build_trees(&mut self, sources: &Sources<'_>, targets: Targets<'_>) {
        let limits = TreeLimits {
            leaf_size: self.params.leaf_size,
            max_depth: self.params.max_depth,
        };
        let (far, core) = (self.singular_beyond(), self.kernel.core_size());
        let ws = &mut *self.ws;
        match self.forest {
            None => ws.source_tree.rebuild(sources.positions, limits),
            Some(f) if f.targets_are_sources => {
                ws.target_tree.rebuild(f.base.positions, limits);
                ws.source_tree
                    .forest(&ws.target_tree, f.images.transforms(), sources.positions);
            }
            Some(f) => {
                ws.base_tree.rebuild(f.base.positions, limits);
                ws.source_tree
                    .forest(&ws.base_tree, f.images.transforms(), sources.positions);
            }
        }
        ws.soa.fill(sources, Some(&ws.source_tree.perm));
        ws.cell_switch.clear();
        if let (Some(core), Some(far), false) = (core, far, ws.soa.inv_core.is_empty()) {
            let inv_core = &ws.soa.inv_core;
            cell_switches(&ws.source_tree, |i| inv_core[i], far, core, &mut ws.cell_switch);
        }
        if let Targets::Points(points) = targets
            && !self.forest.is_some_and(|f| f.targets_are_sources)
        {
            ws.target_tree.rebuild(points, limits);
        }
        ws.length = expansion_length(&ws.source_tree, targets, &ws.target_tree);
    }

    fn upward_pass(&mut self, table: &MultiIndexTable) {
        let n = table.len();
        let switch = self.singular_beyond();
        let ws = &mut self.ws;
        let tree = &ws.source_tree;
        ws.multipoles.clear();
        ws.multipoles.resize(tree.cells.len() * n, [0.0; 4]);
        let tasks = task_roots(tree, MIN_TASKS);
        let slices = carve(&mut ws.multipoles, n, tree, &tasks);
        let soa = &ws.soa;
        let inv_len = 1.0 / ws.length;
        run(self.params.par, slices, |(root, m)| {
            upward_subtree(tree, soa, table, root, inv_len, m)
        });
        let mut in_task = vec![false; tree.cells.len()];
        for &t in &tasks {
            in_task[t as usize..tree.cells[t as usize].subtree_end as usize].fill(true);
        }
        for id in (0..tree.cells.len() as u32).rev().filter(|&id| !in_task[id as usize]) {
            upward_top_cell(tree, table, id, inv_len, &mut ws.multipoles);
        }
        ws.harmonic_multipoles.clear();
        if switch.is_some() {
            let nh = table.harmonic_len();
            ws.harmonic_multipoles.resize(tree.cells.len() * nh, [0.0; 4]);
            fold_all_harmonic(self.params.par, table, &ws.multipoles, &mut ws.harmonic_multipoles);
        }
    }

    fn interactions(&mut self, table: &MultiIndexTable, output: Output, targets: Targets<'_>) -> Counts {
        let n = table.len();
        let switch = self.singular_beyond();
        let ws = &mut self.ws;
        let target_tree: &Octree = match targets {
            Targets::Sources => &ws.source_tree,
            Targets::Points(_) => &ws.target_tree,
        };
        ws.acc.clear();
        ws.acc.resize(target_tree.perm.len(), PointField::default());
        ws.risky_targets.clear();
        ws.locals.clear();
        ws.locals.resize(target_tree.cells.len() * n, [0.0; 4]);
        let harmonic = !ws.harmonic_multipoles.is_empty();
        if ws.source_tree.cells.is_empty() || target_tree.cells.is_empty() {
            return Counts::default();
        }
        let scene = Scene {
            kernel: &self.kernel,
            table,
            sources: &ws.source_tree,
            targets: target_tree,
            soa: &ws.soa,
            multipoles: &ws.multipoles,
            harmonic_multipoles: harmonic.then_some(&ws.harmonic_multipoles[..]),
            singular_beyond: switch,
            cell_switch: (!ws.cell_switch.is_empty()).then_some(&ws.cell_switch[..]),
            theta: self.params.theta,
            risk_reach: match self.kernel.singular_beyond() {
                // The kernel's own switch is SINGULAR_BEYOND_SIGMAS core sizes for the Gaussian.
                Some(far) if self.track_risk => RISK_CORES * far / SINGULAR_BEYOND_SIGMAS,
                _ => f64::INFINITY,
            },
            mode: PairMode::new(&ws.soa, output, switch, self.kernel.core_size()),
            length: ws.length,
        };
        let tasks = task_roots(target_tree, MIN_TASKS);
        let local_slices = carve(&mut ws.locals, n, target_tree, &tasks);
        let mut outputs = Vec::with_capacity(tasks.len());
        let mut acc_rest: &mut [PointField] = &mut ws.acc;
        let mut consumed = 0;
        for (root, locals) in local_slices {
            let cell = &target_tree.cells[root as usize];
            let rest = std::mem::take(&mut acc_rest);
            let (_, rest) = rest.split_at_mut(cell.begin as usize - consumed);
            let (acc, rest) = rest.split_at_mut(cell.len());
            acc_rest = rest;
            consumed = cell.end as usize;
            let n_cells = (cell.subtree_end - root) as usize;
            outputs.push(TaskOutput {
                root,
                first_target: cell.begin as usize,
                locals,
                has_local: vec![false; n_cells],
                harmonic: HarmonicLocals::new(if harmonic { n_cells } else { 0 }),
                risky: vec![false; if self.track_risk { n_cells } else { 0 }],
                acc,
                pending: PendingM2l::new(table.order(), n),
                near: Vec::new(),
                gathered: SourceSoa::default(),
                counts: Counts::default(),
            });
        }
        let source_roots = &ws.source_tree.roots;
        let down = Downward {
            tree: target_tree,
            table,
            gradient: output.has_gradient(),
            inv_len: 1.0 / ws.length,
        };
        let counts = run(self.params.par, outputs, |mut out| {
            let t0 = Instant::now();
            for &source_root in source_roots {
                scene.interact(out.root, source_root, &mut out);
            }
            scene.flush_m2l(&mut out);
            let t1 = Instant::now();
            scene.near_field(&mut out);
            let t2 = Instant::now();
            down.run(
                out.root,
                out.locals,
                &mut out.has_local,
                &out.harmonic,
                out.acc,
                out.first_target,
            );
            out.counts.t_far = (t1 - t0).as_secs_f64() + t2.elapsed().as_secs_f64();
            out.counts.t_near = (t2 - t1).as_secs_f64();
            (out.counts, risky_targets(target_tree, out.root, &mut out.risky))
        });
        ws.risky_targets.extend(
            counts
                .iter()
                .flat_map(|(_, r)| r.iter().map(|&i| target_tree.perm[i as usize])),
        );
        ws.risky_targets.sort_unstable();
        counts
            .into_iter()
            .map(|(c, _)| c)
            .fold(Counts::default(), |a, c| Counts {
                m2l: a.m2l + c.m2l,
                p2p_pairs: a.p2p_pairs + c.p2p_pairs,
                t_far: a.t_far + c.t_far,
                t_near: a.t_near + c.t_near,
            })
    }

    fn scatter(&self, targets: Targets<'_>, output: Output, field: &mut Field) {
        let tree = match targets {
            Targets::Sources => &self.ws.source_tree,
            Targets::Points(_) => &self.ws.target_tree,
        };
        field.reset(tree.perm.len(), output.has_gradient());
        for (acc, &i) in self.ws.acc.iter().zip(&tree.perm) {
            field.velocity[i as usize] = acc.to_vec3();
            if output.has_gradient() {
                field.gradient[i as usize] = acc.to_mat3();
            }
        }
    }
}

/// The length unit ℓ of the expansions: the larger root radius, or 1 when every point coincides
/// (then no cell pair is ever well separated and the value is irrelevant).
fn expansion_length(sources: &Octree, targets: Targets<'_>, target_tree: &Octree) -> f64 {
    let radius = |t: &Octree| t.cells.first().map_or(0.0, |c| c.radius);
    let r = match targets {
        Targets::Sources => radius(sources),
        Targets::Points(_) => radius(sources).max(radius(target_tree)),
    };
    if r > 0.0 && r.is_finite() { r } else { 1.0 }
}

/// Splits a per-cell coefficient array (n per cell) into the disjoint slices of the task subtrees.
fn carve<'a, T>(data: &'a mut [T], n: usize, tree: &Octree, tasks: &[u32]) -> Vec<(u32, &'a mut [T])> {
    let mut out = Vec::with_capacity(tasks.len());
    let mut rest = data;
    let mut consumed = 0usize;
    for &root in tasks {
        let end = tree.cells[root as usize].subtree_end as usize;
        let (_, tail) = rest.split_at_mut((root as usize - consumed) * n);
        let (mine, tail) = tail.split_at_mut((end - root as usize) * n);
        out.push((root, mine));
        rest = tail;
        consumed = end;
    }
    out
}

/// Runs `f` on every item, in parallel or not; results in item order.
fn run<T: Send, R: Send>(par: Par, items: Vec<T>, f: impl Fn(T) -> R + Sync + Send) -> Vec<R> {
    match par {
        Par::Seq => items.into_iter().map(f).collect(),
        Par::Rayon => items.into_par_iter().map(f).collect(),
    }
}

//! The C interface of vortex-fmm (`include/vortex_fmm.h`): an opaque evaluator handle
//! (create / evaluate / free), image sets, the direct sum, integer status codes and a thread-local
//! error message. The maths is that of the Rust crate; arrays are flat, row-major `double`:
//! points and vectors `3n` (x, y, z per point), gradients `9m` with `g[9t + 3i + j] = ∂u_i/∂x_j`.
//!
//! Every entry point validates its input before any work, writes its outputs only on success,
//! and never unwinds into C: a panic becomes [`VFMM_ERR_INTERNAL`].

use std::borrow::Cow;
use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};

use vortex_fmm::dynamic::{AnyFmm, KernelSpec, direct_evaluate};
use vortex_fmm::{Accuracy, Field, FmmError, FmmParams, Images, Output, Par, Sources, Stats, Targets, Vec3};

/// Success.
pub const VFMM_OK: i32 = 0;
/// A required pointer argument is NULL.
pub const VFMM_ERR_NULL_POINTER: i32 = 1;
/// A NaN or infinite value in an input array.
pub const VFMM_ERR_NON_FINITE: i32 = 2;
/// A mollified kernel's core size is not finite and > 0.
pub const VFMM_ERR_INVALID_CORE_SIZE: i32 = 3;
/// Invalid FMM parameters (order, θ, leaf size, tolerance, threads).
pub const VFMM_ERR_INVALID_PARAMS: i32 = 4;
/// An image set that cannot be built.
pub const VFMM_ERR_INVALID_IMAGES: i32 = 5;
/// A kernel code that is not one of `VFMM_KERNEL_*`.
pub const VFMM_ERR_UNKNOWN_KERNEL: i32 = 6;
/// Inconsistent array lengths (e.g. `targets == NULL` with `m != n`).
pub const VFMM_ERR_LENGTH_MISMATCH: i32 = 7;
/// A bug in the library (a caught panic); the message says where.
pub const VFMM_ERR_INTERNAL: i32 = 99;

/// Kernel codes, in the order of [`vortex_fmm::dynamic::KERNEL_NAMES`].
pub const VFMM_KERNEL_SINGULAR: i32 = 0;
/// The Gaussian kernel (core size = standard deviation σ).
pub const VFMM_KERNEL_GAUSSIAN: i32 = 1;
/// The Rosenhead–Moore kernel (core size = δ).
pub const VFMM_KERNEL_ROSENHEAD_MOORE: i32 = 2;
/// The Winckelmans–Leonard kernel (core size = δ).
pub const VFMM_KERNEL_WINCKELMANS_LEONARD: i32 = 3;

/// Options of an evaluator (`vfmm_options` in C); start from [`vfmm_default_options`].
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct VfmmOptions {
    /// Expansion order p (fixed mode).
    pub order: i32,
    /// Opening angle θ in [0, 1) (fixed mode).
    pub theta: f64,
    /// Largest number of points in a leaf (fixed mode).
    pub leaf_size: i32,
    /// Tolerance mode with this relative L2 error when positive (order, θ, leaf size are then
    /// chosen); 0 for fixed parameters.
    pub tol: f64,
    /// Threads: 0 for every core, else this many (a pool owned by the handle).
    pub threads: i32,
    /// Fixed mode: in (0, 1), hand a pair to the singular kernel where the two agree to this
    /// relative amount (`FmmParams::singular_tol`, faster); 0 for the kernel's own switch (8σ for
    /// the Gaussian). Tolerance mode sets it itself (tol/10) and refuses another value.
    pub singular_tol: f64,
}

/// Diagnostics of the last evaluation (`vfmm_stats` in C).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct VfmmStats {
    /// Wall time of the evaluation (s).
    pub t_total_s: f64,
    /// Expansion order used.
    pub order: i32,
    /// θ used.
    pub theta: f64,
    /// Leaf size used.
    pub leaf_size: i32,
    /// M2L translations.
    pub n_m2l: u64,
    /// Near-field particle pairs.
    pub n_p2p_pairs: u64,
    /// Tolerance mode: sampled relative L2 error of u (−1 with fixed parameters).
    pub est_err_u: f64,
    /// Tolerance mode: sampled relative L2 error of ∇u (−1 when not computed).
    pub est_err_gradu: f64,
    /// Tolerance mode: 1 when the estimate met the tolerance, 0 otherwise (−1 with fixed parameters).
    pub est_met: i32,
    /// The relative agreement at which pairs were handed to the singular kernel (0: the kernel's
    /// own switch).
    pub singular_tol: f64,
}

/// An evaluator (`vfmm_fmm` in C): the engine, its workspace, an output buffer, the last stats.
pub struct VfmmFmm {
    fmm: AnyFmm,
    field: Field,
    stats: Option<Stats>,
    pool: Option<rayon::ThreadPool>,
}

/// A set of image copies of the sources (`vfmm_images` in C).
pub struct VfmmImages(Images);

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_error(msg: &str) {
    let c = CString::new(msg.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// An error: its status code and message.
struct Failure(i32, String);

impl From<FmmError> for Failure {
    fn from(e: FmmError) -> Self {
        let code = match &e {
            FmmError::NonFinite { .. } => VFMM_ERR_NON_FINITE,
            FmmError::InvalidCoreSize { .. }
            | FmmError::CoreSizeOutOfRange { .. }
            | FmmError::CoreSizesUnsupported { .. } => VFMM_ERR_INVALID_CORE_SIZE,
            FmmError::LengthMismatch { .. } => VFMM_ERR_LENGTH_MISMATCH,
            FmmError::InvalidParams(_) | FmmError::InvalidCutoff { .. } | FmmError::InvalidWeightAmplitude { .. } => {
                VFMM_ERR_INVALID_PARAMS
            }
            FmmError::InvalidImages(_) => VFMM_ERR_INVALID_IMAGES,
            FmmError::UnknownKernel { .. } => VFMM_ERR_UNKNOWN_KERNEL,
            _ => VFMM_ERR_INTERNAL,
        };
        Failure(code, e.to_string())
    }
}

fn null(what: &str) -> Failure {
    Failure(VFMM_ERR_NULL_POINTER, format!("{what} is NULL; pass a valid pointer"))
}

/// Runs `f`, turning its error or a panic into a status code and the thread's error message.
fn guard(f: impl FnOnce() -> Result<(), Failure>) -> i32 {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => {
            set_error("");
            VFMM_OK
        }
        Ok(Err(Failure(code, msg))) => {
            set_error(&msg);
            code
        }
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            set_error(&format!("internal error in vortex-fmm (please report): {what}"));
            VFMM_ERR_INTERNAL
        }
    }
}

/// `len` doubles at `ptr` as a slice (empty for `len == 0`, whatever `ptr` is).
///
/// # Safety
/// For `len > 0`, `ptr` must be non-null, aligned for `f64` and point to `len` readable doubles
/// that stay unchanged for `'a`.
unsafe fn doubles<'a>(ptr: *const f64, len: usize, what: &str) -> Result<&'a [f64], Failure> {
    if len == 0 {
        return Ok(&[]);
    }
    if ptr.is_null() {
        return Err(null(what));
    }
    if !ptr.is_aligned() {
        return Err(Failure(
            VFMM_ERR_NULL_POINTER,
            format!("{what} is not aligned for double; pass a double array"),
        ));
    }
    // SAFETY: non-null and aligned, and the caller guarantees `len` readable, aligned, unchanging doubles.
    Ok(unsafe { std::slice::from_raw_parts(ptr, len) })
}

/// Like [`doubles`] for an optional array: NULL is `None`.
///
/// # Safety
/// As [`doubles`] when `ptr` is non-null.
unsafe fn optional_doubles<'a>(ptr: *const f64, len: usize) -> Option<&'a [f64]> {
    if ptr.is_null() {
        return None;
    }
    // SAFETY: non-null here; the rest is the caller's guarantee.
    Some(unsafe { doubles(ptr, len, "") }.unwrap_or(&[]))
}

/// `n` points (3n doubles) at `ptr`.
///
/// # Safety
/// As [`doubles`] with `len = 3n`.
unsafe fn points<'a>(ptr: *const f64, n: usize, what: &str) -> Result<&'a [Vec3], Failure> {
    let len = n
        .checked_mul(3)
        .ok_or_else(|| Failure(VFMM_ERR_LENGTH_MISMATCH, format!("{what}: n = {n} is too large")))?;
    // SAFETY: forwarded to the caller.
    let flat = unsafe { doubles(ptr, len, what) }?;
    Ok(bytemuck::cast_slice(flat))
}

/// The raw arguments of `vfmm_evaluate` and `vfmm_direct`, as the caller passed them.
struct RawProblem {
    n: usize,
    positions: *const f64,
    alpha: *const f64,
    source: *const f64,
    dipole: *const f64,
    core_sizes: *const f64,
    m: usize,
    targets: *const f64,
    images: *const VfmmImages,
    velocity: *mut f64,
    gradient: *mut f64,
}

/// One evaluation's inputs read from the caller's arrays, and where its outputs go.
struct Problem<'a> {
    sources: Sources<'a>,
    targets: Targets<'a>,
    images: Cow<'a, Images>,
    output: Output,
    m: usize,
    velocity: *mut f64,
    gradient: *mut f64,
}

impl RawProblem {
    /// Reads and checks the pointers (NULL where required, m = n without targets).
    ///
    /// # Safety
    /// The array contract of `vfmm_evaluate` in the header: `positions` 3n doubles, `alpha` and
    /// `dipole` 3n or NULL, `source` and `core_sizes` n or NULL, `targets` 3m or NULL, `images`
    /// NULL or live, all unchanged for `'a`.
    unsafe fn read<'a>(self) -> Result<Problem<'a>, Failure> {
        let RawProblem { n, m, .. } = self;
        if self.velocity.is_null() && m > 0 {
            return Err(null("velocity"));
        }
        // SAFETY: here and below, the caller guarantees the array sizes of the header's contract.
        let x = unsafe { points(self.positions, n, "positions") }?;
        let mut sources = Sources::new(x);
        if !self.alpha.is_null() {
            // SAFETY: 3n doubles at a non-null alpha.
            sources.vortex = Some(unsafe { points(self.alpha, n, "alpha") }?);
        }
        // SAFETY: n doubles at source, or NULL.
        sources.source = unsafe { optional_doubles(self.source, n) };
        // SAFETY: n doubles at core_sizes, or NULL.
        sources.core_size = unsafe { optional_doubles(self.core_sizes, n) };
        if !self.dipole.is_null() {
            // SAFETY: 3n doubles at a non-null dipole.
            sources.dipole = Some(unsafe { points(self.dipole, n, "dipole") }?);
        }
        let targets = if self.targets.is_null() {
            if m != n {
                return Err(Failure(
                    VFMM_ERR_LENGTH_MISMATCH,
                    format!("targets is NULL (evaluate at the sources) but m = {m} differs from n = {n}"),
                ));
            }
            Targets::Sources
        } else {
            // SAFETY: 3m doubles at a non-null targets.
            Targets::Points(unsafe { points(self.targets, m, "targets") }?)
        };
        // SAFETY: NULL or a live image set.
        let images = match unsafe { self.images.as_ref() } {
            Some(i) => Cow::Borrowed(&i.0),
            None => Cow::Owned(Images::none()),
        };
        let output = if self.gradient.is_null() {
            Output::Velocity
        } else {
            Output::VelocityGradient
        };
        Ok(Problem {
            sources,
            targets,
            images,
            output,
            m,
            velocity: self.velocity,
            gradient: self.gradient,
        })
    }
}

impl Problem<'_> {
    /// Writes `field` to the caller's outputs.
    ///
    /// # Safety
    /// Room for 3m doubles at `velocity` and 9m at a non-null `gradient` (the header's contract).
    unsafe fn write(&self, field: &Field) {
        // SAFETY: forwarded.
        unsafe { write_field(field, self.m, self.velocity, self.gradient) }
    }
}

/// Copies `field` into the caller's `velocity` (3m) and, if non-null, `gradient` (9m, row-major).
///
/// # Safety
/// `velocity` must point to 3m writable doubles and `gradient` (if non-null) to 9m.
unsafe fn write_field(field: &Field, m: usize, velocity: *mut f64, gradient: *mut f64) {
    if m == 0 {
        return;
    }
    // SAFETY: the caller guarantees 3m writable doubles at `velocity` (checked non-null before).
    let u = unsafe { std::slice::from_raw_parts_mut(velocity, 3 * m) };
    u.copy_from_slice(bytemuck::cast_slice(&field.velocity));
    if !gradient.is_null() {
        // SAFETY: the caller guarantees 9m writable doubles at a non-null `gradient`.
        let g = unsafe { std::slice::from_raw_parts_mut(gradient, 9 * m) };
        for (out, gt) in g.chunks_exact_mut(9).zip(&field.gradient) {
            for i in 0..3 {
                for j in 0..3 {
                    out[3 * i + j] = gt[(i, j)];
                }
            }
        }
    }
}

fn kernel_spec(kernel: i32, core_size: f64) -> Result<KernelSpec, Failure> {
    let name = usize::try_from(kernel)
        .ok()
        .and_then(|k| vortex_fmm::dynamic::KERNEL_NAMES.get(k))
        .ok_or_else(|| {
            Failure(
                VFMM_ERR_UNKNOWN_KERNEL,
                format!("unknown kernel code {kernel}: use VFMM_KERNEL_SINGULAR (0), _GAUSSIAN (1), _ROSENHEAD_MOORE (2) or _WINCKELMANS_LEONARD (3)"),
            )
        })?;
    Ok(KernelSpec::from_name(name, Some(core_size))?)
}

fn thread_pool(threads: i32) -> Result<Option<rayon::ThreadPool>, Failure> {
    match usize::try_from(threads) {
        Ok(0) => Ok(None),
        Ok(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map(Some)
            .map_err(|e| Failure(VFMM_ERR_INTERNAL, format!("cannot start {n} threads: {e}"))),
        Err(_) => Err(Failure(
            VFMM_ERR_INVALID_PARAMS,
            format!("threads = {threads} is negative; use 0 for every core"),
        )),
    }
}

fn install<T: Send>(pool: &Option<rayon::ThreadPool>, f: impl FnOnce() -> T + Send) -> T {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

fn accuracy(o: &VfmmOptions) -> Result<Accuracy, Failure> {
    let bad = |what: &str, v: i32| {
        Failure(
            VFMM_ERR_INVALID_PARAMS,
            format!("invalid FMM parameters: {what} = {v} is negative"),
        )
    };
    if o.tol != 0.0 {
        if o.singular_tol != 0.0 {
            return Err(Failure(
                VFMM_ERR_INVALID_PARAMS,
                format!(
                    "invalid FMM parameters: singular_tol = {} with tol = {}: tolerance mode sets the \
                     singular switch itself (tol/10); leave singular_tol at 0",
                    o.singular_tol, o.tol
                ),
            ));
        }
        return Ok(Accuracy::Tolerance(o.tol));
    }
    Ok(Accuracy::Fixed(FmmParams {
        order: usize::try_from(o.order).map_err(|_| bad("order", o.order))?,
        theta: o.theta,
        leaf_size: usize::try_from(o.leaf_size).map_err(|_| bad("leaf_size", o.leaf_size))?,
        // 0 (and only 0) selects the kernel's own switch; any other value, NaN included, goes to
        // the engine's check of (0, 1).
        singular_tol: (o.singular_tol != 0.0).then_some(o.singular_tol),
        ..FmmParams::default()
    }))
}

/// The default options: order 6, θ = 0.5, leaf size 64, fixed parameters, every core.
#[unsafe(no_mangle)]
pub extern "C" fn vfmm_default_options() -> VfmmOptions {
    let d = FmmParams::default();
    VfmmOptions {
        order: d.order as i32,
        theta: d.theta,
        leaf_size: d.leaf_size as i32,
        tol: 0.0,
        threads: 0,
        singular_tol: 0.0,
    }
}

/// Creates an evaluator for `kernel` (a `VFMM_KERNEL_*` code) with `core_size` (σ or δ; ignored by
/// the singular kernel) and `options` (NULL for the defaults); `*out` receives the handle.
///
/// # Safety
/// `options` is NULL or points to a `vfmm_options`; `out` points to writable storage for a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn vfmm_create(
    kernel: i32,
    core_size: f64,
    options: *const VfmmOptions,
    out: *mut *mut VfmmFmm,
) -> i32 {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        let o = if options.is_null() {
            vfmm_default_options()
        } else {
            // SAFETY: non-null, and the caller guarantees it points to a vfmm_options.
            unsafe { *options }
        };
        let spec = kernel_spec(kernel, core_size)?;
        let fmm = AnyFmm::new(spec, accuracy(&o)?)?;
        let handle = Box::new(VfmmFmm {
            fmm,
            field: Field::default(),
            stats: None,
            pool: thread_pool(o.threads)?,
        });
        // SAFETY: `out` is non-null and writable by the caller's guarantee.
        unsafe { *out = Box::into_raw(handle) };
        Ok(())
    })
}

/// Frees an evaluator (NULL is ignored).
///
/// # Safety
/// `fmm` is NULL or a handle from [`vfmm_create`] not freed before.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn vfmm_free(fmm: *mut VfmmFmm) {
    if !fmm.is_null() {
        // SAFETY: a live handle from vfmm_create (Box::into_raw), freed once.
        drop(unsafe { Box::from_raw(fmm) });
    }
}

/// Evaluates velocity (and gradient, if `gradient` is non-null) of `n` particles at `m` targets
/// (`targets == NULL`: at the particles, with `m == n`), with optional image copies. See the header.
///
/// # Safety
/// `fmm` is a live handle; `positions` holds 3n doubles, `alpha` and `dipole` 3n or NULL, `source`
/// n or NULL, `targets` 3m or NULL; `velocity` has room for 3m, `gradient` for 9m or is NULL;
/// `images` is NULL or a live image set. Arrays are not modified during the call.
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn vfmm_evaluate(
    fmm: *mut VfmmFmm,
    n: usize,
    positions: *const f64,
    alpha: *const f64,
    source: *const f64,
    dipole: *const f64,
    m: usize,
    targets: *const f64,
    images: *const VfmmImages,
    velocity: *mut f64,
    gradient: *mut f64,
) -> i32 {
    // SAFETY: the same contract, with no core sizes.
    unsafe {
        vfmm_evaluate_cores(
            fmm,
            n,
            positions,
            alpha,
            source,
            dipole,
            std::ptr::null(),
            m,
            targets,
            images,
            velocity,
            gradient,
        )
    }
}

/// [`vfmm_evaluate`] with per-particle core sizes: `core_sizes` holds n doubles σ_p (or is NULL
/// for the kernel's own core size), each particle's field that of the kernel with core σ_p
/// (Gaussian kernel only).
///
/// # Safety
/// As [`vfmm_evaluate`], and `core_sizes` holds n doubles or is NULL.
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn vfmm_evaluate_cores(
    fmm: *mut VfmmFmm,
    n: usize,
    positions: *const f64,
    alpha: *const f64,
    source: *const f64,
    dipole: *const f64,
    core_sizes: *const f64,
    m: usize,
    targets: *const f64,
    images: *const VfmmImages,
    velocity: *mut f64,
    gradient: *mut f64,
) -> i32 {
    guard(|| {
        // SAFETY: NULL or a live handle (the caller's guarantee); no other reference exists.
        let h = unsafe { fmm.as_mut() }.ok_or_else(|| null("fmm"))?;
        let raw = RawProblem {
            n,
            positions,
            alpha,
            source,
            dipole,
            core_sizes,
            m,
            targets,
            images,
            velocity,
            gradient,
        };
        // SAFETY: the array contract of this function.
        let p = unsafe { raw.read() }?;
        let VfmmFmm { fmm, field, pool, .. } = h;
        let stats = install(pool, || {
            fmm.evaluate_with_images_into(&p.sources, p.targets, &p.images, p.output, field)
        })?;
        h.stats = Some(stats);
        // SAFETY: the output contract of this function.
        unsafe { p.write(&h.field) };
        Ok(())
    })
}

/// The direct sum with the same arguments as [`vfmm_evaluate`], for `kernel` and `core_size`
/// (`threads`: 0 for every core).
///
/// # Safety
/// As [`vfmm_evaluate`].
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn vfmm_direct(
    kernel: i32,
    core_size: f64,
    threads: i32,
    n: usize,
    positions: *const f64,
    alpha: *const f64,
    source: *const f64,
    dipole: *const f64,
    m: usize,
    targets: *const f64,
    images: *const VfmmImages,
    velocity: *mut f64,
    gradient: *mut f64,
) -> i32 {
    // SAFETY: the same contract, with no per-particle core sizes.
    unsafe {
        vfmm_direct_cores(
            kernel,
            core_size,
            threads,
            n,
            positions,
            alpha,
            source,
            dipole,
            std::ptr::null(),
            m,
            targets,
            images,
            velocity,
            gradient,
        )
    }
}

/// [`vfmm_direct`] with per-particle core sizes (`core_sizes`: n doubles or NULL), the oracle of
/// [`vfmm_evaluate_cores`].
///
/// # Safety
/// As [`vfmm_evaluate_cores`].
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn vfmm_direct_cores(
    kernel: i32,
    core_size: f64,
    threads: i32,
    n: usize,
    positions: *const f64,
    alpha: *const f64,
    source: *const f64,
    dipole: *const f64,
    core_sizes: *const f64,
    m: usize,
    targets: *const f64,
    images: *const VfmmImages,
    velocity: *mut f64,
    gradient: *mut f64,
) -> i32 {
    guard(|| {
        let spec = kernel_spec(kernel, core_size)?;
        let pool = thread_pool(threads)?;
        let raw = RawProblem {
            n,
            positions,
            alpha,
            source,
            dipole,
            core_sizes,
            m,
            targets,
            images,
            velocity,
            gradient,
        };
        // SAFETY: the array contract of this function.
        let p = unsafe { raw.read() }?;
        let field = install(&pool, || {
            direct_evaluate(&spec, &p.sources, p.targets, &p.images, p.output, Par::Rayon)
        })?;
        // SAFETY: the output contract of this function.
        unsafe { p.write(&field) };
        Ok(())
    })
}

/// Writes the diagnostics of the last evaluation to `*out`.
///
/// # Safety
/// `fmm` is a live handle and `out` points to a writable `vfmm_stats`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn vfmm_last_stats(fmm: *const VfmmFmm, out: *mut VfmmStats) -> i32 {
    guard(|| {
        // SAFETY: NULL or a live handle.
        let h = unsafe { fmm.as_ref() }.ok_or_else(|| null("fmm"))?;
        if out.is_null() {
            return Err(null("out"));
        }
        let s = h.stats.ok_or_else(|| {
            Failure(
                VFMM_ERR_INVALID_PARAMS,
                "no evaluation yet: call vfmm_evaluate first".to_string(),
            )
        })?;
        let e = s.estimate;
        let stats = VfmmStats {
            t_total_s: s.t_total_s,
            order: s.params.order as i32,
            theta: s.params.theta,
            leaf_size: s.params.leaf_size as i32,
            n_m2l: s.n_m2l,
            n_p2p_pairs: s.n_p2p_pairs,
            est_err_u: e.map_or(-1.0, |e| e.err_u),
            est_err_gradu: e.and_then(|e| e.err_gradu).unwrap_or(-1.0),
            est_met: e.map_or(-1, |e| i32::from(e.met)),
            singular_tol: s.params.singular_tol.unwrap_or(0.0),
        };
        // SAFETY: non-null and writable by the caller's guarantee.
        unsafe { *out = stats };
        Ok(())
    })
}

/// Stores an image set in `*out`.
///
/// # Safety
/// `out` is non-null and writable.
unsafe fn put_images(images: Images, out: *mut *mut VfmmImages) {
    // SAFETY: checked non-null by every caller; writable by the caller's guarantee.
    unsafe { *out = Box::into_raw(Box::new(VfmmImages(images))) };
}

/// Reads 3 doubles at `ptr` as a vector.
///
/// # Safety
/// `ptr` is NULL or points to 3 readable doubles.
unsafe fn vec3_arg(ptr: *const f64, what: &str) -> Result<Vec3, Failure> {
    // SAFETY: forwarded.
    let s = unsafe { doubles(ptr, 3, what) }?;
    Ok(Vec3::new(s[0], s[1], s[2]))
}

/// Z-fold rotational images about `axis` (3 doubles) through `origin` (3 doubles).
///
/// # Safety
/// `axis` and `origin` point to 3 doubles each; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn vfmm_images_rotational(
    z: i32,
    axis: *const f64,
    origin: *const f64,
    out: *mut *mut VfmmImages,
) -> i32 {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        let z = usize::try_from(z)
            .map_err(|_| Failure(VFMM_ERR_INVALID_IMAGES, format!("invalid images: Z = {z} is negative")))?;
        // SAFETY: 3 doubles each, the caller's guarantee.
        let (a, o) = unsafe { (vec3_arg(axis, "axis")?, vec3_arg(origin, "origin")?) };
        let images = Images::rotational(z, a, o)?;
        // SAFETY: out is non-null.
        unsafe { put_images(images, out) };
        Ok(())
    })
}

/// The identity and the mirror image in the plane with `normal` through `point` (3 doubles each).
///
/// # Safety
/// `normal` and `point` point to 3 doubles each; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn vfmm_images_mirror(normal: *const f64, point: *const f64, out: *mut *mut VfmmImages) -> i32 {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        // SAFETY: 3 doubles each, the caller's guarantee.
        let (nrm, p) = unsafe { (vec3_arg(normal, "normal")?, vec3_arg(point, "point")?) };
        let images = Images::mirror(nrm, p)?;
        // SAFETY: out is non-null.
        unsafe { put_images(images, out) };
        Ok(())
    })
}

/// A finite lattice of translations Σ k_i v_i, k_i in `−counts[i]..=counts[i]`, for `n_vectors`
/// (1 to 3) vectors (3 doubles each, consecutive).
///
/// # Safety
/// `vectors` holds 3·n_vectors doubles, `counts` n_vectors ints; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn vfmm_images_lattice(
    n_vectors: usize,
    vectors: *const f64,
    counts: *const i32,
    out: *mut *mut VfmmImages,
) -> i32 {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        if n_vectors > 3 {
            return Err(Failure(
                VFMM_ERR_INVALID_IMAGES,
                format!("invalid images: a lattice has 1 to 3 vectors, not {n_vectors}"),
            ));
        }
        // SAFETY: 3·n_vectors doubles, the caller's guarantee.
        let v = unsafe { points(vectors, n_vectors, "vectors") }?;
        if n_vectors > 0 && counts.is_null() {
            return Err(null("counts"));
        }
        let c: &[i32] = if n_vectors == 0 {
            &[]
        } else {
            // SAFETY: non-null with n_vectors ints, the caller's guarantee.
            unsafe { std::slice::from_raw_parts(counts, n_vectors) }
        };
        let c = c
            .iter()
            .map(|&k| {
                usize::try_from(k).map_err(|_| {
                    Failure(
                        VFMM_ERR_INVALID_IMAGES,
                        format!("invalid images: lattice count {k} is negative"),
                    )
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let images = Images::lattice(v, &c)?;
        // SAFETY: out is non-null.
        unsafe { put_images(images, out) };
        Ok(())
    })
}

/// Every product of a copy of `a` with a copy of `b` (e.g. rotation + mirror).
///
/// # Safety
/// `a` and `b` are live image sets; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn vfmm_images_combine(
    a: *const VfmmImages,
    b: *const VfmmImages,
    out: *mut *mut VfmmImages,
) -> i32 {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        // SAFETY: NULL or live image sets.
        let (a, b) = unsafe {
            (
                a.as_ref().ok_or_else(|| null("a"))?,
                b.as_ref().ok_or_else(|| null("b"))?,
            )
        };
        // SAFETY: out is non-null.
        unsafe { put_images(a.0.combine(&b.0), out) };
        Ok(())
    })
}

/// The number of copies in an image set, the identity included (0 for NULL).
///
/// # Safety
/// `images` is NULL or a live image set.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn vfmm_images_len(images: *const VfmmImages) -> usize {
    // SAFETY: NULL or a live image set.
    unsafe { images.as_ref() }.map_or(0, |i| i.0.len())
}

/// Frees an image set (NULL is ignored).
///
/// # Safety
/// `images` is NULL or a live image set not freed before.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn vfmm_images_free(images: *mut VfmmImages) {
    if !images.is_null() {
        // SAFETY: a live set from Box::into_raw, freed once.
        drop(unsafe { Box::from_raw(images) });
    }
}

/// The message of the last failed call on this thread ("" after a success); valid until the
/// next call on this thread.
#[unsafe(no_mangle)]
pub extern "C" fn vfmm_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// The name of a status code, e.g. "VFMM_ERR_NON_FINITE" (a static string).
#[unsafe(no_mangle)]
pub extern "C" fn vfmm_status_name(status: i32) -> *const c_char {
    let s: &'static CStr = match status {
        VFMM_OK => c"VFMM_OK",
        VFMM_ERR_NULL_POINTER => c"VFMM_ERR_NULL_POINTER",
        VFMM_ERR_NON_FINITE => c"VFMM_ERR_NON_FINITE",
        VFMM_ERR_INVALID_CORE_SIZE => c"VFMM_ERR_INVALID_CORE_SIZE",
        VFMM_ERR_INVALID_PARAMS => c"VFMM_ERR_INVALID_PARAMS",
        VFMM_ERR_INVALID_IMAGES => c"VFMM_ERR_INVALID_IMAGES",
        VFMM_ERR_UNKNOWN_KERNEL => c"VFMM_ERR_UNKNOWN_KERNEL",
        VFMM_ERR_LENGTH_MISMATCH => c"VFMM_ERR_LENGTH_MISMATCH",
        VFMM_ERR_INTERNAL => c"VFMM_ERR_INTERNAL",
        _ => c"unknown status",
    };
    s.as_ptr()
}

/// The library version, e.g. "0.1.0" (a static string).
#[unsafe(no_mangle)]
pub extern "C" fn vfmm_version() -> *const c_char {
    const V: &CStr = match CStr::from_bytes_with_nul(concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes()) {
        Ok(v) => v,
        Err(_) => c"unknown",
    };
    V.as_ptr()
}

//! The C interface of vortex-fmm (`include/vortex_fmm.h`): an opaque evaluator handle
//! (create / evaluate / free), image sets, the direct sum, integer status codes and a thread-local
//! error message. The maths is that of the Rust crate; arrays are flat, row-major `double`:
//! points and vectors `3n` (x, y, z per point), gradients `9m` with `g[9t + 3i + j] = ∂u_i/∂x_j`.
//!
//! Every entry point validates its input before any work, writes its outputs only on success,
//! and never unwinds into C: a panic becomes [`VFMM_ERR_INTERNAL`].

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::ffi::{CStr, CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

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
/// Inconsistent array lengths (e.g. `targets == NULL` with `m != n`, or a length whose arrays
/// would exceed the address space).
pub const VFMM_ERR_LENGTH_MISMATCH: i32 = 7;
/// A finite input beyond the supported magnitude (±1e150 for coordinates and strengths), or an
/// image copy that lands there.
pub const VFMM_ERR_OUT_OF_RANGE: i32 = 8;
/// An output array overlaps an input array or the other output.
pub const VFMM_ERR_ALIASING: i32 = 9;
/// A handle that is not live: freed already, or not made by this library.
pub const VFMM_ERR_INVALID_HANDLE: i32 = 10;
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

/// An evaluator (`vfmm_fmm` in C): the engine, its workspace, an output buffer and the last
/// stats behind a lock (calls on one handle from several threads run one at a time), and its
/// thread pool.
///
/// The pointer C holds is a key of the registry of live evaluators (`FMMS`), never
/// dereferenced: a freed or foreign pointer is refused ([`VFMM_ERR_INVALID_HANDLE`]) instead of
/// being read, and a handle freed while another thread evaluates with it lives until that call
/// returns.
pub struct VfmmFmm {
    state: Mutex<FmmState>,
    pool: Option<rayon::ThreadPool>,
}

/// The mutable part of an evaluator.
struct FmmState {
    fmm: AnyFmm,
    field: Field,
    stats: Option<Stats>,
}

impl VfmmFmm {
    /// The state, locked (a panic in an earlier call leaves it usable: every call rebuilds it).
    fn lock(&self) -> MutexGuard<'_, FmmState> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// A set of image copies of the sources (`vfmm_images` in C); like [`VfmmFmm`], its pointer is a
/// key of the registry of live image sets (`IMAGES`).
pub struct VfmmImages(Images);

/// The live handles of one type, by address: what `*_create` returned and `*_free` has not freed.
struct Registry<T>(Mutex<BTreeMap<usize, Arc<T>>>);

impl<T> Registry<T> {
    const fn new() -> Self {
        Registry(Mutex::new(BTreeMap::new()))
    }

    fn map(&self) -> MutexGuard<'_, BTreeMap<usize, Arc<T>>> {
        self.0.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Registers `value` and returns its handle.
    fn insert(&self, value: T) -> *mut T {
        let arc = Arc::new(value);
        let ptr = Arc::as_ptr(&arc).cast_mut();
        self.map().insert(ptr as usize, arc);
        ptr
    }

    /// The live object behind `ptr` (an error for NULL or a pointer that is not a live handle).
    fn get(&self, ptr: *const T, what: &str) -> Result<Arc<T>, Failure> {
        if ptr.is_null() {
            return Err(null(what));
        }
        self.map().get(&(ptr as usize)).cloned().ok_or_else(|| {
            Failure(
                VFMM_ERR_INVALID_HANDLE,
                format!("{what} = {ptr:p} is not a live handle: it was freed already, or not made by vortex-fmm"),
            )
        })
    }

    /// Unregisters `ptr`; false if it was not live.
    fn remove(&self, ptr: *const T) -> bool {
        let arc = self.map().remove(&(ptr as usize));
        // Dropped outside the lock: the last reference may be a large workspace.
        arc.is_some()
    }
}

/// The live evaluators.
static FMMS: Registry<VfmmFmm> = Registry::new();
/// The live image sets.
static IMAGES: Registry<VfmmImages> = Registry::new();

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
            FmmError::OutOfRange { .. } | FmmError::ImageOutOfRange { .. } => VFMM_ERR_OUT_OF_RANGE,
            FmmError::InvalidParams(_)
            | FmmError::InvalidCutoff { .. }
            | FmmError::InvalidWeightAmplitude { .. }
            | FmmError::Unsupported(_) => VFMM_ERR_INVALID_PARAMS,
            FmmError::InvalidImages(_) | FmmError::TooManyImages { .. } => VFMM_ERR_INVALID_IMAGES,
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
    check_array(ptr, len, what)?;
    // SAFETY: non-null and aligned, `len` doubles fit the address space (checked), and the caller
    // guarantees `len` readable, unchanging doubles.
    Ok(unsafe { std::slice::from_raw_parts(ptr, len) })
}

/// Refuses a pointer not aligned for `f64`, or a length whose bytes exceed `isize::MAX` (what a
/// slice may span: e.g. a negative count cast to `size_t`).
fn check_array(ptr: *const f64, len: usize, what: &str) -> Result<(), Failure> {
    if !ptr.is_aligned() {
        return Err(Failure(
            VFMM_ERR_NULL_POINTER,
            format!("{what} is not aligned for double; pass a double array"),
        ));
    }
    if len > isize::MAX as usize / size_of::<f64>() {
        return Err(Failure(
            VFMM_ERR_LENGTH_MISMATCH,
            format!("{what}: {len} doubles exceed the address space (a negative count cast to size_t?)"),
        ));
    }
    Ok(())
}

/// Like [`doubles`] for an optional array: NULL is `None`.
///
/// # Safety
/// As [`doubles`] when `ptr` is non-null.
unsafe fn optional_doubles<'a>(ptr: *const f64, len: usize, what: &str) -> Result<Option<&'a [f64]>, Failure> {
    if ptr.is_null() {
        return Ok(None);
    }
    // SAFETY: non-null here; the rest is the caller's guarantee.
    Ok(Some(unsafe { doubles(ptr, len, what) }?))
}

/// `count` items of `per` doubles each: their number of doubles, or an error if it overflows.
fn array_len(count: usize, per: usize, what: &str) -> Result<usize, Failure> {
    count
        .checked_mul(per)
        .ok_or_else(|| Failure(VFMM_ERR_LENGTH_MISMATCH, format!("{what}: n = {count} is too large")))
}

/// `n` points (3n doubles) at `ptr`.
///
/// # Safety
/// As [`doubles`] with `len = 3n`.
unsafe fn points<'a>(ptr: *const f64, n: usize, what: &str) -> Result<&'a [Vec3], Failure> {
    let len = array_len(n, 3, what)?;
    // SAFETY: forwarded to the caller.
    let flat = unsafe { doubles(ptr, len, what) }?;
    Ok(bytemuck::cast_slice(flat))
}

/// The bytes `[start, end)` an array of `len` doubles at `ptr` spans (empty for `len == 0`).
fn span(ptr: *const f64, len: usize) -> (usize, usize) {
    let start = ptr as usize;
    (start, start.saturating_add(len.saturating_mul(size_of::<f64>())))
}

/// Whether two byte spans share a byte.
fn overlap(a: (usize, usize), b: (usize, usize)) -> bool {
    a.0 < a.1 && b.0 < b.1 && a.0 < b.1 && b.0 < a.1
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
    /// The image set (kept alive for the call, even if another thread frees it meanwhile).
    images: Arc<VfmmImages>,
    output: Output,
    m: usize,
    velocity: *mut f64,
    gradient: *mut f64,
}

impl RawProblem {
    /// Reads and checks the pointers (NULL where required, m = n without targets, no output
    /// overlapping an input or the other output, `images` NULL or live).
    ///
    /// # Safety
    /// The array contract of `vfmm_evaluate` in the header: `positions` 3n doubles, `alpha` and
    /// `dipole` 3n or NULL, `source` and `core_sizes` n or NULL, `targets` 3m or NULL, all
    /// unchanged for `'a`.
    unsafe fn read<'a>(self) -> Result<Problem<'a>, Failure> {
        let RawProblem { n, m, .. } = self;
        if self.velocity.is_null() && m > 0 {
            return Err(null("velocity"));
        }
        let (len_u, len_g) = (array_len(m, 3, "velocity")?, array_len(m, 9, "gradient")?);
        check_array(self.velocity, len_u, "velocity")?;
        if !self.gradient.is_null() {
            check_array(self.gradient, len_g, "gradient")?;
        }
        // SAFETY: here and below, the caller guarantees the array sizes of the header's contract.
        let x = unsafe { points(self.positions, n, "positions") }?;
        let mut sources = Sources::new(x);
        if !self.alpha.is_null() {
            // SAFETY: 3n doubles at a non-null alpha.
            sources.vortex = Some(unsafe { points(self.alpha, n, "alpha") }?);
        }
        // SAFETY: n doubles at source, or NULL.
        sources.source = unsafe { optional_doubles(self.source, n, "source") }?;
        // SAFETY: n doubles at core_sizes, or NULL.
        sources.core_size = unsafe { optional_doubles(self.core_sizes, n, "core_sizes") }?;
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
        let images = if self.images.is_null() {
            Arc::new(VfmmImages(Images::none()))
        } else {
            IMAGES.get(self.images, "images")?
        };
        // After the inputs' own checks, which bound their lengths.
        self.check_aliasing(len_u, len_g)?;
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

impl RawProblem {
    /// Refuses an output that shares memory with an input or with the other output: the engine
    /// reads the inputs as immutable slices, and the outputs are written as a whole.
    fn check_aliasing(&self, len_u: usize, len_g: usize) -> Result<(), Failure> {
        let (n, m) = (self.n, self.m);
        let n3 = n.saturating_mul(3);
        let inputs = [
            ("positions", self.positions, n3),
            ("alpha", self.alpha, n3),
            ("source", self.source, n),
            ("dipole", self.dipole, n3),
            ("core_sizes", self.core_sizes, n),
            ("targets", self.targets, m.saturating_mul(3)),
        ];
        let mut outputs = vec![("velocity", span(self.velocity, len_u))];
        if !self.gradient.is_null() {
            outputs.push(("gradient", span(self.gradient, len_g)));
        }
        for (out, o) in &outputs {
            for (name, ptr, len) in inputs {
                if !ptr.is_null() && overlap(*o, span(ptr, len)) {
                    return Err(Failure(
                        VFMM_ERR_ALIASING,
                        format!("{out} overlaps {name}: pass output arrays that share no memory with the inputs"),
                    ));
                }
            }
        }
        if let [(_, u), (_, g)] = outputs[..]
            && overlap(u, g)
        {
            return Err(Failure(
                VFMM_ERR_ALIASING,
                "velocity and gradient overlap: pass two separate arrays (3m and 9m doubles)".to_string(),
            ));
        }
        Ok(())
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

/// The most threads a handle's pool may have: a pool's threads are started at once, so a count
/// far beyond any machine's cores (a typo, a garbage value) would exhaust memory.
pub const VFMM_MAX_THREADS: i32 = 4096;

fn thread_pool(threads: i32) -> Result<Option<rayon::ThreadPool>, Failure> {
    match usize::try_from(threads) {
        Ok(0) => Ok(None),
        Ok(_) if threads > VFMM_MAX_THREADS => Err(Failure(
            VFMM_ERR_INVALID_PARAMS,
            format!("threads = {threads} exceeds the maximum {VFMM_MAX_THREADS}; use 0 for every core"),
        )),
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
        } else if !options.is_aligned() {
            return Err(Failure(
                VFMM_ERR_NULL_POINTER,
                "options is not aligned for vfmm_options; pass a vfmm_options variable".to_string(),
            ));
        } else {
            // SAFETY: non-null and aligned, and the caller guarantees it points to a vfmm_options.
            unsafe { *options }
        };
        let spec = kernel_spec(kernel, core_size)?;
        let fmm = AnyFmm::new(spec, accuracy(&o)?)?;
        let handle = FMMS.insert(VfmmFmm {
            state: Mutex::new(FmmState {
                fmm,
                field: Field::default(),
                stats: None,
            }),
            pool: thread_pool(o.threads)?,
        });
        // SAFETY: `out` is non-null and writable by the caller's guarantee.
        unsafe { *out = handle };
        Ok(())
    })
}

/// Frees an evaluator (NULL is ignored). A pointer that is not a live handle (freed already) is
/// ignored too, and `vfmm_last_error` then says so; a call running on the handle in another
/// thread finishes first.
#[unsafe(no_mangle)]
pub extern "C" fn vfmm_free(fmm: *mut VfmmFmm) {
    free_handle(&FMMS, fmm, "vfmm_free");
}

/// Unregisters a handle (the object goes with its last user), noting a stale one in the error.
fn free_handle<T>(registry: &Registry<T>, ptr: *mut T, what: &str) {
    if ptr.is_null() || registry.remove(ptr) {
        set_error("");
    } else {
        set_error(&format!("{what}: {ptr:p} is not a live handle (freed twice?); ignored"));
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
        let h = FMMS.get(fmm, "fmm")?;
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
        let mut state = h.lock();
        let FmmState { fmm, field, stats } = &mut *state;
        let s = install(&h.pool, || {
            fmm.evaluate_with_images_into(&p.sources, p.targets, &p.images.0, p.output, field)
        })?;
        *stats = Some(s);
        // SAFETY: the output contract of this function.
        unsafe { p.write(field) };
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
            direct_evaluate(&spec, &p.sources, p.targets, &p.images.0, p.output, Par::Rayon)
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
        let h = FMMS.get(fmm, "fmm")?;
        if out.is_null() {
            return Err(null("out"));
        }
        let s = h.lock().stats.ok_or_else(|| {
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

/// Registers an image set and stores its handle in `*out`.
///
/// # Safety
/// `out` is non-null and writable.
unsafe fn put_images(images: Images, out: *mut *mut VfmmImages) {
    let handle = IMAGES.insert(VfmmImages(images));
    // SAFETY: checked non-null by every caller; writable by the caller's guarantee.
    unsafe { *out = handle };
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
            if !counts.is_aligned() {
                return Err(Failure(
                    VFMM_ERR_NULL_POINTER,
                    "counts is not aligned for int32_t; pass an int32_t array".to_string(),
                ));
            }
            // SAFETY: non-null and aligned with n_vectors (≤ 3) ints, the caller's guarantee.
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
        let (a, b) = (IMAGES.get(a, "a")?, IMAGES.get(b, "b")?);
        let images = a.0.try_combine(&b.0)?;
        // SAFETY: out is non-null.
        unsafe { put_images(images, out) };
        Ok(())
    })
}

/// The number of copies in an image set, the identity included (0 for NULL or a pointer that is
/// not a live image set).
#[unsafe(no_mangle)]
pub extern "C" fn vfmm_images_len(images: *const VfmmImages) -> usize {
    IMAGES.get(images, "images").map_or(0, |i| i.0.len())
}

/// Frees an image set (NULL, and a pointer that is not a live set, are ignored; see
/// [`vfmm_free`]).
#[unsafe(no_mangle)]
pub extern "C" fn vfmm_images_free(images: *mut VfmmImages) {
    free_handle(&IMAGES, images, "vfmm_images_free");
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
        VFMM_ERR_OUT_OF_RANGE => c"VFMM_ERR_OUT_OF_RANGE",
        VFMM_ERR_ALIASING => c"VFMM_ERR_ALIASING",
        VFMM_ERR_INVALID_HANDLE => c"VFMM_ERR_INVALID_HANDLE",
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

//! The Python module `vortex_fmm`: the vortex-fmm engine for numpy arrays (PyO3).
//!
//! Velocity u and velocity gradient ∇u (`g[n, i, j] = ∂u_i/∂x_j`) of vortex particles (strengths
//! α), point sources and dipoles, by the FMM or by the direct sum, with images and tolerance mode;
//! the maths is that of the Rust crate (see its documentation). Arrays of shape (N, 3) that are
//! C-contiguous float64 are read in place; anything else array-like of real numbers is converted
//! once (complex, boolean, string and masked arrays are refused rather than cast). The GIL is
//! released while the engine runs, and an `Fmm` shared by threads runs their calls one at a time.
//! Errors are Python exceptions derived from `FmmError` (a `ValueError`), with the engine's own
//! message.
#![deny(unsafe_code)]

use numpy::ndarray::{Array2, Array3};
use std::sync::{Mutex, PoisonError};

use numpy::{
    AllowTypeChange, IntoPyArray, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayLike1, PyArrayLike2, PyArrayMethods,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use vortex_fmm::dynamic::{AnyFmm, KernelSpec, direct_evaluate};
use vortex_fmm::{Accuracy, Field, FmmParams, Mat3, Output, Par, Sources, Stats, Targets, Vec3};

create_exception!(
    vortex_fmm,
    FmmError,
    PyValueError,
    "Base class of every error of vortex_fmm (a ValueError): bad input is reported, never computed."
);
create_exception!(
    vortex_fmm,
    NonFiniteError,
    FmmError,
    "A NaN or infinite value in an input array."
);
create_exception!(
    vortex_fmm,
    OutOfRangeError,
    FmmError,
    "A finite coordinate or strength beyond ±1e150 (or an image copy of a source landing there)."
);
create_exception!(
    vortex_fmm,
    InvalidCoreSizeError,
    FmmError,
    "A mollified kernel's core size is missing, not finite or not > 0."
);
create_exception!(
    vortex_fmm,
    LengthMismatchError,
    FmmError,
    "Strength arrays whose length differs from the number of positions."
);
create_exception!(
    vortex_fmm,
    ShapeError,
    FmmError,
    "An array of the wrong shape (points and vectors are (N, 3), scalar strengths (N,))."
);
create_exception!(
    vortex_fmm,
    InvalidParamsError,
    FmmError,
    "Invalid FMM parameters (order, theta, leaf size, tolerance, threads)."
);
create_exception!(
    vortex_fmm,
    InvalidImagesError,
    FmmError,
    "An image set that cannot be built."
);
create_exception!(
    vortex_fmm,
    UnknownKernelError,
    FmmError,
    "A kernel name that is not built in."
);

/// The engine's error as the matching Python exception, with the engine's message.
fn to_py(e: vortex_fmm::FmmError) -> PyErr {
    use vortex_fmm::FmmError as E;
    let msg = e.to_string();
    match e {
        E::NonFinite { .. } => NonFiniteError::new_err(msg),
        E::OutOfRange { .. } | E::ImageOutOfRange { .. } => OutOfRangeError::new_err(msg),
        E::InvalidCoreSize { .. } | E::CoreSizeOutOfRange { .. } | E::CoreSizesUnsupported { .. } => {
            InvalidCoreSizeError::new_err(msg)
        }
        E::LengthMismatch { .. } => LengthMismatchError::new_err(msg),
        E::InvalidParams(_) | E::InvalidCutoff { .. } => InvalidParamsError::new_err(msg),
        E::InvalidImages(_) | E::TooManyImages { .. } => InvalidImagesError::new_err(msg),
        E::UnknownKernel { .. } => UnknownKernelError::new_err(msg),
        _ => FmmError::new_err(msg),
    }
}

/// An (N, 3) float64 array, borrowed in place when it is C-contiguous and aligned, else copied
/// once (by numpy).
struct Vectors<'py> {
    array: PyArrayLike2<'py, f64, AllowTypeChange>,
}

/// Whether `array` can be read in place as a slice: C order (Fortran order is contiguous too,
/// but its rows are not (x, y, z)) and aligned for f64 (an array at an odd byte offset, e.g. from
/// np.frombuffer, is not; neither is one with strides that are not multiples of 8).
fn readable_in_place(array: &Bound<'_, PyUntypedArray>) -> bool {
    array.is_c_contiguous() && array.is_aligned()
}

/// A fresh C-ordered, aligned float64 copy of `obj`, made by numpy (which reads any strides,
/// alignment and byte order).
fn fresh_copy<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let np = obj.py().import("numpy")?;
    let kwargs = PyDict::new(obj.py());
    kwargs.set_item("dtype", "float64")?;
    kwargs.set_item("order", "C")?;
    np.call_method("array", (obj,), Some(&kwargs))
}

/// Refuses what numpy would cast to float64 with a loss of meaning: complex (the imaginary part
/// dropped with a mere warning), boolean, string, date or structured arrays, and masked arrays
/// (whose mask would be ignored).
fn check_real(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<()> {
    let py = obj.py();
    let Ok(array) = obj.cast::<PyUntypedArray>() else {
        return Ok(());
    };
    let dtype = array.dtype();
    let kind = dtype.kind() as char;
    if !matches!(kind, 'i' | 'u' | 'f' | 'O') {
        let what = match kind {
            'c' => "complex: pass the real part (a.real) if that is what you mean",
            'b' => "boolean: pass coordinates or strengths as real numbers",
            _ => "not a real number type: pass float64 values",
        };
        return Err(ShapeError::new_err(format!(
            "{name} must be an array of real numbers, but its dtype {} is {what}",
            dtype.str()?
        )));
    }
    let masked = py.import("numpy.ma")?.getattr("MaskedArray")?;
    if obj.is_instance(&masked)? {
        return Err(ShapeError::new_err(format!(
            "{name} is a masked array, whose mask would be ignored: pass a.filled(...) or drop the \
             masked rows (a.compressed() for 1-D)"
        )));
    }
    Ok(())
}

/// `describe` of a nested sequence numpy cannot make an array of.
const RAGGED: &str = "got a sequence that is not a rectangular array of numbers (rows of different lengths?)";

/// What `obj` is, for a message about a wrong shape: "got a 1-D array of shape (3,)", or why
/// it is not an array.
fn describe(obj: &Bound<'_, PyAny>) -> String {
    let py = obj.py();
    let array = match obj.cast::<PyUntypedArray>() {
        Ok(a) => Some(a.clone()),
        Err(_) => py
            .import("numpy")
            .and_then(|np| np.call_method1("asarray", (obj,)))
            .ok()
            .and_then(|a| a.cast_into::<PyUntypedArray>().ok()),
    };
    match array {
        Some(a) if a.dtype().kind() == b'O' && a.ndim() == 1 => RAGGED.to_string(),
        Some(a) => {
            let dims: Vec<String> = a.shape().iter().map(usize::to_string).collect();
            let shape = match dims.len() {
                1 => format!("({},)", dims[0]),
                _ => format!("({})", dims.join(", ")),
            };
            format!("got a {}-D array of shape {shape}", a.ndim())
        }
        None if obj.cast::<PyList>().is_ok() || obj.cast::<PyTuple>().is_ok() => RAGGED.to_string(),
        None => format!(
            "got {}, which is not an array of numbers",
            obj.get_type()
                .name()
                .map_or_else(|_| "an object".into(), |n| n.to_string())
        ),
    }
}

impl<'py> Vectors<'py> {
    fn extract(name: &str, obj: &Bound<'py, PyAny>) -> PyResult<Self> {
        check_real(name, obj)?;
        let array: PyArrayLike2<'py, f64, AllowTypeChange> = obj.extract().map_err(|_| {
            let got = describe(obj);
            let hint = if got.ends_with("shape (3,)") {
                "; for one point pass [[x, y, z]] or a.reshape(1, 3)"
            } else {
                ""
            };
            ShapeError::new_err(format!(
                "{name} must be a 2-D array of shape (N, 3) of real numbers; {got}{hint}"
            ))
        })?;
        let shape = array.shape();
        if shape[1] != 3 {
            return Err(ShapeError::new_err(format!(
                "{name} has shape ({}, {}); expected (N, 3), one row (x, y, z) per point",
                shape[0], shape[1]
            )));
        }
        if readable_in_place(array.as_untyped()) {
            return Ok(Self { array });
        }
        let array: PyArrayLike2<'py, f64, AllowTypeChange> = fresh_copy(array.as_any())?.extract()?;
        Ok(Self { array })
    }

    fn optional(name: &str, obj: Option<&Bound<'py, PyAny>>) -> PyResult<Option<Self>> {
        obj.filter(|o| !o.is_none()).map(|o| Self::extract(name, o)).transpose()
    }

    fn as_vec3(&self) -> &[Vec3] {
        let flat = self
            .array
            .as_slice()
            .expect("C-contiguous and aligned since extraction");
        bytemuck::cast_slice(flat)
    }
}

/// An (N,) float64 array, borrowed in place when contiguous and aligned, else copied once.
struct Scalars<'py> {
    array: PyArrayLike1<'py, f64, AllowTypeChange>,
}

impl<'py> Scalars<'py> {
    fn optional(name: &str, obj: Option<&Bound<'py, PyAny>>) -> PyResult<Option<Self>> {
        let Some(obj) = obj.filter(|o| !o.is_none()) else {
            return Ok(None);
        };
        check_real(name, obj)?;
        let array: PyArrayLike1<'py, f64, AllowTypeChange> = obj.extract().map_err(|_| {
            ShapeError::new_err(format!(
                "{name} must be a 1-D array of shape (N,) of real numbers; {}",
                describe(obj)
            ))
        })?;
        if readable_in_place(array.as_untyped()) {
            return Ok(Some(Self { array }));
        }
        let array: PyArrayLike1<'py, f64, AllowTypeChange> = fresh_copy(array.as_any())?.extract()?;
        Ok(Some(Self { array }))
    }

    fn as_slice(&self) -> &[f64] {
        self.array.as_slice().expect("contiguous and aligned since extraction")
    }
}

/// The arguments every evaluation takes: particles, strengths, targets, images and outputs.
struct Inputs<'py> {
    positions: Vectors<'py>,
    alpha: Option<Vectors<'py>>,
    source: Option<Scalars<'py>>,
    dipole: Option<Vectors<'py>>,
    core_sizes: Option<Scalars<'py>>,
    targets: Option<Vectors<'py>>,
    images: vortex_fmm::Images,
    output: Output,
}

impl<'py> Inputs<'py> {
    /// One argument per keyword of the Python signatures it serves.
    #[allow(clippy::too_many_arguments)]
    fn extract(
        positions: &Bound<'py, PyAny>,
        alpha: Option<&Bound<'py, PyAny>>,
        source: Option<&Bound<'py, PyAny>>,
        dipole: Option<&Bound<'py, PyAny>>,
        core_sizes: Option<&Bound<'py, PyAny>>,
        targets: Option<&Bound<'py, PyAny>>,
        images: Option<&Images>,
        gradient: bool,
    ) -> PyResult<Self> {
        Ok(Self {
            positions: Vectors::extract("positions", positions)?,
            alpha: Vectors::optional("alpha", alpha)?,
            source: Scalars::optional("source", source)?,
            dipole: Vectors::optional("dipole", dipole)?,
            core_sizes: Scalars::optional("core_sizes", core_sizes)?,
            targets: Vectors::optional("targets", targets)?,
            images: images.map(|i| i.inner.clone()).unwrap_or_default(),
            output: if gradient {
                Output::VelocityGradient
            } else {
                Output::Velocity
            },
        })
    }

    /// The engine's view of the inputs (slices into the numpy arrays).
    fn views(&self) -> (Sources<'_>, Targets<'_>) {
        let mut s = Sources::new(self.positions.as_vec3());
        s.vortex = self.alpha.as_ref().map(Vectors::as_vec3);
        s.source = self.source.as_ref().map(Scalars::as_slice);
        s.dipole = self.dipole.as_ref().map(Vectors::as_vec3);
        s.core_size = self.core_sizes.as_ref().map(Scalars::as_slice);
        let t = match &self.targets {
            Some(t) => Targets::Points(t.as_vec3()),
            None => Targets::Sources,
        };
        (s, t)
    }
}

/// A field as numpy's layouts, built without the GIL: velocity (M, 3) and, if computed,
/// gradient (M, 3, 3) with `g[n, i, j] = ∂u_i/∂x_j`.
struct FieldArrays {
    velocity: Array2<f64>,
    gradient: Option<Array3<f64>>,
}

impl FieldArrays {
    /// `gradient`: whether it was asked for (an empty (0, 3, 3) array for M = 0, not None).
    fn new(field: &Field, gradient: bool) -> Self {
        let m = field.velocity.len();
        let flat: &[f64] = bytemuck::cast_slice(&field.velocity);
        let velocity = Array2::from_shape_vec((m, 3), flat.to_vec()).expect("3 components per target");
        let gradient = gradient.then(|| {
            // nalgebra stores Mat3 column-major; numpy's (i, j) is row-major.
            let rows: Vec<f64> = field
                .gradient
                .iter()
                .flat_map(|g: &Mat3| g.transpose().data.0.into_iter().flatten())
                .collect();
            Array3::from_shape_vec((m, 3, 3), rows).expect("9 components per target")
        });
        Self { velocity, gradient }
    }

    fn into_numpy(self, py: Python<'_>) -> (Bound<'_, PyArray2<f64>>, Option<Bound<'_, PyArray3<f64>>>) {
        (
            self.velocity.into_pyarray(py),
            self.gradient.map(|g| g.into_pyarray(py)),
        )
    }
}

/// `value` of the integer parameter `name` as a count, or `err` saying it is negative.
fn non_negative(name: &str, value: i64, err: impl Fn(String) -> PyErr) -> PyResult<usize> {
    usize::try_from(value).map_err(|_| err(format!("{name} = {value} is negative")))
}

/// The most threads of a dedicated pool: its threads are started at once, so a count far beyond
/// any machine's cores (a typo) would exhaust memory. As the C interface's `VFMM_MAX_THREADS`.
const MAX_THREADS: i64 = 4096;

/// A dedicated thread pool of `threads` threads, or the global one for `None`.
fn thread_pool(threads: Option<i64>) -> PyResult<Option<rayon::ThreadPool>> {
    match threads {
        None => Ok(None),
        Some(n) if n < 1 => Err(InvalidParamsError::new_err(format!(
            "threads must be at least 1 (or None for every core), not {n}"
        ))),
        Some(n) if n > MAX_THREADS => Err(InvalidParamsError::new_err(format!(
            "threads = {n} exceeds the maximum {MAX_THREADS}; use None for every core"
        ))),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(usize::try_from(n).unwrap_or(usize::MAX))
            .build()
            .map(Some)
            .map_err(|e| FmmError::new_err(format!("cannot start {n} threads: {e}"))),
    }
}

fn install<T: Send>(pool: &Option<rayon::ThreadPool>, f: impl FnOnce() -> T + Send) -> T {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

fn vec3(name: &str, v: [f64; 3]) -> PyResult<Vec3> {
    if v.iter().all(|c| c.is_finite()) {
        Ok(Vec3::from(v))
    } else {
        Err(InvalidImagesError::new_err(format!("{name} = {v:?} must be finite")))
    }
}

/// A set of image copies of the sources: the identity plus rotated, mirrored or translated copies.
///
/// Vortex strengths are mapped as pseudovectors (det(R) R α), source strengths are unchanged,
/// dipoles map as R m. Build with `Images.rotational`, `Images.mirror` or `Images.lattice` and
/// combine with `a.combine(b)` (every product of the two sets).
#[pyclass(module = "vortex_fmm", frozen)]
#[derive(Clone)]
struct Images {
    inner: vortex_fmm::Images,
}

#[pymethods]
impl Images {
    /// No images: the identity only.
    #[new]
    fn new() -> Self {
        Self {
            inner: vortex_fmm::Images::none(),
        }
    }

    /// Z-fold rotational symmetry about `axis` through `origin`: Z copies (identity included) at
    /// angles 2πk/Z.
    #[staticmethod]
    #[pyo3(signature = (z, axis = [0.0, 0.0, 1.0], origin = [0.0, 0.0, 0.0]))]
    fn rotational(z: i64, axis: [f64; 3], origin: [f64; 3]) -> PyResult<Self> {
        let z = non_negative("Z", z, |m| {
            InvalidImagesError::new_err(format!("invalid images: {m}; use Z ≥ 1"))
        })?;
        let inner = vortex_fmm::Images::rotational(z, vec3("axis", axis)?, vec3("origin", origin)?).map_err(to_py)?;
        Ok(Self { inner })
    }

    /// The identity and the mirror image in the plane through `point` with normal `normal`.
    #[staticmethod]
    #[pyo3(signature = (normal, point = [0.0, 0.0, 0.0]))]
    fn mirror(normal: [f64; 3], point: [f64; 3]) -> PyResult<Self> {
        let inner = vortex_fmm::Images::mirror(vec3("normal", normal)?, vec3("point", point)?).map_err(to_py)?;
        Ok(Self { inner })
    }

    /// A finite lattice of translations Σ k_i v_i, with k_i in −counts[i]..=counts[i] (1 to 3
    /// vectors).
    #[staticmethod]
    fn lattice(vectors: Vec<[f64; 3]>, counts: Vec<i64>) -> PyResult<Self> {
        let counts = counts
            .iter()
            .map(|&c| {
                non_negative("lattice count", c, |m| {
                    InvalidImagesError::new_err(format!("invalid images: {m}; counts are ≥ 0"))
                })
            })
            .collect::<PyResult<Vec<_>>>()?;
        let v = vectors
            .iter()
            .map(|&v| vec3("lattice vector", v))
            .collect::<PyResult<Vec<_>>>()?;
        let inner = vortex_fmm::Images::lattice(&v, &counts).map_err(to_py)?;
        Ok(Self { inner })
    }

    /// Every product of a copy of `self` with a copy of `other` (e.g. rotation + mirror).
    fn combine(&self, other: &Images) -> PyResult<Self> {
        let inner = self.inner.try_combine(&other.inner).map_err(to_py)?;
        Ok(Self { inner })
    }

    /// The copies as (R, t) pairs, x ↦ R x + t, identity first: R a (3, 3) list, t a 3-list.
    fn transforms(&self) -> Vec<([[f64; 3]; 3], [f64; 3])> {
        self.inner
            .transforms()
            .iter()
            .map(|t| {
                let r = t.rotation.transpose().data.0;
                (r, t.translation.into())
            })
            .collect()
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        format!("Images(<{} copies>)", self.inner.len())
    }
}

/// Stats of the last evaluation as a dict (times in s, counts, the parameters used and, in
/// tolerance mode, the sampled error estimate).
fn stats_dict<'py>(py: Python<'py>, s: &Stats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("t_total_s", s.t_total_s)?;
    d.set_item("t_build_s", s.t_build_s)?;
    d.set_item("t_upward_s", s.t_upward_s)?;
    d.set_item("t_interact_s", s.t_interact_s)?;
    d.set_item("n_m2l", s.n_m2l)?;
    d.set_item("n_p2p_pairs", s.n_p2p_pairs)?;
    d.set_item("depth", s.depth)?;
    d.set_item("n_leaves", s.n_leaves)?;
    d.set_item("order", s.params.order)?;
    d.set_item("theta", s.params.theta)?;
    d.set_item("leaf_size", s.params.leaf_size)?;
    d.set_item("singular_tol", s.params.singular_tol)?;
    if let Some(e) = &s.estimate {
        d.set_item("est_err_u", e.err_u)?;
        d.set_item("est_err_gradu", e.err_gradu)?;
        d.set_item("est_met", e.met)?;
        d.set_item("est_n_check", e.n_check)?;
        d.set_item("est_n_pooled", e.n_pooled)?;
        d.set_item("est_tries", e.tries)?;
    }
    Ok(d)
}

/// The kernel named `kernel` with core size `sigma`.
fn kernel_spec(kernel: &str, sigma: Option<f64>) -> PyResult<KernelSpec> {
    KernelSpec::from_name(kernel, sigma).map_err(to_py)
}

/// A fast multipole evaluator that keeps its workspace (and, in tolerance mode, its calibration)
/// between calls: create one per particle set you time-step.
///
/// `Fmm(kernel="gaussian", sigma=0.05, order=8, theta=0.5)` fixes the expansion order and the
/// opening angle; `Fmm(kernel="gaussian", sigma=0.05, tol=1e-6)` lets the engine choose them so that
/// the relative L2 errors of u and ∇u are ≤ tol (checked on a sample of targets; see `stats`).
/// With fixed parameters, `singular_tol=1e-7` hands a particle pair to the singular kernel where
/// the mollified one agrees with it to that relative amount (faster; the default None keeps the
/// kernel's own switch, 8σ for the Gaussian); tolerance mode sets it to tol/10 itself.
/// Kernels: "gaussian" (σ = standard deviation), "singular", "rosenhead-moore",
/// "winckelmans-leonard" (σ = core radius δ). `threads=None` uses every core. An `Fmm` may be
/// shared by threads: their calls on it run one at a time.
#[pyclass(module = "vortex_fmm", frozen)]
struct Fmm {
    /// The engine, its workspace and the last stats; locked without the GIL (see `with_state`).
    state: Mutex<FmmState>,
    pool: Option<rayon::ThreadPool>,
    spec: KernelSpec,
    accuracy: Accuracy,
}

/// The mutable part of an `Fmm`.
struct FmmState {
    fmm: AnyFmm,
    field: Field,
    stats: Option<Stats>,
}

impl Fmm {
    /// Runs `f` on the locked state with the GIL released, so that a thread waiting for another's
    /// evaluation does not hold the GIL (which that evaluation never needs).
    fn with_state<R: Send>(&self, py: Python<'_>, f: impl FnOnce(&mut FmmState) -> R + Send) -> R {
        py.detach(|| f(&mut self.state.lock().unwrap_or_else(PoisonError::into_inner)))
    }
}

#[pymethods]
impl Fmm {
    #[new]
    #[pyo3(signature = (kernel = "gaussian", sigma = None, *, order = None, theta = None, leaf_size = None, tol = None, threads = None, singular_tol = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        kernel: &str,
        sigma: Option<f64>,
        order: Option<i64>,
        theta: Option<f64>,
        leaf_size: Option<i64>,
        tol: Option<f64>,
        threads: Option<i64>,
        singular_tol: Option<f64>,
    ) -> PyResult<Self> {
        let param = |name: &str, v: Option<i64>| {
            v.map(|v| {
                non_negative(name, v, |m| {
                    InvalidParamsError::new_err(format!("invalid FMM parameters: {m}"))
                })
            })
            .transpose()
        };
        let (order, leaf_size) = (param("order", order)?, param("leaf_size", leaf_size)?);
        let spec = kernel_spec(kernel, sigma)?;
        let accuracy = match tol {
            Some(eps) => {
                if order.is_some() || theta.is_some() || leaf_size.is_some() || singular_tol.is_some() {
                    return Err(InvalidParamsError::new_err(
                        "give either tol (tolerance mode) or order/theta/leaf_size/singular_tol (fixed \
                         parameters), not both; tolerance mode sets singular_tol to tol/10 itself",
                    ));
                }
                Accuracy::Tolerance(eps)
            }
            None => {
                let d = FmmParams::default();
                Accuracy::Fixed(FmmParams {
                    order: order.unwrap_or(d.order),
                    theta: theta.unwrap_or(d.theta),
                    leaf_size: leaf_size.unwrap_or(d.leaf_size),
                    singular_tol,
                    ..d
                })
            }
        };
        let fmm = AnyFmm::new(spec, accuracy).map_err(to_py)?;
        Ok(Self {
            spec: fmm.kernel_spec(),
            accuracy: fmm.accuracy(),
            state: Mutex::new(FmmState {
                fmm,
                field: Field::default(),
                stats: None,
            }),
            pool: thread_pool(threads)?,
        })
    }

    /// Velocity (M, 3) and, with `gradient=True`, velocity gradient (M, 3, 3) with
    /// `g[n, i, j] = ∂u_i/∂x_j` (else None), of the particles at `positions` (N, 3) with vortex
    /// strengths `alpha` (N, 3), source strengths `source` (N,) and dipoles `dipole` (N, 3) (any
    /// subset), evaluated at `targets` (M, 3) or, if None, at the particles themselves. `images`
    /// adds image copies of the sources (the targets stay where they are). `core_sizes` (N,)
    /// gives each particle its own core size σ_p (Gaussian kernel only; cells are then
    /// translated beyond 8 of their largest σ_p, with the singular far field).
    #[pyo3(signature = (positions, alpha = None, source = None, dipole = None, *, targets = None, gradient = false, images = None, core_sizes = None))]
    #[allow(clippy::too_many_arguments, clippy::type_complexity)]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
        alpha: Option<&Bound<'py, PyAny>>,
        source: Option<&Bound<'py, PyAny>>,
        dipole: Option<&Bound<'py, PyAny>>,
        targets: Option<&Bound<'py, PyAny>>,
        gradient: bool,
        images: Option<&Images>,
        core_sizes: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Option<Bound<'py, PyArray3<f64>>>)> {
        let inputs = Inputs::extract(positions, alpha, source, dipole, core_sizes, targets, images, gradient)?;
        let (s, t) = inputs.views();
        let (images, output) = (&inputs.images, inputs.output);
        let pool = &self.pool;
        let arrays = self
            .with_state(py, |st| {
                let FmmState { fmm, field, stats } = st;
                *stats = Some(install(pool, || {
                    fmm.evaluate_with_images_into(&s, t, images, output, field)
                })?);
                Ok(FieldArrays::new(field, output == Output::VelocityGradient))
            })
            .map_err(to_py)?;
        Ok(arrays.into_numpy(py))
    }

    /// Diagnostics of the last evaluation (a dict; None before the first).
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.with_state(py, |st| st.stats)
            .map(|s| stats_dict(py, &s))
            .transpose()
    }

    /// The kernel's name.
    #[getter]
    fn kernel(&self) -> &'static str {
        self.spec.name()
    }

    /// σ (or δ) of a mollified kernel; None for the singular kernel.
    #[getter]
    fn sigma(&self) -> Option<f64> {
        self.spec.core_size()
    }

    /// The requested tolerance, or None with fixed parameters.
    #[getter]
    fn tol(&self) -> Option<f64> {
        match self.accuracy {
            Accuracy::Tolerance(eps) => Some(eps),
            Accuracy::Fixed(_) => None,
        }
    }

    /// (order, theta, leaf_size): the fixed ones, or those tolerance mode chose last.
    #[getter]
    fn params(&self, py: Python<'_>) -> (usize, f64, usize) {
        let p = self.with_state(py, |st| st.fmm.params());
        (p.order, p.theta, p.leaf_size)
    }

    /// Floats as Python writes them (`{:?}`: 1e-300, not 300 zeros).
    fn __repr__(&self, py: Python<'_>) -> String {
        let (order, theta, leaf) = self.params(py);
        let core = self.sigma().map(|s| format!(", sigma={s:?}")).unwrap_or_default();
        match self.tol() {
            Some(eps) => format!("Fmm(kernel={:?}{core}, tol={eps:?})", self.kernel()),
            None => format!(
                "Fmm(kernel={:?}{core}, order={order}, theta={theta:?}, leaf_size={leaf})",
                self.kernel()
            ),
        }
    }
}

/// The direct O(N·M) sum: the same arguments and results as `Fmm.evaluate`, exact to round-off.
/// The oracle to check the FMM against.
#[pyfunction]
#[pyo3(signature = (positions, alpha = None, source = None, dipole = None, *, targets = None, gradient = false, images = None, kernel = "gaussian", sigma = None, threads = None, core_sizes = None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn direct<'py>(
    py: Python<'py>,
    positions: &Bound<'py, PyAny>,
    alpha: Option<&Bound<'py, PyAny>>,
    source: Option<&Bound<'py, PyAny>>,
    dipole: Option<&Bound<'py, PyAny>>,
    targets: Option<&Bound<'py, PyAny>>,
    gradient: bool,
    images: Option<&Images>,
    kernel: &str,
    sigma: Option<f64>,
    threads: Option<i64>,
    core_sizes: Option<&Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Option<Bound<'py, PyArray3<f64>>>)> {
    let spec = kernel_spec(kernel, sigma)?;
    let pool = thread_pool(threads)?;
    let inputs = Inputs::extract(positions, alpha, source, dipole, core_sizes, targets, images, gradient)?;
    let (s, t) = inputs.views();
    let (images, output) = (&inputs.images, inputs.output);
    let arrays = py
        .detach(|| {
            install(&pool, || direct_evaluate(&spec, &s, t, images, output, Par::Rayon))
                .map(|f| FieldArrays::new(&f, output == Output::VelocityGradient))
        })
        .map_err(to_py)?;
    Ok(arrays.into_numpy(py))
}

/// The module.
#[pymodule(name = "vortex_fmm")]
fn vortex_fmm_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("KERNELS", vortex_fmm::dynamic::KERNEL_NAMES.to_vec())?;
    m.add_class::<Fmm>()?;
    m.add_class::<Images>()?;
    m.add_function(wrap_pyfunction!(direct, m)?)?;
    m.add("FmmError", py.get_type::<FmmError>())?;
    m.add("NonFiniteError", py.get_type::<NonFiniteError>())?;
    m.add("OutOfRangeError", py.get_type::<OutOfRangeError>())?;
    m.add("InvalidCoreSizeError", py.get_type::<InvalidCoreSizeError>())?;
    m.add("LengthMismatchError", py.get_type::<LengthMismatchError>())?;
    m.add("ShapeError", py.get_type::<ShapeError>())?;
    m.add("InvalidParamsError", py.get_type::<InvalidParamsError>())?;
    m.add("InvalidImagesError", py.get_type::<InvalidImagesError>())?;
    m.add("UnknownKernelError", py.get_type::<UnknownKernelError>())?;
    Ok(())
}

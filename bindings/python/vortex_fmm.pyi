"""Type hints of vortex_fmm, the Python binding of the vortex-fmm engine.

Shapes: N source particles, M targets. Points and vectors are (N, 3) / (M, 3) float64 arrays
(C-contiguous aligned float64 is read in place; any other array-like of real numbers, e.g.
float32, int, Fortran-ordered, strided or unaligned, is converted once; complex, boolean, string
and masked arrays are refused with ShapeError). N = 0 and M = 0 are valid. Gradients are (M, 3, 3) with
g[n, i, j] = ∂u_i/∂x_j. Results are in the caller's order of targets.

Integer parameters (order, leaf_size, threads, Z, lattice counts) that are negative raise the
matching FmmError subclass, not OverflowError.
"""

from typing import Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str
KERNELS: list[str]
"""The built-in kernel names: "singular", "gaussian", "rosenhead-moore", "winckelmans-leonard"."""

ArrayLike = npt.ArrayLike
Vector3 = Union[Sequence[float], npt.NDArray[np.float64]]
Velocity = npt.NDArray[np.float64]
Gradient = npt.NDArray[np.float64]

class FmmError(ValueError):
    """Base class of every error of vortex_fmm: bad input is reported, never computed."""

class NonFiniteError(FmmError):
    """A NaN or infinite value in an input array (the message names the array and the index)."""

class OutOfRangeError(FmmError):
    """A finite coordinate or strength beyond ±1e150, or an image copy of a source landing there
    (the message names the array and the index; rescale the units)."""

class InvalidCoreSizeError(FmmError):
    """A mollified kernel's core size is missing, not finite or not > 0."""

class LengthMismatchError(FmmError):
    """Strength arrays whose length differs from the number of positions."""

class ShapeError(FmmError):
    """An array of the wrong shape (points and vectors are (N, 3), scalar strengths (N,)), or not
    of real numbers (complex, boolean, strings, a masked array); the message gives what was got."""

class InvalidParamsError(FmmError):
    """Invalid FMM parameters (order, theta, leaf size, tolerance, threads)."""

class InvalidImagesError(FmmError):
    """An image set that cannot be built (Z < 1, a zero axis or normal, a non-finite point, more
    than 1e6 copies, also from combine)."""

class UnknownKernelError(FmmError):
    """A kernel name that is not built in."""

class Images:
    """Image copies of the sources: the identity plus rotated, mirrored or translated copies.

    Vortex strengths map as pseudovectors (det(R) R α), source strengths are unchanged, dipoles
    map as R m. The targets stay where they are (in the modelled part).
    """

    def __init__(self) -> None:
        """No images: the identity only."""

    @staticmethod
    def rotational(z: int, axis: Vector3 = ..., origin: Vector3 = ...) -> "Images":
        """Z-fold rotational symmetry about `axis` (default z) through `origin`: Z copies at 2πk/Z."""

    @staticmethod
    def mirror(normal: Vector3, point: Vector3 = ...) -> "Images":
        """The identity and the mirror image in the plane through `point` with normal `normal`."""

    @staticmethod
    def lattice(vectors: Sequence[Vector3], counts: Sequence[int]) -> "Images":
        """Translations Σ k_i v_i with k_i in −counts[i]..=counts[i] (1 to 3 vectors)."""

    def combine(self, other: "Images") -> "Images":
        """Every product of a copy of self with a copy of other (e.g. rotation + mirror);
        InvalidImagesError beyond 1e6 copies."""

    def transforms(self) -> list[Tuple[list[list[float]], list[float]]]:
        """The copies as (R, t) with x ↦ R x + t, identity first."""

    def __len__(self) -> int: ...

class Fmm:
    """A fast multipole evaluator that keeps its workspace (and, in tolerance mode, its
    calibration) between calls: create one per particle set you time-step.

    Fixed parameters: Fmm("gaussian", sigma=0.05, order=8, theta=0.5, leaf_size=64).
    Tolerance mode: Fmm("gaussian", sigma=0.05, tol=1e-6) chooses order, theta and leaf size so
    that the relative L2 errors of u and ∇u are ≤ tol on a sampled direct check (see `stats`).
    `sigma` is the Gaussian's standard deviation or the algebraic kernels' core radius δ; the
    singular kernel takes none. `threads=None` uses every core (else 1 to 4096 threads in a pool
    of this evaluator's own); results are identical for any
    thread count. An Fmm may be shared by Python threads: their calls on it run one at a time
    (waiting without the GIL), and `stats` waits for a running evaluation.
    """

    def __init__(
        self,
        kernel: str = "gaussian",
        sigma: Optional[float] = None,
        *,
        order: Optional[int] = None,
        theta: Optional[float] = None,
        leaf_size: Optional[int] = None,
        tol: Optional[float] = None,
        threads: Optional[int] = None,
        singular_tol: Optional[float] = None,
    ) -> None: ...
    def evaluate(
        self,
        positions: ArrayLike,
        alpha: Optional[ArrayLike] = None,
        source: Optional[ArrayLike] = None,
        dipole: Optional[ArrayLike] = None,
        *,
        targets: Optional[ArrayLike] = None,
        gradient: bool = False,
        images: Optional[Images] = None,
        core_sizes: Optional[ArrayLike] = None,
    ) -> Tuple[Velocity, Optional[Gradient]]:
        """Velocity (M, 3) and, with gradient=True, ∇u (M, 3, 3) (else None) of particles at
        `positions` with vortex strengths `alpha` (N, 3), source strengths `source` (N,) and dipole
        moments `dipole` (N, 3), at `targets` (M, 3) or, if None, at the particles. `core_sizes`
        (N,) gives each particle its own core size σ_p (Gaussian kernel only). The GIL is
        released during the call; do not modify the input arrays from another thread meanwhile."""

    @property
    def stats(self) -> Optional[dict]:
        """Diagnostics of the last evaluation: t_total_s, t_build_s, t_upward_s, t_interact_s,
        n_m2l, n_p2p_pairs, depth, n_leaves, order, theta, leaf_size, singular_tol (None: the
        kernel's own switch) and, in tolerance mode,
        est_err_u, est_err_gradu, est_met, est_n_check, est_n_pooled, est_tries. None before the first call."""

    @property
    def kernel(self) -> str: ...
    @property
    def sigma(self) -> Optional[float]: ...
    @property
    def tol(self) -> Optional[float]: ...
    @property
    def params(self) -> Tuple[int, float, int]:
        """(order, theta, leaf_size): the fixed ones, or those tolerance mode chose last."""

def direct(
    positions: ArrayLike,
    alpha: Optional[ArrayLike] = None,
    source: Optional[ArrayLike] = None,
    dipole: Optional[ArrayLike] = None,
    *,
    targets: Optional[ArrayLike] = None,
    gradient: bool = False,
    images: Optional[Images] = None,
    kernel: str = "gaussian",
    sigma: Optional[float] = None,
    threads: Optional[int] = None,
    core_sizes: Optional[ArrayLike] = None,
) -> Tuple[Velocity, Optional[Gradient]]:
    """The direct O(N·M) sum with the arguments and results of Fmm.evaluate: the oracle."""

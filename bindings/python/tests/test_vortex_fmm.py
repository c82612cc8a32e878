"""Tests of the Python package vortex_fmm: FMM against a numpy direct sum written here, images
against explicitly replicated sources, every class of bad input, and bitwise equality with the
Rust API (through the reference_field example of the vortex-fmm crate).

Run: bindings/python/build.sh && bindings/python/.venv/bin/python -m pytest bindings/python/tests
"""

import json
import math
import pathlib
import subprocess
import threading

import numpy as np
import pytest

import vortex_fmm as vf

REPO = pathlib.Path(__file__).resolve().parents[3]
INV_4PI = 1.0 / (4.0 * math.pi)
_erf = np.frompyfunc(math.erf, 1, 1)


def erf(x):
    return _erf(x).astype(np.float64)


def gaussian_d1_d2(r, sigma):
    """D_1 = G'/r and D_2 = (1/r) dD_1/dr of G = erf(r/(√2σ))/(4πr), from math.erf.

    With ρ = r/σ and f = √(2/π) ρ e^{−ρ²/2} − erf(ρ/√2): D_1 = f/(4π r³) and, since
    f' = −√(2/π) ρ²/σ e^{−ρ²/2}, D_2 = (f' r − 3 f)/(4π r⁵). Used only for r ≥ 1e-3 σ here,
    where the closed form loses at most a few digits to cancellation (f ~ ρ³).
    """
    rho = r / sigma
    e = np.exp(-0.5 * rho * rho)
    c = math.sqrt(2.0 / math.pi)
    f = c * rho * e - erf(rho / math.sqrt(2.0))
    fp = -c * rho * rho / sigma * e
    return INV_4PI * f / r**3, INV_4PI * (fp * r - 3.0 * f) / r**5


def numpy_direct(x, alpha, source, sigma, targets):
    """The Gaussian-kernel velocity and gradient of vortex particles and point sources, as
    DESIGN §4.2 writes them: u = Σ D_1 (r × α) − s D_1 r, ∂_j u_i = D_2 r_j (r × α)_i +
    D_1 ε_ijl α_l − s (D_2 r_i r_j + D_1 δ_ij), with r = target − source. A self pair has r = 0:
    zero velocity, but the finite limit D_1(0) = −√(2/π)/(12π σ³) (f ≈ −√(2/π) ρ³/3) in ∇u."""
    r = targets[:, None, :] - x[None, :, :]
    r2 = np.einsum("tpk,tpk->tp", r, r)
    mask = r2 > 0.0
    rr = np.sqrt(np.where(mask, r2, 1.0))
    d1, d2 = gaussian_d1_d2(rr, sigma)
    d1_0 = -math.sqrt(2.0 / math.pi) / (12.0 * math.pi * sigma**3)
    d1, d2 = np.where(mask, d1, d1_0), np.where(mask, d2, 0.0)
    rxa = np.cross(r, alpha[None, :, :])
    u = np.einsum("tp,tpi->ti", d1, rxa) - np.einsum("tp,p,tpi->ti", d1, source, r)
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    g = np.einsum("tp,tpj,tpi->tij", d2, r, rxa)
    g += np.einsum("tp,ijl,pl->tij", d1, eps, alpha)
    g -= np.einsum("tp,p,tpi,tpj->tij", d2, source, r, r)
    g -= np.einsum("tp,p,ij->tij", d1, source, np.eye(3))
    return u, g


def rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


@pytest.fixture(scope="module")
def cloud():
    """A clustered cloud (a blob and a ring) of 600 particles with σ about the mean spacing."""
    rng = np.random.default_rng(3)
    blob = rng.normal(0.0, 0.3, (300, 3))
    t = rng.uniform(0.0, 2.0 * math.pi, 300)
    ring = np.stack([np.cos(t), np.sin(t), 0.05 * rng.standard_normal(300)], axis=1) + [2.0, 0.0, 0.0]
    x = np.concatenate([blob, ring])
    alpha = rng.standard_normal((600, 3)) * 1e-2
    source = rng.standard_normal(600) * 1e-2
    return x, alpha, source, 0.08


def test_direct_matches_numpy_sum(cloud):
    # Both are the same double-precision sum in a different order and with a different erf: the
    # closed form above loses ~3 digits at the closest pairs (r ≈ 1e-2 σ), so 1e-10 relative.
    x, alpha, source, sigma = cloud
    u_np, g_np = numpy_direct(x, alpha, source, sigma, x)
    u, g = vf.direct(x, alpha, source, sigma=sigma, gradient=True)
    assert rel(u, u_np) < 1e-10
    assert rel(g, g_np) < 1e-10


# A tight setting (p = 16, θ = 0.3, leaf 16) on the 600-particle cloud below: measured errors of
# 1e-12 (singular), 1e-10 (algebraic) and 1.3e-9 / 1.4e-8 (Gaussian u / ∇u; its series converges
# more slowly when cells are not large against σ). 1e-7 has a margin of 7× and fails any wrong term,
# sign or layout, which give errors of order one.
TIGHT = dict(order=16, theta=0.3, leaf_size=16)
TIGHT_BOUND = 1e-7


def test_fmm_matches_numpy_sum_velocity_and_gradient(cloud):
    x, alpha, source, sigma = cloud
    targets = np.concatenate([x[::7], np.random.default_rng(4).uniform(-1, 3, (50, 3))])
    u_np, g_np = numpy_direct(x, alpha, source, sigma, targets)
    fmm = vf.Fmm("gaussian", sigma=sigma, **TIGHT)
    u, g = fmm.evaluate(x, alpha, source, targets=targets, gradient=True)
    assert u.shape == (len(targets), 3) and g.shape == (len(targets), 3, 3)
    assert rel(u, u_np) < TIGHT_BOUND
    assert rel(g, g_np) < TIGHT_BOUND
    assert fmm.stats["n_m2l"] > 0  # the far field was used, not only the near field
    u2, g2 = fmm.evaluate(x, alpha, source, targets=targets)
    assert g2 is None
    # Velocity alone agrees with the velocity of the gradient call to round-off, not bitwise: with
    # the gradient the Gaussian pair loop picks its form per chunk of 8 sources (ARCHITECTURE.md).
    # Measured: 3e-14 relative per entry at most; 1e-12 of the largest entry leaves a margin.
    assert np.max(np.abs(u2 - u)) <= 1e-12 * np.max(np.abs(u))
    u3, _ = fmm.evaluate(x, alpha, source, targets=targets)
    np.testing.assert_array_equal(u3, u2)  # a reused workspace gives the same bits


def test_per_particle_core_sizes(cloud):
    # Each particle with its own σ_p (up to a factor 3 either way): numpy_direct takes the
    # cores per column. The direct sum agrees to 1e-10 as above; the FMM at the tight setting
    # within TIGHT_BOUND (with mixed cores, cells are translated with the singular tensor only,
    # beyond 8 of their largest σ_p, and the rest is done pair by pair).
    x, alpha, source, sigma = cloud
    cores = sigma * np.exp(np.random.default_rng(5).uniform(-1.1, 1.1, len(x)))
    u_np, g_np = numpy_direct(x, alpha, source, cores, x)
    u, g = vf.direct(x, alpha, source, sigma=sigma, gradient=True, core_sizes=cores)
    assert rel(u, u_np) < 1e-10
    assert rel(g, g_np) < 1e-10
    fmm = vf.Fmm("gaussian", sigma=sigma, **TIGHT)
    u, g = fmm.evaluate(x, alpha, source, gradient=True, core_sizes=cores)
    assert rel(u, u_np) < TIGHT_BOUND
    assert rel(g, g_np) < TIGHT_BOUND
    assert fmm.stats["n_m2l"] > 0
    bad = cores.copy()
    bad[3] = 0.0
    with pytest.raises(vf.InvalidCoreSizeError) as e:
        fmm.evaluate(x, alpha, core_sizes=bad)
    assert message(e).startswith("invalid core size 0.0 (index 3)")
    with pytest.raises(vf.LengthMismatchError):
        fmm.evaluate(x, alpha, core_sizes=cores[:-1])
    with pytest.raises(vf.InvalidCoreSizeError) as e:
        vf.direct(x, alpha, kernel="singular", core_sizes=cores)
    assert "per-particle core sizes need a mollified kernel" in message(e)


def test_gradient_layout_is_du_i_dx_j(cloud):
    # Centred differences with h = 1e-5: truncation O(h²) ≈ 1e-10 relative plus round-off / h
    # ≈ 1e-11, so 1e-6 relative catches a transposed (i, j) at once.
    x, alpha, _, sigma = cloud
    p = np.array([[0.31, -0.2, 0.05]])
    _, g = vf.direct(x, alpha, targets=p, sigma=sigma, gradient=True)
    h = 1e-5
    for j in range(3):
        e = np.zeros((1, 3))
        e[0, j] = h
        up, _ = vf.direct(x, alpha, targets=p + e, sigma=sigma)
        um, _ = vf.direct(x, alpha, targets=p - e, sigma=sigma)
        fd = (up - um)[0] / (2 * h)
        assert np.linalg.norm(fd - g[0, :, j]) < 1e-6 * np.linalg.norm(g[0])


def rotation(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


@pytest.mark.parametrize("kind", ["rotational", "mirror", "combined"])
def test_images_equal_replicated_sources(cloud, kind):
    # Replicated by hand here: x' = R x + t, α' = det(R) R α (pseudovector), s' = s. The direct
    # sums must agree to round-off (1e-12), the FMM to TIGHT_BOUND as above.
    x, alpha, source, sigma = cloud
    x = x[:300] + [0.0, 0.0, 1.5]
    alpha, source = alpha[:300], source[:300]
    rot = [rotation([0, 0, 1], 2 * math.pi * k / 3) for k in range(3)]
    mir = np.diag([1.0, 1.0, -1.0])
    if kind == "rotational":
        images, maps = vf.Images.rotational(3), rot
    elif kind == "mirror":
        images, maps = vf.Images.mirror([0, 0, 1]), [np.eye(3), mir]
    else:
        images = vf.Images.rotational(3).combine(vf.Images.mirror([0, 0, 1]))
        maps = [m @ r for m in (np.eye(3), mir) for r in rot]
    assert len(images) == len(maps)
    xs = np.concatenate([x @ r.T for r in maps])
    al = np.concatenate([np.linalg.det(r) * alpha @ r.T for r in maps])
    ss = np.concatenate([source for _ in maps])
    u_ref, g_ref = vf.direct(xs, al, ss, targets=x, sigma=sigma, gradient=True)
    u_d, g_d = vf.direct(x, alpha, source, sigma=sigma, gradient=True, images=images)
    assert rel(u_d, u_ref) < 1e-12 and rel(g_d, g_ref) < 1e-12
    fmm = vf.Fmm("gaussian", sigma=sigma, **TIGHT)
    u_f, g_f = fmm.evaluate(x, alpha, source, gradient=True, images=images)
    assert rel(u_f, u_ref) < TIGHT_BOUND and rel(g_f, g_ref) < TIGHT_BOUND


def test_images_transforms_and_lattice():
    im = vf.Images.lattice([[1.0, 0.0, 0.0]], [2])
    assert len(im) == 5
    rs, ts = zip(*im.transforms())
    assert sorted(t[0] for t in ts) == [-2.0, -1.0, 0.0, 1.0, 2.0]
    np.testing.assert_array_equal(np.array(rs[0]), np.eye(3))
    r = np.array(vf.Images.rotational(4, axis=[1, 0, 0]).transforms()[1][0])
    np.testing.assert_allclose(r, rotation([1, 0, 0], math.pi / 2), atol=1e-15)


def test_relaxed_singular_switch_stays_within_its_tolerance(cloud):
    # singular_tol = 1e-7 changes each pair's contribution by at most 1e-7 of itself (the switch
    # moves from 8σ to 6.8σ), so on top of the tight setting's 1.4e-8 the error stays below
    # TIGHT_BOUND; the field moves (measured 4e-11 in ∇u: few pairs lie between 6.8σ and 8σ here),
    # so the switch was used, and the stats report it.
    x, alpha, source, sigma = cloud
    u_np, g_np = numpy_direct(x, alpha, source, sigma, x)
    own = vf.Fmm("gaussian", sigma=sigma, **TIGHT)
    relaxed = vf.Fmm("gaussian", sigma=sigma, singular_tol=1e-7, **TIGHT)
    u0, g0 = own.evaluate(x, alpha, source, gradient=True)
    u, g = relaxed.evaluate(x, alpha, source, gradient=True)
    assert rel(u, u_np) < TIGHT_BOUND and rel(g, g_np) < TIGHT_BOUND
    assert 0.0 < rel(g, g0) <= 1e-7
    assert relaxed.stats["singular_tol"] == 1e-7 and own.stats["singular_tol"] is None


def test_tolerance_mode_meets_tolerance(cloud):
    # The engine checks 512 sampled targets (here all 600 are sampled or nearly so) and returns
    # only a result whose estimate is below tol / 2; the measured error must be below tol.
    x, alpha, _, sigma = cloud
    u_ref, g_ref = vf.direct(x, alpha, sigma=sigma, gradient=True)
    fmm = vf.Fmm("gaussian", sigma=sigma, tol=1e-6)
    u, g = fmm.evaluate(x, alpha, gradient=True)
    s = fmm.stats
    assert s["est_met"] and max(s["est_err_u"], s["est_err_gradu"]) <= 1e-6
    assert rel(u, u_ref) <= 1e-6 and rel(g, g_ref) <= 1e-6
    assert fmm.tol == 1e-6 and fmm.params == (s["order"], s["theta"], s["leaf_size"])
    assert s["singular_tol"] == pytest.approx(1e-7, rel=1e-12)  # a tenth of tol, set by the engine


@pytest.mark.parametrize("kernel", vf.KERNELS)
def test_every_kernel_runs_against_its_direct_sum(cloud, kernel):
    x, alpha, source, sigma = cloud
    core = None if kernel == "singular" else sigma
    fmm = vf.Fmm(kernel, sigma=core, **TIGHT)
    u, g = fmm.evaluate(x, alpha, source, gradient=True)
    u_d, g_d = vf.direct(x, alpha, source, kernel=kernel, sigma=core, gradient=True)
    assert rel(u, u_d) < TIGHT_BOUND and rel(g, g_d) < TIGHT_BOUND
    assert fmm.kernel == kernel and fmm.sigma == core


def test_input_conversions_give_identical_results(cloud):
    x, alpha, source, sigma = cloud
    fmm = vf.Fmm("gaussian", sigma=sigma, order=6)
    u, _ = fmm.evaluate(x, alpha, source)
    for xx, aa, ss in [
        (np.asfortranarray(x), alpha.tolist(), list(source)),
        (x[::-1][::-1], np.ascontiguousarray(alpha), source.copy()),
    ]:
        u2, _ = fmm.evaluate(xx, aa, ss)
        np.testing.assert_array_equal(u2, u)
    strided = np.zeros((600, 6))
    strided[:, ::2] = x
    u3, _ = fmm.evaluate(strided[:, ::2], alpha, source)
    np.testing.assert_array_equal(u3, u)


def test_thread_count_does_not_change_bits(cloud):
    x, alpha, _, sigma = cloud
    u1, g1 = vf.Fmm("gaussian", sigma=sigma, order=8, threads=1).evaluate(x, alpha, gradient=True)
    u2, g2 = vf.Fmm("gaussian", sigma=sigma, order=8, threads=2).evaluate(x, alpha, gradient=True)
    np.testing.assert_array_equal(u1, u2)
    np.testing.assert_array_equal(g1, g2)


def test_results_equal_the_rust_api_bitwise(tmp_path):
    out = tmp_path / "field.f64"
    cmd = ["cargo", "run", "--release", "--quiet", "-p", "vortex-fmm", "--example", "reference_field",
           "--", "--n", "3000", "--dist", "helix", "--order", "8", "--theta", "0.5", "--out", str(out)]
    meta = json.loads(subprocess.run(cmd, cwd=REPO, check=True, capture_output=True, text=True).stdout)
    n = meta["n"]
    data = np.fromfile(out, dtype="<f8")
    assert data.size == 18 * n
    x, alpha, u_rust = (data[k * 3 * n:(k + 1) * 3 * n].reshape(n, 3) for k in range(3))
    g_rust = data[9 * n:].reshape(n, 3, 3)
    fmm = vf.Fmm("gaussian", sigma=meta["sigma"], order=8, theta=0.5)
    u, g = fmm.evaluate(x, alpha, gradient=True)
    np.testing.assert_array_equal(u, u_rust)
    np.testing.assert_array_equal(g, g_rust)


def test_gil_is_released_during_evaluation(cloud):
    # A second Python thread keeps running while the engine works: with the GIL held it would be
    # frozen for the whole call (the switch interval is 5 ms, the call ~0.5 s).
    rng = np.random.default_rng(9)
    x = rng.random((40000, 3))
    alpha = rng.standard_normal((40000, 3))
    fmm = vf.Fmm("gaussian", sigma=0.01, order=8)
    ticks = []
    done = threading.Event()

    def count():
        while not done.is_set():
            ticks.append(1)

    t = threading.Thread(target=count)
    t.start()
    fmm.evaluate(x, alpha, gradient=True)
    n_during = len(ticks)
    done.set()
    t.join()
    assert fmm.stats["t_total_s"] > 0.05
    assert n_during > 1000


# ---------------------------------------------------------------------------------------------
# Bad input: every class raises its exception with the engine's own message, and computes nothing.


def message(exc):
    return str(exc.value)


def test_exception_hierarchy():
    for e in [vf.NonFiniteError, vf.OutOfRangeError, vf.InvalidCoreSizeError, vf.LengthMismatchError, vf.ShapeError,
              vf.InvalidParamsError, vf.InvalidImagesError, vf.UnknownKernelError]:
        assert issubclass(e, vf.FmmError) and issubclass(e, ValueError)


@pytest.mark.parametrize("field,index", [("positions", 7), ("alpha", 3), ("source", 5), ("dipole", 0), ("targets", 2)])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_inputs(cloud, field, index, bad):
    x, alpha, source, sigma = cloud
    args = {"positions": x.copy(), "alpha": alpha.copy(), "source": source.copy(), "dipole": alpha.copy(),
            "targets": x[:10].copy()}
    arr = args[field]
    if arr.ndim == 2:
        arr[index, 1] = bad
    else:
        arr[index] = bad
    what = {"positions": "source position", "alpha": "vortex strength", "source": "source strength",
            "dipole": "dipole moment", "targets": "target position"}[field]
    expected = f"non-finite {what} at index {index}: every component must be a finite number"
    fmm = vf.Fmm("gaussian", sigma=sigma)
    for call in (lambda: fmm.evaluate(**args), lambda: vf.direct(**args, sigma=sigma)):
        with pytest.raises(vf.NonFiniteError) as e:
            call()
        assert message(e) == expected
    assert fmm.stats is None  # nothing was evaluated


@pytest.mark.parametrize("sigma", [0.0, -1.0, np.nan, np.inf, None])
def test_invalid_core_size(sigma):
    for kernel in ["gaussian", "rosenhead-moore", "winckelmans-leonard"]:
        with pytest.raises(vf.InvalidCoreSizeError) as e:
            vf.Fmm(kernel, sigma=sigma)
        assert message(e).startswith("invalid core size")
        with pytest.raises(vf.InvalidCoreSizeError):
            vf.direct(np.zeros((1, 3)), np.zeros((1, 3)), kernel=kernel, sigma=sigma)


def test_length_mismatch(cloud):
    x, alpha, source, sigma = cloud
    fmm = vf.Fmm("gaussian", sigma=sigma)
    with pytest.raises(vf.LengthMismatchError) as e:
        fmm.evaluate(x, alpha[:5])
    assert message(e) == f"vortex strength has length 5 but {len(x)} was expected (one per source position)"
    with pytest.raises(vf.LengthMismatchError):
        fmm.evaluate(x, alpha, source[:-1])


def test_wrong_shapes(cloud):
    x, alpha, source, sigma = cloud
    fmm = vf.Fmm("gaussian", sigma=sigma)
    with pytest.raises(vf.ShapeError) as e:
        fmm.evaluate(x[:, :2], alpha)
    assert message(e) == f"positions has shape ({len(x)}, 2); expected (N, 3), one row (x, y, z) per point"
    for bad in [dict(positions=x[0], alpha=alpha), dict(positions=x, alpha=alpha, source=alpha),
                dict(positions=x, alpha=alpha, targets=x.ravel()), dict(positions="abc")]:
        with pytest.raises(vf.ShapeError):
            fmm.evaluate(**bad)


def test_invalid_params():
    cases = [dict(order=99), dict(theta=1.5), dict(theta=-0.1), dict(leaf_size=0), dict(tol=0.0), dict(tol=2.0),
             dict(tol=1e-6, order=5), dict(threads=0), dict(singular_tol=0.0), dict(singular_tol=1.0),
             dict(tol=1e-6, singular_tol=1e-7)]
    for kw in cases:
        with pytest.raises(vf.InvalidParamsError):
            vf.Fmm("gaussian", sigma=0.1, **kw)
    with pytest.raises(vf.InvalidParamsError) as e:
        vf.Fmm("gaussian", sigma=0.1, order=99)
    assert message(e) == "invalid FMM parameters: expansion order 99 exceeds the maximum 20; choose order in 0..=20"


def test_invalid_images_and_unknown_kernel():
    for build in [lambda: vf.Images.rotational(0), lambda: vf.Images.rotational(3, axis=[0, 0, 0]),
                  lambda: vf.Images.mirror([0, 0, 0]), lambda: vf.Images.mirror([0, 0, 1], point=[0, np.nan, 0]),
                  lambda: vf.Images.lattice([[1, 0, 0]], [1, 2])]:
        with pytest.raises(vf.InvalidImagesError) as e:
            build()
        assert message(e).startswith("invalid images") or "must be finite" in message(e)
    with pytest.raises(vf.UnknownKernelError) as e:
        vf.Fmm("gauss", sigma=0.1)
    assert message(e) == ('unknown kernel "gauss": choose one of singular, gaussian, rosenhead-moore, '
                          "winckelmans-leonard")


def test_error_leaves_the_evaluator_usable(cloud):
    x, alpha, _, sigma = cloud
    fmm = vf.Fmm("gaussian", sigma=sigma, order=6)
    u, _ = fmm.evaluate(x, alpha)
    bad = x.copy()
    bad[0, 0] = np.nan
    with pytest.raises(vf.NonFiniteError):
        fmm.evaluate(bad, alpha)
    u2, _ = fmm.evaluate(x, alpha)
    np.testing.assert_array_equal(u, u2)


# ---------------------------------------------------------------------------------------------
# Hardening: inputs an honest user may pass by mistake, and sharing an Fmm between threads.


def test_out_of_range_inputs_raise_out_of_range_error(cloud):
    # Finite values beyond ±1e150 were a bare FmmError; they have their own subclass now.
    x, alpha, _, sigma = cloud
    fmm = vf.Fmm("gaussian", sigma=sigma)
    far = x[:4].copy()
    far[1, 0] = 1e200
    with pytest.raises(vf.OutOfRangeError) as e:
        fmm.evaluate(far, alpha[:4])
    assert message(e).startswith("source position at index 1 has a component 1e200, beyond ±1e150")
    strong = alpha[:4].copy()
    strong[2, 2] = -1e200
    with pytest.raises(vf.OutOfRangeError) as e:
        vf.direct(x[:4], strong, sigma=sigma)
    assert message(e).startswith("vortex strength at index 2")
    with pytest.raises(vf.OutOfRangeError) as e:
        fmm.evaluate(x[:4], alpha[:4], images=vf.Images.mirror([0, 0, 1], point=[0, 0, 1e300]))
    assert "image copy 1" in message(e)


def test_too_many_images_raise_invalid_images_error():
    # combine used to panic (pyo3 PanicException, a BaseException that `except Exception` misses);
    # rotational and lattice raised a bare FmmError.
    for build in [lambda: vf.Images.rotational(10**7), lambda: vf.Images.lattice([[1, 0, 0]], [10**7]),
                  lambda: vf.Images.rotational(1000).combine(vf.Images.rotational(1001))]:
        with pytest.raises(vf.InvalidImagesError) as e:
            build()
        assert "image copies exceed the maximum 1000000" in message(e)


def test_negative_integer_parameters_name_the_parameter():
    # They raised OverflowError("can't convert negative int to unsigned"), naming nothing.
    for kw, needle in [(dict(order=-1), "order = -1 is negative"), (dict(leaf_size=-5), "leaf_size = -5 is negative"),
                       (dict(threads=-1), "threads must be at least 1 (or None for every core), not -1"),
                       # A million threads used to be started.
                       (dict(threads=10**6), "threads = 1000000 exceeds the maximum 4096")]:
        with pytest.raises(vf.InvalidParamsError) as e:
            vf.Fmm("gaussian", sigma=0.1, **kw)
        assert needle in message(e)
    with pytest.raises(vf.InvalidParamsError) as e:
        vf.direct(np.zeros((1, 3)), np.zeros((1, 3)), sigma=0.1, threads=-2)
    assert "not -2" in message(e)
    with pytest.raises(vf.InvalidImagesError) as e:
        vf.Images.rotational(-1)
    assert message(e) == "invalid images: Z = -1 is negative; use Z ≥ 1"
    with pytest.raises(vf.InvalidImagesError) as e:
        vf.Images.lattice([[1, 0, 0]], [-1])
    assert "lattice count = -1 is negative" in message(e)


def test_lossy_dtypes_are_refused(cloud):
    # numpy casts complex to float64 dropping the imaginary part (a warning only), booleans to 0/1,
    # and a masked array to its data with the mask ignored: all were computed silently.
    x, alpha, source, sigma = cloud
    fmm = vf.Fmm("gaussian", sigma=sigma)
    cases = [(dict(positions=x + 1j), "positions", "complex"),
             (dict(positions=x, alpha=alpha > 0), "alpha", "boolean"),
             (dict(positions=x, alpha=alpha, source=source.astype(complex)), "source", "complex"),
             (dict(positions=x.astype(str), alpha=alpha), "positions", "not a real number type"),
             (dict(positions=np.ma.array(x, mask=np.zeros(x.shape, bool)), alpha=alpha), "positions", "masked array")]
    for kw, name, needle in cases:
        with pytest.raises(vf.ShapeError) as e:
            fmm.evaluate(**kw)
        assert message(e).startswith(name) and needle in message(e), message(e)
    assert fmm.stats is None
    # Real types still convert: float32, int and object arrays of floats.
    u, _ = fmm.evaluate(x.astype(np.int64), alpha)
    u2, _ = fmm.evaluate(x.astype(np.int64).astype(object), alpha)
    np.testing.assert_array_equal(u, u2)
    u3, _ = fmm.evaluate(x.astype(np.float32), alpha.astype(np.float32))
    u4, _ = fmm.evaluate(x.astype(np.float32).astype(np.float64), alpha.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(u3, u4)


def test_shape_errors_say_what_was_given(cloud):
    x, alpha, _, sigma = cloud
    fmm = vf.Fmm("gaussian", sigma=sigma)
    prefix = "positions must be a 2-D array of shape (N, 3) of real numbers; "
    for positions, got in [(x[0], "got a 1-D array of shape (3,); for one point pass [[x, y, z]] or a.reshape(1, 3)"),
                           (np.float64(1.0), "got a 0-D array of shape ()"),
                           (x[:2, :, None], "got a 3-D array of shape (2, 3, 1)"),
                           ([[1.0, 2.0, 3.0], [1.0, 2.0]], "got a sequence that is not a rectangular array of numbers (rows of different lengths?)")]:
        with pytest.raises(vf.ShapeError) as e:
            fmm.evaluate(positions, alpha[:2])
        assert message(e) == prefix + got
    with pytest.raises(vf.ShapeError) as e:
        fmm.evaluate(x, alpha, alpha)
    assert message(e) == f"source must be a 1-D array of shape (N,) of real numbers; got a 2-D array of shape ({len(x)}, 3)"


def test_empty_and_single_particle_problems(cloud):
    # gradient=True with M = 0 returned None instead of a (0, 3, 3) array.
    x, alpha, _, sigma = cloud
    fmm = vf.Fmm("gaussian", sigma=sigma)
    u, g = fmm.evaluate(np.zeros((0, 3)), np.zeros((0, 3)), gradient=True)
    assert u.shape == (0, 3) and g.shape == (0, 3, 3)
    u, g = fmm.evaluate(x, alpha, targets=np.zeros((0, 3)), gradient=True)
    assert u.shape == (0, 3) and g.shape == (0, 3, 3)
    u, _ = fmm.evaluate(np.zeros((0, 3)), np.zeros((0, 3)), targets=x[:5])
    np.testing.assert_array_equal(u, np.zeros((5, 3)))
    u, g = fmm.evaluate(x[:1], alpha[:1], targets=x[1:4], gradient=True)
    ud, gd = vf.direct(x[:1], alpha[:1], targets=x[1:4], gradient=True, sigma=sigma)
    assert rel(u, ud) < 1e-14 and rel(g, gd) < 1e-14


def test_one_fmm_shared_by_threads(cloud):
    # Calls from several threads on one Fmm run one at a time with the serial result; they raised
    # RuntimeError("Already borrowed"), and reading stats during an evaluation did too.
    x, alpha, _, sigma = cloud
    rng = np.random.default_rng(12)
    xs, al = rng.random((20000, 3)), rng.standard_normal((20000, 3))
    fmm = vf.Fmm("gaussian", sigma=0.01, order=6, threads=2)
    ref, _ = fmm.evaluate(xs, al)
    results, errors = [], []

    def work():
        try:
            for _ in range(3):
                results.append(fmm.evaluate(xs, al)[0])
        except BaseException as e:  # noqa: B036 - any failure of the worker is the test's failure
            errors.append(repr(e))

    def read_stats():
        try:
            for _ in range(200):
                assert fmm.stats["n_m2l"] > 0 and fmm.params[0] == 6
        except BaseException as e:  # noqa: B036
            errors.append(repr(e))

    threads = [threading.Thread(target=work) for _ in range(3)] + [threading.Thread(target=read_stats)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert len(results) == 9
    for u in results:
        np.testing.assert_array_equal(u, ref)


def test_repr_writes_floats_as_python_does():
    assert repr(vf.Fmm("gaussian", sigma=1e-300)) == 'Fmm(kernel="gaussian", sigma=1e-300, order=6, theta=0.5, leaf_size=64)'
    assert repr(vf.Fmm("gaussian", sigma=0.05, tol=1e-6)) == 'Fmm(kernel="gaussian", sigma=0.05, tol=1e-6)'


def test_unaligned_arrays_are_copied(cloud):
    # A C-contiguous float64 array at an odd byte offset (np.frombuffer, a packed record) is not
    # aligned for float64: reading it in place failed with a PanicException.
    x, alpha, source, sigma = cloud
    u0, _ = vf.direct(x, alpha, source, sigma=sigma)

    def unaligned(a):
        out = np.frombuffer(bytearray(a.nbytes + 1), dtype=np.float64, offset=1, count=a.size).reshape(a.shape)
        out[...] = a
        assert not out.flags.aligned and out.flags.c_contiguous
        return out

    u, _ = vf.direct(unaligned(x), unaligned(alpha), unaligned(source), sigma=sigma)
    np.testing.assert_array_equal(u, u0)
    u, _ = vf.Fmm("gaussian", sigma=sigma).evaluate(unaligned(x), alpha, source, targets=unaligned(x))
    u1, _ = vf.Fmm("gaussian", sigma=sigma).evaluate(x, alpha, source, targets=x)
    np.testing.assert_array_equal(u, u1)

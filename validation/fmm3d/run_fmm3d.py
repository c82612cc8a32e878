#!/usr/bin/env python3
"""FMM3D (fmm3dpy) as the vortex-equivalent of our singular Biot-Savart FMM: runs it and measures its error.

Owns: reading an input directory written by the Rust side, running FMM3D's Laplace FMM on it
(the vector potential psi = (1/4pi) sum_p alpha_p/|x - x_p|, targets = the particles themselves,
self-interaction excluded), turning potential gradient and Hessian into the velocity u = curl psi and
its gradient, timing, comparing against the given reference, and the JSON report. Also owns the
self-test, whose numpy direct sum checks the conversion and its signs.

Usage (from the repository root; run by any python3 without fmm3dpy, the script runs
validation/fmm3d/setup_venv.sh and re-executes itself with validation/.venv/bin/python):
    validation/.venv/bin/python validation/fmm3d/run_fmm3d.py --input DIR [--eps 1e-3,1e-6,1e-9]
        [--repeat R] [--out FILE.json]
    validation/.venv/bin/python validation/fmm3d/run_fmm3d.py --selftest 2000 [--out FILE.json]

Input files in DIR (.npy, float64 unless stated): positions (N,3), alpha (N,3), check_index (M,) int64,
ref_u (M,3), ref_gradu (M,3,3) with ref_gradu[m,i,j] = du_i/dx_j.

FMM3D facts this relies on (verified against numpy and finite differences with fmm3dpy 2.1.0):
the kernel is 1/(4 pi r) (the 1/4pi is included); grad is the gradient with respect to the target;
the 6 Hessian components are ordered xx, yy, zz, xy, xz, yz. The PyPI manylinux wheel of 2.1.0 is
built without OpenMP, so it runs on one thread whatever OMP_NUM_THREADS says; "threads" in the
report is what the loaded OpenMP runtime reports, or 1 when none is loaded.
"""
import argparse
import ctypes
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
VENV_PYTHON = os.path.join(HERE, "..", ".venv", "bin", "python")


def reexec_in_venv():
    """Without fmm3dpy and outside validation/.venv: runs setup_venv.sh, then re-runs this script there."""
    if os.path.realpath(sys.prefix) == os.path.realpath(os.path.join(HERE, "..", ".venv")):
        raise SystemExit("fmm3dpy is missing from validation/.venv: run bash validation/fmm3d/setup_venv.sh")
    subprocess.run(["bash", os.path.join(HERE, "setup_venv.sh")], check=True, stdout=sys.stderr)
    os.execv(VENV_PYTHON, [VENV_PYTHON, os.path.abspath(__file__), *sys.argv[1:]])


try:
    import fmm3dpy
    import numpy as np
except ImportError:
    reexec_in_venv()

SELFTEST_EPS = 1e-9
SELFTEST_TOL = 1e-7
SELFTEST_MAX_CHECK = 1000

# Per u_i, its two (psi component k, derivative index j, Levi-Civita sign) terms: u_i = eps_ijk d_j psi_k.
CURL_TERMS = (
    ((2, 1, +1.0), (1, 2, -1.0)),  # u_x = d_y psi_z - d_z psi_y
    ((0, 2, +1.0), (2, 0, -1.0)),  # u_y = d_z psi_x - d_x psi_z
    ((1, 0, +1.0), (0, 1, -1.0)),  # u_z = d_x psi_y - d_y psi_x
)
# Position of the Hessian entry (j, l) in FMM3D's packed order xx, yy, zz, xy, xz, yz.
HESS_INDEX = ((0, 3, 4), (3, 1, 5), (4, 5, 2))


def load_input(directory):
    """Reads and shape-checks the five input arrays; returns them as a dict of numpy arrays."""
    def load(name):
        return np.load(os.path.join(directory, name + ".npy"), allow_pickle=False)

    data = {name: load(name) for name in ("positions", "alpha", "check_index", "ref_u", "ref_gradu")}
    n = data["positions"].shape[0]
    m = data["check_index"].shape[0]
    expected = {"positions": (n, 3), "alpha": (n, 3), "check_index": (m,), "ref_u": (m, 3),
                "ref_gradu": (m, 3, 3)}
    for name, shape in expected.items():
        if data[name].shape != shape:
            raise ValueError(f"{name}.npy has shape {data[name].shape}, expected {shape}")
    if not np.issubdtype(data["check_index"].dtype, np.integer):
        raise ValueError(f"check_index.npy has dtype {data['check_index'].dtype}, expected an integer type")
    if m and (data["check_index"].min() < 0 or data["check_index"].max() >= n):
        raise ValueError("check_index.npy has indices outside [0, N)")
    for name in ("positions", "alpha", "ref_u", "ref_gradu"):
        data[name] = np.ascontiguousarray(data[name], dtype=np.float64)
    return data


def run_lfmm3d(positions, alpha, eps):
    """One FMM3D call: gradient (3,3,N) and packed Hessian (3,6,N) of psi at the particles, self excluded.

    positions.T and alpha.T of C-order (N,3) arrays are Fortran-ordered (3,N), so f2py copies nothing.
    """
    out = fmm3dpy.lfmm3d(eps=eps, sources=positions.T, charges=alpha.T, pg=3, nd=3)
    if out.ier != 0:
        raise RuntimeError(f"lfmm3d returned ier = {out.ier} at eps = {eps}")
    return out.grad, out.hess


def velocity_and_gradient(grad, hess):
    """Turns psi's gradient grad[k,j,n] = d_j psi_k and packed Hessian into u (N,3) and du (N,3,3).

    u_i = eps_ijk d_j psi_k and du_i/dx_l = eps_ijk d_j d_l psi_k.
    """
    n = grad.shape[2]
    u = np.empty((n, 3))
    gradu = np.empty((n, 3, 3))
    for i, terms in enumerate(CURL_TERMS):
        u[:, i] = sum(sign * grad[k, j] for k, j, sign in terms)
        for l in range(3):
            gradu[:, i, l] = sum(sign * hess[k, HESS_INDEX[j][l]] for k, j, sign in terms)
    return u, gradu


def rel_l2(value, reference):
    """Relative L2 (Frobenius over all components) error of value against reference."""
    return float(np.linalg.norm(value - reference) / np.linalg.norm(reference))


def openmp_threads():
    """Threads the OpenMP runtime loaded into this process would use, or 1 when none is loaded."""
    with open("/proc/self/maps") as maps:
        libs = {line.split()[-1] for line in maps if "omp" in line.rsplit("/", 1)[-1]}
    for path in sorted(libs):
        try:
            return int(ctypes.CDLL(path).omp_get_max_threads())
        except (OSError, AttributeError):
            continue
    return 1


def run_case(data, eps, repeat):
    """Runs lfmm3d `repeat` times at one eps; returns the report entry (median times, errors)."""
    idx = data["check_index"]
    t_fmm, t_convert = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        grad, hess = run_lfmm3d(data["positions"], data["alpha"], eps)
        t1 = time.perf_counter()
        u, gradu = velocity_and_gradient(grad, hess)
        t2 = time.perf_counter()
        t_fmm.append(t1 - t0)
        t_convert.append(t2 - t1)
    return {"eps": eps, "t_s": statistics.median(t_fmm), "t_convert_s": statistics.median(t_convert),
            "err_u_rel_l2": rel_l2(u[idx], data["ref_u"]),
            "err_gradu_rel_l2": rel_l2(gradu[idx], data["ref_gradu"])}


def run_all(data, eps_list, repeat):
    """Runs every eps and assembles the full report."""
    return {"n": int(data["positions"].shape[0]), "n_check": int(data["check_index"].shape[0]),
            "threads": openmp_threads(), "omp_num_threads_env": os.environ.get("OMP_NUM_THREADS"),
            "fmm3d_version": fmm3dpy.__version__,
            "runs": [run_case(data, eps, repeat) for eps in eps_list]}


def direct_reference(positions, alpha, targets, pairs_per_block=1 << 21):
    """Numpy direct sum of u and du/dx at positions[targets], singular kernel, coincident points excluded.

    u = (1/4pi) sum a x d / r^3 and du_i/dx_l = (1/4pi) sum [eps_iml a_m / r^3 - 3 (a x d)_i d_l / r^5],
    with d = x - x_p. Targets go in blocks of about pairs_per_block target-source pairs to bound memory.
    """
    levi = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        levi[i, j, k], levi[i, k, j] = 1.0, -1.0
    block = max(1, pairs_per_block // len(positions))
    u = np.empty((len(targets), 3))
    gradu = np.empty((len(targets), 3, 3))
    for start in range(0, len(targets), block):
        x = positions[targets[start:start + block]]
        d = x[:, None, :] - positions[None, :, :]
        r2 = np.einsum("tpc,tpc->tp", d, d)
        r2[r2 == 0.0] = np.inf  # drops coincident pairs: inf ** -1.5 == 0
        inv_r3 = r2 ** -1.5
        inv_r5 = inv_r3 / r2
        a_cross_d = np.cross(alpha[None, :, :], d)
        u[start:start + block] = np.einsum("tp,tpi->ti", inv_r3, a_cross_d)
        gradu[start:start + block] = (np.einsum("iml,tm->til", levi, inv_r3 @ alpha)
                                      - 3.0 * np.einsum("tp,tpi,tpl->til", inv_r5, a_cross_d, d))
    return u / (4.0 * np.pi), gradu / (4.0 * np.pi)


def write_selftest_input(directory, n, seed=12345):
    """Writes a random input (uniform unit cube, normal strengths) with its numpy direct reference."""
    rng = np.random.default_rng(seed)
    positions = rng.random((n, 3))
    alpha = rng.standard_normal((n, 3))
    check_index = np.sort(rng.choice(n, size=min(n, SELFTEST_MAX_CHECK), replace=False)).astype(np.int64)
    ref_u, ref_gradu = direct_reference(positions, alpha, check_index)
    for name, array in (("positions", positions), ("alpha", alpha), ("check_index", check_index),
                        ("ref_u", ref_u), ("ref_gradu", ref_gradu)):
        np.save(os.path.join(directory, name + ".npy"), array)


def check_selftest(report):
    """Fails (exit 1) unless both errors at SELFTEST_EPS are below SELFTEST_TOL."""
    run = next(r for r in report["runs"] if r["eps"] == SELFTEST_EPS)
    errors = {key: run[key] for key in ("err_u_rel_l2", "err_gradu_rel_l2")}
    failed = {key: err for key, err in errors.items() if not err < SELFTEST_TOL}
    if failed:
        sys.exit(f"selftest FAILED at eps = {SELFTEST_EPS}: {failed} (tolerance {SELFTEST_TOL})")
    print(f"selftest passed at eps = {SELFTEST_EPS}: {errors} < {SELFTEST_TOL}", file=sys.stderr)


def write_json_atomic(path, report):
    """Writes the report to path via a temporary file in the same directory and os.replace."""
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".run_fmm3d.", suffix=".json.tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(report, f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def parse_args(argv):
    """Command line: exactly one of --input DIR and --selftest N, plus --eps, --repeat, --out."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--input", metavar="DIR", help="directory with the input .npy files")
    source.add_argument("--selftest", metavar="N", type=int,
                        help="random N-particle input checked against a numpy direct sum (adds eps 1e-9)")
    parser.add_argument("--eps", default="1e-3,1e-6,1e-9", help="comma-separated FMM3D tolerances")
    parser.add_argument("--repeat", type=int, default=1, help="runs per eps; times are medians")
    parser.add_argument("--out", metavar="FILE.json", help="also write the report here (atomically)")
    args = parser.parse_args(argv)
    args.eps = [float(e) for e in args.eps.split(",") if e.strip()]
    if args.repeat < 1 or not args.eps or (args.selftest is not None and args.selftest < 2):
        parser.error("need --repeat >= 1, a non-empty --eps list and --selftest N >= 2")
    return args


def main(argv=None):
    """Entry point: runs the input directory or the self-test and prints (and optionally writes) the report."""
    args = parse_args(argv)
    if args.selftest is None:
        report = run_all(load_input(args.input), args.eps, args.repeat)
    else:
        eps_list = args.eps if SELFTEST_EPS in args.eps else args.eps + [SELFTEST_EPS]
        with tempfile.TemporaryDirectory(prefix="fmm3d_selftest.") as directory:
            write_selftest_input(directory, args.selftest)
            report = run_all(load_input(directory), eps_list, args.repeat)
    if args.out:
        write_json_atomic(args.out, report)
    print(json.dumps(report, indent=2))
    if args.selftest is not None:
        check_selftest(report)


if __name__ == "__main__":
    main()

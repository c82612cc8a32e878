"""Overhead of the Python call over the Rust call, at N = 1e5 (issue: ≤ 5 %).

Two measures, both printed as one JSON object:
  * in-process: the wall time of `Fmm.evaluate` seen from Python against the engine's own
    `stats["t_total_s"]` (timed inside the Rust `evaluate_with_images_into`) for the same call; the
    difference is exactly what the binding adds (argument conversion, GIL release, output copies);
  * separate processes: the median Python wall time against the median `t_total_s` of the Rust
    bench command (fmm/examples/bench.rs) on the same cloud and parameters, in alternating rounds
    (the machine is shared and noisy).

Run: bindings/python/.venv/bin/python bindings/python/bench_overhead.py [--n 100000] [--rounds 3]
"""

import argparse
import json
import pathlib
import statistics
import subprocess
import tempfile
import time

import numpy as np

import vortex_fmm as vf

REPO = pathlib.Path(__file__).resolve().parents[2]


def cargo_example(name, args):
    cmd = ["cargo", "run", "--release", "--quiet", "-p", "vortex-fmm", "--example", name, "--"] + args
    out = subprocess.run(cmd, cwd=REPO, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--dist", default="uniform")
    ap.add_argument("--order", type=int, default=8)
    ap.add_argument("--theta", type=float, default=0.5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--calls", type=int, default=5, help="Python calls (and Rust repeats) per round")
    ap.add_argument("--velocity-only", action="store_true", help="no gradient (default: u and ∇u)")
    a = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "cloud.f64"
        meta = cargo_example("reference_field", ["--n", str(a.n), "--dist", a.dist, "--seed", "1",
                                                 "--order", "2", "--theta", "0.5", "--out", str(path)])
        data = np.fromfile(path, dtype="<f8")
    n = a.n
    x = data[: 3 * n].reshape(n, 3).copy()
    alpha = data[3 * n: 6 * n].reshape(n, 3).copy()
    fmm = vf.Fmm("gaussian", sigma=meta["sigma"], order=a.order, theta=a.theta)
    grad = not a.velocity_only
    fmm.evaluate(x, alpha, gradient=grad)  # warm-up: workspace allocation, page faults

    py_wall, py_inner, rust_total = [], [], []
    for _ in range(a.rounds):
        r = cargo_example("bench", ["--n", str(n), "--dist", a.dist, "--seed", "1", "--kernel", "gaussian",
                                    "--sigma-over-h", "1", "--order", str(a.order), "--theta", str(a.theta),
                                    "--check", "10", "--repeat", str(a.calls), "--json"] + (["--gradient"] if grad else []))
        rust_total.append(r["t_total_s"])
        for _ in range(a.calls):
            t0 = time.perf_counter()
            fmm.evaluate(x, alpha, gradient=grad)
            py_wall.append(time.perf_counter() - t0)
            py_inner.append(fmm.stats["t_total_s"])
    per_call = [(w - i) / i for w, i in zip(py_wall, py_inner)]
    out = {
        "n": n, "dist": a.dist, "order": a.order, "theta": a.theta, "gradient": grad,
        "sigma": meta["sigma"], "threads": "all",
        "python_wall_median_s": statistics.median(py_wall),
        "engine_t_total_median_s": statistics.median(py_inner),
        "binding_overhead_median": statistics.median(per_call),
        "binding_overhead_max": max(per_call),
        "binding_overhead_median_s": statistics.median(w - i for w, i in zip(py_wall, py_inner)),
        "rust_bench_t_total_median_s": statistics.median(rust_total),
        "python_over_rust_bench": statistics.median(py_wall) / statistics.median(rust_total) - 1.0,
        "calls": len(py_wall),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()

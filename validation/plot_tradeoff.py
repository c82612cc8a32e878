#!/usr/bin/env python3
"""Plots the fmm-tradeoff CSV: error (max of u and grad u, relative L2) against time, one panel per N,
fixed settings as dots coloured by distribution, their Pareto front as a line, tolerance-mode runs as
stars. Usage: plot_tradeoff.py CSV PNG (run by the validation case inside validation/.venv)."""
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main():
    src, png = sys.argv[1], sys.argv[2]
    with open(src) as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        eg = float(r["err_gradu"])
        r["err"] = max(float(r["err_u"]), 0.0 if math.isnan(eg) else eg)
        r["t"] = float(r["t_s"])
    ns = sorted({int(r["n"]) for r in rows})
    fig, axes = plt.subplots(1, len(ns), figsize=(5.5 * len(ns), 4.5), squeeze=False)
    colours = {"uniform": "tab:blue", "helix": "tab:orange", "sheet": "tab:green"}
    for ax, n in zip(axes[0], ns):
        mine = [r for r in rows if int(r["n"]) == n]
        fixed = [r for r in mine if r["mode"] == "fixed"]
        for dist, col in colours.items():
            pts = [r for r in fixed if r["dist"] == dist]
            ax.scatter([r["t"] for r in pts], [r["err"] for r in pts], s=8, color=col, alpha=0.5, label=f"fixed, {dist}")
            tol = [r for r in mine if r["mode"] == "tolerance" and r["dist"] == dist]
            ax.scatter([r["t"] for r in tol], [r["err"] for r in tol], marker="*", s=90, color=col,
                       edgecolor="k", label=f"tolerance mode, {dist}" if tol else None)
        front, best = [], math.inf
        for r in sorted(fixed, key=lambda r: r["t"]):
            if r["err"] < best:
                best = r["err"]
                front.append(r)
        ax.step([r["t"] for r in front], [r["err"] for r in front], where="post", color="k", lw=1, label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time, 2 threads (s)")
        ax.set_ylabel("relative L2 error, max(u, ∇u)")
        ax.set_title(f"N = {n:.0e}, Gaussian kernel, all σ/h")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    tmp = png + ".tmp.png"
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, png)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Runs the vortex-fmm bench command (DESIGN §6) for a list of settings and prints a markdown table.

Usage: python3 validation/fmm_core_table.py SETTINGS_FILE [--repeat R]
SETTINGS_FILE has one bench argument list per line (without --json), e.g.
    --n 100000 --dist uniform --kernel gaussian --sigma-over-h 1 --order 4 --theta 0.5 --leaf 32 --gradient --check 1000
Lines starting with # are skipped. The bench binary is built once in release mode.
"""
import json
import subprocess
import sys


def main():
    if len(sys.argv) < 2:
        print(__doc__)
        sys.exit(2)
    repeat = sys.argv[sys.argv.index("--repeat") + 1] if "--repeat" in sys.argv else "3"
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "vortex-fmm", "--example", "bench"], check=True)
    rows = []
    with open(sys.argv[1]) as f:
        settings = [l.split() for l in f if l.strip() and not l.startswith("#")]
    print("| N | dist | strengths | kernel | σ/h | p | θ | leaf | ∇u | t_total (s) | t_build (s) | err u | err ∇u | direct est (s) | speed-up | peak RSS (MB) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for args in settings:
        out = subprocess.run(["target/release/examples/bench", *args, "--repeat", repeat, "--json"],
                             check=True, capture_output=True, text=True).stdout
        d = json.loads(out)
        eg = d["err_gradu_rel_l2"]
        print(f"| {d['n']:.0e} | {d['dist']} | {d['strengths']} | {d['kernel']} | {d['sigma_over_h'] or '-'} | {d['order']} | "
              f"{d['theta']} | {d['leaf_size']} | {'yes' if d['gradient'] else 'no'} | {d['t_total_s']:.3f} | "
              f"{d['t_build_s']:.3f} | {d['err_u_rel_l2']:.2e} | {eg:.2e} | {d['t_direct_est_s']:.1f} | "
              f"{d['speedup_vs_direct']:.0f} | {d['peak_rss_mb']:.0f} |" if eg is not None else
              f"| {d['n']:.0e} | {d['dist']} | {d['strengths']} | {d['kernel']} | {d['sigma_over_h'] or '-'} | {d['order']} | "
              f"{d['theta']} | {d['leaf_size']} | no | {d['t_total_s']:.3f} | {d['t_build_s']:.3f} | "
              f"{d['err_u_rel_l2']:.2e} | - | {d['t_direct_est_s']:.1f} | {d['speedup_vs_direct']:.0f} | "
              f"{d['peak_rss_mb']:.0f} |", flush=True)
        rows.append(d)


if __name__ == "__main__":
    main()

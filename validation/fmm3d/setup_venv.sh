#!/usr/bin/env bash
# Creates validation/.venv (if missing) with fmm3dpy, numpy and matplotlib, for validation/fmm3d/run_fmm3d.py and the plots.
# Idempotent: does nothing when the venv already imports both. Run from anywhere.
set -euo pipefail

repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
venv="$repo_root/validation/.venv"

if [[ ! -x "$venv/bin/python" ]]; then
    python3 -m venv "$venv"
fi
if ! "$venv/bin/python" -c "import fmm3dpy, numpy, matplotlib" >/dev/null 2>&1; then
    "$venv/bin/pip" install --quiet fmm3dpy numpy matplotlib
fi

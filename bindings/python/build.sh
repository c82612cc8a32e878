#!/usr/bin/env bash
# Builds the Python package vortex_fmm into bindings/python/.venv: creates the venv (if missing),
# installs maturin, numpy and pytest from the package registry, builds the wheel with maturin
# (release, the workspace's compiler flags) and installs it. Idempotent; run from anywhere.
# Afterwards: bindings/python/.venv/bin/python -m pytest bindings/python/tests
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venv"
if [[ ! -x "$venv/bin/python" ]]; then
    python3 -m venv "$venv"
fi
if ! "$venv/bin/python" -c "import maturin, numpy, pytest" >/dev/null 2>&1; then
    "$venv/bin/pip" install --quiet "maturin>=1.5,<2" "numpy>=1.21" pytest
fi
wheels="$here/../../target/wheels"
rm -f "$wheels"/vortex_fmm-*.whl
"$venv/bin/maturin" build --release --quiet --manifest-path "$here/Cargo.toml" --interpreter "$venv/bin/python" --out "$wheels"
"$venv/bin/pip" install --quiet --force-reinstall --no-deps "$wheels"/vortex_fmm-*.whl
"$venv/bin/python" -c "import vortex_fmm; print('vortex_fmm', vortex_fmm.__version__, 'installed in', '$venv')"

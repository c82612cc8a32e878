#!/usr/bin/env bash
# Builds the C interface (cargo, release) and compiles and runs, against the shared library:
# the C test program (tests/test_vortex_fmm.c), the C, C++ and Fortran ring examples, and a C
# program linked statically. Needs cc, c++ and gfortran (Debian: gcc g++ gfortran); Julia is not
# in this machine's registries, so examples/ring.jl is not run here. Run from anywhere.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
lib="$root/target/release"
build="$here/build"
mkdir -p "$build"
cargo build --release --quiet -p vortex-fmm-c --manifest-path "$root/Cargo.toml" 2>&1 | grep -v -E "prefer-256-bit|^\s*(=|\|)|^$|^warning: .vortex-fmm" || true
test -f "$lib/libvortex_fmm_c.so"

flags=(-O2 -Wall -Wextra -I "$here/include")
link=(-L "$lib" -lvortex_fmm_c -Wl,-rpath,"$lib" -lm)
cc -std=c11 -D_DEFAULT_SOURCE "${flags[@]}" -Werror "$here/tests/test_vortex_fmm.c" -o "$build/test_vortex_fmm" "${link[@]}"
"$build/test_vortex_fmm"
# The same test against the static library (what a Fortran or C++ code may prefer to link).
cc -std=c11 -D_DEFAULT_SOURCE "${flags[@]}" "$here/tests/test_vortex_fmm.c" -o "$build/test_vortex_fmm_static" \
    "$lib/libvortex_fmm_c.a" -lpthread -ldl -lm
"$build/test_vortex_fmm_static" > /dev/null
cc -std=c11 -D_DEFAULT_SOURCE "${flags[@]}" -Werror "$here/examples/ring.c" -o "$build/ring_c" "${link[@]}"
"$build/ring_c"
c++ -std=c++17 "${flags[@]}" -Werror "$here/examples/ring.cpp" -o "$build/ring_cpp" "${link[@]}"
"$build/ring_cpp"
gfortran -O2 -J "$build" "$here/include/vortex_fmm.f90" "$here/examples/ring.f90" -o "$build/ring_f90" "${link[@]}"
"$build/ring_f90"
echo "C interface: test program, static link, C, C++ and Fortran examples passed"

// A vortex ring's self-induced velocity from C++ through the C interface: FMM against the direct
// sum, and the ring's mean axial speed. Build: see bindings/c/run_tests.sh.
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

#include "vortex_fmm.h"

// Throws the library's message when a call fails.
static void check(int32_t status) {
    if (status != VFMM_OK) throw std::runtime_error(std::string(vfmm_status_name(status)) + ": " + vfmm_last_error());
}

int main() {
    const std::size_t n = 20000;       // particles on a ring of radius R = 1, circulation 1
    const double sigma = 2 * M_PI / n * 4;  // core size: 4 spacings
    std::vector<double> x(3 * n), alpha(3 * n), u(3 * n), u_direct(3 * n);
    for (std::size_t p = 0; p < n; ++p) {
        double phi = 2 * M_PI * (p + 0.5) / n, ds = 2 * M_PI / n;
        x[3 * p] = std::cos(phi), x[3 * p + 1] = std::sin(phi), x[3 * p + 2] = 0;
        alpha[3 * p] = -std::sin(phi) * ds, alpha[3 * p + 1] = std::cos(phi) * ds, alpha[3 * p + 2] = 0;
    }
    vfmm_options options = vfmm_default_options();
    options.tol = 1e-6;  // let the engine choose order, theta and leaf size
    vfmm_fmm* fmm = nullptr;
    check(vfmm_create(VFMM_KERNEL_GAUSSIAN, sigma, &options, &fmm));
    check(vfmm_evaluate(fmm, n, x.data(), alpha.data(), nullptr, nullptr, n, nullptr, nullptr, u.data(), nullptr));
    vfmm_stats stats;
    check(vfmm_last_stats(fmm, &stats));
    check(vfmm_direct(VFMM_KERNEL_GAUSSIAN, sigma, 0, n, x.data(), alpha.data(), nullptr, nullptr, n, nullptr,
                      nullptr, u_direct.data(), nullptr));
    double err = 0, norm = 0, uz = 0;
    for (std::size_t i = 0; i < 3 * n; ++i) err += std::pow(u[i] - u_direct[i], 2), norm += std::pow(u_direct[i], 2);
    for (std::size_t p = 0; p < n; ++p) uz += u[3 * p + 2] / n;
    std::printf("C++: n = %zu, FMM (p = %d, theta = %.2f) %.3f s, relative L2 error vs direct %.2e (estimate %.2e)\n",
                n, stats.order, stats.theta, stats.t_total_s, std::sqrt(err / norm), stats.est_err_u);
    // The mean axial velocity on the core's centre line (not the ring's translation speed, which is
    // the vorticity-weighted mean over the core).
    std::printf("C++: mean axial velocity on the centre line %.5f\n", uz);
    vfmm_free(fmm);
    return std::sqrt(err / norm) <= 1e-6 ? 0 : 1;
}

/* A vortex ring's self-induced velocity from C: FMM against the direct sum.
 * cc -O2 -I bindings/c/include ring.c -L target/release -lvortex_fmm_c -Wl,-rpath,target/release -lm */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "vortex_fmm.h"

#define CHECK(call)                                                                             \
    do {                                                                                        \
        int32_t status_ = (call);                                                               \
        if (status_ != VFMM_OK) {                                                               \
            fprintf(stderr, "%s: %s\n", vfmm_status_name(status_), vfmm_last_error());          \
            return 2;                                                                           \
        }                                                                                       \
    } while (0)

int main(void) {
    const size_t n = 20000; /* particles on a ring of radius R = 1, circulation 1 */
    const double ds = 2 * M_PI / n, sigma = 4 * ds;
    double *x = malloc(3 * n * sizeof *x), *alpha = malloc(3 * n * sizeof *alpha);
    double *u = malloc(3 * n * sizeof *u), *grad = malloc(9 * n * sizeof *grad);
    double *u_direct = malloc(3 * n * sizeof *u_direct);
    for (size_t p = 0; p < n; p++) {
        double phi = 2 * M_PI * (p + 0.5) / n;
        x[3 * p] = cos(phi), x[3 * p + 1] = sin(phi), x[3 * p + 2] = 0;
        alpha[3 * p] = -sin(phi) * ds, alpha[3 * p + 1] = cos(phi) * ds, alpha[3 * p + 2] = 0;
    }
    vfmm_options options = vfmm_default_options();
    options.order = 14; /* fixed order and opening angle (or options.tol = 1e-6) */
    options.theta = 0.4;
    vfmm_fmm *fmm = NULL;
    CHECK(vfmm_create(VFMM_KERNEL_GAUSSIAN, sigma, &options, &fmm));
    /* velocity u[3p + i] and gradient grad[9p + 3i + j] = du_i/dx_j at the particles */
    CHECK(vfmm_evaluate(fmm, n, x, alpha, NULL, NULL, n, NULL, NULL, u, grad));
    vfmm_stats stats;
    CHECK(vfmm_last_stats(fmm, &stats));
    CHECK(vfmm_direct(VFMM_KERNEL_GAUSSIAN, sigma, 0, n, x, alpha, NULL, NULL, n, NULL, NULL, u_direct, NULL));
    double err = 0, norm = 0, uz = 0;
    for (size_t i = 0; i < 3 * n; i++) err += pow(u[i] - u_direct[i], 2), norm += pow(u_direct[i], 2);
    for (size_t p = 0; p < n; p++) uz += u[3 * p + 2] / n;
    printf("C: n = %zu, FMM p = 14 theta = 0.4: %.3f s, relative L2 error vs direct %.2e\n", n, stats.t_total_s,
           sqrt(err / norm));
    printf("C: mean axial velocity on the centre line %.5f\n", uz);
    vfmm_free(fmm);
    free(x), free(alpha), free(u), free(grad), free(u_direct);
    return sqrt(err / norm) <= 1e-6 ? 0 : 1;
}

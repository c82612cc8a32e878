/*
 * Test of the C interface: the FMM and vfmm_direct against a direct Gaussian-kernel loop written
 * here (velocity and gradient), images, tolerance mode, and every documented error code with its
 * message. Exit status 0 when every check passes. Built and run by bindings/c/run_tests.sh.
 */
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "vortex_fmm.h"

static int failures = 0;

#define CHECK(cond, ...)                                      \
    do {                                                      \
        if (!(cond)) {                                        \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__); \
            fprintf(stderr, __VA_ARGS__);                     \
            fprintf(stderr, "\n");                            \
            failures++;                                       \
        }                                                     \
    } while (0)

/* A deterministic pseudo-random number in [0, 1) (64-bit LCG, top 53 bits). */
static double rnd(unsigned long long *s) {
    *s = *s * 6364136223846793005ULL + 1442695040888963407ULL;
    return (double)(*s >> 11) / 9007199254740992.0;
}

/* The Gaussian kernel's D1 = G'/r and D2 = (1/r) dD1/dr, G = erf(r/(sqrt2 sigma))/(4 pi r):
 * with rho = r/sigma and f = sqrt(2/pi) rho e^{-rho^2/2} - erf(rho/sqrt2), D1 = f/(4 pi r^3),
 * f' = -sqrt(2/pi) rho^2/sigma e^{-rho^2/2}, D2 = (f' r - 3 f)/(4 pi r^5); at r = 0 the limit
 * D1(0) = -sqrt(2/pi)/(12 pi sigma^3) (the self term of the gradient), D2 r = 0. */
static void gaussian_d(double r, double sigma, double *d1, double *d2) {
    const double c = sqrt(2.0 / M_PI), inv4pi = 1.0 / (4.0 * M_PI);
    if (r == 0.0) {
        *d1 = -c / (12.0 * M_PI * sigma * sigma * sigma);
        *d2 = 0.0;
        return;
    }
    double rho = r / sigma, e = exp(-0.5 * rho * rho);
    double f = c * rho * e - erf(rho / sqrt(2.0));
    double fp = -c * rho * rho / sigma * e;
    *d1 = inv4pi * f / (r * r * r);
    *d2 = inv4pi * (fp * r - 3.0 * f) / (r * r * r * r * r);
}

/* u_i = D1 (r x a)_i, du_i/dx_j = D2 r_j (r x a)_i + D1 eps_ijl a_l, r = target - particle;
 * particle p has core cores[p], or sigma when cores is NULL. */
static void direct_loop_cores(size_t n, const double *x, const double *a, const double *cores, double sigma,
                              size_t m, const double *t, double *u, double *g) {
    for (size_t k = 0; k < m; k++) {
        double uk[3] = {0, 0, 0}, gk[9] = {0};
        for (size_t p = 0; p < n; p++) {
            double r[3] = {t[3 * k] - x[3 * p], t[3 * k + 1] - x[3 * p + 1], t[3 * k + 2] - x[3 * p + 2]};
            double rn = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]), d1, d2;
            gaussian_d(rn, cores ? cores[p] : sigma, &d1, &d2);
            const double *al = a + 3 * p;
            double rxa[3] = {r[1] * al[2] - r[2] * al[1], r[2] * al[0] - r[0] * al[2], r[0] * al[1] - r[1] * al[0]};
            /* e[3i + j] = eps_ijl a_l */
            double e[9] = {0, al[2], -al[1], -al[2], 0, al[0], al[1], -al[0], 0};
            for (int i = 0; i < 3; i++) {
                uk[i] += d1 * rxa[i];
                for (int j = 0; j < 3; j++) gk[3 * i + j] += d2 * r[j] * rxa[i] + d1 * e[3 * i + j];
            }
        }
        memcpy(u + 3 * k, uk, sizeof uk);
        memcpy(g + 9 * k, gk, sizeof gk);
    }
}

static void direct_loop(size_t n, const double *x, const double *a, double sigma, size_t m,
                        const double *t, double *u, double *g) {
    direct_loop_cores(n, x, a, NULL, sigma, m, t, u, g);
}

static double rel_l2(size_t len, const double *a, const double *b) {
    double num = 0, den = 0;
    for (size_t i = 0; i < len; i++) {
        num += (a[i] - b[i]) * (a[i] - b[i]);
        den += b[i] * b[i];
    }
    return sqrt(num / den);
}

/* A thin vortex ring (R = 1) of n particles with a random spread in its core, Gamma = 1. */
static void ring(size_t n, double *x, double *a, unsigned long long seed) {
    for (size_t p = 0; p < n; p++) {
        double phi = 2.0 * M_PI * (p + 0.5) / n;
        double dr = 0.05 * (rnd(&seed) - 0.5), dz = 0.05 * (rnd(&seed) - 0.5);
        x[3 * p] = (1.0 + dr) * cos(phi);
        x[3 * p + 1] = (1.0 + dr) * sin(phi);
        x[3 * p + 2] = dz;
        double ds = 2.0 * M_PI / n;
        a[3 * p] = -sin(phi) * ds;
        a[3 * p + 1] = cos(phi) * ds;
        a[3 * p + 2] = 0.0;
    }
}

static void test_fmm_against_c_loop(void) {
    const size_t n = 3000;
    const double sigma = 0.02;
    double *x = malloc(3 * n * sizeof *x), *a = malloc(3 * n * sizeof *a);
    double *u = malloc(3 * n * sizeof *u), *g = malloc(9 * n * sizeof *g);
    double *ur = malloc(3 * n * sizeof *u), *gr = malloc(9 * n * sizeof *g);
    double *ud = malloc(3 * n * sizeof *u), *gd = malloc(9 * n * sizeof *g);
    ring(n, x, a, 1);
    direct_loop(n, x, a, sigma, n, x, ur, gr);

    /* vfmm_direct is the same sum in another order with a vectorised erf: round-off, 1e-11. */
    int st = vfmm_direct(VFMM_KERNEL_GAUSSIAN, sigma, 0, n, x, a, NULL, NULL, n, NULL, NULL, ud, gd);
    CHECK(st == VFMM_OK, "vfmm_direct: %s", vfmm_last_error());
    CHECK(rel_l2(3 * n, ud, ur) < 1e-11, "direct u: %g", rel_l2(3 * n, ud, ur));
    CHECK(rel_l2(9 * n, gd, gr) < 1e-11, "direct grad u: %g", rel_l2(9 * n, gd, gr));

    /* p = 12, theta = 0.4: measured errors about 1e-9 (u) and 1e-8 (grad u) on this ring; 1e-6
     * has a wide margin and fails any wrong layout or sign (errors of order one). */
    vfmm_options o = vfmm_default_options();
    o.order = 12;
    o.theta = 0.4;
    vfmm_fmm *fmm = NULL;
    st = vfmm_create(VFMM_KERNEL_GAUSSIAN, sigma, &o, &fmm);
    CHECK(st == VFMM_OK && fmm != NULL, "create: %s", vfmm_last_error());
    st = vfmm_evaluate(fmm, n, x, a, NULL, NULL, n, NULL, NULL, u, g);
    CHECK(st == VFMM_OK, "evaluate: %s", vfmm_last_error());
    double eu = rel_l2(3 * n, u, ur), eg = rel_l2(9 * n, g, gr);
    printf("FMM p=12 theta=0.4 vs C loop, n=%zu: err u %.2e, err grad u %.2e\n", n, eu, eg);
    CHECK(eu < 1e-6 && eg < 1e-6, "fmm errors %g %g", eu, eg);
    vfmm_stats s;
    CHECK(vfmm_last_stats(fmm, &s) == VFMM_OK && s.order == 12 && s.n_m2l > 0 && s.est_met == -1,
          "stats order %d m2l %llu", s.order, (unsigned long long)s.n_m2l);

    /* The singular switch relaxed to 1e-7 per pair (6.8 sigma instead of 8): it moves the field by
     * less than 1e-7 relative (each pair's contribution changes by at most that), so the 1e-6 bound
     * above still holds; the stats report the switch used. */
    vfmm_options orelax = o;
    orelax.singular_tol = 1e-7;
    vfmm_fmm *frelax = NULL;
    CHECK(vfmm_create(VFMM_KERNEL_GAUSSIAN, sigma, &orelax, &frelax) == VFMM_OK, "create relaxed: %s", vfmm_last_error());
    CHECK(vfmm_evaluate(frelax, n, x, a, NULL, NULL, n, NULL, NULL, u, g) == VFMM_OK, "evaluate relaxed");
    CHECK(rel_l2(3 * n, u, ur) < 1e-6 && rel_l2(9 * n, g, gr) < 1e-6, "relaxed switch errors %g %g",
          rel_l2(3 * n, u, ur), rel_l2(9 * n, g, gr));
    CHECK(vfmm_last_stats(frelax, &s) == VFMM_OK && s.singular_tol == 1e-7, "relaxed stats %g", s.singular_tol);
    vfmm_free(frelax);
    CHECK(vfmm_last_stats(fmm, &s) == VFMM_OK && s.singular_tol == 0.0, "default switch stats %g", s.singular_tol);
    st = vfmm_evaluate(fmm, n, x, a, NULL, NULL, n, NULL, NULL, u, g);
    CHECK(st == VFMM_OK, "evaluate again: %s", vfmm_last_error());

    /* Velocity only: the velocity of the gradient call to round-off (with the gradient the Gaussian
     * pair loop picks its form per chunk of sources, so the bits may differ; 1e-14 is a few ulps). */
    double *u2 = malloc(3 * n * sizeof *u2);
    st = vfmm_evaluate(fmm, n, x, a, NULL, NULL, n, NULL, NULL, u2, NULL);
    CHECK(st == VFMM_OK, "evaluate u only: %s", vfmm_last_error());
    CHECK(rel_l2(3 * n, u2, u) < 1e-14, "velocity-only differs: %g", rel_l2(3 * n, u2, u));

    /* Explicit targets: a few points off the ring, against the loop. */
    double t[6] = {0.0, 0.0, 0.0, 1.2, 0.1, 0.3}, ut[6], gt[18], utr[6], gtr[18];
    direct_loop(n, x, a, sigma, 2, t, utr, gtr);
    st = vfmm_evaluate(fmm, n, x, a, NULL, NULL, 2, t, NULL, ut, gt);
    CHECK(st == VFMM_OK && rel_l2(6, ut, utr) < 1e-6 && rel_l2(18, gt, gtr) < 1e-6, "targets: %g %g",
          rel_l2(6, ut, utr), rel_l2(18, gt, gtr));
    /* At the ring's centre u_z = Gamma/(2R) = 0.5 for a thin ring; the random 5 % spread of the
     * core makes it 0.5001 with an in-plane part of about 1e-4, so 0.01 and 1e-3. */
    CHECK(fabs(ut[2] - 0.5) < 0.01 && fabs(ut[0]) < 1e-3 && fabs(ut[1]) < 1e-3, "centre velocity %g %g %g", ut[0], ut[1], ut[2]);

    /* Tolerance mode meets its tolerance (measured, against the loop). */
    vfmm_options ot = vfmm_default_options();
    ot.tol = 1e-6;
    vfmm_fmm *ft = NULL;
    CHECK(vfmm_create(VFMM_KERNEL_GAUSSIAN, sigma, &ot, &ft) == VFMM_OK, "create tol: %s", vfmm_last_error());
    CHECK(vfmm_evaluate(ft, n, x, a, NULL, NULL, n, NULL, NULL, u, g) == VFMM_OK, "evaluate tol");
    CHECK(vfmm_last_stats(ft, &s) == VFMM_OK && s.est_met == 1 && s.est_err_u <= 1e-6 && s.est_err_gradu <= 1e-6,
          "tol stats met %d %g %g", s.est_met, s.est_err_u, s.est_err_gradu);
    eu = rel_l2(3 * n, u, ur);
    eg = rel_l2(9 * n, g, gr);
    printf("tolerance 1e-6: chose p=%d theta=%.2f leaf=%d, err u %.2e, err grad u %.2e\n", s.order, s.theta,
           s.leaf_size, eu, eg);
    CHECK(eu <= 1e-6 && eg <= 1e-6, "tolerance errors %g %g", eu, eg);
    /* Tolerance mode gives the singular switch a tenth of its tolerance. */
    CHECK(fabs(s.singular_tol - 1e-7) <= 1e-22, "tolerance mode's singular_tol %g", s.singular_tol);
    vfmm_free(ft);
    vfmm_free(fmm);
    free(x), free(a), free(u), free(g), free(ur), free(gr), free(ud), free(gd), free(u2);
}

static void test_core_sizes(void) {
    /* Per-particle cores between sigma/3 and 3 sigma on the ring: vfmm_direct_cores against the C
     * loop with each particle's own core (round-off, 1e-11 as above), the FMM at p = 12,
     * theta = 0.4 against it to 1e-6 (its singular far field converges at least as fast as the
     * uniform core's), and the errors of bad cores. */
    const size_t n = 2000;
    const double sigma = 0.02;
    unsigned long long seed = 7;
    double *x = malloc(3 * n * sizeof *x), *a = malloc(3 * n * sizeof *a), *c = malloc(n * sizeof *c);
    double *u = malloc(3 * n * sizeof *u), *g = malloc(9 * n * sizeof *g);
    double *ur = malloc(3 * n * sizeof *u), *gr = malloc(9 * n * sizeof *g);
    ring(n, x, a, 3);
    for (size_t p = 0; p < n; p++) c[p] = sigma * exp(log(3.0) * (2.0 * rnd(&seed) - 1.0));
    direct_loop_cores(n, x, a, c, sigma, n, x, ur, gr);
    int st = vfmm_direct_cores(VFMM_KERNEL_GAUSSIAN, sigma, 0, n, x, a, NULL, NULL, c, n, NULL, NULL, u, g);
    CHECK(st == VFMM_OK, "vfmm_direct_cores: %s", vfmm_last_error());
    CHECK(rel_l2(3 * n, u, ur) < 1e-11 && rel_l2(9 * n, g, gr) < 1e-11, "direct cores: %g %g",
          rel_l2(3 * n, u, ur), rel_l2(9 * n, g, gr));
    vfmm_options o = vfmm_default_options();
    o.order = 12;
    o.theta = 0.4;
    vfmm_fmm *fmm = NULL;
    CHECK(vfmm_create(VFMM_KERNEL_GAUSSIAN, sigma, &o, &fmm) == VFMM_OK, "create: %s", vfmm_last_error());
    st = vfmm_evaluate_cores(fmm, n, x, a, NULL, NULL, c, n, NULL, NULL, u, g);
    CHECK(st == VFMM_OK, "evaluate_cores: %s", vfmm_last_error());
    double eu = rel_l2(3 * n, u, ur), eg = rel_l2(9 * n, g, gr);
    printf("FMM with per-particle cores, p=12 theta=0.4 vs C loop, n=%zu: err u %.2e, err grad u %.2e\n", n, eu, eg);
    CHECK(eu < 1e-6 && eg < 1e-6, "fmm cores errors %g %g", eu, eg);
    c[5] = -1.0;
    st = vfmm_evaluate_cores(fmm, n, x, a, NULL, NULL, c, n, NULL, NULL, u, g);
    CHECK(st == VFMM_ERR_INVALID_CORE_SIZE && strstr(vfmm_last_error(), "index 5") != NULL, "bad core: %d %s", st,
          vfmm_last_error());
    c[5] = sigma;
    st = vfmm_direct_cores(VFMM_KERNEL_SINGULAR, 0.0, 0, n, x, a, NULL, NULL, c, n, NULL, NULL, u, g);
    CHECK(st == VFMM_ERR_INVALID_CORE_SIZE && strstr(vfmm_last_error(), "per-particle core sizes") != NULL,
          "singular with cores: %d %s", st, vfmm_last_error());
    vfmm_free(fmm);
    free(x), free(a), free(c), free(u), free(g), free(ur), free(gr);
}

static void test_images(void) {
    /* A 1/5 sector of a five-blade-like arrangement: the direct sum with rot:5 images against the
     * loop over replicated particles (round-off), and the FMM at p = 14, theta = 0.4 (measured
     * about 2e-8 / 5e-8) against it, to 1e-6. */
    const size_t n = 400;
    double x[3 * 400], a[3 * 400], xs[5 * 3 * 400], as[5 * 3 * 400];
    unsigned long long seed = 11;
    for (size_t p = 0; p < n; p++) {
        double r = 0.3 + 0.7 * rnd(&seed), phi = 0.4 * rnd(&seed), z = 0.2 * rnd(&seed);
        x[3 * p] = r * cos(phi), x[3 * p + 1] = r * sin(phi), x[3 * p + 2] = z;
        for (int k = 0; k < 3; k++) a[3 * p + k] = 1e-3 * (rnd(&seed) - 0.5);
    }
    for (int c = 0; c < 5; c++) {
        double ang = 2.0 * M_PI * c / 5, co = cos(ang), si = sin(ang);
        for (size_t p = 0; p < n; p++) {
            double *xo = xs + 3 * (c * n + p), *ao = as + 3 * (c * n + p);
            xo[0] = co * x[3 * p] - si * x[3 * p + 1], xo[1] = si * x[3 * p] + co * x[3 * p + 1], xo[2] = x[3 * p + 2];
            ao[0] = co * a[3 * p] - si * a[3 * p + 1], ao[1] = si * a[3 * p] + co * a[3 * p + 1], ao[2] = a[3 * p + 2];
        }
    }
    const double axis[3] = {0, 0, 1}, origin[3] = {0, 0, 0};
    vfmm_images *im = NULL;
    CHECK(vfmm_images_rotational(5, axis, origin, &im) == VFMM_OK && vfmm_images_len(im) == 5, "images");
    static double ur[3 * 400], gr[9 * 400], u[3 * 400], g[9 * 400], ud[3 * 400], gd[9 * 400];
    direct_loop(5 * n, xs, as, 0.03, n, x, ur, gr);
    CHECK(vfmm_direct(VFMM_KERNEL_GAUSSIAN, 0.03, 1, n, x, a, NULL, NULL, n, NULL, im, ud, gd) == VFMM_OK, "direct images");
    CHECK(rel_l2(3 * n, ud, ur) < 1e-11 && rel_l2(9 * n, gd, gr) < 1e-11, "direct images %g %g", rel_l2(3 * n, ud, ur),
          rel_l2(9 * n, gd, gr));
    vfmm_options o = vfmm_default_options();
    o.order = 14, o.theta = 0.4, o.threads = 2;
    vfmm_fmm *fmm = NULL;
    CHECK(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.03, &o, &fmm) == VFMM_OK, "create");
    CHECK(vfmm_evaluate(fmm, n, x, a, NULL, NULL, n, NULL, im, u, g) == VFMM_OK, "evaluate images: %s", vfmm_last_error());
    printf("rot:5 images, n=%zu: err u %.2e, err grad u %.2e\n", n, rel_l2(3 * n, u, ur), rel_l2(9 * n, g, gr));
    CHECK(rel_l2(3 * n, u, ur) < 1e-6 && rel_l2(9 * n, g, gr) < 1e-6, "fmm images");
    /* mirror + rotation combined: 10 copies. */
    const double nz[3] = {0, 0, 1};
    vfmm_images *mir = NULL, *both = NULL;
    CHECK(vfmm_images_mirror(nz, origin, &mir) == VFMM_OK, "mirror");
    CHECK(vfmm_images_combine(im, mir, &both) == VFMM_OK && vfmm_images_len(both) == 10, "combine");
    const double lv[3] = {5, 0, 0};
    const int32_t lc[1] = {2};
    vfmm_images *lat = NULL;
    CHECK(vfmm_images_lattice(1, lv, lc, &lat) == VFMM_OK && vfmm_images_len(lat) == 5, "lattice");
    vfmm_images_free(lat);
    vfmm_images_free(both);
    vfmm_images_free(mir);
    vfmm_images_free(im);
    vfmm_free(fmm);
}

/* Each error: its documented code, a message naming the problem, and untouched outputs. */
static void expect(int got, int code, const char *needle, const char *what) {
    CHECK(got == code, "%s: status %s, expected %s", what, vfmm_status_name(got), vfmm_status_name(code));
    CHECK(strstr(vfmm_last_error(), needle) != NULL, "%s: message \"%s\" lacks \"%s\"", what, vfmm_last_error(), needle);
}

static void test_errors(void) {
    double x[6] = {0, 0, 0, 1, 0, 0}, a[6] = {0, 0, 1, 0, 0, 1}, u[6] = {42, 42, 42, 42, 42, 42};
    vfmm_fmm *fmm = NULL;
    expect(vfmm_create(VFMM_KERNEL_GAUSSIAN, -1.0, NULL, &fmm), VFMM_ERR_INVALID_CORE_SIZE,
           "invalid core size -1", "negative sigma");
    CHECK(fmm == NULL, "handle written on error");
    expect(vfmm_create(VFMM_KERNEL_ROSENHEAD_MOORE, NAN, NULL, &fmm), VFMM_ERR_INVALID_CORE_SIZE, "core size",
           "NaN delta");
    expect(vfmm_create(9, 1.0, NULL, &fmm), VFMM_ERR_UNKNOWN_KERNEL, "unknown kernel code 9", "kernel 9");
    vfmm_options o = vfmm_default_options();
    o.order = 99;
    expect(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, &o, &fmm), VFMM_ERR_INVALID_PARAMS, "expansion order 99", "order");
    o = vfmm_default_options();
    o.theta = 1.5;
    expect(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, &o, &fmm), VFMM_ERR_INVALID_PARAMS, "theta", "theta");
    o = vfmm_default_options();
    o.tol = 2.0;
    expect(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, &o, &fmm), VFMM_ERR_INVALID_PARAMS, "tolerance", "tol");
    o = vfmm_default_options();
    o.singular_tol = 1.5;
    expect(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, &o, &fmm), VFMM_ERR_INVALID_PARAMS, "singular_tol = 1.5",
           "singular_tol");
    o = vfmm_default_options();
    o.tol = 1e-6;
    o.singular_tol = 1e-7;
    expect(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, &o, &fmm), VFMM_ERR_INVALID_PARAMS, "leave singular_tol at 0",
           "singular_tol with tol");
    o = vfmm_default_options();
    o.threads = -1;
    expect(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, &o, &fmm), VFMM_ERR_INVALID_PARAMS, "threads", "threads");
    o.threads = 1000000; /* was started: a million threads */
    expect(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, &o, &fmm), VFMM_ERR_INVALID_PARAMS,
           "threads = 1000000 exceeds the maximum 4096", "threads 1e6");
    expect(vfmm_direct(VFMM_KERNEL_GAUSSIAN, 0.1, VFMM_MAX_THREADS + 1, 2, x, a, NULL, NULL, 2, NULL, NULL, u, NULL),
           VFMM_ERR_INVALID_PARAMS, "exceeds the maximum", "direct threads 4097");
    expect(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, NULL, NULL), VFMM_ERR_NULL_POINTER, "out is NULL", "out NULL");

    CHECK(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, NULL, &fmm) == VFMM_OK, "create");
    CHECK(strcmp(vfmm_last_error(), "") == 0, "message not cleared after success");
    double bad[6] = {0, 0, 0, 1, NAN, 0};
    expect(vfmm_evaluate(fmm, 2, bad, a, NULL, NULL, 2, NULL, NULL, u, NULL), VFMM_ERR_NON_FINITE,
           "non-finite source position at index 1", "NaN position");
    CHECK(u[0] == 42 && u[5] == 42, "output written on error");
    double bada[6] = {0, 0, 1, INFINITY, 0, 1};
    expect(vfmm_evaluate(fmm, 2, x, bada, NULL, NULL, 2, NULL, NULL, u, NULL), VFMM_ERR_NON_FINITE,
           "non-finite vortex strength at index 1", "inf strength");
    double badt[3] = {0, NAN, 0};
    expect(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 1, badt, NULL, u, NULL), VFMM_ERR_NON_FINITE,
           "non-finite target position at index 0", "NaN target");
    expect(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 3, NULL, NULL, u, NULL), VFMM_ERR_LENGTH_MISMATCH, "m = 3",
           "m != n");
    expect(vfmm_evaluate(fmm, 2, NULL, a, NULL, NULL, 2, NULL, NULL, u, NULL), VFMM_ERR_NULL_POINTER,
           "positions is NULL", "positions NULL");
    expect(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 2, NULL, NULL, NULL, NULL), VFMM_ERR_NULL_POINTER,
           "velocity is NULL", "velocity NULL");
    expect(vfmm_evaluate(NULL, 2, x, a, NULL, NULL, 2, NULL, NULL, u, NULL), VFMM_ERR_NULL_POINTER, "fmm is NULL",
           "handle NULL");
    CHECK(u[0] == 42 && u[5] == 42, "output written on error");
    vfmm_stats s;
    expect(vfmm_last_stats(fmm, &s), VFMM_ERR_INVALID_PARAMS, "no evaluation yet", "stats before evaluate");

    /* The handle still works after errors, and n = 0 is a valid empty problem. */
    CHECK(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 2, NULL, NULL, u, NULL) == VFMM_OK, "after errors");
    CHECK(u[1] != 42, "no output after success");
    CHECK(vfmm_evaluate(fmm, 0, NULL, NULL, NULL, NULL, 0, NULL, NULL, NULL, NULL) == VFMM_OK, "empty: %s",
          vfmm_last_error());

    const double zero[3] = {0, 0, 0}, z1[3] = {0, 0, 1};
    vfmm_images *im = NULL;
    expect(vfmm_images_rotational(0, z1, zero, &im), VFMM_ERR_INVALID_IMAGES, "invalid images", "Z = 0");
    expect(vfmm_images_rotational(3, zero, zero, &im), VFMM_ERR_INVALID_IMAGES, "invalid images", "zero axis");
    expect(vfmm_images_mirror(zero, zero, &im), VFMM_ERR_INVALID_IMAGES, "invalid images", "zero normal");
    const int32_t neg[1] = {-1};
    expect(vfmm_images_lattice(1, z1, neg, &im), VFMM_ERR_INVALID_IMAGES, "negative", "negative count");
    expect(vfmm_images_rotational(3, NULL, zero, &im), VFMM_ERR_NULL_POINTER, "axis is NULL", "axis NULL");
    CHECK(im == NULL, "image handle written on error");
    CHECK(strcmp(vfmm_status_name(VFMM_ERR_NON_FINITE), "VFMM_ERR_NON_FINITE") == 0, "status name");
    CHECK(strcmp(vfmm_version(), "0.1.0") == 0, "version %s", vfmm_version());
    vfmm_free(fmm);
    vfmm_free(NULL);
    vfmm_images_free(NULL);
}

/* Finite inputs beyond +-1e150 and image sets beyond 1e6 copies are bad input, not library bugs:
 * their own codes, not VFMM_ERR_INTERNAL (combine used to panic). */
static void test_out_of_range_and_too_many_images(void) {
    double x[6] = {0, 0, 0, 1, 0, 0}, a[6] = {0, 0, 1, 0, 0, 1}, u[6] = {42, 42, 42, 42, 42, 42};
    vfmm_fmm *fmm = NULL;
    CHECK(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, NULL, &fmm) == VFMM_OK, "create");
    double far[6] = {0, 0, 0, 1e200, 0, 0};
    expect(vfmm_evaluate(fmm, 2, far, a, NULL, NULL, 2, NULL, NULL, u, NULL), VFMM_ERR_OUT_OF_RANGE,
           "source position at index 1 has a component 1e200, beyond", "coordinate 1e200");
    double huge[6] = {0, 0, 1e200, 0, 0, 1};
    expect(vfmm_direct(VFMM_KERNEL_GAUSSIAN, 0.1, 1, 2, x, huge, NULL, NULL, 2, NULL, NULL, u, NULL),
           VFMM_ERR_OUT_OF_RANGE, "vortex strength at index 0", "strength 1e200");
    CHECK(u[0] == 42 && u[5] == 42, "output written on error");
    const double zero[3] = {0, 0, 0}, z1[3] = {0, 0, 1}, far_origin[3] = {1e300, 0, 0};
    vfmm_images *r1 = NULL, *r2 = NULL, *im = NULL;
    expect(vfmm_images_rotational(2000000000, z1, zero, &im), VFMM_ERR_INVALID_IMAGES, "exceed the maximum",
           "Z = 2e9");
    const int32_t big_count[1] = {100000000};
    expect(vfmm_images_lattice(1, z1, big_count, &im), VFMM_ERR_INVALID_IMAGES, "exceed the maximum",
           "lattice of 2e8 copies");
    CHECK(vfmm_images_rotational(1000, z1, zero, &r1) == VFMM_OK, "rotational 1000");
    CHECK(vfmm_images_rotational(1001, z1, zero, &r2) == VFMM_OK, "rotational 1001");
    expect(vfmm_images_combine(r1, r2, &im), VFMM_ERR_INVALID_IMAGES, "exceed the maximum", "combine 1001000");
    CHECK(im == NULL, "image handle written on error");
    CHECK(vfmm_images_rotational(3, z1, far_origin, &im) == VFMM_OK, "rotation about a far origin");
    expect(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 2, NULL, im, u, NULL), VFMM_ERR_OUT_OF_RANGE, "image copy",
           "image copy beyond 1e150");
    CHECK(strcmp(vfmm_status_name(VFMM_ERR_OUT_OF_RANGE), "VFMM_ERR_OUT_OF_RANGE") == 0, "status name");
    vfmm_images_free(im);
    vfmm_images_free(r1);
    vfmm_images_free(r2);
    vfmm_free(fmm);
}

/* Misaligned optional arrays are named (they were read as empty: "length 0"), and counts whose
 * arrays exceed the address space (a negative count cast to size_t) are refused before reading. */
static void test_misaligned_and_huge_counts(void) {
    double x[6] = {0, 0, 0, 1, 0, 0}, a[6] = {0, 0, 1, 0, 0, 1}, u[6] = {42, 42, 42, 42, 42, 42};
    double buf[4] = {1, 1, 1, 1};
    const double *mis = (const double *)((const char *)buf + 1);
    vfmm_fmm *fmm = NULL;
    CHECK(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, NULL, &fmm) == VFMM_OK, "create");
    expect(vfmm_evaluate(fmm, 2, x, a, mis, NULL, 2, NULL, NULL, u, NULL), VFMM_ERR_NULL_POINTER,
           "source is not aligned", "misaligned source");
    expect(vfmm_evaluate_cores(fmm, 2, x, a, NULL, NULL, mis, 2, NULL, NULL, u, NULL), VFMM_ERR_NULL_POINTER,
           "core_sizes is not aligned", "misaligned core sizes");
    expect(vfmm_evaluate(fmm, SIZE_MAX / 3, x, a, NULL, NULL, 2, x, NULL, u, NULL), VFMM_ERR_LENGTH_MISMATCH,
           "exceed the address space", "n = SIZE_MAX / 3");
    expect(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, SIZE_MAX / 4, x, NULL, u, NULL), VFMM_ERR_LENGTH_MISMATCH,
           "too large", "m = SIZE_MAX / 4");
    CHECK(u[0] == 42 && u[5] == 42, "output written on error");
    /* Misaligned int and struct pointers were read as they were (undefined behaviour). */
    int32_t ibuf[4] = {1, 1, 1, 1};
    const int32_t *mis_counts = (const int32_t *)((const char *)ibuf + 1);
    const double z1[3] = {0, 0, 1};
    vfmm_images *im = NULL;
    expect(vfmm_images_lattice(1, z1, mis_counts, &im), VFMM_ERR_NULL_POINTER, "counts is not aligned",
           "misaligned counts");
    static double obuf[16];
    const vfmm_options *mis_options = (const vfmm_options *)((const char *)obuf + 4);
    vfmm_fmm *other = NULL;
    expect(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, mis_options, &other), VFMM_ERR_NULL_POINTER,
           "options is not aligned", "misaligned options");
    CHECK(im == NULL && other == NULL, "handle written on error");
    vfmm_free(fmm);
}

/* An output sharing memory with an input or with the other output is refused, untouched. */
static void test_aliasing_outputs(void) {
    double x[6] = {0, 0, 0, 0.1, 0, 0}, a[6] = {0, 0, 1, 0, 0, 1}, t[6] = {0.5, 0, 0, 0, 0.5, 0};
    double ug[27], copy[6];
    memcpy(copy, x, sizeof x);
    vfmm_fmm *fmm = NULL;
    CHECK(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, NULL, &fmm) == VFMM_OK, "create");
    expect(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 2, NULL, NULL, x, NULL), VFMM_ERR_ALIASING,
           "velocity overlaps positions", "velocity = positions");
    CHECK(memcmp(x, copy, sizeof x) == 0, "positions overwritten");
    expect(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 2, t, NULL, t + 3, NULL), VFMM_ERR_ALIASING,
           "velocity overlaps targets", "velocity inside targets");
    expect(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 2, NULL, NULL, ug, ug + 3), VFMM_ERR_ALIASING,
           "velocity and gradient overlap", "gradient overlapping velocity");
    expect(vfmm_direct(VFMM_KERNEL_GAUSSIAN, 0.1, 1, 2, x, a, NULL, NULL, 2, NULL, NULL, ug, a), VFMM_ERR_ALIASING,
           "gradient overlaps alpha", "gradient = alpha (direct)");
    CHECK(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 2, NULL, NULL, ug, ug + 6) == VFMM_OK, "adjacent outputs: %s",
          vfmm_last_error());
    CHECK(strcmp(vfmm_status_name(VFMM_ERR_ALIASING), "VFMM_ERR_ALIASING") == 0, "status name");
    vfmm_free(fmm);
}

/* One handle shared by threads: calls run one at a time and give the serial bits (they raced
 * on the workspace, panicking or corrupting the heap). */
enum { SHARED_N = 3000, SHARED_CALLS = 4 };
static vfmm_fmm *shared_fmm;
static double shared_x[3 * SHARED_N], shared_a[3 * SHARED_N];

static void *shared_worker(void *out) {
    intptr_t bad = 0;
    for (int k = 0; k < SHARED_CALLS; k++) {
        bad |= vfmm_evaluate(shared_fmm, SHARED_N, shared_x, shared_a, NULL, NULL, SHARED_N, NULL, NULL,
                             (double *)out, NULL);
        vfmm_stats s;
        bad |= vfmm_last_stats(shared_fmm, &s);
    }
    return (void *)bad;
}

static void test_handle_shared_by_threads(void) {
    unsigned long long seed = 11;
    for (size_t i = 0; i < 3 * SHARED_N; i++) {
        shared_x[i] = rnd(&seed);
        shared_a[i] = rnd(&seed) - 0.5;
    }
    vfmm_options o = vfmm_default_options();
    o.threads = 2;
    CHECK(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.02, &o, &shared_fmm) == VFMM_OK, "create");
    static double ref[3 * SHARED_N], u[4][3 * SHARED_N];
    CHECK(vfmm_evaluate(shared_fmm, SHARED_N, shared_x, shared_a, NULL, NULL, SHARED_N, NULL, NULL, ref, NULL) ==
              VFMM_OK,
          "serial");
    pthread_t th[4];
    for (int i = 0; i < 4; i++) pthread_create(&th[i], NULL, shared_worker, u[i]);
    for (int i = 0; i < 4; i++) {
        void *bad;
        pthread_join(th[i], &bad);
        CHECK(bad == NULL, "thread %d: a call failed", i);
        CHECK(memcmp(u[i], ref, sizeof ref) == 0, "thread %d: result differs from the serial one", i);
    }
    vfmm_free(shared_fmm);
}

/* A freed (or foreign) handle is refused, and freeing twice is ignored, with a message. */
static void test_stale_handles(void) {
    double x[6] = {0, 0, 0, 1, 0, 0}, a[6] = {0, 0, 1, 0, 0, 1}, u[6] = {42, 42, 42, 42, 42, 42};
    const double z1[3] = {0, 0, 1}, zero[3] = {0, 0, 0};
    vfmm_fmm *fmm = NULL;
    vfmm_images *im = NULL, *im2 = NULL;
    CHECK(vfmm_create(VFMM_KERNEL_GAUSSIAN, 0.1, NULL, &fmm) == VFMM_OK, "create");
    CHECK(vfmm_images_rotational(2, z1, zero, &im) == VFMM_OK, "images");
    CHECK(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 2, NULL, im, u, NULL) == VFMM_OK, "live");
    vfmm_images_free(im);
    CHECK(vfmm_images_len(im) == 0, "length of a freed image set");
    expect(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 2, NULL, im, u, NULL), VFMM_ERR_INVALID_HANDLE,
           "images = ", "freed images");
    expect(vfmm_images_combine(im, im, &im2), VFMM_ERR_INVALID_HANDLE, "not a live handle", "combine freed");
    vfmm_images_free(im);
    CHECK(strstr(vfmm_last_error(), "not a live handle") != NULL, "double free of images: \"%s\"",
          vfmm_last_error());
    vfmm_free(fmm);
    CHECK(strcmp(vfmm_last_error(), "") == 0, "message after a free: \"%s\"", vfmm_last_error());
    u[0] = 42;
    expect(vfmm_evaluate(fmm, 2, x, a, NULL, NULL, 2, NULL, NULL, u, NULL), VFMM_ERR_INVALID_HANDLE,
           "not a live handle", "freed handle");
    CHECK(u[0] == 42, "output written on error");
    vfmm_stats s;
    expect(vfmm_last_stats(fmm, &s), VFMM_ERR_INVALID_HANDLE, "fmm = ", "stats of a freed handle");
    vfmm_free(fmm);
    CHECK(strstr(vfmm_last_error(), "vfmm_free") != NULL, "double free: \"%s\"", vfmm_last_error());
    double not_a_handle[8] = {0};
    expect(vfmm_evaluate((vfmm_fmm *)not_a_handle, 2, x, a, NULL, NULL, 2, NULL, NULL, u, NULL),
           VFMM_ERR_INVALID_HANDLE, "not made by vortex-fmm", "foreign pointer");
    CHECK(strcmp(vfmm_status_name(VFMM_ERR_INVALID_HANDLE), "VFMM_ERR_INVALID_HANDLE") == 0, "status name");
}

int main(void) {
    test_fmm_against_c_loop();
    test_core_sizes();
    test_images();
    test_errors();
    test_out_of_range_and_too_many_images();
    test_misaligned_and_huge_counts();
    test_aliasing_outputs();
    test_handle_shared_by_threads();
    test_stale_handles();
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("all C interface checks passed\n");
    return 0;
}

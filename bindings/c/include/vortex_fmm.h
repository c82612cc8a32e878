/*
 * vortex_fmm.h: the C interface of vortex-fmm, a fast multipole method for vortex particle
 * methods (velocity and velocity gradient of mollified vortex particles, point sources and
 * dipoles, with image copies and a tolerance mode).
 *
 * Link with -lvortex_fmm_c (shared: libvortex_fmm_c.so; static: libvortex_fmm_c.a, which also
 * needs -lpthread -ldl -lm). Built by `cargo build --release -p vortex-fmm-c` into target/release.
 *
 * Conventions
 *   - Arrays are flat, row-major double: n points or vectors take 3n doubles (x0 y0 z0 x1 ...);
 *     the gradient takes 9m doubles with g[9t + 3i + j] = du_i/dx_j at target t.
 *     (Fortran sees g(j, i, t) and positions x(k, p).)
 *   - Kernel functions G(r): singular 1/(4 pi r); Gaussian erf(r / (sqrt(2) sigma)) / (4 pi r) with
 *     sigma the standard deviation; Rosenhead-Moore and Winckelmans-Leonard with core radius delta.
 *     Vortex particles: u = curl sum G alpha_p; sources and dipoles: u = -grad (sum s_p G + m_p . grad_y G).
 *   - Every function returns a status (VFMM_OK = 0 on success). On failure nothing is written to
 *     the outputs, and vfmm_last_error() gives the message (per thread, like errno).
 *   - Handles are opaque; free each one once. Calls on one handle from several threads run one at
 *     a time (each waits for the other); different handles run concurrently. A freed handle is
 *     refused with VFMM_ERR_INVALID_HANDLE (freeing it again is ignored), unless its address has
 *     been reused by a new handle since.
 *   - Output arrays must not overlap the input arrays or each other (VFMM_ERR_ALIASING).
 *   - Results are identical for every thread count.
 */
#ifndef VORTEX_FMM_H
#define VORTEX_FMM_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Status codes. */
#define VFMM_OK 0
#define VFMM_ERR_NULL_POINTER 1       /* a required pointer is NULL (or an array or struct misaligned) */
#define VFMM_ERR_NON_FINITE 2         /* a NaN or infinity in an input array (message: which, index) */
#define VFMM_ERR_INVALID_CORE_SIZE 3  /* a mollified kernel's core size is not finite and > 0 */
#define VFMM_ERR_INVALID_PARAMS 4     /* order > 20, theta outside [0, 1), leaf_size < 1, tol outside (0, 1), ... */
#define VFMM_ERR_INVALID_IMAGES 5     /* Z < 1, a zero axis or normal, a non-finite point, > 1e6 copies, ... */
#define VFMM_ERR_UNKNOWN_KERNEL 6     /* a kernel code that is not VFMM_KERNEL_* */
#define VFMM_ERR_LENGTH_MISMATCH 7    /* targets == NULL with m != n; a count too large for memory */
#define VFMM_ERR_OUT_OF_RANGE 8       /* a coordinate or strength beyond +-1e150 (or an image copy there) */
#define VFMM_ERR_ALIASING 9           /* an output array overlaps an input or the other output */
#define VFMM_ERR_INVALID_HANDLE 10    /* a handle that was freed already, or not made by this library */
#define VFMM_ERR_INTERNAL 99          /* a bug in the library; the message says where */

/* The largest thread count of vfmm_options.threads and vfmm_direct. */
#define VFMM_MAX_THREADS 4096

/* Kernel codes. */
#define VFMM_KERNEL_SINGULAR 0
#define VFMM_KERNEL_GAUSSIAN 1
#define VFMM_KERNEL_ROSENHEAD_MOORE 2
#define VFMM_KERNEL_WINCKELMANS_LEONARD 3

/* Evaluator options; start from vfmm_default_options(). */
typedef struct vfmm_options {
    int32_t order;     /* expansion order p, 0..20 (default 6) */
    double theta;      /* opening angle in [0, 1) (default 0.5; smaller is more accurate) */
    int32_t leaf_size; /* largest number of points in a leaf (default 64) */
    double tol;        /* > 0: tolerance mode, relative L2 error of u (and grad u) <= tol; order,
                          theta and leaf_size are then chosen by the engine. 0: fixed (default). */
    int32_t threads;   /* 0: every core (default); 0 < k <= VFMM_MAX_THREADS: a pool of k threads
                          owned by the handle */
    double singular_tol; /* fixed mode: in (0, 1), pairs whose kernel agrees with the singular one to
                            this relative amount take the singular form (faster); 0: the kernel's
                            own switch (default, 8 sigma for the Gaussian). Tolerance mode sets it
                            to tol/10 itself and refuses another value. */
} vfmm_options;

/* Diagnostics of the last evaluation. */
typedef struct vfmm_stats {
    double t_total_s;      /* wall time of the evaluation (s) */
    int32_t order;         /* parameters used (chosen ones in tolerance mode) */
    double theta;
    int32_t leaf_size;
    uint64_t n_m2l;        /* M2L translations */
    uint64_t n_p2p_pairs;  /* near-field particle pairs */
    double est_err_u;      /* tolerance mode: sampled relative L2 error of u; -1 otherwise */
    double est_err_gradu;  /* tolerance mode: the same for grad u; -1 when not computed */
    int32_t est_met;       /* tolerance mode: 1 if the estimate met tol, 0 if not; -1 otherwise */
    double singular_tol;   /* the singular switch's relative agreement used; 0: the kernel's own */
} vfmm_stats;

typedef struct VfmmFmm vfmm_fmm;       /* an evaluator (keeps its workspace between calls) */
typedef struct VfmmImages vfmm_images; /* a set of image copies of the sources */

/* The default options (order 6, theta 0.5, leaf 64, fixed parameters, every core). */
vfmm_options vfmm_default_options(void);

/* Creates an evaluator for `kernel` (VFMM_KERNEL_*) with core size sigma/delta (ignored by the
 * singular kernel) and `options` (NULL: defaults). On success *out holds the handle. */
int32_t vfmm_create(int32_t kernel, double core_size, const vfmm_options *options, vfmm_fmm **out);

/* Frees an evaluator (NULL, and a handle freed already, are ignored; for the latter
 * vfmm_last_error() says so). A call running on it in another thread finishes first. */
void vfmm_free(vfmm_fmm *fmm);

/* Velocity (and, if `gradient` is not NULL, velocity gradient) at m targets of n particles.
 *   positions: 3n doubles (required when n > 0)
 *   alpha:     3n vortex strengths, or NULL
 *   source:    n source strengths, or NULL
 *   dipole:    3n dipole moments, or NULL
 *   targets:   3m doubles, or NULL to evaluate at the particles (then m must equal n)
 *   images:    image copies of the sources, or NULL for none
 *   velocity:  room for 3m doubles (overwritten; may be NULL when m == 0)
 *   gradient:  room for 9m doubles (overwritten), or NULL for velocity only (no gradient work)
 * velocity and gradient must not overlap each other or an input array (VFMM_ERR_ALIASING). */
int32_t vfmm_evaluate(vfmm_fmm *fmm, size_t n, const double *positions, const double *alpha,
                      const double *source, const double *dipole, size_t m, const double *targets,
                      const vfmm_images *images, double *velocity, double *gradient);

/* The direct O(n m) sum with the arguments of vfmm_evaluate, for `kernel` and `core_size`
 * (threads: 0 for every core, else at most VFMM_MAX_THREADS). The oracle to check the FMM against. */
int32_t vfmm_direct(int32_t kernel, double core_size, int32_t threads, size_t n,
                    const double *positions, const double *alpha, const double *source,
                    const double *dipole, size_t m, const double *targets,
                    const vfmm_images *images, double *velocity, double *gradient);

/* vfmm_evaluate and vfmm_direct with per-particle core sizes: core_sizes holds n doubles sigma_p
 * > 0 (or is NULL for the kernel's own core size); particle p's field is that of the kernel with
 * core sigma_p. Gaussian kernel only (VFMM_ERR_INVALID_CORE_SIZE otherwise, and for a sigma_p that
 * is not finite and > 0 or more than 1e40 times the kernel's core size). Cell pairs are then
 * translated with the singular far field only, beyond 8 of their largest sigma_p. */
int32_t vfmm_evaluate_cores(vfmm_fmm *fmm, size_t n, const double *positions, const double *alpha,
                            const double *source, const double *dipole, const double *core_sizes,
                            size_t m, const double *targets, const vfmm_images *images,
                            double *velocity, double *gradient);
int32_t vfmm_direct_cores(int32_t kernel, double core_size, int32_t threads, size_t n,
                          const double *positions, const double *alpha, const double *source,
                          const double *dipole, const double *core_sizes, size_t m,
                          const double *targets, const vfmm_images *images, double *velocity,
                          double *gradient);

/* Diagnostics of the last successful vfmm_evaluate on this handle (VFMM_ERR_INVALID_PARAMS,
 * "no evaluation yet", before the first). */
int32_t vfmm_last_stats(const vfmm_fmm *fmm, vfmm_stats *out);

/* Image sets. Vortex strengths map as pseudovectors (det(R) R alpha), source strengths are
 * unchanged, dipoles map as R m; the targets stay in the modelled part. */
/* Z-fold rotation about axis[3] through origin[3]: Z copies at angles 2 pi k / Z. */
int32_t vfmm_images_rotational(int32_t z, const double *axis, const double *origin, vfmm_images **out);
/* The identity and the mirror image in the plane through point[3] with normal normal[3]. */
int32_t vfmm_images_mirror(const double *normal, const double *point, vfmm_images **out);
/* Translations sum_i k_i v_i, k_i in -counts[i]..counts[i], for n_vectors (1..3) vectors of 3 doubles. */
int32_t vfmm_images_lattice(size_t n_vectors, const double *vectors, const int32_t *counts, vfmm_images **out);
/* Every product of a copy of a with a copy of b (e.g. rotation + mirror). */
int32_t vfmm_images_combine(const vfmm_images *a, const vfmm_images *b, vfmm_images **out);
/* Number of copies, the identity included (0 for NULL or a freed set). */
size_t vfmm_images_len(const vfmm_images *images);
/* Frees an image set (NULL, and a set freed already, are ignored, as for vfmm_free). */
void vfmm_images_free(vfmm_images *images);

/* The message of the last failed call on this thread ("" after a success); valid until the next
 * call on this thread. */
const char *vfmm_last_error(void);
/* The name of a status code, e.g. "VFMM_ERR_NON_FINITE" (static storage). */
const char *vfmm_status_name(int32_t status);
/* The library version, e.g. "0.1.0" (static storage). */
const char *vfmm_version(void);

#ifdef __cplusplus
}
#endif

#endif /* VORTEX_FMM_H */

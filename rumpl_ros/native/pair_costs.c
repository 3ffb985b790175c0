/*
 * pair_costs.c - the pair costs of the multi-person association
 * (rumpl_ros.pipeline.multi_association._pair_list_costs) over all detection pairs in one C99
 * call (through ctypes).
 *
 * For the pair (a, b) of detections in cameras ka != kb (centres o_ka, o_kb) and joint j of a
 * matched against joint i = order[f][j] of b (order 0: the identity, order 1: the left/right
 * mirror), with unit directions d_aj, d_bi:
 *   p = d_aj . o_ka - d_aj . o_kb,  q = d_bi . o_ka - d_bi . o_kb,  c = d_aj . d_bi,
 *   |w|^2 = |o_ka - o_kb|^2,  weight sqrt(w_aj w_bi);
 *   denom = 1 - c^2; rays within _PARALLEL_EPS of parallel (denom < 1e-9) take s = 0, t = q,
 *   the others s = (c q - p) / denom, t = (q - c p) / denom;
 *   distance^2 = |w|^2 + s p - t q where s, t >= 0 (the closest points of the lines lie on both
 *   half-lines), else |w|^2 - max(q, -p, 0)^2 (a boundary: one ray's origin), clipped at 0;
 * then the lower weighted median of the joints' distances (the first distance, in ascending
 * order with ties in joint order, at which the running sum of the weights reaches half their
 * total; weight 0 excludes a joint), NaN where fewer than max(min_common, 1) joints have a
 * positive weight; with two orders the smaller median (numpy's fmin: NaN only where both are)
 * and whether the mirrored one gave it (its median below the other's, or the other NaN).
 *
 * The arithmetic follows the numpy code operation by operation, so the costs are numpy's to the
 * last bit: d . o as numpy's einsum sums it ((x0 y0 + x2 y2) + x1 y1, its two-lane accumulation),
 * d . d as the BLAS product of the reference does on CPUs with FMA (fma(x2, y2, fma(x1, y1,
 * x0 y0)): fma() is exact, inlined as the FMA instruction where the CPU has one and libm's
 * otherwise), the division, boundary and clipping steps as written there. Elsewhere (a BLAS
 * without FMA, another einsum order) the costs agree to rounding.
 *
 * Frames and units: world frame, metres. Every array is C-contiguous:
 *   inputs   centres (K,3) f64 camera centres, cam_of (N) i64 camera of each detection,
 *            dirs (N,J,3) f64 unit ray directions (anything where the weight is 0),
 *            weights (N,J) f64 keypoint weights (0 where missing), ia, ib (M) i64 the pairs,
 *            orders (F,J) i64 joint orders of the second detection (F = 1 or 2)
 *   outputs  cost (M) f64 metres (NaN where unknown), mirrored (M) u8
 *
 * Inputs the kernel declines (RUMPL_ERR_DECLINED): a negative or non-finite weight, a direction
 * component of a positive-weight joint that is not finite or beyond MAX_DIRECTION, a camera
 * centre coordinate beyond MAX_CENTRE_M (or not finite); the caller then runs the numpy
 * reference. Within these bounds nothing overflows, so no NaN arises before the medians.
 *
 * Work per call: the tables (each detection's directions in both joint orders, as x, y, z rows,
 * and d . o_k for every camera), then per pair and order one loop over the joints (vectorised)
 * and the weighted median of the positive-weight joints, their ranks counted (n^2 comparisons,
 * vectorised) rather than sorted.
 *
 * Plain C99 and libm; the Python C API is used only for the empty module init that lets
 * setuptools build this file as an extension. Build without -ffast-math (NaN / inf must behave
 * as in numpy) and without FP contraction (the only FMAs are the explicit fma() calls), see
 * setup.py.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#if defined(_WIN32)
#define RUMPL_API __declspec(dllexport)
#else
#define RUMPL_API __attribute__((visibility("default")))
#endif

/* Bump whenever an exported signature or its meaning changes (checked by the loader). */
#define RUMPL_PAIR_COSTS_ABI 1
/* Most joints per detection (the per-pair work arrays live on the stack). */
#define RUMPL_PAIR_COSTS_MAX_JOINTS 64

/* Return codes of rumpl_pair_costs (0: success). */
#define RUMPL_ERR_ARGS (-1)
#define RUMPL_ERR_DECLINED (-2)
#define RUMPL_ERR_MEMORY (-3)

/* multi_association._PARALLEL_EPS: rays with 1 - c^2 below it are parallel. */
#define PARALLEL_EPS 1e-9
/* Input bounds (larger inputs are declined): |camera centre coordinate| in metres, |direction
 * component|. Within them nothing overflows (|s|, |t| < 1e26, squares < 1e36), so no NaN or inf
 * arises and the loops need no NaN cases. */
#define MAX_CENTRE_M 1e6
#define MAX_DIRECTION 1e3

/* The pair loop is built twice on x86 with GCC / clang: for CPUs with AVX2 and FMA (fma() inlined
 * as the instruction, the joint loop on 4 doubles at once), chosen at run time, and for the
 * baseline (libm's fma()). fma() is exact either way, so both give the same bits. */
#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__)) && !defined(__FMA__)
#define RUMPL_FMA_DISPATCH 1
#else
#define RUMPL_FMA_DISPATCH 0
#endif

#if defined(__GNUC__) || defined(__clang__)
#define RUMPL_INLINE static inline __attribute__((always_inline))
#else
#define RUMPL_INLINE static inline
#endif

/* numpy's maximum and minimum of numbers (no NaN: see the input bounds). */
RUMPL_INLINE double np_maximum(double a, double b)
{
    return a >= b ? a : b;
}

RUMPL_INLINE double np_minimum(double a, double b)
{
    return a <= b ? a : b;
}

/* numpy's fmin (NaN only where both are). */
RUMPL_INLINE double np_fmin(double a, double b)
{
    return isnan(b) ? a : (a <= b ? a : b);
}

/* The lower weighted median of the n positive-weight values v (in joint order) with weights w:
 * sorted ascending (ties in joint order, as a stable argsort), the first value whose running
 * weight reaches half the total. The values of weight 0, which numpy sorts in as +inf, add exact
 * zeros to its running sum: left out here. The values are numbers (no NaN: the input bounds). */
RUMPL_INLINE double weighted_median(int n, const double *v, const double *w)
{
    double sv[RUMPL_PAIR_COSTS_MAX_JOINTS], sw[RUMPL_PAIR_COSTS_MAX_JOINTS];
    double rank_of[RUMPL_PAIR_COSTS_MAX_JOINTS];
    for (int i = 0; i < n; i++) {
        rank_of[i] = 0.0;
    }
    for (int k = 0; k < n; k++) { /* each value's rank: the values below it (all values at once) */
        const double x = v[k];
        for (int i = 0; i < n; i++) {
            rank_of[i] += x < v[i] ? 1.0 : 0.0;
        }
    }
    double sum = 0.0;
    for (int i = 0; i < n; i++) {
        sum += rank_of[i];
    }
    if (sum != 0.5 * n * (n - 1)) { /* ties (equal values share a rank): ties in joint order */
        for (int i = 0; i < n; i++) {
            for (int k = 0; k < i; k++) {
                rank_of[i] += v[k] == v[i] ? 1.0 : 0.0;
            }
        }
    }
    for (int i = 0; i < n; i++) {
        const int r = (int)rank_of[i];
        sv[r] = v[i];
        sw[r] = w[i];
    }
    double cum[RUMPL_PAIR_COSTS_MAX_JOINTS];
    double run = 0.0;
    for (int i = 0; i < n; i++) {
        run = i ? run + sw[i] : sw[i];
        cum[i] = run;
    }
    const double total = n ? cum[n - 1] : 0.0;
    if (!(total > 0)) {
        return NAN;
    }
    const double half = 0.5 * total;
    int rank = 0;
    while (rank < n - 1 && cum[rank] < half) {
        rank++;
    }
    return sv[rank];
}

/* Per-call tables of F joint orders: for detection n in order f, the directions as x, y, z rows
 * (J each), the weights (J) and d . o_k for every camera k (K rows of J). */
typedef struct {
    int64_t n, k, j;
    double *x, *y, *z, *w, *dc; /* (F,N,J) x3, (F,N,J), (F,N,K,J) */
} Tables;

RUMPL_INLINE void fill_tables(const Tables *tb, int64_t n_var, const double *centres, const double *dirs,
                              const double *weights, const int64_t *orders)
{
    const int64_t n = tb->n, k = tb->k, j = tb->j;
    for (int64_t f = 0; f < n_var; f++) {
        const int64_t *order = orders + f * j;
        for (int64_t a = 0; a < n; a++) {
            const int64_t row = (f * n + a) * j;
            double *x = tb->x + row, *y = tb->y + row, *z = tb->z + row, *w = tb->w + row;
            for (int64_t jj = 0; jj < j; jj++) {
                const double *d = dirs + (a * j + order[jj]) * 3;
                x[jj] = d[0];
                y[jj] = d[1];
                z[jj] = d[2];
                w[jj] = weights[a * j + order[jj]];
            }
            for (int64_t kk = 0; kk < k; kk++) {
                const double o0 = centres[3 * kk], o1 = centres[3 * kk + 1], o2 = centres[3 * kk + 2];
                double *dc = tb->dc + ((f * n + a) * k + kk) * j;
                for (int64_t jj = 0; jj < j; jj++) {
                    dc[jj] = (x[jj] * o0 + z[jj] * o2) + y[jj] * o1; /* numpy einsum's order */
                }
            }
        }
    }
}

/* The closest-approach distances (J) of the joints of a (order 0) and b (order f), their weights
 * sqrt(w_a w_b), as _joint_ray_distances: every joint, branch-free (the loop vectorises). xa .. wb:
 * the two detections' rows of the tables, pa_own / pa_other: d_a . o_ka / d_a . o_kb, qb_a /
 * qb_own: d_b . o_ka / d_b . o_kb. */
RUMPL_INLINE void joint_distances(int64_t j, const double *restrict xa, const double *restrict ya,
                                  const double *restrict za, const double *restrict wa, const double *restrict xb,
                                  const double *restrict yb, const double *restrict zb, const double *restrict wb,
                                  const double *restrict pa_own, const double *restrict pa_other,
                                  const double *restrict qb_a, const double *restrict qb_own, double ww,
                                  double *restrict dist, double *restrict wt)
{
    for (int64_t jj = 0; jj < j; jj++) {
        wt[jj] = sqrt(wa[jj] * wb[jj]);
        const double p = pa_own[jj] - pa_other[jj];
        const double q = qb_a[jj] - qb_own[jj];
        const double c = fma(za[jj], zb[jj], fma(ya[jj], yb[jj], xa[jj] * xb[jj])); /* BLAS's order */
        const double denom = 1.0 - c * c;
        const double safe = denom < PARALLEL_EPS ? 1.0 : denom; /* parallel: s = 0, t = q */
        const double s_free = (c * q - p) / safe, t_free = (q - c * p) / safe;
        const double s = denom < PARALLEL_EPS ? 0.0 : s_free;
        const double t = denom < PARALLEL_EPS ? q : t_free;
        const double e = np_maximum(np_maximum(q, -p), 0.0);
        const double edge = ww - e * e;
        const double inside = ww + s * p - t * q;
        const double dsq = np_minimum(s, t) >= 0 ? inside : edge;
        dist[jj] = sqrt(np_maximum(dsq, 0.0));
    }
}

/* The pair loop: one cost (and mirrored flag) per pair. */
RUMPL_INLINE void pair_loop(const Tables *tb, int64_t n_var, int64_t m, const double *centres, const int64_t *cam_of,
                            const double *dirs, const double *weights, const int64_t *ia, const int64_t *ib,
                            const int64_t *orders, int64_t min_common, double *cost, uint8_t *mirrored)
{
    fill_tables(tb, n_var, centres, dirs, weights, orders);
    const int64_t n = tb->n, k = tb->k, j = tb->j;
    const int64_t need = min_common > 1 ? min_common : 1;
    for (int64_t pm = 0; pm < m; pm++) {
        const int64_t a = ia[pm], b = ib[pm];
        const int64_t ka = cam_of[a], kb = cam_of[b];
        const double g0 = centres[3 * ka] - centres[3 * kb];
        const double g1 = centres[3 * ka + 1] - centres[3 * kb + 1];
        const double g2 = centres[3 * ka + 2] - centres[3 * kb + 2];
        const double ww = (g0 * g0 + g1 * g1) + g2 * g2;
        double med[2] = {NAN, NAN};
        for (int64_t f = 0; f < n_var; f++) {
            double dist[RUMPL_PAIR_COSTS_MAX_JOINTS], wt[RUMPL_PAIR_COSTS_MAX_JOINTS];
            const int64_t ra = a * j, rb = (f * n + b) * j;
            joint_distances(j, tb->x + ra, tb->y + ra, tb->z + ra, tb->w + ra, tb->x + rb, tb->y + rb, tb->z + rb,
                            tb->w + rb, tb->dc + (a * k + ka) * j, tb->dc + (a * k + kb) * j,
                            tb->dc + ((f * n + b) * k + ka) * j, tb->dc + ((f * n + b) * k + kb) * j, ww, dist, wt);
            int used = 0; /* the positive-weight joints, in joint order */
            for (int64_t jj = 0; jj < j; jj++) {
                dist[used] = dist[jj];
                wt[used] = wt[jj];
                used += wt[jj] > 0;
            }
            med[f] = used >= need ? weighted_median(used, dist, wt) : NAN;
        }
        if (n_var > 1) {
            cost[pm] = np_fmin(med[0], med[1]);
            mirrored[pm] = (uint8_t)(isnan(med[0]) || med[1] < med[0]);
        } else {
            cost[pm] = med[0];
            mirrored[pm] = 0;
        }
    }
}

#if RUMPL_FMA_DISPATCH
__attribute__((target("avx2,fma"))) static void pair_loop_fma(const Tables *tb, int64_t n_var, int64_t m,
                                                         const double *centres, const int64_t *cam_of,
                                                         const double *dirs, const double *weights, const int64_t *ia,
                                                         const int64_t *ib, const int64_t *orders, int64_t min_common,
                                                         double *cost, uint8_t *mirrored)
{
    pair_loop(tb, n_var, m, centres, cam_of, dirs, weights, ia, ib, orders, min_common, cost, mirrored);
}
#endif

static void pair_loop_plain(const Tables *tb, int64_t n_var, int64_t m, const double *centres, const int64_t *cam_of,
                            const double *dirs, const double *weights, const int64_t *ia, const int64_t *ib,
                            const int64_t *orders, int64_t min_common, double *cost, uint8_t *mirrored)
{
    pair_loop(tb, n_var, m, centres, cam_of, dirs, weights, ia, ib, orders, min_common, cost, mirrored);
}

RUMPL_API int64_t rumpl_pair_costs_abi(void)
{
    return RUMPL_PAIR_COSTS_ABI;
}

RUMPL_API int64_t rumpl_pair_costs_max_joints(void)
{
    return RUMPL_PAIR_COSTS_MAX_JOINTS;
}

/* Whether the pair loop runs with the FMA instruction (1) or libm's fma() (0); the same values. */
RUMPL_API int64_t rumpl_pair_costs_hardware_fma(void)
{
#if RUMPL_FMA_DISPATCH
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") ? 1 : 0;
#elif defined(__FMA__) || defined(__aarch64__)
    return 1;
#else
    return 0;
#endif
}

/* _pair_list_costs of the M pairs (ia[m], ib[m]) of N detections in K cameras, J joints, F joint
 * orders (1: no mirror, 2: identity and mirror). Returns 0, RUMPL_ERR_ARGS (sizes, an index out of
 * range, two detections of one camera, an order that is not a permutation), RUMPL_ERR_DECLINED
 * (see the top of the file) or RUMPL_ERR_MEMORY. */
RUMPL_API int64_t rumpl_pair_costs(int64_t n, int64_t k, int64_t j, int64_t n_var, int64_t m, const double *centres,
                                   const int64_t *cam_of, const double *dirs, const double *weights,
                                   const int64_t *ia, const int64_t *ib, const int64_t *orders, int64_t min_common,
                                   double *cost, uint8_t *mirrored)
{
    if (n < 0 || k < 1 || j < 1 || j > RUMPL_PAIR_COSTS_MAX_JOINTS || n_var < 1 || n_var > 2 || m < 0) {
        return RUMPL_ERR_ARGS;
    }
    if (m == 0) {
        return 0;
    }
    if (!centres || !cam_of || !dirs || !weights || !ia || !ib || !orders || !cost || !mirrored) {
        return RUMPL_ERR_ARGS;
    }
    for (int64_t f = 0; f < n_var; f++) { /* each order a permutation of 0 .. J-1 */
        uint8_t seen[RUMPL_PAIR_COSTS_MAX_JOINTS] = {0};
        for (int64_t jj = 0; jj < j; jj++) {
            const int64_t i = orders[f * j + jj];
            if (i < 0 || i >= j || seen[i]) {
                return RUMPL_ERR_ARGS;
            }
            seen[i] = 1;
        }
    }
    for (int64_t a = 0; a < n; a++) {
        if (cam_of[a] < 0 || cam_of[a] >= k) {
            return RUMPL_ERR_ARGS;
        }
    }
    for (int64_t pm = 0; pm < m; pm++) {
        if (ia[pm] < 0 || ia[pm] >= n || ib[pm] < 0 || ib[pm] >= n || cam_of[ia[pm]] == cam_of[ib[pm]]) {
            return RUMPL_ERR_ARGS;
        }
    }
    for (int64_t i = 0; i < 3 * k; i++) {
        if (!(fabs(centres[i]) <= MAX_CENTRE_M)) {
            return RUMPL_ERR_DECLINED;
        }
    }
    for (int64_t i = 0; i < n * j; i++) {
        const double w = weights[i];
        if (!(w >= 0) || !isfinite(w)) {
            return RUMPL_ERR_DECLINED;
        }
        if (w > 0 && !(fabs(dirs[3 * i]) <= MAX_DIRECTION && fabs(dirs[3 * i + 1]) <= MAX_DIRECTION &&
                       fabs(dirs[3 * i + 2]) <= MAX_DIRECTION)) {
            return RUMPL_ERR_DECLINED;
        }
    }
    const size_t rows = (size_t)(n_var * n * j);
    double *buf = malloc((4 + (size_t)k) * rows * sizeof(double));
    if (!buf) {
        return RUMPL_ERR_MEMORY;
    }
    const Tables tb = {n, k, j, buf, buf + rows, buf + 2 * rows, buf + 3 * rows, buf + 4 * rows};
#if RUMPL_FMA_DISPATCH
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
        pair_loop_fma(&tb, n_var, m, centres, cam_of, dirs, weights, ia, ib, orders, min_common, cost, mirrored);
    } else
#endif
    {
        pair_loop_plain(&tb, n_var, m, centres, cam_of, dirs, weights, ia, ib, orders, min_common, cost, mirrored);
    }
    free(buf);
    return 0;
}

/* An empty module: setuptools builds this file as an extension; it is loaded with ctypes. */
static struct PyModuleDef pair_costs_module = {PyModuleDef_HEAD_INIT, "_pair_costs", NULL, -1, NULL, NULL, NULL, NULL,
                                               NULL};

PyMODINIT_FUNC PyInit__pair_costs(void)
{
    return PyModule_Create(&pair_costs_module);
}
